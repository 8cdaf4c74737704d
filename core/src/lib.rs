//! # mulligan-core
//!
//! The planner core of Mulligan: everything that decides *where* a supervised-deployment round
//! starts its episodes and *what the numbers say*, with no I/O, clocks or threads, so it runs the
//! same natively, in a WebAssembly component and on a bare target.
//!
//! - [`space`]: reset spaces (named, bounded, optionally periodic dimensions) and the normalized
//!   distance used for coverage.
//! - [`sobol`]: Owen-scrambled Sobol points mapped to a space, and per-purpose seed derivation.
//! - [`select`]: Alg. 2 SELECTINITIALSTATES (failure promotion + coverage fill) and the
//!   counterfactual replacement.
//! - [`stats`]: confidence intervals and exact tests used by the evaluation protocol.
//! - [`targets`]: critic-target math (chunked rewards, λ-returns, categorical projections, BoN).
//! - [`episode`]: the episode data model and the D_h / D_all membership rules.
#![no_std]
#![warn(missing_docs)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod episode;
pub mod error;
pub mod rng;
pub mod select;
pub mod sobol;
pub mod space;
pub mod stats;
pub mod targets;

pub use error::{Error, Result};
