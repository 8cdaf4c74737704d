//! Alg. 1 end to end, resumable: round 0's demonstrations at scrambled-Sobol states shared by
//! every arm, then per round: train each arm (actor by BC on its D_h, critic by IQL on its
//! D_all), evaluate every arm on one fresh Sobol block (shared, never reused, run as one
//! shuffled interleaved list under blinded labels, no interventions), analyze (Alg. 2 for the
//! Mulligan arms, i.i.d. uniform states for the others) and collect (the simulated operator
//! supervises; Mulligan arms record counterfactual demonstrations when asked, keeping the
//! budget). Round 1's models are one checkpoint trained on the base demonstrations and shared
//! by every arm; the autonomous baselines (self-imitation, filtered BC, batch-online IDQL)
//! branch from it and collect their rollouts without the operator.
//!
//! Everything the campaign decides is derived from the campaign seed and stored before it is
//! acted on: plans with their planner inputs, evaluation blocks with their blinding keys, model
//! versions with their files' sha256. `run` therefore continues wherever it stopped: a pick
//! without a finished episode is run again (an episode in flight when the process died is
//! marked aborted by the store and rerun from its initial state), and a round's models are
//! retrained only if they are missing.

use std::path::{Path, PathBuf};

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_core::rng::SplitMix64;
use mulligan_core::select::{Outcome, Pick as CorePick, PickReason, SelectConfig};
use mulligan_core::sobol::Purpose;
use mulligan_core::task::{EventKind, StageEvent, TaskInfo, TaskOutcome};
use mulligan_host::{Planner, TaskHost};
use mulligan_learn::{Actor, Critic, Policy, PolicyConfig, Runtime, SessionOptions};
use mulligan_robot::{Action, OperatorEvent};
use mulligan_store::recorder::{Outcome as RecOutcome, Record, Recorder, RecorderOptions, StageEventKind};
use mulligan_store::store::{
    ArmId, BlockId, Episode, EpisodeStatus, NewEpisode, NewPick, NewPlan, Pick, PickId, Plan, RoundId, Store,
};
use serde_json::json;

use super::config::{Config, Imitate, Method};
use super::progress::Progress;
use super::robot::Robots;
use crate::Failure;
use crate::console::{Console, EpisodeSetup, Frame};

/// The pseudo-arm that owns round 0's demonstrations (every arm's data includes them).
pub const BASE_ARM: &str = "base";

fn other(e: impl std::fmt::Display) -> Failure {
    Failure::Other(e.to_string())
}

/// A campaign opened for running.
pub struct Campaign<'h> {
    pub(crate) dir: PathBuf,
    pub(crate) store: Store,
    pub(crate) config: Config,
    pub(crate) info: TaskInfo,
    pub(crate) task: mulligan_host::TaskPlugin<'h>,
    pub(crate) planner: Planner<'h>,
    pub(crate) base: ArmId,
    pub(crate) arms: Vec<(ArmId, Method)>,
    /// Round 1's models, trained once on the base demonstrations and shared by every arm
    /// (the paper's shared round-0 checkpoint): ONNX bytes of the actor and, if any arm has
    /// one, of the critic.
    shared: Option<(Vec<u8>, Option<Vec<u8>>)>,
    pub(crate) robots: Robots,
    /// The operator's console, when the run has one.
    pub(crate) console: Option<Console>,
}

/// The database of a campaign folder.
pub fn database(dir: &Path) -> PathBuf {
    dir.join("campaign.sqlite")
}

/// Creates a campaign in `dir` (which must not hold one) from `config`.
pub fn create(dir: &Path, config: &Config, text: &str) -> Result<(), Failure> {
    let db = database(dir);
    if db.exists() {
        return Err(Failure::Input(format!(
            "dir: {} already holds a campaign (use `mulligan campaign run`)",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir.join("episodes"))
        .map_err(|e| other(format!("cannot create {}: {e}", dir.display())))?;
    std::fs::create_dir_all(dir.join("models")).map_err(|e| other(format!("cannot create {}: {e}", dir.display())))?;
    // A `campaign.toml` already in the folder is the user's: never written over with another one.
    let toml = dir.join("campaign.toml");
    if std::fs::read_to_string(&toml).is_ok_and(|existing| existing != text) {
        return Err(Failure::Input(format!(
            "dir: {} already has a campaign.toml that is not this configuration (to use it: --config {}; else choose another folder)",
            dir.display(),
            toml.display()
        )));
    }
    mulligan_host::fs::write_atomically(&toml, text.as_bytes())
        .map_err(|e| other(format!("cannot write campaign.toml: {e}")))?;
    // The store is made whole under another name and renamed into place: a crash part way (say
    // between two arms) leaves no campaign with fewer arms, only a file the next try replaces.
    let mut partial = db.clone().into_os_string();
    partial.push(".creating");
    let partial = PathBuf::from(partial);
    let remove = |p: &Path| match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(other(format!("cannot remove {}: {e}", p.display()))),
        _ => Ok(()),
    };
    remove(&partial)?;
    {
        let mut store = Store::open(&partial).map_err(other)?;
        let value = serde_json::to_value(config).map_err(other)?;
        store.init_campaign(&config.name, &config.task, &value).map_err(other)?;
        store.add_arm(BASE_ARM, "base-demos", &json!({})).map_err(other)?;
        for arm in &config.arms {
            store.add_arm(arm, arm, &json!({})).map_err(other)?;
        }
        // Closing the last connection checkpoints the write-ahead log into the file.
    }
    let side = |suffix: &str| {
        let mut p = partial.clone().into_os_string();
        p.push(suffix);
        PathBuf::from(p)
    };
    // With the last connection closed SQLite has checkpointed and removed its log; a log left
    // would hold rows the renamed file lacks.
    if side("-wal").exists() {
        return Err(other(format!("{} kept its write-ahead log after closing", partial.display())));
    }
    remove(&side("-shm"))?;
    std::fs::rename(&partial, &db).map_err(|e| other(format!("cannot create {}: {e}", db.display())))?;
    remove(&mulligan_store::store::lock_path(&partial))?;
    Ok(())
}

impl<'h> Campaign<'h> {
    /// Opens the campaign in `dir` (the store marks an episode left in flight as aborted).
    pub fn open(dir: &Path, task_host: &'h TaskHost, planner: Planner<'h>) -> Result<Self, Failure> {
        let store = Store::open(database(dir)).map_err(other)?;
        let campaign = store
            .campaign()
            .map_err(other)?
            .ok_or_else(|| Failure::Input(format!("dir: {} holds no campaign", dir.display())))?;
        let config: Config =
            serde_json::from_value(campaign.config).map_err(|e| other(format!("the stored configuration: {e}")))?;
        config.check().map_err(|e| other(format!("the stored configuration: {e}")))?;
        let info = task_host.info().clone();
        if info.id != config.task {
            return Err(other(format!("the campaign runs {:?}, the plugin loaded is {:?}", config.task, info.id)));
        }
        let mut base = None;
        let mut arms = Vec::new();
        for arm in store.arms().map_err(other)? {
            if arm.name == BASE_ARM {
                base = Some(arm.id);
            } else if let Some(m) = Method::parse(&arm.method) {
                arms.push((arm.id, m));
            }
        }
        let base = base.ok_or_else(|| other("the store has no base arm"))?;
        let task = task_host.instantiate().map_err(other)?;
        let robots = Robots::new(&config)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            store,
            config,
            info,
            task,
            planner,
            base,
            arms,
            shared: None,
            robots,
            console: None,
        })
    }

    /// An arm's part of its seeds, from its method's name (the base arm's from [`BASE_ARM`]), not
    /// from its row id or its place in the configuration: the same arm gets the same episodes,
    /// training and uniform states whichever other arms run beside it.
    fn arm_key(&self, arm: ArmId) -> u64 {
        let name = self.arms.iter().find(|(a, _)| *a == arm).map_or(BASE_ARM, |(_, m)| m.as_str());
        name.bytes().fold(0, |h, b| mulligan_core::rng::mix64(h ^ u64::from(b)))
    }

    fn round(&mut self, index: u32) -> Result<RoundId, Failure> {
        if let Some(r) = self.store.rounds().map_err(other)?.into_iter().find(|r| r.index == index) {
            return Ok(r.id);
        }
        let note = if index == 0 { "base demonstrations" } else { "train, evaluate, analyze, collect" };
        self.store.add_round(index, note).map_err(other)
    }

    fn seed(&mut self, purpose: Purpose, round: u32) -> Result<u32, Failure> {
        self.planner.derive_seed(self.config.seed, purpose, round).map_err(other)
    }

    /// The newest plan of `round` for `arm` (`None` = shared) and `purpose`.
    fn find_plan(&self, round: RoundId, arm: Option<ArmId>, purpose: EpisodePurpose) -> Result<Option<Plan>, Failure> {
        Ok(self
            .store
            .plans(round)
            .map_err(other)?
            .into_iter()
            .filter(|p| p.arm == arm && p.purpose == purpose)
            .max_by_key(|p| p.id.0))
    }

    fn states_of(plan: &Plan) -> Result<Vec<Vec<f64>>, Failure> {
        plan.picks
            .iter()
            .map(|p| {
                serde_json::from_value(p.pick.initial_state.clone())
                    .map_err(|e| other(format!("plan {}: {e}", plan.id.0)))
            })
            .collect()
    }

    fn sobol_plan(
        &mut self,
        round: RoundId,
        arm: Option<ArmId>,
        purpose: EpisodePurpose,
        seed: u32,
        count: u32,
    ) -> Result<Plan, Failure> {
        if let Some(p) = self.find_plan(round, arm, purpose)? {
            return Ok(p);
        }
        let states = self.planner.sobol(&self.info.space, seed, 0, count).map_err(other)?;
        let picks = states
            .into_iter()
            .enumerate()
            .map(|(i, s)| NewPick {
                reason: "sobol".into(),
                candidate_index: Some(i as u64),
                evaluation_index: None,
                initial_state: json!(s),
            })
            .collect();
        let inputs = json!({ "function": "sobol", "space": self.info.space, "seed": seed, "skip": 0, "count": count });
        let id = self.store.add_plan(&NewPlan { round, arm, purpose, inputs, picks }).map_err(other)?.0;
        self.store.plan(id).map_err(other)
    }

    /// The finished episodes of `arm` (and, for every arm, the base demonstrations).
    fn data_episodes(&self, arm: ArmId, before_round: u32) -> Result<Vec<Episode>, Failure> {
        let rounds: Vec<(RoundId, u32)> =
            self.store.rounds().map_err(other)?.into_iter().map(|r| (r.id, r.index)).collect();
        let index = |r: RoundId| rounds.iter().find(|(id, _)| *id == r).map_or(u32::MAX, |(_, i)| *i);
        Ok(self
            .store
            .episodes()
            .map_err(other)?
            .into_iter()
            .filter(|e| {
                e.status == EpisodeStatus::Finished
                    && (e.arm == arm || e.arm == self.base)
                    && index(e.round) < before_round
            })
            .collect())
    }

    /// Runs (or resumes) the whole campaign.
    pub fn run(&mut self, runtime: &Runtime, progress: &mut Progress) -> Result<(), Failure> {
        let m = self.config.budget;
        let r0 = self.round(0)?;
        let seed = self.seed(Purpose::BaseDemos, 0)?;
        let base_plan = self.sobol_plan(r0, Some(self.base), EpisodePurpose::Demo, seed, m)?;
        progress.phase(0, "demonstrations", base_plan.picks.len());
        self.ui(|c| c.phase(0, "demonstrations", base_plan.picks.len()));
        let base = self.base;
        for (pick, state) in base_plan.picks.iter().zip(Self::states_of(&base_plan)?) {
            if !self.done(pick.id, EpisodePurpose::Demo)? {
                let r = self.episode(r0, 0, base, EpisodePurpose::Demo, true, pick, None, &state, None)?;
                progress.episode(&r);
            } else {
                progress.skip();
                self.ui(Console::skip);
            }
        }
        for round in 1..=self.config.rounds {
            let rid = self.round(round)?;
            let mut policies = Vec::new();
            self.ui(|c| c.phase(round, "train", 0));
            for (arm, method) in self.arms.clone() {
                progress.phase(round, &format!("train {}", method.as_str()), 0);
                policies.push(self.policy(runtime, rid, round, arm, method, progress)?);
            }
            self.evaluate(rid, round, &mut policies, progress)?;
            // One collection phase on the console over every arm (it names none).
            let total = self.arms.len() * self.config.budget as usize;
            self.ui(|c| c.phase(round, "collect", total));
            for (i, (arm, method)) in self.arms.clone().into_iter().enumerate() {
                let plan = self.collection_plan(rid, round, arm, method)?;
                self.collect(rid, round, arm, method, &plan, &mut policies[i], progress)?;
            }
        }
        progress.finish();
        self.ui(Console::complete);
        Ok(())
    }

    /// Tells the console, if the run has one.
    fn ui(&self, f: impl FnOnce(&Console)) {
        if let Some(c) = &self.console {
            f(c);
        }
    }

    /// Whether `pick` has a finished episode run for `purpose`.
    fn done(&self, pick: PickId, purpose: EpisodePurpose) -> Result<bool, Failure> {
        Ok(self
            .store
            .episodes()
            .map_err(other)?
            .iter()
            .any(|e| e.pick == Some(pick) && e.purpose == purpose && e.status == EpisodeStatus::Finished))
    }

    fn evaluate(
        &mut self,
        rid: RoundId,
        round: u32,
        policies: &mut [Policy],
        progress: &mut Progress,
    ) -> Result<(), Failure> {
        let seed = self.seed(Purpose::Evaluation, round)?;
        let plan = self.sobol_plan(rid, None, EpisodePurpose::Evaluation, seed, self.config.evaluation)?;
        let states = Self::states_of(&plan)?;
        // The blinding keys: a seeded permutation of letters over the arms.
        let block = match self.store.evaluation_blocks(rid).map_err(other)?.into_iter().next() {
            Some(b) => b.id,
            None => {
                let mut rng = SplitMix64::new(u64::from(seed) ^ 0xb11d);
                let mut labels: Vec<String> =
                    (0..self.arms.len()).map(|i| format!("method-{}", (b'A' + i as u8) as char)).collect();
                shuffle(&mut labels, &mut rng);
                let keys: Vec<(ArmId, &str)> =
                    self.arms.iter().zip(&labels).map(|((a, _), l)| (*a, l.as_str())).collect();
                self.store.add_evaluation_block(rid, Some(plan.id), 0, &keys).map_err(other)?
            }
        };
        // One shuffled, interleaved list over every arm and state.
        let mut order: Vec<(usize, usize)> =
            (0..self.arms.len()).flat_map(|a| (0..states.len()).map(move |k| (a, k))).collect();
        shuffle(&mut order, &mut SplitMix64::new(u64::from(seed) ^ 0x0de7));
        progress.phase(round, "evaluate", order.len());
        self.ui(|c| c.phase(round, "evaluate", order.len()));
        for (a, k) in order {
            let (arm, _) = self.arms[a];
            let pick = &plan.picks[k];
            let finished = self
                .store
                .episodes()
                .map_err(other)?
                .iter()
                .any(|e| e.pick == Some(pick.id) && e.arm == arm && e.status == EpisodeStatus::Finished);
            if finished {
                progress.skip();
                self.ui(Console::skip);
                continue;
            }
            let r = self.episode(
                rid,
                round,
                arm,
                EpisodePurpose::Evaluation,
                false,
                pick,
                Some(block),
                &states[k],
                Some(&mut policies[a]),
            )?;
            progress.episode(&r);
        }
        Ok(())
    }

    /// This round's evaluation outcomes of `arm`, and earlier rounds' (the hardness history).
    fn evaluation_outcomes(&self, arm: ArmId, round: u32) -> Result<(Vec<Outcome>, Vec<Outcome>), Failure> {
        let rounds: Vec<(RoundId, u32)> =
            self.store.rounds().map_err(other)?.into_iter().map(|r| (r.id, r.index)).collect();
        let index = |e: &Episode| rounds.iter().find(|(id, _)| *id == e.round).map(|(_, i)| *i);
        // In the evaluation plans' order (round, then pick), not the order they ran in: the
        // shuffled interleaving depends on the other arms.
        let mut episodes: Vec<Episode> = self
            .store
            .episodes()
            .map_err(other)?
            .into_iter()
            .filter(|e| e.arm == arm && e.purpose == EpisodePurpose::Evaluation && e.status == EpisodeStatus::Finished)
            .collect();
        episodes.sort_by_key(|e| (index(e), e.pick.map(|p| p.0)));
        let (mut now, mut before) = (Vec::new(), Vec::new());
        for e in &episodes {
            let Some(fin) = &e.finished else { continue };
            let state: Vec<f64> = serde_json::from_value(e.initial_state.clone()).map_err(other)?;
            let failed_stage = fin
                .outcome
                .failed_stage
                .as_ref()
                .and_then(|s| self.info.stages.iter().position(|st| &st.name == s))
                .map(|i| i as u32);
            let o = Outcome { state, success: fin.outcome.success, failed_stage };
            match index(e) {
                Some(i) if i == round => now.push(o),
                Some(i) if i < round => before.push(o),
                _ => {}
            }
        }
        Ok((now, before))
    }

    fn collection_plan(&mut self, rid: RoundId, round: u32, arm: ArmId, method: Method) -> Result<Plan, Failure> {
        if let Some(p) = self.find_plan(rid, Some(arm), EpisodePurpose::Collection)? {
            return Ok(p);
        }
        let m = self.config.budget;
        let (picks, inputs) = if method.mulligan_states() {
            let collected: Vec<Vec<f64>> = self
                .data_episodes(arm, round)?
                .iter()
                .filter(|e| e.purpose != EpisodePurpose::Evaluation)
                .map(|e| serde_json::from_value(e.initial_state.clone()).map_err(other))
                .collect::<Result<_, _>>()?;
            let (evaluation, history) = self.evaluation_outcomes(arm, round)?;
            let config = SelectConfig {
                budget: m,
                promotion_cap: self.config.promotion_cap,
                candidates: self.config.candidates,
                seed: self.seed(Purpose::Candidates, round)?,
                hardness_bias: self.config.hardness_bias,
                ..SelectConfig::default()
            };
            let plan = self
                .planner
                .select_initial_states(&self.info.space, &collected, &evaluation, &history, &config)
                .map_err(other)?;
            let inputs = json!({
                "function": "select_initial_states",
                "space": self.info.space, "collected": collected, "evaluation": evaluation, "history": history, "config": config,
            });
            let picks = plan
                .into_iter()
                .map(|p| NewPick {
                    reason: p.reason.as_str().into(),
                    candidate_index: p.candidate_index.map(u64::from),
                    evaluation_index: p.evaluation_index.map(u64::from),
                    initial_state: json!(p.state),
                })
                .collect();
            (picks, inputs)
        } else {
            let seed = u64::from(self.seed(Purpose::Uniform, round)?) ^ self.arm_key(arm);
            let states = uniform_states(&self.info, seed, m);
            let inputs = json!({ "function": "uniform", "space": self.info.space, "seed": seed, "count": m });
            let picks = states
                .into_iter()
                .map(|s| NewPick {
                    reason: "uniform".into(),
                    candidate_index: None,
                    evaluation_index: None,
                    initial_state: json!(s),
                })
                .collect();
            (picks, inputs)
        };
        let id = self
            .store
            .add_plan(&NewPlan { round: rid, arm: Some(arm), purpose: EpisodePurpose::Collection, inputs, picks })
            .map_err(other)?
            .0;
        self.store.plan(id).map_err(other)
    }

    #[allow(clippy::too_many_arguments)]
    fn collect(
        &mut self,
        rid: RoundId,
        round: u32,
        arm: ArmId,
        method: Method,
        plan: &Plan,
        policy: &mut Policy,
        progress: &mut Progress,
    ) -> Result<(), Failure> {
        // The plan as run: each counterfactual demonstration recorded so far is inserted after
        // its pick and the last coverage-fill pick still to run is dropped (the budget holds).
        let mut picks: Vec<(PickId, CorePick)> = plan
            .picks
            .iter()
            .map(|p| -> Result<_, Failure> {
                Ok((
                    p.id,
                    CorePick {
                        state: serde_json::from_value(p.pick.initial_state.clone()).map_err(other)?,
                        // Uniform picks have no Alg. 2 reason; they are never dropped for a CF demonstration.
                        reason: PickReason::parse(&p.pick.reason).unwrap_or(PickReason::PromotedFailure),
                        evaluation_index: p.pick.evaluation_index.map(|i| i as u32),
                        candidate_index: p.pick.candidate_index.map(|i| i as u32),
                    },
                ))
            })
            .collect::<Result<_, _>>()?;
        progress.phase(round, &format!("collect {}", method.as_str()), picks.len());
        let mut i = 0;
        while i < picks.len() {
            let (pick, ref p) = picks[i].clone();
            let purpose = if p.reason == PickReason::Counterfactual {
                EpisodePurpose::Counterfactual
            } else {
                EpisodePurpose::Collection
            };
            let episodes = self.store.episodes().map_err(other)?;
            let mine = |purpose| episodes.iter().filter(move |e| e.pick == Some(pick) && e.purpose == purpose);
            let wants_cf = if mine(purpose).any(|e| e.status == EpisodeStatus::Finished) {
                progress.skip();
                self.ui(Console::skip);
                // A CF demonstration recorded (or begun) earlier for this pick means one was asked for.
                purpose == EpisodePurpose::Collection && mine(EpisodePurpose::Counterfactual).next().is_some()
            } else {
                // The autonomous baselines' rollouts run without the operator.
                let supervised = !method.autonomous();
                let stored = plan
                    .picks
                    .iter()
                    .find(|p| p.id == pick)
                    .ok_or_else(|| other(format!("pick {} is not in plan {}", pick.0, plan.id.0)))?;
                let r = self.episode(rid, round, arm, purpose, supervised, stored, None, &p.state, Some(policy))?;
                progress.episode(&r);
                purpose == EpisodePurpose::Collection && r.counterfactual_requested
            };
            if wants_cf && method.counterfactual_demos() {
                let core: Vec<CorePick> = picks.iter().map(|(_, p)| p.clone()).collect();
                match self.planner.replace_with_counterfactual(&core, i as u32) {
                    Ok(next) => {
                        // The pick ids stay with their picks; the CF pick runs under its source's id.
                        let mut ids: Vec<PickId> = picks.iter().map(|(id, _)| *id).collect();
                        let dropped =
                            (i + 1..picks.len()).rev().find(|&j| picks[j].1.reason == PickReason::CoverageFill);
                        if let Some(j) = dropped {
                            ids.remove(j);
                        }
                        ids.insert(i + 1, pick);
                        picks = ids.into_iter().zip(next).collect();
                    }
                    Err(e) => progress.note(&format!("no counterfactual demonstration for pick {}: {e}", pick.0)),
                }
            }
            i += 1;
        }
        Ok(())
    }

    /// Trains one round's models on `episodes`: with the configuration's external `train.command`
    /// in `models/train/<stem>/` (the configuration allows it only where D_h is the human
    /// frames), else with the built-in trainer, the actor on the frames `imitate` chooses. Returns
    /// the actor's ONNX bytes and, if `critic`, the critic's.
    #[allow(clippy::too_many_arguments)]
    fn train(
        &self,
        episodes: &[Episode],
        stem: &str,
        round: u32,
        seed: u64,
        imitate: Imitate,
        critic: bool,
        progress: &mut Progress,
    ) -> Result<(Vec<u8>, Option<Vec<u8>>), Failure> {
        if let Some(command) = &self.config.train.command {
            let work = self.dir.join("models").join("train").join(stem);
            let job = super::train::job(command, &self.config, round, seed, critic);
            return super::train::external(&self.store, episodes, &work, &job, progress);
        }
        let set = super::train::training_set(&self.store, episodes)?;
        let set = match imitate {
            Imitate::HumanFrames => set,
            Imitate::Everything => set.imitate_whole_episodes(|_| true),
            Imitate::Successes => set.imitate_whole_episodes(|e| e.terminated),
        };
        let actor = super::train::actor(&set, &self.config, seed, progress)?;
        let critic = if critic { Some(super::train::critic(&set, &self.config, seed, progress)?) } else { None };
        Ok((actor, critic))
    }

    fn policy(
        &mut self,
        runtime: &Runtime,
        rid: RoundId,
        round: u32,
        arm: ArmId,
        method: Method,
        progress: &mut Progress,
    ) -> Result<Policy, Failure> {
        let dir = self.dir.join("models");
        let stem = format!("r{round}-{}", method.as_str().replace('+', "-"));
        let (actor_path, critic_path) =
            (dir.join(format!("{stem}-actor.onnx")), dir.join(format!("{stem}-critic.onnx")));
        let need_critic = method.critic();
        // One model version per arm and round: the actor, and the critic for critic arms; its
        // sha256 covers both files.
        let files: Vec<&PathBuf> = if need_critic { vec![&actor_path, &critic_path] } else { vec![&actor_path] };
        let fingerprint = |files: &[&PathBuf]| -> Option<String> {
            let mut hashes = String::new();
            for f in files {
                hashes += &mulligan_store::store::sha256_hex(&std::fs::read(f).ok()?);
            }
            Some(mulligan_store::store::sha256_hex(hashes.as_bytes()))
        };
        let stored = self.store.model_versions(rid).map_err(other)?.into_iter().find(|v| v.arm == arm);
        let current = stored.as_ref().is_some_and(|v| fingerprint(&files).is_some_and(|f| f == v.sha256));
        if !current {
            if round == 1 {
                // Every arm branches from the same checkpoint: the base demonstrations' models,
                // trained once (the seed does not depend on the arm), from data read once.
                let seed = self.config.seed ^ (1 << 16);
                if self.shared.is_none() {
                    let episodes = self.data_episodes(arm, round)?;
                    // With a critic if any arm has one.
                    let critic = self.arms.iter().any(|(_, m)| m.critic());
                    let models =
                        self.train(&episodes, "r1-shared", round, seed, Imitate::HumanFrames, critic, progress)?;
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
                let seed = self.config.seed ^ (u64::from(round) << 16) ^ self.arm_key(arm);
                let (actor, critic) =
                    self.train(&episodes, &stem, round, seed, method.imitates(), need_critic, progress)?;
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
                return Err(other(format!(
                    "the models trained for round {round}, arm {} cannot act ({e}); they were not kept: fix the training (a diverged run, NaN weights) and resume",
                    method.as_str()
                )));
            }
            let sha = fingerprint(&files).ok_or_else(|| other("cannot read back the models just written"))?;
            match stored {
                // Training is deterministic: files that were lost or damaged come back the same.
                Some(v) if v.sha256 != sha => {
                    let hint = if self.config.train.command.is_some() {
                        " (a resumed campaign needs an external trainer that is deterministic in its seed)"
                    } else {
                        ""
                    };
                    return Err(other(format!(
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
        let options = SessionOptions::default();
        let actor = Actor::load(runtime, &actor_path, &options).map_err(other)?;
        let rerank = need_critic && round >= self.config.policy.rerank_from_round;
        let critic = if rerank { Some(Critic::load(runtime, &critic_path, &options).map_err(other)?) } else { None };
        let samples = if rerank { self.config.policy.best_of_n } else { 1 };
        Policy::new(actor, critic, &PolicyConfig { samples, inference_steps: self.config.policy.ddim_steps })
            .map_err(other)
    }

    /// Runs one episode and records it; `supervised` = the operator may take over (a
    /// collection episode of a human-in-the-loop arm), else the robot runs it as an
    /// evaluation (no interventions) whatever it is recorded as. An episode the operator
    /// aborts on the console is recorded as aborted and run again from its initial state.
    #[allow(clippy::too_many_arguments)]
    fn episode(
        &mut self,
        rid: RoundId,
        round: u32,
        arm: ArmId,
        purpose: EpisodePurpose,
        supervised: bool,
        pick: &Pick,
        block: Option<BlockId>,
        state: &[f64],
        mut policy: Option<&mut Policy>,
    ) -> Result<EpisodeReport, Failure> {
        loop {
            let placement = self.task.place(state).map_err(other)?;
            let sequence = self.store.episodes().map_err(other)?.len() + 1;
            let path = self.dir.join("episodes").join(format!("{sequence:05}-r{round}-{}.mcap", purpose.as_str()));
            // The operator's variation and the policy's noise: derived from the campaign seed and
            // what the episode is (round, arm's method, purpose, the pick's position in its plan), not
            // from how many episodes ran before (so a resumed campaign reruns an episode exactly) nor
            // from store row ids (so an arm's episodes do not depend on the other arms).
            let episode_seed = mulligan_core::rng::mix64(
                self.config.seed
                    ^ self.arm_key(arm)
                    ^ mulligan_core::rng::mix64(
                        (u64::from(round) << 40) ^ u64::from(pick.position) ^ ((purpose as u64) << 60),
                    ),
            );
            let robot_purpose = match purpose {
                EpisodePurpose::Collection if !supervised => EpisodePurpose::Evaluation,
                p => p,
            };
            // The console: the blinded label of an evaluation episode, never its arm.
            let console = self.console.clone();
            if let Some(c) = &console {
                c.between_episodes();
                let label = match block {
                    Some(b) => self
                        .store
                        .evaluation_blocks(rid)
                        .map_err(other)?
                        .into_iter()
                        .find(|x| x.id == b)
                        .and_then(|x| x.keys.into_iter().find(|(a, _)| *a == arm))
                        .map(|(_, l)| l),
                    None => None,
                };
                c.setup(&EpisodeSetup { round, purpose: robot_purpose, label, state, placement: &placement });
            }
            let mut robot = self.robots.episode(episode_seed, &placement)?;
            let mut obs = match robot.reset(&placement, robot_purpose) {
                Ok(o) => o,
                Err(e) => {
                    if let Some(c) = &console {
                        c.message(&format!("the robot could not reset: {e}"));
                    }
                    return Err(other(e));
                }
            };
            let cameras = robot.recorder_cameras();
            let operator_labels = robot.operator_labels();
            if let Some(c) = &console {
                c.control_period(robot.control_period());
                c.running();
            }
            let new = NewEpisode {
                round: rid,
                arm,
                purpose,
                pick: Some(pick.id),
                block,
                initial_state: json!(state),
                mcap_path: path.to_string_lossy().into_owned(),
            };
            let options = RecorderOptions { cameras: cameras.clone(), ..RecorderOptions::default() };
            let mut rec =
                Recorder::start(&mut self.store, &new, &self.info.id, &self.info.version, &options).map_err(other)?;
            let started = std::time::Instant::now();
            let mut events: Vec<StageEvent> = Vec::new();
            let mut cf = false;
            let mut labelled: Option<mulligan_core::task::TaskOutcome> = None;
            let mut aborted = false;
            let mut step_index = 0u64;
            let ns = |t: f64| (t.max(0.0) * 1e9) as u64;
            let result = (|| -> Result<(), Failure> {
                loop {
                    rec.record(ns(obs.time), Record::Observation { step: step_index, values: obs.values.clone() })
                        .map_err(other)?;
                    let steps = match (robot.controller(), policy.as_deref_mut()) {
                        (FrameSource::Policy, Some(policy)) => {
                            let o: Vec<f32> = obs.values.iter().map(|&v| v as f32).collect();
                            let decision = policy.act(&o, episode_seed ^ step_index).map_err(other)?;
                            let dim = Action::DIM;
                            let actions: Vec<Action> = decision
                                .executed
                                .chunks_exact(dim)
                                .map(|a| Action::clamped(&a.iter().map(|&v| f64::from(v)).collect::<Vec<_>>()))
                                .collect::<Result<_, _>>()
                                .map_err(other)?;
                            let chunk: Vec<Vec<f64>> = decision
                                .chunk
                                .chunks_exact(dim)
                                .map(|a| a.iter().map(|&v| f64::from(v)).collect())
                                .collect();
                            let bon_scores = decision.q.iter().map(|&q| f64::from(q)).collect();
                            rec.record(
                                ns(obs.time),
                                Record::ActionChunk {
                                    step: step_index,
                                    chunk,
                                    bon_scores,
                                    chosen: decision.index as u32,
                                },
                            )
                            .map_err(other)?;
                            robot.execute(&actions).map_err(other)?
                        }
                        _ => vec![robot.step(None).map_err(other)?],
                    };
                    for (t, r) in robot.take_records() {
                        if let Some(c) = &console {
                            show_frame(c, &cameras, &r);
                        }
                        rec.record(t, r).map_err(other)?;
                    }
                    let mut done = false;
                    for (j, s) in steps.iter().enumerate() {
                        if j > 0 {
                            rec.record(ns(obs.time), Record::Observation { step: s.index, values: obs.values.clone() })
                                .map_err(other)?;
                        }
                        rec.record(
                            ns(s.observation.time),
                            Record::Action { step: s.index, source: s.source, values: s.action.to_array().to_vec() },
                        )
                        .map_err(other)?;
                        for e in &s.events {
                            // Stage indices can come from the network (a robot's operator
                            // events): one the task does not have is dropped, not judged.
                            let Some(stage) = self.info.stages.get(e.stage as usize).map(|st| st.name.clone()) else {
                                log::warn!(
                                    "ignored an event of stage {} (the task has {} stages)",
                                    e.stage,
                                    self.info.stages.len()
                                );
                                continue;
                            };
                            let event = if e.kind == EventKind::Reached {
                                StageEventKind::Complete
                            } else {
                                StageEventKind::Fail
                            };
                            rec.record(ns(e.time), Record::Stage { step: s.index, stage, event }).map_err(other)?;
                            events.push(*e);
                        }
                        for op in robot.take_operator_events() {
                            match op {
                                OperatorEvent::InterventionStart { step, time } => {
                                    rec.record(ns(time), Record::Intervention { step, start: true })
                                }
                                OperatorEvent::InterventionEnd { step, time } => {
                                    rec.record(ns(time), Record::Intervention { step, start: false })
                                }
                                OperatorEvent::CounterfactualRequested { time } => {
                                    cf = true;
                                    rec.record(
                                        ns(time),
                                        Record::Counterfactual {
                                            step: s.index,
                                            note: "requested by the operator".into(),
                                        },
                                    )
                                }
                                OperatorEvent::Outcome(o) => {
                                    labelled = valid_label(o, self.info.stages.len()).or(labelled);
                                    Ok(())
                                }
                            }
                            .map_err(other)?;
                        }
                        obs = s.observation.clone();
                        step_index = s.index + 1;
                        done |= s.done;
                        if let Some(c) = &console {
                            c.tick(step_index, s.source);
                        }
                    }
                    if console.as_ref().is_some_and(Console::abort_requested) {
                        aborted = true;
                        return Ok(());
                    }
                    if done {
                        break;
                    }
                }
                // A robot the operator labels, and no label yet: the console's Outcome screen, and the
                // campaign waits for the label (or an Abort).
                if operator_labels && labelled.is_none() {
                    if let Some(c) = &console {
                        c.ask_outcome();
                    }
                    let deadline = std::time::Instant::now() + robot.label_timeout();
                    while labelled.is_none() {
                        if console.as_ref().is_some_and(Console::abort_requested) {
                            aborted = true;
                            return Ok(());
                        }
                        if std::time::Instant::now() > deadline {
                            return Err(other(format!(
                                "no outcome label within {:.0} s (the operator's UI labels each episode: success or failure STAGE)",
                                robot.label_timeout().as_secs_f64()
                            )));
                        }
                        labelled = robot
                            .wait_for_outcome(std::time::Duration::from_millis(100))
                            .and_then(|o| valid_label(o, self.info.stages.len()));
                    }
                    for op in robot.take_operator_events() {
                        if let OperatorEvent::CounterfactualRequested { time } = op {
                            cf = true;
                            rec.record(
                                ns(time),
                                Record::Counterfactual { step: step_index, note: "requested by the operator".into() },
                            )
                            .map_err(other)?;
                        }
                    }
                }
                Ok(())
            })();
            // The robot holds still; what it handed over since the last step is recorded too.
            let stopped = robot.stop().map_err(other);
            let rest = robot.take_records().into_iter().try_for_each(|(t, r)| rec.record(t, r)).map_err(other);
            let health = robot.health();
            if health.rejected > 0 || health.dropped_records > 0 {
                log::warn!(
                    "{} episode: the robot plugin rejected {} message(s) (last: {}) and dropped {} record(s)",
                    purpose.as_str(),
                    health.rejected,
                    health.last_rejection.as_deref().unwrap_or("-"),
                    health.dropped_records
                );
            }
            if let Err(e) = result.and(stopped).and(rest) {
                let (Failure::Input(why) | Failure::Other(why)) = &e;
                let _ = rec.abort(&mut self.store, why);
                if let Some(c) = &console {
                    c.message(&format!("the episode stopped: {why}"));
                    c.finished(false, None, true, started.elapsed().as_secs_f64());
                }
                return Err(e);
            }
            if aborted {
                rec.abort(&mut self.store, "aborted by the operator").map_err(other)?;
                if let Some(c) = &console {
                    c.finished(false, None, true, started.elapsed().as_secs_f64());
                }
                continue;
            }
            let mut outcome = self.task.outcome(&events).map_err(other)?;
            // On a robot the operator labels, the label is the outcome: where the stage events the
            // robot reported (if any) say otherwise, the stages the label says were reached are
            // recorded and judged instead.
            if let (true, Some(o)) = (operator_labels, &labelled)
                && (o.success != outcome.success || o.failed_stage != outcome.failed_stage)
            {
                let reached = if o.success { self.info.stages.len() as u32 } else { o.failed_stage.unwrap_or(0) };
                events =
                    (0..reached).map(|stage| StageEvent { stage, kind: EventKind::Reached, time: obs.time }).collect();
                for e in &events {
                    let stage = self
                        .info
                        .stages
                        .get(e.stage as usize)
                        .map_or_else(|| e.stage.to_string(), |st| st.name.clone());
                    if let Err(err) = rec
                        .record(ns(e.time), Record::Stage { step: step_index, stage, event: StageEventKind::Complete })
                    {
                        let _ = rec.abort(&mut self.store, &err.to_string());
                        return Err(other(err));
                    }
                }
                outcome = self.task.outcome(&events).map_err(other)?;
            }
            let failed_stage =
                outcome.failed_stage.and_then(|s| self.info.stages.get(s as usize)).map(|s| s.name.clone());
            let recording = rec
                .finish(
                    &mut self.store,
                    &RecOutcome {
                        success: outcome.success,
                        failed_stage: failed_stage.clone(),
                        score: Some(outcome.score),
                        duration_s: obs.time,
                    },
                )
                .map_err(other)?;
            let wall_s = started.elapsed().as_secs_f64();
            if let Some(c) = &console {
                c.finished(outcome.success, failed_stage.clone(), false, wall_s);
            }
            return Ok(EpisodeReport {
                purpose,
                success: outcome.success,
                failed_stage,
                frames: recording.frames,
                human_frames: recording.human_frames,
                interventions: recording.interventions,
                counterfactual_requested: cf,
                wall_s,
                robot_rejected: health.rejected,
                robot_dropped_records: health.dropped_records,
            });
        }
    }
}

/// What one episode did, for progress and logs.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EpisodeReport {
    /// What it was run for.
    #[serde(serialize_with = "purpose_name")]
    pub purpose: EpisodePurpose,
    /// Whether the task was completed.
    pub success: bool,
    /// The stage it failed at.
    pub failed_stage: Option<String>,
    /// Frames.
    pub frames: u64,
    /// Human frames.
    pub human_frames: u64,
    /// Take-overs.
    pub interventions: u64,
    /// The operator asked for a counterfactual demonstration.
    pub counterfactual_requested: bool,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Messages the robot plugin rejected during the episode (left out of the JSON when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub robot_rejected: u64,
    /// Records the robot plugin dropped during the episode (left out when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub robot_dropped_records: u64,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

fn purpose_name<S: serde::Serializer>(p: &EpisodePurpose, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(p.as_str())
}

/// Hands a camera frame among the robot's records to the console: compressed frames as they
/// are, raw `rgb8` / `bgr8` / `mono8` ones as PNG.
fn show_frame(console: &Console, cameras: &[mulligan_store::recorder::Camera], record: &Record) {
    let (index, frame) = match record {
        Record::CompressedImage { camera, image } => {
            let mime = if image.format.to_ascii_lowercase().contains("png") { "image/png" } else { "image/jpeg" };
            (*camera, Frame { mime, bytes: std::sync::Arc::new(image.data.clone()) })
        }
        Record::Image { camera, image } => match raw_png(image) {
            Some(bytes) => (*camera, Frame { mime: "image/png", bytes: std::sync::Arc::new(bytes) }),
            None => return,
        },
        _ => return,
    };
    let name = cameras.get(index).map_or("camera", |c| c.name.as_str());
    console.camera(index, name, frame);
}

/// A raw `sensor_msgs/Image` as PNG (`None` for encodings the console does not show).
fn raw_png(image: &mulligan_store::cdr::Image) -> Option<Vec<u8>> {
    let (w, h, step) = (image.width as usize, image.height as usize, image.step as usize);
    let channels = match image.encoding.as_str() {
        "rgb8" | "bgr8" => 3,
        "mono8" => 1,
        _ => return None,
    };
    if w == 0 || h == 0 || step < w * channels || image.data.len() < step * h {
        return None;
    }
    let mut rgba = Vec::with_capacity(w * h * 4);
    for row in image.data.chunks(step).take(h) {
        for px in row[..w * channels].chunks(channels) {
            let (r, g, b) = match (channels, image.encoding.as_str()) {
                (1, _) => (px[0], px[0], px[0]),
                (_, "bgr8") => (px[2], px[1], px[0]),
                _ => (px[0], px[1], px[2]),
            };
            rgba.extend([r, g, b, 255]);
        }
    }
    let size = resvg::tiny_skia::IntSize::from_wh(w as u32, h as u32)?;
    resvg::tiny_skia::Pixmap::from_vec(rgba, size)?.encode_png().ok()
}

/// Loads the models just written and makes one decision with them on a zero observation (the
/// critic reranking two samples when there is one): an error if either gives non-finite values.
fn probe_models(runtime: &Runtime, actor: &Path, critic: Option<&Path>) -> Result<(), String> {
    let options = SessionOptions::default();
    let actor = Actor::load(runtime, actor, &options).map_err(|e| e.to_string())?;
    let obs = vec![0.0; actor.spec().dims.obs_dim];
    let critic = critic.map(|c| Critic::load(runtime, c, &options)).transpose().map_err(|e| e.to_string())?;
    let samples = if critic.is_some() { 2 } else { 1 };
    let mut policy =
        Policy::new(actor, critic, &PolicyConfig { samples, inference_steps: 2 }).map_err(|e| e.to_string())?;
    let d = policy.act(&obs, 0).map_err(|e| e.to_string())?;
    match d.samples.iter().chain(&d.q).find(|v| !v.is_finite()) {
        Some(v) => Err(format!("a decision on a zero observation holds {v}")),
        None => Ok(()),
    }
}

/// An operator's label, if its failed stage is one the task has (`stages` of them); a label
/// naming another stage (it can come from the network) is dropped with a warning.
fn valid_label(o: TaskOutcome, stages: usize) -> Option<TaskOutcome> {
    match o.failed_stage {
        Some(s) if s as usize >= stages => {
            log::warn!("ignored an outcome label `failure {s}` (the task has {stages} stages, 0..{stages})");
            None
        }
        _ => Some(o),
    }
}

fn write_model(path: &Path, bytes: &[u8]) -> Result<(), Failure> {
    mulligan_host::fs::write_atomically(path, bytes).map_err(|e| other(format!("cannot write {}: {e}", path.display())))
}

/// Fisher–Yates with the core's seeded generator.
pub fn shuffle<T>(items: &mut [T], rng: &mut SplitMix64) {
    for i in (1..items.len()).rev() {
        let j = rng.below(i as u64 + 1) as usize;
        items.swap(i, j);
    }
}

/// `count` i.i.d. uniform states of the task's space from `seed`.
pub fn uniform_states(info: &TaskInfo, seed: u64, count: u32) -> Vec<Vec<f64>> {
    let mut rng = SplitMix64::new(seed);
    (0..count)
        .map(|_| info.space.dimensions().iter().map(|d| d.low + rng.next_f64() * (d.high - d.low)).collect())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_naming_a_stage_the_task_lacks_are_dropped() {
        let failure = |s| TaskOutcome { success: false, failed_stage: Some(s), score: 0.0 };
        let success = TaskOutcome { success: true, failed_stage: None, score: 1.0 };
        assert_eq!(valid_label(success, 2), Some(success));
        assert_eq!(valid_label(failure(1), 2), Some(failure(1)));
        assert_eq!(valid_label(failure(2), 2), None);
        assert_eq!(valid_label(failure(u32::MAX), 2), None);
    }
}
