//! # mulligan-core
//!
//! The planner core of Mulligan: everything that decides *where* a supervised-deployment round
//! starts its episodes and *what the numbers say*, with no I/O, clocks or threads, so it runs the
//! same natively, in a WebAssembly component and on a bare target.
//!
//! ```
//! use mulligan_core::select::{select_initial_states, Outcome, SelectConfig};
//! use mulligan_core::sobol::{derive_seed, sobol, Purpose};
//! use mulligan_core::space::{Dimension, ResetSpace};
//!
//! // The reset space: where the operator may place the objects.
//! let space = ResetSpace::new(vec![
//!     Dimension::linear("nut_x", "m", -0.115, 0.115),
//!     Dimension::linear("nut_y", "m", -0.255, 0.255),
//!     Dimension::periodic("nut_yaw", "rad", 0.0, std::f64::consts::TAU),
//! ])?;
//! // Round 0: demonstrations at scrambled-Sobol states; round 1's evaluation block.
//! let campaign = 42;
//! let collected = sobol(&space, derive_seed(campaign, Purpose::BaseDemos, 0)?, 0, 20)?;
//! let block = sobol(&space, derive_seed(campaign, Purpose::Evaluation, 1)?, 0, 10)?;
//! let evaluation: Vec<Outcome> = block
//!     .into_iter()
//!     .map(|state| {
//!         let failed = state[1] < -0.1; // this policy fails on the near side
//!         Outcome { state, success: !failed, failed_stage: failed.then_some(0) }
//!     })
//!     .collect();
//! // Analyze: retry up to 3 failures, fill the rest of the 8 episodes where coverage is thinnest.
//! let config = SelectConfig {
//!     budget: 8,
//!     promotion_cap: 3,
//!     candidates: 4096,
//!     seed: derive_seed(campaign, Purpose::Candidates, 1)?,
//!     ..Default::default()
//! };
//! let plan = select_initial_states(&space, &collected, &evaluation, &[], &config)?;
//! assert_eq!(plan.len(), 8);
//! for pick in &plan {
//!     println!("{:<16} {:?}", pick.reason.as_str(), pick.state);
//! }
//! # Ok::<(), mulligan_core::Error>(())
//! ```
//!
//! - [`space`]: reset spaces (named, bounded, optionally periodic dimensions) and the normalized
//!   distance used for coverage.
//! - [`sobol`]: Owen-scrambled Sobol points mapped to a space, and per-purpose seed derivation.
//! - [`select`]: Alg. 2 SELECTINITIALSTATES (failure promotion + coverage fill) and the
//!   counterfactual replacement.
//! - [`stats`]: confidence intervals and exact tests used by the evaluation protocol.
//! - [`targets`]: critic-target math (chunked rewards, λ-returns, categorical projections, BoN).
//! - [`episode`]: the episode data model and the D_h / D_all membership rules.
//! - [`task`]: the task data model (stages, metric, object placement, stage events → outcome)
//!   and the checks every host applies to a task plugin's outputs.
#![no_std]
#![warn(missing_docs)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod episode;
pub mod error;
#[cfg(feature = "hash")]
pub mod hash;
pub mod rng;
pub mod select;
pub mod sobol;
pub mod space;
pub mod stats;
pub mod targets;
pub mod task;

pub use error::{Error, Result};
