//! Benchmark binary of the core, driven by `core/benches/compare.py`, which times the public-library
//! baselines in the same run and prints the ratios. Each command prints one JSON line.
//!
//! ```text
//! cargo bench -p mulligan-core --bench core -- select P M C D REPS [DUMP_DIR]
//! cargo bench -p mulligan-core --bench core -- sobol N D REPS
//! cargo bench -p mulligan-core --bench core -- lambda N REPS   (allocating, into a buffer, and a same-bytes memory pass)
//! cargo bench -p mulligan-core --bench core -- memory P M C D
//! ```
//! `select` with P = 0 is plain farthest-point selection. With DUMP_DIR, the candidates and the
//! collected states are written there (raw little-endian f64, point-major) so the baseline can
//! run on exactly the same points and its picks can be compared with ours.

use std::hint::black_box;
use std::time::Instant;

use mulligan_core::select::{SelectConfig, select_initial_states};
use mulligan_core::sobol::{MAX_VALUES, sobol, sobol_unit};
use mulligan_core::space::{Dimension, ResetSpace};
use mulligan_core::targets::{lambda_returns, lambda_returns_into};

fn arg<T: std::str::FromStr>(args: &[String], i: usize, what: &str) -> T {
    args.get(i).and_then(|s| s.parse().ok()).unwrap_or_else(|| {
        eprintln!("usage: see the doc comment of core/benches/core.rs (argument {i}: {what})");
        std::process::exit(2)
    })
}

fn unit_space(d: usize) -> ResetSpace {
    ResetSpace::new((0..d).map(|k| Dimension::linear(&format!("d{k}"), "", 0.0, 1.0)).collect()).expect("valid space")
}

/// Median and minimum of `reps` timings of `f`, in seconds.
fn time<R>(reps: usize, mut f: impl FnMut() -> R) -> (f64, f64, R) {
    let mut times = Vec::with_capacity(reps);
    let mut last = None;
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        let r = black_box(f());
        times.push(t.elapsed().as_secs_f64());
        last = Some(r);
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[0], last.expect("at least one repetition"))
}

fn write_f64(path: &std::path::Path, values: &[f64]) {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
}

fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Reads `a`, `b` and `c` and writes `out` once each, in order (what the λ-return recursion
/// moves, without its dependency chain): the memory bandwidth bound of `lambda_returns_into`.
#[inline(never)]
fn memory_pass(out: &mut [f64], a: &[f64], b: &[f64], c: &[f64]) {
    for (((o, &x), &y), &z) in out.iter_mut().zip(a).zip(b).zip(c) {
        *o = x + y * z;
    }
    black_box(&out);
}

/// Points `0..n` of the unit-cube sequence for `seed`, point-major, in calls of at most
/// [`MAX_VALUES`] values (the core's per-call limit), as a caller wanting more must make them.
fn unit_points(d: usize, seed: u32, n: u32) -> Vec<f64> {
    let block = (MAX_VALUES / d as u64) as u32;
    let mut out = Vec::with_capacity(n as usize * d);
    let mut skip = 0;
    while skip < n {
        let count = block.min(n - skip);
        out.extend(sobol_unit(d, seed, skip, count).expect("sobol"));
        skip += count;
    }
    out
}

const CANDIDATE_SEED: u32 = 7;
const COLLECTED_SEED: u32 = 1234;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    match args.first().map(String::as_str) {
        Some("select") | Some("memory") => {
            let (p, m, c, d): (u32, u32, u32, usize) =
                (arg(&args, 1, "P"), arg(&args, 2, "M"), arg(&args, 3, "C"), arg(&args, 4, "D"));
            let space = unit_space(d);
            let collected = sobol(&space, COLLECTED_SEED, 0, p).expect("collected states");
            let cfg =
                SelectConfig { budget: m, promotion_cap: 0, candidates: c, seed: CANDIDATE_SEED, ..Default::default() };
            if args[0] == "memory" {
                let before = peak_rss_mb();
                let plan = select_initial_states(&space, &collected, &[], &[], &cfg).expect("select");
                println!(
                    "{{\"case\":\"memory\",\"P\":{p},\"M\":{m},\"C\":{c},\"d\":{d},\"peak_rss_mb\":{:.1},\"rss_before_mb\":{before:.1},\"picks\":{}}}",
                    peak_rss_mb(),
                    plan.len()
                );
                return;
            }
            let reps: usize = arg(&args, 5, "REPS");
            if let Some(dir) = args.get(6) {
                let dir = std::path::Path::new(dir);
                write_f64(&dir.join("candidates.f64"), &unit_points(d, CANDIDATE_SEED, c));
                let flat: Vec<f64> = collected.iter().flatten().copied().collect();
                write_f64(&dir.join("collected.f64"), &flat);
            }
            let (median, min, plan) =
                time(reps, || select_initial_states(&space, &collected, &[], &[], &cfg).expect("select"));
            let picks: Vec<String> = plan.iter().map(|p| p.candidate_index.unwrap_or(u32::MAX).to_string()).collect();
            println!(
                "{{\"case\":\"select\",\"P\":{p},\"M\":{m},\"C\":{c},\"d\":{d},\"median_s\":{median:.6},\"min_s\":{min:.6},\"picks\":[{}]}}",
                picks.join(",")
            );
        }
        Some("sobol") => {
            let (n, d, reps): (u32, usize, usize) = (arg(&args, 1, "N"), arg(&args, 2, "D"), arg(&args, 3, "REPS"));
            let (median, min, pts) = time(reps, || unit_points(d, CANDIDATE_SEED, n));
            let mean = pts.iter().sum::<f64>() / pts.len() as f64;
            println!(
                "{{\"case\":\"sobol\",\"N\":{n},\"d\":{d},\"median_s\":{median:.6},\"min_s\":{min:.6},\"mean\":{mean:.6}}}"
            );
        }
        Some("lambda") => {
            let (n, reps): (usize, usize) = (arg(&args, 1, "N"), arg(&args, 2, "REPS"));
            let mut rng = mulligan_core::rng::SplitMix64::new(5);
            let rewards: Vec<f64> = (0..n).map(|_| if rng.next_f64() < 0.01 { 1.0 } else { 0.0 }).collect();
            let discounts: Vec<f64> = (0..n).map(|_| if rng.next_f64() < 0.002 { 0.0 } else { 0.99 }).collect();
            let values: Vec<f64> = (0..n).map(|_| rng.next_f64()).collect();
            let (median, min, g) = time(reps, || lambda_returns(&rewards, &discounts, &values, 0.95).expect("lambda"));
            let mut out = vec![0.0; n];
            // The physical limit, alternating with ours so noise hits both: one pass over the
            // same bytes (read the three inputs, write the output), vectorized, no recursion.
            let (mut into, mut pass) = (Vec::with_capacity(reps), Vec::with_capacity(reps));
            for _ in 0..reps.max(1) {
                into.push(
                    time(1, || lambda_returns_into(&mut out, &rewards, &discounts, &values, 0.95).expect("lambda")).0,
                );
                pass.push(time(1, || memory_pass(&mut out, &rewards, &discounts, &values)).0);
            }
            let median_of = |mut v: Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            println!(
                "{{\"case\":\"lambda\",\"N\":{n},\"median_s\":{median:.6},\"min_s\":{min:.6},\"median_into_s\":{:.6},\"median_memory_pass_s\":{:.6},\"checksum\":{:.9}}}",
                median_of(into),
                median_of(pass),
                g.iter().sum::<f64>()
            );
        }
        _ => {
            eprintln!("usage: see the doc comment of core/benches/core.rs");
            std::process::exit(2);
        }
    }
}
