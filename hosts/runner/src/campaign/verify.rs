//! `mulligan campaign verify`: recomputes every stored plan from the planner inputs stored
//! with it — through the planner component and natively, by the function the run made it with
//! ([`PlanInputs::compute`]) — and compares the picks bit for bit; then replays each collection
//! plan as the run runs it ([`AsRun`], counterfactual demonstrations included) and compares the
//! episodes the store holds with it, in order.

use std::collections::BTreeSet;
use std::path::Path;

use mulligan_core::episode::EpisodePurpose;
use mulligan_host::PlannerHost;
use mulligan_store::store::{Episode, EpisodeStatus, NewPick, PickId, Plan, Store};

use super::config::Method;
use super::plan::{AsRun, PlanInputs};
use crate::Context;
use crate::{Failure, other};

/// The plan's picks recomputed from its stored inputs by the function the run made it with
/// ([`PlanInputs::compute`]): through the planner component and natively where the component
/// computes it, natively only for uniform states.
fn recompute(plan: &Plan, planner: &mut mulligan_host::Planner) -> Result<Vec<(&'static str, Vec<NewPick>)>, Failure> {
    let inputs: PlanInputs = serde_json::from_value(plan.inputs.clone())
        .or_other(|| format!("plan {}: its stored inputs cannot be read", plan.id.0))?;
    let mut out = Vec::new();
    if inputs.hosted() {
        out.push(("component", inputs.compute(Some(planner))?));
    }
    out.push(("native", inputs.compute(None)?));
    Ok(out)
}

/// A collection plan's episodes as the run runs them ([`AsRun`]: a counterfactual demonstration
/// after each pick in `asked` when the arm's method records them), through the planner
/// component when given, else natively, compared in order with the finished episodes the store
/// holds for it: how many match (a campaign still running has run a prefix), or where they
/// differ.
fn replay(
    plan: &Plan,
    episodes: &[Episode],
    asked: &BTreeSet<PickId>,
    method: Option<Method>,
    mut planner: Option<&mut mulligan_host::Planner>,
) -> Result<Result<usize, String>, Failure> {
    let ours = |e: &&Episode| {
        e.round == plan.round
            && Some(e.arm) == plan.arm
            && matches!(e.purpose, EpisodePurpose::Collection | EpisodePurpose::Counterfactual)
            && e.pick.is_some_and(|p| plan.picks.iter().any(|x| x.id == p))
    };
    let mut done = Vec::new();
    for e in episodes.iter().filter(ours).filter(|e| e.status == EpisodeStatus::Finished) {
        let state: Vec<f64> = serde_json::from_value(e.initial_state.clone())
            .or_other(|| format!("episode {}: initial_state", e.id.0))?;
        done.push((e.pick, e.purpose, state));
    }
    let mut run = AsRun::new(plan)?;
    let records_cf = method.is_some_and(Method::counterfactual_demos);
    let mut expected = Vec::new();
    let mut i = 0;
    while i < run.len() {
        let (pick, purpose, state) = run.get(i);
        expected.push((Some(pick), purpose, state.to_vec()));
        if purpose == EpisodePurpose::Collection && asked.contains(&pick) && records_cf {
            // The run notes a refused replacement and goes on; so does the replay.
            let _ = run.counterfactual_at(i, planner.as_deref_mut());
        }
        i += 1;
    }
    Ok(match done.iter().zip(&expected).position(|(a, b)| a != b) {
        Some(k) => Err(format!("DIFFERENT at episode {k} of the collection")),
        None if done.len() > expected.len() => {
            Err(format!("DIFFERENT: {} episodes run, the plan as run has {}", done.len(), expected.len()))
        }
        None => Ok(done.len()),
    })
}

/// Recomputes every plan; the text lists each, and any difference is an error.
pub fn verify(dir: &Path, planner_host: &PlannerHost) -> Result<String, Failure> {
    let store = Store::open_read_only(super::run::database(dir)).map_err(other)?;
    let mut planner = planner_host.instantiate().map_err(other)?;
    let arms = store.arms().map_err(other)?;
    let episodes = store.episodes().map_err(other)?;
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
            if plan.purpose == EpisodePurpose::Collection {
                let method = match plan.arm.map(|a| arms.iter().find(|x| x.id == a)) {
                    Some(Some(arm)) => Some(super::run::method_of(arm)?),
                    Some(None) => {
                        return Err(Failure::other(format!("plan {}: its arm is not in the store", plan.id.0)));
                    }
                    None => None,
                };
                let asked = super::plan::counterfactuals_asked(&store, &episodes, &plan)?;
                for (how, planner) in [("component", Some(&mut planner)), ("native", None)] {
                    match replay(&plan, &episodes, &asked, method, planner)? {
                        Ok(n) => verdicts.push(format!("{how} as run: {n} episodes in order")),
                        Err(why) => {
                            bad += 1;
                            verdicts.push(format!("{how} as run: {why}"));
                        }
                    }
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
        return Err(Failure::other(format!("{bad} recomputation(s) differ from the stored plans:\n{text}")));
    }
    text += &format!(
        "all {plans} plans recomputed bit for bit from their stored inputs, and every collection's episodes run in the order its plan and counterfactual requests give\n"
    );
    Ok(text)
}
