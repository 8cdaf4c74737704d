//! A permission error is reported clearly, naming the file, and loses nothing already written.
//!
//! Everything here runs as root, and root ignores file modes, so the child runs as an
//! unprivileged user: as root the test re-runs this binary under `setpriv --reuid=65534
//! --regid=65534 --clear-groups` (user `nobody`); as any other user it runs the child directly.
//! The child owns the campaign directory but not `readonly/` (mode 0755, owned by the parent):
//! it records one episode, then fails to start one whose file is in `readonly/`, fails to
//! export there, and fails to open another user's campaign (`theirs/`) as its writer. The parent then checks the errors and that the campaign is intact.
//!
//! The child is this test binary itself, re-run with `MULLIGAN_STORE_PERMISSION_CHILD` set
//! ([`permission_child_process`] does nothing without it).
#![cfg(unix)]

use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::Command;

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_store::export::export;
use mulligan_store::recorder::{RecordError, file_sha256};
use mulligan_store::store::{EpisodeStatus, NewEpisode};
use mulligan_store::{Outcome, Record, Recorder, RecorderOptions, Store};
use serde_json::json;

const CHILD_ENV: &str = "MULLIGAN_STORE_PERMISSION_CHILD";
const NOBODY: u32 = 65534;

/// The effective uid, from `/proc/self/status` (`Uid: real effective saved fs`).
fn euid() -> u32 {
    let status = std::fs::read_to_string("/proc/self/status").expect("read /proc/self/status");
    status
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|s| s.parse().ok())
        .expect("no Uid line in /proc/self/status")
}

fn new_episode(store: &mut Store, path: &Path) -> NewEpisode {
    let arm = match store.arms().unwrap().first() {
        Some(a) => a.id,
        None => store.add_arm("ours", "m", &json!({})).unwrap(),
    };
    let round = match store.rounds().unwrap().first() {
        Some(r) => r.id,
        None => store.add_round(0, "").unwrap(),
    };
    NewEpisode {
        round,
        arm,
        purpose: EpisodePurpose::Demo,
        pick: None,
        block: None,
        initial_state: json!(0),
        mcap_path: path.to_string_lossy().into_owned(),
    }
}

fn child(root: &Path) {
    println!("UID {}", euid());
    // The premise: this process cannot write into readonly/.
    if std::fs::write(root.join("readonly/probe"), b"x").is_ok() {
        println!("PREMISE FAILED: the child can write into readonly/");
        return;
    }
    let mut store = Store::open(root.join("campaign/campaign.sqlite")).expect("child: open");
    let e = new_episode(&mut store, &root.join("campaign/ok.mcap"));
    let mut rec = Recorder::start(&mut store, &e, "t", "1", &RecorderOptions::default()).expect("child: start ok");
    for step in 0..5 {
        rec.record(step, Record::Observation { step, values: vec![1.0, 2.0] }).expect("child: record");
        rec.record(step, Record::Action { step, source: FrameSource::Human, values: vec![0.5] })
            .expect("child: record");
    }
    let outcome = Outcome { success: true, failed_stage: None, score: None, duration_s: 1.0 };
    rec.finish(&mut store, &outcome).expect("child: finish ok");
    let e = new_episode(&mut store, &root.join("readonly/denied.mcap"));
    match Recorder::start(&mut store, &e, "t", "1", &RecorderOptions::default()) {
        Ok(_) => println!("NO START ERROR"),
        Err(err @ RecordError::Io { .. }) => println!("START ERROR: {err}"),
        Err(other) => println!("OTHER START ERROR: {other}"),
    }
    match export(&store, &root.join("readonly/export")) {
        Ok(_) => println!("NO EXPORT ERROR"),
        Err(err) => println!("EXPORT ERROR: {err}"),
    }
    // Another user's campaign: opening it as its writer fails on the lock file.
    match Store::open(root.join("theirs/campaign.sqlite")) {
        Ok(_) => println!("NO OPEN ERROR"),
        Err(err) => println!("OPEN ERROR: {err}"),
    }
}

/// Entry point of the child process; a no-op in a normal test run.
#[test]
fn permission_child_process() {
    if let Some(dir) = std::env::var_os(CHILD_ENV) {
        child(Path::new(&dir));
    }
}

#[test]
fn a_permission_error_names_the_file_and_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    std::fs::set_permissions(root, std::fs::Permissions::from_mode(0o755)).unwrap();
    std::fs::create_dir(root.join("campaign")).unwrap();
    std::fs::create_dir(root.join("readonly")).unwrap();
    std::fs::set_permissions(root.join("readonly"), std::fs::Permissions::from_mode(0o755)).unwrap();
    std::fs::create_dir(root.join("theirs")).unwrap();
    let theirs = root.join("theirs/campaign.sqlite");
    drop(Store::open(&theirs).unwrap());
    std::fs::remove_file(root.join("theirs/campaign.sqlite.lock")).unwrap();
    let theirs_sha = file_sha256(&theirs).unwrap().0;
    let exe = std::env::current_exe().unwrap();
    let args = ["--exact", "permission_child_process", "--test-threads=1", "--nocapture"];
    let as_root = euid() == 0;
    let mut cmd = if as_root {
        // The child must not be root; it owns the campaign directory, not readonly/.
        std::os::unix::fs::chown(root.join("campaign"), Some(NOBODY), Some(NOBODY)).unwrap();
        let mut c = Command::new("setpriv");
        c.args([&format!("--reuid={NOBODY}"), &format!("--regid={NOBODY}"), "--clear-groups", "--"]).arg(&exe);
        c
    } else {
        // Not root: file modes apply to this user already; readonly/ is made read-only.
        for d in ["readonly", "theirs"] {
            std::fs::set_permissions(root.join(d), std::fs::Permissions::from_mode(0o555)).unwrap();
        }
        Command::new(&exe)
    };
    let out = cmd.args(args).env(CHILD_ENV, root).output().unwrap_or_else(|e| {
        panic!("cannot run the unprivileged child (as root this test needs `setpriv`, util-linux): {e}")
    });
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "child failed ({}):\n{stdout}\n{stderr}", out.status);
    let line = |prefix: &str| stdout.lines().find_map(|l| l.find(prefix).map(|i| l[i..].to_owned()));
    let uid: u32 = line("UID ").and_then(|l| l[4..].trim().parse().ok()).expect("the child printed its uid");
    assert_ne!(uid, 0, "the child ran as root: file modes would not apply");
    assert!(line("PREMISE FAILED").is_none(), "{stdout}");

    let denied = root.join("readonly/denied.mcap");
    let start = line("START ERROR: ").unwrap_or_else(|| panic!("no start error:\n{stdout}"));
    assert!(start.contains(&*denied.to_string_lossy()), "the error names the file: {start}");
    assert!(start.contains("create") && start.contains("Permission denied"), "{start}");
    let exp = line("EXPORT ERROR: ").unwrap_or_else(|| panic!("no export error:\n{stdout}"));
    assert!(exp.contains(&*root.join("readonly").to_string_lossy()) && exp.contains("Permission denied"), "{exp}");

    let open = line("OPEN ERROR: ").unwrap_or_else(|| panic!("no open error:\n{stdout}"));
    assert!(open.contains(&*root.join("theirs/campaign.sqlite.lock").to_string_lossy()), "{open}");
    assert!(open.contains("Permission denied"), "{open}");
    assert_eq!(file_sha256(&theirs).unwrap().0, theirs_sha, "the other campaign is untouched");

    // Nothing already written is lost, nothing half-made is left.
    let store = Store::open(root.join("campaign/campaign.sqlite")).unwrap();
    assert!(store.aborted_on_open().is_empty() && store.quarantined_on_open().is_empty());
    let eps = store.episodes().unwrap();
    assert_eq!(eps.len(), 1, "no row for the episode that could not start");
    assert_eq!(eps[0].status, EpisodeStatus::Finished);
    let sha = &eps[0].finished.as_ref().unwrap().outcome.mcap_sha256;
    assert_eq!(&file_sha256(Path::new(&eps[0].mcap_path)).unwrap().0, sha);
    let intents: i64 = store.connection().query_row("SELECT count(*) FROM file_intents", [], |r| r.get(0)).unwrap();
    assert_eq!(intents, 0);
    assert_eq!(std::fs::read_dir(root.join("readonly")).unwrap().count(), 0);
    eprintln!("child uid {uid}\n{start}\n{exp}\n{open}");
}
