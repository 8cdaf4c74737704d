//! `robot = "external"`: the lab's own code runs the episodes (LeRobot, a ROS stack, anything),
//! and the campaign keeps its brain: it plans, blinds, records the outcomes and trains as on any
//! robot. The lab asks the runner's HTTP server (the console's, `/v1/`) for the next episode, runs
//! it, optionally uploads the episode's recording, and reports how it ended:
//!
//! | call | what |
//! |---|---|
//! | `GET /v1/episodes/next` | `{"status": "ready", "episode": {…}}` (see [`NextEpisode`]), or `"waiting"` (the campaign trains or plans; ask again), or `"complete"` |
//! | `GET /v1/episodes/ID/actor.onnx`, `…/critic.onnx` | the models to deploy for it |
//! | `PUT /v1/episodes/ID/recording` | the episode's data: an MCAP file in Mulligan's episode format (`/mulligan/observation`, `/mulligan/action`, and optionally `/mulligan/stage`, `/mulligan/intervention`, `/mulligan/counterfactual`) |
//! | `POST /v1/episodes/ID/report` | `{"success": bool, "failed_stage": N or null, "duration_s": S}` ([`Report`]) |
//! | `POST /v1/episodes/ID/abort` | `{"reason": "…"}`: the episode is offered again, nothing recorded |
//!
//! Every refusal is a JSON `{"error": …, "field": …}` naming the field, with a 4xx status, and
//! changes nothing. The campaign side is [`External`]: [`ExternalEpisode`] is the robot the episode
//! loop drives; its reset waits for the lab's report and its steps replay the uploaded recording,
//! so what the store, the recorder, the trainer and the report see is what any robot gives them.
//! Without a recording the episode has no frames (its outcome still counts; train with
//! `train.command` on the lab's own data).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_core::task::{EventKind, Placement, StageEvent, TaskInfo, TaskOutcome};
use mulligan_robot::{Action, Observation, OperatorEvent, Robot, RobotError, Step};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::robot::EpisodeRobot;

/// The largest recording the API takes (bytes).
pub const MAX_RECORDING_BYTES: usize = 256 << 20;

/// The answer to `GET /v1/episodes/next`.
#[derive(Clone, Debug, Serialize, JsonSchema)]
#[serde(tag = "status", rename_all = "lowercase")]
#[schemars(rename = "Next")]
pub enum NextAnswer {
    /// The campaign waits for this episode.
    Ready {
        /// What to run.
        episode: NextEpisode,
    },
    /// The campaign trains or plans: ask again.
    Waiting,
    /// The campaign is complete.
    Complete,
}

/// What the lab is told about the episode the campaign waits for.
#[derive(Clone, Debug, Serialize, JsonSchema)]
pub struct NextEpisode {
    /// This offer's id, which the recording, the report and an abort name.
    pub id: u64,
    /// The round (0: the base demonstrations).
    pub round: u32,
    /// What the robot runs it for: `demo`, `counterfactual`, `collection` (the operator may
    /// take over) or `evaluation` (hands off).
    #[schemars(extend("enum" = ["demo", "counterfactual", "collection", "evaluation"]))]
    pub purpose: &'static str,
    /// Whether the operator may take over.
    pub supervised: bool,
    /// The blinded label of an evaluation episode (never the arm).
    pub label: Option<String>,
    /// The initial state, one value per dimension of the task's reset space.
    pub initial_state: Vec<f64>,
    /// Where every object goes (the task plugin's placement: `{"objects": [{"name", "kind",
    /// "pose": {"x", "y", "z", "yaw"}, "height", "outlines"}]}`).
    #[schemars(with = "serde_json::Map<String, Value>")]
    pub placement: Placement,
    /// The models to deploy (URLs on this server), when the policy acts.
    pub models: Option<Models>,
    /// How the runner would deploy them: the seed of the policy's noise, samples per decision,
    /// and whether the critic reranks them.
    pub policy: Option<PolicyUse>,
    /// Control steps before the episode is cut off.
    pub horizon_steps: u64,
}

/// Where an episode's models are.
#[derive(Clone, Debug, Serialize, JsonSchema)]
pub struct Models {
    /// The actor (ONNX).
    pub actor: String,
    /// The critic (ONNX), for an arm that has one.
    pub critic: Option<String>,
}

/// How the runner deploys a policy.
#[derive(Clone, Debug, Serialize, JsonSchema)]
pub struct PolicyUse {
    /// The seed of the policy's noise for this episode (step `k` uses `seed ^ k`).
    pub seed: u64,
    /// Chunks drawn per decision.
    pub best_of_n: u32,
    /// Whether the critic picks the best of them (else the first).
    pub rerank: bool,
}

/// How the lab says an episode ended.
#[derive(Clone, Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Report {
    /// Whether the task was completed.
    pub success: bool,
    /// For a failure, the earliest stage not held at the end (index into the task's stages).
    #[serde(default)]
    pub failed_stage: Option<u32>,
    /// The episode's length (s), robot time.
    #[schemars(range(min = 0.0))]
    pub duration_s: f64,
}

/// Why the lab calls an episode off.
#[derive(Clone, Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Abort {
    /// What happened (kept in the log).
    pub reason: String,
}

/// A refusal's body.
#[derive(Clone, Debug, Serialize, JsonSchema)]
#[schemars(rename = "Error")]
pub struct ErrorBody {
    /// The field, then why.
    pub error: String,
    /// The field or path part at fault.
    pub field: String,
}

impl From<&ApiError> for ErrorBody {
    fn from(e: &ApiError) -> Self {
        ErrorBody { error: format!("{}: {}", e.field, e.message), field: e.field.clone() }
    }
}

/// A refusal of the API: the HTTP status, the field, and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ApiError {
    /// 400 (bad input), 404 (no such episode), 409 (out of turn) or 413 (too large).
    pub status: u16,
    /// The field or path part at fault.
    pub field: String,
    /// Why.
    pub message: String,
}

fn refuse(status: u16, field: &str, message: impl Into<String>) -> ApiError {
    ApiError { status, field: field.into(), message: message.into() }
}

/// What the campaign offers, with what only the server needs.
struct Offer {
    next: NextEpisode,
    actor: Option<PathBuf>,
    critic: Option<PathBuf>,
    recording: Option<Vec<u8>>,
}

/// What the episode loop gets back.
pub(crate) enum Answer {
    /// The lab ran it: its label, its length, and the replay of its recording (if any).
    Ran { label: TaskOutcome, duration_s: f64, replay: Option<Replay> },
    /// The lab aborted it (offered again).
    Aborted(String),
}

#[derive(Default)]
struct State {
    offer: Option<Offer>,
    answer: Option<Answer>,
    complete: bool,
    next_id: u64,
}

/// The campaign's side of the API, shared with the server.
#[derive(Clone)]
pub struct External {
    inner: Arc<(Mutex<State>, Condvar)>,
    info: Arc<TaskInfo>,
}

impl External {
    /// The API for a campaign of `info`'s task.
    pub fn new(info: &TaskInfo) -> Self {
        External { inner: Arc::new((Mutex::new(State::default()), Condvar::new())), info: Arc::new(info.clone()) }
    }

    fn state(&self) -> MutexGuard<'_, State> {
        self.inner.0.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Offers an episode (everything but its id) and waits until the lab reports or aborts it.
    pub(crate) fn run(&self, mut next: NextEpisode, actor: Option<PathBuf>, critic: Option<PathBuf>) -> Answer {
        let mut s = self.state();
        s.next_id += 1;
        next.id = s.next_id;
        // The models' URLs name the offer, so they are made here, from the files it deploys.
        next.models = actor.as_ref().map(|_| Models {
            actor: format!("/v1/episodes/{}/actor.onnx", next.id),
            critic: critic.as_ref().map(|_| format!("/v1/episodes/{}/critic.onnx", next.id)),
        });
        s.offer = Some(Offer { next, actor, critic, recording: None });
        s.answer = None;
        loop {
            if let Some(answer) = s.answer.take() {
                s.offer = None;
                return answer;
            }
            s = self.inner.1.wait_timeout(s, Duration::from_millis(200)).unwrap_or_else(PoisonError::into_inner).0;
        }
    }

    /// The campaign is complete: `next` says so from now on.
    pub(crate) fn complete(&self) {
        self.state().complete = true;
    }

    /// `GET /v1/episodes/next`.
    pub fn next(&self) -> Value {
        let s = self.state();
        let answer = match (&s.offer, s.complete) {
            (Some(o), _) if s.answer.is_none() => NextAnswer::Ready { episode: o.next.clone() },
            (_, true) => NextAnswer::Complete,
            _ => NextAnswer::Waiting,
        };
        serde_json::to_value(answer).unwrap_or_default()
    }

    fn current<'s>(s: &'s mut State, id: &str) -> Result<&'s mut Offer, ApiError> {
        let id: u64 = id.parse().map_err(|_| refuse(400, "id", format!("{id:?} is not an episode id")))?;
        match s.offer.as_mut() {
            Some(o) if o.next.id == id && s.answer.is_none() => Ok(o),
            Some(o) if s.answer.is_none() => Err(refuse(
                404,
                "id",
                format!("episode {id} is not the one the campaign waits for (that is {})", o.next.id),
            )),
            _ => Err(refuse(409, "id", format!("episode {id}: the campaign waits for no episode now"))),
        }
    }

    /// `GET /v1/episodes/ID/actor.onnx` (`critic = false`) or `critic.onnx`.
    pub fn model(&self, id: &str, critic: bool) -> Result<Vec<u8>, ApiError> {
        let mut s = self.state();
        let o = Self::current(&mut s, id)?;
        let path = if critic { o.critic.clone() } else { o.actor.clone() };
        let path = path.ok_or_else(|| refuse(404, "model", "this episode deploys no such model"))?;
        std::fs::read(&path).map_err(|e| refuse(409, "model", format!("{}: {e}", path.display())))
    }

    /// `PUT /v1/episodes/ID/recording`.
    pub fn upload(&self, id: &str, bytes: Vec<u8>) -> Result<(), ApiError> {
        if bytes.len() > MAX_RECORDING_BYTES {
            return Err(refuse(413, "recording", format!("{} bytes, more than {MAX_RECORDING_BYTES}", bytes.len())));
        }
        let mut s = self.state();
        Self::current(&mut s, id)?.recording = Some(bytes);
        Ok(())
    }

    /// `POST /v1/episodes/ID/report`: checked against the task and the recording; nothing is
    /// taken unless all of it is good.
    pub fn report(&self, id: &str, body: &[u8]) -> Result<(), ApiError> {
        let report: Report =
            serde_json::from_slice(body).map_err(|e| refuse(400, "report", format!("not a report: {e}")))?;
        let stages = self.info.stages.len() as u32;
        if !(report.duration_s.is_finite() && report.duration_s >= 0.0) {
            return Err(refuse(400, "duration_s", format!("{} is not a length of time", report.duration_s)));
        }
        match (report.success, report.failed_stage) {
            (true, Some(_)) => return Err(refuse(400, "failed_stage", "a success has no failed stage")),
            (false, Some(k)) if k >= stages => {
                return Err(refuse(400, "failed_stage", format!("{k}: the task has {stages} stages")));
            }
            _ => {}
        }
        let label = TaskOutcome {
            success: report.success,
            failed_stage: if report.success { None } else { Some(report.failed_stage.unwrap_or(0)) },
            score: if report.success { 1.0 } else { 0.0 },
        };
        let mut s = self.state();
        let offer = Self::current(&mut s, id)?;
        let replay = match &offer.recording {
            Some(bytes) => Some(replay(bytes, &self.info, report.duration_s)?),
            None => None,
        };
        s.answer = Some(Answer::Ran { label, duration_s: report.duration_s, replay });
        self.inner.1.notify_all();
        Ok(())
    }

    /// `POST /v1/episodes/ID/abort`.
    pub fn abort(&self, id: &str, body: &[u8]) -> Result<(), ApiError> {
        let a: Abort = serde_json::from_slice(body).map_err(|e| refuse(400, "reason", format!("not an abort: {e}")))?;
        let mut s = self.state();
        Self::current(&mut s, id)?;
        s.answer = Some(Answer::Aborted(a.reason));
        self.inner.1.notify_all();
        Ok(())
    }
}

/// An uploaded recording as the steps the robot hands the episode loop.
pub(crate) struct Replay {
    first: Observation,
    steps: Vec<(Step, Vec<OperatorEvent>)>,
}

/// Reads a recording into steps: one per `/mulligan/action` message (steps 0, 1, 2, … in
/// order), each with the observation of its step, the stage events, interventions and
/// counterfactual requests at it; the last step ends the episode at `duration_s`.
fn replay(bytes: &[u8], info: &TaskInfo, duration_s: f64) -> Result<Replay, ApiError> {
    let bad = |m: String| refuse(400, "recording", m);
    let messages = mulligan_store::mcap_reader::messages(bytes).map_err(bad)?;
    let mut observations: BTreeMap<u64, Observation> = BTreeMap::new();
    let mut actions: Vec<(u64, FrameSource, Action)> = Vec::new();
    let mut events: BTreeMap<u64, Vec<StageEvent>> = BTreeMap::new();
    let mut operator: BTreeMap<u64, Vec<OperatorEvent>> = BTreeMap::new();
    let seconds = |ns: u64| ns as f64 / 1e9;
    for m in &messages {
        let topic = m.topic.as_str();
        if !topic.starts_with("/mulligan/") || topic == "/mulligan/header" || topic == "/mulligan/action_chunk" {
            continue;
        }
        let v: Value =
            serde_json::from_slice(&m.data).map_err(|e| bad(format!("{topic} message {}: {e}", m.sequence)))?;
        let step = v["step"].as_u64().ok_or_else(|| bad(format!("{topic} message {}: no `step`", m.sequence)))?;
        let field = |name: &str| bad(format!("{topic} step {step}: bad `{name}`"));
        let floats = |name: &str| -> Result<Vec<f64>, ApiError> {
            v[name]
                .as_array()
                .ok_or_else(|| field(name))?
                .iter()
                .map(|x| x.as_f64().ok_or_else(|| field(name)))
                .collect()
        };
        let time = seconds(m.log_time);
        match topic {
            "/mulligan/observation" => {
                observations.insert(step, Observation { time, values: floats("values")? });
            }
            "/mulligan/action" => {
                let source =
                    v["source"].as_str().and_then(|s| FrameSource::parse(s).ok()).ok_or_else(|| field("source"))?;
                let action =
                    Action::from_slice(&floats("values")?).map_err(|e| bad(format!("{topic} step {step}: {e}")))?;
                if step != actions.len() as u64 {
                    return Err(bad(format!("{topic}: step {step} where step {} was next", actions.len())));
                }
                actions.push((step, source, action));
            }
            "/mulligan/stage" => {
                let name = v["stage"].as_str().ok_or_else(|| field("stage"))?;
                let stage = info
                    .stages
                    .iter()
                    .position(|s| s.name == name)
                    .ok_or_else(|| bad(format!("{topic} step {step}: the task has no stage {name:?}")))?
                    as u32;
                let kind = match v["event"].as_str() {
                    Some("complete") => EventKind::Reached,
                    Some("fail") => EventKind::Lost,
                    Some("enter") => continue,
                    _ => return Err(field("event")),
                };
                events.entry(step).or_default().push(StageEvent { stage, kind, time });
            }
            "/mulligan/intervention" => {
                let event = match v["event"].as_str() {
                    Some("start") => OperatorEvent::InterventionStart { time, step },
                    Some("stop") => OperatorEvent::InterventionEnd { time, step },
                    _ => return Err(field("event")),
                };
                operator.entry(step).or_default().push(event);
            }
            "/mulligan/counterfactual" => {
                operator.entry(step).or_default().push(OperatorEvent::CounterfactualRequested { time });
            }
            _ => {}
        }
    }
    let n = actions.len();
    if n == 0 {
        return Err(bad("no /mulligan/action messages: an episode's recording has its frames".into()));
    }
    if let Some(&late) = events.keys().chain(operator.keys()).find(|&&k| k >= n as u64) {
        return Err(bad(format!("an event at step {late}, after the last action (step {})", n - 1)));
    }
    let width = observations.values().next().map_or(0, |o| o.values.len());
    let obs = |step: u64| -> Result<Observation, ApiError> {
        let o = observations.get(&step).ok_or_else(|| bad(format!("/mulligan/observation: none for step {step}")))?;
        if o.values.len() != width {
            return Err(bad(format!(
                "/mulligan/observation step {step}: {} values, step 0 has {width}",
                o.values.len()
            )));
        }
        Ok(o.clone())
    };
    let first = obs(0)?;
    let mut steps = Vec::with_capacity(n);
    for (i, (step, source, action)) in actions.into_iter().enumerate() {
        let last = i + 1 == n;
        let observation =
            if last { Observation { time: duration_s, values: obs(step)?.values } } else { obs(step + 1)? };
        let events = events.remove(&step).unwrap_or_default();
        let ops = operator.remove(&step).unwrap_or_default();
        steps.push((Step { index: step, source, action, observation, events, done: last }, ops));
    }
    Ok(Replay { first, steps })
}

/// The robot of one external episode: its reset offers the episode and waits for the lab;
/// its steps replay what the lab recorded; the lab's report is the operator's label.
pub(crate) struct ExternalEpisode {
    api: External,
    next: Option<(NextEpisode, Option<PathBuf>, Option<PathBuf>)>,
    label: Option<TaskOutcome>,
    aborted: Option<String>,
    current: Observation,
    steps: std::vec::IntoIter<(Step, Vec<OperatorEvent>)>,
    pending: Vec<OperatorEvent>,
    frameless: bool,
}

impl ExternalEpisode {
    /// The robot for the episode `next` deploying `actor` and `critic`.
    pub(crate) fn new(api: &External, next: NextEpisode, actor: Option<PathBuf>, critic: Option<PathBuf>) -> Self {
        ExternalEpisode {
            api: api.clone(),
            next: Some((next, actor, critic)),
            label: None,
            aborted: None,
            current: Observation { time: 0.0, values: Vec::new() },
            steps: Vec::new().into_iter(),
            pending: Vec::new(),
            frameless: false,
        }
    }
}

impl Robot for ExternalEpisode {
    fn observation_layout(&self) -> &[String] {
        &[]
    }

    fn control_period(&self) -> f64 {
        0.05
    }

    fn reset(&mut self, _: &Placement, _: EpisodePurpose) -> Result<Observation, RobotError> {
        let (next, actor, critic) =
            self.next.take().ok_or(RobotError::NotRunning("an external episode resets once"))?;
        match self.api.run(next, actor, critic) {
            Answer::Aborted(reason) => self.aborted = Some(reason),
            Answer::Ran { label, duration_s, replay } => {
                self.label = Some(label);
                match replay {
                    Some(r) => {
                        self.current = r.first;
                        self.steps = r.steps.into_iter();
                    }
                    None => {
                        self.frameless = true;
                        self.current = Observation { time: duration_s, values: Vec::new() };
                    }
                }
            }
        }
        Ok(self.current.clone())
    }

    fn observe(&self) -> Result<Observation, RobotError> {
        Ok(self.current.clone())
    }

    /// The lab's code acted: the runner's policy is never asked.
    fn controller(&self) -> FrameSource {
        FrameSource::Human
    }

    fn step(&mut self, _: Option<&Action>) -> Result<Step, RobotError> {
        let (step, mut ops) = self.steps.next().ok_or(RobotError::NotRunning("the recording has no more steps"))?;
        if step.done
            && let Some(label) = self.label
        {
            ops.push(OperatorEvent::Outcome(label));
        }
        self.pending = ops;
        self.current = step.observation.clone();
        Ok(step)
    }

    fn take_operator_events(&mut self) -> Vec<OperatorEvent> {
        std::mem::take(&mut self.pending)
    }

    fn stop(&mut self) -> Result<(), RobotError> {
        Ok(())
    }
}

impl EpisodeRobot for ExternalEpisode {
    fn operator_labels(&self) -> bool {
        true
    }

    fn wait_for_outcome(&mut self, _: Duration) -> Option<TaskOutcome> {
        self.label
    }

    fn aborted(&self) -> Option<&str> {
        self.aborted.as_deref()
    }

    fn frameless(&self) -> bool {
        self.frameless
    }
}

/// The schemas of the API's bodies, generated from the Rust types that serialize them
/// (responses) and parse them (requests), JSON Schema 2020-12 as OpenAPI 3.1 takes it.
fn schemas() -> Value {
    use schemars::generate::{Contract, SchemaSettings};
    let mut all = serde_json::Map::new();
    for responses in [true, false] {
        let mut settings = SchemaSettings::draft2020_12();
        settings.definitions_path = "/components/schemas".into();
        settings.contract = if responses { Contract::Serialize } else { Contract::Deserialize };
        let mut generator = settings.into_generator();
        if responses {
            generator.subschema_for::<NextAnswer>();
            generator.subschema_for::<ErrorBody>();
        } else {
            generator.subschema_for::<Report>();
            generator.subschema_for::<Abort>();
        }
        all.extend(generator.take_definitions(true));
    }
    Value::Object(all)
}

/// The API's OpenAPI 3.1 description (`GET /v1/openapi.json`).
pub fn openapi() -> Value {
    let error = serde_json::json!({"$ref": "#/components/schemas/Error"});
    let id = serde_json::json!([{"name": "id", "in": "path", "required": true, "schema": {"type": "integer"}}]);
    let refusals = serde_json::json!({
        "400": {"description": "bad input, naming the field", "content": {"application/json": {"schema": error}}},
        "404": {"description": "not the episode the campaign waits for", "content": {"application/json": {"schema": error}}},
        "409": {"description": "out of turn: the campaign waits for no episode", "content": {"application/json": {"schema": error}}},
    });
    let ok = |what: &str| serde_json::json!({"description": what, "content": {"application/json": {"schema": {"type": "object", "properties": {"ok": {"type": "string"}}}}}});
    let mut report_responses = refusals.clone();
    report_responses["200"] = ok("taken; the campaign records the episode");
    let mut upload_responses = refusals.clone();
    upload_responses["200"] = ok("kept until the report");
    upload_responses["413"] = serde_json::json!({"description": format!("more than {MAX_RECORDING_BYTES} bytes")});
    let mut abort_responses = refusals.clone();
    abort_responses["200"] = ok("aborted; the episode is offered again");
    let mut model_responses = refusals;
    model_responses["200"] =
        serde_json::json!({"description": "the ONNX file", "content": {"application/octet-stream": {}}});
    serde_json::json!({
        "openapi": "3.1.0",
        "info": {"title": "Mulligan episode API", "version": "1", "description": "robot = \"external\": the lab's code runs each episode the campaign offers and reports how it ended."},
        "paths": {
            "/v1/episodes/next": {"get": {"summary": "the episode the campaign waits for", "responses": {"200": {"description": "ready (with the episode), waiting or complete", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Next"}}}}}}},
            "/v1/episodes/{id}/actor.onnx": {"get": {"summary": "the actor to deploy", "parameters": id, "responses": model_responses}},
            "/v1/episodes/{id}/critic.onnx": {"get": {"summary": "the critic to deploy", "parameters": id, "responses": model_responses}},
            "/v1/episodes/{id}/recording": {"put": {"summary": "the episode's MCAP recording (Mulligan's episode format)", "parameters": id, "requestBody": {"content": {"application/octet-stream": {}}}, "responses": upload_responses}},
            "/v1/episodes/{id}/report": {"post": {"summary": "how the episode ended", "parameters": id, "requestBody": {"content": {"application/json": {"schema": {"$ref": "#/components/schemas/Report"}}}}, "responses": report_responses}},
            "/v1/episodes/{id}/abort": {"post": {"summary": "call the episode off (it is offered again)", "parameters": id, "requestBody": {"content": {"application/json": {"schema": {"$ref": "#/components/schemas/Abort"}}}}, "responses": abort_responses}},
        },
        "components": {"schemas": schemas()},
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mulligan_core::space::{Dimension, ResetSpace};
    use mulligan_core::task::{Metric, Stage, Table};
    use mulligan_store::mcap_writer::McapWriter;

    fn info() -> TaskInfo {
        TaskInfo {
            id: "t".into(),
            name: "T".into(),
            version: "0.1.0".into(),
            description: String::new(),
            space: ResetSpace::new(vec![Dimension::linear("x", "m", 0.0, 1.0)]).unwrap(),
            stages: ["grasp", "insert"].map(|n| Stage { name: n.into(), description: String::new() }).to_vec(),
            metric: Metric::Binary,
            table: Table { width: 1.0, depth: 1.0 },
        }
    }

    fn next() -> NextEpisode {
        NextEpisode {
            id: 0,
            round: 1,
            purpose: "collection",
            supervised: true,
            label: None,
            initial_state: vec![0.5],
            placement: Placement { objects: Vec::new() },
            models: None,
            policy: None,
            horizon_steps: 10,
        }
    }

    /// Every `$ref` under `v`.
    fn refs(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::Object(m) => {
                if let Some(Value::String(r)) = m.get("$ref") {
                    out.push(r.clone());
                }
                m.values().for_each(|x| refs(x, out));
            }
            Value::Array(a) => a.iter().for_each(|x| refs(x, out)),
            _ => {}
        }
    }

    #[test]
    fn the_openapi_schemas_are_made_from_the_types_and_every_reference_resolves() {
        let doc = openapi();
        let schemas = doc["components"]["schemas"].as_object().expect("components.schemas");
        let mut found = Vec::new();
        refs(&doc, &mut found);
        assert!(found.len() >= 8, "{found:?}");
        for r in &found {
            let name = r.strip_prefix("#/components/schemas/").unwrap_or_else(|| panic!("{r} is not a component"));
            assert!(schemas.contains_key(name), "{r} does not resolve: {:?}", schemas.keys().collect::<Vec<_>>());
        }
        // Each body's schema has the fields its type serializes (or parses), no more.
        let props = |name: &str| -> Vec<String> {
            let mut p: Vec<String> = schemas[name]["properties"].as_object().unwrap().keys().cloned().collect();
            p.sort();
            p
        };
        let keys = |v: Value| -> Vec<String> {
            let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            k.sort();
            k
        };
        let mut ready = next();
        ready.models = Some(Models { actor: "/a".into(), critic: None });
        ready.policy = Some(PolicyUse { seed: 1, best_of_n: 4, rerank: true });
        assert_eq!(props("NextEpisode"), keys(serde_json::to_value(&ready).unwrap()));
        assert_eq!(
            schemas["NextEpisode"]["properties"]["purpose"]["enum"],
            serde_json::json!(["demo", "counterfactual", "collection", "evaluation"])
        );
        let error = ErrorBody::from(&refuse(400, "x", "y"));
        assert_eq!(props("Error"), keys(serde_json::to_value(error).unwrap()));
        assert_eq!(props("Report"), ["duration_s", "failed_stage", "success"]);
        assert_eq!(schemas["Report"]["required"], serde_json::json!(["success", "duration_s"]));
        assert_eq!(schemas["Report"]["additionalProperties"], false, "deny_unknown_fields");
        assert_eq!(props("Abort"), ["reason"]);
        // `next`'s three answers are the `Next` schema's three variants, told apart by `status`.
        let variants = schemas["Next"]["oneOf"].as_array().expect("Next.oneOf");
        let statuses: Vec<&Value> = variants.iter().map(|v| &v["properties"]["status"]["const"]).collect();
        assert_eq!(
            statuses,
            [&serde_json::json!("ready"), &serde_json::json!("waiting"), &serde_json::json!("complete")]
        );
    }

    /// An MCAP of `(topic, log time ns, JSON)` messages.
    fn mcap(messages: &[(&str, u64, &str)]) -> Vec<u8> {
        let mut w = McapWriter::new(Vec::new(), "test", 1 << 20, 0, 0).unwrap();
        let schema = w.add_schema("", "", b"").unwrap_or(0);
        let mut channels = BTreeMap::new();
        for (i, (topic, t, json)) in messages.iter().enumerate() {
            let id = match channels.get(topic) {
                Some(&id) => id,
                None => {
                    let id = w.add_channel(schema, topic, "json").unwrap();
                    channels.insert(*topic, id);
                    id
                }
            };
            w.write_message(id, i as u32, *t, *t, json.as_bytes()).unwrap();
        }
        w.finish().unwrap()
    }

    fn two_steps(extra: &[(&str, u64, &str)]) -> Vec<u8> {
        let a = r#"{"step":0,"source":"policy","values":[0,0,0,0,0,0,1]}"#;
        let b = r#"{"step":1,"source":"human","values":[0.01,0,0,0,0,0,-1]}"#;
        let mut m = vec![
            ("/mulligan/observation", 0, r#"{"step":0,"values":[1,2]}"#),
            ("/mulligan/action", 0, a),
            ("/mulligan/observation", 50_000_000, r#"{"step":1,"values":[3,4]}"#),
            ("/mulligan/action", 50_000_000, b),
        ];
        m.extend_from_slice(extra);
        mcap(&m)
    }

    /// The campaign's side offers in a thread; the lab's side answers through the API.
    fn offered(api: &External) -> std::thread::JoinHandle<Answer> {
        let campaign = api.clone();
        let handle = std::thread::spawn(move || campaign.run(next(), None, None));
        while api.next()["status"] != "ready" {
            std::thread::sleep(Duration::from_millis(5));
        }
        handle
    }

    #[test]
    fn reports_out_of_turn_or_malformed_are_refused_naming_the_field() {
        let api = External::new(&info());
        assert_eq!(api.next()["status"], "waiting");
        assert_eq!(api.report("1", br#"{"success":true,"duration_s":1}"#).unwrap_err().status, 409);
        let campaign = offered(&api);
        let id = api.next()["episode"]["id"].to_string();
        let field = |r: Result<(), ApiError>| r.unwrap_err().field;
        assert_eq!(field(api.report("7", br#"{"success":true,"duration_s":1}"#)), "id");
        assert_eq!(field(api.report("x", br#"{"success":true,"duration_s":1}"#)), "id");
        assert_eq!(field(api.report(&id, br#"{"success":true}"#)), "report");
        assert_eq!(field(api.report(&id, br#"{"success":true,"duration_s":1,"extra":0}"#)), "report");
        assert_eq!(field(api.report(&id, br#"{"success":false,"failed_stage":2,"duration_s":1}"#)), "failed_stage");
        assert_eq!(field(api.report(&id, br#"{"success":true,"failed_stage":0,"duration_s":1}"#)), "failed_stage");
        assert_eq!(field(api.report(&id, br#"{"success":true,"duration_s":-1}"#)), "duration_s");
        assert_eq!(api.model(&id, false).unwrap_err().field, "model");
        for (bytes, why) in [
            (b"garbage".to_vec(), "not an MCAP"),
            (mcap(&[("/mulligan/observation", 0, r#"{"step":0,"values":[1]}"#)]), "no /mulligan/action"),
            (
                two_steps(&[("/mulligan/stage", 1, r#"{"step":1,"stage":"lift","event":"complete"}"#)]),
                "no stage \"lift\"",
            ),
            (two_steps(&[("/mulligan/stage", 1, r#"{"step":5,"stage":"grasp","event":"complete"}"#)]), "step 5"),
            (
                mcap(&[("/mulligan/action", 0, r#"{"step":1,"source":"human","values":[0,0,0,0,0,0,0]}"#)]),
                "step 1 where step 0",
            ),
            (
                mcap(&[("/mulligan/action", 0, r#"{"step":0,"source":"human","values":[9,0,0,0,0,0,0]}"#)]),
                "delta_pos[0]",
            ),
            (
                mcap(&[("/mulligan/action", 0, r#"{"step":0,"source":"human","values":[0,0,0,0,0,0,0]}"#)]),
                "none for step 0",
            ),
        ] {
            api.upload(&id, bytes).unwrap();
            let e = api.report(&id, br#"{"success":true,"duration_s":1}"#).unwrap_err();
            assert!(e.field == "recording" && e.message.contains(why), "{why}: {e:?}");
        }
        assert_eq!(api.next()["status"], "ready", "nothing taken");
        // A good recording and report: the campaign gets the steps.
        let events = [
            ("/mulligan/stage", 10, r#"{"step":0,"stage":"grasp","event":"enter"}"#),
            ("/mulligan/stage", 20, r#"{"step":0,"stage":"grasp","event":"complete"}"#),
            ("/mulligan/intervention", 50_000_000, r#"{"step":1,"event":"start"}"#),
        ];
        api.upload(&id, two_steps(&events)).unwrap();
        api.report(&id, br#"{"success":false,"failed_stage":1,"duration_s":0.1}"#).unwrap();
        let Answer::Ran { label, duration_s, replay: Some(r) } = campaign.join().unwrap() else { panic!("ran") };
        assert_eq!((label.success, label.failed_stage, duration_s), (false, Some(1), 0.1));
        assert_eq!(r.first.values, [1.0, 2.0]);
        let (s0, ops0) = &r.steps[0];
        assert_eq!(
            (s0.source, s0.observation.values.as_slice(), s0.events.len(), ops0.len()),
            (FrameSource::Policy, &[3.0, 4.0][..], 1, 0)
        );
        let (s1, ops1) = &r.steps[1];
        assert!(s1.done && s1.observation.time == 0.1 && s1.source == FrameSource::Human);
        assert!(matches!(ops1[..], [OperatorEvent::InterventionStart { step: 1, .. }]));
        assert_eq!(api.next()["status"], "waiting");
        api.complete();
        assert_eq!(api.next()["status"], "complete");
    }

    #[test]
    fn an_aborted_episode_is_offered_again_and_one_without_a_recording_has_no_frames() {
        let api = External::new(&info());
        let campaign = offered(&api);
        let id = api.next()["episode"]["id"].to_string();
        assert_eq!(api.abort(&id, br#"{"why":"x"}"#).unwrap_err().field, "reason");
        api.abort(&id, br#"{"reason":"the nut fell off the table"}"#).unwrap();
        assert!(matches!(campaign.join().unwrap(), Answer::Aborted(r) if r.contains("nut")));
        // The robot side: a report without a recording is a frameless episode of its length.
        let mut robot = ExternalEpisode::new(&api, next(), None, None);
        let lab = api.clone();
        let answer = std::thread::spawn(move || {
            while lab.next()["status"] != "ready" {
                std::thread::sleep(Duration::from_millis(5));
            }
            let id = lab.next()["episode"]["id"].to_string();
            assert_ne!(id, "1", "a new offer");
            lab.report(&id, br#"{"success":true,"duration_s":4.5}"#)
        });
        let obs = robot.reset(&Placement { objects: Vec::new() }, EpisodePurpose::Collection).unwrap();
        answer.join().unwrap().unwrap();
        assert!(robot.frameless() && robot.aborted().is_none() && obs.time == 4.5);
        assert_eq!(robot.wait_for_outcome(Duration::ZERO).map(|o| o.success), Some(true));
    }
}
