//! THREAD NUT (the paper's Sec. 4 real-robot task): pick a round nut up by its handle and thread
//! it down over a vertical rod. The reset space moves the nut (position and yaw) and the rod.
//!
//! The paper gives the real ranges only loosely ("15–46 cm"); these are chosen to fit a Franka
//! tabletop (base at x = −0.56 m, reach ≈ 0.855 m; DROID's reset box is 20 × 40 cm): the nut
//! within 24 × 44 cm, the rod within 20 × 30 cm beside it, the nut kept ≥ 0.13 m from the rod.
//! Geometry follows robosuite's round nut and peg scaled to a 4 mm clearance per side (a thread
//! would be tighter; in simulation the rod is smooth).

use mulligan_task_sdk::layout::{centre_box, hole, keep_apart, nut_with_handle};
use mulligan_task_sdk::{
    Dimension, Error, Metric, PlacedObject, Placement, Point, Pose, ResetSpace, Stage, Table, Task, TaskInfo, shapes,
};
use std::f64::consts::TAU;

/// Round nut: outer diameter (m).
pub const NUT_DIAMETER: f64 = 0.07;
/// Round nut: hole diameter (m).
pub const NUT_HOLE: f64 = 0.036;
/// Round nut: thickness (m).
pub const NUT_THICKNESS: f64 = 0.02;
/// Handle width (m), as the square nut's.
pub const HANDLE_WIDTH: f64 = 0.03175;
/// How far the handle reaches from the nut's centre along its +x (m).
pub const HANDLE_REACH: f64 = 0.07;
/// Rod diameter (m): 4 mm clearance per side in the nut's hole.
pub const ROD_DIAMETER: f64 = 0.028;
/// Rod height above the table (m).
pub const ROD_HEIGHT: f64 = 0.13;
/// The nut's centre is kept this far from the rod's (m).
pub const MIN_NUT_ROD_DISTANCE: f64 = 0.13;
/// The table.
pub const TABLE: Table = Table { width: 0.8, depth: 0.8 };

/// THREAD NUT.
pub struct ThreadNut;

impl Task for ThreadNut {
    fn describe(&self) -> TaskInfo {
        TaskInfo {
            id: "thread-nut".into(),
            name: "THREAD NUT".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            description: "Pick the round nut up by its handle and thread it down over the rod. Nut x -0.12..0.12 m, \
                y -0.22..0.22 m, yaw 0..2pi; rod x 0.05..0.25 m, y -0.15..0.15 m; a nut closer than 0.13 m to the rod \
                is moved out to 0.13 m. Ranges chosen to fit a Franka tabletop (the paper gives them only loosely)."
                .into(),
            space: ResetSpace::new(vec![
                Dimension::linear("nut_x", "m", -0.12, 0.12),
                Dimension::linear("nut_y", "m", -0.22, 0.22),
                Dimension::periodic("nut_yaw", "rad", 0.0, TAU),
                Dimension::linear("rod_x", "m", 0.05, 0.25),
                Dimension::linear("rod_y", "m", -0.15, 0.15),
            ])
            .expect("constant space (tested)"),
            stages: vec![
                Stage {
                    name: "grasp".into(),
                    description: "the nut is lifted off the table between the fingers".into(),
                },
                Stage {
                    name: "insert".into(),
                    description: "the nut is around the rod, below 5 cm above the table, the gripper released".into(),
                },
            ],
            metric: Metric::Binary,
            table: TABLE,
        }
    }

    fn place(&self, state: &[f64]) -> Result<Placement, Error> {
        let rod = Point { x: state[3], y: state[4] };
        let nut_outlines = vec![nut_with_handle(NUT_DIAMETER, true, HANDLE_WIDTH, HANDLE_REACH), hole(NUT_HOLE, true)];
        // The nut's centre stays where its whole outline is on the table, whatever its yaw.
        let half = centre_box(&TABLE, &nut_outlines, 1e-3);
        let nut = keep_apart(Point { x: state[0], y: state[1] }, rod, MIN_NUT_ROD_DISTANCE, half)
            .ok_or_else(|| Error::input("state", "no nut position 0.13 m from the rod fits on the table"))?;
        Ok(Placement {
            objects: vec![
                PlacedObject {
                    name: "nut".into(),
                    kind: "round-nut".into(),
                    pose: Pose { x: nut.x, y: nut.y, z: 0.0, yaw: state[2] },
                    height: NUT_THICKNESS,
                    outlines: nut_outlines,
                },
                PlacedObject {
                    name: "rod".into(),
                    kind: "round-peg".into(),
                    pose: Pose { x: rod.x, y: rod.y, z: 0.0, yaw: 0.0 },
                    height: ROD_HEIGHT,
                    outlines: vec![shapes::circle_at(0.0, 0.0, ROD_DIAMETER / 2.0, 32)],
                },
            ],
        })
    }
}

mulligan_task_sdk::export_task!(ThreadNut);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conforms() {
        mulligan_task_sdk::testing::conformance(&ThreadNut, 2048, 4).unwrap();
    }

    #[test]
    fn nut_and_rod_go_where_the_state_says() {
        let p = ThreadNut.place(&[-0.1, 0.2, 2.0, 0.2, -0.1]).unwrap();
        assert_eq!(p.objects[0].pose, Pose { x: -0.1, y: 0.2, z: 0.0, yaw: 2.0 });
        assert_eq!((p.objects[1].pose.x, p.objects[1].pose.y), (0.2, -0.1));
    }
}
