//! `targets` against the rlax / optax / scipy oracles recorded in `fixtures/targets.json`
//! (regenerate with `fixtures/gen_targets.py`), plus a brute-force check that the λ-return
//! recursion over chunks is the paper's eq. 3.
//!
//! Tolerances (`|got − want| ≤ rel·|want| + abs`), with the worst error seen in parentheses
//! (`cargo test --test targets_oracle -- --nocapture` prints them):
//! - chunk sums / discounts, λ-returns, n-step returns, eq. 3: rel 1e-12, abs 1e-14
//!   (rel ≤ 1e-13, abs ≤ 6e-15);
//! - λ schedules: abs 1e-12 (≤ 1.2e-16);
//! - expectile weights: abs 1e-15; loss vs rlax and the IQL reference: rel 1e-12 (≤ 3e-16);
//! - bin centres: rel 1e-15 + abs 1e-15;
//! - HL-Gauss vs the naive scipy `norm.cdf` differences: abs 1e-12 (≤ 1.2e-15; the naive oracle
//!   itself is off by up to ~10 % relative in far-tail bins); vs the tail-accurate scipy oracle:
//!   rel 1e-11 for every probability ≥ 1e-290 (≤ 3.3e-13), and ≤ 1e-290 where it underflows;
//! - two-hot vs rlax's exact form: abs 1e-12 (≤ 1.2e-16); vs the public
//!   `rlax.transform_to_2hot`: abs 1e-5/w·(1 + 1e-9) + 1e-12 (≤ 3.4e-4 here: its denominator
//!   carries a +1e-5, a bias of up to 1e-5/w);
//! - expectation: abs 1e-12·max(1, |v_min|, |v_max|) (≤ 1.8e-15);
//! - best-of-N: exact.

use mulligan_core::targets::{
    LambdaSchedule, best_of_n, bin_centers, categorical_expectation, categorical_projection, chunk_rewards,
    expectile_loss, expectile_weights, lambda_returns, lambda_schedule, n_step_returns,
};
use serde::Deserialize;

#[derive(Deserialize)]
struct Fixture {
    meta: serde_json::Value,
    chunk_rewards: Vec<ChunkCase>,
    lambda_returns: Vec<LambdaCase>,
    n_step_returns: Vec<NStepCase>,
    lambda_schedule: Vec<ScheduleCase>,
    expectile: Vec<ExpectileCase>,
    bin_centers: Vec<CentersCase>,
    projection: Vec<ProjectionCase>,
    expectation: Vec<ExpectationCase>,
    best_of_n: Vec<BonCase>,
}

#[derive(Deserialize, Debug)]
struct ChunkCase {
    rewards: Vec<f64>,
    gamma: f64,
    h: u32,
    terminated: bool,
    sums: Vec<f64>,
    discounts: Vec<f64>,
}

#[derive(Deserialize, Debug)]
struct LambdaCase {
    rewards: Vec<f64>,
    discounts: Vec<f64>,
    values: Vec<f64>,
    lambda: f64,
    returns: Vec<f64>,
}

#[derive(Deserialize, Debug)]
struct NStepCase {
    rewards: Vec<f64>,
    discounts: Vec<f64>,
    values: Vec<f64>,
    n: u32,
    returns: Vec<f64>,
}

#[derive(Deserialize, Debug)]
struct ScheduleCase {
    kind: String,
    start: f64,
    anneal_steps: u64,
    steps: Vec<u64>,
    values: Vec<f64>,
}

#[derive(Deserialize, Debug)]
struct ExpectileCase {
    diffs: Vec<f64>,
    tau: f64,
    weights: Vec<f64>,
    loss: f64,
    loss_iql: f64,
}

#[derive(Deserialize, Debug)]
struct CentersCase {
    v_min: f64,
    v_max: f64,
    bins: u32,
    centers: Vec<f64>,
}

#[derive(Deserialize, Debug)]
struct ProjectionCase {
    targets: Vec<f64>,
    v_min: f64,
    v_max: f64,
    bins: u32,
    sigma: f64,
    probs: Vec<f64>,
    probs_tail: Option<Vec<f64>>,
    probs_rlax_2hot: Option<Vec<f64>>,
}

#[derive(Deserialize, Debug)]
struct ExpectationCase {
    probs: Vec<f64>,
    v_min: f64,
    v_max: f64,
    bins: u32,
    values: Vec<f64>,
}

#[derive(Deserialize, Debug)]
struct BonCase {
    q: Vec<f64>,
    index: u32,
}

fn fixture() -> Fixture {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/targets.json");
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {path}: {e}"))
}

/// Compares element-wise with `|got − want| ≤ rel·|want| + abs`; panics with the case on failure
/// and returns the largest relative-to-tolerance error seen (`|got − want| / (|want| + abs/rel)`)
/// and the largest absolute error.
#[track_caller]
fn close(what: &str, case: &dyn std::fmt::Debug, got: &[f64], want: &[f64], rel: f64, abs: f64) -> (f64, f64) {
    assert_eq!(got.len(), want.len(), "{what}: length mismatch\ncase: {case:?}\ngot: {got:?}");
    let (mut worst_rel, mut worst_abs) = (0.0_f64, 0.0_f64);
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let err = (g - w).abs();
        assert!(
            err <= rel * w.abs() + abs,
            "{what}[{i}]: got {g:e}, want {w:e} (|err| = {err:e} > {rel:e}·|want| + {abs:e})\ncase: {case:?}\ngot: {got:?}"
        );
        worst_abs = worst_abs.max(err);
        if w != 0.0 {
            worst_rel = worst_rel.max(err / w.abs());
        }
    }
    (worst_rel, worst_abs)
}

#[derive(Default)]
struct Worst {
    rel: f64,
    abs: f64,
}

impl Worst {
    fn add(&mut self, (rel, abs): (f64, f64)) {
        self.rel = self.rel.max(rel);
        self.abs = self.abs.max(abs);
    }

    fn report(&self, what: &str, cases: usize) {
        println!("{what:<34} {cases:>4} cases   max rel err {:9.2e}   max abs err {:9.2e}", self.rel, self.abs);
    }
}

#[test]
fn fixture_metadata() {
    let f = fixture();
    println!("oracle versions: {}", f.meta["versions"]);
    assert_eq!(f.meta["x64"], true, "oracles must be float64");
    let total = f.chunk_rewards.len()
        + f.lambda_returns.len()
        + f.n_step_returns.len()
        + f.lambda_schedule.len()
        + f.expectile.len()
        + f.bin_centers.len()
        + f.projection.len()
        + f.expectation.len()
        + f.best_of_n.len();
    assert!(total >= 300, "only {total} cases");
}

#[test]
fn chunk_rewards_match_numpy() {
    let f = fixture();
    let mut worst = Worst::default();
    for c in &f.chunk_rewards {
        let got = chunk_rewards(&c.rewards, c.gamma, c.h, c.terminated).unwrap_or_else(|e| panic!("{e}: {c:?}"));
        worst.add(close("sums", c, &got.sums, &c.sums, 1e-12, 1e-14));
        worst.add(close("discounts", c, &got.discounts, &c.discounts, 1e-12, 1e-14));
    }
    worst.report("chunk_rewards vs numpy", f.chunk_rewards.len());
}

#[test]
fn lambda_returns_match_rlax() {
    let f = fixture();
    let mut worst = Worst::default();
    for c in &f.lambda_returns {
        let got =
            lambda_returns(&c.rewards, &c.discounts, &c.values, c.lambda).unwrap_or_else(|e| panic!("{e}: {c:?}"));
        worst.add(close("returns", c, &got, &c.returns, 1e-12, 1e-14));
    }
    worst.report("lambda_returns vs rlax", f.lambda_returns.len());
}

#[test]
fn n_step_returns_match_rlax() {
    let f = fixture();
    let mut worst = Worst::default();
    for c in &f.n_step_returns {
        let got = n_step_returns(&c.rewards, &c.discounts, &c.values, c.n).unwrap_or_else(|e| panic!("{e}: {c:?}"));
        worst.add(close("returns", c, &got, &c.returns, 1e-12, 1e-14));
    }
    worst.report("n_step_returns vs rlax", f.n_step_returns.len());
}

#[test]
fn lambda_schedule_matches_optax() {
    let f = fixture();
    let mut worst = Worst::default();
    for c in &f.lambda_schedule {
        let schedule = match c.kind.as_str() {
            "linear" => LambdaSchedule::Linear { start: c.start, anneal_steps: c.anneal_steps },
            "cosine" => LambdaSchedule::Cosine { start: c.start, anneal_steps: c.anneal_steps },
            other => panic!("unknown schedule kind {other}"),
        };
        let got: Vec<f64> = c.steps.iter().map(|&s| lambda_schedule(s, &schedule).unwrap()).collect();
        worst.add(close("values", c, &got, &c.values, 0.0, 1e-12));
        for (&s, &v) in c.steps.iter().zip(&got) {
            if s >= c.anneal_steps {
                assert_eq!(v, 0.0, "λ must be 0 from anneal_steps on: {c:?}");
            }
        }
    }
    worst.report("lambda_schedule vs optax", f.lambda_schedule.len());
}

#[test]
fn expectile_matches_rlax_and_iql() {
    let f = fixture();
    let mut worst = Worst::default();
    for c in &f.expectile {
        let w = expectile_weights(&c.diffs, c.tau).unwrap();
        worst.add(close("weights", c, &w, &c.weights, 0.0, 1e-15));
        let l = expectile_loss(&c.diffs, c.tau).unwrap();
        worst.add(close("loss (rlax)", c, &[l], &[c.loss], 1e-12, 0.0));
        worst.add(close("loss (IQL reference)", c, &[l], &[c.loss_iql], 1e-12, 0.0));
    }
    worst.report("expectile loss vs rlax / IQL", f.expectile.len());
}

#[test]
fn bin_centers_match_numpy() {
    let f = fixture();
    let mut worst = Worst::default();
    for c in &f.bin_centers {
        let got = bin_centers(c.v_min, c.v_max, c.bins).unwrap();
        worst.add(close("centers", c, &got, &c.centers, 1e-15, 1e-15));
    }
    worst.report("bin_centers vs numpy", f.bin_centers.len());
}

#[test]
fn hl_gauss_matches_scipy() {
    let f = fixture();
    let (mut naive, mut tail) = (Worst::default(), Worst::default());
    let mut tail_cases = 0;
    let mut smallest = f64::INFINITY;
    for c in f.projection.iter().filter(|c| c.sigma > 0.0) {
        let got = categorical_projection(&c.targets, c.v_min, c.v_max, c.bins, c.sigma).unwrap();
        naive.add(close("probs (norm.cdf)", c, &got, &c.probs, 0.0, 1e-12));
        let want = c.probs_tail.as_ref().expect("σ > 0 cases carry probs_tail");
        for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
            if w >= 1e-290 {
                let rel = (g - w).abs() / w;
                assert!(rel <= 1e-11, "probs_tail[{i}]: got {g:e}, want {w:e} (rel {rel:e})\ncase: {c:?}");
                tail.add((rel, (g - w).abs()));
                smallest = smallest.min(w);
            } else {
                assert!(g <= 1e-290, "probs_tail[{i}]: got {g:e}, oracle underflows ({w:e})\ncase: {c:?}");
            }
        }
        tail_cases += 1;
    }
    naive.report("HL-Gauss vs scipy norm.cdf", tail_cases);
    tail.report("HL-Gauss vs scipy tail-accurate", tail_cases);
    println!("  (relative accuracy checked down to probabilities of {smallest:.1e})");
}

#[test]
fn two_hot_matches_rlax() {
    let f = fixture();
    let (mut exact, mut public) = (Worst::default(), Worst::default());
    let mut cases = 0;
    for c in f.projection.iter().filter(|c| c.sigma == 0.0) {
        let got = categorical_projection(&c.targets, c.v_min, c.v_max, c.bins, 0.0).unwrap();
        exact.add(close("probs (rlax exact two-hot)", c, &got, &c.probs, 0.0, 1e-12));
        let w = (c.v_max - c.v_min) / f64::from(c.bins);
        let want = c.probs_rlax_2hot.as_ref().expect("σ = 0 cases carry probs_rlax_2hot");
        public.add(close("probs (rlax.transform_to_2hot)", c, &got, want, 0.0, 1e-5 / w * (1.0 + 1e-9) + 1e-12));
        cases += 1;
    }
    exact.report("two-hot vs rlax (exact form)", cases);
    public.report("two-hot vs rlax.transform_to_2hot", cases);
}

#[test]
fn expectation_matches_rlax() {
    let f = fixture();
    let mut worst = Worst::default();
    for c in &f.expectation {
        let got = categorical_expectation(&c.probs, c.v_min, c.v_max, c.bins).unwrap();
        let scale = 1f64.max(c.v_min.abs()).max(c.v_max.abs());
        worst.add(close("values", c, &got, &c.values, 0.0, 1e-12 * scale));
    }
    worst.report("expectation vs rlax.transform_from_2hot", f.expectation.len());
}

#[test]
fn best_of_n_matches_numpy_argmax() {
    let f = fixture();
    for c in &f.best_of_n {
        assert_eq!(best_of_n(&c.q).unwrap(), c.index, "{c:?}");
    }
}

// ---------------------------------------------------------------------------------------------
// Eq. 3 by brute force
// ---------------------------------------------------------------------------------------------

/// SplitMix64, inline so that this test depends only on `targets`.
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next_f64() * n as f64) as usize
    }
}

/// Eq. 3 written out. Chunk transition `k` of `K` has reward `R_k`, discount `D_k` (0 after a
/// done) and `V_k` = V(state after chunk `k`). The n-chunk target is
/// `y_k^(n) = Σ_{j<n} (Π_{i<j} D_{k+i}) R_{k+j} + (Π_{i<n} D_{k+i}) V_{k+n−1}`, and the λ-return is
/// truncated at the end of the episode, the remaining weight going to the longest target:
///
/// `G_k = (1 − λ) Σ_{n=1}^{N−1} λ^{n−1} y_k^(n) + λ^{N−1} y_k^(N)`,  `N = K − k`.
///
/// So after a done (`D_{K−1} = 0`) nothing is bootstrapped; after a truncation the last value is,
/// with the last chunk's own discount `γ^len`.
fn eq3_brute_force(r: &[f64], d: &[f64], v: &[f64], lambda: f64) -> Vec<f64> {
    let k_len = r.len();
    (0..k_len)
        .map(|k| {
            let remaining = k_len - k;
            let y = |n: usize| {
                let (mut sum, mut disc) = (0.0, 1.0);
                for j in 0..n {
                    sum += disc * r[k + j];
                    disc *= d[k + j];
                }
                sum + disc * v[k + n - 1]
            };
            let mut g = 0.0;
            for n in 1..remaining {
                g += (1.0 - lambda) * lambda.powi(n as i32 - 1) * y(n);
            }
            g + lambda.powi(remaining as i32 - 1) * y(remaining)
        })
        .collect()
}

#[test]
fn chunk_lambda_returns_are_eq3() {
    let mut rng = Rng(7);
    let mut worst = Worst::default();
    let mut episodes = 0;
    for _ in 0..300 {
        let steps = 1 + rng.below(60);
        let h = 1 + rng.below(10) as u32;
        let gamma = [0.9, 0.99, 1.0, 0.5][rng.below(4)];
        let success = rng.below(2) == 0;
        // Sparse reward, or dense rewards (a shaped variant) to exercise every term.
        let rewards: Vec<f64> = if rng.below(2) == 0 {
            mulligan_core::episode::sparse_rewards(steps, success)
        } else {
            (0..steps).map(|_| rng.next_f64() * 2.0 - 1.0).collect()
        };
        let chunks = chunk_rewards(&rewards, gamma, h, success).unwrap();
        let values: Vec<f64> = (0..chunks.sums.len()).map(|_| rng.next_f64()).collect();
        for lambda in [0.0, 0.3, 0.5, 0.95, 1.0] {
            let got = lambda_returns(&chunks.sums, &chunks.discounts, &values, lambda).unwrap();
            let want = eq3_brute_force(&chunks.sums, &chunks.discounts, &values, lambda);
            worst.add(close("eq. 3", &(steps, h, gamma, success, lambda), &got, &want, 1e-12, 1e-14));
            if lambda == 0.0 {
                // Eq. 2 straight from the per-step rewards.
                let h = h as usize;
                for (k, &g) in got.iter().enumerate() {
                    let chunk = &rewards[k * h..((k + 1) * h).min(steps)];
                    let sum: f64 = chunk.iter().enumerate().map(|(i, &r)| gamma.powi(i as i32) * r).sum();
                    let done = success && (k + 1) * h >= steps;
                    let y = sum + gamma.powi(chunk.len() as i32) * if done { 0.0 } else { values[k] };
                    assert!((g - y).abs() <= 1e-12 * (1.0 + y.abs()), "eq. 2 at chunk {k}: {g} vs {y}");
                }
            }
        }
        episodes += 1;
    }
    worst.report("chunk λ-returns vs eq. 3 brute force", episodes);
}
