//! Mulligan's MuJoCo robot plugin: the SQUARE-NARROW, SQUARE-BROAD and THREAD NUT scenes built
//! from a task plugin's placement ([`scene`]), a gripper driven by end-effector delta poses at
//! 20 Hz over 500 Hz physics ([`sim`]; the fingers close with their full force on a gripper
//! command above 0 and open otherwise, as a Franka Hand grasps or opens with nothing in
//! between) held by [`scene::Arm`]: a floating hand, or the Franka Panda as robosuite 1.5.2
//! builds it, under robosuite's `OSC_POSE` ([`panda`]), and a simulated operator: a
//! seeded scripted expert ([`expert`]) with HG-DAgger gating and the counterfactual rule
//! ([`operator`]). [`SimRobot`] puts them behind the runner's [`mulligan_robot::Robot`] trait.
//!
//! **Stages** (both tasks): 0 `grasp` — the nut lifted between both fingers; 1 `insert` — the nut
//! around the peg, below table + 5 cm, released. Events come from the physics
//! ([`sim::WorldState`]), never from what the expert meant to do. `grasp` is lost when the nut is
//! neither held nor around the peg (a drop); `insert` is lost when the nut leaves the peg's base.
//! An episode ends when `insert` is reached, or after [`SimConfig::horizon`] steps.
//!
//! **Observation layout** ([`SimRobot::observation_layout`]). The Panda's is robomimic's
//! low-dimensional Square: `ee.{x,y,z}` (grip site), `ee.{qw,qx,qy,qz}` (the hand body,
//! robosuite's `eef_quat`), `gripper.{q0,q1}` (the finger joints), then for each object of the
//! placement `NAME.{x,y,z,qw,qx,qy,qz}`, and for the nut also its pose in the end effector's frame
//! `NAME.to_ee.{x,y,z,qw,qx,qy,qz}` (robomimic's `object` key); nothing else. The floating
//! hand's: `ee.{x,y,z}` (grip site, m),
//! `ee.{qw,qx,qy,qz}` (hand orientation), `gripper.width` (m between the pads),
//! `gripper.command` (last command, −1 open … 1 closed), then for each object of the placement,
//! in its order, `NAME.{x,y,z,qw,qx,qy,qz}` (the nut's centre; the peg's axis at the table),
//! then the task features [`sim::FEATURES`]: the grasp point and the peg relative to the hand
//! and the nut (`grasp.{dx,dy,dz,dyaw}`, `peg.{dx,dy,dyaw}`).
//!
//! **Cameras** ([`camera`]): with [`SimRobot::with_cameras`] the robot renders `agentview`
//! and `eye_in_hand` headless at the reset and after every step ([`SimRobot::take_frames`]).
//!
//! **Determinism.** MuJoCo is deterministic on one machine and build; every choice here is
//! seeded ([`SimConfig::seed`] and the episode's index), so the same seed, initial state and
//! policy actions give the same trajectory bit for bit.

pub mod camera;
pub mod expert;
pub mod operator;
pub mod panda;
pub mod reach;
pub mod scene;
pub mod sim;

use mulligan_core::rng::mix64;
use mulligan_core::task::{EventKind, Placement, StageEvent, TaskInfo, TaskOutcome, kinds};
use mulligan_robot::{Action, EpisodePurpose, FrameSource, Observation, OperatorEvent, Robot, RobotError, Step};

use crate::camera::{CameraSpec, Cameras};
use crate::expert::{Expert, Style};
use crate::operator::{Decision, Gate, GateConfig};
use crate::scene::{Arm, ObjectRole, SUBSTEPS, SceneSpec, TIMESTEP};
use crate::sim::{Sim, WorldState};

/// Salt of the operator's random stream (reaction times, imperfect corrections).
const OPERATOR_SALT: u64 = 0x6f70_6572_6174_6f72;

/// Stage index of `grasp`.
pub const STAGE_GRASP: u32 = 0;
/// Stage index of `insert`.
pub const STAGE_INSERT: u32 = 1;

/// Whether this simulator can run `info`'s task: the physics reports the stages
/// [`kinds::SIM_STAGES`] by index, so the task's stages must be exactly those, in that order
/// (which objects it builds is checked at each reset, from the placement).
pub fn check_task(info: &TaskInfo) -> Result<(), RobotError> {
    let names: Vec<&str> = info.stages.iter().map(|s| s.name.as_str()).collect();
    if names != kinds::SIM_STAGES {
        return Err(RobotError::UnsupportedTask(format!(
            "task {:?} has the stages {names:?}; the MuJoCo simulator reports {:?} from its physics and runs only tasks with exactly those",
            info.id,
            kinds::SIM_STAGES
        )));
    }
    Ok(())
}

/// The simulator's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimConfig {
    /// Seed of the operator's variation; episode `k` uses a seed derived from it and `k`.
    pub seed: u64,
    /// Control steps before an episode is cut off (400 = 20 s).
    pub horizon: u64,
    /// The operator's thresholds ([`GateConfig::for_arm`] is each arm's operator).
    pub gate: GateConfig,
    /// What holds the gripper.
    pub arm: Arm,
}

impl SimConfig {
    /// The defaults for `arm`: its operator ([`GateConfig::for_arm`]).
    pub fn for_arm(arm: Arm) -> Self {
        SimConfig { arm, gate: GateConfig::for_arm(arm), ..SimConfig::default() }
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig { seed: 0, horizon: 400, gate: GateConfig::default(), arm: Arm::Floating }
    }
}

/// Tracks the two stages from the physics and turns changes into events (public for the
/// simulated Franka node of `mulligan-franka-ros2`, which runs the same scene over ROS 2).
#[derive(Clone, Debug, Default)]
pub struct Stages {
    grasp: bool,
    insert: bool,
    /// A nut let go over the peg that falls around it is inserted ([`Stages::dropped_in`]).
    drop_in: bool,
    ever_grasped: bool,
}

impl Stages {
    /// Stages where a nut grasped once, let go over the peg and fallen around it, counts as
    /// inserted (and held again), as an operator would label it (the Panda's scenes; the
    /// floating hand's keep the stricter rule their studies ran with).
    pub fn dropped_in() -> Self {
        Stages { drop_in: true, ..Stages::default() }
    }

    /// Leading stages held.
    pub fn progress(&self) -> u32 {
        if self.grasp && self.insert { 2 } else { u32::from(self.grasp) }
    }

    /// Updates from the state; returns the events and whether the grasp was lost.
    pub fn update(&mut self, w: &WorldState, time: f64, out: &mut Vec<StageEvent>) -> bool {
        let mut dropped = false;
        if self.drop_in && self.ever_grasped && !self.grasp && w.inserted() {
            self.grasp = true;
            out.push(StageEvent { stage: STAGE_GRASP, kind: EventKind::Reached, time });
        }
        if !self.grasp && w.grasped() {
            self.grasp = true;
            self.ever_grasped = true;
            out.push(StageEvent { stage: STAGE_GRASP, kind: EventKind::Reached, time });
        } else if self.grasp && !w.pinched && !w.on_peg() {
            self.grasp = false;
            dropped = true;
            out.push(StageEvent { stage: STAGE_GRASP, kind: EventKind::Lost, time });
        }
        if !self.insert && self.grasp && w.inserted() {
            self.insert = true;
            out.push(StageEvent { stage: STAGE_INSERT, kind: EventKind::Reached, time });
        } else if self.insert && !(w.on_peg() && w.nut_pos[2] < sim::INSERTED_Z) {
            self.insert = false;
            out.push(StageEvent { stage: STAGE_INSERT, kind: EventKind::Lost, time });
        }
        dropped
    }
}

/// The MuJoCo robot with its simulated operator.
pub struct SimRobot {
    config: SimConfig,
    sim: Option<Sim>,
    spec: Option<SceneSpec>,
    roles: Vec<ObjectRole>,
    layout: Vec<String>,
    purpose: EpisodePurpose,
    episodes: u64,
    step: u64,
    stages: Stages,
    events: Vec<StageEvent>,
    expert: Expert,
    gate: Gate,
    operator_events: Vec<OperatorEvent>,
    done: bool,
    camera_specs: Vec<CameraSpec>,
    cameras: Option<Cameras>,
    frames: Vec<CameraFrame>,
}

/// A camera frame the simulator rendered: when (robot time, s), which camera (its index in
/// [`SimRobot::cameras`]), and its `rgb8` pixels, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraFrame {
    /// Robot time (s).
    pub time: f64,
    /// The camera's index.
    pub camera: usize,
    /// `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

/// The observation layout for a scene's object names and its arm: the floating hand's (its
/// features included), or robomimic's low-dimensional Square for the Panda.
pub fn observation_layout(objects: &[(String, ObjectRole)], arm: Arm) -> Vec<String> {
    let robot: &[&str] = match arm {
        Arm::Floating => {
            &["ee.x", "ee.y", "ee.z", "ee.qw", "ee.qx", "ee.qy", "ee.qz", "gripper.width", "gripper.command"]
        }
        Arm::Panda => &["ee.x", "ee.y", "ee.z", "ee.qw", "ee.qx", "ee.qy", "ee.qz", "gripper.q0", "gripper.q1"],
    };
    let mut names: Vec<String> = robot.iter().map(|s| s.to_string()).collect();
    let pose = ["x", "y", "z", "qw", "qx", "qy", "qz"];
    for (name, role) in objects {
        names.extend(pose.iter().map(|f| format!("{name}.{f}")));
        if arm == Arm::Panda && *role == ObjectRole::Nut {
            names.extend(pose.iter().map(|f| format!("{name}.to_ee.{f}")));
        }
    }
    if arm == Arm::Floating {
        names.extend(sim::FEATURES.iter().map(|s| s.to_string()));
    }
    names
}

impl SimRobot {
    /// A robot with no episode yet.
    pub fn new(config: SimConfig) -> Self {
        SimRobot {
            config,
            sim: None,
            spec: None,
            roles: Vec::new(),
            layout: Vec::new(),
            purpose: EpisodePurpose::Evaluation,
            episodes: 0,
            step: 0,
            stages: Stages::default(),
            events: Vec::new(),
            expert: Expert::new(Style::NOMINAL),
            gate: Gate::new(config.gate, [0.0, 0.0], 0),
            operator_events: Vec::new(),
            done: true,
            camera_specs: Vec::new(),
            cameras: None,
            frames: Vec::new(),
        }
    }

    /// The same robot rendering `cameras` ([`camera`]) at the reset and after every step; their
    /// frames are [`SimRobot::take_frames`]'. A camera the scenes lack or a bad size is refused.
    pub fn with_cameras(mut self, cameras: Vec<CameraSpec>) -> Result<Self, RobotError> {
        for c in &cameras {
            c.check().map_err(RobotError::Backend)?;
        }
        self.camera_specs = cameras;
        Ok(self)
    }

    /// The cameras it renders.
    pub fn cameras(&self) -> &[CameraSpec] {
        &self.camera_specs
    }

    /// The camera frames rendered since the last call.
    pub fn take_frames(&mut self) -> Vec<CameraFrame> {
        std::mem::take(&mut self.frames)
    }

    fn render(&mut self) -> Result<(), RobotError> {
        if self.camera_specs.is_empty() {
            return Ok(());
        }
        let time = self.time();
        let sim = self.sim.as_mut().ok_or(RobotError::NotRunning("no scene has been reset"))?;
        let cameras = match &mut self.cameras {
            Some(c) => c,
            None => self.cameras.insert(Cameras::new(sim, &self.camera_specs)?),
        };
        for (camera, rgb) in cameras.render(sim)?.into_iter().enumerate() {
            self.frames.push(CameraFrame { time, camera, rgb });
        }
        Ok(())
    }

    fn sim(&self) -> Result<&Sim, RobotError> {
        self.sim.as_ref().ok_or(RobotError::NotRunning("no scene has been reset"))
    }

    /// The privileged state (for the simulated operator, tests and fixtures).
    pub fn world(&self) -> Result<WorldState, RobotError> {
        Ok(self.sim()?.world())
    }

    /// The full MuJoCo `qpos` (for determinism checks).
    pub fn qpos(&self) -> Result<Vec<f64>, RobotError> {
        Ok(self.sim()?.qpos().to_vec())
    }

    /// The expert's style this episode.
    pub fn style(&self) -> Style {
        self.expert.style
    }

    /// Stage events of the episode so far.
    pub fn events(&self) -> &[StageEvent] {
        &self.events
    }

    /// The episode's outcome from its stage events (binary metric, two stages).
    pub fn outcome(&self) -> TaskOutcome {
        let held = self.stages.progress();
        let success = held == 2;
        TaskOutcome { success, failed_stage: (!success).then_some(held), score: f64::from(u8::from(success)) }
    }

    fn time(&self) -> f64 {
        self.step as f64 * SUBSTEPS as f64 * TIMESTEP
    }

    fn observation(&mut self) -> Result<Observation, RobotError> {
        self.observe()
    }
}

impl Robot for SimRobot {
    fn observation_layout(&self) -> &[String] {
        &self.layout
    }

    fn control_period(&self) -> f64 {
        SUBSTEPS as f64 * TIMESTEP
    }

    fn reset(&mut self, placement: &Placement, purpose: EpisodePurpose) -> Result<Observation, RobotError> {
        let spec = SceneSpec::from_placement(placement)?.with_arm(self.config.arm);
        match (&mut self.sim, &self.spec) {
            (Some(sim), Some(old)) if *old == spec => sim.reset(),
            _ => {
                self.sim = Some(Sim::new(&spec)?);
                // A new scene is a new model: its renderers are made again.
                self.cameras = None;
            }
        }
        self.roles = spec.names.iter().map(|(_, r)| *r).collect();
        self.layout = observation_layout(&spec.names, spec.arm);
        // The operator's own stream (reaction times, imperfect corrections), apart from the
        // expert's style.
        let operator_seed = mix64(self.config.seed ^ mix64(self.episodes) ^ OPERATOR_SALT);
        self.gate = Gate::new(self.config.gate, [spec.nut.x, spec.nut.y], operator_seed);
        self.spec = Some(spec);
        self.purpose = purpose;
        self.expert =
            Expert::new(Style::sample(mix64(self.config.seed ^ mix64(self.episodes)))).with_arm(self.config.arm);
        self.episodes += 1;
        self.step = 0;
        self.stages = if self.config.arm == Arm::Panda { Stages::dropped_in() } else { Stages::default() };
        self.events.clear();
        self.operator_events.clear();
        self.frames.clear();
        self.done = false;
        self.render()?;
        self.observation()
    }

    fn observe(&self) -> Result<Observation, RobotError> {
        let mut values = Vec::with_capacity(self.layout.len());
        let sim = self.sim()?;
        sim.observe_into(&mut values, &self.roles);
        if sim.arm() == Arm::Floating {
            sim.features_into(&mut values);
        }
        Ok(Observation { time: self.time(), values })
    }

    fn controller(&self) -> FrameSource {
        match self.purpose {
            EpisodePurpose::Demo | EpisodePurpose::Counterfactual => FrameSource::Human,
            EpisodePurpose::Evaluation => FrameSource::Policy,
            EpisodePurpose::Collection => self.gate.controller(),
        }
    }

    fn step(&mut self, policy: Option<&Action>) -> Result<Step, RobotError> {
        if self.done {
            return Err(RobotError::NotRunning("the episode is over; reset first"));
        }
        let w = self.sim()?.world();
        let source = self.controller();
        let action = match source {
            // Corrections (the operator taking over a collection episode) are imperfect as the
            // gate says; demonstrations are the expert's.
            FrameSource::Human if self.purpose == EpisodePurpose::Collection => {
                let a = self.expert.act(&w);
                self.gate.imperfect(a)
            }
            FrameSource::Human => self.expert.act(&w),
            FrameSource::Policy => match policy {
                Some(a) => {
                    a.validate()?;
                    *a
                }
                None => return Err(RobotError::NoPolicyAction { step: self.step }),
            },
        };
        let sim = self.sim.as_mut().ok_or(RobotError::NotRunning("no scene has been reset"))?;
        sim.apply(&action)?;
        let after = sim.world();
        self.step += 1;
        let now = self.time();
        let mut new_events = Vec::new();
        let dropped = self.stages.update(&after, now, &mut new_events);
        self.events.extend_from_slice(&new_events);
        let success = self.stages.progress() == 2;
        self.done = success || self.step >= self.config.horizon;
        // The operator judges the new state, so `controller()` tells who acts next.
        if self.purpose == EpisodePurpose::Collection && !self.done {
            match self.gate.decide(&after, self.stages.progress(), dropped) {
                Decision::TakeOver(_) => {
                    self.operator_events.push(OperatorEvent::InterventionStart { time: now, step: self.step })
                }
                Decision::HandBack => {
                    self.operator_events.push(OperatorEvent::InterventionEnd { time: now, step: self.step })
                }
                Decision::Keep => {}
            }
        }
        if self.done {
            if self.purpose == EpisodePurpose::Collection && self.gate.counterfactual_due() {
                self.operator_events.push(OperatorEvent::CounterfactualRequested { time: now });
            }
            self.operator_events.push(OperatorEvent::Outcome(self.outcome()));
        }
        self.render()?;
        let observation = self.observation()?;
        Ok(Step { index: self.step - 1, source, action, observation, events: new_events, done: self.done })
    }

    fn take_operator_events(&mut self) -> Vec<OperatorEvent> {
        std::mem::take(&mut self.operator_events)
    }

    fn stop(&mut self) -> Result<(), RobotError> {
        if !self.done {
            self.done = true;
            self.operator_events.push(OperatorEvent::Outcome(self.outcome()));
        }
        Ok(())
    }
}
