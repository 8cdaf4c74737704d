//! `mulligan campaign run` with `robot = "franka-ros2"`: a tiny campaign of one Mulligan arm
//! (round 0's two demonstrations, then one round: train, evaluate on two states, collect two
//! supervised episodes, one of them a counterfactual demonstration when the operator asks for
//! one) driven through ROS 2 against the simulated Franka node (`mulligan-sim-franka`) in its
//! own process, on its own DDS domain, bound to loopback, in a private network namespace where
//! `unshare -n` is permitted, with topic names, QoS, frames and teleoperation scales that are not
//! the defaults (the node started from the campaign's own `[ros2]` table); first `mulligan robot
//! check` with mismatching QoS must name the topics and the settings. The node is killed once
//! mid-campaign and restarted; the run that loses it is resumed. It checks the run completes
//! (what the loss interrupted aborted and run again from its initial state), that every episode of every purpose
//! was recorded through ROS 2 (robot state and commands in each MCAP; demonstrations all human,
//! evaluations all policy, collection with human frames: the simulated operator took over
//! through the SpaceMouse topics), and that every MCAP reads back in Python
//! (`tests/python/read_episode.py --counts`) with the frame counts the store holds. Timing
//! over ROS 2 is not reproducible, so the test asserts what holds for any run.
//!
//! The node binary is `MULLIGAN_SIM_FRANKA` (set by `cargo xtask test`), else
//! `mulligan-sim-franka` beside the test's target folder (`cargo test --workspace` builds it for
//! the franka crate's own tests; alone: `cargo build -p mulligan-franka-ros2 --bin
//! mulligan-sim-franka`). Needs what `tests/campaign.rs` needs (components, plugins, ONNX
//! Runtime, MuJoCo) and the venv's Python with `mcap`.

#[path = "../../../plugins/robots/franka-ros2/tests/common/mod.rs"]
mod common;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{Peer, domain, in_netns};
use mulligan_core::episode::EpisodePurpose;
use mulligan_store::store::{EpisodeStatus, Store};
use serde_json::Value;

/// The episodes' horizon, the runner's and the node's (20 ms steps: 4 s at most). Longer than
/// the simulated operator's stall limit (120 steps), so a policy that goes nowhere is taken over.
const HORIZON: u64 = 200;

fn built(var: &str, folder: &str) -> PathBuf {
    std::env::var_os(var).map(PathBuf::from).unwrap_or_else(|| common::root().join("target").join(folder))
}

/// The simulated Franka node's binary.
fn sim_franka() -> PathBuf {
    if let Some(p) = std::env::var_os("MULLIGAN_SIM_FRANKA") {
        return PathBuf::from(p);
    }
    // target/debug/deps/campaign_ros2-HASH -> target/debug/mulligan-sim-franka
    let exe = std::env::current_exe().expect("test binary path");
    let p = exe.parent().and_then(|d| d.parent()).expect("target folder").join("mulligan-sim-franka");
    assert!(
        p.is_file(),
        "no {} (set MULLIGAN_SIM_FRANKA, or `cargo build -p mulligan-franka-ros2 --bin mulligan-sim-franka`)",
        p.display()
    );
    p
}

fn config(domain: u16) -> String {
    format!(
        r#"
name = "tiny-ros2"
task = "square-broad"
robot = "franka-ros2"
seed = 5
arms = ["hg-dagger+mulligan"]
rounds = 1
budget = 2
evaluation = 2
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
actor_steps = 40
critic_steps = 1
batch = 64
hidden = [32, 32]

[ros2]
domain_id = {domain}
loopback = true
control_period_ms = 20
state_timeout_ms = 500
reset_timeout_s = 30
base_frame = "table"

# Not franka_ros2's names, QoS or scales: the node is started from this same table.
[ros2.topics]
ee_pose = "/lab/franka/ee_pose"
joint_states = "/lab/franka/joint_states"
ee_target = "/lab/controller/target"

[ros2.qos.ee_pose]
depth = 4

[ros2.qos.ee_target]
durability = "transient_local"

[ros2.teleop]
linear_scale = 0.02
angular_scale = 0.08
"#
    )
}

/// `config` with the QoS a lab might get wrong: a reliable reader of the best-effort pose, a
/// volatile writer of the target the controller reads transient-local.
fn mismatching(domain: u16) -> String {
    config(domain).replace("[ros2.qos.ee_pose]\ndepth = 4", "[ros2.qos.ee_pose]\nreliability = \"reliable\"").replace(
        "[ros2.qos.ee_target]\ndurability = \"transient_local\"",
        "[ros2.qos.ee_target]\ndurability = \"volatile\"",
    )
}

#[test]
fn a_campaign_round_runs_through_ros2_against_the_simulated_franka_node() {
    if in_netns("a_campaign_round_runs_through_ros2_against_the_simulated_franka_node") {
        return;
    }
    let t0 = Instant::now();
    let d = domain(40);
    let tmp = tempfile::tempdir().expect("tempdir");
    let cfg = tmp.path().join("campaign.toml");
    std::fs::write(&cfg, config(d)).expect("write the config");
    let node_command = || {
        let mut cmd = Command::new(sim_franka());
        cmd.arg("--ros2").arg(&cfg).args(["--seed", "7", "--horizon", &HORIZON.to_string()]);
        cmd.args(["--objects", "nut,peg", "--seconds", "240"]);
        cmd
    };
    let mut node = Peer::spawn(node_command(), "mulligan-sim-franka");
    node.wait_for(Duration::from_secs(10), "ready", |v| v["topic"] == "ready");

    // `robot check` with QoS the node does not offer or accept names the topic and the setting.
    let bad = tmp.path().join("mismatching.toml");
    std::fs::write(&bad, mismatching(d)).expect("write the mismatching config");
    let out = Command::new(env!("CARGO_BIN_EXE_mulligan"))
        .args(["robot", "check", "--seconds", "3", "--config"])
        .arg(&bad)
        .env("MULLIGAN_PLUGINS", built("MULLIGAN_PLUGINS", "plugins"))
        .env("XDG_CACHE_HOME", std::env::temp_dir().join("mulligan-campaign-test-cache"))
        .output()
        .expect("mulligan robot check");
    let table = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "not ready:\n{table}\n{stderr}");
    for needle in [
        "FAIL ee_pose (/lab/franka/ee_pose): QoS incompatible, this topic never receives from it: reliability: the reader asks for reliable, the writer offers best_effort (set ros2.qos.ee_pose.reliability)",
        "FAIL ee_target (/lab/controller/target): QoS incompatible, this topic never reaches it: durability: the reader asks for transient_local, the writer offers volatile (set ros2.qos.ee_target.durability)",
        "NOT READY: 2 topic(s) failed",
    ] {
        assert!(table.contains(needle), "{needle}\nnot in:\n{table}");
    }
    assert!(stderr.contains("not ready: ee_pose, ee_target"), "{stderr}");
    // A second writer on the pose topic sends NaN poses throughout: each is rejected and
    // counted in its episode's report, and the campaign goes on.
    let noise_args = ["--domain", &d.to_string(), "--topic", "/lab/franka/ee_pose", "--rate", "20", "--seconds", "230"];
    let mut noise = Peer::python("noisy_peer.py", &noise_args.map(String::from));
    noise.wait_for(Duration::from_secs(10), "ready", |v| v["topic"] == "ready");
    // The simulated Franka node is killed once at a seeded random moment after a few episodes
    // (mid-episode, most likely) and started again 1.5 s later, as a lab restarts a crashed
    // robot node. An episode the loss interrupts is stopped by the plugin's watchdog and
    // aborted, the run exits naming the stop, and the resumed run does it again from its
    // initial state; a loss between episodes only delays the next reset.
    let dir = tmp.path().join("campaign");
    let mut rng = mulligan_core::rng::SplitMix64::new(20261219);
    let kill_after = 3 + rng.below(2) as usize;
    let kill_delay = Duration::from_millis(100 + rng.below(900));
    let mut killed = false;
    let mut log = String::new();
    // Bounded: the campaign is killed (and the test fails) after 200 s in all.
    let deadline = Instant::now() + Duration::from_secs(200);
    let mut status = None;
    for attempt in 0..3 {
        let mut run = Command::new(env!("CARGO_BIN_EXE_mulligan"));
        run.args(["campaign", "run", "--progress", "json", "--dir"]).arg(&dir);
        if !dir.join("campaign.sqlite").exists() {
            run.arg("--config").arg(&cfg);
        }
        let mut run = run
            .env("MULLIGAN_PLUGINS", built("MULLIGAN_PLUGINS", "plugins"))
            .env("MULLIGAN_PLANNER_WASM", built("MULLIGAN_COMPONENTS", "components").join("planner.wasm"))
            .env("XDG_CACHE_HOME", std::env::temp_dir().join("mulligan-campaign-test-cache"))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start mulligan campaign run");
        let lines = std::sync::Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
        let reader = {
            let (lines, stderr) = (lines.clone(), run.stderr.take().expect("piped stderr"));
            std::thread::spawn(move || {
                use std::io::BufRead;
                for line in std::io::BufReader::new(stderr).lines().map_while(Result::ok) {
                    lines.lock().expect("lines").push(line);
                }
            })
        };
        let mut reached: Option<Instant> = None;
        let ended = loop {
            if let Some(status) = run.try_wait().expect("wait for the campaign") {
                break Some(status);
            }
            if Instant::now() > deadline {
                let _ = run.kill();
                let _ = run.wait();
                break None;
            }
            let episodes = lines.lock().expect("lines").iter().filter(|l| l.contains("\"event\":\"episode\"")).count();
            if !killed
                && attempt == 0
                && episodes >= kill_after
                && reached.get_or_insert_with(Instant::now).elapsed() >= kill_delay
            {
                drop(node);
                killed = true;
                eprintln!("killed the node after {episodes} episodes at {:?}", t0.elapsed());
                std::thread::sleep(Duration::from_millis(1500));
                node = Peer::spawn(node_command(), "mulligan-sim-franka");
                node.wait_for(Duration::from_secs(10), "ready", |v| v["topic"] == "ready");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        reader.join().expect("the log reader");
        let text = lines.lock().expect("lines").join("\n");
        log.push_str(&text);
        log.push('\n');
        match ended {
            Some(s) if s.success() => {
                status = Some(s);
                break;
            }
            // Only the node's loss may fail a run, and it says so.
            Some(s) if killed => {
                assert!(
                    ["safety stop", "stopped for safety", "reset"].iter().any(|w| text.contains(w)),
                    "attempt {attempt} failed ({s}) otherwise:\n{text}"
                );
                eprintln!("attempt {attempt} ended ({s}) after the node's loss; resuming");
            }
            _ => break,
        }
    }
    assert!(killed, "the node was never killed: the campaign ended first\n{log}");
    assert!(status.is_some_and(|s| s.success()), "the campaign failed ({status:?}):\n{log}\nnode:\n{}", node.stderr());
    eprintln!("campaign done in {:?}", t0.elapsed());
    assert!(node.running(), "the sim node is still up: {}", node.stderr());
    let reports: Vec<Value> =
        log.lines().filter_map(|l| serde_json::from_str::<Value>(l).ok()).filter(|v| v["event"] == "episode").collect();
    let rejected: u64 = reports.iter().filter_map(|v| v["episode"]["robot_rejected"].as_u64()).sum();
    assert!(rejected > 0, "the NaN poses were counted in the episodes' reports: {reports:?}");
    assert!(log.contains("the robot plugin rejected") && log.contains("not finite (NaN)"), "{log}");
    drop(noise);
    let store = Store::open_read_only(dir.join("campaign.sqlite")).expect("store");
    let all = store.episodes().expect("episodes");
    let (episodes, aborted): (Vec<_>, Vec<_>) = all.iter().cloned().partition(|e| e.status == EpisodeStatus::Finished);
    // What the node's loss interrupted was aborted and run again from the same initial state
    // (of the same pick), nothing else was lost.
    for a in &aborted {
        assert_eq!(a.status, EpisodeStatus::Aborted, "{a:?}");
        let again = episodes.iter().any(|e| {
            e.id.0 > a.id.0 && e.purpose == a.purpose && e.pick == a.pick && e.initial_state == a.initial_state
        });
        assert!(again, "aborted episode {a:?} was not run again:\n{all:?}");
    }
    eprintln!("{} episode(s) aborted by the node's loss and run again", aborted.len());
    let mut purposes = BTreeMap::new();
    for e in &episodes {
        *purposes.entry(e.purpose.as_str()).or_insert(0) += 1;
    }
    // Round 0's demonstrations, the evaluation, and the collection: a counterfactual
    // demonstration, when asked for, takes the place of the coverage-fill pick still to run.
    let n = |p: &str| purposes.get(p).copied().unwrap_or(0);
    assert_eq!((n("demo"), n("evaluation")), (2, 2), "{episodes:?}");
    assert!(n("collection") >= 1 && n("collection") + n("counterfactual") == 2, "{episodes:?}");

    let script = common::root().join("tests/python/read_episode.py");
    let mut collection_human = 0;
    for e in &episodes {
        let out =
            Command::new(common::python()).arg(&script).arg(&e.mcap_path).arg("--counts").output().expect("python");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{}: {text}{}", e.mcap_path, String::from_utf8_lossy(&out.stderr));
        let read: Value = serde_json::from_str(text.trim()).expect("the reader's JSON line");
        let topics = &read["topics"];
        let count = |topic: &str| topics[topic].as_u64().unwrap_or(0);
        let fin = e.finished.as_ref().expect("finished");
        eprintln!("{} {}: {:?}, {}", e.purpose.as_str(), e.mcap_path, fin.outcome, read);
        // Through ROS 2: the robot's state and the commands the runner sent, every frame.
        for topic in ["/robot/ee_pose", "/robot/joint_states"] {
            assert!(count(topic) >= fin.outcome.frames, "{topic}: {read}");
        }
        for topic in ["/robot/command/ee_pose", "/robot/command/gripper"] {
            assert_eq!(count(topic), fin.outcome.frames, "{topic}: {read}");
        }
        assert_eq!(count("/mulligan/action"), fin.outcome.frames, "{read}");
        assert_eq!(read["header"]["purpose"], e.purpose.as_str(), "{read}");
        let sources = &read["sources"];
        let human = sources["human"].as_u64().unwrap_or(0);
        assert_eq!(human, fin.outcome.human_frames, "{read}");
        match e.purpose {
            EpisodePurpose::Demo | EpisodePurpose::Counterfactual => assert_eq!(human, fin.outcome.frames, "{read}"),
            EpisodePurpose::Evaluation => assert_eq!(human, 0, "{read}"),
            EpisodePurpose::Collection => {
                assert_eq!(human > 0, count("/mulligan/intervention") > 0, "{read}");
                collection_human += human;
            }
        }
        assert!(fin.outcome.frames > 0 && fin.outcome.frames <= HORIZON, "{:?}", fin.outcome);
    }
    // The simulated operator takes over a policy that makes no progress within 120 steps.
    assert!(collection_human > 0, "the operator never took over in a collection episode");
    drop(node);
    eprintln!("checked in {:?}", t0.elapsed());
}

/// `config` for a policy that sees: no object poses (`track_objects = false`), the node's two
/// rendered cameras read over DDS, and an external trainer writing contract-2 models that take
/// those cameras and the proprioception by name; a critic arm reranking 4 samples from round 1.
fn seeing_config(domain: u16) -> String {
    let trainer = common::root().join("hosts/learn/tests/python/fake_trainer.py");
    let seeing = "--cameras=agentview:32x32:resize,eye_in_hand:24x24:center_crop --proprio";
    config(domain)
        .replace("arms = [\"hg-dagger+mulligan\"]", "arms = [\"hil-idql+mulligan\"]")
        .replace("best_of_n = 1", "best_of_n = 4\nmax_frame_age_s = 0.5")
        .replace(
            "hidden = [32, 32]",
            &format!(
                "hidden = [32, 32]\ncommand = \"'{}' '{}' {seeing}\"",
                common::python().display(),
                trainer.display()
            ),
        )
        .replace("base_frame = \"table\"", "base_frame = \"table\"\ntrack_objects = false")
        + "\n[[ros2.cameras]]\nname = \"agentview\"\ntopic = \"/lab/camera/front\"\n\n\
           [[ros2.cameras]]\nname = \"eye_in_hand\"\ntopic = \"/camera/eye_in_hand/image_raw\"\n"
}

/// The vision round over ROS 2: the simulated Franka node renders `agentview` (on the lab's
/// topic) and `eye_in_hand` and publishes no object poses; the campaign's policy, which takes
/// only the two cameras and the proprioception, runs its round through the plugin, each episode
/// records both cameras and a 9-value observation, and every query of round 1 reranks 4
/// samples. Then a node that does not publish the wrist camera: the first policy query waits
/// for its frame, stops the robot and fails the campaign naming the camera.
#[test]
fn a_round_whose_policy_sees_the_nodes_cameras_runs_over_ros2() {
    if in_netns("a_round_whose_policy_sees_the_nodes_cameras_runs_over_ros2") {
        return;
    }
    let d = domain(41);
    let tmp = tempfile::tempdir().expect("tempdir");
    let cfg = tmp.path().join("seeing.toml");
    std::fs::write(&cfg, seeing_config(d)).expect("write the config");
    let node = |cameras: &[&str]| {
        let mut cmd = Command::new(sim_franka());
        cmd.arg("--ros2").arg(&cfg).args(["--seed", "7", "--horizon", &HORIZON.to_string(), "--seconds", "150"]);
        for c in cameras {
            cmd.args(["--camera", c]);
        }
        let mut node = Peer::spawn(cmd, "mulligan-sim-franka");
        node.wait_for(Duration::from_secs(10), "ready", |v| v["topic"] == "ready");
        node
    };
    let campaign = |dir: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_mulligan"))
            .args(["campaign", "run", "--progress", "quiet", "--dir"])
            .arg(dir)
            .arg("--config")
            .arg(&cfg)
            .env("MULLIGAN_PLUGINS", built("MULLIGAN_PLUGINS", "plugins"))
            .env("MULLIGAN_PLANNER_WASM", built("MULLIGAN_COMPONENTS", "components").join("planner.wasm"))
            .env("XDG_CACHE_HOME", std::env::temp_dir().join("mulligan-campaign-test-cache"))
            .output()
            .expect("mulligan campaign run")
    };
    let mut sim = node(&["agentview:48x48", "eye_in_hand:32x32"]);
    let dir = tmp.path().join("seeing");
    let out = campaign(&dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the campaign failed ({}):\n{stderr}\nnode:\n{}", out.status, sim.stderr());
    let actor = std::fs::read(dir.join("models/r1-hil-idql-mulligan-actor.onnx")).expect("round 1's actor");
    for needle in ["image.agentview", "image.eye_in_hand", "mulligan.obs_layout"] {
        assert!(actor.windows(needle.len()).any(|w| w == needle.as_bytes()), "the actor lacks {needle}");
    }
    let store = Store::open_read_only(dir.join("campaign.sqlite")).expect("store");
    let mut reranked = 0;
    for e in store.episodes().expect("episodes").iter().filter(|e| e.status == EpisodeStatus::Finished) {
        let rec = mulligan_store::dataset::recording(&store, e).expect("read").expect("a recording");
        let mut count = BTreeMap::<String, usize>::new();
        for m in mulligan_store::mcap_reader::messages(&rec.bytes).expect("the MCAP") {
            *count.entry(m.topic.clone()).or_default() += 1;
            let v: Value = match m.topic.as_str() {
                "/mulligan/observation" | "/mulligan/action_chunk" => serde_json::from_slice(&m.data).expect("JSON"),
                _ => continue,
            };
            if m.topic == "/mulligan/observation" {
                assert_eq!(v["values"].as_array().map(Vec::len), Some(9), "no object poses: {v}");
            } else {
                assert_eq!(v["bon_scores"].as_array().map(Vec::len), Some(4), "{v}");
                reranked += 1;
            }
        }
        for camera in ["agentview", "eye_in_hand"] {
            let topic = format!("/camera/{camera}/image_raw");
            assert!(count.get(&topic).copied().unwrap_or(0) > 0, "{}: no {topic} in {count:?}", e.purpose.as_str());
        }
    }
    assert!(reranked > 0, "no policy query was recorded");
    drop(sim);

    // A wrist camera nobody publishes: round 1's first policy query stops the robot.
    sim = node(&["agentview:48x48"]);
    let blind = tmp.path().join("blind");
    let out = campaign(&blind);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("camera `eye_in_hand`: no frame since the episode started"),
        "{}:\n{stderr}",
        out.status
    );
    let store = Store::open_read_only(blind.join("campaign.sqlite")).expect("store");
    let episodes = store.episodes().expect("episodes");
    assert!(episodes.iter().any(|e| e.status == EpisodeStatus::Aborted), "{episodes:?}");
    drop(sim);
}
