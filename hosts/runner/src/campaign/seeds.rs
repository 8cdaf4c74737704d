//! A seed study: `mulligan campaign compare`, one report over several campaigns of the same
//! configuration run at different seeds, and `mulligan study plan`, the seeds a study needs.
//!
//! `compare` reads each campaign's `report/summary.json` and writes seed-level Student-t 95%
//! intervals of each arm's evaluation success per round; for each of [`Method::COMPARISONS`]
//! (each Mulligan arm against its uniform counterpart, each critic arm against its BC
//! counterpart, the counterfactual demos' ablation against both) the **endpoint**, one number per
//! seed (the mean over rounds 2..R of A − B), tested across seeds with a paired t and a
//! sign-flip permutation test, with the minimum detectable effect at the study's power; the
//! `[study]` table's endpoint is the pre-registered primary one, the others exploratory. As
//! secondary results: the per-round differences and exact McNemar tests pooled over every seed's
//! paired evaluation states (conditional on the trained models), per round and over rounds 2..R.
//! Round 1 evaluates models trained on round 0's shared demonstrations and is never pooled.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use mulligan_campaign::summary::{self, first_difference};
use mulligan_core::stats;
use mulligan_host::fs::write_atomically;
use serde_json::{Value, json};

use super::config::{Method, StudyTable};
use crate::Context;
use crate::{Failure, other};

/// The sign-flip test's Monte Carlo seed (above [`stats::SIGN_FLIP_EXACT_MAX`] seeds), fixed so
/// that a report is the same every time it is made.
const SIGN_FLIP_SEED: u64 = 0x5167_F11B;
/// The sign-flip test's Monte Carlo resamples.
const SIGN_FLIP_RESAMPLES: u32 = 100_000;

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

/// The endpoint of `seed`: the mean over rounds `from..=to` of A's evaluation success minus
/// B's, if both were evaluated in every one of them.
fn endpoint(seed: &Seed, a: &str, b: &str, from: u64, to: u64) -> Option<f64> {
    let mut sum = 0.0;
    for round in from..=to {
        sum += rate(seed, a, round)? - rate(seed, b, round)?;
    }
    Some(sum / (to - from + 1) as f64)
}

/// The study's declared endpoint, level and power (or the defaults, for exploratory ones).
struct Design {
    primary: Option<(String, String)>,
    from_round: u64,
    effect: Option<f64>,
    alpha: f64,
    power: f64,
}

impl Design {
    fn of(summary: &Value, rounds: u64) -> Result<Design, Failure> {
        let study = &summary["config"]["study"];
        if study.is_null() {
            return Ok(Design { primary: None, from_round: 2, effect: None, alpha: 0.05, power: 0.8 });
        }
        let s: StudyTable = serde_json::from_value(study.clone()).or_input(|| "summary.json: config.study")?;
        if u64::from(s.from_round) > rounds {
            return Err(Failure::input(format!(
                "summary.json: config.study.from_round is {} but the campaigns have {rounds} rounds",
                s.from_round
            )));
        }
        Ok(Design {
            primary: Some((s.primary[0].as_str().to_owned(), s.primary[1].as_str().to_owned())),
            from_round: u64::from(s.from_round),
            effect: Some(s.effect),
            alpha: s.alpha,
            power: s.power,
        })
    }
}

/// One comparison's endpoint over the seeds: the per-seed values, the paired t and sign-flip
/// tests, and the minimum detectable effect at the design's power (`null` where there are too
/// few seeds or no spread).
fn endpoint_json(a: &str, b: &str, primary: bool, per_seed: &[f64], design: &Design, to: u64) -> Value {
    let t = stats::paired_t(per_seed, 0.95).ok();
    let flip = stats::sign_flip_test(per_seed, SIGN_FLIP_RESAMPLES, SIGN_FLIP_SEED).ok();
    let n = per_seed.len() as u64;
    let sd = t.map(|t| t.sd);
    let mde = match sd {
        Some(sd) if sd > 0.0 => stats::detectable_effect(n, design.alpha, design.power).ok().map(|d| d * sd),
        _ => None,
    };
    let needed = match (design.effect, sd) {
        (Some(effect), Some(sd)) if sd > 0.0 => stats::seeds_needed(effect / sd, design.alpha, design.power).ok(),
        _ => None,
    };
    json!({ "a": a, "b": b, "primary": primary, "rounds": [design.from_round, to], "seeds": n, "per_seed": per_seed,
        "mean": t.map(|t| t.mean.value), "t95": t.map(|t| [t.mean.low, t.mean.high]), "sd": sd,
        "t": t.map(|t| t.t), "paired_t_p": t.map(|t| t.p),
        "sign_flip_p": flip.map(|f| f.p), "sign_flip_exact": flip.map(|f| f.exact),
        "alpha": design.alpha, "power": design.power, "detectable_effect": mde,
        "effect": if primary { json!(design.effect) } else { Value::Null },
        "seeds_needed": if primary { json!(needed) } else { Value::Null },
        "too_small": if primary { json!(matches!((mde, design.effect), (Some(m), Some(e)) if m > e)) } else { Value::Null } })
}

/// A p-value for people: three decimals, or two significant digits below 0.001 (`4.8e-5`, not
/// `0.000`); `–` when there is none.
fn p_text(v: &Value) -> String {
    match v.as_f64() {
        Some(x) if x.is_nan() => "–".into(),
        Some(x) if x > 0.0 && x < 0.001 => format!("{x:.1e}"),
        Some(x) => format!("{x:.3}"),
        None => "–".into(),
    }
}

/// One line of text for an endpoint (what `compare` prints).
fn endpoint_line(e: &Value) -> String {
    let f = |v: &Value| v.as_f64().map_or("–".to_string(), |x| format!("{x:+.3}"));
    let g = |v: &Value| v.as_f64().map_or("–".to_string(), |x| format!("{x:.3}"));
    let mut line = format!(
        "{} {} − {}, rounds {}..{}, {} seeds: {} [{}, {}], paired t p = {}, sign-flip p = {}; detectable at {:.0}% power: {}",
        if e["primary"] == true { "primary" } else { "exploratory" },
        e["a"].as_str().unwrap_or(""),
        e["b"].as_str().unwrap_or(""),
        e["rounds"][0],
        e["rounds"][1],
        e["seeds"],
        f(&e["mean"]),
        f(&e["t95"][0]),
        f(&e["t95"][1]),
        p_text(&e["paired_t_p"]),
        p_text(&e["sign_flip_p"]),
        e["power"].as_f64().unwrap_or(0.0) * 100.0,
        g(&e["detectable_effect"]),
    );
    if e["too_small"] == true {
        let _ = write!(
            line,
            " — too small for its question: the declared effect {} needs {} seeds",
            g(&e["effect"]),
            e["seeds_needed"].as_u64().map_or("–".into(), |n| n.to_string())
        );
    }
    line
}

/// A t interval as JSON (`null` bounds with fewer than two seeds).
fn t_interval(xs: &[f64]) -> Value {
    let mean = if xs.is_empty() { f64::NAN } else { xs.iter().sum::<f64>() / xs.len() as f64 };
    match stats::student_t_mean(xs, 0.95) {
        Ok(e) => json!({ "seeds": xs.len(), "mean": e.value, "t95": [e.low, e.high] }),
        Err(_) => json!({ "seeds": xs.len(), "mean": mean, "t95": Value::Null }),
    }
}

/// The campaigns in `dirs`, checked to be replicates of one experiment: the same task, rounds,
/// budget, evaluation size and configuration but for seed and name, each seed once.
fn replicates(dirs: &[PathBuf]) -> Result<Vec<Seed>, Failure> {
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
    Ok(seeds)
}

/// Writes `out/index.html`, `out/success.svg|png` and `out/compare.json` for the campaigns in
/// `dirs`, which must share the task, rounds, budget and evaluation size and differ in seed;
/// returns the endpoints as lines of text.
pub fn compare(dirs: &[PathBuf], out: &Path) -> Result<String, Failure> {
    if dirs.len() < 2 {
        return Err(Failure::input("dirs: compare needs at least two campaign folders"));
    }
    let seeds = replicates(dirs)?;
    let first = &seeds[0].summary;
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

    // The endpoints: the declared primary one first, then every comparison the arms allow.
    let design = Design::of(first, rounds)?;
    let has = |arm: &str| arms.iter().any(|x| x == arm);
    if let Some((a, b)) = &design.primary
        && let Some(missing) = [a, b].into_iter().find(|x| !has(x))
    {
        return Err(Failure::input(format!(
            "{}: config.study.primary names {missing:?}, which the summary has no results for",
            seeds[0].dir.display()
        )));
    }
    let mut pairs: Vec<(String, String)> = design.primary.iter().cloned().collect();
    for (x, y) in Method::COMPARISONS {
        let pair = (x.as_str().to_owned(), y.as_str().to_owned());
        if has(&pair.0) && has(&pair.1) && !pairs.contains(&pair) {
            pairs.push(pair);
        }
    }
    let mut endpoints = Vec::new();
    if rounds >= design.from_round {
        for (i, (a, b)) in pairs.iter().enumerate() {
            let per_seed: Vec<f64> =
                seeds.iter().filter_map(|s| endpoint(s, a, b, design.from_round, rounds)).collect();
            endpoints.push(endpoint_json(a, b, i == 0 && design.primary.is_some(), &per_seed, &design, rounds));
        }
    }

    // Secondary: per round, the per-seed difference and the pooled paired test (conditional on
    // each seed's trained models), and the pooled test over the endpoint's rounds.
    let mut paired = Vec::new();
    for (a, b) in &pairs {
        let (a, b) = (a.as_str(), b.as_str());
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
            if round >= design.from_round {
                all_a += a_only;
                all_b += b_only;
            }
            let p = stats::mcnemar_exact(a_only, b_only).unwrap_or(f64::NAN);
            paired.push(json!({ "round": round, "a": a, "b": b, "difference": t_interval(&diffs),
                "a_only": a_only, "b_only": b_only, "mcnemar_p": p }));
        }
        if rounds >= design.from_round {
            let p = stats::mcnemar_exact(all_a, all_b).unwrap_or(f64::NAN);
            paired.push(json!({ "round": "pooled", "rounds": [design.from_round, rounds], "a": a, "b": b,
                "a_only": all_a, "b_only": all_b, "mcnemar_p": p }));
        }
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
        "<!doctype html><meta charset=\"utf-8\"><title>Mulligan: {n} seeds</title><style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}</style><h1>{task}: {n} seeds</h1><p>Seeds {seeds} · {rounds} rounds · M = {m} · K = {k}. Intervals are seed-level Student-t 95% (each seed's success rate is one sample).</p>",
        n = seeds.len(),
        task = first["task"].as_str().unwrap_or(""),
        seeds = seed_list.join(", "),
        m = first["budget"],
        k = first["evaluation"],
    );
    // After the endpoints: success per arm and round.
    let mut per_round = String::from(
        "<img src=\"success.svg\"><h2>Success per round</h2><table><tr><th>arm</th><th>round</th><th>mean</th><th>t 95%</th><th>per seed</th></tr>",
    );
    for (arm, rows) in &per_arm {
        for r in rows.as_array().into_iter().flatten() {
            let per_seed: Vec<String> = r["per_seed"].as_array().into_iter().flatten().map(&f).collect();
            let _ = write!(
                per_round,
                "<tr><td>{arm}</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td>{}</td></tr>",
                r["round"],
                f(&r["success"]["mean"]),
                f(&r["success"]["t95"][0]),
                f(&r["success"]["t95"][1]),
                per_seed.join(" ")
            );
        }
    }
    per_round += "</table>";
    // The operator's effort per arm and round, mean over seeds: what a budget matched on
    // episodes leaves free, side by side.
    per_round += "<h2>Operator effort per round</h2><p>Collection and counterfactual episodes, frames under the operator's control and seconds of robot time under their control, mean over seeds (their waits, resets and labels, are in each campaign's time split).</p><table><tr><th>arm</th><th>round</th><th>episodes</th><th>human frames</th><th>operator s</th></tr>";
    let mean_of = |arm: &str, round: u64, key: &str| -> Option<f64> {
        let xs: Vec<f64> = seeds
            .iter()
            .filter_map(|s| {
                let rows = s.summary["results"]["arms"][arm].as_array()?;
                let row = rows.iter().find(|r| r["round"].as_u64() == Some(round))?;
                let c = &row["collection"];
                match key {
                    "episodes" => Some(c["episodes"].as_f64()? + c["counterfactual_demos"].as_f64().unwrap_or(0.0)),
                    k => c[k].as_f64(),
                }
            })
            .collect();
        (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
    };
    for arm in &arms {
        for round in 1..=rounds {
            let cells: Vec<String> = ["episodes", "human_frames", "operator_s"]
                .iter()
                .map(|k| mean_of(arm, round, k).map_or("–".into(), |v| format!("{v:.1}")))
                .collect();
            if cells.iter().all(|c| c == "–") {
                continue;
            }
            let _ = write!(per_round, "<tr><td>{arm}</td><td>{round}</td><td>{}</td></tr>", cells.join("</td><td>"));
        }
    }
    per_round += "</table>";
    let _ = write!(
        html,
        "<h2>Endpoints</h2><p>Each seed is one replicate of the whole experiment, so an endpoint is one number per seed: the mean over rounds {from}..{rounds} of (A − B) evaluation success (round 1 evaluates models trained on round 0's shared demonstrations and is left out). Tested across seeds: paired Student-t (95% interval, two-sided p) and a sign-flip permutation test (exact up to {exact} seeds). Detectable: the smallest true difference the paired t test at level {alpha} finds with {power:.0}% probability with this many seeds and the observed per-seed SD. {declared}</p><table><tr><th></th><th>A</th><th>B</th><th>seeds</th><th>A − B</th><th>t 95%</th><th>SD</th><th>t p</th><th>sign-flip p</th><th>detectable</th></tr>",
        from = design.from_round,
        exact = stats::SIGN_FLIP_EXACT_MAX,
        alpha = design.alpha,
        power = design.power * 100.0,
        declared = match (&design.primary, design.effect) {
            (Some((a, b)), Some(effect)) => format!(
                "The configuration's <code>[study]</code> table declared {a} − {b} the primary endpoint, sized for an effect of {effect}; every other row is exploratory."
            ),
            _ => "The configuration declares no <code>[study]</code> table, so every row is exploratory.".into(),
        }
    );
    for e in &endpoints {
        let _ = write!(
            html,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            if e["primary"] == true { "<b>primary</b>" } else { "exploratory" },
            e["a"].as_str().unwrap_or(""),
            e["b"].as_str().unwrap_or(""),
            e["seeds"],
            f(&e["mean"]),
            f(&e["t95"][0]),
            f(&e["t95"][1]),
            f(&e["sd"]),
            p_text(&e["paired_t_p"]),
            p_text(&e["sign_flip_p"]),
            f(&e["detectable_effect"]),
        );
    }
    html += "</table>";
    if let Some(e) = endpoints.iter().find(|e| e["too_small"] == true) {
        let _ = write!(
            html,
            "<p style=\"border-left:4px solid #c33;padding-left:8px\"><b>This study is too small for its question.</b> With {} seeds and the observed SD it detects {} at {:.0}% power, more than the declared effect {}; that effect needs about {} seeds (<code>mulligan study plan</code>). A null result here is not evidence of no effect.</p>",
            e["seeds"],
            f(&e["detectable_effect"]),
            design.power * 100.0,
            f(&e["effect"]),
            e["seeds_needed"].as_u64().map_or("–".into(), |n| n.to_string()),
        );
    }
    html += &per_round;
    html += "<h2>Secondary: per round, and McNemar</h2><p>Mulligan against uniform initial states with the same learner; the critic's reranking against the actor alone with the same initial states; and the ablation hg-dagger+mulligan-no-cf (Alg. 2 states, no counterfactual demos) against full Mulligan and against uniform. Difference = mean over seeds of (A − B) success in that round, Student-t 95%; McNemar exact on the discordant evaluation states pooled over seeds, per round and over the endpoint's rounds. The McNemar test is conditional on each seed's trained models (it takes them as fixed, so it leaves out the variance of training on noisy collections and can give very different p-values for two runs of one configuration); the endpoint's seed-level tests count it.</p><table><tr><th>round</th><th>A</th><th>B</th><th>A − B</th><th>t 95%</th><th>A only</th><th>B only</th><th>McNemar p</th></tr>";
    for p in &paired {
        let _ = write!(
            html,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            match p["rounds"].as_array() {
                Some(r) => format!("pooled {}..{}", r[0], r[1]),
                None => p["round"].to_string(),
            },
            p["a"].as_str().unwrap_or(""),
            p["b"].as_str().unwrap_or(""),
            f(&p["difference"]["mean"]),
            f(&p["difference"]["t95"][0]),
            f(&p["difference"]["t95"][1]),
            p["a_only"],
            p["b_only"],
            p_text(&p["mcnemar_p"])
        );
    }
    html += "</table>";
    write_atomically(&out.join("index.html"), html.as_bytes()).or_other(|| "writing index.html")?;
    let dirs: Vec<String> = seeds.iter().map(|s| s.dir.display().to_string()).collect();
    let summary = json!({ "task": first["task"], "rounds": rounds, "budget": first["budget"], "evaluation": first["evaluation"],
        "seeds": seed_list, "campaigns": dirs, "arms": per_arm, "endpoints": endpoints, "paired": paired });
    write_atomically(&out.join("compare.json"), serde_json::to_string_pretty(&summary).map_err(other)?.as_bytes())
        .or_other(|| "writing compare.json")?;
    Ok(endpoints.iter().map(|e| endpoint_line(e) + "\n").collect())
}

/// What `mulligan study plan` is asked.
pub struct PlanRequest<'a> {
    /// The pilot campaigns (replicates of one configuration, at least two seeds).
    pub pilots: &'a [PathBuf],
    /// The effect to detect, in success-rate points.
    pub effect: f64,
    /// The endpoint's arms `[A, B]` (default: the pilots' `[study]` primary endpoint, else the
    /// first comparison their arms allow).
    pub arms: Option<[Method; 2]>,
    /// The level (default: the pilots' `[study]` table's, else 0.05).
    pub alpha: Option<f64>,
    /// The power (default: the pilots' `[study]` table's, else 0.8).
    pub power: Option<f64>,
}

/// `mulligan study plan`: from pilot seeds' per-seed endpoint SD, the seeds a study needs to
/// detect `effect` with the paired t test, as text.
pub fn plan(req: &PlanRequest) -> Result<String, Failure> {
    if req.pilots.len() < 2 {
        return Err(Failure::input("pilot: a plan needs at least two pilot seeds (their spread is what it sizes)"));
    }
    if !(req.effect > 0.0 && req.effect <= 1.0) {
        return Err(Failure::input(format!("effect: must be in (0, 1] (success-rate points), got {}", req.effect)));
    }
    let seeds = replicates(req.pilots)?;
    let first = &seeds[0].summary;
    let rounds = first["rounds"].as_u64().unwrap_or(0);
    let mut design = Design::of(first, rounds)?;
    if let Some(alpha) = req.alpha {
        design.alpha = alpha;
    }
    if let Some(power) = req.power {
        design.power = power;
    }
    if !(design.alpha > 0.0 && design.alpha < 1.0) {
        return Err(Failure::input(format!("alpha: must be strictly between 0 and 1, got {}", design.alpha)));
    }
    if !(design.power > design.alpha && design.power < 1.0) {
        return Err(Failure::input(format!(
            "power: must be above alpha ({}) and below 1, got {}",
            design.alpha, design.power
        )));
    }
    let has = |arm: &str| first["results"]["arms"].get(arm).is_some();
    let (a, b) = match (req.arms, &design.primary) {
        (Some([a, b]), _) => (a.as_str().to_owned(), b.as_str().to_owned()),
        (None, Some(p)) => p.clone(),
        (None, None) => Method::COMPARISONS
            .iter()
            .map(|(a, b)| (a.as_str().to_owned(), b.as_str().to_owned()))
            .find(|(a, b)| has(a) && has(b))
            .ok_or_else(|| Failure::input("arms: the pilots have no two arms to compare; name them with --arms A,B"))?,
    };
    for arm in [&a, &b] {
        if !has(arm) {
            return Err(Failure::input(format!("arms: the pilots have no results for {arm:?}")));
        }
    }
    if rounds < design.from_round {
        return Err(Failure::input(format!(
            "pilot: the pilots have {rounds} round(s); the endpoint starts at round {} (round 1 is the shared checkpoint)",
            design.from_round
        )));
    }
    let per_seed: Vec<f64> = seeds.iter().filter_map(|s| endpoint(s, &a, &b, design.from_round, rounds)).collect();
    let t = stats::paired_t(&per_seed, 0.95).map_err(|e| {
        Failure::input(format!("pilot: {} of the pilots evaluated both arms in every round: {e}", per_seed.len()))
    })?;
    if t.sd == 0.0 {
        return Err(Failure::input(format!(
            "pilot: the {} pilots' endpoints are all {:+.3}, no spread to size a study from; run more pilot seeds",
            per_seed.len(),
            t.mean.value
        )));
    }
    let d = req.effect / t.sd;
    let needed = stats::seeds_needed(d, design.alpha, design.power).or_input(|| "study plan")?;
    let now = stats::detectable_effect(per_seed.len() as u64, design.alpha, design.power).or_input(|| "study plan")?;
    let values: Vec<String> = per_seed.iter().map(|v| format!("{v:+.3}")).collect();
    let mut text = String::new();
    let _ = writeln!(
        text,
        "pilot: {n} seeds, endpoint {a} − {b} over rounds {from}..{rounds}: {values}; mean {mean:+.3}, SD {sd:.3}",
        n = per_seed.len(),
        from = design.from_round,
        values = values.join(" "),
        mean = t.mean.value,
        sd = t.sd
    );
    let _ = writeln!(
        text,
        "to detect {effect:.3} (d = {d:.2} SD) with {power:.0}% power, two-sided paired t at alpha {alpha}: {needed} seeds",
        effect = req.effect,
        power = design.power * 100.0,
        alpha = design.alpha
    );
    let _ = writeln!(
        text,
        "({n} seeds detect {mde:.3}; an SD from {n} pilot seeds is itself uncertain: plan again as seeds come in)",
        n = per_seed.len(),
        mde = now * t.sd
    );
    Ok(text)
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
        let text = compare(&dirs, &out).unwrap();
        assert!(text.starts_with("exploratory hg-dagger+mulligan − hg-dagger, rounds 2..2, 3 seeds"), "{text}");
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
        // Round 1 (the shared checkpoint) is not pooled: only round 2's discordant pairs.
        let pooled = &c["paired"][2];
        assert_eq!(pooled["round"], "pooled");
        assert_eq!(pooled["a_only"].as_u64(), Some(9));
        assert_eq!(pooled["mcnemar_p"].as_f64().unwrap(), stats::mcnemar_exact(9, 3).unwrap());
        // The endpoint: round 2's differences (0.2, 0.0, 0.4) across seeds.
        let e = &c["endpoints"][0];
        assert_eq!(
            (e["a"].as_str(), e["b"].as_str(), &e["primary"]),
            (Some("hg-dagger+mulligan"), Some("hg-dagger"), &json!(false))
        );
        let per_seed: Vec<f64> = e["per_seed"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let want = [0.2, 0.0, 0.4];
        assert!(per_seed.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12), "{per_seed:?}");
        let t = stats::paired_t(&per_seed, 0.95).unwrap();
        assert_eq!(e["paired_t_p"].as_f64().unwrap(), t.p);
        assert_eq!(
            (p_text(&json!(4.8e-5)), p_text(&json!(0.0472)), p_text(&json!(f64::NAN))),
            ("4.8e-5".into(), "0.047".into(), "–".into())
        );
        assert_eq!(e["sign_flip_p"].as_f64().unwrap(), stats::sign_flip_test(&per_seed, 1, 0).unwrap().p);
        let mde = stats::detectable_effect(3, 0.05, 0.8).unwrap() * t.sd;
        assert_eq!(e["detectable_effect"].as_f64().unwrap(), mde);
        assert!(e["too_small"].is_null() && e["seeds_needed"].is_null(), "exploratory: {e}");
        let html = std::fs::read_to_string(out.join("index.html")).unwrap();
        assert!(html.contains("<h2>Endpoints</h2>") && html.contains("declares no <code>[study]</code>"));
        assert!(html.contains("pooled 2..2") && !html.contains("too small"));
        for f in ["index.html", "success.svg", "success.png"] {
            assert!(out.join(f).is_file(), "{f}");
        }
    }

    /// Three seeds of a four-round campaign with a `[study]` table: per round (A, B) rates.
    fn study(root: &Path, study: Value) -> Vec<PathBuf> {
        let rates = [
            [[0.5, 0.5], [0.6, 0.7], [0.7, 0.7], [0.8, 0.9]],
            [[0.4, 0.4], [0.5, 0.5], [0.6, 0.8], [0.6, 0.6]],
            [[0.5, 0.5], [0.7, 0.7], [0.7, 0.6], [0.8, 0.9]],
        ];
        (0..3)
            .map(|i| {
                let dir = root.join(format!("study-{i}"));
                std::fs::create_dir_all(dir.join("report")).unwrap();
                let arm = |k: usize| {
                    Value::Array(
                        (0..4)
                            .map(|r| {
                                json!({ "round": r + 1, "evaluation": { "rate": rates[i][r][k] },
                                    "collection": { "episodes": 9, "counterfactual_demos": 1, "human_frames": 100 * (i + 1), "operator_s": 5.0 } })
                            })
                            .collect(),
                    )
                };
                let summary = json!({ "task": "square-broad", "rounds": 4, "budget": 10, "evaluation": 20, "seed": i,
                    "config": { "arms": ["hg-dagger", "hg-dagger+mulligan"], "study": study },
                    "results": { "arms": { "hg-dagger": arm(0), "hg-dagger+mulligan": arm(1) }, "paired_mcnemar": [] } });
                std::fs::write(dir.join("report/summary.json"), summary.to_string()).unwrap();
                dir
            })
            .collect()
    }

    #[test]
    fn a_declared_study_has_a_primary_endpoint_and_says_when_it_is_too_small() {
        let tmp = tempfile::tempdir().unwrap();
        let declared = json!({ "primary": ["hg-dagger+mulligan", "hg-dagger"], "from_round": 3, "effect": 0.05, "alpha": 0.05, "power": 0.8 });
        let dirs = study(tmp.path(), declared);
        let out = tmp.path().join("report");
        let text = compare(&dirs, &out).unwrap();
        let c: Value = serde_json::from_str(&std::fs::read_to_string(out.join("compare.json")).unwrap()).unwrap();
        let e = &c["endpoints"][0];
        assert_eq!((&e["primary"], &e["rounds"]), (&json!(true), &json!([3, 4])));
        // Rounds 3 and 4: seed 0 (0 + 0.1)/2, seed 1 (0.2 + 0)/2, seed 2 (−0.1 + 0.1)/2.
        let per_seed: Vec<f64> = e["per_seed"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!(per_seed.iter().zip([0.05, 0.1, 0.0]).all(|(a, b)| (a - b).abs() < 1e-12), "{per_seed:?}");
        let t = stats::paired_t(&per_seed, 0.95).unwrap();
        assert_eq!(e["seeds_needed"].as_u64(), Some(stats::seeds_needed(0.05 / t.sd, 0.05, 0.8).unwrap()));
        assert_eq!(e["too_small"], true, "{e}");
        assert!(text.starts_with("primary hg-dagger+mulligan − hg-dagger, rounds 3..4, 3 seeds"), "{text}");
        assert!(text.contains("too small for its question"), "{text}");
        let html = std::fs::read_to_string(out.join("index.html")).unwrap();
        assert!(html.contains("This study is too small for its question") && html.contains("<b>primary</b>"));
        // The operator's effort, mean over the seeds: 10 episodes, (100 + 200 + 300) / 3 frames.
        assert!(
            html.contains("<tr><td>hg-dagger</td><td>2</td><td>10.0</td><td>200.0</td><td>5.0</td></tr>"),
            "{html}"
        );

        // The plan from the same campaigns as pilots agrees, and names what it was asked.
        let ask = |effect: f64, arms: Option<[Method; 2]>, power: Option<f64>| {
            plan(&PlanRequest { pilots: &dirs, effect, arms, alpha: None, power })
        };
        let p = ask(0.05, None, None).unwrap();
        let n = e["seeds_needed"].as_u64().unwrap();
        assert!(p.contains(&format!(": {n} seeds")) && p.contains("over rounds 3..4"), "{p}");
        let bigger = ask(0.05, None, Some(0.9)).unwrap();
        assert!(bigger.contains(&format!(": {} seeds", stats::seeds_needed(0.05 / t.sd, 0.05, 0.9).unwrap())));
        let err = |r: Result<String, Failure>| r.unwrap_err().message();
        assert!(err(ask(0.0, None, None)).starts_with("effect:"));
        assert!(err(ask(0.05, None, Some(0.01))).starts_with("power:"));
        assert!(err(ask(0.05, Some([Method::HilIdql, Method::HgDagger]), None)).contains("\"hil-idql\""));
        assert!(err(compare(&dirs[..1], &out)).contains("at least two"));
        let alone = PlanRequest { pilots: &dirs[..1], effect: 0.05, arms: None, alpha: None, power: None };
        assert!(err(plan(&alone)).contains("at least two pilot seeds"));
    }

    #[test]
    fn mismatched_or_missing_campaigns_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        let a = campaign(tmp.path(), 1, [[0.2, 0.4], [0.3, 0.6]], [0, 0]);
        let out = tmp.path().join("report");
        let err = |dirs: &[PathBuf]| match compare(dirs, &out) {
            Err(e @ Failure::Input(_)) => e.message(),
            Err(e @ Failure::Other(_)) => panic!("not an input error: {}", e.message()),
            Ok(_) => panic!("accepted"),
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
