//! A task plugin whose description is invalid (two stages with one name), for the host's tests:
//! loading it must fail with an error naming the plugin and `stages[1].name`.

use mulligan_task_sdk::{Dimension, Error, Metric, Placement, ResetSpace, Stage, Table, Task, TaskInfo};

/// The plugin (public so a native build has a use for it).
pub struct BadDescribe;

impl Task for BadDescribe {
    fn describe(&self) -> TaskInfo {
        TaskInfo {
            id: "test-bad-describe".into(),
            name: "BAD DESCRIBE".into(),
            version: "0.1.0".into(),
            description: String::new(),
            space: ResetSpace::new(vec![Dimension::linear("x", "m", 0.0, 1.0)]).expect("constant"),
            stages: vec![
                Stage { name: "grasp".into(), description: String::new() },
                Stage { name: "grasp".into(), description: String::new() },
            ],
            metric: Metric::Binary,
            table: Table { width: 0.8, depth: 0.8 },
        }
    }

    fn place(&self, _: &[f64]) -> Result<Placement, Error> {
        Ok(Placement { objects: Vec::new() })
    }
}

mulligan_task_sdk::export_task!(BadDescribe);
