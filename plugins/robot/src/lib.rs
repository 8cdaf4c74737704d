//! The robot interface: the one native trait the runner drives the simulator and the real robot
//! through (design, "Robot plugins").
//!
//! An episode goes: [`Robot::reset`] to an initial state (a simulator places the objects of the
//! task plugin's [`Placement`]; a real robot waits for the operator to confirm the reset card),
//! then [`Robot::step`] (or [`Robot::execute`] for a whole action chunk) until a step says the
//! episode is over, then [`Robot::stop`]. Each step reports who acted ([`FrameSource`]: the
//! policy, or the operator who took over), the action actually executed, the observation after
//! it, and the stage events the step caused. The operator's side — intervention start and end,
//! a counterfactual demonstration requested, the episode's outcome — arrives as
//! [`OperatorEvent`]s, drained with [`Robot::take_operator_events`].
//!
//! **Frames and units** are the task model's (`mulligan_core::task`): the table frame, origin at
//! the centre of the table top, `x` away from the robot base, `y` left, `z` up; metres, radians,
//! seconds since the episode started.

use mulligan_core::task::{Placement, StageEvent, TaskOutcome};

pub use mulligan_core::episode::{EpisodePurpose, FrameSource};

/// Largest translation one action may ask for (m); robots clamp to their own, smaller limits.
pub const MAX_DELTA_POS: f64 = 0.1;
/// Largest rotation one action may ask for (rad).
pub const MAX_DELTA_ROT: f64 = 0.5;

/// What can go wrong talking to a robot.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// An action with a non-finite or out-of-range component (never executed).
    #[error("invalid action: {0}")]
    InvalidAction(String),
    /// The placement does not fit this robot's scenes (missing object, unknown kind, ...).
    #[error("invalid placement: {0}")]
    InvalidPlacement(String),
    /// The robot cannot run the task (its stages are not the ones this robot reports, ...).
    #[error("unsupported task: {0}")]
    UnsupportedTask(String),
    /// A call that needs a running episode before [`Robot::reset`] or after it ended.
    #[error("no episode is running ({0})")]
    NotRunning(&'static str),
    /// The policy is in control and no policy action was given.
    #[error("the policy is in control at step {step} but no policy action was given")]
    NoPolicyAction {
        /// The episode's step index.
        step: u64,
    },
    /// The simulator or the robot's driver failed.
    #[error("backend: {0}")]
    Backend(String),
    /// The robot stopped itself (lost state, safety limit); what was recorded so far is valid.
    #[error("stopped for safety: {0}")]
    SafetyStop(String),
}

/// One action: an end-effector delta pose in the table frame and a gripper command.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Action {
    /// Translation of the end effector (m), table frame.
    pub delta_pos: [f64; 3],
    /// Rotation of the end effector as an axis-angle vector (rad), table frame, about the
    /// end effector's own position.
    pub delta_rot: [f64; 3],
    /// Gripper: −1 fully open … +1 fully closed (robosuite's convention).
    pub gripper: f64,
}

impl Action {
    /// Length of [`Action::to_array`]: `[dx, dy, dz, rx, ry, rz, gripper]`.
    pub const DIM: usize = 7;

    /// The action as `[dx, dy, dz, rx, ry, rz, gripper]`.
    pub fn to_array(&self) -> [f64; Self::DIM] {
        let [x, y, z] = self.delta_pos;
        let [a, b, c] = self.delta_rot;
        [x, y, z, a, b, c, self.gripper]
    }

    /// An action from `[dx, dy, dz, rx, ry, rz, gripper]`, checked with [`Action::validate`].
    pub fn from_slice(v: &[f64]) -> Result<Self, RobotError> {
        let [x, y, z, a, b, c, g] = <[f64; Self::DIM]>::try_from(v)
            .map_err(|_| RobotError::InvalidAction(format!("expected {} values, got {}", Self::DIM, v.len())))?;
        let action = Action { delta_pos: [x, y, z], delta_rot: [a, b, c], gripper: g };
        action.validate()?;
        Ok(action)
    }

    /// A policy's output as an action: `[dx, dy, dz, rx, ry, rz, gripper]` with each component
    /// clamped into its limits (±[`MAX_DELTA_POS`], ±[`MAX_DELTA_ROT`], [−1, 1]), as a controller
    /// clips actions to its action space. A wrong length or a non-finite value is an error.
    pub fn clamped(v: &[f64]) -> Result<Self, RobotError> {
        let mut a = <[f64; Self::DIM]>::try_from(v)
            .map_err(|_| RobotError::InvalidAction(format!("expected {} values, got {}", Self::DIM, v.len())))?;
        if let Some(i) = a.iter().position(|x| !x.is_finite()) {
            return Err(RobotError::InvalidAction(format!("component {i} is not finite ({})", a[i])));
        }
        let limits = [MAX_DELTA_POS, MAX_DELTA_POS, MAX_DELTA_POS, MAX_DELTA_ROT, MAX_DELTA_ROT, MAX_DELTA_ROT, 1.0];
        for (x, l) in a.iter_mut().zip(limits) {
            *x = x.clamp(-l, l);
        }
        Self::from_slice(&a)
    }

    /// Checks every component is finite, each translation within ±[`MAX_DELTA_POS`], each
    /// rotation component within ±[`MAX_DELTA_ROT`] and the gripper within [−1, 1].
    pub fn validate(&self) -> Result<(), RobotError> {
        let a = self.to_array();
        if let Some(i) = a.iter().position(|v| !v.is_finite()) {
            return Err(RobotError::InvalidAction(format!("component {i} is not finite ({})", a[i])));
        }
        for (i, &v) in a[..3].iter().enumerate() {
            if v.abs() > MAX_DELTA_POS {
                return Err(RobotError::InvalidAction(format!("delta_pos[{i}] = {v} exceeds ±{MAX_DELTA_POS} m")));
            }
        }
        for (i, &v) in a[3..6].iter().enumerate() {
            if v.abs() > MAX_DELTA_ROT {
                return Err(RobotError::InvalidAction(format!("delta_rot[{i}] = {v} exceeds ±{MAX_DELTA_ROT} rad")));
            }
        }
        if !(-1.0..=1.0).contains(&self.gripper) {
            return Err(RobotError::InvalidAction(format!("gripper = {} outside [-1, 1]", self.gripper)));
        }
        Ok(())
    }
}

/// A low-dimensional observation; what each value means is the robot's
/// [`Robot::observation_layout`].
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// Seconds since the episode started.
    pub time: f64,
    /// The values, in layout order.
    pub values: Vec<f64>,
}

/// What happened at one control step.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The step's index in the episode (0 first).
    pub index: u64,
    /// Who acted.
    pub source: FrameSource,
    /// The action executed (the operator's when the operator acted).
    pub action: Action,
    /// The observation after the step.
    pub observation: Observation,
    /// Stage events the step caused, as the physics (or the operator) reports them.
    pub events: Vec<StageEvent>,
    /// The episode is over after this step (its outcome is in the operator events).
    pub done: bool,
}

/// The operator's side of an episode.
#[derive(Clone, Debug, PartialEq)]
pub enum OperatorEvent {
    /// The operator took over (seconds since the episode started; step index of the first
    /// operator step).
    InterventionStart {
        /// Seconds since the episode started.
        time: f64,
        /// The first step the operator acted at.
        step: u64,
    },
    /// The operator handed control back to the policy.
    InterventionEnd {
        /// Seconds since the episode started.
        time: f64,
        /// The first step the policy acts at again.
        step: u64,
    },
    /// The operator asks for a counterfactual demonstration from this episode's initial state
    /// (Sec. 3.1): the runner resets to the same placement and records a demonstration with
    /// purpose [`EpisodePurpose::Counterfactual`].
    CounterfactualRequested {
        /// Seconds since the episode started.
        time: f64,
    },
    /// How the episode ended.
    Outcome(TaskOutcome),
}

/// A robot the runner drives: a simulator with a simulated operator, or a real robot with a human
/// one. Calls are made from one thread; implementations need not be `Sync`.
pub trait Robot {
    /// The name of each observation value, in order (e.g. `ee.x`, `nut.qw`).
    fn observation_layout(&self) -> &[String];

    /// Seconds between two control steps.
    fn control_period(&self) -> f64;

    /// Brings the robot and the scene to the initial state `placement` for an episode run for
    /// `purpose` (which tells the operator what to do: demonstrate everything, supervise, or keep
    /// hands off), and returns the first observation.
    fn reset(&mut self, placement: &Placement, purpose: EpisodePurpose) -> Result<Observation, RobotError>;

    /// The current observation.
    fn observe(&self) -> Result<Observation, RobotError>;

    /// Who acts at the next step. The runner need not query the policy while the operator is in
    /// control.
    fn controller(&self) -> FrameSource;

    /// Runs one control step. `policy` is the policy's action; it is executed if the policy is
    /// in control and ignored (and may be `None`) while the operator is.
    fn step(&mut self, policy: Option<&Action>) -> Result<Step, RobotError>;

    /// Executes an action chunk step by step, stopping early after a step at which the operator
    /// acted or the episode ended (the rest of the chunk is dropped, as a re-plan follows).
    fn execute(&mut self, chunk: &[Action]) -> Result<Vec<Step>, RobotError> {
        let mut steps = Vec::with_capacity(chunk.len());
        for action in chunk {
            let step = self.step(Some(action))?;
            let stop = step.done || step.source == FrameSource::Human;
            steps.push(step);
            if stop {
                break;
            }
        }
        Ok(steps)
    }

    /// Operator events since the last call, in order.
    fn take_operator_events(&mut self) -> Vec<OperatorEvent>;

    /// Stops the robot safely (holds still, gripper unchanged) and ends the episode.
    fn stop(&mut self) -> Result<(), RobotError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policy_outputs_are_clamped_into_the_limits() {
        let a = Action::clamped(&[0.5, -0.05, -0.2, 2.0, 0.1, -0.9, 1.7]).unwrap();
        assert_eq!(a.to_array(), [MAX_DELTA_POS, -0.05, -MAX_DELTA_POS, MAX_DELTA_ROT, 0.1, -MAX_DELTA_ROT, 1.0]);
        assert!(
            Action::clamped(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap_err().to_string().contains("component 1")
        );
        assert!(Action::clamped(&[0.0; 6]).unwrap_err().to_string().contains("expected 7 values"));
    }

    #[test]
    fn actions_round_trip_and_bad_ones_are_rejected() {
        let a = Action { delta_pos: [0.01, -0.02, 0.0], delta_rot: [0.0, 0.0, 0.1], gripper: 1.0 };
        assert_eq!(Action::from_slice(&a.to_array()).ok(), Some(a));
        assert!(Action::from_slice(&[0.0; 6]).is_err());
        for (i, bad) in [f64::NAN, 0.2, -0.2, 0.6, -0.6, 0.6, 1.5].into_iter().enumerate() {
            let mut v = [0.0; 7];
            v[i] = bad;
            assert!(matches!(Action::from_slice(&v), Err(RobotError::InvalidAction(_))), "component {i}");
        }
    }
}
