//! The task data model shared by task plugins, their hosts, robot plugins and reset cards: what a
//! task is (its reset space, ordered stages and success metric), where each object goes for an
//! initial state, and how an episode's stage events become an outcome. Mirrors the task WIT
//! (`wit/task/0.2.0`, `mulligan:task@0.2.0`); the `validate_*` functions are the checks every host
//! applies to a plugin's outputs, so a simulator or a card never sees a pose off the table.
//!
//! **Frames and units.** Metres and radians. The table frame has its origin at the centre of the
//! table top, `x` pointing away from the robot base, `y` to the robot's left, `z` up; `yaw` is
//! the rotation about `z`, counter-clockwise seen from above. An object's outlines are given in
//! its own frame (origin at its pose) and are rotated by `yaw`, then translated by `(x, y)`.

use alloc::format;
use alloc::string::String;
use alloc::vec::Vec;

use crate::error::{Error, Result};
use crate::space::ResetSpace;

/// Most stages a task may have.
pub const MAX_STAGES: usize = 32;
/// Most objects a placement may have.
pub const MAX_OBJECTS: usize = 64;
/// Most vertices in one outline.
pub const MAX_VERTICES: usize = 1024;
/// Largest table side accepted (m).
pub const MAX_TABLE_SIDE: f64 = 5.0;
/// Highest object pose above the table accepted (m).
pub const MAX_HEIGHT: f64 = 2.0;
/// Slack allowed when checking that outlines stay on the table (m), for rounding only.
pub const TABLE_SLACK: f64 = 1e-9;

/// One stage of a task, in the order the task passes through them (stage 0 first).
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Stage {
    /// Short unique name, e.g. `grasp`.
    pub name: String,
    /// What reaching the stage means, for operators and reports.
    pub description: String,
}

/// How an episode is scored.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case", tag = "kind"))]
pub enum Metric {
    /// Success or failure; the score is 1 for a success and 0 otherwise.
    Binary,
    /// Partial credit from 0 to `max` (e.g. ROUTE CABLE's 0–2 clips); success is a score of `max`.
    PartialCredit {
        /// What is counted, e.g. `clips`.
        unit: String,
        /// The full score, at least 1.
        max: u32,
    },
}

impl Metric {
    /// The full score: 1 for [`Metric::Binary`], `max` for partial credit.
    pub fn max_score(&self) -> f64 {
        match self {
            Metric::Binary => 1.0,
            Metric::PartialCredit { max, .. } => f64::from(*max),
        }
    }
}

/// The table the objects stand on: a `width` (along `x`) × `depth` (along `y`) rectangle
/// centred on the table frame's origin.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Table {
    /// Extent along `x` (m).
    pub width: f64,
    /// Extent along `y` (m).
    pub depth: f64,
}

/// What a task plugin says about its task.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TaskInfo {
    /// Stable id, lower-case letters, digits and `-`, e.g. `square-broad`.
    pub id: String,
    /// Human-readable name, e.g. `SQUARE-BROAD`.
    pub name: String,
    /// The plugin's version (semantic versioning).
    pub version: String,
    /// One paragraph: the task, its sources, the choices made.
    pub description: String,
    /// The initial states the planner chooses from.
    pub space: ResetSpace,
    /// The ordered stages (1 to [`MAX_STAGES`]).
    pub stages: Vec<Stage>,
    /// How episodes are scored.
    pub metric: Metric,
    /// The table.
    pub table: Table,
}

/// A point in a plane (m).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Point {
    /// `x` (m).
    pub x: f64,
    /// `y` (m).
    pub y: f64,
}

/// An object's pose in the table frame.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Pose {
    /// `x` (m).
    pub x: f64,
    /// `y` (m).
    pub y: f64,
    /// Height of the object's frame above the table top (m), 0 for an object resting on it.
    pub z: f64,
    /// Rotation about `z` (rad, counter-clockwise seen from above).
    pub yaw: f64,
}

impl Pose {
    /// `p` (in the object's frame) in the table frame.
    pub fn apply(&self, p: Point) -> Point {
        let (s, c) = (libm::sin(self.yaw), libm::cos(self.yaw));
        Point { x: self.x + c * p.x - s * p.y, y: self.y + s * p.x + c * p.y }
    }
}

/// One object of a reset: where it goes and what it looks like from above.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PlacedObject {
    /// Unique name within the placement, e.g. `nut`.
    pub name: String,
    /// What it is, for simulators that build it, e.g. `square-nut`.
    pub kind: String,
    /// Its pose in the table frame.
    pub pose: Pose,
    /// Its height above its frame (m), for simulators and side views.
    pub height: f64,
    /// Its footprint seen from above, in its own frame: closed polygons (at least 3 vertices
    /// each, the last joined to the first). The first is the outer outline; further ones are
    /// holes or inner features drawn on cards.
    pub outlines: Vec<Vec<Point>>,
}

/// Where every object of the task goes for one initial state.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Placement {
    /// The objects (1 to [`MAX_OBJECTS`]), names unique.
    pub objects: Vec<PlacedObject>,
}

/// What happened to a stage during an episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum EventKind {
    /// The stage was reached (e.g. the nut is grasped).
    Reached,
    /// A reached stage was lost again (e.g. the nut was dropped).
    Lost,
}

/// A stage event of an episode, as the robot plugin (physics or operator) reports it.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct StageEvent {
    /// Index into [`TaskInfo::stages`].
    pub stage: u32,
    /// Reached or lost.
    pub kind: EventKind,
    /// Seconds since the episode started, finite, non-decreasing along the episode.
    pub time: f64,
}

/// How an episode ended, as the task scores it.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TaskOutcome {
    /// Whether the task was completed.
    pub success: bool,
    /// For a failure, the earliest stage not held at the end; none for a success.
    pub failed_stage: Option<u32>,
    /// The score: 0 or 1 for a binary metric, 0 to `max` for partial credit.
    pub score: f64,
}

fn finite(x: f64, field: impl FnOnce() -> String) -> Result<()> {
    if x.is_finite() { Ok(()) } else { Err(Error::input(field(), format!("must be finite, got {x}"))) }
}

/// Checks a task description: the id, version, space, stages, metric and table.
///
/// Errors name the field, e.g. `stages[2].name`.
pub fn validate_info(info: &TaskInfo) -> Result<()> {
    if info.id.is_empty() || !info.id.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-') {
        return Err(Error::input(
            "id",
            format!("must be non-empty lower-case letters, digits and '-', got {:?}", info.id),
        ));
    }
    if info.name.trim().is_empty() {
        return Err(Error::input("name", "must not be empty"));
    }
    let parts: Vec<&str> = info.version.split(['-', '+']).next().unwrap_or("").split('.').collect();
    if parts.len() != 3 || parts.iter().any(|p| p.is_empty() || !p.bytes().all(|b| b.is_ascii_digit())) {
        return Err(Error::input(
            "version",
            format!("must be a semantic version such as 0.1.0, got {:?}", info.version),
        ));
    }
    // Re-validate the space: a plugin's description arrives as plain data.
    ResetSpace::new(info.space.dimensions().to_vec())?;
    if info.stages.is_empty() || info.stages.len() > MAX_STAGES {
        return Err(Error::input("stages", format!("must have 1 to {MAX_STAGES} stages, got {}", info.stages.len())));
    }
    for (i, stage) in info.stages.iter().enumerate() {
        if stage.name.trim().is_empty() {
            return Err(Error::input(format!("stages[{i}].name"), "must not be empty"));
        }
        if info.stages[..i].iter().any(|s| s.name == stage.name) {
            return Err(Error::input(format!("stages[{i}].name"), format!("duplicate stage name {:?}", stage.name)));
        }
    }
    if let Metric::PartialCredit { unit, max } = &info.metric {
        if *max == 0 {
            return Err(Error::input("metric.max", "must be at least 1"));
        }
        if unit.trim().is_empty() {
            return Err(Error::input("metric.unit", "must not be empty"));
        }
    }
    for (name, side) in [("table.width", info.table.width), ("table.depth", info.table.depth)] {
        if !(side > 0.0 && side <= MAX_TABLE_SIDE) {
            return Err(Error::input(name, format!("must be in (0, {MAX_TABLE_SIDE}] m, got {side}")));
        }
    }
    Ok(())
}

/// Checks a placement against the task's table: 1 to [`MAX_OBJECTS`] objects with unique names,
/// finite poses, `0 <= z <= MAX_HEIGHT`, a positive height, and outlines (3 to [`MAX_VERTICES`]
/// finite vertices each) that lie on the table once placed.
///
/// Errors name the field, e.g. `objects[1].outlines[0][3]`.
pub fn validate_placement(table: &Table, placement: &Placement) -> Result<()> {
    let n = placement.objects.len();
    if n == 0 || n > MAX_OBJECTS {
        return Err(Error::input("objects", format!("must have 1 to {MAX_OBJECTS} objects, got {n}")));
    }
    let (hx, hy) = (table.width / 2.0 + TABLE_SLACK, table.depth / 2.0 + TABLE_SLACK);
    for (i, o) in placement.objects.iter().enumerate() {
        let at = |f: &str| format!("objects[{i}].{f}");
        if o.name.trim().is_empty() {
            return Err(Error::input(at("name"), "must not be empty"));
        }
        if placement.objects[..i].iter().any(|p| p.name == o.name) {
            return Err(Error::input(at("name"), format!("duplicate object name {:?}", o.name)));
        }
        if o.kind.trim().is_empty() {
            return Err(Error::input(at("kind"), "must not be empty"));
        }
        for (f, v) in [("pose.x", o.pose.x), ("pose.y", o.pose.y), ("pose.z", o.pose.z), ("pose.yaw", o.pose.yaw)] {
            finite(v, || at(f))?;
        }
        if !(0.0..=MAX_HEIGHT).contains(&o.pose.z) {
            return Err(Error::input(at("pose.z"), format!("must be in [0, {MAX_HEIGHT}] m, got {}", o.pose.z)));
        }
        if !(o.height > 0.0 && o.height <= MAX_HEIGHT) {
            return Err(Error::input(at("height"), format!("must be in (0, {MAX_HEIGHT}] m, got {}", o.height)));
        }
        if o.outlines.is_empty() {
            return Err(Error::input(at("outlines"), "must have at least the outer outline"));
        }
        for (j, outline) in o.outlines.iter().enumerate() {
            if outline.len() < 3 || outline.len() > MAX_VERTICES {
                return Err(Error::input(
                    at(&format!("outlines[{j}]")),
                    format!("must have 3 to {MAX_VERTICES} vertices, got {}", outline.len()),
                ));
            }
            for (k, p) in outline.iter().enumerate() {
                let f = || at(&format!("outlines[{j}][{k}]"));
                finite(p.x, f)?;
                finite(p.y, f)?;
                let q = o.pose.apply(*p);
                if q.x.abs() > hx || q.y.abs() > hy {
                    return Err(Error::input(
                        f(),
                        format!(
                            "lies off the {} x {} m table once placed, at ({:.4}, {:.4}) m",
                            table.width, table.depth, q.x, q.y
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Checks an episode's stage events: stage indices below `stages`, finite non-negative times
/// that never decrease.
pub fn validate_events(stages: usize, events: &[StageEvent]) -> Result<()> {
    let mut last = 0.0;
    for (i, e) in events.iter().enumerate() {
        if e.stage as usize >= stages {
            return Err(Error::input(
                format!("events[{i}].stage"),
                format!("the task has {stages} stages, got stage {}", e.stage),
            ));
        }
        if !(e.time.is_finite() && e.time >= last) {
            return Err(Error::input(
                format!("events[{i}].time"),
                format!("must be finite and not before the previous event ({last} s), got {}", e.time),
            ));
        }
        last = e.time;
    }
    Ok(())
}

/// Checks an outcome against the task: the failed stage exists, the score is within the metric,
/// and success, failed stage and score agree (a success has no failed stage and the full score).
pub fn validate_outcome(info: &TaskInfo, outcome: &TaskOutcome) -> Result<()> {
    let max = info.metric.max_score();
    if !(outcome.score.is_finite() && (0.0..=max).contains(&outcome.score)) {
        return Err(Error::input("outcome.score", format!("must be in [0, {max}], got {}", outcome.score)));
    }
    if matches!(info.metric, Metric::Binary) && outcome.score != 0.0 && outcome.score != 1.0 {
        return Err(Error::input("outcome.score", format!("a binary metric scores 0 or 1, got {}", outcome.score)));
    }
    if let Some(s) = outcome.failed_stage
        && s as usize >= info.stages.len()
    {
        return Err(Error::input(
            "outcome.failed_stage",
            format!("the task has {} stages, got stage {s}", info.stages.len()),
        ));
    }
    if outcome.success {
        if outcome.failed_stage.is_some() {
            return Err(Error::input("outcome.failed_stage", "a success has no failed stage"));
        }
        if outcome.score != max {
            return Err(Error::input(
                "outcome.score",
                format!("a success scores the full {max}, got {}", outcome.score),
            ));
        }
    } else if outcome.score == max {
        return Err(Error::input("outcome.score", format!("a failure cannot score the full {max}")));
    }
    Ok(())
}

/// The default scoring of stage events: stages are passed in order, a stage is *held* at the end
/// if its last event is `Reached`, and the episode's progress is the number of leading stages
/// held. A success holds every stage; otherwise the failed stage is the first one not held.
/// A binary metric scores 1 or 0; partial credit scores the progress, capped at `max`.
///
/// Events are validated first ([`validate_events`]).
pub fn outcome_from_events(info: &TaskInfo, events: &[StageEvent]) -> Result<TaskOutcome> {
    let n = info.stages.len();
    validate_events(n, events)?;
    let mut held = alloc::vec![false; n];
    for e in events {
        held[e.stage as usize] = e.kind == EventKind::Reached;
    }
    let progress = held.iter().take_while(|&&h| h).count();
    let success = progress == n;
    let score = match &info.metric {
        Metric::Binary => f64::from(u8::from(success)),
        Metric::PartialCredit { max, .. } => {
            if success {
                f64::from(*max)
            } else {
                f64::from((progress as u32).min(max.saturating_sub(1)))
            }
        }
    };
    Ok(TaskOutcome { success, failed_stage: (!success).then_some(progress as u32), score })
}

/// The object kinds a robot plugin builds, and what it reads from a placed object of each
/// ([`PlacedObject::kind`]). A real robot builds nothing: the operator sets the objects up from
/// the reset card, and any kind will do. The MuJoCo simulator (`mulligan-mujoco-sim`) builds one
/// nut and its peg per placement, square with square or round with round, and reports the
/// stages `SIM_STAGES` from its physics; it refuses a task with other stages or other kinds.
pub mod kinds {
    /// A square nut: a free body `height` thick, `outlines[0]` the body with a handle along the
    /// nut's `+x`, `outlines[1]` the square hole (sizes read to 1 µm).
    pub const SQUARE_NUT: &str = "square-nut";
    /// A round nut (a ring), read as [`SQUARE_NUT`] is, with a round hole.
    pub const ROUND_NUT: &str = "round-nut";
    /// A fixed square peg, `height` tall, `outlines[0]` its cross-section.
    pub const SQUARE_PEG: &str = "square-peg";
    /// A fixed round peg (a rod), read as [`SQUARE_PEG`] is.
    pub const ROUND_PEG: &str = "round-peg";
    /// The stages the simulator reports, in this order: `grasp` (the nut lifted between both
    /// fingers; lost when dropped) and `insert` (around the peg, low, released; lost when it
    /// leaves the peg). On a Franka the operator reports every stage, whatever its name.
    pub const SIM_STAGES: [&str; 2] = ["grasp", "insert"];
}

/// A task plugin as installed: `PLUGINS/ID/ID.wasm` beside its manifest `plugin.toml`, which
/// names the WIT package the component implements and its sha256 (the host checks both before
/// loading). `mulligan tasks install` and `cargo xtask build-components` write it with
/// [`manifest::to_toml`]; the host reads it.
pub mod manifest {
    use alloc::format;
    use alloc::string::String;

    /// The WIT package new plugins implement (the SDK's), the newest of [`TASK_WITS`].
    pub const TASK_WIT: &str = "mulligan:task@0.2.0";
    /// Every WIT package a host loads, oldest first.
    pub const TASK_WITS: &[&str] = &["mulligan:task@0.1.0", TASK_WIT];
    /// The manifest's file name inside a plugin's folder.
    pub const FILE: &str = "plugin.toml";

    /// The manifest's text: `id`, `version`, `wit`, `component` and `sha256` as TOML basic
    /// strings, after a comment naming the tool that wrote it.
    pub fn to_toml(written_by: &str, id: &str, version: &str, wit: &str, component: &str, sha256: &str) -> String {
        let q = |v: &str| {
            let mut out = String::from("\"");
            for c in v.chars() {
                match c {
                    '"' => out.push_str("\\\""),
                    '\\' => out.push_str("\\\\"),
                    c if c.is_control() => out.push_str(&format!("\\u{:04X}", c as u32)),
                    c => out.push(c),
                }
            }
            out.push('"');
            out
        };
        format!(
            "# Written by {written_by}; the host checks the sha256 before loading.\nid = {}\nversion = {}\nwit = {}\ncomponent = {}\nsha256 = {}\n",
            q(id),
            q(version),
            q(wit),
            q(component),
            q(sha256)
        )
    }
}

/// Common footprints, in the object's own frame.
pub mod shapes {
    use super::Point;
    use alloc::vec::Vec;

    /// An axis-aligned rectangle `length` (along `x`) × `width` (along `y`), centred at
    /// `(cx, cy)`, counter-clockwise.
    pub fn rect_at(cx: f64, cy: f64, length: f64, width: f64) -> Vec<Point> {
        let (a, b) = (length / 2.0, width / 2.0);
        [(-a, -b), (a, -b), (a, b), (-a, b)].iter().map(|&(x, y)| Point { x: cx + x, y: cy + y }).collect()
    }

    /// A rectangle `length` × `width` centred on the origin.
    pub fn rect(length: f64, width: f64) -> Vec<Point> {
        rect_at(0.0, 0.0, length, width)
    }

    /// A circle of `radius` centred at `(cx, cy)`, as a regular polygon of `sides` vertices.
    pub fn circle_at(cx: f64, cy: f64, radius: f64, sides: usize) -> Vec<Point> {
        (0..sides)
            .map(|i| {
                let a = core::f64::consts::TAU * i as f64 / sides as f64;
                Point { x: cx + radius * libm::cos(a), y: cy + radius * libm::sin(a) }
            })
            .collect()
    }
}

/// Whether `id` can name a task (and its plugin): `[A-Za-z0-9_-]+`, at most 64 bytes, so
/// `plugins/ID` is a folder inside the plugins folder (no `..`, no `/`).
pub fn valid_id(id: &str) -> bool {
    !id.is_empty() && id.len() <= 64 && id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::space::Dimension;
    use alloc::string::ToString;
    use alloc::vec;

    fn info(metric: Metric) -> TaskInfo {
        TaskInfo {
            id: "demo".into(),
            name: "DEMO".into(),
            version: "0.1.0".into(),
            description: String::new(),
            space: ResetSpace::new(vec![Dimension::linear("x", "m", -0.1, 0.1)]).unwrap(),
            stages: vec![
                Stage { name: "a".into(), description: String::new() },
                Stage { name: "b".into(), description: String::new() },
            ],
            metric,
            table: Table { width: 0.8, depth: 0.6 },
        }
    }

    fn ev(stage: u32, kind: EventKind, time: f64) -> StageEvent {
        StageEvent { stage, kind, time }
    }

    fn object(x: f64, y: f64, yaw: f64) -> PlacedObject {
        PlacedObject {
            name: "box".into(),
            kind: "box".into(),
            pose: Pose { x, y, z: 0.0, yaw },
            height: 0.05,
            outlines: vec![shapes::rect(0.1, 0.04)],
        }
    }

    #[test]
    fn info_checks_name_the_field() {
        assert!(validate_info(&info(Metric::Binary)).is_ok());
        let mut bad = info(Metric::Binary);
        bad.id = "Demo".into();
        assert_eq!(validate_info(&bad).unwrap_err().field(), "id");
        let mut bad = info(Metric::Binary);
        bad.version = "1.0".into();
        assert_eq!(validate_info(&bad).unwrap_err().field(), "version");
        let mut bad = info(Metric::Binary);
        bad.stages[1].name = "a".into();
        assert_eq!(validate_info(&bad).unwrap_err().field(), "stages[1].name");
        let bad = info(Metric::PartialCredit { unit: "clips".into(), max: 0 });
        assert_eq!(validate_info(&bad).unwrap_err().field(), "metric.max");
        let mut bad = info(Metric::Binary);
        bad.table.depth = f64::NAN;
        assert_eq!(validate_info(&bad).unwrap_err().field(), "table.depth");
    }

    #[test]
    fn placement_must_stay_on_the_table() {
        let table = Table { width: 0.8, depth: 0.6 };
        let ok = Placement { objects: vec![object(0.35, 0.0, 0.0)] };
        assert!(validate_placement(&table, &ok).is_ok());
        // Rotated by 90°, the 0.1 m side points along y: 0.35 + 0.02 < 0.4 still fits.
        let ok = Placement { objects: vec![object(0.37, 0.0, core::f64::consts::FRAC_PI_2)] };
        assert!(validate_placement(&table, &ok).is_ok());
        // Unrotated, the box's far corners reach x = 0.41.
        let off = Placement { objects: vec![object(0.36, 0.0, 0.0)] };
        let e = validate_placement(&table, &off).unwrap_err();
        assert_eq!(e.field(), "objects[0].outlines[0][1]");
        assert!(e.reason().contains("off the 0.8 x 0.6 m table"), "{e}");
        let nan = Placement { objects: vec![object(f64::NAN, 0.0, 0.0)] };
        assert_eq!(validate_placement(&table, &nan).unwrap_err().field(), "objects[0].pose.x");
        let dup = Placement { objects: vec![object(0.0, 0.0, 0.0), object(0.1, 0.1, 0.0)] };
        assert_eq!(validate_placement(&table, &dup).unwrap_err().field(), "objects[1].name");
        let mut flat = object(0.0, 0.0, 0.0);
        flat.outlines[0].truncate(2);
        let e = validate_placement(&table, &Placement { objects: vec![flat] }).unwrap_err();
        assert_eq!(e.field(), "objects[0].outlines[0]");
        assert_eq!(validate_placement(&table, &Placement { objects: vec![] }).unwrap_err().field(), "objects");
    }

    #[test]
    fn default_outcome_follows_stages_in_order() {
        let binary = info(Metric::Binary);
        let out = outcome_from_events(&binary, &[]).unwrap();
        assert_eq!(out, TaskOutcome { success: false, failed_stage: Some(0), score: 0.0 });
        let out = outcome_from_events(&binary, &[ev(0, EventKind::Reached, 1.0)]).unwrap();
        assert_eq!(out.failed_stage, Some(1));
        // Grasped, dropped: failed at the grasp again.
        let dropped = [ev(0, EventKind::Reached, 1.0), ev(0, EventKind::Lost, 2.0)];
        assert_eq!(outcome_from_events(&binary, &dropped).unwrap().failed_stage, Some(0));
        let done = [ev(0, EventKind::Reached, 1.0), ev(1, EventKind::Reached, 3.0)];
        let out = outcome_from_events(&binary, &done).unwrap();
        assert_eq!(out, TaskOutcome { success: true, failed_stage: None, score: 1.0 });
        validate_outcome(&binary, &out).unwrap();
        // Stage 1 without stage 0 is no progress.
        let skipped = [ev(1, EventKind::Reached, 1.0)];
        assert_eq!(outcome_from_events(&binary, &skipped).unwrap().failed_stage, Some(0));
        let partial = info(Metric::PartialCredit { unit: "clips".into(), max: 2 });
        let one = outcome_from_events(&partial, &[ev(0, EventKind::Reached, 1.0)]).unwrap();
        assert_eq!(one, TaskOutcome { success: false, failed_stage: Some(1), score: 1.0 });
        validate_outcome(&partial, &one).unwrap();
        let two = outcome_from_events(&partial, &done).unwrap();
        assert_eq!(two.score, 2.0);
    }

    #[test]
    fn events_and_outcomes_are_checked() {
        let binary = info(Metric::Binary);
        let e = outcome_from_events(&binary, &[ev(2, EventKind::Reached, 0.0)]).unwrap_err();
        assert_eq!(e.field(), "events[0].stage");
        let e = outcome_from_events(&binary, &[ev(0, EventKind::Reached, 2.0), ev(1, EventKind::Reached, 1.0)])
            .unwrap_err();
        assert_eq!(e.field(), "events[1].time");
        let bad = TaskOutcome { success: true, failed_stage: Some(0), score: 1.0 };
        assert_eq!(validate_outcome(&binary, &bad).unwrap_err().field(), "outcome.failed_stage");
        let bad = TaskOutcome { success: false, failed_stage: Some(5), score: 0.0 };
        assert_eq!(validate_outcome(&binary, &bad).unwrap_err().field(), "outcome.failed_stage");
        let bad = TaskOutcome { success: false, failed_stage: None, score: 0.5 };
        assert_eq!(validate_outcome(&binary, &bad).unwrap_err().field(), "outcome.score");
        let bad = TaskOutcome { success: false, failed_stage: None, score: f64::NAN };
        assert!(validate_outcome(&binary, &bad).unwrap_err().to_string().contains("outcome.score"));
    }
}
