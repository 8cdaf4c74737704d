//! The ROS 2 messages the plugin and the simulated Franka node exchange, and their validation.
//!
//! The recorded ones (`sensor_msgs/JointState`, `geometry_msgs/PoseStamped`, `sensor_msgs/Image`,
//! `sensor_msgs/CompressedImage`, `std_msgs/Header`, `builtin_interfaces/Time`) are the store's
//! ([`mulligan_store::cdr`]), whose serde derives follow the ROS 2 field order; the ones only
//! the plugin reads (`geometry_msgs/Twist`, `sensor_msgs/Joy`, `std_msgs/String`) are here.
//!
//! Every message from the network goes through a `validate_*` function before anything uses it:
//! a decode failure or a field out of range becomes a [`Rejected`] that names the topic and the
//! field, is logged and counted, and is never executed.

use serde::{Deserialize, Serialize};

pub use mulligan_store::cdr::{CompressedImage, Header, Image, JointState, PoseStamped, Time};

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
