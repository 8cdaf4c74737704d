//! One writer per campaign: [`Store::open`] takes an exclusive lock on `<database>.lock`; a
//! second writer (another `Store` in this process, or another process) gets
//! [`StoreError::Locked`] naming the database and the lock file, while readers still open the
//! campaign. The lock dies with its holder, even when the holder is killed with SIGKILL.
//!
//! The child is this test binary itself, re-run with `MULLIGAN_STORE_LOCK_CHILD` set
//! ([`lock_child_process`] does nothing without it).

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mulligan_store::store::{StoreError, lock_path};
use mulligan_store::{Store, report};
use serde_json::json;

const CHILD_ENV: &str = "MULLIGAN_STORE_LOCK_CHILD";

/// Entry point of the child process: opens the store as its writer, says so, and holds it
/// until killed (at most 20 s). A no-op in a normal test run.
#[test]
fn lock_child_process() {
    if let Some(db) = std::env::var_os(CHILD_ENV) {
        let mut store = Store::open(Path::new(&db)).expect("child: open");
        store.add_arm("child", "m", &json!({})).expect("child: add arm");
        println!("HOLDING {}", std::process::id());
        std::thread::sleep(Duration::from_secs(20));
    }
}

fn expect_locked(db: &Path, result: Result<Store, StoreError>) -> String {
    match result {
        Err(e @ StoreError::Locked { .. }) => {
            let StoreError::Locked { path, lock, .. } = &e else { unreachable!() };
            assert_eq!(path, db);
            assert_eq!(lock, &lock_path(db));
            let msg = e.to_string();
            assert!(msg.contains(&*db.to_string_lossy()) && msg.contains(&*lock.to_string_lossy()), "{msg}");
            msg
        }
        Err(other) => panic!("expected Locked, got {other}"),
        Ok(_) => panic!("a second writer opened {}", db.display()),
    }
}

/// Deleting the lock file while its writer runs lets no second writer in: the database file is
/// locked too.
#[test]
fn a_deleted_lock_file_does_not_admit_a_second_writer() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("campaign.sqlite");
    let mut writer = Store::open(&db).unwrap();
    std::fs::remove_file(lock_path(&db)).unwrap();
    let msg = expect_locked(&db, Store::open(&db));
    assert!(msg.contains("lock file was deleted or replaced"), "{msg}");
    writer.add_arm("ours", "m", &json!({})).unwrap();
    drop(writer);
    // Once the writer is gone the campaign opens again.
    let reopened = Store::open(&db).unwrap();
    assert_eq!(reopened.arms().unwrap().len(), 1);
}

#[test]
fn a_second_writer_in_the_same_process_is_refused_and_readers_still_work() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("campaign.sqlite");
    let mut writer = Store::open(&db).unwrap();
    writer.add_arm("ours", "m", &json!({})).unwrap();
    let msg = expect_locked(&db, Store::open(&db));
    assert!(msg.contains(&format!("held by pid {}", std::process::id())), "{msg}");
    // Readers take no lock, and see the writer's committed rows.
    let reader = Store::open_read_only(&db).unwrap();
    assert_eq!(reader.arms().unwrap().len(), 1);
    assert!(report::episodes_table(&reader, false).is_ok());
    // The writer is unaffected by the refused one.
    writer.add_arm("theirs", "m", &json!({})).unwrap();
    drop(writer);
    // Released on drop: the next writer opens.
    let again = Store::open(&db).unwrap();
    assert_eq!(again.arms().unwrap().len(), 2);
}

#[test]
fn a_writer_in_another_process_is_refused_until_it_dies() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("campaign.sqlite");
    let exe = std::env::current_exe().unwrap();
    let mut child = Command::new(&exe)
        .args(["--exact", "lock_child_process", "--test-threads=1", "--nocapture"])
        .env(CHILD_ENV, &db)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    // Wait (bounded) for the child to hold the lock.
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.contains("HOLDING") {
                let _ = tx.send(line);
            }
        }
    });
    let line = rx.recv_timeout(Duration::from_secs(20));
    if line.is_err() {
        let _ = child.kill();
        panic!("the child never reported holding the lock");
    }
    let msg = expect_locked(&db, Store::open(&db));
    assert!(msg.contains(&format!("held by pid {pid}")), "{msg}");
    let reader = Store::open_read_only(&db).unwrap();
    assert_eq!(reader.arms().unwrap()[0].name, "child");
    drop(reader);
    child.kill().unwrap(); // SIGKILL: no destructor runs, the kernel drops the lock
    child.wait().unwrap();
    let t = Instant::now();
    let store = Store::open(&db).unwrap();
    assert!(t.elapsed() < Duration::from_secs(5));
    assert_eq!(store.arms().unwrap().len(), 1);
}
