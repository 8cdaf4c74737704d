//! The runner's sim loop against raw `mj_step` on the same model, in the same run: the loop is
//! `SimRobot::step` with the policy stubbed as a constant action (an evaluation episode, reset
//! at the horizon); the baseline is `mj_step` alone on the SQUARE-NARROW scene's model, from
//! the same initial state. Prints both rates (physics steps per second), and the ratio, which
//! issue #6 wants ≥ 0.9. `cargo bench -p mulligan-mujoco-sim` (harness = false).

use std::time::{Duration, Instant};

use mulligan_core::task::{Placement, Point, Pose};
use mulligan_mujoco_sim::scene::{SUBSTEPS, SceneSpec};
use mulligan_mujoco_sim::sim::Sim;
use mulligan_mujoco_sim::{SimConfig, SimRobot};
use mulligan_robot::{Action, EpisodePurpose, Robot};

const ROUND: Duration = Duration::from_millis(1500);

fn placement() -> Placement {
    mulligan_task_square::placement(Pose { x: -0.112, y: 0.17, z: 0.0, yaw: 0.7 }, Point { x: 0.23, y: 0.10 })
}

fn raw_rate(sim: &mut Sim) -> f64 {
    sim.reset();
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed() < ROUND {
        for _ in 0..SUBSTEPS {
            sim.raw_step();
        }
        n += SUBSTEPS as u64;
        if n.is_multiple_of(400 * SUBSTEPS as u64) {
            sim.reset();
        }
    }
    n as f64 / start.elapsed().as_secs_f64()
}

fn loop_rate(robot: &mut SimRobot, placement: &Placement) -> Result<f64, mulligan_robot::RobotError> {
    let action = Action { gripper: -1.0, ..Action::default() };
    robot.reset(placement, EpisodePurpose::Evaluation)?;
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed() < ROUND {
        let step = robot.step(Some(&action))?;
        std::hint::black_box(&step);
        n += SUBSTEPS as u64;
        if step.done {
            robot.take_operator_events();
            robot.reset(placement, EpisodePurpose::Evaluation)?;
        }
    }
    Ok(n as f64 / start.elapsed().as_secs_f64())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let placement = placement();
    let mut sim = Sim::new(&SceneSpec::from_placement(&placement)?)?;
    let mut robot = SimRobot::new(SimConfig::default());
    // Warm up both, then alternate so load changes on the machine hit both alike.
    raw_rate(&mut sim);
    loop_rate(&mut robot, &placement)?;
    let (mut raw, mut lp) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        raw.push(raw_rate(&mut sim));
        lp.push(loop_rate(&mut robot, &placement)?);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (raw, lp) = (median(&mut raw), median(&mut lp));
    println!("raw mj_step:            {raw:>10.0} steps/s");
    println!("sim loop (const action): {lp:>10.0} steps/s ({:.0} control steps/s)", lp / SUBSTEPS as f64);
    println!("ratio loop / raw:        {:>10.3} (issue #6 wants >= 0.9)", lp / raw);
    Ok(())
}
