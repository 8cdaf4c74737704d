//! The planner component behind a typed Rust API: WIT types in and out of core types, fuel and
//! memory limits per call, a fresh instance after a trap, and the precompiled-artifact cache.

use std::path::Path;

use mulligan_core::select::{Outcome, Pick, PickReason, SelectConfig};
use mulligan_core::sobol::Purpose;
use mulligan_core::space::ResetSpace;
use mulligan_core::stats::{Estimate, Interval};
use mulligan_core::targets::{ChunkRewards, LambdaSchedule};
use wasmtime::component::Linker;
use wasmtime::{Engine, Store, StoreLimits};

use crate::HostError;
use crate::runtime::{self, Limits, Sandbox};

mod bindings {
    wasmtime::component::bindgen!({ path: "../../wit/planner", world: "planner" });
}

use bindings::exports::mulligan::planner::{sampling, selection, targets, types as wit};

/// A compiled planner component, ready to instantiate.
pub struct PlannerHost {
    engine: Engine,
    pre: bindings::PlannerPre<StoreLimits>,
    name: String,
    limits: Limits,
}

impl PlannerHost {
    /// Loads the component from a file; with `cache`, compiled artifacts are kept in that folder.
    pub fn from_file(path: impl AsRef<Path>, cache: Option<&Path>, limits: Limits) -> Result<Self, HostError> {
        let path = path.as_ref();
        let name = path.file_name().map_or_else(|| "planner".into(), |n| n.to_string_lossy().into_owned());
        let bytes = crate::fs::read_bounded(path, crate::fs::MAX_COMPONENT_BYTES).map_err(|e| HostError::Load {
            component: name.clone(),
            message: format!("reading {}: {e}", path.display()),
        })?;
        Self::load(&bytes, name, cache, limits)
    }

    /// Loads the component from its bytes.
    pub fn from_bytes(bytes: &[u8], cache: Option<&Path>, limits: Limits) -> Result<Self, HostError> {
        Self::load(bytes, "planner".into(), cache, limits)
    }

    fn load(bytes: &[u8], name: String, cache: Option<&Path>, limits: Limits) -> Result<Self, HostError> {
        let (engine, component) = runtime::compile(bytes, &name, cache)?;
        let load_error = |message: String| HostError::Load { component: name.clone(), message };
        let linker = Linker::new(&engine);
        let instance_pre = linker.instantiate_pre(&component).map_err(|e| load_error(format!("linking: {e:#}")))?;
        let pre = bindings::PlannerPre::new(instance_pre).map_err(|e| load_error(format!("exports: {e:#}")))?;
        Ok(Self { engine, pre, name, limits })
    }

    /// A new instance with its own memory.
    pub fn instantiate(&self) -> Result<Planner<'_>, HostError> {
        Ok(Planner { host: self, sandbox: self.fresh()? })
    }

    fn fresh(&self) -> Result<Sandbox<bindings::Planner>, HostError> {
        runtime::fresh(&self.engine, &self.limits, &self.name, |store| self.pre.instantiate(store))
    }
}

/// An instance of the planner component. Methods mirror `mulligan-core`.
pub struct Planner<'h> {
    host: &'h PlannerHost,
    sandbox: Sandbox<bindings::Planner>,
}

fn core_error(e: wit::Error) -> mulligan_core::Error {
    match e {
        wit::Error::InvalidSpace(p) => mulligan_core::Error::InvalidSpace { field: p.field, reason: p.reason },
        wit::Error::InvalidInput(p) => mulligan_core::Error::InvalidInput { field: p.field, reason: p.reason },
    }
}

fn space_to_wit(space: &ResetSpace) -> wit::ResetSpace {
    wit::ResetSpace {
        dimensions: space
            .dimensions()
            .iter()
            .map(|d| wit::Dimension {
                name: d.name.clone(),
                unit: d.unit.clone(),
                low: d.low,
                high: d.high,
                periodic: d.periodic,
            })
            .collect(),
    }
}

fn outcome_to_wit(o: &Outcome) -> wit::Outcome {
    wit::Outcome { state: o.state.clone(), success: o.success, failed_stage: o.failed_stage }
}

fn pick_to_wit(p: &Pick) -> selection::Pick {
    selection::Pick {
        state: p.state.clone(),
        reason: match p.reason {
            PickReason::PromotedFailure => selection::Reason::PromotedFailure,
            PickReason::CoverageFill => selection::Reason::CoverageFill,
            PickReason::Counterfactual => selection::Reason::Counterfactual,
        },
        evaluation_index: p.evaluation_index,
        candidate_index: p.candidate_index,
    }
}

fn pick_from_wit(p: selection::Pick) -> Pick {
    Pick {
        state: p.state,
        reason: match p.reason {
            selection::Reason::PromotedFailure => PickReason::PromotedFailure,
            selection::Reason::CoverageFill => PickReason::CoverageFill,
            selection::Reason::Counterfactual => PickReason::Counterfactual,
        },
        evaluation_index: p.evaluation_index,
        candidate_index: p.candidate_index,
    }
}

impl Planner<'_> {
    /// Runs one export under the per-call limits and sorts its outcome into a [`HostError`].
    fn call<T>(
        &mut self,
        function: &'static str,
        f: impl FnOnce(&bindings::Planner, &mut Store<StoreLimits>) -> wasmtime::Result<Result<T, wit::Error>>,
    ) -> Result<T, HostError> {
        let host = self.host;
        let out = self.sandbox.call(&host.name, function, &host.limits, || host.fresh(), f)?;
        out.map_err(|e| HostError::Rejected { component: host.name.clone(), function, error: core_error(e) })
    }

    /// Checks that every state returned has one finite value per dimension, within bounds.
    fn check_states(&self, function: &'static str, space: &ResetSpace, states: &[Vec<f64>]) -> Result<(), HostError> {
        for (i, s) in states.iter().enumerate() {
            space.check_state(s, &format!("result[{i}]")).map_err(|e| HostError::InvalidOutput {
                component: self.host.name.clone(),
                function,
                message: e.to_string(),
            })?;
        }
        Ok(())
    }

    /// See [`mulligan_core::sobol::sobol`].
    pub fn sobol(&mut self, space: &ResetSpace, seed: u32, skip: u32, count: u32) -> Result<Vec<Vec<f64>>, HostError> {
        let w = space_to_wit(space);
        let out = self.call("sobol", |b, s| b.mulligan_planner_sampling().call_sobol(s, &w, seed, skip, count))?;
        if out.len() != count as usize {
            return Err(HostError::InvalidOutput {
                component: self.host.name.clone(),
                function: "sobol",
                message: format!("{} points returned, {count} asked for", out.len()),
            });
        }
        self.check_states("sobol", space, &out)?;
        Ok(out)
    }

    /// See [`mulligan_core::sobol::derive_seed`]; `Purpose::Other` has no WIT counterpart and is
    /// rejected.
    pub fn derive_seed(&mut self, campaign_seed: u64, purpose: Purpose, round: u32) -> Result<u32, HostError> {
        let purpose = match purpose {
            Purpose::BaseDemos => sampling::Purpose::BaseDemos,
            Purpose::Evaluation => sampling::Purpose::Evaluation,
            Purpose::Candidates => sampling::Purpose::Candidates,
            Purpose::Uniform => sampling::Purpose::Uniform,
            Purpose::Other(_) => {
                return Err(HostError::Rejected {
                    component: self.host.name.clone(),
                    function: "derive-seed",
                    error: mulligan_core::Error::input("purpose", "other purposes exist only natively"),
                });
            }
        };
        self.call("derive-seed", |b, s| {
            b.mulligan_planner_sampling().call_derive_seed(s, campaign_seed, purpose, round)
        })
    }

    /// See [`mulligan_core::select::select_initial_states`].
    pub fn select_initial_states(
        &mut self,
        space: &ResetSpace,
        collected: &[Vec<f64>],
        evaluation: &[Outcome],
        history: &[Outcome],
        config: &SelectConfig,
    ) -> Result<Vec<Pick>, HostError> {
        let w = space_to_wit(space);
        let evaluation: Vec<wit::Outcome> = evaluation.iter().map(outcome_to_wit).collect();
        let history: Vec<wit::Outcome> = history.iter().map(outcome_to_wit).collect();
        let cfg = selection::Config {
            budget: config.budget,
            promotion_cap: config.promotion_cap,
            candidates: config.candidates,
            seed: config.seed,
            hardness_bias: config.hardness_bias,
            hardness_bandwidth: config.hardness_bandwidth,
        };
        let plan = self.call("select-initial-states", |b, s| {
            b.mulligan_planner_selection().call_select_initial_states(s, &w, collected, &evaluation, &history, cfg)
        })?;
        if plan.len() != config.budget as usize {
            return Err(HostError::InvalidOutput {
                component: self.host.name.clone(),
                function: "select-initial-states",
                message: format!("{} picks returned for a budget of {}", plan.len(), config.budget),
            });
        }
        let plan: Vec<Pick> = plan.into_iter().map(pick_from_wit).collect();
        let states: Vec<Vec<f64>> = plan.iter().map(|p| p.state.clone()).collect();
        self.check_states("select-initial-states", space, &states)?;
        Ok(plan)
    }

    /// See [`mulligan_core::select::replace_with_counterfactual`].
    pub fn replace_with_counterfactual(&mut self, plan: &[Pick], at: u32) -> Result<Vec<Pick>, HostError> {
        let w: Vec<selection::Pick> = plan.iter().map(pick_to_wit).collect();
        let out = self.call("replace-with-counterfactual", |b, s| {
            b.mulligan_planner_selection().call_replace_with_counterfactual(s, &w, at)
        })?;
        Ok(out.into_iter().map(pick_from_wit).collect())
    }

    /// See [`mulligan_core::stats::wilson`].
    pub fn wilson(&mut self, successes: u64, trials: u64, z: f64) -> Result<Interval, HostError> {
        let i = self.call("wilson", |b, s| b.mulligan_planner_statistics().call_wilson(s, successes, trials, z))?;
        Ok(Interval { low: i.low, high: i.high })
    }

    /// See [`mulligan_core::stats::clopper_pearson`].
    pub fn clopper_pearson(&mut self, successes: u64, trials: u64, confidence: f64) -> Result<Interval, HostError> {
        let i = self.call("clopper-pearson", |b, s| {
            b.mulligan_planner_statistics().call_clopper_pearson(s, successes, trials, confidence)
        })?;
        Ok(Interval { low: i.low, high: i.high })
    }

    /// See [`mulligan_core::stats::student_t_mean`].
    pub fn student_t_mean(&mut self, samples: &[f64], confidence: f64) -> Result<Estimate, HostError> {
        let e = self.call("student-t-mean", |b, s| {
            b.mulligan_planner_statistics().call_student_t_mean(s, samples, confidence)
        })?;
        Ok(Estimate { value: e.value, low: e.low, high: e.high })
    }

    /// See [`mulligan_core::stats::welch_difference`].
    pub fn welch_difference(&mut self, a: &[f64], b: &[f64], confidence: f64) -> Result<Estimate, HostError> {
        let e = self.call("welch-difference", |bi, s| {
            bi.mulligan_planner_statistics().call_welch_difference(s, a, b, confidence)
        })?;
        Ok(Estimate { value: e.value, low: e.low, high: e.high })
    }

    /// See [`mulligan_core::stats::mcnemar_exact`].
    pub fn mcnemar_exact(&mut self, a_only: u64, b_only: u64) -> Result<f64, HostError> {
        self.call("mcnemar-exact", |b, s| b.mulligan_planner_statistics().call_mcnemar_exact(s, a_only, b_only))
    }

    /// See [`mulligan_core::stats::sign_test`].
    pub fn sign_test(&mut self, successes: u64, trials: u64) -> Result<f64, HostError> {
        self.call("sign-test", |b, s| b.mulligan_planner_statistics().call_sign_test(s, successes, trials))
    }

    /// See [`mulligan_core::stats::fisher_exact`].
    pub fn fisher_exact(&mut self, a: u64, b: u64, c: u64, d: u64) -> Result<f64, HostError> {
        self.call("fisher-exact", |bi, s| bi.mulligan_planner_statistics().call_fisher_exact(s, a, b, c, d))
    }

    /// See [`mulligan_core::stats::bootstrap_se`].
    pub fn bootstrap_se(&mut self, samples: &[f64], resamples: u32, seed: u64) -> Result<f64, HostError> {
        self.call("bootstrap-se", |b, s| b.mulligan_planner_statistics().call_bootstrap_se(s, samples, resamples, seed))
    }

    /// See [`mulligan_core::stats::failure_concentration`].
    pub fn failure_concentration(&mut self, hardness: &[f64], failures: &[f64], share: f64) -> Result<f64, HostError> {
        self.call("failure-concentration", |b, s| {
            b.mulligan_planner_statistics().call_failure_concentration(s, hardness, failures, share)
        })
    }

    /// See [`mulligan_core::targets::chunk_rewards`].
    pub fn chunk_rewards(
        &mut self,
        rewards: &[f64],
        gamma: f64,
        h: u32,
        terminated: bool,
    ) -> Result<ChunkRewards, HostError> {
        let c = self.call("chunk-rewards", |b, s| {
            b.mulligan_planner_targets().call_chunk_rewards(s, rewards, gamma, h, terminated)
        })?;
        Ok(ChunkRewards { sums: c.sums, discounts: c.discounts })
    }

    /// See [`mulligan_core::targets::lambda_returns`].
    pub fn lambda_returns(
        &mut self,
        rewards: &[f64],
        discounts: &[f64],
        values: &[f64],
        lambda: f64,
    ) -> Result<Vec<f64>, HostError> {
        self.call("lambda-returns", |b, s| {
            b.mulligan_planner_targets().call_lambda_returns(s, rewards, discounts, values, lambda)
        })
    }

    /// See [`mulligan_core::targets::n_step_returns`].
    pub fn n_step_returns(
        &mut self,
        rewards: &[f64],
        discounts: &[f64],
        values: &[f64],
        n: u32,
    ) -> Result<Vec<f64>, HostError> {
        self.call("n-step-returns", |b, s| {
            b.mulligan_planner_targets().call_n_step_returns(s, rewards, discounts, values, n)
        })
    }

    /// See [`mulligan_core::targets::lambda_schedule`].
    pub fn lambda_schedule(&mut self, step: u64, schedule: &LambdaSchedule) -> Result<f64, HostError> {
        let w = match *schedule {
            LambdaSchedule::Linear { start, anneal_steps } => {
                targets::Schedule::Linear(targets::ScheduleParams { start, anneal_steps })
            }
            LambdaSchedule::Cosine { start, anneal_steps } => {
                targets::Schedule::Cosine(targets::ScheduleParams { start, anneal_steps })
            }
        };
        self.call("lambda-schedule", |b, s| b.mulligan_planner_targets().call_lambda_schedule(s, step, w))
    }

    /// See [`mulligan_core::targets::expectile_weights`].
    pub fn expectile_weights(&mut self, diffs: &[f64], tau: f64) -> Result<Vec<f64>, HostError> {
        self.call("expectile-weights", |b, s| b.mulligan_planner_targets().call_expectile_weights(s, diffs, tau))
    }

    /// See [`mulligan_core::targets::expectile_loss`].
    pub fn expectile_loss(&mut self, diffs: &[f64], tau: f64) -> Result<f64, HostError> {
        self.call("expectile-loss", |b, s| b.mulligan_planner_targets().call_expectile_loss(s, diffs, tau))
    }

    /// See [`mulligan_core::targets::bin_centers`].
    pub fn bin_centers(&mut self, v_min: f64, v_max: f64, bins: u32) -> Result<Vec<f64>, HostError> {
        self.call("bin-centers", |b, s| b.mulligan_planner_targets().call_bin_centers(s, v_min, v_max, bins))
    }

    /// See [`mulligan_core::targets::categorical_projection`].
    pub fn categorical_projection(
        &mut self,
        t: &[f64],
        v_min: f64,
        v_max: f64,
        bins: u32,
        sigma: f64,
    ) -> Result<Vec<f64>, HostError> {
        self.call("categorical-projection", |b, s| {
            b.mulligan_planner_targets().call_categorical_projection(s, t, v_min, v_max, bins, sigma)
        })
    }

    /// See [`mulligan_core::targets::categorical_expectation`].
    pub fn categorical_expectation(
        &mut self,
        probs: &[f64],
        v_min: f64,
        v_max: f64,
        bins: u32,
    ) -> Result<Vec<f64>, HostError> {
        self.call("categorical-expectation", |b, s| {
            b.mulligan_planner_targets().call_categorical_expectation(s, probs, v_min, v_max, bins)
        })
    }

    /// See [`mulligan_core::targets::best_of_n`].
    pub fn best_of_n(&mut self, q: &[f64]) -> Result<u32, HostError> {
        self.call("best-of-n", |b, s| b.mulligan_planner_targets().call_best_of_n(s, q))
    }
}
