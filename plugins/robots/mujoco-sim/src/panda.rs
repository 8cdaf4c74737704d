//! The Franka Emika Panda with its hand, as robosuite 1.5.2 builds it for `NutAssemblySquare`,
//! and robosuite's `OSC_POSE` controller (docs/design/panda.md has every number's source).
//!
//! **Model.** Composed at run time from the robosuite wheel's own MJCF files (never copied into
//! this repository): `robots/panda/robot.xml` (prefix `robot0_`), `bases/rethink_mount.xml`
//! (`fixed_mount0_`) and `grippers/panda_gripper.xml` (`gripper0_right_`, attached to
//! `robot0_right_hand`), each loaded as a specification from its file so its meshes resolve, and
//! attached into the scene's frames with MuJoCo's `mjs_attach`; the arm's joints get the
//! armature and friction loss robosuite's Python adds to the file's joints. The base sits where robosuite
//! mounts it for a 0.8 m table: robosuite's `(−0.56, 0, 0.912)`, which is `(−0.56, 0, 0.092)` in
//! the table frame of [`crate::scene`]. Joint and actuator limits are the model's.
//!
//! **Controller** ([`Osc`]): robosuite's operational-space control of the grip site's pose with
//! its default Panda settings: `kp = 150`, critical damping, position and orientation decoupled,
//! full bias compensation, the null-space pull to the reset posture (`kp = 10`), deltas from the
//! achieved pose, the torques recomputed at every 2 ms physics step from the state after
//! `mj_step1` and clipped to the actuators' ranges.

use std::path::{Path, PathBuf};

use mujoco_rs::prelude::{Attach, MjSpec};
use mujoco_rs::wrappers::mj_data::MjData;
use mujoco_rs::wrappers::mj_model::MjModel;
use mujoco_rs::wrappers::mj_model::MjtObjBase as mjtObj;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use mulligan_robot::RobotError;

/// The environment variable naming robosuite's `models/assets` folder.
pub const ASSETS_ENV: &str = "MULLIGAN_ROBOSUITE_ASSETS";

/// The folder the build found (`.venv`'s robosuite wheel), if any.
const BUILT_ASSETS: Option<&str> = option_env!("MULLIGAN_ROBOSUITE_ASSETS_BUILT");

/// The files the Panda is composed from, relative to the assets folder.
pub const FILES: [&str; 3] = ["robots/panda/robot.xml", "bases/rethink_mount.xml", "grippers/panda_gripper.xml"];

/// Where robosuite puts `robot0_base` in the table frame (m): `(−0.16 − 0.8/2, 0, 0.912 − 0.82)`.
pub const BASE: [f64; 3] = [-0.56, 0.0, 0.092];

/// The table top's height in robosuite's world (m): the table frame's origin.
pub const TABLE_TOP: f64 = 0.82;

/// Where the frame the mount is attached into sits above [`BASE`] (m): the mount file's root
/// body is at `z = −0.922` in it, and robosuite puts that body 1 cm above the robot's base.
pub const MOUNT_ABOVE_BASE: f64 = 0.932;

/// robosuite's `init_qpos` for the Panda: `[0, π/16, 0, −π/2 − π/3, 0, π − 0.2, π/4]`.
pub const INIT_QPOS: [f64; 7] = [
    0.0,
    std::f64::consts::PI / 16.0,
    0.0,
    -std::f64::consts::FRAC_PI_2 - std::f64::consts::FRAC_PI_3,
    0.0,
    std::f64::consts::PI - 0.2,
    std::f64::consts::FRAC_PI_4,
];

/// The friction loss robosuite gives each arm joint (N·m).
pub const ARM_FRICTIONLOSS: f64 = 0.1;

/// robosuite's `OSC_POSE` output limits: a full action moves the goal 5 cm and 0.5 rad.
pub const MAX_DELTA_POS: f64 = 0.05;
/// See [`MAX_DELTA_POS`].
pub const MAX_DELTA_ROT: f64 = 0.5;
/// Operational-space stiffness (position and orientation).
pub const KP: f64 = 150.0;
/// Null-space stiffness towards the reset posture.
pub const KP_NULL: f64 = 10.0;
/// The finger actuators' targets, open and closed (m, per finger; robosuite's ctrlrange rails).
pub const FINGER_OPEN: [f64; 2] = [0.04, -0.04];

/// Names in the composed model.
pub mod names {
    /// The grip site the controller drives.
    pub const GRIP_SITE: &str = "gripper0_right_grip_site";
    /// The controller's origin (the base).
    pub const ORIGIN_SITE: &str = "robot0_right_center";
    /// The hand body the gripper is attached to.
    pub const HAND: &str = "robot0_right_hand";
    /// The arm's joints.
    pub const JOINTS: [&str; 7] = [
        "robot0_joint1",
        "robot0_joint2",
        "robot0_joint3",
        "robot0_joint4",
        "robot0_joint5",
        "robot0_joint6",
        "robot0_joint7",
    ];
    /// The arm's torque motors.
    pub const MOTORS: [&str; 7] = [
        "robot0_torq_j1",
        "robot0_torq_j2",
        "robot0_torq_j3",
        "robot0_torq_j4",
        "robot0_torq_j5",
        "robot0_torq_j6",
        "robot0_torq_j7",
    ];
    /// The finger joints.
    pub const FINGERS: [&str; 2] = ["gripper0_right_finger_joint1", "gripper0_right_finger_joint2"];
    /// The finger actuators.
    pub const FINGER_ACTUATORS: [&str; 2] =
        ["gripper0_right_gripper_finger_joint1", "gripper0_right_gripper_finger_joint2"];
    /// The bodies of each finger (the finger and its pad), for the pinch check.
    pub const FINGER_BODIES: [[&str; 2]; 2] = [
        ["gripper0_right_leftfinger", "gripper0_right_finger_joint1_tip"],
        ["gripper0_right_rightfinger", "gripper0_right_finger_joint2_tip"],
    ];
    /// The frame of the scene the robot is attached into.
    pub const ROBOT_FRAME: &str = "panda_base";
    /// The frame of the scene the mount is attached into.
    pub const MOUNT_FRAME: &str = "panda_mount";
}

/// robosuite's `models/assets` folder: [`ASSETS_ENV`] if set, else the one the build found in
/// the repository's `.venv`; checked to hold the Panda's files.
pub fn assets_dir() -> Result<PathBuf, RobotError> {
    let dir = match std::env::var_os(ASSETS_ENV) {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(BUILT_ASSETS.filter(|s| !s.is_empty()).ok_or_else(|| {
            RobotError::Backend(format!(
                "arm \"panda\" needs robosuite 1.5.2's model files: `cargo xtask setup` installs the wheel into .venv \
                 (pip install --no-deps robosuite==1.5.2), or set {ASSETS_ENV} to its robosuite/models/assets folder"
            ))
        })?),
    };
    for f in FILES {
        if !dir.join(f).is_file() {
            return Err(RobotError::Backend(format!(
                "{ASSETS_ENV}: {} has no {f} (it should be robosuite 1.5.2's robosuite/models/assets)",
                dir.display()
            )));
        }
    }
    Ok(dir)
}

fn spec_error(what: &str) -> impl Fn(mujoco_rs::prelude::MjEditError) -> RobotError + '_ {
    move |e| RobotError::Backend(format!("the Panda scene ({what}): {e}"))
}

fn load(assets: &Path, file: &str) -> Result<MjSpec, RobotError> {
    MjSpec::from_xml(assets.join(file)).map_err(spec_error(file))
}

/// The scene `scene_xml` (which has the frames [`names::ROBOT_FRAME`] and
/// [`names::MOUNT_FRAME`]) with the Panda, its mount and its hand attached, compiled.
pub fn compose(scene_xml: &str, assets: &Path) -> Result<MjModel, RobotError> {
    let mut spec = MjSpec::from_xml_string(scene_xml).map_err(spec_error("the scene"))?;
    let mut robot = load(assets, FILES[0])?;
    let mut mount = load(assets, FILES[1])?;
    let mut gripper = load(assets, FILES[2])?;
    let missing = |n: &str| RobotError::Backend(format!("the Panda scene has no {n:?}"));
    // What robosuite's `RobotModel` adds to robot.xml's joints in Python (robot_model.py:75-80):
    // friction loss 0.1 and armature 5/(i+1) on the arm's joints (their damping is the file's).
    for i in 0..7 {
        let name = format!("joint{}", i + 1);
        let joint = robot.joint_mut(&name).ok_or_else(|| missing(&name))?;
        joint.set_frictionloss(ARM_FRICTIONLOSS);
        joint.set_armature(5.0 / (i as f64 + 1.0));
    }
    spec.frame_mut(names::ROBOT_FRAME)
        .ok_or_else(|| missing(names::ROBOT_FRAME))?
        .attach_by_deep_copy(&mut robot, "robot0_", "")
        .map_err(spec_error(FILES[0]))?;
    spec.frame_mut(names::MOUNT_FRAME)
        .ok_or_else(|| missing(names::MOUNT_FRAME))?
        .attach_by_deep_copy(&mut mount, "fixed_mount0_", "")
        .map_err(spec_error(FILES[1]))?;
    spec.body_mut(names::HAND)
        .ok_or_else(|| missing(names::HAND))?
        .attach_by_deep_copy(&mut gripper, "gripper0_right_", "")
        .map_err(spec_error(FILES[2]))?;
    spec.compile().map_err(spec_error("compile"))
}

/// Indices of the Panda's parts in a composed model.
#[derive(Clone, Debug, PartialEq)]
pub struct Parts {
    /// The grip site.
    pub grip_site: usize,
    /// The controller's origin site.
    pub origin_site: usize,
    /// The hand body (robosuite's `eef_name`).
    pub hand_body: usize,
    /// The arm joints' `qpos` addresses.
    pub qpos: [usize; 7],
    /// The arm joints' dof addresses.
    pub dofs: [usize; 7],
    /// The arm motors.
    pub motors: [usize; 7],
    /// The motors' control ranges (N·m).
    pub torque_range: [[f64; 2]; 7],
    /// The finger joints' `qpos` addresses.
    pub finger_qpos: [usize; 2],
    /// The finger actuators.
    pub finger_actuators: [usize; 2],
    /// The body ids of each finger's parts.
    pub finger_bodies: [[usize; 2]; 2],
}

fn id(model: &MjModel, kind: mjtObj, name: &str) -> Result<usize, RobotError> {
    model
        .name_to_id(kind, name)
        .ok_or_else(|| RobotError::Backend(format!("the Panda scene has no {kind:?} named {name:?}")))
}

impl Parts {
    /// Looks the parts up by their robosuite names.
    pub fn find(model: &MjModel) -> Result<Self, RobotError> {
        let joint = |n: &str| id(model, mjtObj::mjOBJ_JOINT, n);
        let mut qpos = [0; 7];
        let mut dofs = [0; 7];
        let mut motors = [0; 7];
        let mut torque_range = [[0.0; 2]; 7];
        for i in 0..7 {
            let j = joint(names::JOINTS[i])?;
            qpos[i] = model.jnt_qposadr()[j] as usize;
            dofs[i] = model.jnt_dofadr()[j] as usize;
            motors[i] = id(model, mjtObj::mjOBJ_ACTUATOR, names::MOTORS[i])?;
            torque_range[i] = model.actuator_ctrlrange()[motors[i]];
        }
        let mut finger_qpos = [0; 2];
        let mut finger_actuators = [0; 2];
        let mut finger_bodies = [[0; 2]; 2];
        for i in 0..2 {
            finger_qpos[i] = model.jnt_qposadr()[joint(names::FINGERS[i])?] as usize;
            finger_actuators[i] = id(model, mjtObj::mjOBJ_ACTUATOR, names::FINGER_ACTUATORS[i])?;
            for (body, name) in finger_bodies[i].iter_mut().zip(names::FINGER_BODIES[i]) {
                *body = id(model, mjtObj::mjOBJ_BODY, name)?;
            }
        }
        Ok(Parts {
            grip_site: id(model, mjtObj::mjOBJ_SITE, names::GRIP_SITE)?,
            origin_site: id(model, mjtObj::mjOBJ_SITE, names::ORIGIN_SITE)?,
            hand_body: id(model, mjtObj::mjOBJ_BODY, names::HAND)?,
            qpos,
            dofs,
            motors,
            torque_range,
            finger_qpos,
            finger_actuators,
            finger_bodies,
        })
    }
}

type M7 = SMatrix<f64, 7, 7>;
type V7 = SVector<f64, 7>;
type J3 = SMatrix<f64, 3, 7>;
type J6 = SMatrix<f64, 6, 7>;

/// robosuite's `OSC_POSE` for one episode: the goal set from the achieved pose at each action,
/// the torques at each physics step.
#[derive(Clone, Debug)]
pub struct Osc {
    /// The null-space posture: the arm's joints when the episode began.
    q0: V7,
    /// The goal position and orientation (world frame).
    goal_pos: Vector3<f64>,
    goal_ori: Matrix3<f64>,
}

fn site_pose(data: &MjData<Box<MjModel>>, site: usize) -> (Vector3<f64>, Matrix3<f64>) {
    let p = data.site_xpos()[site];
    let r = data.site_xmat()[site];
    (Vector3::new(p[0], p[1], p[2]), Matrix3::from_row_slice(&r))
}

/// The rotation of axis-angle `r` (Rodrigues).
fn rotation(r: Vector3<f64>) -> Matrix3<f64> {
    let a = r.norm();
    if a < 1e-12 {
        return Matrix3::identity();
    }
    let k = r / a;
    let kx = Matrix3::new(0.0, -k.z, k.y, k.z, 0.0, -k.x, -k.y, k.x, 0.0);
    Matrix3::identity() + kx * a.sin() + kx * kx * (1.0 - a.cos())
}

/// numpy's `pinv` (singular values below `1e-15` of the largest dropped), for the square sizes
/// the controller needs.
macro_rules! pinv {
    ($name:ident, $n:literal) => {
        fn $name(m: SMatrix<f64, $n, $n>) -> SMatrix<f64, $n, $n> {
            let svd = m.svd(true, true);
            let cut = 1e-15 * svd.singular_values.max();
            svd.pseudo_inverse(cut).unwrap_or_else(|_| SMatrix::zeros())
        }
    };
}
pinv!(pinv3, 3);
pinv!(pinv6, 6);
pinv!(pinv7, 7);

impl Osc {
    /// A controller with no posture and no goal yet (for before the first reset).
    pub fn idle() -> Self {
        Osc { q0: V7::zeros(), goal_pos: Vector3::zeros(), goal_ori: Matrix3::identity() }
    }

    /// A controller holding the current pose, pulling the null space to the current joints.
    pub fn new(data: &MjData<Box<MjModel>>, parts: &Parts) -> Self {
        let q = data.qpos();
        let (goal_pos, goal_ori) = site_pose(data, parts.grip_site);
        Osc { q0: V7::from_fn(|i, _| q[parts.qpos[i]]), goal_pos, goal_ori }
    }

    /// robosuite's `set_goal` in `delta` mode from the achieved pose: `d_pos` (m) and `d_rot`
    /// (axis-angle, rad), both in the base frame, already clipped to the output limits.
    pub fn set_goal(&mut self, data: &MjData<Box<MjModel>>, parts: &Parts, d_pos: [f64; 3], d_rot: [f64; 3]) {
        let (p_ee, r_ee) = site_pose(data, parts.grip_site);
        let (_, r_o) = site_pose(data, parts.origin_site);
        let (dp, dr) = (Vector3::from(d_pos), Vector3::from(d_rot));
        // Base frame in, world frame out: p_des = p_ee + R_o d, R_des = R_o Rot(d) R_oᵀ R_ee.
        self.goal_pos = p_ee + r_o * dp;
        self.goal_ori = r_o * rotation(dr) * r_o.transpose() * r_ee;
    }

    /// The goal (world frame).
    pub fn goal(&self) -> (Vector3<f64>, Matrix3<f64>) {
        (self.goal_pos, self.goal_ori)
    }

    /// The arm's torques for the state in `data` (after `mj_step1`), clipped to the motors'
    /// ranges: robosuite's `run_controller` for `OSC_POSE` with `uncouple_pos_ori`.
    pub fn torques(&self, data: &MjData<Box<MjModel>>, parts: &Parts, full_m: &mut [f64]) -> [f64; 7] {
        let nv = data.model().ffi().nv as usize;
        let (p_ee, r_ee) = site_pose(data, parts.grip_site);
        let (jp_all, jr_all) = data.jac_site(true, true, parts.grip_site);
        let jp = J3::from_fn(|r, c| jp_all[r * nv + parts.dofs[c]]);
        let jr = J3::from_fn(|r, c| jr_all[r * nv + parts.dofs[c]]);
        let qv = data.qvel();
        let qp = data.qpos();
        let qd = V7::from_fn(|i, _| qv[parts.dofs[i]]);
        let q = V7::from_fn(|i, _| qp[parts.qpos[i]]);
        // A buffer of nv² the caller keeps; mj_fullM cannot fail with it.
        let _ = data.full_m(full_m);
        let m = M7::from_fn(|r, c| full_m[parts.dofs[r] * nv + parts.dofs[c]]);
        let m_inv = m.try_inverse().unwrap_or_else(|| pinv7(m));
        let kd = 2.0 * KP.sqrt();
        let e_p = self.goal_pos - p_ee;
        let e_o = 0.5 * (0..3).fold(Vector3::zeros(), |acc, i| acc + r_ee.column(i).cross(&self.goal_ori.column(i)));
        let f = KP * e_p - kd * (jp * qd);
        let mo = KP * e_o - kd * (jr * qd);
        let lambda_p = pinv3(jp * m_inv * jp.transpose());
        let lambda_r = pinv3(jr * m_inv * jr.transpose());
        let mut j = J6::zeros();
        j.fixed_rows_mut::<3>(0).copy_from(&jp);
        j.fixed_rows_mut::<3>(3).copy_from(&jr);
        let lambda = pinv6(j * m_inv * j.transpose());
        let j_bar = m_inv * j.transpose() * lambda;
        let null = M7::identity() - j_bar * j;
        let bias = V7::from_fn(|i, _| data.qfrc_bias()[parts.dofs[i]]);
        let kv_null = 2.0 * KP_NULL.sqrt();
        let posture = m * (KP_NULL * (self.q0 - q) - kv_null * qd);
        let tau =
            jp.transpose() * (lambda_p * f) + jr.transpose() * (lambda_r * mo) + bias + null.transpose() * posture;
        std::array::from_fn(|i| {
            let [lo, hi] = parts.torque_range[i];
            tau[i].clamp(lo, hi)
        })
    }
}
