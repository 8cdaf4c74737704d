//! A round's models: trained once per arm and round (round 1's one checkpoint shared by every
//! arm), by the built-in trainer or the configuration's `train.command`; versioned by the sha256
//! of their files, so a resumed campaign retrains only what is missing and checks it comes back
//! the same; probed before they are kept (a model that cannot act is not); loaded as the arm's
//! policy (best-of-N reranking from `policy.rerank_from_round` for the critic arms).

use std::path::{Path, PathBuf};
use std::time::Instant;

use mulligan_learn::{Actor, Critic, Policy, PolicyConfig, Runtime, SessionOptions};
use mulligan_store::store::{Activity, ArmId, Episode, RoundId};

use super::config::{Imitate, Method};
use super::progress::Progress;
use super::run::Campaign;
use crate::Context;
use crate::{Failure, other};

impl Campaign<'_> {
    /// Trains one round's models on `episodes`: with the configuration's external `train.command`
    /// in `models/train/<stem>/` (the configuration allows it only where D_h is the human
    /// frames), else with the built-in trainer, the actor on the frames `imitate` chooses. Returns
    /// the actor's ONNX bytes and, if `critic`, the critic's. The time each part takes goes in the
    /// ledger under round `rid` and `arm` (none for round 1's shared checkpoint).
    #[allow(clippy::too_many_arguments)]
    fn fit(
        &mut self,
        (rid, arm): (RoundId, Option<ArmId>),
        episodes: &[Episode],
        stem: &str,
        round: u32,
        seed: u64,
        imitate: Imitate,
        critic: bool,
        progress: &mut Progress,
    ) -> Result<(Vec<u8>, Option<Vec<u8>>), Failure> {
        let started = Instant::now();
        if let Some(command) = &self.config.train.command {
            let work = self.dir.join("models").join("train").join(stem);
            let job = super::train::job(command, &self.config, round, seed, critic);
            let models = super::train::external(&self.store, episodes, &work, &job, progress)?;
            self.spent(progress, Some(rid), arm, Activity::Training, "external", started)?;
            return Ok(models);
        }
        let set = super::train::training_set(&self.store, episodes, &self.config)?;
        let set = match imitate {
            Imitate::HumanFrames => set,
            Imitate::Everything => set.imitate_whole_episodes(|_| true),
            Imitate::Successes => set.imitate_whole_episodes(|e| e.terminated),
        };
        self.spent(progress, Some(rid), arm, Activity::Training, "data", started)?;
        let started = Instant::now();
        let actor = super::train::actor(&set, &self.config, seed, progress)?;
        self.spent(progress, Some(rid), arm, Activity::Training, "actor", started)?;
        let critic = if critic {
            let started = Instant::now();
            let critic = super::train::critic(&set, &self.config, seed, progress)?;
            self.spent(progress, Some(rid), arm, Activity::Training, "critic", started)?;
            Some(critic)
        } else {
            None
        };
        Ok((actor, critic))
    }

    /// Where the models of `method`'s arm for `round` are: their stem, the actor and the critic.
    pub(crate) fn model_files(&self, round: u32, method: Method) -> (String, PathBuf, PathBuf) {
        model_files(&self.dir, round, method)
    }

    /// The policy of `arm` for `round`: its models trained unless the stored model version's
    /// files are there (one checkpoint shared by every arm in round 1), probed, recorded, loaded.
    pub(crate) fn policy(
        &mut self,
        runtime: &Runtime,
        rid: RoundId,
        round: u32,
        arm: ArmId,
        method: Method,
        progress: &mut Progress,
    ) -> Result<Policy, Failure> {
        let dir = self.dir.join("models");
        let (stem, actor_path, critic_path) = self.model_files(round, method);
        let need_critic = method.critic();
        // One model version per arm and round: the actor, and the critic for critic arms; its
        // sha256 covers both files.
        let files: Vec<&PathBuf> = if need_critic { vec![&actor_path, &critic_path] } else { vec![&actor_path] };
        let stored = self.store.model_versions(rid).map_err(other)?.into_iter().find(|v| v.arm == arm);
        let current = stored.as_ref().is_some_and(|v| fingerprint(&files).is_some_and(|f| f == v.sha256));
        if !current {
            if round == 1 {
                // Every arm branches from the same checkpoint: the base demonstrations' models,
                // trained once (the seed does not depend on the arm), from data read once.
                let seed = super::run::salt::training(self.config.seed, 1, 0);
                if self.shared.is_none() {
                    let episodes = self.data_episodes(arm, round)?;
                    // With a critic if any arm has one.
                    let critic = self.arms.iter().any(|(_, m)| m.critic());
                    let models = self.fit(
                        (rid, None),
                        &episodes,
                        "r1-shared",
                        round,
                        seed,
                        Imitate::HumanFrames,
                        critic,
                        progress,
                    )?;
                    self.shared = Some(models);
                }
                if let Some((actor, critic)) = &self.shared {
                    write_model(&actor_path, actor)?;
                    if let (true, Some(critic)) = (need_critic, critic) {
                        write_model(&critic_path, critic)?;
                    }
                }
            } else {
                let episodes = self.data_episodes(arm, round)?;
                let seed = super::run::salt::training(self.config.seed, round, self.arm_key(arm));
                let (actor, critic) = self.fit(
                    (rid, Some(arm)),
                    &episodes,
                    &stem,
                    round,
                    seed,
                    method.imitates(),
                    need_critic,
                    progress,
                )?;
                write_model(&actor_path, &actor)?;
                if let Some(critic) = critic {
                    write_model(&critic_path, &critic)?;
                }
            }
            // Models that cannot act (NaN weights: a diverged or broken trainer) are not kept, so
            // a resumed campaign trains again instead of failing every episode the same way.
            if let Err(e) = probe_models(runtime, &actor_path, need_critic.then_some(critic_path.as_path())) {
                for f in &files {
                    let _ = std::fs::remove_file(f);
                }
                return Err(Failure::other(format!(
                    "the models trained for round {round}, arm {} cannot act ({e}); they were not kept: fix the training (a diverged run, NaN weights) and resume",
                    method.as_str()
                )));
            }
            let sha = fingerprint(&files).ok_or_else(|| Failure::other("cannot read back the models just written"))?;
            match stored {
                // Training is deterministic: files that were lost or damaged come back the same.
                Some(v) if v.sha256 != sha => {
                    let hint = if self.config.train.command.is_some() {
                        " (a resumed campaign needs an external trainer that is deterministic in its seed)"
                    } else {
                        ""
                    };
                    return Err(Failure::other(format!(
                        "the retrained models of round {round}, arm {} differ from the ones recorded ({}){hint}",
                        method.as_str(),
                        v.path
                    )));
                }
                Some(_) => {}
                None => {
                    let name = if need_critic { "actor+critic" } else { "actor" };
                    self.store
                        .add_model_version(rid, arm, name, &dir.join(&stem).to_string_lossy(), &sha)
                        .map_err(other)?;
                }
            }
        }
        load_policy(runtime, &self.config, round, method, &actor_path, &critic_path)
    }
}

/// Where the models of `method`'s arm for `round` are in the campaign folder `dir`: their stem,
/// the actor and the critic.
pub(crate) fn model_files(dir: &Path, round: u32, method: Method) -> (String, PathBuf, PathBuf) {
    let dir = dir.join("models");
    let stem = format!("r{round}-{}", method.as_str().replace('+', "-"));
    let (actor, critic) = (dir.join(format!("{stem}-actor.onnx")), dir.join(format!("{stem}-critic.onnx")));
    (stem, actor, critic)
}

/// A model version's sha256: over its files' sha256s in order (`None` if one cannot be read).
pub(crate) fn fingerprint(files: &[&PathBuf]) -> Option<String> {
    let mut hashes = String::new();
    for f in files {
        hashes += &mulligan_store::store::sha256_hex(&std::fs::read(f).ok()?);
    }
    Some(mulligan_store::store::sha256_hex(hashes.as_bytes()))
}

/// The policy of `method`'s arm for `round` from its model files: the actor, reranked best-of-N
/// by the critic from `policy.rerank_from_round` for the critic arms.
pub(crate) fn load_policy(
    runtime: &Runtime,
    config: &super::config::Config,
    round: u32,
    method: Method,
    actor: &Path,
    critic: &Path,
) -> Result<Policy, Failure> {
    let options = SessionOptions::default();
    let actor = Actor::load(runtime, actor, &options).map_err(other)?;
    let rerank = method.critic() && round >= config.policy.rerank_from_round;
    let critic = if rerank { Some(Critic::load(runtime, critic, &options).map_err(other)?) } else { None };
    let samples = if rerank { config.policy.best_of_n } else { 1 };
    Policy::new(actor, critic, &PolicyConfig { samples, inference_steps: config.policy.ddim_steps }).map_err(other)
}

/// Loads the models just written and makes one decision with them on a zero observation and
/// black frames of the cameras they take (the critic reranking two samples when there is one):
/// an error if either gives non-finite values.
fn probe_models(runtime: &Runtime, actor: &Path, critic: Option<&Path>) -> Result<(), String> {
    let options = SessionOptions::default();
    let actor = Actor::load(runtime, actor, &options).map_err(|e| e.to_string())?;
    let obs = vec![0.0; actor.spec().dims.obs_dim];
    let critic = critic.map(|c| Critic::load(runtime, c, &options)).transpose().map_err(|e| e.to_string())?;
    let samples = if critic.is_some() { 2 } else { 1 };
    let mut policy =
        Policy::new(actor, critic, &PolicyConfig { samples, inference_steps: 2 }).map_err(|e| e.to_string())?;
    let black: Vec<(String, mulligan_payload::pixels::Rgb8)> = policy
        .cameras()
        .iter()
        .map(|c| {
            let data = vec![0; c.width as usize * c.height as usize * 3];
            (c.name.clone(), mulligan_payload::pixels::Rgb8 { width: c.width, height: c.height, data })
        })
        .collect();
    let frames: Vec<mulligan_learn::Frame> = black.iter().map(|(n, f)| (n.as_str(), f)).collect();
    let d = policy.act_seeing(&obs, &frames, 0).map_err(|e| e.to_string())?;
    match d.samples.iter().chain(&d.q).find(|v| !v.is_finite()) {
        Some(v) => Err(format!("a decision on a zero observation holds {v}")),
        None => Ok(()),
    }
}

fn write_model(path: &Path, bytes: &[u8]) -> Result<(), Failure> {
    mulligan_host::fs::write_atomically(path, bytes).or_other(|| format!("cannot write {}", path.display()))
}
