//! The robot a campaign's episodes run on, chosen by the configuration's `robot`:
//!
//! - `mujoco-sim`: a fresh [`SimRobot`] per episode, seeded by the episode (its operator's
//!   variation) and cut off at the campaign's horizon — exactly what the runner always built, so
//!   simulated campaigns resume bit for bit; with `[[sim.cameras]]` it renders them at every step
//!   and they are recorded as `sensor_msgs/Image` (`rgb8`) on `/camera/NAME/image_raw`.
//! - `franka-ros2`: one [`FrankaRos2`] per `mulligan campaign run`, created at the first episode
//!   (it joins the DDS domain and subscribes to the tracked objects of the task's placement, in
//!   placement order) and reused by every later one. The runner cuts an episode off after the
//!   campaign's `horizon_steps` as the simulator does (the robot holds its pose); the robot
//!   state, camera frames and commands it hands over are recorded into the episode's MCAP.
//!
//! Both are driven through the same [`Robot`] trait; [`EpisodeRobot`] adds the records a robot
//! produces besides its steps.

use std::time::Duration;

use mulligan_core::task::{Placement, TaskInfo, TaskOutcome};
use mulligan_franka_ros2::FrankaRos2;
use mulligan_mujoco_sim::camera::CameraSpec;
use mulligan_mujoco_sim::scene::Arm;
use mulligan_mujoco_sim::{SimConfig, SimRobot};
use mulligan_robot::{Action, EpisodePurpose, FrameSource, Observation, OperatorEvent, Robot, RobotError, Step};
use mulligan_store::cdr::{Header, Image, Time};
use mulligan_store::recorder::{Camera, Record};

use super::config::{self, Config};
use super::external::External;
use crate::Context;
use crate::Failure;

/// A robot for one episode: the [`Robot`] trait, and what the runner records besides the steps.
pub trait EpisodeRobot: Robot {
    /// Robot-state, camera and command records since the last call, with their log times
    /// (nanoseconds since the episode started), in arrival order.
    fn take_records(&mut self) -> Vec<(u64, Record)> {
        Vec::new()
    }

    /// The cameras the recorder declares (what [`Record::Image`] indices refer to).
    fn recorder_cameras(&self) -> Vec<Camera> {
        Vec::new()
    }

    /// Whether the operator labels the outcome (a real robot: `success` or `failure STAGE` from
    /// the operator's UI) rather than the physics through stage events (the simulator).
    fn operator_labels(&self) -> bool {
        false
    }

    /// Waits up to `timeout` for the operator's label of an episode that ended without one (an
    /// [`OperatorEvent::Outcome`] follows in [`Robot::take_operator_events`]); `None` if none came.
    fn wait_for_outcome(&mut self, _timeout: Duration) -> Option<TaskOutcome> {
        None
    }

    /// How long the campaign waits for the operator's label before it stops.
    fn label_timeout(&self) -> Duration {
        Duration::from_secs(600)
    }

    /// What the robot's side refused or lost during this episode.
    fn health(&self) -> RobotHealth {
        RobotHealth::default()
    }

    /// Why the episode was called off at its reset (by the lab's code, for an external robot):
    /// nothing is recorded and the episode is offered again.
    fn aborted(&self) -> Option<&str> {
        None
    }

    /// The episode ran with no frames to record (an external robot's episode reported without
    /// its recording): the loop records none and takes the operator's label.
    fn frameless(&self) -> bool {
        false
    }
}

/// Messages a robot plugin rejected (undecodable, out of range, wrong frame, out of order) and
/// records it dropped (nobody took them in time) during one episode.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RobotHealth {
    /// Messages rejected.
    pub rejected: u64,
    /// Robot-state and camera records dropped before the recorder took them.
    pub dropped_records: u64,
    /// The last rejection, for people.
    pub last_rejection: Option<String>,
}

/// The simulator records nothing besides its steps.
impl EpisodeRobot for SimRobot {
    fn take_records(&mut self) -> Vec<(u64, Record)> {
        let cameras = self.cameras().to_vec();
        self.take_frames()
            .into_iter()
            .filter_map(|f| {
                let spec = cameras.get(f.camera)?;
                let ns = (f.time.max(0.0) * 1e9) as u64;
                let image = Image {
                    header: Header { stamp: Time::from_nanos(ns), frame_id: spec.name.clone() },
                    height: spec.height,
                    width: spec.width,
                    encoding: "rgb8".into(),
                    is_bigendian: false,
                    step: spec.width * 3,
                    data: f.rgb,
                };
                Some((ns, Record::Image { camera: f.camera, image }))
            })
            .collect()
    }

    fn recorder_cameras(&self) -> Vec<Camera> {
        self.cameras().iter().map(|c| Camera { name: c.name.clone(), compressed: false }).collect()
    }
}

/// The robots of one run of a campaign.
pub struct Robots {
    horizon: u64,
    kind: Kind,
}

enum Kind {
    /// The simulator with this arm, rendering these cameras (`[sim]`).
    Sim { arm: Arm, cameras: Vec<CameraSpec> },
    /// The lab's own code, through the API.
    External(External),
    /// The plugin (boxed: it is large) with the objects it tracks, once created.
    Ros2 { config: Box<super::config::Ros2Config>, plugin: Option<Box<(FrankaRos2, Vec<String>)>> },
}

impl Robots {
    /// The robots `config` asks for, once they can run the task `info`; nothing is connected yet.
    pub fn new(config: &Config, info: &TaskInfo) -> Result<Self, Failure> {
        let kind = match config.robot {
            config::Robot::MujocoSim => {
                mulligan_mujoco_sim::check_task(info).or_input(|| "task")?;
                let mut cameras = Vec::new();
                for (i, c) in config.sim.iter().flat_map(|s| &s.cameras).enumerate() {
                    let spec = CameraSpec { name: c.name.clone(), width: c.width, height: c.height };
                    spec.check().map_err(|e| Failure::input(format!("sim.cameras[{i}]: {e}")))?;
                    cameras.push(spec);
                }
                let arm = match config.sim.as_ref().map(|s| s.arm).unwrap_or_default() {
                    config::SimArm::Floating => Arm::Floating,
                    config::SimArm::Panda => {
                        mulligan_mujoco_sim::panda::assets_dir().or_input(|| "sim.arm")?;
                        Arm::Panda
                    }
                };
                Kind::Sim { arm, cameras }
            }
            config::Robot::FrankaRos2 => {
                Kind::Ros2 { config: Box::new(config.ros2.clone().unwrap_or_default()), plugin: None }
            }
            config::Robot::External => Kind::External(External::new(info)),
        };
        Ok(Robots { horizon: config.horizon_steps, kind })
    }

    /// The API of an external robot, which the console's server serves.
    pub fn external(&self) -> Option<&External> {
        match &self.kind {
            Kind::External(api) => Some(api),
            _ => None,
        }
    }

    /// The robot for an episode with seed `seed` (the simulator's operator variation) at
    /// `placement`.
    pub fn episode(&mut self, seed: u64, placement: &Placement) -> Result<Box<dyn EpisodeRobot + '_>, Failure> {
        let horizon = self.horizon;
        match &mut self.kind {
            Kind::Sim { arm, cameras } => Ok(Box::new(
                SimRobot::new(SimConfig { seed, horizon, ..SimConfig::for_arm(*arm) })
                    .with_cameras(cameras.clone())
                    .or_other(|| "sim.cameras")?,
            )),
            Kind::External(_) => {
                Err(Failure::other("an external episode is made with what it is (ExternalEpisode::new)"))
            }
            Kind::Ros2 { config, plugin } => {
                let objects: Vec<String> = placement.objects.iter().map(|o| o.name.clone()).collect();
                if plugin.is_none() {
                    let settings = config.franka(&objects).or_input(|| "config")?;
                    let robot = FrankaRos2::new(settings).or_other(|| "the Franka over ROS 2")?;
                    *plugin = Some(Box::new((robot, objects.clone())));
                }
                let Some((robot, tracked)) = plugin.as_deref_mut() else {
                    return Err(Failure::other("the Franka over ROS 2 was not created"));
                };
                if *tracked != objects {
                    return Err(Failure::other(format!(
                        "the placement's objects [{}] are not the ones the Franka tracks [{}]",
                        objects.join(", "),
                        tracked.join(", ")
                    )));
                }
                let before = (robot.rejections().count, robot.dropped_records());
                Ok(Box::new(Ros2Episode { robot, horizon, before }))
            }
        }
    }
}

/// The Franka for one episode, cut off after `horizon` steps.
struct Ros2Episode<'a> {
    robot: &'a mut FrankaRos2,
    horizon: u64,
    /// The plugin's rejection and dropped-record counts when the episode began.
    before: (u64, u64),
}

impl Robot for Ros2Episode<'_> {
    fn observation_layout(&self) -> &[String] {
        self.robot.observation_layout()
    }

    fn control_period(&self) -> f64 {
        self.robot.control_period()
    }

    fn reset(&mut self, placement: &Placement, purpose: EpisodePurpose) -> Result<Observation, RobotError> {
        self.robot.reset(placement, purpose)
    }

    fn observe(&self) -> Result<Observation, RobotError> {
        self.robot.observe()
    }

    fn controller(&self) -> FrameSource {
        self.robot.controller()
    }

    fn step(&mut self, policy: Option<&Action>) -> Result<Step, RobotError> {
        let mut step = self.robot.step(policy)?;
        if !step.done && step.index + 1 >= self.horizon {
            step.done = true;
            self.robot.stop()?;
        }
        Ok(step)
    }

    fn take_operator_events(&mut self) -> Vec<OperatorEvent> {
        self.robot.take_operator_events()
    }

    fn stop(&mut self) -> Result<(), RobotError> {
        self.robot.stop()
    }
}

impl EpisodeRobot for Ros2Episode<'_> {
    fn take_records(&mut self) -> Vec<(u64, Record)> {
        self.robot.take_records()
    }

    fn recorder_cameras(&self) -> Vec<Camera> {
        self.robot.recorder_cameras()
    }

    fn operator_labels(&self) -> bool {
        true
    }

    fn wait_for_outcome(&mut self, timeout: Duration) -> Option<TaskOutcome> {
        self.robot.wait_for_outcome(timeout)
    }

    fn label_timeout(&self) -> Duration {
        self.robot.reset_timeout()
    }

    fn health(&self) -> RobotHealth {
        let r = self.robot.rejections();
        let rejected = r.count.saturating_sub(self.before.0);
        RobotHealth {
            rejected,
            dropped_records: self.robot.dropped_records().saturating_sub(self.before.1),
            last_rejection: (rejected > 0).then(|| r.recent.last().map(ToString::to_string)).flatten(),
        }
    }
}
