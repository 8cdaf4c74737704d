//! The campaign's numbers: `status` (text), and the report folder (`index.html`, SVG + PNG
//! plots, `summary.json`): success per round per arm with Wilson (z = 1) whiskers, failure rate
//! on a log scale, paired per-state exact McNemar tests ([`Method::COMPARISONS`]: each Mulligan
//! arm against its uniform counterpart, each critic arm against its BC counterpart, the
//! counterfactual demos' ablation against both; per round and pooled), stage-wise success, time
//! to completion, failure concentration, failure and coverage maps over the first two reset
//! dimensions, and the collection statistics (human-frame share, interventions, counterfactual
//! demos, completion rate, throughput), and where the campaign's time went ([`super::time`]).
//! Plots come from [`super::plots`] (SVG) and are rendered to PNG with resvg, like the reset
//! cards.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use mulligan_core::episode::EpisodePurpose;
use mulligan_core::stats;
use mulligan_host::fs::write_atomically;
use mulligan_store::store::{Episode, EpisodeStatus, Store};
use serde_json::{Value, json};

use super::config::Method;
use super::plots;
use crate::Context;
use crate::{Failure, other};

/// Everything read from the store, by arm name and round index.
struct Data {
    name: String,
    task: String,
    rounds: u32,
    arms: Vec<String>,
    stages: Vec<String>,
    dims: Vec<(String, f64, f64)>,
    episodes: Vec<(u32, String, Episode)>,
    time: super::time::Split,
    /// The operator's frames and seconds per (round, arm)'s collection.
    effort: BTreeMap<(u32, String), (u64, f64)>,
}

fn load(dir: &Path, stages: Vec<String>, dims: Vec<(String, f64, f64)>) -> Result<Data, Failure> {
    let store = Store::open_read_only(super::run::database(dir)).map_err(other)?;
    let campaign = store.campaign().map_err(other)?.ok_or_else(|| Failure::other("no campaign"))?;
    let arms_all = store.arms().map_err(other)?;
    let rounds = store.rounds().map_err(other)?;
    let mut episodes = Vec::new();
    for e in store.episodes().map_err(other)? {
        let round = rounds.iter().find(|r| r.id == e.round).map_or(0, |r| r.index);
        let arm = arms_all.iter().find(|a| a.id == e.arm).map_or_else(String::new, |a| a.name.clone());
        episodes.push((round, arm, e));
    }
    let arms: Vec<String> = arms_all.iter().filter(|a| a.name != super::BASE_ARM).map(|a| a.name.clone()).collect();
    let mut effort = BTreeMap::new();
    for r in &rounds {
        for a in arms_all.iter().filter(|a| a.name != super::BASE_ARM) {
            effort.insert((r.index, a.name.clone()), super::run::operator_effort(&store, r.id, a.id)?);
        }
    }
    Ok(Data {
        name: campaign.name,
        task: campaign.task,
        rounds: rounds.iter().map(|r| r.index).max().unwrap_or(0),
        arms,
        stages,
        dims,
        episodes,
        time: super::time::Split::of(&store)?,
        effort,
    })
}

impl Data {
    fn finished(&self, round: u32, arm: &str, purpose: EpisodePurpose) -> impl Iterator<Item = &Episode> {
        self.episodes
            .iter()
            .filter(move |(r, a, e)| {
                *r == round && a == arm && e.purpose == purpose && e.status == EpisodeStatus::Finished
            })
            .map(|(_, _, e)| e)
    }

    fn success(e: &Episode) -> bool {
        e.finished.as_ref().is_some_and(|f| f.outcome.success)
    }
}

/// `mulligan campaign status`: episodes per round, arm and purpose, and evaluation success.
pub fn status(dir: &Path) -> Result<String, Failure> {
    let config = super::stored_config(dir)?;
    let d = load(dir, Vec::new(), Vec::new())?;
    let total = config.rounds + u32::from(config.final_evaluation);
    let mut s = format!("campaign {:?} · task {} · rounds {} of {total}\n", d.name, d.task, d.rounds);
    let count = |round: u32, arm: &str, purpose| d.finished(round, arm, purpose).count();
    let base = count(0, super::BASE_ARM, EpisodePurpose::Demo);
    s += &format!("round 0: {base}/{} demonstrations\n", config.budget);
    for round in 1..=d.rounds {
        for arm in &d.arms {
            let evals: Vec<&Episode> = d.finished(round, arm, EpisodePurpose::Evaluation).collect();
            let ok = evals.iter().filter(|e| Data::success(e)).count();
            s += &format!(
                "round {round}: {arm:<20} evaluation {:>3}/{} (success {:>3}/{:<3})  collection {:>3}/{}  counterfactual {}\n",
                evals.len(),
                config.evaluation_episodes(),
                ok,
                evals.len(),
                count(round, arm, EpisodePurpose::Collection),
                config.budget,
                count(round, arm, EpisodePurpose::Counterfactual),
            );
        }
    }
    let aborted = d.episodes.iter().filter(|(_, _, e)| e.status == EpisodeStatus::Aborted).count();
    if aborted > 0 {
        s += &format!("{aborted} episode(s) aborted (rerun on resume)\n");
    }
    s += &d.time.text();
    Ok(s)
}

fn wilson(k: usize, n: usize) -> (f64, f64, f64) {
    if n == 0 {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let p = k as f64 / n as f64;
    match stats::wilson(k as u64, n as u64, 1.0) {
        Ok(i) => (p, i.low, i.high),
        Err(_) => (p, p, p),
    }
}

/// Writes the report folder `out` for the campaign in `dir`.
pub fn write(dir: &Path, out: &Path, plugins: &Path, cache: Option<&Path>) -> Result<(), Failure> {
    let config = super::stored_config(dir)?;
    let info = crate::tasks::load(plugins, &config.task, cache)?.info().clone();
    let stages: Vec<String> = info.stages.iter().map(|s| s.name.clone()).collect();
    let dims: Vec<(String, f64, f64)> =
        info.space.dimensions().iter().map(|d| (d.name.clone(), d.low, d.high)).collect();
    let d = load(dir, stages, dims)?;
    std::fs::create_dir_all(out).or_other(|| format!("cannot create {}", out.display()))?;
    let fonts = crate::card::fonts();
    let mut html = String::new();
    let mut summary = BTreeMap::<String, Value>::new();
    let save = |name: &str, svg: &str| plots::save(out, name, svg, &fonts);

    // Success per round per arm (Wilson z = 1), and the failure rate on a log scale.
    let mut success = Vec::new();
    let mut failure = Vec::new();
    let mut per_arm = BTreeMap::new();
    for arm in &d.arms {
        let mut pts = Vec::new();
        let mut fpts = Vec::new();
        let mut rows = Vec::new();
        for round in 1..=d.rounds {
            let evals: Vec<&Episode> = d.finished(round, arm, EpisodePurpose::Evaluation).collect();
            let k = evals.iter().filter(|e| Data::success(e)).count();
            let (p, lo, hi) = wilson(k, evals.len());
            if !evals.is_empty() {
                pts.push((round, p, lo, hi));
                fpts.push((round, 1.0 - p, 1.0 - hi, 1.0 - lo));
            }
            // Stage-wise: the share of evaluation episodes that got past each stage.
            let past: Vec<f64> = (0..d.stages.len())
                .map(|s| {
                    let passed = evals
                        .iter()
                        .filter(|e| {
                            e.finished.as_ref().is_some_and(|f| {
                                f.outcome.success
                                    || f.outcome
                                        .failed_stage
                                        .as_ref()
                                        .and_then(|n| d.stages.iter().position(|x| x == n))
                                        .is_some_and(|i| i > s)
                            })
                        })
                        .count();
                    if evals.is_empty() { f64::NAN } else { passed as f64 / evals.len() as f64 }
                })
                .collect();
            // Time to completion: the mean duration of the successful evaluation episodes.
            let done_s: Vec<f64> = evals
                .iter()
                .filter(|e| Data::success(e))
                .filter_map(|e| e.finished.as_ref().map(|f| f.outcome.duration_s))
                .collect();
            let time_to_completion =
                if done_s.is_empty() { f64::NAN } else { done_s.iter().sum::<f64>() / done_s.len() as f64 };
            let coll: Vec<&Episode> = d.finished(round, arm, EpisodePurpose::Collection).collect();
            let cf = d.finished(round, arm, EpisodePurpose::Counterfactual).count();
            let (frames, human): (u64, u64) = coll
                .iter()
                .chain(d.finished(round, arm, EpisodePurpose::Counterfactual).collect::<Vec<_>>().iter())
                .filter_map(|e| e.finished.as_ref())
                .fold((0, 0), |(f, h), x| (f + x.outcome.frames, h + x.outcome.human_frames));
            let completed = coll.iter().filter(|e| Data::success(e)).count();
            let robot_s: f64 = coll.iter().filter_map(|e| e.finished.as_ref()).map(|f| f.outcome.duration_s).sum();
            let interventions: u64 =
                coll.iter().filter_map(|e| e.finished.as_ref()).map(|f| f.outcome.interventions).sum();
            let fail_rate = 1.0 - p;
            let human_share = if frames > 0 { human as f64 / frames as f64 } else { f64::NAN };
            let (_, operator_s) = d.effort.get(&(round, arm.clone())).copied().unwrap_or((human, 0.0));
            rows.push(json!({
                "round": round,
                "evaluation": { "episodes": evals.len(), "successes": k, "rate": p, "wilson_z1": [lo, hi], "past_stage": past, "time_to_completion_s": time_to_completion },
                "collection": {
                    "episodes": coll.len(), "completed": completed, "completion_rate": if coll.is_empty() { f64::NAN } else { completed as f64 / coll.len() as f64 },
                    "counterfactual_demos": cf, "interventions": interventions, "human_frames": human, "operator_s": operator_s, "human_frame_share": human_share,
                    "human_frame_share_per_failure_rate": if fail_rate > 0.0 { human_share / fail_rate } else { f64::NAN },
                    "tasks_per_robot_minute": if robot_s > 0.0 { completed as f64 / (robot_s / 60.0) } else { f64::NAN },
                },
            }));
        }
        success.push((arm.clone(), pts));
        failure.push((arm.clone(), fpts));
        per_arm.insert(arm.clone(), Value::Array(rows));
    }
    save(
        "success",
        &plots::chart("Evaluation success per round (Wilson z = 1)", "success rate", d.rounds, &success, false, 0.0)?,
    )?;
    let floor = 1.0 / (config.evaluation_episodes() as f64 * 2.0);
    save(
        "failure",
        &plots::chart("Evaluation failure rate (log scale)", "failure rate", d.rounds, &failure, true, floor.min(0.1))?,
    )?;
    summary.insert("arms".into(), Value::Object(per_arm.clone().into_iter().collect()));

    // Paired per-state tests of Method::COMPARISONS, on the same evaluation states (exact McNemar on the discordant pairs), per round and pooled.
    let mut paired = Vec::new();
    for (mull, uni) in Method::COMPARISONS {
        let (a, b) = (mull.as_str(), uni.as_str());
        if !d.arms.iter().any(|x| x == a) || !d.arms.iter().any(|x| x == b) {
            continue;
        }
        let (mut pa, mut pb) = (0u64, 0u64);
        for round in 1..=d.rounds {
            let by_pick = |arm: &str| -> BTreeMap<i64, bool> {
                d.finished(round, arm, EpisodePurpose::Evaluation)
                    .filter_map(|e| Some((e.pick?.0, Data::success(e))))
                    .collect()
            };
            let (ma, mb) = (by_pick(a), by_pick(b));
            let (mut a_only, mut b_only, mut pairs) = (0u64, 0u64, 0u64);
            for (pick, &sa) in &ma {
                if let Some(&sb) = mb.get(pick) {
                    pairs += 1;
                    a_only += u64::from(sa && !sb);
                    b_only += u64::from(sb && !sa);
                }
            }
            pa += a_only;
            pb += b_only;
            let p = stats::mcnemar_exact(a_only, b_only).unwrap_or(f64::NAN);
            paired.push(
                json!({ "round": round, "a": a, "b": b, "pairs": pairs, "a_only": a_only, "b_only": b_only, "p": p }),
            );
        }
        let p = stats::mcnemar_exact(pa, pb).unwrap_or(f64::NAN);
        paired.push(json!({ "round": "pooled", "a": a, "b": b, "a_only": pa, "b_only": pb, "p": p }));
    }
    summary.insert("paired_mcnemar".into(), Value::Array(paired.clone()));

    // Failure concentration per round: the share of the round's evaluation failures (over every
    // arm) that fall in the hardest quarter of its evaluation states, hardness = failures there.
    let mut concentration = Vec::new();
    for round in 1..=d.rounds {
        let mut fails = BTreeMap::<i64, f64>::new();
        for arm in &d.arms {
            for e in d.finished(round, arm, EpisodePurpose::Evaluation) {
                if let Some(pick) = e.pick {
                    *fails.entry(pick.0).or_default() += if Data::success(e) { 0.0 } else { 1.0 };
                }
            }
        }
        let failures: Vec<f64> = fails.into_values().collect();
        let total: f64 = failures.iter().sum();
        let share = stats::failure_concentration(&failures, &failures, 0.25).unwrap_or(f64::NAN);
        concentration
            .push(json!({ "round": round, "states": failures.len(), "failures": total, "in_hardest_quarter": share }));
    }
    summary.insert("failure_concentration".into(), Value::Array(concentration.clone()));

    // Failure map (last round's evaluation) and coverage map (every collected state), per arm.
    let (dx, dy) = (d.dims[0].clone(), d.dims.get(1).cloned().unwrap_or_else(|| d.dims[0].clone()));
    let state = |e: &Episode| -> Option<(f64, f64)> {
        // A stored state that is not a list of numbers (or an empty one) is left off the maps.
        let v: Vec<f64> = serde_json::from_value(e.initial_state.clone()).ok()?;
        let x = *v.first()?;
        Some((x, *v.get(1).unwrap_or(&x)))
    };
    let mut maps = String::new();
    for (i, arm) in d.arms.iter().enumerate() {
        let evals: Vec<(f64, f64, Option<bool>)> = d
            .finished(d.rounds, arm, EpisodePurpose::Evaluation)
            .filter_map(|e| state(e).map(|(a, b)| (a, b, Some(Data::success(e)))))
            .collect();
        let collected: Vec<(f64, f64, Option<bool>)> = (1..=d.rounds)
            .flat_map(|r| {
                d.finished(r, arm, EpisodePurpose::Collection)
                    .chain(d.finished(r, arm, EpisodePurpose::Counterfactual))
                    .collect::<Vec<_>>()
            })
            .filter_map(|e| state(e).map(|(a, b)| (a, b, None)))
            .collect();
        save(
            &format!("failure-map-{i}"),
            &plots::scatter(&format!("{arm}: round {} evaluation", d.rounds), &dx, &dy, &evals)?,
        )?;
        save(
            &format!("coverage-map-{i}"),
            &plots::scatter(&format!("{arm}: collected states"), &dx, &dy, &collected)?,
        )?;
        let _ = write!(maps, "<div><img src=\"failure-map-{i}.svg\"><img src=\"coverage-map-{i}.svg\"></div>");
    }

    // The page.
    let _ = write!(
        html,
        "<!doctype html><meta charset=\"utf-8\"><title>{0} · Mulligan report</title><style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}img{{margin:4px}}</style><h1>{0}</h1><p>Task <b>{1}</b> · {2} rounds · M = {3} episodes per arm per round · {4} · seed {5} (one seed: no seed-level intervals)</p>",
        d.name,
        d.task,
        d.rounds,
        config.budget,
        config.evaluation_protocol(),
        config.seed
    );
    html += "<h2>Evaluation</h2><img src=\"success.svg\"><img src=\"failure.svg\"><table><tr><th>arm</th><th>round</th><th>success</th><th>Wilson z=1</th>";
    for s in &d.stages {
        let _ = write!(html, "<th>past {s}</th>");
    }
    html += "<th>time to completion (s)</th><th>collected</th><th>completed</th><th>CF demos</th><th>interventions</th><th>human frames</th><th>operator s</th><th>human-frame share</th><th>÷ failure rate</th><th>tasks / robot-min</th></tr>";
    let f = |v: &Value| v.as_f64().map_or("–".to_string(), |x| if x.is_nan() { "–".into() } else { format!("{x:.2}") });
    for (arm, rows) in &per_arm {
        for row in rows.as_array().into_iter().flatten() {
            let e = &row["evaluation"];
            let c = &row["collection"];
            let _ = write!(
                html,
                "<tr><td>{arm}</td><td>{}</td><td>{}/{} ({})</td><td>[{}, {}]</td>",
                row["round"],
                e["successes"],
                e["episodes"],
                f(&e["rate"]),
                f(&e["wilson_z1"][0]),
                f(&e["wilson_z1"][1])
            );
            for v in e["past_stage"].as_array().into_iter().flatten() {
                let _ = write!(html, "<td>{}</td>", f(v));
            }
            let _ = write!(
                html,
                "<td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                f(&e["time_to_completion_s"]),
                c["episodes"],
                c["completed"],
                c["counterfactual_demos"],
                c["interventions"],
                c["human_frames"],
                f(&c["operator_s"]),
                f(&c["human_frame_share"]),
                f(&c["human_frame_share_per_failure_rate"]),
                f(&c["tasks_per_robot_minute"])
            );
        }
    }
    html += "</table><h2>Paired per-state tests (exact McNemar, same evaluation states)</h2><table><tr><th>round</th><th>A</th><th>B</th><th>A only</th><th>B only</th><th>p</th></tr>";
    for p in &paired {
        let _ = write!(
            html,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            p["round"],
            p["a"].as_str().unwrap_or(""),
            p["b"].as_str().unwrap_or(""),
            p["a_only"],
            p["b_only"],
            f(&p["p"])
        );
    }
    html += "</table><h2>Failure concentration</h2><p>Share of each round's evaluation failures (all arms) that fall in the hardest quarter of its evaluation states.</p><table><tr><th>round</th><th>states</th><th>failures</th><th>in the hardest 25%</th></tr>";
    for c in &concentration {
        let _ = write!(
            html,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            c["round"],
            c["states"],
            c["failures"],
            f(&c["in_hardest_quarter"])
        );
    }
    html += "</table><h2>Failure and coverage maps</h2><p>First two reset dimensions; green = success, red = failure, blue = collected initial state.</p>";
    html += &maps;
    html += &d.time.html();
    write_atomically(&out.join("index.html"), html.as_bytes()).or_other(|| "writing index.html")?;
    // The whole configuration but its name and seed: what `campaign compare` requires the
    // campaigns it pools to share.
    let mut shared = serde_json::to_value(&config).map_err(other)?;
    if let Some(m) = shared.as_object_mut() {
        m.remove("name");
        m.remove("seed");
    }
    let summary = json!({ "campaign": d.name, "task": d.task, "rounds": d.rounds, "seed": config.seed, "budget": config.budget, "evaluation": config.evaluation, "config": shared, "results": summary, "time": d.time.json() });
    write_atomically(&out.join("summary.json"), serde_json::to_string_pretty(&summary).map_err(other)?.as_bytes())
        .or_other(|| "writing summary.json")?;
    Ok(())
}
