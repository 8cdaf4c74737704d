//! Task plugins (`mulligan:task/task-plugin`) behind a typed API: each plugin is a folder with a
//! manifest (`plugin.toml`: id, version, WIT package, component file, sha256) that is checked
//! before the component is loaded; every call runs under the fuel and memory [`Limits`]; every
//! output is validated with `mulligan_core::task`'s checks, so a pose off the table, a stage
//! that does not exist or a NaN is an error naming the plugin and the field, never data.
//!
//! **Versions.** Each released contract is frozen in its own folder, `wit/task/VERSION/`. The
//! host loads every version in [`TASK_WITS`]: it reads which one a component exports, and one
//! adapter per version (a module with that version's bindings) turns its types into the core's.

use std::path::{Path, PathBuf};

use mulligan_core::space::{Dimension, ResetSpace};
use mulligan_core::task::{self as t, Metric, Placement, StageEvent, Table, TaskInfo, TaskOutcome};
use wasmtime::component::{Component, Linker};
use wasmtime::{Engine, Store, StoreLimits};

use crate::HostError;
use crate::runtime::{self, Limits, Sandbox};

/// The body of every version's adapter: the calls of the `task` interface, their arguments
/// from and their results into the core's types. Expanded inside a version's module, where
/// `wt` names its task types and `wp` its error type's module.
macro_rules! adapter {
    () => {
        use mulligan_core::space::{Dimension, ResetSpace};
        use mulligan_core::task as t;
        use wasmtime::{Store, StoreLimits};

        fn core_error(e: wp::Error) -> mulligan_core::Error {
            match e {
                wp::Error::InvalidSpace(p) => mulligan_core::Error::InvalidSpace { field: p.field, reason: p.reason },
                wp::Error::InvalidInput(p) => mulligan_core::Error::InvalidInput { field: p.field, reason: p.reason },
            }
        }

        /// The description; an `Err` is a space that is not valid.
        pub(super) fn describe(
            b: &TaskPlugin,
            s: &mut Store<StoreLimits>,
        ) -> wasmtime::Result<Result<t::TaskInfo, mulligan_core::Error>> {
            let w = b.mulligan_task_task().call_describe(s)?;
            let dimensions = w.space.dimensions.into_iter();
            let space = match ResetSpace::new(
                dimensions
                    .map(|d| Dimension { name: d.name, unit: d.unit, low: d.low, high: d.high, periodic: d.periodic })
                    .collect(),
            ) {
                Ok(space) => space,
                Err(e) => return Ok(Err(e)),
            };
            Ok(Ok(t::TaskInfo {
                id: w.id,
                name: w.name,
                version: w.version,
                description: w.description,
                space,
                stages: w.stages.into_iter().map(|s| t::Stage { name: s.name, description: s.description }).collect(),
                metric: match w.metric {
                    wt::Metric::Binary => t::Metric::Binary,
                    wt::Metric::Partial(p) => t::Metric::PartialCredit { unit: p.unit, max: p.max },
                },
                table: t::Table { width: w.table.width, depth: w.table.depth },
            }))
        }

        /// The placement; an `Err` is the plugin's rejection.
        pub(super) fn place(
            b: &TaskPlugin,
            s: &mut Store<StoreLimits>,
            state: &[f64],
        ) -> wasmtime::Result<Result<t::Placement, mulligan_core::Error>> {
            let w = match b.mulligan_task_task().call_place(s, &state.to_vec())? {
                Ok(w) => w,
                Err(e) => return Ok(Err(core_error(e))),
            };
            let point = |p: wt::Point| t::Point { x: p.x, y: p.y };
            Ok(Ok(t::Placement {
                objects: w
                    .objects
                    .into_iter()
                    .map(|o| t::PlacedObject {
                        name: o.name,
                        kind: o.kind,
                        pose: t::Pose { x: o.pose.x, y: o.pose.y, z: o.pose.z, yaw: o.pose.yaw },
                        height: o.height,
                        outlines: o.outlines.into_iter().map(|l| l.into_iter().map(point).collect()).collect(),
                    })
                    .collect(),
            }))
        }

        /// The outcome; an `Err` is the plugin's rejection.
        pub(super) fn outcome(
            b: &TaskPlugin,
            s: &mut Store<StoreLimits>,
            events: &[t::StageEvent],
        ) -> wasmtime::Result<Result<t::TaskOutcome, mulligan_core::Error>> {
            let w: Vec<wt::StageEvent> = events
                .iter()
                .map(|e| wt::StageEvent {
                    stage: e.stage,
                    kind: match e.kind {
                        t::EventKind::Reached => wt::EventKind::Reached,
                        t::EventKind::Lost => wt::EventKind::Lost,
                    },
                    time: e.time,
                })
                .collect();
            Ok(b.mulligan_task_task()
                .call_outcome(s, &w)?
                .map(|o| t::TaskOutcome { success: o.success, failed_stage: o.failed_stage, score: o.score })
                .map_err(core_error))
        }
    };
}

/// `mulligan:task@0.1.0` (Mulligan 0.1), which borrows the planner's reset space and errors (frozen
/// with it in `wit/task/0.1.0/deps/planner`).
mod v0_1 {
    wasmtime::component::bindgen!({ path: "../../wit/task/0.1.0", world: "mulligan:task/task-plugin" });
    use exports::mulligan::planner::types as wp;
    use exports::mulligan::task::types as wt;
    adapter!();
}

/// `mulligan:task@0.2.0`, the newest: the package has its own types.
mod v0_2 {
    wasmtime::component::bindgen!({ path: "../../wit/task/0.2.0", world: "mulligan:task/task-plugin" });
    use exports::mulligan::task::types as wp;
    use exports::mulligan::task::types as wt;
    adapter!();
}

/// The WIT package new plugins implement (the SDK's), and every one this host loads (oldest
/// first), each with its adapter module above.
pub use mulligan_core::task::manifest::{TASK_WIT, TASK_WITS};
/// The manifest's file name inside a plugin's folder.
pub const MANIFEST: &str = mulligan_core::task::manifest::FILE;

/// One version's pre-instantiated component.
enum Pre {
    V0_1(v0_1::TaskPluginPre<StoreLimits>),
    V0_2(v0_2::TaskPluginPre<StoreLimits>),
}

/// One version's instance.
enum Bindings {
    V0_1(v0_1::TaskPlugin),
    V0_2(v0_2::TaskPlugin),
}

/// The version of `mulligan:task` whose `task` interface `component` exports, if any.
fn exported_version(engine: &Engine, component: &Component) -> Option<String> {
    component
        .component_type()
        .exports(engine)
        .find_map(|(name, _)| name.strip_prefix("mulligan:task/task@").map(|v| format!("mulligan:task@{v}")))
}

/// A plugin's manifest, `plugin.toml` in its folder.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The task id; must equal the id the component describes.
    pub id: String,
    /// The plugin version; must equal the version the component describes.
    pub version: String,
    /// The WIT package it implements: one of [`TASK_WITS`]; checked against the component.
    pub wit: String,
    /// The component file, relative to the manifest's folder.
    pub component: String,
    /// The sha256 of the component file (hex); checked before loading.
    pub sha256: String,
}

impl Manifest {
    /// Reads and checks `dir/plugin.toml` (fields present, WIT package supported, component
    /// file name inside the folder).
    pub fn read(dir: &Path) -> Result<Self, HostError> {
        let path = dir.join(MANIFEST);
        let name = dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned());
        let err = |message: String| HostError::Manifest { plugin: name.clone(), path: path.clone(), message };
        let bytes = crate::fs::read_bounded(&path, 64 << 10).map_err(|e| err(format!("cannot read: {e}")))?;
        let text = String::from_utf8(bytes).map_err(|e| err(format!("not UTF-8: {e}")))?;
        let m: Manifest = toml::from_str(&text).map_err(|e| err(e.message().to_owned()))?;
        if !valid_id(&m.id) {
            return Err(err(format!("id: {:?} is not a plugin id ([A-Za-z0-9_-]+, at most 64)", m.id)));
        }
        if !TASK_WITS.contains(&m.wit.as_str()) {
            return Err(err(format!("wit: the plugin implements {:?}, this host supports {TASK_WITS:?}", m.wit)));
        }
        let file = Path::new(&m.component);
        if file.components().count() != 1 || file.file_name().is_none() {
            return Err(err(format!("component: {:?} must be a file name in the plugin's folder", m.component)));
        }
        if m.sha256.len() != 64 || !m.sha256.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(err(format!("sha256: {:?} is not 64 hex digits", m.sha256)));
        }
        Ok(m)
    }
}

pub use mulligan_core::task::valid_id;

impl Manifest {
    /// The manifest's text, as `plugin.toml` holds it.
    pub fn to_toml(&self) -> String {
        let m = self;
        mulligan_core::task::manifest::to_toml(
            "`mulligan tasks install`",
            &m.id,
            &m.version,
            &m.wit,
            &m.component,
            &m.sha256,
        )
    }
}

/// Installs the task plugin component `component` into `plugins`: loads it (the WIT world, and
/// a description every check accepts, as any load does), then writes `plugins/ID/ID.wasm` and
/// its manifest with the id and version the component describes and the file's sha256, each
/// file whole or not at all. A plugin of that id already there is replaced. Returns the
/// manifest and the plugin's folder.
pub fn install(component: &Path, plugins: &Path) -> Result<(Manifest, PathBuf), HostError> {
    let name =
        component.file_name().map_or_else(|| component.display().to_string(), |n| n.to_string_lossy().into_owned());
    let load_error = |message: String| HostError::Load { component: name.clone(), message };
    let bytes = crate::fs::read_bounded(component, crate::fs::MAX_COMPONENT_BYTES)
        .map_err(|e| load_error(format!("reading {}: {e}", component.display())))?;
    let host = TaskHost::from_bytes(&bytes, &name, None, Limits::TASK)?;
    let info = host.info();
    let dir = plugins.join(&info.id);
    let manifest = Manifest {
        id: info.id.clone(),
        version: info.version.clone(),
        wit: host.wit.clone(),
        component: format!("{}.wasm", info.id),
        sha256: mulligan_core::hash::sha256_hex(&bytes),
    };
    let write_error = |path: &Path, e: std::io::Error| HostError::Manifest {
        plugin: manifest.id.clone(),
        path: path.to_path_buf(),
        message: format!("cannot write: {e}"),
    };
    std::fs::create_dir_all(&dir).map_err(|e| write_error(&dir, e))?;
    let file = dir.join(&manifest.component);
    crate::fs::write_atomically(&file, &bytes).map_err(|e| write_error(&file, e))?;
    let path = dir.join(MANIFEST);
    crate::fs::write_atomically(&path, manifest.to_toml().as_bytes()).map_err(|e| write_error(&path, e))?;
    Ok((manifest, dir))
}

/// The plugin folders under `plugins` (every sub-folder with a `plugin.toml`), sorted by name.
pub fn discover(plugins: &Path) -> Result<Vec<PathBuf>, HostError> {
    let io = |e: std::io::Error| HostError::Manifest {
        plugin: "*".into(),
        path: plugins.to_path_buf(),
        message: format!("cannot list the plugins folder: {e}"),
    };
    let mut dirs = Vec::new();
    for entry in std::fs::read_dir(plugins).map_err(io)? {
        let path = entry.map_err(io)?.path();
        if path.join(MANIFEST).is_file() {
            dirs.push(path);
        }
    }
    dirs.sort();
    Ok(dirs)
}

/// A loaded task plugin: compiled, its manifest checked, its description validated.
pub struct TaskHost {
    engine: Engine,
    pre: Pre,
    wit: String,
    name: String,
    limits: Limits,
    info: TaskInfo,
}

impl TaskHost {
    /// Loads the plugin in folder `dir`: reads the manifest, checks the component's sha256
    /// against it, compiles (through `cache` if given), and checks that the description is
    /// valid and names the manifest's id and version.
    pub fn from_dir(dir: &Path, cache: Option<&Path>, limits: Limits) -> Result<Self, HostError> {
        let manifest = Manifest::read(dir)?;
        let path = dir.join(&manifest.component);
        let err =
            |message: String| HostError::Manifest { plugin: manifest.id.clone(), path: dir.join(MANIFEST), message };
        let bytes = crate::fs::read_bounded(&path, crate::fs::MAX_COMPONENT_BYTES)
            .map_err(|e| err(format!("component: cannot read {}: {e}", path.display())))?;
        let sha = mulligan_core::hash::sha256_hex(&bytes);
        if !sha.eq_ignore_ascii_case(&manifest.sha256) {
            return Err(err(format!(
                "sha256: {} has sha256 {sha}, the manifest says {} (rebuild with `cargo xtask build-components`)",
                path.display(),
                manifest.sha256
            )));
        }
        // The folder is the id the runner looks plugins up by: a folder holding another task's
        // manifest would load (and draw the cards of) that other task.
        let folder = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if folder != manifest.id {
            return Err(err(format!(
                "id: the manifest says {:?} but the plugin's folder is {folder:?} (a plugin lives in a folder named by its id)",
                manifest.id
            )));
        }
        let host = Self::from_bytes(&bytes, &manifest.id, cache, limits)?;
        if host.wit != manifest.wit {
            return Err(err(format!(
                "wit: the manifest says {:?}, the component implements {:?}",
                manifest.wit, host.wit
            )));
        }
        if host.info.id != manifest.id || host.info.version != manifest.version {
            return Err(err(format!(
                "id/version: the manifest says {} {}, the component describes {} {}",
                manifest.id, manifest.version, host.info.id, host.info.version
            )));
        }
        Ok(host)
    }

    /// Loads a plugin from its bytes (no manifest); `name` names it in errors.
    pub fn from_bytes(bytes: &[u8], name: &str, cache: Option<&Path>, limits: Limits) -> Result<Self, HostError> {
        let (engine, component) = runtime::compile(bytes, name, cache)?;
        let load_error = |message: String| HostError::Load { component: name.into(), message };
        let linker = Linker::new(&engine);
        let wit = exported_version(&engine, &component).ok_or_else(|| {
            load_error(format!("exports: no `mulligan:task/task` interface (this host loads {TASK_WITS:?})"))
        })?;
        let instance_pre = linker.instantiate_pre(&component).map_err(|e| load_error(format!("linking: {e:#}")))?;
        let exports = |e: wasmtime::Error| load_error(format!("exports of {wit}: {e:#}"));
        let pre = match wit.as_str() {
            "mulligan:task@0.1.0" => Pre::V0_1(v0_1::TaskPluginPre::new(instance_pre).map_err(exports)?),
            TASK_WIT => Pre::V0_2(v0_2::TaskPluginPre::new(instance_pre).map_err(exports)?),
            _ => return Err(load_error(format!("exports: {wit}, this host loads {TASK_WITS:?}"))),
        };
        let placeholder = TaskInfo {
            id: String::new(),
            name: String::new(),
            version: String::new(),
            description: String::new(),
            space: ResetSpace::new(vec![Dimension::linear("_", "", 0.0, 1.0)])
                .map_err(|e| load_error(e.to_string()))?,
            stages: Vec::new(),
            metric: Metric::Binary,
            table: Table { width: 1.0, depth: 1.0 },
        };
        let mut host = Self { engine, pre, wit, name: name.into(), limits, info: placeholder };
        host.info = host.instantiate()?.describe()?;
        Ok(host)
    }

    /// The WIT package the component implements (one of [`TASK_WITS`]).
    pub fn wit(&self) -> &str {
        &self.wit
    }

    /// The task's description (validated when the plugin was loaded).
    pub fn info(&self) -> &TaskInfo {
        &self.info
    }

    /// A new instance with its own memory.
    pub fn instantiate(&self) -> Result<TaskPlugin<'_>, HostError> {
        Ok(TaskPlugin { host: self, sandbox: self.fresh()? })
    }

    fn fresh(&self) -> Result<Sandbox<Bindings>, HostError> {
        runtime::fresh(&self.engine, &self.limits, &self.name, |store| match &self.pre {
            Pre::V0_1(pre) => pre.instantiate(store).map(Bindings::V0_1),
            Pre::V0_2(pre) => pre.instantiate(store).map(Bindings::V0_2),
        })
    }
}

/// An instance of a task plugin.
pub struct TaskPlugin<'h> {
    host: &'h TaskHost,
    sandbox: Sandbox<Bindings>,
}

impl TaskPlugin<'_> {
    /// Calls `function` through the instance's version's adapter (`v0_1::place`, ...).
    fn call<T>(
        &mut self,
        function: &'static str,
        v0_1: impl FnOnce(&v0_1::TaskPlugin, &mut Store<StoreLimits>) -> wasmtime::Result<T>,
        v0_2: impl FnOnce(&v0_2::TaskPlugin, &mut Store<StoreLimits>) -> wasmtime::Result<T>,
    ) -> Result<T, HostError> {
        let host = self.host;
        self.sandbox.call(
            &host.name,
            function,
            &host.limits,
            || host.fresh(),
            |b, s| match b {
                Bindings::V0_1(b) => v0_1(b, s),
                Bindings::V0_2(b) => v0_2(b, s),
            },
        )
    }

    fn invalid(&self, function: &'static str, e: mulligan_core::Error) -> HostError {
        HostError::InvalidOutput { component: self.host.name.clone(), function, message: e.to_string() }
    }

    fn rejected(&self, function: &'static str, error: mulligan_core::Error) -> HostError {
        HostError::Rejected { component: self.host.name.clone(), function, error }
    }

    /// The plugin's description, validated.
    pub fn describe(&mut self) -> Result<TaskInfo, HostError> {
        let info = self.call("describe", v0_1::describe, v0_2::describe)?.map_err(|e| self.invalid("describe", e))?;
        t::validate_info(&info).map_err(|e| self.invalid("describe", e))?;
        Ok(info)
    }

    /// Where every object goes for `state`; checked against the task's space first, and the
    /// placement validated against its table.
    pub fn place(&mut self, state: &[f64]) -> Result<Placement, HostError> {
        self.host.info.space.check_state(state, "state").map_err(|e| self.rejected("place", e))?;
        let placement = self
            .call("place", |b, s| v0_1::place(b, s, state), |b, s| v0_2::place(b, s, state))?
            .map_err(|e| self.rejected("place", e))?;
        t::validate_placement(&self.host.info.table, &placement).map_err(|e| self.invalid("place", e))?;
        Ok(placement)
    }

    /// The outcome of an episode with `events`; the events are checked first and the outcome
    /// validated against the task's stages and metric.
    pub fn outcome(&mut self, events: &[StageEvent]) -> Result<TaskOutcome, HostError> {
        t::validate_events(self.host.info.stages.len(), events).map_err(|e| self.rejected("outcome", e))?;
        let outcome = self
            .call("outcome", |b, s| v0_1::outcome(b, s, events), |b, s| v0_2::outcome(b, s, events))?
            .map_err(|e| self.rejected("outcome", e))?;
        t::validate_outcome(&self.host.info, &outcome).map_err(|e| self.invalid("outcome", e))?;
        Ok(outcome)
    }
}

#[cfg(test)]
mod tests {
    use super::Manifest;

    /// The manifest text (written by `mulligan_core::task::manifest::to_toml`, also for xtask)
    /// reads back as TOML field for field, quotes, backslashes and control characters included.
    #[test]
    fn a_written_manifest_reads_back() {
        let m = Manifest {
            id: "peg-row".into(),
            version: "0.1.0-\"rc\"\\1\t".into(),
            wit: super::TASK_WIT.into(),
            component: "peg-row.wasm".into(),
            sha256: "ab".repeat(32),
        };
        let text = m.to_toml();
        assert!(text.starts_with("# Written by `mulligan tasks install`"), "{text}");
        assert_eq!(toml::from_str::<Manifest>(&text).unwrap(), m);
    }
}
