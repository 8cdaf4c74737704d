//! The expert alone over Sobol initial states of each scene: prints the success rate per task.
//! On the Panda, each failure is checked for reach ([`mulligan_mujoco_sim::reach`]): the states
//! whose grasp or insertion pose the arm cannot get its hand to are named, and the rate over the
//! reachable ones printed (what the threshold applies to).
//!
//! `cargo run --release -p mulligan-mujoco-sim --example expert_sweep -- --states 500`
//! (options: `--states N` (default 500), `--seed S` (Sobol scrambling and operator seed, default
//! 1), `--task square-narrow|square-broad|thread-nut` (default all three), `--arm floating|panda`
//! (default floating), `--verbose`).

use mulligan_core::sobol::sobol;
use mulligan_mujoco_sim::scene::{Arm, SceneSpec};
use mulligan_mujoco_sim::{SimConfig, SimRobot};
use mulligan_robot::{EpisodePurpose, Robot};
use mulligan_task_sdk::Task;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).cloned();
    let states: u32 =
        value("--states").map_or(Ok(500), |v| v.parse()).unwrap_or_else(|e| fail(&format!("--states: {e}")));
    let seed: u32 = value("--seed").map_or(Ok(1), |v| v.parse()).unwrap_or_else(|e| fail(&format!("--seed: {e}")));
    let only = value("--task");
    let arm =
        Arm::parse(value("--arm").as_deref().unwrap_or("floating")).unwrap_or_else(|e| fail(&format!("--arm: {e}")));
    let verbose = args.iter().any(|a| a == "--verbose");
    let tasks: [(&str, &dyn Task); 3] = [
        ("square-narrow", &mulligan_task_square::SquareNarrow),
        ("square-broad", &mulligan_task_square::SquareBroad),
        ("thread-nut", &mulligan_task_thread_nut::ThreadNut),
    ];
    let mut all_ok = true;
    for (id, task) in tasks {
        let info = task.describe();
        if only.as_deref().is_some_and(|t| t != id) {
            continue;
        }
        let points = sobol(&info.space, seed, 0, states).unwrap_or_else(|e| fail(&format!("sobol: {e}")));
        let mut robot = SimRobot::new(SimConfig { seed: u64::from(seed), ..SimConfig::for_arm(arm) });
        let (mut ok, mut steps, mut unreachable) = (0u32, 0u64, 0u32);
        let started = std::time::Instant::now();
        for (i, state) in points.iter().enumerate() {
            let placement = task.place(state).unwrap_or_else(|e| fail(&format!("{id} place: {e}")));
            robot.reset(&placement, EpisodePurpose::Demo).unwrap_or_else(|e| fail(&format!("{id} reset: {e}")));
            loop {
                let step = robot.step(None).unwrap_or_else(|e| fail(&format!("{id} step: {e}")));
                steps += 1;
                if step.done {
                    break;
                }
            }
            let out = robot.outcome();
            ok += u32::from(out.success);
            if !out.success && arm == Arm::Panda {
                let spec = SceneSpec::from_placement(&placement).unwrap_or_else(|e| fail(&format!("{id} scene: {e}")));
                let r = mulligan_mujoco_sim::reach::reach(&spec).unwrap_or_else(|e| fail(&format!("{id} reach: {e}")));
                if !r.reachable() {
                    unreachable += 1;
                    println!(
                        "  {id} #{i} out of reach (hand {:.1} mm from the grasp pose, {:.1} mm from the pose over the peg): state {state:?}",
                        1e3 * r.grasp,
                        1e3 * r.insert
                    );
                    continue;
                }
            }
            if verbose && !out.success {
                println!(
                    "  {id} #{i} failed at stage {:?}: state {state:?}, events {:?}",
                    out.failed_stage,
                    robot.events()
                );
            }
        }
        let reachable = states - unreachable;
        let rate = f64::from(ok) / f64::from(reachable.max(1));
        println!(
            "{id}: expert success {ok}/{states} = {:.1}%; {unreachable} out of reach; {ok}/{reachable} = {:.1}% of the reachable ({:.1} steps/episode, {:.1} s)",
            100.0 * f64::from(ok) / f64::from(states.max(1)),
            100.0 * rate,
            steps as f64 / f64::from(states.max(1)),
            started.elapsed().as_secs_f64()
        );
        // The floating hand's expert is held to 98%, the Panda's to the 95% of the
        // reachable states.
        all_ok &= rate >= if arm == Arm::Panda { 0.95 } else { 0.98 };
    }
    if !all_ok {
        std::process::exit(1);
    }
}

fn fail(msg: &str) -> ! {
    eprintln!("expert_sweep: {msg}");
    std::process::exit(2)
}
