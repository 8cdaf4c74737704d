//! # mulligan-host
//!
//! Runs Mulligan's WebAssembly components in-process with wasmtime. [`PlannerHost`] loads the
//! planner component (`mulligan:planner/planner`, built by `cargo xtask build-components`) once;
//! [`PlannerHost::instantiate`] gives a [`Planner`] with the same typed API as `mulligan-core`.
//!
//! Every call runs under a fuel and a memory limit ([`Limits`]); a call that runs out, traps or
//! is rejected returns a [`HostError`] saying which component, which function and what went
//! wrong, and the next call starts from a fresh instance. Compiling a component takes tens of
//! milliseconds; with a cache directory the compiled artifact is kept, keyed by the component's
//! sha256 and the engine's configuration.
//!
//! ```no_run
//! use mulligan_host::{Limits, PlannerHost};
//! use mulligan_core::space::{Dimension, ResetSpace};
//!
//! let host = PlannerHost::from_file("target/components/planner.wasm", None, Limits::default())?;
//! let mut planner = host.instantiate()?;
//! let space = ResetSpace::new(vec![Dimension::linear("x", "m", 0.0, 0.5)]).unwrap();
//! let points = planner.sobol(&space, 7, 0, 16)?;
//! assert_eq!(points.len(), 16);
//! # Ok::<(), mulligan_host::HostError>(())
//! ```

pub mod fs;
mod planner;
mod runtime;
pub mod task;

/// The Rust examples of `docs/hosting.md`, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../../../docs/hosting.md")]
struct HostingExamples;

pub use planner::{Planner, PlannerHost};
pub use runtime::Limits;
pub use task::{TaskHost, TaskPlugin};

use std::path::PathBuf;

/// Everything that can go wrong hosting a component.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// The component could not be read, compiled or instantiated.
    #[error("component {component}: cannot load: {message}")]
    Load {
        /// Which component (its file name, or `planner` for bytes).
        component: String,
        /// What went wrong.
        message: String,
    },
    /// The cache of compiled artifacts could not be written.
    #[error("component cache {}: {source}", path.display())]
    Cache {
        /// The cache file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The component rejected the arguments: the planner's own typed error.
    #[error("component {component}: {function}: {error}")]
    Rejected {
        /// Which component.
        component: String,
        /// Which exported function.
        function: &'static str,
        /// The rejection, naming the field.
        error: mulligan_core::Error,
    },
    /// The call used up its fuel (an endless or far too long computation).
    #[error("component {component}: {function}: ran out of fuel (limit {limit} units per call)")]
    OutOfFuel {
        /// Which component.
        component: String,
        /// Which exported function.
        function: &'static str,
        /// The per-call limit.
        limit: u64,
    },
    /// The call took longer by the clock than its limit (a loaded machine, or a host call that
    /// blocked); the instance is replaced before the next call.
    #[error("component {component}: {function}: took longer than its limit of {limit:?} per call")]
    OutOfTime {
        /// Which component.
        component: String,
        /// Which exported function.
        function: &'static str,
        /// The per-call clock limit.
        limit: std::time::Duration,
    },
    /// The call trapped (e.g. over the memory limit); the instance is replaced before the next call.
    #[error("component {component}: {function}: trapped: {message}")]
    Trap {
        /// Which component.
        component: String,
        /// Which exported function.
        function: &'static str,
        /// The trap.
        message: String,
    },
    /// A task plugin's manifest is missing, malformed, or does not match its component.
    #[error("plugin {plugin}: {}: {message}", path.display())]
    Manifest {
        /// The plugin (its id, or its folder's name before the manifest is read).
        plugin: String,
        /// The manifest file (or the plugins folder).
        path: PathBuf,
        /// What is wrong, starting with the manifest field.
        message: String,
    },
    /// The component returned something the contract does not allow.
    #[error("component {component}: {function}: invalid output: {message}")]
    InvalidOutput {
        /// Which component.
        component: String,
        /// Which exported function.
        function: &'static str,
        /// What is wrong with it.
        message: String,
    },
}
