//! Unit tests of `stats`: the private special functions against the scipy fixtures (the public
//! API is checked in `core/tests/stats_oracle.rs`), every validation error, degenerate inputs,
//! and property tests.

use super::special;
use super::*;
use alloc::string::String;
use alloc::vec;
use serde_json::Value;
use std::eprintln;

extern crate std;

fn fixtures() -> Value {
    serde_json::from_str(include_str!("../../fixtures/stats.json")).expect("stats.json parses")
}

/// A fixture float (stored as its repr string so that parsing is correctly rounded).
fn num(v: &Value) -> f64 {
    match v {
        Value::String(s) => s.parse().expect("float string"),
        Value::Number(n) => n.as_f64().expect("number"),
        _ => panic!("not a number: {v}"),
    }
}

fn int(v: &Value) -> u64 {
    v.as_u64().expect("integer")
}

fn rel(got: f64, want: f64) -> f64 {
    if got == want { 0.0 } else { (got - want).abs() / want.abs() }
}

/// Tracks the worst error over a set of cases; fails with the offending case.
struct Worst {
    name: &'static str,
    tol: f64,
    max: f64,
    case: String,
    failures: alloc::vec::Vec<String>,
}

impl Worst {
    fn new(name: &'static str, tol: f64) -> Self {
        Worst { name, tol, max: 0.0, case: String::new(), failures: vec![] }
    }
    fn check(&mut self, err: f64, case: impl FnOnce() -> String) {
        let bad = err.is_nan() || err > self.tol;
        if err > self.max || err.is_nan() || bad {
            let c = case();
            if err > self.max || err.is_nan() {
                self.max = if err.is_nan() { f64::INFINITY } else { err };
                self.case = c.clone();
            }
            if bad {
                self.failures.push(format!("err {err:.3e} > {:.1e}: {c}", self.tol));
            }
        }
    }
    fn finish(self) {
        eprintln!("{}: max error {:.3e} (tolerance {:.1e}) at {}", self.name, self.max, self.tol, self.case);
        assert!(
            self.failures.is_empty(),
            "{}: {} case(s) over tolerance:\n{}",
            self.name,
            self.failures.len(),
            self.failures.join("\n")
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Special functions against scipy
// ---------------------------------------------------------------------------------------------

#[test]
fn stats_special_normal_quantile_matches_scipy() {
    let fx = fixtures();
    let mut w = Worst::new("normal_quantile", 1e-15);
    for c in fx["special"]["normal_quantile"].as_array().unwrap() {
        let (p, x) = (num(&c["p"]), num(&c["x"]));
        let got = special::normal_quantile(p);
        let err = if x == 0.0 { got.abs() } else { rel(got, x) };
        w.check(err, || format!("p={p:e} want {x:e} got {got:e}"));
    }
    w.finish();
}

#[test]
fn stats_special_normal_cdf_matches_scipy() {
    let fx = fixtures();
    let mut w = Worst::new("normal_cdf (relative / (1 + x²))", 1e-15);
    for c in fx["special"]["normal_cdf"].as_array().unwrap() {
        let (x, p) = (num(&c["x"]), num(&c["p"]));
        let got = special::normal_cdf(x);
        w.check(rel(got, p) / (1.0 + x * x), || format!("x={x:e} want {p:e} got {got:e}"));
    }
    w.finish();
}

#[test]
fn stats_special_inc_beta_matches_scipy() {
    let fx = fixtures();
    // The smaller tail P = min(I, 1 − I) relative, in units of 1e-12 + 3e-14·|ln P|: a deep tail
    // is exp(ln P) and both implementations round ln P, so the relative error grows with |ln P|
    // (checked against a 50-digit reference: ours ≤ 7e-13 + 3e-15·|ln P| on this grid; scipy's
    // worst here is 7.7e-12 at a = b = 1e5, P = 8e-171). The larger side is 1 − P: absolute.
    let mut small = Worst::new("inc_beta smaller side (relative / (1e-12 + 3e-14 |ln P|))", 1.0);
    let mut large = Worst::new("inc_beta larger side (absolute)", 2e-15);
    for c in fx["special"]["inc_beta"].as_array().unwrap() {
        let (a, b, x, i, ic) = (num(&c["a"]), num(&c["b"]), num(&c["x"]), num(&c["i"]), num(&c["ic"]));
        let (gi, gic) = special::beta_inc(a, b, x);
        let case = || format!("a={a:e} b={b:e} x={x:e} want ({i:e}, {ic:e}) got ({gi:e}, {gic:e})");
        let scale = |p: f64| 1e-12 + 3e-14 * libm::log(p).abs();
        if i <= ic {
            small.check(rel(gi, i) / scale(i), case);
            large.check((gic - ic).abs(), case);
        } else {
            small.check(rel(gic, ic) / scale(ic), case);
            large.check((gi - i).abs(), case);
        }
    }
    small.finish();
    large.finish();
}

#[test]
fn stats_special_inv_inc_beta_matches_scipy() {
    let fx = fixtures();
    // Relative error of x, scaled by the problem's conditioning max(1, 1/a, 1/b): in the lower
    // tail I ∝ x^a, so a relative error ε in I (ours or scipy's) moves x by ε/a.
    let mut w = Worst::new("inv_inc_beta (relative / max(1, 1/a, 1/b))", 1e-12);
    for c in fx["special"]["inv_inc_beta"].as_array().unwrap() {
        let (a, b, p, x) = (num(&c["a"]), num(&c["b"]), num(&c["p"]), num(&c["x"]));
        let upper = c["side"] == "upper";
        let (gx, _) =
            if upper { special::inv_inc_beta(a, b, 1.0 - p, p) } else { special::inv_inc_beta(a, b, p, 1.0 - p) };
        let cond = 1.0f64.max(1.0 / a).max(1.0 / b);
        w.check(rel(gx, x) / cond, || format!("a={a:e} b={b:e} {} p={p:e} want {x:e} got {gx:e}", c["side"]));
    }
    w.finish();
}

#[test]
fn stats_special_t_quantile_matches_scipy() {
    let fx = fixtures();
    let mut w = Worst::new("t upper quantile (relative)", 1e-12);
    for c in fx["special"]["t_upper_quantile"].as_array().unwrap() {
        let (df, tail, t) = (num(&c["df"]), num(&c["tail"]), num(&c["t"]));
        let got = special::student_t_upper_quantile(df, tail);
        let err = if t == 0.0 { got.abs() } else { rel(got, t) };
        w.check(err, || format!("df={df:e} tail={tail:e} want {t:e} got {got:e}"));
    }
    w.finish();
}

#[test]
fn stats_special_t_cdf_matches_scipy() {
    let fx = fixtures();
    // P(T ≤ t): relative below ½ (the computed tail); above ½ it is 1 − tail, so absolute.
    let mut lower = Worst::new("t cdf, p ≤ ½ (relative)", 1e-12);
    let mut upper = Worst::new("t cdf, p > ½ (absolute)", 1e-15);
    for c in fx["special"]["t_cdf"].as_array().unwrap() {
        let (df, t, p) = (num(&c["df"]), num(&c["t"]), num(&c["p"]));
        let got = special::student_t_cdf(t, df);
        let case = || format!("df={df:e} t={t:e} want {p:e} got {got:e}");
        if p <= 0.5 { lower.check(rel(got, p), case) } else { upper.check((got - p).abs(), case) }
    }
    lower.finish();
    upper.finish();
}

#[test]
fn stats_special_noncentral_t_matches_scipy() {
    let fx = fixtures();
    // Absolute on the CDF (the series sums to it); the power functions use both tails, each an
    // absolute error of the power.
    let mut cdf = Worst::new("noncentral t cdf (absolute)", 1e-13);
    let mut sf = Worst::new("noncentral t sf = 1 − cdf (absolute)", 1e-13);
    for c in fx["noncentral_t"].as_array().unwrap() {
        let (t, df, nc) = (num(&c["t"]), num(&c["df"]), num(&c["nc"]));
        let got = special::noncentral_t_cdf(t, df, nc);
        let case = || format!("t={t} df={df} nc={nc} want {} got {got:e}", num(&c["cdf"]));
        cdf.check((got - num(&c["cdf"])).abs(), case);
        sf.check(((1.0 - got) - num(&c["sf"])).abs(), || format!("t={t} df={df} nc={nc}"));
        // At δ = 0 it is the central t.
        if nc == 0.0 {
            assert!((got - special::student_t_cdf(t, df)).abs() < 1e-15, "t={t} df={df}");
        }
    }
    cdf.finish();
    sf.finish();
}

#[test]
fn stats_special_binomial_and_hypergeometric_match_scipy() {
    let fx = fixtures();
    let mut w = Worst::new("binom ln pmf (absolute)", 1e-12);
    for c in fx["special"]["binom_ln_pmf"].as_array().unwrap() {
        let (k, n, p, lp) = (int(&c["k"]), int(&c["n"]), num(&c["p"]), num(&c["ln_pmf"]));
        let q = 1.0 - p;
        let got = special::binom_ln_pmf(k, n, p, q, libm::log(p), libm::log(q));
        w.check((got - lp).abs(), || format!("k={k} n={n} p={p} want {lp:e} got {got:e}"));
    }
    w.finish();
    let mut w = Worst::new("binom(1/2) cdf (relative)", 1e-12);
    for c in fx["special"]["binom_half_cdf"].as_array().unwrap() {
        let (k, n, cdf) = (int(&c["k"]), int(&c["n"]), num(&c["cdf"]));
        let got = special::binom_half_cdf(k, n);
        w.check(rel(got, cdf), || format!("k={k} n={n} want {cdf:e} got {got:e}"));
    }
    w.finish();
    let mut w = Worst::new("hypergeom ln pmf (absolute)", 1e-12);
    for c in fx["special"]["hyper_ln_pmf"].as_array().unwrap() {
        let (x, wh, bl, dr, lp) =
            (int(&c["x"]), int(&c["white"]), int(&c["black"]), int(&c["draws"]), num(&c["ln_pmf"]));
        let got = special::hyper_ln_pmf(x, wh, bl, dr);
        w.check((got - lp).abs(), || format!("x={x} white={wh} black={bl} draws={dr} want {lp:e} got {got:e}"));
    }
    w.finish();
}

#[test]
fn stats_special_t_quantile_is_monotone_and_finite_over_extremes() {
    // Down to 5.5e-17 = (1 − c)/2 for the largest confidence c < 1 an f64 can hold.
    let tails = [0.5, 0.49, 0.3, 0.1, 0.025, 1e-3, 5e-7, 1e-12, 5.5e-17];
    for df in [1.0, 1.0 + 1e-9, 1.3, 2.0, 7.7, 30.0, 1e3, 1e6, 1e9, 1e12] {
        let mut prev = -1.0;
        for tail in tails {
            let t = special::student_t_upper_quantile(df, tail);
            assert!(t.is_finite() && t >= 0.0 && t > prev, "df={df} tail={tail}: t={t}, previous {prev}");
            // Round trip through the CDF (lower tail, computed directly).
            if tail < 0.5 {
                let back = special::student_t_cdf(-t, df);
                assert!(rel(back, tail) < 1e-12, "df={df} tail={tail}: cdf(-t) = {back}");
            }
            prev = t;
        }
    }
    // Large df approaches the normal quantile.
    let z = -special::normal_quantile(0.025);
    assert!(rel(special::student_t_upper_quantile(1e12, 0.025), z) < 1e-11);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]

    /// The inverse incomplete beta has tiny backward error: I at the returned point reproduces
    /// the target tail (relative 1e-13 times the conditioning max(1, 1/a, 1/b), plus the
    /// resolution of x itself near the subnormal floor).
    #[test]
    fn stats_special_inv_inc_beta_round_trips(
        la in -3.0f64..9.0, lb in -3.0f64..9.0, lp in -250.0f64..-0.7, upper in proptest::bool::ANY,
    ) {
        let (a, b, p) = (libm::pow(10.0, la), libm::pow(10.0, lb), libm::pow(10.0, lp));
        let (x, y) = if upper { special::inv_inc_beta(a, b, 1.0 - p, p) } else { special::inv_inc_beta(a, b, p, 1.0 - p) };
        proptest::prop_assert!((0.0..=1.0).contains(&x) && (0.0..=1.0).contains(&y), "x={x} y={y}");
        if x > 1e-280 && y > 1e-280 {
            let (ln_x, ln_y) = if x <= y { (libm::log(x), libm::log1p(-x)) } else { (libm::log1p(-y), libm::log(y)) };
            let r = special::inc_beta(a, b, x, y, ln_x, ln_y);
            let got = if upper { r.ic } else { r.i };
            // Backward error: relative 1e-13, plus the forward error of a deep tail (~3e-15 ·
            // |ln p|), plus what one ulp of the returned x moves p (slope = d ln p / d logit).
            let slope = libm::exp(r.ln_d - if upper { r.ln_ic } else { r.ln_i });
            let conditioning = 1.0f64.max(1.0 / a).max(1.0 / b);
            let tol = 1e-13 * conditioning + 5e-15 * libm::log(p).abs() + 4.0 * f64::EPSILON * slope;
            proptest::prop_assert!(rel(got, p) <= tol, "a={a:e} b={b:e} p={p:e} upper={upper}: x={x:e}, I={got:e}, slope {slope:e}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Validation: every bad input is an InvalidInput naming its field, never a panic
// ---------------------------------------------------------------------------------------------

fn field_of<T: core::fmt::Debug>(r: Result<T>) -> String {
    match r {
        Err(Error::InvalidInput { field, reason }) => {
            assert!(!reason.is_empty(), "empty reason for {field}");
            field
        }
        other => panic!("expected InvalidInput, got {other:?}"),
    }
}

#[test]
fn wilson_rejects_bad_inputs() {
    assert_eq!(field_of(wilson(0, 0, 1.96)), "trials");
    assert_eq!(field_of(wilson(0, MAX_COUNT + 1, 1.96)), "trials");
    assert_eq!(field_of(wilson(u64::MAX, u64::MAX, 1.96)), "trials");
    assert_eq!(field_of(wilson(6, 5, 1.96)), "successes");
    for z in [0.0, -1.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert_eq!(field_of(wilson(1, 5, z)), "z", "z = {z}");
    }
}

#[test]
fn clopper_pearson_rejects_bad_inputs() {
    assert_eq!(field_of(clopper_pearson(0, 0, 0.95)), "trials");
    assert_eq!(field_of(clopper_pearson(0, MAX_COUNT + 1, 0.95)), "trials");
    assert_eq!(field_of(clopper_pearson(3, 2, 0.95)), "successes");
    for c in [0.0, 1.0, -0.5, 1.5, f64::NAN, f64::INFINITY] {
        assert_eq!(field_of(clopper_pearson(1, 5, c)), "confidence", "confidence = {c}");
    }
}

#[test]
fn student_t_mean_rejects_bad_inputs() {
    assert_eq!(field_of(student_t_mean(&[], 0.95)), "samples");
    assert_eq!(field_of(student_t_mean(&[1.0], 0.95)), "samples");
    assert_eq!(field_of(student_t_mean(&[1.0, f64::NAN], 0.95)), "samples[1]");
    assert_eq!(field_of(student_t_mean(&[f64::INFINITY, 1.0, 2.0], 0.95)), "samples[0]");
    assert_eq!(field_of(student_t_mean(&[1.0, 2.0, f64::NEG_INFINITY], 0.95)), "samples[2]");
    for c in [0.0, 1.0, f64::NAN, 2.0] {
        assert_eq!(field_of(student_t_mean(&[1.0, 2.0], c)), "confidence");
    }
    // Finite values whose spread overflows: an error, never infinite (or null in JSON) bounds.
    let huge = [f64::MAX, -f64::MAX, f64::MAX];
    assert_eq!(field_of(student_t_mean(&huge, 0.95)), "samples");
    assert!(student_t_mean(&[1e300, -1e300, 5e299], 0.95).is_ok_and(|e| e.low.is_finite() && e.high.is_finite()));
}

#[test]
fn welch_difference_rejects_bad_inputs() {
    let ok = [1.0, 2.0, 3.0];
    assert_eq!(field_of(welch_difference(&[1.0], &ok, 0.95)), "a");
    assert_eq!(field_of(welch_difference(&ok, &[], 0.95)), "b");
    assert_eq!(field_of(welch_difference(&[1.0, 2.0, f64::NAN], &ok, 0.95)), "a[2]");
    assert_eq!(field_of(welch_difference(&ok, &[f64::INFINITY, 0.0], 0.95)), "b[0]");
    assert_eq!(field_of(welch_difference(&ok, &ok, 1.0)), "confidence");
    let huge = [f64::MAX, -f64::MAX, f64::MAX];
    assert_eq!(field_of(welch_difference(&huge, &ok, 0.95)), "a, b");
}

#[test]
fn exact_tests_reject_bad_inputs() {
    assert_eq!(field_of(mcnemar_exact(MAX_COUNT + 1, 0)), "a_only");
    assert_eq!(field_of(mcnemar_exact(0, MAX_COUNT + 1)), "b_only");
    assert_eq!(field_of(mcnemar_exact(u64::MAX, u64::MAX)), "a_only");
    assert_eq!(field_of(mcnemar_exact(1, u64::MAX)), "b_only");
    assert_eq!(field_of(mcnemar_exact(MAX_COUNT, 1)), "b_only");
    assert_eq!(field_of(sign_test(0, 0)), "trials");
    assert_eq!(field_of(sign_test(4, 3)), "successes");
    assert_eq!(field_of(sign_test(0, MAX_COUNT + 1)), "trials");
    assert_eq!(field_of(fisher_exact(u64::MAX, 0, 0, 0)), "a");
    assert_eq!(field_of(fisher_exact(0, MAX_COUNT + 1, 0, 0)), "b");
    assert_eq!(field_of(fisher_exact(0, 0, u64::MAX, 0)), "c");
    assert_eq!(field_of(fisher_exact(0, 0, 0, u64::MAX)), "d");
    assert_eq!(field_of(fisher_exact(MAX_COUNT, MAX_COUNT, MAX_COUNT, MAX_COUNT)), "table");
}

#[test]
fn bootstrap_se_rejects_bad_inputs() {
    assert_eq!(field_of(bootstrap_se(&[], 100, 1)), "samples");
    assert_eq!(field_of(bootstrap_se(&[1.0], 100, 1)), "samples");
    assert_eq!(field_of(bootstrap_se(&[1.0, f64::NAN], 100, 1)), "samples[1]");
    assert_eq!(field_of(bootstrap_se(&[1.0, 2.0], 0, 1)), "resamples");
    assert_eq!(field_of(bootstrap_se(&[1.0, 2.0], 1, 1)), "resamples");
}

#[test]
fn failure_concentration_rejects_bad_inputs() {
    let h = [3.0, 2.0, 1.0];
    let w = [1.0, 0.0, 2.0];
    assert_eq!(field_of(failure_concentration(&[], &[], 0.5)), "hardness");
    assert_eq!(field_of(failure_concentration(&h, &w[..2], 0.5)), "failures");
    assert_eq!(field_of(failure_concentration(&[3.0, f64::NAN, 1.0], &w, 0.5)), "hardness[1]");
    assert_eq!(field_of(failure_concentration(&h, &[1.0, -1.0, 2.0], 0.5)), "failures[1]");
    assert_eq!(field_of(failure_concentration(&h, &[1.0, 0.0, f64::INFINITY], 0.5)), "failures[2]");
    assert_eq!(field_of(failure_concentration(&h, &[f64::NAN, 0.0, 1.0], 0.5)), "failures[0]");
    assert_eq!(field_of(failure_concentration(&h, &[0.0, 0.0, 0.0], 0.5)), "failures");
    for s in [0.0, -0.1, 1.0 + 1e-12, f64::NAN, f64::INFINITY] {
        assert_eq!(field_of(failure_concentration(&h, &w, s)), "share", "share = {s}");
    }
}

// ---------------------------------------------------------------------------------------------
// Degenerate but valid inputs
// ---------------------------------------------------------------------------------------------

#[test]
fn binomial_intervals_at_the_edges() {
    for n in [1u64, 2, 10, 1_000_000_000, MAX_COUNT] {
        let w0 = wilson(0, n, 1.96).unwrap();
        let wn = wilson(n, n, 1.96).unwrap();
        assert_eq!(w0.low, 0.0);
        assert_eq!(wn.high, 1.0);
        assert!(w0.high > 0.0 && w0.high < 1.0 && wn.low > 0.0 && wn.low < 1.0);
        assert!((w0.high - (1.0 - wn.low)).abs() < 2e-16, "n={n}: Wilson not mirror-symmetric");
        let c0 = clopper_pearson(0, n, 0.95).unwrap();
        let cn = clopper_pearson(n, n, 0.95).unwrap();
        assert_eq!(c0.low, 0.0);
        assert_eq!(cn.high, 1.0);
        // Closed forms at the edges: high = 1 − (α/2)^(1/n), low = (α/2)^(1/n).
        let r = libm::pow(0.025, 1.0 / n as f64);
        assert!(rel(c0.high, -libm::expm1(libm::log(0.025) / n as f64)) < 1e-12, "n={n}: {c0:?}");
        assert!(rel(cn.low, r) < 1e-13, "n={n}: {cn:?}");
    }
    // z → 0 collapses to k/n; z → ∞ opens to [0, 1]; huge z does not overflow.
    let w = wilson(3, 10, 1e-200).unwrap();
    assert!(rel(w.low, 0.3) < 1e-15 && rel(w.high, 0.3) < 1e-15, "{w:?}");
    let w = wilson(3, 10, 1e200).unwrap();
    assert!(w.low == 0.0 && w.high == 1.0, "{w:?}");
    let w = wilson(3, 10, 1e154).unwrap();
    assert!(w.low >= 0.0 && w.high <= 1.0 && w.low < 1e-300 && w.high > 1.0 - 1e-15, "{w:?}");
    // Clopper–Pearson at n = 1: exact closed forms.
    let c = clopper_pearson(1, 2, 0.9).unwrap();
    assert!(rel(c.low, 1.0 - libm::sqrt(0.95)) < 1e-14 && rel(c.high, libm::sqrt(0.95)) < 1e-14, "{c:?}");
}

#[test]
fn mean_intervals_degenerate_cases() {
    // Zero variance collapses exactly, whatever the magnitude.
    for x in [0.0, 0.1, -3.0e9, 1e308, 5e-324] {
        let e = student_t_mean(&[x, x, x], 0.95).unwrap();
        assert_eq!((e.value, e.low, e.high), (x, x, x));
    }
    let e = welch_difference(&[2.0, 2.0], &[0.5, 0.5, 0.5], 0.99).unwrap();
    assert_eq!((e.value, e.low, e.high), (1.5, 1.5, 1.5));
    // One zero-variance sample: Welch reduces to the other sample's t interval, shifted.
    let a = [1.0, 4.0, 2.5, 3.0, 7.25];
    let t = student_t_mean(&a, 0.95).unwrap();
    let w = welch_difference(&a, &[0.5, 0.5], 0.95).unwrap();
    assert!((w.low - (t.low - 0.5)).abs() < 1e-13 && (w.high - (t.high - 0.5)).abs() < 1e-13, "{t:?} {w:?}");
    // Two samples, df = 1: half-width = t_{0.975,1} · |x1 − x2| / 2 with t = tan(0.475π).
    let e = student_t_mean(&[0.0, 2.0], 0.95).unwrap();
    let t1 = libm::tan(0.475 * core::f64::consts::PI);
    assert!(rel(e.high - 1.0, t1) < 1e-13, "{e:?} vs {t1}");
    // Extreme magnitudes neither overflow in the moments nor lose the tiny ones.
    let e = student_t_mean(&[1e300, -1e300, 3e300], 0.5).unwrap();
    assert!(rel(e.value, 1e300) < 1e-15 && e.low.is_finite() && e.high.is_finite(), "{e:?}");
    let e = student_t_mean(&[1e-310, 3e-310], 0.5).unwrap();
    assert!(rel(e.value, 2e-310) < 1e-6 && e.high > e.value, "{e:?}");
    let e = welch_difference(&[1e-300, 2e-300], &[0.0, 1e-300], 0.9).unwrap();
    assert!(rel(e.value, 1e-300) < 1e-12 && e.low < e.value && e.high > e.value, "{e:?}");
}

#[test]
fn exact_tests_small_closed_forms() {
    assert_eq!(mcnemar_exact(0, 0).unwrap(), 1.0);
    assert_eq!(mcnemar_exact(5, 5).unwrap(), 1.0);
    assert_eq!(mcnemar_exact(0, 1).unwrap(), 1.0);
    assert!(rel(mcnemar_exact(0, 10).unwrap(), 2.0 / 1024.0) < 1e-14);
    assert!(rel(mcnemar_exact(1, 9).unwrap(), 22.0 / 1024.0) < 1e-14);
    assert_eq!(sign_test(5, 10).unwrap(), 1.0);
    assert_eq!(sign_test(0, 1).unwrap(), 1.0);
    assert!(rel(sign_test(0, 10).unwrap(), 2.0 / 1024.0) < 1e-14);
    assert!(rel(sign_test(10, 10).unwrap(), 2.0 / 1024.0) < 1e-14);
    // Zero margins give 1; a table as likely as the mode gives 1.
    assert_eq!(fisher_exact(0, 0, 0, 0).unwrap(), 1.0);
    assert_eq!(fisher_exact(3, 0, 4, 0).unwrap(), 1.0);
    assert_eq!(fisher_exact(5, 5, 5, 5).unwrap(), 1.0);
    // [[3,0],[0,3]]: P = 1/20 for each of the two extreme tables.
    assert!(rel(fisher_exact(3, 0, 0, 3).unwrap(), 0.1) < 1e-14);
    // Counts of 10^9 work and agree with the closed form for an extreme table: for
    // [[0, N], [30, N]] (margins N, N + 30 | 30) only the two extreme tables are no more likely
    // than the observed one, p = [C(N+30, 30) + C(N, 30)] / C(2N+30, 30).
    let n = 1_000_000_000u64;
    let (mut p0, mut p30) = (1.0f64, 1.0f64);
    for i in 0..30u64 {
        p0 *= (n + 30 - i) as f64 / (2 * n + 30 - i) as f64;
        p30 *= (n - i) as f64 / (2 * n + 30 - i) as f64;
    }
    let p = fisher_exact(0, n, 30, n).unwrap();
    assert!(rel(p, p0 + p30) < 1e-13, "{p:e} vs {:e}", p0 + p30);
}

#[test]
fn bootstrap_and_concentration_degenerate_cases() {
    assert_eq!(bootstrap_se(&[4.0, 4.0, 4.0], 50, 9).unwrap(), 0.0);
    // Two resamples of two values: still finite and non-negative.
    assert!(bootstrap_se(&[0.0, 1.0], 2, 3).unwrap() >= 0.0);
    // "95% of failures in 25% of states".
    let hardness = [0.9, 0.1, 0.8, 0.2, 0.3, 0.05, 0.4, 0.0];
    let failures = [10.0, 0.0, 9.0, 0.5, 0.5, 0.0, 0.0, 0.0];
    assert!(rel(failure_concentration(&hardness, &failures, 0.25).unwrap(), 0.95) < 1e-15);
    assert_eq!(failure_concentration(&hardness, &failures, 1.0).unwrap(), 1.0);
    // ⌈share·n⌉ without float round-up: 10% of 10 states is 1 state, 70% is 7.
    let h: alloc::vec::Vec<f64> = (0..10).map(|i| -(i as f64)).collect();
    let w = [1.0; 10];
    assert_eq!(failure_concentration(&h, &w, 0.1).unwrap(), 0.1);
    assert!(rel(failure_concentration(&h, &w, 0.7).unwrap(), 0.7) < 1e-15);
    assert!(rel(failure_concentration(&h, &w, 0.71).unwrap(), 0.8) < 1e-15);
    // Ties in hardness: lower index first.
    assert_eq!(failure_concentration(&[1.0, 1.0, 1.0], &[0.0, 5.0, 5.0], 0.34).unwrap(), 0.5);
    assert_eq!(failure_concentration(&[1.0, 1.0, 1.0], &[5.0, 0.0, 5.0], 0.3).unwrap(), 0.5);
    // Huge weights do not overflow.
    assert!(rel(failure_concentration(&[2.0, 1.0], &[1e308, 1e308], 0.5).unwrap(), 0.5) < 1e-15);
}

// ---------------------------------------------------------------------------------------------
// Properties
// ---------------------------------------------------------------------------------------------

use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn wilson_and_clopper_contain_the_estimate(n in 1u64..2_000_000, frac in 0.0f64..=1.0, z in 0.01f64..8.0, c in 0.01f64..0.999999) {
        let k = ((n as f64) * frac) as u64;
        let phat = k as f64 / n as f64;
        for iv in [wilson(k, n, z).unwrap(), clopper_pearson(k, n, c).unwrap()] {
            prop_assert!(0.0 <= iv.low && iv.low <= phat && phat <= iv.high && iv.high <= 1.0,
                "k={} n={} z={} c={}: {:?}", k, n, z, c, iv);
        }
    }

    #[test]
    fn p_values_lie_in_unit_interval_and_are_symmetric(a in 0u64..3000, b in 0u64..3000, c in 0u64..3000, d in 0u64..3000) {
        let m = mcnemar_exact(a, b).unwrap();
        prop_assert!((0.0..=1.0).contains(&m));
        prop_assert_eq!(m, mcnemar_exact(b, a).unwrap());
        if a + b > 0 {
            let s = sign_test(a, a + b).unwrap();
            prop_assert!((0.0..=1.0).contains(&s));
            prop_assert_eq!(s, sign_test(b, a + b).unwrap());
        }
        let f = fisher_exact(a, b, c, d).unwrap();
        prop_assert!((0.0..=1.0).contains(&f));
        // Transposing the table or swapping both rows and columns leaves the test unchanged.
        for g in [fisher_exact(a, c, b, d).unwrap(), fisher_exact(d, c, b, a).unwrap()] {
            prop_assert!((f - g).abs() <= 1e-12 * f.max(1e-300), "{} vs {} for [[{},{}],[{},{}]]", f, g, a, b, c, d);
        }
    }

    #[test]
    fn t_interval_is_symmetric_about_the_mean(xs in proptest::collection::vec(-1e6f64..1e6, 2..40), c in 0.01f64..0.999999) {
        let e = student_t_mean(&xs, c).unwrap();
        let (up, down) = (e.high - e.value, e.value - e.low);
        prop_assert!(up >= 0.0 && down >= 0.0);
        let scale = e.value.abs().max(up);
        prop_assert!((up - down).abs() <= 4.0 * f64::EPSILON * scale, "{:?}", e);
        // Higher confidence → wider interval.
        if c < 0.99 {
            let wider = student_t_mean(&xs, c + 0.005).unwrap();
            prop_assert!(wider.high - wider.low >= e.high - e.low);
        }
    }

    #[test]
    fn failure_concentration_is_monotone_in_share(ws in proptest::collection::vec(0u32..5, 1..60), s1 in 0.001f64..1.0, s2 in 0.001f64..1.0) {
        let w: alloc::vec::Vec<f64> = ws.iter().map(|&v| v as f64).collect();
        prop_assume!(w.iter().sum::<f64>() > 0.0);
        let (lo, hi) = if s1 <= s2 { (s1, s2) } else { (s2, s1) };
        let a = failure_concentration(&w, &w, lo).unwrap();
        let b = failure_concentration(&w, &w, hi).unwrap();
        prop_assert!(0.0 <= a && a <= b && b <= 1.0);
        // Ranking by the failures themselves puts at least the share of states' mean into them.
        let m = (1..=w.len()).find(|&m| m as f64 / w.len() as f64 >= lo).unwrap();
        prop_assert!(a + 1e-12 >= m as f64 / w.len() as f64, "a={} share={}", a, lo);
    }
}

// ---------------------------------------------------------------------------------------------
// Whether failures cluster (cluster.rs)
// ---------------------------------------------------------------------------------------------

#[test]
fn clustering_functions_name_bad_inputs() {
    let ok = [1.0, 0.0, 0.0, 0.0];
    assert_eq!(field_of(held_out_concentration(&ok, 1, 0.25)), "draws");
    assert_eq!(field_of(held_out_concentration(&ok[..3], 2, 0.25)), "outcomes");
    assert_eq!(field_of(held_out_concentration(&ok[..2], 2, 0.25)), "outcomes");
    assert_eq!(field_of(held_out_concentration(&[1.0, f64::NAN, 0.0, 0.0], 2, 0.25)), "outcomes[1]");
    assert_eq!(field_of(held_out_concentration(&[1.0, -1.0, 0.0, 0.0], 2, 0.25)), "outcomes[1]");
    assert_eq!(field_of(held_out_concentration(&ok, 2, 0.0)), "share");
    assert_eq!(field_of(held_out_concentration(&[0.0; 4], 2, 0.25)), "outcomes");
    assert_eq!(field_of(state_variance(&ok, 1)), "draws");
    assert_eq!(field_of(state_variance(&[1.0; 6], 3)), "outcomes");
    assert_eq!(field_of(state_variance(&[1.0, f64::INFINITY, 0.0, 0.0], 2)), "outcomes[1]");
    assert_eq!(field_of(neighbour_means(&[0.0, 1.0], 0, &[1.0, 0.0], 1)), "dim");
    assert_eq!(field_of(neighbour_means(&[0.0, 1.0, 2.0], 1, &[1.0, 0.0], 1)), "points");
    assert_eq!(field_of(neighbour_means(&[0.0, f64::NAN], 1, &[1.0, 0.0], 1)), "points[1]");
    assert_eq!(field_of(neighbour_means(&[0.0, 1.0], 1, &[1.0, f64::NAN], 1)), "values[1]");
    assert_eq!(field_of(neighbour_means(&[0.0, 1.0], 1, &[1.0, 0.0], 2)), "k");
    assert_eq!(field_of(neighbour_means(&[0.0, 1.0], 1, &[1.0, 0.0], 0)), "k");
    assert_eq!(field_of(auc(&[0.5, 0.2], &[true])), "positive");
    assert_eq!(field_of(auc(&[0.5, f64::NAN], &[true, false])), "scores[1]");
    assert_eq!(field_of(auc(&[0.5, 0.2], &[true, true])), "positive");
}

#[test]
fn failures_that_follow_the_state_cluster_and_noise_does_not() {
    // 8 states × 4 draws: states 0 and 1 always fail, the rest never.
    let mut clustered = vec![0.0; 32];
    clustered[..8].fill(1.0);
    let h = held_out_concentration(&clustered, 4, 0.25).unwrap();
    assert_eq!((h.share, h.expected, h.first_ranks, h.second_ranks), (1.0, 0.25, Some(1.0), Some(1.0)));
    let v = state_variance(&clustered, 4).unwrap();
    assert_eq!((v.f, v.p, v.icc), (f64::INFINITY, 0.0, 1.0));
    // A failure in each state's first draw only: the state does not matter.
    let noise: Vec<f64> = (0..32).map(|i| if i % 4 == 0 { 1.0 } else { 0.0 }).collect();
    let v = state_variance(&noise, 4).unwrap();
    assert_eq!((v.f, v.p), (0.0, 1.0));
    assert!((v.icc + 1.0 / 3.0).abs() < 1e-15, "{}", v.icc);
    // The second half holds no failures: only one direction scores.
    let h = held_out_concentration(&noise, 4, 0.25).unwrap();
    assert_eq!((h.first_ranks, h.second_ranks), (None, Some(0.25)));
    // Neighbours on a line: each predicts from the two nearest others.
    let points = [0.0, 1.0, 2.0, 10.0, 11.0, 12.0];
    let values = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0];
    let m = neighbour_means(&points, 1, &values, 2).unwrap();
    assert_eq!(m, vec![1.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
    // Equal distances: the lower index first (point 1's nearest are 0 and 2, both at 1).
    assert_eq!(neighbour_means(&[0.0, 1.0, 2.0], 1, &[3.0, 5.0, 7.0], 1).unwrap(), vec![5.0, 3.0, 5.0]);
    assert_eq!(auc(&m, &[true, true, true, false, false, false]).unwrap(), 1.0);
    assert_eq!(auc(&[0.5; 4], &[true, false, true, false]).unwrap(), 0.5);
    assert_eq!(auc(&[0.1, 0.9], &[true, false]).unwrap(), 0.0);
}

#[test]
fn held_out_concentration_is_the_share_of_states_when_the_state_does_not_matter() {
    // Outcomes independent of the state: over many seeded replicates the held-out share's mean
    // is the fraction of states taken, while the in-sample share is well above it.
    let (states, draws, reps) = (64usize, 4usize, 400);
    let mut rng = SplitMix64::new(0x0c1a_57e2);
    let (mut held, mut in_sample) = (0.0, 0.0);
    for _ in 0..reps {
        let outcomes: Vec<f64> = (0..states * draws).map(|_| if rng.below(10) < 3 { 1.0 } else { 0.0 }).collect();
        held += held_out_concentration(&outcomes, draws, 0.25).unwrap().share;
        let totals: Vec<f64> = outcomes.chunks_exact(draws).map(|c| c.iter().sum()).collect();
        in_sample += failure_concentration(&totals, &totals, 0.25).unwrap();
    }
    let (held, in_sample) = (held / reps as f64, in_sample / reps as f64);
    assert!((held - 0.25).abs() < 0.01, "held-out share {held}");
    assert!(in_sample > 0.40, "in-sample share {in_sample}");
}
