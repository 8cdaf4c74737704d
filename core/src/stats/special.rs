//! Special functions behind [`super`]: Stirling corrections, binomial and hypergeometric
//! masses, the regularized incomplete beta function and its inverse, and the normal and
//! Student-t distributions.
//!
//! Everything that can overflow is computed in log space, so counts up to 2^40 (and beyond) and
//! probabilities down to the subnormal range work. Each function states its accuracy as
//! measured by the unit tests in `tests.rs` over the fixture grids of
//! `core/fixtures/stats.json` (a, b from 1e-3 to 1e5, x from 1e-300 to 1 − 1e-12, df from 1 to
//! 1e6 including non-integer df, tails down to 1e-20 and below, binomial n up to 2·10^9) against
//! scipy 1.16 — or, where scipy itself is less accurate (`stdtrit`, Boost's binomial at large n),
//! against Boost's incomplete-beta inverse or 60-digit decimal references — and, for the
//! incomplete beta, against a 50-digit mpmath evaluation during development.
//!
//! Design:
//! - Masses use Loader's saddle-point form (Loader 2000, "Fast and accurate computation of
//!   binomial probabilities"; R's `dbinom`): `stirlerr` + `bd0` instead of differences of huge
//!   `ln Γ` values, with the products `n·p` formed exactly, so a mass at n = 2·10^9 keeps ~1e-12
//!   where `lgamma(n+1) − lgamma(k+1) − …` (scipy's `binom.logpmf`) loses six digits.
//! - The incomplete beta is the classical continued fraction (Numerical Recipes' `betacf`,
//!   modified Lentz) times the prefactor `x^a (1−x)^b / B(a,b)` from the same saddle-point form;
//!   when the fraction's value is large its double evaluation cancels, and it is redone in
//!   double-double arithmetic. Both `I` and `1 − I` are returned, the side the fraction computes
//!   (the smaller one, except for a or b < 1 near the switch) to full relative precision.
//! - The inverse solves in the logit `v = ln(x / (1−x))`, so `x` and `1 − x` both come out with
//!   full relative precision even when one is 1e-300: Halley steps on `ln I − ln p` (or the
//!   complement), safeguarded by a bisection bracket so it always terminates.

use libm::{erfc, exp, lgamma_r, log, log1p, sqrt};

/// ln √(2π).
const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;
/// ln 2π.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The Stirling-series remainder `ln Γ(x) − [(x − ½) ln x − x + ln √(2π)]` for `x > 0`
/// (Loader's `stirlerr`; equal to R's `lgammacor`).
///
/// For `x ≥ 10` the asymptotic series to the B₁₆ term (truncation error < 2e-18 absolute); below
/// that `lgamma` minus the closed form (absolute error < 6e-15, which is what matters: it enters
/// probabilities through `exp`).
pub(crate) fn stirlerr(x: f64) -> f64 {
    if x < 10.0 {
        let (lg, _) = lgamma_r(x);
        return lg - (x - 0.5) * log(x) + x - LN_SQRT_2PI;
    }
    const C: [f64; 8] = [
        1.0 / 12.0,
        1.0 / 360.0,
        1.0 / 1260.0,
        1.0 / 1680.0,
        1.0 / 1188.0,
        691.0 / 360_360.0,
        1.0 / 156.0,
        3617.0 / 122_400.0,
    ];
    let r = 1.0 / x;
    let r2 = r * r;
    r * (C[0] - r2 * (C[1] - r2 * (C[2] - r2 * (C[3] - r2 * (C[4] - r2 * (C[5] - r2 * (C[6] - r2 * C[7])))))))
}

/// `a + b` exactly as `(sum, error)` (Knuth's TwoSum).
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

/// `a · b` exactly as `(product, error)` (Dekker's TwoProduct with Veltkamp splitting, so no FMA
/// is needed; valid for |a|, |b| < 1e300).
fn two_prod(a: f64, b: f64) -> (f64, f64) {
    const SPLIT: f64 = 134_217_729.0; // 2^27 + 1
    let split = |v: f64| {
        let c = SPLIT * v;
        let hi = c - (c - v);
        (hi, v - hi)
    };
    let p = a * b;
    let (ah, al) = split(a);
    let (bh, bl) = split(b);
    (p, ((ah * bh - p) + ah * bl + al * bh) + al * bl)
}

/// Loader's deviance term `bd0(x, m) = x ln(x/m) + m − x ≥ 0` for `x, m > 0`, with `m` given as
/// an unevaluated sum `m_hi + m_lo` (so that `x − m` is exact when `m` is a product like `n·p`:
/// at n = 1e9 the rounding of `n·p` alone would cost ~1e-11 in the mass) and `ln_m = ln m`
/// supplied by the caller (so `m` may underflow). Uses the series in `(x−m)/(x+m)` when the two
/// are within 10% of each other, where the closed form would cancel catastrophically.
fn bd0(x: f64, m_hi: f64, m_lo: f64, ln_m: f64) -> f64 {
    let d = (x - m_hi) - m_lo;
    let sum = x + m_hi;
    if d.abs() < 0.1 * sum {
        let mut v = d / sum;
        let mut s = d * v;
        if s.abs() < f64::MIN_POSITIVE {
            return s;
        }
        let mut ej = 2.0 * x * v;
        v *= v;
        let mut j = 1.0;
        while j < 2000.0 {
            ej *= v;
            let s1 = s + ej / (2.0 * j + 1.0);
            if s1 == s {
                return s1;
            }
            s = s1;
            j += 1.0;
        }
        return s;
    }
    let ratio = x / m_hi;
    let l = if m_hi >= f64::MIN_POSITIVE && ratio.is_finite() { log(ratio) - m_lo / m_hi } else { log(x) - ln_m };
    x * l - d
}

/// ln of the binomial-type mass `Γ(n+1)/(Γ(k+1)Γ(n−k+1)) p^k q^(n−k)` with `n = k + nk` (exact:
/// integers below 2^53) for `k, nk > 0`, given `p + q = 1` and their logarithms (so whichever of
/// p, q is tiny keeps full precision). Loader's saddle-point form.
fn ln_dbinom_raw(k: f64, nk: f64, p: f64, q: f64, ln_p: f64, ln_q: f64) -> f64 {
    let n = k + nk;
    let ln_n = log(n);
    let (np, np_lo) = two_prod(n, p);
    let (nq, nq_lo) = two_prod(n, q);
    let lc =
        stirlerr(n) - stirlerr(k) - stirlerr(nk) - bd0(k, np, np_lo, ln_n + ln_p) - bd0(nk, nq, nq_lo, ln_n + ln_q);
    // ln(k (n−k) / n), without cancelling ln(nk) against ln(n).
    let lf = if k <= nk { log(k) + log1p(-k / n) } else { log(nk) + log1p(-nk / n) };
    lc - 0.5 * (LN_2PI + lf)
}

/// ln of the binomial pmf `P(X = k)`, `X ~ Bin(n, p)`, with `q = 1 − p` and the logs of both
/// supplied; `−∞` outside the support. Absolute error of the log (≈ relative error of the mass)
/// ≤ 7.4e-13 at n = 2·10^9, ~1e-15 for n ≤ 10^5 (against 50-digit references).
pub(crate) fn binom_ln_pmf(k: u64, n: u64, p: f64, q: f64, ln_p: f64, ln_q: f64) -> f64 {
    if k > n {
        return f64::NEG_INFINITY;
    }
    if p == 0.0 {
        return if k == 0 { 0.0 } else { f64::NEG_INFINITY };
    }
    if q == 0.0 {
        return if k == n { 0.0 } else { f64::NEG_INFINITY };
    }
    let nf = n as f64;
    if k == 0 {
        return nf * ln_q;
    }
    if k == n {
        return nf * ln_p;
    }
    ln_dbinom_raw(k as f64, (n - k) as f64, p, q, ln_p, ln_q)
}

/// ln of the hypergeometric pmf: the probability of `x` white balls when drawing `draws` balls
/// without replacement from `white` white and `black` black ones (scipy's
/// `hypergeom.pmf(x, white + black, white, draws)`). Loader's form via three binomial masses
/// (as R's `dhyper`); `−∞` outside the support. Absolute error of the log ≤ 4e-15 up to totals
/// of 10^9 (against 50-digit references).
pub(crate) fn hyper_ln_pmf(x: u64, white: u64, black: u64, draws: u64) -> f64 {
    let total = white + black;
    if x > white || x > draws || draws > total || draws - x > black {
        return f64::NEG_INFINITY;
    }
    if draws == 0 || draws == total {
        return 0.0;
    }
    // Any p ∈ (0, 1) gives the same value (the powers of p and q cancel between the three
    // masses); p = draws/total keeps the three near their modes. ln p and ln q are taken from
    // whichever of p, q is below ½, so that ln of the one near 1 is not rounded (at n = 1e9 a
    // rounded ln q times n would cost ~1e-7).
    let tf = total as f64;
    let p = draws as f64 / tf;
    let q = (total - draws) as f64 / tf;
    let (ln_p, ln_q) = if p <= 0.5 { (log(p), log1p(-p)) } else { (log1p(-q), log(q)) };
    binom_ln_pmf(x, white, p, q, ln_p, ln_q) + binom_ln_pmf(draws - x, black, p, q, ln_p, ln_q)
        - binom_ln_pmf(draws, total, p, q, ln_p, ln_q)
}

/// `ln Γ(b + a) − ln Γ(b)` for `a < 1`, `b > 0`, to ~1e-16 absolute: the Stirling form with
/// `stirlerr` differences for `b ≥ 10` (no two large log-gammas cancel), shifted up by the
/// recurrence `Γ(z+1) = zΓ(z)` below that.
fn ln_gamma_shift(b: f64, a: f64) -> f64 {
    let mut b = b;
    let mut acc = 0.0;
    while b < 10.0 {
        acc -= log1p(a / b);
        b += 1.0;
    }
    // (b+a−½)ln(b+a) − (b+a) − [(b−½)ln b − b] + stirlerr(b+a) − stirlerr(b)
    acc + (b - 0.5) * log1p(a / b) + a * log(b + a) - a + (stirlerr(b + a) - stirlerr(b))
}

/// `ln D` with `D = x^a y^b / B(a, b)`, `y = 1 − x`, the common prefactor of the incomplete beta
/// function and (divided by `x y`) the beta density, to ~1e-15 absolute.
///
/// - `min(a, b) ≥ 1`: the saddle-point form `ab/(a+b) · dbinom(a; a+b, x)` (Loader), which stays
///   accurate for `a, b` up to ~1e12 where `a ln x + b ln y − ln B(a,b)` would cancel; the
///   products `(a+b)·x`, `(a+b)·y` are formed exactly.
/// - otherwise (say `a < 1`): `ln a + a ln x + b ln y − ln Γ(1+a) + [ln Γ(a+b) − ln Γ(b)]`,
///   where nothing large cancels (Loader's `stirlerr(a)` would carry ~2e-15 of rounding from
///   `ln a` at a = 1e-3).
///
/// Returns `ln(D / p)` with `p = a` if `over_a`, else `p = b` — the form the continued fraction
/// needs — so that a tiny `p` is not added and subtracted again as `ln p`.
fn ln_beta_prefactor(a: f64, b: f64, x: f64, y: f64, ln_x: f64, ln_y: f64, over_a: bool) -> f64 {
    if a < 1.0 || b < 1.0 {
        let (s, l, ln_s, ln_l) = if a <= b { (a, b, ln_x, ln_y) } else { (b, a, ln_y, ln_x) };
        // ln(D/s) = s ln(x_s) + l ln(x_l) − ln Γ(1+s) + ln Γ(l+s) − ln Γ(l).
        let ln_d_over_s = s * ln_s + l * ln_l - lgamma_r(1.0 + s).0 + ln_gamma_shift(l, s);
        let over_s = over_a == (a <= b);
        return if over_s { ln_d_over_s } else { ln_d_over_s + (log(s) - log(l)) };
    }
    // D = ab/(a+b) · Γ(a+b+1)/(Γ(a+1)Γ(b+1)) x^a y^b.
    let (n, n_lo) = two_sum(a, b);
    let ln_n = log(n);
    let (nx, nx_lo) = two_prod(n, x);
    let (ny, ny_lo) = two_prod(n, y);
    let lc = stirlerr(n)
        - stirlerr(a)
        - stirlerr(b)
        - bd0(a, nx, nx_lo + n_lo * x, ln_n + ln_x)
        - bd0(b, ny, ny_lo + n_lo * y, ln_n + ln_y);
    let l_ab_n = if a <= b { log(a) + log1p(-a / n) } else { log(b) + log1p(-b / n) };
    lc + 0.5 * l_ab_n - LN_SQRT_2PI - log(if over_a { a } else { b })
}

/// The regularized incomplete beta function and its complement, with logarithms.
#[derive(Clone, Copy, Debug)]
pub(crate) struct IncBeta {
    /// `I_x(a, b)`.
    pub i: f64,
    /// `1 − I_x(a, b)`.
    pub ic: f64,
    /// `ln I_x(a, b)` (finite even when `i` underflows).
    pub ln_i: f64,
    /// `ln (1 − I_x(a, b))`.
    pub ln_ic: f64,
    /// `ln(x^a (1−x)^b / B(a,b))`, i.e. ln of `dI/dv` for the logit `v = ln(x/(1−x))`.
    pub ln_d: f64,
}

/// Evaluates the continued fraction for `I_x(a,b)` (Numerical Recipes `betacf`, modified Lentz)
/// in double precision, given `x` and `y = 1 − x` separately. Returns its value `cf`, with
/// `I_x(a,b) = x^a y^b / (a B(a,b)) · cf`. Absolute error ~eps · cf (see [`beta_cf_dd`]).
fn beta_cf(a: f64, b: f64, x: f64, y: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let guard = |v: f64| if v.abs() < TINY { TINY } else { v };
    let qab = a + b;
    let qap = a + 1.0;
    let qam = a - 1.0;
    // m = 0 term 1 − (a+b)x/(a+1), written as (a·y + 1 − b·x)/(a+1) so that it does not cancel
    // for x → 1.
    let mut d = 1.0 / guard((a * y + (1.0 - b * x)) / qap);
    let mut c = 1.0f64;
    let mut h = d;
    // The cap only guards against breakdown; convergence takes O(10–1000) steps.
    let mut m = 1.0;
    while m < 1e7 {
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 / guard(1.0 + aa * d);
        c = guard(1.0 + aa / c);
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 / guard(1.0 + aa * d);
        c = guard(1.0 + aa / c);
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() <= 1e-16 || !h.is_finite() {
            break;
        }
        m += 1.0;
    }
    h
}

/// `I_x(a, b)` and its complement for `a, b > 0`, `x ∈ [0, 1]`, given `x`, `y = 1 − x` and both
/// logarithms (the caller keeps whichever of x, y is small exact).
///
/// Accuracy of the smaller tail `P = min(I, 1 − I)`, relative, against a 50-digit reference over
/// the fixture grid (a, b ∈ [1e-3, 1e5], x from 1e-300 to 1 − 1e-12): ≤ 1.6e-15 · |ln P| for
/// deep tails (the rounding of the exponent; P = 8e-171 at a = b = 1e5 is good to 6e-13, where
/// scipy's is off by 7.7e-12) and ≤ 5e-13 otherwise; the larger side is within 1.5e-15
/// absolute (the worst cases are a or b < 1, where the fraction computes the larger side). The
/// binomial CDF at n = 2·10^9 built on it is good to 1.5e-14.
pub(crate) fn inc_beta(a: f64, b: f64, x: f64, y: f64, ln_x: f64, ln_y: f64) -> IncBeta {
    if x <= 0.0 {
        return IncBeta { i: 0.0, ic: 1.0, ln_i: f64::NEG_INFINITY, ln_ic: 0.0, ln_d: f64::NEG_INFINITY };
    }
    if y <= 0.0 {
        return IncBeta { i: 1.0, ic: 0.0, ln_i: 0.0, ln_ic: f64::NEG_INFINITY, ln_d: f64::NEG_INFINITY };
    }
    // Numerical Recipes' switch: I_x(a,b) directly for x < (a+1)/(a+b+2), else 1 − I_y(b,a);
    // far from the switch only the chosen fraction converges. Its double-precision evaluation
    // has an absolute error of about eps · value (the Lentz updates cancel when the value is
    // large — near the centre of large-parameter distributions, value ~ √a, or with unbalanced
    // parameters near the switch: I_x(2, 1e9) at x = 5e-9 via 1 − I_y(1e9, 2) has value 2.4e8).
    // So when the value exceeds 50 the fraction is re-evaluated in double-double arithmetic,
    // which leaves ~1e-16 relative.
    let direct = x * (a + b + 2.0) <= a + 1.0;
    let (p, q, u, w) = if direct { (a, b, x, y) } else { (b, a, y, x) };
    let mut cf = beta_cf(p, q, u, w);
    if !(cf.is_finite() && cf > 0.0 && cf <= 50.0) {
        cf = beta_cf_dd(p, q, u, w);
    }
    let ln_d_over_p = ln_beta_prefactor(a, b, x, y, ln_x, ln_y, direct);
    let ln_d = ln_d_over_p + log(p);
    let ln_p = ln_d_over_p + log(cf);
    let ln_p = if ln_p > 0.0 { 0.0 } else { ln_p }; // rounding above 1; NaN stays NaN
    let pr = exp(ln_p);
    if direct {
        IncBeta { i: pr, ic: 1.0 - pr, ln_i: ln_p, ln_ic: log1p(-pr), ln_d }
    } else {
        IncBeta { i: 1.0 - pr, ic: pr, ln_i: log1p(-pr), ln_ic: ln_p, ln_d }
    }
}

/// A double-double number `hi + lo` (|lo| ≤ ½ ulp(hi)), ~106-bit precision, for
/// [`beta_cf_dd`]. Only what the Lentz iteration needs; inputs must stay below ~1e290 in
/// magnitude (Veltkamp splitting).
#[derive(Clone, Copy, Debug)]
struct Dd {
    hi: f64,
    lo: f64,
}

impl Dd {
    fn new(v: f64) -> Self {
        Dd { hi: v, lo: 0.0 }
    }
    fn norm(hi: f64, lo: f64) -> Self {
        let s = hi + lo;
        Dd { hi: s, lo: lo - (s - hi) }
    }
    fn add(self, o: Dd) -> Dd {
        let (s, e) = two_sum(self.hi, o.hi);
        let (t, f) = two_sum(self.lo, o.lo);
        let d = Dd::norm(s, e + t);
        Dd::norm(d.hi, d.lo + f)
    }
    fn neg(self) -> Dd {
        Dd { hi: -self.hi, lo: -self.lo }
    }
    fn mul(self, o: Dd) -> Dd {
        let (p, e) = two_prod(self.hi, o.hi);
        Dd::norm(p, e + (self.hi * o.lo + self.lo * o.hi))
    }
    fn div(self, o: Dd) -> Dd {
        let q1 = self.hi / o.hi;
        let r = self.add(o.mul(Dd::new(q1)).neg());
        let q2 = r.hi / o.hi;
        let r = r.add(o.mul(Dd::new(q2)).neg());
        let q3 = r.hi / o.hi;
        Dd::norm(q1, q2).add(Dd::new(q3))
    }
    fn to_f64(self) -> f64 {
        self.hi + self.lo
    }
}

/// [`beta_cf`] in double-double arithmetic, with `x` and `y = 1 − x` taken as exactly
/// complementary (the smaller one as given, the larger as `1 −` it, exactly). About 20× the cost
/// of the double version; used only when that one's value is large.
fn beta_cf_dd(a: f64, b: f64, x: f64, y: f64) -> f64 {
    const TINY: f64 = 1e-140;
    let one = Dd::new(1.0);
    let guard = |v: Dd| if v.hi.abs() < TINY { Dd::new(TINY) } else { v };
    let (xd, yd) = if x <= y {
        let (h, l) = two_sum(1.0, -x);
        (Dd::new(x), Dd::norm(h, l))
    } else {
        let (h, l) = two_sum(1.0, -y);
        (Dd::norm(h, l), Dd::new(y))
    };
    let ad = Dd::new(a);
    let bd = Dd::new(b);
    let qab = ad.add(bd);
    let qap = ad.add(one);
    let qam = ad.add(one.neg());
    // m = 0: 1 − (a+b)x/(a+1) = (a·y + 1 − b·x)/(a+1).
    let d0 = guard(ad.mul(yd).add(one).add(bd.mul(xd).neg()).div(qap));
    let mut d = one.div(d0);
    let mut c = one;
    let mut h = d;
    let mut m = 1.0;
    while m < 1e7 {
        let md = Dd::new(m);
        let m2 = Dd::new(2.0 * m);
        let aa = md.mul(bd.add(md.neg())).mul(xd).div(qam.add(m2).mul(ad.add(m2)));
        d = guard(one.add(aa.mul(d)));
        c = guard(one.add(aa.div(c)));
        d = one.div(d);
        h = h.mul(d).mul(c);
        let aa = ad.add(md).mul(qab.add(md)).mul(xd).div(ad.add(m2).mul(qap.add(m2))).neg();
        d = guard(one.add(aa.mul(d)));
        c = guard(one.add(aa.div(c)));
        d = one.div(d);
        let del = d.mul(c);
        h = h.mul(del);
        let dev = del.add(one.neg());
        if dev.hi.abs() <= 1e-19 || !h.hi.is_finite() {
            break;
        }
        m += 1.0;
    }
    h.to_f64()
}

/// `I_x(a, b)` for plain `x` (convenience over [`inc_beta`]); returns `(I, 1 − I)`.
pub(crate) fn beta_inc(a: f64, b: f64, x: f64) -> (f64, f64) {
    let y = 1.0 - x;
    let (ln_x, ln_y) = if x <= 0.5 { (log(x), log1p(-x)) } else { (log1p(-y), log(y)) };
    let r = inc_beta(a, b, x, y, ln_x, ln_y);
    (r.i, r.ic)
}

/// `(x, 1 − x, ln x, ln(1 − x))` for the logit `v = ln(x / (1 − x))`, all to full relative
/// precision.
fn from_logit(v: f64) -> (f64, f64, f64, f64) {
    if v < 0.0 {
        let e = exp(v);
        let l = log1p(e);
        (e / (1.0 + e), 1.0 / (1.0 + e), v - l, -l)
    } else {
        let e = exp(-v);
        let l = log1p(e);
        (1.0 / (1.0 + e), e / (1.0 + e), -l, -v - l)
    }
}

/// A starting logit for the inverse of `I_x(a,b) = p` (`q = 1 − p`): Abramowitz & Stegun 26.5.22
/// when `a, b ≥ 1`, otherwise the two power-law tails (Numerical Recipes §6.4 `invbetai`).
fn inv_beta_guess(a: f64, b: f64, p: f64, q: f64) -> f64 {
    if a >= 1.0 && b >= 1.0 {
        // z with P(Z > z) = p.
        let z = if p <= 0.5 { -normal_quantile(p) } else { normal_quantile(q) };
        let al = (z * z - 3.0) / 6.0;
        let h = 2.0 / (1.0 / (2.0 * a - 1.0) + 1.0 / (2.0 * b - 1.0));
        let w =
            z * sqrt(al + h) / h - (1.0 / (2.0 * b - 1.0) - 1.0 / (2.0 * a - 1.0)) * (al + 5.0 / 6.0 - 2.0 / (3.0 * h));
        // x = a / (a + b e^{2w})  ⇔  logit x = ln a − ln b − 2w.
        log(a) - log(b) - 2.0 * w
    } else {
        let n = a + b;
        let ln_t = a * log(a / n) - log(a);
        let ln_u = b * log(b / n) - log(b);
        // w = t + u in log space.
        let ln_w = if ln_t > ln_u { ln_t + log1p(exp(ln_u - ln_t)) } else { ln_u + log1p(exp(ln_t - ln_u)) };
        if log(p) < ln_t - ln_w {
            // x ≈ (a w p)^(1/a).
            let ln_x = (log(a) + ln_w + log(p)) / a;
            let ln_x = ln_x.min(-1e-300);
            ln_x - log1p(-exp(ln_x))
        } else {
            // 1 − x ≈ (b w q)^(1/b).
            let ln_y = (log(b) + ln_w + log(q)) / b;
            let ln_y = ln_y.min(-1e-300);
            log1p(-exp(ln_y)) - ln_y
        }
    }
}

/// Inverse of the regularized incomplete beta: `x` with `I_x(a,b) = p`, where `q = 1 − p` is
/// given too so that an upper tail can be inverted without rounding (`p ≤ q` targets `ln I`,
/// otherwise `ln(1 − I)`). Returns `(x, 1 − x)`, both to full relative precision.
///
/// Halley iteration on the logit with a bisection safeguard, so it always terminates (≤ 200
/// evaluations, typically 3–6). Relative error of x against `scipy.special.betaincinv` /
/// `betainccinv` (a, b ∈ [1e-3, 1e5], p from 1e-200 to ½, both tails) ≤ 2.8e-13 ·
/// max(1, 1/a, 1/b) — the conditioning `|d ln x / d ln p| ≈ 1/a` of the lower tail dominates for
/// tiny a; backward error `|I(x) − p| / p ≤ 1e-13 + 5e-15 |ln p|` (property test, a, b up to
/// 1e9). Solutions below ~1e-320 come out as ~1e-322 (subnormal floor).
pub(crate) fn inv_inc_beta(a: f64, b: f64, p: f64, q: f64) -> (f64, f64) {
    if p <= 0.0 {
        return (0.0, 1.0);
    }
    if q <= 0.0 {
        return (1.0, 0.0);
    }
    let lower = p <= q;
    let target = if lower { log(p) } else { log(q) };
    // Bracket in logit space; ±740 are representable limits (x or 1 − x ≈ 4e-322).
    let (mut lo, mut hi) = (-740.0f64, 740.0f64);
    let mut v = inv_beta_guess(a, b, p, q);
    if !v.is_finite() {
        v = log(a) - log(b);
    }
    v = v.clamp(lo + 1.0, hi - 1.0);
    let mut last_step = f64::INFINITY;
    for _ in 0..200 {
        let (x, y, ln_x, ln_y) = from_logit(v);
        let r = inc_beta(a, b, x, y, ln_x, ln_y);
        // g increasing in v; g = 0 at the root.
        let (g, g1, g2) = if lower {
            let g1 = exp(r.ln_d - r.ln_i);
            (r.ln_i - target, g1, g1 * (a * y - b * x - g1))
        } else {
            let g1 = exp(r.ln_d - r.ln_ic);
            (target - r.ln_ic, g1, g1 * (a * y - b * x + g1))
        };
        if g == 0.0 || g.is_nan() {
            break;
        }
        if g < 0.0 {
            lo = v;
        } else {
            hi = v;
        }
        let step = if g1 > 0.0 && g1.is_finite() {
            let newton = -g / g1;
            let corr = g * g2 / (2.0 * g1 * g1);
            if corr.is_finite() && corr.abs() < 0.5 { newton / (1.0 - corr) } else { newton }
        } else {
            f64::NAN
        };
        let tol = 2.0 * f64::EPSILON * v.abs().max(1.0);
        if step.abs() <= tol {
            // Converged (checked before the bracket test: a last step this small may round onto
            // the bracket end it came from).
            v += step;
            break;
        }
        let mut next = v + step;
        if !(next > lo && next < hi) {
            next = 0.5 * (lo + hi);
        }
        let moved = (next - v).abs();
        v = next;
        if hi - lo <= tol {
            break;
        }
        // Noise floor: once steps stop shrinking at the 1e-9 level the residual g is rounding
        // (only for tiny a or b, where g' is tiny); further iterations would only dither.
        if moved < 1e-9 * v.abs().max(1.0) && moved > 0.5 * last_step {
            break;
        }
        last_step = moved;
    }
    let (x, y, _, _) = from_logit(v);
    (x, y)
}

/// Standard normal CDF `Φ(x) = erfc(−x/√2)/2` (libm's `erfc`), the same construction as
/// scipy's `ndtr`. Relative error against it ≤ 2e-16 · (1 + x²) over x ∈ [−37, 8] (the rounding
/// of `x/√2` is amplified by x² in the lower tail).
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x * core::f64::consts::FRAC_1_SQRT_2)
}

/// Standard normal quantile `Φ⁻¹(p)` for `p ∈ (0, 1)` (±∞ at 0 and 1): Wichura's AS 241
/// (PPND16, Applied Statistics 37, 1988), coefficients as published. Relative error against
/// `scipy.special.ndtri` ≤ 4.7e-16 (about 2 ulp) over p ∈ [1e-300, 1 − 2^-50].
#[allow(clippy::excessive_precision)]
pub(crate) fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 8] = [
        3.3871328727963666080e0,
        1.3314166789178437745e+2,
        1.9715909503065514427e+3,
        1.3731693765509461125e+4,
        4.5921953931549871457e+4,
        6.7265770927008700853e+4,
        3.3430575583588128105e+4,
        2.5090809287301226727e+3,
    ];
    const B: [f64; 8] = [
        1.0,
        4.2313330701600911252e+1,
        6.8718700749205790830e+2,
        5.3941960214247511077e+3,
        2.1213794301586595867e+4,
        3.9307895800092710610e+4,
        2.8729085735721942674e+4,
        5.2264952788528545610e+3,
    ];
    const C: [f64; 8] = [
        1.42343711074968357734e0,
        4.63033784615654529590e0,
        5.76949722146069140550e0,
        3.64784832476320460504e0,
        1.27045825245236838258e0,
        2.41780725177450611770e-1,
        2.27238449892691845833e-2,
        7.74545014278341407640e-4,
    ];
    const D: [f64; 8] = [
        1.0,
        2.05319162663775882187e0,
        1.67638483018380384940e0,
        6.89767334985100004550e-1,
        1.48103976427480074590e-1,
        1.51986665636164571966e-2,
        5.47593808499534494600e-4,
        1.05075007164441684324e-9,
    ];
    const E: [f64; 8] = [
        6.65790464350110377720e0,
        5.46378491116411436990e0,
        1.78482653991729133580e0,
        2.96560571828504891230e-1,
        2.65321895265761230930e-2,
        1.24266094738807843860e-3,
        2.71155556874348757815e-5,
        2.01033439929228813265e-7,
    ];
    const F: [f64; 8] = [
        1.0,
        5.99832206555887937690e-1,
        1.36929880922735805310e-1,
        1.48753612908506148525e-2,
        7.86869131145613259100e-4,
        1.84631831751005468180e-5,
        1.42151175831644588870e-7,
        2.04426310338993978564e-15,
    ];
    // Horner: c[0] + c[1] r + … + c[7] r^7.
    let poly = |c: &[f64; 8], r: f64| c.iter().rev().fold(0.0, |acc, &k| acc * r + k);
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180625 - q * q;
        return q * poly(&A, r) / poly(&B, r);
    }
    let r = sqrt(-log(if q < 0.0 { p } else { 1.0 - p }));
    let val = if r <= 5.0 { poly(&C, r - 1.6) / poly(&D, r - 1.6) } else { poly(&E, r - 5.0) / poly(&F, r - 5.0) };
    if q < 0.0 { -val } else { val }
}

/// Student-t CDF `P(T ≤ t)` for real `df > 0`, via `I_{df/(df+t²)}(df/2, 1/2)`; both `x` and
/// `1 − x` are formed by division so neither side cancels. Against `scipy.special.stdtr` for
/// df ∈ [1, 1e6] and |t| ≤ 1000: the lower tail (t < 0) to 1.4e-13 relative (at 4e-202; ~1e-15
/// for moderate tails), the upper side (1 − tail) to 4.4e-16 absolute.
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) fn student_t_cdf(t: f64, df: f64) -> f64 {
    if t == 0.0 {
        return 0.5;
    }
    let t2 = t * t;
    let s = df + t2;
    let (x, y) = (df / s, t2 / s);
    let (ln_x, ln_y) = (-log1p(t2 / df), log(y));
    let r = inc_beta(0.5 * df, 0.5, x, y, ln_x, ln_y);
    let tail = 0.5 * r.i;
    if t < 0.0 { tail } else { 1.0 - tail }
}

/// Upper Student-t quantile: `t ≥ 0` with `P(T > t) = tail` for real `df > 0` and
/// `tail ∈ (0, ½]` (so `t` is `stdtrit(df, 1 − tail)` computed without forming `1 − tail`).
///
/// Inverts `I_x(df/2, 1/2) = 2·tail` and returns `√(df (1−x)/x)`. Relative error ≤ 5.3e-15 for
/// df ∈ [1, 1e6] (also non-integer df) and tails from ½ down to 1e-20, against the same quantile
/// computed through Boost's incomplete-beta inverse (`scipy.special.stdtrit` itself is only good
/// to ~4e-11: it returns 1.0000000000134 for the Cauchy quartile, exactly 1); round trip through
/// [`student_t_cdf`] ≤ 1e-12 up to df = 1e12 and tails down to 5.5e-17 (the smallest
/// `(1 − c)/2` for an f64 confidence c < 1). Overflows to ∞ only beyond t ~ 1e160.
pub(crate) fn student_t_upper_quantile(df: f64, tail: f64) -> f64 {
    if tail >= 0.5 {
        return 0.0;
    }
    let p = 2.0 * tail;
    let (x, y) = inv_inc_beta(0.5 * df, 0.5, p, 1.0 - p);
    sqrt(df * y / x)
}

/// Binomial lower CDF `P(X ≤ k)`, `X ~ Bin(n, 1/2)`, via `I_{1/2}(n−k, k+1)`; relative error
/// ≤ 1.5e-14 against 60-digit references for n up to 2·10^9 (the fraction computes the lower tail
/// directly when `k < n/2`). scipy's `binom.cdf` is off by 2.2e-8 at n = 10^9.
pub(crate) fn binom_half_cdf(k: u64, n: u64) -> f64 {
    if k >= n {
        return 1.0;
    }
    let ln_half = -core::f64::consts::LN_2;
    let r = inc_beta((n - k) as f64, (k + 1) as f64, 0.5, 0.5, ln_half, ln_half);
    r.i
}

/// Noncentral Student-t CDF `P(T ≤ t)`, `T = (Z + δ)/√(χ²_df/df)`, for real `df > 0` and finite
/// `δ`: Lenth's AS 243 (Applied Statistics 38, 1989), the Poisson-weighted series of incomplete
/// beta functions `I_x(j + ½, df/2)` and `I_x(j + 1, df/2)`, `x = t²/(t² + df)`, started from
/// [`inc_beta`] and continued by its exact recurrences until the series' own error bound is below
/// 1e-15. For `t < 0` it is `1 − F(−t; df, −δ)`. When `δ²/2` exceeds what `exp(−δ²/2)` can hold
/// (`δ² > 1400`, where the series would start from 0) or `df > 4e5`, the normal approximation
/// of Abramowitz & Stegun 26.7.10 is used instead (as R's `pnt` does). Against scipy 1.16's
/// `nct.cdf` (Boost) over df ∈ [1, 1e3], δ ∈ [−8, 8], t ∈ [−10, 20]: see `tests.rs`.
pub(crate) fn noncentral_t_cdf(t: f64, df: f64, nc: f64) -> f64 {
    let (negative, tt, del) = if t >= 0.0 { (false, t, nc) } else { (true, -t, -nc) };
    if df > 4e5 || del * del > 1400.0 {
        let s = 1.0 / (4.0 * df);
        let z = (tt * (1.0 - s) - del) / sqrt(1.0 + tt * tt * 2.0 * s);
        let f = normal_cdf(z);
        return if negative { 1.0 - f } else { f };
    }
    let mut tnc = 0.0;
    if tt > 0.0 {
        let t2 = tt * tt;
        let sum = t2 + df;
        let (x, y) = (t2 / sum, df / sum);
        let (ln_x, ln_y) = (log(x), -log1p(t2 / df));
        let lambda = del * del;
        let mut p = 0.5 * exp(-0.5 * lambda);
        let mut q = core::f64::consts::FRAC_2_SQRT_PI * core::f64::consts::FRAC_1_SQRT_2 * p * del;
        let mut s = 0.5 - p;
        let mut a = 0.5;
        let b = 0.5 * df;
        let rxb = exp(b * ln_y);
        let odd = inc_beta(a, b, x, y, ln_x, ln_y);
        let mut xodd = odd.i;
        // d/dx-type increment I_x(a, b) − I_x(a + 1, b) = x^a y^b / (a B(a, b)); for a = ½,
        // 2 · x^½ y^b / B(½, b) = 2 · exp(ln_d).
        let mut godd = 2.0 * exp(odd.ln_d);
        let mut xeven = -libm::expm1(b * ln_y);
        let mut geven = b * x * rxb;
        tnc = p * xodd + q * xeven;
        let mut en = 1.0;
        loop {
            a += 1.0;
            xodd -= godd;
            xeven -= geven;
            godd *= x * (a + b - 1.0) / a;
            geven *= x * (a + b - 0.5) / (a + 0.5);
            p *= lambda / (2.0 * en);
            q *= lambda / (2.0 * en + 1.0);
            s -= p;
            en += 1.0;
            tnc += p * xodd + q * xeven;
            let bound = 2.0 * s * (xodd - godd);
            if bound <= 1e-15 || en > 20_000.0 {
                break;
            }
        }
    }
    tnc += normal_cdf(-del);
    let f = tnc.clamp(0.0, 1.0);
    if negative { 1.0 - f } else { f }
}
