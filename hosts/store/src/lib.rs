//! Mulligan's campaign store and episode recorder.
//!
//! - [`store`]: the campaign database (embedded SQLite; schema in [`schema`]): campaign, arms,
//!   rounds, plans and picks, evaluation blocks and blinding keys, episodes, model versions.

pub mod schema;
pub mod store;

pub use store::{Store, StoreError};
