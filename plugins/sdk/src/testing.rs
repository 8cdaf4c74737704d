//! A conformance check for plugin authors' tests: the description is valid, every placement of
//! a sample of the reset space is valid and deterministic, and the default scorings are
//! consistent — the same checks the host applies, run natively and quickly.

use crate::Task;
use mulligan_core::sobol::sobol;
use mulligan_core::task::{EventKind, StageEvent, validate_info, validate_outcome, validate_placement};

/// Runs the checks on `samples` scrambled-Sobol states of `task`'s reset space (seed `seed`), each
/// also turned through every periodic dimension in 72 steps, plus the corners of the space
/// (turned too). Returns the first failure, describing the state it happened at.
pub fn conformance(task: &impl Task, samples: u32, seed: u32) -> Result<(), String> {
    let info = task.describe();
    validate_info(&info).map_err(|e| format!("describe(): {e}"))?;
    if task.describe() != info {
        return Err("describe() is not the same on every call".into());
    }
    let mut states = sobol(&info.space, seed, 0, samples).map_err(|e| format!("sobol: {e}"))?;
    let d = info.space.len();
    for corner in 0..(1u32 << d.min(10)) {
        let dims = info.space.dimensions();
        states.push((0..d).map(|i| if corner >> (i % 10) & 1 == 1 { dims[i].high } else { dims[i].low }).collect());
    }
    // Every sampled state turned through each periodic dimension (an object's yaw) in 72 steps
    // of its period too: a placement that is on the table at one yaw can leave it at another.
    let periodic: Vec<usize> = (0..d).filter(|&i| info.space.periodic_mask()[i]).collect();
    let mut turned = Vec::new();
    for state in &states {
        for &i in &periodic {
            let dim = &info.space.dimensions()[i];
            turned.extend((0..72).map(|k| {
                let mut s = state.clone();
                s[i] = dim.low + (dim.high - dim.low) * f64::from(k) / 72.0;
                s
            }));
        }
    }
    states.extend(turned);
    for state in &states {
        let placement = task.place(state).map_err(|e| format!("place({state:?}): {e}"))?;
        validate_placement(&info.table, &placement).map_err(|e| format!("place({state:?}): {e}"))?;
        if task.place(state).ok().as_ref() != Some(&placement) {
            return Err(format!("place({state:?}) is not deterministic"));
        }
    }
    // Scoring: no progress, each prefix of stages reached, and everything reached then the first lost.
    let n = info.stages.len() as u32;
    let reached = |k: u32| (0..k).map(|s| StageEvent { stage: s, kind: EventKind::Reached, time: f64::from(s) });
    let mut cases: Vec<Vec<StageEvent>> = (0..=n).map(|k| reached(k).collect()).collect();
    cases.push(reached(n).chain([StageEvent { stage: 0, kind: EventKind::Lost, time: f64::from(n) }]).collect());
    for events in &cases {
        let out = task.outcome(&info, events).map_err(|e| format!("outcome({events:?}): {e}"))?;
        validate_outcome(&info, &out).map_err(|e| format!("outcome({events:?}): {e}"))?;
    }
    let all = task.outcome(&info, &cases[n as usize]).map_err(|e| format!("outcome(all stages): {e}"))?;
    if !all.success {
        return Err("reaching every stage in order is not a success".into());
    }
    if task.outcome(&info, &[]).map_err(|e| format!("outcome([]): {e}"))?.success {
        return Err("an episode with no stage reached is a success".into());
    }
    Ok(())
}
