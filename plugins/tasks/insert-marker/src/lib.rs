//! INSERT MARKER (the paper's Sec. 4 real-robot task): pick up a marker lying on the table and
//! insert it, cap end down, into a holder with about 1 mm of clearance. The reset space moves the
//! marker (position and yaw) and the holder.
//!
//! Ranges are chosen to fit a Franka tabletop (the paper gives them only loosely, "15–46 cm"):
//! the marker within 25 × 40 cm, the holder within 15 × 40 cm on the far side, the two kept
//! ≥ 0.12 m apart (centre to centre: the marker's half length, the holder's radius and 2.5 cm).

use mulligan_task_sdk::layout::{centre_box, keep_apart};
use mulligan_task_sdk::{
    Dimension, Error, Metric, PlacedObject, Placement, Point, Pose, ResetSpace, Stage, Table, Task, TaskInfo, shapes,
};
use std::f64::consts::TAU;

/// Marker length (m); its cap end points along the marker's +x.
pub const MARKER_LENGTH: f64 = 0.14;
/// Marker diameter (m).
pub const MARKER_DIAMETER: f64 = 0.018;
/// Holder outer diameter (m).
pub const HOLDER_DIAMETER: f64 = 0.05;
/// Holder bore (m): 1 mm more than the marker, 0.5 mm per side.
pub const HOLDER_BORE: f64 = MARKER_DIAMETER + 0.001;
/// Holder height (m).
pub const HOLDER_HEIGHT: f64 = 0.08;
/// The marker's centre is kept this far from the holder's (m).
pub const MIN_DISTANCE: f64 = 0.12;
/// The table.
pub const TABLE: Table = Table { width: 0.8, depth: 0.8 };

/// INSERT MARKER.
pub struct InsertMarker;

impl Task for InsertMarker {
    fn describe(&self) -> TaskInfo {
        TaskInfo {
            id: "insert-marker".into(),
            name: "INSERT MARKER".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            description: "Pick up the marker lying on the table and insert it into the holder (about 1 mm \
                clearance). Marker x -0.15..0.1 m, y -0.2..0.2 m, yaw 0..2pi (cap end along the marker's +x); holder \
                x 0.1..0.25 m, y -0.2..0.2 m; a marker closer than 0.12 m to the holder is moved out to 0.12 m."
                .into(),
            space: ResetSpace::new(vec![
                Dimension::linear("marker_x", "m", -0.15, 0.1),
                Dimension::linear("marker_y", "m", -0.2, 0.2),
                Dimension::periodic("marker_yaw", "rad", 0.0, TAU),
                Dimension::linear("holder_x", "m", 0.1, 0.25),
                Dimension::linear("holder_y", "m", -0.2, 0.2),
            ])
            .expect("constant space (tested)"),
            stages: vec![
                Stage {
                    name: "grasp".into(),
                    description: "the marker is lifted off the table between the fingers".into(),
                },
                Stage { name: "insert".into(), description: "the marker stands in the holder, released".into() },
            ],
            metric: Metric::Binary,
            table: TABLE,
        }
    }

    fn place(&self, state: &[f64]) -> Result<Placement, Error> {
        let holder = Point { x: state[3], y: state[4] };
        let marker_outlines = vec![
            shapes::rect(MARKER_LENGTH, MARKER_DIAMETER),
            // The cap: the last 3 cm towards +x.
            shapes::rect_at(MARKER_LENGTH / 2.0 - 0.015, 0.0, 0.03, MARKER_DIAMETER),
        ];
        // The marker's centre stays where its whole outline is on the table, whatever its yaw.
        let half = centre_box(&TABLE, &marker_outlines, 1e-3);
        let marker = keep_apart(Point { x: state[0], y: state[1] }, holder, MIN_DISTANCE, half)
            .ok_or_else(|| Error::input("state", "no marker position 0.12 m from the holder fits on the table"))?;
        Ok(Placement {
            objects: vec![
                PlacedObject {
                    name: "marker".into(),
                    kind: "marker".into(),
                    pose: Pose { x: marker.x, y: marker.y, z: 0.0, yaw: state[2] },
                    height: MARKER_DIAMETER,
                    outlines: marker_outlines,
                },
                PlacedObject {
                    name: "holder".into(),
                    kind: "marker-holder".into(),
                    pose: Pose { x: holder.x, y: holder.y, z: 0.0, yaw: 0.0 },
                    height: HOLDER_HEIGHT,
                    outlines: vec![
                        shapes::circle_at(0.0, 0.0, HOLDER_DIAMETER / 2.0, 48),
                        shapes::circle_at(0.0, 0.0, HOLDER_BORE / 2.0, 32),
                    ],
                },
            ],
        })
    }
}

mulligan_task_sdk::export_task!(InsertMarker);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conforms() {
        mulligan_task_sdk::testing::conformance(&InsertMarker, 2048, 5).unwrap();
    }

    #[test]
    fn marker_keeps_its_distance() {
        let p = InsertMarker.place(&[0.1, 0.0, 0.0, 0.15, 0.0]).unwrap();
        let (m, h) = (p.objects[0].pose, p.objects[1].pose);
        assert!(((m.x - h.x).hypot(m.y - h.y) - MIN_DISTANCE).abs() < 1e-12);
    }
}
