//! Alg. 1 end to end, resumable: round 0's demonstrations at scrambled-Sobol states shared by
//! every arm, then per round: train each arm (actor by BC on its D_h, critic by IQL on its
//! D_all), evaluate every arm on one fresh Sobol block (shared, never reused, run as one
//! shuffled interleaved list under blinded labels, no interventions), analyze (Alg. 2 for the
//! Mulligan arms, its diagnosed failure map for the oracle, i.i.d. uniform states for the
//! others) and collect (the simulated operator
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
//!
//! This module is the loop and the campaign's state ([`Campaign`]); what each step does lives
//! beside it: [`super::plan`] (plans and their typed inputs, Alg. 2's call), [`super::models`]
//! (training, model versions, the policy), [`super::episode`] (one episode, run and recorded).

use std::path::{Path, PathBuf};

use mulligan_core::episode::EpisodePurpose;
use mulligan_core::rng::SplitMix64;
use mulligan_core::select::Outcome;
use mulligan_core::sobol::Purpose;
use mulligan_core::task::TaskInfo;
use mulligan_host::{Planner, TaskHost};
use mulligan_learn::{Policy, Runtime};
use mulligan_store::store::{Activity, Arm, ArmId, Episode, EpisodeStatus, PickId, Plan, RoundId, Store, TimeSpent};
use serde_json::json;

use super::BASE_ARM;
use super::config::{BudgetMatch, Config, Grid, Method};
use super::episode::{EpisodeSpec, Supervision};
use super::plan::AsRun;
use super::progress::Progress;
use super::robot::Robots;
use crate::Context;
use crate::console::Console;
use crate::{Failure, other};

/// The method a stored arm runs. One this version does not know is an error, not skipped: its
/// episodes would silently leave the campaign.
pub(super) fn method_of(arm: &Arm) -> Result<Method, Failure> {
    Method::parse(&arm.method).ok_or_else(|| {
        Failure::other(format!(
            "the store's arm {:?} runs method {:?}, which this version of mulligan does not know",
            arm.name, arm.method
        ))
    })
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
    pub(crate) shared: Option<(Vec<u8>, Option<Vec<u8>>)>,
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
        return Err(Failure::input(format!(
            "dir: {} already holds a campaign (use `mulligan campaign run`)",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir.join("episodes")).or_other(|| format!("cannot create {}", dir.display()))?;
    std::fs::create_dir_all(dir.join("models")).or_other(|| format!("cannot create {}", dir.display()))?;
    // A `campaign.toml` already in the folder is the user's: never written over with another one.
    let toml = dir.join("campaign.toml");
    if std::fs::read_to_string(&toml).is_ok_and(|existing| existing != text) {
        return Err(Failure::input(format!(
            "dir: {} already has a campaign.toml that is not this configuration (to use it: --config {}; else choose another folder)",
            dir.display(),
            toml.display()
        )));
    }
    mulligan_host::fs::write_atomically(&toml, text.as_bytes()).or_other(|| "cannot write campaign.toml")?;
    // The store is made whole under another name and renamed into place: a crash part way (say
    // between two arms) leaves no campaign with fewer arms, only a file the next try replaces.
    let mut partial = db.clone().into_os_string();
    partial.push(".creating");
    let partial = PathBuf::from(partial);
    let remove = |p: &Path| match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            Err(other(e).context(format!("cannot remove {}", p.display())))
        }
        _ => Ok(()),
    };
    remove(&partial)?;
    {
        let mut store = Store::open(&partial).map_err(other)?;
        let value = serde_json::to_value(config).map_err(other)?;
        store.init_campaign(&config.name, &config.task, &value).map_err(other)?;
        store.add_arm(BASE_ARM, "base-demos", &json!({})).map_err(other)?;
        for arm in &config.arms {
            store.add_arm(arm.as_str(), arm.as_str(), &json!({})).map_err(other)?;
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
        return Err(Failure::other(format!("{} kept its write-ahead log after closing", partial.display())));
    }
    remove(&side("-shm"))?;
    std::fs::rename(&partial, &db).or_other(|| format!("cannot create {}", db.display()))?;
    remove(&mulligan_store::store::lock_path(&partial))?;
    Ok(())
}

impl<'h> Campaign<'h> {
    /// The episode API, when the campaign's robot is the lab's own code.
    pub fn external(&self) -> Option<super::external::External> {
        self.robots.external().cloned()
    }

    /// Opens the campaign in `dir` (the store marks an episode left in flight as aborted).
    pub fn open(dir: &Path, task_host: &'h TaskHost, planner: Planner<'h>) -> Result<Self, Failure> {
        let store = Store::open(database(dir)).map_err(other)?;
        let campaign = store
            .campaign()
            .map_err(other)?
            .ok_or_else(|| Failure::input(format!("dir: {} holds no campaign", dir.display())))?;
        let config: Config = serde_json::from_value(campaign.config).or_other(|| "the stored configuration")?;
        config.check().or_other(|| "the stored configuration")?;
        let info = task_host.info().clone();
        if info.id != config.task {
            return Err(Failure::other(format!(
                "the campaign runs {:?}, the plugin loaded is {:?}",
                config.task, info.id
            )));
        }
        let mut base = None;
        let mut arms = Vec::new();
        for arm in store.arms().map_err(other)? {
            if arm.name == BASE_ARM {
                base = Some(arm.id);
            } else {
                arms.push((arm.id, method_of(&arm)?));
            }
        }
        let base = base.ok_or_else(|| Failure::other("the store has no base arm"))?;
        let task = task_host.instantiate().map_err(other)?;
        let robots = Robots::new(&config, &info)?;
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
    pub(crate) fn arm_key(&self, arm: ArmId) -> u64 {
        let name = self.arms.iter().find(|(a, _)| *a == arm).map_or(BASE_ARM, |(_, m)| m.as_str());
        name.bytes().fold(0, |h, b| mulligan_core::rng::mix64(h ^ u64::from(b)))
    }

    fn round(&mut self, index: u32) -> Result<RoundId, Failure> {
        if let Some(r) = self.store.rounds().map_err(other)?.into_iter().find(|r| r.index == index) {
            return Ok(r.id);
        }
        let note = match index {
            0 => "base demonstrations",
            i if i > self.config.rounds => "final: train, evaluate",
            _ => "train, evaluate, analyze, collect",
        };
        self.store.add_round(index, note).map_err(other)
    }

    pub(crate) fn seed(&mut self, purpose: Purpose, round: u32) -> Result<u32, Failure> {
        self.planner.derive_seed(self.config.seed, purpose, round).map_err(other)
    }

    /// The finished episodes of `arm` (and, for every arm, the base demonstrations).
    pub(crate) fn data_episodes(&self, arm: ArmId, before_round: u32) -> Result<Vec<Episode>, Failure> {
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

    /// Runs (or resumes) the whole campaign: Alg. 1. Round 0's demonstrations, then each round
    /// the paper's four steps.
    pub fn run(&mut self, runtime: &Runtime, progress: &mut Progress) -> Result<(), Failure> {
        self.demonstrations(progress)?;
        for round in 1..=self.config.rounds {
            let rid = self.round(round)?;
            let mut policies = self.train(runtime, rid, round, progress)?;
            self.evaluate(rid, round, &mut policies, progress)?;
            let plans = self.analyze(rid, round, &mut policies, progress)?;
            self.collect(rid, round, &plans, &mut policies, progress)?;
        }
        if self.config.final_evaluation {
            // Round R's collection measured: train and evaluate once more, nothing collected.
            let round = self.config.rounds + 1;
            let rid = self.round(round)?;
            let mut policies = self.train(runtime, rid, round, progress)?;
            self.evaluate(rid, round, &mut policies, progress)?;
        }
        progress.finish(&super::time::Split::of(&self.store)?);
        self.ui(Console::complete);
        Ok(())
    }

    /// Round 0's plan: M scrambled-Sobol states for the base demonstrations (stored the first
    /// time; `mulligan import lerobot` fills it from a dataset too).
    pub(crate) fn demo_plan(&mut self) -> Result<(RoundId, Plan), Failure> {
        let r0 = self.round(0)?;
        let seed = self.seed(Purpose::BaseDemos, 0)?;
        let plan = self.sobol_plan(r0, Some(self.base), EpisodePurpose::Demo, seed, self.config.budget, 1)?;
        Ok((r0, plan))
    }

    /// Round 0: the operator demonstrates at M scrambled-Sobol states, shared by every arm.
    fn demonstrations(&mut self, progress: &mut Progress) -> Result<(), Failure> {
        let started = std::time::Instant::now();
        let (r0, plan) = self.demo_plan()?;
        self.spent(progress, Some(r0), None, Activity::Planning, "demonstrations", started)?;
        progress.phase(0, "demonstrations", plan.picks.len());
        self.ui(|c| c.phase(0, "demonstrations", plan.picks.len()));
        let finished = self.finished()?;
        for (pick, state) in plan.picks.iter().zip(Self::states_of(&plan)?) {
            if finished.contains(&(pick.id, self.base, EpisodePurpose::Demo)) {
                progress.skip();
                self.ui(Console::skip);
                continue;
            }
            let spec = EpisodeSpec {
                rid: r0,
                round: 0,
                arm: self.base,
                purpose: EpisodePurpose::Demo,
                supervision: Supervision::Operator,
                pick,
                block: None,
                state: &state,
            };
            let r = self.run_episode(&spec, None)?;
            progress.episode(&r);
        }
        Ok(())
    }

    /// Train: every arm's policy for `round` (models trained only if they are missing).
    fn train(
        &mut self,
        runtime: &Runtime,
        rid: RoundId,
        round: u32,
        progress: &mut Progress,
    ) -> Result<Vec<Policy>, Failure> {
        self.ui(|c| c.phase(round, "train", 0));
        let mut policies = Vec::new();
        for (arm, method) in self.arms.clone() {
            progress.phase(round, &format!("train {}", method.as_str()), 0);
            policies.push(self.policy(runtime, rid, round, arm, method, progress)?);
        }
        Ok(policies)
    }

    /// Analyze: every arm's collection plan for `round`, in the arms' order (the oracle's from its
    /// model, `policies[i]`, diagnosed).
    fn analyze(
        &mut self,
        rid: RoundId,
        round: u32,
        policies: &mut [Policy],
        progress: &mut Progress,
    ) -> Result<Vec<Plan>, Failure> {
        let mut plans = Vec::with_capacity(self.arms.len());
        for (i, (arm, method)) in self.arms.clone().into_iter().enumerate() {
            let started = std::time::Instant::now();
            plans.push(self.collection_plan(rid, round, arm, method, &mut policies[i], progress)?);
            self.spent(progress, Some(rid), Some(arm), Activity::Planning, "collection", started)?;
        }
        Ok(plans)
    }

    /// Records the time since `started` as `what` of `activity` (of `round` and `arm`, where it
    /// belongs to one) in the store's ledger and the JSON progress log.
    pub(crate) fn spent(
        &mut self,
        progress: &mut Progress,
        round: Option<RoundId>,
        arm: Option<ArmId>,
        activity: Activity,
        what: &str,
        started: std::time::Instant,
    ) -> Result<(), Failure> {
        let seconds = started.elapsed().as_secs_f64();
        let t = TimeSpent { round, arm, activity, what: what.into(), seconds };
        self.store.add_time_spent(&t).map_err(other)?;
        let arm = arm.map(|a| self.arms.iter().find(|(id, _)| *id == a).map_or(BASE_ARM, |(_, m)| m.as_str()));
        progress.time(arm, activity.as_str(), what, seconds);
        Ok(())
    }

    /// Collect: every arm's collection plan run, one phase on the console over every arm (it
    /// names none).
    fn collect(
        &mut self,
        rid: RoundId,
        round: u32,
        plans: &[Plan],
        policies: &mut [Policy],
        progress: &mut Progress,
    ) -> Result<(), Failure> {
        let total = self.arms.len() * self.config.budget as usize;
        self.ui(|c| c.phase(round, "collect", total));
        for (i, (arm, method)) in self.arms.clone().into_iter().enumerate() {
            self.collect_arm(rid, round, arm, method, &plans[i], &mut policies[i], progress)?;
        }
        Ok(())
    }

    /// Tells the console, if the run has one.
    fn ui(&self, f: impl FnOnce(&Console)) {
        if let Some(c) = &self.console {
            f(c);
        }
    }

    /// Every (pick, arm, purpose) with a finished episode: read once per phase, so that resuming
    /// a long campaign skips its finished work in one pass over the store (not one per pick).
    pub(crate) fn finished(&self) -> Result<std::collections::HashSet<(PickId, ArmId, EpisodePurpose)>, Failure> {
        Ok(self
            .store
            .episodes()
            .map_err(other)?
            .into_iter()
            .filter(|e| e.status == EpisodeStatus::Finished)
            .filter_map(|e| Some((e.pick?, e.arm, e.purpose)))
            .collect())
    }

    /// Whether `pick` has a finished episode run for `purpose`.
    pub(crate) fn done(&self, pick: PickId, purpose: EpisodePurpose) -> Result<bool, Failure> {
        Ok(self
            .store
            .episodes()
            .map_err(other)?
            .iter()
            .any(|e| e.pick == Some(pick) && e.purpose == purpose && e.status == EpisodeStatus::Finished))
    }

    /// Evaluate: every arm on one Sobol block of K states (a fresh one, never reused, or with
    /// `evaluation_grid = "fixed"` round 1's every round), each state `evaluation_draws` times,
    /// run as one shuffled interleaved list under blinded labels, hands off. The episodes' noise
    /// depends on the round and the pick, not the arm (common random numbers).
    fn evaluate(
        &mut self,
        rid: RoundId,
        round: u32,
        policies: &mut [Policy],
        progress: &mut Progress,
    ) -> Result<(), Failure> {
        let started = std::time::Instant::now();
        let seed = self.seed(Purpose::Evaluation, round)?;
        let grid = match self.config.evaluation_grid {
            Grid::Fresh => seed,
            Grid::Fixed => self.seed(Purpose::Evaluation, 1)?,
        };
        let (k, draws) = (self.config.evaluation, self.config.evaluation_draws);
        let plan = self.sobol_plan(rid, None, EpisodePurpose::Evaluation, grid, k, draws)?;
        let states = Self::states_of(&plan)?;
        self.spent(progress, Some(rid), None, Activity::Planning, "evaluation", started)?;
        // The blinding keys: a seeded permutation of letters over the arms.
        let block = match self.store.evaluation_blocks(rid).map_err(other)?.into_iter().next() {
            Some(b) => b.id,
            None => {
                let mut rng = SplitMix64::new(u64::from(seed) ^ salt::BLINDING);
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
        shuffle(&mut order, &mut SplitMix64::new(u64::from(seed) ^ salt::ORDER));
        progress.phase(round, "evaluate", order.len());
        self.ui(|c| c.phase(round, "evaluate", order.len()));
        let finished = self.finished()?;
        for (a, k) in order {
            let (arm, _) = self.arms[a];
            let pick = &plan.picks[k];
            if finished.contains(&(pick.id, arm, EpisodePurpose::Evaluation)) {
                progress.skip();
                self.ui(Console::skip);
                continue;
            }
            let spec = EpisodeSpec {
                rid,
                round,
                arm,
                purpose: EpisodePurpose::Evaluation,
                supervision: Supervision::HandsOff,
                pick,
                block: Some(block),
                state: &states[k],
            };
            let r = self.run_episode(&spec, Some(&mut policies[a]))?;
            progress.episode(&r);
        }
        Ok(())
    }

    /// This round's evaluation outcomes of `arm`, and earlier rounds' (the hardness history).
    pub(crate) fn evaluation_outcomes(&self, arm: ArmId, round: u32) -> Result<(Vec<Outcome>, Vec<Outcome>), Failure> {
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

    /// One arm's collection plan run, as Alg. 1 runs it: the operator supervises (the autonomous
    /// baselines run hands off) and, for the arms that record them, a counterfactual
    /// demonstration the operator asks for takes the place of the plan's last coverage-fill pick
    /// still to run (the budget holds).
    #[allow(clippy::too_many_arguments)]
    fn collect_arm(
        &mut self,
        rid: RoundId,
        round: u32,
        arm: ArmId,
        method: Method,
        plan: &Plan,
        policy: &mut Policy,
        progress: &mut Progress,
    ) -> Result<(), Failure> {
        let mut picks = AsRun::new(plan)?;
        progress.phase(round, &format!("collect {}", method.as_str()), picks.len());
        // Resuming: the requests made at the episodes already run.
        let asked = if method.counterfactual_demos() {
            super::plan::counterfactuals_asked(&self.store, &self.store.episodes().map_err(other)?, plan)?
        } else {
            Default::default()
        };
        // Each (pick, purpose) of the plan as run comes once, so what had finished when the
        // phase began is all the skipping needs.
        let finished = self.finished()?;
        let mut i = 0;
        while i < picks.len() {
            let (pick, purpose, state) = picks.get(i);
            let state = state.to_vec();
            let wants_cf = if finished.contains(&(pick, arm, purpose)) {
                progress.skip();
                self.ui(Console::skip);
                purpose == EpisodePurpose::Collection && asked.contains(&pick)
            } else {
                if !method.autonomous() && self.budget_spent(rid, arm)? {
                    progress.note(&format!(
                        "{}: round {round}'s operator budget is spent after {i} of {} episodes",
                        method.as_str(),
                        picks.len()
                    ));
                    break;
                }
                // The autonomous baselines' rollouts run without the operator.
                let supervision = if method.autonomous() { Supervision::HandsOff } else { Supervision::Operator };
                let stored = plan
                    .picks
                    .iter()
                    .find(|p| p.id == pick)
                    .ok_or_else(|| Failure::other(format!("pick {} is not in plan {}", pick.0, plan.id.0)))?;
                let spec =
                    EpisodeSpec { rid, round, arm, purpose, supervision, pick: stored, block: None, state: &state };
                let r = self.run_episode(&spec, Some(policy))?;
                progress.episode(&r);
                purpose == EpisodePurpose::Collection && r.counterfactual_requested
            };
            if wants_cf
                && method.counterfactual_demos()
                && let Err(e) = picks.counterfactual_at(i, Some(&mut self.planner))
            {
                progress.note(&format!("no counterfactual demonstration for pick {}: {e}", pick.0));
            }
            i += 1;
        }
        Ok(())
    }
}

/// What the operator has given `arm`'s collection in round `rid` so far: the frames under their
/// control and the seconds of robot time under their control, over its finished collection and
/// counterfactual episodes. What `budget_match` matches and the report shows. The robot's waits
/// for the operator (resets, labels) are wall clock, so they are not in it (they are in the time
/// split): a budget must end a round at the same episode when the campaign is resumed.
pub(crate) fn operator_effort(store: &Store, rid: RoundId, arm: ArmId) -> Result<(u64, f64), Failure> {
    let (mut frames, mut seconds) = (0u64, 0.0f64);
    let collected = [EpisodePurpose::Collection, EpisodePurpose::Counterfactual];
    for e in store.episodes().map_err(other)? {
        if e.round == rid && e.arm == arm && collected.contains(&e.purpose) && e.status == EpisodeStatus::Finished {
            let Some(f) = &e.finished else { continue };
            let o = &f.outcome;
            frames += o.human_frames;
            if o.frames > 0 {
                seconds += o.duration_s * o.human_frames as f64 / o.frames as f64;
            }
        }
    }
    Ok((frames, seconds))
}

impl Campaign<'_> {
    /// Whether `arm`'s round `rid` has spent its `budget_match` budget (never, matched on episodes).
    fn budget_spent(&self, rid: RoundId, arm: ArmId) -> Result<bool, Failure> {
        Ok(match self.config.budget_match {
            BudgetMatch::Episodes => false,
            BudgetMatch::HumanFrames(h) => operator_effort(&self.store, rid, arm)?.0 >= h,
            BudgetMatch::OperatorSeconds(s) => operator_effort(&self.store, rid, arm)?.1 >= s,
        })
    }
}

/// The salts that keep the campaign's seeded streams apart, beside the planner's
/// [`Purpose`]s (which seed the Sobol blocks, the candidates and the uniform states). Their values
/// are part of every stored campaign's results: changing one changes what a campaign does.
pub(crate) mod salt {
    /// XORed into a round's evaluation seed: the blinding labels' permutation.
    pub const BLINDING: u64 = 0xb11d;
    /// XORed into a round's evaluation seed: the interleaved order of the evaluation episodes.
    pub const ORDER: u64 = 0x0de7;
    /// The Sobol block of `campaign diagnose` (`Purpose::Other(DIAGNOSIS)`): states of its own,
    /// never an evaluation's.
    pub const DIAGNOSIS: u8 = 1;
    /// The `oracle-failures` arm's diagnosis each round (`Purpose::Other(ORACLE)`).
    pub const ORACLE: u8 = 2;
    /// In place of an episode purpose in [`episode`]: a diagnosis episode's seed (the purposes
    /// are 0..=3; the field has 4 bits).
    pub const DIAGNOSIS_EPISODES: u64 = 15;

    /// The training seed of `round`'s models from the campaign seed: round 1's shared
    /// checkpoint takes no arm part (`arm_key` 0), later rounds the arm's [`Campaign::arm_key`].
    ///
    /// [`Campaign::arm_key`]: super::Campaign::arm_key
    pub fn training(campaign_seed: u64, round: u32, arm_key: u64) -> u64 {
        campaign_seed ^ (u64::from(round) << 16) ^ arm_key
    }

    /// An episode's seed (the operator's variation and the policy's noise): from the campaign
    /// seed and what the episode is (the arm's key, round, purpose, the pick's position in its
    /// plan), not from how many episodes ran before nor from store row ids.
    /// Evaluation episodes pass `arm_key` 0 (common random numbers).
    pub fn episode(campaign_seed: u64, arm_key: u64, round: u32, position: u32, purpose: u64) -> u64 {
        use mulligan_core::rng::mix64;
        mix64(campaign_seed ^ arm_key ^ mix64((u64::from(round) << 40) ^ u64::from(position) ^ (purpose << 60)))
    }
}

/// Fisher–Yates with the core's seeded generator.
pub fn shuffle<T>(items: &mut [T], rng: &mut SplitMix64) {
    for i in (1..items.len()).rev() {
        let j = rng.below(i as u64 + 1) as usize;
        items.swap(i, j);
    }
}
