//! The simulated operator's judgement: HG-DAgger gating (when to take over from the policy, when
//! to hand back) and the counterfactual rule of Sec. 3.1. Its hands are the [`crate::expert`].
//!
//! - **Take over** (collection episodes, policy in control) when the policy went off track: no
//!   stage progress within [`GateConfig::stall_steps`] control steps, the nut dropped (the grasp
//!   stage lost), or a large deviation from the safe region (end effector outside
//!   [`GateConfig::safe_box`], or the nut pushed more than [`GateConfig::push_limit`] from where
//!   it was placed before it was ever grasped).
//! - **Hand back** once on track: a stage beyond the one held at the takeover is reached and
//!   held (or, for a deviation, the end effector is back in the safe region with the stages
//!   held, up to [`GateConfig::deviation_hand_backs`] times an episode), after at least
//!   [`GateConfig::min_operator_steps`].
//! - **Counterfactual** after a big mistake: the operator keeps control and completes the task
//!   (the correction), then asks for a counterfactual demonstration from the same initial state.
//!   What counts as big is [`GateConfig::counterfactual`]: [`CounterfactualRule::EarliestStage`]
//!   (the floating hand's operator: a takeover before the first grasp, or a drop) or
//!   [`CounterfactualRule::BigMistake`] (the paper's, Sec. 3.1, the Panda's operator: only the
//!   nut dropped or lost after the grasp; a stall or a misalignment gets a correction only).
//! - **Reaction** ([`GateConfig::reaction_steps`]): the operator takes over a seeded number of
//!   control steps after the trouble began, the policy acting meanwhile (none for the floating
//!   hand's operator).

use mulligan_core::rng::SplitMix64;
use mulligan_robot::FrameSource;

use crate::scene::Arm;
use crate::sim::WorldState;

/// What makes a takeover's mistake big enough for a counterfactual demonstration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CounterfactualRule {
    /// A takeover before the first grasp (of any kind), or a drop.
    EarliestStage,
    /// The nut dropped, or lost (pushed off its place) after the grasp; never a stall or a
    /// deviation before the grasp.
    BigMistake,
}

/// The operator's thresholds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GateConfig {
    /// Control steps without stage progress before the operator takes over (120 = 6 s at 20 Hz).
    pub stall_steps: u64,
    /// The end effector's safe region: `[x_lo, x_hi, y_lo, y_hi, z_hi]` in the table frame (m).
    pub safe_box: [f64; 5],
    /// How far the nut may be pushed from its placed position before it was grasped (m).
    pub push_limit: f64,
    /// Fewest operator steps in an intervention.
    pub min_operator_steps: u64,
    /// When a counterfactual demonstration is due.
    pub counterfactual: CounterfactualRule,
    /// The operator's reaction time: control steps between the trouble and the takeover, drawn
    /// uniformly from `[lo, hi]` for each takeover (`[0, 0]`: at once).
    pub reaction_steps: [u64; 2],
    /// How far off the operator's corrections are: each step's translation gets seeded Gaussian
    /// noise of this standard deviation (m; 0: the expert's exact actions).
    pub correction_noise: f64,
    /// How many deviations in an episode the operator hands back from once the end effector is
    /// back in the safe region; after more, it keeps control until the next stage, as an
    /// operator stops trusting a policy that keeps leaving (`u64::MAX`: always hands back).
    pub deviation_hand_backs: u64,
}

impl Default for GateConfig {
    fn default() -> Self {
        GateConfig {
            stall_steps: 120,
            safe_box: [-0.35, 0.38, -0.38, 0.38, 0.32],
            push_limit: 0.04,
            min_operator_steps: 6,
            counterfactual: CounterfactualRule::EarliestStage,
            reaction_steps: [0, 0],
            correction_noise: 0.0,
            deviation_hand_backs: u64::MAX,
        }
    }
}

impl GateConfig {
    /// The operator of `arm`'s scenes: the floating hand keeps the one its committed studies ran
    /// with ([`GateConfig::default`]); the Panda's is the paper's: counterfactuals only after a
    /// big mistake, a reaction time of 0.15–0.5 s (3–10 steps), corrections 2 mm off per step,
    /// and after a second deviation in an episode the operator finishes the stage itself.
    pub fn for_arm(arm: Arm) -> Self {
        match arm {
            Arm::Floating => GateConfig::default(),
            Arm::Panda => GateConfig {
                counterfactual: CounterfactualRule::BigMistake,
                reaction_steps: [3, 10],
                correction_noise: 0.002,
                deviation_hand_backs: 1,
                ..GateConfig::default()
            },
        }
    }
}

/// Why the operator took over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Takeover {
    /// No stage progress in time.
    Stalled,
    /// The nut was dropped.
    Dropped,
    /// The end effector or the nut left the safe region.
    Deviated,
}

/// What the gate decided before a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Nothing changes.
    Keep,
    /// The operator takes over now.
    TakeOver(Takeover),
    /// The operator hands back to the policy now.
    HandBack,
}

/// The gate's state through one collection episode.
#[derive(Clone, Debug)]
pub struct Gate {
    config: GateConfig,
    controller: FrameSource,
    /// Steps since the last stage progress (or since the policy got control back).
    since_progress: u64,
    best_progress: u32,
    takeover_progress: u32,
    takeover: Option<Takeover>,
    operator_steps: u64,
    ever_grasped: bool,
    counterfactual: bool,
    nut_start: [f64; 2],
    rng: SplitMix64,
    /// The trouble seen, and the steps left before the operator reacts to it.
    pending: Option<(Takeover, u64)>,
    /// Takeovers for a deviation so far.
    deviations: u64,
}

impl Gate {
    /// A gate for an episode whose nut starts at `nut_start`; the policy starts in control;
    /// reaction times are drawn from `seed`.
    pub fn new(config: GateConfig, nut_start: [f64; 2], seed: u64) -> Self {
        Gate {
            config,
            controller: FrameSource::Policy,
            since_progress: 0,
            best_progress: 0,
            takeover_progress: 0,
            takeover: None,
            operator_steps: 0,
            ever_grasped: false,
            counterfactual: false,
            nut_start,
            rng: SplitMix64::new(seed),
            pending: None,
            deviations: 0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &GateConfig {
        &self.config
    }

    /// `action` as the operator's hands give it in a correction: the translation off by
    /// [`GateConfig::correction_noise`] (seeded Gaussian per axis; unchanged when it is 0).
    pub fn imperfect(&mut self, mut action: mulligan_robot::Action) -> mulligan_robot::Action {
        let sigma = self.config.correction_noise;
        if sigma > 0.0 {
            for d in &mut action.delta_pos {
                let limit = mulligan_robot::MAX_DELTA_POS;
                *d = (*d + sigma * gaussian(&mut self.rng)).clamp(-limit, limit);
            }
        }
        action
    }

    /// Who is in control.
    pub fn controller(&self) -> FrameSource {
        self.controller
    }

    /// Whether a counterfactual demonstration is due after this episode.
    pub fn counterfactual_due(&self) -> bool {
        self.counterfactual
    }

    /// Why the current (or last) intervention began.
    pub fn takeover(&self) -> Option<Takeover> {
        self.takeover
    }

    /// Decides before a step, from the state, the stages held (`progress`: leading stages held)
    /// and whether the last step lost the grasp.
    pub fn decide(&mut self, w: &WorldState, progress: u32, dropped: bool) -> Decision {
        self.ever_grasped |= progress > 0;
        if progress > self.best_progress {
            self.best_progress = progress;
            self.since_progress = 0;
        }
        match self.controller {
            FrameSource::Policy => {
                self.since_progress += 1;
                let [x0, x1, y0, y1, z1] = self.config.safe_box;
                let [x, y, z] = w.ee_pos;
                let pushed = !self.ever_grasped
                    && (w.nut_pos[0] - self.nut_start[0]).hypot(w.nut_pos[1] - self.nut_start[1])
                        > self.config.push_limit;
                let lost = self.ever_grasped
                    && !w.pinched
                    && !w.on_peg()
                    && (w.nut_pos[0] - w.peg_xy[0]).hypot(w.nut_pos[1] - w.peg_xy[1]) > self.config.push_limit;
                let seen = if dropped {
                    Some(Takeover::Dropped)
                } else if !(x0..=x1).contains(&x) || !(y0..=y1).contains(&y) || z > z1 || pushed {
                    Some(Takeover::Deviated)
                } else if self.since_progress > self.config.stall_steps {
                    Some(Takeover::Stalled)
                } else {
                    None
                };
                // The operator reacts a while after the trouble began (the policy still acting).
                let reason = match (self.pending, seen) {
                    (Some((reason, 0)), _) => Some(reason),
                    (Some((reason, left)), _) => {
                        self.pending = Some((reason, left - 1));
                        None
                    }
                    (None, Some(reason)) => {
                        let [lo, hi] = self.config.reaction_steps;
                        let delay = if hi > lo { lo + self.rng.below(hi - lo + 1) } else { lo };
                        if delay == 0 {
                            Some(reason)
                        } else {
                            self.pending = Some((reason, delay - 1));
                            None
                        }
                    }
                    (None, None) => None,
                };
                let Some(reason) = reason else { return Decision::Keep };
                self.pending = None;
                self.controller = FrameSource::Human;
                self.takeover = Some(reason);
                self.takeover_progress = progress;
                self.operator_steps = 0;
                self.deviations += u64::from(reason == Takeover::Deviated);
                self.counterfactual |= match self.config.counterfactual {
                    // Failure at the earliest stage, or a drop.
                    CounterfactualRule::EarliestStage => reason == Takeover::Dropped || !self.ever_grasped,
                    // Sec. 3.1: only a big mistake, the nut dropped or lost after the grasp.
                    CounterfactualRule::BigMistake => reason == Takeover::Dropped || lost,
                };
                Decision::TakeOver(reason)
            }
            FrameSource::Human => {
                self.operator_steps += 1;
                if self.counterfactual || self.operator_steps < self.config.min_operator_steps {
                    return Decision::Keep;
                }
                let [x0, x1, y0, y1, z1] = self.config.safe_box;
                let [x, y, z] = w.ee_pos;
                let inside =
                    (x0 + 0.03..=x1 - 0.03).contains(&x) && (y0 + 0.03..=y1 - 0.03).contains(&y) && z < z1 - 0.03;
                let trusted = self.deviations <= self.config.deviation_hand_backs;
                let on_track = match self.takeover {
                    Some(Takeover::Deviated) if trusted => inside && progress >= self.takeover_progress,
                    _ => progress > self.takeover_progress && inside,
                };
                if on_track {
                    self.controller = FrameSource::Policy;
                    self.since_progress = 0;
                    Decision::HandBack
                } else {
                    Decision::Keep
                }
            }
        }
    }
}

/// A standard normal draw (Box–Muller).
fn gaussian(rng: &mut SplitMix64) -> f64 {
    let u = 1.0 - rng.next_f64();
    let v = rng.next_f64();
    (-2.0 * u.ln()).sqrt() * (2.0 * core::f64::consts::PI * v).cos()
}
