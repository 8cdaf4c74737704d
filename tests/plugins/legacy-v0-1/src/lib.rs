//! A task plugin as Mulligan 0.1 built them: written straight against the frozen
//! `wit/task/0.1.0` contract (which borrows the planner's types), without the SDK. The host
//! must load it through its 0.1 adapter and give what it says: one stage, one 5 cm box at the
//! state's `x`, a success once `pushed` is reached, and a rejection naming `state[0]` for a
//! negative `x`.

wit_bindgen::generate!({ path: "../../../wit/task/0.1.0", world: "mulligan:task/task-plugin" });

use exports::mulligan::planner::types::{Dimension, Error, Problem, ResetSpace};
use exports::mulligan::task::types::{
    EventKind, Metric, PlacedObject, Placement, Point, Pose, Stage, StageEvent, Table, TaskInfo, TaskOutcome,
};

struct Legacy;

impl exports::mulligan::task::task::Guest for Legacy {
    fn describe() -> TaskInfo {
        TaskInfo {
            id: "test-legacy".into(),
            name: "LEGACY".into(),
            version: "0.1.0".into(),
            description: "A plugin of the 0.1 contract.".into(),
            space: ResetSpace {
                dimensions: vec![Dimension {
                    name: "x".into(),
                    unit: "m".into(),
                    low: -0.2,
                    high: 0.2,
                    periodic: false,
                }],
            },
            stages: vec![Stage { name: "pushed".into(), description: "the box is pushed".into() }],
            metric: Metric::Binary,
            table: Table { width: 0.8, depth: 0.8 },
        }
    }

    fn place(state: Vec<f64>) -> Result<Placement, Error> {
        if state[0] < 0.0 {
            return Err(Error::InvalidInput(Problem { field: "state[0]".into(), reason: "negative".into() }));
        }
        let h = 0.025;
        let square = vec![Point { x: -h, y: -h }, Point { x: h, y: -h }, Point { x: h, y: h }, Point { x: -h, y: h }];
        Ok(Placement {
            objects: vec![PlacedObject {
                name: "box".into(),
                kind: "box".into(),
                pose: Pose { x: state[0], y: 0.0, z: 0.0, yaw: 0.0 },
                height: 0.05,
                outlines: vec![square],
            }],
        })
    }

    fn outcome(events: Vec<StageEvent>) -> Result<TaskOutcome, Error> {
        let held = events.iter().fold(false, |_, e| e.kind == EventKind::Reached);
        Ok(TaskOutcome { success: held, failed_stage: (!held).then_some(0), score: f64::from(u8::from(held)) })
    }
}

export!(Legacy);
