//! The `[ros2]` table a lab writes in a campaign's TOML (and `mulligan-sim-franka --ros2 FILE`
//! reads): the DDS domain and network, the control timing, every topic's name and QoS, the
//! frames, the teleoperation scales, the tracked objects and the cameras. Every key is optional
//! (an absent one keeps [`FrankaConfig::new`]'s default); every key is checked, and an error
//! names it (`ros2.qos.ee_pose.reliability`). [`Ros2Settings::franka`] turns the table into the
//! plugin's [`FrankaConfig`].

use std::collections::BTreeMap;
use std::net::IpAddr;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::config::{CameraTopic, DdsConfig, Durability, FrankaConfig, ObjectTopic, Reliability, TOPIC_KEYS};

/// A setting that is not valid, naming its key.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct SettingsError {
    /// The key, e.g. `ros2.topics.ee_pose`.
    pub field: String,
    /// What is wrong.
    pub problem: String,
}

fn bad(field: &str, problem: impl Into<String>) -> SettingsError {
    SettingsError { field: field.into(), problem: problem.into() }
}

/// The `[ros2]` table.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Settings {
    /// The DDS domain (`ROS_DOMAIN_ID`), 0..=232; default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub domain_id: Option<u16>,
    /// Bind to loopback (127.0.0.1) only: a simulated Franka node on this machine.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loopback: Option<bool>,
    /// Bind to the interfaces with these addresses only (default: every interface).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interfaces: Option<Vec<String>>,
    /// Milliseconds between control steps (default 50, i.e. 20 Hz).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_period_ms: Option<u64>,
    /// No robot state for longer than this (ms) while an episode runs stops the robot and aborts
    /// the episode (default 100).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_timeout_ms: Option<u64>,
    /// How long a reset waits for the operator's confirmation (s; default 600).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reset_timeout_s: Option<u64>,
    /// The table frame's origin in the robot base frame (m; default `[0, 0, 0]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table_in_base: Option<[f64; 3]>,
    /// The robot's base frame (default `fr3_link0`): the `frame_id` of the targets sent, and the
    /// one the measured end-effector pose and the objects' poses must carry.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_frame: Option<String>,
    /// The end-effector link (e.g. `fr3_hand_tcp`), checked against the robot state's
    /// `ee_t_k` frame when `topics.robot_state` is read (default: not checked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_effector_frame: Option<String>,
    /// Topic names by key (one of [`TOPIC_KEYS`]); absent keys keep franka_ros2's, spacenav's
    /// and Mulligan's defaults; `robot_state` is read only when given here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub topics: Option<BTreeMap<String, String>>,
    /// QoS by topic key ([`TOPIC_KEYS`], `objects`, `cameras`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qos: Option<BTreeMap<String, QosSettings>>,
    /// The SpaceMouse.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teleop: Option<TeleopSettings>,
    /// Read the placement's objects' poses (default `true`); `false`: no object-pose topics
    /// and none in the observation (a policy that sees the objects through cameras needs no
    /// motion capture).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_objects: Option<bool>,
    /// Pose topics (`geometry_msgs/PoseStamped`) by object name; the placement's objects not
    /// listed are on `/mocap/NAME/pose`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub objects: Option<BTreeMap<String, String>>,
    /// Cameras recorded into every episode's MCAP.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cameras: Option<Vec<CameraSettings>>,
}

/// One topic's QoS (`[ros2.qos.KEY]`); absent keys keep the topic's default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QosSettings {
    /// `reliable` or `best_effort`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reliability: Option<Reliability>,
    /// `volatile` or `transient_local`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub durability: Option<Durability>,
    /// Keep-last depth, 1..=10000.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<usize>,
}

/// `[ros2.teleop]`: how the SpaceMouse's twist becomes a motion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeleopSettings {
    /// Metres per control step at full deflection (default 0.025).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub linear_scale: Option<f64>,
    /// Radians per control step at full deflection (default 0.1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angular_scale: Option<f64>,
    /// Twist components below this count as no input (default 0.02).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadband: Option<f64>,
    /// An input keeps the operator in control this long (ms; default 150).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_ms: Option<u64>,
}

/// A camera (`[[ros2.cameras]]`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSettings {
    /// Its name in the recording (`/camera/NAME/image_raw`), `[A-Za-z0-9_]+`.
    pub name: String,
    /// Its topic.
    pub topic: String,
    /// `sensor_msgs/CompressedImage` rather than `sensor_msgs/Image`.
    #[serde(default)]
    pub compressed: bool,
    /// The `frame_id` its images carry (default: not checked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<String>,
}

/// `[A-Za-z0-9_]+`: an object's or a camera's name (observation layout, recorder topics).
fn plain_name(name: &str) -> bool {
    !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Checks `topic` is an absolute ROS 2 topic name.
fn check_topic(field: &str, topic: &str) -> Result<(), SettingsError> {
    if !topic.starts_with('/') {
        return Err(bad(field, format!("{topic:?} is not an absolute topic name (/a/b)")));
    }
    crate::transport::topic_name(topic).map(|_| ()).map_err(|e| bad(field, e.to_string()))
}

fn check_frame(field: &str, frame: &str) -> Result<(), SettingsError> {
    if frame.is_empty() || frame.chars().any(char::is_whitespace) {
        return Err(bad(field, format!("{frame:?} is not a frame id (non-empty, no spaces)")));
    }
    Ok(())
}

fn parse_address(i: usize, address: &str) -> Result<IpAddr, SettingsError> {
    address
        .parse()
        .map_err(|e| bad(&format!("ros2.interfaces[{i}]"), format!("{address:?} is not an IP address ({e})")))
}

impl Ros2Settings {
    /// Checks every key that does not depend on the task (see [`Ros2Settings::franka`] for the
    /// rest: object names against the placement, topics shared by two keys).
    pub fn check(&self) -> Result<(), SettingsError> {
        if let Some(d) = self.domain_id
            && d > 232
        {
            return Err(bad("ros2.domain_id", format!("must be in 0..=232, got {d}")));
        }
        if let Some(list) = &self.interfaces {
            if self.loopback == Some(true) {
                return Err(bad("ros2.interfaces", "give either loopback = true or interfaces, not both"));
            }
            for (i, address) in list.iter().enumerate() {
                parse_address(i, address)?;
            }
        }
        let in_range = |field: &str, v: Option<u64>, max: u64| match v {
            Some(v) if v == 0 || v > max => Err(bad(field, format!("must be in 1..={max}, got {v}"))),
            _ => Ok(()),
        };
        in_range("ros2.control_period_ms", self.control_period_ms, 1000)?;
        in_range("ros2.state_timeout_ms", self.state_timeout_ms, 60_000)?;
        in_range("ros2.reset_timeout_s", self.reset_timeout_s, 86_400)?;
        if let Some(t) = self.table_in_base
            && let Some(i) = t.iter().position(|v| !(v.is_finite() && v.abs() <= 10.0))
        {
            return Err(bad(
                &format!("ros2.table_in_base[{i}]"),
                format!("must be finite and within ±10 m, got {}", t[i]),
            ));
        }
        if let Some(frame) = &self.base_frame {
            check_frame("ros2.base_frame", frame)?;
        }
        if let Some(frame) = &self.end_effector_frame {
            check_frame("ros2.end_effector_frame", frame)?;
        }
        for (key, topic) in self.topics.iter().flatten() {
            let field = format!("ros2.topics.{key}");
            if !TOPIC_KEYS.contains(&key.as_str()) {
                return Err(bad(
                    &field,
                    format!("unknown topic key {key:?} (the keys are: {})", TOPIC_KEYS.join(", ")),
                ));
            }
            check_topic(&field, topic)?;
        }
        for (key, q) in self.qos.iter().flatten() {
            let field = format!("ros2.qos.{key}");
            if !TOPIC_KEYS.contains(&key.as_str()) && key != "objects" && key != "cameras" {
                return Err(bad(
                    &field,
                    format!("unknown topic key {key:?} (the keys are: {}, objects, cameras)", TOPIC_KEYS.join(", ")),
                ));
            }
            if let Some(d) = q.depth
                && !(1..=10_000).contains(&d)
            {
                return Err(bad(&format!("{field}.depth"), format!("must be in 1..=10000, got {d}")));
            }
        }
        if let Some(t) = &self.teleop {
            let scale = |field: &str, v: Option<f64>, max: f64| match v {
                Some(v) if !(v.is_finite() && v > 0.0 && v <= max) => {
                    Err(bad(field, format!("must be in (0, {max}], got {v}")))
                }
                _ => Ok(()),
            };
            scale("ros2.teleop.linear_scale", t.linear_scale, crate::msg::Limits::default().twist)?;
            scale("ros2.teleop.angular_scale", t.angular_scale, crate::msg::Limits::default().twist)?;
            if let Some(d) = t.deadband
                && !(d.is_finite() && (0.0..1.0).contains(&d))
            {
                return Err(bad("ros2.teleop.deadband", format!("must be in [0, 1), got {d}")));
            }
            in_range("ros2.teleop.hold_ms", t.hold_ms, 10_000)?;
        }
        if self.track_objects == Some(false)
            && let Some(name) = self.objects.iter().flatten().map(|(n, _)| n).next()
        {
            return Err(bad(
                &format!("ros2.objects.{name}"),
                "a pose topic, but ros2.track_objects = false reads no object poses",
            ));
        }
        for (name, topic) in self.objects.iter().flatten() {
            let field = format!("ros2.objects.{name}");
            if !plain_name(name) {
                return Err(bad(&field, format!("the object name {name:?} is not [A-Za-z0-9_]+")));
            }
            check_topic(&field, topic)?;
        }
        for (i, camera) in self.cameras.iter().flatten().enumerate() {
            if !plain_name(&camera.name) {
                return Err(bad(&format!("ros2.cameras[{i}].name"), format!("{:?} is not [A-Za-z0-9_]+", camera.name)));
            }
            if self.cameras.iter().flatten().take(i).any(|c| c.name == camera.name) {
                return Err(bad(&format!("ros2.cameras[{i}].name"), format!("{:?} is listed twice", camera.name)));
            }
            check_topic(&format!("ros2.cameras[{i}].topic"), &camera.topic)?;
            if let Some(frame) = &camera.frame {
                check_frame(&format!("ros2.cameras[{i}].frame"), frame)?;
            }
        }
        // Two keys on one topic, among the topics known without the task (its objects not
        // listed here are on their own `/mocap/NAME/pose`).
        let listed: Vec<String> = self.objects.iter().flatten().map(|(name, _)| name.clone()).collect();
        self.build(&listed).map(|_| ())
    }

    /// The plugin's settings for a task whose placements hold `objects` (names, in placement
    /// order: the observation layout's order; none when `track_objects = false`). Fails naming `ros2.objects.NAME` when an object
    /// topic is given for an object the placement does not have, and naming both keys when two
    /// topics are the same.
    pub fn franka(&self, objects: &[String]) -> Result<FrankaConfig, SettingsError> {
        self.check()?;
        self.build(objects)
    }

    /// [`Ros2Settings::franka`] without [`Ros2Settings::check`].
    fn build(&self, objects: &[String]) -> Result<FrankaConfig, SettingsError> {
        let domain = self.domain_id.unwrap_or(0);
        let mut dds = if self.loopback == Some(true) { DdsConfig::loopback(domain) } else { DdsConfig::new(domain) };
        if let Some(list) = &self.interfaces {
            dds.only_networks = list.iter().enumerate().map(|(i, a)| parse_address(i, a)).collect::<Result<_, _>>()?;
        }
        let mut c = FrankaConfig::new(dds);
        if let Some(ms) = self.control_period_ms {
            c.control_period = Duration::from_millis(ms);
        }
        if let Some(ms) = self.state_timeout_ms {
            c.state_timeout = Duration::from_millis(ms);
        }
        if let Some(s) = self.reset_timeout_s {
            c.reset_timeout = Duration::from_secs(s);
        }
        if let Some(t) = self.table_in_base {
            c.table_in_base = t;
        }
        if let Some(frame) = &self.base_frame {
            c.base_frame.clone_from(frame);
        }
        c.end_effector_frame.clone_from(&self.end_effector_frame);
        for (key, topic) in self.topics.iter().flatten() {
            if key == "robot_state" {
                c.topics.robot_state = Some(topic.clone());
            } else if let Some(slot) = c.topics.get_mut(key) {
                slot.clone_from(topic);
            }
        }
        for (key, q) in self.qos.iter().flatten() {
            if let Some(slot) = c.qos.get_mut(key) {
                slot.reliability = q.reliability.unwrap_or(slot.reliability);
                slot.durability = q.durability.unwrap_or(slot.durability);
                slot.depth = q.depth.unwrap_or(slot.depth);
            }
        }
        if let Some(t) = &self.teleop {
            c.linear_scale = t.linear_scale.unwrap_or(c.linear_scale);
            c.angular_scale = t.angular_scale.unwrap_or(c.angular_scale);
            c.deadband = t.deadband.unwrap_or(c.deadband);
            c.operator_hold = t.hold_ms.map_or(c.operator_hold, Duration::from_millis);
        }
        let topics = self.objects.clone().unwrap_or_default();
        let objects = if self.track_objects == Some(false) { &[][..] } else { objects };
        if let Some(name) = topics.keys().find(|n| !objects.contains(n)) {
            return Err(bad(
                &format!("ros2.objects.{name}"),
                format!("the task's placement has no object {name:?} (it has: {})", objects.join(", ")),
            ));
        }
        c.topics.objects = objects
            .iter()
            .map(|name| ObjectTopic {
                name: name.clone(),
                topic: topics.get(name).cloned().unwrap_or_else(|| object_topic(name)),
            })
            .collect();
        c.topics.cameras = self
            .cameras
            .iter()
            .flatten()
            .map(|cam| CameraTopic {
                name: cam.name.clone(),
                topic: cam.topic.clone(),
                compressed: cam.compressed,
                frame: cam.frame.clone(),
            })
            .collect();
        if let Some((first, second, topic)) = c.topics.duplicate() {
            let cameras = &c.topics.cameras;
            let field = |k: &str| match k.split_once('.') {
                Some(("cameras", name)) => {
                    format!("ros2.cameras[{}].topic", cameras.iter().position(|c| c.name == name).unwrap_or(0))
                }
                Some((group, name)) => format!("ros2.{group}.{name}"),
                None => format!("ros2.topics.{k}"),
            };
            return Err(bad(&field(&second), format!("{topic} is already the topic of {}", field(&first))));
        }
        Ok(c)
    }
}

/// The default pose topic of a tracked object: `/mocap/NAME/pose`.
pub fn object_topic(name: &str) -> String {
    format!("/mocap/{name}/pose")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Qos;

    fn settings(toml_text: &str) -> Result<Ros2Settings, String> {
        toml::from_str::<Ros2Settings>(toml_text).map_err(|e| e.message().to_owned())
    }

    fn field(toml_text: &str) -> String {
        settings(toml_text).expect("parses").franka(&["nut".into(), "peg".into()]).unwrap_err().field
    }

    #[test]
    fn topics_qos_frames_and_teleop_are_set_from_the_table() {
        let s = settings(
            "base_frame = \"panda_link0\"\nend_effector_frame = \"panda_hand_tcp\"\n\
             [topics]\nee_pose = \"/lab/pose\"\nrobot_state = \"/franka_robot_state_broadcaster/robot_state\"\n\
             [qos.ee_pose]\nreliability = \"reliable\"\ndurability = \"transient_local\"\ndepth = 3\n\
             [qos.objects]\nreliability = \"reliable\"\n\
             [teleop]\nlinear_scale = 0.01\nangular_scale = 0.05\ndeadband = 0.1\nhold_ms = 300\n\
             [[cameras]]\nname = \"wrist\"\ntopic = \"/wrist/image\"\nframe = \"wrist_optical\"\n",
        )
        .unwrap();
        let c = s.franka(&["nut".into()]).unwrap();
        assert_eq!((c.base_frame.as_str(), c.end_effector_frame.as_deref()), ("panda_link0", Some("panda_hand_tcp")));
        assert_eq!(c.topics.ee_pose, "/lab/pose");
        assert_eq!(c.topics.robot_state.as_deref(), Some("/franka_robot_state_broadcaster/robot_state"));
        assert_eq!(
            c.qos.ee_pose,
            Qos { reliability: Reliability::Reliable, durability: Durability::TransientLocal, depth: 3 }
        );
        assert_eq!(c.qos.objects.reliability, Reliability::Reliable);
        let defaults = FrankaConfig::new(DdsConfig::new(0));
        assert_eq!(c.qos.joint_states, defaults.qos.joint_states, "the others keep their defaults");
        assert_eq!(c.topics.joint_states, defaults.topics.joint_states);
        assert_eq!((c.linear_scale, c.angular_scale, c.deadband), (0.01, 0.05, 0.1));
        assert_eq!(c.operator_hold, Duration::from_millis(300));
        assert_eq!(c.topics.cameras[0].frame.as_deref(), Some("wrist_optical"));
        let keys: Vec<String> = c.endpoints().into_iter().map(|e| e.key).collect();
        assert_eq!(keys.len(), TOPIC_KEYS.len() + 2, "{keys:?}");
        // The defaults leave the robot state unread.
        assert_eq!(Ros2Settings::default().franka(&[]).unwrap().topics.robot_state, None);
    }

    #[test]
    fn bad_keys_and_values_are_named() {
        assert_eq!(field("[topics]\nee_pos = \"/x\"\n"), "ros2.topics.ee_pos");
        assert_eq!(field("[topics]\nee_pose = \"x\"\n"), "ros2.topics.ee_pose");
        assert_eq!(field("[qos.ee_pos]\ndepth = 2\n"), "ros2.qos.ee_pos");
        assert_eq!(field("[qos.ee_pose]\ndepth = 0\n"), "ros2.qos.ee_pose.depth");
        assert_eq!(field("[teleop]\nlinear_scale = 0.0\n"), "ros2.teleop.linear_scale");
        assert_eq!(field("[teleop]\ndeadband = 1.5\n"), "ros2.teleop.deadband");
        assert_eq!(field("[teleop]\nhold_ms = 0\n"), "ros2.teleop.hold_ms");
        assert_eq!(field("end_effector_frame = \"a b\"\n"), "ros2.end_effector_frame");
        assert_eq!(field("[[cameras]]\nname = \"w\"\ntopic = \"/w\"\nframe = \"\"\n"), "ros2.cameras[0].frame");
        // Unknown QoS names are the parser's errors, naming the value.
        let e = settings("[qos.ee_pose]\nreliability = \"reliabel\"\n").unwrap_err();
        assert!(e.contains("reliabel") && e.contains("best_effort"), "{e}");
        let e = settings("[qos.ee_pose]\ndurability = \"persistent\"\n").unwrap_err();
        assert!(e.contains("persistent") && e.contains("transient_local"), "{e}");
        let e = settings("[qos.ee_pose]\nhistory = 3\n").unwrap_err();
        assert!(e.contains("history"), "{e}");
    }

    #[test]
    fn two_keys_on_one_topic_are_refused_naming_both() {
        let s = settings("[topics]\nee_target = \"/franka_robot_state_broadcaster/current_pose\"\n").unwrap();
        let e = s.franka(&[]).unwrap_err();
        assert_eq!(e.field, "ros2.topics.ee_target");
        assert!(e.problem.contains("ros2.topics.ee_pose"), "{e}");
        let s = settings("[objects]\npeg = \"/joint_states\"\n").unwrap();
        let e = s.franka(&["nut".into(), "peg".into()]).unwrap_err();
        assert_eq!((e.field.as_str(), e.problem.contains("ros2.topics.joint_states")), ("ros2.objects.peg", true));
        let s = settings("[[cameras]]\nname = \"a\"\ntopic = \"/mocap/nut/pose\"\n").unwrap();
        assert_eq!(s.franka(&["nut".into()]).unwrap_err().field, "ros2.cameras[0].topic");
    }

    #[test]
    fn untracked_objects_have_no_topics_and_a_topic_for_one_is_refused() {
        let s = settings("track_objects = false\n[[cameras]]\nname = \"agentview\"\ntopic = \"/cam\"\n").unwrap();
        let c = s.franka(&["nut".into(), "peg".into()]).unwrap();
        assert!(c.topics.objects.is_empty(), "{:?}", c.topics.objects);
        assert_eq!(c.topics.cameras.len(), 1);
        assert_eq!(field("track_objects = false\n[objects]\nnut = \"/n\"\n"), "ros2.objects.nut");
        let tracked = settings("track_objects = true\n").unwrap().franka(&["nut".into()]).unwrap();
        assert_eq!(tracked.topics.objects[0].topic, "/mocap/nut/pose");
    }
}
