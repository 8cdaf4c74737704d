//! The statistics of a seed study. Each seed is one replicate of the whole experiment (a
//! campaign collected, trained and evaluated from scratch), so a pre-registered endpoint is one
//! number per seed, the difference between two arms, and it is tested across seeds: a paired t
//! test and a sign-flip permutation test that assumes only that a difference's sign is
//! exchangeable under the null. The study is sized by the power of that t test (noncentral t):
//! the smallest effect a number of seeds detects, and the seeds an effect needs.
//!
//! Checked in `core/tests/stats_oracle.rs` against scipy 1.16 (`ttest_1samp`,
//! `permutation_test`, `nct`) and statsmodels 0.14 (`TTestPower`), fixtures from
//! `core/fixtures/gen_stats.py`.

use super::{Estimate, check_confidence, check_samples, finite_estimate, mean_sd, special};
use crate::error::{Error, Result};
use crate::rng::SplitMix64;
use alloc::format;
use libm::sqrt;

/// A paired t test of per-seed differences against zero.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PairedT {
    /// The number of seeds.
    pub seeds: usize,
    /// The mean difference with its two-sided Student-t interval.
    pub mean: Estimate,
    /// The sample standard deviation of the differences (ddof = 1).
    pub sd: f64,
    /// `mean / (sd / √n)`.
    pub t: f64,
    /// Degrees of freedom, `n − 1`.
    pub df: f64,
    /// Two-sided p-value, `2 · P(T_df ≤ −|t|)`.
    pub p: f64,
}

/// The paired (one-sample) t test of `differences` against 0, as scipy's
/// `ttest_1samp(differences, 0)` (= `ttest_rel(a, b)`), with the interval of
/// [`super::student_t_mean`]. The p-value is computed from the lower tail, so small values keep
/// their relative precision. Differences that are all equal give `t = ±∞, p = 0` (or, all zero,
/// `t = 0, p = 1`, where scipy gives NaN).
///
/// Errors: fewer than 2 differences (`differences`), a non-finite one (`differences[i]`),
/// `confidence` ∉ (0, 1).
pub fn paired_t(differences: &[f64], confidence: f64) -> Result<PairedT> {
    check_samples("differences", differences, 2)?;
    check_confidence(confidence)?;
    let n = differences.len();
    let (mean, sd) = mean_sd(differences);
    let df = (n - 1) as f64;
    if sd == 0.0 {
        let (t, p) = if mean == 0.0 { (0.0, 1.0) } else { (f64::INFINITY.copysign(mean), 0.0) };
        return Ok(PairedT { seeds: n, mean: Estimate { value: mean, low: mean, high: mean }, sd, t, df, p });
    }
    let se = sd / sqrt(n as f64);
    let t = mean / se;
    let p = (2.0 * special::student_t_cdf(-t.abs(), df)).min(1.0);
    let q = special::student_t_upper_quantile(df, 0.5 * (1.0 - confidence));
    Ok(PairedT { seeds: n, mean: finite_estimate("differences", mean, q * se)?, sd, t, df, p })
}

/// Up to this many differences, [`sign_flip_test`] enumerates every sign pattern (2^20 ≈ 10^6
/// sums); above, it draws `resamples` patterns.
pub const SIGN_FLIP_EXACT_MAX: usize = 20;

/// A sign-flip permutation test's result.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SignFlip {
    /// Two-sided p-value.
    pub p: f64,
    /// Whether every sign pattern was enumerated (else a seeded Monte Carlo sample).
    pub exact: bool,
    /// How many sign patterns the null distribution holds.
    pub patterns: u64,
}

/// The two-sided sign-flip permutation test of the mean of `differences` against 0: under the
/// null each difference is as likely negative as positive, so the null distribution is the mean
/// over all `2^n` sign patterns; `p = min(1, 2 · min(P(null ≤ observed), P(null ≥ observed)))`,
/// as scipy's `permutation_test(..., permutation_type="samples")` defines it for one sample.
///
/// Exact up to [`SIGN_FLIP_EXACT_MAX`] differences; above, `resamples` patterns drawn from
/// [`SplitMix64::new(seed)`](SplitMix64) with scipy's +1 correction (`(count + 1) /
/// (resamples + 1)`), so the p-value is never 0 and is the same for the same seed on every
/// target. Sums within 1e-10 of `Σ|d|` of the observed one count as ties (scipy's own tolerance
/// is relative to the observed mean, so it misses ties at a mean of 0; success-rate differences,
/// multiples of 1/K, tie often).
///
/// Errors: no differences (`differences`), a non-finite one (`differences[i]`), `resamples`
/// = 0 when they would be drawn.
pub fn sign_flip_test(differences: &[f64], resamples: u32, seed: u64) -> Result<SignFlip> {
    check_samples("differences", differences, 1)?;
    let n = differences.len();
    let scale = differences.iter().map(|d| d.abs()).sum::<f64>();
    let observed: f64 = differences.iter().sum();
    let gamma = 1e-10 * scale;
    let (mut less, mut greater) = (0u64, 0u64);
    let mut count = |sum: f64| {
        less += u64::from(sum <= observed + gamma);
        greater += u64::from(sum >= observed - gamma);
    };
    let (exact, patterns) = if n <= SIGN_FLIP_EXACT_MAX {
        let patterns = 1u64 << n;
        for mask in 0..patterns {
            let mut sum = 0.0;
            for (i, d) in differences.iter().enumerate() {
                sum += if mask >> i & 1 == 1 { -d } else { *d };
            }
            count(sum);
        }
        (true, patterns)
    } else {
        if resamples == 0 {
            return Err(Error::input(
                "resamples",
                format!("must be at least 1 above {SIGN_FLIP_EXACT_MAX} differences"),
            ));
        }
        let mut rng = SplitMix64::new(seed);
        for _ in 0..resamples {
            let mut sum = 0.0;
            let mut bits = 0u64;
            for (i, d) in differences.iter().enumerate() {
                if i % 64 == 0 {
                    bits = rng.next_u64();
                }
                sum += if bits >> (i % 64) & 1 == 1 { -d } else { *d };
            }
            count(sum);
        }
        (false, u64::from(resamples))
    };
    let tail = |c: u64| if exact { c as f64 / patterns as f64 } else { (c + 1) as f64 / (patterns + 1) as f64 };
    let p = (2.0 * tail(less).min(tail(greater))).min(1.0);
    Ok(SignFlip { p, exact, patterns })
}

fn check_alpha(alpha: f64) -> Result<()> {
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(Error::input("alpha", format!("must be strictly between 0 and 1, got {alpha}")));
    }
    Ok(())
}

fn check_seeds(seeds: u64) -> Result<()> {
    if !(2..=MAX_SEEDS).contains(&seeds) {
        return Err(Error::input("seeds", format!("must be in 2..={MAX_SEEDS}, got {seeds}")));
    }
    Ok(())
}

fn check_power(power: f64, alpha: f64) -> Result<()> {
    if !(power > alpha && power < 1.0) {
        return Err(Error::input(
            "power",
            format!("must be above alpha ({alpha}, the power at no effect) and below 1, got {power}"),
        ));
    }
    Ok(())
}

/// The most seeds the power functions consider.
pub const MAX_SEEDS: u64 = 10_000_000;

/// The two-sided critical value `t_{1−α/2, n−1}`.
fn critical(seeds: u64, alpha: f64) -> f64 {
    special::student_t_upper_quantile((seeds - 1) as f64, 0.5 * alpha)
}

/// Power at standardized effect `d` with `n` seeds and critical value `c`:
/// `P(T' > c) + P(T' < −c)`, `T' ~ t'(n − 1, d√n)`.
fn power_at(d: f64, seeds: u64, c: f64) -> f64 {
    let (df, nc) = ((seeds - 1) as f64, d * sqrt(seeds as f64));
    (1.0 - special::noncentral_t_cdf(c, df, nc)) + special::noncentral_t_cdf(-c, df, nc)
}

/// The power of the two-sided paired t test at level `alpha` with `seeds` seeds when the true
/// mean difference is `effect_size` standard deviations of the per-seed difference (Cohen's d),
/// as statsmodels' `TTestPower().power(effect_size, nobs, alpha, alternative="two-sided")`.
///
/// Errors: `effect_size` not finite, `seeds` ∉ 2..=[`MAX_SEEDS`], `alpha` ∉ (0, 1).
pub fn paired_t_power(effect_size: f64, seeds: u64, alpha: f64) -> Result<f64> {
    if !effect_size.is_finite() {
        return Err(Error::input("effect_size", format!("must be finite, got {effect_size}")));
    }
    check_seeds(seeds)?;
    check_alpha(alpha)?;
    Ok(power_at(effect_size, seeds, critical(seeds, alpha)).clamp(0.0, 1.0))
}

/// The smallest standardized effect (in standard deviations of the per-seed difference) that
/// the two-sided paired t test at level `alpha` detects with probability `power` from `seeds`
/// seeds — the minimum detectable effect; times the observed SD it is in success-rate points.
/// As statsmodels' `TTestPower().solve_power(nobs=seeds, alpha=alpha, power=power)`, solved by
/// bisection to ~1e-15 relative.
///
/// Errors: `seeds` ∉ 2..=[`MAX_SEEDS`], `alpha` ∉ (0, 1), `power` ∉ (alpha, 1).
pub fn detectable_effect(seeds: u64, alpha: f64, power: f64) -> Result<f64> {
    check_seeds(seeds)?;
    check_alpha(alpha)?;
    check_power(power, alpha)?;
    let c = critical(seeds, alpha);
    let mut hi = 1.0;
    while power_at(hi, seeds, c) < power {
        hi *= 2.0;
        if hi > 1e12 {
            return Err(Error::input("power", format!("{power} is out of reach with {seeds} seeds")));
        }
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if power_at(mid, seeds, c) < power { lo = mid } else { hi = mid }
    }
    Ok(hi)
}

/// The fewest seeds (at least 2) with which the two-sided paired t test at level `alpha` has
/// at least `power` at standardized effect `effect_size` (Cohen's d): statsmodels'
/// `TTestPower().solve_power(effect_size, alpha=alpha, power=power)` rounded up.
///
/// Errors: `effect_size` zero or not finite, `alpha` ∉ (0, 1), `power` ∉ (alpha, 1), more
/// than [`MAX_SEEDS`] needed.
pub fn seeds_needed(effect_size: f64, alpha: f64, power: f64) -> Result<u64> {
    if !(effect_size.is_finite() && effect_size != 0.0) {
        return Err(Error::input("effect_size", format!("must be finite and non-zero, got {effect_size}")));
    }
    check_alpha(alpha)?;
    check_power(power, alpha)?;
    let enough = |n: u64| power_at(effect_size, n, critical(n, alpha)) >= power;
    if enough(2) {
        return Ok(2);
    }
    let (mut lo, mut hi) = (2u64, 4u64);
    while !enough(hi) {
        lo = hi;
        hi *= 2;
        if hi > MAX_SEEDS {
            return Err(Error::input(
                "effect_size",
                format!("{effect_size} needs more than {MAX_SEEDS} seeds for power {power}"),
            ));
        }
    }
    // enough(hi), not enough(lo): the first n in (lo, hi] that is.
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if enough(mid) { hi = mid } else { lo = mid }
    }
    Ok(hi)
}
