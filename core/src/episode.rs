//! The episode data model of supervised deployment (Sec. 3 of the paper): who controlled each
//! frame, what an episode was run for, which of the paper's data kinds it is, and the membership
//! rules of the two training sets.
//!
//! - **D_h** (the actor's behaviour-cloning set): the human-controlled frames of successful
//!   episodes — demonstrations (the base set D_0 included), counterfactual demonstrations, and the
//!   human segments of successful corrections. A failed demonstration contributes nothing.
//! - **D_all** (the critic's set): every frame, whatever its source or outcome, evaluation rollouts
//!   included once scored. Membership is unconditional, so there is no function for it.
//!
//! Reward is sparse: 1 at the frame that completes the task, 0 elsewhere ([`sparse_rewards`]).
//!
//! Every enum has a stable lower-case name (`as_str` / `parse`, also [`core::fmt::Display`] and
//! [`core::str::FromStr`]) so stores and WIT interfaces can round-trip it.

use alloc::format;
use alloc::vec;
use alloc::vec::Vec;

use crate::error::{Error, Result};

/// Implements the stable names of a fieldless enum: `ALL`, `as_str`, `parse`, `Display`, `FromStr`.
macro_rules! stable_names {
    ($ty:ident, $field:literal, $what:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            #[doc = concat!("Every ", $what, ", in declaration order.")]
            pub const ALL: &'static [$ty] = &[$($ty::$variant),+];

            #[doc = concat!("The stable name of this ", $what, " (`", stable_names!(@join $($name),+), "`).")]
            pub const fn as_str(self) -> &'static str {
                match self {
                    $($ty::$variant => $name),+
                }
            }

            #[doc = concat!("The ", $what, " named `name` (exactly as [`", stringify!($ty), "::as_str`] spells it).")]
            ///
            #[doc = concat!("Errors: an unknown name, as an invalid `", $field, "`.")]
            pub fn parse(name: &str) -> Result<Self> {
                match name {
                    $($name => Ok($ty::$variant),)+
                    _ => Err(Error::input(
                        $field,
                        format!(concat!("unknown ", $what, " `{}`; expected one of ", stable_names!(@join $($name),+)), name),
                    )),
                }
            }
        }

        impl core::fmt::Display for $ty {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl core::str::FromStr for $ty {
            type Err = Error;

            fn from_str(name: &str) -> Result<Self> {
                $ty::parse(name)
            }
        }
    };
    (@join $first:literal $(, $rest:literal)*) => { concat!($first $(, ", ", $rest)*) };
}

/// Who controlled the robot at a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FrameSource {
    /// A teleoperating human (a demonstration, or an operator who took over).
    Human,
    /// The deployed policy, acting autonomously.
    Policy,
}

stable_names!(FrameSource, "source", "frame source", { Human => "human", Policy => "policy" });

/// What an episode was run for: the campaign store's `kind` column.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EpisodePurpose {
    /// A teleoperated demonstration of the whole task (the base set D_0 and later ones).
    Demo,
    /// A teleoperated demonstration from an initial state where the policy had failed.
    Counterfactual,
    /// A supervised autonomous rollout: the operator may take over.
    Collection,
    /// An evaluation rollout: no interventions.
    Evaluation,
}

stable_names!(EpisodePurpose, "purpose", "episode purpose", {
    Demo => "demo",
    Counterfactual => "counterfactual",
    Collection => "collection",
    Evaluation => "evaluation",
});

/// The paper's data kinds, derived from an episode's purpose, outcome and frame sources by
/// [`EpisodeKind::classify`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EpisodeKind {
    /// An all-human demonstration (successful or not).
    Demo,
    /// An all-human counterfactual demonstration (successful or not).
    Counterfactual,
    /// A collection rollout in which the operator took over for at least one frame.
    Correction,
    /// A collection rollout the policy completed on its own.
    AutonomousSuccess,
    /// A collection rollout the policy failed on its own.
    AutonomousFailure,
    /// An evaluation rollout.
    Evaluation,
}

stable_names!(EpisodeKind, "kind", "episode kind", {
    Demo => "demo",
    Counterfactual => "counterfactual",
    Correction => "correction",
    AutonomousSuccess => "autonomous_success",
    AutonomousFailure => "autonomous_failure",
    Evaluation => "evaluation",
});

impl EpisodeKind {
    /// The data kind of an episode run for `purpose` with outcome `success`, `human_frames` of
    /// whose `total_frames` frames were human-controlled.
    ///
    /// - Demo / Counterfactual: must be all human; kind Demo / Counterfactual whatever the
    ///   outcome (a failed demonstration is kept in D_all but contributes nothing to D_h).
    /// - Collection: any human frame makes it a Correction, otherwise an autonomous success or
    ///   failure.
    /// - Evaluation: must have no human frame.
    ///
    /// Errors: `total_frames` = 0; `human_frames` > `total_frames`, policy frames in a
    /// demonstration, or human frames in an evaluation (all named `human_frames`).
    pub fn classify(purpose: EpisodePurpose, success: bool, human_frames: usize, total_frames: usize) -> Result<Self> {
        if total_frames == 0 {
            return Err(Error::input("total_frames", "an episode has at least one frame"));
        }
        if human_frames > total_frames {
            return Err(Error::input(
                "human_frames",
                format!("{human_frames} human frames exceed total_frames = {total_frames}"),
            ));
        }
        let policy_frames = total_frames - human_frames;
        Ok(match purpose {
            EpisodePurpose::Demo | EpisodePurpose::Counterfactual if policy_frames > 0 => {
                return Err(Error::input(
                    "human_frames",
                    format!("a {purpose} is all human, but {policy_frames} of {total_frames} frames are policy frames"),
                ));
            }
            EpisodePurpose::Demo => EpisodeKind::Demo,
            EpisodePurpose::Counterfactual => EpisodeKind::Counterfactual,
            EpisodePurpose::Evaluation if human_frames > 0 => {
                return Err(Error::input(
                    "human_frames",
                    format!("an evaluation has no interventions, but {human_frames} frames are human frames"),
                ));
            }
            EpisodePurpose::Evaluation => EpisodeKind::Evaluation,
            EpisodePurpose::Collection if human_frames > 0 => EpisodeKind::Correction,
            EpisodePurpose::Collection if success => EpisodeKind::AutonomousSuccess,
            EpisodePurpose::Collection => EpisodeKind::AutonomousFailure,
        })
    }

    /// [`EpisodeKind::classify`] from the per-frame sources; errors name the first offending
    /// frame (`sources[i]`), or `sources` if it is empty.
    pub fn classify_sources(purpose: EpisodePurpose, success: bool, sources: &[FrameSource]) -> Result<Self> {
        if sources.is_empty() {
            return Err(Error::input("sources", "an episode has at least one frame"));
        }
        let forbidden = match purpose {
            EpisodePurpose::Demo | EpisodePurpose::Counterfactual => Some(FrameSource::Policy),
            EpisodePurpose::Evaluation => Some(FrameSource::Human),
            EpisodePurpose::Collection => None,
        };
        if let Some(bad) = forbidden
            && let Some(i) = sources.iter().position(|&s| s == bad)
        {
            return Err(Error::input(format!("sources[{i}]"), format!("a {purpose} episode has no {bad} frames")));
        }
        let human = sources.iter().filter(|&&s| s == FrameSource::Human).count();
        Self::classify(purpose, success, human, sources.len())
    }

    /// What an episode of this kind was run for.
    pub const fn purpose(self) -> EpisodePurpose {
        match self {
            EpisodeKind::Demo => EpisodePurpose::Demo,
            EpisodeKind::Counterfactual => EpisodePurpose::Counterfactual,
            EpisodeKind::Correction | EpisodeKind::AutonomousSuccess | EpisodeKind::AutonomousFailure => {
                EpisodePurpose::Collection
            }
            EpisodeKind::Evaluation => EpisodePurpose::Evaluation,
        }
    }
}

/// Whether a frame controlled by `source` in an episode with outcome `episode_success` belongs to
/// D_h: human frames of successful episodes only.
pub const fn in_d_h(source: FrameSource, episode_success: bool) -> bool {
    episode_success && matches!(source, FrameSource::Human)
}

/// The D_h membership of each frame of an episode (see [`in_d_h`]).
pub fn d_h_mask(sources: &[FrameSource], episode_success: bool) -> Vec<bool> {
    sources.iter().map(|&s| in_d_h(s, episode_success)).collect()
}

/// The sparse per-frame rewards of an episode of `frames` frames: 1 at the last frame of a
/// success (the frame that completes the task), 0 everywhere else. A success is also the
/// episode's terminal (`terminated = success` in [`crate::targets::chunk_rewards`]); a failure
/// ends by truncation and bootstraps.
pub fn sparse_rewards(frames: usize, success: bool) -> Vec<f64> {
    let mut rewards = vec![0.0; frames];
    if success && let Some(last) = rewards.last_mut() {
        *last = 1.0;
    }
    rewards
}

#[cfg(test)]
mod tests {
    use super::*;
    use EpisodeKind as K;
    use EpisodePurpose as P;
    use FrameSource::{Human as H, Policy as A};

    use crate::error::invalid_input_field as field;

    #[test]
    fn classify_rules() {
        assert_eq!(K::classify(P::Demo, true, 5, 5).unwrap(), K::Demo);
        assert_eq!(K::classify(P::Demo, false, 5, 5).unwrap(), K::Demo);
        assert_eq!(K::classify(P::Counterfactual, true, 3, 3).unwrap(), K::Counterfactual);
        assert_eq!(K::classify(P::Collection, true, 1, 9).unwrap(), K::Correction);
        assert_eq!(K::classify(P::Collection, false, 9, 9).unwrap(), K::Correction);
        assert_eq!(K::classify(P::Collection, true, 0, 9).unwrap(), K::AutonomousSuccess);
        assert_eq!(K::classify(P::Collection, false, 0, 9).unwrap(), K::AutonomousFailure);
        assert_eq!(K::classify(P::Evaluation, true, 0, 9).unwrap(), K::Evaluation);
        assert_eq!(K::classify(P::Evaluation, false, 0, 9).unwrap(), K::Evaluation);
    }

    #[test]
    fn classify_errors() {
        assert_eq!(field(K::classify(P::Demo, true, 4, 5)), "human_frames");
        assert_eq!(field(K::classify(P::Counterfactual, false, 0, 5)), "human_frames");
        assert_eq!(field(K::classify(P::Evaluation, true, 1, 5)), "human_frames");
        assert_eq!(field(K::classify(P::Collection, true, 6, 5)), "human_frames");
        assert_eq!(field(K::classify(P::Collection, true, 0, 0)), "total_frames");
        assert_eq!(field(K::classify_sources(P::Demo, true, &[H, H, A, A])), "sources[2]");
        assert_eq!(field(K::classify_sources(P::Evaluation, true, &[A, H])), "sources[1]");
        assert_eq!(field(K::classify_sources(P::Collection, true, &[])), "sources");
    }

    #[test]
    fn classify_sources_matches_counts() {
        assert_eq!(K::classify_sources(P::Collection, true, &[A, A, H, H]).unwrap(), K::Correction);
        assert_eq!(K::classify_sources(P::Collection, false, &[A, A]).unwrap(), K::AutonomousFailure);
        assert_eq!(K::classify_sources(P::Demo, false, &[H]).unwrap(), K::Demo);
        for kind in K::ALL {
            assert!(matches!(kind.purpose(), P::Demo | P::Counterfactual | P::Collection | P::Evaluation));
        }
        assert_eq!(K::Correction.purpose(), P::Collection);
    }

    #[test]
    fn d_h_membership() {
        // Successful correction: only its human segment.
        assert_eq!(d_h_mask(&[A, A, H, H], true), [false, false, true, true]);
        // Failed correction and failed demo: nothing.
        assert_eq!(d_h_mask(&[A, H], false), [false, false]);
        assert_eq!(d_h_mask(&[H, H], false), [false, false]);
        // Successful demo: everything; autonomous success / evaluation: nothing.
        assert_eq!(d_h_mask(&[H, H], true), [true, true]);
        assert_eq!(d_h_mask(&[A, A], true), [false, false]);
        assert!(d_h_mask(&[], true).is_empty());
        assert!(in_d_h(H, true) && !in_d_h(H, false) && !in_d_h(A, true) && !in_d_h(A, false));
    }

    #[test]
    fn rewards_are_sparse() {
        assert_eq!(sparse_rewards(4, true), [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(sparse_rewards(3, false), [0.0; 3]);
        assert_eq!(sparse_rewards(1, true), [1.0]);
        assert!(sparse_rewards(0, true).is_empty());
    }

    #[test]
    fn names_round_trip() {
        for &s in FrameSource::ALL {
            assert_eq!(FrameSource::parse(s.as_str()).unwrap(), s);
            assert_eq!(alloc::format!("{s}").parse::<FrameSource>().unwrap(), s);
        }
        for &p in EpisodePurpose::ALL {
            assert_eq!(EpisodePurpose::parse(p.as_str()).unwrap(), p);
        }
        for &k in EpisodeKind::ALL {
            assert_eq!(EpisodeKind::parse(k.as_str()).unwrap(), k);
        }
        assert_eq!(EpisodeKind::ALL.len(), 6);
        assert_eq!(EpisodeKind::AutonomousFailure.as_str(), "autonomous_failure");
        assert_eq!(field(FrameSource::parse("Human")), "source");
        assert_eq!(field(EpisodePurpose::parse("")), "purpose");
        assert_eq!(field("correction ".parse::<EpisodeKind>()), "kind");
        let e = EpisodeKind::parse("x").unwrap_err();
        assert!(e.reason().contains("autonomous_success"), "{}", e.reason());
    }
}
