//! The simulated Franka node: the MuJoCo scene of `mulligan-mujoco-sim` and its simulated
//! operator behind the same ROS 2 topics as the robot, so [`crate::FrankaRos2`] drives it exactly
//! as it drives the lab's Franka (the `mulligan-sim-franka` binary runs it as its own process).
//!
//! - **Reset**: a reset request builds the placement's scene and answers `reset_confirmed N`
//!   (a repeated request for the same episode is only confirmed again).
//! - **Robot**: each end-effector target received advances the physics by one control period
//!   (the delta from the sim's mocap target to the commanded pose, with the last gripper command:
//!   width → −1 open … +1 closed); the EE pose (grip site, table frame = base frame here), the
//!   finger joints and the objects' poses (`/mocap/NAME/pose`, as a motion-capture system would
//!   publish them) go out after every step and at [`SimNodeConfig::state_rate`] in between.
//! - **Stages and outcome** come from the physics (`mulligan_mujoco_sim::Stages`) as operator
//!   events: `stage N reached|lost`, then `success` or `failure N` when the episode ends (insert
//!   reached, or the horizon), `counterfactual` before it when the gate asks for one.
//! - **The simulated operator** (the seeded scripted expert and HG-DAgger gate of mujoco-sim) acts
//!   through the SpaceMouse topics: while it is in control (demos, counterfactuals, and collection
//!   episodes once the gate takes over) it publishes the expert's action as a `Twist` (scaled by
//!   the plugin's [`crate::FrankaConfig::linear_scale`] / `angular_scale`) and a `Joy` with the
//!   gripper button held (left = close, right = open); on hand-back a zero twist and no buttons.
//!   Evaluation episodes are hands-off.
//! - **Command timeout**: once an episode's command stream has started, a gap longer than
//!   [`SimNodeConfig::command_timeout`] stops the arm for the rest of the episode, as a real
//!   controller's command timeout does: later targets are ignored (and logged) until the next
//!   reset, so a runner killed mid-episode, or one that stalls, never moves the arm on a stale
//!   stream.
//! - **Cameras** ([`SimNodeConfig::cameras`]): the scene's `agentview` and `eye_in_hand`
//!   rendered by MuJoCo's offscreen renderer (`mulligan_mujoco_sim::camera`) at the reset,
//!   after every step and at [`SimNodeConfig::camera_rate`] in between (a camera does not wait
//!   for the arm), published as `sensor_msgs/Image` (rgb8) on the plugin's
//!   `[[ros2.cameras]]` topic of that name, else `/camera/NAME/image_raw`.
//! - **Without labels** ([`SimNodeConfig::labels`] `false`, `--no-labels`): no reset
//!   confirmations, stage events, outcomes or counterfactual requests: an operator UI answers
//!   the reset requests and labels the outcomes, as it must on a Franka with no stage detection.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use mulligan_core::rng::mix64;
use mulligan_core::task::{PlacedObject, Placement, Pose, kinds};
use mulligan_mujoco_sim::camera::{CameraSpec, Cameras};
use mulligan_mujoco_sim::expert::{Expert, Style};
use mulligan_mujoco_sim::operator::Gate;
use mulligan_mujoco_sim::scene::{ObjectRole, SceneSpec};
use mulligan_mujoco_sim::sim::Sim;
use mulligan_mujoco_sim::{SimConfig, Stages};
use mulligan_robot::{Action, EpisodePurpose, FrameSource, MAX_DELTA_POS, MAX_DELTA_ROT};
use ros2_client::Publisher;

use crate::config::{DdsConfig, QosConfig, Topics};
use crate::events::{OperatorText, ResetRequest};
use crate::geom;
use crate::msg::{self, Header, Image, JointState, Joy, PoseStamped, StringMsg, Twist, Vector3, types};
use crate::transport::{Transport, TransportError};

/// The node's settings.
#[derive(Clone, Debug)]
pub struct SimNodeConfig {
    /// The DDS participant.
    pub dds: DdsConfig,
    /// Topic names (the plugin's).
    pub topics: Topics,
    /// QoS (the plugin's).
    pub qos: QosConfig,
    /// The simulator's seed, horizon and gate.
    pub sim: SimConfig,
    /// Robot-state messages per second between steps.
    pub state_rate: f64,
    /// The plugin's twist scales (m and rad per step at full scale).
    pub linear_scale: f64,
    /// See `linear_scale`.
    pub angular_scale: f64,
    /// The gripper's fully open width (m).
    pub gripper_open_width: f64,
    /// Frame of the published poses.
    pub frame_id: String,
    /// The node confirms resets and reports stages and outcomes from the physics (default);
    /// `false`: it does none of that, and an operator UI (the console) confirms each reset and
    /// labels each outcome, as on a real Franka with no stage detection. The simulated
    /// operator's hands (the SpaceMouse) act either way.
    pub labels: bool,
    /// A camera to publish (`sensor_msgs/Image`, rgb8, on `/camera/NAME/image_raw` after every
    /// step): a schematic top view drawn from the simulation's state — the table, each object's
    /// position, the gripper's (darker when lower) — not a rendering of the scene. It gives a
    /// console or a recorder a camera stream to show; `None`: no camera.
    pub schematic_camera: Option<String>,
    /// The scene's cameras to render and publish (see the module's doc); empty: none.
    pub cameras: Vec<CameraSpec>,
    /// Camera frames per second between steps (default 30).
    pub camera_rate: f64,
    /// The longest gap between two end-effector targets of an episode before the node stops
    /// the arm until the next reset; `None`: no timeout.
    pub command_timeout: Option<Duration>,
}

/// [`SimNodeConfig::command_timeout`] by default: 2 s, a hundred control periods (a loaded
/// machine's pauses stay below it; a dead runner's gap does not).
pub const COMMAND_TIMEOUT: Duration = Duration::from_secs(2);

impl SimNodeConfig {
    /// Defaults matching [`crate::FrankaConfig::new`].
    pub fn new(dds: DdsConfig) -> Self {
        SimNodeConfig::matching(&crate::FrankaConfig::new(dds))
    }

    /// The node a plugin configured as `plugin` talks to: the same domain, topics, QoS, base
    /// frame and teleoperation scales.
    pub fn matching(plugin: &crate::FrankaConfig) -> Self {
        SimNodeConfig {
            dds: DdsConfig { node_name: "mulligan_sim_franka".into(), ..plugin.dds.clone() },
            topics: plugin.topics.clone(),
            qos: plugin.qos,
            sim: SimConfig::default(),
            state_rate: 250.0,
            linear_scale: plugin.linear_scale,
            angular_scale: plugin.angular_scale,
            gripper_open_width: plugin.gripper_open_width,
            frame_id: plugin.base_frame.clone(),
            labels: true,
            schematic_camera: None,
            cameras: Vec::new(),
            camera_rate: 30.0,
            command_timeout: Some(COMMAND_TIMEOUT),
        }
    }
}

/// The default topic of camera `name` (the schematic camera's, and a rendered camera's the
/// plugin's `[[ros2.cameras]]` does not name).
pub fn camera_topic(name: &str) -> String {
    format!("/camera/{name}/image_raw")
}

/// Side of the schematic camera's square image (pixels).
pub const SCHEMATIC_SIZE: u32 = 96;

/// The schematic top view of `scene` (see [`SimNodeConfig::schematic_camera`]): the 0.8 m table
/// seen from above with `+x` up the image, objects as coloured squares, the gripper as a dark
/// square whose shade follows its height.
fn schematic(scene: &Scene, frame: &str) -> Image {
    let n = SCHEMATIC_SIZE as usize;
    let mut data = vec![0u8; n * n * 3];
    let mut fill = |cx: f64, cy: f64, half: i64, rgb: [u8; 3]| {
        // Table frame (m) to pixels: x up, y left, 0.8 m across.
        let col = ((0.4 - cy) / 0.8 * n as f64) as i64;
        let row = ((0.4 - cx) / 0.8 * n as f64) as i64;
        for r in row - half..=row + half {
            for c in col - half..=col + half {
                if (0..n as i64).contains(&r) && (0..n as i64).contains(&c) {
                    let i = (r as usize * n + c as usize) * 3;
                    data[i..i + 3].copy_from_slice(&rgb);
                }
            }
        }
    };
    fill(0.0, 0.0, n as i64, [214, 204, 186]);
    let mut values = Vec::new();
    let roles: Vec<ObjectRole> = scene.roles.iter().map(|(_, r)| *r).collect();
    scene.sim.observe_into(&mut values, &roles);
    let palette = [[228, 87, 46], [46, 134, 171], [118, 176, 65]];
    for (i, colour) in (0..scene.roles.len()).zip(palette.iter().cycle()) {
        if let Some(v) = values.get(9 + 7 * i..16 + 7 * i) {
            fill(v[0], v[1], 3, *colour);
        }
    }
    let ee = scene.sim.ee_pos();
    let shade = (ee[2].clamp(0.0, 0.3) / 0.3 * 160.0) as u8;
    fill(ee[0], ee[1], 2, [shade, shade, shade]);
    Image {
        header: Header { stamp: msg::now_stamp(), frame_id: frame.to_owned() },
        height: SCHEMATIC_SIZE,
        width: SCHEMATIC_SIZE,
        encoding: "rgb8".into(),
        is_bigendian: false,
        step: SCHEMATIC_SIZE * 3,
        data,
    }
}

pub use crate::settings::object_topic;

/// Errors of the node.
#[derive(Debug, thiserror::Error)]
pub enum SimNodeError {
    /// ROS 2 failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The scene failed.
    #[error("simulation: {0}")]
    Sim(String),
}

struct Scene {
    sim: Sim,
    roles: Vec<(String, ObjectRole)>,
    purpose: EpisodePurpose,
    episode: u64,
    step: u64,
    stages: Stages,
    expert: Expert,
    gate: Gate,
    done: bool,
    operator_was_active: bool,
    /// When the last target of this episode was applied (`None` before the first).
    last_target: Option<Instant>,
    /// The command stream stopped for longer than the timeout: the arm holds until a reset.
    timed_out: bool,
    /// The renderers of [`SimNodeConfig::cameras`] on this scene's model (made at its first
    /// frame: a new scene is a new model).
    views: Option<Cameras>,
}

impl Scene {
    /// The scene of episode `episode` at `placement`.
    fn new(
        config: &SimNodeConfig,
        placement: &Placement,
        purpose: EpisodePurpose,
        episode: u64,
    ) -> Result<Self, SimNodeError> {
        let spec = SceneSpec::from_placement(placement).map_err(|e| SimNodeError::Sim(e.to_string()))?;
        let sim = Sim::new(&spec).map_err(|e| SimNodeError::Sim(e.to_string()))?;
        let seed = mix64(config.sim.seed ^ mix64(episode));
        Ok(Scene {
            sim,
            roles: spec.names.clone(),
            purpose,
            episode,
            step: 0,
            stages: Stages::default(),
            expert: Expert::new(Style::sample(seed)),
            gate: Gate::new(config.sim.gate, [spec.nut.x, spec.nut.y], seed),
            done: false,
            operator_was_active: false,
            last_target: None,
            timed_out: false,
            views: None,
        })
    }

    /// Before the first reset, the robot at home and the tracked objects (the first as the
    /// square nut, the second as its peg) at fixed poses, so the node publishes a state as a
    /// powered-on robot does (`mulligan robot check` sees it); it ignores targets. `None` unless
    /// two objects are tracked.
    fn idle(config: &SimNodeConfig) -> Result<Option<Self>, SimNodeError> {
        // Untracked objects (a vision policy's lab has no motion capture) take the task's names.
        let (nut, peg) = match &config.topics.objects[..] {
            [nut, peg] => (nut.name.as_str(), peg.name.as_str()),
            [] => ("nut", "peg"),
            _ => return Ok(None),
        };
        // The simulator reads every size from the placement, and no task has placed anything yet:
        // robosuite's square nut (87.5 mm, a 31.75 mm handle reaching 79.25 mm, a 45.5 mm hole)
        // and its 32 mm peg, 130 mm tall. Every later scene comes from a task's placement.
        let point = |x: f64, y: f64| mulligan_core::task::Point { x, y };
        let (body, reach, hw) = (0.04375, 0.07925, 0.015875);
        let nut_outline = vec![point(reach, -hw), point(reach, hw), point(-body, body), point(-body, -body)];
        let object = |name: &str, kind: &str, x: f64, y: f64, height: f64, outlines| PlacedObject {
            name: name.to_owned(),
            kind: kind.to_owned(),
            pose: Pose { x, y, z: 0.0, yaw: 0.0 },
            height,
            outlines,
        };
        let rect = mulligan_core::task::shapes::rect;
        let placement = Placement {
            objects: vec![
                object(nut, kinds::SQUARE_NUT, -0.1, 0.1, 0.02, vec![nut_outline, rect(0.0455, 0.0455)]),
                object(peg, kinds::SQUARE_PEG, 0.1, -0.1, 0.13, vec![rect(0.032, 0.032)]),
            ],
        };
        let mut scene = Scene::new(config, &placement, EpisodePurpose::Evaluation, 0)?;
        scene.done = true;
        Ok(Some(scene))
    }

    /// Renders the cameras of `specs` and publishes each frame on its topic.
    fn publish_frames(&mut self, specs: &[CameraSpec], pubs: &Pubs, frame: &str) -> Result<(), SimNodeError> {
        if specs.is_empty() {
            return Ok(());
        }
        let sim_error = |e: mulligan_robot::RobotError| SimNodeError::Sim(e.to_string());
        let views = match &mut self.views {
            Some(v) => v,
            None => self.views.insert(Cameras::new(&self.sim, specs).map_err(sim_error)?),
        };
        let stamp = msg::now_stamp();
        for ((spec, publisher), data) in
            specs.iter().zip(&pubs.cameras).zip(views.render(&mut self.sim).map_err(sim_error)?)
        {
            let image = Image {
                header: Header { stamp, frame_id: frame.to_owned() },
                height: spec.height,
                width: spec.width,
                encoding: "rgb8".into(),
                is_bigendian: false,
                step: spec.width * 3,
                data,
            };
            warn_on("a camera frame", publisher.publish(image));
        }
        Ok(())
    }
}

struct Pubs {
    ee: Publisher<PoseStamped>,
    joints: Publisher<JointState>,
    gripper: Publisher<JointState>,
    objects: Vec<(String, Publisher<PoseStamped>)>,
    events: Publisher<StringMsg>,
    twist: Publisher<Twist>,
    joy: Publisher<Joy>,
    camera: Option<Publisher<Image>>,
    /// One per [`SimNodeConfig::cameras`].
    cameras: Vec<Publisher<Image>>,
}

fn warn_on<E: std::fmt::Debug>(what: &str, r: Result<(), E>) {
    if let Err(e) = r {
        log::warn!("sim node: publishing {what}: {e:?}");
    }
}

impl Pubs {
    fn event(&self, e: OperatorText) {
        warn_on("an event", self.events.publish(StringMsg { data: e.to_text() }));
    }

    fn state(&self, scene: &Scene, frame: &str) {
        let h = Header { stamp: msg::now_stamp(), frame_id: frame.to_owned() };
        let s = &scene.sim;
        let pose = PoseStamped { header: h.clone(), position: s.ee_pos(), orientation: geom::to_ros(s.ee_quat()) };
        warn_on("the EE pose", self.ee.publish(pose));
        let w = s.width();
        let fingers = JointState {
            header: h.clone(),
            name: vec!["finger_l".into(), "finger_r".into()],
            position: vec![w / 2.0, w / 2.0],
            velocity: Vec::new(),
            effort: Vec::new(),
        };
        warn_on("the joints", self.joints.publish(fingers.clone()));
        warn_on("the gripper state", self.gripper.publish(fingers));
        let mut values = Vec::new();
        let roles: Vec<ObjectRole> = scene.roles.iter().map(|(_, r)| *r).collect();
        s.observe_into(&mut values, &roles);
        for (i, (name, publisher)) in self.objects.iter().enumerate() {
            if let Some(v) = values.get(9 + 7 * i..16 + 7 * i)
                && scene.roles.get(i).is_some_and(|(n, _)| n == name)
            {
                let p = PoseStamped {
                    header: h.clone(),
                    position: [v[0], v[1], v[2]],
                    orientation: geom::to_ros([v[3], v[4], v[5], v[6]]),
                };
                warn_on("an object pose", publisher.publish(p));
            }
        }
    }
}

/// Runs the node until `stop` is set.
pub fn run(config: &SimNodeConfig, stop: &AtomicBool) -> Result<(), SimNodeError> {
    let t = &config.topics;
    for c in &config.cameras {
        c.check().map_err(SimNodeError::Sim)?;
        if t.cameras.iter().any(|p| p.name == c.name && p.compressed) {
            return Err(SimNodeError::Sim(format!(
                "camera {}: the plugin reads it as a CompressedImage; the node publishes raw rgb8 images",
                c.name
            )));
        }
    }
    let mut tr = Transport::new(&config.dds)?;
    let q = config.qos;
    let targets = tr.subscription::<PoseStamped>(&t.ee_target, types::POSE_STAMPED, q.ee_target.profile())?;
    let grippers =
        tr.subscription::<JointState>(&t.gripper_command, types::JOINT_STATE, q.gripper_command.profile())?;
    let resets = tr.subscription::<StringMsg>(&t.reset_request, types::STRING, q.reset_request.profile())?;
    let objects = t
        .objects
        .iter()
        .map(|o| Ok((o.name.clone(), tr.publisher(&o.topic, types::POSE_STAMPED, q.objects.profile())?)))
        .collect::<Result<Vec<_>, TransportError>>()?;
    let pubs = Pubs {
        ee: tr.publisher(&t.ee_pose, types::POSE_STAMPED, q.ee_pose.profile())?,
        joints: tr.publisher(&t.joint_states, types::JOINT_STATE, q.joint_states.profile())?,
        gripper: tr.publisher(&t.gripper_state, types::JOINT_STATE, q.gripper_state.profile())?,
        objects,
        events: tr.publisher(&t.operator_events, types::STRING, q.operator_events.profile())?,
        twist: tr.publisher(&t.spacemouse_twist, types::TWIST, q.spacemouse_twist.profile())?,
        joy: tr.publisher(&t.spacemouse_joy, types::JOY, q.spacemouse_joy.profile())?,
        camera: match &config.schematic_camera {
            Some(name) => Some(tr.publisher(&camera_topic(name), types::IMAGE, q.cameras.profile())?),
            None => None,
        },
        cameras: config
            .cameras
            .iter()
            .map(|c| {
                let topic = t
                    .cameras
                    .iter()
                    .find(|p| p.name == c.name)
                    .map_or_else(|| camera_topic(&c.name), |p| p.topic.clone());
                tr.publisher(&topic, types::IMAGE, q.cameras.profile())
            })
            .collect::<Result<Vec<_>, TransportError>>()?,
    };
    let limits = msg::Limits::default();
    let mut scene = Scene::idle(config)?;
    let mut gripper = -1.0;
    let period = Duration::from_secs_f64(1.0 / config.state_rate.max(1.0));
    let mut next_state = Instant::now();
    let frame_period = Duration::from_secs_f64(1.0 / config.camera_rate.max(1.0));
    let mut next_frames = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        while let Ok(Some((m, _))) = resets.take() {
            let req: ResetRequest = match serde_json::from_str(&m.data) {
                Ok(r) => r,
                Err(e) => {
                    log::warn!("sim node: bad reset request: {e}");
                    continue;
                }
            };
            if scene.as_ref().is_none_or(|s| s.episode != req.episode) {
                let purpose = req.purpose().map_err(SimNodeError::Sim)?;
                gripper = -1.0;
                scene = Some(Scene::new(config, &req.placement, purpose, req.episode)?);
            }
            if let Some(s) = &mut scene {
                pubs.state(s, &config.frame_id);
                s.publish_frames(&config.cameras, &pubs, &config.frame_id)?;
                if config.labels {
                    pubs.event(OperatorText::ResetConfirmed(req.episode));
                }
                operate(config, &pubs, s);
            }
        }
        while let Ok(Some((m, _))) = grippers.take() {
            if msg::validate_joint_state(&t.gripper_command, &m, &limits).is_ok()
                && let Some(&w) = m.position.first()
            {
                gripper = (1.0 - 2.0 * w / config.gripper_open_width).clamp(-1.0, 1.0);
            }
        }
        if let (Some(s), Some(timeout)) = (&mut scene, config.command_timeout)
            && !s.done
            && !s.timed_out
            && s.last_target.is_some_and(|at| at.elapsed() > timeout)
        {
            s.timed_out = true;
            log::warn!(
                "sim node: no command for {timeout:?} in episode {}: the arm stops until the next reset",
                s.episode
            );
        }
        while let Ok(Some((m, _))) = targets.take() {
            let Some(s) = &mut scene else { continue };
            if s.timed_out {
                log::warn!("sim node: a target after the command timeout of episode {} ignored", s.episode);
                continue;
            }
            if s.done || msg::validate_pose(&t.ee_target, &m, &limits).is_err() {
                continue;
            }
            s.last_target = Some(Instant::now());
            let (tp, tq) = s.sim.target();
            let cmd_q = geom::normalize(geom::from_ros(m.orientation));
            let action = Action {
                delta_pos: [0, 1, 2].map(|i| (m.position[i] - tp[i]).clamp(-MAX_DELTA_POS, MAX_DELTA_POS)),
                delta_rot: geom::log(geom::mul(cmd_q, geom::conj(tq))).map(|v| v.clamp(-MAX_DELTA_ROT, MAX_DELTA_ROT)),
                gripper,
            };
            s.sim.apply(&action).map_err(|e| SimNodeError::Sim(e.to_string()))?;
            s.step += 1;
            let time = s.step as f64 * 0.05;
            let after = s.sim.world();
            let mut events = Vec::new();
            let dropped = s.stages.update(&after, time, &mut events);
            for e in events.iter().filter(|_| config.labels) {
                pubs.event(OperatorText::Stage(e.stage, e.kind));
            }
            let progress = s.stages.progress();
            s.done = progress == 2 || s.step >= config.sim.horizon;
            if s.purpose == EpisodePurpose::Collection && !s.done {
                s.gate.decide(&after, progress, dropped);
            }
            pubs.state(s, &config.frame_id);
            if let Some(camera) = &pubs.camera {
                warn_on("the camera", camera.publish(schematic(s, &config.frame_id)));
            }
            s.publish_frames(&config.cameras, &pubs, &config.frame_id)?;
            if s.done && config.labels {
                if s.purpose == EpisodePurpose::Collection && s.gate.counterfactual_due() {
                    pubs.event(OperatorText::Counterfactual);
                }
                pubs.event(if progress == 2 { OperatorText::Success } else { OperatorText::Failure(progress) });
            }
            operate(config, &pubs, s);
        }
        if Instant::now() >= next_state {
            if let Some(s) = &scene {
                pubs.state(s, &config.frame_id);
            }
            next_state += period;
            if next_state < Instant::now() {
                next_state = Instant::now() + period;
            }
        }
        if !config.cameras.is_empty() && Instant::now() >= next_frames {
            if let Some(s) = &mut scene {
                s.publish_frames(&config.cameras, &pubs, &config.frame_id)?;
            }
            next_frames = Instant::now() + frame_period;
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    drop(tr);
    Ok(())
}

/// The simulated operator's SpaceMouse: the expert's action while it is in control.
fn operate(config: &SimNodeConfig, pubs: &Pubs, s: &mut Scene) {
    let in_control = !s.done
        && match s.purpose {
            EpisodePurpose::Demo | EpisodePurpose::Counterfactual => true,
            EpisodePurpose::Collection => s.gate.controller() == FrameSource::Human,
            EpisodePurpose::Evaluation => false,
        };
    let header = Header { stamp: msg::now_stamp(), frame_id: String::new() };
    if in_control {
        let a = s.expert.act(&s.sim.world());
        let lin = a.delta_pos.map(|v| v / config.linear_scale);
        let ang = a.delta_rot.map(|v| v / config.angular_scale);
        warn_on(
            "the twist",
            pubs.twist.publish(Twist { linear: Vector3::from_array(lin), angular: Vector3::from_array(ang) }),
        );
        let buttons = if a.gripper > 0.0 { vec![1, 0] } else { vec![0, 1] };
        let axes = lin.iter().chain(&ang).map(|v| v.clamp(-1.0, 1.0) as f32).collect();
        warn_on("the joy", pubs.joy.publish(Joy { header, axes, buttons }));
        s.operator_was_active = true;
    } else if s.operator_was_active {
        warn_on("the twist", pubs.twist.publish(Twist::default()));
        warn_on("the joy", pubs.joy.publish(Joy { header, axes: vec![0.0; 6], buttons: vec![0, 0] }));
        s.operator_was_active = false;
    }
}

/// Runs the node on a thread (tests, benches); it stops when the returned flag is set.
pub fn spawn(config: SimNodeConfig) -> (Arc<AtomicBool>, std::thread::JoinHandle<Result<(), SimNodeError>>) {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    (stop, std::thread::spawn(move || run(&config, &flag)))
}
