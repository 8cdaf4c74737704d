//! The plugin's settings: DDS domain and network interfaces, topic names (franka_ros2's and
//! spacenav's by default), QoS per topic, frames, and the safety and teleoperation limits.
//! (What a lab writes in a campaign's `[ros2]` table, and how it becomes this, is
//! [`crate::settings`].)

use std::net::IpAddr;
use std::time::Duration;

use ros2_client::QosProfile;
use ros2_client::qos::{History, WhenFull};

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

/// Reliability of a topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reliability {
    /// Lost samples are resent (a reader asking for it matches reliable writers only).
    Reliable,
    /// Samples may be dropped (a reader asking for it matches reliable and best-effort writers).
    BestEffort,
}

impl Reliability {
    /// Its name in the configuration (`reliable`, `best_effort`).
    pub fn as_str(self) -> &'static str {
        match self {
            Reliability::Reliable => "reliable",
            Reliability::BestEffort => "best_effort",
        }
    }
}

/// Durability of a topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Durability {
    /// Late joiners get nothing old (what franka_ros2's publishers offer).
    Volatile,
    /// Late joiners get the writer's last samples (a reader asking for it matches such writers
    /// only).
    TransientLocal,
}

impl Durability {
    /// Its name in the configuration (`volatile`, `transient_local`).
    pub fn as_str(self) -> &'static str {
        match self {
            Durability::Volatile => "volatile",
            Durability::TransientLocal => "transient_local",
        }
    }
}

/// The QoS of one topic: reliability, durability, keep-last depth.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Reliability.
    pub reliability: Reliability,
    /// Durability.
    pub durability: Durability,
    /// Keep-last depth.
    pub depth: usize,
}

impl Qos {
    const fn new(reliability: Reliability, depth: usize) -> Self {
        Qos { reliability, durability: Durability::Volatile, depth }
    }

    /// The ros2-client profile.
    pub fn profile(self) -> QosProfile {
        let p = QosProfile::subscription_default()
            .durability(match self.durability {
                Durability::Volatile => ros2_client::qos::Durability::Volatile,
                Durability::TransientLocal => ros2_client::qos::Durability::TransientLocal,
            })
            .history(History::KeepLast { depth: self.depth.max(1) });
        match self.reliability {
            Reliability::Reliable => p.reliability_reliable(WhenFull::Wait(Duration::from_millis(20))),
            Reliability::BestEffort => p.reliability_best_effort(),
        }
    }
}

/// The QoS of every topic. Readers of the robot's state are best effort and volatile: they match
/// franka_ros2's publishers (`SystemDefaultsQoS`: reliable, volatile) and any best-effort one,
/// and a late sample is dropped rather than waited for. Commands and operator texts are
/// reliable.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QosConfig {
    /// `joint_states` (read).
    pub joint_states: Qos,
    /// `ee_pose` (read).
    pub ee_pose: Qos,
    /// `robot_state` (read, when configured).
    pub robot_state: Qos,
    /// `gripper_state` (read).
    pub gripper_state: Qos,
    /// `ee_target` (written).
    pub ee_target: Qos,
    /// `gripper_command` (written).
    pub gripper_command: Qos,
    /// `spacemouse_twist` (read).
    pub spacemouse_twist: Qos,
    /// `spacemouse_joy` (read).
    pub spacemouse_joy: Qos,
    /// `operator_events` (read; written by an operator UI).
    pub operator_events: Qos,
    /// `reset_request` (written; read by an operator UI).
    pub reset_request: Qos,
    /// `status` (written).
    pub status: Qos,
    /// Every tracked object's pose topic (read).
    pub objects: Qos,
    /// Every camera topic (read).
    pub cameras: Qos,
}

impl Default for QosConfig {
    fn default() -> Self {
        let state = Qos::new(Reliability::BestEffort, 16);
        let command = Qos::new(Reliability::Reliable, 8);
        let teleop = Qos::new(Reliability::BestEffort, 8);
        let events = Qos::new(Reliability::Reliable, 64);
        QosConfig {
            joint_states: state,
            ee_pose: state,
            robot_state: state,
            gripper_state: state,
            ee_target: command,
            gripper_command: command,
            spacemouse_twist: teleop,
            spacemouse_joy: teleop,
            operator_events: events,
            reset_request: events,
            status: events,
            objects: state,
            cameras: state,
        }
    }
}

impl QosConfig {
    /// The QoS of the topic [`Topics`] names `key` (one of [`TOPIC_KEYS`], `objects` or
    /// `cameras`).
    pub fn get_mut(&mut self, key: &str) -> Option<&mut Qos> {
        Some(match key {
            "joint_states" => &mut self.joint_states,
            "ee_pose" => &mut self.ee_pose,
            "robot_state" => &mut self.robot_state,
            "gripper_state" => &mut self.gripper_state,
            "ee_target" => &mut self.ee_target,
            "gripper_command" => &mut self.gripper_command,
            "spacemouse_twist" => &mut self.spacemouse_twist,
            "spacemouse_joy" => &mut self.spacemouse_joy,
            "operator_events" => &mut self.operator_events,
            "reset_request" => &mut self.reset_request,
            "status" => &mut self.status,
            "objects" => &mut self.objects,
            "cameras" => &mut self.cameras,
            _ => return None,
        })
    }

    /// The QoS of `key` (see [`QosConfig::get_mut`]).
    pub fn get(&self, key: &str) -> Option<Qos> {
        let mut copy = *self;
        copy.get_mut(key).map(|q| *q)
    }
}

/// The keys of the topics with a fixed role, as `[ros2.topics]` and `[ros2.qos]` name them.
pub const TOPIC_KEYS: [&str; 11] = [
    "joint_states",
    "ee_pose",
    "robot_state",
    "gripper_state",
    "ee_target",
    "gripper_command",
    "spacemouse_twist",
    "spacemouse_joy",
    "operator_events",
    "reset_request",
    "status",
];

/// A camera to record.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraTopic {
    /// Its name for the recorder (`[A-Za-z0-9_]+`).
    pub name: String,
    /// Its topic.
    pub topic: String,
    /// `sensor_msgs/CompressedImage` (else `sensor_msgs/Image`).
    pub compressed: bool,
    /// The `header.frame_id` its images must carry (`None`: any).
    pub frame: Option<String>,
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
    /// `franka_msgs/FrankaRobotState` (franka_robot_state_broadcaster's `robot_state`): when
    /// set, the robot's mode and errors are watched (a reflex or a user stop stops the episode).
    /// Default: not read.
    pub robot_state: Option<String>,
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
            robot_state: None,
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

impl Topics {
    /// The topic [`TOPIC_KEYS`] names `key` (`robot_state` only when set).
    pub fn get_mut(&mut self, key: &str) -> Option<&mut String> {
        Some(match key {
            "joint_states" => &mut self.joint_states,
            "ee_pose" => &mut self.ee_pose,
            "robot_state" => return self.robot_state.as_mut(),
            "gripper_state" => &mut self.gripper_state,
            "ee_target" => &mut self.ee_target,
            "gripper_command" => &mut self.gripper_command,
            "spacemouse_twist" => &mut self.spacemouse_twist,
            "spacemouse_joy" => &mut self.spacemouse_joy,
            "operator_events" => &mut self.operator_events,
            "reset_request" => &mut self.reset_request,
            "status" => &mut self.status,
            _ => return None,
        })
    }

    /// Every topic with the key that names it (`ee_pose`, `objects.nut`, `cameras.wrist`), in
    /// [`TOPIC_KEYS`] order, then the objects, then the cameras.
    pub fn all(&self) -> Vec<(String, String)> {
        let mut copy = self.clone();
        let mut out: Vec<(String, String)> =
            TOPIC_KEYS.iter().filter_map(|k| copy.get_mut(k).map(|t| ((*k).to_owned(), t.clone()))).collect();
        out.extend(self.objects.iter().map(|o| (format!("objects.{}", o.name), o.topic.clone())));
        out.extend(self.cameras.iter().map(|c| (format!("cameras.{}", c.name), c.topic.clone())));
        out
    }

    /// The first topic two keys share, as `(first key, second key, topic)`.
    pub fn duplicate(&self) -> Option<(String, String, String)> {
        let all = self.all();
        all.iter().enumerate().find_map(|(i, (k, t))| {
            all[..i].iter().find(|(_, u)| u == t).map(|(first, _)| (first.clone(), k.clone(), t.clone()))
        })
    }
}

/// Whether the plugin reads or writes a topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// It subscribes.
    Read,
    /// It publishes.
    Write,
}

/// One topic of the plugin's contract: its key, name, type, direction and QoS.
#[derive(Clone, Debug, PartialEq)]
pub struct Endpoint {
    /// `ee_pose`, `objects.nut`, `cameras.wrist`, ...
    pub key: String,
    /// The ROS 2 name.
    pub topic: String,
    /// `(package, type)`.
    pub ty: (&'static str, &'static str),
    /// Read or written.
    pub direction: Direction,
    /// Its QoS.
    pub qos: Qos,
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
    /// `frame_id` of the targets the plugin publishes, and the one the measured end-effector
    /// pose and the tracked objects' poses must carry (anything else is rejected: a pose in
    /// another frame would be read as if it were in this one).
    pub base_frame: String,
    /// The end-effector link the measured pose is of (franka_ros2: `fr3_hand_tcp`); checked
    /// against `robot_state`'s `ee_t_k.header.frame_id` when that topic is read.
    pub end_effector_frame: Option<String>,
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
    /// Every topic the plugin reads or writes, in [`Topics::all`]'s order.
    pub fn endpoints(&self) -> Vec<Endpoint> {
        use crate::msg::types::*;
        use Direction::*;
        let t = &self.topics;
        t.all()
            .into_iter()
            .filter_map(|(key, topic)| {
                let (ty, direction) = match key.as_str() {
                    "joint_states" | "gripper_state" => (JOINT_STATE, Read),
                    "ee_pose" => (POSE_STAMPED, Read),
                    "robot_state" => (FRANKA_ROBOT_STATE, Read),
                    "ee_target" => (POSE_STAMPED, Write),
                    "gripper_command" => (JOINT_STATE, Write),
                    "spacemouse_twist" => (TWIST, Read),
                    "spacemouse_joy" => (JOY, Read),
                    "operator_events" => (STRING, Read),
                    "reset_request" | "status" => (STRING, Write),
                    k if k.starts_with("objects.") => (POSE_STAMPED, Read),
                    k => {
                        let compressed = t.cameras.iter().any(|c| format!("cameras.{}", c.name) == k && c.compressed);
                        (if compressed { COMPRESSED_IMAGE } else { IMAGE }, Read)
                    }
                };
                // `objects.nut` → the `objects` QoS (every key of `all` has one).
                let qos = self.qos.get(key.split('.').next().unwrap_or(&key))?;
                Some(Endpoint { key, topic, ty, direction, qos })
            })
            .collect()
    }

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
            end_effector_frame: None,
            gripper_open_width: 0.08,
            gripper_force: 20.0,
            limits: Limits::default(),
            record_queue: 1 << 16,
        }
    }
}
