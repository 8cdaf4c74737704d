//! `mulligan campaign diagnose`: whether a round's model fails in clusters of the initial-state
//! space, measured out of sample. The model of one arm and round runs hands off in the simulator
//! on many scrambled-Sobol states (a block of its own, never an evaluation's), each several
//! times with its own noise; nothing is recorded into the campaign (its data, plans, models and
//! reports stay as they are). From the outcomes ([`mulligan_core::stats`]'s cluster functions):
//!
//! - the share of failures in the hardest 25% of states, ranked on half of each state's draws
//!   and scored on the other half (25% if the state does not matter);
//! - the share of the outcome variance the state explains (ICC(1)) with its F test;
//! - how well the failure rate of a state's nearest neighbours predicts its failures (AUC, 0.5 if
//!   neighbours say nothing);
//! - the failed stages, and a failure map over each pair of reset dimensions.
//!
//! The diagnosis goes to `DIR/diagnoses/rR-ARM/` (`diagnosis.json`, `index.html`, the maps).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use mulligan_core::episode::EpisodePurpose;
use mulligan_core::sobol::Purpose;
use mulligan_core::stats::{self, HeldOut, StateVariance};
use mulligan_core::task::{StageEvent, TaskOutcome};
use mulligan_learn::Policy;
use mulligan_robot::FrameSource;
use mulligan_store::store::Store;
use serde::Serialize;

use super::config::{Config, Method, Robot};
use super::episode::{decide, seeing};
use super::robot::Robots;
use super::run::salt;
use crate::{Context, Failure, other};

/// What `campaign diagnose` was asked for.
#[derive(Clone, Debug)]
pub struct Options {
    /// The round whose model runs [default: the arm's last trained round].
    pub round: Option<u32>,
    /// The arm [default: the configuration's first].
    pub arm: Option<String>,
    /// Sobol states.
    pub states: u32,
    /// Episodes per state (at least 2: halves to rank and to score).
    pub draws: u32,
    /// Neighbours that predict a state.
    pub neighbours: u32,
}

impl Default for Options {
    /// 512 states, 4 draws each, 8 neighbours: 2,048 episodes.
    fn default() -> Self {
        Options { round: None, arm: None, states: 512, draws: 4, neighbours: 8 }
    }
}

/// The most states and draws a diagnosis runs (the neighbour search is quadratic in states).
pub const MAX_STATES: u32 = 20_000;
/// The most draws per state.
pub const MAX_DRAWS: u32 = 64;

/// One state's outcomes.
#[derive(Clone, Debug, Serialize)]
pub struct StateOutcomes {
    /// The initial state.
    pub state: Vec<f64>,
    /// Per draw, the stage it failed at (`None`: a success).
    pub failed: Vec<Option<String>>,
}

impl StateOutcomes {
    /// The draws that failed.
    pub fn failures(&self) -> u32 {
        self.failed.iter().filter(|f| f.is_some()).count() as u32
    }
}

/// A diagnosis, as `diagnosis.json` holds it.
#[derive(Clone, Debug, Serialize)]
pub struct Diagnosis {
    /// The campaign's name.
    pub campaign: String,
    /// The task's id.
    pub task: String,
    /// The round whose model ran.
    pub round: u32,
    /// The arm whose model ran.
    pub arm: String,
    /// The Sobol seed of the states.
    pub sobol_seed: u32,
    /// States.
    pub states: u32,
    /// Episodes per state.
    pub draws: u32,
    /// The share of episodes that succeeded.
    pub success_rate: f64,
    /// The share of states that failed at least once.
    pub states_failing: f64,
    /// The held-out share of failures in the hardest 25% of states (none without failures).
    pub held_out: Option<HeldOut>,
    /// The same share ranked and scored on every draw (biased upward by the noise it ranks on;
    /// the number "95% of failures in 25% of states" is usually this one).
    pub in_sample_hardest_quarter: Option<f64>,
    /// The one-way ANOVA of the outcomes by state (none when every outcome is the same).
    pub state_variance: Option<StateVariance>,
    /// Neighbours per prediction.
    pub neighbours: u32,
    /// The AUC of the neighbours' failure rate for a state's failures.
    pub neighbour_auc: Option<f64>,
    /// Failures per stage, in the task's order.
    pub failed_stages: BTreeMap<String, u64>,
    /// Every state's outcomes, in the Sobol block's order.
    pub outcomes: Vec<StateOutcomes>,
}

/// Runs the diagnosis of the campaign in `dir`, writes it to `DIR/diagnoses/rR-ARM/` and returns
/// it with that folder.
pub fn diagnose(
    dir: &Path,
    options: &Options,
    plugins: &Path,
    cache: Option<&Path>,
) -> Result<(Diagnosis, PathBuf), Failure> {
    check(options)?;
    let config = super::stored_config(dir)?;
    if config.robot != Robot::MujocoSim {
        return Err(Failure::input(format!(
            "dir: the campaign runs on {}; a diagnosis runs thousands of episodes hands off, in the simulator only (robot = \"mujoco-sim\")",
            config.robot
        )));
    }
    let method = match &options.arm {
        None => *config.arms.first().ok_or_else(|| Failure::other("the stored configuration has no arm"))?,
        Some(name) => Method::parse(name).filter(|m| config.arms.contains(m)).ok_or_else(|| {
            let arms: Vec<&str> = config.arms.iter().map(|m| m.as_str()).collect();
            Failure::input(format!("--arm: the campaign has no arm {name:?} (its arms: {})", arms.join(", ")))
        })?,
    };
    let round = trained_round(dir, method, options.round)?;
    let (_, actor, critic) = super::models::model_files(dir, round, method);
    let runtime = mulligan_learn::Runtime::from_env().or_other(|| "ONNX Runtime")?;
    let mut policy = super::models::load_policy(&runtime, &config, round, method, &actor, &critic)?;
    let host = crate::tasks::load(plugins, &config.task, cache)?;
    let info = host.info().clone();
    let mut task = host.instantiate().map_err(other)?;
    let mut robots = Robots::new(&config, &info)?;
    let sobol_seed =
        mulligan_core::sobol::derive_seed(config.seed, Purpose::Other(salt::DIAGNOSIS), round).map_err(other)?;
    let states = mulligan_core::sobol::sobol(&info.space, sobol_seed, 0, options.states).map_err(other)?;
    let total = states.len() * options.draws as usize;
    eprintln!(
        "diagnosing {} round {round}: {} states × {} draws = {total} episodes, hands off",
        method.as_str(),
        states.len(),
        options.draws
    );
    let started = std::time::Instant::now();
    let mut last_line = started;
    let sim = Sim { robots: &mut robots, task: &mut task, config: &config, info: &info };
    let seed = |position| salt::episode(config.seed, 0, round, position, salt::DIAGNOSIS_EPISODES);
    let outcomes = sim.run_states(&mut policy, &states, options.draws, seed, |done, successes| {
        if last_line.elapsed().as_secs_f64() >= 10.0 || done == total {
            last_line = std::time::Instant::now();
            let rate = done as f64 / started.elapsed().as_secs_f64().max(1e-9);
            eprintln!(
                "  {done}/{total} episodes, {:.1}% success, {:.0} s to go",
                100.0 * successes as f64 / done as f64,
                (total - done) as f64 / rate
            );
        }
    })?;
    let diagnosis = summarize(&config, &info, method, round, sobol_seed, options, outcomes)?;
    let out = dir.join("diagnoses").join(format!("r{round}-{}", method.as_str().replace('+', "-")));
    write(&diagnosis, &info, &out)?;
    Ok((diagnosis, out))
}

fn check(options: &Options) -> Result<(), Failure> {
    if !(2..=MAX_STATES).contains(&options.states) {
        return Err(Failure::input(format!("--states: must be in 2..={MAX_STATES}, got {}", options.states)));
    }
    if !(2..=MAX_DRAWS).contains(&options.draws) {
        return Err(Failure::input(format!(
            "--draws: must be in 2..={MAX_DRAWS} (halves to rank the states and to score them), got {}",
            options.draws
        )));
    }
    if options.neighbours == 0 || options.neighbours >= options.states {
        return Err(Failure::input(format!(
            "--neighbours: must be in 1..{} (fewer than --states), got {}",
            options.states, options.neighbours
        )));
    }
    Ok(())
}

/// The round whose model of `method` runs: `asked`, or the last one trained; its files must be
/// the ones the store recorded.
fn trained_round(dir: &Path, method: Method, asked: Option<u32>) -> Result<u32, Failure> {
    let store = Store::open_read_only(super::run::database(dir)).map_err(other)?;
    let arm = store
        .arms()
        .map_err(other)?
        .into_iter()
        .find(|a| a.name == method.as_str())
        .ok_or_else(|| Failure::other(format!("the store has no arm {}", method.as_str())))?;
    let mut trained = Vec::new();
    for r in store.rounds().map_err(other)? {
        if let Some(v) = store.model_versions(r.id).map_err(other)?.into_iter().find(|v| v.arm == arm.id) {
            trained.push((r.index, v.sha256));
        }
    }
    trained.sort();
    let (round, sha) = match asked {
        Some(r) => trained.iter().find(|(i, _)| *i == r).cloned().ok_or_else(|| {
            let have: Vec<String> = trained.iter().map(|(i, _)| i.to_string()).collect();
            Failure::input(format!(
                "--round: {} has no model of round {r} (trained rounds: {})",
                method.as_str(),
                if have.is_empty() { "none yet".to_owned() } else { have.join(", ") }
            ))
        })?,
        None => trained.last().cloned().ok_or_else(|| {
            Failure::input(format!(
                "dir: {} has no trained model yet (run the campaign to round 1's training first)",
                method.as_str()
            ))
        })?,
    };
    let (_, actor, critic) = super::models::model_files(dir, round, method);
    let files: Vec<&PathBuf> = if method.critic() { vec![&actor, &critic] } else { vec![&actor] };
    if super::models::fingerprint(&files).as_deref() != Some(sha.as_str()) {
        return Err(Failure::other(format!(
            "the model files of round {round}, arm {} ({}) are missing or not the ones the campaign recorded",
            method.as_str(),
            actor.display()
        )));
    }
    Ok(round)
}

/// What a diagnosis runs its episodes with: the simulator, the task plugin, the campaign's
/// configuration and the task's description.
pub(crate) struct Sim<'a, 'h> {
    pub robots: &'a mut Robots,
    pub task: &'a mut mulligan_host::TaskPlugin<'h>,
    pub config: &'a Config,
    pub info: &'a mulligan_core::task::TaskInfo,
}

impl Sim<'_, '_> {
    /// Runs `policy` hands off `draws` times at each of `states`, the episode at position
    /// `k · draws + j` with `seed(position)`; `done(episodes, successes)` after each. Every
    /// state's outcomes, in order.
    pub(crate) fn run_states(
        mut self,
        policy: &mut Policy,
        states: &[Vec<f64>],
        draws: u32,
        seed: impl Fn(u32) -> u64,
        mut done: impl FnMut(usize, usize),
    ) -> Result<Vec<StateOutcomes>, Failure> {
        let mut outcomes = Vec::with_capacity(states.len());
        let (mut episodes, mut successes) = (0usize, 0usize);
        for state in states {
            let mut failed = Vec::with_capacity(draws as usize);
            for _ in 0..draws {
                let position = u32::try_from(episodes).map_err(other)?;
                let o = self.rollout(policy, seed(position), state)?;
                successes += usize::from(o.success);
                episodes += 1;
                failed.push((!o.success).then(|| {
                    o.failed_stage
                        .and_then(|s| self.info.stages.get(s as usize))
                        .map_or_else(|| "unknown".to_owned(), |s| s.name.clone())
                }));
                done(episodes, successes);
            }
            outcomes.push(StateOutcomes { state: state.clone(), failed });
        }
        Ok(outcomes)
    }

    /// One episode hands off at `state` with `seed` (the simulator's and the policy's noise, as
    /// an evaluation episode's): its outcome. Nothing is recorded.
    fn rollout(&mut self, policy: &mut Policy, seed: u64, state: &[f64]) -> Result<TaskOutcome, Failure> {
        let (config, info) = (self.config, self.info);
        let placement = self.task.place(state).map_err(other)?;
        let mut robot = self.robots.episode(seed, &placement)?;
        let mut obs = robot.reset(&placement, EpisodePurpose::Evaluation).map_err(other)?;
        let cameras = robot.recorder_cameras();
        let mut vision = seeing(policy, &*robot, &cameras, config.policy.max_frame_age_s)?;
        let mut events: Vec<StageEvent> = Vec::new();
        let mut step_index = 0u64;
        loop {
            for (t, r) in robot.take_records() {
                vision.keep(t, &r);
            }
            let steps = if robot.controller() == FrameSource::Policy {
                let frames =
                    if vision.is_empty() { Vec::new() } else { vision.frames((obs.time.max(0.0) * 1e9) as u64)? };
                let views: Vec<mulligan_learn::Frame> = frames.iter().map(|(n, f)| (n.as_str(), f)).collect();
                let (_, actions) = decide(policy, &obs.values, &views, seed ^ step_index)?;
                robot.execute(&actions).map_err(other)?
            } else {
                vec![robot.step(None).map_err(other)?]
            };
            let mut done = false;
            for s in steps {
                events.extend(s.events.iter().filter(|e| (e.stage as usize) < info.stages.len()));
                obs = s.observation;
                step_index = s.index + 1;
                done |= s.done;
            }
            if done {
                break;
            }
        }
        robot.stop().map_err(other)?;
        drop(robot);
        self.task.outcome(&events).map_err(other)
    }
}

/// The diagnosis's numbers from every state's outcomes.
fn summarize(
    config: &Config,
    info: &mulligan_core::task::TaskInfo,
    method: Method,
    round: u32,
    sobol_seed: u32,
    options: &Options,
    outcomes: Vec<StateOutcomes>,
) -> Result<Diagnosis, Failure> {
    let draws = options.draws as usize;
    // Failure indicators, draws per state consecutive.
    let fails: Vec<f64> =
        outcomes.iter().flat_map(|s| s.failed.iter().map(|f| f64::from(u8::from(f.is_some())))).collect();
    let episodes = fails.len() as f64;
    let failures: f64 = fails.iter().sum();
    let per_state: Vec<f64> = fails.chunks_exact(draws).map(|c| c.iter().sum()).collect();
    let any = failures > 0.0 && failures < episodes;
    let held_out =
        if failures > 0.0 { Some(stats::held_out_concentration(&fails, draws, 0.25).map_err(other)?) } else { None };
    let in_sample_hardest_quarter = if failures > 0.0 {
        Some(stats::failure_concentration(&per_state, &per_state, 0.25).map_err(other)?)
    } else {
        None
    };
    let state_variance = if any { Some(stats::state_variance(&fails, draws).map_err(other)?) } else { None };
    // Each state predicted from its neighbours' failure rates alone (in the unit cube, so every
    // dimension counts alike), scored on every draw of it.
    let neighbour_auc = if any {
        let mut unit = Vec::with_capacity(outcomes.len() * info.space.len());
        for (i, s) in outcomes.iter().enumerate() {
            info.space.to_unit_into(&s.state, &format!("states[{i}]"), &mut unit).map_err(other)?;
        }
        let rates: Vec<f64> = per_state.iter().map(|f| f / draws as f64).collect();
        let predicted =
            stats::neighbour_means(&unit, info.space.len(), &rates, options.neighbours as usize).map_err(other)?;
        let scores: Vec<f64> = predicted.iter().flat_map(|&p| std::iter::repeat_n(p, draws)).collect();
        let positive: Vec<bool> = fails.iter().map(|&f| f > 0.0).collect();
        Some(stats::auc(&scores, &positive).map_err(other)?)
    } else {
        None
    };
    let mut failed_stages: BTreeMap<String, u64> = BTreeMap::new();
    for f in outcomes.iter().flat_map(|s| s.failed.iter().flatten()) {
        *failed_stages.entry(f.clone()).or_default() += 1;
    }
    Ok(Diagnosis {
        campaign: config.name.clone(),
        task: info.id.clone(),
        round,
        arm: method.as_str().to_owned(),
        sobol_seed,
        states: outcomes.len() as u32,
        draws: options.draws,
        success_rate: 1.0 - failures / episodes,
        states_failing: per_state.iter().filter(|&&f| f > 0.0).count() as f64 / per_state.len() as f64,
        held_out,
        in_sample_hardest_quarter,
        state_variance,
        neighbours: options.neighbours,
        neighbour_auc,
        failed_stages,
        outcomes,
    })
}

impl Diagnosis {
    /// The diagnosis for people: what it ran and each number with what it would be if the state
    /// did not matter.
    pub fn text(&self) -> String {
        let pct = |v: f64| format!("{:.1}%", 100.0 * v);
        let mut t = format!(
            "diagnosis of {}, round {} ({} on {}): {} states × {} draws = {} episodes, {} success\n",
            self.arm,
            self.round,
            self.campaign,
            self.task,
            self.states,
            self.draws,
            self.states * self.draws,
            pct(self.success_rate)
        );
        match (&self.held_out, self.in_sample_hardest_quarter) {
            (Some(h), Some(i)) => {
                let _ = writeln!(
                    t,
                    "  failures in the hardest 25% of states, held out: {} ({} if the state does not matter; in sample {})",
                    pct(h.share),
                    pct(h.expected),
                    pct(i)
                );
            }
            _ => t += "  no failures: nothing to cluster\n",
        }
        if let Some(v) = &self.state_variance {
            let _ = writeln!(
                t,
                "  outcome variance the state explains (ICC): {:.3} (F = {:.2} on {} and {} df, p = {:.2e}: {})",
                v.icc,
                v.f,
                v.df_between,
                v.df_within,
                v.p,
                if v.p < 0.05 { "the state matters" } else { "no evidence the state matters" }
            );
        }
        if let Some(a) = self.neighbour_auc {
            let _ = writeln!(
                t,
                "  neighbours predict a failure (AUC, {} nearest): {a:.3} (0.5 if they say nothing)",
                self.neighbours
            );
        }
        let _ = writeln!(t, "  states that failed at least once: {}", pct(self.states_failing));
        if !self.failed_stages.is_empty() {
            let stages: Vec<String> = self.failed_stages.iter().map(|(s, n)| format!("{s} {n}")).collect();
            let _ = writeln!(t, "  failed stages: {}", stages.join(", "));
        }
        t
    }
}

/// Writes `diagnosis.json`, the failure maps and `index.html` into `out`.
fn write(d: &Diagnosis, info: &mulligan_core::task::TaskInfo, out: &Path) -> Result<(), Failure> {
    std::fs::create_dir_all(out).or_other(|| format!("cannot create {}", out.display()))?;
    let json = serde_json::to_vec_pretty(d).map_err(other)?;
    mulligan_host::fs::write_atomically(&out.join("diagnosis.json"), &json).or_other(|| "writing diagnosis.json")?;
    let dims: Vec<(String, f64, f64)> =
        info.space.dimensions().iter().map(|x| (x.name.clone(), x.low, x.high)).collect();
    let fonts = crate::card::fonts();
    let mut maps = String::new();
    // Every pair of the first four dimensions (six maps at most).
    let shown = dims.len().min(4);
    let pairs: Vec<(usize, usize)> = (0..shown).flat_map(|a| (a + 1..shown).map(move |b| (a, b))).collect();
    let pairs = if pairs.is_empty() { vec![(0, 0)] } else { pairs };
    for (i, &(a, b)) in pairs.iter().enumerate() {
        let points: Vec<(f64, f64, f64)> = d
            .outcomes
            .iter()
            .map(|s| (s.state[a], s.state[b], f64::from(s.failures()) / s.failed.len() as f64))
            .collect();
        let title = format!("failure rate over {} draws", d.draws);
        super::plots::save(
            out,
            &format!("map-{i}"),
            &super::plots::rates(&title, &dims[a], &dims[b], &points)?,
            &fonts,
        )?;
        let _ = write!(maps, "<img src=\"map-{i}.svg\">");
    }
    let text = d.text().replace('&', "&amp;").replace('<', "&lt;");
    let html = format!(
        "<!doctype html><meta charset=\"utf-8\"><title>Diagnosis · {arm} round {round}</title><style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}pre{{white-space:pre-wrap}}img{{margin:4px}}</style><h1>Do failures cluster? {arm}, round {round}</h1><pre>{text}</pre><p>Green: no failure in any draw; red: a failure in every draw. The states are a scrambled Sobol block of their own; every number is computed from the outcomes in <code>diagnosis.json</code>.</p>{maps}",
        arm = d.arm,
        round = d.round
    );
    mulligan_host::fs::write_atomically(&out.join("index.html"), html.as_bytes()).or_other(|| "writing index.html")
}
