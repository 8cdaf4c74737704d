//! The episode recorder: one MCAP file per episode, zstd-compressed chunks, written by a
//! background thread so a slow disk does not stall the control loop.
//!
//! # Channels
//!
//! | topic                     | schema (encoding)                          | message encoding |
//! |---------------------------|--------------------------------------------|------------------|
//! | `/mulligan/header`        | `mulligan.EpisodeHeader` (jsonschema)      | json             |
//! | `/mulligan/observation`   | `mulligan.Observation` (jsonschema)        | json             |
//! | `/mulligan/action`        | `mulligan.Action` (jsonschema)             | json             |
//! | `/mulligan/action_chunk`  | `mulligan.ActionChunk` (jsonschema)        | json             |
//! | `/mulligan/stage`         | `mulligan.StageEvent` (jsonschema)         | json             |
//! | `/mulligan/intervention`  | `mulligan.Intervention` (jsonschema)       | json             |
//! | `/mulligan/counterfactual`| `mulligan.Counterfactual` (jsonschema)     | json             |
//! | `/robot/joint_states`     | `sensor_msgs/msg/JointState` (ros2msg)     | cdr              |
//! | `/robot/ee_pose`          | `geometry_msgs/msg/PoseStamped` (ros2msg)  | cdr              |
//! | `/robot/command/ee_pose`  | `geometry_msgs/msg/PoseStamped` (ros2msg)  | cdr              |
//! | `/robot/command/gripper`  | `sensor_msgs/msg/JointState` (ros2msg)     | cdr              |
//! | `/camera/NAME/image_raw`  | `sensor_msgs/msg/Image` (ros2msg)          | cdr              |
//! | `/camera/NAME/image_raw/compressed` | `sensor_msgs/msg/CompressedImage` (ros2msg) | cdr    |
//!
//! Robot commands: `/robot/command/ee_pose` is the commanded end-effector target
//! ([`Record::PoseCommand`]; `header.frame_id` is the frame the target is expressed in), and
//! `/robot/command/gripper` the gripper command ([`Record::GripperCommand`]) as a
//! `sensor_msgs/JointState`: `name` the gripper joint(s) (e.g. `gripper`), `position` the
//! commanded opening width in metres (one value for a parallel gripper), `velocity` the speed
//! and `effort` the force limit in newtons when the robot takes them (else empty). JointState
//! is chosen over `std_msgs/Float64` because it carries a stamp and the joint's name, and over
//! `control_msgs/GripperCommand` because it is in the core message set every ROS 2 and
//! Foxglove install decodes.
//!
//! Cameras are declared in [`RecorderOptions::cameras`]; each gets one channel, raw or
//! compressed.
//!
//! The files are indexed MCAP (chunk and message indexes, statistics, summary offsets, CRCs),
//! written by the recorder's own writer (module `mcap_writer`): it serializes a chunk's
//! records into a plain buffer and compresses the whole chunk in one zstd call, ~3× less CPU
//! per small message than the `mcap` crate's streaming writer (see the recorder bench).
//!
//! Records are encoded on the writer thread: the control thread only validates and counts them
//! and appends them to a batch, which it hands over when it holds [`RecorderOptions::batch`]
//! records or its oldest record is [`RecorderOptions::batch_age`] old (checked on each
//! [`Recorder::record`]; [`Recorder::finish`], [`Recorder::abort`] and drop hand over the rest).
//! Batching keeps the control thread off the channel and the writer's wake-ups on most calls.
//! The writer thread polls the queue (sleeping 20 µs, doubling up to 1 ms, while it is empty)
//! instead of blocking on it, so a hand-over never has to wake a sleeping thread: the control
//! thread makes no syscall and is not preempted by the thread it woke (in the 1 kHz + 3 cameras
//! bench this took `record()`'s p99 from ~50–100 µs to single-digit µs on a loaded machine).
//!
//! Every executed action carries its source tag (`human` | `policy`); the recorder counts frames
//! (= actions), human frames and intervention starts itself, so the outcome stored for the
//! episode agrees with the file. Non-finite floats in JSON records are written as `null`.
//!
//! # Back-pressure policy: lossless, measured
//!
//! The control thread hands records to the writer thread through a bounded
//! [`std::sync::mpsc::sync_channel`] holding up to [`RecorderOptions::capacity`] messages (in
//! batches) and about [`RecorderOptions::max_queued_bytes`] of payload (so camera frames cannot
//! pile up in memory; a batch is always admitted to an empty queue). When the queue is full the
//! sender **waits** (nothing is ever dropped); every message that had to wait (all of a batch
//! that waited) is counted
//! and its wait time added to [`Backpressure`], reported by [`Recorder::backpressure`] and in the
//! [`Recording`] summary. A writer error (e.g. disk full) stops the writer; the next send fails
//! with [`RecordError::WriterStopped`], and [`Recorder::finish`] returns the error itself and
//! marks the episode aborted. What was written before the error stays readable.
//!
//! # Crash safety
//!
//! The writer finishes the current chunk and flushes it to the OS at least every
//! [`RecorderOptions::flush_interval`], so a killed process leaves a file readable up to its last
//! complete chunk; what a kill loses is that chunk plus the batch not yet handed over. The store
//! row stays `in_flight` until [`Recorder::finish`] has closed the file, synced it and computed
//! its sha256; the row is then updated in one transaction. [`Recorder::start`] commits an intent
//! to create the file before creating it, so a kill after the file exists but before its row
//! does leaves an orphan that the next [`Store::open`] moves to `quarantine/` beside the file and
//! logs (see [`Store::quarantined_on_open`]); nothing is deleted.
//!
//! This module is the [`Recorder`] (its API, options and errors); beside it are the channel
//! table (`channels`), the queue to the writer thread (`queue`), the writer thread itself
//! (`writer`) and the records' hand-written encoder (`encode`). The record types are the payload
//! crate's ([`mulligan_payload::record`]).

use std::fs::File;
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mulligan_core::episode::{EpisodeKind, FrameSource};
use serde::Serialize;
use serde_json::{Value, json};
use sha2::{Digest, Sha256};

pub use mulligan_payload::record::{Camera, Record, StageEventKind};

use crate::cdr::{COMPRESSED_IMAGE_SCHEMA, IMAGE_SCHEMA, JOINT_STATE_SCHEMA, POSE_STAMPED_SCHEMA};
use crate::mcap_writer::McapWriter;
use crate::store::{EpisodeId, EpisodeOutcome, NewEpisode, Store, StoreError};
use mulligan_core::hash::hex;

// The recorder's parts; each sees this module's names (`use super::*`).
mod channels;
mod encode;
mod queue;
mod writer;

pub use channels::TOPIC_NAMES;
use channels::*;
use encode::*;
use queue::*;
use writer::*;

/// Errors of the recorder.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file operation failed.
    #[error("episode file {path}: {op}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the recorder was doing.
        op: &'static str,
        /// The OS error (e.g. disk full, permission denied).
        source: std::io::Error,
    },
    /// An MCAP library error. The recorder writes its files with its own writer (see
    /// `mcap_writer`), which reports write errors as [`RecordError::Io`]; this variant is kept
    /// for callers that match on it.
    #[error("episode file {path}: {op}: {}", error_chain(source))]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What the recorder was doing.
        op: &'static str,
        /// The MCAP error.
        source: mcap::McapError,
    },
    /// The writer thread has stopped (after an error, which [`Recorder::finish`] returns).
    #[error("episode file {path}: the writer thread has stopped; finish() reports why")]
    WriterStopped {
        /// The file.
        path: PathBuf,
    },
    /// The writer thread panicked.
    #[error("episode file {path}: the writer thread panicked")]
    WriterPanicked {
        /// The file.
        path: PathBuf,
    },
    /// A record was rejected before it was queued.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// The offending field.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// The campaign store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// `e` and its sources, joined by `: ` (the MCAP error alone does not say which I/O error).
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(inner) = cur {
        let t = inner.to_string();
        if !s.ends_with(&t) {
            s.push_str(": ");
            s.push_str(&t);
        }
        cur = inner.source();
    }
    s
}

/// The recorder's result type.
pub type Result<T, E = RecordError> = std::result::Result<T, E>;

/// Recorder settings.
#[derive(Clone, Debug)]
pub struct RecorderOptions {
    /// Capacity of the queue to the writer thread, in messages (rounded down to whole batches,
    /// at least one).
    pub capacity: usize,
    /// Records per batch handed to the writer thread (1 = every record on its own).
    pub batch: usize,
    /// The longest a record waits in an unfinished batch, as checked on the next `record`.
    pub batch_age: Duration,
    /// Payload bytes that may wait for the writer thread (approximate: vector and image sizes).
    /// A batch is also handed over once it holds half of this (at most 1 MiB).
    pub max_queued_bytes: u64,
    /// Uncompressed chunk size, bytes.
    pub chunk_size: u64,
    /// zstd level (0 = zstd's default, 3). The default is 1, zstd's fastest standard level:
    /// compressing is the largest part of the writer thread's work, and on the recorder's small
    /// messages level 1 compresses about as well as level 3 (the bench's file is 0.8 % smaller,
    /// in fact) for ~10 % less CPU per message.
    pub compression_level: u32,
    /// zstd worker threads for each chunk's compression (0 = compress on the writer thread
    /// itself). The writer thread still waits for each chunk, and a chunk of the default size
    /// is a single zstd job, so workers do not add throughput there.
    pub compression_threads: u32,
    /// Longest time written data may stay in memory before it is flushed as a complete chunk.
    pub flush_interval: Duration,
    /// The cameras, one channel each (see the module docs for the topics).
    pub cameras: Vec<Camera>,
    /// The names of the observation's values, in order (the robot's layout), kept in the
    /// header so training can take values by name; empty: not recorded.
    pub observation_layout: Vec<String>,
    /// Test hook: called by [`Recorder::start`] right after it created the file and before it
    /// inserted the episode row (the crash test kills the process there).
    #[doc(hidden)]
    pub on_file_created: Option<fn(&Path)>,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        RecorderOptions {
            capacity: 8192,
            batch: 128,
            batch_age: Duration::from_millis(5),
            max_queued_bytes: 256 << 20,
            chunk_size: 1 << 20,
            compression_level: 1,
            compression_threads: 0,
            flush_interval: Duration::from_secs(1),
            cameras: Vec::new(),
            observation_layout: Vec::new(),
            on_file_created: None,
        }
    }
}

/// The episode header (first message of every file).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeHeader {
    /// The task.
    pub task: String,
    /// The task plugin's version.
    pub plugin_version: String,
    /// The initial state.
    pub initial_state: Value,
    /// The arm as the operator may see it: the blinded label in an evaluation block, else the
    /// arm's name (set by [`Recorder::start`]).
    pub arm_label: String,
    /// The store's episode id.
    pub episode_id: i64,
    /// What the episode is run for.
    pub purpose: String,
    /// The names of the observation's values, in order (absent if not given).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub observation_layout: Vec<String>,
}

/// Back-pressure observed on the queue to the writer thread.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Backpressure {
    /// Messages handed to the writer thread.
    pub sent: u64,
    /// Messages that found the queue full and had to wait.
    pub waited: u64,
    /// Total time spent waiting.
    pub total_wait: Duration,
    /// Longest single wait.
    pub max_wait: Duration,
    /// The most payload bytes that were queued at once.
    pub max_queued_bytes: u64,
}

/// The summary of a finished recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// The episode.
    pub episode: EpisodeId,
    /// Its data kind.
    pub kind: EpisodeKind,
    /// The file.
    pub path: PathBuf,
    /// Its size.
    pub bytes: u64,
    /// Its sha256 (lower-case hex), as stored.
    pub sha256: String,
    /// The topics: [`TOPIC_NAMES`], then one per camera.
    pub topics: Vec<String>,
    /// Messages per topic, in `topics` order.
    pub messages: Vec<u64>,
    /// Queue back-pressure.
    pub backpressure: Backpressure,
    /// Frames, human frames and interventions as stored.
    pub frames: u64,
    /// Human-controlled frames.
    pub human_frames: u64,
    /// Intervention starts.
    pub interventions: u64,
}

/// The caller's part of an episode's outcome; the recorder adds frame counts, wall time and
/// the file's sha256.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// Whether the task was completed.
    pub success: bool,
    /// The failed stage, if known.
    pub failed_stage: Option<String>,
    /// A task score.
    pub score: Option<f64>,
    /// Episode length in robot time, seconds.
    pub duration_s: f64,
}

type Writer = McapWriter<BufWriter<File>>;

/// Records one episode. Create with [`Recorder::start`], feed with [`Recorder::record`], close
/// with [`Recorder::finish`] (or [`Recorder::abort`]). Dropping it without either leaves the
/// store row `in_flight` (the next [`Store::open`] marks it aborted) and the file as far as the
/// writer got.
pub struct Recorder {
    episode: EpisodeId,
    path: PathBuf,
    tx: Option<SyncSender<Msg>>,
    pending: Vec<Data>,
    pending_bytes: u64,
    pending_since: Instant,
    budget: Budget,
    max_queued_bytes: u64,
    batch: usize,
    batch_age: Duration,
    thread: Option<JoinHandle<Result<BufWriter<File>>>>,
    backpressure: Backpressure,
    cameras: Vec<Camera>,
    messages: Vec<u64>,
    frames: u64,
    human_frames: u64,
    interventions: u64,
    started: Instant,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("episode", &self.episode).field("path", &self.path).finish_non_exhaustive()
    }
}

impl Recorder {
    /// Creates the episode's MCAP file (which must not exist), registers the episode in the
    /// store as `in_flight` and writes the header. If anything fails nothing is left behind.
    pub fn start(
        store: &mut Store,
        episode: &NewEpisode,
        task: &str,
        plugin_version: &str,
        options: &RecorderOptions,
    ) -> Result<Self> {
        if options.capacity == 0 {
            return Err(RecordError::Invalid { field: "capacity", reason: "must be at least 1".into() });
        }
        if options.batch == 0 {
            return Err(RecordError::Invalid { field: "batch", reason: "must be at least 1".into() });
        }
        for (i, cam) in options.cameras.iter().enumerate() {
            if cam.name.is_empty() || !cam.name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
                return Err(RecordError::Invalid {
                    field: "cameras",
                    reason: format!("camera {i}: bad name {:?}", cam.name),
                });
            }
            if options.cameras[..i].iter().any(|c| c.name == cam.name) {
                return Err(RecordError::Invalid { field: "cameras", reason: format!("camera {:?} twice", cam.name) });
            }
        }
        let path = PathBuf::from(&episode.mcap_path);
        let io = |op| {
            let path = path.clone();
            move |source| RecordError::Io { path, op, source }
        };
        // The intent is committed before the file exists, so a crash before the episode row
        // is inserted leaves a file the next `Store::open` finds (and quarantines). A file that
        // exists already is never registered: it is not the recorder's.
        if std::fs::symlink_metadata(&path).is_ok() {
            return Err(io("create")(std::io::ErrorKind::AlreadyExists.into()));
        }
        store.register_file_intent(&episode.mcap_path)?;
        let undo = |store: &mut Store, created: bool| {
            if created {
                let _ = std::fs::remove_file(&path);
            }
            let _ = store.clear_file_intent(&episode.mcap_path);
        };
        let file = match File::options().write(true).create_new(true).open(&path) {
            Ok(f) => f,
            Err(e) => {
                undo(store, false);
                return Err(io("create")(e));
            }
        };
        if let Some(hook) = options.on_file_created {
            hook(&path);
        }
        let mut writer = match open_writer(&path, file, options) {
            Ok(w) => w,
            Err(e) => {
                undo(store, true);
                return Err(e);
            }
        };
        let id = match store.begin_episode(episode) {
            Ok(id) => id,
            Err(e) => {
                drop(writer);
                undo(store, true);
                return Err(e.into());
            }
        };
        let channels = match write_preamble(store, id, episode, (task, plugin_version), options, &path, &mut writer) {
            Ok(c) => c,
            Err(e) => {
                drop(writer);
                let _ = std::fs::remove_file(&path);
                let _ = store.abort_episode(id, &format!("recorder failed to start: {e}"));
                return Err(e);
            }
        };
        let (tx, rx) = sync_channel((options.capacity / options.batch).max(1));
        let thread_path = path.clone();
        let interval = options.flush_interval;
        let budget: Budget = Arc::default();
        let writer_budget = CloseOnDrop(Arc::clone(&budget));
        let thread = std::thread::Builder::new()
            .name(format!("recorder-{id}"))
            .spawn(move || write_loop(&thread_path, writer, channels, rx, interval, writer_budget));
        let thread = match thread {
            Ok(t) => t,
            Err(e) => {
                let _ = store.abort_episode(id, &format!("cannot spawn the writer thread: {e}"));
                return Err(io("spawn writer thread")(e));
            }
        };
        let mut messages = vec![0; TOPICS + options.cameras.len()];
        messages[T_HEADER] = 1;
        Ok(Recorder {
            episode: id,
            path,
            tx: Some(tx),
            pending: Vec::with_capacity(options.batch),
            pending_bytes: 0,
            pending_since: Instant::now(),
            budget,
            max_queued_bytes: options.max_queued_bytes,
            batch: options.batch,
            batch_age: options.batch_age,
            thread: Some(thread),
            backpressure: Backpressure::default(),
            cameras: options.cameras.clone(),
            messages,
            frames: 0,
            human_frames: 0,
            interventions: 0,
            started: Instant::now(),
        })
    }

    /// The episode being recorded.
    pub fn episode(&self) -> EpisodeId {
        self.episode
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Back-pressure so far.
    pub fn backpressure(&self) -> Backpressure {
        self.backpressure
    }

    /// Queues `record` with log time `log_time_ns` (robot time, nanoseconds): appends it to the
    /// current batch and hands the batch over when it is full or old, waiting if the queue is
    /// full (counted in [`Recorder::backpressure`]).
    ///
    /// Fails with [`RecordError::WriterStopped`] at the first hand-over after the writer thread
    /// stopped on an error; call [`Recorder::finish`] (or [`Recorder::abort`]) then to get the
    /// error itself and close the store row.
    pub fn record(&mut self, log_time_ns: u64, record: Record) -> Result<()> {
        let slot = match &record {
            Record::Observation { .. } => T_OBS,
            Record::Action { source, .. } => {
                self.frames += 1;
                self.human_frames += u64::from(*source == FrameSource::Human);
                T_ACTION
            }
            Record::ActionChunk { bon_scores, chosen, .. } => {
                if !bon_scores.is_empty() && *chosen as usize >= bon_scores.len() {
                    return Err(RecordError::Invalid {
                        field: "chosen",
                        reason: format!("{chosen} is not below the {} BoN candidates", bon_scores.len()),
                    });
                }
                T_CHUNK
            }
            Record::Stage { .. } => T_STAGE,
            Record::Intervention { start, .. } => {
                self.interventions += u64::from(*start);
                T_INTERVENTION
            }
            Record::Counterfactual { .. } => T_CF,
            Record::JointState(_) => T_JOINTS,
            Record::Pose(_) => T_POSE,
            Record::PoseCommand(_) => T_POSE_CMD,
            Record::GripperCommand(_) => T_GRIPPER_CMD,
            Record::Image { camera, .. } | Record::CompressedImage { camera, .. } => {
                let compressed = matches!(record, Record::CompressedImage { .. });
                match self.cameras.get(*camera) {
                    Some(c) if c.compressed == compressed => TOPICS + camera,
                    Some(c) => {
                        return Err(RecordError::Invalid {
                            field: "camera",
                            reason: format!(
                                "camera {:?} records {} frames",
                                c.name,
                                if c.compressed { "compressed" } else { "raw" }
                            ),
                        });
                    }
                    None => {
                        return Err(RecordError::Invalid {
                            field: "camera",
                            reason: format!("no camera {camera}; {} are configured", self.cameras.len()),
                        });
                    }
                }
            }
        };
        if self.tx.is_none() {
            return Err(RecordError::WriterStopped { path: self.path.clone() });
        }
        if self.pending.is_empty() {
            self.pending_since = Instant::now();
        }
        self.pending_bytes += payload_bytes(&record);
        self.pending.push(Data { slot, log_time: log_time_ns, record });
        self.messages[slot] += 1;
        if self.pending.len() >= self.batch
            || self.pending_bytes >= (self.max_queued_bytes / 2).min(1 << 20)
            || self.pending_since.elapsed() >= self.batch_age
        {
            self.hand_over()?;
        }
        Ok(())
    }

    /// Sends the pending batch to the writer thread, waiting (and counting) if the queue is full.
    fn hand_over(&mut self) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let stopped = || RecordError::WriterStopped { path: self.path.clone() };
        let tx = self.tx.as_ref().ok_or_else(stopped)?;
        let n = self.pending.len() as u64;
        let bytes = std::mem::take(&mut self.pending_bytes);
        let batch = std::mem::replace(&mut self.pending, Vec::with_capacity(self.batch));
        let t = Instant::now();
        let mut waited = false;
        {
            let (m, cv) = &*self.budget;
            let mut q = m.lock().unwrap_or_else(PoisonError::into_inner);
            while !q.closed && q.bytes > 0 && q.bytes + bytes > self.max_queued_bytes {
                waited = true;
                q = cv.wait(q).unwrap_or_else(PoisonError::into_inner);
            }
            if q.closed {
                return Err(stopped());
            }
            q.bytes += bytes;
            self.backpressure.max_queued_bytes = self.backpressure.max_queued_bytes.max(q.bytes);
        }
        match tx.try_send(Msg::Batch(batch, bytes)) {
            Ok(()) => {}
            Err(TrySendError::Full(msg)) => {
                waited = true;
                tx.send(msg).map_err(|_| stopped())?;
            }
            Err(TrySendError::Disconnected(_)) => return Err(stopped()),
        }
        if waited {
            let wait = t.elapsed();
            let b = &mut self.backpressure;
            b.waited += n;
            b.total_wait += wait;
            b.max_wait = b.max_wait.max(wait);
        }
        self.backpressure.sent += n;
        Ok(())
    }

    fn join(&mut self) -> Result<BufWriter<File>> {
        // A failed hand-over means the writer stopped; joining it returns its error.
        let _ = self.hand_over();
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(Msg::Finish);
        }
        let thread = self.thread.take().ok_or_else(|| RecordError::WriterStopped { path: self.path.clone() })?;
        thread.join().map_err(|_| RecordError::WriterPanicked { path: self.path.clone() })?
    }

    /// Closes the file (summary, footer), syncs it, computes its sha256 and marks the episode
    /// finished in one transaction.
    ///
    /// On an error (a write error of the writer thread such as a full disk, a failed sync, or an
    /// outcome the store rejects, e.g. an episode without frames) the file is kept as far as it
    /// was written and the row is marked `aborted` with the error as its reason; if even that
    /// fails (the database itself is failing) the row stays `in_flight` and the next
    /// [`Store::open`] aborts it. The error is returned either way.
    pub fn finish(mut self, store: &mut Store, outcome: &Outcome) -> Result<Recording> {
        let result = self.close_and_commit(store, outcome);
        if let Err(e) = &result {
            let _ = store.abort_episode(self.episode, &format!("recording could not be finished: {e}"));
        }
        result
    }

    fn close_and_commit(&mut self, store: &mut Store, outcome: &Outcome) -> Result<Recording> {
        let wall = self.started.elapsed().as_secs_f64();
        let file = self.join()?;
        let file = file.into_inner().map_err(|e| RecordError::Io {
            path: self.path.clone(),
            op: "flush",
            source: e.into_error(),
        })?;
        file.sync_all().map_err(|source| RecordError::Io { path: self.path.clone(), op: "sync", source })?;
        drop(file);
        let (sha256, bytes) = file_sha256(&self.path)?;
        let stored = EpisodeOutcome {
            success: outcome.success,
            failed_stage: outcome.failed_stage.clone(),
            score: outcome.score,
            duration_s: outcome.duration_s,
            wall_duration_s: wall,
            frames: self.frames,
            human_frames: self.human_frames,
            interventions: self.interventions,
            mcap_sha256: sha256.clone(),
        };
        let kind = store.finish_episode(self.episode, &stored)?;
        Ok(Recording {
            episode: self.episode,
            kind,
            path: self.path.clone(),
            bytes,
            sha256,
            topics: TOPIC_NAMES.iter().map(|t| (*t).to_owned()).chain(self.cameras.iter().map(Camera::topic)).collect(),
            messages: self.messages.clone(),
            backpressure: self.backpressure,
            frames: self.frames,
            human_frames: self.human_frames,
            interventions: self.interventions,
        })
    }

    /// Closes the file and marks the episode aborted with `reason`.
    pub fn abort(mut self, store: &mut Store, reason: &str) -> Result<()> {
        let closed = self.join();
        store.abort_episode(self.episode, reason)?;
        closed.map(drop)
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // Lets the writer close the file; the store row stays in_flight (see the type's docs).
        if self.thread.is_some() {
            let _ = self.join();
        }
    }
}

/// The sha256 (lower-case hex) and size of a file.
pub fn file_sha256(path: &Path) -> Result<(String, u64)> {
    let io = |op| move |source| RecordError::Io { path: path.to_path_buf(), op, source };
    let mut f = File::open(path).map_err(io("open for hashing"))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut n = 0u64;
    loop {
        let k = f.read(&mut buf).map_err(io("read for hashing"))?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
        n += k as u64;
    }
    Ok((hex(&h.finalize()), n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direct_json_equals_serde_json() {
        let cases: Vec<Vec<f64>> = vec![
            vec![],
            vec![0.0],
            vec![-0.0, 1.0, -1.25, 3.0, 96.0, 0.1, 1.0 / 3.0, 2.5e-8, 1e21, 1e22, 123456789012345680.0],
            vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MAX, f64::MIN_POSITIVE, 5e-324, -1e-300],
        ];
        // Seeded pseudo-random bit patterns as well (xorshift64*).
        let mut x = 0x0123_4567_89ab_cdef_u64;
        let random: Vec<f64> = (0..2000)
            .map(|_| {
                x ^= x >> 12;
                x ^= x << 25;
                x ^= x >> 27;
                f64::from_bits(x.wrapping_mul(0x2545_f491_4f6c_dd1d))
            })
            .collect();
        for (i, values) in cases.iter().chain(std::iter::once(&random)).enumerate() {
            for step in [0, 7, u64::MAX] {
                let got = encode(&Record::Observation { step, values: values.clone() }, Vec::new());
                let want = serde_json::to_vec(&StepValues { step, values }).unwrap();
                assert_eq!(String::from_utf8_lossy(&got), String::from_utf8_lossy(&want), "case {i}");
                for source in [FrameSource::Human, FrameSource::Policy] {
                    let got = encode(&Record::Action { step, source, values: values.clone() }, vec![1, 2, 3]);
                    let want = serde_json::to_vec(&ActionJson { step, source: source.as_str(), values }).unwrap();
                    assert_eq!(got, want, "case {i}");
                }
            }
        }
    }
}
