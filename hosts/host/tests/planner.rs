//! The planner component against the native core: import-free, bit-identical results on random
//! inputs, typed rejections of malformed inputs, fuel and memory limits, the artifact cache.
//! Needs `target/components/planner.wasm` (`cargo xtask build-components`; `cargo xtask test`
//! builds it and names the folder in `MULLIGAN_COMPONENTS`).

mod common;

use common::component_path;
use std::sync::OnceLock;

use mulligan_core::select::{Outcome, SelectConfig};
use mulligan_core::space::{Dimension, ResetSpace};
use mulligan_core::{select, sobol, stats, targets};
use mulligan_host::{HostError, Limits, PlannerHost};
use proptest::prelude::*;

fn host() -> &'static PlannerHost {
    static HOST: OnceLock<PlannerHost> = OnceLock::new();
    HOST.get_or_init(|| PlannerHost::from_file(component_path(), None, Limits::default()).expect("planner loads"))
}

#[test]
fn the_component_imports_nothing() {
    let bytes = std::fs::read(component_path()).unwrap();
    let (saw_component, imports) = common::component_imports(&bytes);
    assert!(saw_component, "planner.wasm is not a component");
    assert!(imports.is_empty(), "the planner component imports {imports:?}");
}

fn space_from(dims: &[(f64, f64, bool)]) -> ResetSpace {
    ResetSpace::new(
        dims.iter()
            .enumerate()
            .map(|(i, &(low, span, periodic))| Dimension {
                name: format!("d{i}"),
                unit: "m".into(),
                low,
                high: low + span,
                periodic,
            })
            .collect(),
    )
    .unwrap()
}

fn arb_dims() -> impl Strategy<Value = Vec<(f64, f64, bool)>> {
    prop::collection::vec((-5.0f64..5.0, 0.01f64..3.0, any::<bool>()), 1..=5)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn sobol_and_select_match_native_bit_for_bit(
        dims in arb_dims(),
        seed in any::<u32>(),
        skip in 0u32..70_000,
        p in 0u32..60,
        m in 1u32..20,
        extra in 0u32..2000,
        fail_mask in any::<u64>(),
        bias in prop::sample::select(vec![0.0, 1.5]),
    ) {
        let space = space_from(&dims);
        let mut planner = host().instantiate().unwrap();
        let native = sobol::sobol(&space, seed, skip, 9).unwrap();
        let hosted = planner.sobol(&space, seed, skip, 9).unwrap();
        prop_assert_eq!(bits(&native), bits(&hosted));

        let collected = sobol::sobol(&space, seed ^ 1, 0, p).unwrap();
        let evaluation: Vec<Outcome> = sobol::sobol(&space, seed ^ 2, 0, 20)
            .unwrap()
            .into_iter()
            .enumerate()
            .map(|(i, state)| {
                let failed = fail_mask >> i & 1 == 1;
                Outcome { state, success: !failed, failed_stage: failed.then_some((i % 3) as u32) }
            })
            .collect();
        let config = SelectConfig { budget: m, promotion_cap: m / 2, candidates: m + extra, seed, hardness_bias: bias, ..Default::default() };
        let native = select::select_initial_states(&space, &collected, &evaluation, &evaluation, &config).unwrap();
        let hosted = planner.select_initial_states(&space, &collected, &evaluation, &evaluation, &config).unwrap();
        prop_assert_eq!(&native, &hosted);
        prop_assert_eq!(bits(&native.iter().map(|p| p.state.clone()).collect::<Vec<_>>()), bits(&hosted.iter().map(|p| p.state.clone()).collect::<Vec<_>>()));
        for at in [0u32, m / 2] {
            let n = select::replace_with_counterfactual(&native, at);
            let h = planner.replace_with_counterfactual(&hosted, at);
            match (n, h) {
                (Ok(n), Ok(h)) => prop_assert_eq!(n, h),
                (Err(n), Err(HostError::Rejected { error, .. })) => prop_assert_eq!(n, error),
                (n, h) => prop_assert!(false, "native {n:?} vs hosted {h:?}"),
            }
        }
    }

    #[test]
    fn statistics_and_targets_match_native_bit_for_bit(
        samples in prop::collection::vec(-100.0f64..100.0, 2..40),
        other in prop::collection::vec(-100.0f64..100.0, 2..40),
        k in 0u64..200,
        extra in 0u64..200,
        z in 0.5f64..3.0,
        conf in 0.5f64..0.999,
        lambda in 0.0f64..1.0,
        seed in any::<u64>(),
    ) {
        let mut planner = host().instantiate().unwrap();
        let n = k + extra.max(1);
        prop_assert_eq!(stats::wilson(k, n, z).unwrap(), planner.wilson(k, n, z).unwrap());
        prop_assert_eq!(stats::clopper_pearson(k, n, conf).unwrap(), planner.clopper_pearson(k, n, conf).unwrap());
        prop_assert_eq!(stats::student_t_mean(&samples, conf).unwrap(), planner.student_t_mean(&samples, conf).unwrap());
        prop_assert_eq!(stats::welch_difference(&samples, &other, conf).unwrap(), planner.welch_difference(&samples, &other, conf).unwrap());
        prop_assert_eq!(stats::mcnemar_exact(k, extra).unwrap().to_bits(), planner.mcnemar_exact(k, extra).unwrap().to_bits());
        prop_assert_eq!(stats::sign_test(k, n).unwrap().to_bits(), planner.sign_test(k, n).unwrap().to_bits());
        prop_assert_eq!(stats::fisher_exact(k, extra, n, k / 2).unwrap().to_bits(), planner.fisher_exact(k, extra, n, k / 2).unwrap().to_bits());
        prop_assert_eq!(stats::bootstrap_se(&samples, 200, seed).unwrap().to_bits(), planner.bootstrap_se(&samples, 200, seed).unwrap().to_bits());
        let fails: Vec<f64> = samples.iter().map(|v| if *v > 0.0 { 1.0 } else { 0.0 }).collect();
        prop_assert_eq!(
            stats::failure_concentration(&samples, &fails, 0.25).map(f64::to_bits).ok(),
            planner.failure_concentration(&samples, &fails, 0.25).map(f64::to_bits).ok()
        );

        let rewards: Vec<f64> = samples.iter().map(|v| (v / 100.0).abs()).collect();
        let discounts: Vec<f64> = samples.iter().map(|v| if *v > 90.0 { 0.0 } else { 0.99 }).collect();
        let values: Vec<f64> = other.iter().cycle().take(rewards.len()).copied().collect();
        prop_assert_eq!(bits1(&targets::lambda_returns(&rewards, &discounts, &values, lambda).unwrap()), bits1(&planner.lambda_returns(&rewards, &discounts, &values, lambda).unwrap()));
        prop_assert_eq!(bits1(&targets::n_step_returns(&rewards, &discounts, &values, 3).unwrap()), bits1(&planner.n_step_returns(&rewards, &discounts, &values, 3).unwrap()));
        let c = targets::chunk_rewards(&rewards, 0.99, 4, true).unwrap();
        let h = planner.chunk_rewards(&rewards, 0.99, 4, true).unwrap();
        prop_assert_eq!((bits1(&c.sums), bits1(&c.discounts)), (bits1(&h.sums), bits1(&h.discounts)));
        let sched = targets::LambdaSchedule::Cosine { start: 0.95, anneal_steps: 1000 };
        prop_assert_eq!(targets::lambda_schedule(k * 7, &sched).unwrap().to_bits(), planner.lambda_schedule(k * 7, &sched).unwrap().to_bits());
        prop_assert_eq!(bits1(&targets::expectile_weights(&samples, 0.7).unwrap()), bits1(&planner.expectile_weights(&samples, 0.7).unwrap()));
        prop_assert_eq!(targets::expectile_loss(&samples, 0.7).unwrap().to_bits(), planner.expectile_loss(&samples, 0.7).unwrap().to_bits());
        prop_assert_eq!(bits1(&targets::bin_centers(-1.0, 2.0, 21).unwrap()), bits1(&planner.bin_centers(-1.0, 2.0, 21).unwrap()));
        for sigma in [0.0, 0.07] {
            let p = targets::categorical_projection(&samples, -50.0, 50.0, 51, sigma).unwrap();
            prop_assert_eq!(bits1(&p), bits1(&planner.categorical_projection(&samples, -50.0, 50.0, 51, sigma).unwrap()));
            prop_assert_eq!(bits1(&targets::categorical_expectation(&p, -50.0, 50.0, 51).unwrap()), bits1(&planner.categorical_expectation(&p, -50.0, 50.0, 51).unwrap()));
        }
        prop_assert_eq!(targets::best_of_n(&samples).unwrap(), planner.best_of_n(&samples).unwrap());
    }
}

fn bits(states: &[Vec<f64>]) -> Vec<Vec<u64>> {
    states.iter().map(|s| bits1(s)).collect()
}

fn bits1(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn malformed_inputs_are_typed_rejections_not_traps() {
    let mut planner = host().instantiate().unwrap();
    let space = space_from(&[(0.0, 1.0, false), (0.0, 6.0, true)]);
    let rejected = |r: Result<(), HostError>, field: &str| match r {
        Err(HostError::Rejected { error, .. }) => assert_eq!(error.field(), field, "{error}"),
        other => panic!("expected a rejection of {field}, got {other:?}"),
    };
    let cfg = SelectConfig { budget: 4, promotion_cap: 1, candidates: 64, ..Default::default() };
    rejected(planner.sobol(&space, 0, 0, u32::MAX).map(drop), "count");
    rejected(
        planner.select_initial_states(&space, &[vec![f64::NAN, 1.0]], &[], &[], &cfg).map(drop),
        "collected[0][0]",
    );
    rejected(planner.select_initial_states(&space, &[vec![0.5]], &[], &[], &cfg).map(drop), "collected[0]");
    rejected(planner.select_initial_states(&space, &[vec![0.5, 7.0]], &[], &[], &cfg).map(drop), "collected[0][1]");
    let bad_eval = [Outcome { state: vec![0.1, f64::INFINITY], success: false, failed_stage: Some(0) }];
    rejected(planner.select_initial_states(&space, &[], &bad_eval, &[], &cfg).map(drop), "evaluation[0].state[1]");
    rejected(
        planner.select_initial_states(&space, &[], &[], &[], &SelectConfig { candidates: 2, ..cfg.clone() }).map(drop),
        "config.candidates",
    );
    rejected(planner.wilson(3, 2, 1.0).map(drop), "successes");
    rejected(planner.student_t_mean(&[1.0], 0.95).map(drop), "samples");
    rejected(planner.best_of_n(&[]).map(drop), "q");
    rejected(planner.best_of_n(&[1.0, f64::NAN]).map(drop), "q[1]");
    rejected(planner.lambda_returns(&[1.0], &[1.0, 1.0], &[0.0], 0.5).map(drop), "discounts");
    // The instance is still healthy after every rejection.
    assert_eq!(planner.sobol(&space, 1, 0, 3).unwrap().len(), 3);
}

#[test]
fn fuel_and_memory_limits_stop_a_call_and_the_next_call_works() {
    let small_fuel =
        PlannerHost::from_file(component_path(), None, Limits { fuel_per_call: 2_000_000, ..Limits::default() })
            .unwrap();
    let mut planner = small_fuel.instantiate().unwrap();
    let space = space_from(&[(0.0, 1.0, false); 5]);
    let cfg = SelectConfig { budget: 50, promotion_cap: 0, candidates: 200_000, ..Default::default() };
    match planner.select_initial_states(&space, &[], &[], &[], &cfg) {
        Err(HostError::OutOfFuel { function, limit, .. }) => {
            assert_eq!((function, limit), ("select-initial-states", 2_000_000))
        }
        other => panic!("expected OutOfFuel, got {other:?}"),
    }
    assert_eq!(planner.sobol(&space, 1, 0, 3).unwrap().len(), 3, "a fresh instance serves the next call");

    let small_memory =
        PlannerHost::from_file(component_path(), None, Limits { memory_bytes: 16 << 20, ..Limits::default() }).unwrap();
    let mut planner = small_memory.instantiate().unwrap();
    // 800 000 points × 5 dimensions: within the core's cap of 2^22 values, 32 MB > 16 MiB.
    match planner.sobol(&space, 1, 0, 800_000) {
        Err(HostError::Trap { function: "sobol", message, .. }) => {
            assert!(message.contains("memory") || message.contains("grow"), "{message}")
        }
        other => panic!("expected a trap at the memory limit, got {other:?}"),
    }
    assert_eq!(planner.sobol(&space, 1, 0, 3).unwrap().len(), 3);
}

#[test]
fn the_cache_keeps_the_compiled_artifact() {
    let dir = std::env::temp_dir().join(format!("mulligan-host-cache-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let first = PlannerHost::from_file(component_path(), Some(&dir), Limits::default()).unwrap();
    let files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(files[0].extension().is_some_and(|e| e == "cwasm"));
    let second = PlannerHost::from_file(component_path(), Some(&dir), Limits::default()).unwrap();
    let space = space_from(&[(0.0, 1.0, false), (0.0, 2.0, true)]);
    assert_eq!(
        first.instantiate().unwrap().sobol(&space, 4, 0, 8).unwrap(),
        second.instantiate().unwrap().sobol(&space, 4, 0, 8).unwrap()
    );
    // A corrupt artifact is recompiled and replaced, not trusted.
    std::fs::write(&files[0], b"not an artifact").unwrap();
    let third = PlannerHost::from_file(component_path(), Some(&dir), Limits::default()).unwrap();
    assert_eq!(third.instantiate().unwrap().sobol(&space, 4, 0, 8).unwrap().len(), 8);
    assert!(std::fs::metadata(&files[0]).unwrap().len() > 1000);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_missing_or_broken_component_is_a_load_error() {
    match PlannerHost::from_file("/nonexistent/planner.wasm", None, Limits::default()) {
        Err(HostError::Load { component, message }) => {
            assert!(component == "planner.wasm" && message.contains("reading"), "{message}")
        }
        other => panic!("{:?}", other.map(|_| ())),
    }
    assert!(matches!(PlannerHost::from_bytes(b"\0asm garbage", None, Limits::default()), Err(HostError::Load { .. })));
}
