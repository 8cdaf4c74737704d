//! [`FrankaRos2`]: the [`Robot`] trait over ROS 2.
//!
//! A reader thread owns the subscriptions (registered with a mio `Poll`), validates every
//! message ([`crate::msg`]), and keeps the latest robot state, tracked object poses, SpaceMouse
//! input and operator events in shared state; robot-state and camera messages are also queued for
//! the recorder ([`FrankaRos2::take_records`]). It is also the **watchdog**: while an episode
//! runs, no valid end-effector pose or no valid joint state for longer than
//! [`FrankaConfig::state_timeout`] (each stream is watched on its own: live joints do not
//! cover a dead pose stream, whose stale pose targets would be built from) makes it command a
//! stop at once — the last measured pose as
//! the target, and `stop REASON` on the status topic — and the next [`Robot::step`] returns
//! [`RobotError::SafetyStop`], so the runner marks the episode aborted and keeps what it
//! recorded. When the configuration names a `robot_state` topic
//! (`franka_msgs/FrankaRobotState`), that stream is watched too, and a mode other than idle or
//! move (a reflex, the user stop, hand-guiding) or an error flag stops the episode the same way.
//!
//! **Frames and order.** The measured pose and the objects' poses must carry the configured base
//! frame, each camera's images its configured frame; a message stamped before the last accepted
//! one on its topic is rejected. **Types on the wire**: DDS matches by topic name alone, so
//! before each episode the other participants' writers on the topics read are checked against
//! the expected types (a writer of another type fails the reset with the topic and both types).
//!
//! A step: decide who acts (HIL-SERL style: any SpaceMouse input — a twist component above the
//! deadband, or a button held — seen within [`FrankaConfig::operator_hold`] means the operator;
//! demos and counterfactuals are the operator's throughout), turn the action (the operator's from
//! the twist and buttons, else the policy's, validated) into an absolute target (the measured
//! pose moved by the delta, clamped to the workspace box), publish the gripper command and
//! the target, wait for the control tick, and report the observation then and the operator
//! events that arrived.
//!
//! **Observation layout**: `ee.{x,y,z}`, `ee.{qw,qx,qy,qz}` (table frame), `gripper.width`,
//! `gripper.command`, then `NAME.{x,y,z,qw,qx,qy,qz}` per tracked object — the MuJoCo sim's
//! layout when the tracked objects are the placement's.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mulligan_core::task::{Placement, StageEvent, TaskOutcome};
use mulligan_payload::record::{Camera, Record};
use mulligan_robot::{
    Action, EpisodePurpose, FrameSource, MAX_DELTA_POS, MAX_DELTA_ROT, Observation, OperatorEvent, Robot, RobotError,
    Step,
};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::{Publisher, Subscription};
use serde::de::DeserializeOwned;

use crate::config::{Direction, FrankaConfig};
use crate::events::{OperatorText, ResetRequest};
use crate::geom;
use crate::msg::{
    self, CompressedImage, FrankaRobotState, Header, Image, JointState, Joy, PoseStamped, Rejected, StringMsg, Twist,
    types,
};
use crate::transport::{Transport, TransportError};

// The reader thread and the shared state it keeps (with the one safety decision, the
// watchdog's); it sees this module's names (`use super::*`).
mod reader;

use reader::*;

/// How many recent rejections [`FrankaRos2::rejections`] keeps.
const RECENT_REJECTIONS: usize = 32;

/// Operator texts kept between two steps at most: a flood on the operator-event topic drops its
/// oldest texts (each counted as a rejection) instead of growing without bound.
pub const MAX_OPERATOR_TEXTS: usize = 256;

/// Queues `text`; when the queue is full the oldest text is dropped and returned.
fn push_bounded(queue: &mut VecDeque<OperatorText>, text: OperatorText) -> Option<OperatorText> {
    let dropped = (queue.len() >= MAX_OPERATOR_TEXTS).then(|| queue.pop_front()).flatten();
    queue.push_back(text);
    dropped
}

/// Rejected messages so far.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rejections {
    /// How many.
    pub count: u64,
    /// The most recent ones, oldest first.
    pub recent: Vec<Rejected>,
}

/// Timing of the last command, for the benchmark.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandTiming {
    /// `header.stamp` of the robot state the observation that preceded the command came from.
    pub state_stamp: msg::Time,
    /// `header.stamp` of the published target.
    pub command_stamp: msg::Time,
}

struct Episode {
    purpose: EpisodePurpose,
    start: Instant,
    step: u64,
    /// The last target commanded (at reset, the measured pose): what `stop` holds.
    last_target: PoseStamped,
    gripper: f64,
    source: FrameSource,
    done: bool,
    next_tick: Instant,
    overruns: u64,
}

/// The Franka over ROS 2.
pub struct FrankaRos2 {
    inner: Arc<Inner>,
    layout: Vec<String>,
    episode: Option<Episode>,
    episodes: u64,
    operator_events: Vec<OperatorEvent>,
    last_timing: Option<CommandTiming>,
    observed_stamp: msg::Time,
    running: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
    transport: Option<Transport>,
}

/// Errors of [`FrankaRos2::new`].
#[derive(Debug, thiserror::Error)]
pub enum FrankaError {
    /// ROS 2 could not be set up.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A setting is invalid.
    #[error("config: {0}")]
    Config(String),
}

impl FrankaRos2 {
    /// Joins the DDS domain, subscribes and advertises every topic of `config`, and starts the
    /// reader thread. Nothing is commanded until [`Robot::reset`].
    pub fn new(config: FrankaConfig) -> Result<Self, FrankaError> {
        if config.control_period.is_zero() || config.state_timeout.is_zero() {
            return Err(FrankaError::Config("control_period and state_timeout must be positive".into()));
        }
        for cam in &config.topics.cameras {
            if cam.name.is_empty() || !cam.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(FrankaError::Config(format!("camera name {:?} is not [A-Za-z0-9_]+", cam.name)));
            }
        }
        if let Some((first, second, topic)) = config.topics.duplicate() {
            return Err(FrankaError::Config(format!("topics.{first} and topics.{second} are both {topic}")));
        }
        let mut tr = Transport::new(&config.dds)?;
        let t = &config.topics;
        let q = config.qos;
        let subs = Subs {
            joints: tr.subscription(&t.joint_states, types::JOINT_STATE, q.joint_states.profile())?,
            robot_state: match &t.robot_state {
                Some(topic) => Some(tr.subscription(topic, types::FRANKA_ROBOT_STATE, q.robot_state.profile())?),
                None => None,
            },
            ee: tr.subscription(&t.ee_pose, types::POSE_STAMPED, q.ee_pose.profile())?,
            gripper: tr.subscription(&t.gripper_state, types::JOINT_STATE, q.gripper_state.profile())?,
            twist: tr.subscription(&t.spacemouse_twist, types::TWIST, q.spacemouse_twist.profile())?,
            joy: tr.subscription(&t.spacemouse_joy, types::JOY, q.spacemouse_joy.profile())?,
            events: tr.subscription(&t.operator_events, types::STRING, q.operator_events.profile())?,
            objects: t
                .objects
                .iter()
                .map(|o| tr.subscription(&o.topic, types::POSE_STAMPED, q.objects.profile()))
                .collect::<Result<_, _>>()?,
            raw: Vec::new(),
            compressed: Vec::new(),
        };
        let mut subs = subs;
        for (i, cam) in t.cameras.iter().enumerate() {
            if cam.compressed {
                subs.compressed.push((i, tr.subscription(&cam.topic, types::COMPRESSED_IMAGE, q.cameras.profile())?));
            } else {
                subs.raw.push((i, tr.subscription(&cam.topic, types::IMAGE, q.cameras.profile())?));
            }
        }
        let commands = Commands {
            target: tr.publisher(&t.ee_target, types::POSE_STAMPED, q.ee_target.profile())?,
            gripper: tr.publisher(&t.gripper_command, types::JOINT_STATE, q.gripper_command.profile())?,
            reset: tr.publisher(&t.reset_request, types::STRING, q.reset_request.profile())?,
            status: tr.publisher(&t.status, types::STRING, q.status.profile())?,
        };
        let mut layout: Vec<String> =
            ["ee.x", "ee.y", "ee.z", "ee.qw", "ee.qx", "ee.qy", "ee.qz", "gripper.width", "gripper.command"]
                .iter()
                .map(|s| (*s).to_owned())
                .collect();
        for o in &t.objects {
            for f in ["x", "y", "z", "qw", "qx", "qy", "qz"] {
                layout.push(format!("{}.{f}", o.name));
            }
        }
        let shared = Shared { objects: vec![None; t.objects.len()], ..Shared::default() };
        let inner = Arc::new(Inner {
            shared: Mutex::new(shared),
            changed: Condvar::new(),
            commands: Mutex::new(commands),
            config: config.clone(),
        });
        let running = Arc::new(AtomicBool::new(true));
        let reader = {
            let (inner, running) = (inner.clone(), running.clone());
            std::thread::Builder::new()
                .name("franka-ros2-reader".into())
                .spawn(move || read_loop(inner, subs, running))
                .map_err(|e| FrankaError::Config(format!("reader thread: {e}")))?
        };
        Ok(FrankaRos2 {
            inner,
            layout,
            episode: None,
            episodes: 0,
            operator_events: Vec::new(),
            last_timing: None,
            observed_stamp: msg::Time::default(),
            running,
            reader: Some(reader),
            transport: Some(tr),
        })
    }

    /// The cameras as the recorder declares them ([`mulligan_store::RecorderOptions::cameras`]);
    /// [`Record::Image`] / [`Record::CompressedImage`] from [`FrankaRos2::take_records`] index
    /// into this list.
    pub fn recorder_cameras(&self) -> Vec<Camera> {
        let t = &self.inner.config.topics;
        t.cameras.iter().map(|c| Camera { name: c.name.clone(), compressed: c.compressed }).collect()
    }

    /// Robot state (`JointState`, `Pose`), camera frames and the commands sent, with their log
    /// time in nanoseconds since the episode started, in arrival order — to pass to
    /// [`mulligan_store::Recorder::record`].
    pub fn take_records(&mut self) -> Vec<(u64, Record)> {
        let start = self.episode.as_ref().map(|e| e.start);
        let mut s = self.inner.lock();
        s.records
            .drain(..)
            .map(|(at, r)| {
                let ns = start.map_or(0, |st| at.saturating_duration_since(st).as_nanos() as u64);
                (ns, r)
            })
            .collect()
    }

    /// Messages dropped from the record queue because nobody took them
    /// ([`FrankaConfig::record_queue`]).
    pub fn dropped_records(&self) -> u64 {
        self.inner.lock().dropped_records
    }

    /// Messages rejected so far (undecodable or out of range), and the most recent ones.
    pub fn rejections(&self) -> Rejections {
        self.inner.lock().rejections.clone()
    }

    /// Why the robot was stopped for safety in this episode, if it was.
    pub fn safety_stop(&self) -> Option<String> {
        self.inner.lock().safety_stop.clone()
    }

    /// Timing of the last command (benchmark).
    pub fn last_timing(&self) -> Option<CommandTiming> {
        self.last_timing
    }

    /// Steps whose tick had already passed when they finished (the loop fell behind).
    pub fn overruns(&self) -> u64 {
        self.episode.as_ref().map_or(0, |e| e.overruns)
    }

    /// How long a reset waits for the operator (the configuration's `reset_timeout`).
    pub fn reset_timeout(&self) -> Duration {
        self.inner.config.reset_timeout
    }

    /// Waits up to `timeout` for the operator's outcome of the episode that just ended (`success`
    /// or `failure STAGE` on the operator-event topic), for episodes that ended without one (the
    /// runner's horizon, or a robot side that judges no outcome). A `counterfactual` that comes
    /// meanwhile is kept as an operator event. `None` when no outcome came in time.
    pub fn wait_for_outcome(&mut self, timeout: Duration) -> Option<TaskOutcome> {
        let start = self.episode.as_ref().map_or_else(Instant::now, |e| e.start);
        let mut outcome = None;
        let mut counterfactual = false;
        self.wait_for(timeout, |s| {
            s.texts.retain(|t| match t {
                OperatorText::Success if outcome.is_none() => {
                    outcome = Some(TaskOutcome { success: true, failed_stage: None, score: 1.0 });
                    false
                }
                OperatorText::Failure(stage) if outcome.is_none() => {
                    outcome = Some(TaskOutcome { success: false, failed_stage: Some(*stage), score: 0.0 });
                    false
                }
                OperatorText::Counterfactual => {
                    counterfactual = true;
                    false
                }
                _ => true,
            });
            outcome.is_some()
        });
        if counterfactual {
            let time = start.elapsed().as_secs_f64();
            self.operator_events.push(OperatorEvent::CounterfactualRequested { time });
        }
        if let Some(o) = &outcome {
            self.operator_events.push(OperatorEvent::Outcome(*o));
        }
        outcome
    }

    /// The other participants' writers on the topics this plugin reads whose type is not the
    /// expected one (DDS would match them by name and hand their bytes to the wrong decoder), as
    /// one sentence each naming the topic and both types.
    pub fn wire_problems(&self) -> Vec<String> {
        let Some(tr) = &self.transport else { return Vec::new() };
        let mut out = Vec::new();
        for e in self.inner.config.endpoints().into_iter().filter(|e| e.direction == Direction::Read) {
            let want = types::dds_name(e.ty);
            for w in tr.remote_writers(&e.topic) {
                if w.type_name != want {
                    out.push(format!(
                        "topic {} ({}): a writer publishes {}, this plugin reads {}",
                        e.topic,
                        e.key,
                        types::ros_name_of_dds(&w.type_name),
                        types::ros_name(e.ty)
                    ));
                }
            }
        }
        out.dedup();
        out
    }

    fn snapshot(&self) -> Shared {
        snapshot_of(&self.inner.lock())
    }

    /// Waits until `f` holds on the shared state, or `timeout`.
    fn wait_for(&self, timeout: Duration, mut f: impl FnMut(&mut Shared) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        let mut s = self.inner.lock();
        loop {
            if f(&mut s) {
                return true;
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            let wait = (deadline - now).min(Duration::from_millis(20));
            s = self.inner.changed.wait_timeout(s, wait).unwrap_or_else(PoisonError::into_inner).0;
        }
    }

    fn table_pos(&self, base: [f64; 3]) -> [f64; 3] {
        let o = self.inner.config.table_in_base;
        [base[0] - o[0], base[1] - o[1], base[2] - o[2]]
    }

    fn observation_from(&mut self, s: &Shared, time: f64, gripper_cmd: f64) -> Result<Observation, RobotError> {
        let ee = s.ee.as_ref().ok_or(RobotError::Backend("no end-effector pose received yet".into()))?;
        self.observed_stamp = ee.header.stamp;
        let mut values = Vec::with_capacity(self.layout.len());
        values.extend(self.table_pos(ee.position));
        values.extend(geom::from_ros(ee.orientation));
        let c = &self.inner.config;
        values.push(s.gripper_width.unwrap_or(c.gripper_open_width * (1.0 - gripper_cmd) / 2.0));
        values.push(gripper_cmd);
        for (i, o) in s.objects.iter().enumerate() {
            let o = o.as_ref().ok_or_else(|| {
                RobotError::Backend(format!("no pose of object {:?} received yet", c.topics.objects[i].name))
            })?;
            values.extend(self.table_pos(o.position));
            values.extend(geom::from_ros(o.orientation));
        }
        Ok(Observation { time, values })
    }

    fn abort_for_safety(&mut self, reason: String) -> RobotError {
        if let Some(ep) = &mut self.episode {
            ep.done = true;
        }
        RobotError::SafetyStop(reason)
    }

    fn operator_action(&self, s: &Shared, gripper: f64) -> Action {
        let c = &self.inner.config;
        let fresh = |at: Option<Instant>| at.is_some_and(|t| t.elapsed() <= c.operator_hold);
        let (lin, ang) = if fresh(s.twist_active) {
            (s.twist.linear.to_array(), s.twist.angular.to_array())
        } else {
            ([0.0; 3], [0.0; 3])
        };
        let g = if fresh(s.joy_active) {
            match (s.buttons.first() == Some(&1), s.buttons.get(1) == Some(&1)) {
                (true, false) => 1.0,
                (false, true) => -1.0,
                _ => gripper,
            }
        } else {
            gripper
        };
        Action {
            delta_pos: lin.map(|v| (v * c.linear_scale).clamp(-MAX_DELTA_POS, MAX_DELTA_POS)),
            delta_rot: ang.map(|v| (v * c.angular_scale).clamp(-MAX_DELTA_ROT, MAX_DELTA_ROT)),
            gripper: g,
        }
    }
}

/// The commands for `action` from the `measured` end-effector pose, stamped `stamp`: the target
/// is the measured pose moved by the delta (as HIL-SERL does: no wind-up when the arm is
/// blocked), clamped to the workspace box, in the base frame; the gripper command's width is the
/// action's −1 (open) … +1 (closed) scaled to the open width, with the configured force. Pure:
/// no DDS, no clock.
pub(crate) fn compose_command(
    c: &FrankaConfig,
    measured: &PoseStamped,
    action: &Action,
    stamp: msg::Time,
) -> (PoseStamped, JointState) {
    let (ws, o) = (c.limits.workspace, c.table_in_base);
    // In the table frame, as the policy sees it, then back to the base frame.
    let mut target_pos = [0.0; 3];
    for i in 0..3 {
        let measured_pos = measured.position[i] - o[i];
        target_pos[i] = (measured_pos + action.delta_pos[i]).clamp(ws[i][0] - o[i], ws[i][1] - o[i]);
    }
    let measured_quat = geom::from_ros(measured.orientation);
    let target_quat = geom::normalize(geom::mul(geom::axis_angle(action.delta_rot), measured_quat));
    let header = Header { stamp, frame_id: c.base_frame.clone() };
    let target = PoseStamped {
        header: header.clone(),
        position: [target_pos[0] + o[0], target_pos[1] + o[1], target_pos[2] + o[2]],
        orientation: geom::to_ros(target_quat),
    };
    let gripper = JointState {
        header,
        name: vec!["gripper".into()],
        position: vec![c.gripper_open_width * (1.0 - action.gripper) / 2.0],
        velocity: Vec::new(),
        effort: vec![c.gripper_force],
    };
    (target, gripper)
}

fn snapshot_of(s: &Shared) -> Shared {
    Shared { ee: s.ee.clone(), gripper_width: s.gripper_width, objects: s.objects.clone(), ..Shared::default() }
}

fn purpose_is_teleop(p: EpisodePurpose) -> bool {
    matches!(p, EpisodePurpose::Demo | EpisodePurpose::Counterfactual)
}

impl Robot for FrankaRos2 {
    fn observation_layout(&self) -> &[String] {
        &self.layout
    }

    fn control_period(&self) -> f64 {
        self.inner.config.control_period.as_secs_f64()
    }

    fn reset(&mut self, placement: &Placement, purpose: EpisodePurpose) -> Result<Observation, RobotError> {
        if self.episode.as_ref().is_some_and(|e| !e.done) {
            self.stop()?;
        }
        self.episodes += 1;
        let episode = self.episodes;
        self.operator_events.clear();
        self.last_timing = None;
        {
            let mut s = self.inner.lock();
            s.texts.clear();
            s.records.clear();
            s.safety_stop = None;
            s.watchdog = false;
            s.twist_active = None;
            s.joy_active = None;
        }
        let request = serde_json::to_string(&ResetRequest {
            episode,
            purpose: purpose.as_str().to_owned(),
            placement: placement.clone(),
        })
        .map_err(|e| RobotError::InvalidPlacement(format!("cannot encode the placement: {e}")))?;
        let c = self.inner.config.clone();
        if let Some(problem) = self.wire_problems().into_iter().next() {
            return Err(RobotError::Backend(problem));
        }
        let deadline = Instant::now() + c.reset_timeout;
        // The request is repeated until confirmed: a subscriber that matched late still gets it.
        let mut confirmed = false;
        while !confirmed && Instant::now() < deadline {
            {
                let cmd = self.inner.commands.lock().unwrap_or_else(PoisonError::into_inner);
                cmd.reset
                    .publish(StringMsg { data: request.clone() })
                    .map_err(|e| RobotError::Backend(format!("reset request: {e:?}")))?;
            }
            let wait = (deadline - Instant::now()).min(Duration::from_millis(500));
            confirmed = self.wait_for(wait, |s| {
                let mut found = false;
                s.texts.retain(|t| {
                    if *t == OperatorText::ResetConfirmed(episode) {
                        found = true;
                    }
                    false
                });
                found
            });
        }
        if !confirmed {
            return Err(RobotError::Backend(format!(
                "reset {episode} not confirmed within {:.1} s (is the operator UI or the simulated Franka node on {}?)",
                c.reset_timeout.as_secs_f64(),
                c.topics.reset_request
            )));
        }
        let robot_state = c.topics.robot_state.is_some();
        let fresh = self.wait_for(c.reset_timeout.min(Duration::from_secs(10)), |s| {
            s.stale(c.state_timeout, robot_state).is_none() && s.ee.is_some() && s.objects.iter().all(Option::is_some)
        });
        if !fresh {
            let s = self.inner.lock();
            let why = s.stale(c.state_timeout, robot_state).unwrap_or_else(|| "object poses missing".into());
            let last = s.rejections.recent.last().map_or(String::new(), |r| format!("; last rejected message: {r}"));
            return Err(RobotError::Backend(format!("no fresh robot state after the reset ({why}){last}")));
        }
        if let Some(reason) = self.inner.lock().robot_state_stop.clone() {
            return Err(RobotError::Backend(format!("the robot cannot start an episode: {reason}")));
        }
        let now = Instant::now();
        let snapshot = self.snapshot();
        let ee = snapshot.ee.clone().ok_or(RobotError::Backend("no end-effector pose".into()))?;
        let obs = self.observation_from(&snapshot, 0.0, -1.0)?;
        {
            let mut s = self.inner.lock();
            s.texts.clear();
            s.records.clear();
            s.watchdog = true;
        }
        self.episode = Some(Episode {
            purpose,
            start: now,
            step: 0,
            last_target: PoseStamped {
                header: Header { stamp: ee.header.stamp, frame_id: c.base_frame.clone() },
                ..ee
            },
            gripper: -1.0,
            source: if purpose_is_teleop(purpose) { FrameSource::Human } else { FrameSource::Policy },
            done: false,
            next_tick: now + c.control_period,
            overruns: 0,
        });
        Ok(obs)
    }

    fn observe(&self) -> Result<Observation, RobotError> {
        let ep = self.episode.as_ref().ok_or(RobotError::NotRunning("no episode has been reset"))?;
        let s = self.inner.lock();
        let ee = s.ee.as_ref().ok_or(RobotError::Backend("no end-effector pose received yet".into()))?;
        let mut values = Vec::with_capacity(self.layout.len());
        values.extend(self.table_pos(ee.position));
        values.extend(geom::from_ros(ee.orientation));
        values.push(s.gripper_width.unwrap_or(self.inner.config.gripper_open_width * (1.0 - ep.gripper) / 2.0));
        values.push(ep.gripper);
        for o in &s.objects {
            let o = o.as_ref().ok_or(RobotError::Backend("an object pose is missing".into()))?;
            values.extend(self.table_pos(o.position));
            values.extend(geom::from_ros(o.orientation));
        }
        Ok(Observation { time: ep.start.elapsed().as_secs_f64(), values })
    }

    fn controller(&self) -> FrameSource {
        let Some(ep) = &self.episode else { return FrameSource::Policy };
        if purpose_is_teleop(ep.purpose) {
            return FrameSource::Human;
        }
        let hold = self.inner.config.operator_hold;
        let s = self.inner.lock();
        let fresh = |at: Option<Instant>| at.is_some_and(|t| t.elapsed() <= hold);
        if fresh(s.twist_active) || fresh(s.joy_active) { FrameSource::Human } else { FrameSource::Policy }
    }

    fn step(&mut self, policy: Option<&Action>) -> Result<Step, RobotError> {
        let c = self.inner.config.clone();
        let (done, purpose, start, index) = match &self.episode {
            Some(e) => (e.done, e.purpose, e.start, e.step),
            None => return Err(RobotError::NotRunning("no episode has been reset")),
        };
        if done {
            return Err(RobotError::NotRunning("the episode is over; reset first"));
        }
        if let Some(reason) = self.inner.trip_if_unsafe() {
            return Err(self.abort_for_safety(reason));
        }
        let source = self.controller();
        let (action, measured) = {
            let s = self.inner.lock();
            let gripper = self.episode.as_ref().map_or(-1.0, |e| e.gripper);
            let action = match source {
                FrameSource::Human => self.operator_action(&s, gripper),
                FrameSource::Policy => match policy {
                    Some(a) => {
                        a.validate()?;
                        *a
                    }
                    None => return Err(RobotError::NoPolicyAction { step: index }),
                },
            };
            (action, s.ee.clone())
        };
        let measured = measured.ok_or(RobotError::Backend("no end-effector pose".into()))?;
        let ep = self.episode.as_mut().ok_or(RobotError::NotRunning("no episode"))?;
        ep.gripper = action.gripper;
        let stamp = msg::now_stamp();
        let (target, gripper) = compose_command(&c, &measured, &action, stamp);
        ep.last_target = target.clone();
        // Never publish what would be rejected on the way in.
        msg::validate_pose(&c.topics.ee_target, &target, &c.limits)
            .map_err(|r| RobotError::InvalidAction(r.to_string()))?;
        {
            let cmd = self.inner.commands.lock().unwrap_or_else(PoisonError::into_inner);
            cmd.gripper.publish(gripper.clone()).map_err(|e| RobotError::Backend(format!("gripper command: {e:?}")))?;
            cmd.target.publish(target.clone()).map_err(|e| RobotError::Backend(format!("target: {e:?}")))?;
        }
        self.last_timing = Some(CommandTiming { state_stamp: self.observed_stamp, command_stamp: stamp });
        let sent = Instant::now();
        {
            let mut s = self.inner.lock();
            self.inner.record(&mut s, sent, Record::GripperCommand(gripper));
            self.inner.record(&mut s, sent, Record::PoseCommand(target));
        }
        let time_of = |at: Instant| at.saturating_duration_since(start).as_secs_f64();
        if !purpose_is_teleop(purpose) && source != ep.source {
            let time = time_of(sent);
            self.operator_events.push(match source {
                FrameSource::Human => OperatorEvent::InterventionStart { time, step: index },
                FrameSource::Policy => OperatorEvent::InterventionEnd { time, step: index },
            });
        }
        ep.source = source;
        ep.step += 1;
        // Wait for the control tick.
        let now = Instant::now();
        if ep.next_tick > now {
            std::thread::sleep(ep.next_tick - now);
            ep.next_tick += c.control_period;
        } else {
            ep.overruns += 1;
            ep.next_tick = now + c.control_period;
        }
        let gripper_cmd = ep.gripper;
        let time = time_of(Instant::now());
        let (texts, snapshot, stop) = {
            let mut s = self.inner.lock();
            let texts: Vec<OperatorText> = s.texts.drain(..).collect();
            (texts, snapshot_of(&s), s.safety_stop.clone())
        };
        if let Some(reason) = stop {
            return Err(self.abort_for_safety(reason));
        }
        let mut events = Vec::new();
        let mut done = false;
        for t in texts {
            match t {
                OperatorText::Stage(stage, kind) => events.push(StageEvent { stage, kind, time }),
                OperatorText::Success => {
                    done = true;
                    self.operator_events.push(OperatorEvent::Outcome(TaskOutcome {
                        success: true,
                        failed_stage: None,
                        score: 1.0,
                    }));
                }
                OperatorText::Failure(stage) => {
                    done = true;
                    self.operator_events.push(OperatorEvent::Outcome(TaskOutcome {
                        success: false,
                        failed_stage: Some(stage),
                        score: 0.0,
                    }));
                }
                OperatorText::Counterfactual => {
                    self.operator_events.push(OperatorEvent::CounterfactualRequested { time })
                }
                OperatorText::ResetConfirmed(_) => {}
            }
        }
        let observation = self.observation_from(&snapshot, time, gripper_cmd)?;
        if done {
            if let Some(ep) = &mut self.episode {
                ep.done = true;
            }
            self.inner.lock().watchdog = false;
        }
        Ok(Step { index, source, action, observation, events, done })
    }

    fn take_operator_events(&mut self) -> Vec<OperatorEvent> {
        std::mem::take(&mut self.operator_events)
    }

    /// Holds the last target (gripper unchanged) and ends the episode. No outcome is invented:
    /// on the real robot the outcome is the operator's (an `Outcome` event, when one came).
    fn stop(&mut self) -> Result<(), RobotError> {
        let Some(ep) = &mut self.episode else { return Ok(()) };
        if ep.done {
            return Ok(());
        }
        ep.done = true;
        let mut hold = ep.last_target.clone();
        hold.header.stamp = msg::now_stamp();
        self.inner.lock().watchdog = false;
        let cmd = self.inner.commands.lock().unwrap_or_else(PoisonError::into_inner);
        cmd.target.publish(hold).map_err(|e| RobotError::Backend(format!("hold target: {e:?}")))?;
        Ok(())
    }
}

impl Drop for FrankaRos2 {
    fn drop(&mut self) {
        let _ = self.stop();
        self.running.store(false, Ordering::Relaxed);
        if let Some(h) = self.reader.take() {
            let _ = h.join();
        }
        drop(self.transport.take());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_are_the_measured_pose_moved_by_the_action_and_clamped_to_the_workspace() {
        let mut c = FrankaConfig::new(crate::DdsConfig::loopback(0));
        c.table_in_base = [0.5, 0.0, 0.1];
        let measured = PoseStamped {
            header: Header { stamp: msg::Time { sec: 1, nanosec: 0 }, frame_id: c.base_frame.clone() },
            position: [0.4, 0.0, 0.3],
            orientation: [0.0, 0.0, 0.0, 1.0],
        };
        let stamp = msg::Time { sec: 7, nanosec: 5 };
        let action = Action { delta_pos: [0.01, -0.02, 0.0], delta_rot: [0.0, 0.0, 0.1], gripper: 1.0 };
        let (target, gripper) = compose_command(&c, &measured, &action, stamp);
        let want = [0.41, -0.02, 0.3];
        assert!(target.position.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12), "{:?}", target.position);
        // A yaw of 0.1 rad about the base's z (ROS order x, y, z, w).
        let q = target.orientation;
        let (s, w) = (0.05f64.sin(), 0.05f64.cos());
        assert!((q[0].abs() + q[1].abs() + (q[2] - s).abs() + (q[3] - w).abs()) < 1e-12, "{q:?}");
        assert_eq!((target.header.stamp, target.header.frame_id.as_str()), (stamp, c.base_frame.as_str()));
        // Closed: width 0, with the configured force; open: the open width.
        assert_eq!((gripper.position[0], gripper.effort[0], gripper.header.stamp), (0.0, c.gripper_force, stamp));
        let open = Action { gripper: -1.0, ..action };
        assert_eq!(compose_command(&c, &measured, &open, stamp).1.position[0], c.gripper_open_width);
        // Past the workspace box (base frame, z at most 2 m): clamped, not extrapolated.
        let high = PoseStamped { position: [0.4, 0.0, 1.99], ..measured.clone() };
        let up = Action { delta_pos: [0.0, 0.0, 0.05], ..action };
        let (target, _) = compose_command(&c, &high, &up, stamp);
        assert!((target.position[2] - c.limits.workspace[2][1]).abs() < 1e-12, "{:?}", target.position);
    }

    #[test]
    fn a_flood_of_operator_texts_keeps_the_newest_and_drops_the_oldest() {
        let mut q = VecDeque::new();
        for i in 0..MAX_OPERATOR_TEXTS as u64 {
            assert_eq!(push_bounded(&mut q, OperatorText::ResetConfirmed(i)), None);
        }
        assert_eq!(push_bounded(&mut q, OperatorText::Success), Some(OperatorText::ResetConfirmed(0)));
        assert_eq!(q.len(), MAX_OPERATOR_TEXTS);
        assert_eq!((q.front(), q.back()), (Some(&OperatorText::ResetConfirmed(1)), Some(&OperatorText::Success)));
    }
}
