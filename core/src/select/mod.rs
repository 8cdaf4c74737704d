//! Alg. 2 SELECTINITIALSTATES, the Analyze step: which initial states the next round collects.
//!
//! Two steps, exactly as the paper's Alg. 2 and the planner contract state them:
//!
//! 1. **Failure promotion.** Up to `promotion_cap` (m_f) failures of the round's evaluation are
//!    retried at their exact initial states, the earliest failed stage first (stage 0 is the
//!    earliest; a failure without a stage counts as the latest), ties in evaluation order.
//! 2. **Coverage fill.** The rest of the budget M is farthest-point selection over the candidates
//!    standing for S_0 — exactly the points [`sobol`](crate::sobol::sobol)`(space, seed, 0, C)` —
//!    each pick the candidate with the largest normalized distance to the collected states ∪ the
//!    picks so far, ties to the lowest candidate index.
//!
//! Guardrails: duplicates of one failure state are promoted once; promotion never exceeds m_f
//! (nor the budget); the rest of the budget is always coverage fill; a candidate is never picked
//! twice. With `hardness_bias > 0` the fill maximises `distance × (1 + bias · h(x))`, where `h` is
//! the kernel-smoothed failure rate of `history` at `x` (see [`hardness`]); `0` is the paper's
//! plain fill.
//!
//! A counterfactual demonstration ([`replace_with_counterfactual`]) takes the place of the last
//! coverage-fill pick still to be run, so the round's budget stays M.
//!
//! ```
//! use mulligan_core::select::{select_initial_states, Outcome, PickReason, SelectConfig};
//! use mulligan_core::space::{Dimension, ResetSpace};
//!
//! let space = ResetSpace::new(vec![
//!     Dimension::linear("nut_x", "m", -0.115, 0.115),
//!     Dimension::linear("nut_y", "m", -0.255, 0.255),
//!     Dimension::periodic("nut_yaw", "rad", 0.0, std::f64::consts::TAU),
//! ])?;
//! let collected = mulligan_core::sobol::sobol(&space, 1, 0, 20)?; // the round-0 demos
//! let evaluation = vec![
//!     Outcome { state: vec![0.1, 0.2, 1.0], success: false, failed_stage: Some(1) },
//!     Outcome { state: vec![-0.1, 0.0, 3.0], success: true, failed_stage: None },
//!     Outcome { state: vec![0.0, -0.2, 5.0], success: false, failed_stage: Some(0) },
//! ];
//! let config = SelectConfig { budget: 10, promotion_cap: 4, candidates: 4096, seed: 7, ..Default::default() };
//! let plan = select_initial_states(&space, &collected, &evaluation, &[], &config)?;
//! assert_eq!(plan.len(), 10);
//! // The grasp failure (stage 0) is retried first, then the insertion failure (stage 1).
//! assert_eq!(plan[0].evaluation_index, Some(2));
//! assert_eq!(plan[1].evaluation_index, Some(0));
//! assert!(plan[2..].iter().all(|p| p.reason == PickReason::CoverageFill));
//! # Ok::<(), mulligan_core::Error>(())
//! ```

mod fill;
pub mod hardness;
mod index;

use alloc::collections::BTreeSet;
use alloc::format;
use alloc::vec::Vec;

use crate::error::{Error, Result};
use crate::space::ResetSpace;

pub use index::IndexStrategy;

/// The most candidates one selection may use: 2^24.
pub const MAX_CANDIDATES: u32 = 1 << 24;

/// The most candidate values (candidates × dimensions) one selection may hold: 2^26.
pub const MAX_CANDIDATE_VALUES: u64 = 1 << 26;

/// The most fill work (coverage-fill picks × candidates: the fill updates every candidate's
/// distance once per pick) one selection may ask for: 2^32 (the paper's M = 100 over C = 10^6
/// is 10^8).
/// Beyond it a request would run for minutes natively and out of fuel in the component (see
/// [`crate::sobol::MAX_VALUES`] for the policy).
pub const MAX_FILL_WORK: u64 = 1 << 32;

/// The most states in each of `collected`, `evaluation` and `history`: 2^20.
pub const MAX_STATES: usize = 1 << 20;

/// One evaluation (or history) episode: where it started and how it ended.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Outcome {
    /// The initial state, in physical units.
    pub state: Vec<f64>,
    /// Whether the task was completed.
    pub success: bool,
    /// For a failure, the stage it failed at (0 = earliest); `None` for successes, or for a
    /// failure whose stage is unknown.
    pub failed_stage: Option<u32>,
}

/// Settings of one selection. With feature `serde`, `budget`, `promotion_cap`, `candidates` and
/// `seed` are required (a missing seed must not silently become 0), the hardness settings default
/// to the paper's plain fill, and an unknown key (`bugdet`) is an error, as in the Python host.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct SelectConfig {
    /// M: how many initial states to return.
    pub budget: u32,
    /// m_f: the most evaluation failures to promote (≤ budget).
    pub promotion_cap: u32,
    /// C: how many scrambled-Sobol candidates stand for S_0 (≥ budget, ≤ [`MAX_CANDIDATES`]).
    pub candidates: u32,
    /// The Sobol seed of the candidate set (one per round: see [`crate::sobol::derive_seed`]).
    pub seed: u32,
    /// 0 for the paper's plain fill; > 0 weights candidates toward failures in `history`.
    #[cfg_attr(feature = "serde", serde(default))]
    pub hardness_bias: f64,
    /// Kernel bandwidth of the hardness estimate, in normalized units (default 0.2).
    #[cfg_attr(feature = "serde", serde(default = "default_bandwidth"))]
    pub hardness_bandwidth: f64,
}

#[cfg(feature = "serde")]
fn default_bandwidth() -> f64 {
    SelectConfig::default().hardness_bandwidth
}

impl Default for SelectConfig {
    /// The paper's simulation setting: M = 100, with m_f = 50, C = 2^16, plain fill.
    fn default() -> Self {
        Self {
            budget: 100,
            promotion_cap: 50,
            candidates: 1 << 16,
            seed: 0,
            hardness_bias: 0.0,
            hardness_bandwidth: 0.2,
        }
    }
}

/// Why a state is in the plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum PickReason {
    /// Retrying an evaluation failure at its exact initial state.
    PromotedFailure,
    /// The candidate farthest from everything collected and picked so far.
    CoverageFill,
    /// A counterfactual demonstration from the initial state of an earlier pick.
    Counterfactual,
}

impl PickReason {
    /// Stable name: `promoted-failure`, `coverage-fill` or `counterfactual`.
    pub fn as_str(self) -> &'static str {
        match self {
            PickReason::PromotedFailure => "promoted-failure",
            PickReason::CoverageFill => "coverage-fill",
            PickReason::Counterfactual => "counterfactual",
        }
    }

    /// The reason named `name` (as [`PickReason::as_str`] spells it).
    pub fn parse(name: &str) -> Option<Self> {
        [PickReason::PromotedFailure, PickReason::CoverageFill, PickReason::Counterfactual]
            .into_iter()
            .find(|r| r.as_str() == name)
    }
}

/// One initial state of a plan.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Pick {
    /// The initial state, in physical units.
    pub state: Vec<f64>,
    /// Why it was chosen.
    pub reason: PickReason,
    /// For a promoted failure (and its counterfactual): the index in `evaluation`.
    pub evaluation_index: Option<u32>,
    /// For a coverage fill: the candidate's index in the Sobol candidate sequence.
    pub candidate_index: Option<u32>,
}

/// Alg. 2 with the default spatial index. See the [module docs](self).
pub fn select_initial_states<S: AsRef<[f64]>>(
    space: &ResetSpace,
    collected: &[S],
    evaluation: &[Outcome],
    history: &[Outcome],
    config: &SelectConfig,
) -> Result<Vec<Pick>> {
    select_initial_states_using(IndexStrategy::Auto, space, collected, evaluation, history, config)
}

/// Alg. 2 with a chosen spatial index. Every strategy gives the same picks, bit for bit (the
/// index only prunes; distances are always computed by one function); this exists to test that
/// and to benchmark them.
pub fn select_initial_states_using<S: AsRef<[f64]>>(
    strategy: IndexStrategy,
    space: &ResetSpace,
    collected: &[S],
    evaluation: &[Outcome],
    history: &[Outcome],
    config: &SelectConfig,
) -> Result<Vec<Pick>> {
    check_config(config)?;
    let d = space.len();
    if config.candidates as u64 * d as u64 > MAX_CANDIDATE_VALUES {
        return Err(Error::input(
            "config.candidates",
            format!(
                "{} candidates × {d} dimensions exceeds the limit of {MAX_CANDIDATE_VALUES} values",
                config.candidates
            ),
        ));
    }
    for (name, n) in [("collected", collected.len()), ("evaluation", evaluation.len()), ("history", history.len())] {
        if n > MAX_STATES {
            return Err(Error::input(name, format!("{n} states exceed the limit of {MAX_STATES}")));
        }
    }
    let mut fixed = Vec::with_capacity((collected.len() + config.promotion_cap as usize) * d);
    for (i, s) in collected.iter().enumerate() {
        space.to_unit_into(s.as_ref(), &format!("collected[{i}]"), &mut fixed)?;
    }
    check_outcomes(space, evaluation, "evaluation")?;
    check_outcomes(space, history, "history")?;

    let mut plan = promote_failures(evaluation, config.promotion_cap.min(config.budget));
    for p in &plan {
        space.to_unit_into(&p.state, "evaluation", &mut fixed)?;
    }
    let fill = config.budget as usize - plan.len();
    if fill as u64 * u64::from(config.candidates) > MAX_FILL_WORK {
        return Err(Error::input(
            "config.budget",
            format!(
                "{fill} coverage-fill picks over {} candidates exceed the limit of {MAX_FILL_WORK} on picks × candidates",
                config.candidates
            ),
        ));
    }
    let weights = hardness::Weights::new(space, history, config.hardness_bias, config.hardness_bandwidth)?;
    let picks = fill::farthest_points(space, &fixed, config.candidates, config.seed, fill, &weights, strategy);
    plan.extend(picks.into_iter().map(|(candidate, unit)| Pick {
        state: space.from_unit(&unit),
        reason: PickReason::CoverageFill,
        evaluation_index: None,
        candidate_index: Some(candidate),
    }));
    Ok(plan)
}

fn check_config(c: &SelectConfig) -> Result<()> {
    if c.budget == 0 {
        return Err(Error::input("config.budget", "must be at least 1"));
    }
    if c.promotion_cap > c.budget {
        return Err(Error::input(
            "config.promotion_cap",
            format!("{} exceeds the budget of {}", c.promotion_cap, c.budget),
        ));
    }
    if c.candidates < c.budget {
        return Err(Error::input(
            "config.candidates",
            format!("{} candidates cannot fill a budget of {} distinct states", c.candidates, c.budget),
        ));
    }
    if c.candidates > MAX_CANDIDATES {
        return Err(Error::input(
            "config.candidates",
            format!("{} exceeds the maximum of {MAX_CANDIDATES}", c.candidates),
        ));
    }

    if !(c.hardness_bias.is_finite() && c.hardness_bias >= 0.0) {
        return Err(Error::input("config.hardness_bias", format!("must be finite and ≥ 0, got {}", c.hardness_bias)));
    }
    if !(c.hardness_bandwidth.is_finite() && c.hardness_bandwidth > 0.0) {
        return Err(Error::input(
            "config.hardness_bandwidth",
            format!("must be finite and > 0, got {}", c.hardness_bandwidth),
        ));
    }
    Ok(())
}

fn check_outcomes(space: &ResetSpace, outcomes: &[Outcome], name: &str) -> Result<()> {
    for (i, o) in outcomes.iter().enumerate() {
        space.check_state(&o.state, &format!("{name}[{i}].state"))?;
        if o.success && o.failed_stage.is_some() {
            return Err(Error::input(format!("{name}[{i}].failed_stage"), "a success has no failed stage"));
        }
    }
    Ok(())
}

/// Step 1: the evaluation failures to retry, earliest stage first, ties in evaluation order,
/// each distinct state once, at most `cap`.
fn promote_failures(evaluation: &[Outcome], cap: u32) -> Vec<Pick> {
    let mut failures: Vec<(u32, usize)> = evaluation
        .iter()
        .enumerate()
        .filter(|(_, o)| !o.success)
        .map(|(i, o)| (o.failed_stage.unwrap_or(u32::MAX), i))
        .collect();
    failures.sort_unstable(); // (stage, index): stage order, then evaluation order
    let mut plan: Vec<Pick> = Vec::new();
    // The states already promoted, by their bits: O(log n) per failure, so 10^5 failures take
    // milliseconds rather than the minutes a pairwise scan took.
    let mut seen: BTreeSet<Vec<u64>> = BTreeSet::new();
    for (_, i) in failures {
        if plan.len() == cap as usize {
            break;
        }
        let state = &evaluation[i].state;
        if !seen.insert(state_key(state)) {
            continue;
        }
        plan.push(Pick {
            state: state.clone(),
            reason: PickReason::PromotedFailure,
            evaluation_index: Some(i as u32),
            candidate_index: None,
        });
    }
    plan
}

/// A state's identity for exact deduplication: its values' bits, with `-0.0` as `0.0` (the two
/// compare equal; states are finite, checked before).
fn state_key(state: &[f64]) -> Vec<u64> {
    state.iter().map(|&v| if v == 0.0 { 0 } else { v.to_bits() }).collect()
}

/// Records a counterfactual demonstration from the initial state of `plan[at]`: the CF pick is
/// inserted right after `at` (the operator resets to the same state and demonstrates the whole
/// task), and the last coverage-fill pick after `at` — one not yet run — is dropped, so the plan
/// keeps its length. Fails if no coverage-fill pick remains after `at`.
pub fn replace_with_counterfactual(plan: &[Pick], at: u32) -> Result<Vec<Pick>> {
    let at = at as usize;
    let Some(source) = plan.get(at) else {
        return Err(Error::input("at", format!("{at} is past the end of a plan of {} picks", plan.len())));
    };
    if source.reason == PickReason::Counterfactual {
        return Err(Error::input("at", format!("pick {at} is already a counterfactual demonstration")));
    }
    let Some(last_fill) = plan.iter().rposition(|p| p.reason == PickReason::CoverageFill).filter(|&j| j > at) else {
        return Err(Error::input(
            "at",
            format!("no coverage-fill pick after pick {at} is left to give up for a counterfactual"),
        ));
    };
    let mut out = Vec::with_capacity(plan.len());
    for (j, p) in plan.iter().enumerate() {
        if j == last_fill {
            continue;
        }
        out.push(p.clone());
        if j == at {
            out.push(Pick {
                state: p.state.clone(),
                reason: PickReason::Counterfactual,
                evaluation_index: p.evaluation_index,
                candidate_index: p.candidate_index,
            });
        }
    }
    Ok(out)
}
