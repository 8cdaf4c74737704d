//! Critic-target math: chunk-level rewards and discounts (eq. 2), λ-returns over chunks (eq. 3),
//! n-step returns, the λ annealing schedule, IQL's expectile weights and loss, the categorical
//! (HL-Gauss / two-hot) value head, and best-of-N reranking.
//!
//! Every function validates its inputs and returns [`Error::InvalidInput`] naming the offending
//! field (for example `discounts[4]`, `lambda` or `q`) instead of panicking. The sequence
//! conventions are those of `rlax`: `rewards[t]`, `discounts[t]` and `values[t]` all belong to the
//! transition leaving step `t`, and `values[t]` is the value of the state *after* it. The math is
//! checked against rlax / optax / scipy oracles in `core/tests/targets_oracle.rs`.

use alloc::format;
use alloc::vec;
use alloc::vec::Vec;
use core::f64::consts::{FRAC_1_SQRT_2, PI};

use crate::error::{Error, Result};

/// Largest number of bins accepted by the categorical value head (2¹⁶).
pub const MAX_BINS: u32 = 1 << 16;

// ---------------------------------------------------------------------------------------------
// Validation helpers
// ---------------------------------------------------------------------------------------------

fn non_empty(field: &str, xs: &[f64]) -> Result<()> {
    if xs.is_empty() { Err(Error::input(field, "must not be empty")) } else { Ok(()) }
}

fn same_len(field: &str, xs: &[f64], expected: usize, reference: &str) -> Result<()> {
    if xs.len() == expected {
        Ok(())
    } else {
        Err(Error::input(field, format!("has length {} but `{reference}` has length {expected}", xs.len())))
    }
}

fn finite_slice(field: &str, xs: &[f64]) -> Result<()> {
    match xs.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(Error::input(format!("{field}[{i}]"), format!("must be finite, got {}", xs[i]))),
        None => Ok(()),
    }
}

fn unit_slice(field: &str, xs: &[f64]) -> Result<()> {
    match xs.iter().position(|&x| !(0.0..=1.0).contains(&x)) {
        Some(i) => Err(Error::input(format!("{field}[{i}]"), format!("must be in [0, 1], got {}", xs[i]))),
        None => Ok(()),
    }
}

fn unit(field: &str, x: f64) -> Result<()> {
    if (0.0..=1.0).contains(&x) { Ok(()) } else { Err(Error::input(field, format!("must be in [0, 1], got {x}"))) }
}

/// Shared checks of the three equal-length per-step sequences of the return functions (the
/// per-element checks are done by the callers, fused with the computation where it matters).
fn sequence_lengths(rewards: &[f64], discounts: &[f64], values: &[f64]) -> Result<usize> {
    non_empty("rewards", rewards)?;
    same_len("discounts", discounts, rewards.len(), "rewards")?;
    same_len("values", values, rewards.len(), "rewards")?;
    Ok(rewards.len())
}

/// The per-element checks of [`sequence_lengths`]' sequences, in field order.
fn sequence_elements(rewards: &[f64], discounts: &[f64], values: &[f64]) -> Result<()> {
    finite_slice("rewards", rewards)?;
    unit_slice("discounts", discounts)?;
    finite_slice("values", values)
}

// ---------------------------------------------------------------------------------------------
// Eq. 2: chunk-level rewards and discounts
// ---------------------------------------------------------------------------------------------

/// Per-chunk rewards and discounts of one episode, the transition-level inputs of the critic
/// targets (eq. 2): chunk `k` spans the executed steps `k·h .. min((k+1)·h, T)`.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ChunkRewards {
    /// `Σ_{i<len} γ^i r_{t+i}` over the chunk's executed steps.
    pub sums: Vec<f64>,
    /// `γ^len` (`len` = the chunk's executed steps, `h` except possibly for the last chunk), or 0
    /// for the last chunk of a terminated episode.
    pub discounts: Vec<f64>,
}

/// Splits an episode's per-step `rewards` into chunks of `h` executed steps and returns each
/// chunk's discounted reward sum and its discount (eq. 2 of the paper):
/// `y_t = Σ_{i<h} γ^i r_{t+i} + γ^h (1 − done) V(s_{t+h})`.
///
/// Chunks start at `t = 0, h, 2h, …`; the last one may be shorter, and its discount is then
/// `γ^len` for its actual length. If `terminated` (the task ended: success or a terminal failure)
/// the last chunk's discount is 0; otherwise (truncation: time limit or operator stop) it
/// bootstraps like any other chunk.
///
/// Errors: `rewards` empty, `rewards[i]` not finite, `gamma` outside [0, 1], `h` = 0.
pub fn chunk_rewards(rewards: &[f64], gamma: f64, h: u32, terminated: bool) -> Result<ChunkRewards> {
    non_empty("rewards", rewards)?;
    finite_slice("rewards", rewards)?;
    unit("gamma", gamma)?;
    if h == 0 {
        return Err(Error::input("h", "must be at least 1"));
    }
    // A chunk longer than the address space is just "the whole episode".
    let h = usize::try_from(h).unwrap_or(usize::MAX);
    let chunks = rewards.len().div_ceil(h);
    let mut sums = Vec::with_capacity(chunks);
    let mut discounts = Vec::with_capacity(chunks);
    for chunk in rewards.chunks(h) {
        // Horner form of Σ γ^i r_i.
        let sum = chunk.iter().rev().fold(0.0, |acc, &r| r + gamma * acc);
        sums.push(sum);
        discounts.push(libm::pow(gamma, chunk.len() as f64));
    }
    if terminated && let Some(last) = discounts.last_mut() {
        *last = 0.0;
    }
    Ok(ChunkRewards { sums, discounts })
}

// ---------------------------------------------------------------------------------------------
// Eq. 3: λ-returns and n-step returns
// ---------------------------------------------------------------------------------------------

/// λ-returns of a sequence, computed by one backward pass:
/// `G_t = r_t + d_t ((1 − λ) v_t + λ G_{t+1})`, starting from `G_{T−1} = r_{T−1} + d_{T−1} v_{T−1}`,
/// where `v_t` is the value of the state *after* step `t`. The same recursion as
/// `rlax.lambda_returns(r_t, discount_t, v_t, lambda_)`, equal to it up to rounding (see
/// [`lambda_returns_into`] for the evaluation order).
///
/// Applied to chunk-level sequences (`rewards` = [`ChunkRewards::sums`], `discounts` =
/// [`ChunkRewards::discounts`], `values[k] = V(s)` after chunk `k`) this is eq. 3:
///
/// `G_k = (1 − λ) Σ_{n=1}^{N−1} λ^{n−1} y_k^{(n)} + λ^{N−1} y_k^{(N)}`, with `N = T − k` the
/// transitions left in the episode and `y_k^{(n)} = Σ_{j<n} (Π_{i<j} d_{k+i}) r_{k+j} +
/// (Π_{i<n} d_{k+i}) v_{k+n−1}` the n-chunk target. That is, the λ-return is truncated at the end
/// of the episode and the whole remaining weight `λ^{N−1}` goes to the longest target, which
/// bootstraps from the last value times the last discount: 0 after a done (terminal), `γ^len` after
/// a truncation. λ = 0 gives the one-step targets of eq. 2 exactly; λ = 1 the discounted return to
/// the end of the episode (bootstrapped if truncated).
///
/// Errors: empty or unequal lengths (`rewards`, `discounts`, `values`), non-finite
/// `rewards[i]`/`values[i]`, `discounts[i]` outside [0, 1], `lambda` outside [0, 1], and returns
/// that overflow `f64` (named `rewards`).
pub fn lambda_returns(rewards: &[f64], discounts: &[f64], values: &[f64], lambda: f64) -> Result<Vec<f64>> {
    let len = sequence_lengths(rewards, discounts, values)?;
    let mut out = vec![0.0; len];
    lambda_returns_into(&mut out, rewards, discounts, values, lambda)?;
    Ok(out)
}

/// [`lambda_returns`] into a caller-provided buffer `out` of the same length (no allocation).
/// On error the contents of `out` are unspecified.
///
/// O(T), one backward pass with the input checks fused in. To halve the floating-point
/// dependency chain the recursion is evaluated as `G_t = a_t + b_t G_{t+1}` with
/// `a_t = r_t + d_t ((1 − λ) v_t)` and `b_t = d_t λ` (off the chain), two steps at a time:
/// `G_t = (a_t + b_t a_{t+1}) + (b_t b_{t+1}) G_{t+2}`. The result differs from rlax's
/// operation order by rounding only (≲ 1e-13 relative on the oracle fixtures).
///
/// Errors: as [`lambda_returns`], and `out` of the wrong length.
pub fn lambda_returns_into(
    out: &mut [f64],
    rewards: &[f64],
    discounts: &[f64],
    values: &[f64],
    lambda: f64,
) -> Result<()> {
    let len = sequence_lengths(rewards, discounts, values)?;
    same_len("out", out, len, "rewards")?;
    unit("lambda", lambda)?;
    let Some(&last) = values.last() else {
        return Err(Error::input("values", "must not be empty"));
    };
    if !lambda_kernel(out, rewards, discounts, values, lambda, last) {
        // Something is off: report the first bad input, or else the overflow.
        sequence_elements(rewards, discounts, values)?;
        return Err(Error::input("rewards", "the λ-returns overflow f64"));
    }
    Ok(())
}

/// The λ-return pass over equal-length slices; false if a discount is outside [0, 1] or any
/// return is not finite. Every non-finite reward or value makes the return at its step
/// non-finite (through `a_t`), so checking the outputs covers the inputs' finiteness.
#[inline]
fn lambda_kernel(out: &mut [f64], rewards: &[f64], discounts: &[f64], values: &[f64], lambda: f64, last: f64) -> bool {
    let one_minus = 1.0 - lambda;
    // d ∈ [0, 1] ⇔ d (1 − d) ≥ 0 (false for NaN and ±∞): one multiply instead of two branches.
    let unit = |d: f64| d * (1.0 - d) >= 0.0;
    let mut acc = last;
    let mut ok = true;
    let mut o_it = out.rchunks_exact_mut(2);
    let mut r_it = rewards.rchunks_exact(2);
    let mut d_it = discounts.rchunks_exact(2);
    let mut v_it = values.rchunks_exact(2);
    for (((o, r), d), v) in (&mut o_it).zip(&mut r_it).zip(&mut d_it).zip(&mut v_it) {
        let (r0, r1, d0, d1, v0, v1) = (r[0], r[1], d[0], d[1], v[0], v[1]);
        let a1 = r1 + d1 * (one_minus * v1);
        let b1 = d1 * lambda;
        let a0 = r0 + d0 * (one_minus * v0);
        let b0 = d0 * lambda;
        let g1 = a1 + b1 * acc;
        acc = (a0 + b0 * a1) + (b0 * b1) * acc;
        // Non-short-circuiting `&`: the checks stay off the critical path.
        ok &= unit(d0) & unit(d1) & g1.is_finite() & acc.is_finite();
        o[1] = g1;
        o[0] = acc;
    }
    // An odd length leaves the first step.
    let rest = o_it.into_remainder().iter_mut().zip(r_it.remainder()).zip(d_it.remainder()).zip(v_it.remainder());
    for (((g, &r), &d), &v) in rest {
        acc = (r + d * (one_minus * v)) + (d * lambda) * acc;
        ok &= unit(d) & acc.is_finite();
        *g = acc;
    }
    ok
}

/// n-step bootstrapped returns `G_t = Σ_{k<m} (Π_{j<k} d_{t+j}) r_{t+k} + (Π_{j<m} d_{t+j}) v_b`
/// with `m = min(n, T − t)` and `v_b = values[min(t + n − 1, T − 1)]`: near the end of the sequence
/// the return is truncated and bootstraps from the last value. Identical to
/// `rlax.n_step_bootstrapped_returns(r_t, discount_t, v_t, n)` (λ = 1), evaluated in the same
/// nested order `r_t + d_t (r_{t+1} + d_{t+1} (… + d v_b))`.
///
/// Cost O(T·min(n, T)) at worst: the last `min(n, T)` returns share one backward pass, the
/// others are evaluated window by window.
///
/// Errors: as [`lambda_returns`], and `n` = 0.
pub fn n_step_returns(rewards: &[f64], discounts: &[f64], values: &[f64], n: u32) -> Result<Vec<f64>> {
    let len = sequence_lengths(rewards, discounts, values)?;
    if n == 0 {
        return Err(Error::input("n", "must be at least 1"));
    }
    sequence_elements(rewards, discounts, values)?;
    let n = usize::try_from(n).unwrap_or(usize::MAX);
    let mut out = vec![0.0; len];
    // Steps t >= len − n see the end of the sequence: G_t = r_t + d_t G_{t+1}, G_len = v_{len−1}.
    let tail_start = len.saturating_sub(n);
    let mut acc = values[len - 1];
    for t in (tail_start..len).rev() {
        acc = rewards[t] + discounts[t] * acc;
        out[t] = acc;
    }
    // Steps t < len − n have a full window of n steps bootstrapping from v_{t+n−1}.
    for (t, g) in out[..tail_start].iter_mut().enumerate() {
        let window = t..t + n;
        let mut acc = values[t + n - 1];
        for (&r, &d) in rewards[window.clone()].iter().zip(&discounts[window]).rev() {
            acc = r + d * acc;
        }
        *g = acc;
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// λ schedule
// ---------------------------------------------------------------------------------------------

/// How λ is annealed from `start` (near 1) to 0 over the first `anneal_steps` critic updates; it
/// stays 0 afterwards, where the target reduces to the one-step chunk target of eq. 2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LambdaSchedule {
    /// `start · (1 − min(step, N)/N)`; `optax.linear_schedule(start, 0.0, N)`.
    Linear {
        /// λ at step 0, in [0, 1].
        start: f64,
        /// `N` ≥ 1: the step from which λ = 0.
        anneal_steps: u64,
    },
    /// `start · ½(1 + cos(π · min(step, N)/N))`; `optax.cosine_decay_schedule(start, N, 0.0)`.
    Cosine {
        /// λ at step 0, in [0, 1].
        start: f64,
        /// `N` ≥ 1: the step from which λ = 0.
        anneal_steps: u64,
    },
}

impl LambdaSchedule {
    /// λ at `step`; see [`lambda_schedule`].
    pub fn at(&self, step: u64) -> Result<f64> {
        lambda_schedule(step, self)
    }
}

/// λ at critic update `step` under `schedule` (see [`LambdaSchedule`]).
///
/// Errors: `schedule.start` outside [0, 1]; `schedule.anneal_steps` = 0 (optax would then hold
/// `start` forever for the linear schedule and reject the cosine one; use `start = 0` for no
/// λ-return phase).
pub fn lambda_schedule(step: u64, schedule: &LambdaSchedule) -> Result<f64> {
    let (LambdaSchedule::Linear { start, anneal_steps } | LambdaSchedule::Cosine { start, anneal_steps }) = *schedule;
    unit("schedule.start", start)?;
    if anneal_steps == 0 {
        return Err(Error::input("schedule.anneal_steps", "must be at least 1"));
    }
    let total = anneal_steps as f64;
    let count = step.min(anneal_steps) as f64;
    Ok(match schedule {
        LambdaSchedule::Linear { .. } => start * (1.0 - count / total),
        LambdaSchedule::Cosine { .. } => start * (0.5 * (1.0 + libm::cos(PI * count / total))),
    })
}

// ---------------------------------------------------------------------------------------------
// IQL expectile regression
// ---------------------------------------------------------------------------------------------

fn expectile_inputs(diffs: &[f64], tau: f64) -> Result<()> {
    non_empty("diffs", diffs)?;
    finite_slice("diffs", diffs)?;
    if tau > 0.0 && tau < 1.0 { Ok(()) } else { Err(Error::input("tau", format!("must be in (0, 1), got {tau}"))) }
}

#[inline]
fn expectile_weight(u: f64, tau: f64) -> f64 {
    if u < 0.0 { 1.0 - tau } else { tau }
}

/// IQL's expectile weights `|τ − 1[u < 0]|` for `u = Q − V` (τ for `u ≥ 0`, 1 − τ for `u < 0`).
///
/// At exactly `u = 0` this gives τ (as `rlax.expectile_loss`); Kostrikov et al.'s reference code
/// gives 1 − τ there. The loss term `w u²` is 0 either way.
///
/// Errors: `diffs` empty, `diffs[i]` not finite, `tau` outside (0, 1).
pub fn expectile_weights(diffs: &[f64], tau: f64) -> Result<Vec<f64>> {
    expectile_inputs(diffs, tau)?;
    Ok(diffs.iter().map(|&u| expectile_weight(u, tau)).collect())
}

/// IQL's value loss: the mean of `|τ − 1[u < 0]| u²` over `u = Q − V` (compensated summation).
///
/// Errors: as [`expectile_weights`], and `diffs` so large that the loss overflows.
pub fn expectile_loss(diffs: &[f64], tau: f64) -> Result<f64> {
    expectile_inputs(diffs, tau)?;
    let (mut sum, mut comp) = (0.0_f64, 0.0_f64);
    for &u in diffs {
        let term = expectile_weight(u, tau) * (u * u);
        let next = sum + term;
        // Neumaier: the terms are non-negative, so the larger magnitude decides.
        comp += if sum >= term { (sum - next) + term } else { (term - next) + sum };
        sum = next;
    }
    let loss = (sum + comp) / diffs.len() as f64;
    if loss.is_finite() { Ok(loss) } else { Err(Error::input("diffs", "squared differences overflow f64")) }
}

// ---------------------------------------------------------------------------------------------
// Categorical value head (HL-Gauss / two-hot)
// ---------------------------------------------------------------------------------------------

/// A validated support: `bins` equal bins of width `width` over `[v_min, v_max]`.
#[derive(Clone, Copy)]
struct Support {
    v_min: f64,
    v_max: f64,
    width: f64,
    bins: usize,
}

impl Support {
    fn new(v_min: f64, v_max: f64, bins: u32) -> Result<Self> {
        if !v_min.is_finite() {
            return Err(Error::input("v_min", format!("must be finite, got {v_min}")));
        }
        if !v_max.is_finite() {
            return Err(Error::input("v_max", format!("must be finite, got {v_max}")));
        }
        if v_min >= v_max {
            return Err(Error::input("v_max", format!("must exceed v_min = {v_min}, got {v_max}")));
        }
        if !(2..=MAX_BINS).contains(&bins) {
            return Err(Error::input("bins", format!("must be in [2, {MAX_BINS}], got {bins}")));
        }
        let range = v_max - v_min;
        if !range.is_finite() {
            return Err(Error::input("v_max", "v_max − v_min overflows f64"));
        }
        let Ok(n) = usize::try_from(bins) else {
            return Err(Error::input("bins", "does not fit in usize"));
        };
        let support = Support { v_min, v_max, width: range / f64::from(bins), bins: n };
        // The centres must be distinct for the two-hot interpolation to be defined.
        let (mut prev, mut i) = (f64::NEG_INFINITY, 0);
        while i < n {
            let c = support.center(i);
            if c <= prev {
                return Err(Error::input("bins", "too many bins to resolve in [v_min, v_max]"));
            }
            prev = c;
            i += 1;
        }
        Ok(support)
    }

    #[inline]
    fn center(&self, i: usize) -> f64 {
        self.v_min + (i as f64 + 0.5) * self.width
    }

    #[inline]
    fn edge(&self, i: usize) -> f64 {
        self.v_min + i as f64 * self.width
    }

    fn centers(&self) -> Vec<f64> {
        (0..self.bins).map(|i| self.center(i)).collect()
    }
}

/// The bin centres `c_i = v_min + (i + ½) w`, `w = (v_max − v_min)/bins`, `i < bins`.
///
/// Errors: `v_min`/`v_max` not finite, `v_min ≥ v_max` (named `v_max`), `v_max − v_min`
/// overflowing, `bins` outside [2, [`MAX_BINS`]] or too many to give distinct centres.
pub fn bin_centers(v_min: f64, v_max: f64, bins: u32) -> Result<Vec<f64>> {
    Ok(Support::new(v_min, v_max, bins)?.centers())
}

/// Two-hot of `y` on `centers` (strictly increasing, at least 2) into `row`, which is all zeros.
fn two_hot(row: &mut [f64], y: f64, centers: &[f64]) {
    let n = centers.len();
    let (lo, hi) = (centers[0], centers[n - 1]);
    let y = y.max(lo).min(hi);
    let width = (hi - lo) / (n - 1) as f64;
    // Initial guess (saturating cast), then make c_l <= y <= c_{l+1} hold exactly.
    let mut l = (libm::floor((y - lo) / width) as usize).min(n - 2);
    while l + 2 < n && y >= centers[l + 1] {
        l += 1;
    }
    while l > 0 && y < centers[l] {
        l -= 1;
    }
    let (c_l, c_u) = (centers[l], centers[l + 1]);
    // 0 <= c_u − y <= c_u − c_l because subtraction is monotone, so p_lower is in [0, 1].
    let p_lower = (c_u - y) / (c_u - c_l);
    row[l] = p_lower;
    row[l + 1] = 1.0 - p_lower;
}

/// `erfc(|x|/√2)`: twice the normal tail mass beyond |x|, accurate far into the tail.
#[inline]
fn tail2(x: f64) -> f64 {
    libm::erfc(x.abs() * FRAC_1_SQRT_2)
}

/// HL-Gauss probabilities of `y` (already clipped) into `row`; returns false if the normalising
/// mass underflows (σ astronomically wider than the support).
fn hl_gauss(row: &mut [f64], y: f64, support: &Support, sigma: f64) -> bool {
    // Standardised edges x_i = (e_i − y)/σ. The mass Φ(x_b) − Φ(x_a) of a bin is taken in the
    // form without cancellation: the difference of upper-tail masses ½erfc(x/√2) right of y, of
    // lower-tail masses left of y, and ½(erf(x_b/√2) − erf(x_a/√2)) for the bin straddling y.
    let mut x_a = (support.edge(0) - y) / sigma;
    let mut t_a = tail2(x_a);
    let mut z = 0.0;
    for (i, p) in row.iter_mut().enumerate() {
        let x_b = (support.edge(i + 1) - y) / sigma;
        let t_b = tail2(x_b);
        let mass = if x_a >= 0.0 {
            0.5 * (t_a - t_b)
        } else if x_b <= 0.0 {
            0.5 * (t_b - t_a)
        } else {
            0.5 * (libm::erf(x_b * FRAC_1_SQRT_2) - libm::erf(x_a * FRAC_1_SQRT_2))
        };
        // Monotone erfc keeps masses >= 0; the max guards against a non-monotone ulp.
        let mass = mass.max(0.0);
        *p = mass;
        z += mass;
        (x_a, t_a) = (x_b, t_b);
    }
    if !(z.is_normal() && z > 0.0) {
        return false;
    }
    for p in row.iter_mut() {
        *p /= z;
    }
    true
}

/// Projects scalar targets onto the categorical value head (Farebrother et al. 2024, "Stop
/// Regressing"): `targets.len()` rows of `bins` probabilities, row-major, each summing to 1.
///
/// - `sigma > 0`, HL-Gauss: the target is first clipped into `[v_min, v_max]`; then
///   `p_i = (Φ((e_{i+1}−y)/σ) − Φ((e_i−y)/σ)) / Z` with edges `e_i = v_min + i·w` and
///   `Z = Σ_i (Φ((e_{i+1}−y)/σ) − Φ((e_i−y)/σ))`, which is `Φ((e_n−y)/σ) − Φ((e_0−y)/σ)` up to
///   rounding (summing the bins makes each row sum to 1 to within a few ulps). Each bin's mass is
///   computed from `erfc` on the tail side (or `erf` for the bin containing `y`), so far-tail bins
///   keep their relative accuracy instead of being differences of values near 1.
/// - `sigma = 0`, two-hot: the target is clipped into `[c_0, c_{n−1}]` (the outer bin centres) and
///   split between the two centres around it in proportion to proximity, so
///   [`categorical_expectation`] of the row returns the clipped target.
///
/// Errors: as [`bin_centers`]; `targets` empty, `targets[i]` not finite; `sigma` negative or not
/// finite, or so much wider than the support that the normalising mass underflows; an output
/// larger than `usize` (`targets`).
pub fn categorical_projection(targets: &[f64], v_min: f64, v_max: f64, bins: u32, sigma: f64) -> Result<Vec<f64>> {
    let support = Support::new(v_min, v_max, bins)?;
    non_empty("targets", targets)?;
    finite_slice("targets", targets)?;
    if !(sigma.is_finite() && sigma >= 0.0) {
        return Err(Error::input("sigma", format!("must be finite and >= 0, got {sigma}")));
    }
    let Some(size) = targets.len().checked_mul(support.bins) else {
        return Err(Error::input("targets", "targets.len() × bins overflows usize"));
    };
    let mut out = vec![0.0; size];
    if sigma == 0.0 {
        let centers = support.centers();
        for (row, &y) in out.chunks_exact_mut(support.bins).zip(targets) {
            two_hot(row, y, &centers);
        }
    } else {
        for (row, &y) in out.chunks_exact_mut(support.bins).zip(targets) {
            let y = y.max(support.v_min).min(support.v_max);
            if !hl_gauss(row, y, &support, sigma) {
                return Err(Error::input("sigma", "too wide for the support: the normalising mass underflows"));
            }
        }
    }
    Ok(out)
}

/// Expected value `Σ_i p_i c_i` of each row of `probs` (row-major, `bins` per row) over the bin
/// centres. Rows need not be normalised (the sum is not divided by `Σ p_i`), as
/// `rlax.transform_from_2hot`.
///
/// Errors: as [`bin_centers`]; `probs` empty or not a multiple of `bins` long; `probs[i]`
/// negative or not finite.
pub fn categorical_expectation(probs: &[f64], v_min: f64, v_max: f64, bins: u32) -> Result<Vec<f64>> {
    let support = Support::new(v_min, v_max, bins)?;
    non_empty("probs", probs)?;
    if !probs.len().is_multiple_of(support.bins) {
        return Err(Error::input(
            "probs",
            format!("length {} is not a multiple of bins = {}", probs.len(), support.bins),
        ));
    }
    if let Some(i) = probs.iter().position(|&p| !(p.is_finite() && p >= 0.0)) {
        return Err(Error::input(format!("probs[{i}]"), format!("must be finite and >= 0, got {}", probs[i])));
    }
    let centers = support.centers();
    Ok(probs
        .chunks_exact(support.bins)
        .map(|row| row.iter().zip(&centers).fold(0.0, |acc, (&p, &c)| acc + p * c))
        .collect())
}

// ---------------------------------------------------------------------------------------------
// Best-of-N
// ---------------------------------------------------------------------------------------------

/// Index of the best of N candidate action chunks by critic value: the argmax of `q`, ties going
/// to the lowest index.
///
/// Errors: `q` empty or longer than `u32::MAX`; `q[i]` NaN or infinite (a broken critic must
/// not silently pick a candidate).
pub fn best_of_n(q: &[f64]) -> Result<u32> {
    non_empty("q", q)?;
    finite_slice("q", q)?;
    let mut best = 0;
    for (i, &v) in q.iter().enumerate().skip(1) {
        if v > q[best] {
            best = i;
        }
    }
    u32::try_from(best).map_err(|_| Error::input("q", "more than u32::MAX candidates"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::string::ToString;
    use proptest::prelude::*;

    use crate::error::invalid_input_field as field;

    #[test]
    fn chunk_rewards_basic() {
        let c = chunk_rewards(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.5, 2, false).unwrap();
        assert_eq!(c.sums, [2.0, 5.0, 5.0]);
        assert_eq!(c.discounts, [0.25, 0.25, 0.5]);
        let c = chunk_rewards(&[0.0, 0.0, 1.0], 0.9, 4, true).unwrap();
        assert_eq!(c.sums.len(), 1);
        assert!((c.sums[0] - 0.81).abs() < 1e-15);
        assert_eq!(c.discounts, [0.0]);
    }

    #[test]
    fn chunk_rewards_errors() {
        assert_eq!(field(chunk_rewards(&[], 0.9, 1, false)), "rewards");
        assert_eq!(field(chunk_rewards(&[0.0, f64::NAN], 0.9, 1, false)), "rewards[1]");
        assert_eq!(field(chunk_rewards(&[0.0], 1.5, 1, false)), "gamma");
        assert_eq!(field(chunk_rewards(&[0.0], f64::NAN, 1, false)), "gamma");
        assert_eq!(field(chunk_rewards(&[0.0], 0.9, 0, false)), "h");
    }

    #[test]
    fn lambda_returns_errors() {
        let ok = [0.0, 1.0];
        assert_eq!(field(lambda_returns(&[], &[], &[], 0.5)), "rewards");
        assert_eq!(field(lambda_returns(&ok, &[1.0], &ok, 0.5)), "discounts");
        assert_eq!(field(lambda_returns(&ok, &ok, &[1.0, 2.0, 3.0], 0.5)), "values");
        assert_eq!(field(lambda_returns(&ok, &ok, &ok, -0.1)), "lambda");
        assert_eq!(field(lambda_returns(&ok, &ok, &ok, f64::NAN)), "lambda");
        assert_eq!(field(lambda_returns(&[0.0, f64::INFINITY], &ok, &ok, 0.5)), "rewards[1]");
        assert_eq!(field(lambda_returns(&ok, &[0.5, 1.0 + 1e-12], &ok, 0.5)), "discounts[1]");
        assert_eq!(field(lambda_returns(&ok, &[-0.0, -1e-300], &ok, 0.5)), "discounts[1]");
        assert_eq!(field(lambda_returns(&ok, &[f64::NAN, 0.5], &ok, 0.5)), "discounts[0]");
        assert_eq!(field(lambda_returns(&ok, &ok, &[f64::NAN, 0.0], 0.5)), "values[0]");
        // The first bad field in argument order wins.
        assert_eq!(field(lambda_returns(&[f64::NAN, 0.0], &[2.0, 0.0], &ok, 0.5)), "rewards[0]");
        // Odd length (the unpaired first step) and an infinite value hidden by d = 0, λ = 1.
        assert_eq!(field(lambda_returns(&[0.0; 3], &[0.0; 3], &[f64::INFINITY, 0.0, 0.0], 1.0)), "values[0]");
        assert_eq!(field(lambda_returns(&[0.0; 3], &[0.0; 3], &[0.0, 0.0, f64::INFINITY], 1.0)), "values[2]");
        assert_eq!(field(lambda_returns(&[0.0; 3], &[1.0, 1.0, 1.5], &[0.0; 3], 0.5)), "discounts[2]");
        // Finite inputs whose returns overflow.
        let big = [f64::MAX, f64::MAX];
        assert_eq!(field(lambda_returns(&big, &[1.0, 1.0], &big, 0.5)), "rewards");
        let mut out = [0.0; 3];
        assert_eq!(field(lambda_returns_into(&mut out, &ok, &ok, &ok, 0.5)), "out");
        let mut out = [0.0; 2];
        lambda_returns_into(&mut out, &[1.0, 2.0], &[0.5, 0.5], &[4.0, 8.0], 0.0).unwrap();
        assert_eq!(out, [3.0, 6.0]);
    }

    #[test]
    fn n_step_errors() {
        let ok = [0.0, 1.0];
        assert_eq!(field(n_step_returns(&[], &[], &[], 1)), "rewards");
        assert_eq!(field(n_step_returns(&ok, &ok, &ok, 0)), "n");
        assert_eq!(field(n_step_returns(&ok, &[1.0], &ok, 1)), "discounts");
        assert_eq!(field(n_step_returns(&ok, &ok, &[0.0], 1)), "values");
        assert_eq!(field(n_step_returns(&[f64::NAN, 0.0], &ok, &ok, 1)), "rewards[0]");
        assert_eq!(field(n_step_returns(&ok, &[0.0, 2.0], &ok, 1)), "discounts[1]");
        assert_eq!(field(n_step_returns(&ok, &ok, &[0.0, f64::NEG_INFINITY], 1)), "values[1]");
    }

    #[test]
    fn n_step_small() {
        // r = 1 everywhere, d = 0.5, v = 10: G_0^(2) = 1 + .5(1 + .5·10) = 4.
        let g = n_step_returns(&[1.0; 4], &[0.5; 4], &[10.0; 4], 2).unwrap();
        assert_eq!(g, [4.0, 4.0, 4.0, 6.0]);
        let g = n_step_returns(&[1.0, 2.0], &[1.0, 1.0], &[0.0, 5.0], 100).unwrap();
        assert_eq!(g, [8.0, 7.0]);
    }

    #[test]
    fn schedule_values_and_errors() {
        let lin = LambdaSchedule::Linear { start: 0.9, anneal_steps: 10 };
        assert_eq!(lin.at(0).unwrap(), 0.9);
        assert!((lin.at(5).unwrap() - 0.45).abs() < 1e-15);
        assert_eq!(lin.at(10).unwrap(), 0.0);
        assert_eq!(lin.at(u64::MAX).unwrap(), 0.0);
        let cos = LambdaSchedule::Cosine { start: 1.0, anneal_steps: 4 };
        assert_eq!(cos.at(0).unwrap(), 1.0);
        assert!((cos.at(2).unwrap() - 0.5).abs() < 1e-15);
        assert_eq!(cos.at(4).unwrap(), 0.0);
        assert_eq!(cos.at(1000).unwrap(), 0.0);
        for bad in [-0.1, 1.1, f64::NAN, f64::INFINITY] {
            let s = LambdaSchedule::Cosine { start: bad, anneal_steps: 4 };
            assert_eq!(field(lambda_schedule(0, &s)), "schedule.start");
        }
        let s = LambdaSchedule::Linear { start: 0.5, anneal_steps: 0 };
        assert_eq!(field(lambda_schedule(0, &s)), "schedule.anneal_steps");
    }

    #[test]
    fn expectile_values_and_errors() {
        assert_eq!(expectile_weights(&[-1.0, 0.0, 2.0], 0.7).unwrap(), [1.0 - 0.7, 0.7, 0.7]);
        let l = expectile_loss(&[-1.0, 0.0, 2.0], 0.7).unwrap();
        assert!((l - (0.3 + 0.7 * 4.0) / 3.0).abs() < 1e-15);
        assert_eq!(field(expectile_weights(&[], 0.7)), "diffs");
        assert_eq!(field(expectile_loss(&[1.0, f64::NAN], 0.7)), "diffs[1]");
        for tau in [0.0, 1.0, -0.5, f64::NAN] {
            assert_eq!(field(expectile_weights(&[1.0], tau)), "tau");
            assert_eq!(field(expectile_loss(&[1.0], tau)), "tau");
        }
        assert_eq!(field(expectile_loss(&[1e200], 0.5)), "diffs");
    }

    #[test]
    fn categorical_errors() {
        assert_eq!(field(bin_centers(f64::NAN, 1.0, 4)), "v_min");
        assert_eq!(field(bin_centers(0.0, f64::INFINITY, 4)), "v_max");
        assert_eq!(field(bin_centers(1.0, 1.0, 4)), "v_max");
        assert_eq!(field(bin_centers(2.0, 1.0, 4)), "v_max");
        assert_eq!(field(bin_centers(-f64::MAX, f64::MAX, 4)), "v_max");
        assert_eq!(field(bin_centers(0.0, 1.0, 1)), "bins");
        assert_eq!(field(bin_centers(0.0, 1.0, MAX_BINS + 1)), "bins");
        assert_eq!(field(bin_centers(1.0, 1.0 + 4.0 * f64::EPSILON, 64)), "bins");
        assert_eq!(field(categorical_projection(&[], 0.0, 1.0, 4, 0.1)), "targets");
        assert_eq!(field(categorical_projection(&[0.0, f64::NAN], 0.0, 1.0, 4, 0.1)), "targets[1]");
        assert_eq!(field(categorical_projection(&[0.0], 0.0, 1.0, 1, 0.1)), "bins");
        for s in [-1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(field(categorical_projection(&[0.0], 0.0, 1.0, 4, s)), "sigma");
        }
        assert_eq!(field(categorical_projection(&[0.0], 0.0, 1e-300, 4, 1e300)), "sigma");
        assert_eq!(field(categorical_expectation(&[], 0.0, 1.0, 4)), "probs");
        assert_eq!(field(categorical_expectation(&[0.5; 6], 0.0, 1.0, 4)), "probs");
        assert_eq!(field(categorical_expectation(&[0.5, -0.1, 0.3, 0.3], 0.0, 1.0, 4)), "probs[1]");
        assert_eq!(field(categorical_expectation(&[0.5, 0.1, f64::NAN, 0.3], 0.0, 1.0, 4)), "probs[2]");
        assert_eq!(field(categorical_expectation(&[0.25; 4], 0.0, 0.0, 4)), "v_max");
    }

    #[test]
    fn bin_centers_small() {
        assert_eq!(bin_centers(0.0, 1.0, 4).unwrap(), [0.125, 0.375, 0.625, 0.875]);
    }

    #[test]
    fn two_hot_small() {
        let p = categorical_projection(&[0.5, -3.0, 3.0, 0.375], 0.0, 1.0, 4, 0.0).unwrap();
        assert_eq!(&p[0..4], &[0.0, 0.5, 0.5, 0.0]);
        assert_eq!(&p[4..8], &[1.0, 0.0, 0.0, 0.0]);
        assert_eq!(&p[8..12], &[0.0, 0.0, 0.0, 1.0]);
        assert_eq!(&p[12..16], &[0.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn hl_gauss_far_tail_is_accurate() {
        // y at the left end, σ = w/4: the last bins are ~40σ away; their mass must be tiny and
        // positive (a Φ difference near 1 would give exactly 0).
        let p = categorical_projection(&[0.0], 0.0, 10.0, 10, 0.25).unwrap();
        assert!(p.iter().all(|&x| x >= 0.0));
        assert!(p[9] > 0.0 && p[9] < 1e-280);
        // Bin 1: [1, 2] → Φ(8) − Φ(4) ≈ Q(4) normalised by ≈ ½.
        let q4 = 0.5 * libm::erfc(4.0 * FRAC_1_SQRT_2) - 0.5 * libm::erfc(8.0 * FRAC_1_SQRT_2);
        assert!((p[1] / (q4 / 0.5) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn best_of_n_values_and_errors() {
        assert_eq!(best_of_n(&[1.0]).unwrap(), 0);
        assert_eq!(best_of_n(&[1.0, 3.0, 2.0, 3.0]).unwrap(), 1);
        assert_eq!(best_of_n(&[-0.0, 0.0]).unwrap(), 0);
        assert_eq!(field(best_of_n(&[])), "q");
        assert_eq!(field(best_of_n(&[1.0, f64::NAN])), "q[1]");
        assert_eq!(field(best_of_n(&[f64::INFINITY, 1.0])), "q[0]");
    }

    #[test]
    fn errors_are_displayable() {
        let e = lambda_returns(&[0.0], &[2.0], &[0.0], 0.5).unwrap_err();
        assert!(e.to_string().contains("discounts[0]"));
    }

    fn finite() -> impl Strategy<Value = f64> {
        -100.0..100.0f64
    }

    proptest! {
        #[test]
        fn projection_rows_are_distributions(
            ys in proptest::collection::vec(-20.0..20.0f64, 1..8),
            lo in -10.0..0.0f64, span in 0.1..20.0f64, bins in 2u32..80,
            sigma_rel in prop_oneof![Just(0.0), 1e-3..10.0f64],
        ) {
            let hi = lo + span;
            let sigma = sigma_rel * span / f64::from(bins);
            let p = categorical_projection(&ys, lo, hi, bins, sigma).unwrap();
            for row in p.chunks_exact(bins as usize) {
                prop_assert!(row.iter().all(|x| (0.0..=1.0).contains(x)));
                let s: f64 = row.iter().sum();
                prop_assert!((s - 1.0).abs() < 1e-13, "row sums to {}", s);
            }
        }

        #[test]
        fn two_hot_expectation_is_clipped_target(
            y in -20.0..20.0f64, lo in -10.0..0.0f64, span in 0.1..20.0f64, bins in 2u32..200,
        ) {
            let hi = lo + span;
            let p = categorical_projection(&[y], lo, hi, bins, 0.0).unwrap();
            prop_assert!(p.iter().filter(|&&x| x != 0.0).count() <= 2);
            let e = categorical_expectation(&p, lo, hi, bins).unwrap()[0];
            let c = bin_centers(lo, hi, bins).unwrap();
            let clipped = y.max(c[0]).min(c[bins as usize - 1]);
            prop_assert!((e - clipped).abs() <= 1e-13 * (1.0 + clipped.abs()), "{} vs {}", e, clipped);
        }

        #[test]
        fn lambda_zero_is_one_step(
            rdv in proptest::collection::vec((finite(), 0.0..=1.0f64, finite()), 1..50),
        ) {
            let r: Vec<f64> = rdv.iter().map(|x| x.0).collect();
            let d: Vec<f64> = rdv.iter().map(|x| x.1).collect();
            let v: Vec<f64> = rdv.iter().map(|x| x.2).collect();
            let g = lambda_returns(&r, &d, &v, 0.0).unwrap();
            let one = n_step_returns(&r, &d, &v, 1).unwrap();
            for t in 0..r.len() {
                prop_assert_eq!(g[t], r[t] + d[t] * v[t]);
                prop_assert_eq!(one[t], g[t]);
            }
        }

        #[test]
        fn lambda_one_is_n_step_to_the_end(
            rdv in proptest::collection::vec((finite(), 0.0..=1.0f64, finite()), 1..50),
        ) {
            let r: Vec<f64> = rdv.iter().map(|x| x.0).collect();
            let d: Vec<f64> = rdv.iter().map(|x| x.1).collect();
            let v: Vec<f64> = rdv.iter().map(|x| x.2).collect();
            let g = lambda_returns(&r, &d, &v, 1.0).unwrap();
            let full = n_step_returns(&r, &d, &v, r.len() as u32).unwrap();
            let scale = 1.0 + r.iter().map(|x| x.abs()).sum::<f64>() + v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            for t in 0..r.len() {
                prop_assert!((g[t] - full[t]).abs() <= 1e-13 * scale, "{} vs {}", g[t], full[t]);
            }
        }

        #[test]
        fn lambda_returns_name_any_bad_element(
            rdv in proptest::collection::vec((finite(), prop_oneof![Just(0.0), Just(1.0), 0.0..=1.0f64], finite()), 1..12),
            at in 0usize..12, bad in 0usize..8, lambda in prop_oneof![Just(0.0), Just(0.5), Just(1.0)],
        ) {
            let (mut r, mut d, mut v): (Vec<f64>, Vec<f64>, Vec<f64>) =
                (rdv.iter().map(|x| x.0).collect(), rdv.iter().map(|x| x.1).collect(), rdv.iter().map(|x| x.2).collect());
            let at = at % r.len();
            let want = match bad {
                0 => { r[at] = f64::NAN; "rewards" }
                1 => { r[at] = f64::NEG_INFINITY; "rewards" }
                2 => { v[at] = f64::NAN; "values" }
                3 => { v[at] = f64::INFINITY; "values" }
                4 => { v[at] = f64::NEG_INFINITY; "values" }
                5 => { d[at] = 1.0 + f64::EPSILON; "discounts" }
                6 => { d[at] = -f64::MIN_POSITIVE; "discounts" }
                _ => { d[at] = f64::NAN; "discounts" }
            };
            prop_assert_eq!(field(lambda_returns(&r, &d, &v, lambda)), format!("{want}[{at}]"));
        }

        #[test]
        fn best_of_n_is_first_max(q in proptest::collection::vec(prop_oneof![Just(1.0), finite()], 1..40)) {
            let i = best_of_n(&q).unwrap() as usize;
            prop_assert!(q.iter().all(|&x| x <= q[i]));
            prop_assert!(q[..i].iter().all(|&x| x < q[i]));
        }

        #[test]
        fn schedule_is_monotone_in_unit_interval(start in 0.0..=1.0f64, n in 1u64..1000, s in 0u64..2000) {
            for sch in [LambdaSchedule::Linear { start, anneal_steps: n }, LambdaSchedule::Cosine { start, anneal_steps: n }] {
                let a = sch.at(s).unwrap();
                let b = sch.at(s + 1).unwrap();
                prop_assert!((0.0..=start).contains(&a) && b <= a);
                if s >= n { prop_assert_eq!(a, 0.0); }
            }
        }
    }
}
