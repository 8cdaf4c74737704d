//! The planner through the component against the native core, in one process, alternating:
//! `cargo xtask build-components && cargo bench -p mulligan-host --bench component`.
//! Prints medians and the ratio component / native (goal ≤ 1.5× for the heavy calls), the
//! overhead of a small call, compile and instantiate times, and the size of `planner.wasm`.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use mulligan_core::select::{SelectConfig, select_initial_states};
use mulligan_core::sobol::sobol;
use mulligan_core::space::{Dimension, ResetSpace};
use mulligan_core::targets::lambda_returns;
use mulligan_host::{Limits, PlannerHost};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time<R>(f: impl FnOnce() -> R) -> f64 {
    let t = Instant::now();
    black_box(f());
    t.elapsed().as_secs_f64()
}

fn main() {
    let path = std::env::var_os("MULLIGAN_COMPONENTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/components"))
        .join("planner.wasm");
    let bytes =
        std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e} (run `cargo xtask build-components`)", path.display()));
    let rounds = 5;

    let compile = median(
        (0..rounds).map(|_| time(|| PlannerHost::from_bytes(&bytes, None, Limits::default()).unwrap())).collect(),
    );
    let cache = std::env::temp_dir().join(format!("mulligan-bench-cache-{}", std::process::id()));
    PlannerHost::from_bytes(&bytes, Some(&cache), Limits::default()).unwrap();
    let cached = median(
        (0..rounds)
            .map(|_| time(|| PlannerHost::from_bytes(&bytes, Some(&cache), Limits::default()).unwrap()))
            .collect(),
    );
    let _ = std::fs::remove_dir_all(&cache);
    let host = PlannerHost::from_bytes(&bytes, None, Limits::default()).unwrap();
    let instantiate = median((0..rounds * 4).map(|_| time(|| host.instantiate().unwrap())).collect());
    let mut planner = host.instantiate().unwrap();

    let space = ResetSpace::new((0..5).map(|k| Dimension::linear(&format!("d{k}"), "", 0.0, 1.0)).collect()).unwrap();
    let collected = sobol(&space, 1234, 0, 1000).unwrap();
    let config = SelectConfig { budget: 100, promotion_cap: 0, candidates: 1_000_000, seed: 7, ..Default::default() };
    let (mut sel_n, mut sel_c) = (Vec::new(), Vec::new());
    let mut g = mulligan_core::rng::SplitMix64::new(5);
    let n = 1_000_000;
    let r: Vec<f64> = (0..n).map(|_| if g.next_f64() < 0.01 { 1.0 } else { 0.0 }).collect();
    let d: Vec<f64> = (0..n).map(|_| if g.next_f64() < 0.002 { 0.0 } else { 0.99 }).collect();
    let v: Vec<f64> = (0..n).map(|_| g.next_f64()).collect();
    let (mut lam_n, mut lam_c, mut small_n, mut small_c) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rounds {
        let (mut a, mut b) = (None, None);
        sel_n.push(time(|| a = Some(select_initial_states(&space, &collected, &[], &[], &config).unwrap())));
        sel_c.push(time(|| b = Some(planner.select_initial_states(&space, &collected, &[], &[], &config).unwrap())));
        assert_eq!(a, b, "component and native picks differ");
        lam_n.push(time(|| lambda_returns(&r, &d, &v, 0.95).unwrap()));
        lam_c.push(time(|| planner.lambda_returns(&r, &d, &v, 0.95).unwrap()));
        small_n.push(
            time(|| {
                for _ in 0..1000 {
                    black_box(mulligan_core::stats::wilson(43, 50, 1.0).unwrap());
                }
            }) / 1000.0,
        );
        small_c.push(
            time(|| {
                for _ in 0..1000 {
                    black_box(planner.wilson(43, 50, 1.0).unwrap());
                }
            }) / 1000.0,
        );
    }
    let row = |name: &str, n: Vec<f64>, c: Vec<f64>, goal: &str| {
        let (n, c) = (median(n), median(c));
        println!("{name:44} native {:>10.3} ms  component {:>10.3} ms  {:>6.2}×  {goal}", n * 1e3, c * 1e3, c / n);
    };
    println!("# {} · planner.wasm {} bytes", path.display(), bytes.len());
    row("select P=1000 M=100 C=1e6 d=5", sel_n, sel_c, "goal ≤ 1.5×");
    row("λ-returns 1e6 steps", lam_n, lam_c, "goal ≤ 1.5×");
    row("wilson (a small call)", small_n, small_c, "per-call overhead");
    println!(
        "{:44} compile {:.1} ms · from the cache {:.1} ms · instantiate {:.3} ms",
        "component",
        compile * 1e3,
        cached * 1e3,
        instantiate * 1e3
    );
}
