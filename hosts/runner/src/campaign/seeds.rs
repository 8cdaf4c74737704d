//! `mulligan campaign compare`: one report over several campaigns of the same configuration run
//! at different seeds. Reads each campaign's `report/summary.json` and writes seed-level
//! Student-t 95% intervals of each arm's evaluation success per round, the seed-level paired
//! differences of [`Method::COMPARISONS`] (each Mulligan arm against its uniform counterpart,
//! each critic arm against its BC counterpart, the counterfactual demos' ablation against both:
//! mean over seeds of the per-seed difference, t interval), and exact McNemar tests pooled over
//! every seed's paired evaluation states, per round and over all rounds.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use mulligan_campaign::summary::{self, first_difference};
use mulligan_core::stats;
use mulligan_host::fs::write_atomically;
use serde_json::{Value, json};

use super::config::Method;
use crate::Context;
use crate::{Failure, other};

/// One campaign's summary, as `report::write` wrote it.
struct Seed {
    dir: PathBuf,
    summary: Value,
}

fn read(dir: &Path) -> Result<Seed, Failure> {
    let path = dir.join("report").join("summary.json");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        Failure::input(format!(
            "{}: {e} (a campaign writes it when it completes; or run `mulligan campaign report --dir {}`)",
            path.display(),
            dir.display()
        ))
    })?;
    let summary = summary::parse(&text).or_input(|| format!("{}", path.display()))?;
    Ok(Seed { dir: dir.to_path_buf(), summary })
}

/// The evaluation success rate of `arm` at `round` in `seed`, if it was evaluated.
fn rate(seed: &Seed, arm: &str, round: u64) -> Option<f64> {
    seed.summary["results"]["arms"][arm]
        .as_array()?
        .iter()
        .find(|r| r["round"].as_u64() == Some(round))
        .and_then(|r| r["evaluation"]["rate"].as_f64())
        .filter(|v| v.is_finite())
}

/// A t interval as JSON (`null` bounds with fewer than two seeds).
fn t_interval(xs: &[f64]) -> Value {
    let mean = if xs.is_empty() { f64::NAN } else { xs.iter().sum::<f64>() / xs.len() as f64 };
    match stats::student_t_mean(xs, 0.95) {
        Ok(e) => json!({ "seeds": xs.len(), "mean": e.value, "t95": [e.low, e.high] }),
        Err(_) => json!({ "seeds": xs.len(), "mean": mean, "t95": Value::Null }),
    }
}

/// Writes `out/index.html`, `out/success.svg|png` and `out/compare.json` for the campaigns in
/// `dirs`, which must share the task, rounds, budget and evaluation size and differ in seed.
pub fn compare(dirs: &[PathBuf], out: &Path) -> Result<(), Failure> {
    if dirs.len() < 2 {
        return Err(Failure::input("dirs: compare needs at least two campaign folders"));
    }
    let seeds: Vec<Seed> = dirs.iter().map(|d| read(d)).collect::<Result<_, _>>()?;
    let first = &seeds[0].summary;
    for s in &seeds[1..] {
        for key in ["task", "rounds", "budget", "evaluation"] {
            if s.summary[key] != first[key] {
                return Err(Failure::input(format!(
                    "{}: `{key}` is {} but {} has {}",
                    s.dir.display(),
                    s.summary[key],
                    seeds[0].dir.display(),
                    first[key]
                )));
            }
        }
    }
    // Summaries since the configuration went into them: the whole configuration but the seed
    // and the name must agree, or the seeds are not replicates of one experiment.
    for s in &seeds[1..] {
        if let (Some(a), Some(b)) = (first.get("config"), s.summary.get("config"))
            && let Some(key) = first_difference(a, b, "")
        {
            return Err(Failure::input(format!(
                "{}: the configuration differs from {}'s at `{key}` ({} against {}): compare pools seeds of one configuration",
                s.dir.display(),
                seeds[0].dir.display(),
                key.split('.').try_fold(b, |v, k| v.get(k)).unwrap_or(&Value::Null),
                key.split('.').try_fold(a, |v, k| v.get(k)).unwrap_or(&Value::Null),
            )));
        }
    }
    let mut seen = BTreeMap::new();
    for s in &seeds {
        if let Some(other_dir) = seen.insert(s.summary["seed"].to_string(), s.dir.display().to_string()) {
            return Err(Failure::input(format!(
                "{}: seed {} is the seed of {other_dir} too",
                s.dir.display(),
                s.summary["seed"]
            )));
        }
    }
    let rounds = first["rounds"].as_u64().unwrap_or(0);
    let arms: Vec<String> =
        first["results"]["arms"].as_object().map(|m| m.keys().cloned().collect()).unwrap_or_default();

    // Per arm and round: the seed-level t interval of the success rate.
    let mut per_arm = serde_json::Map::new();
    let mut series = Vec::new();
    for arm in &arms {
        let mut rows = Vec::new();
        let mut pts = Vec::new();
        for round in 1..=rounds {
            let xs: Vec<f64> = seeds.iter().filter_map(|s| rate(s, arm, round)).collect();
            let v = t_interval(&xs);
            if let (Some(m), Some(lo), Some(hi)) = (v["mean"].as_f64(), v["t95"][0].as_f64(), v["t95"][1].as_f64()) {
                pts.push((round as u32, m, lo.max(0.0), hi.min(1.0)));
            }
            rows.push(json!({ "round": round, "success": v, "per_seed": xs }));
        }
        series.push((arm.clone(), pts));
        per_arm.insert(arm.clone(), Value::Array(rows));
    }

    // The paired comparisons: the per-seed difference and the pooled paired test.
    let mut paired = Vec::new();
    for (mull, uni) in Method::COMPARISONS {
        let (a, b) = (mull.as_str(), uni.as_str());
        if !arms.iter().any(|x| x == a) || !arms.iter().any(|x| x == b) {
            continue;
        }
        let (mut all_a, mut all_b) = (0u64, 0u64);
        for round in 1..=rounds {
            let diffs: Vec<f64> = seeds.iter().filter_map(|s| Some(rate(s, a, round)? - rate(s, b, round)?)).collect();
            let (mut a_only, mut b_only) = (0u64, 0u64);
            for s in &seeds {
                for t in s.summary["results"]["paired_mcnemar"].as_array().into_iter().flatten() {
                    if t["a"] == a && t["b"] == b && t["round"].as_u64() == Some(round) {
                        a_only += t["a_only"].as_u64().unwrap_or(0);
                        b_only += t["b_only"].as_u64().unwrap_or(0);
                    }
                }
            }
            all_a += a_only;
            all_b += b_only;
            let p = stats::mcnemar_exact(a_only, b_only).unwrap_or(f64::NAN);
            paired.push(json!({ "round": round, "a": a, "b": b, "difference": t_interval(&diffs),
                "a_only": a_only, "b_only": b_only, "mcnemar_p": p }));
        }
        let p = stats::mcnemar_exact(all_a, all_b).unwrap_or(f64::NAN);
        paired.push(json!({ "round": "pooled", "a": a, "b": b, "a_only": all_a, "b_only": all_b, "mcnemar_p": p }));
    }

    std::fs::create_dir_all(out).or_other(|| format!("cannot create {}", out.display()))?;
    let svg = super::plots::chart(
        "Evaluation success per round: mean over seeds, Student-t 95%",
        "success rate",
        rounds as u32,
        &series,
        false,
        0.0,
    )?;
    super::plots::save(out, "success", &svg, &crate::card::fonts())?;

    let f = |v: &Value| v.as_f64().map_or("–".to_string(), |x| if x.is_nan() { "–".into() } else { format!("{x:.3}") });
    let seed_list: Vec<String> = seeds.iter().map(|s| s.summary["seed"].to_string()).collect();
    let mut html = format!(
        "<!doctype html><meta charset=\"utf-8\"><title>Mulligan: {n} seeds</title><style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}</style><h1>{task}: {n} seeds</h1><p>Seeds {seeds} · {rounds} rounds · M = {m} · K = {k}. Intervals are seed-level Student-t 95% (each seed's success rate is one sample).</p><img src=\"success.svg\"><h2>Success per round</h2><table><tr><th>arm</th><th>round</th><th>mean</th><th>t 95%</th><th>per seed</th></tr>",
        n = seeds.len(),
        task = first["task"].as_str().unwrap_or(""),
        seeds = seed_list.join(", "),
        m = first["budget"],
        k = first["evaluation"],
    );
    for (arm, rows) in &per_arm {
        for r in rows.as_array().into_iter().flatten() {
            let per_seed: Vec<String> = r["per_seed"].as_array().into_iter().flatten().map(&f).collect();
            let _ = write!(
                html,
                "<tr><td>{arm}</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td>{}</td></tr>",
                r["round"],
                f(&r["success"]["mean"]),
                f(&r["success"]["t95"][0]),
                f(&r["success"]["t95"][1]),
                per_seed.join(" ")
            );
        }
    }
    html += "</table><h2>Paired comparisons</h2><p>Mulligan against uniform initial states with the same learner; the critic's reranking against the actor alone with the same initial states; and the ablation hg-dagger+mulligan-no-cf (Alg. 2 states, no counterfactual demos) against full Mulligan and against uniform. Difference = mean over seeds of (A − B) success, Student-t 95%; McNemar exact on the discordant evaluation states pooled over seeds. The McNemar test takes each seed's trained models as fixed, so it leaves out the variance of training on noisy collections; the seed-level t interval counts it.</p><table><tr><th>round</th><th>A</th><th>B</th><th>A − B</th><th>t 95%</th><th>A only</th><th>B only</th><th>p</th></tr>";
    for p in &paired {
        let _ = write!(
            html,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            p["round"],
            p["a"].as_str().unwrap_or(""),
            p["b"].as_str().unwrap_or(""),
            f(&p["difference"]["mean"]),
            f(&p["difference"]["t95"][0]),
            f(&p["difference"]["t95"][1]),
            p["a_only"],
            p["b_only"],
            f(&p["mcnemar_p"])
        );
    }
    html += "</table>";
    write_atomically(&out.join("index.html"), html.as_bytes()).or_other(|| "writing index.html")?;
    let dirs: Vec<String> = seeds.iter().map(|s| s.dir.display().to_string()).collect();
    let summary = json!({ "task": first["task"], "rounds": rounds, "budget": first["budget"], "evaluation": first["evaluation"],
        "seeds": seed_list, "campaigns": dirs, "arms": per_arm, "paired": paired });
    write_atomically(&out.join("compare.json"), serde_json::to_string_pretty(&summary).map_err(other)?.as_bytes())
        .or_other(|| "writing compare.json")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A campaign folder with a summary of two arms over two rounds.
    fn campaign(root: &Path, seed: u64, rates: [[f64; 2]; 2], discordant: [u64; 2]) -> PathBuf {
        let dir = root.join(format!("seed-{seed}"));
        std::fs::create_dir_all(dir.join("report")).unwrap();
        let arm = |r: [f64; 2]| json!([{ "round": 1, "evaluation": { "rate": r[0] } }, { "round": 2, "evaluation": { "rate": r[1] } }]);
        let summary = json!({ "task": "square-broad", "rounds": 2, "budget": 10, "evaluation": 20, "seed": seed,
            "results": { "arms": { "hg-dagger": arm(rates[0]), "hg-dagger+mulligan": arm(rates[1]) },
              "paired_mcnemar": [
                { "round": 1, "a": "hg-dagger+mulligan", "b": "hg-dagger", "a_only": discordant[0], "b_only": discordant[1] },
                { "round": 2, "a": "hg-dagger+mulligan", "b": "hg-dagger", "a_only": discordant[0], "b_only": discordant[1] },
              ] } });
        std::fs::write(dir.join("report/summary.json"), summary.to_string()).unwrap();
        dir
    }

    #[test]
    fn seeds_give_t_intervals_and_pooled_tests() {
        let tmp = tempfile::tempdir().unwrap();
        let dirs = vec![
            campaign(tmp.path(), 1, [[0.2, 0.4], [0.3, 0.6]], [3, 1]),
            campaign(tmp.path(), 2, [[0.1, 0.5], [0.3, 0.5]], [4, 0]),
            campaign(tmp.path(), 3, [[0.3, 0.3], [0.2, 0.7]], [2, 2]),
        ];
        let out = tmp.path().join("report");
        compare(&dirs, &out).unwrap();
        let c: Value = serde_json::from_str(&std::fs::read_to_string(out.join("compare.json")).unwrap()).unwrap();
        let r2 = &c["arms"]["hg-dagger+mulligan"][1]["success"];
        let want = stats::student_t_mean(&[0.6, 0.5, 0.7], 0.95).unwrap();
        assert!((r2["mean"].as_f64().unwrap() - 0.6).abs() < 1e-12, "{r2}");
        assert_eq!(r2["t95"][0].as_f64().unwrap(), want.low);
        assert_eq!(r2["t95"][1].as_f64().unwrap(), want.high);
        let d1 = &c["paired"][0];
        assert_eq!((d1["a_only"].as_u64(), d1["b_only"].as_u64()), (Some(9), Some(3)));
        assert_eq!(d1["mcnemar_p"].as_f64().unwrap(), stats::mcnemar_exact(9, 3).unwrap());
        let diff = stats::student_t_mean(&[0.1, 0.2, -0.1], 0.95).unwrap();
        assert!((d1["difference"]["mean"].as_f64().unwrap() - diff.value).abs() < 1e-12);
        let pooled = &c["paired"][2];
        assert_eq!(pooled["round"], "pooled");
        assert_eq!(pooled["a_only"].as_u64(), Some(18));
        for f in ["index.html", "success.svg", "success.png"] {
            assert!(out.join(f).is_file(), "{f}");
        }
    }

    #[test]
    fn mismatched_or_missing_campaigns_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        let a = campaign(tmp.path(), 1, [[0.2, 0.4], [0.3, 0.6]], [0, 0]);
        let out = tmp.path().join("report");
        let err = |dirs: &[PathBuf]| match compare(dirs, &out) {
            Err(e @ Failure::Input(_)) => e.message(),
            Err(e @ Failure::Other(_)) => panic!("not an input error: {}", e.message()),
            Ok(()) => panic!("accepted"),
        };
        assert!(err(std::slice::from_ref(&a)).contains("at least two"));
        let missing = tmp.path().join("nothing");
        assert!(err(&[a.clone(), missing]).contains("summary.json"));
        let b = campaign(tmp.path(), 2, [[0.2, 0.4], [0.3, 0.6]], [0, 0]);
        let text =
            std::fs::read_to_string(b.join("report/summary.json")).unwrap().replace("\"budget\":10", "\"budget\":12");
        std::fs::write(b.join("report/summary.json"), text).unwrap();
        assert!(err(&[a.clone(), b]).contains("`budget`"));
        let same = tmp.path().join("again");
        std::fs::create_dir_all(same.join("report")).unwrap();
        std::fs::copy(a.join("report/summary.json"), same.join("report/summary.json")).unwrap();
        assert!(err(&[a.clone(), same]).contains("seed 1"));
        // Rates that are not rates, counts that are not counts.
        for (from, to, field) in [
            ("\"rate\":0.4", "\"rate\":7.5", "results.arms.hg-dagger[1].evaluation.rate"),
            ("\"rate\":0.4", "\"rate\":-3", "results.arms.hg-dagger[1].evaluation.rate"),
            ("\"rate\":0.4", "\"rate\":\"high\"", "results.arms.hg-dagger[1].evaluation.rate"),
            ("\"a_only\":0", "\"a_only\":-1", "results.paired_mcnemar[0].a_only"),
        ] {
            let c = campaign(tmp.path(), 9, [[0.2, 0.4], [0.3, 0.6]], [0, 0]);
            let text = std::fs::read_to_string(c.join("report/summary.json")).unwrap();
            assert!(text.contains(from), "{text}");
            std::fs::write(c.join("report/summary.json"), text.replacen(from, to, 1)).unwrap();
            let e = err(&[a.clone(), c]);
            assert!(e.contains(field), "{field} not in {e}");
        }
        // Campaigns of different configurations.
        let with_config = |seed: u64, steps: u64| {
            let c = campaign(tmp.path(), seed, [[0.2, 0.4], [0.3, 0.6]], [0, 0]);
            let mut v: Value =
                serde_json::from_str(&std::fs::read_to_string(c.join("report/summary.json")).unwrap()).unwrap();
            v["config"] = json!({ "arms": ["hg-dagger"], "train": { "actor_steps": steps, "batch": 256 } });
            std::fs::write(c.join("report/summary.json"), v.to_string()).unwrap();
            c
        };
        let (x, y) = (with_config(11, 6000), with_config(12, 3000));
        let e = err(&[x.clone(), y]);
        assert!(e.contains("`train.actor_steps` (3000 against 6000)"), "{e}");
        let z = with_config(13, 6000);
        assert!(compare(&[x, z], &out).is_ok());
    }
}
