//! The Square nut-insertion family (robosuite `NutAssemblySquare`, robomimic Square, MimicGen
//! Square D0/D1): pick the square nut up by its handle and drop it over the square peg. Two
//! tasks, each exported as its own component by `plugins/tasks/square-narrow` and
//! `plugins/tasks/square-broad`; this crate is the shared geometry and the [`Task`] impls, also
//! usable natively (simulators, tests).
//!
//! Sources (see `shared/reference/square-task.md`): robosuite
//! `environments/manipulation/nut_assembly.py`, `models/assets/objects/square-nut.xml`,
//! `models/assets/arenas/pegs_arena.xml`; NVlabs/mimicgen `envs/robosuite/nut_assembly.py`.
//! Frame: robosuite's world frame shifted to the table top (z = 0.82 m there), table
//! 0.8 × 0.8 m centred on the origin, the Panda base at x = −0.56 m.

use mulligan_task_sdk::layout::{centre_box, hole, keep_apart, nut_with_handle};
use mulligan_task_sdk::{
    Dimension, Error, Metric, PlacedObject, Placement, Point, Pose, ResetSpace, Stage, Table, Task, TaskInfo, shapes,
};
use std::f64::consts::TAU;

/// Square nut: outer side (m).
pub const NUT_SIDE: f64 = 0.0875;
/// Square nut: thickness (m).
pub const NUT_THICKNESS: f64 = 0.02;
/// Square nut: side of the square hole (m).
pub const NUT_HOLE: f64 = 0.0455;
/// Square nut: handle width (m).
pub const HANDLE_WIDTH: f64 = 0.03175;
/// Square nut: how far the handle reaches from the nut's centre along its +x (m): the wall's
/// outer face at 43.75 mm plus the 35.5 mm the handle sticks out.
pub const HANDLE_REACH: f64 = NUT_SIDE / 2.0 + 0.0355;
/// Square nut: the grasp point on the handle, from the nut's centre along +x (m).
pub const GRASP_OFFSET: f64 = 0.054;
/// Square peg: side (m).
pub const PEG_SIDE: f64 = 0.032;
/// Square peg: height above the table (m).
pub const PEG_HEIGHT: f64 = 0.13;
/// SQUARE-NARROW's fixed peg position (m).
pub const NARROW_PEG: Point = Point { x: 0.23, y: 0.10 };
/// SQUARE-BROAD keeps the nut's centre this far from the peg's (MimicGen D1 resamples until
/// the nut is more than ≈ 0.133 m away).
pub const MIN_NUT_PEG_DISTANCE: f64 = 0.133;
/// The table (robosuite's pegs arena).
pub const TABLE: Table = Table { width: 0.8, depth: 0.8 };

fn stages() -> Vec<Stage> {
    vec![
        Stage { name: "grasp".into(), description: "the nut is lifted off the table between the fingers".into() }, // stage 0
        Stage {
            name: "insert".into(),
            description: "the nut is around the peg, its centre within 3 cm of the peg in x and y and below table + 5 cm, the gripper released (robosuite's success rule)".into(),
        },
    ]
}

/// The square nut's outlines in its own frame: the body with its handle, and the hole.
fn nut_outlines() -> Vec<Vec<Point>> {
    vec![nut_with_handle(NUT_SIDE, false, HANDLE_WIDTH, HANDLE_REACH), hole(NUT_HOLE, false)]
}

/// The objects for a nut pose and a peg position.
pub fn placement(nut: Pose, peg: Point) -> Placement {
    Placement {
        objects: vec![
            PlacedObject {
                name: "nut".into(),
                kind: "square-nut".into(),
                pose: nut,
                height: NUT_THICKNESS,
                outlines: nut_outlines(),
            },
            PlacedObject {
                name: "peg".into(),
                kind: "square-peg".into(),
                pose: Pose { x: peg.x, y: peg.y, z: 0.0, yaw: 0.0 },
                height: PEG_HEIGHT,
                outlines: vec![shapes::rect(PEG_SIDE, PEG_SIDE)],
            },
        ],
    }
}

/// SQUARE-NARROW: robosuite `NutAssemblySquare` = robomimic Square = MimicGen Square D0. Only
/// the nut moves: x −0.115…−0.11 m, y 0.11…0.225 m, yaw a full turn; the peg is fixed at
/// (0.23, 0.10).
pub struct SquareNarrow;

impl Task for SquareNarrow {
    fn describe(&self) -> TaskInfo {
        TaskInfo {
            id: "square-narrow".into(),
            name: "SQUARE-NARROW".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            description: "Pick the square nut up by its handle and insert it over the square peg. The robomimic \
                Square task (robosuite NutAssemblySquare, MimicGen Square D0): nut x -0.115..-0.11 m, y 0.11..0.225 m, \
                yaw 0..2pi; peg fixed at (0.23, 0.10) m. Table frame: origin at the table top's centre, x away from the \
                robot base (at x = -0.56 m)."
                .into(),
            space: narrow_space(),
            stages: stages(),
            metric: Metric::Binary,
            table: TABLE,
        }
    }

    fn place(&self, state: &[f64]) -> Result<Placement, Error> {
        Ok(placement(Pose { x: state[0], y: state[1], z: 0.0, yaw: state[2] }, NARROW_PEG))
    }
}

fn narrow_space() -> ResetSpace {
    ResetSpace::new(vec![
        Dimension::linear("nut_x", "m", -0.115, -0.11),
        Dimension::linear("nut_y", "m", 0.11, 0.225),
        Dimension::periodic("nut_yaw", "rad", 0.0, TAU),
    ])
    .expect("constant space (tested)")
}

/// SQUARE-BROAD: MimicGen Square D1, which the paper's description ("expands the nut-position
/// range and also randomizes the peg position") fits exactly. Nut x ±0.115 m, y ±0.255 m, yaw a
/// full turn; peg x −0.1…0.3 m, y ±0.2 m. Where D1 resamples a nut closer than 0.133 m to the
/// peg, this plugin moves it out to 0.133 m ([`keep_apart`]), so every state of the space has a
/// placement; the placement, not the state, is what the card and the simulator show.
pub struct SquareBroad;

impl Task for SquareBroad {
    fn describe(&self) -> TaskInfo {
        TaskInfo {
            id: "square-broad".into(),
            name: "SQUARE-BROAD".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            description:
                "The Square task with a broad reset distribution (MimicGen Square D1): nut x -0.115..0.115 m, \
                y -0.255..0.255 m, yaw 0..2pi; peg x -0.1..0.3 m, y -0.2..0.2 m. A nut closer than 0.133 m to the peg \
                is moved out to 0.133 m along the line from the peg (or the nearest direction that stays on the \
                table), where D1 would resample."
                    .into(),
            space: broad_space(),
            stages: stages(),
            metric: Metric::Binary,
            table: TABLE,
        }
    }

    fn place(&self, state: &[f64]) -> Result<Placement, Error> {
        let peg = Point { x: state[3], y: state[4] };
        // The nut's centre stays where its whole outline is on the table, whatever its yaw.
        let half = centre_box(&TABLE, &nut_outlines(), 1e-3);
        let nut = keep_apart(Point { x: state[0], y: state[1] }, peg, MIN_NUT_PEG_DISTANCE, half)
            .ok_or_else(|| Error::input("state", "no nut position 0.133 m from the peg fits on the table"))?;
        Ok(placement(Pose { x: nut.x, y: nut.y, z: 0.0, yaw: state[2] }, peg))
    }
}

fn broad_space() -> ResetSpace {
    ResetSpace::new(vec![
        Dimension::linear("nut_x", "m", -0.115, 0.115),
        Dimension::linear("nut_y", "m", -0.255, 0.255),
        Dimension::periodic("nut_yaw", "rad", 0.0, TAU),
        Dimension::linear("peg_x", "m", -0.1, 0.3),
        Dimension::linear("peg_y", "m", -0.2, 0.2),
    ])
    .expect("constant space (tested)")
}

#[cfg(test)]
mod tests {
    use super::*;
    use mulligan_task_sdk::testing::conformance;

    #[test]
    fn both_tasks_conform() {
        conformance(&SquareNarrow, 512, 1).unwrap();
        conformance(&SquareBroad, 2048, 2).unwrap();
    }

    #[test]
    fn narrow_places_the_nut_at_the_state() {
        let p = SquareNarrow.place(&[-0.112, 0.2, 1.0]).unwrap();
        assert_eq!(p.objects[0].pose, Pose { x: -0.112, y: 0.2, z: 0.0, yaw: 1.0 });
        assert_eq!((p.objects[1].pose.x, p.objects[1].pose.y), (0.23, 0.10));
    }

    #[test]
    fn broad_keeps_the_nut_off_the_peg() {
        // Far enough: the nut goes exactly where the state says.
        let p = SquareBroad.place(&[-0.1, -0.2, 0.5, 0.2, 0.1]).unwrap();
        assert_eq!((p.objects[0].pose.x, p.objects[0].pose.y), (-0.1, -0.2));
        // Too close: moved out along the peg→nut line to 0.133 m.
        let p = SquareBroad.place(&[0.05, 0.0, 0.5, 0.1, 0.0]).unwrap();
        let nut = p.objects[0].pose;
        assert!((nut.x - (0.1 - 0.133)).abs() < 1e-12 && nut.y.abs() < 1e-12, "{nut:?}");
        // Pushed to the table's edge with a corner of its handle pointing out (a coverage-fill
        // pick of the seed study once left that corner 0.2 mm off the table).
        let s =
            [0.04171228051185609, -0.24065373301506043, 4.608266289336669, 0.035223340988159185, -0.19677376747131348];
        mulligan_task_sdk::validate_placement(&TABLE, &SquareBroad.place(&s).unwrap()).unwrap();
        for s in mulligan_task_sdk::mulligan_core::sobol::sobol(&SquareBroad.describe().space, 3, 0, 4096).unwrap() {
            let p = SquareBroad.place(&s).unwrap();
            let (n, g) = (p.objects[0].pose, p.objects[1].pose);
            assert!((n.x - g.x).hypot(n.y - g.y) >= MIN_NUT_PEG_DISTANCE - 1e-12, "{s:?}");
        }
    }
}
