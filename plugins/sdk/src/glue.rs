//! Conversions between the core's task types and the generated WIT types, behind the functions
//! [`crate::export_task!`] wires into the component's exports. Not public API.

use crate::Task;
use crate::bindings::exports::mulligan::planner::types as wp;
use crate::bindings::exports::mulligan::task::types as wt;
use mulligan_core::task as t;

fn error(e: mulligan_core::Error) -> wp::Error {
    match e {
        mulligan_core::Error::InvalidSpace { field, reason } => wp::Error::InvalidSpace(wp::Problem { field, reason }),
        mulligan_core::Error::InvalidInput { field, reason } => wp::Error::InvalidInput(wp::Problem { field, reason }),
    }
}

fn point(p: &t::Point) -> wt::Point {
    wt::Point { x: p.x, y: p.y }
}

/// The plugin's description as WIT.
pub fn describe<T: Task>() -> wt::TaskInfo {
    let info = T::describe();
    wt::TaskInfo {
        id: info.id,
        name: info.name,
        version: info.version,
        description: info.description,
        space: wp::ResetSpace {
            dimensions: info
                .space
                .dimensions()
                .iter()
                .map(|d| wp::Dimension {
                    name: d.name.clone(),
                    unit: d.unit.clone(),
                    low: d.low,
                    high: d.high,
                    periodic: d.periodic,
                })
                .collect(),
        },
        stages: info.stages.into_iter().map(|s| wt::Stage { name: s.name, description: s.description }).collect(),
        metric: match info.metric {
            t::Metric::Binary => wt::Metric::Binary,
            t::Metric::PartialCredit { unit, max } => wt::Metric::Partial(wt::PartialCredit { unit, max }),
        },
        table: wt::Table { width: info.table.width, depth: info.table.depth },
    }
}

/// Checks `state` against the task's space, then places the objects.
pub fn place<T: Task>(state: &[f64]) -> Result<wt::Placement, wp::Error> {
    T::describe().space.check_state(state, "state").map_err(error)?;
    let placement = T::place(state).map_err(error)?;
    Ok(wt::Placement {
        objects: placement
            .objects
            .iter()
            .map(|o| wt::PlacedObject {
                name: o.name.clone(),
                kind: o.kind.clone(),
                pose: wt::Pose { x: o.pose.x, y: o.pose.y, z: o.pose.z, yaw: o.pose.yaw },
                height: o.height,
                outlines: o.outlines.iter().map(|l| l.iter().map(point).collect()).collect(),
            })
            .collect(),
    })
}

/// Checks the events against the stage count, then scores the episode.
pub fn outcome<T: Task>(events: Vec<wt::StageEvent>) -> Result<wt::TaskOutcome, wp::Error> {
    let events: Vec<t::StageEvent> = events
        .into_iter()
        .map(|e| t::StageEvent {
            stage: e.stage,
            kind: match e.kind {
                wt::EventKind::Reached => t::EventKind::Reached,
                wt::EventKind::Lost => t::EventKind::Lost,
            },
            time: e.time,
        })
        .collect();
    t::validate_events(T::describe().stages.len(), &events).map_err(error)?;
    let o = T::outcome(&events).map_err(error)?;
    Ok(wt::TaskOutcome { success: o.success, failed_stage: o.failed_stage, score: o.score })
}
