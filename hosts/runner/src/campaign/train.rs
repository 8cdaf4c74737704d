//! Training one arm for one round with the built-in trainer (`mulligan-learn`): the actor by
//! BC on the arm's D_h, the critic by IQL on its D_all, both exported to the ONNX contract.
//! Seeded from the campaign seed, the round and the arm, so a resumed campaign retrains to the
//! same models.

use mulligan_learn::data::TrainingSet;
use mulligan_learn::train::{ActorConfig, CriticConfig, train_actor, train_critic};
use mulligan_store::store::{Episode, Store};

use super::config::Config;
use super::progress::Progress;
use crate::Failure;

fn other(e: impl std::fmt::Display) -> Failure {
    Failure::Other(e.to_string())
}

/// The training set of `episodes` (finished episodes of the store).
pub fn training_set(store: &Store, episodes: &[Episode]) -> Result<TrainingSet, Failure> {
    TrainingSet::from_episodes(store, episodes).map_err(|e| other(format!("training data: {e}")))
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
        .map_err(|e| other(format!("training the actor: {e}")))?;
    mulligan_learn::onnx::export_actor(&trained.net, &trained.spec)
        .map_err(|e| other(format!("exporting the actor: {e}")))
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
        .map_err(|e| other(format!("training the critic: {e}")))?;
    mulligan_learn::onnx::export_critic(&trained.net, &trained.spec)
        .map_err(|e| other(format!("exporting the critic: {e}")))
}
