//! Shared helpers of the integration tests: initial states from the task plugins, episode runs.

#![allow(dead_code)]

use mulligan_core::sobol::sobol;
use mulligan_core::task::Placement;
use mulligan_mujoco_sim::SimRobot;
use mulligan_robot::{Action, EpisodePurpose, FrameSource, OperatorEvent, Robot, Step};
use mulligan_task_sdk::Task;

/// `count` Sobol initial states of `task` (scrambling seed `seed`) with their placements.
pub fn states(task: &impl Task, seed: u32, count: u32) -> Vec<(Vec<f64>, Placement)> {
    let info = task.describe();
    sobol(&info.space, seed, 0, count)
        .expect("sobol")
        .into_iter()
        .map(|s| {
            let p = task.place(&s).expect("place");
            (s, p)
        })
        .collect()
}

/// One finished episode.
pub struct Run {
    pub steps: Vec<Step>,
    pub operator: Vec<OperatorEvent>,
    pub qpos: Vec<Vec<f64>>,
}

impl Run {
    pub fn sources(&self) -> Vec<FrameSource> {
        self.steps.iter().map(|s| s.source).collect()
    }
    pub fn human_steps(&self) -> usize {
        self.steps.iter().filter(|s| s.source == FrameSource::Human).count()
    }
    pub fn success(&self) -> bool {
        self.operator.iter().any(|e| matches!(e, OperatorEvent::Outcome(o) if o.success))
    }
    pub fn counterfactual_requested(&self) -> bool {
        self.operator.iter().any(|e| matches!(e, OperatorEvent::CounterfactualRequested { .. }))
    }
    pub fn count(&self, f: impl Fn(&OperatorEvent) -> bool) -> usize {
        self.operator.iter().filter(|e| f(e)).count()
    }
}

/// Runs an episode to its end; `policy` is asked only while the policy is in control.
pub fn run(
    robot: &mut SimRobot,
    placement: &Placement,
    purpose: EpisodePurpose,
    mut policy: impl FnMut(&SimRobot) -> Action,
) -> Run {
    robot.reset(placement, purpose).expect("reset");
    let mut steps = Vec::new();
    let mut operator = Vec::new();
    let mut qpos = Vec::new();
    loop {
        let action = (robot.controller() == FrameSource::Policy).then(|| policy(robot));
        let step = robot.step(action.as_ref()).expect("step");
        operator.extend(robot.take_operator_events());
        qpos.push(robot.qpos().expect("qpos"));
        let done = step.done;
        steps.push(step);
        if done {
            break;
        }
    }
    Run { steps, operator, qpos }
}
