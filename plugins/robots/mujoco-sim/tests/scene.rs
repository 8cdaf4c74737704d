//! The scene's geometry comes from the placement: the built-in tasks' outlines and heights give
//! back the sizes they were drawn from exactly (robosuite's square nut and peg, THREAD NUT's
//! ring and rod), shapes the simulator cannot build are refused naming the object, and a task
//! whose stages are not the ones the physics reports is refused before any episode.

mod common;

use std::f64::consts::PI;

use common::states;
use mulligan_core::task::{Stage, kinds};
use mulligan_mujoco_sim::check_task;
use mulligan_mujoco_sim::scene::{NutShape, PegShape, SceneSpec};
use mulligan_robot::RobotError;
use mulligan_task_sdk::Task;
use mulligan_task_square::SquareNarrow;
use mulligan_task_thread_nut::ThreadNut;

#[test]
fn built_in_tasks_give_back_their_sizes_exactly() {
    let (_, square) = states(&SquareNarrow, 1, 1).remove(0);
    let s = SceneSpec::from_placement(&square).unwrap();
    let nut = NutShape {
        handle_start: 0.04375,
        handle_end: 0.07925,
        handle_half_width: 0.015875,
        hole_half: 0.02275,
        thickness: 0.02,
        yaw_period: PI / 2.0,
    };
    assert_eq!((s.nut_shape, s.peg_shape), (nut, PegShape { half: 0.016, height: 0.13 }));
    let mjcf = s.mjcf();
    for geom in [r#"pos="0 0.03325 0" size="0.04375 0.0105 0.01""#, r#"size="0.016 0.016 0.065""#] {
        assert!(mjcf.contains(geom), "{geom} not in the square scene");
    }
    let (_, round) = states(&ThreadNut, 1, 1).remove(0);
    let r = SceneSpec::from_placement(&round).unwrap();
    let ring = NutShape {
        handle_start: 0.035,
        handle_end: 0.07,
        handle_half_width: 0.015875,
        hole_half: 0.018,
        thickness: 0.02,
        yaw_period: 0.0,
    };
    assert_eq!((r.nut_shape, r.peg_shape), (ring, PegShape { half: 0.014, height: 0.13 }));
}

#[test]
fn shapes_the_simulator_cannot_build_are_refused_naming_the_object() {
    let (_, good) = states(&SquareNarrow, 1, 1).remove(0);
    let refused = |edit: &dyn Fn(&mut mulligan_core::task::Placement), want: &str| {
        let mut p = good.clone();
        edit(&mut p);
        match SceneSpec::from_placement(&p) {
            Err(RobotError::InvalidPlacement(m)) => assert!(m.contains(want), "{want:?} not in {m:?}"),
            other => panic!("{want}: {other:?}"),
        }
    };
    refused(&|p| p.objects[0].outlines.truncate(1), "object \"nut\" (square-nut): a nut needs two outlines");
    refused(
        &|p| p.objects[1].outlines[0] = mulligan_core::task::shapes::rect(0.05, 0.05),
        "too wide for the nut's hole",
    );
    refused(&|p| p.objects[0].height = 0.5, "thickness");
    refused(&|p| p.objects[1].kind = "box".into(), "kind \"box\", which this simulator does not build");
    assert_eq!(good.objects[0].kind, kinds::SQUARE_NUT);
}

#[test]
fn only_tasks_with_the_simulated_stages_run() {
    let mut info = SquareNarrow.describe();
    check_task(&info).unwrap();
    info.stages.push(Stage { name: "release".into(), description: String::new() });
    let e = check_task(&info).unwrap_err();
    assert!(matches!(&e, RobotError::UnsupportedTask(m) if m.contains("\"release\"")), "{e}");
    info.stages = vec![Stage { name: "insert".into(), description: String::new() }, info.stages[0].clone()];
    assert!(check_task(&info).is_err(), "the order matters: the physics reports grasp as stage 0");
}
