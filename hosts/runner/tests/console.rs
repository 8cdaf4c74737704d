//! The operator console end to end, in a real headless browser: a `franka-ros2` campaign round
//! (two demonstrations, one round of two arms: train, evaluate two states each, collect two
//! supervised episodes each) against the simulated Franka node in its `--no-labels` mode — it
//! confirms no reset and labels no outcome — so the campaign moves only by what the test does in
//! the page (`tests/browser/console.mjs`): Ready (Space, once a double click), Counterfactual
//! (C), an outcome label (S or a stage key, once undone and relabelled), Enter, Pause (P) once.
//! It checks:
//!
//! - the store's outcomes and failed stages, episode by episode, equal what was clicked, and a
//!   counterfactual demonstration was run (the Mulligan arm acts on the operator's C);
//! - **blinding**: no arm or method name (nor a pick reason that would betray one) in any HTTP
//!   response or WebSocket frame the pages received;
//! - a second console (tablet size) is read-only and its forged action is refused; a reloaded
//!   page gets the current episode; Pause holds the campaign between episodes; the episode's
//!   camera shows on the Running screen;
//! - `mulligan console --dir` on the finished campaign serves it read-only;
//! - screenshots of each screen at laptop and tablet sizes are written (to
//!   `target/console-screens/`), and the console's timings are printed against the control period.
//!
//! Needs what `campaign_ros2.rs` needs, plus Node.js with `tests/browser`'s `playwright-core` and
//! Debian's `chromium-headless-shell` (both installed by `cargo xtask setup`).

#[path = "../../../plugins/robots/franka-ros2/tests/common/mod.rs"]
mod common;
#[path = "support/console_round.rs"]
mod console_round;
#[path = "support/http.rs"]
mod http;

use std::process::Command;
use std::time::{Duration, Instant};

use common::{Peer, in_netns};
use mulligan_core::episode::EpisodePurpose;
use mulligan_store::store::EpisodeStatus;
use serde_json::Value;

/// Names that would unblind the console: the arms' and methods' names and Alg. 2's pick reasons.
const FORBIDDEN: &[&str] = &["hg-dagger", "hil-idql", "+mulligan", "mulligan-no-cf", "promoted", "coverage", "uniform"];

#[test]
fn an_operator_runs_a_round_from_the_console_in_a_real_browser() {
    if in_netns("an_operator_runs_a_round_from_the_console_in_a_real_browser") {
        return;
    }
    let t0 = Instant::now();
    let screens = common::root().join("target/console-screens");
    let _ = std::fs::remove_dir_all(&screens);
    let round = console_round::run(2, 2, &screens, 180);
    let (report, episodes) = (&round.report, &round.episodes);

    // What was clicked is what the store holds, episode by episode (in run order).
    let labels = report["labels"].as_array().expect("labels");
    assert_eq!(labels.len(), episodes.len(), "{report}\n{episodes:?}");
    let stages = ["grasp", "insert"];
    for (e, l) in episodes.iter().zip(labels) {
        assert_eq!(e.status, EpisodeStatus::Finished, "{e:?}");
        let fin = e.finished.as_ref().expect("finished");
        assert_eq!(e.purpose.as_str(), l["purpose"].as_str().unwrap_or(""), "{l} vs {e:?}");
        assert_eq!(fin.outcome.success, l["success"].as_bool().unwrap_or(false), "{l} vs {:?}", fin.outcome);
        let clicked = l["stage"].as_u64().map(|k| stages[k as usize].to_owned());
        assert_eq!(fin.outcome.failed_stage, clicked, "{l} vs {:?}", fin.outcome);
    }
    let n = |p: EpisodePurpose| episodes.iter().filter(|e| e.purpose == p).count();
    assert_eq!((n(EpisodePurpose::Demo), n(EpisodePurpose::Evaluation)), (2, 4), "{episodes:?}");
    assert!(n(EpisodePurpose::Counterfactual) >= 1, "no counterfactual demonstration ran: {episodes:?}");
    assert_eq!(n(EpisodePurpose::Collection) + n(EpisodePurpose::Counterfactual), 4, "{episodes:?}");
    // The cycle of labels covered a success and both stages.
    for stage in [0, 1] {
        assert!(labels.iter().any(|l| l["stage"] == stage), "{report}");
    }
    assert!(labels.iter().any(|l| l["success"] == true), "{report}");

    // Blinding: nothing the console sent names an arm, a method or an Alg. 2 reason.
    let traffic = std::fs::read_to_string(screens.join("traffic.jsonl")).expect("traffic.jsonl");
    let records: Vec<Value> = traffic.lines().map(|l| serde_json::from_str(l).expect("a traffic line")).collect();
    assert!(records.len() > 20, "too little traffic recorded ({} records)", records.len());
    let evaluation =
        records.iter().filter(|r| r["body"].as_str().is_some_and(|b| b.contains("\"phase\":\"evaluate\""))).count();
    assert!(evaluation > 5, "only {evaluation} evaluation-phase frames recorded");
    for r in &records {
        let text = r.to_string().to_lowercase();
        for word in FORBIDDEN {
            assert!(
                !text.contains(word),
                "the console revealed {word:?}: {}",
                text.chars().take(400).collect::<String>()
            );
        }
    }

    // The second console: read-only, its forged action refused.
    let second = &report["second_console"];
    assert!(second["role"].as_str().unwrap_or("").contains("Read-only"), "{second}");
    assert_eq!(second["abort_disabled"], true, "{second}");
    assert_eq!(second["forged"]["status"], 403, "{second}");
    // A reload shows the same episode; Pause held the campaign; the camera reached the page.
    assert_eq!(report["reloaded"]["before"], report["reloaded"]["after"], "{report}");
    assert!(report["paused"]["held_ms"].as_f64().is_some_and(|t| t >= 1000.0), "{report}");
    assert_eq!(report["paused"]["title"], "Paused", "{report}");
    assert_eq!(report["camera"]["width"], 96, "{report}");
    assert_eq!(report["camera"]["name"], "top", "{report}");

    for name in ["setup-laptop", "setup-tablet", "running-laptop", "running-tablet", "outcome-laptop", "pending-laptop"]
    {
        let p = screens.join(format!("{name}.png"));
        assert!(std::fs::metadata(&p).is_ok_and(|m| m.len() > 5_000), "no screenshot {}", p.display());
    }

    let (ready, outcome) = console_round::timings(&round);
    assert_eq!(ready.len(), episodes.len(), "one Ready per episode");
    assert!(!outcome.is_empty());

    // `mulligan console --dir`: the finished campaign, read-only, its episodes blinded.
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_mulligan"));
    cmd.args(["console", "--bind", "127.0.0.1:0", "--seconds", "30", "--dir"]).arg(&round.dir).env(
        "MULLIGAN_PLUGINS",
        std::env::var_os("MULLIGAN_PLUGINS").unwrap_or_else(|| common::root().join("target/plugins").into()),
    );
    let mut ro = Peer::spawn(cmd, "mulligan console");
    let url = console_round::wait_for_url(&mut ro, "\"event\":\"console\"");
    let state = http::get(&format!("{url}api/state"));
    let v: Value = serde_json::from_str(&state).expect("the state JSON");
    assert_eq!((v["live"].as_bool(), v["screen"].as_str()), (Some(false), Some("read-only")), "{v}");
    assert_eq!((v["round"].as_u64(), v["phase"].as_str()), (Some(1), Some("collect")), "{v}");
    assert_eq!((v["done"].as_u64(), v["total"].as_u64()), (Some(4), Some(4)), "{v}");
    assert_eq!(v["recent"].as_array().map(Vec::len), Some(8), "{v}");
    assert!(v["recent"].to_string().contains("method-"), "{v}");
    for word in FORBIDDEN {
        assert!(!state.contains(word), "the read-only console revealed {word:?}: {state}");
    }
    drop(ro);
    eprintln!("done in {:?}", t0.elapsed());
}

/// A console that dies mid-episode leaves the campaign waiting (the episode runs to its horizon,
/// then waits for the label); the runner killed then marks the episode aborted when the campaign
/// is reopened, and a new console resumes the campaign from that episode's initial state to the
/// end. Nothing recorded before is lost.
#[test]
fn a_console_that_dies_leaves_the_campaign_waiting_and_it_resumes() {
    if in_netns("a_console_that_dies_leaves_the_campaign_waiting_and_it_resumes") {
        return;
    }
    let screens = std::env::temp_dir().join("mulligan-console-fault");
    let console_round::Running { campaign, url, dir, node: _node, tmp: _tmp } =
        console_round::start(1, 1, r#"["hg-dagger"]"#, 61, 120);
    // One demonstration labelled; the page dies while the evaluation episode runs.
    let first = console_round::browse(&url, &screens, 120, Some(1), &campaign);
    assert_eq!(first["labels"].as_array().map(Vec::len), Some(1), "{first}");
    assert_eq!(first["died_in"]["purpose"], "evaluation", "{first}");
    // The episode runs out its horizon, then the campaign waits for a label that does not come.
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        let v: Value = serde_json::from_str(&http::get(&format!("{url}api/state"))).expect("state");
        if v["screen"] == "outcome" {
            break;
        }
        assert!(Instant::now() < deadline, "the episode never asked for its outcome: {v}");
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(2));
    let mut campaign = campaign;
    assert!(campaign.running(), "the campaign stopped without its label:\n{}", campaign.stderr());
    let v: Value = serde_json::from_str(&http::get(&format!("{url}api/state"))).expect("state");
    assert_eq!(v["screen"], "outcome", "{v}");
    let before = console_round::episodes(&dir);
    assert_eq!(before.len(), 2, "{before:?}");
    assert_eq!(before[0].status, EpisodeStatus::Finished);
    assert_eq!(before[1].status, EpisodeStatus::InFlight);
    // The runner is killed (SIGKILL) while it waits.
    drop(campaign);
    let (mut campaign, url) = console_round::resume(&dir, None);
    let second = console_round::browse(&url, &screens, 120, None, &campaign);
    console_round::complete(&mut campaign);
    let after = console_round::episodes(&dir);
    // The demonstration kept; the evaluation aborted and run again from its state; then the rest.
    assert_eq!(after[0], before[0], "the finished demonstration changed");
    assert_eq!(after[1].status, EpisodeStatus::Aborted, "{:?}", after[1]);
    assert_eq!(after[2].pick, after[1].pick, "the aborted episode was not run again");
    let labels = second["labels"].as_array().expect("labels");
    assert_eq!(labels.len(), after.len() - 2, "{second}");
    // Both runs logged to the campaign's file.
    let log = std::fs::read_to_string(dir.join("campaign.log")).expect("campaign.log");
    assert_eq!(log.matches("INFO  mulligan::campaign: running campaign \"console-e2e\"").count(), 2, "{log}");
    for (e, l) in after[2..].iter().zip(labels) {
        assert_eq!(e.status, EpisodeStatus::Finished, "{e:?}");
        let fin = e.finished.as_ref().expect("finished");
        assert_eq!(fin.outcome.success, l["success"].as_bool().unwrap_or(false), "{l} vs {e:?}");
    }
}
