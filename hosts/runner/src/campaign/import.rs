//! `mulligan import lerobot`: a LeRobot dataset's episodes as a campaign's round-0
//! demonstrations, for demonstrations recorded with the lab's own tools (`lerobot-record`) at
//! the campaign's Sobol states, or a Mulligan export brought back. Dataset episode `i` is the
//! demonstration of pick `i` of round 0's plan unless a map says otherwise
//! (`[{"episode": 3, "pick": 0, "success": true}, …]`). Everything is checked before anything
//! is recorded: each pick exists and has no demonstration yet; a Mulligan export's initial
//! state is the pick's, bit for bit; every action is a valid one; observations have one length
//! (and the campaign's, if it has episodes); the outcome is known (the export's, `next.success`
//! on the last frame, or the map's) and, where the export has stage events, the task scores
//! them the same. Each is then recorded as the episode loop records one, and `campaign run`
//! goes on from there.

use std::path::Path;

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_core::task::{EventKind, StageEvent, TaskOutcome};
use mulligan_robot::Action;
use mulligan_store::recorder::{Outcome as RecOutcome, Record, Recorder, RecorderOptions, StageEventKind};
use mulligan_store::store::NewEpisode;
use serde::Deserialize;
use serde_json::json;

use super::run::Campaign;
use crate::{Context, Failure, other};

/// One line of a map: the dataset's episode, the round-0 pick it demonstrates, and its outcome
/// where the dataset does not say.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MapEntry {
    episode: i64,
    pick: usize,
    #[serde(default)]
    success: Option<bool>,
    #[serde(default)]
    failed_stage: Option<u32>,
}

/// What one dataset episode becomes.
struct Planned {
    pick: usize,
    episode: mulligan_lerobot::LeRobotEpisode,
    events: Vec<(u64, String, StageEventKind, StageEvent)>,
    outcome: TaskOutcome,
    duration_s: f64,
}

impl Campaign<'_> {
    /// Imports the episodes of the dataset at `dataset` (mapped by the JSON file `map`, if
    /// given) as round-0 demonstrations; returns the picks filled.
    pub fn import_lerobot(&mut self, dataset: &Path, map: Option<&Path>) -> Result<Vec<usize>, Failure> {
        let (fps, episodes) = mulligan_lerobot::read(dataset).map_err(|e| match e {
            mulligan_lerobot::LeRobotError::Invalid { .. } => crate::input(e),
            e => other(e),
        })?;
        let entries: Vec<MapEntry> = match map {
            Some(path) => {
                let text = std::fs::read_to_string(path).or_input(|| format!("--map {}", path.display()))?;
                serde_json::from_str(&text).or_input(|| "--map")?
            }
            None => episodes
                .iter()
                .enumerate()
                .map(|(i, e)| MapEntry { episode: e.index, pick: i, success: None, failed_stage: None })
                .collect(),
        };
        let (r0, plan) = self.demo_plan()?;
        let states = Self::states_of(&plan)?;
        let width = self.observation_width()?;
        let mut planned: Vec<Planned> = Vec::new();
        for (i, m) in entries.iter().enumerate() {
            let field = |name: &str| format!("--map[{i}].{name}");
            let e = episodes.iter().find(|e| e.index == m.episode).ok_or_else(|| {
                Failure::input(format!("{}: the dataset has no episode {}", field("episode"), m.episode))
            })?;
            let pick = plan.picks.get(m.pick).ok_or_else(|| {
                Failure::input(format!(
                    "{}: round 0 has {} picks (0..{})",
                    field("pick"),
                    plan.picks.len(),
                    plan.picks.len()
                ))
            })?;
            if self.done(pick.id, EpisodePurpose::Demo)? || planned.iter().any(|p| p.pick == m.pick) {
                return Err(Failure::input(format!("{}: pick {} already has a demonstration", field("pick"), m.pick)));
            }
            planned.push(self.check(e, m, &states[m.pick], width, fps, &field)?);
        }
        let mut filled = Vec::new();
        for p in planned {
            self.record_imported(r0, &plan.picks[p.pick], &states[p.pick], &p, fps)?;
            filled.push(p.pick);
        }
        Ok(filled)
    }

    /// The observation length of the campaign's recorded episodes, if it has any.
    fn observation_width(&self) -> Result<Option<usize>, Failure> {
        for ep in self.store.episodes().map_err(other)? {
            if let Some(f) = mulligan_store::dataset::episode_frames(&self.store, &ep).map_err(other)?.first() {
                return Ok(Some(f.observation.len()));
            }
        }
        Ok(None)
    }

    /// One dataset episode checked field by field against its pick, the task and the campaign.
    fn check(
        &mut self,
        e: &mulligan_lerobot::LeRobotEpisode,
        m: &MapEntry,
        state: &[f64],
        width: Option<usize>,
        fps: u32,
        field: &dyn Fn(&str) -> String,
    ) -> Result<Planned, Failure> {
        let at = |k: usize| format!("dataset episode {} frame {k}", e.index);
        let width = width.or(e.frames.first().map(|f| f.1.len()));
        for (k, (_, obs, act)) in e.frames.iter().enumerate() {
            if Some(obs.len()) != width {
                return Err(Failure::input(format!(
                    "{}: {} observation values, the campaign's have {}",
                    at(k),
                    obs.len(),
                    width.unwrap_or(0)
                )));
            }
            Action::from_slice(act).or_input(|| format!("{}: action", at(k)))?;
        }
        if e.frames.is_empty() {
            return Err(Failure::input(format!("dataset episode {}: no frames", e.index)));
        }
        let mut events = Vec::new();
        if let Some(meta) = &e.mulligan {
            if meta.initial_state.len() != state.len()
                || meta.initial_state.iter().zip(state).any(|(a, b)| a.to_bits() != b.to_bits())
            {
                return Err(Failure::input(format!(
                    "{}: dataset episode {} starts at {:?}, pick {} is at {state:?}",
                    field("pick"),
                    e.index,
                    meta.initial_state,
                    m.pick
                )));
            }
            for r in &meta.stage_events {
                let (kind, event) = match r.event.as_str() {
                    "complete" => (StageEventKind::Complete, Some(EventKind::Reached)),
                    "fail" => (StageEventKind::Fail, Some(EventKind::Lost)),
                    "enter" => (StageEventKind::Enter, None),
                    other => {
                        return Err(Failure::input(format!("dataset episode {}: stage event {other:?}", e.index)));
                    }
                };
                let stage = self.info.stages.iter().position(|s| s.name == r.stage).ok_or_else(|| {
                    Failure::input(format!("dataset episode {}: the task has no stage {:?}", e.index, r.stage))
                })? as u32;
                let time = r.step as f64 / f64::from(fps);
                let judged = StageEvent { stage, kind: event.unwrap_or(EventKind::Reached), time };
                events.push((r.step, r.stage.clone(), kind, judged));
            }
        }
        let judged: Vec<StageEvent> =
            events.iter().filter(|(_, _, k, _)| *k != StageEventKind::Enter).map(|(_, _, _, ev)| *ev).collect();
        let said = e.mulligan.as_ref().map(|meta| meta.success).or(e.success).or(m.success);
        let outcome = if e.mulligan.is_some() {
            let o = self.task.outcome(&judged).map_err(other)?;
            if Some(o.success) != said {
                return Err(Failure::input(format!(
                    "dataset episode {}: its stage events score a {}, the dataset says {}",
                    e.index,
                    if o.success { "success" } else { "failure" },
                    if o.success { "a failure" } else { "a success" }
                )));
            }
            o
        } else {
            let success = said.ok_or_else(|| {
                Failure::input(format!(
                    "{}: the dataset does not say whether episode {} succeeded",
                    field("success"),
                    e.index
                ))
            })?;
            let stages = self.info.stages.len() as u32;
            match m.failed_stage {
                Some(_) if success => {
                    return Err(Failure::input(format!("{}: a success has no failed stage", field("failed_stage"))));
                }
                Some(k) if k >= stages => {
                    return Err(Failure::input(format!(
                        "{}: {k}, the task has {stages} stages",
                        field("failed_stage")
                    )));
                }
                _ => {}
            }
            // No stage events: the stages the outcome says were reached, at the last frame.
            let reached = if success { stages } else { m.failed_stage.unwrap_or(0) };
            let time = e.frames.len() as f64 / f64::from(fps);
            let last = e.frames.len() as u64 - 1;
            for stage in 0..reached {
                let name = self.info.stages[stage as usize].name.clone();
                events.push((
                    last,
                    name,
                    StageEventKind::Complete,
                    StageEvent { stage, kind: EventKind::Reached, time },
                ));
            }
            let judged: Vec<StageEvent> = events.iter().map(|(_, _, _, ev)| *ev).collect();
            self.task.outcome(&judged).map_err(other)?
        };
        let duration_s = e.mulligan.as_ref().map_or(e.frames.len() as f64 / f64::from(fps), |meta| meta.duration_s);
        Ok(Planned { pick: m.pick, episode: e.clone(), events, outcome, duration_s })
    }

    /// Records one checked episode as the demonstration of `pick`.
    fn record_imported(
        &mut self,
        r0: mulligan_store::store::RoundId,
        pick: &mulligan_store::store::Pick,
        state: &[f64],
        p: &Planned,
        fps: u32,
    ) -> Result<(), Failure> {
        let sequence = self.store.episodes().map_err(other)?.len() + 1;
        let path = self.dir.join("episodes").join(format!("{sequence:05}-r0-demo.mcap"));
        let new = NewEpisode {
            round: r0,
            arm: self.base,
            purpose: EpisodePurpose::Demo,
            pick: Some(pick.id),
            block: None,
            initial_state: json!(state),
            mcap_path: path.to_string_lossy().into_owned(),
        };
        let mut rec =
            Recorder::start(&mut self.store, &new, &self.info.id, &self.info.version, &RecorderOptions::default())
                .map_err(other)?;
        let ns = |step: u64| (step as f64 / f64::from(fps) * 1e9) as u64;
        let result = (|| -> Result<(), mulligan_store::recorder::RecordError> {
            let mut previous = FrameSource::Human;
            let mut events = p.events.iter().peekable();
            for (k, (source, obs, act)) in p.episode.frames.iter().enumerate() {
                let step = k as u64;
                if *source != previous && k > 0 {
                    rec.record(ns(step), Record::Intervention { step, start: *source == FrameSource::Human })?;
                }
                previous = *source;
                rec.record(ns(step), Record::Observation { step, values: obs.clone() })?;
                rec.record(ns(step), Record::Action { step, source: *source, values: act.clone() })?;
                while let Some((s, stage, kind, _)) = events.next_if(|e| e.0 <= step) {
                    rec.record(ns(*s), Record::Stage { step: *s, stage: stage.clone(), event: *kind })?;
                }
            }
            Ok(())
        })();
        if let Err(e) = result {
            let _ = rec.abort(&mut self.store, &e.to_string());
            return Err(other(e));
        }
        let failed_stage =
            p.outcome.failed_stage.and_then(|s| self.info.stages.get(s as usize)).map(|s| s.name.clone());
        rec.finish(
            &mut self.store,
            &RecOutcome {
                success: p.outcome.success,
                failed_stage,
                score: Some(p.outcome.score),
                duration_s: p.duration_s,
            },
        )
        .map_err(other)?;
        Ok(())
    }
}
