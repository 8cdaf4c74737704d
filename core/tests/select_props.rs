//! Property tests of Alg. 2 (SELECTINITIALSTATES) against a brute-force reference: the plain
//! O(C·M) farthest-point loop and a direct reading of the promotion rule.

use mulligan_core::Error;
use mulligan_core::select::{
    IndexStrategy, Outcome, Pick, PickReason, SelectConfig, replace_with_counterfactual, select_initial_states,
    select_initial_states_using,
};
use mulligan_core::sobol::sobol_unit;
use mulligan_core::space::{Dimension, ResetSpace};
use proptest::prelude::*;

/// Squared normalized distance, written out independently of the crate (same arithmetic order).
fn sq(periodic: &[bool], a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for k in 0..periodic.len() {
        let mut g = (a[k] - b[k]).abs();
        if periodic[k] {
            g = g.min(1.0 - g);
        }
        s += g * g;
    }
    s
}

/// The reference: promotion by (stage, index) with unknown stage last, distinct states, ≤ cap;
/// then plain farthest-point selection over all candidates, ties to the lowest index.
fn reference(
    space: &ResetSpace,
    collected: &[Vec<f64>],
    evaluation: &[Outcome],
    cfg: &SelectConfig,
) -> Vec<(PickReason, Option<u32>, Option<u32>)> {
    let d = space.len();
    let periodic = space.periodic_mask();
    let mut out = Vec::new();
    let mut fails: Vec<usize> = (0..evaluation.len()).filter(|&i| !evaluation[i].success).collect();
    fails.sort_by_key(|&i| (evaluation[i].failed_stage.unwrap_or(u32::MAX), i));
    let mut promoted: Vec<Vec<f64>> = Vec::new();
    for i in fails {
        if promoted.len() == cfg.promotion_cap as usize {
            break;
        }
        if promoted.iter().any(|s| s == &evaluation[i].state) {
            continue;
        }
        promoted.push(evaluation[i].state.clone());
        out.push((PickReason::PromotedFailure, Some(i as u32), None));
    }
    let fixed: Vec<Vec<f64>> = collected.iter().chain(&promoted).map(|s| space.to_unit(s, "s").unwrap()).collect();
    let cand = sobol_unit(d, cfg.seed, 0, cfg.candidates).unwrap();
    // Plain farthest-point selection: every candidate's distance to the nearest chosen point,
    // updated after each pick; the pick is the first maximum.
    let mut dmin: Vec<f64> =
        cand.chunks_exact(d).map(|c| fixed.iter().map(|f| sq(periodic, c, f)).fold(f64::INFINITY, f64::min)).collect();
    let mut taken = vec![false; cfg.candidates as usize];
    while out.len() < cfg.budget as usize {
        let mut best = (f64::NEG_INFINITY, usize::MAX);
        for (i, &m) in dmin.iter().enumerate() {
            if !taken[i] && m > best.0 {
                best = (m, i);
            }
        }
        taken[best.1] = true;
        let p = cand[best.1 * d..(best.1 + 1) * d].to_vec();
        for (i, c) in cand.chunks_exact(d).enumerate() {
            dmin[i] = dmin[i].min(sq(periodic, c, &p));
        }
        out.push((PickReason::CoverageFill, None, Some(best.1 as u32)));
    }
    out
}

fn summary(plan: &[Pick]) -> Vec<(PickReason, Option<u32>, Option<u32>)> {
    plan.iter().map(|p| (p.reason, p.evaluation_index, p.candidate_index)).collect()
}

/// A random space of 1–6 dimensions, some periodic.
fn arb_space() -> impl Strategy<Value = ResetSpace> {
    prop::collection::vec((-10.0f64..10.0, 0.01f64..5.0, any::<bool>()), 1..=6).prop_map(|dims| {
        ResetSpace::new(
            dims.into_iter()
                .enumerate()
                .map(|(i, (low, span, periodic))| Dimension {
                    name: format!("d{i}"),
                    unit: "m".into(),
                    low,
                    high: low + span,
                    periodic,
                })
                .collect(),
        )
        .unwrap()
    })
}

/// A state of `space` from unit-cube values, sometimes snapped to a bound.
fn state_in(space: &ResetSpace, u: &[f64]) -> Vec<f64> {
    space
        .dimensions()
        .iter()
        .zip(u)
        .map(|(d, &x)| {
            if x < 0.05 {
                d.low
            } else if x > 0.95 {
                d.high
            } else {
                d.low + x * (d.high - d.low)
            }
        })
        .collect()
}

#[derive(Debug, Clone)]
struct Case {
    space: ResetSpace,
    collected: Vec<Vec<f64>>,
    evaluation: Vec<Outcome>,
    cfg: SelectConfig,
}

fn arb_case() -> impl Strategy<Value = Case> {
    arb_space()
        .prop_flat_map(|space| {
            let d = space.len();
            let unit = prop::collection::vec(0.0f64..1.0, d);
            (
                Just(space),
                prop::collection::vec(unit.clone(), 0..40),
                prop::collection::vec((unit, any::<bool>(), prop::option::of(0u32..3), 0usize..4), 0..30),
                1u32..25,
                0u32..10,
                0u32..400,
                any::<u32>(),
            )
        })
        .prop_map(|(space, collected, evals, budget, cap, extra, seed)| {
            let collected: Vec<Vec<f64>> = collected.iter().map(|u| state_in(&space, u)).collect();
            let mut evaluation: Vec<Outcome> = Vec::new();
            for (u, success, stage, dup) in evals {
                // Sometimes repeat an earlier evaluation state, to exercise the one-promotion-per-state rule.
                let state = if dup == 0 && !evaluation.is_empty() {
                    evaluation[evaluation.len() / 2].state.clone()
                } else {
                    state_in(&space, &u)
                };
                evaluation.push(Outcome { state, success, failed_stage: if success { None } else { stage } });
            }
            let cfg = SelectConfig {
                budget,
                promotion_cap: cap.min(budget),
                candidates: budget + extra,
                seed,
                ..Default::default()
            };
            Case { space, collected, evaluation, cfg }
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// Exactly M picks; the promotion rule; every coverage pick is the farthest candidate at its
    /// time with ties to the lowest index (equality with the brute-force reference).
    #[test]
    fn matches_brute_force_reference(case in arb_case()) {
        let plan = select_initial_states(&case.space, &case.collected, &case.evaluation, &[], &case.cfg).unwrap();
        prop_assert_eq!(plan.len(), case.cfg.budget as usize);
        prop_assert_eq!(summary(&plan), reference(&case.space, &case.collected, &case.evaluation, &case.cfg));
    }

    /// Promotions: ≤ m_f, each an evaluation failure, stage order, distinct; picks never repeat
    /// a candidate; every state lies in the space; coverage picks are the candidates' states.
    #[test]
    fn invariants_hold(case in arb_case()) {
        let plan = select_initial_states(&case.space, &case.collected, &case.evaluation, &[], &case.cfg).unwrap();
        let promoted: Vec<&Pick> = plan.iter().filter(|p| p.reason == PickReason::PromotedFailure).collect();
        prop_assert!(promoted.len() <= case.cfg.promotion_cap as usize);
        prop_assert!(plan[..promoted.len()].iter().all(|p| p.reason == PickReason::PromotedFailure));
        let mut last_stage = 0u64;
        for p in &promoted {
            let o = &case.evaluation[p.evaluation_index.unwrap() as usize];
            prop_assert!(!o.success);
            prop_assert_eq!(&o.state, &p.state);
            let stage = o.failed_stage.map_or(u64::MAX, u64::from);
            prop_assert!(stage >= last_stage);
            last_stage = stage;
        }
        for (i, a) in promoted.iter().enumerate() {
            prop_assert!(promoted[..i].iter().all(|b| b.state != a.state));
        }
        let distinct_failures = {
            let mut v: Vec<&Vec<f64>> = case.evaluation.iter().filter(|o| !o.success).map(|o| &o.state).collect();
            v.dedup_by(|a, b| a == b);
            let mut u: Vec<&Vec<f64>> = Vec::new();
            for s in v { if !u.contains(&s) { u.push(s); } }
            u.len()
        };
        prop_assert_eq!(promoted.len(), distinct_failures.min(case.cfg.promotion_cap as usize));
        let mut idx: Vec<u32> = plan.iter().filter_map(|p| p.candidate_index).collect();
        let n = idx.len();
        idx.sort_unstable();
        idx.dedup();
        prop_assert_eq!(idx.len(), n);
        for p in &plan {
            let checked = case.space.check_state(&p.state, "plan");
            prop_assert!(checked.is_ok());
        }
    }

    /// The k-d tree and the scan give the same picks, and the order of `collected` does not matter.
    #[test]
    fn index_and_input_order_do_not_change_picks(case in arb_case(), rot in 0usize..40) {
        let a = select_initial_states_using(IndexStrategy::Scan, &case.space, &case.collected, &case.evaluation, &[], &case.cfg).unwrap();
        let b = select_initial_states_using(IndexStrategy::KdTree, &case.space, &case.collected, &case.evaluation, &[], &case.cfg).unwrap();
        prop_assert_eq!(&a, &b);
        let mut shuffled = case.collected.clone();
        if !shuffled.is_empty() {
            let r = rot % shuffled.len();
            shuffled.rotate_left(r);
            shuffled.reverse();
        }
        let c = select_initial_states(&case.space, &shuffled, &case.evaluation, &[], &case.cfg).unwrap();
        prop_assert_eq!(&a, &c);
        // Same inputs, same picks.
        let again = select_initial_states(&case.space, &case.collected, &case.evaluation, &[], &case.cfg).unwrap();
        prop_assert_eq!(&a, &again);
    }

    /// A counterfactual keeps the budget, sits right after its source, and removes the last
    /// coverage-fill pick after it.
    #[test]
    fn counterfactual_replacement_keeps_the_budget(case in arb_case(), at in 0u32..30) {
        let plan = select_initial_states(&case.space, &case.collected, &case.evaluation, &[], &case.cfg).unwrap();
        match replace_with_counterfactual(&plan, at) {
            Ok(next) => {
                let at = at as usize;
                prop_assert_eq!(next.len(), plan.len());
                prop_assert_eq!(next[at + 1].reason, PickReason::Counterfactual);
                prop_assert_eq!(&next[at + 1].state, &plan[at].state);
                let last_fill = plan.iter().rposition(|p| p.reason == PickReason::CoverageFill).unwrap();
                prop_assert!(last_fill > at);
                let mut expect: Vec<Pick> = plan.clone();
                expect.remove(last_fill);
                expect.insert(at + 1, next[at + 1].clone());
                prop_assert_eq!(next, expect);
            }
            Err(e) => {
                prop_assert_eq!(e.field(), "at");
                let at = at as usize;
                prop_assert!(at >= plan.len() || !plan[at + 1..].iter().any(|p| p.reason == PickReason::CoverageFill));
            }
        }
    }
}

/// Large cases: many boxes, lazy refreshes, the k-d tree on and off, with and without periodic axes.
#[test]
fn large_cases_match_the_reference() {
    for (dims, periodic, p, m, c, seed) in [
        (5usize, vec![false, false, true, false, true], 2000usize, 60u32, 50_000u32, 1u32),
        (3, vec![false, false, true], 300, 100, 20_000, 2),
        (2, vec![true, true], 0, 80, 30_000, 3),
        (7, vec![false; 7], 500, 40, 10_000, 4),
        (10, vec![false, true, false, false, false, false, false, false, false, true], 400, 30, 8_000, 5),
    ] {
        let space = ResetSpace::new(
            (0..dims)
                .map(|k| Dimension {
                    name: format!("d{k}"),
                    unit: "m".into(),
                    low: -1.0,
                    high: 2.0 + k as f64,
                    periodic: periodic[k],
                })
                .collect(),
        )
        .unwrap();
        let collected = mulligan_core::sobol::sobol(&space, seed + 100, 0, p as u32).unwrap();
        let evaluation: Vec<Outcome> = mulligan_core::sobol::sobol(&space, seed + 200, 0, 50)
            .unwrap()
            .into_iter()
            .enumerate()
            .map(|(i, state)| Outcome {
                state,
                success: i % 3 != 0,
                failed_stage: if i % 3 != 0 { None } else { Some((i % 2) as u32) },
            })
            .collect();
        let cfg = SelectConfig { budget: m, promotion_cap: m / 4, candidates: c, seed, ..Default::default() };
        let expect = reference(&space, &collected, &evaluation, &cfg);
        for strategy in [IndexStrategy::Auto, IndexStrategy::Scan, IndexStrategy::KdTree] {
            let plan = select_initial_states_using(strategy, &space, &collected, &evaluation, &[], &cfg).unwrap();
            assert_eq!(summary(&plan), expect, "dims {dims} strategy {strategy:?}");
        }
    }
}

fn space3() -> ResetSpace {
    ResetSpace::new(vec![
        Dimension::linear("x", "m", -0.115, 0.115),
        Dimension::linear("y", "m", -0.255, 0.255),
        Dimension::periodic("yaw", "rad", 0.0, std::f64::consts::TAU),
    ])
    .unwrap()
}

#[test]
fn bad_inputs_are_typed_errors_naming_the_field() {
    let s = space3();
    let ok = vec![0.0, 0.0, 1.0];
    let cfg = SelectConfig { budget: 5, promotion_cap: 2, candidates: 64, ..Default::default() };
    let fail = |state: Vec<f64>| Outcome { state, success: false, failed_stage: Some(0) };
    type Case<'a> = (Vec<Vec<f64>>, Vec<Outcome>, Vec<Outcome>, SelectConfig, &'a str);
    let cases: Vec<Case> = vec![
        (vec![vec![f64::NAN, 0.0, 1.0]], vec![], vec![], cfg.clone(), "collected[0][0]"),
        (vec![ok.clone(), vec![0.2, 0.0, 1.0]], vec![], vec![], cfg.clone(), "collected[1][0]"),
        (vec![vec![0.0, 0.0]], vec![], vec![], cfg.clone(), "collected[0]"),
        (vec![], vec![fail(vec![0.0, 9.0, 1.0])], vec![], cfg.clone(), "evaluation[0].state[1]"),
        (
            vec![],
            vec![Outcome { state: ok.clone(), success: true, failed_stage: Some(1) }],
            vec![],
            cfg.clone(),
            "evaluation[0].failed_stage",
        ),
        (vec![], vec![], vec![fail(vec![0.0, 0.0, f64::INFINITY])], cfg.clone(), "history[0].state[2]"),
        (vec![], vec![], vec![], SelectConfig { candidates: 4, ..cfg.clone() }, "config.candidates"),
        (vec![], vec![], vec![], SelectConfig { candidates: u32::MAX, ..cfg.clone() }, "config.candidates"),
        (vec![], vec![], vec![], SelectConfig { budget: 0, ..cfg.clone() }, "config.budget"),
        (vec![], vec![], vec![], SelectConfig { promotion_cap: 6, ..cfg.clone() }, "config.promotion_cap"),
        (vec![], vec![], vec![], SelectConfig { hardness_bias: f64::NAN, ..cfg.clone() }, "config.hardness_bias"),
        (vec![], vec![], vec![], SelectConfig { hardness_bias: -1.0, ..cfg.clone() }, "config.hardness_bias"),
        (vec![], vec![], vec![], SelectConfig { hardness_bandwidth: 0.0, ..cfg.clone() }, "config.hardness_bandwidth"),
    ];
    for (collected, evaluation, history, cfg, field) in cases {
        let err = select_initial_states(&s, &collected, &evaluation, &history, &cfg).unwrap_err();
        assert!(matches!(err, Error::InvalidInput { .. }), "{err}");
        assert_eq!(err.field(), field, "{err}");
    }
    // Too many candidate values for a wide space (C ≤ 2^24, but C × d ≤ 2^26).
    let wide = ResetSpace::new((0..16).map(|k| Dimension::linear(&format!("d{k}"), "", 0.0, 1.0)).collect()).unwrap();
    let big = SelectConfig { candidates: 1 << 23, ..cfg.clone() };
    assert_eq!(
        select_initial_states(&wide, &Vec::<Vec<f64>>::new(), &[], &[], &big).unwrap_err().field(),
        "config.candidates"
    );
    // Work a call could not finish in seconds (in the component: before its fuel runs out) is
    // refused at once, natively as in the component.
    let huge = SelectConfig { budget: 70_000, promotion_cap: 0, candidates: 70_000, ..cfg.clone() };
    let t = std::time::Instant::now();
    assert_eq!(
        select_initial_states(&s, &Vec::<Vec<f64>>::new(), &[], &[], &huge).unwrap_err().field(),
        "config.budget"
    );
    assert!(t.elapsed() < std::time::Duration::from_secs(5), "refused before any work");
    let many =
        vec![Outcome { state: ok.clone(), success: true, failed_stage: None }; mulligan_core::select::MAX_STATES + 1];
    assert_eq!(select_initial_states(&s, &Vec::<Vec<f64>>::new(), &many, &[], &cfg).unwrap_err().field(), "evaluation");
    assert_eq!(select_initial_states(&s, &Vec::<Vec<f64>>::new(), &[], &many, &cfg).unwrap_err().field(), "history");
    let plan = select_initial_states(&s, std::slice::from_ref(&ok), &[], &[], &cfg).unwrap();
    assert_eq!(replace_with_counterfactual(&plan, 99).unwrap_err().field(), "at");
    assert_eq!(replace_with_counterfactual(&plan, 4).unwrap_err().field(), "at");
    let cf = replace_with_counterfactual(&plan, 0).unwrap();
    assert_eq!(replace_with_counterfactual(&cf, 1).unwrap_err().field(), "at");
}

#[test]
fn promotion_order_cap_and_duplicates() {
    let s = space3();
    let st = |x: f64| vec![x, 0.0, 0.0];
    let o = |x: f64, success: bool, failed_stage: Option<u32>| Outcome { state: st(x), success, failed_stage };
    let evaluation = vec![
        o(0.01, false, Some(1)),
        o(0.02, true, None),
        o(0.03, false, None), // unknown stage: after every staged failure
        o(0.04, false, Some(0)),
        o(0.04, false, Some(0)), // the same state again: promoted once
        o(0.05, false, Some(1)),
        o(0.06, false, Some(0)),
    ];
    let cfg = SelectConfig { budget: 8, promotion_cap: 5, candidates: 256, ..Default::default() };
    let plan = select_initial_states(&s, &[st(0.0)], &evaluation, &[], &cfg).unwrap();
    let promoted: Vec<u32> = plan.iter().filter_map(|p| p.evaluation_index).collect();
    assert_eq!(promoted, [3, 6, 0, 5, 2]);
    let cfg = SelectConfig { promotion_cap: 2, ..cfg };
    let plan = select_initial_states(&s, &[st(0.0)], &evaluation, &[], &cfg).unwrap();
    assert_eq!(plan.iter().filter_map(|p| p.evaluation_index).collect::<Vec<_>>(), [3, 6]);
    assert_eq!(plan.iter().filter(|p| p.reason == PickReason::CoverageFill).count(), 6);
}

/// 2·10^5 failures, half of them repeats, all promotable: promotion deduplicates in O(n log n)
/// (it took minutes with a pairwise scan), keeps evaluation order within a stage, and treats
/// `-0.0` as `0.0`.
#[test]
fn many_promoted_failures_are_deduplicated_fast_and_in_order() {
    let s = space3();
    let n = 200_000u32;
    let x = |i: u32| -0.1 + 0.2 * f64::from(i % (n / 2)) / f64::from(n);
    let evaluation: Vec<Outcome> =
        (0..n).map(|i| Outcome { state: vec![x(i), 0.0, 0.0], success: false, failed_stage: Some(0) }).collect();
    let cfg = SelectConfig { budget: n, promotion_cap: n, candidates: n, seed: 1, ..Default::default() };
    let t = std::time::Instant::now();
    let plan = select_initial_states(
        &s,
        &[] as &[Vec<f64>],
        &evaluation,
        &[],
        &SelectConfig { budget: n / 2, promotion_cap: n / 2, ..cfg },
    )
    .unwrap();
    eprintln!("{n} failures promoted in {:?}", t.elapsed());
    let promoted: Vec<u32> = plan.iter().filter_map(|p| p.evaluation_index).collect();
    assert_eq!(promoted, (0..n / 2).collect::<Vec<_>>(), "each distinct state once, first occurrence first");
    let zeros = vec![
        Outcome { state: vec![0.0, 0.0, 0.0], success: false, failed_stage: Some(0) },
        Outcome { state: vec![-0.0, 0.0, 0.0], success: false, failed_stage: Some(0) },
    ];
    let cfg = SelectConfig { budget: 2, promotion_cap: 2, candidates: 16, seed: 1, ..Default::default() };
    let plan = select_initial_states(&s, &[] as &[Vec<f64>], &zeros, &[], &cfg).unwrap();
    assert_eq!(plan.iter().filter_map(|p| p.evaluation_index).collect::<Vec<_>>(), [0]);
}

#[test]
fn plain_fill_from_nothing_starts_at_candidate_zero_and_spreads() {
    let s = space3();
    let cfg = SelectConfig { budget: 16, promotion_cap: 0, candidates: 4096, seed: 3, ..Default::default() };
    let plan = select_initial_states(&s, &Vec::<Vec<f64>>::new(), &[], &[], &cfg).unwrap();
    assert_eq!(plan[0].candidate_index, Some(0));
    // Farthest-point picks are well separated: the closest pair is far apart for 16 points in 3-D.
    let mut closest = f64::INFINITY;
    for (i, a) in plan.iter().enumerate() {
        for b in &plan[..i] {
            closest = closest.min(s.distance(&a.state, &b.state).unwrap());
        }
    }
    assert!(closest > 0.3, "{closest}");
}

#[test]
fn hardness_bias_pulls_the_fill_toward_failures() {
    let s = space3();
    // History: failures clustered at x > 0.05 (the right side), successes elsewhere.
    let hist = sobol_unit(3, 99, 0, 400).unwrap();
    let history: Vec<Outcome> = hist
        .chunks_exact(3)
        .map(|u| {
            let state = s.from_unit(u);
            let success = state[0] < 0.05;
            Outcome { state, success, failed_stage: if success { None } else { Some(0) } }
        })
        .collect();
    let collected = mulligan_core::sobol::sobol(&s, 5, 0, 64).unwrap();
    let share_right = |bias: f64| {
        let cfg = SelectConfig {
            budget: 60,
            promotion_cap: 0,
            candidates: 1 << 14,
            seed: 11,
            hardness_bias: bias,
            ..Default::default()
        };
        let plan = select_initial_states(&s, &collected, &[], &history, &cfg).unwrap();
        plan.iter().filter(|p| p.state[0] > 0.05).count() as f64 / plan.len() as f64
    };
    let plain = share_right(0.0);
    let biased = share_right(3.0);
    // The right side is 0.065/0.23 ≈ 28% of the x range.
    assert!(plain < 0.45, "plain fill {plain}");
    assert!(biased > plain + 0.15, "biased {biased} vs plain {plain}");
    // Bias 0 ignores history entirely.
    let cfg = SelectConfig { budget: 20, promotion_cap: 0, candidates: 4096, ..Default::default() };
    assert_eq!(
        select_initial_states(&s, &collected, &[], &history, &cfg).unwrap(),
        select_initial_states(&s, &collected, &[], &[], &cfg).unwrap()
    );
}

#[test]
fn biased_fill_maximises_the_weighted_score() {
    use mulligan_core::select::hardness::Weights;
    let s = space3();
    let hist = sobol_unit(3, 4, 0, 200).unwrap();
    let history: Vec<Outcome> = hist
        .chunks_exact(3)
        .map(|u| Outcome {
            state: s.from_unit(u),
            success: u[1] < 0.6,
            failed_stage: if u[1] < 0.6 { None } else { Some(1) },
        })
        .collect();
    let collected = mulligan_core::sobol::sobol(&s, 5, 0, 30).unwrap();
    let cfg = SelectConfig {
        budget: 12,
        promotion_cap: 0,
        candidates: 2048,
        seed: 8,
        hardness_bias: 2.0,
        hardness_bandwidth: 0.25,
    };
    let plan = select_initial_states(&s, &collected, &[], &history, &cfg).unwrap();
    let w = Weights::new(&s, &history, 2.0, 0.25).unwrap();
    let per = s.periodic_mask();
    let cand = sobol_unit(3, 8, 0, 2048).unwrap();
    let mut fixed: Vec<Vec<f64>> = collected.iter().map(|c| s.to_unit(c, "c").unwrap()).collect();
    let mut taken = vec![false; 2048];
    for p in &plan {
        let mut best = (f64::NEG_INFINITY, usize::MAX);
        for (i, c) in cand.chunks_exact(3).enumerate() {
            if taken[i] {
                continue;
            }
            let m = fixed.iter().map(|f| sq(per, c, f)).fold(f64::INFINITY, f64::min);
            let f = 1.0 + 2.0 * w.hardness(c);
            let score = m * (f * f);
            if score > best.0 {
                best = (score, i);
            }
        }
        assert_eq!(p.candidate_index, Some(best.1 as u32));
        taken[best.1] = true;
        fixed.push(cand[best.1 * 3..best.1 * 3 + 3].to_vec());
    }
}
