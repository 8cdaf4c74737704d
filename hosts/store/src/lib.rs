//! Mulligan's campaign store and episode recorder.
//!
//! - [`store`]: the campaign database (embedded SQLite; schema in [`schema`]): campaign, arms,
//!   rounds, plans and picks, evaluation blocks and blinding keys, episodes, model versions.
//! - [`recorder`]: one MCAP file per episode, written by a background thread.
//! - [`dataset`]: D_h / D_all frame iterators over a campaign's finished episodes.
//! - [`export`]: D_all / D_h to `.npy` columns + `manifest.json`, readable with numpy alone.
//! - [`report`]: the text of `mulligan episodes` and `mulligan show EPISODE`.
//! - [`cdr`]: the ROS 2 CDR encoder and `ros2msg` schemas of the robot-state and camera channels.
//!
//! # Example
//!
//! ```
//! use mulligan_core::episode::{EpisodeKind, EpisodePurpose, FrameSource};
//! use mulligan_store::store::NewEpisode;
//! use mulligan_store::{Outcome, Record, Recorder, RecorderOptions, Store};
//! use serde_json::json;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let dir = tempfile::tempdir()?;
//! let mut store = Store::open(dir.path().join("campaign.sqlite"))?;
//! let arm = store.add_arm("ours", "mulligan", &json!({}))?;
//! let round = store.add_round(0, "base demonstrations")?;
//! let episode = NewEpisode {
//!     round,
//!     arm,
//!     purpose: EpisodePurpose::Demo,
//!     pick: None,
//!     block: None,
//!     initial_state: json!({"x": 0.1}),
//!     mcap_path: dir.path().join("demo-0.mcap").to_string_lossy().into_owned(),
//! };
//! let mut rec = Recorder::start(&mut store, &episode, "square_narrow", "0.1.0", &RecorderOptions::default())?;
//! for step in 0..3 {
//!     rec.record(step * 50_000_000, Record::Observation { step, values: vec![0.0, 1.0] })?;
//!     rec.record(step * 50_000_000, Record::Action { step, source: FrameSource::Human, values: vec![0.5] })?;
//! }
//! let done = rec.finish(&mut store, &Outcome { success: true, failed_stage: None, score: None, duration_s: 0.15 })?;
//! assert_eq!((done.kind, done.frames), (EpisodeKind::Demo, 3));
//! assert_eq!(store.episode(done.episode)?.finished.unwrap().outcome.mcap_sha256, done.sha256);
//! let d_h: Vec<_> = mulligan_store::dataset::d_h(&store)?.collect::<Result<_, _>>()?;
//! assert_eq!(d_h.len(), 3);
//! # Ok(())
//! # }
//! ```

pub use mulligan_payload::cdr;
pub mod dataset;
pub mod export;
/// The recorder's MCAP writer; public only for the recorder bench (not a stable API).
#[doc(hidden)]
pub mod mcap_reader;
pub mod mcap_writer;
pub mod recorder;
pub mod report;
pub mod schema;
pub mod store;

pub use recorder::{Outcome, Record, Recorder, RecorderOptions, Recording};
pub use store::{Store, StoreError};
