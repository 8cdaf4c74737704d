//! The expert alone succeeds on Sobol initial states of every scene (a sample; the full 500 per
//! scene is `cargo run --release -p mulligan-mujoco-sim --example expert_sweep -- --states 500`),
//! its demonstrations vary with the seed, and runs are deterministic bit for bit.

mod common;

use common::{run, states};
use mulligan_mujoco_sim::{SimConfig, SimRobot};
use mulligan_robot::{Action, EpisodePurpose, FrameSource};
use mulligan_task_sdk::Task;
use mulligan_task_square::{SquareBroad, SquareNarrow};
use mulligan_task_thread_nut::ThreadNut;

const SAMPLE: u32 = 30;

fn expert_rate(task: &impl Task) -> (usize, usize) {
    let mut robot = SimRobot::new(SimConfig { seed: 11, ..SimConfig::default() });
    let sample = states(task, 3, SAMPLE);
    let mut ok = 0;
    for (state, placement) in &sample {
        let r = run(&mut robot, placement, EpisodePurpose::Demo, |_| unreachable!("a demo never asks the policy"));
        assert!(r.sources().iter().all(|&s| s == FrameSource::Human), "a demo is all operator steps");
        if r.success() {
            ok += 1;
        } else {
            eprintln!("{}: expert failed from {state:?}", task.describe().id);
        }
    }
    (ok, sample.len())
}

fn assert_rate(task: &impl Task) {
    let (ok, n) = expert_rate(task);
    assert!(ok as f64 >= 0.98 * n as f64, "{}: expert succeeded on {ok}/{n}", task.describe().id);
}

#[test]
fn expert_succeeds_on_square_narrow_sample() {
    assert_rate(&SquareNarrow);
}

#[test]
fn expert_succeeds_on_square_broad_sample() {
    assert_rate(&SquareBroad);
}

#[test]
fn expert_succeeds_on_thread_nut_sample() {
    assert_rate(&ThreadNut);
}

#[test]
fn demonstrations_from_one_state_differ_between_episodes() {
    let (_, placement) = states(&SquareBroad, 5, 1).remove(0);
    let mut robot = SimRobot::new(SimConfig::default());
    let a = run(&mut robot, &placement, EpisodePurpose::Demo, |_| Action::default());
    let b = run(&mut robot, &placement, EpisodePurpose::Demo, |_| Action::default());
    assert!(a.success() && b.success());
    assert_ne!(a.qpos, b.qpos, "the operator's seeded style should vary the demonstration");
}

#[test]
fn same_seed_state_and_actions_give_the_same_trajectory_bit_for_bit() {
    let (_, placement) = states(&SquareNarrow, 9, 1).remove(0);
    // A policy of seeded random actions, replayed identically in both runs.
    let policy = || {
        let mut g = mulligan_core::rng::SplitMix64::new(42);
        move |_: &SimRobot| {
            let mut u = |s: f64| s * (2.0 * g.next_f64() - 1.0);
            Action { delta_pos: [u(0.02), u(0.02), u(0.01)], delta_rot: [0.0, 0.0, u(0.1)], gripper: u(1.0) }
        }
    };
    let config = SimConfig { seed: 7, horizon: 150, ..SimConfig::default() };
    let mut r1 = SimRobot::new(config);
    let mut r2 = SimRobot::new(config);
    let a = run(&mut r1, &placement, EpisodePurpose::Collection, policy());
    let b = run(&mut r2, &placement, EpisodePurpose::Collection, policy());
    assert_eq!(a.steps.len(), b.steps.len());
    let bits = |r: &common::Run| r.qpos.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.sources(), b.sources());
    assert_eq!(a.steps, b.steps);
    // And a different policy gives a different trajectory (the check can fail).
    let mut r3 = SimRobot::new(config);
    let c = run(&mut r3, &placement, EpisodePurpose::Collection, |_| Action::default());
    assert_ne!(bits(&a), bits(&c));
}

#[test]
fn the_task_features_are_where_the_expert_grasps_and_inserts() {
    use mulligan_core::task::EventKind;
    use mulligan_robot::Robot;
    let mut robot = SimRobot::new(SimConfig { seed: 5, ..SimConfig::default() });
    for (_, placement) in &states(&SquareBroad, 9, 4) {
        let r = run(&mut robot, placement, EpisodePurpose::Demo, |_| unreachable!());
        assert!(r.success());
        let layout = robot.observation_layout().to_vec();
        let at = |name: &str| layout.iter().position(|n| n == name).unwrap_or_else(|| panic!("{name} in {layout:?}"));
        assert_eq!(layout.len(), r.steps[0].observation.values.len());
        let value = |s: &mulligan_robot::Step, name: &str| s.observation.values[at(name)];
        // Where the grasp is reached, the hand is at the features' grasp point (the expert's
        // own grasp point varies along the handle by ±5 mm around it) and across the handle.
        let grasp =
            r.steps.iter().find(|s| s.events.iter().any(|e| e.stage == 0 && e.kind == EventKind::Reached)).unwrap();
        let d = value(grasp, "grasp.dx").hypot(value(grasp, "grasp.dy"));
        assert!(d < 0.012, "grasp point {d} m from the hand");
        assert!(value(grasp, "grasp.dyaw").abs() < 0.06, "{}", value(grasp, "grasp.dyaw"));
        // At the insertion the nut is centred on the peg and aligned with it.
        let last = r.steps.last().unwrap();
        let d = value(last, "peg.dx").hypot(value(last, "peg.dy"));
        assert!(d < 0.01, "nut {d} m off the peg");
        assert!(value(last, "peg.dyaw").abs() < 0.1, "{}", value(last, "peg.dyaw"));
    }
}

#[test]
fn the_fingers_close_or_open_whatever_the_command_s_size() {
    use mulligan_mujoco_sim::scene::SceneSpec;
    use mulligan_mujoco_sim::sim::Sim;
    let (_, placement) = &states(&SquareNarrow, 3, 1)[0];
    let spec = SceneSpec::from_placement(placement).unwrap();
    // The width after 10 steps (0.5 s) of one gripper command, the hand held still in the air.
    let width = |g: f64| {
        let mut sim = Sim::new(&spec).unwrap();
        for _ in 0..10 {
            sim.apply(&Action { delta_pos: [0.0; 3], delta_rot: [0.0; 3], gripper: g }).unwrap();
        }
        sim.width()
    };
    let (closed, open) = (width(1.0), width(-1.0));
    assert!(open > closed + 0.05, "open {open} m, closed {closed} m");
    for g in [0.05, 0.3, 0.99] {
        assert!((width(g) - closed).abs() < 1e-9, "command {g}: {} m, closed {closed} m", width(g));
    }
    for g in [0.0, -0.05, -0.6] {
        assert!((width(g) - open).abs() < 1e-9, "command {g}: {} m, open {open} m", width(g));
    }
}
