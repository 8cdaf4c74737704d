//! The component's one task, built once with its description, and the conversions between the
//! core's task types and the generated WIT types, behind the functions [`crate::export_task!`]
//! wires into the component's exports. Not public API.

use std::sync::OnceLock;

use crate::Task;
use crate::bindings::exports::mulligan::task::types as wt;
use mulligan_core::task as t;

/// The exported task and its description, made on the first call.
pub struct Plugin {
    task: Box<dyn Task>,
    info: t::TaskInfo,
}

static PLUGIN: OnceLock<Plugin> = OnceLock::new();

impl Plugin {
    /// The component's plugin, made with `make` on the first call.
    pub fn get(make: impl FnOnce() -> Box<dyn Task>) -> &'static Plugin {
        PLUGIN.get_or_init(|| {
            let task = make();
            let info = task.describe();
            Plugin { task, info }
        })
    }

    /// The description as WIT.
    pub fn describe(&self) -> wt::TaskInfo {
        describe(self.info.clone())
    }

    /// Checks `state` against the task's space, then places the objects.
    pub fn place(&self, state: &[f64]) -> Result<wt::Placement, wt::Error> {
        place(&self.info, self.task.as_ref(), state)
    }

    /// Checks the events against the stage count, then scores the episode.
    pub fn outcome(&self, events: Vec<wt::StageEvent>) -> Result<wt::TaskOutcome, wt::Error> {
        outcome(&self.info, self.task.as_ref(), events)
    }
}

fn error(e: mulligan_core::Error) -> wt::Error {
    match e {
        mulligan_core::Error::InvalidSpace { field, reason } => wt::Error::InvalidSpace(wt::Problem { field, reason }),
        mulligan_core::Error::InvalidInput { field, reason } => wt::Error::InvalidInput(wt::Problem { field, reason }),
    }
}

fn point(p: &t::Point) -> wt::Point {
    wt::Point { x: p.x, y: p.y }
}

fn describe(info: t::TaskInfo) -> wt::TaskInfo {
    wt::TaskInfo {
        id: info.id,
        name: info.name,
        version: info.version,
        description: info.description,
        space: wt::ResetSpace {
            dimensions: info
                .space
                .dimensions()
                .iter()
                .map(|d| wt::Dimension {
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

fn place(info: &t::TaskInfo, task: &dyn Task, state: &[f64]) -> Result<wt::Placement, wt::Error> {
    info.space.check_state(state, "state").map_err(error)?;
    let placement = task.place(state).map_err(error)?;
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

fn outcome(info: &t::TaskInfo, task: &dyn Task, events: Vec<wt::StageEvent>) -> Result<wt::TaskOutcome, wt::Error> {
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
    t::validate_events(info.stages.len(), &events).map_err(error)?;
    let o = task.outcome(info, &events).map_err(error)?;
    Ok(wt::TaskOutcome { success: o.success, failed_stage: o.failed_stage, score: o.score })
}
