//! A write error while recording (the disk "fills": the child runs with a file-size limit,
//! `ulimit -f`, and SIGXFSZ ignored, so writes past it fail with EFBIG as they would with
//! ENOSPC) is reported clearly, naming the file, and loses nothing already written: earlier
//! episodes stay intact, the failing one is marked aborted with the error, and its file is
//! readable up to the failure.
//!
//! The child is this test binary itself, re-run with `MULLIGAN_STORE_DISK_FULL_CHILD` set
//! ([`disk_full_child_process`] does nothing without it).
#![cfg(unix)]

use std::path::Path;
use std::process::Command;

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_store::recorder::file_sha256;
use mulligan_store::store::{EpisodeStatus, NewEpisode};
use mulligan_store::{Outcome, Record, Recorder, RecorderOptions, Store};
use serde_json::json;

const CHILD_ENV: &str = "MULLIGAN_STORE_DISK_FULL_CHILD";
/// The file-size limit of the child, KiB (`ulimit -f` units in bash).
const LIMIT_KIB: u64 = 512;

fn episode(dir: &Path, store: &mut Store, name: &str) -> NewEpisode {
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
        purpose: EpisodePurpose::Collection,
        pick: None,
        block: None,
        initial_state: json!(name),
        mcap_path: dir.join(format!("{name}.mcap")).to_string_lossy().into_owned(),
    }
}

/// Records `steps` frames of incompressible data. On a failed send it still calls `finish`,
/// which returns the writer's error (and marks the episode aborted).
fn record(store: &mut Store, e: &NewEpisode, steps: u64) -> Result<(), String> {
    // A small byte budget: the sender waits on the writer often, so a writer that dies must
    // release it (else this would hang).
    let opts = RecorderOptions { chunk_size: 16 << 10, max_queued_bytes: 32 << 10, ..Default::default() };
    let mut rec = Recorder::start(store, e, "t", "1", &opts).map_err(|e| e.to_string())?;
    let mut x = 0x9e37_79b9_7f4a_7c15_u64;
    let mut send_error = None;
    for step in 0..steps {
        let values: Vec<f64> = (0..64)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 11) as f64 / (1u64 << 53) as f64
            })
            .collect();
        let sent = rec
            .record(step, Record::Observation { step, values })
            .and_then(|()| rec.record(step, Record::Action { step, source: FrameSource::Policy, values: vec![0.0] }));
        if let Err(e) = sent {
            send_error = Some(e.to_string());
            break;
        }
    }
    let outcome = Outcome { success: true, failed_stage: None, score: None, duration_s: 1.0 };
    match rec.finish(store, &outcome) {
        Ok(_) => send_error.map_or(Ok(()), Err),
        Err(e) => Err(format!("{e} (send: {})", send_error.as_deref().unwrap_or("ok"))),
    }
}

fn child(dir: &Path) {
    let mut store = Store::open(dir.join("campaign.sqlite")).expect("child: open store");
    let small = episode(dir, &mut store, "small");
    record(&mut store, &small, 20).expect("child: the small episode fits");
    let big = episode(dir, &mut store, "big");
    // ~1.3 KiB of JSON per step: 4000 steps are ~10x the limit.
    match record(&mut store, &big, 4000) {
        Ok(()) => println!("NO ERROR"),
        Err(e) => println!("ERROR: {e}"),
    }
}

/// Entry point of the child process; a no-op in a normal test run.
#[test]
fn disk_full_child_process() {
    if let Some(dir) = std::env::var_os(CHILD_ENV) {
        child(Path::new(&dir));
    }
}

#[test]
fn a_write_error_is_reported_and_loses_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    let out = Command::new("bash")
        .arg("-c")
        .arg(format!("trap '' XFSZ; ulimit -f {LIMIT_KIB} && exec \"$0\" \"$@\""))
        .arg(&exe)
        .args(["--exact", "disk_full_child_process", "--test-threads=1", "--nocapture"])
        .env(CHILD_ENV, dir.path())
        .output()
        .expect("cannot run bash");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "child failed ({}):\n{stdout}\n{stderr}", out.status);
    let line =
        stdout.lines().find_map(|l| l.find("ERROR: ").or_else(|| l.find("NO ERROR")).map(|i| &l[i..])).unwrap_or("");
    let big = dir.path().join("big.mcap");
    assert!(line.starts_with("ERROR: "), "expected a write error, got {line:?}\n{stdout}\n{stderr}");
    assert!(line.contains(&*big.to_string_lossy()), "the error names the file: {line}");

    let store = Store::open(dir.path().join("campaign.sqlite")).unwrap();
    assert!(store.aborted_on_open().is_empty(), "the child marked its failed episode itself");
    let eps = store.episodes().unwrap();
    assert_eq!(eps.len(), 2);
    let small = &eps[0];
    assert_eq!(small.status, EpisodeStatus::Finished);
    let sha = &small.finished.as_ref().unwrap().outcome.mcap_sha256;
    assert_eq!(&file_sha256(Path::new(&small.mcap_path)).unwrap().0, sha, "the earlier episode is intact");
    let failed = &eps[1];
    assert_eq!(failed.status, EpisodeStatus::Aborted);
    let reason = failed.abort_reason.as_deref().unwrap();
    assert!(reason.contains("File too large") || reason.contains("No space"), "{reason}");
    // The failed file stopped near the limit and is readable up to its last complete chunk.
    let len = std::fs::metadata(&big).unwrap().len();
    assert!(len <= LIMIT_KIB * 1024, "{len}");
    let bytes = std::fs::read(&big).unwrap();
    let readable = mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
        .unwrap()
        .take_while(Result::is_ok)
        .count();
    assert!(readable > 100, "only {readable} messages readable from {len} bytes");
    eprintln!("write error: {line}\nabort reason: {reason}\n{readable} messages readable from {len} bytes");
}
