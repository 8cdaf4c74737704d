//! The Panda (#18 parts 1, 2, 5): composed from robosuite 1.5.2's own files with the joint and
//! actuator limits they declare, mounted and posed where robosuite puts it for
//! `NutAssemblySquare`, driven by `OSC_POSE`, and the scripted expert completing both SQUARE
//! scenes through it.

mod common;

use common::states;
use mujoco_rs::wrappers::mj_model::MjtObjBase;
use mulligan_mujoco_sim::panda::{self, names};
use mulligan_mujoco_sim::reach::{REACH_TOLERANCE, reach};
use mulligan_mujoco_sim::scene::{Arm, SceneSpec};
use mulligan_mujoco_sim::sim::Sim;
use mulligan_mujoco_sim::{SimConfig, SimRobot};
use mulligan_robot::{Action, EpisodePurpose, Robot};
use mulligan_task_sdk::Task;
use mulligan_task_square::{SquareBroad, SquareNarrow};

fn panda_sim() -> Sim {
    let (_, placement) = states(&SquareNarrow, 1, 1).remove(0);
    Sim::new(&SceneSpec::from_placement(&placement).unwrap().with_arm(Arm::Panda)).expect("the Panda scene")
}

/// `name="NAME" … ATTR="a b"` of an element in an MJCF file, read as text.
fn attr_pair(xml: &str, name: &str, attr: &str) -> [f64; 2] {
    let line = xml.lines().find(|l| l.contains(&format!("name=\"{name}\""))).unwrap_or_else(|| panic!("{name}"));
    let at = line.find(&format!(" {attr}=\"")).unwrap_or_else(|| panic!("{name} has no {attr}")) + attr.len() + 3;
    let v: Vec<f64> = line[at..].split('"').next().unwrap().split_whitespace().map(|x| x.parse().unwrap()).collect();
    [v[0], v[1]]
}

#[test]
fn the_panda_is_robosuites_model_mounted_where_robosuite_mounts_it() {
    let sim = panda_sim();
    let data = sim.data();
    let model = data.model();
    let assets = panda::assets_dir().unwrap();
    let robot = std::fs::read_to_string(assets.join(panda::FILES[0])).unwrap();
    let gripper = std::fs::read_to_string(assets.join(panda::FILES[2])).unwrap();
    let find = |kind, name: &str| model.name_to_id(kind, name).unwrap_or_else(|| panic!("no {name}"));
    // Joint and actuator limits as the files declare them.
    for (k, joint) in names::JOINTS.iter().enumerate() {
        let j = find(MjtObjBase::mjOBJ_JOINT, joint);
        assert_eq!(model.jnt_range()[j], attr_pair(&robot, &format!("joint{}", k + 1), "range"), "{joint}");
        let a = find(MjtObjBase::mjOBJ_ACTUATOR, names::MOTORS[k]);
        assert_eq!(model.actuator_ctrlrange()[a], attr_pair(&robot, &format!("torq_j{}", k + 1), "ctrlrange"));
    }
    for k in 0..2 {
        let j = find(MjtObjBase::mjOBJ_JOINT, names::FINGERS[k]);
        assert_eq!(model.jnt_range()[j], attr_pair(&gripper, &format!("finger_joint{}", k + 1), "range"));
        let a = find(MjtObjBase::mjOBJ_ACTUATOR, names::FINGER_ACTUATORS[k]);
        assert_eq!(
            model.actuator_ctrlrange()[a],
            attr_pair(&gripper, &format!("gripper_finger_joint{}", k + 1), "ctrlrange")
        );
    }
    // robosuite's base: (−0.56, 0, 0.912) in its world, the table top at 0.82.
    let base = data.xpos()[find(MjtObjBase::mjOBJ_BODY, "robot0_base")];
    for (a, b) in base.iter().zip([-0.56, 0.0, 0.912 - panda::TABLE_TOP]) {
        assert!((a - b).abs() < 1e-12, "base at {base:?}");
    }
    // The mount's pedestal reaches the floor, 0.82 m below the table top.
    let mount = data.xpos()[find(MjtObjBase::mjOBJ_BODY, "fixed_mount0_base")];
    assert!((mount[2] - (0.912 + 0.01 - panda::TABLE_TOP)).abs() < 1e-12, "mount at {mount:?}");
    // At init_qpos the grip site is where robosuite's Panda starts (MuJoCo 3.17 on robosuite's
    // files: (−0.1028, 0, 1.0110) in robosuite's world), fingers pointing down 7.3° off vertical,
    // closing along the world's y.
    let ee = sim.ee_pos();
    for (a, b) in ee.iter().zip([-0.1028, 0.0, 1.0110 - panda::TABLE_TOP]) {
        assert!((a - b).abs() < 1e-4, "grip site at {ee:?}");
    }
    assert!((sim.ee_down()[2] + 0.9919).abs() < 1e-4 && sim.ee_yaw().abs() < 1e-3, "{:?}", sim.ee_down());
    assert!((sim.width() - 0.08).abs() < 1e-12);
    let j = find(MjtObjBase::mjOBJ_JOINT, names::FINGERS[0]);
    assert!((data.xaxis()[j][1].abs() - 1.0).abs() < 1e-3, "finger axis {:?}", data.xaxis()[j]);
}

fn step(sim: &mut Sim, pos: [f64; 3], rot: [f64; 3], gripper: f64) {
    sim.apply(&Action { delta_pos: pos, delta_rot: rot, gripper }).expect("step");
}

#[test]
fn osc_pose_holds_the_pose_moves_along_the_delta_and_turns_about_it() {
    let mut sim = panda_sim();
    let start = sim.ee_pos();
    for _ in 0..40 {
        step(&mut sim, [0.0; 3], [0.0; 3], -1.0);
    }
    let held = sim.ee_pos();
    let drift = (0..3).map(|i| (held[i] - start[i]).powi(2)).sum::<f64>().sqrt();
    assert!(drift < 2e-3, "zero deltas for 2 s moved the grip site {drift} m");
    // +x for 20 steps: the hand moves along +x, a quarter of each delta per step (the goal is
    // set from the achieved pose), and hardly sideways.
    for _ in 0..20 {
        step(&mut sim, [0.02, 0.0, 0.0], [0.0; 3], -1.0);
    }
    let moved = sim.ee_pos();
    let dx = moved[0] - held[0];
    assert!((0.05..0.2).contains(&dx), "moved {dx} m along x for 20 × 2 cm");
    assert!((moved[1] - held[1]).abs() < 0.01 * dx.max(0.01) && (moved[2] - held[2]).abs() < 0.1 * dx, "{moved:?}");
    // A yaw delta turns the fingers about the world's z, the way the delta says.
    let yaw = sim.ee_yaw();
    for _ in 0..10 {
        step(&mut sim, [0.0; 3], [0.0, 0.0, 0.2], -1.0);
    }
    let turned = sim.ee_yaw() - yaw;
    assert!((0.2..2.0).contains(&turned), "turned {turned} rad for 10 × 0.2");
    // The controller's goal is the achieved pose plus the last delta.
    let (goal, _) = sim.target();
    assert!((goal[0] - sim.ee_pos()[0]).abs() < 0.01, "{goal:?}");
    // Closing with nothing between the fingers closes them.
    for _ in 0..10 {
        step(&mut sim, [0.0; 3], [0.0; 3], 1.0);
    }
    assert!(sim.width() < 0.005, "width {}", sim.width());
}

#[test]
fn the_same_actions_give_the_same_trajectory_bit_for_bit() {
    let run = || {
        let mut sim = panda_sim();
        for k in 0..15 {
            let s = f64::from(k);
            step(&mut sim, [0.01 * s.sin(), 0.01 * s.cos(), -0.005], [0.0, 0.0, 0.05], if k > 10 { 1.0 } else { -1.0 });
        }
        sim.qpos().to_vec()
    };
    assert_eq!(run(), run());
}

/// The expert alone from `count` Sobol states of `task`: the indices it failed, and which of
/// those the reach check puts out of the arm's reach.
fn expert_failures(task: &impl Task, count: u32) -> (Vec<usize>, Vec<usize>) {
    let mut robot = SimRobot::new(SimConfig { seed: 1, ..SimConfig::for_arm(Arm::Panda) });
    let (mut failed, mut unreachable) = (Vec::new(), Vec::new());
    for (i, (_, placement)) in states(task, 1, count).into_iter().enumerate() {
        robot.reset(&placement, EpisodePurpose::Demo).unwrap();
        while !robot.step(None).unwrap().done {}
        if !robot.outcome().success {
            let spec = SceneSpec::from_placement(&placement).unwrap();
            if reach(&spec).unwrap().reachable() { failed.push(i) } else { unreachable.push(i) }
        }
    }
    (failed, unreachable)
}

/// The expert's sweep, small: at most one failure in 24 reachable states of each scene (the full
/// sweep, 500 states of each, is `cargo run --release -p mulligan-mujoco-sim --example
/// expert_sweep -- --arm panda`; docs/results.md has its numbers).
#[test]
fn the_expert_completes_both_square_scenes_through_the_panda() {
    let (failed, unreachable) = expert_failures(&SquareNarrow, 24);
    assert!(
        failed.len() <= 1 && unreachable.is_empty(),
        "SQUARE-NARROW: failed {failed:?}, out of reach {unreachable:?}"
    );
    let (failed, unreachable) = expert_failures(&SquareBroad, 24);
    assert!(failed.len() <= 1, "SQUARE-BROAD: failed {failed:?} (out of reach {unreachable:?})");
}

/// The reach check: SQUARE-NARROW's poses are inside the arm's reach; a peg at the far corner of
/// the table is not.
#[test]
fn the_reach_check_tells_a_far_peg_from_a_near_one() {
    let (_, placement) = states(&SquareNarrow, 1, 1).remove(0);
    let spec = SceneSpec::from_placement(&placement).unwrap();
    let near = reach(&spec).unwrap();
    assert!(near.reachable(), "{near:?}");
    let mut far = spec.clone();
    far.peg.x = 0.39;
    far.peg.y = 0.3;
    let r = reach(&far).unwrap();
    assert!(!r.reachable() && r.grasp < REACH_TOLERANCE && r.insert > 0.02, "{r:?}");
}

/// robosuite 1.5.2 itself (`fixtures/gen_robosuite_osc.py`: its NutAssemblySquare Panda under its
/// OSC_POSE, on MuJoCo 3.17 as here) driven by 60 actions through free space, and the same
/// actions on the composed Panda: the grip site's paths agree to within [`PATH_TOLERANCE`], its
/// orientation and the joints to within 1e-5.
#[test]
fn osc_pose_follows_robosuites_own_controller() {
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("../fixtures/robosuite_osc.json")).expect("the robosuite fixture");
    let v = |x: &serde_json::Value| -> Vec<f64> { x.as_array().unwrap().iter().map(|a| a.as_f64().unwrap()).collect() };
    let mut sim = panda_sim();
    let start = v(&fixture["start"]["ee_pos"]);
    let up = fixture["table_top"].as_f64().unwrap();
    let ours = sim.ee_pos();
    for i in 0..3 {
        assert!((ours[i] + if i == 2 { up } else { 0.0 } - start[i]).abs() < 1e-12, "start {ours:?} vs {start:?}");
    }
    let (mut worst_pos, mut worst_q, mut worst_r) = (0.0f64, 0.0f64, 0.0f64);
    for (a, want) in fixture["actions"].as_array().unwrap().iter().zip(fixture["steps"].as_array().unwrap()) {
        let a = v(a);
        let action = Action {
            delta_pos: [a[0], a[1], a[2]].map(|x| x * panda::MAX_DELTA_POS),
            delta_rot: [a[3], a[4], a[5]].map(|x| x * panda::MAX_DELTA_ROT),
            gripper: a[6],
        };
        sim.apply(&action).unwrap();
        let (pos, q) = (v(&want["ee_pos"]), v(&want["qpos"]));
        let ee = sim.ee_pos();
        let e = (0..3).map(|i| (ee[i] + if i == 2 { up } else { 0.0 } - pos[i]).powi(2)).sum::<f64>().sqrt();
        worst_pos = worst_pos.max(e);
        let joints = sim.arm_joints().unwrap();
        worst_q = worst_q.max((0..7).map(|i| (joints[i] - q[i]).abs()).fold(0.0, f64::max));
        let mat = v(&want["ee_mat"]);
        let ours = sim.grip_matrix();
        worst_r = worst_r.max((0..9).map(|i| (ours[i] - mat[i]).abs()).fold(0.0, f64::max));
    }
    println!(
        "robosuite vs ours over 60 steps: grip site {worst_pos:.3e} m, its orientation {worst_r:.3e}, joints {worst_q:.3e} rad"
    );
    assert!(worst_pos < PATH_TOLERANCE, "grip site {worst_pos} m from robosuite's");
    assert!(worst_r < 1e-5 && worst_q < 1e-5, "orientation {worst_r}, joints {worst_q} rad from robosuite's");
}

/// How far the composed Panda's grip site may be from robosuite's over the fixture's path (m):
/// both run MuJoCo 3.17 on the same files, so only the order of floating-point sums differs
/// (measured: 1.7e-8 m, joints 1.6e-7 rad over the 60 steps).
const PATH_TOLERANCE: f64 = 1e-6;

/// robomimic's low-dimensional Square on the Panda: end effector, gripper joints, the objects,
/// the nut in the end effector's frame; none of the floating hand's task features.
#[test]
fn the_panda_observes_what_robomimic_gives() {
    let (_, placement) = states(&SquareNarrow, 1, 1).remove(0);
    let mut robot = SimRobot::new(SimConfig::for_arm(Arm::Panda));
    let obs = robot.reset(&placement, EpisodePurpose::Evaluation).unwrap();
    let layout = robot.observation_layout().to_vec();
    assert_eq!(obs.values.len(), layout.len());
    let names: Vec<&str> = layout.iter().map(String::as_str).collect();
    assert_eq!(&names[..9], ["ee.x", "ee.y", "ee.z", "ee.qw", "ee.qx", "ee.qy", "ee.qz", "gripper.q0", "gripper.q1"]);
    assert!(!names.iter().any(|n| n.starts_with("grasp.") || n.starts_with("peg.d") || *n == "gripper.command"));
    let at = |n: &str| obs.values[names.iter().position(|m| *m == n).unwrap_or_else(|| panic!("no {n}"))];
    let nut = placement.objects.iter().find(|o| o.kind == "square-nut").unwrap().name.clone();
    // The nut's pose in the end effector's frame: its length is the distance, and turned back
    // by the hand's orientation it is the world-frame offset.
    let rel = [at(&format!("{nut}.to_ee.x")), at(&format!("{nut}.to_ee.y")), at(&format!("{nut}.to_ee.z"))];
    let world = [
        at(&format!("{nut}.x")) - at("ee.x"),
        at(&format!("{nut}.y")) - at("ee.y"),
        at(&format!("{nut}.z")) - at("ee.z"),
    ];
    let [w, x, y, z] = [at("ee.qw"), at("ee.qx"), at("ee.qy"), at("ee.qz")];
    // R(q) · rel
    let r = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ];
    for i in 0..3 {
        let back: f64 = (0..3).map(|j| r[i][j] * rel[j]).sum();
        assert!((back - world[i]).abs() < 1e-12, "axis {i}: {back} vs {}", world[i]);
    }
    assert!((at("gripper.q0") - 0.04).abs() < 1e-12 && (at("gripper.q1") + 0.04).abs() < 1e-12);
}
