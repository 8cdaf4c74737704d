//! The ROS 2 messages the plugin and the simulated Franka node exchange, and their validation.
//!
//! The recorded ones (`sensor_msgs/JointState`, `geometry_msgs/PoseStamped`, `sensor_msgs/Image`,
//! `sensor_msgs/CompressedImage`, `std_msgs/Header`, `builtin_interfaces/Time`) are the store's
//! ([`mulligan_payload::cdr`]), whose serde derives follow the ROS 2 field order; the ones only
//! the plugin reads (`geometry_msgs/Twist`, `sensor_msgs/Joy`, `std_msgs/String`) are here.
//!
//! Every message from the network goes through a `validate_*` function before anything uses it:
//! a decode failure or a field out of range becomes a [`Rejected`] that names the topic and the
//! field, is logged and counted, and is never executed.

use serde::{Deserialize, Serialize};

pub use mulligan_payload::cdr::{CompressedImage, Header, Image, JointState, PoseStamped, Time};

/// `geometry_msgs/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl Vector3 {
    /// As an array.
    pub fn to_array(self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }

    /// From an array.
    pub fn from_array([x, y, z]: [f64; 3]) -> Self {
        Vector3 { x, y, z }
    }
}

/// `geometry_msgs/Twist` (what spacenav publishes on `spacenav/twist`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear part.
    pub linear: Vector3,
    /// Angular part.
    pub angular: Vector3,
}

/// `sensor_msgs/Joy` (what spacenav publishes on `spacenav/joy`: 6 axes, 2 buttons).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Joy {
    /// Header.
    pub header: Header,
    /// Axes, each in [−1, 1].
    pub axes: Vec<f32>,
    /// Buttons, 0 or 1.
    pub buttons: Vec<i32>,
}

/// `std_msgs/String` (operator events, reset requests, the runner's status).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

/// `geometry_msgs/Wrench`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    /// Force (N).
    pub force: Vector3,
    /// Torque (N m).
    pub torque: Vector3,
}

/// `geometry_msgs/WrenchStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped {
    /// Header.
    pub header: Header,
    /// The wrench.
    pub wrench: Wrench,
}

/// `geometry_msgs/Inertia`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Inertia {
    /// Mass (kg).
    pub m: f64,
    /// Centre of mass (m).
    pub com: Vector3,
    /// The inertia tensor's upper triangle: ixx, ixy, ixz, iyy, iyz, izz (kg m²).
    pub tensor: [f64; 6],
}

/// `geometry_msgs/InertiaStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InertiaStamped {
    /// Header.
    pub header: Header,
    /// The inertia.
    pub inertia: Inertia,
}

/// `geometry_msgs/TwistStamped` (and `AccelStamped`, the same layout: linear, angular).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    /// Header.
    pub header: Header,
    /// The twist (or acceleration).
    pub twist: Twist,
}

/// `franka_msgs/CollisionIndicators`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CollisionIndicators {
    /// Cartesian linear collision flags (x, y, z).
    pub is_cartesian_linear_collision: Vector3,
    /// Cartesian angular collision flags.
    pub is_cartesian_angular_collision: Vector3,
    /// Cartesian linear contact flags.
    pub is_cartesian_linear_contact: Vector3,
    /// Cartesian angular contact flags.
    pub is_cartesian_angular_contact: Vector3,
    /// Joint collision flags.
    pub is_joint_collision: [f64; 7],
    /// Joint contact flags.
    pub is_joint_contact: [f64; 7],
}

/// `franka_msgs/Elbow`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Elbow {
    /// Measured.
    pub position: [f64; 2],
    /// Desired.
    pub desired_position: [f64; 2],
    /// Commanded.
    pub commanded_position: [f64; 2],
    /// Commanded velocity.
    pub commanded_velocity: [f64; 2],
    /// Commanded acceleration.
    pub commanded_acceleration: [f64; 2],
}

/// The flags of `franka_msgs/Errors`, in the message's order (see [`Errors`]).
pub const FRANKA_ERRORS: [&str; 36] = [
    "joint_position_limits_violation",
    "cartesian_position_limits_violation",
    "self_collision_avoidance_violation",
    "joint_velocity_violation",
    "cartesian_velocity_violation",
    "force_control_safety_violation",
    "joint_reflex",
    "cartesian_reflex",
    "max_goal_pose_deviation_violation",
    "max_path_pose_deviation_violation",
    "cartesian_velocity_profile_safety_violation",
    "joint_position_motion_generator_start_pose_invalid",
    "joint_motion_generator_position_limits_violation",
    "joint_motion_generator_velocity_limits_violation",
    "joint_motion_generator_velocity_discontinuity",
    "joint_motion_generator_acceleration_discontinuity",
    "cartesian_position_motion_generator_start_pose_invalid",
    "cartesian_motion_generator_elbow_limit_violation",
    "cartesian_motion_generator_velocity_limits_violation",
    "cartesian_motion_generator_velocity_discontinuity",
    "cartesian_motion_generator_acceleration_discontinuity",
    "cartesian_motion_generator_elbow_sign_inconsistent",
    "cartesian_motion_generator_start_elbow_invalid",
    "cartesian_motion_generator_joint_position_limits_violation",
    "cartesian_motion_generator_joint_velocity_limits_violation",
    "cartesian_motion_generator_joint_velocity_discontinuity",
    "cartesian_motion_generator_joint_acceleration_discontinuity",
    "cartesian_position_motion_generator_invalid_frame",
    "force_controller_desired_force_tolerance_violation",
    "controller_torque_discontinuity",
    "start_elbow_sign_inconsistent",
    "communication_constraints_violation",
    "power_limit_violation",
    "joint_p2p_insufficient_torque_for_planning",
    "tau_j_range_violation",
    "instability_detected",
];

/// `franka_msgs/Errors`: 36 `bool` flags in [`FRANKA_ERRORS`]' order (one byte each on the wire,
/// no padding; split in two arrays because serde derives arrays of at most 32).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Errors {
    /// Flags 0..32.
    pub first: [bool; 32],
    /// Flags 32..36.
    pub rest: [bool; 4],
}

impl Errors {
    /// The names of the flags that are set.
    pub fn active(&self) -> Vec<&'static str> {
        self.first.iter().chain(&self.rest).zip(FRANKA_ERRORS).filter(|(on, _)| **on).map(|(_, n)| n).collect()
    }
}

/// `franka_msgs/FrankaRobotState` as franka_ros2's `franka_robot_state_broadcaster` publishes it
/// on `~/robot_state` (the definition of franka_ros2 `humble`, 2023-12 on). The plugin reads the
/// mode and the errors; the rest is decoded because the wire format is sequential.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrankaRobotState {
    /// Header.
    pub header: Header,
    /// Collision and contact flags.
    pub collision_indicators: CollisionIndicators,
    /// q, dq, tau_J.
    pub measured_joint_state: JointState,
    /// q_d, dq_d, tau_J_d.
    pub desired_joint_state: JointState,
    /// theta, dtheta.
    pub measured_joint_motor_state: JointState,
    /// Desired joint acceleration.
    pub ddq_d: [f64; 7],
    /// Derivative of the measured torque.
    pub dtau_j: [f64; 7],
    /// Filtered external torque.
    pub tau_ext_hat_filtered: JointState,
    /// The elbow.
    pub elbow: Elbow,
    /// External wrench in the stiffness frame.
    pub k_f_ext_hat_k: WrenchStamped,
    /// External wrench in the base frame.
    pub o_f_ext_hat_k: WrenchStamped,
    /// End-effector inertia.
    pub inertia_ee: InertiaStamped,
    /// Load inertia.
    pub inertia_load: InertiaStamped,
    /// Total inertia.
    pub inertia_total: InertiaStamped,
    /// Measured end-effector pose in the base frame.
    pub o_t_ee: PoseStamped,
    /// Last desired end-effector pose.
    pub o_t_ee_d: PoseStamped,
    /// Last commanded end-effector pose.
    pub o_t_ee_c: PoseStamped,
    /// Flange to end effector.
    pub f_t_ee: PoseStamped,
    /// End effector to stiffness frame (`header.frame_id`: the end-effector link).
    pub ee_t_k: PoseStamped,
    /// Desired end-effector twist.
    pub o_dp_ee_d: TwistStamped,
    /// Last commanded end-effector twist.
    pub o_dp_ee_c: TwistStamped,
    /// Last commanded end-effector acceleration (`AccelStamped`).
    pub o_ddp_ee_c: TwistStamped,
    /// The robot's time (s).
    pub time: f64,
    /// Share of control commands that arrived in time (0..1).
    pub control_command_success_rate: f64,
    /// [`RobotMode`] as a number.
    pub robot_mode: u8,
    /// Errors now.
    pub current_errors: Errors,
    /// Errors of the last motion.
    pub last_motion_errors: Errors,
}

/// `FrankaRobotState::robot_mode`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotMode {
    /// 0.
    Other,
    /// 1: no motion running.
    Idle,
    /// 2: a controller commands it.
    Move,
    /// 3: hand-guiding.
    Guiding,
    /// 4: a reflex stopped it.
    Reflex,
    /// 5: the user stop (the external activation device) is pressed.
    UserStopped,
    /// 6: recovering from an error.
    AutomaticErrorRecovery,
}

impl RobotMode {
    /// The mode of a message's number (`None` for one franka_msgs does not define).
    pub fn from_u8(v: u8) -> Option<Self> {
        use RobotMode::*;
        Some(match v {
            0 => Other,
            1 => Idle,
            2 => Move,
            3 => Guiding,
            4 => Reflex,
            5 => UserStopped,
            6 => AutomaticErrorRecovery,
            _ => return None,
        })
    }

    /// Its name (`move`, `user_stopped`, ...).
    pub fn as_str(self) -> &'static str {
        use RobotMode::*;
        match self {
            Other => "other",
            Idle => "idle",
            Move => "move",
            Guiding => "guiding",
            Reflex => "reflex",
            UserStopped => "user_stopped",
            AutomaticErrorRecovery => "automatic_error_recovery",
        }
    }

    /// Whether an episode may run in this mode (idle or moving under a controller).
    pub fn can_run(self) -> bool {
        matches!(self, RobotMode::Idle | RobotMode::Move)
    }
}

/// Checks a robot state: a known mode, a stamp, a finite measured pose; returns the mode.
pub fn validate_robot_state(topic: &str, m: &FrankaRobotState) -> Result<RobotMode, Rejected> {
    check_stamp(topic, &m.header)?;
    let mode = RobotMode::from_u8(m.robot_mode).ok_or_else(|| {
        Rejected::field(topic, "robot_mode", format!("{} is not a franka_msgs mode (0..=6)", m.robot_mode))
    })?;
    let p = &m.o_t_ee;
    if let Some(i) = p.position.iter().chain(&p.orientation).position(|v| !v.is_finite()) {
        return Err(Rejected::field(topic, "o_t_ee.pose", format!("value {i} is not finite")));
    }
    Ok(mode)
}

/// Why a robot state stops an episode (a mode other than idle or move, or an error flag), if it
/// does.
pub fn robot_state_stop(mode: RobotMode, m: &FrankaRobotState) -> Option<String> {
    let errors = m.current_errors.active();
    match (mode.can_run(), errors.is_empty()) {
        (true, true) => None,
        (true, false) => Some(format!("the robot reports errors: {}", errors.join(", "))),
        (false, true) => Some(format!("the robot is in mode {}", mode.as_str())),
        (false, false) => Some(format!("the robot is in mode {} (errors: {})", mode.as_str(), errors.join(", "))),
    }
}

/// ROS 2 type names `(package, type)` of the messages above.
pub mod types {
    /// `sensor_msgs/msg/JointState`.
    pub const JOINT_STATE: (&str, &str) = ("sensor_msgs", "JointState");
    /// `geometry_msgs/msg/PoseStamped`.
    pub const POSE_STAMPED: (&str, &str) = ("geometry_msgs", "PoseStamped");
    /// `geometry_msgs/msg/Twist`.
    pub const TWIST: (&str, &str) = ("geometry_msgs", "Twist");
    /// `sensor_msgs/msg/Joy`.
    pub const JOY: (&str, &str) = ("sensor_msgs", "Joy");
    /// `std_msgs/msg/String`.
    pub const STRING: (&str, &str) = ("std_msgs", "String");
    /// `sensor_msgs/msg/Image`.
    pub const IMAGE: (&str, &str) = ("sensor_msgs", "Image");
    /// `sensor_msgs/msg/CompressedImage`.
    pub const COMPRESSED_IMAGE: (&str, &str) = ("sensor_msgs", "CompressedImage");
    /// `franka_msgs/msg/FrankaRobotState`.
    pub const FRANKA_ROBOT_STATE: (&str, &str) = ("franka_msgs", "FrankaRobotState");

    /// The name people read: `sensor_msgs/msg/JointState`.
    pub fn ros_name((package, name): (&str, &str)) -> String {
        format!("{package}/msg/{name}")
    }

    /// The DDS type name on the wire: `sensor_msgs::msg::dds_::JointState_`.
    pub fn dds_name((package, name): (&str, &str)) -> String {
        format!("{package}::msg::dds_::{name}_")
    }

    /// [`ros_name`] of a DDS type name (`pkg::msg::dds_::T_` → `pkg/msg/T`), else the name as it
    /// is.
    pub fn ros_name_of_dds(dds: &str) -> String {
        match dds.split_once("::msg::dds_::") {
            Some((package, name)) => format!("{package}/msg/{}", name.strip_suffix('_').unwrap_or(name)),
            None => dds.to_owned(),
        }
    }
}

/// A message that was not accepted.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Rejected {
    /// The bytes did not decode as the topic's type.
    #[error("{topic}: undecodable message: {reason}")]
    Decode {
        /// The topic.
        topic: String,
        /// The decoder's error.
        reason: String,
    },
    /// A field is out of range.
    #[error("{topic}: field `{field}`: {reason}")]
    Field {
        /// The topic.
        topic: String,
        /// The field, e.g. `pose.orientation` or `position[3]`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

impl Rejected {
    /// A field error.
    pub fn field(topic: &str, field: impl Into<String>, reason: impl Into<String>) -> Self {
        Rejected::Field { topic: topic.to_owned(), field: field.into(), reason: reason.into() }
    }
}

/// Limits a message must respect to be accepted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Largest |joint position| (rad or m).
    pub joint_position: f64,
    /// Largest |joint velocity|.
    pub joint_velocity: f64,
    /// Largest |joint effort|.
    pub joint_effort: f64,
    /// Workspace box of measured and commanded poses, `[min, max]` per axis (m, the pose's frame).
    pub workspace: [[f64; 2]; 3],
    /// Largest deviation of a quaternion's norm from 1.
    pub quaternion_norm_tolerance: f64,
    /// Largest |twist component| (spacenav's full scale is about 1; some drivers scale it).
    pub twist: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            joint_position: 2.0 * std::f64::consts::PI,
            joint_velocity: 10.0,
            joint_effort: 500.0,
            workspace: [[-2.0, 2.0], [-2.0, 2.0], [-1.0, 2.0]],
            quaternion_norm_tolerance: 0.01,
            twist: 10.0,
        }
    }
}

fn check_stamp(topic: &str, h: &Header) -> Result<(), Rejected> {
    if h.stamp.nanosec >= 1_000_000_000 {
        return Err(Rejected::field(topic, "header.stamp.nanosec", format!("{} is not below 1e9", h.stamp.nanosec)));
    }
    Ok(())
}

fn check_values(topic: &str, field: &str, v: &[f64], limit: f64) -> Result<(), Rejected> {
    for (i, &x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(Rejected::field(topic, format!("{field}[{i}]"), format!("not finite ({x})")));
        }
        if x.abs() > limit {
            return Err(Rejected::field(topic, format!("{field}[{i}]"), format!("{x} exceeds ±{limit}")));
        }
    }
    Ok(())
}

/// Checks a joint state: names and positions of equal length, velocities and efforts empty or of
/// that length, every value finite and within [`Limits`].
pub fn validate_joint_state(topic: &str, m: &JointState, limits: &Limits) -> Result<(), Rejected> {
    check_stamp(topic, &m.header)?;
    if m.position.is_empty() {
        return Err(Rejected::field(topic, "position", "is empty"));
    }
    if m.name.len() != m.position.len() {
        return Err(Rejected::field(
            topic,
            "name",
            format!("{} names for {} positions", m.name.len(), m.position.len()),
        ));
    }
    for (field, v) in [("velocity", &m.velocity), ("effort", &m.effort)] {
        if !v.is_empty() && v.len() != m.position.len() {
            return Err(Rejected::field(topic, field, format!("{} values for {} joints", v.len(), m.position.len())));
        }
    }
    check_values(topic, "position", &m.position, limits.joint_position)?;
    check_values(topic, "velocity", &m.velocity, limits.joint_velocity)?;
    check_values(topic, "effort", &m.effort, limits.joint_effort)
}

/// Checks a pose: finite, inside the workspace box, a unit quaternion (within the tolerance).
pub fn validate_pose(topic: &str, m: &PoseStamped, limits: &Limits) -> Result<(), Rejected> {
    check_stamp(topic, &m.header)?;
    for (i, axis) in ["x", "y", "z"].iter().enumerate() {
        let v = m.position[i];
        let [lo, hi] = limits.workspace[i];
        if !v.is_finite() {
            return Err(Rejected::field(topic, format!("pose.position.{axis}"), format!("not finite ({v})")));
        }
        if !(lo..=hi).contains(&v) {
            return Err(Rejected::field(topic, format!("pose.position.{axis}"), format!("{v} outside [{lo}, {hi}] m")));
        }
    }
    for (i, axis) in ["x", "y", "z", "w"].iter().enumerate() {
        let v = m.orientation[i];
        if !v.is_finite() {
            return Err(Rejected::field(topic, format!("pose.orientation.{axis}"), format!("not finite ({v})")));
        }
    }
    let norm = m.orientation.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > limits.quaternion_norm_tolerance {
        return Err(Rejected::field(topic, "pose.orientation", format!("norm {norm} is not 1")));
    }
    Ok(())
}

/// Checks a twist: finite, each component within ±[`Limits::twist`].
pub fn validate_twist(topic: &str, m: &Twist, limits: &Limits) -> Result<(), Rejected> {
    check_values(topic, "linear", &m.linear.to_array(), limits.twist)?;
    check_values(topic, "angular", &m.angular.to_array(), limits.twist)
}

/// Checks a joy message: axes finite in [−1, 1] (a little slack for rounding), buttons 0 or 1.
pub fn validate_joy(topic: &str, m: &Joy) -> Result<(), Rejected> {
    check_stamp(topic, &m.header)?;
    for (i, &a) in m.axes.iter().enumerate() {
        if !a.is_finite() || a.abs() > 1.0 + 1e-3 {
            return Err(Rejected::field(topic, format!("axes[{i}]"), format!("{a} is not in [-1, 1]")));
        }
    }
    for (i, &b) in m.buttons.iter().enumerate() {
        if b != 0 && b != 1 {
            return Err(Rejected::field(topic, format!("buttons[{i}]"), format!("{b} is not 0 or 1")));
        }
    }
    Ok(())
}

/// Pixel size of the encodings the recorder is expected to see, bytes (None: unknown, not checked).
fn bytes_per_pixel(encoding: &str) -> Option<u32> {
    Some(match encoding {
        "mono8" | "8UC1" | "bayer_rggb8" | "bayer_bggr8" | "bayer_gbrg8" | "bayer_grbg8" => 1,
        "mono16" | "16UC1" | "yuv422" | "uyvy" | "yuyv" => 2,
        "rgb8" | "bgr8" | "8UC3" => 3,
        "rgba8" | "bgra8" | "8UC4" | "32FC1" => 4,
        _ => return None,
    })
}

/// Checks a raw image: a non-empty encoding, `step ≥ width × pixel size`, `data` of
/// `step × height` bytes.
pub fn validate_image(topic: &str, m: &Image) -> Result<(), Rejected> {
    check_stamp(topic, &m.header)?;
    if m.encoding.is_empty() {
        return Err(Rejected::field(topic, "encoding", "is empty"));
    }
    if let Some(bpp) = bytes_per_pixel(&m.encoding)
        && u64::from(m.step) < u64::from(m.width) * u64::from(bpp)
    {
        return Err(Rejected::field(topic, "step", format!("{} < width {} × {bpp} bytes", m.step, m.width)));
    }
    let want = u64::from(m.step) * u64::from(m.height);
    if m.data.len() as u64 != want {
        return Err(Rejected::field(topic, "data", format!("{} bytes, step × height = {want}", m.data.len())));
    }
    Ok(())
}

/// Checks a compressed image: a format and some bytes.
pub fn validate_compressed_image(topic: &str, m: &CompressedImage) -> Result<(), Rejected> {
    check_stamp(topic, &m.header)?;
    if m.format.is_empty() {
        return Err(Rejected::field(topic, "format", "is empty"));
    }
    if m.data.is_empty() {
        return Err(Rejected::field(topic, "data", "is empty"));
    }
    Ok(())
}

/// Checks a message's `header.frame_id` is `expected` (`None`: any frame).
pub fn check_frame(topic: &str, h: &Header, expected: Option<&str>) -> Result<(), Rejected> {
    match expected {
        Some(want) if h.frame_id != want => Err(Rejected::field(
            topic,
            "header.frame_id",
            format!("{:?}, expected {want:?} (the frame the configuration names for this topic)", h.frame_id),
        )),
        _ => Ok(()),
    }
}

/// Checks a stream's stamps do not go back in time: a message stamped before the last accepted
/// one (`last`, nanoseconds since the epoch; updated when accepted) is rejected.
pub fn check_order(topic: &str, h: &Header, last: &mut u64) -> Result<(), Rejected> {
    let t = stamp_nanos(h.stamp);
    if t < *last {
        return Err(Rejected::field(
            topic,
            "header.stamp",
            format!("{:.3} ms before the previous message's: out of order", (*last - t) as f64 / 1e6),
        ));
    }
    *last = t;
    Ok(())
}

/// A stamp from the system clock (ROS 2 stamps are wall-clock time on a real robot).
pub fn now_stamp() -> Time {
    let ns = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
    Time::from_nanos(ns)
}

/// Nanoseconds since the epoch of a stamp.
pub fn stamp_nanos(t: Time) -> u64 {
    u64::try_from(t.sec).unwrap_or(0) * 1_000_000_000 + u64::from(t.nanosec)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(p: [f64; 3], q: [f64; 4]) -> PoseStamped {
        PoseStamped { header: Header::default(), position: p, orientation: q }
    }

    #[test]
    fn poses_are_checked_field_by_field() {
        let l = Limits::default();
        assert!(validate_pose("t", &pose([0.3, 0.0, 0.4], [0.0, 0.0, 0.0, 1.0]), &l).is_ok());
        let e = validate_pose("t", &pose([f64::NAN, 0.0, 0.4], [0.0, 0.0, 0.0, 1.0]), &l).unwrap_err();
        assert_eq!(e, Rejected::field("t", "pose.position.x", "not finite (NaN)"));
        let e = validate_pose("t", &pose([0.0, 0.0, 5.0], [0.0, 0.0, 0.0, 1.0]), &l).unwrap_err();
        assert!(matches!(e, Rejected::Field { ref field, .. } if field == "pose.position.z"), "{e}");
        let e = validate_pose("t", &pose([0.0, 0.0, 0.4], [0.0, 0.0, 0.0, 0.0]), &l).unwrap_err();
        assert!(matches!(e, Rejected::Field { ref field, .. } if field == "pose.orientation"), "{e}");
    }

    #[test]
    fn frames_and_stamp_order_are_checked() {
        let mut h = Header { frame_id: "fr3_link0".into(), ..Header::default() };
        assert!(check_frame("t", &h, Some("fr3_link0")).is_ok());
        assert!(check_frame("t", &h, None).is_ok());
        let e = check_frame("t", &h, Some("world")).unwrap_err();
        assert!(matches!(e, Rejected::Field { ref field, .. } if field == "header.frame_id"), "{e}");
        let mut last = 0;
        h.stamp = Time { sec: 10, nanosec: 0 };
        assert!(check_order("t", &h, &mut last).is_ok());
        assert!(check_order("t", &h, &mut last).is_ok(), "an equal stamp is in order");
        h.stamp = Time { sec: 9, nanosec: 999_000_000 };
        let e = check_order("t", &h, &mut last).unwrap_err();
        assert!(matches!(e, Rejected::Field { ref field, .. } if field == "header.stamp"), "{e}");
        assert_eq!(last, 10_000_000_000, "a rejected stamp does not move the last one");
    }

    #[test]
    fn robot_states_stop_on_a_reflex_or_an_error() {
        let mut m = FrankaRobotState { robot_mode: 2, ..FrankaRobotState::default() };
        m.o_t_ee.orientation = [0.0, 0.0, 0.0, 1.0];
        let mode = validate_robot_state("t", &m).unwrap();
        assert_eq!((mode, robot_state_stop(mode, &m)), (RobotMode::Move, None));
        m.current_errors.first[6] = true;
        assert_eq!(robot_state_stop(mode, &m).as_deref(), Some("the robot reports errors: joint_reflex"));
        m.robot_mode = 4;
        let mode = validate_robot_state("t", &m).unwrap();
        assert_eq!(robot_state_stop(mode, &m).as_deref(), Some("the robot is in mode reflex (errors: joint_reflex)"));
        m.robot_mode = 9;
        assert!(matches!(validate_robot_state("t", &m), Err(Rejected::Field { field, .. }) if field == "robot_mode"));
        m.current_errors.rest[3] = true;
        assert_eq!(m.current_errors.active(), ["joint_reflex", "instability_detected"]);
    }

    #[test]
    fn type_names_map_between_ros_and_dds() {
        assert_eq!(types::dds_name(types::JOINT_STATE), "sensor_msgs::msg::dds_::JointState_");
        assert_eq!(
            types::ros_name_of_dds(&types::dds_name(types::FRANKA_ROBOT_STATE)),
            "franka_msgs/msg/FrankaRobotState"
        );
        assert_eq!(types::ros_name(types::STRING), "std_msgs/msg/String");
    }

    #[test]
    fn joint_states_images_and_joy_are_checked() {
        let l = Limits::default();
        let mut js = JointState { name: vec!["a".into()], position: vec![0.1], ..Default::default() };
        assert!(validate_joint_state("t", &js, &l).is_ok());
        js.velocity = vec![0.0, 1.0];
        assert!(
            matches!(validate_joint_state("t", &js, &l), Err(Rejected::Field { field, .. }) if field == "velocity")
        );
        js.velocity.clear();
        js.position = vec![100.0];
        assert!(
            matches!(validate_joint_state("t", &js, &l), Err(Rejected::Field { field, .. }) if field == "position[0]")
        );
        let im =
            Image { height: 2, width: 2, encoding: "rgb8".into(), step: 6, data: vec![0; 12], ..Default::default() };
        assert!(validate_image("t", &im).is_ok());
        let short = Image { data: vec![0; 11], ..im.clone() };
        assert!(matches!(validate_image("t", &short), Err(Rejected::Field { field, .. }) if field == "data"));
        let narrow = Image { step: 5, data: vec![0; 10], ..im };
        assert!(matches!(validate_image("t", &narrow), Err(Rejected::Field { field, .. }) if field == "step"));
        let joy = Joy { axes: vec![0.0, 2.0], ..Default::default() };
        assert!(matches!(validate_joy("t", &joy), Err(Rejected::Field { field, .. }) if field == "axes[1]"));
        let joy = Joy { buttons: vec![0, 3], ..Default::default() };
        assert!(matches!(validate_joy("t", &joy), Err(Rejected::Field { field, .. }) if field == "buttons[1]"));
        let tw = Twist { linear: Vector3 { x: f64::INFINITY, y: 0.0, z: 0.0 }, ..Default::default() };
        assert!(matches!(validate_twist("t", &tw, &l), Err(Rejected::Field { field, .. }) if field == "linear[0]"));
    }
}
