//! Mulligan's campaign store and episode recorder.
//!
//! - [`store`]: the campaign database (embedded SQLite; schema in [`schema`]): campaign, arms,
//!   rounds, plans and picks, evaluation blocks and blinding keys, episodes, model versions.
//! - [`recorder`]: one MCAP file per episode, written by a background thread.
//! - [`dataset`]: D_h / D_all frame iterators over a campaign's finished episodes.
//! - [`export`]: D_all / D_h to `.npy` columns + `manifest.json`, readable with numpy alone.
//! - [`cdr`]: the ROS 2 CDR encoder and `ros2msg` schemas used for robot-state channels.

pub mod cdr;
pub mod dataset;
pub mod export;
pub mod recorder;
pub mod schema;
pub mod store;

pub use recorder::{Outcome, Record, Recorder, RecorderOptions, Recording};
pub use store::{Store, StoreError};
