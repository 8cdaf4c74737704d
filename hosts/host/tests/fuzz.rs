//! A bounded, seeded fuzz run of the planner component: 10^5 malformed and extreme calls (NaN,
//! ±∞, empty lists, huge counts, mismatched dimensions, inverted bounds, duplicate names) to
//! every exported function. Every call must return a value or a typed rejection: zero traps,
//! zero fuel exhaustion, memory within the limit. Stops with a failure past its time cap.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use mulligan_core::rng::SplitMix64;
use mulligan_core::select::{Outcome, Pick, PickReason, SelectConfig};
use mulligan_core::sobol::Purpose;
use mulligan_core::space::{Dimension, ResetSpace};
use mulligan_core::targets::LambdaSchedule;
use mulligan_host::{HostError, Limits, PlannerHost};

const CASES: usize = 100_000;
const TIME_CAP: Duration = Duration::from_secs(600);

fn component_path() -> PathBuf {
    let dir = std::env::var_os("MULLIGAN_COMPONENTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/components"));
    let path = dir.join("planner.wasm");
    assert!(path.exists(), "{} is missing: run `cargo xtask build-components`", path.display());
    path
}

/// Generates awkward values.
struct Gen(SplitMix64);

impl Gen {
    fn below(&mut self, n: u64) -> u64 {
        self.0.below(n)
    }
    fn chance(&mut self, p: f64) -> bool {
        self.0.next_f64() < p
    }
    fn f64(&mut self) -> f64 {
        match self.below(12) {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            3 => 0.0,
            4 => -0.0,
            5 => f64::MAX,
            6 => -f64::MAX,
            7 => 5e-324,
            8 => 1e300 * (self.0.next_f64() - 0.5),
            _ => (self.0.next_f64() - 0.3) * 4.0,
        }
    }
    /// Mostly sane, sometimes extreme.
    fn value(&mut self) -> f64 {
        if self.chance(0.1) { self.f64() } else { self.0.next_f64() }
    }
    fn count(&mut self) -> u32 {
        match self.below(8) {
            0 => 0,
            1 => u32::MAX,
            2 => 1 << 27,
            3 => self.0.next_u64() as u32,
            _ => self.below(40) as u32,
        }
    }
    fn u64(&mut self) -> u64 {
        match self.below(6) {
            0 => 0,
            1 => u64::MAX,
            2 => 1 << 45,
            _ => self.below(60),
        }
    }
    fn list(&mut self, max: u64) -> Vec<f64> {
        let n = self.below(max + 1) as usize;
        (0..n).map(|_| self.value()).collect()
    }
}

/// A valid reset space of 1–5 (sometimes up to 40) dimensions. The Rust host API only takes
/// validated spaces; malformed space records reach the component from the Python host, whose
/// tests cover them.
fn space(g: &mut Gen) -> ResetSpace {
    let wide = g.chance(0.05);
    let d = 1 + g.below(if wide { 40 } else { 5 }) as usize;
    ResetSpace::new(
        (0..d)
            .map(|k| {
                let low = (g.0.next_f64() - 0.5) * 10.0;
                Dimension {
                    name: format!("d{k}"),
                    unit: "m".into(),
                    low,
                    high: low + 1e-3 + g.0.next_f64() * 5.0,
                    periodic: g.chance(0.3),
                }
            })
            .collect(),
    )
    .expect("generated spaces are valid")
}

fn state(g: &mut Gen, space: &ResetSpace) -> Vec<f64> {
    let d = if g.chance(0.05) { g.below(7) as usize } else { space.len() };
    space
        .dimensions()
        .iter()
        .cycle()
        .take(d)
        .map(|dim| {
            if g.chance(0.05) {
                g.f64()
            } else {
                dim.low + g.0.next_f64() * (dim.high - dim.low) * if g.chance(0.03) { 1.5 } else { 1.0 }
            }
        })
        .collect()
}

fn outcomes(g: &mut Gen, space: &ResetSpace) -> Vec<Outcome> {
    let n = g.below(20) as usize;
    (0..n)
        .map(|_| {
            let success = g.chance(0.5);
            let failed_stage = if g.chance(if success { 0.05 } else { 0.8 }) { Some(g.below(4) as u32) } else { None };
            Outcome { state: state(g, space), success, failed_stage }
        })
        .collect()
}

#[test]
fn hundred_thousand_malformed_calls_never_trap() {
    let host =
        PlannerHost::from_file(component_path(), None, Limits { memory_bytes: 1 << 30, ..Limits::default() }).unwrap();
    let mut planner = host.instantiate().unwrap();
    let mut g = Gen(SplitMix64::new(0x5eed));
    let start = Instant::now();
    let (mut ok, mut rejected) = (0usize, 0usize);
    for case in 0..CASES {
        assert!(start.elapsed() < TIME_CAP, "time cap reached after {case} cases");
        let sp = space(&mut g);
        let result: Result<(), HostError> = match g.below(22) {
            0 => {
                let (seed, skip, count) =
                    (g.0.next_u64() as u32, g.count(), g.count().min(if g.chance(0.99) { 64 } else { u32::MAX }));
                planner.sobol(&sp, seed, skip, count).map(drop)
            }
            1 => {
                let purpose = [Purpose::BaseDemos, Purpose::Evaluation, Purpose::Candidates, Purpose::Uniform]
                    [g.below(4) as usize];
                planner.derive_seed(g.0.next_u64(), purpose, g.count()).map(drop)
            }
            2 | 3 | 4 => {
                let collected: Vec<Vec<f64>> = (0..g.below(30)).map(|_| state(&mut g, &sp)).collect();
                let (evaluation, history) = (outcomes(&mut g, &sp), outcomes(&mut g, &sp));
                let budget = if g.chance(0.05) { g.count() } else { g.below(12) as u32 };
                let config = SelectConfig {
                    budget,
                    promotion_cap: if g.chance(0.1) { g.count() } else { g.below(budget as u64 + 1) as u32 },
                    candidates: if g.chance(0.1) { g.count() } else { budget.saturating_add(g.below(300) as u32) },
                    seed: g.0.next_u64() as u32,
                    hardness_bias: if g.chance(0.2) { g.f64() } else { g.0.next_f64() * 2.0 },
                    hardness_bandwidth: if g.chance(0.1) { g.f64() } else { 0.05 + g.0.next_f64() },
                };
                planner.select_initial_states(&sp, &collected, &evaluation, &history, &config).map(drop)
            }
            5 => {
                let plan: Vec<Pick> = (0..g.below(12))
                    .map(|_| Pick {
                        state: state(&mut g, &sp),
                        reason: [PickReason::PromotedFailure, PickReason::CoverageFill, PickReason::Counterfactual]
                            [g.below(3) as usize],
                        evaluation_index: g.chance(0.5).then(|| g.below(10) as u32),
                        candidate_index: g.chance(0.5).then(|| g.count()),
                    })
                    .collect();
                planner.replace_with_counterfactual(&plan, g.count()).map(drop)
            }
            6 => planner.wilson(g.u64(), g.u64(), g.f64()).map(drop),
            7 => planner.clopper_pearson(g.u64(), g.u64(), g.f64()).map(drop),
            8 => {
                let s = g.list(30);
                planner.student_t_mean(&s, g.value()).map(drop)
            }
            9 => {
                let (a, b) = (g.list(30), g.list(30));
                planner.welch_difference(&a, &b, g.value()).map(drop)
            }
            10 => planner.mcnemar_exact(g.u64(), g.u64()).map(drop),
            11 => planner.sign_test(g.u64(), g.u64()).map(drop),
            12 => planner.fisher_exact(g.u64(), g.u64(), g.u64(), g.u64()).map(drop),
            13 => {
                let s = g.list(30);
                planner.bootstrap_se(&s, g.count().min(5000), g.0.next_u64()).map(drop)
            }
            14 => {
                let (h, f) = (g.list(20), g.list(20));
                planner.failure_concentration(&h, &f, g.value()).map(drop)
            }
            15 => {
                let r = g.list(40);
                planner.chunk_rewards(&r, g.value(), g.count(), g.chance(0.5)).map(drop)
            }
            16 => {
                let (r, d, v) = (g.list(40), g.list(40), g.list(40));
                planner.lambda_returns(&r, &d, &v, g.value()).map(drop)
            }
            17 => {
                let (r, d, v) = (g.list(40), g.list(40), g.list(40));
                planner.n_step_returns(&r, &d, &v, g.count()).map(drop)
            }
            18 => {
                let s = if g.chance(0.5) {
                    LambdaSchedule::Linear { start: g.value(), anneal_steps: g.u64() }
                } else {
                    LambdaSchedule::Cosine { start: g.value(), anneal_steps: g.u64() }
                };
                planner.lambda_schedule(g.u64(), &s).map(drop)
            }
            19 => {
                let d = g.list(40);
                let tau = g.value();
                planner.expectile_weights(&d, tau).map(drop).and_then(|()| planner.expectile_loss(&d, tau).map(drop))
            }
            20 => {
                let (t, lo, hi) = (g.list(20), g.f64(), g.f64());
                let bins = if g.chance(0.1) { g.count() } else { g.below(60) as u32 };
                let sigma = if g.chance(0.5) { 0.0 } else { g.f64() };
                planner
                    .bin_centers(lo, hi, bins)
                    .map(drop)
                    .and_then(|()| planner.categorical_projection(&t, lo, hi, bins, sigma).map(drop))
                    .and_then(|()| planner.categorical_expectation(&t, lo, hi, bins).map(drop))
            }
            _ => {
                let q = g.list(20);
                planner.best_of_n(&q).map(drop)
            }
        };
        match result {
            Ok(()) => ok += 1,
            Err(HostError::Rejected { error, .. }) => {
                assert!(!error.field().is_empty(), "a rejection without a field: {error}");
                rejected += 1;
            }
            Err(other) => panic!("case {case}: {other}"),
        }
    }
    eprintln!(
        "{CASES} calls in {:.1} s: {ok} returned a value, {rejected} were typed rejections",
        start.elapsed().as_secs_f64()
    );
    assert!(
        ok > CASES / 10 && rejected > CASES / 10,
        "the generator should exercise both paths: {ok} ok, {rejected} rejected"
    );
}
