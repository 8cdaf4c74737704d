//! Training sets: episodes of D_all with the per-frame D_h mask, read from the campaign store
//! (`mulligan_store::dataset::d_all`) or built directly (tests, synthetic tasks).
//!
//! - Actor samples (BC on D_h): one per D_h frame t, the observation at t and the chunk of H
//!   actions t..t+H taken from the same contiguous run of D_h frames; past the end of the run the
//!   last action of the run is repeated (Diffusion Policy's padding).
//! - Critic samples (D_all): one per frame t, the observation at t and the h executed actions
//!   t..t+h of the same episode, padded with the episode's last action. Their λ-return targets
//!   are computed by [`crate::train`] from the episode's rewards (see there).
//!
//! For networks that see (model contract 2), a set may also hold camera images: per camera, the
//! frame each step saw (the camera's latest at or before the step's observation, as the runner
//! shows the policy and `mulligan export lerobot` writes the video), fitted to the camera's input
//! size by its rule (`mulligan_payload::resample`), channel first. Samples name their frame, so
//! images are kept once however many samples use them. And its observation may be narrowed to
//! named values of the robot's layout (`mulligan.obs_layout`).

use mulligan_payload::pixels::Rgb8;
use mulligan_store::Store;

use crate::contract::CameraInput;

/// The most image bytes a training set holds (they are kept in memory, once per frame).
pub const MAX_IMAGE_BYTES: u64 = 8 << 30;

/// An error naming `cameras` if `frames` frames of `cameras` would hold more than
/// [`MAX_IMAGE_BYTES`].
fn check_image_bytes(frames: usize, cameras: &[CameraInput]) -> Result<(), DataError> {
    let per_frame: u64 = cameras.iter().map(|c| 3 * u64::from(c.width) * u64::from(c.height)).sum();
    let bytes = frames as u64 * per_frame;
    if bytes > MAX_IMAGE_BYTES {
        return Err(invalid(
            "cameras",
            format!(
                "{frames} frames would hold {:.1} GiB of images, more than the {} GiB kept in memory: give the cameras smaller sizes",
                bytes as f64 / f64::from(1u32 << 30),
                MAX_IMAGE_BYTES >> 30
            ),
        ));
    }
    Ok(())
}

/// One training episode of a recording's `frames` (not empty), every frame's observation and
/// action sizes checked against `dims` (the first frame's, set if `None`).
fn episode_of(
    frames: &[mulligan_store::dataset::Frame],
    dims: &mut Option<(usize, usize)>,
) -> Result<Episode, DataError> {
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
    Ok(e)
}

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
    /// The observation's names, if it was narrowed to them.
    obs_layout: Option<Vec<String>>,
    /// The cameras the images are of.
    cameras: Vec<CameraInput>,
    /// Per camera: every frame's image `[3, height, width]`, in episode then frame order.
    images: Vec<Vec<u8>>,
}

/// Paired observations and action chunks, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Samples {
    /// `[M, obs_dim]`.
    pub obs: Vec<f32>,
    /// `[M, len, act_dim]`.
    pub actions: Vec<f32>,
    /// `[M]`: each sample's frame (its index in episode then frame order), whose images it sees.
    pub frames: Vec<usize>,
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
        Ok(Self { obs_dim, act_dim, episodes, obs_layout: None, cameras: Vec::new(), images: Vec::new() })
    }

    /// The same set with camera images: `images[k]` holds camera `cameras[k]`'s image of every
    /// frame (`[3, height, width]` each, in episode then frame order).
    pub fn with_images(mut self, cameras: Vec<CameraInput>, images: Vec<Vec<u8>>) -> Result<Self, DataError> {
        if images.len() != cameras.len() {
            return Err(invalid("images", format!("{} image sets for {} cameras", images.len(), cameras.len())));
        }
        for (c, im) in cameras.iter().zip(&images) {
            let want = self.frames() * 3 * c.width as usize * c.height as usize;
            if c.width == 0 || c.height == 0 {
                return Err(invalid(format!("cameras.{}", c.name), "has no pixels"));
            }
            if im.len() != want {
                return Err(invalid(format!("images.{}", c.name), format!("has {} bytes, expected {want}", im.len())));
            }
        }
        self.cameras = cameras;
        self.images = images;
        Ok(self)
    }

    /// The same set with only the observation values `names` of the robot's observation
    /// `layout` (its names, in order), in the order of `names`.
    pub fn select_observation(mut self, layout: &[String], names: &[String]) -> Result<Self, DataError> {
        if layout.len() != self.obs_dim {
            return Err(invalid(
                "observation layout",
                format!("names {} values, the observations have {}", layout.len(), self.obs_dim),
            ));
        }
        if names.is_empty() {
            return Err(invalid("obs", "names no observation value"));
        }
        let mut pick = Vec::with_capacity(names.len());
        for (i, n) in names.iter().enumerate() {
            if names[..i].contains(n) {
                return Err(invalid(format!("obs[{i}]"), format!("`{n}` is named twice")));
            }
            let Some(j) = layout.iter().position(|l| l == n) else {
                return Err(invalid(
                    format!("obs[{i}]"),
                    format!("`{n}` is not in the robot's observation ({})", layout.join(", ")),
                ));
            };
            pick.push(j);
        }
        let o = self.obs_dim;
        for e in &mut self.episodes {
            e.obs = e.obs.chunks_exact(o).flat_map(|row| pick.iter().map(move |&j| row[j])).collect();
        }
        self.obs_dim = pick.len();
        self.obs_layout = Some(names.to_vec());
        Ok(self)
    }

    /// The observation's names, if [`Self::select_observation`] narrowed it.
    pub fn obs_layout(&self) -> Option<&[String]> {
        self.obs_layout.as_deref()
    }

    /// The cameras the set has images of.
    pub fn cameras(&self) -> &[CameraInput] {
        &self.cameras
    }

    /// Camera `k`'s images of `frames`, `[frames.len(), 3, height, width]` as f32 0..=255.
    pub fn images_of(&self, k: usize, frames: &[usize]) -> Vec<f32> {
        let c = &self.cameras[k];
        let n = 3 * c.width as usize * c.height as usize;
        let mut out = Vec::with_capacity(frames.len() * n);
        for &f in frames {
            out.extend(self.images[k][f * n..(f + 1) * n].iter().map(|&v| f32::from(v)));
        }
        out
    }

    /// D_all of a campaign store, grouped by episode (finished episodes only).
    pub fn from_store(store: &Store) -> Result<Self, DataError> {
        let episodes = store.episodes().map_err(mulligan_store::dataset::DatasetError::from)?;
        Self::from_episodes(store, &episodes)
    }

    /// The frames of `episodes` (finished ones; others contribute nothing), grouped by episode:
    /// a campaign trains each arm on its own episodes and the shared demonstrations.
    pub fn from_episodes(store: &Store, episodes: &[mulligan_store::store::Episode]) -> Result<Self, DataError> {
        Self::from_episodes_seeing(store, episodes, &[], None)
    }

    /// The frames of `episodes` as [`Self::from_episodes`], with each camera of `cameras`' image
    /// of every frame (see the module docs) and, if `obs` names values, only those of the
    /// observation (by the names the recordings' headers give its layout).
    pub fn from_episodes_seeing(
        store: &Store,
        episodes: &[mulligan_store::store::Episode],
        cameras: &[CameraInput],
        obs: Option<&[String]>,
    ) -> Result<Self, DataError> {
        let mut out: Vec<Episode> = Vec::new();
        let mut dims: Option<(usize, usize)> = None;
        let mut images: Vec<Vec<u8>> = cameras.iter().map(|_| Vec::new()).collect();
        let mut layout: Option<(i64, Vec<String>)> = None;
        let mut total = 0;
        // Each recording is read, checked and parsed once for its frames, its header's names and
        // its cameras' frames.
        for ep in episodes {
            let (Some(rec), Some(fin)) = (mulligan_store::dataset::recording(store, ep)?, &ep.finished) else {
                continue;
            };
            let frames = rec.frames(&fin.outcome)?;
            if frames.is_empty() {
                continue;
            }
            out.push(episode_of(&frames, &mut dims)?);
            total += frames.len();
            check_image_bytes(total, cameras)?;
            let at = |what: &str| format!("episode {} {what}", ep.id.0);
            if obs.is_some() {
                let names = rec.observation_layout()?;
                match &layout {
                    None => layout = Some((ep.id.0, names)),
                    Some((first, l)) if *l != names => {
                        return Err(invalid(
                            at("observation layout"),
                            format!("is [{}], episode {first}'s [{}]", names.join(", "), l.join(", ")),
                        ));
                    }
                    Some(_) => {}
                }
            }
            if cameras.is_empty() {
                continue;
            }
            let mut seen_by_camera = rec.camera_frames(&frames)?;
            for (c, out) in cameras.iter().zip(&mut images) {
                let field = || at(&format!("camera {}", c.name));
                let Some(seen) = seen_by_camera.remove(c.name.as_str()) else {
                    return Err(invalid(field(), "has no frames in the recording, and the models take it"));
                };
                let mut last: Option<(usize, Vec<u8>)> = None;
                for &i in &seen.seen {
                    if last.as_ref().is_none_or(|(j, _)| *j != i) {
                        let (compressed, data) = seen.frames[i];
                        let fitted = Rgb8::from_cdr(compressed, data)
                            .and_then(|px| px.fit(c.fit, c.width, c.height))
                            .map_err(|e| invalid(field(), e.to_string()))?;
                        last = Some((i, fitted.to_chw()));
                    }
                    if let Some((_, chw)) = &last {
                        out.extend_from_slice(chw);
                    }
                }
            }
        }
        if out.is_empty() {
            return Err(invalid("store", "has no finished episode frames"));
        }
        let (od, ad) = dims.unwrap_or((0, 0));
        let mut set = Self::new(od, ad, out)?;
        if let (Some(names), Some((_, layout))) = (obs, layout) {
            set = set.select_observation(&layout, names)?;
        }
        if cameras.is_empty() { Ok(set) } else { set.with_images(cameras.to_vec(), images) }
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
        let mut base = 0;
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
                    s.frames.push(base + start);
                    for k in 0..horizon {
                        let idx = (start + k).min(end - 1);
                        s.actions.extend_from_slice(&e.actions[idx * a..(idx + 1) * a]);
                    }
                    s.len += 1;
                }
                t = end;
            }
            base += t_len;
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
                s.frames.push(s.len);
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
    fn named_observation_values_and_images_are_checked_and_samples_name_their_frames() {
        let two = |t: usize| Episode {
            obs: (0..2 * t).map(|i| i as f32).collect(),
            actions: vec![0.0; t],
            rewards: vec![0.0; t],
            terminated: false,
            in_d_h: vec![true; t],
        };
        let set = TrainingSet::new(2, 1, vec![two(2), two(3)]).unwrap();
        let layout = ["a".to_string(), "b".to_string()];
        let picked = set.clone().select_observation(&layout, &["b".into()]).unwrap();
        assert_eq!((picked.obs_dim(), picked.episodes()[1].obs.clone()), (1, vec![1.0, 3.0, 5.0]));
        let field = |e: DataError| match e {
            DataError::Invalid { field, .. } => field,
            other => panic!("{other}"),
        };
        assert_eq!(field(set.clone().select_observation(&layout, &["b".into(), "c".into()]).unwrap_err()), "obs[1]");
        assert_eq!(field(set.clone().select_observation(&layout, &["a".into(), "a".into()]).unwrap_err()), "obs[1]");
        assert_eq!(
            field(set.clone().select_observation(&layout[..1], &["a".into()]).unwrap_err()),
            "observation layout"
        );
        let cam =
            CameraInput { name: "wrist".into(), width: 2, height: 1, fit: mulligan_payload::resample::Fit::Exact };
        let bytes: Vec<u8> = (0..5 * 6).map(|i| i as u8).collect();
        let seeing = set.clone().with_images(vec![cam.clone()], vec![bytes.clone()]).unwrap();
        // The second episode's first frame is frame 2: its image is bytes 12..18.
        assert_eq!(seeing.critic_samples(1).frames, [0, 1, 2, 3, 4]);
        assert_eq!(seeing.bc_samples(2).frames, [0, 1, 2, 3, 4]);
        assert_eq!(seeing.images_of(0, &[2]), (12..18).map(|v| v as f32).collect::<Vec<_>>());
        assert_eq!(field(set.with_images(vec![cam.clone()], vec![bytes[1..].to_vec()]).unwrap_err()), "images.wrist");
        // Images are held in memory: a set too large for it is refused before it is read.
        let big = CameraInput { width: 256, height: 256, ..cam };
        assert!(check_image_bytes(1000, std::slice::from_ref(&big)).is_ok());
        assert_eq!(field(check_image_bytes(100_000, &[big]).unwrap_err()), "cameras");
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
