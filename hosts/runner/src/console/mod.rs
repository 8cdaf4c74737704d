//! The operator's console: a web app served by the runner (`mulligan campaign run --console`,
//! `mulligan console --dir`) where the operator works through a round, one episode after
//! another: **Set up** (the reset card, the exact poses, what moved, the stages, Ready),
//! **Running** (who is in control, time, steps, cameras, Counterfactual demo, Abort),
//! **Outcome** (Success or failed at stage k, with a few seconds to undo), and always the round,
//! phase, episodes done and left, ETA, operator time and Pause.
//!
//! - [`Console`] is the state the campaign loop updates ([`Console::setup`], [`Console::running`],
//!   [`Console::tick`], [`Console::ask_outcome`], [`Console::finished`]) and the browser's actions
//!   change ([`Console::act`]); [`server`] serves it (pages, JSON, a WebSocket that pushes each
//!   change).
//! - On `franka-ros2` the console is the operator's UI over the plugin's topic contract
//!   ([`mulligan_franka_ros2::operator_ui`]): Ready answers the reset request, the outcome and the
//!   counterfactual request go out as operator texts, so any other UI on those topics still works.
//!   On `mujoco-sim` it is a live dashboard of the simulated operator's episodes (Pause and Abort
//!   only).
//! - **Blind**: nothing the console holds names an arm or a method. Episodes are named by round
//!   and sequence (`r1-e007`), evaluation episodes also by their blinded label (`method-B`), and
//!   the purpose shown is what the operator does (drive, supervise, hands off).

pub mod server;

use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_core::task::{Placement, TaskInfo};
use mulligan_franka_ros2::events::OperatorText;
use mulligan_franka_ros2::operator_ui::OperatorUi;
use serde::Serialize;

/// How many finished episodes the console lists.
const RECENT: usize = 8;

/// The screens, in the order an episode goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Screen {
    /// No episode: training, planning, or waiting to start.
    Idle,
    /// The operator sets the scene up from the card.
    Setup,
    /// The episode runs.
    Running,
    /// The operator labels the outcome.
    Outcome,
    /// The campaign is complete.
    Finished,
    /// Not the running campaign's console: a view of the store.
    ReadOnly,
}

/// What the operator does in an episode (the robot's purpose, so a baseline's autonomous
/// rollout reads as hands-off whatever the store calls it).
pub fn task_of(purpose: EpisodePurpose) -> &'static str {
    match purpose {
        EpisodePurpose::Demo => "demonstration: you drive the whole episode",
        EpisodePurpose::Counterfactual => "counterfactual demonstration: you drive from the same start",
        EpisodePurpose::Collection => "supervised: take over when the policy goes wrong",
        EpisodePurpose::Evaluation => "evaluation: hands off",
    }
}

/// One object's pose on the card, in the card's units.
#[derive(Clone, Debug, Serialize)]
pub struct PoseView {
    /// The object.
    pub name: String,
    /// Position (cm) in the table frame.
    pub x_cm: f64,
    /// See `x_cm`.
    pub y_cm: f64,
    /// Yaw (degrees, 0–360).
    pub yaw_deg: f64,
    /// Moved or turned since the previous episode.
    pub moved: bool,
}

/// What the loop tells the console about the episode it is about to run.
pub struct EpisodeSetup<'a> {
    /// The round.
    pub round: u32,
    /// The purpose the robot runs it for.
    pub purpose: EpisodePurpose,
    /// The blinded label of an evaluation episode.
    pub label: Option<String>,
    /// The initial state.
    pub state: &'a [f64],
    /// Where the objects go.
    pub placement: &'a Placement,
}

/// An outcome label.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Label {
    /// Success.
    pub success: bool,
    /// The earliest stage not held (failures).
    pub stage: Option<u32>,
}

#[derive(Clone, Debug, Serialize)]
struct Pending {
    #[serde(flatten)]
    label: Label,
    /// Seconds left to undo.
    remaining_s: f64,
    #[serde(skip)]
    deadline: Instant,
    #[serde(skip)]
    token: u64,
}

/// The current episode.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeView {
    /// The console's episode number (what actions name).
    pub id: u64,
    /// Its name: round and sequence, and the blinded label for an evaluation.
    pub name: String,
    /// The purpose (`demo`, `counterfactual`, `collection`, `evaluation`): as run by the robot.
    pub purpose: &'static str,
    /// What the operator does.
    pub task: &'static str,
    /// The reset card (SVG).
    pub card_svg: String,
    /// Exact poses.
    pub poses: Vec<PoseView>,
    /// What changed since the previous episode, a line per object.
    pub changes: Vec<String>,
    /// The operator confirms the reset (a real robot), else the simulator sets it up.
    pub ready_needed: bool,
    /// Ready was pressed.
    pub ready: bool,
    /// The robot asked for this reset (a reset request arrived).
    pub requested: bool,
    /// Steps run.
    pub step: u64,
    /// Who is in control.
    pub controller: &'static str,
    /// Seconds since the episode started running.
    pub elapsed_s: f64,
    /// The operator may ask for a counterfactual demonstration now.
    pub can_counterfactual: bool,
    /// One was asked for.
    pub counterfactual: bool,
    /// The operator labels the outcome here (a real robot).
    pub labels: bool,
    /// An outcome label waiting for its undo window to pass.
    pending: Option<Pending>,
    /// The label sent.
    pub committed: Option<Label>,
    /// Abort was pressed.
    pub aborting: bool,
    /// When the loop posted this episode (Unix ms), for the time to the card on screen.
    pub posted_at_ms: f64,
    #[serde(skip)]
    started: Option<Instant>,
}

/// A finished episode, as the console lists it.
#[derive(Clone, Debug, Serialize)]
pub struct Finished {
    /// Its name.
    pub name: String,
    /// The purpose.
    pub purpose: &'static str,
    /// Success.
    pub success: bool,
    /// The stage it failed at.
    pub failed_stage: Option<String>,
    /// Aborted by the operator (it runs again).
    pub aborted: bool,
}

/// A camera's newest frame.
#[derive(Clone, Debug)]
pub struct Frame {
    /// The content type (`image/jpeg`, `image/png`).
    pub mime: &'static str,
    /// The bytes.
    pub bytes: Arc<Vec<u8>>,
}

/// Everything the console shows, as the browser gets it.
#[derive(Clone, Debug, Serialize)]
pub struct View {
    /// The campaign's name.
    pub campaign: String,
    /// The task's name.
    pub task: String,
    /// The stages, in order (stage k = "failed at stage k").
    pub stages: Vec<String>,
    /// `simulator` or `franka`.
    pub robot: &'static str,
    /// This process runs the campaign (else a read-only view of its store).
    pub live: bool,
    /// The screen.
    pub screen: Screen,
    /// Changes on every new screen or episode (the browser redraws the card only then).
    pub screen_seq: u64,
    /// Round and rounds.
    pub round: u32,
    /// See `round`.
    pub rounds: u32,
    /// `demonstrations`, `train`, `evaluate`, `collect`, `report`.
    pub phase: String,
    /// Episodes done in the phase, and its total.
    pub done: usize,
    /// See `done`.
    pub total: usize,
    /// Seconds to the end of the phase at its pace so far.
    pub eta_s: Option<f64>,
    /// Seconds the operator spent on episodes in this run (set-up, running and labelling).
    pub operator_s: f64,
    /// The campaign holds before the next episode.
    pub paused: bool,
    /// The current episode.
    pub episode: Option<EpisodeView>,
    /// Camera names (frames at `/api/camera/INDEX`), with a counter that changes per frame.
    pub cameras: Vec<(String, u64)>,
    /// The newest finished episodes, newest first.
    pub recent: Vec<Finished>,
    /// A line for the operator (the last refusal, a robot error).
    pub message: Option<String>,
}

/// Timings the console's benchmark reads (milliseconds), split into the console's part and the
/// robot's or the runner's: the click's time comes from the browser (`at_ms`, the same clock on
/// one machine).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings {
    /// Ready: from the click to the confirmation published (the console's part).
    pub ready_console_ms: Vec<f64>,
    /// Ready: from the confirmation published to the first command of the episode (the robot's).
    pub ready_robot_ms: Vec<f64>,
    /// An outcome: from the click to the label published (the console's part).
    pub outcome_console_ms: Vec<f64>,
    /// An outcome: from the label published to the next episode's card posted (the runner's:
    /// the episode's files and store rows, the next reset).
    pub outcome_runner_ms: Vec<f64>,
    /// The robot's control period.
    pub control_period_ms: f64,
}

/// Milliseconds since the Unix epoch (the browser's `performance.timeOrigin + now()`).
pub fn now_ms() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64() * 1e3)
}

struct State {
    view: View,
    seq: u64,
    next_episode: u64,
    previous: Option<Placement>,
    info: TaskInfo,
    phase_started: Instant,
    phase_wall: f64,
    phase_run: usize,
    operator_since: Option<Instant>,
    operator_total: Duration,
    frames: Vec<Option<Frame>>,
    holder: Option<u64>,
    clients: Vec<u64>,
    next_client: u64,
    ready_at: Option<Instant>,
    committed_at: Option<Instant>,
    clicked_at_ms: Option<f64>,
    timings: Timings,
}

/// What the browser asks for.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Request {
    /// The console connection that asks (from the WebSocket's `hello`).
    pub client: u64,
    /// The episode the click was for (not needed for `pause` / `resume`).
    #[serde(default)]
    pub episode: Option<u64>,
    /// `ready`, `counterfactual`, `abort`, `success`, `failure`, `undo`, `commit`, `pause`,
    /// `resume`.
    pub action: String,
    /// The stage of a `failure`.
    #[serde(default)]
    pub stage: Option<u32>,
    /// When it was clicked (Unix ms, the browser's clock), for the timings.
    #[serde(default)]
    pub at_ms: Option<f64>,
}

/// Why an action was refused (HTTP 409 / 403).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// Another console is in control.
    #[error("read-only: another console is in control")]
    NotHolder,
    /// The action does not fit the current state.
    #[error("{0}")]
    Conflict(String),
    /// A malformed request.
    #[error("{0}")]
    Invalid(String),
}

/// How the console reaches the robot.
enum Robot {
    Simulator,
    Franka(Box<OperatorUi>),
    None,
}

struct Inner {
    state: Mutex<State>,
    changed: Condvar,
    notify: tokio::sync::watch::Sender<u64>,
    robot: Robot,
    undo: Duration,
}

/// The console's state, shared by the campaign loop and the server.
#[derive(Clone)]
pub struct Console {
    inner: Arc<Inner>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Console {
    fn with(campaign: &str, info: &TaskInfo, rounds: u32, robot: Robot, live: bool, undo: Duration) -> Self {
        let robot_name = if matches!(robot, Robot::Franka(_)) { "franka" } else { "simulator" };
        let view = View {
            campaign: campaign.to_owned(),
            task: info.name.clone(),
            stages: info.stages.iter().map(|s| s.name.clone()).collect(),
            robot: robot_name,
            live,
            screen: if live { Screen::Idle } else { Screen::ReadOnly },
            screen_seq: 0,
            round: 0,
            rounds,
            phase: String::new(),
            done: 0,
            total: 0,
            eta_s: None,
            operator_s: 0.0,
            paused: false,
            episode: None,
            cameras: Vec::new(),
            recent: Vec::new(),
            message: None,
        };
        let state = State {
            view,
            seq: 0,
            next_episode: 1,
            previous: None,
            info: info.clone(),
            phase_started: Instant::now(),
            phase_wall: 0.0,
            phase_run: 0,
            operator_since: None,
            operator_total: Duration::ZERO,
            frames: Vec::new(),
            holder: None,
            clients: Vec::new(),
            next_client: 1,
            ready_at: None,
            committed_at: None,
            clicked_at_ms: None,
            timings: Timings::default(),
        };
        let (notify, _) = tokio::sync::watch::channel(0);
        Console { inner: Arc::new(Inner { state: Mutex::new(state), changed: Condvar::new(), notify, robot, undo }) }
    }

    /// The console of a simulated campaign: a dashboard of the simulated operator's episodes.
    pub fn simulator(campaign: &str, info: &TaskInfo, rounds: u32) -> Self {
        Self::with(campaign, info, rounds, Robot::Simulator, true, Duration::ZERO)
    }

    /// The console of a campaign on the Franka: the operator's UI over `ui`'s topics; an outcome
    /// label is sent `undo` after it was given unless undone.
    pub fn franka(campaign: &str, info: &TaskInfo, rounds: u32, ui: OperatorUi, undo: Duration) -> Self {
        Self::with(campaign, info, rounds, Robot::Franka(Box::new(ui)), true, undo)
    }

    /// A read-only view (no campaign runs in this process).
    pub fn read_only(campaign: &str, info: &TaskInfo, rounds: u32) -> Self {
        Self::with(campaign, info, rounds, Robot::None, false, Duration::ZERO)
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        lock(&self.inner.state)
    }

    /// Publishes a change: `screen` = a new screen or episode (sent at once), else a tick.
    fn changed(&self, s: &mut State, screen: bool) {
        s.seq += 1;
        if screen {
            s.view.screen_seq += 1;
        }
        self.inner.notify.send_replace(s.seq);
        self.inner.changed.notify_all();
    }

    /// Changes on every new screen or episode (cheap: no copy of the view).
    pub fn screen_seq(&self) -> u64 {
        self.lock().view.screen_seq
    }

    /// A receiver of change notifications (the server's WebSockets).
    pub fn subscribe(&self) -> tokio::sync::watch::Receiver<u64> {
        self.inner.notify.subscribe()
    }

    /// The view for one connection (with whether it may act).
    pub fn view(&self) -> (View, u64) {
        let mut s = self.lock();
        if let Some(ep) = s.view.episode.as_mut()
            && let Some(p) = ep.pending.as_mut()
        {
            p.remaining_s = p.deadline.saturating_duration_since(Instant::now()).as_secs_f64();
        }
        let operator = s.operator_total + s.operator_since.map_or(Duration::ZERO, |t| t.elapsed());
        s.view.operator_s = operator.as_secs_f64();
        let running = s.view.screen == Screen::Running;
        if let Some(ep) = s.view.episode.as_mut()
            && let Some(t) = ep.started
            && ep.committed.is_none()
            && running
        {
            ep.elapsed_s = t.elapsed().as_secs_f64();
        }
        (s.view.clone(), s.view.screen_seq)
    }

    /// Registers a connection; the first one (or the first after the holder left) acts, the rest
    /// are read-only. Returns its id and whether it holds control.
    pub fn connect(&self) -> (u64, bool) {
        let mut s = self.lock();
        let id = s.next_client;
        s.next_client += 1;
        s.clients.push(id);
        if s.holder.is_none() && s.view.live {
            s.holder = Some(id);
        }
        let holds = s.holder == Some(id);
        (id, holds)
    }

    /// A connection closed; control passes to the oldest remaining one.
    pub fn disconnect(&self, client: u64) {
        let mut s = self.lock();
        s.clients.retain(|&c| c != client);
        if s.holder == Some(client) {
            s.holder = s.clients.first().copied().filter(|_| s.view.live);
        }
        self.changed(&mut s, true);
    }

    /// Whether `client` holds control.
    pub fn holds(&self, client: u64) -> bool {
        self.lock().holder == Some(client)
    }

    /// The benchmark's timings.
    pub fn timings(&self) -> Timings {
        self.lock().timings.clone()
    }

    /// A camera's newest frame.
    pub fn frame(&self, index: usize) -> Option<Frame> {
        self.lock().frames.get(index).cloned().flatten()
    }

    // ---- the campaign loop's side ----

    /// A new phase of `round` with `total` episodes (`phase`: `demonstrations`, `train`,
    /// `evaluate`, `collect`, never an arm's name).
    pub fn phase(&self, round: u32, phase: &str, total: usize) {
        let mut s = self.lock();
        s.view.round = round;
        s.view.phase = phase.to_owned();
        (s.view.done, s.view.total, s.view.eta_s) = (0, total, None);
        (s.phase_started, s.phase_wall, s.phase_run) = (Instant::now(), 0.0, 0);
        s.view.screen = Screen::Idle;
        s.view.episode = None;
        self.changed(&mut s, true);
    }

    /// An episode of the phase was already done (a resumed campaign).
    pub fn skip(&self) {
        let mut s = self.lock();
        s.view.done += 1;
        self.changed(&mut s, false);
    }

    /// The robot's control period, for the timings.
    pub fn control_period(&self, seconds: f64) {
        self.lock().timings.control_period_ms = seconds * 1e3;
    }

    /// Before each episode: holds while the operator paused the campaign.
    pub fn between_episodes(&self) {
        let mut s = self.lock();
        if s.view.paused {
            // A pause is the operator's time, not the runner's.
            s.committed_at = None;
        }
        while s.view.paused {
            s = self.inner.changed.wait(s).unwrap_or_else(PoisonError::into_inner);
        }
    }

    /// The episode about to run: the Set-up screen with its card.
    pub fn setup(&self, e: &EpisodeSetup) {
        let mut s = self.lock();
        let id = s.next_episode;
        s.next_episode += 1;
        let name = match &e.label {
            Some(l) => format!("r{}-e{id:03} · {l}", e.round),
            None => format!("r{}-e{id:03}", e.round),
        };
        let previous = s.previous.clone();
        let card = crate::card::Card {
            info: &s.info,
            state: e.state,
            placement: e.placement,
            id: name.clone(),
            index: (s.view.done + 1, s.view.total.max(s.view.done + 1)),
            reason: None,
            previous: previous.as_ref().map(|p| (p, "the previous episode".to_owned())),
        };
        let card_svg = crate::card::svg(&card);
        let changes = previous.as_ref().map(|p| crate::card::changes(e.placement, p)).unwrap_or_default();
        let poses = e
            .placement
            .objects
            .iter()
            .map(|o| PoseView {
                name: o.name.clone(),
                x_cm: o.pose.x * 100.0,
                y_cm: o.pose.y * 100.0,
                yaw_deg: o.pose.yaw.to_degrees().rem_euclid(360.0),
                moved: changes.iter().any(|c| c.starts_with(&format!("{}: ", o.name)) && !c.ends_with(": unchanged")),
            })
            .collect();
        let franka = matches!(self.inner.robot, Robot::Franka(_));
        s.view.episode = Some(EpisodeView {
            id,
            name,
            purpose: e.purpose.as_str(),
            task: task_of(e.purpose),
            card_svg,
            poses,
            changes,
            ready_needed: franka,
            ready: false,
            requested: false,
            step: 0,
            controller: if matches!(e.purpose, EpisodePurpose::Demo | EpisodePurpose::Counterfactual) {
                "operator"
            } else {
                "policy"
            },
            elapsed_s: 0.0,
            can_counterfactual: false,
            counterfactual: false,
            labels: franka,
            pending: None,
            committed: None,
            aborting: false,
            posted_at_ms: now_ms(),
            started: None,
        });
        s.previous = Some(e.placement.clone());
        s.view.screen = Screen::Setup;
        s.view.message = None;
        s.operator_since.get_or_insert_with(Instant::now);
        if let Some(t) = s.committed_at.take() {
            let ms = t.elapsed().as_secs_f64() * 1e3;
            s.timings.outcome_runner_ms.push(ms);
        }
        self.changed(&mut s, true);
    }

    /// The reset is done: the episode runs.
    pub fn running(&self) {
        let mut s = self.lock();
        let can_cf = matches!(self.inner.robot, Robot::Franka(_));
        if let Some(ep) = s.view.episode.as_mut() {
            ep.started = Some(Instant::now());
            ep.can_counterfactual = can_cf && ep.purpose == EpisodePurpose::Collection.as_str();
        }
        s.view.screen = Screen::Running;
        s.view.message = None;
        self.changed(&mut s, true);
    }

    /// A step ran; `command` = the robot was sent a command (for the first-command timing).
    pub fn tick(&self, step: u64, controller: FrameSource) {
        let mut s = self.lock();
        if let Some(t) = s.ready_at.take() {
            let ms = t.elapsed().as_secs_f64() * 1e3;
            s.timings.ready_robot_ms.push(ms);
        }
        if let Some(ep) = s.view.episode.as_mut() {
            ep.step = step;
            let who = if controller == FrameSource::Human { "operator" } else { "policy" };
            let switched = ep.controller != who;
            ep.controller = who;
            self.changed(&mut s, switched);
        }
    }

    /// Camera frames the robot handed over (the newest of each is kept).
    pub fn camera(&self, index: usize, name: &str, frame: Frame) {
        let mut s = self.lock();
        if s.frames.len() <= index {
            s.frames.resize(index + 1, None);
        }
        s.frames[index] = Some(frame);
        if s.view.cameras.len() <= index {
            s.view.cameras.resize(index + 1, (String::new(), 0));
        }
        let slot = &mut s.view.cameras[index];
        slot.0 = name.to_owned();
        slot.1 += 1;
        self.changed(&mut s, false);
    }

    /// Whether the operator pressed Abort for the current episode.
    pub fn abort_requested(&self) -> bool {
        self.lock().view.episode.as_ref().is_some_and(|e| e.aborting)
    }

    /// The episode ended without an outcome the robot side could judge: the Outcome screen.
    pub fn ask_outcome(&self) {
        let mut s = self.lock();
        if let Some(ep) = s.view.episode.as_mut()
            && let Some(t) = ep.started
        {
            ep.elapsed_s = t.elapsed().as_secs_f64();
        }
        s.view.screen = Screen::Outcome;
        self.changed(&mut s, true);
    }

    /// The episode is over (recorded, or aborted and to be run again).
    pub fn finished(&self, success: bool, failed_stage: Option<String>, aborted: bool, wall_s: f64) {
        let mut s = self.lock();
        if let Some(ep) = s.view.episode.take() {
            s.view.recent.insert(0, Finished { name: ep.name, purpose: ep.purpose, success, failed_stage, aborted });
            s.view.recent.truncate(RECENT);
        }
        if !aborted {
            s.view.done += 1;
            s.phase_run += 1;
            s.phase_wall += wall_s;
        }
        let left = s.view.total.saturating_sub(s.view.done);
        let elapsed = s.phase_started.elapsed().as_secs_f64();
        s.view.eta_s = (s.phase_run > 0).then(|| elapsed / s.phase_run as f64 * left as f64);
        s.view.screen = Screen::Idle;
        if let Some(t) = s.operator_since.take() {
            s.operator_total += t.elapsed();
        }
        self.changed(&mut s, true);
    }

    /// A line for the operator (a robot error, the campaign stopped).
    pub fn message(&self, text: &str) {
        let mut s = self.lock();
        s.view.message = Some(text.to_owned());
        self.changed(&mut s, true);
    }

    /// The campaign is complete.
    pub fn complete(&self) {
        let mut s = self.lock();
        s.view.screen = Screen::Finished;
        s.view.phase = "complete".into();
        s.view.episode = None;
        self.changed(&mut s, true);
    }

    /// A read-only console's refreshed view of the store.
    pub fn store_view(&self, round: u32, phase: &str, done: usize, total: usize, recent: Vec<Finished>) {
        let mut s = self.lock();
        let same = s.view.round == round && s.view.phase == phase && s.view.done == done && s.view.total == total;
        if same && s.view.recent.len() == recent.len() {
            return;
        }
        (s.view.round, s.view.done, s.view.total) = (round, done, total);
        s.view.phase = phase.to_owned();
        s.view.recent = recent;
        self.changed(&mut s, true);
    }

    /// Notes that a reset request for the current episode reached the console (franka).
    fn poll_request(&self, s: &mut State) {
        if let (Robot::Franka(ui), Some(ep)) = (&self.inner.robot, s.view.episode.as_mut())
            && !ep.requested
            && (ep.ready || ui.waiting())
            && s.view.screen == Screen::Setup
        {
            ep.requested = true;
        }
    }

    // ---- the browser's side ----

    /// Carries out one action, or says why not. Each click acts once: a second Ready, a label
    /// for an episode that already has one, a click for an episode that is not the current one
    /// are refused, not acted on.
    pub fn act(&self, r: &Request) -> Result<&'static str, Refusal> {
        let mut s = self.lock();
        if !s.view.live {
            return Err(Refusal::Conflict("this console shows a campaign that is not running here".into()));
        }
        if s.holder != Some(r.client) {
            return Err(Refusal::NotHolder);
        }
        s.clicked_at_ms = r.at_ms.filter(|t| t.is_finite());
        let result = self.act_locked(&mut s, r);
        s.view.message = result.as_ref().err().map(ToString::to_string);
        self.changed(&mut s, true);
        result
    }

    fn act_locked(&self, s: &mut State, r: &Request) -> Result<&'static str, Refusal> {
        let conflict = |m: &str| Err(Refusal::Conflict(m.to_owned()));
        match r.action.as_str() {
            "pause" => {
                s.view.paused = true;
                return Ok("paused: the campaign holds before the next episode");
            }
            "resume" => {
                s.view.paused = false;
                return Ok("resumed");
            }
            _ => {}
        }
        let screen = s.view.screen;
        let stages = s.view.stages.len() as u32;
        let Some(ep) = s.view.episode.as_mut() else { return conflict("no episode is running") };
        match r.episode {
            Some(id) if id == ep.id => {}
            Some(id) => return Err(Refusal::Conflict(format!("episode {id} is not the current one ({})", ep.id))),
            None => return Err(Refusal::Invalid("episode: missing".into())),
        }
        let ui = match &self.inner.robot {
            Robot::Franka(ui) => Some(ui),
            _ => None,
        };
        match r.action.as_str() {
            "ready" => {
                if screen != Screen::Setup {
                    return conflict("this episode is already set up");
                }
                let Some(ui) = ui.filter(|_| ep.ready_needed) else {
                    return conflict("the simulator sets this episode up itself");
                };
                if ep.ready {
                    return conflict("Ready was already pressed for this episode");
                }
                ep.ready = true;
                ui.ready();
                s.ready_at = Some(Instant::now());
                if let Some(t) = s.clicked_at_ms {
                    s.timings.ready_console_ms.push(now_ms() - t);
                }
                Ok("ready: the robot starts")
            }
            "counterfactual" => {
                let Some(ui) = ui.filter(|_| ep.can_counterfactual) else {
                    return conflict("no counterfactual demonstration can be asked for in this episode");
                };
                if !matches!(screen, Screen::Running | Screen::Outcome) {
                    return conflict("the episode is not running");
                }
                if ep.counterfactual {
                    return conflict("a counterfactual demonstration was already asked for");
                }
                ep.counterfactual = true;
                ui.send(&OperatorText::Counterfactual);
                Ok("counterfactual demonstration asked for: it follows this episode")
            }
            "abort" => {
                if !matches!(screen, Screen::Setup | Screen::Running | Screen::Outcome) || ep.committed.is_some() {
                    return conflict("nothing to abort");
                }
                if ep.aborting {
                    return conflict("Abort was already pressed");
                }
                ep.aborting = true;
                Ok("aborting: the robot stops and the episode runs again")
            }
            "success" | "failure" => {
                if ui.is_none() || !ep.labels {
                    return conflict("the simulator judges this episode's outcome");
                }
                if !matches!(screen, Screen::Running | Screen::Outcome) {
                    return conflict("the episode is not running");
                }
                if ep.pending.is_some() || ep.committed.is_some() {
                    return conflict("this episode already has an outcome (undo it first)");
                }
                let label = if r.action == "success" {
                    Label { success: true, stage: None }
                } else {
                    match r.stage {
                        Some(k) if k < stages => Label { success: false, stage: Some(k) },
                        Some(k) => return Err(Refusal::Invalid(format!("stage: {k} is not below {stages}"))),
                        None => return Err(Refusal::Invalid("stage: missing for a failure".into())),
                    }
                };
                s.seq += 1;
                let token = s.seq;
                let deadline = Instant::now() + self.inner.undo;
                let ep = s.view.episode.as_mut().ok_or(Refusal::Conflict("no episode".into()))?;
                ep.pending = Some(Pending { label, remaining_s: self.inner.undo.as_secs_f64(), deadline, token });
                if self.inner.undo.is_zero() {
                    self.commit(s);
                } else {
                    let console = self.clone();
                    let undo = self.inner.undo;
                    std::thread::spawn(move || {
                        std::thread::sleep(undo);
                        let mut s = console.lock();
                        if s.view.episode.as_ref().and_then(|e| e.pending.as_ref()).is_some_and(|p| p.token == token) {
                            console.commit(&mut s);
                            console.changed(&mut s, true);
                        }
                    });
                }
                Ok("outcome recorded")
            }
            "undo" => {
                if ep.pending.take().is_none() {
                    return conflict("nothing to undo (the outcome was sent)");
                }
                Ok("undone")
            }
            "commit" => {
                if ep.pending.is_none() {
                    return conflict("no outcome waiting");
                }
                self.commit(s);
                Ok("outcome sent")
            }
            other => Err(Refusal::Invalid(format!("action: unknown {other:?}"))),
        }
    }

    /// Sends the pending label.
    fn commit(&self, s: &mut State) {
        let Some(ep) = s.view.episode.as_mut() else { return };
        let Some(p) = ep.pending.take() else { return };
        ep.committed = Some(p.label);
        if let Robot::Franka(ui) = &self.inner.robot {
            let text =
                if p.label.success { OperatorText::Success } else { OperatorText::Failure(p.label.stage.unwrap_or(0)) };
            ui.send(&text);
        }
        s.committed_at = Some(Instant::now());
        if let Some(t) = s.clicked_at_ms.take() {
            s.timings.outcome_console_ms.push(now_ms() - t);
        }
    }

    /// Refreshes what depends on the robot's topics (called by the server's pusher).
    pub fn refresh(&self) {
        let mut s = self.lock();
        let before = s.view.episode.as_ref().is_some_and(|e| e.requested);
        self.poll_request(&mut s);
        if !before && s.view.episode.as_ref().is_some_and(|e| e.requested) {
            self.changed(&mut s, true);
        }
    }
}

/// What a read-only console shows of a campaign's store: the newest round, its phase, episodes
/// done and in all, and the newest episodes (blinded: round, id, and an evaluation's label).
pub fn from_store(
    store: &mulligan_store::store::Store,
    config: &crate::campaign::config::Config,
) -> Result<(u32, String, usize, usize, Vec<Finished>), crate::Failure> {
    use mulligan_store::store::EpisodeStatus;
    let fail = |e: mulligan_store::store::StoreError| crate::Failure::Other(e.into());
    let rounds = store.rounds().map_err(fail)?;
    let episodes = store.episodes().map_err(fail)?;
    let Some(newest) = rounds.iter().max_by_key(|r| r.index) else {
        return Ok((0, "not started".into(), 0, 0, Vec::new()));
    };
    let index_of = |id| rounds.iter().find(|r| r.id == id).map_or(0, |r| r.index);
    let finished = |p: &[EpisodePurpose]| {
        episodes
            .iter()
            .filter(|e| e.round == newest.id && e.status == EpisodeStatus::Finished && p.contains(&e.purpose))
            .count()
    };
    let arms = config.arms.len();
    let (phase, done, total) = if newest.index == 0 {
        ("demonstrations", finished(&[EpisodePurpose::Demo]), config.budget as usize)
    } else {
        let evaluated = finished(&[EpisodePurpose::Evaluation]);
        let evaluations = arms * config.evaluation_episodes() as usize;
        if evaluated < evaluations {
            ("evaluate", evaluated, evaluations)
        } else {
            let collected = finished(&[EpisodePurpose::Collection, EpisodePurpose::Counterfactual]);
            ("collect", collected, arms * config.budget as usize)
        }
    };
    let recent = episodes
        .iter()
        .rev()
        .filter(|e| e.status != EpisodeStatus::InFlight)
        .take(RECENT)
        .map(|e| {
            let round = index_of(e.round);
            let name = match &e.blinded_label {
                Some(l) => format!("r{round}-#{} · {l}", e.id.0),
                None => format!("r{round}-#{}", e.id.0),
            };
            Finished {
                name,
                purpose: e.purpose.as_str(),
                success: e.finished.as_ref().is_some_and(|f| f.outcome.success),
                failed_stage: e.finished.as_ref().and_then(|f| f.outcome.failed_stage.clone()),
                aborted: e.status == EpisodeStatus::Aborted,
            }
        })
        .collect();
    Ok((newest.index, phase.into(), done, total, recent))
}
