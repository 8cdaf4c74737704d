//! One episode of Alg. 1, run and recorded: [`EpisodeSpec`] says what the episode is (its
//! round, arm, purpose, pick, initial state, evaluation block, and whether the operator may
//! take over), [`Campaign::run_episode`] places the objects, resets the robot, runs the policy
//! (or the operator) step by step, records every frame, stage event and intervention into the
//! episode's MCAP, and turns the stage events, or the operator's label, into the outcome.

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_core::task::{EventKind, StageEvent, TaskOutcome};
use mulligan_learn::Policy;
use mulligan_robot::{Action, OperatorEvent};
use mulligan_store::recorder::{Outcome as RecOutcome, Record, Recorder, RecorderOptions, StageEventKind};
use mulligan_store::store::{Activity, ArmId, BlockId, NewEpisode, Pick, RoundId, Store, TimeSpent};
use serde_json::json;

use super::external::{ExternalEpisode, NextEpisode, PolicyUse};
use super::progress::EpisodeReport;
use super::robot::EpisodeRobot;
use super::run::Campaign;
use super::vision::Vision;
use crate::console::{Console, EpisodeSetup, Frame};
use crate::{Context, Failure, other};

/// Who may act in an episode besides the policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Supervision {
    /// The operator may take over (demonstrations, and the collection of a human-in-the-loop
    /// arm).
    Operator,
    /// Hands off: the robot runs it as an evaluation (no interventions), whatever it is recorded
    /// as (evaluations, and the autonomous baselines' collection).
    HandsOff,
}

/// What an episode is: everything that decides it, so a rerun after a crash is the same episode.
#[derive(Clone, Copy, Debug)]
pub(crate) struct EpisodeSpec<'a> {
    /// The round's row.
    pub rid: RoundId,
    /// The round's index (0: the base demonstrations).
    pub round: u32,
    /// The arm it is recorded for.
    pub arm: ArmId,
    /// What it is run for.
    pub purpose: EpisodePurpose,
    /// Whether the operator may take over.
    pub supervision: Supervision,
    /// The stored pick it runs.
    pub pick: &'a Pick,
    /// The evaluation block (evaluations only).
    pub block: Option<BlockId>,
    /// The initial state.
    pub state: &'a [f64],
}

impl Campaign<'_> {
    /// Runs the episode `spec` says and records it; `policy` acts whenever the robot hands it
    /// control. An episode the operator aborts on the console is recorded as aborted and run
    /// again from its initial state.
    pub(crate) fn run_episode(
        &mut self,
        spec: &EpisodeSpec,
        mut policy: Option<&mut Policy>,
    ) -> Result<EpisodeReport, Failure> {
        let EpisodeSpec { rid, round, arm, purpose, supervision, pick, block, state } = *spec;
        let supervised = supervision == Supervision::Operator;
        loop {
            let placement = self.task.place(state).map_err(other)?;
            let sequence = self.store.episodes().map_err(other)?.len() + 1;
            let path = self.dir.join("episodes").join(format!("{sequence:05}-r{round}-{}.mcap", purpose.as_str()));
            // The operator's variation and the policy's noise: derived from the campaign seed and
            // what the episode is (round, arm's method, purpose, the pick's position in its plan), not
            // from how many episodes ran before (so a resumed campaign reruns an episode exactly) nor
            // from store row ids (so an arm's episodes do not depend on the other arms). An
            // evaluation episode's leaves the arm out: common random numbers, so at a given
            // evaluation state and draw every arm meets the same noise and a paired difference
            // comes from the arms, not the draws.
            let arm_key = if purpose == EpisodePurpose::Evaluation { 0 } else { self.arm_key(arm) };
            let episode_seed =
                super::run::salt::episode(self.config.seed, arm_key, round, pick.position, purpose as u64);
            let robot_purpose = match purpose {
                EpisodePurpose::Collection if !supervised => EpisodePurpose::Evaluation,
                p => p,
            };
            // The console and the lab's code: the blinded label of an evaluation episode, never
            // its arm.
            let label = match block {
                Some(b) => self
                    .store
                    .evaluation_blocks(rid)
                    .map_err(other)?
                    .into_iter()
                    .find(|x| x.id == b)
                    .and_then(|x| x.keys.into_iter().find(|(a, _)| *a == arm))
                    .map(|(_, l)| l),
                None => None,
            };
            let console = self.console.clone();
            if let Some(c) = &console {
                c.between_episodes();
                c.setup(&EpisodeSetup {
                    round,
                    purpose: robot_purpose,
                    label: label.clone(),
                    state,
                    placement: &placement,
                });
            }
            // The lab's code runs the policy of an external episode; the runner runs it otherwise.
            let runner_acts = self.robots.external().is_none();
            let max_frame_age = self.config.policy.max_frame_age_s;
            let mut robot: Box<dyn EpisodeRobot + '_> = match self.robots.external() {
                Some(api) => {
                    let (next, actor, critic) = self.next_external(
                        round,
                        arm,
                        robot_purpose,
                        supervised,
                        label,
                        state,
                        &placement,
                        episode_seed,
                        policy.is_some(),
                    );
                    Box::new(ExternalEpisode::new(api, next, actor, critic))
                }
                None => self.robots.episode(episode_seed, &placement)?,
            };
            // Waiting for the robot and the operator: the reset (a person placing the objects, on
            // a real robot) and, below, the outcome label.
            let reset_started = std::time::Instant::now();
            let reset = robot.reset(&placement, robot_purpose);
            let mut waited_s = reset_started.elapsed().as_secs_f64();
            let mut obs = match reset {
                Ok(o) => o,
                Err(e) => {
                    if let Some(c) = &console {
                        c.message(&format!("the robot could not reset: {e}"));
                    }
                    return Err(other(e));
                }
            };
            if let Some(reason) = robot.aborted() {
                // Called off before it started: nothing recorded, offered again.
                log::info!("{} episode aborted by the lab's code: {reason}", purpose.as_str());
                spent_on_episode(&mut self.store, rid, arm, "aborted", 0.0, waited_s)?;
                continue;
            }
            let frameless = robot.frameless();
            let cameras = robot.recorder_cameras();
            let operator_labels = robot.operator_labels();
            if let Err(e) = super::train::check_robot(&self.config, robot.observation_layout(), &cameras) {
                let _ = robot.stop();
                return Err(e);
            }
            // What the policy sees: the observation values its models name (by the robot's
            // layout) and the latest frames of their cameras; checked before anything is recorded.
            let mut seeing = match policy.as_deref_mut() {
                Some(p) if runner_acts => match seeing(p, &*robot, &cameras, max_frame_age) {
                    Ok(v) => Some(v),
                    Err(e) => {
                        let _ = robot.stop();
                        if let Some(c) = &console {
                            c.message(&format!("the episode cannot start: {}", e.message()));
                        }
                        return Err(e);
                    }
                },
                _ => None,
            };
            if let Some(c) = &console {
                c.control_period(robot.control_period());
                c.running();
            }
            let new = NewEpisode {
                round: rid,
                arm,
                purpose,
                pick: Some(pick.id),
                block,
                initial_state: json!(state),
                mcap_path: path.to_string_lossy().into_owned(),
            };
            let options = RecorderOptions {
                cameras: cameras.clone(),
                observation_layout: robot.observation_layout().to_vec(),
                ..RecorderOptions::default()
            };
            let mut rec =
                Recorder::start(&mut self.store, &new, &self.info.id, &self.info.version, &options).map_err(other)?;
            let started = std::time::Instant::now();
            let mut events: Vec<StageEvent> = Vec::new();
            let mut cf = false;
            let mut labelled: Option<mulligan_core::task::TaskOutcome> = None;
            let mut aborted = false;
            let mut step_index = 0u64;
            let ns = |t: f64| (t.max(0.0) * 1e9) as u64;
            let mut label_wait_s = 0.0;
            let result = (|| -> Result<(), Failure> {
                loop {
                    // An external episode reported without its recording has no frames to record.
                    if frameless {
                        break;
                    }
                    rec.record(ns(obs.time), Record::Observation { step: step_index, values: obs.values.clone() })
                        .map_err(other)?;
                    pass_records(&mut *robot, &mut rec, console.as_ref(), &cameras, seeing.as_mut())?;
                    let steps = match (robot.controller(), policy.as_deref_mut()) {
                        (FrameSource::Policy, Some(policy)) => {
                            // Frames come on their own clock (a real robot's cameras): the first
                            // query of an episode waits a little for each camera's first frame.
                            if let Some(vision) = &mut seeing {
                                let deadline = std::time::Instant::now() + FIRST_FRAMES;
                                while vision.missing() && std::time::Instant::now() < deadline {
                                    std::thread::sleep(std::time::Duration::from_millis(2));
                                    pass_records(
                                        &mut *robot,
                                        &mut rec,
                                        console.as_ref(),
                                        &cameras,
                                        Some(&mut *vision),
                                    )?;
                                }
                            }
                            let frames = match &seeing {
                                Some(vision) if !vision.is_empty() => vision.frames(ns(obs.time))?,
                                _ => Vec::new(),
                            };
                            let views: Vec<mulligan_learn::Frame> =
                                frames.iter().map(|(n, f)| (n.as_str(), f)).collect();
                            let (decision, actions) = decide(policy, &obs.values, &views, episode_seed ^ step_index)?;
                            let chunk: Vec<Vec<f64>> = decision
                                .chunk
                                .chunks_exact(Action::DIM)
                                .map(|a| a.iter().map(|&v| f64::from(v)).collect())
                                .collect();
                            let bon_scores = decision.q.iter().map(|&q| f64::from(q)).collect();
                            rec.record(
                                ns(obs.time),
                                Record::ActionChunk {
                                    step: step_index,
                                    chunk,
                                    bon_scores,
                                    chosen: decision.index as u32,
                                },
                            )
                            .map_err(other)?;
                            robot.execute(&actions).map_err(other)?
                        }
                        _ => vec![robot.step(None).map_err(other)?],
                    };
                    let mut done = false;
                    for (j, s) in steps.iter().enumerate() {
                        if j > 0 {
                            rec.record(ns(obs.time), Record::Observation { step: s.index, values: obs.values.clone() })
                                .map_err(other)?;
                        }
                        rec.record(
                            ns(s.observation.time),
                            Record::Action { step: s.index, source: s.source, values: s.action.to_array().to_vec() },
                        )
                        .map_err(other)?;
                        for e in &s.events {
                            // Stage indices can come from the network (a robot's operator
                            // events): one the task does not have is dropped, not judged.
                            let Some(stage) = self.info.stages.get(e.stage as usize).map(|st| st.name.clone()) else {
                                log::warn!(
                                    "ignored an event of stage {} (the task has {} stages)",
                                    e.stage,
                                    self.info.stages.len()
                                );
                                continue;
                            };
                            let event = if e.kind == EventKind::Reached {
                                StageEventKind::Complete
                            } else {
                                StageEventKind::Fail
                            };
                            rec.record(ns(e.time), Record::Stage { step: s.index, stage, event }).map_err(other)?;
                            events.push(*e);
                        }
                        for op in robot.take_operator_events() {
                            match op {
                                OperatorEvent::InterventionStart { step, time } => {
                                    rec.record(ns(time), Record::Intervention { step, start: true })
                                }
                                OperatorEvent::InterventionEnd { step, time } => {
                                    rec.record(ns(time), Record::Intervention { step, start: false })
                                }
                                OperatorEvent::CounterfactualRequested { time } => {
                                    cf = true;
                                    rec.record(
                                        ns(time),
                                        Record::Counterfactual {
                                            step: s.index,
                                            note: "requested by the operator".into(),
                                        },
                                    )
                                }
                                OperatorEvent::Outcome(o) => {
                                    labelled = valid_label(o, self.info.stages.len()).or(labelled);
                                    Ok(())
                                }
                            }
                            .map_err(other)?;
                        }
                        obs = s.observation.clone();
                        step_index = s.index + 1;
                        done |= s.done;
                        if let Some(c) = &console {
                            c.tick(step_index, s.source);
                        }
                    }
                    pass_records(&mut *robot, &mut rec, console.as_ref(), &cameras, seeing.as_mut())?;
                    if console.as_ref().is_some_and(Console::abort_requested) {
                        aborted = true;
                        return Ok(());
                    }
                    if done {
                        break;
                    }
                }
                // A robot the operator labels, and no label yet: the console's Outcome screen, and the
                // campaign waits for the label (or an Abort).
                if operator_labels && labelled.is_none() {
                    if let Some(c) = &console {
                        c.ask_outcome();
                    }
                    let asked = std::time::Instant::now();
                    let deadline = asked + robot.label_timeout();
                    while labelled.is_none() {
                        if console.as_ref().is_some_and(Console::abort_requested) {
                            aborted = true;
                            return Ok(());
                        }
                        if std::time::Instant::now() > deadline {
                            return Err(Failure::other(format!(
                                "no outcome label within {:.0} s (the operator's UI labels each episode: success or failure STAGE)",
                                robot.label_timeout().as_secs_f64()
                            )));
                        }
                        labelled = robot
                            .wait_for_outcome(std::time::Duration::from_millis(100))
                            .and_then(|o| valid_label(o, self.info.stages.len()));
                    }
                    label_wait_s = asked.elapsed().as_secs_f64();
                    for op in robot.take_operator_events() {
                        if let OperatorEvent::CounterfactualRequested { time } = op {
                            cf = true;
                            rec.record(
                                ns(time),
                                Record::Counterfactual { step: step_index, note: "requested by the operator".into() },
                            )
                            .map_err(other)?;
                        }
                    }
                }
                Ok(())
            })();
            // The robot holds still; what it handed over since the last step is recorded too.
            let stopped = robot.stop().map_err(other);
            let rest = robot.take_records().into_iter().try_for_each(|(t, r)| rec.record(t, r)).map_err(other);
            let health = robot.health();
            if health.rejected > 0 || health.dropped_records > 0 {
                log::warn!(
                    "{} episode: the robot plugin rejected {} message(s) (last: {}) and dropped {} record(s)",
                    purpose.as_str(),
                    health.rejected,
                    health.last_rejection.as_deref().unwrap_or("-"),
                    health.dropped_records
                );
            }
            if let Err(e) = result.and(stopped).and(rest) {
                let why = e.message();
                let _ = rec.abort(&mut self.store, &why);
                if let Some(c) = &console {
                    c.message(&format!("the episode stopped: {why}"));
                    c.finished(false, None, true, started.elapsed().as_secs_f64());
                }
                return Err(e);
            }
            // The episode's time: the label's wait is the operator's, the rest the episode's.
            waited_s += label_wait_s;
            let wall_s = (started.elapsed().as_secs_f64() - label_wait_s).max(0.0);
            if aborted {
                rec.abort(&mut self.store, "aborted by the operator").map_err(other)?;
                if let Some(c) = &console {
                    c.finished(false, None, true, started.elapsed().as_secs_f64());
                }
                spent_on_episode(&mut self.store, rid, arm, "aborted", wall_s, waited_s)?;
                continue;
            }
            let mut outcome = self.task.outcome(&events).map_err(other)?;
            // On a robot the operator labels, the label is the outcome: where the stage events the
            // robot reported (if any) say otherwise, the stages the label says were reached are
            // recorded and judged instead.
            if let (true, Some(o)) = (operator_labels, &labelled)
                && (o.success != outcome.success || o.failed_stage != outcome.failed_stage)
            {
                let reached = if o.success { self.info.stages.len() as u32 } else { o.failed_stage.unwrap_or(0) };
                events =
                    (0..reached).map(|stage| StageEvent { stage, kind: EventKind::Reached, time: obs.time }).collect();
                for e in &events {
                    let stage = self
                        .info
                        .stages
                        .get(e.stage as usize)
                        .map_or_else(|| e.stage.to_string(), |st| st.name.clone());
                    if let Err(err) = rec
                        .record(ns(e.time), Record::Stage { step: step_index, stage, event: StageEventKind::Complete })
                    {
                        let _ = rec.abort(&mut self.store, &err.to_string());
                        return Err(other(err));
                    }
                }
                outcome = self.task.outcome(&events).map_err(other)?;
            }
            let failed_stage =
                outcome.failed_stage.and_then(|s| self.info.stages.get(s as usize)).map(|s| s.name.clone());
            let recording = rec
                .finish(
                    &mut self.store,
                    &RecOutcome {
                        success: outcome.success,
                        failed_stage: failed_stage.clone(),
                        score: Some(outcome.score),
                        duration_s: obs.time,
                    },
                )
                .map_err(other)?;
            if let Some(c) = &console {
                c.finished(outcome.success, failed_stage.clone(), false, started.elapsed().as_secs_f64());
            }
            spent_on_episode(&mut self.store, rid, arm, purpose.as_str(), wall_s, waited_s)?;
            return Ok(EpisodeReport {
                purpose,
                success: outcome.success,
                failed_stage,
                frames: recording.frames,
                human_frames: recording.human_frames,
                interventions: recording.interventions,
                counterfactual_requested: cf,
                wall_s,
                waited_s,
                robot_rejected: health.rejected,
                robot_dropped_records: health.dropped_records,
            });
        }
    }
}

/// Readies `policy` for `robot` (its observation values found in the robot's layout) and what it
/// will see: the latest frame of each camera it takes among the robot's `cameras`, none older
/// than `max_frame_age` (default: two control periods).
pub(crate) fn seeing(
    policy: &mut Policy,
    robot: &(dyn EpisodeRobot + '_),
    cameras: &[mulligan_store::recorder::Camera],
    max_frame_age: Option<f64>,
) -> Result<Vision, Failure> {
    let age = max_frame_age.unwrap_or(2.0 * robot.control_period());
    policy.on_robot(robot.observation_layout()).or_input(|| "the policy cannot run on this robot")?;
    let names: Vec<&str> = policy.cameras().iter().map(|c| c.name.as_str()).collect();
    Vision::new(&names, cameras, age)
}

/// The policy's decision at the robot's observation `obs` (and camera `views`) with `seed`, and
/// the actions it executes, clamped to the robot's range.
pub(crate) fn decide(
    policy: &mut Policy,
    obs: &[f64],
    views: &[mulligan_learn::Frame],
    seed: u64,
) -> Result<(mulligan_learn::Decision, Vec<Action>), Failure> {
    let decision = policy.act_on_robot(obs, views, seed).map_err(other)?;
    let actions = decision
        .executed
        .chunks_exact(Action::DIM)
        .map(|a| Action::clamped(&a.iter().map(|&v| f64::from(v)).collect::<Vec<_>>()))
        .collect::<Result<_, _>>()
        .map_err(other)?;
    Ok((decision, actions))
}

/// Records an episode's time in the store's ledger: `wall_s` running it (as `what`, its purpose),
/// `waited_s` waiting for the robot and the operator.
fn spent_on_episode(
    store: &mut Store,
    rid: RoundId,
    arm: ArmId,
    what: &str,
    wall_s: f64,
    waited_s: f64,
) -> Result<(), Failure> {
    for (activity, seconds) in [(Activity::Episodes, wall_s), (Activity::Operator, waited_s)] {
        let t = TimeSpent { round: Some(rid), arm: Some(arm), activity, what: what.into(), seconds };
        store.add_time_spent(&t).map_err(other)?;
    }
    Ok(())
}

/// How long a seeing policy's first query of an episode waits for each camera's first frame.
const FIRST_FRAMES: std::time::Duration = std::time::Duration::from_secs(2);

/// Records what the robot handed over since the last call (robot state, camera frames), shows
/// its camera frames on the console, and keeps the latest frame of each camera a seeing policy
/// takes (`vision`) for its next query.
fn pass_records(
    robot: &mut (dyn EpisodeRobot + '_),
    rec: &mut Recorder,
    console: Option<&Console>,
    cameras: &[mulligan_store::recorder::Camera],
    mut vision: Option<&mut Vision>,
) -> Result<(), Failure> {
    for (t, r) in robot.take_records() {
        if let Some(c) = console {
            show_frame(c, cameras, &r);
        }
        if let Some(v) = vision.as_deref_mut() {
            v.keep(t, &r);
        }
        rec.record(t, r).map_err(other)?;
    }
    Ok(())
}

/// Hands a camera frame among the robot's records to the console: compressed frames as they
/// are, raw `rgb8` / `bgr8` / `mono8` ones as PNG.
fn show_frame(console: &Console, cameras: &[mulligan_store::recorder::Camera], record: &Record) {
    let (index, frame) = match record {
        Record::CompressedImage { camera, image } => {
            let mime = if image.format.to_ascii_lowercase().contains("png") { "image/png" } else { "image/jpeg" };
            (*camera, Frame { mime, bytes: std::sync::Arc::new(image.data.clone()) })
        }
        Record::Image { camera, image } => match raw_png(image) {
            Some(bytes) => (*camera, Frame { mime: "image/png", bytes: std::sync::Arc::new(bytes) }),
            None => return,
        },
        _ => return,
    };
    let name = cameras.get(index).map_or("camera", |c| c.name.as_str());
    console.camera(index, name, frame);
}

/// A raw `sensor_msgs/Image` as PNG (`None` for frames that are not 8-bit pictures).
fn raw_png(image: &mulligan_store::cdr::Image) -> Option<Vec<u8>> {
    let rgb = mulligan_payload::pixels::Rgb8::from_image(image).ok()?;
    let rgba: Vec<u8> = rgb.data.chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect();
    let size = resvg::tiny_skia::IntSize::from_wh(rgb.width, rgb.height)?;
    resvg::tiny_skia::Pixmap::from_vec(rgba, size)?.encode_png().ok()
}

impl Campaign<'_> {
    /// What the lab's code is told about an external episode, and the models it deploys.
    #[allow(clippy::too_many_arguments)]
    fn next_external(
        &self,
        round: u32,
        arm: ArmId,
        purpose: EpisodePurpose,
        supervised: bool,
        label: Option<String>,
        state: &[f64],
        placement: &mulligan_core::task::Placement,
        seed: u64,
        deployed: bool,
    ) -> (NextEpisode, Option<std::path::PathBuf>, Option<std::path::PathBuf>) {
        let method = self.arms.iter().find(|(a, _)| *a == arm).map(|(_, m)| *m);
        let (actor, critic, policy) = match method.filter(|_| deployed) {
            Some(m) => {
                let (_, actor, critic) = self.model_files(round, m);
                let rerank = m.critic() && round >= self.config.policy.rerank_from_round;
                let best_of_n = if rerank { self.config.policy.best_of_n as u32 } else { 1 };
                (Some(actor), m.critic().then_some(critic), Some(PolicyUse { seed, best_of_n, rerank }))
            }
            None => (None, None, None),
        };
        let next = NextEpisode {
            id: 0,
            round,
            purpose: purpose.as_str(),
            supervised,
            label,
            initial_state: state.to_vec(),
            placement: placement.clone(),
            models: None,
            policy,
            horizon_steps: self.config.horizon_steps,
        };
        (next, actor, critic)
    }
}

/// An operator's label, if its failed stage is one the task has (`stages` of them); a label
/// naming another stage (it can come from the network) is dropped with a warning.
fn valid_label(o: TaskOutcome, stages: usize) -> Option<TaskOutcome> {
    match o.failed_stage {
        Some(s) if s as usize >= stages => {
            log::warn!("ignored an outcome label `failure {s}` (the task has {stages} stages, 0..{stages})");
            None
        }
        _ => Some(o),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_naming_a_stage_the_task_lacks_are_dropped() {
        let failure = |s| TaskOutcome { success: false, failed_stage: Some(s), score: 0.0 };
        let success = TaskOutcome { success: true, failed_stage: None, score: 1.0 };
        assert_eq!(valid_label(success, 2), Some(success));
        assert_eq!(valid_label(failure(1), 2), Some(failure(1)));
        assert_eq!(valid_label(failure(2), 2), None);
        assert_eq!(valid_label(failure(u32::MAX), 2), None);
    }
}
