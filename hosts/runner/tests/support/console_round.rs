//! The console's end-to-end round, shared by `tests/console.rs` (the checks) and
//! `benches/console.rs` (the timings over more episodes): the simulated Franka node in its
//! `--no-labels` mode (with a schematic camera), `mulligan campaign run --console` on a tiny
//! `franka-ros2` campaign of two arms, and `tests/browser/console.mjs` driving the page in
//! headless Chromium. The caller is already in its own network namespace.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use mulligan_store::store::{Episode, Store};
use serde_json::Value;

use super::common::{self, Peer, domain};

/// The episodes' horizon (20 ms steps): each episode runs 0.8 s before its Outcome screen.
pub const HORIZON: u64 = 40;

fn built(var: &str, folder: &str) -> PathBuf {
    std::env::var_os(var).map(PathBuf::from).unwrap_or_else(|| common::root().join("target").join(folder))
}

fn sim_franka() -> PathBuf {
    if let Some(p) = std::env::var_os("MULLIGAN_SIM_FRANKA") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().expect("test binary path");
    exe.parent().and_then(|d| d.parent()).expect("target folder").join("mulligan-sim-franka")
}

fn config(domain: u16, budget: u32, evaluation: u32) -> String {
    format!(
        r#"
name = "console-e2e"
task = "square-broad"
robot = "franka-ros2"
seed = 11
arms = ["hg-dagger", "hg-dagger+mulligan"]
rounds = 1
budget = {budget}
evaluation = {evaluation}
promotion_cap = 1
candidates = 64
hardness_bias = 0.0
horizon_steps = {HORIZON}

[policy]
best_of_n = 1
rerank_from_round = 1
horizon = 8
exec_horizon = 4
ddim_steps = 4

[train]
actor_steps = 20
critic_steps = 1
batch = 32
hidden = [16, 16]

[ros2]
domain_id = {domain}
loopback = true
control_period_ms = 20
state_timeout_ms = 500
reset_timeout_s = 60
base_frame = "table"

[[ros2.cameras]]
name = "top"
topic = "/camera/top/image_raw"
compressed = false
"#
    )
}

/// What a round left behind.
pub struct Round {
    /// The browser script's JSON line.
    pub report: Value,
    /// The campaign's standard error (the JSON progress log).
    pub log: String,
    /// The store's episodes, in run order.
    pub episodes: Vec<Episode>,
    /// The campaign folder (kept until the round is dropped).
    pub dir: PathBuf,
    _tmp: tempfile::TempDir,
}

/// A campaign running with its console, and the simulated Franka it drives.
pub struct Running {
    /// The campaign process.
    pub campaign: Peer,
    /// Its console.
    pub url: String,
    /// The campaign folder.
    pub dir: PathBuf,
    /// The simulated Franka.
    pub node: Peer,
    /// What holds the folder.
    pub tmp: tempfile::TempDir,
}

/// Starts the node and `mulligan campaign run --console` on a campaign of `arms` (a TOML list)
/// with `budget` demonstrations and collection episodes per arm and `evaluation` states.
pub fn start(budget: u32, evaluation: u32, arms: &str, domain_offset: u16, seconds: u64) -> Running {
    let d = domain(domain_offset);
    let tmp = tempfile::tempdir().expect("tempdir");
    let cfg = tmp.path().join("campaign.toml");
    let text = config(d, budget, evaluation)
        .replace(r#"arms = ["hg-dagger", "hg-dagger+mulligan"]"#, &format!("arms = {arms}"));
    std::fs::write(&cfg, text).expect("write the config");
    // The node takes its domain, topics and frames from the campaign's [ros2] table.
    let mut node = Command::new(sim_franka());
    node.arg("--ros2").arg(&cfg).args(["--seed", "3", "--horizon", &HORIZON.to_string()]);
    node.args(["--objects", "nut,peg", "--seconds", &(seconds + 30).to_string(), "--no-labels"]);
    node.args(["--schematic-camera", "top"]);
    let mut node = Peer::spawn(node, "mulligan-sim-franka");
    node.wait_for(Duration::from_secs(10), "ready", |v| v["topic"] == "ready");
    let dir = tmp.path().join("campaign");
    let (campaign, url) = resume(&dir, Some(&cfg));
    Running { campaign, url, dir, node, tmp }
}

/// `mulligan campaign run --console` on `dir` (created from `config` if given) and its URL.
pub fn resume(dir: &Path, config: Option<&Path>) -> (Peer, String) {
    let mut run = Command::new(env!("CARGO_BIN_EXE_mulligan"));
    // A long undo window: the page undoes one label on purpose, and a loaded machine must not
    // send it first (Enter sends each label at once).
    run.args(["campaign", "run", "--progress", "json", "--console", "127.0.0.1:0", "--undo-seconds", "30", "--dir"]);
    run.arg(dir);
    if let Some(c) = config {
        run.arg("--config").arg(c);
    }
    run.env("MULLIGAN_PLUGINS", built("MULLIGAN_PLUGINS", "plugins"))
        .env("MULLIGAN_PLANNER_WASM", built("MULLIGAN_COMPONENTS", "components").join("planner.wasm"))
        .env("XDG_CACHE_HOME", std::env::temp_dir().join("mulligan-campaign-test-cache"))
        .env("MULLIGAN_LOG", "info");
    let mut campaign = Peer::spawn(run, "mulligan campaign run");
    let url = wait_for_url(&mut campaign, "\"event\":\"console\"");
    (campaign, url)
}

/// Runs `tests/browser/console.mjs` on `url` (screenshots and traffic to `screens`); its JSON
/// line. `die_after`: the page dies once the episode after that many labels is running.
pub fn browse(url: &str, screens: &Path, seconds: u64, die_after: Option<usize>, campaign: &Peer) -> Value {
    let browser = common::root().join("tests/browser");
    let mut cmd = Command::new(std::env::var_os("MULLIGAN_NODE").unwrap_or_else(|| "node".into()));
    cmd.arg(browser.join("console.mjs")).arg(url).arg(screens).current_dir(&browser);
    cmd.env("MULLIGAN_BROWSER_SECONDS", seconds.to_string());
    if let Some(n) = die_after {
        cmd.env("MULLIGAN_BROWSER_DIE_AFTER", n.to_string());
    }
    let out = cmd
        .output()
        .expect("run node tests/browser/console.mjs (Node.js and `npm ci` in tests/browser: cargo xtask setup)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the browser script failed:\n{stdout}\n{}\ncampaign:\n{}",
        String::from_utf8_lossy(&out.stderr),
        campaign.stderr()
    );
    serde_json::from_str(stdout.trim().lines().last().unwrap_or("")).expect("the script's JSON line")
}

/// Waits for `campaign` to complete by itself; its log.
pub fn complete(campaign: &mut Peer) -> String {
    let deadline = Instant::now() + Duration::from_secs(60);
    while campaign.running() {
        assert!(Instant::now() < deadline, "the campaign did not finish:\n{}", campaign.stderr());
        std::thread::sleep(Duration::from_millis(100));
    }
    let log = campaign.stderr();
    assert!(log.contains("\"event\":\"finished\""), "the campaign did not complete:\n{log}");
    log
}

/// The campaign's episodes, in run order.
pub fn episodes(dir: &Path) -> Vec<Episode> {
    Store::open_read_only(dir.join("campaign.sqlite")).expect("store").episodes().expect("episodes")
}

/// Runs the two-arm round to its end: `budget` demonstrations and collection episodes per arm,
/// `evaluation` states; screenshots and the traffic log go to `screens`.
pub fn run(budget: u32, evaluation: u32, screens: &Path, seconds: u64) -> Round {
    let mut r = start(budget, evaluation, r#"["hg-dagger", "hg-dagger+mulligan"]"#, 60, seconds);
    let report = browse(&r.url, screens, seconds, None, &r.campaign);
    let log = complete(&mut r.campaign);
    let episodes = episodes(&r.dir);
    drop(r.node);
    Round { report, log, episodes, dir: r.dir, _tmp: r.tmp }
}

/// The console URL a `mulligan` process announced on stderr (a JSON line holding `marker`, or
/// the `operator console: URL` line).
pub fn wait_for_url(p: &mut Peer, marker: &str) -> String {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let err = p.stderr();
        let found = err.lines().find_map(|l| {
            if l.contains(marker) {
                let v: Value = serde_json::from_str(l).ok()?;
                return v["url"].as_str().map(str::to_owned);
            }
            l.strip_prefix("operator console: ").map(|u| u.trim().to_owned())
        });
        if let Some(u) = found {
            return u;
        }
        assert!(p.running(), "the process stopped before its console started:\n{err}");
        assert!(Instant::now() < deadline, "no console address:\n{err}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The `q` quantile of `v` (nearest rank).
pub fn percentile(v: &[f64], q: f64) -> f64 {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        return f64::NAN;
    }
    s[((s.len() - 1) as f64 * q).round() as usize]
}

/// The console's timings (from the campaign's log and the page), printed against the robot's
/// control period: the console's part of Ready → first command and of outcome click → next
/// card on screen, beside the robot's or the runner's part. Returns (Ready, outcome) console
/// parts in ms.
pub fn timings(round: &Round) -> (Vec<f64>, Vec<f64>) {
    let timings = round
        .log
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .find(|v| v["event"] == "console-timings")
        .expect("the console's timings in the log");
    let ms = |v: &Value| -> Vec<f64> {
        v.as_array().map(|a| a.iter().filter_map(Value::as_f64).collect()).unwrap_or_default()
    };
    let t = &timings["timings"];
    let period = t["control_period_ms"].as_f64().unwrap_or(f64::NAN);
    let ready_console = ms(&t["ready_console_ms"]);
    let ready_robot = ms(&t["ready_robot_ms"]);
    let outcome_console = ms(&t["outcome_console_ms"]);
    let outcome_runner = ms(&t["outcome_runner_ms"]);
    // The console's part of "outcome → next card": the label's way out, and the card's way in.
    let cards = ms(&round.report["card_delays_ms"]);
    let card_in: Vec<f64> = cards.iter().skip(1).copied().collect();
    let row = |what: &str, console: &[f64], other: &[f64], whose: &str| {
        eprintln!(
            "{what:<34} console p50 {:6.1} ms p99 {:6.1} ms · {whose} p50 {:6.1} ms p99 {:6.1} ms · control period {period:.0} ms · goal: console < 50 ms at p99: {}",
            percentile(console, 0.5),
            percentile(console, 0.99),
            percentile(other, 0.5),
            percentile(other, 0.99),
            if percentile(console, 0.99) < 50.0 { "met" } else { "NOT met" }
        );
    };
    eprintln!(
        "console timings over {} episodes (one machine, browser and runner clocks shared):",
        round.episodes.len()
    );
    row("Ready → first command", &ready_console, &ready_robot, "robot");
    let outcome_total: Vec<f64> = outcome_console.iter().zip(&card_in).map(|(a, b)| a + b).collect();
    row("outcome click → next card", &outcome_total, &outcome_runner, "runner");
    (ready_console, outcome_total)
}
