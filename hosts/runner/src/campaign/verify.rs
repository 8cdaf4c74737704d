//! `mulligan campaign verify`: recomputes every stored plan from the planner inputs stored
//! with it — through the planner component and natively — and compares the picks bit for bit.

use std::path::Path;

use mulligan_core::select::{Outcome, SelectConfig};
use mulligan_core::space::ResetSpace;
use mulligan_host::{PlannerHost, TaskHost};
use mulligan_store::store::{NewPick, Plan, Store};
use serde::Deserialize;
use serde_json::{Value, json};

use crate::Failure;

fn other(e: impl std::fmt::Display) -> Failure {
    Failure::Other(e.to_string())
}

#[derive(Deserialize)]
struct SelectInputs {
    space: ResetSpace,
    collected: Vec<Vec<f64>>,
    evaluation: Vec<Outcome>,
    history: Vec<Outcome>,
    config: SelectConfig,
}

#[derive(Deserialize)]
struct SobolInputs {
    space: ResetSpace,
    seed: u32,
    skip: u32,
    count: u32,
}

#[derive(Deserialize)]
struct UniformInputs {
    seed: u64,
    count: u32,
}

fn picks_of(states: Vec<Vec<f64>>, reason: &str, indexed: bool) -> Vec<NewPick> {
    states
        .into_iter()
        .enumerate()
        .map(|(i, s)| NewPick {
            reason: reason.into(),
            candidate_index: indexed.then_some(i as u64),
            evaluation_index: None,
            initial_state: json!(s),
        })
        .collect()
}

fn recompute(
    plan: &Plan,
    task: &TaskHost,
    planner: &mut mulligan_host::Planner,
) -> Result<Vec<(&'static str, Vec<NewPick>)>, Failure> {
    let inputs = &plan.inputs;
    let function = inputs.get("function").and_then(Value::as_str).unwrap_or("");
    let parse =
        |what: &str| -> Failure { Failure::Other(format!("plan {}: inputs of {what}: cannot be read", plan.id.0)) };
    Ok(match function {
        "sobol" => {
            let i: SobolInputs = serde_json::from_value(inputs.clone()).map_err(|_| parse("sobol"))?;
            let hosted = planner.sobol(&i.space, i.seed, i.skip, i.count).map_err(other)?;
            let native = mulligan_core::sobol::sobol(&i.space, i.seed, i.skip, i.count).map_err(other)?;
            vec![("component", picks_of(hosted, "sobol", true)), ("native", picks_of(native, "sobol", true))]
        }
        "uniform" => {
            let i: UniformInputs = serde_json::from_value(inputs.clone()).map_err(|_| parse("uniform"))?;
            vec![("native", picks_of(super::run::uniform_states(task.info(), i.seed, i.count), "uniform", false))]
        }
        "select_initial_states" => {
            let i: SelectInputs = serde_json::from_value(inputs.clone()).map_err(|_| parse("select_initial_states"))?;
            let to_picks = |plan: Vec<mulligan_core::select::Pick>| -> Vec<NewPick> {
                plan.into_iter()
                    .map(|p| NewPick {
                        reason: p.reason.as_str().into(),
                        candidate_index: p.candidate_index.map(u64::from),
                        evaluation_index: p.evaluation_index.map(u64::from),
                        initial_state: json!(p.state),
                    })
                    .collect()
            };
            let hosted = planner
                .select_initial_states(&i.space, &i.collected, &i.evaluation, &i.history, &i.config)
                .map_err(other)?;
            let native = mulligan_core::select::select_initial_states(
                &i.space,
                &i.collected,
                &i.evaluation,
                &i.history,
                &i.config,
            )
            .map_err(other)?;
            vec![("component", to_picks(hosted)), ("native", to_picks(native))]
        }
        other => return Err(Failure::Other(format!("plan {}: unknown planner function {other:?}", plan.id.0))),
    })
}

/// Recomputes every plan; the text lists each, and any difference is an error.
pub fn verify(dir: &Path, task: &TaskHost, planner_host: &PlannerHost) -> Result<String, Failure> {
    let store = Store::open_read_only(super::run::database(dir)).map_err(other)?;
    let mut planner = planner_host.instantiate().map_err(other)?;
    let arms = store.arms().map_err(other)?;
    let mut text = String::new();
    let mut bad = 0;
    let mut plans = 0;
    for round in store.rounds().map_err(other)? {
        for plan in store.plans(round.id).map_err(other)? {
            plans += 1;
            let stored: Vec<NewPick> = plan.picks.iter().map(|p| p.pick.clone()).collect();
            let arm = plan.arm.and_then(|a| arms.iter().find(|x| x.id == a)).map_or("every arm", |a| a.name.as_str());
            let mut verdicts = Vec::new();
            for (how, picks) in recompute(&plan, task, &mut planner)? {
                if picks == stored {
                    verdicts.push(format!("{how}: identical"));
                } else {
                    bad += 1;
                    let first =
                        picks.iter().zip(&stored).position(|(a, b)| a != b).unwrap_or(picks.len().min(stored.len()));
                    verdicts.push(format!(
                        "{how}: DIFFERENT from pick {first} ({} recomputed, {} stored)",
                        picks.len(),
                        stored.len()
                    ));
                }
            }
            text += &format!(
                "plan {:>3}  round {}  {:<20} {:<13} {:>3} picks  {}\n",
                plan.id.0,
                round.index,
                arm,
                plan.purpose.as_str(),
                stored.len(),
                verdicts.join(", ")
            );
        }
    }
    if bad > 0 {
        return Err(Failure::Other(format!("{bad} recomputation(s) differ from the stored plans:\n{text}")));
    }
    text += &format!("all {plans} plans recomputed bit for bit from their stored inputs\n");
    Ok(text)
}
