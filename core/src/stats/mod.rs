//! Confidence intervals, exact tests and failure-concentration summaries for the evaluation
//! protocol: binomial intervals for success rates (Wilson, Clopper–Pearson), Student-t and
//! Welch intervals for means and differences of means, exact McNemar / sign / Fisher tests for
//! paired and unpaired policy comparisons, a seeded bootstrap standard error, the share of
//! failures that falls in the hardest initial states, a seed study's endpoint tests and
//! power ([`paired_t`], [`sign_flip_test`], [`paired_t_power`], [`detectable_effect`],
//! [`seeds_needed`]), and whether failures cluster by state, out of sample
//! ([`held_out_concentration`], [`state_variance`], [`neighbour_means`], [`auc`]).
//!
//! Every function validates its inputs and returns [`Error::InvalidInput`] naming the offending
//! field (`successes`, `samples[3]`, `confidence`, …) instead of panicking. Counts are `u64`
//! and are handled in log space up to [`MAX_COUNT`] (2^40 ≈ 1.1·10^12), so 10^9 trials are
//! routine. Results are deterministic and identical on every target (the bootstrap draws from
//! [`SplitMix64`]; everything else is plain IEEE arithmetic and `libm`).
//!
//! Accuracy is checked in `core/tests/stats_oracle.rs` against scipy 1.16 / statsmodels 0.14
//! and, because those lose accuracy at large counts (Boost's binomial CDF is 2.2e-8 off at
//! n = 10^9, `fisher_exact` 3.6e-7 at a total of 4·10^9), against 60-digit references of the
//! same definitions (fixtures from `core/fixtures/gen_stats.py`). The figures in the function
//! docs are the measured worst cases over those fixtures.

mod cluster;
mod special;
mod study;

pub use cluster::{HeldOut, StateVariance, auc, held_out_concentration, neighbour_means, state_variance};

pub use study::{
    MAX_SEEDS, PairedT, SIGN_FLIP_EXACT_MAX, SignFlip, detectable_effect, paired_t, paired_t_power, seeds_needed,
    sign_flip_test,
};

use crate::error::{Error, Result};
use crate::rng::SplitMix64;
use alloc::format;
use alloc::vec::Vec;
use libm::{ceil, log, sqrt};

/// The largest count (trials, table total, `a_only + b_only`) the exact tests and binomial
/// intervals accept: 2^40 ≈ 1.1·10^12. Their cost grows like √count near the centre of the
/// distribution (continued fractions and tail sums over a few standard deviations): ~3 ms at
/// 10^9 and up to ~70 ms at the cap in a release build; tails take microseconds.
pub const MAX_COUNT: u64 = 1 << 40;

/// A two-sided confidence interval `[low, high]`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Interval {
    /// Lower bound.
    pub low: f64,
    /// Upper bound.
    pub high: f64,
}

/// A point estimate with a two-sided confidence interval `[low, high]`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Estimate {
    /// The point estimate.
    pub value: f64,
    /// Lower bound of the interval.
    pub low: f64,
    /// Upper bound of the interval.
    pub high: f64,
}

// ---------------------------------------------------------------------------------------------
// Validation helpers
// ---------------------------------------------------------------------------------------------

fn check_confidence(confidence: f64) -> Result<()> {
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(Error::input("confidence", format!("must be strictly between 0 and 1, got {confidence}")));
    }
    Ok(())
}

fn check_binomial(successes: u64, trials: u64) -> Result<()> {
    if trials == 0 {
        return Err(Error::input("trials", "must be at least 1"));
    }
    if trials > MAX_COUNT {
        return Err(Error::input("trials", format!("{trials} exceeds the supported maximum {MAX_COUNT}")));
    }
    if successes > trials {
        return Err(Error::input("successes", format!("{successes} exceeds trials ({trials})")));
    }
    Ok(())
}

fn check_samples(name: &str, samples: &[f64], min_len: usize) -> Result<()> {
    if samples.len() < min_len {
        return Err(Error::input(name, format!("needs at least {min_len} values, got {}", samples.len())));
    }
    for (i, x) in samples.iter().enumerate() {
        if !x.is_finite() {
            return Err(Error::input(format!("{name}[{i}]"), format!("must be finite, got {x}")));
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Summation and moments
// ---------------------------------------------------------------------------------------------

/// Neumaier-compensated sum.
fn sum_compensated(values: impl Iterator<Item = f64>) -> f64 {
    let mut s = 0.0f64;
    let mut c = 0.0f64;
    for x in values {
        let t = s + x;
        if s.abs() >= x.abs() {
            c += (s - t) + x;
        } else {
            c += (x - t) + s;
        }
        s = t;
    }
    s + c
}

/// `2^e` for `e` in the normal exponent range.
fn pow2(e: i32) -> f64 {
    f64::from_bits(((e + 1023) as u64) << 52)
}

/// A power of two `s` such that `x · s` for `|x| ≤ max_abs` has squares safely inside the `f64`
/// range; 1 when no scaling is needed (so ordinary data is used bit for bit).
fn safe_scale(max_abs: f64) -> f64 {
    if max_abs > 1e150 || (max_abs < 1e-150 && max_abs > 0.0) {
        let e = ((max_abs.to_bits() >> 52) & 0x7ff) as i32 - 1023;
        pow2((-e).clamp(-1022, 1023))
    } else {
        1.0
    }
}

/// Mean and sample standard deviation (ddof = 1) of finite `xs` (`len ≥ 2`): compensated mean,
/// corrected two-pass variance, power-of-two rescaling so values near the `f64` limits neither
/// overflow nor lose precision. Exactly `(x, 0)` when all values are equal.
fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let Some(&first) = xs.first() else {
        return (f64::NAN, f64::NAN);
    };
    if xs.iter().all(|&x| x == first) {
        return (first, 0.0);
    }
    let max_abs = xs.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let s = safe_scale(max_abs);
    let n = xs.len() as f64;
    let mean = sum_compensated(xs.iter().map(|&x| x * s)) / n;
    let dev = sum_compensated(xs.iter().map(|&x| x * s - mean));
    let ss = sum_compensated(xs.iter().map(|&x| {
        let d = x * s - mean;
        d * d
    }));
    let var = ((ss - dev * dev / n) / (n - 1.0)).max(0.0);
    (mean / s, sqrt(var) / s)
}

// ---------------------------------------------------------------------------------------------
// Binomial intervals
// ---------------------------------------------------------------------------------------------

/// Wilson score interval for a binomial proportion `successes / trials` with normal critical
/// value `z` (e.g. 1.959963984540054 for 95%).
///
/// Computed without cancellation: the upper bound as center + half-width (or, above ½, as one
/// minus the mirrored lower bound), the lower bound from the product of the two roots
/// `k² / (n (n + z²))`, so `low = 0` exactly at `k = 0` and `high = 1` exactly at `k = n`.
/// Agrees with statsmodels `proportion_confint(method="wilson")` to 3e-17 absolute, which near 0
/// is statsmodels' own cancellation in `center − half` (ours is the more accurate there). Any
/// finite `z > 0` works: as `z → 0` the interval shrinks to `k/n`, as `z → ∞` it grows to
/// `[0, 1]`.
///
/// Errors: `trials` = 0 or above [`MAX_COUNT`], `successes > trials`, `z` not finite and > 0.
pub fn wilson(successes: u64, trials: u64, z: f64) -> Result<Interval> {
    check_binomial(successes, trials)?;
    if !(z.is_finite() && z > 0.0) {
        return Err(Error::input("z", format!("must be finite and > 0, got {z}")));
    }
    let n = trials as f64;
    let k = successes as f64;
    let f = (trials - successes) as f64;
    let high = if successes <= trials - successes {
        wilson_upper(k, n, z)
    } else if successes == trials {
        1.0
    } else {
        // Mirror: high = 1 − (lower bound for the failures) = 1 − product(f) / upper(f).
        1.0 - wilson_root_product(f, n, z) / wilson_upper(f, n, z)
    };
    let high = high.clamp(0.0, 1.0);
    let low = if successes == 0 { 0.0 } else { (wilson_root_product(k, n, z) / high).clamp(0.0, high) };
    Ok(Interval { low, high })
}

// The Wilson bounds for `s` successes are the roots of (1 + z²/n) p² − (2s/n + z²/n) p + (s/n)² = 0.
// Two algebraically equal forms each: unscaled for z ≤ 1 (z² may underflow, harmlessly: the
// interval tends to s/n), scaled by 1/z² for z > 1 (z² may overflow; 1/z² underflowing gives
// the right limit [0, 1]).

/// The upper root: center + half-width, a sum of non-negative terms.
fn wilson_upper(s: f64, n: f64, z: f64) -> f64 {
    if z <= 1.0 {
        let z2 = z * z;
        (s + 0.5 * z2) / (n + z2) + z * sqrt(s * (n - s) / n + 0.25 * z2) / (n + z2)
    } else {
        let w = 1.0 / (z * z);
        (s * w + 0.5) / (n * w + 1.0) + sqrt(s * (n - s) * w / n + 0.25) / (n * w + 1.0)
    }
}

/// The product of the two roots, `s² / (n (n + z²))`.
fn wilson_root_product(s: f64, n: f64, z: f64) -> f64 {
    if z <= 1.0 {
        s * s / (n * (n + z * z))
    } else {
        let w = 1.0 / (z * z);
        s * s * w / (n * (n * w + 1.0))
    }
}

/// Clopper–Pearson ("exact") interval for `successes / trials` at the given two-sided
/// `confidence`: `low = B⁻¹(α/2; k, n−k+1)`, `high = B⁻¹(1−α/2; k+1, n−k)` with `α = 1 − confidence`,
/// `low = 0` at `k = 0` and `high = 1` at `k = n` (as statsmodels `method="beta"`).
///
/// The upper quantile is found from its upper tail `α/2` directly, so nothing rounds near 1.
/// Relative error ≤ 3.2e-15 against 60-digit references of the statsmodels definition (n up to
/// 10^9, confidence from 0.01 to 0.999999); statsmodels itself (`beta.ppf` / `beta.isf`) is
/// 1.8e-8 off at n = 10^9.
///
/// Errors: `trials` = 0 or above [`MAX_COUNT`], `successes > trials`, `confidence` ∉ (0, 1).
pub fn clopper_pearson(successes: u64, trials: u64, confidence: f64) -> Result<Interval> {
    check_binomial(successes, trials)?;
    check_confidence(confidence)?;
    let tail = 0.5 * (1.0 - confidence);
    let k = successes as f64;
    let n = trials as f64;
    let low = if successes == 0 { 0.0 } else { special::inv_inc_beta(k, n - k + 1.0, tail, 1.0 - tail).0 };
    let high = if successes == trials { 1.0 } else { special::inv_inc_beta(k + 1.0, n - k, 1.0 - tail, tail).0 };
    Ok(Interval { low, high })
}

// ---------------------------------------------------------------------------------------------
// Intervals for means
// ---------------------------------------------------------------------------------------------

/// Student-t confidence interval for the mean of `samples`:
/// `mean ± t_{(1+c)/2, n−1} · s / √n` with `s` the sample standard deviation (ddof = 1).
///
/// The quantile comes from the upper tail `(1 − c)/2` (no rounding of `(1 + c)/2`) and is good to
/// ~5e-15. The bounds agree with a reference built from numpy's mean/std and an accurate
/// quantile to 3e-15 of the interval's scale (`max(max |x|, half-width)`); scipy's own
/// `ttest_1samp(...).confidence_interval` differs by up to 1.1e-10 of the scale, from its
/// `stdtrit` (~1e-11) and its rounding of `1 − tail` at confidence 0.999999. Zero variance gives the
/// degenerate interval `[mean, mean]`. Values of any finite magnitude are accepted (the bounds
/// can round to ±∞ if mean ± half-width leaves the `f64` range).
///
/// Errors: fewer than 2 samples (`samples`), a non-finite sample (`samples[i]`), `confidence`
/// ∉ (0, 1).
pub fn student_t_mean(samples: &[f64], confidence: f64) -> Result<Estimate> {
    check_samples("samples", samples, 2)?;
    check_confidence(confidence)?;
    let (mean, sd) = mean_sd(samples);
    if sd == 0.0 {
        return Ok(Estimate { value: mean, low: mean, high: mean });
    }
    let n = samples.len() as f64;
    let t = special::student_t_upper_quantile(n - 1.0, 0.5 * (1.0 - confidence));
    let half = t * (sd / sqrt(n));
    finite_estimate("samples", mean, half)
}

/// `value ± half`, or an error naming `field` when the interval does not fit in an `f64` (values
/// near the largest `f64`, whose spread overflows): never an interval with infinite bounds.
fn finite_estimate(field: &str, value: f64, half: f64) -> Result<Estimate> {
    let (low, high) = (value - half, value + half);
    if value.is_finite() && low.is_finite() && high.is_finite() {
        Ok(Estimate { value, low, high })
    } else {
        Err(Error::input(field, "the values are too large for a finite interval (their mean or spread overflows)"))
    }
}

/// Welch confidence interval for `mean(a) − mean(b)` without assuming equal variances:
/// `Δ ± t_{(1+c)/2, ν} · √(s_a²/n_a + s_b²/n_b)` with the Welch–Satterthwaite degrees of freedom
/// `ν = (u_a + u_b)² / (u_a²/(n_a−1) + u_b²/(n_b−1))`, `u = s²/n` (non-integer, handled exactly
/// by the t quantile).
///
/// Same accuracy as [`student_t_mean`] (against scipy `ttest_ind(a, b, equal_var=False)
/// .confidence_interval`: 1.1e-10 of the scale, scipy's quantile). If both samples have zero
/// variance the interval collapses to the difference.
///
/// Errors: fewer than 2 values in `a` or `b`, a non-finite value (`a[i]`, `b[i]`), `confidence`
/// ∉ (0, 1).
pub fn welch_difference(a: &[f64], b: &[f64], confidence: f64) -> Result<Estimate> {
    check_samples("a", a, 2)?;
    check_samples("b", b, 2)?;
    check_confidence(confidence)?;
    let (ma, sa) = mean_sd(a);
    let (mb, sb) = mean_sd(b);
    let diff = ma - mb;
    let (na, nb) = (a.len() as f64, b.len() as f64);
    // Standard errors of the two means, combined through their larger one so that squares
    // neither overflow nor underflow.
    let (ea, eb) = (sa / sqrt(na), sb / sqrt(nb));
    let m = ea.max(eb);
    if m == 0.0 {
        return Ok(Estimate { value: diff, low: diff, high: diff });
    }
    let (ra, rb) = (ea / m, eb / m);
    let (ua, ub) = (ra * ra, rb * rb);
    let se = m * sqrt(ua + ub);
    let wa = ua / (ua + ub);
    let wb = ub / (ua + ub);
    let df = 1.0 / (wa * wa / (na - 1.0) + wb * wb / (nb - 1.0));
    let t = special::student_t_upper_quantile(df, 0.5 * (1.0 - confidence));
    let half = t * se;
    finite_estimate("a, b", diff, half)
}

// ---------------------------------------------------------------------------------------------
// Exact tests
// ---------------------------------------------------------------------------------------------

/// Exact McNemar test for paired binary outcomes from the discordant counts (`a_only`: pairs
/// where only A succeeded, `b_only`: only B): two-sided
/// `p = min(1, 2 · P(X ≤ min(b, c)))`, `X ~ Bin(b + c, ½)`, and 1 when `b + c = 0` (as
/// statsmodels `mcnemar(exact=True)`).
///
/// Relative error against 60-digit references (b + c up to 2·10^9) ≤ 1.3e-14 for p ≥ 1e-10 and
/// ≤ 1.2e-15 · |ln p| below (4.6e-13 at p = 8.7e-177); statsmodels is 2.2e-8 off at 2·10^9.
///
/// Errors: `a_only`, `b_only` or their sum above [`MAX_COUNT`].
pub fn mcnemar_exact(a_only: u64, b_only: u64) -> Result<f64> {
    if a_only > MAX_COUNT {
        return Err(Error::input("a_only", format!("{a_only} exceeds the supported maximum {MAX_COUNT}")));
    }
    if b_only > MAX_COUNT {
        return Err(Error::input("b_only", format!("{b_only} exceeds the supported maximum {MAX_COUNT}")));
    }
    if a_only + b_only > MAX_COUNT {
        return Err(Error::input(
            "b_only",
            format!("a_only + b_only = {} exceeds the supported maximum {MAX_COUNT}", a_only + b_only),
        ));
    }
    let n = a_only + b_only;
    if n == 0 {
        return Ok(1.0);
    }
    let k = a_only.min(b_only);
    Ok((2.0 * special::binom_half_cdf(k, n)).min(1.0))
}

/// Two-sided exact sign test: the binomial test of `successes` out of `trials` against p = ½,
/// with scipy's `binomtest` definition (sum of the probabilities of all outcomes no more likely
/// than the observed one, "no more likely" allowing a relative slack of 1e-7).
///
/// By symmetry this is `min(1, 2·P(X ≤ min(k, n−k)))` except when the slack admits further
/// near-central outcomes (only for n ≳ 4·10^7 and k within a few units of n/2, where p ≈ 1).
/// Relative error against 60-digit references (n up to 10^9) ≤ 6.5e-15 for p ≥ 1e-10 and
/// ≤ 1.5e-15 · |ln p| below; scipy's `binomtest` is 2.2e-8 off at n = 10^9.
///
/// Errors: `trials` = 0 or above [`MAX_COUNT`], `successes > trials`.
pub fn sign_test(successes: u64, trials: u64) -> Result<f64> {
    check_binomial(successes, trials)?;
    let n = trials;
    let k = successes.min(trials - successes);
    if 2 * k == n {
        return Ok(1.0);
    }
    // The mirror outcome n − k has exactly the observed probability; scipy's slack also admits
    // outcomes between it and the centre whose probability is within a factor 1 + 1e-7.
    let half_up = n.div_ceil(2);
    let mut j = n - k;
    let mut rel = 1.0f64; // pmf(j) / pmf(k)
    while j > half_up {
        // pmf(j − 1) / pmf(j) = j / (n − j + 1).
        let next = rel * (j as f64 / (n - j + 1) as f64);
        if next <= 1.0 + 1e-7 {
            rel = next;
            j -= 1;
        } else {
            break;
        }
    }
    // P(X ≤ k) + P(X ≥ j) with P(X ≥ j) = P(X ≤ n − j).
    let p = special::binom_half_cdf(k, n) + special::binom_half_cdf(n - j, n);
    Ok(p.min(1.0))
}

/// Fisher's exact test for the 2×2 table `[[a, b], [c, d]]`, two-sided, with scipy's definition
/// (scipy 1.16 `fisher_exact`): the sum of the hypergeometric probabilities of all tables with
/// the observed margins whose probability is at most `P_obs · (1 + 1e-14)`; 1 if the observed
/// table is (within 1e-14) as likely as the mode, or if a row or column sum is 0. (Older scipy
/// used a slack of 1e-7; 1.16's source uses `gamma = 1 + 1e-14`.)
///
/// Probabilities use Loader's saddle-point masses in log space and the tails are summed outward
/// from their inner end until the remaining mass is below 1e-17 of the sum, so the cost is
/// O(standard deviation) ≤ O(√total) steps — no cap on the loop beyond [`MAX_COUNT`] on the
/// table total. Relative error against 60-digit references (totals up to 4·10^9) ≤ 1.6e-14 for
/// p ≥ 1e-10 and ≤ 1e-15 · |ln p| below (3.8e-13 at p = 8e-230); scipy is 3.6e-7 off at 4·10^9.
///
/// Errors: a cell or the table total above [`MAX_COUNT`] (field `a`, `b`, `c`, `d` or `table`).
pub fn fisher_exact(a: u64, b: u64, c: u64, d: u64) -> Result<f64> {
    for (name, v) in [("a", a), ("b", b), ("c", c), ("d", d)] {
        if v > MAX_COUNT {
            return Err(Error::input(name, format!("{v} exceeds the supported maximum {MAX_COUNT}")));
        }
    }
    let total = a + b + c + d;
    if total > MAX_COUNT {
        return Err(Error::input("table", format!("total {total} exceeds the supported maximum {MAX_COUNT}")));
    }
    let (white, black) = (a + b, c + d); // row sums
    let (draws, other) = (a + c, b + d); // column sums
    if white == 0 || black == 0 || draws == 0 || other == 0 {
        return Ok(1.0);
    }
    let pmf = |x: u64| special::hyper_ln_pmf(x, white, black, draws);
    // scipy: mode = int((n + 1) * (n1 + 1) / (n1 + n2 + 2)) in int64 → float64 arithmetic.
    let mode = (((draws + 1) as u128 * (white + 1) as u128) as f64 / (total + 2) as f64) as u64;
    let lo_s = draws.saturating_sub(black);
    let hi_s = white.min(draws);
    let mode = mode.clamp(lo_s, hi_s);
    let ln_exact = pmf(a);
    let ln_mode = pmf(mode);
    const SLACK: f64 = 1e-14;
    if -libm::expm1(-(ln_exact - ln_mode).abs()) <= SLACK {
        return Ok(1.0);
    }
    let threshold = ln_exact + libm::log1p(SLACK);
    let tail = |from: u64, up: bool| hyper_tail(from, up, white, black, draws, lo_s, hi_s);
    let p = if a < mode {
        let lower = tail(a, false);
        // Smallest x in [mode, hi_s] with pmf(x) ≤ threshold (pmf decreasing there).
        if pmf(hi_s) > threshold {
            lower
        } else {
            let (mut lo, mut hi) = (mode, hi_s);
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if pmf(mid) <= threshold { hi = mid } else { lo = mid + 1 }
            }
            lower + tail(lo, true)
        }
    } else {
        let upper = tail(a, true);
        // Largest x in [lo_s, mode] with pmf(x) ≤ threshold (pmf increasing there).
        if pmf(lo_s) > threshold {
            upper
        } else {
            let (mut lo, mut hi) = (lo_s, mode);
            while lo < hi {
                let mid = lo + (hi - lo).div_ceil(2);
                if pmf(mid) <= threshold { lo = mid } else { hi = mid - 1 }
            }
            upper + tail(lo, false)
        }
    };
    Ok(p.min(1.0))
}

/// Sum of the hypergeometric pmf from `from` outward (up or down) to the end of the support
/// `[lo_s, hi_s]`, where `from` is at or beyond the mode in that direction (so terms decrease).
/// Terms follow the exact ratio recurrence, re-anchored to a direct evaluation every 1024 steps;
/// the loop stops once the geometric bound on the remainder is below 1e-17 of the sum.
fn hyper_tail(from: u64, up: bool, white: u64, black: u64, draws: u64, lo_s: u64, hi_s: u64) -> f64 {
    let ln_p0 = special::hyper_ln_pmf(from, white, black, draws);
    if ln_p0 == f64::NEG_INFINITY {
        return 0.0;
    }
    let (w, bl, dr) = (white as f64, black as f64, draws as f64);
    let mut x = from;
    let mut term = 1.0f64;
    let mut sum = 1.0f64;
    let mut comp = 0.0f64; // Neumaier compensation (terms are positive and ≤ 1, sum ≥ 1)
    let mut steps = 0u64;
    loop {
        if (up && x >= hi_s) || (!up && x <= lo_s) {
            break;
        }
        let xf = x as f64;
        let ratio = if up {
            (w - xf) * (dr - xf) / ((xf + 1.0) * (bl - dr + xf + 1.0))
        } else {
            xf * (bl - dr + xf) / ((w - xf + 1.0) * (dr - xf + 1.0))
        };
        x = if up { x + 1 } else { x - 1 };
        steps += 1;
        term = if steps.is_multiple_of(1024) {
            libm::exp(special::hyper_ln_pmf(x, white, black, draws) - ln_p0)
        } else {
            term * ratio
        };
        let t = sum + term;
        comp += (sum - t) + term;
        sum = t;
        if term == 0.0 || (ratio < 1.0 && term * ratio / (1.0 - ratio) < 1e-17 * sum) {
            break;
        }
    }
    libm::exp(ln_p0 + log(sum + comp))
}

// ---------------------------------------------------------------------------------------------
// Bootstrap and failure concentration
// ---------------------------------------------------------------------------------------------

/// Bootstrap standard error of the mean: the standard deviation (ddof = 1) of the means of
/// `resamples` resamples drawn with replacement from `samples`, indices from
/// [`SplitMix64::new(seed)`](SplitMix64) via `below(n)`. Same seed → same bits on every target.
/// Cost O(resamples · n).
///
/// As `resamples → ∞` this tends to the ideal bootstrap value `√(Σ(x − x̄)²/n) / √n`; the Monte
/// Carlo relative error is about `1/√(2·resamples)` (≈ 1.6% at 2000).
///
/// Errors: fewer than 2 samples (`samples`), a non-finite sample (`samples[i]`),
/// `resamples < 2`.
pub fn bootstrap_se(samples: &[f64], resamples: u32, seed: u64) -> Result<f64> {
    check_samples("samples", samples, 2)?;
    if resamples < 2 {
        return Err(Error::input("resamples", format!("must be at least 2, got {resamples}")));
    }
    let n = samples.len();
    let max_abs = samples.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let s = safe_scale(max_abs);
    let mut rng = SplitMix64::new(seed);
    let mut means = Vec::with_capacity(resamples as usize);
    for _ in 0..resamples {
        let mut acc = 0.0;
        for _ in 0..n {
            // `below(n)` < n, so the index is in bounds; `get` keeps this panic-free regardless.
            let i = rng.below(n as u64) as usize;
            acc += samples.get(i).copied().unwrap_or(0.0) * s;
        }
        means.push(acc / n as f64);
    }
    Ok(mean_sd(&means).1 / s)
}

/// The share of all failures that fall in the hardest `share` of states, as in "95% of the
/// failures fall in 25% of the initial states".
///
/// States are ranked by `hardness` descending (ties: lower index first); the hardest `m` are
/// taken, `m` the smallest integer with `m / n ≥ share` evaluated in `f64` (i.e. ⌈share·n⌉,
/// without `0.1 · 10` or `0.7 · 10` rounding up to an extra state); the result is
/// `Σ failures over them / Σ failures` (compensated sums). `failures[i]` is a failure count or
/// weight per state. With `hardness = failures` this is a point of the Lorenz / concentration
/// curve.
///
/// Errors: empty input (`hardness`), length mismatch (`failures`), non-finite `hardness[i]`,
/// negative or non-finite `failures[i]`, zero total failures (`failures`), `share` ∉ (0, 1].
pub fn failure_concentration(hardness: &[f64], failures: &[f64], share: f64) -> Result<f64> {
    if hardness.is_empty() {
        return Err(Error::input("hardness", "must not be empty"));
    }
    if failures.len() != hardness.len() {
        return Err(Error::input(
            "failures",
            format!("has {} entries but hardness has {}", failures.len(), hardness.len()),
        ));
    }
    if !(share > 0.0 && share <= 1.0) {
        return Err(Error::input("share", format!("must be in (0, 1], got {share}")));
    }
    for (i, h) in hardness.iter().enumerate() {
        if !h.is_finite() {
            return Err(Error::input(format!("hardness[{i}]"), format!("must be finite, got {h}")));
        }
    }
    for (i, f) in failures.iter().enumerate() {
        if !(f.is_finite() && *f >= 0.0) {
            return Err(Error::input(format!("failures[{i}]"), format!("must be finite and ≥ 0, got {f}")));
        }
    }
    let n = hardness.len();
    let m = top_count(n, share);
    let max_f = failures.iter().fold(0.0f64, |a, &f| a.max(f));
    let s = if max_f > 1e300 { safe_scale(max_f) } else { 1.0 };
    let total = sum_compensated(failures.iter().map(|&f| f * s));
    if total == 0.0 {
        return Err(Error::input("failures", "total failures is zero"));
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| hardness[j].partial_cmp(&hardness[i]).unwrap_or(core::cmp::Ordering::Equal).then(i.cmp(&j)));
    let top = sum_compensated(order[..m].iter().map(|&i| failures[i] * s));
    Ok((top / total).min(1.0))
}

/// How many of `n` states the hardest `share` is: the smallest `m` with `m / n ≥ share` in
/// `f64` (⌈share·n⌉ without `0.1 · 10` rounding up to an extra state), at least 1.
fn top_count(n: usize, share: f64) -> usize {
    let nf = n as f64;
    let mut m = (ceil(share * nf) as usize).clamp(1, n);
    while m > 1 && ((m - 1) as f64 / nf) >= share {
        m -= 1;
    }
    while m < n && (m as f64 / nf) < share {
        m += 1;
    }
    m
}

#[cfg(test)]
mod tests;
