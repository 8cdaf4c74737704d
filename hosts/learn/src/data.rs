//! Training sets: episodes of D_all with the per-frame D_h mask, read from the campaign store
//! (`mulligan_store::dataset::d_all`) or built directly (tests, synthetic tasks).
//!
//! - Actor samples (BC on D_h): one per D_h frame t, the observation at t and the chunk of H
//!   actions t..t+H taken from the same contiguous run of D_h frames; past the end of the run the
//!   last action of the run is repeated (Diffusion Policy's padding).
//! - Critic samples (D_all): one per frame t, the observation at t and the h executed actions
//!   t..t+h of the same episode, padded with the episode's last action. Their λ-return targets
//!   are computed by [`crate::train`] from the episode's rewards (see there).

use mulligan_store::Store;

/// Errors building a training set.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// Reading the store failed.
    #[error(transparent)]
    Dataset(#[from] mulligan_store::dataset::DatasetError),
    /// A bad value, named by `field` (e.g. `episodes[3].obs[17]`).
    #[error("training set: `{field}`: {problem}")]
    Invalid {
        /// The field.
        field: String,
        /// What is wrong.
        problem: String,
    },
}

fn invalid(field: impl Into<String>, problem: impl Into<String>) -> DataError {
    DataError::Invalid { field: field.into(), problem: problem.into() }
}

/// One episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Observations, `[T, obs_dim]` row-major.
    pub obs: Vec<f32>,
    /// Executed actions, `[T, act_dim]`.
    pub actions: Vec<f32>,
    /// Per-frame rewards.
    pub rewards: Vec<f64>,
    /// The episode ended in a true terminal (success); otherwise it was truncated.
    pub terminated: bool,
    /// Per-frame D_h membership.
    pub in_d_h: Vec<bool>,
}

/// A validated set of episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingSet {
    obs_dim: usize,
    act_dim: usize,
    episodes: Vec<Episode>,
}

/// Paired observations and action chunks, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Samples {
    /// `[M, obs_dim]`.
    pub obs: Vec<f32>,
    /// `[M, len, act_dim]`.
    pub actions: Vec<f32>,
    /// M.
    pub len: usize,
}

impl TrainingSet {
    /// Validates `episodes` (lengths, finite values, at least one frame each).
    pub fn new(obs_dim: usize, act_dim: usize, episodes: Vec<Episode>) -> Result<Self, DataError> {
        if obs_dim == 0 {
            return Err(invalid("obs_dim", "must be at least 1"));
        }
        if act_dim == 0 {
            return Err(invalid("act_dim", "must be at least 1"));
        }
        for (i, e) in episodes.iter().enumerate() {
            let t = e.rewards.len();
            if t == 0 {
                return Err(invalid(format!("episodes[{i}].rewards"), "episode has no frames"));
            }
            for (name, len, want) in [
                ("obs", e.obs.len(), t * obs_dim),
                ("actions", e.actions.len(), t * act_dim),
                ("in_d_h", e.in_d_h.len(), t),
            ] {
                if len != want {
                    return Err(invalid(format!("episodes[{i}].{name}"), format!("has {len} values, expected {want}")));
                }
            }
            if let Some(j) = e.obs.iter().position(|v| !v.is_finite()) {
                return Err(invalid(format!("episodes[{i}].obs[{j}]"), format!("must be finite, got {}", e.obs[j])));
            }
            if let Some(j) = e.actions.iter().position(|v| !v.is_finite()) {
                return Err(invalid(
                    format!("episodes[{i}].actions[{j}]"),
                    format!("must be finite, got {}", e.actions[j]),
                ));
            }
            if let Some(j) = e.rewards.iter().position(|v| !v.is_finite()) {
                return Err(invalid(
                    format!("episodes[{i}].rewards[{j}]"),
                    format!("must be finite, got {}", e.rewards[j]),
                ));
            }
        }
        Ok(Self { obs_dim, act_dim, episodes })
    }

    /// D_all of a campaign store, grouped by episode (finished episodes only).
    pub fn from_store(store: &Store) -> Result<Self, DataError> {
        let episodes = store.episodes().map_err(mulligan_store::dataset::DatasetError::from)?;
        Self::from_episodes(store, &episodes)
    }

    /// The frames of `episodes` (finished ones; others contribute nothing), grouped by episode:
    /// a campaign trains each arm on its own episodes and the shared demonstrations.
    pub fn from_episodes(store: &Store, episodes: &[mulligan_store::store::Episode]) -> Result<Self, DataError> {
        let mut out: Vec<Episode> = Vec::new();
        let mut dims: Option<(usize, usize)> = None;
        for ep in episodes {
            let frames = mulligan_store::dataset::episode_frames(store, ep)?;
            if frames.is_empty() {
                continue;
            }
            let mut e = Episode { obs: vec![], actions: vec![], rewards: vec![], terminated: false, in_d_h: vec![] };
            for f in frames {
                let (od, ad) = *dims.get_or_insert((f.observation.len(), f.action.len()));
                let at = || format!("episode {} step {}", f.episode.0, f.step);
                if f.observation.len() != od {
                    return Err(invalid(
                        format!("{}: observation", at()),
                        format!("has {} values, earlier frames {od}", f.observation.len()),
                    ));
                }
                if f.action.len() != ad {
                    return Err(invalid(
                        format!("{}: action", at()),
                        format!("has {} values, earlier frames {ad}", f.action.len()),
                    ));
                }
                e.obs.extend(f.observation.iter().map(|&v| v as f32));
                e.actions.extend(f.action.iter().map(|&v| v as f32));
                e.rewards.push(f.reward);
                e.in_d_h.push(f.in_d_h);
                e.terminated = f.terminated;
            }
            out.push(e);
        }
        let (od, ad) = dims.unwrap_or((0, 0));
        if out.is_empty() {
            return Err(invalid("store", "has no finished episode frames"));
        }
        Self::new(od, ad, out)
    }

    /// The same set with the actor's frames chosen per episode instead of D_h: every frame of
    /// the episodes `keep` accepts, none of the others (self-imitation keeps every episode,
    /// filtered BC the successful ones, `Episode::terminated`). The critic's data is unchanged.
    pub fn imitate_whole_episodes(mut self, keep: impl Fn(&Episode) -> bool) -> Self {
        for e in &mut self.episodes {
            let k = keep(e);
            e.in_d_h.iter_mut().for_each(|b| *b = k);
        }
        self
    }

    /// Observation size.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action size.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The episodes.
    pub fn episodes(&self) -> &[Episode] {
        &self.episodes
    }

    /// Frames of D_all.
    pub fn frames(&self) -> usize {
        self.episodes.iter().map(|e| e.rewards.len()).sum()
    }

    /// Frames of D_h.
    pub fn d_h_frames(&self) -> usize {
        self.episodes.iter().map(|e| e.in_d_h.iter().filter(|&&b| b).count()).sum()
    }

    /// The actor's BC samples: every D_h frame with its H-action chunk (see the module docs).
    pub fn bc_samples(&self, horizon: usize) -> Samples {
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut s = Samples::default();
        for e in &self.episodes {
            let t_len = e.rewards.len();
            let mut t = 0;
            while t < t_len {
                if !e.in_d_h[t] {
                    t += 1;
                    continue;
                }
                let mut end = t;
                while end < t_len && e.in_d_h[end] {
                    end += 1;
                }
                for start in t..end {
                    s.obs.extend_from_slice(&e.obs[start * o..(start + 1) * o]);
                    for k in 0..horizon {
                        let idx = (start + k).min(end - 1);
                        s.actions.extend_from_slice(&e.actions[idx * a..(idx + 1) * a]);
                    }
                    s.len += 1;
                }
                t = end;
            }
        }
        s
    }

    /// The critic's samples: every frame with its h executed actions (padded at the episode's
    /// end), in episode then frame order (the order of the targets of [`crate::train`]).
    pub fn critic_samples(&self, exec_horizon: usize) -> Samples {
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut s = Samples::default();
        for e in &self.episodes {
            let t_len = e.rewards.len();
            for t in 0..t_len {
                s.obs.extend_from_slice(&e.obs[t * o..(t + 1) * o]);
                for k in 0..exec_horizon {
                    let idx = (t + k).min(t_len - 1);
                    s.actions.extend_from_slice(&e.actions[idx * a..(idx + 1) * a]);
                }
                s.len += 1;
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(t: usize, d_h: &[bool]) -> Episode {
        Episode {
            obs: (0..t).map(|i| i as f32).collect(),
            actions: (0..t).map(|i| 10.0 + i as f32).collect(),
            rewards: vec![0.0; t],
            terminated: false,
            in_d_h: d_h.to_vec(),
        }
    }

    #[test]
    fn chunks_pad_within_runs() {
        let set = TrainingSet::new(1, 1, vec![ep(5, &[true, true, false, true, true])]).unwrap();
        let s = set.bc_samples(3);
        assert_eq!(s.len, 4);
        assert_eq!(s.obs, [0.0, 1.0, 3.0, 4.0]);
        assert_eq!(s.actions, [10.0, 11.0, 11.0, 11.0, 11.0, 11.0, 13.0, 14.0, 14.0, 14.0, 14.0, 14.0]);
        let c = set.critic_samples(2);
        assert_eq!(c.len, 5);
        assert_eq!(&c.actions[6..], [13.0, 14.0, 14.0, 14.0]);
    }

    #[test]
    fn whole_episodes_replace_d_h_for_the_actor_only() {
        let mut won = ep(3, &[false, true, true]);
        won.terminated = true;
        let set = TrainingSet::new(1, 1, vec![won, ep(2, &[false, false])]).unwrap();
        let successes = set.clone().imitate_whole_episodes(|e| e.terminated);
        assert_eq!(successes.d_h_frames(), 3);
        assert_eq!(successes.bc_samples(1).obs, [0.0, 1.0, 2.0]);
        let everything = set.clone().imitate_whole_episodes(|_| true);
        assert_eq!(everything.d_h_frames(), 5);
        assert_eq!(everything.critic_samples(1), set.critic_samples(1));
    }

    #[test]
    fn invalid_fields_are_named() {
        let mut e = ep(3, &[true; 3]);
        e.obs[2] = f32::NAN;
        let err = TrainingSet::new(1, 1, vec![ep(2, &[true; 2]), e]).unwrap_err();
        assert!(err.to_string().contains("episodes[1].obs[2]"), "{err}");
        let err = TrainingSet::new(1, 1, vec![ep(2, &[true; 3])]).unwrap_err();
        assert!(err.to_string().contains("episodes[0].in_d_h"), "{err}");
    }
}
