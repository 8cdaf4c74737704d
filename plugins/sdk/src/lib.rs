//! # mulligan-task-sdk
//!
//! Write a Mulligan task plugin: implement [`Task`] for a type, call [`export_task!`] with it,
//! and build the crate as a `cdylib` for `wasm32-unknown-unknown` (linker `wasm-component-ld`,
//! as the workspace's `.cargo/config.toml` sets). The result is an import-free component of the
//! world `mulligan:task/task-plugin` (`wit/task/0.2.0/task.wit`, `mulligan:task@0.2.0`) that `mulligan-host` loads, limits and
//! whose every output it validates.
//!
#![doc = include_str!("../README.md")]

// The generated bindings name the SDK by its crate name, also from inside it.
extern crate self as mulligan_task_sdk;

// The generated bindings are the macro's business, not the author's: public only so that
// `export_task!` can name them from the plugin's crate.
#[doc(hidden)]
pub mod bindings;
#[doc(hidden)]
pub mod glue;
pub mod layout;
pub mod testing;

/// Portable maths (`libm::sin`, `atan2`, ...): use it instead of `f64::sin` and friends, whose
/// results differ in the last bits between the native and the WebAssembly standard library, so
/// that a plugin gives the same placement natively and as a component (tested by the host).
pub use libm;
/// The core, for what the curated re-exports below leave out (Sobol points, statistics).
pub use mulligan_core;
pub use mulligan_core::Error;
pub use mulligan_core::space::{Dimension, ResetSpace};
pub use mulligan_core::task::{
    EventKind, Metric, PlacedObject, Placement, Point, Pose, Stage, StageEvent, Table, TaskInfo, TaskOutcome, kinds,
    outcome_from_events, shapes, validate_info, validate_placement,
};

#[doc(hidden)]
pub use glue as __glue;
#[doc(hidden)]
pub use wit_bindgen as __wit_bindgen;

/// One task, as a plugin describes it. Every function must be deterministic: the same inputs
/// give the same outputs on every call and every host. The component builds the task once and
/// asks for its description once; every later call gets the same value.
pub trait Task: Send + Sync {
    /// The task: id, version, reset space, ordered stages, metric and table.
    fn describe(&self) -> TaskInfo;

    /// Where every object goes for `state`. The SDK has already checked that `state` has one
    /// value per dimension, each finite and inside its bounds; return an error naming the field
    /// for anything else that makes the state impossible. The objects' `kind`s say what a
    /// simulator builds: see [`kinds`].
    fn place(&self, state: &[f64]) -> Result<Placement, Error>;

    /// The outcome of an episode with these stage events (in time order, already checked
    /// against the stage count); `info` is the task's description. The default is
    /// [`outcome_from_events`]: stages in order, the failed stage is the first one not held at
    /// the end, partial credit counts the stages held.
    fn outcome(&self, info: &TaskInfo, events: &[StageEvent]) -> Result<TaskOutcome, Error> {
        outcome_from_events(info, events)
    }
}

/// Exports `$task` (a type implementing [`Task`]) as the component's `mulligan:task/task`
/// interface. Call it once, at the top level of the plugin crate. It expands to nothing on
/// targets other than WebAssembly, so the same crate can also be used natively as a library
/// (tests, simulators) and several plugins can be linked into one native binary.
/// Exports `$task` (a value of a type implementing [`Task`], e.g. a unit struct) as the
/// component's `mulligan:task/task` interface. Call it once, at the top level of the plugin
/// crate. It expands to nothing on targets other than WebAssembly, so the same crate can also be
/// used natively as a library (tests, simulators) and several plugins can be linked into one
/// native binary.
#[macro_export]
macro_rules! export_task {
    ($task:expr) => {
        #[cfg(target_family = "wasm")]
        const _: () = {
            struct MulliganTaskPlugin;

            fn plugin() -> &'static $crate::__glue::Plugin {
                $crate::__glue::Plugin::get(|| ::std::boxed::Box::new($task))
            }

            impl $crate::bindings::exports::mulligan::task::task::Guest for MulliganTaskPlugin {
                fn describe() -> $crate::bindings::exports::mulligan::task::types::TaskInfo {
                    plugin().describe()
                }

                fn place(
                    state: ::std::vec::Vec<f64>,
                ) -> ::core::result::Result<
                    $crate::bindings::exports::mulligan::task::types::Placement,
                    $crate::bindings::exports::mulligan::task::types::Error,
                > {
                    plugin().place(&state)
                }

                fn outcome(
                    events: ::std::vec::Vec<$crate::bindings::exports::mulligan::task::types::StageEvent>,
                ) -> ::core::result::Result<
                    $crate::bindings::exports::mulligan::task::types::TaskOutcome,
                    $crate::bindings::exports::mulligan::task::types::Error,
                > {
                    plugin().outcome(events)
                }
            }

    $crate::bindings::__export_task_plugin!(MulliganTaskPlugin with_types_in $crate::bindings);
        };
    };
}
