//! Interop with a DDS implementation nobody here wrote: the PyPI `cyclonedds` package plays the
//! robot, the SpaceMouse and the operator (`tests/python/franka_peer.py`) and reads the
//! commands the plugin publishes; also the safety checks (malformed messages, lost state).

mod common;

use std::time::{Duration, Instant};

use common::{Peer, domain, in_netns};
use mulligan_core::task::{EventKind, PlacedObject, Placement, Pose};
use mulligan_franka_ros2::config::CameraTopic;
use mulligan_franka_ros2::{DdsConfig, FrankaConfig, FrankaRos2};
use mulligan_robot::{Action, EpisodePurpose, FrameSource, OperatorEvent, Robot, RobotError};
use mulligan_store::Record;

fn placement() -> Placement {
    Placement {
        objects: vec![PlacedObject {
            name: "nut".into(),
            kind: "square-nut".into(),
            pose: Pose { x: 0.0, y: 0.1, z: 0.0, yaw: 0.3 },
            height: 0.01,
            outlines: Vec::new(),
        }],
    }
}

fn config(domain_id: u16) -> FrankaConfig {
    let mut c = FrankaConfig::new(DdsConfig::loopback(domain_id));
    c.control_period = Duration::from_millis(50);
    c.reset_timeout = Duration::from_secs(30);
    c.topics.cameras = vec![CameraTopic {
        name: "wrist".into(),
        topic: "/camera/wrist/image_raw".into(),
        compressed: false,
        frame: Some("wrist".into()),
    }];
    c
}

fn peer(domain_id: u16, scenario: &str) -> Peer {
    let args = ["--domain", &domain_id.to_string(), "--scenario", scenario, "--seconds", "60"].map(String::from);
    Peer::python("franka_peer.py", &args)
}

const DX: f64 = 0.01;

#[test]
fn cyclonedds_robot_spacemouse_and_operator_drive_the_plugin() {
    if in_netns("cyclonedds_robot_spacemouse_and_operator_drive_the_plugin") {
        return;
    }
    let d = domain(1);
    let mut py = peer(d, "interop");
    let mut robot = FrankaRos2::new(config(d)).expect("plugin");
    let t0 = Instant::now();
    let obs = robot.reset(&placement(), EpisodePurpose::Collection).expect("reset");
    eprintln!("reset after {:?}", t0.elapsed());
    py.wait_for(Duration::from_secs(5), "the reset request", |v| v["topic"] == "reset" && v["purpose"] == "collection");
    assert_eq!(robot.observation_layout().len(), 9);
    assert_eq!(&obs.values[..3], &[0.45, 0.0, 0.30], "the peer's EE pose");
    assert_eq!(obs.values[7], 0.08, "gripper width from the finger joints");
    let policy = Action { delta_pos: [DX, 0.0, 0.0], delta_rot: [0.0; 3], gripper: -1.0 };
    let mut steps = Vec::new();
    let mut events = Vec::new();
    while steps.len() < 80 {
        let step = robot.step(Some(&policy)).expect("step");
        events.extend(robot.take_operator_events());
        let done = step.done;
        steps.push(step);
        if done {
            break;
        }
    }
    let last = steps.last().expect("steps");
    assert!(last.done, "the peer's `failure 1` ended the episode after {} steps", steps.len());
    let sources: Vec<FrameSource> = steps.iter().map(|s| s.source).collect();
    let first_human = sources.iter().position(|s| *s == FrameSource::Human).expect("the SpaceMouse took over");
    let back = first_human + sources[first_human..].iter().position(|s| *s == FrameSource::Policy).expect("hand back");
    assert!(first_human >= 5, "policy first: {sources:?}");
    for s in &steps[first_human..back] {
        // 0.5 full scale × 0.025 m; left button = close.
        assert_eq!(s.action.delta_pos, [0.5 * 0.025, 0.0, 0.0], "the operator's action at step {}", s.index);
        assert_eq!(s.action.gripper, 1.0);
    }
    for s in steps[..first_human].iter().chain(&steps[back..]) {
        assert_eq!(s.action, policy);
    }
    assert!(
        matches!(events[0], OperatorEvent::InterventionStart { step, .. } if step == first_human as u64),
        "{events:?}"
    );
    assert!(matches!(events[1], OperatorEvent::InterventionEnd { step, .. } if step == back as u64), "{events:?}");
    assert!(events.iter().any(|e| matches!(e, OperatorEvent::CounterfactualRequested { .. })), "{events:?}");
    assert!(
        events.iter().any(|e| matches!(e, OperatorEvent::Outcome(o) if !o.success && o.failed_stage == Some(1))),
        "{events:?}"
    );
    let stage: Vec<_> = steps.iter().flat_map(|s| s.events.iter()).collect();
    assert_eq!(stage.len(), 1);
    assert_eq!((stage[0].stage, stage[0].kind), (0, EventKind::Reached));

    // The peer read every command: the (static) measured pose moved by the executed delta.
    let n = steps.len();
    let target = py.wait_for(Duration::from_secs(5), "the last target", |v| v["topic"] == "target" && v["n"] == n);
    let want_x = 0.45 + last.action.delta_pos[0];
    let got_x = target["pos"][0].as_f64().expect("x");
    assert!((got_x - want_x).abs() < 1e-12, "target x {got_x} vs {want_x}");
    assert_eq!(target["frame"], "fr3_link0");
    let grippers = py.topic("gripper");
    assert!(grippers.len() >= n);
    assert!(grippers.iter().any(|g| g["position"][0] == 0.0), "closed while the button was held");
    assert_eq!(grippers[0]["position"][0], 0.08);

    // Robot state and the camera reached the record queue.
    let records = robot.take_records();
    assert!(records.iter().filter(|(_, r)| matches!(r, Record::Pose(_))).count() > 20);
    assert!(records.iter().filter(|(_, r)| matches!(r, Record::JointState(_))).count() > 20);
    assert!(records.iter().any(|(_, r)| matches!(r, Record::Image { camera: 0, image } if image.width == 4)));
    assert!(records.iter().filter(|(_, r)| matches!(r, Record::PoseCommand(_))).count() == n);
    assert_eq!(robot.recorder_cameras()[0].topic(), "/camera/wrist/image_raw");
    assert_eq!(robot.rejections().count, 0, "{:?}", robot.rejections());
    assert!(matches!(robot.step(Some(&policy)), Err(RobotError::NotRunning(_))));
    drop(robot);
    std::thread::sleep(Duration::from_millis(300));
    assert!(py.running(), "the peer survived the plugin leaving: {}", py.stderr());
}

#[test]
fn malformed_and_out_of_range_messages_are_rejected_and_never_executed() {
    if in_netns("malformed_and_out_of_range_messages_are_rejected_and_never_executed") {
        return;
    }
    let d = domain(2);
    let mut py = peer(d, "malformed");
    let mut robot = FrankaRos2::new(config(d)).expect("plugin");
    robot.reset(&placement(), EpisodePurpose::Collection).expect("reset");
    let policy = Action { delta_pos: [0.0, 0.0, DX], delta_rot: [0.0; 3], gripper: -1.0 };
    let mut steps = Vec::new();
    while steps.len() < 60 {
        let step = robot.step(Some(&policy)).expect("step");
        let done = step.done;
        steps.push(step);
        if done {
            break;
        }
    }
    py.wait_for(Duration::from_secs(5), "the burst", |v| v["topic"] == "sent_malformed");
    assert!(steps.last().is_some_and(|s| s.done), "`success` still ended the episode");
    // The huge twist never gave the operator control; no observation took the NaN pose.
    assert!(steps.iter().all(|s| s.source == FrameSource::Policy && s.action == policy));
    assert!(steps.iter().all(|s| s.observation.values.iter().all(|v| v.is_finite())));
    assert!(steps.iter().all(|s| s.observation.values[3..7] != [0.0; 4]));
    let r = robot.rejections();
    let text: Vec<String> = r.recent.iter().map(|e| e.to_string()).collect();
    eprintln!("rejections: {text:#?}");
    let has = |needle: &str| text.iter().any(|t| t.contains(needle));
    assert!(has("current_pose: field `pose.position.x`: not finite"), "{text:?}");
    assert!(has("current_pose: field `pose.orientation`: norm 0"), "{text:?}");
    assert!(has("/joint_states: field `name`: 3 names for 7 positions"), "{text:?}");
    assert!(has("/spacenav/twist: field `linear[0]`: 1000000 exceeds"), "{text:?}");
    assert!(has("current_pose: undecodable message"), "{text:?}");
    assert!(has("/mulligan/operator/events: field `data`: unknown operator event"), "{text:?}");
    assert_eq!(r.count, 6, "{text:?}");
    // Every target the peer read is finite and follows the policy.
    let targets = py.topic("target");
    assert!(targets.len() >= steps.len() - 1);
    for (k, t) in targets.iter().enumerate() {
        let z = t["pos"][2].as_f64().expect("z is a finite number");
        assert!((z - (0.30 + DX)).abs() < 1e-9, "target {k}: {t}");
    }
}

#[test]
fn lost_robot_state_stops_the_robot_and_aborts_the_episode() {
    if in_netns("lost_robot_state_stops_the_robot_and_aborts_the_episode") {
        return;
    }
    lost_stream_stops_the_robot(3, "silent", false, "no robot state for longer than 100 ms (end-effector pose: last");
}

/// Each robot-state stream is watched on its own: live joint states do not cover a dead pose
/// stream (the targets would be built from a stale pose).
#[test]
fn a_dead_pose_stream_stops_the_robot_though_the_joints_go_on() {
    if in_netns("a_dead_pose_stream_stops_the_robot_though_the_joints_go_on") {
        return;
    }
    lost_stream_stops_the_robot(
        4,
        "silent-pose",
        false,
        "no robot state for longer than 100 ms (end-effector pose: last",
    );
}

/// With franka_ros2's `robot_state` read, a reflex (mode 4, `joint_reflex`) stops the robot
/// like a lost stream does, naming the mode and the error.
#[test]
fn a_reflex_in_the_robot_state_stops_the_robot() {
    if in_netns("a_reflex_in_the_robot_state_stops_the_robot") {
        return;
    }
    lost_stream_stops_the_robot(6, "reflex", true, "the robot is in mode reflex (errors: joint_reflex)");
}

/// `robot check` against a peer publishing franka_ros2's topics with its QoS: ready; the same
/// with `/joint_states` of the wrong type, or a silent end-effector pose: not ready, saying which
/// (and a reset refuses the wrong type too: see the next test).
#[test]
fn robot_check_finds_franka_ros2_topics_ready_and_says_which_are_wrong_or_silent() {
    if in_netns("robot_check_finds_franka_ros2_topics_ready_and_says_which_are_wrong_or_silent") {
        return;
    }
    use mulligan_franka_ros2::check::{CheckReport, Status, check};
    let franka = |d: u16| {
        let mut c = config(d);
        c.topics.robot_state = Some("/franka_robot_state_broadcaster/robot_state".into());
        c.end_effector_frame = Some("fr3_hand_tcp".into());
        c.topics.objects =
            vec![mulligan_franka_ros2::config::ObjectTopic { name: "nut".into(), topic: "/mocap/nut/pose".into() }];
        c
    };
    let run = |offset: u16, scenario: &str| -> CheckReport {
        let d = domain(offset);
        let args = ["--domain", &d.to_string(), "--scenario", scenario, "--seconds", "20", "--objects", "nut"]
            .map(String::from);
        let mut py = Peer::python("franka_peer.py", &args);
        // Started (Python and cyclonedds take a while on a loaded machine), then discovered.
        py.wait_for(Duration::from_secs(20), "ready", |v| v["topic"] == "ready");
        std::thread::sleep(Duration::from_millis(500));
        let report = check(&franka(d), Duration::from_secs(3)).expect("check");
        eprintln!("{scenario}:\n{}", report.table());
        assert!(py.running(), "the peer ran throughout: {}", py.stderr());
        report
    };
    let row = |r: &CheckReport, key: &str| r.topics.iter().find(|t| t.key == key).cloned().expect(key);

    let ready = run(20, "ready");
    assert!(ready.ready, "{}", ready.table());
    for key in
        ["joint_states", "ee_pose", "robot_state", "objects.nut", "cameras.wrist", "ee_target", "gripper_command"]
    {
        let t = row(&ready, key);
        assert_eq!(t.status, Status::Ok, "{key}: {:?}", t.problems);
        assert!(t.peers >= 1, "{key}");
    }
    let pose = row(&ready, "ee_pose");
    assert!(pose.rate_hz.is_some_and(|r| r > 50.0), "{pose:?}");
    assert!(pose.jitter_ms.is_some() && pose.stamp_age_ms.is_some_and(|a| a.abs() < 1000.0), "{pose:?}");
    assert_eq!(pose.frames, ["fr3_link0"]);
    assert_eq!(row(&ready, "robot_state").detail.as_deref(), Some("mode move, ee fr3_hand_tcp"));
    assert_eq!(row(&ready, "cameras.wrist").detail.as_deref(), Some("4x4 mono8"));
    assert_eq!(row(&ready, "joint_states").detail.as_deref(), Some("7 joints"));

    let wrong = run(21, "wrong-type");
    assert!(!wrong.ready);
    let joints = row(&wrong, "joint_states");
    assert_eq!(joints.status, Status::Fail);
    assert!(
        joints.problems.iter().any(|p| p.contains("std_msgs/msg/String") && p.contains("sensor_msgs/msg/JointState")),
        "{:?}",
        joints.problems
    );
    assert_eq!(row(&wrong, "ee_pose").status, Status::Ok, "only the wrong topic fails");

    let silent = run(22, "silent-check");
    assert!(!silent.ready);
    let pose = row(&silent, "ee_pose");
    assert_eq!(pose.status, Status::Fail);
    assert!(
        pose.problems.iter().any(|p| p.starts_with("silent: ") && p.ends_with("no message in 3 s")),
        "{:?}",
        pose.problems
    );
    assert_eq!(row(&silent, "joint_states").status, Status::Ok);
}

/// DDS matches topics by name alone: a writer of another type on a topic the plugin reads fails
/// the reset with one sentence naming the topic and both types, before anything is commanded.
#[test]
fn a_topic_of_the_wrong_type_on_the_wire_fails_the_reset() {
    if in_netns("a_topic_of_the_wrong_type_on_the_wire_fails_the_reset") {
        return;
    }
    let d = domain(23);
    let py = peer(d, "wrong-type");
    let mut robot = FrankaRos2::new(config(d)).expect("plugin");
    // Discovery takes a moment (longer on a loaded machine): wait until the writer is seen.
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    while robot.wire_problems().is_empty() && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    let err = robot.reset(&placement(), EpisodePurpose::Evaluation).expect_err("the reset fails");
    let text = err.to_string();
    assert!(
        text.contains("topic /joint_states (joint_states): a writer publishes std_msgs/msg/String, this plugin reads sensor_msgs/msg/JointState"),
        "{text}"
    );
    assert!(py.topic("reset").is_empty(), "no reset request went out");
}

/// The peer's `scenario` silences a stream at target 8: the watchdog stops the robot with a
/// reason naming the stream (`stream`), the episode is aborted and what was recorded is kept.
fn lost_stream_stops_the_robot(domain_offset: u16, scenario: &str, robot_state: bool, stream: &str) {
    let d = domain(domain_offset);
    let mut py = peer(d, scenario);
    let mut c = config(d);
    if robot_state {
        c.topics.robot_state = Some("/franka_robot_state_broadcaster/robot_state".into());
    }
    let mut robot = FrankaRos2::new(c).expect("plugin");
    let dir = tempfile::tempdir().expect("tempdir");
    let mut store = mulligan_store::Store::open(dir.path().join("c.sqlite")).expect("store");
    let arm = store.add_arm("ours", "mulligan", &serde_json::json!({})).expect("arm");
    let round = store.add_round(0, "r").expect("round");
    let path = dir.path().join("e.mcap");
    let e = mulligan_store::store::NewEpisode {
        round,
        arm,
        purpose: EpisodePurpose::Collection,
        pick: None,
        block: None,
        initial_state: serde_json::json!({}),
        mcap_path: path.to_string_lossy().into_owned(),
    };
    let opts = mulligan_store::RecorderOptions { cameras: robot.recorder_cameras(), ..Default::default() };
    let mut rec = mulligan_store::Recorder::start(&mut store, &e, "square-narrow", "0.1.0", &opts).expect("recorder");
    robot.reset(&placement(), EpisodePurpose::Evaluation).expect("reset");
    let policy = Action { delta_pos: [0.0, DX, 0.0], delta_rot: [0.0; 3], gripper: -1.0 };
    let mut frames = 0;
    let err = loop {
        match robot.step(Some(&policy)) {
            Ok(step) => {
                rec.record(
                    step.index * 50_000_000,
                    Record::Action { step: step.index, source: step.source, values: step.action.to_array().to_vec() },
                )
                .expect("record");
                frames += 1;
                assert!(frames < 60, "no safety stop");
            }
            Err(e) => break e,
        }
        for (t, r) in robot.take_records() {
            rec.record(t, r).expect("record");
        }
    };
    let silenced =
        py.wait_for(Duration::from_secs(1), "silence", |v| v["topic"] == "silenced" || v["topic"] == "reflex");
    assert!(silenced.is_object());
    let RobotError::SafetyStop(reason) = err else { panic!("expected a safety stop, got {err}") };
    assert!(reason.contains(stream), "{reason}");
    assert_eq!(robot.safety_stop().as_deref(), Some(reason.as_str()));
    // The stop was commanded: the status and a hold target at the last measured pose.
    let status = py.wait_for(Duration::from_secs(5), "the stop status", |v| v["topic"] == "status");
    assert!(status["data"].as_str().is_some_and(|s| s.starts_with("stop ") && s.contains(stream)), "{status}");
    // The hold target reaches the peer on its own topic, in no set order with the status: wait
    // for it, then it must be the last target (nothing moves the arm after the stop).
    let measured = serde_json::json!([0.45, 0.0, 0.30]);
    py.wait_for(Duration::from_secs(5), "the hold target", |v| v["topic"] == "target" && v["pos"] == measured);
    std::thread::sleep(Duration::from_millis(200));
    let hold = py.topic("target").last().cloned().expect("targets");
    assert_eq!(hold["pos"], measured, "hold at the measured pose, and no target after it");
    assert!(matches!(robot.step(Some(&policy)), Err(RobotError::NotRunning(_))), "the episode is over");
    // The runner marks the episode aborted; what was recorded stays readable.
    for (t, r) in robot.take_records() {
        rec.record(t, r).expect("record");
    }
    let id = rec.episode();
    rec.abort(&mut store, &reason).expect("abort");
    let ep = store.episode(id).expect("episode");
    assert_eq!(ep.status, mulligan_store::store::EpisodeStatus::Aborted);
    let bytes = std::fs::read(&path).expect("mcap");
    let summary = mcap::Summary::read(&bytes).expect("mcap summary").expect("a summary");
    let count = |topic: &str| {
        let stats = summary.stats.as_ref().expect("stats");
        summary
            .channels
            .values()
            .filter(|c| c.topic == topic)
            .map(|c| stats.channel_message_counts.get(&c.id).copied().unwrap_or(0))
            .sum::<u64>()
    };
    assert_eq!(count("/mulligan/action"), frames);
    assert!(count("/robot/ee_pose") > 20, "robot state kept");
    // Every command sent is recorded, including that of the step the stop cut short.
    let commands = count("/robot/command/ee_pose");
    assert!(commands == frames || commands == frames + 1, "{commands} commands for {frames} frames");
}
