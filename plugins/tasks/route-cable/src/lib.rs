//! ROUTE CABLE (the paper's Sec. 4 real-robot task): route a cable, anchored at one end, through
//! two clips in order. Scored with partial credit, 0–2 clips, as in the paper. The reset space
//! sets the direction the free cable lies in and both clips' positions.
//!
//! Ranges are chosen to fit a Franka tabletop (the paper gives them only loosely): the anchor is
//! fixed at the near left corner (−0.3, 0.3) m (on the robot's side of the table, to its left),
//! the 45 cm cable lies within ±23° of the diagonal, clip 1 within 15 × 15 cm left of centre,
//! clip 2 within 20 × 15 cm on the right. Each clip faces along the line from the anchor (its
//! slot is the clip's local x axis).

use mulligan_task_sdk::{
    Dimension, Error, EventKind, Metric, PlacedObject, Placement, Pose, ResetSpace, Stage, StageEvent, Table, Task,
    TaskInfo, TaskOutcome, shapes,
};

/// Where the cable's fixed end is anchored (m).
pub const ANCHOR: (f64, f64) = (-0.3, 0.3);
/// Cable length (m).
pub const CABLE_LENGTH: f64 = 0.45;
/// Cable diameter (m).
pub const CABLE_DIAMETER: f64 = 0.008;
/// Clip footprint: along its slot × across (m), and height.
pub const CLIP: (f64, f64, f64) = (0.03, 0.02, 0.025);
/// The table.
pub const TABLE: Table = Table { width: 0.8, depth: 0.8 };

/// ROUTE CABLE.
pub struct RouteCable;

impl Task for RouteCable {
    fn describe(&self) -> TaskInfo {
        TaskInfo {
            id: "route-cable".into(),
            name: "ROUTE CABLE".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            description:
                "Route the cable (anchored at (-0.3, 0.3) m) through clip 1, then clip 2; 0-2 clips. Cable yaw \
                -1.2..-0.4 rad; clip 1 x -0.15..0 m, y -0.05..0.1 m; clip 2 x 0.05..0.25 m, y -0.25..-0.1 m."
                    .into(),
            space: ResetSpace::new(vec![
                Dimension::linear("cable_yaw", "rad", -1.2, -0.4),
                Dimension::linear("clip1_x", "m", -0.15, 0.0),
                Dimension::linear("clip1_y", "m", -0.05, 0.1),
                Dimension::linear("clip2_x", "m", 0.05, 0.25),
                Dimension::linear("clip2_y", "m", -0.25, -0.1),
            ])
            .expect("constant space (tested)"),
            stages: vec![
                Stage { name: "clip-1".into(), description: "the cable is seated in clip 1".into() },
                Stage { name: "clip-2".into(), description: "the cable is seated in clip 2".into() },
            ],
            metric: Metric::PartialCredit { unit: "clips".into(), max: 2 },
            table: TABLE,
        }
    }

    fn place(&self, state: &[f64]) -> Result<Placement, Error> {
        let (ax, ay) = ANCHOR;
        let clip = |name: &str, x: f64, y: f64| PlacedObject {
            name: name.into(),
            kind: "cable-clip".into(),
            pose: Pose { x, y, z: 0.0, yaw: mulligan_task_sdk::libm::atan2(y - ay, x - ax) },
            height: CLIP.2,
            outlines: vec![shapes::rect(CLIP.0, CLIP.1), shapes::rect(CLIP.0, CABLE_DIAMETER)],
        };
        Ok(Placement {
            objects: vec![
                PlacedObject {
                    name: "anchor".into(),
                    kind: "cable-anchor".into(),
                    pose: Pose { x: ax, y: ay, z: 0.0, yaw: 0.0 },
                    height: 0.03,
                    outlines: vec![shapes::rect(0.04, 0.04)],
                },
                PlacedObject {
                    name: "cable".into(),
                    kind: "cable".into(),
                    pose: Pose { x: ax, y: ay, z: 0.0, yaw: state[0] },
                    height: CABLE_DIAMETER,
                    outlines: vec![shapes::rect_at(CABLE_LENGTH / 2.0, 0.0, CABLE_LENGTH, CABLE_DIAMETER)],
                },
                clip("clip-1", state[1], state[2]),
                clip("clip-2", state[3], state[4]),
            ],
        })
    }

    /// A clip counts if the cable is seated in it at the end, whatever the order; the failed
    /// stage is the first clip it is not seated in.
    fn outcome(&self, _: &TaskInfo, events: &[StageEvent]) -> Result<TaskOutcome, Error> {
        let mut held = [false; 2];
        for e in events {
            held[e.stage as usize] = e.kind == EventKind::Reached;
        }
        let clips = held.iter().filter(|&&h| h).count();
        let failed_stage = held.iter().position(|&h| !h).map(|s| s as u32);
        Ok(TaskOutcome { success: failed_stage.is_none(), failed_stage, score: clips as f64 })
    }
}

mulligan_task_sdk::export_task!(RouteCable);

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(stage: u32, kind: EventKind, time: f64) -> StageEvent {
        StageEvent { stage, kind, time }
    }

    #[test]
    fn conforms() {
        mulligan_task_sdk::testing::conformance(&RouteCable, 2048, 6).unwrap();
    }

    #[test]
    fn clips_are_counted() {
        let none = RouteCable.outcome(&RouteCable.describe(), &[]).unwrap();
        assert_eq!(none, TaskOutcome { success: false, failed_stage: Some(0), score: 0.0 });
        let second_only = RouteCable.outcome(&RouteCable.describe(), &[ev(1, EventKind::Reached, 3.0)]).unwrap();
        assert_eq!(second_only, TaskOutcome { success: false, failed_stage: Some(0), score: 1.0 });
        let slipped = [ev(0, EventKind::Reached, 1.0), ev(1, EventKind::Reached, 2.0), ev(0, EventKind::Lost, 3.0)];
        assert_eq!(RouteCable.outcome(&RouteCable.describe(), &slipped).unwrap().score, 1.0);
        let both = RouteCable
            .outcome(&RouteCable.describe(), &[ev(0, EventKind::Reached, 1.0), ev(1, EventKind::Reached, 2.0)])
            .unwrap();
        assert_eq!(both, TaskOutcome { success: true, failed_stage: None, score: 2.0 });
    }
}
