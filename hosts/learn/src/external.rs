//! External trainers: a campaign's `train.command` (e.g. a lab's PyTorch Diffusion Policy
//! training script) run between rounds.
//!
//! [`run_external`] writes the round's training data (the episodes it is given: a campaign
//! arm's own and the shared demonstrations) with `mulligan_store::export::export_episodes`
//! (D_all with the D_h row index, `.npy` columns + `manifest.json`, format `mulligan-dataset` v1)
//! into `<work_dir>/data`, writes the job manifest `<work_dir>/train.json` (format
//! `mulligan-train` v1, below), runs the command with `sh -c` in `work_dir` with
//! `MULLIGAN_TRAIN_MANIFEST` naming the manifest (stdout and stderr go to `<work_dir>/train.log`,
//! bounded), in its own process group with a timeout and a parent-death signal
//! ([`crate::supervise`]), and then checks the ONNX files it wrote against the contract and the
//! round's sizes.
//!
//! `train.json`: `format`, `version`, `contract` (model contract version), `round`, `seed`,
//! `horizon` (H), `exec_horizon` (h), `observation_dim`, `action_dim`, `frames`, `d_h_frames`,
//! `episodes`, `data_dir` and `data_manifest` (absolute paths), and `outputs`: `actor` (path to
//! write) and `critic` (path, or null when the round deploys the actor alone).

use std::path::{Path, PathBuf};
use std::time::Duration;

use mulligan_store::Store;
use mulligan_store::store::Episode;
use serde_json::json;

use crate::contract::{self, ActorSpec, ContractError, CriticSpec, Dims};
use crate::onnx::{OnnxError, signature_from_bytes};
use crate::supervise::Ended;

/// Errors of an external training run.
#[derive(Debug, thiserror::Error)]
pub enum ExternalError {
    /// A bad argument.
    #[error("external trainer: `{field}`: {problem}")]
    Input {
        /// The field.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// Exporting the training data failed.
    #[error("external trainer: exporting the data: {0}")]
    Export(#[from] mulligan_store::export::ExportError),
    /// A file operation failed.
    #[error("external trainer: {path}: {op}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What was done.
        op: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// The command failed.
    #[error("external trainer: `{command}` {status}; last output:\n{log_tail}")]
    Command {
        /// The command.
        command: String,
        /// How it ended.
        status: String,
        /// The end of `train.log`.
        log_tail: String,
    },
    /// The command did not write a model it had to.
    #[error("external trainer: `{command}` did not write the {model} model {path}")]
    Missing {
        /// The command.
        command: String,
        /// `actor` or `critic`.
        model: &'static str,
        /// The expected path.
        path: PathBuf,
    },
    /// A returned file is not an ONNX model.
    #[error(transparent)]
    Onnx(#[from] OnnxError),
    /// A returned model does not match the contract or the round.
    #[error("external trainer: {model} {path}: {source}")]
    Contract {
        /// `actor` or `critic`.
        model: &'static str,
        /// The file.
        path: PathBuf,
        /// The mismatch.
        source: ContractError,
    },
}

/// What the round asks of the trainer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExternalJob {
    /// The shell command (`train.command`).
    pub command: String,
    /// The round index.
    pub round: u32,
    /// Seed for the trainer's random choices.
    pub seed: u64,
    /// Chunk length H.
    pub horizon: usize,
    /// Executed actions h.
    pub exec_horizon: usize,
    /// Whether a critic is expected (false: actor-only round).
    pub critic: bool,
    /// How long the command may run before its whole process group is killed.
    pub timeout: Duration,
}

/// What the trainer returned, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct ExternalModels {
    /// The actor file.
    pub actor_path: PathBuf,
    /// Its contract values.
    pub actor: ActorSpec,
    /// The critic file and contract values, if the job asked for one.
    pub critic: Option<(PathBuf, CriticSpec)>,
    /// The job manifest.
    pub manifest_path: PathBuf,
}

fn io(path: &Path, op: &'static str) -> impl FnOnce(std::io::Error) -> ExternalError {
    let path = path.to_path_buf();
    move |source| ExternalError::Io { path, op, source }
}

fn tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(20)..].join("\n")
}

fn contract_err(model: &'static str, path: &Path) -> impl FnOnce(ContractError) -> ExternalError {
    let path = path.to_path_buf();
    move |source| ExternalError::Contract { model, path, source }
}

/// The sizes a trained model must have; a model naming its observation values
/// (`mulligan.obs_layout`) may take fewer than the data holds (the runner finds them by name).
fn check_dims(found: &Dims, sensors: &contract::Sensors, want: &Dims) -> Result<(), ContractError> {
    let obs_dim = if sensors.obs_layout.is_some() { found.obs_dim } else { want.obs_dim };
    for (key, f, w) in [
        (contract::keys::OBS_DIM, found.obs_dim, obs_dim),
        (contract::keys::ACT_DIM, found.act_dim, want.act_dim),
        (contract::keys::HORIZON, found.horizon, want.horizon),
        (contract::keys::EXEC_HORIZON, found.exec_horizon, want.exec_horizon),
    ] {
        if f != w {
            return Err(ContractError::new(format!("metadata {key}"), format!("is {f}, the round needs {w}")));
        }
    }
    Ok(())
}

/// Runs `job` on the frames of `episodes` (episodes of `store`) in the directory `work_dir`,
/// which must not hold an earlier run's data (see the module docs).
pub fn run_external(
    store: &Store,
    episodes: &[Episode],
    work_dir: &Path,
    job: &ExternalJob,
) -> Result<ExternalModels, ExternalError> {
    if job.command.trim().is_empty() {
        return Err(ExternalError::Input { field: "command", problem: "is empty".into() });
    }
    if job.horizon == 0 || job.exec_horizon == 0 || job.exec_horizon > job.horizon {
        return Err(ExternalError::Input {
            field: "exec_horizon",
            problem: format!("need 1 <= h <= H, got h = {}, H = {}", job.exec_horizon, job.horizon),
        });
    }
    std::fs::create_dir_all(work_dir).map_err(io(work_dir, "create directory"))?;
    let work_dir = work_dir.canonicalize().map_err(io(work_dir, "resolve"))?;
    let data_dir = work_dir.join("data");
    let summary = mulligan_store::export::export_episodes(store, episodes, &data_dir)?;
    let data_manifest = data_dir.join("manifest.json");
    let dm: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&data_manifest).map_err(io(&data_manifest, "read"))?).map_err(|e| {
            ExternalError::Io { path: data_manifest.clone(), op: "parse", source: std::io::Error::other(e) }
        })?;
    let obs_dim = dm["observation_dim"].as_u64().unwrap_or(0) as usize;
    let act_dim = dm["action_dim"].as_u64().unwrap_or(0) as usize;
    if obs_dim == 0 || act_dim == 0 || summary.d_h_frames == 0 {
        return Err(ExternalError::Input {
            field: "store",
            problem: format!("nothing to train on ({} frames, {} in D_h)", summary.frames, summary.d_h_frames),
        });
    }
    let actor_path = work_dir.join("actor.onnx");
    let critic_path = job.critic.then(|| work_dir.join("critic.onnx"));
    let manifest = json!({
        "format": "mulligan-train",
        "version": 1,
        "contract": contract::CONTRACT_VERSION,
        "round": job.round,
        "seed": job.seed,
        "horizon": job.horizon,
        "exec_horizon": job.exec_horizon,
        "observation_dim": obs_dim,
        "action_dim": act_dim,
        "frames": summary.frames,
        "d_h_frames": summary.d_h_frames,
        "episodes": summary.episodes,
        "data_dir": data_dir,
        "data_manifest": data_manifest,
        "outputs": {"actor": actor_path, "critic": critic_path},
    });
    let manifest_path = work_dir.join("train.json");
    let text = serde_json::to_string_pretty(&manifest).unwrap_or_default();
    std::fs::write(&manifest_path, text).map_err(io(&manifest_path, "write"))?;
    let log_path = work_dir.join("train.log");
    let env = [("MULLIGAN_TRAIN_MANIFEST", manifest_path.as_os_str())];
    let ended = crate::supervise::run(&job.command, &work_dir, &env, &log_path, job.timeout)
        .map_err(io(Path::new("sh"), "run"))?;
    let failed =
        |status: String| ExternalError::Command { command: job.command.clone(), status, log_tail: tail(&log_path) };
    match ended {
        Ended::Exited(status) if status.success() => {}
        Ended::Exited(status) => return Err(failed(status.to_string())),
        Ended::TimedOut => {
            return Err(failed(format!(
                "ran past its timeout of {} s (train.timeout_minutes) and was killed with its process group",
                job.timeout.as_secs()
            )));
        }
    }
    let want = Dims { obs_dim, act_dim, horizon: job.horizon, exec_horizon: job.exec_horizon };
    let load = |model: &'static str, path: &Path| -> Result<Vec<u8>, ExternalError> {
        if !path.is_file() {
            return Err(ExternalError::Missing { command: job.command.clone(), model, path: path.to_path_buf() });
        }
        std::fs::read(path).map_err(io(path, "read"))
    };
    let bytes = load("actor", &actor_path)?;
    let sig = signature_from_bytes(&bytes, &actor_path.display().to_string())?;
    let actor = contract::check_actor(&sig).map_err(contract_err("actor", &actor_path))?;
    check_dims(&actor.dims, &actor.sensors, &want).map_err(contract_err("actor", &actor_path))?;
    let critic = match critic_path {
        None => None,
        Some(path) => {
            let bytes = load("critic", &path)?;
            let sig = signature_from_bytes(&bytes, &path.display().to_string())?;
            let spec = contract::check_critic(&sig).map_err(contract_err("critic", &path))?;
            check_dims(&spec.dims, &spec.sensors, &want).map_err(contract_err("critic", &path))?;
            contract::check_pair(&actor, &spec).map_err(contract_err("critic", &path))?;
            Some((path, spec))
        }
    };
    Ok(ExternalModels { actor_path, actor, critic, manifest_path })
}
