//! Training one arm for one round: with the built-in trainer (`mulligan-learn`: the actor by BC
//! on the arm's D_h, the critic by IQL on its D_all, both exported to the ONNX contract), or with
//! the configuration's external `train.command` on the same episodes, its models checked against
//! the contract. Seeded from the campaign seed, the round and the arm, so a resumed campaign
//! retrains to the same models.

use std::path::Path;

use mulligan_learn::CameraInput;
use mulligan_learn::data::TrainingSet;
use mulligan_learn::external::{ExternalJob, run_external};
use mulligan_learn::train::{ActorConfig, CriticConfig, train_actor, train_critic};
use mulligan_store::recorder::Camera;
use mulligan_store::store::{Episode, Store};

use super::config::Config;
use super::progress::Progress;
use crate::Context;
use crate::Failure;

/// The training set of `episodes` (finished episodes of the store): with the images of the
/// cameras `train.cameras` names and only the observation values `train.obs` names, if any.
pub fn training_set(store: &Store, episodes: &[Episode], config: &Config) -> Result<TrainingSet, Failure> {
    let t = &config.train;
    if t.cameras.is_empty() && t.obs.is_none() {
        return TrainingSet::from_episodes(store, episodes).or_other(|| "training data");
    }
    let cameras: Vec<CameraInput> = t
        .cameras
        .iter()
        .map(|c| CameraInput { name: c.name.clone(), width: c.width, height: c.height, fit: c.fit })
        .collect();
    TrainingSet::from_episodes_seeing(store, episodes, &cameras, t.obs.as_deref()).or_other(|| "training data")
}

/// Whether a robot with observation `layout` and `cameras` records what the built-in networks
/// are to see (`train.obs`, `train.cameras`): checked before each episode is recorded, so a
/// campaign that could not train on its episodes stops before the first, naming the field.
pub fn check_robot(config: &Config, layout: &[String], cameras: &[Camera]) -> Result<(), Failure> {
    let t = &config.train;
    for (i, name) in t.obs.iter().flatten().enumerate() {
        if !layout.contains(name) {
            return Err(Failure::input(format!(
                "train.obs[{i}]: the robot's observation has no {name:?} (it has: {})",
                layout.join(", ")
            )));
        }
    }
    for (i, c) in t.cameras.iter().enumerate() {
        if !cameras.iter().any(|r| r.name == c.name) {
            let have: Vec<&str> = cameras.iter().map(|r| r.name.as_str()).collect();
            return Err(Failure::input(format!(
                "train.cameras[{i}].name: the robot records no camera {:?} (its cameras: [{}]; mujoco-sim: [[sim.cameras]], franka-ros2: [[ros2.cameras]])",
                c.name,
                have.join(", ")
            )));
        }
    }
    Ok(())
}

/// Trains the actor and returns its ONNX bytes.
pub fn actor(set: &TrainingSet, config: &Config, seed: u64, progress: &mut Progress) -> Result<Vec<u8>, Failure> {
    let cfg = ActorConfig {
        horizon: config.policy.horizon,
        exec_horizon: config.policy.exec_horizon,
        hidden: config.train.hidden.clone(),
        steps: config.train.actor_steps,
        batch: config.train.batch,
        seed,
        report_every: 50,
        ..ActorConfig::default()
    };
    let trained = train_actor(set, &cfg, &mut |p| progress.training(p.model, p.step, p.steps, p.loss))
        .or_other(|| "training the actor")?;
    mulligan_learn::onnx::export_actor(&trained.net, &trained.spec).or_other(|| "exporting the actor")
}

/// Trains the critic and returns its ONNX bytes.
pub fn critic(set: &TrainingSet, config: &Config, seed: u64, progress: &mut Progress) -> Result<Vec<u8>, Failure> {
    let cfg = CriticConfig {
        horizon: config.policy.horizon,
        exec_horizon: config.policy.exec_horizon,
        hidden: config.train.hidden.clone(),
        steps: config.train.critic_steps,
        batch: config.train.batch,
        seed,
        report_every: 50,
        ..CriticConfig::default()
    };
    let trained = train_critic(set, &cfg, &mut |p| progress.training(p.model, p.step, p.steps, p.loss))
        .or_other(|| "training the critic")?;
    mulligan_learn::onnx::export_critic(&trained.net, &trained.spec).or_other(|| "exporting the critic")
}

/// The external trainer's job for one round (`critic`: the round needs a critic too).
pub fn job(command: &str, config: &Config, round: u32, seed: u64, critic: bool) -> ExternalJob {
    ExternalJob {
        command: command.to_owned(),
        round,
        seed,
        horizon: config.policy.horizon,
        exec_horizon: config.policy.exec_horizon,
        critic,
        timeout: std::time::Duration::from_secs(
            60 * config.train.timeout_minutes.unwrap_or(super::config::DEFAULT_TRAIN_TIMEOUT_MINUTES),
        ),
    }
}

/// Runs `job` on `episodes` in the folder `work` (emptied first: a run cut short is redone) and
/// returns the ONNX bytes of the actor and, if the job asked for one, of the critic.
pub fn external(
    store: &Store,
    episodes: &[Episode],
    work: &Path,
    job: &ExternalJob,
    progress: &mut Progress,
) -> Result<(Vec<u8>, Option<Vec<u8>>), Failure> {
    // A run cut short (the runner killed) may have left its trainer running: stop it first.
    if mulligan_learn::supervise::kill_leftover(work) {
        progress.note(&format!("stopped the trainer an earlier run left in {}", work.display()));
    }
    if work.exists() {
        std::fs::remove_dir_all(work).or_other(|| format!("cannot empty {}", work.display()))?;
    }
    progress.note(&format!("training with `{}` in {}", job.command, work.display()));
    let out = run_external(store, episodes, work, job).or_other(|| "training")?;
    let read = |p: &Path| std::fs::read(p).or_other(|| format!("{}", p.display()));
    let critic = match &out.critic {
        Some((path, _)) => Some(read(path)?),
        None => None,
    };
    Ok((read(&out.actor_path)?, critic))
}
