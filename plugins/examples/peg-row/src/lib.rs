//! The SDK's example plugin, PEG ROW: a square nut over a peg standing anywhere along a row.

use mulligan_task_sdk::{
    Dimension, Error, Metric, PlacedObject, Placement, Pose, ResetSpace, Stage, Table, Task, TaskInfo, export_task,
    kinds, layout, shapes,
};

/// PEG ROW: put a square nut over a peg that stands anywhere along a row across the table.
pub struct PegRow;

impl Task for PegRow {
    fn describe(&self) -> TaskInfo {
        TaskInfo {
            id: "peg-row".into(),
            name: "PEG ROW".into(),
            version: "0.1.0".into(),
            description: "Put the square nut over the 36 mm peg, which stands anywhere along the row x = 0.2 m.".into(),
            space: ResetSpace::new(vec![
                Dimension::linear("peg_y", "m", -0.2, 0.2),
                Dimension::linear("nut_y", "m", -0.2, 0.2),
                Dimension::periodic("nut_yaw", "rad", 0.0, std::f64::consts::TAU),
            ])
            .expect("a valid space"), // constants: checked by the plugin's own tests
            // The simulator reports these two from its physics (`kinds::SIM_STAGES`).
            stages: vec![
                Stage { name: "grasp".into(), description: "the nut is lifted between the fingers".into() },
                Stage { name: "insert".into(), description: "the nut is around the peg, released".into() },
            ],
            metric: Metric::Binary,
            table: Table { width: 0.8, depth: 0.8 },
        }
    }

    // `state` is already checked against the space: one finite value per dimension, in bounds.
    fn place(&self, state: &[f64]) -> Result<Placement, Error> {
        let nut = PlacedObject {
            name: "nut".into(),
            kind: kinds::SQUARE_NUT.into(),
            pose: Pose { x: -0.1, y: state[1], z: 0.0, yaw: state[2] },
            height: 0.02,
            // A 90 mm body with a 30 mm handle reaching 85 mm along +x, and a 50 mm hole.
            outlines: vec![layout::nut_with_handle(0.09, false, 0.03, 0.085), layout::hole(0.05, false)],
        };
        let peg = PlacedObject {
            name: "peg".into(),
            kind: kinds::SQUARE_PEG.into(),
            pose: Pose { x: 0.2, y: state[0], z: 0.0, yaw: 0.0 },
            height: 0.12,
            outlines: vec![shapes::rect(0.036, 0.036)],
        };
        Ok(Placement { objects: vec![nut, peg] })
    }
    // `outcome` keeps the default: stages in order, the first one not held is the failed stage.
}

export_task!(PegRow);
