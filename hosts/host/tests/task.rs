//! The task plugins through the host: every installed plugin loads from its manifest, imports
//! nothing and gives exactly what the same code gives natively; bad manifests and deliberately
//! broken plugins (an endless loop, unbounded allocation, invalid outputs, a panic) are each
//! stopped with an error naming the plugin and the field, and the host carries on.

mod common;

use mulligan_core::sobol::sobol;
use mulligan_core::task::{EventKind, StageEvent};
use mulligan_host::task::{Manifest, discover};
use mulligan_host::{HostError, Limits, TaskHost};
use mulligan_task_sdk::Task;

fn installed(id: &str) -> TaskHost {
    TaskHost::from_dir(&common::plugins_dir().join(id), None, Limits::TASK).unwrap_or_else(|e| panic!("{id}: {e}"))
}

/// Component vs native: description, placements of 300 Sobol states plus the corners, outcomes.
fn parity(task: &impl Task, id: &str) {
    let host = installed(id);
    let native = task.describe();
    assert_eq!(host.info(), &native, "{id}: describe");
    let mut plugin = host.instantiate().unwrap();
    for state in sobol(&native.space, 11, 0, 300).unwrap() {
        assert_eq!(plugin.place(&state).unwrap(), task.place(&state).unwrap(), "{id}: place({state:?})");
    }
    let n = native.stages.len() as u32;
    for k in 0..=n {
        let events: Vec<StageEvent> =
            (0..k).map(|s| StageEvent { stage: s, kind: EventKind::Reached, time: f64::from(s) }).collect();
        assert_eq!(
            plugin.outcome(&events).unwrap(),
            task.outcome(&native, &events).unwrap(),
            "{id}: outcome({events:?})"
        );
    }
}

#[test]
fn every_installed_plugin_is_found_and_imports_nothing() {
    let dirs = discover(&common::plugins_dir()).unwrap();
    let ids: Vec<String> = dirs.iter().map(|d| Manifest::read(d).unwrap().id).collect();
    for id in ["insert-marker", "route-cable", "square-broad", "square-narrow", "thread-nut"] {
        assert!(ids.iter().any(|i| i == id), "{id} is not installed: {ids:?}");
    }
    for dir in dirs {
        let m = Manifest::read(&dir).unwrap();
        let (is_component, imports) = common::component_imports(&std::fs::read(dir.join(&m.component)).unwrap());
        assert!(is_component && imports.is_empty(), "{}: component {is_component}, imports {imports:?}", m.id);
    }
}

#[test]
fn components_match_the_native_tasks() {
    parity(&mulligan_task_square::SquareNarrow, "square-narrow");
    parity(&mulligan_task_square::SquareBroad, "square-broad");
    parity(&mulligan_task_thread_nut::ThreadNut, "thread-nut");
    parity(&mulligan_task_insert_marker::InsertMarker, "insert-marker");
    parity(&mulligan_task_route_cable::RouteCable, "route-cable");
}

#[test]
fn states_and_events_are_checked_before_the_plugin_sees_them() {
    let host = installed("square-broad");
    let mut plugin = host.instantiate().unwrap();
    let e = plugin.place(&[0.0, 0.0, 0.0, 0.0]).unwrap_err();
    assert!(matches!(&e, HostError::Rejected { error, .. } if error.field() == "state"), "{e}");
    let e = plugin.place(&[0.5, 0.0, 0.0, 0.0, 0.0]).unwrap_err();
    assert!(matches!(&e, HostError::Rejected { error, .. } if error.field() == "state[0]"), "{e}");
    let e = plugin.outcome(&[StageEvent { stage: 2, kind: EventKind::Reached, time: 1.0 }]).unwrap_err();
    assert!(matches!(&e, HostError::Rejected { error, .. } if error.field() == "events[0].stage"), "{e}");
    assert!(plugin.place(&[0.0, 0.0, 0.0, 0.2, 0.0]).is_ok(), "the instance still works");
}

/// A copy of an installed plugin's folder in a temporary directory, to break.
fn copy_plugin(id: &str) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    let from = common::plugins_dir().join(id);
    let to = tmp.path().join(id);
    std::fs::create_dir(&to).unwrap();
    for entry in std::fs::read_dir(&from).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), to.join(entry.file_name())).unwrap();
    }
    tmp
}

fn manifest_error(dir: &std::path::Path) -> String {
    match TaskHost::from_dir(dir, None, Limits::TASK) {
        Err(e @ HostError::Manifest { .. }) => e.to_string(),
        Err(e) => panic!("expected a manifest error, got {e}"),
        Ok(_) => panic!("loaded a broken plugin from {}", dir.display()),
    }
}

#[test]
fn manifests_are_checked_before_loading() {
    let tmp = copy_plugin("thread-nut");
    let dir = tmp.path().join("thread-nut");
    let manifest = dir.join("plugin.toml");
    let good = std::fs::read_to_string(&manifest).unwrap();
    assert!(TaskHost::from_dir(&dir, None, Limits::TASK).is_ok());

    // A component that is not the one the manifest hashed.
    let wasm = dir.join("thread-nut.wasm");
    let mut bytes = std::fs::read(&wasm).unwrap();
    bytes.push(0);
    std::fs::write(&wasm, &bytes).unwrap();
    let e = manifest_error(&dir);
    assert!(e.contains("plugin thread-nut") && e.contains("sha256:"), "{e}");
    bytes.pop();
    std::fs::write(&wasm, &bytes).unwrap();

    let cases = [
        (good.replace("mulligan:task@0.2.0", "mulligan:task@9.0.0"), "wit:"),
        (
            good.replace("mulligan:task@0.2.0", "mulligan:task@0.1.0"),
            "wit: the manifest says \"mulligan:task@0.1.0\", the component implements \"mulligan:task@0.2.0\"",
        ),
        (good.replace("version = \"0.1.0\"", "version = \"0.2.0\""), "id/version:"),
        (
            good.replace("id = \"thread-nut\"", "id = \"square-broad\""),
            "id: the manifest says \"square-broad\" but the plugin's folder is \"thread-nut\"",
        ),
        (good.replace("component = \"thread-nut.wasm\"", "component = \"../thread-nut.wasm\""), "component:"),
        (good.replace("component = \"thread-nut.wasm\"", "component = \"missing.wasm\""), "component: cannot read"),
        (good.lines().filter(|l| !l.starts_with("sha256")).collect::<Vec<_>>().join("\n"), "sha256"),
        (format!("{good}\nextra = 1\n"), "extra"),
        ("id = [".into(), "plugin.toml"),
    ];
    for (text, expected) in cases {
        std::fs::write(&manifest, &text).unwrap();
        let e = manifest_error(&dir);
        assert!(e.contains(expected), "{expected:?} not in {e:?}\nmanifest:\n{text}");
    }
    std::fs::write(&manifest, &good).unwrap();
    // A whole plugin in a folder named otherwise: the runner would look it up by the folder.
    let other = tmp.path().join("square-broad");
    std::fs::rename(&dir, &other).unwrap();
    assert!(
        manifest_error(&other)
            .contains("id: the manifest says \"thread-nut\" but the plugin's folder is \"square-broad\"")
    );
    std::fs::rename(&other, &dir).unwrap();
    // A component file that is a FIFO (reading it would block for good) or a folder.
    std::fs::remove_file(&wasm).unwrap();
    assert!(std::process::Command::new("mkfifo").arg(&wasm).status().unwrap().success());
    let e = manifest_error(&dir);
    assert!(e.contains("component: cannot read") && e.contains("not a regular file"), "{e}");
    std::fs::remove_file(&wasm).unwrap();
    std::fs::remove_file(&manifest).unwrap();
    assert!(std::process::Command::new("mkfifo").arg(&manifest).status().unwrap().success());
    assert!(manifest_error(&dir).contains("not a regular file"));
    std::fs::remove_file(&manifest).unwrap();
    assert!(manifest_error(&dir).contains("cannot read"));
}

/// The compiled-component cache is verified before wasmtime deserializes it: a flipped byte or a
/// truncated file is recompiled (and replaced), never executed.
#[test]
fn a_corrupted_component_cache_is_recompiled_not_run() {
    let cache = tempfile::tempdir().unwrap();
    let dir = common::plugins_dir().join("square-broad");
    let first = TaskHost::from_dir(&dir, Some(cache.path()), Limits::TASK).unwrap();
    let files: Vec<_> = std::fs::read_dir(cache.path()).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let good = std::fs::read(&files[0]).unwrap();
    let state = [0.0, 0.0, 0.0, 0.2, 0.0];
    let want = first.instantiate().unwrap().place(&state).unwrap();
    let mut flipped = good.clone();
    let middle = flipped.len() / 2;
    flipped[middle] ^= 0x40;
    for broken in [flipped, good[..good.len() / 3].to_vec(), b"garbage".to_vec(), Vec::new()] {
        std::fs::write(&files[0], &broken).unwrap();
        let host = TaskHost::from_dir(&dir, Some(cache.path()), Limits::TASK).expect("recompiled");
        assert_eq!(host.instantiate().unwrap().place(&state).unwrap(), want);
        assert_eq!(std::fs::read(&files[0]).unwrap(), good, "the cache file is replaced by a good one");
    }
    assert_eq!(std::fs::read_dir(cache.path()).unwrap().count(), 1, "no temporary files left");
}

fn misbehaving() -> TaskHost {
    let bytes = std::fs::read(common::component("test-misbehaving-task")).unwrap();
    let limits = Limits { fuel_per_call: 200_000_000, memory_bytes: 64 << 20, ..Limits::TASK };
    TaskHost::from_bytes(&bytes, "test-misbehaving", None, limits).unwrap()
}

#[test]
fn broken_plugins_are_stopped_and_the_host_carries_on() {
    let host = misbehaving();
    let mut plugin = host.instantiate().unwrap();
    let valid = [0.5, 0.05];
    let good = plugin.place(&valid).unwrap();
    let mode = |m: f64| [m + 0.5, 0.05];
    type Check = fn(&HostError) -> bool;
    let cases: [(f64, &str, Check); 7] = [
        (1.0, "infinite loop", |e| matches!(e, HostError::OutOfFuel { function: "place", .. })),
        (2.0, "unbounded allocation", |e| matches!(e, HostError::Trap { function: "place", .. })),
        (
            3.0,
            "NaN pose",
            |e| matches!(e, HostError::InvalidOutput { message, .. } if message.contains("objects[0].pose.x")),
        ),
        (
            4.0,
            "off the table",
            |e| matches!(e, HostError::InvalidOutput { message, .. } if message.contains("objects[0].outlines[0]") && message.contains("off the")),
        ),
        (5.0, "panic", |e| matches!(e, HostError::Trap { function: "place", .. })),
        (
            6.0,
            "duplicate names",
            |e| matches!(e, HostError::InvalidOutput { message, .. } if message.contains("objects[1].name")),
        ),
        (
            7.0,
            "the plugin's own error",
            |e| matches!(e, HostError::Rejected { error, .. } if error.field() == "state[1]"),
        ),
    ];
    for (m, what, check) in cases {
        let e = plugin.place(&mode(m)).unwrap_err();
        assert!(check(&e), "{what}: {e}");
        assert!(e.to_string().contains("component test-misbehaving: place"), "{what}: {e}");
        // Unharmed: the same instance (replaced after a trap) answers the next call correctly.
        assert_eq!(plugin.place(&valid).unwrap(), good, "after {what}");
    }
    let at = |time: f64| [StageEvent { stage: 0, kind: EventKind::Reached, time }];
    for (time, field) in [(13.0, "outcome.failed_stage"), (14.0, "outcome.score"), (15.0, "outcome.failed_stage")] {
        let e = plugin.outcome(&at(time)).unwrap_err();
        assert!(matches!(&e, HostError::InvalidOutput { message, .. } if message.contains(field)), "{time}: {e}");
    }
    assert_eq!(plugin.outcome(&at(1.0)).unwrap().failed_stage, Some(1));
}

#[test]
fn an_invalid_description_fails_the_load() {
    let bytes = std::fs::read(common::component("test-bad-describe-task")).unwrap();
    let e = TaskHost::from_bytes(&bytes, "test-bad-describe", None, Limits::TASK).err().expect("must not load");
    let text = e.to_string();
    assert!(text.contains("component test-bad-describe: describe") && text.contains("stages[1].name"), "{text}");
}

#[test]
fn a_plugin_of_the_frozen_0_1_contract_loads_through_its_adapter() {
    let component = common::component("test-legacy-task");
    let bytes = std::fs::read(&component).unwrap();
    let host = TaskHost::from_bytes(&bytes, "test-legacy", None, Limits::TASK).unwrap();
    assert_eq!(host.wit(), "mulligan:task@0.1.0");
    let info = host.info();
    assert_eq!(
        (info.id.as_str(), info.space.dimensions()[0].high, info.stages[0].name.as_str()),
        ("test-legacy", 0.2, "pushed")
    );
    let mut plugin = host.instantiate().unwrap();
    let placement = plugin.place(&[0.1]).unwrap();
    assert_eq!((placement.objects[0].pose.x, placement.objects[0].outlines[0].len()), (0.1, 4));
    let e = plugin.place(&[-0.1]).unwrap_err();
    assert!(matches!(&e, HostError::Rejected { error, .. } if error.to_string().contains("state[0]")), "{e}");
    let reached = [StageEvent { stage: 0, kind: EventKind::Reached, time: 1.0 }];
    assert!(plugin.outcome(&reached).unwrap().success);
    assert_eq!(plugin.outcome(&[]).unwrap().failed_stage, Some(0));
    // Installed, its manifest says which contract it implements, and it loads from there.
    let tmp = tempfile::tempdir().unwrap();
    let (manifest, dir) = mulligan_host::task::install(&component, tmp.path()).unwrap();
    assert_eq!(manifest.wit, "mulligan:task@0.1.0");
    assert_eq!(TaskHost::from_dir(&dir, None, Limits::TASK).unwrap().info(), info);
}

/// A released contract is never edited (a change is a new version folder and a new adapter):
/// the frozen 0.1 WIT and the planner types it borrows are pinned by their sha256.
#[test]
fn the_released_contract_is_frozen() {
    for (file, sha) in [
        ("task.wit", "6ebfe0dffda9c7b621e01a091cdb43bda095ecd21e365ee464dee061a75c5eb0"),
        ("deps/planner/types.wit", "6f6058bee1ba66a1c09ce3ce9f823bef38ad44a14317639588750a5b8fd449af"),
    ] {
        let path = format!("{}/../../wit/task/0.1.0/{file}", env!("CARGO_MANIFEST_DIR"));
        let wit = std::fs::read(&path).unwrap();
        assert_eq!(
            mulligan_core::hash::sha256_hex(&wit),
            sha,
            "wit/task/0.1.0/{file} is released: add wit/task/NEXT/ and an adapter in hosts/host/src/task.rs instead"
        );
    }
}
