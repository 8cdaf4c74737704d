//! The MuJoCo scenes, generated as MJCF from a task plugin's placement: a table, the task's
//! objects (chosen by their `kind`, posed from the placement) and a floating parallel-jaw
//! gripper.
//!
//! **Frame.** The MuJoCo world frame is the task model's table frame: origin at the centre of the
//! table top, `x` away from the robot base, `y` left, `z` up (robosuite's world frame shifted
//! down by the table top's 0.82 m).
//!
//! **Gripper.** A floating hand (free joint, gravity compensated) welded to a mocap body: the
//! action moves the mocap target and the weld's soft constraint drags the hand along, so contacts
//! push back on it as they would on a compliant arm; two fingers on slide joints driven by
//! position actuators close along the hand's local `y`. Choosing a floating gripper over a
//! simulated Panda keeps the scene independent of arm kinematics and IK, which the tasks' stage
//! logic does not need (issue #6 allows it).
//!
//! **Geometry** comes from the placement, read to 1 µm ([`NutShape::from_object`],
//! [`PegShape::from_object`]); the simulator keeps no object sizes of its own:
//! - a nut (`square-nut`, `round-nut`): `height` is its thickness; `outlines[0]` is the body with
//!   the handle along its local `+x` (the body's half size is how far the outline reaches along
//!   `-x`, the handle ends where it reaches along `+x`, its width is that end edge's); the hole
//!   is `outlines[1]` (its half size is how far it reaches along `+x`). A square nut is four
//!   walls round the hole, a round one a ring of 16 boxes.
//! - a peg (`square-peg`, `round-peg`): fixed, `height` tall, its half size how far
//!   `outlines[0]` reaches along `+x` (a box or a cylinder).
//!
//! For the built-in tasks that gives robosuite's square nut (`shared/reference/square-task.md`:
//! outer 87.5 mm, 20 mm thick, walls 21 mm round a 45.5 mm hole, a 31.75 mm handle reaching
//! 79.25 mm) on a 32 mm peg 130 mm tall (6.75 mm clearance a side), and THREAD NUT's ring
//! (Ø 70 mm, hole Ø 36 mm) on a Ø 28 mm rod.

use core::f64::consts::PI;
use core::fmt::Write;

use mulligan_core::task::{PlacedObject, Placement, Point, Pose, kinds};
use mulligan_robot::RobotError;

/// Physics time step (s): 500 Hz.
pub const TIMESTEP: f64 = 0.002;
/// Physics steps per control step: 25 × 2 ms = 50 ms, a 20 Hz control rate (robosuite's default).
pub const SUBSTEPS: usize = 25;
/// Half the table's side (m): robosuite's 0.8 × 0.8 m table.
pub const TABLE_HALF: f64 = 0.4;
/// Largest opening of one finger from the hand's centre line (m): 80 mm between the pads.
pub const FINGER_TRAVEL: f64 = 0.04;
/// Where the hand starts, in the table frame (m), above the base side of the table.
pub const HAND_START: [f64; 3] = [-0.10, 0.0, 0.20];
/// The pads' lowest point below the grip site (m).
pub const PAD_BELOW_SITE: f64 = 0.008;

/// What holds the gripper.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Arm {
    /// A floating hand dragged by a mocap target (no arm): fast, nearly translation-invariant.
    #[default]
    Floating,
    /// The Franka Emika Panda with its hand on robosuite's mount, under robosuite's `OSC_POSE`
    /// ([`crate::panda`]; needs robosuite 1.5.2's model files).
    Panda,
}

impl Arm {
    /// The arm a config names: `"floating"` or `"panda"`.
    pub fn parse(name: &str) -> Result<Self, RobotError> {
        match name {
            "floating" => Ok(Arm::Floating),
            "panda" => Ok(Arm::Panda),
            other => Err(RobotError::Backend(format!("arm {other:?}: expected \"floating\" or \"panda\""))),
        }
    }

    /// Its name in configs.
    pub fn name(self) -> &'static str {
        match self {
            Arm::Floating => "floating",
            Arm::Panda => "panda",
        }
    }
}

/// Which task family a scene belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SceneKind {
    /// SQUARE-NARROW and SQUARE-BROAD: `square-nut` onto `square-peg`.
    Square,
    /// THREAD NUT: `round-nut` onto `round-peg`.
    ThreadNut,
}

/// The nut's shape, as the scene, the expert and the stage checks need it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NutShape {
    /// Where the handle starts (the body's half size: the wall's outer face or the rim) along
    /// local `+x` (m).
    pub handle_start: f64,
    /// Where the handle ends along local `+x` (m).
    pub handle_end: f64,
    /// Half the handle's width (m).
    pub handle_half_width: f64,
    /// Half of the hole's size (m): half side (square) or radius (round).
    pub hole_half: f64,
    /// Thickness (m).
    pub thickness: f64,
    /// The symmetry of the hole about `z` (rad): π/2 for the square nut, 0 for a round one.
    pub yaw_period: f64,
}

/// The peg's shape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PegShape {
    /// Half its side (square) or its radius (round) (m).
    pub half: f64,
    /// Its height above the table (m).
    pub height: f64,
}

/// `x` to the nearest micrometre: outlines computed with trigonometry land within an ulp or
/// two of the sizes they were drawn from, and this gives those sizes back exactly.
fn micrometres(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

fn extent(outline: &[Point], f: impl Fn(&Point) -> f64) -> f64 {
    outline.iter().map(f).fold(f64::NEG_INFINITY, f64::max)
}

fn bad_shape(o: &PlacedObject, what: &str) -> RobotError {
    RobotError::InvalidPlacement(format!("object {:?} ({}): {what}", o.name, o.kind))
}

impl NutShape {
    /// The shape of a placed nut (see the module's docs for what is read from where); `round`
    /// for a round hole.
    pub fn from_object(o: &PlacedObject, round: bool) -> Result<Self, RobotError> {
        let [outer, hole, ..] = o.outlines.as_slice() else {
            return Err(bad_shape(o, "a nut needs two outlines, the body with its handle and the hole"));
        };
        let handle_end = micrometres(extent(outer, |p| p.x));
        let handle_start = micrometres(extent(outer, |p| -p.x));
        let end_edge = extent(outer, |p| if p.x >= handle_end - 1e-6 { p.y.abs() } else { f64::NEG_INFINITY });
        let shape = NutShape {
            handle_start,
            handle_end,
            handle_half_width: micrometres(end_edge),
            hole_half: micrometres(extent(hole, |p| p.x)),
            thickness: micrometres(o.height),
            yaw_period: if round { 0.0 } else { PI / 2.0 },
        };
        let NutShape { handle_start: body, handle_end: end, handle_half_width: hw, hole_half: hole, thickness, .. } =
            shape;
        if !(0.0 < hole && hole < body && body < end) {
            return Err(bad_shape(o, "the hole, the body and the handle's end must grow along +x from the centre"));
        }
        if !(0.0 < hw && hw < body && 2.0 * hw < 2.0 * FINGER_TRAVEL) {
            return Err(bad_shape(o, "the handle must be narrower than the body and the open gripper (80 mm)"));
        }
        if !(0.0 < thickness && thickness < 0.1) {
            return Err(bad_shape(o, "a nut's height (its thickness) must be between 0 and 0.1 m"));
        }
        Ok(shape)
    }
}

impl PegShape {
    /// The shape of a placed peg.
    pub fn from_object(o: &PlacedObject) -> Result<Self, RobotError> {
        let outline = o.outlines.first().ok_or_else(|| bad_shape(o, "a peg needs its cross-section"))?;
        let shape = PegShape { half: micrometres(extent(outline, |p| p.x)), height: micrometres(o.height) };
        if !(0.0 < shape.half && shape.half < 0.1 && 0.0 < shape.height && shape.height < 0.3) {
            return Err(bad_shape(o, "a peg must be less than 0.2 m across and 0.3 m tall"));
        }
        Ok(shape)
    }
}

/// A scene: the task family, the poses of its two objects and their shapes.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneSpec {
    /// The task family.
    pub kind: SceneKind,
    /// The nut's pose (centre, resting on the table at `z = 0`).
    pub nut: Pose,
    /// The peg's (or rod's) pose (its axis; `z` is ignored: it stands on the table).
    pub peg: Pose,
    /// The nut's shape.
    pub nut_shape: NutShape,
    /// The peg's shape.
    pub peg_shape: PegShape,
    /// Names of the nut and the peg in the placement, in the placement's order, for the
    /// observation layout.
    pub names: Vec<(String, ObjectRole)>,
    /// What holds the gripper.
    pub arm: Arm,
}

/// What an object of the placement is in the scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectRole {
    /// The nut (free body).
    Nut,
    /// The peg or rod (fixed).
    Peg,
}

impl SceneSpec {
    /// The scene for a placement: one nut (`square-nut` or `round-nut`) and its matching peg
    /// (`square-peg` or `round-peg`), by kind.
    pub fn from_placement(placement: &Placement) -> Result<Self, RobotError> {
        let bad = |m: String| RobotError::InvalidPlacement(m);
        let mut nut = None;
        let mut peg = None;
        let mut names = Vec::new();
        for o in &placement.objects {
            let p = o.pose;
            if ![p.x, p.y, p.z, p.yaw].iter().all(|v| v.is_finite()) {
                return Err(bad(format!("object {:?} has a non-finite pose", o.name)));
            }
            if p.x.abs() > TABLE_HALF || p.y.abs() > TABLE_HALF {
                return Err(bad(format!("object {:?} at ({}, {}) is off the table", o.name, p.x, p.y)));
            }
            let (slot, kind, role) = match o.kind.as_str() {
                kinds::SQUARE_NUT => (&mut nut, SceneKind::Square, ObjectRole::Nut),
                kinds::ROUND_NUT => (&mut nut, SceneKind::ThreadNut, ObjectRole::Nut),
                kinds::SQUARE_PEG => (&mut peg, SceneKind::Square, ObjectRole::Peg),
                kinds::ROUND_PEG => (&mut peg, SceneKind::ThreadNut, ObjectRole::Peg),
                other => {
                    return Err(bad(format!(
                        "object {:?} has kind {other:?}, which this simulator does not build",
                        o.name
                    )));
                }
            };
            if slot.is_some() {
                return Err(bad(format!("a second {} ({:?})", o.kind, o.name)));
            }
            *slot = Some((kind, p, o));
            names.push((o.name.clone(), role));
        }
        let (Some((nk, nut, nut_object)), Some((pk, peg, peg_object))) = (nut, peg) else {
            return Err(
                bad("a scene needs a nut and a peg (square-nut + square-peg, or round-nut + round-peg)".into()),
            );
        };
        if nk != pk {
            return Err(bad("the nut and the peg are of different tasks".into()));
        }
        let nut_shape = NutShape::from_object(nut_object, nk == SceneKind::ThreadNut)?;
        let peg_shape = PegShape::from_object(peg_object)?;
        if peg_shape.half >= nut_shape.hole_half {
            return Err(bad_shape(peg_object, "the peg is too wide for the nut's hole"));
        }
        Ok(SceneSpec { kind: nk, nut, peg, nut_shape, peg_shape, names, arm: Arm::Floating })
    }

    /// The same scene with `arm` holding the gripper.
    pub fn with_arm(mut self, arm: Arm) -> Self {
        self.arm = arm;
        self
    }

    /// The scene as MJCF: complete for the floating gripper; for the Panda, the world options
    /// as robosuite sets them (its default Euler integrator, `impratio` 20, air density and
    /// viscosity), a floor, and the empty frames [`crate::panda::compose`] attaches the robot
    /// and its mount into.
    pub fn mjcf(&self) -> String {
        let mut s = String::with_capacity(8192);
        let n = self.nut;
        let (px, py) = (self.peg.x, self.peg.y);
        let [hx, hy, hz] = HAND_START;
        let (cy, sy) = ((n.yaw / 2.0).cos(), (n.yaw / 2.0).sin());
        let _ = write!(
            s,
            r#"<mujoco model="mulligan-{model}">
  <compiler angle="radian" autolimits="true"/>
  {option}
  <size memory="{memory}"/>
  <visual>
    <global offwidth="512" offheight="512"/>
    <quality shadowsize="0" offsamples="0"/>
  </visual>
  <default>
    <geom friction="1 0.005 0.0001" solref="0.005 1" solimp="0.95 0.99 0.001" rgba="0.55 0.57 0.6 1"/>
  </default>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.7 0.7 0.7"/>
    <camera name="agentview" pos="0.62 0 0.48" xyaxes="0 1 0 -0.62 0 0.78" fovy="45"/>
    <geom name="table" type="box" pos="0 0 -0.025" size="{TABLE_HALF} {TABLE_HALF} 0.025" rgba="0.72 0.62 0.48 1"/>
"#,
            model = match self.kind {
                SceneKind::Square => "square",
                SceneKind::ThreadNut => "thread-nut",
            },
            option = match self.arm {
                Arm::Floating => format!(
                    r#"<option timestep="{TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="10"/>"#
                ),
                Arm::Panda => format!(
                    r#"<option timestep="{TIMESTEP}" cone="elliptic" impratio="20" density="1.2" viscosity="0.00002"/>"#
                ),
            },
            memory = match self.arm {
                Arm::Floating => "8M",
                Arm::Panda => "32M",
            },
        );
        let (hp, ph) = (self.peg_shape.height / 2.0, self.peg_shape.half);
        match self.kind {
            SceneKind::Square => {
                let _ = writeln!(
                    s,
                    r#"    <geom name="peg" type="box" pos="{px} {py} {hp}" size="{ph} {ph} {hp}" rgba="0.35 0.35 0.4 1"/>"#
                );
            }
            SceneKind::ThreadNut => {
                let _ = writeln!(
                    s,
                    r#"    <geom name="peg" type="cylinder" pos="{px} {py} {hp}" size="{ph} {hp}" rgba="0.35 0.35 0.4 1"/>"#
                );
            }
        }
        let shape = self.nut_shape;
        let t = shape.thickness / 2.0;
        let _ = writeln!(s, r#"    <body name="nut" pos="{} {} {t}" quat="{cy} 0 0 {sy}">"#, n.x, n.y);
        let _ = writeln!(s, r#"      <freejoint name="nut"/>"#);
        match self.kind {
            SceneKind::Square => {
                // Four walls round the hole, centred half-way between the hole and the outside.
                let (body, hole) = (shape.handle_start, shape.hole_half);
                let (c, w) = (micrometres((body + hole) / 2.0), micrometres((body - hole) / 2.0));
                let box_geom = |s: &mut String, x: &str, y: &str, size: [f64; 2]| {
                    let [a, b] = size;
                    let _ = writeln!(
                        s,
                        r#"      <geom type="box" pos="{x} {y} 0" size="{a} {b} {t}" density="1000" rgba="0.85 0.6 0.15 1"/>"#
                    );
                };
                box_geom(&mut s, "0", &format!("{c}"), [body, w]);
                box_geom(&mut s, "0", &format!("-{c}"), [body, w]);
                box_geom(&mut s, &format!("{c}"), "0", [w, hole]);
                box_geom(&mut s, &format!("-{c}"), "0", [w, hole]);
            }
            SceneKind::ThreadNut => {
                // 16 boxes around the ring; each box's tangential half-length covers its sector
                // at the outer radius.
                let (r_in, r_out, k) = (shape.hole_half, shape.handle_start, 16);
                let (rc, hr) = ((r_in + r_out) / 2.0, (r_out - r_in) / 2.0);
                let half_tan = r_out * (PI / k as f64).tan();
                for i in 0..k {
                    let a = 2.0 * PI * i as f64 / k as f64;
                    let (qc, qs) = ((a / 2.0).cos(), (a / 2.0).sin());
                    let _ = writeln!(
                        s,
                        r#"      <geom type="box" pos="{} {} 0" quat="{qc} 0 0 {qs}" size="{hr} {half_tan} {t}" density="1000" rgba="0.85 0.6 0.15 1"/>"#,
                        rc * a.cos(),
                        rc * a.sin()
                    );
                }
            }
        }
        let (h0, h1) = (shape.handle_start, shape.handle_end);
        let _ = writeln!(
            s,
            r#"      <geom name="handle" type="box" pos="{} 0 0" size="{} {} {t}" density="1000" rgba="0.9 0.45 0.1 1"/>"#,
            (h0 + h1) / 2.0,
            (h1 - h0) / 2.0,
            shape.handle_half_width
        );
        let _ = writeln!(s, "    </body>");
        if self.arm == Arm::Panda {
            let [bx, by, bz] = crate::panda::BASE;
            let _ = write!(
                s,
                r#"    <geom name="floor" type="plane" pos="0 0 -{table_top}" size="3 3 0.1" rgba="0.3 0.3 0.32 1"/>
    <frame name="{robot}" pos="{bx} {by} {bz}"/>
    <frame name="{mount}" pos="{bx} {by} {mz}"/>
  </worldbody>
</mujoco>
"#,
                table_top = crate::panda::TABLE_TOP,
                robot = crate::panda::names::ROBOT_FRAME,
                mount = crate::panda::names::MOUNT_FRAME,
                mz = bz + crate::panda::MOUNT_ABOVE_BASE,
            );
            return s;
        }
        // The gripper: mocap target, hand welded to it, two fingers.
        let pad_c = 0.03 - PAD_BELOW_SITE;
        let _ = write!(
            s,
            r#"    <body name="target" mocap="true" pos="{hx} {hy} {hz}"/>
    <body name="hand" pos="{hx} {hy} {hz}" gravcomp="1">
      <freejoint name="hand"/>
      <site name="grip" pos="0 0 0" size="0.004"/>
      <camera name="eye_in_hand" pos="0.035 0 {palm}" xyaxes="0 1 0 -0.94 0 0.34" fovy="75"/>
      <geom name="palm" type="box" pos="0 0 {palm}" size="0.02 0.055 0.01" mass="0.5"/>
      <body name="finger_l" gravcomp="1">
        <joint name="finger_l" type="slide" axis="0 1 0" range="0 {FINGER_TRAVEL}" damping="8" armature="0.01"/>
        <geom name="pad_l" type="box" pos="0 0.005 {pad_c}" size="0.008 0.005 0.03" mass="0.05" friction="1.5 0.02 0.001" condim="4"/>
      </body>
      <body name="finger_r" gravcomp="1">
        <joint name="finger_r" type="slide" axis="0 -1 0" range="0 {FINGER_TRAVEL}" damping="8" armature="0.01"/>
        <geom name="pad_r" type="box" pos="0 -0.005 {pad_c}" size="0.008 0.005 0.03" mass="0.05" friction="1.5 0.02 0.001" condim="4"/>
      </body>
    </body>
  </worldbody>
  <equality>
    <weld body1="target" body2="hand" solref="0.01 1" solimp="0.95 0.99 0.001"/>
  </equality>
  <contact>
    <exclude body1="finger_l" body2="finger_r"/>
  </contact>
  <actuator>
    <position name="finger_l" joint="finger_l" kp="1000" ctrlrange="0 {FINGER_TRAVEL}" forcerange="-30 30"/>
    <position name="finger_r" joint="finger_r" kp="1000" ctrlrange="0 {FINGER_TRAVEL}" forcerange="-30 30"/>
  </actuator>
</mujoco>
"#,
            palm = pad_c + 0.03 + 0.01,
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mulligan_core::task::PlacedObject;

    fn obj(name: &str, kind: &str, x: f64, y: f64) -> PlacedObject {
        let rect = mulligan_core::task::shapes::rect;
        let (height, outlines) = if kind.ends_with("nut") {
            (
                0.02,
                vec![
                    vec![Point { x: 0.08, y: -0.01 }, Point { x: 0.08, y: 0.01 }, Point { x: -0.04, y: 0.0 }],
                    rect(0.04, 0.04),
                ],
            )
        } else {
            (0.13, vec![rect(0.03, 0.03)])
        };
        PlacedObject { name: name.into(), kind: kind.into(), pose: Pose { x, y, z: 0.0, yaw: 0.3 }, height, outlines }
    }

    #[test]
    fn placements_map_to_scenes_by_kind_and_bad_ones_are_refused() {
        let p = Placement { objects: vec![obj("peg", "square-peg", 0.23, 0.1), obj("nut", "square-nut", -0.11, 0.15)] };
        let s = SceneSpec::from_placement(&p).expect("scene");
        assert_eq!(s.kind, SceneKind::Square);
        assert_eq!((s.peg.x, s.nut.y), (0.23, 0.15));
        assert_eq!(s.names[0], ("peg".to_string(), ObjectRole::Peg));
        assert!(s.mjcf().contains(r#"<geom name="peg" type="box" pos="0.23 0.1 0.065""#));
        let mixed = Placement { objects: vec![obj("peg", "round-peg", 0.2, 0.1), obj("nut", "square-nut", -0.1, 0.1)] };
        assert!(SceneSpec::from_placement(&mixed).is_err());
        let unknown = Placement { objects: vec![obj("peg", "square-peg", 0.2, 0.1), obj("x", "marker", 0.0, 0.0)] };
        assert!(matches!(SceneSpec::from_placement(&unknown), Err(RobotError::InvalidPlacement(_))));
        let off = Placement { objects: vec![obj("peg", "square-peg", 0.2, 0.1), obj("nut", "square-nut", 0.9, 0.0)] };
        assert!(SceneSpec::from_placement(&off).is_err());
        let lonely = Placement { objects: vec![obj("nut", "round-nut", 0.0, 0.0)] };
        assert!(SceneSpec::from_placement(&lonely).is_err());
    }
}
