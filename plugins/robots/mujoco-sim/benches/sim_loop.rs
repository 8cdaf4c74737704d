//! The runner's sim loop against raw `mj_step` on the same model, for each arm, and the Panda's
//! against robosuite's own `env.step`, in the same run (rounds alternate, so load changes on
//! the machine hit every side alike).
//!
//! - **loop**: `SimRobot::step` with the policy stubbed as a constant action (evaluation
//!   episodes of 400 control steps; episodes per second from the stepping rate and the reset's
//!   time, each measured);
//! - **raw**: `mj_step` alone on the same scene's model from the same initial state (the
//!   Panda held against gravity by its bias forces, no controller: `Sim::raw_step`);
//! - **robosuite** (Panda, when `MULLIGAN_ROBOSUITE_PYTHON` names the interpreter of the venv
//!   of `fixtures/requirements.txt`): NutAssemblySquare's `env.step` with the same constant
//!   action, each round's stepping and one reset timed (`benches/robosuite_steps.py`).
//!
//! Prints physics steps per second (stepping alone), episodes per second (stepping and resets)
//! and the ratios. The floating hand's
//! loop/raw ratio is issue #6's (≥ 0.9); the Panda's loop runs its operational-space controller
//! at every physics step, which raw `mj_step` does not. `cargo bench -p mulligan-mujoco-sim
//! --bench sim_loop` (harness = false).

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

use mulligan_core::task::{Placement, Point, Pose};
use mulligan_mujoco_sim::scene::{Arm, SUBSTEPS, SceneSpec};
use mulligan_mujoco_sim::sim::Sim;
use mulligan_mujoco_sim::{SimConfig, SimRobot};
use mulligan_robot::{Action, EpisodePurpose, Robot};

const ROUND: Duration = Duration::from_millis(1500);
/// Control steps per episode, on every side.
const HORIZON: u64 = 400;

type Error = Box<dyn std::error::Error>;

fn placement() -> Placement {
    mulligan_task_square::placement(Pose { x: -0.112, y: 0.17, z: 0.0, yaw: 0.7 }, Point { x: 0.23, y: 0.10 })
}

/// Physics steps per second of `mj_step` alone (resets at the horizon, not timed).
fn raw_rate(sim: &mut Sim) -> f64 {
    sim.reset();
    let mut stepping = Duration::ZERO;
    let mut n = 0u64;
    let start = Instant::now();
    while start.elapsed() < ROUND {
        let t = Instant::now();
        for _ in 0..SUBSTEPS {
            sim.raw_step();
        }
        stepping += t.elapsed();
        n += SUBSTEPS as u64;
        if n.is_multiple_of(HORIZON * SUBSTEPS as u64) {
            sim.reset();
        }
    }
    n as f64 / stepping.as_secs_f64()
}

/// Physics steps per second and episodes per second of the sim loop: episodes of [`HORIZON`]
/// steps at the measured stepping rate plus the measured reset time.
fn loop_rate(robot: &mut SimRobot, placement: &Placement) -> Result<(f64, f64), Error> {
    let action = Action { gripper: -1.0, ..Action::default() };
    robot.reset(placement, EpisodePurpose::Evaluation)?;
    let (mut stepping, mut resetting) = (Duration::ZERO, Duration::ZERO);
    let (mut n, mut resets) = (0u64, 0u64);
    let start = Instant::now();
    while start.elapsed() < ROUND {
        let t = Instant::now();
        let step = robot.step(Some(&action))?;
        std::hint::black_box(&step);
        stepping += t.elapsed();
        n += 1;
        if step.done {
            let t = Instant::now();
            robot.take_operator_events();
            robot.reset(placement, EpisodePurpose::Evaluation)?;
            resetting += t.elapsed();
            resets += 1;
        }
    }
    Ok(rates(n, stepping.as_secs_f64(), resetting.as_secs_f64() / resets.max(1) as f64))
}

/// Physics steps per second, and episodes per second of [`HORIZON`] control steps with one
/// reset each, from `steps` control steps in `seconds` and a reset of `reset` seconds.
fn rates(steps: u64, seconds: f64, reset: f64) -> (f64, f64) {
    let per_step = seconds / steps.max(1) as f64;
    (SUBSTEPS as f64 / per_step, 1.0 / (HORIZON as f64 * per_step + reset))
}

/// robosuite's `env.step` in a Python process of its own, driven round by round.
struct Robosuite {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Robosuite {
    fn start(python: &str) -> Result<Self, Error> {
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/robosuite_steps.py");
        let mut child = Command::new(python)
            .arg(script)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()?;
        let stdin = child.stdin.take().ok_or("no stdin")?;
        let mut stdout = BufReader::new(child.stdout.take().ok_or("no stdout")?);
        let mut line = String::new();
        stdout.read_line(&mut line)?;
        if line.trim() != "ready" {
            return Err(format!("robosuite_steps.py did not start (said {line:?})").into());
        }
        Ok(Robosuite { child, stdin, stdout })
    }

    /// Physics steps per second and episodes per second of one round.
    fn rate(&mut self) -> Result<(f64, f64), Error> {
        writeln!(self.stdin, "go {}", ROUND.as_secs_f64())?;
        let mut line = String::new();
        self.stdout.read_line(&mut line)?;
        let v: Vec<f64> = line.split_whitespace().map(str::parse).collect::<Result<_, _>>()?;
        let [steps, seconds, reset] = v[..] else { return Err(format!("robosuite_steps.py said {line:?}").into()) };
        Ok(rates(steps as u64, seconds, reset))
    }
}

impl Drop for Robosuite {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "quit");
        let _ = self.child.wait();
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Error> {
    let placement = placement();
    let mut robosuite = match std::env::var("MULLIGAN_ROBOSUITE_PYTHON") {
        Ok(python) => Some(Robosuite::start(&python)?),
        Err(_) => None,
    };
    for arm in [Arm::Floating, Arm::Panda] {
        let mut sim = Sim::new(&SceneSpec::from_placement(&placement)?.with_arm(arm))?;
        let mut robot = SimRobot::new(SimConfig { horizon: HORIZON, ..SimConfig::for_arm(arm) });
        let theirs = if arm == Arm::Panda { robosuite.as_mut() } else { None };
        let mut theirs = theirs;
        // Warm up, then alternate.
        raw_rate(&mut sim);
        loop_rate(&mut robot, &placement)?;
        let (mut raw, mut lp, mut eps, mut rs, mut rs_eps) = (vec![], vec![], vec![], vec![], vec![]);
        for _ in 0..3 {
            raw.push(raw_rate(&mut sim));
            let (l, e) = loop_rate(&mut robot, &placement)?;
            lp.push(l);
            eps.push(e);
            if let Some(r) = theirs.as_deref_mut() {
                let (s, e) = r.rate()?;
                rs.push(s);
                rs_eps.push(e);
            }
        }
        let (raw, lp, eps) = (median(raw), median(lp), median(eps));
        println!("{}:", arm.name());
        println!("  raw mj_step:             {raw:>10.0} steps/s");
        println!("  sim loop (const action): {lp:>10.0} steps/s, {eps:.2} episodes/s of {HORIZON} steps");
        let want = if arm == Arm::Floating { " (issue #6 wants >= 0.9)" } else { " (OSC at every physics step)" };
        println!("  ratio loop / raw:        {:>10.3}{want}", lp / raw);
        if !rs.is_empty() {
            let (rs, rs_eps) = (median(rs), median(rs_eps));
            println!("  robosuite env.step:      {rs:>10.0} steps/s, {rs_eps:.2} episodes/s of {HORIZON} steps");
            println!("  ratio loop / robosuite:  {:>10.3} in episodes per second", eps / rs_eps);
        } else if arm == Arm::Panda {
            println!("  robosuite env.step:      not run (set MULLIGAN_ROBOSUITE_PYTHON to its venv's python)");
        }
    }
    Ok(())
}
