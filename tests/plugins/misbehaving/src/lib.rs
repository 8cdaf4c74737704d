//! A task plugin that misbehaves on request, for the host's tests: `place` picks a misdeed from
//! the state's first value (`mode`), `outcome` from the time of its first event. The host must
//! stop or reject every one of them with an error naming the plugin and the field, and carry on.

use mulligan_task_sdk::{
    Dimension, Error, EventKind, Metric, PlacedObject, Placement, Pose, ResetSpace, Stage, StageEvent, Table, Task,
    TaskInfo, TaskOutcome, outcome_from_events, shapes,
};
use std::hint::black_box;

/// What `place` does for each `mode` (the state's first value, rounded down).
pub const MODES: &[&str] = &[
    "valid",
    "infinite-loop",
    "unbounded-allocation",
    "nan-pose",
    "off-table",
    "panic",
    "duplicate-names",
    "plugin-error",
];

/// The plugin (public so a native build has a use for it).
pub struct Misbehaving;

/// A 5 cm box at `x`.
pub fn object(name: &str, x: f64) -> PlacedObject {
    PlacedObject {
        name: name.into(),
        kind: "box".into(),
        pose: Pose { x, y: 0.0, z: 0.0, yaw: 0.0 },
        height: 0.05,
        outlines: vec![shapes::rect(0.05, 0.05)],
    }
}

impl Task for Misbehaving {
    fn describe(&self) -> TaskInfo {
        TaskInfo {
            id: "test-misbehaving".into(),
            name: "MISBEHAVING".into(),
            version: "0.1.0".into(),
            description: "Misbehaves on request.".into(),
            space: ResetSpace::new(vec![
                Dimension::linear("mode", "", 0.0, MODES.len() as f64),
                Dimension::linear("x", "m", -0.1, 0.1),
            ])
            .expect("constant"),
            stages: vec![
                Stage { name: "a".into(), description: String::new() },
                Stage { name: "b".into(), description: String::new() },
            ],
            metric: Metric::Binary,
            table: Table { width: 0.8, depth: 0.8 },
        }
    }

    fn place(&self, state: &[f64]) -> Result<Placement, Error> {
        let x = state[1];
        let objects = match state[0] as usize {
            1 => {
                let mut n = 0u64;
                loop {
                    n = black_box(n.wrapping_add(1));
                }
            }
            2 => {
                let mut hoard: Vec<Vec<u8>> = Vec::new();
                loop {
                    hoard.push(vec![1; 1 << 20]);
                    black_box(&hoard);
                }
            }
            3 => vec![object("box", f64::NAN)],
            4 => vec![object("box", 0.5 + x)],
            5 => panic!("deliberate panic in place"),
            6 => vec![object("box", x), object("box", -x)],
            7 => return Err(Error::input("state[1]", "the plugin refuses this state")),
            _ => vec![object("box", x)],
        };
        Ok(Placement { objects })
    }

    fn outcome(&self, info: &TaskInfo, events: &[StageEvent]) -> Result<TaskOutcome, Error> {
        match events.first().map(|e| (e.kind, e.time)) {
            Some((EventKind::Reached, 13.0)) => Ok(TaskOutcome { success: false, failed_stage: Some(7), score: 0.0 }),
            Some((EventKind::Reached, 14.0)) => Ok(TaskOutcome { success: false, failed_stage: None, score: f64::NAN }),
            Some((EventKind::Reached, 15.0)) => Ok(TaskOutcome { success: true, failed_stage: Some(0), score: 1.0 }),
            _ => outcome_from_events(info, events),
        }
    }
}

mulligan_task_sdk::export_task!(Misbehaving);
