//! A small campaign round, by hand through the `Robot` trait (the campaign runner is issue #8),
//! driven through ROS 2 against the simulated Franka node in its own process: evaluation
//! episodes with a scripted policy, collection episodes in which the simulated operator takes
//! over through the SpaceMouse topics, and the counterfactual demonstration it asks for. Every
//! episode is recorded with the store's recorder and read back in Python
//! (`tests/python/read_episode.py`).

mod common;

use std::collections::BTreeMap;
use std::process::Command;
use std::time::{Duration, Instant};

use common::{Peer, domain, in_netns};
use mulligan_core::episode::EpisodeKind;
use mulligan_core::task::{EventKind, Placement};
use mulligan_franka_ros2::config::ObjectTopic;
use mulligan_franka_ros2::sim_node::object_topic;
use mulligan_franka_ros2::{DdsConfig, FrankaConfig, FrankaRos2};
use mulligan_robot::{Action, EpisodePurpose, FrameSource, Observation, OperatorEvent, Robot};
use mulligan_store::recorder::StageEventKind;
use mulligan_store::store::NewEpisode;
use mulligan_store::{Outcome, Record, Recorder, RecorderOptions, Store};
use serde_json::{Value, json};

type Expected = BTreeMap<String, Vec<Value>>;

fn ros_json(r: &Record) -> Option<(&'static str, Value)> {
    let h = |h: &mulligan_store::cdr::Header| (h.stamp.sec, h.stamp.nanosec, h.frame_id.clone());
    let js = |m: &mulligan_store::cdr::JointState| {
        let (sec, nanosec, frame_id) = h(&m.header);
        json!({"sec": sec, "nanosec": nanosec, "frame_id": frame_id, "name": m.name, "position": m.position,
               "velocity": m.velocity, "effort": m.effort})
    };
    let pose = |m: &mulligan_store::cdr::PoseStamped| {
        let (sec, nanosec, frame_id) = h(&m.header);
        json!({"sec": sec, "nanosec": nanosec, "frame_id": frame_id, "position": m.position, "orientation": m.orientation})
    };
    Some(match r {
        Record::JointState(m) => ("/robot/joint_states", js(m)),
        Record::Pose(m) => ("/robot/ee_pose", pose(m)),
        Record::PoseCommand(m) => ("/robot/command/ee_pose", pose(m)),
        Record::GripperCommand(m) => ("/robot/command/gripper", js(m)),
        _ => return None,
    })
}

struct Episode<'a> {
    rec: Recorder,
    expected: Expected,
    store: &'a mut Store,
}

impl Episode<'_> {
    fn put(&mut self, t: u64, r: Record) {
        let (topic, v) = match &r {
            Record::Observation { step, values } => ("/mulligan/observation", json!({"step": step, "values": values})),
            Record::Action { step, source, values } => {
                ("/mulligan/action", json!({"step": step, "source": source.as_str(), "values": values}))
            }
            Record::Stage { step, stage, event } => {
                let e = match event {
                    StageEventKind::Enter => "enter",
                    StageEventKind::Complete => "complete",
                    StageEventKind::Fail => "fail",
                };
                ("/mulligan/stage", json!({"step": step, "stage": stage, "event": e}))
            }
            Record::Intervention { step, start } => {
                ("/mulligan/intervention", json!({"step": step, "event": if *start { "start" } else { "stop" }}))
            }
            Record::Counterfactual { step, note } => ("/mulligan/counterfactual", json!({"step": step, "note": note})),
            other => ros_json(other).expect("a robot-state record"),
        };
        self.rec.record(t, r).expect("record");
        self.expected.entry(topic.to_owned()).or_default().push(json!({"log_time": t, "value": v}));
    }
}

/// Runs one episode through the plugin, recording everything; returns the steps' sources, the
/// operator events and the episode's MCAP with its expected content.
fn episode(
    robot: &mut FrankaRos2,
    store: &mut Store,
    new: NewEpisode,
    header: Value,
    placement: &Placement,
    policy: &dyn Fn(&Observation) -> Action,
) -> (Vec<FrameSource>, Vec<OperatorEvent>, EpisodeKind, std::path::PathBuf, Expected) {
    let opts = RecorderOptions { cameras: robot.recorder_cameras(), ..Default::default() };
    let rec = Recorder::start(store, &new, "square-narrow", "0.1.0", &opts).expect("recorder");
    let mut header = header;
    header["episode_id"] = json!(rec.episode().0);
    let path = rec.path().to_path_buf();
    let mut ep = Episode { rec, expected: Expected::new(), store };
    ep.expected.insert("/mulligan/header".into(), vec![json!({"log_time": 0, "value": header})]);
    let mut obs = robot.reset(placement, new.purpose).expect("reset");
    let (mut sources, mut events) = (Vec::new(), Vec::new());
    let start = Instant::now();
    loop {
        let step = robot.step(Some(&policy(&obs))).expect("step");
        let t = (step.observation.time * 1e9) as u64;
        for (rt, r) in robot.take_records() {
            ep.put(rt, r);
        }
        ep.put(t, Record::Observation { step: step.index, values: obs.values.clone() });
        ep.put(t, Record::Action { step: step.index, source: step.source, values: step.action.to_array().to_vec() });
        for e in &step.events {
            let event = if e.kind == EventKind::Reached { StageEventKind::Complete } else { StageEventKind::Fail };
            let stage = ["grasp", "insert"][e.stage as usize].to_owned();
            ep.put(t, Record::Stage { step: step.index, stage, event });
        }
        for e in robot.take_operator_events() {
            match &e {
                OperatorEvent::InterventionStart { step, .. } => {
                    ep.put(t, Record::Intervention { step: *step, start: true })
                }
                OperatorEvent::InterventionEnd { step, .. } => {
                    ep.put(t, Record::Intervention { step: *step, start: false })
                }
                OperatorEvent::CounterfactualRequested { .. } => {
                    ep.put(t, Record::Counterfactual { step: step.index, note: "requested by the operator".into() })
                }
                OperatorEvent::Outcome(_) => {}
            }
            events.push(e);
        }
        sources.push(step.source);
        obs = step.observation;
        if step.done {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "episode too long");
    }
    robot.stop().expect("stop");
    let outcome = events.iter().find_map(|e| match e {
        OperatorEvent::Outcome(o) => Some(*o),
        _ => None,
    });
    let o = outcome.expect("an outcome");
    let Episode { rec, expected, store } = ep;
    let done = rec
        .finish(
            store,
            &Outcome {
                success: o.success,
                failed_stage: o.failed_stage.map(|s| ["grasp", "insert"][s as usize].to_owned()),
                score: Some(o.score),
                duration_s: obs.time,
            },
        )
        .expect("finish");
    (sources, events, done.kind, path, expected)
}

/// The simulated Franka node on domain `d` in its own process (seed 7, a horizon of 300 steps,
/// the nut and the peg tracked; `args` besides), ready, and the plugin that drives it.
fn node_and_plugin(d: u16, args: &[&str]) -> (Peer, FrankaRos2) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_mulligan-sim-franka"));
    cmd.args(["--domain", &d.to_string(), "--loopback", "--seed", "7", "--horizon", "300", "--objects", "nut,peg"]);
    cmd.args(args);
    let mut node = Peer::spawn(cmd, "mulligan-sim-franka");
    node.wait_for(Duration::from_secs(10), "ready", |v| v["topic"] == "ready");
    let mut config = FrankaConfig::new(DdsConfig::loopback(d));
    config.control_period = Duration::from_millis(20);
    config.reset_timeout = Duration::from_secs(30);
    // The node publishes in its (default) base frame; the plugin checks the poses carry it.
    config.topics.objects =
        ["nut", "peg"].iter().map(|n| ObjectTopic { name: (*n).into(), topic: object_topic(n) }).collect();
    (node, FrankaRos2::new(config).expect("plugin"))
}

/// Evaluation: hover above the start (no grasp) until the horizon.
fn hover(_: &Observation) -> Action {
    Action { delta_pos: [0.0; 3], delta_rot: [0.0; 3], gripper: -1.0 }
}

/// Collection: rise out of the safe region (the operator takes over).
fn rise(_: &Observation) -> Action {
    Action { delta_pos: [0.0, 0.0, 0.02], delta_rot: [0.0; 3], gripper: -1.0 }
}

#[test]
fn a_small_round_through_ros2_against_the_simulated_franka_node() {
    if in_netns("a_small_round_through_ros2_against_the_simulated_franka_node") {
        return;
    }
    let t0 = Instant::now();
    let (mut node, mut robot) = node_and_plugin(domain(10), &["--seconds", "120"]);

    let dir = tempfile::tempdir().expect("tempdir");
    let mut store = Store::open(dir.path().join("campaign.sqlite")).expect("store");
    let arm = store.add_arm("ours", "mulligan", &json!({})).expect("arm");
    let round = store.add_round(1, "round 1").expect("round");
    let block = store.add_evaluation_block(round, None, 0, &[(arm, "B")]).expect("block");
    let states = {
        use mulligan_task_sdk::Task;
        let info = mulligan_task_square::SquareNarrow.describe();
        mulligan_core::sobol::sobol(&info.space, 5, 0, 4).expect("sobol")
    };
    let mut files = Vec::new();
    let mut run =
        |purpose: EpisodePurpose, state: &Vec<f64>, policy: &dyn Fn(&Observation) -> Action, store: &mut Store| {
            use mulligan_task_sdk::Task;
            let placement = mulligan_task_square::SquareNarrow.place(state).expect("place");
            let k = files.len();
            let new = NewEpisode {
                round,
                arm,
                purpose,
                pick: None,
                block: (purpose == EpisodePurpose::Evaluation).then_some(block),
                initial_state: json!(state),
                mcap_path: dir.path().join(format!("e{k}.mcap")).to_string_lossy().into_owned(),
            };
            let label = if purpose == EpisodePurpose::Evaluation { "B" } else { "ours" };
            let header = json!({"task": "square-narrow", "plugin_version": "0.1.0", "initial_state": state,
                            "arm_label": label, "episode_id": 0, "purpose": purpose.as_str()});
            let r = episode(&mut robot, store, new, header, &placement, policy);
            files.push((r.3.clone(), r.4.clone()));
            eprintln!("{purpose:?}: {} steps, {:?}, {:?} at {:?}", r.0.len(), r.2, r.1.last(), t0.elapsed());
            r
        };

    // Two evaluation episodes: hands off, the policy fails at the grasp stage at the horizon.
    for s in &states[..2] {
        let (sources, events, kind, ..) = run(EpisodePurpose::Evaluation, s, &hover, &mut store);
        assert_eq!(sources.len(), 300);
        assert!(sources.iter().all(|s| *s == FrameSource::Policy));
        assert_eq!(kind, EpisodeKind::Evaluation);
        assert!(matches!(events.last(), Some(OperatorEvent::Outcome(o)) if !o.success && o.failed_stage == Some(0)));
    }
    // Two collection episodes: the operator takes over through the SpaceMouse and finishes; it
    // asks for a counterfactual (a takeover before any grasp), recorded as a demo next.
    for s in &states[2..4] {
        let (sources, events, kind, ..) = run(EpisodePurpose::Collection, s, &rise, &mut store);
        let human = sources.iter().filter(|s| **s == FrameSource::Human).count();
        assert!(sources[0] == FrameSource::Policy && human > 10, "{sources:?}");
        assert!(matches!(events[0], OperatorEvent::InterventionStart { .. }), "{events:?}");
        assert!(events.iter().any(|e| matches!(e, OperatorEvent::CounterfactualRequested { .. })), "{events:?}");
        let success = events.iter().any(|e| matches!(e, OperatorEvent::Outcome(o) if o.success));
        assert!(success, "the operator completed the task: {events:?}");
        assert_eq!(kind, EpisodeKind::Correction);
        let (sources, events, kind, ..) = run(EpisodePurpose::Counterfactual, s, &hover, &mut store);
        assert!(sources.iter().all(|s| *s == FrameSource::Human));
        assert!(matches!(events.last(), Some(OperatorEvent::Outcome(o)) if o.success), "{events:?}");
        assert_eq!(kind, EpisodeKind::Counterfactual);
    }
    assert_eq!(robot.rejections().count, 0, "{:?}", robot.rejections());
    drop(robot);
    assert!(node.running(), "the sim node is still up: {}", node.stderr());

    // Every file reads back in Python with exactly what was recorded.
    let script = common::root().join("tests/python/read_episode.py");
    for (k, (path, expected)) in files.iter().enumerate() {
        let expect_path = dir.path().join(format!("e{k}.json"));
        std::fs::write(&expect_path, serde_json::to_vec(expected).expect("json")).expect("write");
        let out = Command::new(common::python()).arg(&script).arg(path).arg(&expect_path).output().expect("python");
        assert!(
            out.status.success(),
            "{}: {}{}",
            path.display(),
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        eprintln!("{}", String::from_utf8_lossy(&out.stdout).trim());
    }
    eprintln!("round done in {:?}", t0.elapsed());
}

/// The node's command timeout, as a real controller's: a command stream that stops mid-episode
/// (a runner killed, or stalled) stops the arm until the next reset; later targets are ignored,
/// and the next episode moves again.
#[test]
fn a_command_stream_that_stops_stops_the_arm_until_the_next_reset() {
    if in_netns("a_command_stream_that_stops_stops_the_arm_until_the_next_reset") {
        return;
    }
    let (node, mut robot) = node_and_plugin(domain(11), &["--seconds", "60", "--command-timeout", "0.5"]);
    let placement = {
        use mulligan_task_sdk::Task;
        let info = mulligan_task_square::SquareNarrow.describe();
        let state = mulligan_core::sobol::sobol(&info.space, 5, 0, 1).expect("sobol").remove(0);
        mulligan_task_square::SquareNarrow.place(&state).expect("place")
    };
    let up = Action { delta_pos: [0.0, 0.0, 0.01], delta_rot: [0.0; 3], gripper: -1.0 };
    // The EE's height after `n` steps up and a pause (the latest state the plugin holds).
    let rise = |robot: &mut FrankaRos2, n: usize| {
        for _ in 0..n {
            robot.step(Some(&up)).expect("step");
        }
        std::thread::sleep(Duration::from_millis(100));
        robot.step(Some(&Action { delta_pos: [0.0; 3], ..up })).expect("step").observation.values[2]
    };
    for episode in 0..2 {
        let start = robot.reset(&placement, EpisodePurpose::Evaluation).expect("reset").values[2];
        let moved = rise(&mut robot, 5);
        assert!(moved > start + 0.01, "episode {episode}: the arm moves on targets: {start} -> {moved}");
        // The runner pauses longer than the node's timeout: the arm stops for this episode.
        std::thread::sleep(Duration::from_millis(900));
        let after = rise(&mut robot, 5);
        assert!(
            (after - moved).abs() < 1e-3,
            "episode {episode}: targets after the timeout moved it: {moved} -> {after}"
        );
        robot.stop().expect("stop");
    }
    drop(robot);
    let log = node.stderr();
    assert!(log.contains("no command for 500ms in episode") && log.contains("ignored"), "{log}");
}
