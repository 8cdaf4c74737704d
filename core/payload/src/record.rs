//! The records of an episode, as a robot plugin and the runner hand them to the recorder: what
//! the policy saw and did and who acted, the stages, interventions and counterfactual marks, and
//! the robot's own messages and camera frames. The recorder (`mulligan-store`) writes one MCAP
//! channel per kind; training reads them back.

use mulligan_core::episode::FrameSource;
use serde::Serialize;

use crate::cdr::{CompressedImage, Image, JointState, PoseStamped};

/// A camera stream.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Camera {
    /// Its name (`[A-Za-z0-9_]+`), part of the topic.
    pub name: String,
    /// Whether it records `CompressedImage` (else `Image`).
    pub compressed: bool,
}

impl Camera {
    /// The camera's topic.
    pub fn topic(&self) -> String {
        if self.compressed {
            format!("/camera/{}/image_raw/compressed", self.name)
        } else {
            format!("/camera/{}/image_raw", self.name)
        }
    }
}

/// The camera a recording topic carries and whether its frames are compressed (the inverse of
/// [`Camera::topic`]).
pub fn camera_of_topic(topic: &str) -> Option<(&str, bool)> {
    let rest = topic.strip_prefix("/camera/")?;
    if let Some(name) = rest.strip_suffix("/image_raw/compressed") {
        Some((name, true))
    } else {
        rest.strip_suffix("/image_raw").map(|name| (name, false))
    }
}

/// A stage event's type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StageEventKind {
    /// The stage started.
    Enter,
    /// The stage was completed.
    Complete,
    /// The stage failed.
    Fail,
}

/// One record for the episode file. `step` is the control step (frame index).
#[derive(Clone, Debug, PartialEq)]
pub enum Record {
    /// The observation vector the policy saw.
    Observation {
        /// Frame.
        step: u64,
        /// Values.
        values: Vec<f64>,
    },
    /// The executed action and who produced it (one per frame: this is what counts frames).
    Action {
        /// Frame.
        step: u64,
        /// Human or policy.
        source: FrameSource,
        /// Values.
        values: Vec<f64>,
    },
    /// The policy's proposed action chunk and the best-of-N scores of its candidates.
    ActionChunk {
        /// Frame.
        step: u64,
        /// The chosen chunk, one action per row.
        chunk: Vec<Vec<f64>>,
        /// Scores of the N candidates.
        bon_scores: Vec<f64>,
        /// Index of the chosen candidate.
        chosen: u32,
    },
    /// A task stage event.
    Stage {
        /// Frame.
        step: u64,
        /// Stage name.
        stage: String,
        /// What happened.
        event: StageEventKind,
    },
    /// The operator took over (`start = true`) or handed back.
    Intervention {
        /// Frame.
        step: u64,
        /// Start or stop.
        start: bool,
    },
    /// Marks the point from which a counterfactual demonstration starts.
    Counterfactual {
        /// Frame.
        step: u64,
        /// Free text.
        note: String,
    },
    /// Robot joint state.
    JointState(JointState),
    /// End-effector pose (measured).
    Pose(PoseStamped),
    /// Commanded end-effector target.
    PoseCommand(PoseStamped),
    /// Gripper command, as a `sensor_msgs/JointState`: `name` the gripper joint(s), `position`
    /// the commanded opening width in m, `velocity` the speed and `effort` the force limit in N
    /// when the robot takes them (else empty).
    GripperCommand(JointState),
    /// A raw frame of camera `camera` (index into the recorder's cameras, `RecorderOptions::cameras`).
    Image {
        /// Camera index.
        camera: usize,
        /// The frame.
        image: Image,
    },
    /// A compressed frame of camera `camera`.
    CompressedImage {
        /// Camera index.
        camera: usize,
        /// The frame.
        image: CompressedImage,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cameras_topic_names_it_back() {
        for compressed in [false, true] {
            let c = Camera { name: "eye_in_hand".into(), compressed };
            assert_eq!(camera_of_topic(&c.topic()), Some(("eye_in_hand", compressed)));
        }
        assert_eq!(camera_of_topic("/mulligan/observation"), None);
        assert_eq!(camera_of_topic("/camera/wrist/depth"), None);
    }
}
