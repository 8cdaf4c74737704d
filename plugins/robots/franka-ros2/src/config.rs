//! The plugin's settings: DDS domain and network interfaces, topic names (franka_ros2's and
//! spacenav's by default), QoS per topic group, and the safety and teleoperation limits.

use std::net::IpAddr;
use std::time::Duration;

use ros2_client::QosProfile;
use ros2_client::qos::{Durability, History, WhenFull};

use crate::msg::Limits;

/// Where the DDS participant lives.
#[derive(Clone, Debug, PartialEq)]
pub struct DdsConfig {
    /// The DDS domain (`ROS_DOMAIN_ID`), 0–232.
    pub domain_id: u16,
    /// Restrict the participant to the interfaces with these addresses (tests: `127.0.0.1`);
    /// empty = every interface.
    pub only_networks: Vec<IpAddr>,
    /// The node's namespace, e.g. `/`.
    pub namespace: String,
    /// The node's name.
    pub node_name: String,
}

impl DdsConfig {
    /// Domain `domain_id` on every interface, node `/mulligan_runner`.
    pub fn new(domain_id: u16) -> Self {
        DdsConfig { domain_id, only_networks: Vec::new(), namespace: "/".into(), node_name: "mulligan_runner".into() }
    }

    /// The same on loopback only.
    pub fn loopback(domain_id: u16) -> Self {
        DdsConfig { only_networks: vec![IpAddr::from([127, 0, 0, 1])], ..DdsConfig::new(domain_id) }
    }
}

/// Reliability of a topic group.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reliability {
    /// Lost samples are resent (matches reliable writers only, when reading).
    Reliable,
    /// Samples may be dropped (reads from reliable and best-effort writers alike).
    BestEffort,
}

/// The QoS of one topic group.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Reliability.
    pub reliability: Reliability,
    /// Keep-last depth.
    pub depth: usize,
}

impl Qos {
    /// The ros2-client profile (volatile durability).
    pub fn profile(self) -> QosProfile {
        let p = QosProfile::subscription_default()
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: self.depth.max(1) });
        match self.reliability {
            Reliability::Reliable => p.reliability_reliable(WhenFull::Wait(Duration::from_millis(20))),
            Reliability::BestEffort => p.reliability_best_effort(),
        }
    }
}

/// QoS per topic group.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QosConfig {
    /// Robot state, object poses and cameras (read).
    pub state: Qos,
    /// End-effector targets and gripper commands (written).
    pub command: Qos,
    /// The SpaceMouse (read).
    pub teleop: Qos,
    /// Operator events, reset requests and the runner's status (both ways).
    pub events: Qos,
}

impl Default for QosConfig {
    fn default() -> Self {
        QosConfig {
            state: Qos { reliability: Reliability::BestEffort, depth: 16 },
            command: Qos { reliability: Reliability::Reliable, depth: 8 },
            teleop: Qos { reliability: Reliability::BestEffort, depth: 8 },
            events: Qos { reliability: Reliability::Reliable, depth: 64 },
        }
    }
}

/// A camera to record.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraTopic {
    /// Its name for the recorder (`[A-Za-z0-9_]+`).
    pub name: String,
    /// Its topic.
    pub topic: String,
    /// `sensor_msgs/CompressedImage` (else `sensor_msgs/Image`).
    pub compressed: bool,
}

/// An object whose pose a tracker (motion capture, a pose estimator, the simulator) publishes
/// as `geometry_msgs/PoseStamped`; appended to the observation.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObjectTopic {
    /// Its name in the observation layout (`NAME.x`, …).
    pub name: String,
    /// Its topic.
    pub topic: String,
}

/// Topic names. Defaults: franka_ros2 (`joint_state_broadcaster`,
/// `franka_robot_state_broadcaster`, `franka_gripper`), spacenav, and Mulligan's own.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Topics {
    /// `sensor_msgs/JointState` of the arm.
    pub joint_states: String,
    /// `geometry_msgs/PoseStamped`: the measured end-effector pose.
    pub ee_pose: String,
    /// `sensor_msgs/JointState` of the gripper's fingers (width = sum of their positions).
    pub gripper_state: String,
    /// `geometry_msgs/PoseStamped`: the Cartesian controller's target.
    pub ee_target: String,
    /// `sensor_msgs/JointState`: the gripper command (the recorder's convention: `position` the
    /// opening width in m, `effort` the force limit in N). A franka_gripper action bridge (or the
    /// simulator) turns it into `franka_msgs/action/Move` / `Grasp` goals.
    pub gripper_command: String,
    /// `geometry_msgs/Twist` from spacenav.
    pub spacemouse_twist: String,
    /// `sensor_msgs/Joy` from spacenav.
    pub spacemouse_joy: String,
    /// `std_msgs/String`: operator events (see [`crate::events`]).
    pub operator_events: String,
    /// `std_msgs/String`: reset requests (JSON, see [`crate::events`]).
    pub reset_request: String,
    /// `std_msgs/String`: the runner's status (`stop REASON` when it stops for safety).
    pub status: String,
    /// Tracked objects.
    pub objects: Vec<ObjectTopic>,
    /// Cameras.
    pub cameras: Vec<CameraTopic>,
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            joint_states: "/joint_states".into(),
            ee_pose: "/franka_robot_state_broadcaster/current_pose".into(),
            gripper_state: "/franka_gripper/joint_states".into(),
            ee_target: "/cartesian_impedance_controller/equilibrium_pose".into(),
            gripper_command: "/mulligan/gripper/command".into(),
            spacemouse_twist: "/spacenav/twist".into(),
            spacemouse_joy: "/spacenav/joy".into(),
            operator_events: "/mulligan/operator/events".into(),
            reset_request: "/mulligan/reset_request".into(),
            status: "/mulligan/runner/status".into(),
            objects: Vec::new(),
            cameras: Vec::new(),
        }
    }
}

/// Everything the plugin needs.
#[derive(Clone, Debug, PartialEq)]
pub struct FrankaConfig {
    /// The DDS participant.
    pub dds: DdsConfig,
    /// Topic names.
    pub topics: Topics,
    /// QoS.
    pub qos: QosConfig,
    /// Seconds between control steps.
    pub control_period: Duration,
    /// No robot state for longer than this while an episode runs → stop (default 100 ms).
    pub state_timeout: Duration,
    /// How long [`crate::FrankaRos2`]'s reset waits for `reset_confirmed` and a fresh state.
    pub reset_timeout: Duration,
    /// A SpaceMouse input keeps the operator in control this long after it arrived.
    pub operator_hold: Duration,
    /// Twist components below this count as no input (spacenav's zero offset).
    pub deadband: f64,
    /// Metres per control step for a full-scale (1.0) linear twist.
    pub linear_scale: f64,
    /// Radians per control step for a full-scale angular twist.
    pub angular_scale: f64,
    /// The table frame's origin in the robot base frame (m; the frames are taken as parallel):
    /// observations are reported in the table frame, targets sent in the base frame.
    pub table_in_base: [f64; 3],
    /// `frame_id` of the targets the plugin publishes.
    pub base_frame: String,
    /// Gripper opening width when fully open (m) and the force limit when closing (N).
    pub gripper_open_width: f64,
    /// The gripper's force limit (N).
    pub gripper_force: f64,
    /// Message limits.
    pub limits: Limits,
    /// Largest number of robot-state and camera messages kept for the recorder between two
    /// [`crate::FrankaRos2::take_records`] calls (the oldest are dropped and counted beyond it).
    pub record_queue: usize,
}

impl FrankaConfig {
    /// Defaults on DDS domain `domain_id`.
    pub fn new(dds: DdsConfig) -> Self {
        FrankaConfig {
            dds,
            topics: Topics::default(),
            qos: QosConfig::default(),
            control_period: Duration::from_millis(50),
            state_timeout: Duration::from_millis(100),
            reset_timeout: Duration::from_secs(600),
            operator_hold: Duration::from_millis(150),
            deadband: 0.02,
            linear_scale: 0.025,
            angular_scale: 0.1,
            table_in_base: [0.0; 3],
            base_frame: "fr3_link0".into(),
            gripper_open_width: 0.08,
            gripper_force: 20.0,
            limits: Limits::default(),
            record_queue: 1 << 16,
        }
    }
}
