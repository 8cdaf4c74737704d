//! Whether a policy's failures cluster in the initial-state space: the numbers `campaign
//! diagnose` reports from many states evaluated several times each, all measured so that noise
//! alone does not look like clustering.
//!
//! - [`held_out_concentration`]: rank the states by their failures on one half of the draws,
//!   score the hardest quarter on the other half (and the other way round). A state that does
//!   not matter gives exactly the share of states taken; in-sample ranking would not.
//! - [`state_variance`]: the balanced one-way ANOVA of the outcomes by state, its F test and
//!   the intraclass correlation ICC(1), the share of the outcome variance the state explains.
//! - [`neighbour_means`] and [`auc`]: each state's failure rate predicted from its k nearest
//!   other states alone, and how well that prediction ranks the failures (the area under the
//!   ROC curve; 0.5 where neighbours say nothing).
//!
//! Checked in `core/tests/stats_oracle.rs` against scipy 1.16 (`f_oneway`, `mannwhitneyu`,
//! `cKDTree`) and a numpy implementation of the held-out share, fixtures from
//! `core/fixtures/gen_stats.py`.

use super::{check_samples, failure_concentration, special, sum_compensated, top_count};
use crate::error::{Error, Result};
use alloc::format;
use alloc::vec::Vec;

/// The held-out concentration of failures: see [`held_out_concentration`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct HeldOut {
    /// The mean of the two directions that have failures to score.
    pub share: f64,
    /// Ranked on the first half of each state's draws, scored on the second (`None`: the second
    /// half has no failures).
    pub first_ranks: Option<f64>,
    /// Ranked on the second half, scored on the first.
    pub second_ranks: Option<f64>,
    /// The share a state that does not matter gives: the fraction of states taken (⌈share·n⌉/n).
    pub expected: f64,
}

/// The share of held-out failures that fall in the hardest `share` of states.
///
/// `outcomes` holds `draws` consecutive values per state (a failure 1, a success 0, or any
/// failure weight ≥ 0). Each state's draws are split into halves (`draws / 2` and the rest);
/// the states are ranked by their failures in one half and the hardest `share` of them scored by
/// [`failure_concentration`] on the other half's failures (ties in rank: lower state index
/// first), both ways. Because ranking and scoring use separate draws, a policy whose failures do
/// not depend on the state gives [`HeldOut::expected`] in expectation; the in-sample share (rank
/// and score on the same draws) is biased upward by the noise it ranks on.
///
/// Errors: `draws < 2` (`draws`), fewer than 2 states or a length that is not a multiple of
/// `draws` (`outcomes`), a negative or non-finite value (`outcomes[i]`), `share` ∉ (0, 1]
/// (`share`), no failures in either half (`outcomes`).
pub fn held_out_concentration(outcomes: &[f64], draws: usize, share: f64) -> Result<HeldOut> {
    let states = check_grouped(outcomes, draws)?;
    if let Some(i) = outcomes.iter().position(|&x| x < 0.0) {
        return Err(Error::input(
            format!("outcomes[{i}]"),
            format!("must be ≥ 0 (a failure weight), got {}", outcomes[i]),
        ));
    }
    if !(share > 0.0 && share <= 1.0) {
        return Err(Error::input("share", format!("must be in (0, 1], got {share}")));
    }
    let half = draws / 2;
    let mut first = Vec::with_capacity(states);
    let mut second = Vec::with_capacity(states);
    for state in outcomes.chunks_exact(draws) {
        first.push(sum_compensated(state[..half].iter().copied()));
        second.push(sum_compensated(state[half..].iter().copied()));
    }
    let scored = |rank: &[f64], score: &[f64]| -> Result<Option<f64>> {
        if score.iter().all(|&f| f == 0.0) {
            return Ok(None);
        }
        failure_concentration(rank, score, share).map(Some)
    };
    let first_ranks = scored(&first, &second)?;
    let second_ranks = scored(&second, &first)?;
    let share_of = match (first_ranks, second_ranks) {
        (Some(a), Some(b)) => 0.5 * (a + b),
        (Some(a), None) | (None, Some(a)) => a,
        (None, None) => return Err(Error::input("outcomes", "holds no failures")),
    };
    Ok(HeldOut {
        share: share_of,
        first_ranks,
        second_ranks,
        expected: top_count(states, share) as f64 / states as f64,
    })
}

/// The balanced one-way ANOVA of outcomes by state: see [`state_variance`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct StateVariance {
    /// `MS_between / MS_within` (∞ when every state's draws agree and the states differ).
    pub f: f64,
    /// Between-state degrees of freedom, `states − 1`.
    pub df_between: f64,
    /// Within-state degrees of freedom, `states · (draws − 1)`.
    pub df_within: f64,
    /// The F test's p-value, `P(F ≥ f)` under "the state does not matter".
    pub p: f64,
    /// ICC(1), `(MS_b − MS_w) / (MS_b + (draws − 1) MS_w)`: the share of the outcome variance
    /// between states (an unbiased-in-components estimate, so it can fall below 0 by noise, to
    /// `−1 / (draws − 1)`).
    pub icc: f64,
}

/// How much of the outcome variance the state explains: the balanced one-way ANOVA of
/// `outcomes` (`draws` consecutive values per state), as scipy's `f_oneway` over the states'
/// groups, with ICC(1) from its mean squares (Shrout & Fleiss 1979, `(F − 1) / (F + draws − 1)`).
///
/// Errors: `draws < 2` (`draws`), fewer than 2 states or a length that is not a multiple of
/// `draws` (`outcomes`), a non-finite value (`outcomes[i]`), outcomes all equal (`outcomes`:
/// there is no variance to explain).
pub fn state_variance(outcomes: &[f64], draws: usize) -> Result<StateVariance> {
    let states = check_grouped(outcomes, draws)?;
    let n = draws as f64;
    let grand = sum_compensated(outcomes.iter().copied()) / outcomes.len() as f64;
    let mut between = Vec::with_capacity(states);
    let mut within = Vec::with_capacity(outcomes.len());
    for state in outcomes.chunks_exact(draws) {
        let mean = sum_compensated(state.iter().copied()) / n;
        between.push(n * (mean - grand) * (mean - grand));
        within.extend(state.iter().map(|&x| (x - mean) * (x - mean)));
    }
    let (df_between, df_within) = ((states - 1) as f64, (states * (draws - 1)) as f64);
    let ms_between = sum_compensated(between.into_iter()) / df_between;
    let ms_within = sum_compensated(within.into_iter()) / df_within;
    if ms_between == 0.0 && ms_within == 0.0 {
        return Err(Error::input("outcomes", "are all equal: there is no variance to explain"));
    }
    let icc = (ms_between - ms_within) / (ms_between + (n - 1.0) * ms_within);
    if ms_within == 0.0 {
        return Ok(StateVariance { f: f64::INFINITY, df_between, df_within, p: 0.0, icc });
    }
    let f = ms_between / ms_within;
    // P(F ≥ f) = I_x(df_w / 2, df_b / 2), x = df_w / (df_w + df_b · f).
    let x = df_within / (df_within + df_between * f);
    let (p, _) = special::beta_inc(0.5 * df_within, 0.5 * df_between, x);
    Ok(StateVariance { f, df_between, df_within, p, icc })
}

/// For each of the `values.len()` points (`dim` coordinates each, consecutive in `points`), the
/// mean of `values` over its `k` nearest other points (Euclidean distance; equal distances: lower
/// index first). The point's own value never enters its mean, so the result predicts a state
/// from its neighbours alone. Brute force, `O(n² · dim)`: meant for the few thousand states of a
/// diagnosis.
///
/// Errors: `dim = 0` (`dim`), a `points` length that is not `dim · values.len()` (`points`), a
/// non-finite coordinate (`points[i]`) or value (`values[i]`), `k` ∉ 1..n (`k`).
pub fn neighbour_means(points: &[f64], dim: usize, values: &[f64], k: usize) -> Result<Vec<f64>> {
    if dim == 0 {
        return Err(Error::input("dim", "must be at least 1"));
    }
    let n = values.len();
    if points.len() != n * dim {
        return Err(Error::input(
            "points",
            format!("has {} coordinates, {n} values of dimension {dim} need {}", points.len(), n * dim),
        ));
    }
    check_samples("points", points, 0)?;
    check_samples("values", values, 0)?;
    if k == 0 || k >= n {
        return Err(Error::input("k", format!("must be in 1..{n} (the other points), got {k}")));
    }
    let mut means = Vec::with_capacity(n);
    let mut near: Vec<(f64, usize)> = Vec::with_capacity(n - 1);
    for (i, p) in points.chunks_exact(dim).enumerate() {
        near.clear();
        near.extend(points.chunks_exact(dim).enumerate().filter(|&(j, _)| j != i).map(|(j, q)| {
            let d2: f64 = p.iter().zip(q).map(|(a, b)| (a - b) * (a - b)).sum();
            (d2, j)
        }));
        let order = |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
        near.select_nth_unstable_by(k - 1, order);
        means.push(sum_compensated(near[..k].iter().map(|&(_, j)| values[j])) / k as f64);
    }
    Ok(means)
}

/// The area under the ROC curve of `scores` for the `positive` cases: the probability that a
/// positive case scores above a negative one, ties counting one half (the Mann–Whitney
/// `U / (n₊ n₋)`, midranks for ties, as scipy's `mannwhitneyu(positives, negatives)`).
///
/// Errors: a length mismatch (`positive`), a non-finite score (`scores[i]`), no positive or no
/// negative case (`positive`).
pub fn auc(scores: &[f64], positive: &[bool]) -> Result<f64> {
    if positive.len() != scores.len() {
        return Err(Error::input(
            "positive",
            format!("has {} entries but scores has {}", positive.len(), scores.len()),
        ));
    }
    check_samples("scores", scores, 0)?;
    let pos = positive.iter().filter(|&&p| p).count();
    let neg = scores.len() - pos;
    if pos == 0 || neg == 0 {
        return Err(Error::input("positive", format!("needs positive and negative cases, got {pos} and {neg}")));
    }
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    // Twice the positives' rank sum, midranks for ties (integers throughout, so exact).
    let mut rank_sum2: u128 = 0;
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && scores[order[j + 1]] == scores[order[i]] {
            j += 1;
        }
        // Ranks i + 1 ..= j + 1; their mean doubled is i + j + 2.
        let in_tie = order[i..=j].iter().filter(|&&o| positive[o]).count() as u128;
        rank_sum2 += in_tie * (i + j + 2) as u128;
        i = j + 1;
    }
    let (p, q) = (pos as u128, neg as u128);
    let u2 = rank_sum2 - p * (p + 1);
    Ok(u2 as f64 / (2 * p * q) as f64)
}

/// Checks `outcomes` holds `draws ≥ 2` finite values for each of at least two states; returns
/// the number of states.
fn check_grouped(outcomes: &[f64], draws: usize) -> Result<usize> {
    if draws < 2 {
        return Err(Error::input("draws", format!("must be at least 2 (halves to rank and score), got {draws}")));
    }
    if !outcomes.len().is_multiple_of(draws) || outcomes.len() < 2 * draws {
        return Err(Error::input(
            "outcomes",
            format!("has {} values: needs {draws} per state and at least 2 states", outcomes.len()),
        ));
    }
    check_samples("outcomes", outcomes, 0)?;
    Ok(outcomes.len() / draws)
}
