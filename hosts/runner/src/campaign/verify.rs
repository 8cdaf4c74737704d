//! `mulligan campaign verify`: recomputes every stored plan from the planner inputs stored
//! with it — through the planner component and natively, by the function the run made it with
//! ([`PlanInputs::compute`]) — and compares the picks bit for bit.

use std::path::Path;

use mulligan_host::PlannerHost;
use mulligan_store::store::{NewPick, Plan, Store};

use super::plan::PlanInputs;
use crate::{Failure, other};

/// The plan's picks recomputed from its stored inputs by the function the run made it with
/// ([`PlanInputs::compute`]): through the planner component and natively where the component
/// computes it, natively only for uniform states.
fn recompute(plan: &Plan, planner: &mut mulligan_host::Planner) -> Result<Vec<(&'static str, Vec<NewPick>)>, Failure> {
    let inputs: PlanInputs = serde_json::from_value(plan.inputs.clone())
        .map_err(|e| Failure::Other(format!("plan {}: its stored inputs cannot be read: {e}", plan.id.0)))?;
    let mut out = Vec::new();
    if inputs.hosted() {
        out.push(("component", inputs.compute(Some(planner))?));
    }
    out.push(("native", inputs.compute(None)?));
    Ok(out)
}

/// Recomputes every plan; the text lists each, and any difference is an error.
pub fn verify(dir: &Path, planner_host: &PlannerHost) -> Result<String, Failure> {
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
            for (how, picks) in recompute(&plan, &mut planner)? {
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
