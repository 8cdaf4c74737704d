//! `mulligan episodes` and `mulligan show EPISODE` on a campaign recorded with `mulligan-store`
//! (no planner component needed).

use std::process::{Command, Output};

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_store::store::NewEpisode;
use mulligan_store::{Outcome, Record, Recorder, RecorderOptions, Store};
use serde_json::json;

fn mulligan(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mulligan")).args(args).output().expect("mulligan starts")
}

#[test]
fn lists_and_shows_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("campaign.sqlite");
    let mut store = Store::open(&db).unwrap();
    let arm = store.add_arm("ours", "mulligan", &json!({})).unwrap();
    let round = store.add_round(0, "").unwrap();
    let e = NewEpisode {
        round,
        arm,
        purpose: EpisodePurpose::Demo,
        pick: None,
        block: None,
        initial_state: json!([0.5]),
        mcap_path: dir.path().join("demo.mcap").to_string_lossy().into_owned(),
    };
    let mut rec = Recorder::start(&mut store, &e, "t", "1", &RecorderOptions::default()).unwrap();
    for step in 0..4 {
        rec.record(step, Record::Action { step, source: FrameSource::Human, values: vec![0.0] }).unwrap();
    }
    rec.finish(&mut store, &Outcome { success: true, failed_stage: None, score: None, duration_s: 0.2 }).unwrap();
    drop(store);
    let db_s = db.to_str().unwrap();

    let out = mulligan(&["episodes", "--campaign", db_s]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    let row: Vec<&str> = text.lines().nth(1).unwrap().split_whitespace().collect();
    assert_eq!(&row[..8], ["1", "0", "ours", "demo", "demo", "finished", "success", "4"], "{text}");

    let out = mulligan(&["show", "1", "--campaign", db_s]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("(matches)") && text.contains("/mulligan/action"), "{text}");

    // Bad input exits 2 with one line.
    for args in [&["show", "9", "--campaign", db_s][..], &["episodes", "--campaign", "/nonexistent/c.sqlite"]] {
        let out = mulligan(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}
