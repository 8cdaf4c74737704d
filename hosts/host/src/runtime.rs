//! What every hosted component shares: the engine configuration (fuel and a wall clock), the
//! per-call [`Limits`], the cache of precompiled artifacts, and [`Sandbox`], which runs one
//! export under the limits and replaces the instance after a trap.

use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::time::Duration;

use sha2::{Digest, Sha256};
use wasmtime::component::Component;
use wasmtime::{Config, Engine, Store, StoreLimits, StoreLimitsBuilder, Trap};

use crate::HostError;

/// Per-call limits of a component.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Fuel (≈ wasm instructions) one call may use.
    pub fuel_per_call: u64,
    /// The most linear memory the instance may grow to, in bytes.
    pub memory_bytes: usize,
    /// The longest one call may take by the clock (a backstop behind the fuel, which bounds the
    /// work but not a machine too loaded to do it), measured in [`TICK`]s.
    pub wall_time_per_call: Duration,
}

impl Default for Limits {
    /// 2·10^11 fuel (minutes of work: far above any legitimate call), 2 GiB of memory, and
    /// 30 minutes by the clock.
    fn default() -> Self {
        Self { fuel_per_call: 200_000_000_000, memory_bytes: 2 << 30, wall_time_per_call: Duration::from_secs(1800) }
    }
}

impl Limits {
    /// The defaults for task plugins, whose calls are small: 10^9 fuel (about a second),
    /// 256 MiB of memory and a minute by the clock.
    pub const TASK: Limits =
        Limits { fuel_per_call: 1_000_000_000, memory_bytes: 256 << 20, wall_time_per_call: Duration::from_secs(60) };

    /// The clock limit in ticks of the engine's epoch (at least one).
    fn ticks(&self) -> u64 {
        (self.wall_time_per_call.as_millis() / TICK.as_millis()).max(1).try_into().unwrap_or(u64::MAX)
    }
}

/// How often an engine's epoch advances: the resolution of [`Limits::wall_time_per_call`].
pub const TICK: Duration = Duration::from_millis(50);

/// An engine that meters fuel and is interrupted by its epoch, and `bytes` compiled by it
/// (through the cache if there is one). A thread advances the engine's epoch every [`TICK`]
/// while the engine lives.
pub(crate) fn compile(bytes: &[u8], name: &str, cache: Option<&Path>) -> Result<(Engine, Component), HostError> {
    let load_error = |message: String| HostError::Load { component: name.into(), message };
    let mut config = Config::new();
    config.consume_fuel(true);
    config.epoch_interruption(true);
    let engine = Engine::new(&config).map_err(|e| load_error(format!("engine: {e}")))?;
    let weak = engine.weak();
    std::thread::Builder::new()
        .name(format!("{name} clock"))
        .spawn(move || {
            while let Some(engine) = weak.upgrade() {
                engine.increment_epoch();
                drop(engine);
                std::thread::sleep(TICK);
            }
        })
        .map_err(|e| load_error(format!("starting its clock: {e}")))?;
    let component = match cache {
        Some(dir) => cached_component(&engine, bytes, dir, name)?,
        None => Component::new(&engine, bytes).map_err(|e| load_error(format!("compiling: {e:#}")))?,
    };
    Ok((engine, component))
}

/// The most core instances (and memories, and tables) one component instance may hold.
pub const MAX_INSTANCES: usize = 16;
/// The most elements a table may grow to.
pub const MAX_TABLE_ELEMENTS: usize = 1 << 16;

/// A store with the memory limit, the caps above, and the fuel and time of one call.
pub(crate) fn new_store(engine: &Engine, limits: &Limits, name: &str) -> Result<Store<StoreLimits>, HostError> {
    // Besides the memory: caps on what an instance may create (our components need one or two of
    // each), so a malicious one cannot make thousands of tables or instances.
    let store_limits = StoreLimitsBuilder::new()
        .memory_size(limits.memory_bytes)
        .instances(MAX_INSTANCES)
        .memories(MAX_INSTANCES)
        .tables(MAX_INSTANCES)
        .table_elements(MAX_TABLE_ELEMENTS)
        .trap_on_grow_failure(true)
        .build();
    let mut store = Store::new(engine, store_limits);
    store.limiter(|l| l);
    store
        .set_fuel(limits.fuel_per_call)
        .map_err(|e| HostError::Load { component: name.into(), message: format!("fuel: {e}") })?;
    store.set_epoch_deadline(limits.ticks());
    Ok(store)
}

/// A fresh instance: a new store with the limits, instantiated by `instantiate` (the bindings'
/// `Pre::instantiate`); a failure names the component.
pub(crate) fn fresh<B>(
    engine: &Engine,
    limits: &Limits,
    name: &str,
    instantiate: impl FnOnce(&mut Store<StoreLimits>) -> wasmtime::Result<B>,
) -> Result<Sandbox<B>, HostError> {
    let mut store = new_store(engine, limits, name)?;
    let bindings = instantiate(&mut store)
        .map_err(|e| HostError::Load { component: name.into(), message: format!("instantiating: {e:#}") })?;
    Ok(Sandbox::new(store, bindings))
}

/// The first bytes of a cache file: this format, then the artifact's sha256, then the artifact.
const CACHE_MAGIC: &[u8; 8] = b"MULCWAS1";

/// Why a cache file without [`CACHE_MAGIC`] is not used.
const OLD_FORMAT: &str = "not a Mulligan cache file (or one of an older format)";

/// The artifact inside a cache file's bytes, if they are whole: the magic, and a sha256 that
/// matches (a truncated, flipped or foreign file is refused before wasmtime sees it).
fn verified_artifact(file: &[u8]) -> Result<&[u8], &'static str> {
    let rest = file.strip_prefix(CACHE_MAGIC).ok_or(OLD_FORMAT)?;
    if rest.len() < 32 {
        return Err("truncated");
    }
    let (hash, artifact) = rest.split_at(32);
    if Sha256::digest(artifact).as_slice() != hash {
        return Err("its checksum does not match (corrupted)");
    }
    Ok(artifact)
}

/// Compiles `bytes`, or loads the artifact compiled earlier by an engine with the same
/// configuration. The key is the component's sha256 and the engine's compatibility hash.
///
/// The cache is never trusted blindly: a file is deserialized only when its checksum matches
/// (wasmtime then checks the engine version and configuration itself); anything else is logged
/// as a warning, recompiled and replaced. Files are written whole or not at all (a temporary
/// file, fsynced, renamed into place).
fn cached_component(engine: &Engine, bytes: &[u8], dir: &Path, name: &str) -> Result<Component, HostError> {
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    engine.precompile_compatibility_hash().hash(&mut hasher);
    let key = mulligan_core::hash::sha256_hex(bytes);
    let path: PathBuf = dir.join(format!("{key}-{:016x}.cwasm", hasher.finish()));
    // Read into memory rather than mapping the file: a mapped file rewritten by another process
    // would fault this one.
    match crate::fs::read_bounded(&path, crate::fs::MAX_COMPONENT_BYTES * 8) {
        Ok(file) => match verified_artifact(&file) {
            // SAFETY: the artifact is byte for byte one this function serialized (its sha256,
            // written beside it, matches) for exactly these component bytes and this engine
            // configuration, whose compatibility wasmtime checks again while loading.
            Ok(artifact) => match unsafe { Component::deserialize(engine, artifact) } {
                Ok(c) => return Ok(c),
                Err(e) => log::warn!("component cache {}: cannot load ({e}); recompiling", path.display()),
            },
            // A file from before the checksum (an upgrade) is replaced quietly; one that is
            // damaged is worth a warning.
            Err(why @ OLD_FORMAT) => log::debug!("component cache {}: {why}; recompiling", path.display()),
            Err(why) => log::warn!("component cache {}: {why}; recompiling", path.display()),
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => log::warn!("component cache {}: {e}; recompiling", path.display()),
    }
    let component = Component::new(engine, bytes)
        .map_err(|e| HostError::Load { component: name.into(), message: format!("compiling: {e:#}") })?;
    let artifact = component
        .serialize()
        .map_err(|e| HostError::Load { component: name.into(), message: format!("serializing: {e:#}") })?;
    let cache_error = |source| HostError::Cache { path: path.clone(), source };
    std::fs::create_dir_all(dir).map_err(cache_error)?;
    let mut file = Vec::with_capacity(CACHE_MAGIC.len() + 32 + artifact.len());
    file.extend_from_slice(CACHE_MAGIC);
    file.extend_from_slice(&Sha256::digest(&artifact));
    file.extend_from_slice(&artifact);
    crate::fs::write_atomically(&path, &file).map_err(cache_error)?;
    Ok(component)
}

/// One live instance: its store, its bindings, and whether a trap has left it unusable.
pub(crate) struct Sandbox<B> {
    pub(crate) store: Store<StoreLimits>,
    pub(crate) bindings: B,
    poisoned: bool,
}

impl<B> Sandbox<B> {
    pub(crate) fn new(store: Store<StoreLimits>, bindings: B) -> Self {
        Self { store, bindings, poisoned: false }
    }

    /// Runs `f` with a full tank of fuel and the whole clock limit, on a fresh instance (from
    /// `fresh`) if the last call trapped. A trap, running out of fuel or out of time becomes a
    /// [`HostError`] naming `component` and `function`, and marks this instance for replacement.
    pub(crate) fn call<T>(
        &mut self,
        component: &str,
        function: &'static str,
        limits: &Limits,
        fresh: impl FnOnce() -> Result<Sandbox<B>, HostError>,
        f: impl FnOnce(&B, &mut Store<StoreLimits>) -> wasmtime::Result<T>,
    ) -> Result<T, HostError> {
        if self.poisoned {
            *self = fresh()?;
        }
        self.store.set_fuel(limits.fuel_per_call).map_err(|e| HostError::Trap {
            component: component.into(),
            function,
            message: format!("setting fuel: {e}"),
        })?;
        self.store.set_epoch_deadline(limits.ticks());
        f(&self.bindings, &mut self.store).map_err(|e| {
            // A trapped instance cannot be entered again: replace it before the next call.
            self.poisoned = true;
            match e.downcast_ref::<Trap>() {
                Some(Trap::OutOfFuel) => {
                    HostError::OutOfFuel { component: component.into(), function, limit: limits.fuel_per_call }
                }
                Some(Trap::Interrupt) => {
                    HostError::OutOfTime { component: component.into(), function, limit: limits.wall_time_per_call }
                }
                _ => HostError::Trap { component: component.into(), function, message: format!("{e:#}") },
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_whole_cache_files_yield_an_artifact() {
        let artifact = b"artifact bytes".as_slice();
        let mut file = CACHE_MAGIC.to_vec();
        file.extend_from_slice(&Sha256::digest(artifact));
        file.extend_from_slice(artifact);
        assert_eq!(verified_artifact(&file), Ok(artifact));
        let mut flipped = file.clone();
        *flipped.last_mut().unwrap() ^= 1;
        assert!(verified_artifact(&flipped).is_err());
        assert!(verified_artifact(&file[..file.len() - 1]).is_err());
        assert!(verified_artifact(&file[..20]).is_err());
        assert!(verified_artifact(artifact).is_err(), "an unwrapped artifact (an older cache)");
    }
}

/// A hostile component against the store's caps and the clock: hand-written components (WAT)
/// that try to exceed each cap, or never return.
#[cfg(test)]
mod hostile {
    use wasmtime::component::{Instance, Linker};

    use super::*;

    /// `text` compiled as the hosts compile, and instantiated in a store made as theirs are.
    fn instantiate(text: &str, limits: &Limits) -> Result<Sandbox<Instance>, HostError> {
        let bytes = wat::parse_str(text).expect("valid WAT");
        let (engine, component) = compile(&bytes, "hostile", None)?;
        fresh(&engine, limits, "hostile", |store| Linker::new(&engine).instantiate(store, &component))
    }

    /// Calls the component's `run: func() -> s32`.
    fn run(sandbox: &mut Sandbox<Instance>, limits: &Limits) -> Result<i32, HostError> {
        let never =
            || -> Result<Sandbox<Instance>, HostError> { unreachable!("the first call is on a fresh instance") };
        sandbox.call("hostile", "run", limits, never, |instance, store| {
            let run = instance.get_typed_func::<(), (i32,)>(&mut *store, "run")?;
            let (value,) = run.call(&mut *store, ())?;
            Ok(value)
        })
    }

    /// A component whose `run` lifts `body` (a core function returning i32) of a module with
    /// `items` besides it, instantiated `instances` times.
    fn component(items: &str, body: &str, instances: usize) -> String {
        let copies: String = (0..instances).map(|i| format!("(core instance $i{i} (instantiate $m))\n")).collect();
        format!(
            "(component
               (core module $m {items} (func (export \"run\") (result i32) {body}))
               {copies}
               (func (export \"run\") (result s32) (canon lift (core func $i0 \"run\"))))"
        )
    }

    #[test]
    fn a_well_behaved_component_runs() {
        let limits = Limits::TASK;
        let mut sandbox = instantiate(&component("", "(i32.const 7)", MAX_INSTANCES), &limits).unwrap();
        assert_eq!(run(&mut sandbox, &limits).unwrap(), 7);
    }

    #[test]
    fn more_instances_than_the_cap_are_refused() {
        let e = instantiate(&component("", "(i32.const 7)", MAX_INSTANCES + 1), &Limits::TASK).err().expect("refused");
        assert!(matches!(&e, HostError::Load { message, .. } if message.contains("resource limit exceeded")), "{e}");
    }

    #[test]
    fn more_tables_or_memories_than_the_cap_are_refused() {
        for item in ["(table 1 funcref)", "(memory 1)"] {
            assert!(instantiate(&component(&item.repeat(MAX_INSTANCES), "(i32.const 7)", 1), &Limits::TASK).is_ok());
            let items = item.repeat(MAX_INSTANCES + 1);
            let e = instantiate(&component(&items, "(i32.const 7)", 1), &Limits::TASK).err().expect("refused");
            assert!(matches!(&e, HostError::Load { message, .. } if message.contains("count too high")), "{item}: {e}");
        }
    }

    #[test]
    fn a_table_grown_past_the_cap_traps() {
        let limits = Limits::TASK;
        let grow = |n: usize| format!("(table.grow 0 (ref.null func) (i32.const {n}))");
        let mut sandbox =
            instantiate(&component("(table 1 funcref)", &grow(MAX_TABLE_ELEMENTS - 1), 1), &limits).unwrap();
        assert_eq!(run(&mut sandbox, &limits).unwrap(), 1, "grown to the cap (the old size is returned)");
        let mut sandbox = instantiate(&component("(table 1 funcref)", &grow(MAX_TABLE_ELEMENTS), 1), &limits).unwrap();
        let e = run(&mut sandbox, &limits).unwrap_err();
        assert!(matches!(&e, HostError::Trap { function: "run", .. }), "{e}");
    }

    #[test]
    fn an_endless_call_with_fuel_to_spare_is_stopped_by_the_clock() {
        let limits = Limits { fuel_per_call: u64::MAX, wall_time_per_call: Duration::from_millis(300), ..Limits::TASK };
        let spin = "(loop $l (br $l)) (i32.const 0)";
        let mut sandbox = instantiate(&component("", spin, 1), &limits).unwrap();
        let started = std::time::Instant::now();
        let e = run(&mut sandbox, &limits).unwrap_err();
        assert!(matches!(&e, HostError::OutOfTime { function: "run", .. }), "{e}");
        assert!(e.to_string().contains("took longer than its limit of 300ms"), "{e}");
        // Stopped by the clock, not by something else much later (a generous bound: shared machines).
        assert!(started.elapsed() < Duration::from_secs(60), "{:?}", started.elapsed());
    }
}
