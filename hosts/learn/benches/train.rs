//! `cargo bench -p mulligan-learn --bench train`: the built-in trainer's optimiser steps per
//! second (#21 part 2) beside PyTorch on the CPU training the same networks with the same
//! optimiser on the same samples (`benches/train_baseline.py`), in one run, on one thread and on
//! two.
//!
//! Sizes are the embedded campaign defaults: observation 30, action 7, H = 8, h = 4, MLPs
//! 128-128 with SiLU, a 32-wide timestep embedding, 100 training timesteps, batch 256; the actor's
//! loss is the clean-sample denoising MSE with AdamW (lr 1e-3, weight decay 1e-6), the critic's
//! the Q regression plus the expectile-weighted DIVL cross-entropy over 51 bins with AdamW (lr
//! 3e-4), both as `mulligan_learn::train` computes them. The samples are seeded synthetic
//! episodes (60 × 120 frames, every frame a human one), written for the baseline to read. The
//! critic's λ-targets are computed once, at its first step, on both sides (the campaign refreshes
//! them every `target_interval` steps). Each side reads its loss back every step, as ours does to
//! stop on a non-finite one. Goal: ≥ 1.5× PyTorch's steps per second, on one thread and on two.
//!
//! PyTorch comes from the opt-in interop venv (`MULLIGAN_TORCH_PYTHON`, else
//! `target/interop-venv/bin/python`: `cargo xtask test-interop` makes it).
//! `-- --quick` runs a few steps per side (a smoke test).

use std::path::{Path, PathBuf};
use std::process::Command;

use mulligan_learn::data::{Episode, TrainingSet};
use mulligan_learn::rng::Gaussian;
use mulligan_learn::train::{ActorConfig, CriticConfig, train_actor, train_critic};

const O: usize = 30;
const A: usize = 7;
const H: usize = 8;
const HE: usize = 4;
const HIDDEN: [usize; 2] = [128, 128];
const BATCH: usize = 256;
const EPISODES: usize = 60;
const FRAMES: usize = 120;
const ROUNDS: usize = 2;

type Error = Box<dyn std::error::Error>;

/// The seeded synthetic episodes: smooth random walks, success at the end of every other one.
fn data() -> Result<TrainingSet, Error> {
    let mut rng = Gaussian::new(21);
    let episodes = (0..EPISODES)
        .map(|e| {
            let mut obs = vec![0f32; FRAMES * O];
            let mut actions = vec![0f32; FRAMES * A];
            rng.fill(&mut obs[..O]);
            rng.fill(&mut actions);
            for t in 1..FRAMES {
                for k in 0..O {
                    obs[t * O + k] = obs[(t - 1) * O + k] + 0.1 * actions[(t - 1) * A + k % A];
                }
            }
            let mut rewards = vec![0.0; FRAMES];
            rewards[FRAMES - 1] = f64::from(u8::from(e % 2 == 0));
            Episode { obs, actions, rewards, terminated: e % 2 == 0, in_d_h: vec![true; FRAMES] }
        })
        .collect();
    Ok(TrainingSet::new(O, A, episodes)?)
}

fn actor_config(steps: usize) -> ActorConfig {
    ActorConfig {
        horizon: H,
        exec_horizon: HE,
        hidden: HIDDEN.to_vec(),
        steps,
        batch: BATCH,
        report_every: 0,
        ..ActorConfig::default()
    }
}

fn critic_config(steps: usize) -> CriticConfig {
    CriticConfig {
        horizon: H,
        exec_horizon: HE,
        hidden: HIDDEN.to_vec(),
        steps,
        batch: BATCH,
        target_interval: steps,
        report_every: 0,
        ..CriticConfig::default()
    }
}

/// Writes `values` as little-endian f32.
fn write_f32(path: &Path, values: &[f32]) -> Result<(), Error> {
    Ok(std::fs::write(path, values.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())?)
}

/// Child mode: trains `model` for `steps` in this process (its rayon pool sized by
/// `RAYON_NUM_THREADS`, set by the parent) and prints the optimiser steps per second.
fn child(model: &str, steps: usize) -> Result<(), Error> {
    let set = data()?;
    let samples_per_s = match model {
        "actor" => train_actor(&set, &actor_config(steps), &mut |_| {})?.report.samples_per_sec,
        "critic" => train_critic(&set, &critic_config(steps), &mut |_| {})?.report.samples_per_sec,
        other => return Err(format!("unknown model {other:?}").into()),
    };
    println!("{{\"steps_per_s\":{:.3}}}", samples_per_s / BATCH as f64);
    Ok(())
}

/// The last line of a command's output as JSON's `steps_per_s`.
fn steps_per_s(cmd: &mut Command) -> Result<f64, Error> {
    let out = cmd.output()?;
    if !out.status.success() {
        return Err(format!("{cmd:?} failed: {}", String::from_utf8_lossy(&out.stderr)).into());
    }
    let text = String::from_utf8(out.stdout)?;
    let line = text.lines().last().ok_or("no output")?;
    let v: serde_json::Value = serde_json::from_str(line)?;
    v["steps_per_s"].as_f64().ok_or_else(|| format!("no steps_per_s in {line}").into())
}

fn torch_python() -> PathBuf {
    std::env::var_os("MULLIGAN_TORCH_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/interop-venv/bin/python"))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--child") {
        let model = args.get(i + 1).ok_or("--child MODEL STEPS")?;
        let steps = args.get(i + 2).ok_or("--child MODEL STEPS")?.parse()?;
        return child(model, steps);
    }
    let quick = args.iter().any(|a| a == "--quick");
    let (actor_steps, critic_steps) = if quick { (20, 20) } else { (600, 300) };
    let dir = tempfile::tempdir()?;
    let set = data()?;
    let bc = set.bc_samples(H);
    let cs = set.critic_samples(HE);
    write_f32(&dir.path().join("bc_obs.f32"), &bc.obs)?;
    write_f32(&dir.path().join("bc_actions.f32"), &bc.actions)?;
    write_f32(&dir.path().join("critic_obs.f32"), &cs.obs)?;
    write_f32(&dir.path().join("critic_actions.f32"), &cs.actions)?;
    let python = torch_python();
    let me = std::env::current_exe()?;
    println!(
        "# trainer steps per second, batch {BATCH}, obs {O}, action {A}, H {H}, h {HE}, MLPs {HIDDEN:?}; {ROUNDS} alternating rounds, medians"
    );
    println!(
        "{:8} {:>7} {:>12} {:>14} {:>8}  {:8} met",
        "model", "threads", "ours step/s", "torch step/s", "ratio", "goal"
    );
    for (model, steps) in [("actor", actor_steps), ("critic", critic_steps)] {
        for threads in [1usize, 2] {
            let (mut ours, mut torch) = (Vec::new(), Vec::new());
            for _ in 0..ROUNDS {
                ours.push(steps_per_s(
                    Command::new(&me)
                        .args(["--child", model, &steps.to_string()])
                        .env("RAYON_NUM_THREADS", threads.to_string()),
                )?);
                torch.push(
                    steps_per_s(
                        Command::new(&python)
                            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/train_baseline.py"))
                            .args([model, &steps.to_string(), &threads.to_string()])
                            .arg(dir.path())
                            .args([O, A, H, HE, BATCH, HIDDEN[0], HIDDEN[1]].map(|v| v.to_string())),
                    )
                    .map_err(|e| format!("the PyTorch baseline ({}): {e}", python.display()))?,
                );
            }
            let (o, t) = (median(ours), median(torch));
            let ratio = o / t;
            println!(
                "{model:8} {threads:>7} {o:>12.1} {t:>14.1} {ratio:>7.2}×  {:8} {}",
                "≥ 1.5×",
                if ratio >= 1.5 { "yes" } else { "NO" }
            );
        }
    }
    Ok(())
}
