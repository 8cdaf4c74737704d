//! The planner component: `mulligan-core` behind the `mulligan:planner/planner` world. A thin
//! wrapper that converts WIT types to core types and back; every rejection crosses the boundary
//! as the WIT `error` variant, naming the field. Built for `wasm32-unknown-unknown` with
//! `wasm-component-ld`, it imports nothing (`cargo xtask build-components`).

use exports::mulligan::planner::{sampling, selection, statistics, targets, types as wit};
use mulligan_core::{select, sobol, space, stats, targets as core_targets};

wit_bindgen::generate!({ path: "../../wit/planner", world: "planner" });

/// The exported implementation.
struct Planner;

export!(Planner);

type Res<T> = Result<T, wit::Error>;

fn error(e: mulligan_core::Error) -> wit::Error {
    match e {
        mulligan_core::Error::InvalidSpace { field, reason } => {
            wit::Error::InvalidSpace(wit::Problem { field, reason })
        }
        mulligan_core::Error::InvalidInput { field, reason } => {
            wit::Error::InvalidInput(wit::Problem { field, reason })
        }
    }
}

fn reset_space(s: wit::ResetSpace) -> Res<space::ResetSpace> {
    space::ResetSpace::new(
        s.dimensions
            .into_iter()
            .map(|d| space::Dimension { name: d.name, unit: d.unit, low: d.low, high: d.high, periodic: d.periodic })
            .collect(),
    )
    .map_err(error)
}

fn outcome(o: wit::Outcome) -> select::Outcome {
    select::Outcome { state: o.state, success: o.success, failed_stage: o.failed_stage }
}

fn reason(r: select::PickReason) -> selection::Reason {
    match r {
        select::PickReason::PromotedFailure => selection::Reason::PromotedFailure,
        select::PickReason::CoverageFill => selection::Reason::CoverageFill,
        select::PickReason::Counterfactual => selection::Reason::Counterfactual,
    }
}

fn pick_to_wit(p: select::Pick) -> selection::Pick {
    selection::Pick {
        state: p.state,
        reason: reason(p.reason),
        evaluation_index: p.evaluation_index,
        candidate_index: p.candidate_index,
    }
}

fn pick_from_wit(p: selection::Pick) -> select::Pick {
    select::Pick {
        state: p.state,
        reason: match p.reason {
            selection::Reason::PromotedFailure => select::PickReason::PromotedFailure,
            selection::Reason::CoverageFill => select::PickReason::CoverageFill,
            selection::Reason::Counterfactual => select::PickReason::Counterfactual,
        },
        evaluation_index: p.evaluation_index,
        candidate_index: p.candidate_index,
    }
}

fn interval(i: stats::Interval) -> wit::Interval {
    wit::Interval { low: i.low, high: i.high }
}

fn estimate(e: stats::Estimate) -> wit::Estimate {
    wit::Estimate { value: e.value, low: e.low, high: e.high }
}

impl sampling::Guest for Planner {
    fn sobol(space: wit::ResetSpace, seed: u32, skip: u32, count: u32) -> Res<Vec<Vec<f64>>> {
        sobol::sobol(&reset_space(space)?, seed, skip, count).map_err(error)
    }

    fn derive_seed(campaign_seed: u64, purpose: sampling::Purpose, round: u32) -> Res<u32> {
        let purpose = match purpose {
            sampling::Purpose::BaseDemos => sobol::Purpose::BaseDemos,
            sampling::Purpose::Evaluation => sobol::Purpose::Evaluation,
            sampling::Purpose::Candidates => sobol::Purpose::Candidates,
            sampling::Purpose::Uniform => sobol::Purpose::Uniform,
        };
        sobol::derive_seed(campaign_seed, purpose, round).map_err(error)
    }
}

impl selection::Guest for Planner {
    fn select_initial_states(
        space: wit::ResetSpace,
        collected: Vec<Vec<f64>>,
        evaluation: Vec<wit::Outcome>,
        history: Vec<wit::Outcome>,
        config: selection::Config,
    ) -> Res<Vec<selection::Pick>> {
        let space = reset_space(space)?;
        let evaluation: Vec<select::Outcome> = evaluation.into_iter().map(outcome).collect();
        let history: Vec<select::Outcome> = history.into_iter().map(outcome).collect();
        let config = select::SelectConfig {
            budget: config.budget,
            promotion_cap: config.promotion_cap,
            candidates: config.candidates,
            seed: config.seed,
            hardness_bias: config.hardness_bias,
            hardness_bandwidth: config.hardness_bandwidth,
        };
        let plan = select::select_initial_states(&space, &collected, &evaluation, &history, &config).map_err(error)?;
        Ok(plan.into_iter().map(pick_to_wit).collect())
    }

    fn replace_with_counterfactual(plan: Vec<selection::Pick>, at: u32) -> Res<Vec<selection::Pick>> {
        let plan: Vec<select::Pick> = plan.into_iter().map(pick_from_wit).collect();
        let out = select::replace_with_counterfactual(&plan, at).map_err(error)?;
        Ok(out.into_iter().map(pick_to_wit).collect())
    }
}

impl statistics::Guest for Planner {
    fn wilson(successes: u64, trials: u64, z: f64) -> Res<wit::Interval> {
        stats::wilson(successes, trials, z).map(interval).map_err(error)
    }
    fn clopper_pearson(successes: u64, trials: u64, confidence: f64) -> Res<wit::Interval> {
        stats::clopper_pearson(successes, trials, confidence).map(interval).map_err(error)
    }
    fn student_t_mean(samples: Vec<f64>, confidence: f64) -> Res<wit::Estimate> {
        stats::student_t_mean(&samples, confidence).map(estimate).map_err(error)
    }
    fn welch_difference(a: Vec<f64>, b: Vec<f64>, confidence: f64) -> Res<wit::Estimate> {
        stats::welch_difference(&a, &b, confidence).map(estimate).map_err(error)
    }
    fn mcnemar_exact(a_only: u64, b_only: u64) -> Res<f64> {
        stats::mcnemar_exact(a_only, b_only).map_err(error)
    }
    fn sign_test(successes: u64, trials: u64) -> Res<f64> {
        stats::sign_test(successes, trials).map_err(error)
    }
    fn fisher_exact(a: u64, b: u64, c: u64, d: u64) -> Res<f64> {
        stats::fisher_exact(a, b, c, d).map_err(error)
    }
    fn bootstrap_se(samples: Vec<f64>, resamples: u32, seed: u64) -> Res<f64> {
        stats::bootstrap_se(&samples, resamples, seed).map_err(error)
    }
    fn failure_concentration(hardness: Vec<f64>, failures: Vec<f64>, share: f64) -> Res<f64> {
        stats::failure_concentration(&hardness, &failures, share).map_err(error)
    }
}

impl targets::Guest for Planner {
    fn chunk_rewards(rewards: Vec<f64>, gamma: f64, h: u32, terminated: bool) -> Res<targets::Chunked> {
        let c = core_targets::chunk_rewards(&rewards, gamma, h, terminated).map_err(error)?;
        Ok(targets::Chunked { sums: c.sums, discounts: c.discounts })
    }
    fn lambda_returns(rewards: Vec<f64>, discounts: Vec<f64>, values: Vec<f64>, lambda: f64) -> Res<Vec<f64>> {
        core_targets::lambda_returns(&rewards, &discounts, &values, lambda).map_err(error)
    }
    fn n_step_returns(rewards: Vec<f64>, discounts: Vec<f64>, values: Vec<f64>, n: u32) -> Res<Vec<f64>> {
        core_targets::n_step_returns(&rewards, &discounts, &values, n).map_err(error)
    }
    fn lambda_schedule(step: u64, schedule: targets::Schedule) -> Res<f64> {
        let schedule = match schedule {
            targets::Schedule::Linear(p) => {
                core_targets::LambdaSchedule::Linear { start: p.start, anneal_steps: p.anneal_steps }
            }
            targets::Schedule::Cosine(p) => {
                core_targets::LambdaSchedule::Cosine { start: p.start, anneal_steps: p.anneal_steps }
            }
        };
        core_targets::lambda_schedule(step, &schedule).map_err(error)
    }
    fn expectile_weights(diffs: Vec<f64>, tau: f64) -> Res<Vec<f64>> {
        core_targets::expectile_weights(&diffs, tau).map_err(error)
    }
    fn expectile_loss(diffs: Vec<f64>, tau: f64) -> Res<f64> {
        core_targets::expectile_loss(&diffs, tau).map_err(error)
    }
    fn bin_centers(v_min: f64, v_max: f64, bins: u32) -> Res<Vec<f64>> {
        core_targets::bin_centers(v_min, v_max, bins).map_err(error)
    }
    fn categorical_projection(t: Vec<f64>, v_min: f64, v_max: f64, bins: u32, sigma: f64) -> Res<Vec<f64>> {
        core_targets::categorical_projection(&t, v_min, v_max, bins, sigma).map_err(error)
    }
    fn categorical_expectation(probs: Vec<f64>, v_min: f64, v_max: f64, bins: u32) -> Res<Vec<f64>> {
        core_targets::categorical_expectation(&probs, v_min, v_max, bins).map_err(error)
    }
    fn best_of_n(q: Vec<f64>) -> Res<u32> {
        core_targets::best_of_n(&q).map_err(error)
    }
}
