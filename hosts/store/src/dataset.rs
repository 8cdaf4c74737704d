//! Training sets over a campaign: D_all (every frame of every finished episode) and D_h (the
//! human frames of successful episodes, [`mulligan_core::episode::d_h_mask`]).
//!
//! Frames come from the episodes' MCAP files: one frame per `/mulligan/action` message, paired
//! with the `/mulligan/observation` of the same step. Each file is read once ([`recording`]), its
//! sha256 checked against the store, and its frame counts against the stored outcome. Episodes that are
//! `in_flight` or `aborted` contribute nothing. Relative MCAP paths are resolved against the
//! database's directory.
//!
//! Per frame: source, reward ([`mulligan_core::episode::sparse_rewards`]: 1 at the last frame of
//! a success), `done` (last frame of the episode), `terminated` (`done` and success; a failure
//! ends by truncation), and the current stage (the latest stage entered at or before the step).

use std::cell::OnceCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mulligan_core::episode::{FrameSource, d_h_mask, sparse_rewards};
use serde_json::Value;

use crate::mcap_reader::Message;
use crate::recorder::RecordError;
use crate::store::{Episode, EpisodeId, EpisodeOutcome, EpisodeStatus, Store, StoreError, sha256_hex};

/// Errors reading a training set.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The episode file could not be read or hashed.
    #[error("episode {episode}: {source}")]
    File {
        /// The episode.
        episode: EpisodeId,
        /// The recorder's error.
        source: crate::recorder::RecordError,
    },
    /// The file's sha256 differs from the store's.
    #[error("episode {episode}: {path} has sha256 {found}, the store has {expected}")]
    HashMismatch {
        /// The episode.
        episode: EpisodeId,
        /// The file.
        path: PathBuf,
        /// Stored hash.
        expected: String,
        /// Hash of the file.
        found: String,
    },
    /// The file's content is not a valid episode.
    #[error("episode {episode}: {path}: {what}")]
    Bad {
        /// The episode.
        episode: EpisodeId,
        /// The file.
        path: PathBuf,
        /// What is wrong (names the topic and step).
        what: String,
    },
}

/// The result type of training-set reads.
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;

/// One training frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The episode.
    pub episode: EpisodeId,
    /// The control step.
    pub step: u64,
    /// Who controlled it.
    pub source: FrameSource,
    /// The observation vector.
    pub observation: Vec<f64>,
    /// The executed action.
    pub action: Vec<f64>,
    /// Sparse reward.
    pub reward: f64,
    /// The episode's last frame.
    pub done: bool,
    /// The last frame of a success (a true terminal).
    pub terminated: bool,
    /// The current stage, if one has been entered.
    pub stage: Option<String>,
    /// When the step's observation was logged (nanoseconds since the episode started): what
    /// [`camera_frames`] matches camera frames against.
    pub time: u64,
    /// Whether the frame belongs to D_h.
    pub in_d_h: bool,
}

fn floats(v: &Value) -> Option<Vec<f64>> {
    v.as_array()?.iter().map(|x| x.as_f64().or(x.is_null().then_some(f64::NAN))).collect()
}

/// A finished episode's recording (its MCAP file), read once and checked against the sha256
/// the store holds; its messages are parsed once, on first use, for every question asked of it.
#[derive(Debug)]
pub struct Recording {
    /// The episode.
    pub episode: EpisodeId,
    /// The file (relative paths resolved against the database's directory).
    pub path: PathBuf,
    /// The file's bytes.
    pub bytes: Vec<u8>,
    parsed: OnceCell<std::result::Result<Vec<Message>, String>>,
}

impl Recording {
    /// The recording `bytes` of `episode`, read from `path`.
    pub fn new(episode: EpisodeId, path: PathBuf, bytes: Vec<u8>) -> Self {
        Self { episode, path, bytes, parsed: OnceCell::new() }
    }

    /// Every message, in file order (parsed on first use).
    pub fn messages(&self) -> Result<&[Message]> {
        match self.parsed.get_or_init(|| crate::mcap_reader::messages(&self.bytes)) {
            Ok(m) => Ok(m),
            Err(what) => Err(self.bad(what.clone())),
        }
    }

    /// Its frames, checked against the stored outcome `o` ([`frames_of_recording`]).
    pub fn frames(&self, o: &EpisodeOutcome) -> Result<Vec<Frame>> {
        frames_of_messages(self.messages()?, self.episode, &self.path, o)
    }

    /// Its stage records, in file order ([`stage_records`]).
    pub fn stage_records(&self) -> Result<Vec<StageRecord>> {
        stage_records_of(self.messages()?).map_err(|what| self.bad(what))
    }

    /// How many messages it holds on each topic (every channel's, zero included).
    pub fn topic_counts(&self) -> Result<BTreeMap<String, u64>> {
        crate::mcap_reader::topic_counts(&self.bytes).map_err(|what| self.bad(what))
    }

    /// Whether the operator asked for a counterfactual demonstration in it (a
    /// `/mulligan/counterfactual` record).
    pub fn counterfactual_requested(&self) -> Result<bool> {
        Ok(self.topic_counts()?.get("/mulligan/counterfactual").is_some_and(|&n| n > 0))
    }

    /// The names of the observation's values, as its header gives them (`observation_layout`);
    /// an error if the recording predates them or they are not a list of names.
    pub fn observation_layout(&self) -> Result<Vec<String>> {
        let header = self
            .messages()?
            .iter()
            .find(|m| m.topic == "/mulligan/header")
            .ok_or_else(|| self.bad("/mulligan/header: none".into()))?;
        let v: Value = serde_json::from_slice(&header.data).map_err(|e| self.bad(format!("/mulligan/header: {e}")))?;
        v["observation_layout"]
            .as_array()
            .and_then(|a| a.iter().map(|n| n.as_str().map(str::to_owned)).collect::<Option<Vec<_>>>())
            .ok_or_else(|| {
                self.bad(
                    "/mulligan/header: no `observation_layout` (recorded before the recorder kept the observation's names)"
                        .into(),
                )
            })
    }

    /// The cameras it has frames of, each camera's frames matched to `frames` ([`camera_frames`]).
    pub fn camera_frames(&self, frames: &[Frame]) -> Result<BTreeMap<&str, CameraFrames<'_>>> {
        let times: Vec<u64> = frames.iter().map(|f| f.time).collect();
        Ok(camera_frames(self.messages()?, &times))
    }

    fn bad(&self, what: String) -> DatasetError {
        DatasetError::Bad { episode: self.episode, path: self.path.clone(), what }
    }
}

/// One camera's frames in a recording, and which of them each frame of the episode saw.
#[derive(Debug)]
pub struct CameraFrames<'m> {
    /// The camera's messages in log-time order: whether it is a `CompressedImage` (else an
    /// `Image`) and its CDR bytes.
    pub frames: Vec<(bool, &'m [u8])>,
    /// Per observation time asked for: the index in `frames` of the camera's latest frame logged
    /// at or before it (its first frame before one had arrived).
    pub seen: Vec<usize>,
}

/// Every camera's frames in `messages` (a recording's), by camera, each matched to the
/// observations logged at `times` (in step order, [`Frame::time`]), as the runner shows them to
/// a policy and `mulligan export lerobot` writes them as video. One pass over the messages.
pub fn camera_frames<'m>(messages: &'m [Message], times: &[u64]) -> BTreeMap<&'m str, CameraFrames<'m>> {
    /// A camera message: its log time, whether it is a `CompressedImage`, its CDR bytes.
    type Logged<'m> = (u64, bool, &'m [u8]);
    let mut lists: BTreeMap<&str, Vec<Logged>> = BTreeMap::new();
    for m in messages {
        if let Some((camera, compressed)) = mulligan_payload::record::camera_of_topic(&m.topic) {
            lists.entry(camera).or_default().push((m.log_time, compressed, &m.data));
        }
    }
    lists
        .into_iter()
        .map(|(camera, mut list)| {
            list.sort_by_key(|f| f.0);
            let mut next = 0;
            let seen = times
                .iter()
                .map(|&t| {
                    while next + 1 < list.len() && list[next + 1].0 <= t {
                        next += 1;
                    }
                    next
                })
                .collect();
            (camera, CameraFrames { frames: list.into_iter().map(|(_, c, d)| (c, d)).collect(), seen })
        })
        .collect()
}

/// The recording of a finished episode, its sha256 checked (`None` for in-flight or aborted
/// ones).
pub fn recording(store: &Store, ep: &Episode) -> Result<Option<Recording>> {
    let Some(fin) = ep.finished.as_ref().filter(|_| ep.status == EpisodeStatus::Finished) else {
        return Ok(None);
    };
    let mut path = PathBuf::from(&ep.mcap_path);
    if path.is_relative()
        && let Some(dir) = store.path().parent()
    {
        path = dir.join(path);
    }
    let episode = ep.id;
    let bytes = std::fs::read(&path).map_err(|source| DatasetError::File {
        episode,
        source: RecordError::Io { path: path.clone(), op: "read", source },
    })?;
    let sha = sha256_hex(&bytes);
    if sha != fin.outcome.mcap_sha256 {
        return Err(DatasetError::HashMismatch {
            episode,
            path,
            expected: fin.outcome.mcap_sha256.clone(),
            found: sha,
        });
    }
    Ok(Some(Recording::new(episode, path, bytes)))
}

/// The frames of one finished episode (empty for in-flight or aborted ones).
pub fn episode_frames(store: &Store, ep: &Episode) -> Result<Vec<Frame>> {
    match (recording(store, ep)?, &ep.finished) {
        (Some(r), Some(fin)) => r.frames(&fin.outcome),
        _ => Ok(Vec::new()),
    }
}

/// The frames of the recording `bytes` (an episode's MCAP file, `path` in errors) of episode
/// `episode`, whose stored outcome is `o`: every frame's observation and action, checked
/// against the frame counts the store holds. Any bytes give frames or a typed error, never a
/// panic (a fuzz target, `tests/fuzz`).
pub fn frames_of_recording(bytes: &[u8], episode: EpisodeId, path: &Path, o: &EpisodeOutcome) -> Result<Vec<Frame>> {
    let messages = crate::mcap_reader::messages(bytes).map_err(|what| DatasetError::Bad {
        episode,
        path: path.to_path_buf(),
        what,
    })?;
    frames_of_messages(&messages, episode, path, o)
}

/// [`frames_of_recording`] of a recording's parsed messages.
fn frames_of_messages(messages: &[Message], episode: EpisodeId, path: &Path, o: &EpisodeOutcome) -> Result<Vec<Frame>> {
    let bad = |what: String| DatasetError::Bad { episode, path: path.to_path_buf(), what };
    let mut observations: BTreeMap<u64, (u64, Vec<f64>)> = BTreeMap::new();
    let mut actions: Vec<(u64, FrameSource, Vec<f64>)> = Vec::new();
    let mut stages: Vec<(u64, String)> = Vec::new();
    for m in messages {
        let topic = m.topic.as_str();
        if !matches!(topic, "/mulligan/observation" | "/mulligan/action" | "/mulligan/stage") {
            continue;
        }
        let v: Value =
            serde_json::from_slice(&m.data).map_err(|e| bad(format!("{topic} message {}: {e}", m.sequence)))?;
        let step = v["step"].as_u64().ok_or_else(|| bad(format!("{topic} message {}: no step", m.sequence)))?;
        let field = |name: &str| bad(format!("{topic} step {step}: bad `{name}`"));
        match topic {
            "/mulligan/observation" => {
                let values = floats(&v["values"]).ok_or_else(|| field("values"))?;
                observations.insert(step, (m.log_time, values));
            }
            "/mulligan/action" => {
                let source =
                    v["source"].as_str().and_then(|s| FrameSource::parse(s).ok()).ok_or_else(|| field("source"))?;
                actions.push((step, source, floats(&v["values"]).ok_or_else(|| field("values"))?));
            }
            _ => {
                if v["event"] == "enter" {
                    stages.push((step, v["stage"].as_str().ok_or_else(|| field("stage"))?.to_owned()));
                }
            }
        }
    }
    let human = actions.iter().filter(|a| a.1 == FrameSource::Human).count() as u64;
    if actions.len() as u64 != o.frames || human != o.human_frames {
        return Err(bad(format!(
            "{} frames ({human} human) in the file, the store has {} ({})",
            actions.len(),
            o.frames,
            o.human_frames
        )));
    }
    let sources: Vec<FrameSource> = actions.iter().map(|a| a.1).collect();
    let mask = d_h_mask(&sources, o.success);
    let rewards = sparse_rewards(actions.len(), o.success);
    let n = actions.len();
    let mut frames = Vec::with_capacity(n);
    let mut stage_i = 0;
    let mut stage: Option<String> = None;
    for (i, (step, source, action)) in actions.into_iter().enumerate() {
        while stage_i < stages.len() && stages[stage_i].0 <= step {
            stage = Some(stages[stage_i].1.clone());
            stage_i += 1;
        }
        let (time, observation) =
            observations.remove(&step).ok_or_else(|| bad(format!("/mulligan/observation: none for step {step}")))?;
        let done = i + 1 == n;
        frames.push(Frame {
            episode,
            step,
            source,
            observation,
            action,
            reward: rewards[i],
            done,
            terminated: done && o.success,
            stage: stage.clone(),
            in_d_h: mask[i],
            time,
        });
    }
    Ok(frames)
}

/// One `/mulligan/stage` record of a recording.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StageRecord {
    /// The step it happened at.
    pub step: u64,
    /// The stage's name.
    pub stage: String,
    /// What happened: `enter`, `complete` or `fail`.
    pub event: String,
}

/// The stage records of the recording `bytes`, in file order.
pub fn stage_records(bytes: &[u8]) -> std::result::Result<Vec<StageRecord>, String> {
    stage_records_of(&crate::mcap_reader::messages(bytes)?)
}

fn stage_records_of(messages: &[Message]) -> std::result::Result<Vec<StageRecord>, String> {
    let mut out = Vec::new();
    for m in messages {
        if m.topic != "/mulligan/stage" {
            continue;
        }
        let v: Value =
            serde_json::from_slice(&m.data).map_err(|e| format!("/mulligan/stage message {}: {e}", m.sequence))?;
        let (Some(step), Some(stage), Some(event)) = (v["step"].as_u64(), v["stage"].as_str(), v["event"].as_str())
        else {
            return Err(format!("/mulligan/stage message {}: needs a step, a stage and an event", m.sequence));
        };
        out.push(StageRecord { step, stage: stage.to_owned(), event: event.to_owned() });
    }
    Ok(out)
}

/// An iterator over the frames of a campaign's finished episodes, one episode file at a time.
#[derive(Debug)]
pub struct Frames<'s> {
    store: &'s Store,
    episodes: std::vec::IntoIter<Episode>,
    current: std::vec::IntoIter<Frame>,
    only_d_h: bool,
    failed: bool,
}

impl Iterator for Frames<'_> {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        loop {
            if let Some(f) = self.current.by_ref().find(|f| !self.only_d_h || f.in_d_h) {
                return Some(Ok(f));
            }
            let ep = self.episodes.next()?;
            match episode_frames(self.store, &ep) {
                Ok(frames) => self.current = frames.into_iter(),
                Err(e) => {
                    self.failed = true;
                    return Some(Err(e));
                }
            }
        }
    }
}

fn frames(store: &Store, only_d_h: bool) -> Result<Frames<'_>> {
    Ok(Frames {
        store,
        episodes: store.episodes()?.into_iter(),
        current: Vec::new().into_iter(),
        only_d_h,
        failed: false,
    })
}

/// D_all: every frame of every finished episode, by episode id then step. Stops after the first
/// error.
pub fn d_all(store: &Store) -> Result<Frames<'_>> {
    frames(store, false)
}

/// D_h: the human frames of successful finished episodes. Stops after the first error.
pub fn d_h(store: &Store) -> Result<Frames<'_>> {
    frames(store, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message(topic: &str, log_time: u64, data: &[u8]) -> Message {
        Message { topic: topic.into(), sequence: 0, log_time, data: data.to_vec() }
    }

    #[test]
    fn each_step_sees_the_cameras_latest_frame_at_its_observation() {
        let messages = [
            message("/mulligan/observation", 10, b"{}"),
            message("/camera/wrist/image_raw", 12, b"a"),
            message("/camera/front/image_raw/compressed", 20, b"f"),
            message("/camera/wrist/image_raw", 20, b"b"),
            message("/camera/wrist/image_raw", 25, b"c"),
        ];
        // Observations logged at 10, 20, 30, 40: the first comes before the first frame and
        // sees it; a frame logged with an observation counts.
        let cameras = camera_frames(&messages, &[10, 20, 30, 40]);
        assert_eq!(cameras.keys().copied().collect::<Vec<_>>(), ["front", "wrist"]);
        let wrist = &cameras["wrist"];
        assert_eq!(wrist.seen, [0, 1, 2, 2]);
        assert_eq!(wrist.frames[1], (false, &b"b"[..]));
        let front = &cameras["front"];
        assert_eq!((&front.seen, &front.frames), (&vec![0, 0, 0, 0], &vec![(true, &b"f"[..])]));
    }

    #[test]
    fn a_recording_is_parsed_once_and_bad_bytes_stay_an_error() {
        let r = Recording::new(EpisodeId(3), "x.mcap".into(), b"not an mcap file".to_vec());
        for _ in 0..2 {
            let e = r.messages().unwrap_err().to_string();
            assert!(e.starts_with("episode 3: x.mcap: "), "{e}");
        }
        assert!(r.observation_layout().is_err() && r.stage_records().is_err());
    }
}
