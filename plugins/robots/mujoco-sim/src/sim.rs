//! One MuJoCo model and its data for a scene: applying an action (the floating hand's mocap
//! target moved, or the Panda's `OSC_POSE` goal set; fingers commanded; [`SUBSTEPS`] physics
//! steps), reading the state, and the physics-based stage checks
//! (grasped = lifted between both fingers; inserted = nut around the peg, low, released).

use mujoco_rs::wrappers::mj_data::MjData;
use mujoco_rs::wrappers::mj_model::MjModel;
use mujoco_rs::wrappers::mj_model::MjtObjBase as mjtObj;

use mulligan_robot::{Action, RobotError};
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

use crate::panda::{Osc, Parts};
use crate::scene::{Arm, FINGER_TRAVEL, HAND_START, NutShape, SUBSTEPS, SceneSpec, TABLE_HALF};

/// How far the mocap target may lead the hand (m): a blocked hand does not wind the target up.
pub const MAX_LEAD: f64 = 0.03;
/// Largest translation of one control step (m): 0.5 m/s at 20 Hz.
pub const STEP_POS: f64 = 0.025;
/// Largest rotation of one control step (rad).
pub const STEP_ROT: f64 = 0.25;
/// The mocap target stays in this box: |x|, |y| ≤ [`TABLE_HALF`], `z` in [`TARGET_Z`].
pub const TARGET_Z: (f64, f64) = (0.004, 0.40);
/// Lift above the resting height that counts as lifted (m).
pub const LIFT: f64 = 0.01;
/// The nut is on the peg when its centre is this close to the peg's axis (m); robosuite's 3 cm.
pub const ON_PEG_XY: f64 = 0.03;
/// Inserted: the nut's centre below this height (m); robosuite's table + 5 cm.
pub const INSERTED_Z: f64 = 0.05;

/// The task features appended to the observation ([`Sim::features_into`]): the nominal grasp
/// point on the handle minus the grip site (`grasp.dx/dy/dz`, m), the yaw the hand must turn to
/// lie across the handle (`grasp.dyaw`, rad, folded into (−π/2, π/2]), the peg's axis minus the
/// nut's centre (`peg.dx/dy`, m) and the nut's yaw off the hole's alignment with the peg
/// (`peg.dyaw`, rad, folded by the hole's symmetry; 0 for a round hole).
pub const FEATURES: [&str; 7] = ["grasp.dx", "grasp.dy", "grasp.dz", "grasp.dyaw", "peg.dx", "peg.dy", "peg.dyaw"];

/// Where along the handle the features' grasp point is (fraction from its start to its end):
/// the middle of the expert's range.
pub const GRASP_ALONG: f64 = 0.4;

/// A snapshot of what the expert, the operator and the stage checks read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldState {
    /// The nut's shape.
    pub nut: NutShape,
    /// The peg's height above the table (m).
    pub peg_height: f64,
    /// Grip site position (m).
    pub ee_pos: [f64; 3],
    /// Grip site yaw (rad): the direction across the fingers' closing line, from above.
    pub ee_yaw: f64,
    /// The direction the fingers point (unit, world frame; straight down is `(0, 0, −1)`).
    pub ee_down: [f64; 3],
    /// The Panda's last wrist joint (rad; 0 for the floating hand): how far the hand can still
    /// turn.
    pub wrist: f64,
    /// Distance between the pads (m).
    pub width: f64,
    /// Nut centre (m).
    pub nut_pos: [f64; 3],
    /// Nut yaw: direction of its handle (local `+x`) seen from above (rad).
    pub nut_yaw: f64,
    /// The direction of the nut's handle (its local `+x`, unit, world frame).
    pub nut_handle: [f64; 3],
    /// The nut's up (its local `+z`, unit, world frame; `(0, 0, 1)` when it lies flat).
    pub nut_up: [f64; 3],
    /// Peg axis (m).
    pub peg_xy: [f64; 2],
    /// Both pads touch the nut.
    pub pinched: bool,
    /// The last gripper command.
    pub gripper: f64,
}

impl WorldState {
    /// Lifted between the fingers: the grasp stage's physics condition.
    pub fn grasped(&self) -> bool {
        self.pinched && self.nut_pos[2] > self.nut.thickness / 2.0 + LIFT
    }

    /// The nut's centre is within [`ON_PEG_XY`] of the peg axis and below the peg's top, so it
    /// is around the peg (it cannot be that close and that low anywhere else).
    pub fn on_peg(&self) -> bool {
        let d = (self.nut_pos[0] - self.peg_xy[0]).hypot(self.nut_pos[1] - self.peg_xy[1]);
        d < ON_PEG_XY && self.nut_pos[2] < self.peg_height
    }

    /// Inserted: around the peg, below [`INSERTED_Z`], and released.
    pub fn inserted(&self) -> bool {
        self.on_peg() && self.nut_pos[2] < INSERTED_Z && !self.pinched
    }
}

/// A scene's model and data.
pub struct Sim {
    data: MjData<Box<MjModel>>,
    nut: NutShape,
    peg_height: f64,
    nut_body: usize,
    grip_site: usize,
    nut_qpos: usize,
    peg_xy: [f64; 2],
    gripper: f64,
    drive: Drive,
}

/// What moves the gripper, with its parts' indices and its state.
enum Drive {
    /// The floating hand: its body, its pads, its finger joints and the mocap target.
    Floating {
        hand_body: usize,
        pads: [usize; 2],
        finger_qpos: [usize; 2],
        target_pos: [f64; 3],
        target_quat: [f64; 4],
    },
    /// The Panda under `OSC_POSE` (boxed: the controller's state is large).
    Panda(Box<PandaDrive>),
}

struct PandaDrive {
    parts: Parts,
    osc: Osc,
    /// The dense mass matrix's buffer (nv²).
    full_m: Vec<f64>,
}

fn id(model: &MjModel, kind: mjtObj, name: &str) -> Result<usize, RobotError> {
    model.name_to_id(kind, name).ok_or_else(|| RobotError::Backend(format!("the scene has no {kind:?} named {name:?}")))
}

impl Sim {
    /// Compiles the scene and puts it in its initial state.
    pub fn new(spec: &SceneSpec) -> Result<Self, RobotError> {
        let model = match spec.arm {
            Arm::Floating => {
                MjModel::from_xml_string(&spec.mjcf()).map_err(|e| RobotError::Backend(format!("MJCF: {e}")))?
            }
            Arm::Panda => crate::panda::compose(&spec.mjcf(), &crate::panda::assets_dir()?)?,
        };
        let nut_body = id(&model, mjtObj::mjOBJ_BODY, "nut")?;
        let qadr = |name: &str| -> Result<usize, RobotError> {
            let j = id(&model, mjtObj::mjOBJ_JOINT, name)?;
            Ok(model.jnt_qposadr()[j] as usize)
        };
        let nut_qpos = qadr("nut")?;
        let (drive, grip_site) = match spec.arm {
            Arm::Floating => (
                Drive::Floating {
                    hand_body: id(&model, mjtObj::mjOBJ_BODY, "hand")?,
                    pads: [id(&model, mjtObj::mjOBJ_GEOM, "pad_l")?, id(&model, mjtObj::mjOBJ_GEOM, "pad_r")?],
                    finger_qpos: [qadr("finger_l")?, qadr("finger_r")?],
                    target_pos: HAND_START,
                    target_quat: [1.0, 0.0, 0.0, 0.0],
                },
                id(&model, mjtObj::mjOBJ_SITE, "grip")?,
            ),
            Arm::Panda => {
                let parts = Parts::find(&model)?;
                let nv = model.ffi().nv as usize;
                let grip = parts.grip_site;
                // `reset` below sets the controller up at the start pose.
                (Drive::Panda(Box::new(PandaDrive { parts, osc: Osc::idle(), full_m: vec![0.0; nv * nv] })), grip)
            }
        };
        let data = MjData::new(Box::new(model));
        let mut sim = Sim {
            data,
            nut: spec.nut_shape,
            peg_height: spec.peg_shape.height,
            nut_body,
            grip_site,
            nut_qpos,
            peg_xy: [spec.peg.x, spec.peg.y],
            gripper: -1.0,
            drive,
        };
        sim.reset();
        Ok(sim)
    }

    /// Back to the initial state: the model's reference pose (objects as placed), the hand at
    /// [`HAND_START`] (floating) or the Panda at robosuite's `init_qpos`, fingers open, zero
    /// velocities, fresh solver warm-start.
    pub fn reset(&mut self) {
        self.data.reset();
        self.gripper = -1.0;
        match &mut self.drive {
            Drive::Floating { finger_qpos, target_pos, target_quat, .. } => {
                *target_pos = HAND_START;
                *target_quat = [1.0, 0.0, 0.0, 0.0];
                for q in *finger_qpos {
                    self.data.qpos_mut()[q] = FINGER_TRAVEL;
                }
            }
            Drive::Panda(p) => {
                let qpos = self.data.qpos_mut();
                for (i, &a) in p.parts.qpos.iter().enumerate() {
                    qpos[a] = crate::panda::INIT_QPOS[i];
                }
                for (i, &a) in p.parts.finger_qpos.iter().enumerate() {
                    qpos[a] = crate::panda::FINGER_OPEN[i];
                }
            }
        }
        self.write_controls();
        self.data.forward();
        if let Drive::Panda(p) = &mut self.drive {
            p.osc = Osc::new(&self.data, &p.parts);
        }
    }

    /// The underlying data (for benchmarks and checks).
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// The underlying data, for the cameras' renderers (which update their scene from it).
    pub(crate) fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }

    /// One raw physics step, nothing else (the benchmark's baseline); the Panda's motors hold
    /// it against gravity with its bias forces (or it would fall onto the table and the step
    /// would time its contacts), and no controller runs.
    pub fn raw_step(&mut self) {
        match &self.drive {
            Drive::Floating { .. } => self.data.step(),
            Drive::Panda(p) => {
                self.data.step1();
                for (i, &a) in p.parts.motors.iter().enumerate() {
                    let bias = self.data.qfrc_bias()[p.parts.dofs[i]];
                    self.data.ctrl_mut()[a] = bias;
                }
                self.data.step2();
            }
        }
    }

    /// The fingers' targets: like the Franka Hand (grasp or open, no width in between), a
    /// command above 0 closes the fingers with their full force, anything else opens them.
    fn write_controls(&mut self) {
        let close = self.gripper > 0.0;
        match &self.drive {
            Drive::Floating { target_pos, target_quat, .. } => {
                self.data.mocap_pos_mut()[0] = *target_pos;
                self.data.mocap_quat_mut()[0] = *target_quat;
                let f = if close { 0.0 } else { FINGER_TRAVEL };
                let ctrl = self.data.ctrl_mut();
                ctrl[0] = f;
                ctrl[1] = f;
            }
            Drive::Panda(p) => {
                let ctrl = self.data.ctrl_mut();
                for (i, &a) in p.parts.finger_actuators.iter().enumerate() {
                    ctrl[a] = if close { 0.0 } else { crate::panda::FINGER_OPEN[i] };
                }
            }
        }
    }

    /// Applies one (checked) action and steps the physics [`SUBSTEPS`] times. Floating: the
    /// mocap target moves by the clamped delta, linearly over the substeps. Panda: robosuite's
    /// `OSC_POSE` goal from the achieved pose plus the delta (each component clipped to
    /// [`crate::panda::MAX_DELTA_POS`] / [`crate::panda::MAX_DELTA_ROT`]), the torques
    /// recomputed at every substep.
    pub fn apply(&mut self, action: &Action) -> Result<(), RobotError> {
        action.validate()?;
        self.gripper = action.gripper;
        self.write_controls();
        match &mut self.drive {
            Drive::Floating { target_pos, target_quat, .. } => {
                let ee = self.data.site_xpos()[self.grip_site];
                let mut pos = *target_pos;
                for (i, p) in pos.iter_mut().enumerate() {
                    let d = action.delta_pos[i].clamp(-STEP_POS, STEP_POS);
                    *p = (*p + d).clamp(ee[i] - MAX_LEAD, ee[i] + MAX_LEAD);
                }
                pos[0] = pos[0].clamp(-TABLE_HALF, TABLE_HALF);
                pos[1] = pos[1].clamp(-TABLE_HALF, TABLE_HALF);
                pos[2] = pos[2].clamp(TARGET_Z.0, TARGET_Z.1);
                let r = action.delta_rot.map(|v| v.clamp(-STEP_ROT, STEP_ROT));
                let quat = normalize(quat_mul(axis_angle(r), *target_quat));
                let (p0, q0) = (*target_pos, *target_quat);
                for k in 1..=SUBSTEPS {
                    let a = k as f64 / SUBSTEPS as f64;
                    let p = [0, 1, 2].map(|i| p0[i] + a * (pos[i] - p0[i]));
                    let q = normalize([0, 1, 2, 3].map(|i| q0[i] + a * (hemi(quat, q0)[i] - q0[i])));
                    self.data.mocap_pos_mut()[0] = p;
                    self.data.mocap_quat_mut()[0] = q;
                    self.data.step();
                }
                *target_pos = pos;
                *target_quat = quat;
            }
            Drive::Panda(p) => {
                use crate::panda::{MAX_DELTA_POS, MAX_DELTA_ROT};
                let d_pos = action.delta_pos.map(|v| v.clamp(-MAX_DELTA_POS, MAX_DELTA_POS));
                let d_rot = action.delta_rot.map(|v| v.clamp(-MAX_DELTA_ROT, MAX_DELTA_ROT));
                for k in 0..SUBSTEPS {
                    self.data.step1();
                    if k == 0 {
                        p.osc.set_goal(&self.data, &p.parts, d_pos, d_rot);
                    }
                    let tau = p.osc.torques(&self.data, &p.parts, &mut p.full_m);
                    let ctrl = self.data.ctrl_mut();
                    for (i, &a) in p.parts.motors.iter().enumerate() {
                        ctrl[a] = tau[i];
                    }
                    self.data.step2();
                }
            }
        }
        // mj_step leaves positions-dependent quantities at the start of the last step; bring
        // them to the current state so observations and contacts match `qpos`.
        self.data.forward();
        if !self.data.qpos().iter().all(|v| v.is_finite()) {
            return Err(RobotError::Backend("the simulation diverged (non-finite state)".into()));
        }
        Ok(())
    }

    /// The grip site's orientation matrix (row-major, world frame).
    pub fn grip_matrix(&self) -> [f64; 9] {
        self.data.site_xmat()[self.grip_site]
    }

    /// The Panda's seven arm joints (rad); `None` for the floating hand.
    pub fn arm_joints(&self) -> Option<[f64; 7]> {
        match &self.drive {
            Drive::Floating { .. } => None,
            Drive::Panda(p) => Some(p.parts.qpos.map(|a| self.data.qpos()[a])),
        }
    }

    /// What holds the gripper.
    pub fn arm(&self) -> Arm {
        match self.drive {
            Drive::Floating { .. } => Arm::Floating,
            Drive::Panda(_) => Arm::Panda,
        }
    }

    /// Where the gripper is being driven: the mocap target (floating: grip-site position and
    /// hand orientation, w x y z), or the controller's goal (Panda: grip-site position and
    /// orientation).
    pub fn target(&self) -> ([f64; 3], [f64; 4]) {
        match &self.drive {
            Drive::Floating { target_pos, target_quat, .. } => (*target_pos, *target_quat),
            Drive::Panda(p) => {
                let (pos, ori) = p.osc.goal();
                ([pos.x, pos.y, pos.z], quat_of(&ori))
            }
        }
    }

    /// Grip site position (m).
    pub fn ee_pos(&self) -> [f64; 3] {
        self.data.site_xpos()[self.grip_site]
    }

    /// The gripper's orientation (w, x, y, z): the floating hand's body, or the Panda's hand
    /// body `robot0_right_hand` (robosuite's `eef_quat`, which robomimic's datasets hold).
    pub fn ee_quat(&self) -> [f64; 4] {
        match &self.drive {
            Drive::Floating { hand_body, .. } => self.data.xquat()[*hand_body],
            Drive::Panda(p) => self.data.xquat()[p.parts.hand_body],
        }
    }

    /// The yaw of the gripper seen from above (rad): the direction across its closing line
    /// (the floating hand's local `x`; the Panda grip site's local `y`).
    pub fn ee_yaw(&self) -> f64 {
        match &self.drive {
            Drive::Floating { .. } => yaw_of(self.ee_quat()),
            Drive::Panda(_) => {
                let r = self.data.site_xmat()[self.grip_site];
                r[4].atan2(r[1])
            }
        }
    }

    /// The direction the fingers point (unit, world frame): the floating hand's `−z`, the Panda
    /// grip site's `z`.
    pub fn ee_down(&self) -> [f64; 3] {
        match &self.drive {
            Drive::Floating { hand_body, .. } => {
                let r = self.data.xmat()[*hand_body];
                [-r[2], -r[5], -r[8]]
            }
            Drive::Panda(_) => {
                let r = self.data.site_xmat()[self.grip_site];
                [r[2], r[5], r[8]]
            }
        }
    }

    /// Distance between the fingers (m): the two slides' travel (floating: 0 closed, 80 mm
    /// open; Panda: robosuite's `gripper_qpos[0] − gripper_qpos[1]`, 0 … 80 mm).
    pub fn width(&self) -> f64 {
        let q = self.data.qpos();
        match &self.drive {
            Drive::Floating { finger_qpos, .. } => q[finger_qpos[0]] + q[finger_qpos[1]],
            Drive::Panda(p) => q[p.parts.finger_qpos[0]] - q[p.parts.finger_qpos[1]],
        }
    }

    /// Which finger (0, 1) a geom belongs to, if any.
    fn finger_of(&self, geom: usize) -> Option<usize> {
        match &self.drive {
            Drive::Floating { pads, .. } => pads.iter().position(|&p| p == geom),
            Drive::Panda(p) => {
                let body = *self.data.model().geom_bodyid().get(geom)? as usize;
                p.parts.finger_bodies.iter().position(|f| f.contains(&body))
            }
        }
    }

    /// Nut centre and orientation (w, x, y, z).
    pub fn nut_pose(&self) -> ([f64; 3], [f64; 4]) {
        let q = &self.data.qpos()[self.nut_qpos..self.nut_qpos + 7];
        ([q[0], q[1], q[2]], [q[3], q[4], q[5], q[6]])
    }

    /// The hand's free-joint position (for determinism checks).
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// Both pads touch the nut.
    pub fn pinched(&self) -> bool {
        let m = self.data.model();
        let body = m.geom_bodyid();
        let mut touching = [false; 2];
        for c in self.data.contact() {
            let (g1, g2) = (c.geom[0] as usize, c.geom[1] as usize);
            for (a, b) in [(g1, g2), (g2, g1)] {
                if body.get(b).is_some_and(|&bb| bb as usize == self.nut_body)
                    && let Some(f) = self.finger_of(a)
                {
                    touching[f] = true;
                }
            }
        }
        touching == [true, true]
    }

    /// The state snapshot.
    pub fn world(&self) -> WorldState {
        let (nut_pos, nq) = self.nut_pose();
        WorldState {
            nut: self.nut,
            peg_height: self.peg_height,
            ee_pos: self.ee_pos(),
            ee_yaw: self.ee_yaw(),
            ee_down: self.ee_down(),
            wrist: self.arm_joints().map_or(0.0, |q| q[6]),
            width: self.width(),
            nut_pos,
            nut_yaw: yaw_of(nq),
            nut_handle: axis_x(nq),
            nut_up: axis_z(nq),
            peg_xy: self.peg_xy,
            pinched: self.pinched(),
            gripper: self.gripper,
        }
    }

    /// Appends the task features ([`FEATURES`]) to `out`: where the grasp point and the peg
    /// are relative to the hand and the nut, in the terms the expert acts on (robomimic's
    /// low-dimensional Square observation has the same kind of object-to-hand terms).
    pub fn features_into(&self, out: &mut Vec<f64>) {
        let w = self.world();
        let shape = w.nut;
        let r = shape.handle_start + GRASP_ALONG * (shape.handle_end - shape.handle_start);
        let (c, s) = (w.nut_yaw.cos(), w.nut_yaw.sin());
        out.extend([
            w.nut_pos[0] + c * r - w.ee_pos[0],
            w.nut_pos[1] + s * r - w.ee_pos[1],
            w.nut_pos[2] - w.ee_pos[2],
            crate::expert::wrap(w.nut_yaw - w.ee_yaw, core::f64::consts::PI),
            w.peg_xy[0] - w.nut_pos[0],
            w.peg_xy[1] - w.nut_pos[1],
            crate::expert::wrap(-w.nut_yaw, shape.yaw_period),
        ]);
    }

    /// Appends the low-dimensional observation without the task features (the robot and the
    /// objects, the first part of [`crate::observation_layout`]) to `out`. The Panda's is
    /// robomimic's low-dimensional Square: grip site, hand quaternion, finger joints, and each
    /// object's pose, the nut's also in the end effector's frame (as robosuite's
    /// `world_pose_in_gripper` gives it: grip-site position, hand orientation).
    pub fn observe_into(&self, out: &mut Vec<f64>, objects: &[crate::scene::ObjectRole]) {
        let (ee, ee_quat) = (self.ee_pos(), self.ee_quat());
        out.extend(ee);
        out.extend(ee_quat);
        let in_hand = match &self.drive {
            Drive::Floating { .. } => {
                out.push(self.width());
                out.push(self.gripper);
                None
            }
            Drive::Panda(p) => {
                out.extend(p.parts.finger_qpos.map(|a| self.data.qpos()[a]));
                let [w, x, y, z] = ee_quat;
                Some(UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)))
            }
        };
        for role in objects {
            match role {
                crate::scene::ObjectRole::Nut => {
                    let (p, q) = self.nut_pose();
                    out.extend(p);
                    out.extend(q);
                    if let Some(q_ee) = in_hand {
                        let rel = q_ee.inverse() * (Vector3::from(p) - Vector3::from(ee));
                        let r =
                            q_ee.inverse() * UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
                        out.extend([rel.x, rel.y, rel.z, r.w, r.i, r.j, r.k]);
                    }
                }
                crate::scene::ObjectRole::Peg => {
                    out.extend([self.peg_xy[0], self.peg_xy[1], 0.0, 1.0, 0.0, 0.0, 0.0]);
                }
            }
        }
    }
}

/// Yaw of the frame's local `x` axis seen from above (rad), for any orientation.
pub fn yaw_of(q: [f64; 4]) -> f64 {
    let [x, y, _] = axis_x(q);
    y.atan2(x)
}

/// The local `+x` axis of the rotation `q` (w, x, y, z), in the world frame.
pub fn axis_x(q: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q;
    [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)]
}

/// The local `+z` axis of the rotation `q` (w, x, y, z), in the world frame.
pub fn axis_z(q: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q;
    [2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)]
}

/// The unit quaternion (w, x, y, z; `w ≥ 0`) of a rotation matrix.
fn quat_of(r: &Matrix3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    if w < 0.0 { [-w, -x, -y, -z] } else { [w, x, y, z] }
}

fn axis_angle(r: [f64; 3]) -> [f64; 4] {
    let a = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if a < 1e-12 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let s = (a / 2.0).sin() / a;
    [(a / 2.0).cos(), r[0] * s, r[1] * s, r[2] * s]
}

fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// `q` or `-q`, whichever is on `reference`'s hemisphere (for interpolation).
fn hemi(q: [f64; 4], reference: [f64; 4]) -> [f64; 4] {
    let d: f64 = (0..4).map(|i| q[i] * reference[i]).sum();
    if d < 0.0 { q.map(|v| -v) } else { q }
}

fn normalize(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n > 0.0 { q.map(|v| v / n) } else { [1.0, 0.0, 0.0, 0.0] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expert::{Expert, Style};
    use mulligan_task_sdk::Task;

    /// The Panda's scene of SQUARE-NARROW's first Sobol state (seed 4) with the nut turned by
    /// `turn` (w, x, y, z, in its own frame) and its centre raised to `z`.
    fn turned_nut(turn: [f64; 4], z: f64) -> Sim {
        let task = mulligan_task_square::SquareNarrow;
        let state = mulligan_core::sobol::sobol(&task.describe().space, 4, 0, 1).expect("sobol").remove(0);
        let placement = task.place(&state).expect("place");
        let spec = SceneSpec::from_placement(&placement).expect("scene").with_arm(Arm::Panda);
        let mut sim = Sim::new(&spec).expect("the Panda scene");
        let (_, [qw, qx, qy, qz]) = sim.nut_pose();
        let q = Quaternion::new(qw, qx, qy, qz) * Quaternion::new(turn[0], turn[1], turn[2], turn[3]);
        let q = [q.w, q.i, q.j, q.k];
        let at = sim.nut_qpos;
        sim.data_mut().qpos_mut()[at + 2] = z;
        sim.data_mut().qpos_mut()[at + 3..at + 7].copy_from_slice(&q);
        sim.data_mut().forward();
        sim
    }

    /// Whether the Panda's expert inserts the nut within 400 steps from `sim`'s state.
    fn expert_inserts(mut sim: Sim) -> bool {
        let mut expert = Expert::new(Style::NOMINAL).with_arm(Arm::Panda);
        (0..400).any(|_| {
            let w = sim.world();
            sim.apply(&expert.act(&w)).expect("step");
            sim.world().inserted()
        })
    }

    /// A nut lying upside down is the same nut and fits the peg either way up: the Panda's
    /// expert grasps and inserts it (it once took it for askew and put it down for ever).
    #[test]
    fn the_panda_expert_inserts_a_nut_lying_upside_down() {
        let sim = turned_nut([0.0, 1.0, 0.0, 0.0], 0.01);
        assert!(sim.world().nut_up[2] < -0.99, "upside down");
        assert!(expert_inserts(sim));
    }

    /// A nut standing on its side (a policy's drop leaves it so) cannot be grasped flat: the
    /// Panda's expert pushes it over, then grasps and inserts it; with the handle up and with
    /// the handle along the table.
    #[test]
    fn the_panda_expert_pushes_over_a_nut_standing_on_its_side() {
        let h = core::f64::consts::FRAC_1_SQRT_2;
        let half = mulligan_task_square::NUT_SIDE / 2.0 + 0.001;
        for (name, turn) in [("handle up", [h, 0.0, -h, 0.0]), ("handle along the table", [h, h, 0.0, 0.0])] {
            let sim = turned_nut(turn, half);
            assert!(sim.world().nut_up[2].abs() < 0.01, "{name}: on its side");
            assert!(expert_inserts(sim), "{name}");
        }
    }
}
