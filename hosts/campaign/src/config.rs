//! The campaign configuration (`campaign.toml`): the task and robot, the arms, Alg. 1's sizes
//! (rounds R, budget M, evaluation size K, promotion cap m_f, candidates C), the policy and
//! training settings, the seed, and for the Franka over ROS 2 its `[ros2]` table. Every field is
//! checked with an error naming it; the embedded default is a small SQUARE-BROAD campaign that
//! runs in minutes on two cores.

use mulligan_payload::resample::Fit;
use serde::{Deserialize, Serialize};

/// The embedded default configuration (what `mulligan campaign run` uses without `--config`).
pub const DEFAULT: &str = include_str!("default.toml");

/// One method under comparison (Sec. 4 of the paper).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Method {
    /// HG-DAgger: BC actor, i.i.d. uniform initial states, operator corrections.
    #[serde(rename = "hg-dagger")]
    HgDagger,
    /// HG-DAgger with Mulligan's initial states (Alg. 2) and counterfactual demos.
    #[serde(rename = "hg-dagger+mulligan")]
    HgDaggerMulligan,
    /// HiL-IDQL: BC actor reranked by an IQL critic (best-of-N), uniform initial states.
    #[serde(rename = "hil-idql")]
    HilIdql,
    /// HiL-IDQL with Mulligan's initial states and counterfactual demos.
    #[serde(rename = "hil-idql+mulligan")]
    HilIdqlMulligan,
    /// The ablation of counterfactual demos: HG-DAgger with Mulligan's initial states (Alg. 2)
    /// but no counterfactual demonstrations; the operator's requests for one are recorded and
    /// not acted on, so every episode of the budget runs from an Alg. 2 pick.
    #[serde(rename = "hg-dagger+mulligan-no-cf")]
    HgDaggerMulliganNoCf,
    /// Autonomous self-imitation: no operator; BC on the demonstrations and every one of its
    /// own rollouts, uniform initial states.
    #[serde(rename = "self-imitation")]
    SelfImitation,
    /// Autonomous filtered BC: no operator; BC on the demonstrations and its own successful
    /// rollouts, uniform initial states.
    #[serde(rename = "filtered-bc")]
    FilteredBc,
    /// Autonomous batch-online IDQL: no operator; the actor by BC on the demonstrations, the
    /// critic on every rollout, best-of-N reranking; uniform initial states.
    #[serde(rename = "batch-online-idql")]
    BatchOnlineIdql,
    /// The upper bound no selection strategy can beat: HG-DAgger collecting at states drawn
    /// from its own model's diagnosed failure map (each round, before collecting, the model runs
    /// hands off on `[oracle]`'s Sobol states and draws; states are drawn in proportion to their
    /// failures). Knowledge no real campaign has: simulation only.
    #[serde(rename = "oracle-failures")]
    OracleFailures,
    /// HG-DAgger+Mulligan with the coverage fill biased towards hard regions: Alg. 2 with
    /// `hardness_bias` = [`Method::HARD_BIAS`] whatever the campaign's `hardness_bias` (the
    /// study's secondary arm, against HG-DAgger+Mulligan at the campaign's).
    #[serde(rename = "hg-dagger+mulligan-hard")]
    HgDaggerMulliganHard,
}

/// Which frames an arm's actor imitates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Imitate {
    /// D_h: the human frames of successful episodes.
    HumanFrames,
    /// Every frame of every episode (self-imitation).
    Everything,
    /// Every frame of the successful episodes (filtered BC).
    Successes,
}

impl Method {
    /// Every method, in report order.
    pub const ALL: [Method; 10] = [
        Method::HgDagger,
        Method::HgDaggerMulligan,
        Method::HilIdql,
        Method::HilIdqlMulligan,
        Method::HgDaggerMulliganNoCf,
        Method::SelfImitation,
        Method::FilteredBc,
        Method::BatchOnlineIdql,
        Method::OracleFailures,
        Method::HgDaggerMulliganHard,
    ];

    /// The coverage fill's `hardness_bias` of [`Method::HgDaggerMulliganHard`].
    pub const HARD_BIAS: f64 = 1.0;

    /// The paired comparisons (A, B) the reports make on shared evaluation states: Mulligan
    /// against uniform initial states with the same learner; the critic's reranking against
    /// the actor alone with the same initial states; and the counterfactual demos' ablation
    /// (full Mulligan against Alg. 2 states without them, and those states against uniform); and
    /// the oracle's upper bound against uniform and against Mulligan; the hardness-biased fill
    /// against the plain one.
    pub const COMPARISONS: [(Method, Method); 9] = [
        (Method::HgDaggerMulligan, Method::HgDagger),
        (Method::HilIdqlMulligan, Method::HilIdql),
        (Method::HilIdql, Method::HgDagger),
        (Method::HilIdqlMulligan, Method::HgDaggerMulligan),
        (Method::HgDaggerMulligan, Method::HgDaggerMulliganNoCf),
        (Method::HgDaggerMulliganNoCf, Method::HgDagger),
        (Method::OracleFailures, Method::HgDagger),
        (Method::OracleFailures, Method::HgDaggerMulligan),
        (Method::HgDaggerMulliganHard, Method::HgDaggerMulligan),
    ];

    /// The stable name, as in the configuration.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::HgDagger => "hg-dagger",
            Method::HgDaggerMulligan => "hg-dagger+mulligan",
            Method::HilIdql => "hil-idql",
            Method::HilIdqlMulligan => "hil-idql+mulligan",
            Method::HgDaggerMulliganNoCf => "hg-dagger+mulligan-no-cf",
            Method::SelfImitation => "self-imitation",
            Method::FilteredBc => "filtered-bc",
            Method::BatchOnlineIdql => "batch-online-idql",
            Method::OracleFailures => "oracle-failures",
            Method::HgDaggerMulliganHard => "hg-dagger+mulligan-hard",
        }
    }

    /// The method named `name`.
    pub fn parse(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.as_str() == name)
    }

    /// Whether it chooses its collection's initial states with Alg. 2 (else i.i.d. uniform).
    pub fn mulligan_states(self) -> bool {
        matches!(
            self,
            Method::HgDaggerMulligan
                | Method::HilIdqlMulligan
                | Method::HgDaggerMulliganNoCf
                | Method::HgDaggerMulliganHard
        )
    }

    /// The coverage fill's `hardness_bias` for this arm in a campaign whose `hardness_bias` is
    /// `campaign`.
    pub fn hardness_bias(self, campaign: f64) -> f64 {
        if self == Method::HgDaggerMulliganHard { Method::HARD_BIAS } else { campaign }
    }

    /// Whether it records the counterfactual demonstrations the operator asks for.
    pub fn counterfactual_demos(self) -> bool {
        matches!(self, Method::HgDaggerMulligan | Method::HilIdqlMulligan | Method::HgDaggerMulliganHard)
    }

    /// Whether it trains a critic and reranks the actor's samples with it.
    pub fn critic(self) -> bool {
        matches!(self, Method::HilIdql | Method::HilIdqlMulligan | Method::BatchOnlineIdql)
    }

    /// Whether it collects at states drawn from its model's diagnosed failure map (the oracle).
    pub fn oracle(self) -> bool {
        self == Method::OracleFailures
    }

    /// Whether its rollouts run without an operator (the autonomous baselines).
    pub fn autonomous(self) -> bool {
        matches!(self, Method::SelfImitation | Method::FilteredBc | Method::BatchOnlineIdql)
    }

    /// Which frames its actor imitates.
    pub fn imitates(self) -> Imitate {
        match self {
            Method::SelfImitation => Imitate::Everything,
            Method::FilteredBc => Imitate::Successes,
            _ => Imitate::HumanFrames,
        }
    }
}

/// The policy at deployment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// N: actor samples reranked by the critic (critic arms, from `rerank_from_round`).
    pub best_of_n: usize,
    /// The first round whose critic arms rerank; earlier rounds deploy the actor alone.
    pub rerank_from_round: u32,
    /// H: the action chunk's length.
    pub horizon: usize,
    /// h: how many of a chunk's actions are executed before the next query.
    pub exec_horizon: usize,
    /// DDIM inference steps.
    pub ddim_steps: usize,
    /// A policy that sees cameras (model contract 2) stops the robot when a camera's latest
    /// frame is older than this many seconds at a query; default two control periods.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_frame_age_s: Option<f64>,
}

/// Training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Actor (BC) steps per round.
    pub actor_steps: usize,
    /// Critic (IQL) steps per round.
    pub critic_steps: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Hidden layer widths of both networks.
    pub hidden: Vec<usize>,
    /// The observation values the built-in networks take, by the robot's names for them
    /// (`mulligan campaign config` shows the simulator's); absent: the whole observation. A
    /// policy that sees names its proprioception here and leaves the objects' poses out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obs: Option<Vec<String>>,
    /// Cameras the built-in networks see, each through a small convolutional encoder of its own
    /// (`[[train.cameras]]`; `hosts/learn/MODELS.md`, "The built-in networks"); the robot must
    /// record them (`[[sim.cameras]]`, `[[ros2.cameras]]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cameras: Vec<TrainCamera>,
    /// An external trainer instead of the built-in one (`hosts/learn/MODELS.md`, "External
    /// trainers"): a shell command run per arm and round in `models/train/<round>-<arm>/` on that
    /// arm's training data; its models are checked against the contract before they deploy. The
    /// built-in trainer's settings above are then unused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// How long one run of `command` may take before it is killed with its process group
    /// (minutes, 1..=10080; default [`DEFAULT_TRAIN_TIMEOUT_MINUTES`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timeout_minutes: Option<u64>,
}

/// A camera the built-in networks see: the robot's camera `name`, its frames made
/// `width × height` by `fit`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainCamera {
    /// The robot's camera.
    pub name: String,
    /// Columns the encoder takes (8..=256).
    pub width: u32,
    /// Rows the encoder takes (8..=256).
    pub height: u32,
    /// How a frame of another size is made this one: `resize` (the default), `center_crop`
    /// or `exact`.
    #[serde(default = "default_fit")]
    pub fit: Fit,
}

fn default_fit() -> Fit {
    Fit::Resize
}

/// The external trainer's default timeout: 12 hours.
pub const DEFAULT_TRAIN_TIMEOUT_MINUTES: u64 = 720;

/// The robot a campaign runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Robot {
    /// The MuJoCo simulator with its simulated operator, one seeded sim per episode.
    #[serde(rename = "mujoco-sim")]
    MujocoSim,
    /// The Franka over ROS 2 (the `[ros2]` table), one DDS participant for the whole run.
    #[serde(rename = "franka-ros2")]
    FrankaRos2,
    /// The lab's own code runs the episodes, through the runner's HTTP API (`/v1/`).
    #[serde(rename = "external")]
    External,
}

impl Robot {
    /// Every robot.
    pub const ALL: [Robot; 3] = [Robot::MujocoSim, Robot::FrankaRos2, Robot::External];

    /// The stable name, as in the configuration.
    pub fn as_str(self) -> &'static str {
        match self {
            Robot::MujocoSim => MUJOCO_SIM,
            Robot::FrankaRos2 => FRANKA_ROS2,
            Robot::External => EXTERNAL,
        }
    }
}

impl std::fmt::Display for Robot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
/// The MuJoCo simulator with its simulated operator (`mulligan-mujoco-sim`).
pub const MUJOCO_SIM: &str = "mujoco-sim";
/// The Franka over ROS 2 (`mulligan-franka-ros2`), configured by the `[ros2]` table.
pub const FRANKA_ROS2: &str = "franka-ros2";
/// The lab's own code, through the runner's HTTP API.
pub const EXTERNAL: &str = "external";

/// The `[ros2]` table (`robot = "franka-ros2"` only): the plugin's own schema
/// ([`mulligan_franka_ros2::settings`]), checked key by key there.
pub use mulligan_franka_ros2::settings::Ros2Settings as Ros2Config;

/// A campaign.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Its name.
    pub name: String,
    /// The task plugin's id.
    pub task: String,
    /// The robot.
    pub robot: Robot,
    /// The campaign seed: every random choice derives from it.
    pub seed: u64,
    /// The arms, by method (named as [`Method::as_str`] names them).
    pub arms: Vec<Method>,
    /// R: rounds after round 0.
    pub rounds: u32,
    /// M: episodes per round per arm (and round 0's demonstrations).
    pub budget: u32,
    /// What the arms' collection rounds are matched on: M episodes each (default), or the
    /// operator's effort, with M as the most episodes a round may take.
    #[serde(default, skip_serializing_if = "BudgetMatch::is_episodes")]
    pub budget_match: BudgetMatch,
    /// K: evaluation states per round, shared by every arm.
    pub evaluation: u32,
    /// Which K states each round evaluates: a fresh Sobol block per round (default), or the
    /// same block every round (the paper's fixed grid).
    #[serde(default, skip_serializing_if = "Grid::is_fresh")]
    pub evaluation_grid: Grid,
    /// Episodes per evaluation state and arm (default 1): each draw its own noise, the same for
    /// every arm (common random numbers).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub evaluation_draws: u32,
    /// After round R's collection, train and evaluate once more (a round R + 1 without
    /// collection), so that every collection is measured (default false).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub final_evaluation: bool,
    /// m_f: at most this many failures promoted per round.
    pub promotion_cap: u32,
    /// C: Sobol candidates for the coverage fill.
    pub candidates: u32,
    /// Hardness bias of the coverage fill (0 = plain farthest-point).
    pub hardness_bias: f64,
    /// Control steps before an episode is cut off.
    pub horizon_steps: u64,
    /// The policy.
    pub policy: PolicyConfig,
    /// Training.
    pub train: TrainConfig,
    /// The Franka over ROS 2 (`robot = "franka-ros2"` only; absent = its defaults).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ros2: Option<Ros2Config>,
    /// The simulator (`robot = "mujoco-sim"` only; absent = no cameras).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim: Option<SimTable>,
    /// The seed study this campaign is one replicate of: its pre-registered primary endpoint
    /// (absent = none; `campaign compare` then reports every comparison as exploratory).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub study: Option<StudyTable>,
    /// The `oracle-failures` arm's diagnosis each round (absent = its defaults).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle: Option<OracleTable>,
}

/// The `[oracle]` table: how the `oracle-failures` arm diagnoses its model each round before it
/// collects (Sobol states of its own, each run `draws` times hands off in the simulator).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OracleTable {
    /// States diagnosed.
    #[serde(default = "default_oracle_states")]
    pub states: u32,
    /// Episodes per state.
    #[serde(default = "default_oracle_draws")]
    pub draws: u32,
}

impl Default for OracleTable {
    /// 256 states, 2 draws each.
    fn default() -> Self {
        OracleTable { states: default_oracle_states(), draws: default_oracle_draws() }
    }
}

fn default_oracle_states() -> u32 {
    256
}

fn default_oracle_draws() -> u32 {
    2
}

/// The `[study]` table: a seed study's pre-registered primary endpoint, declared before any of
/// its campaigns runs (the configuration is fixed when a campaign is created, and `campaign
/// compare` only pools campaigns whose configurations agree but for seed and name).
///
/// The endpoint is one number per seed: the mean over rounds `from_round..=rounds` of arm A's
/// evaluation success minus arm B's, tested across seeds (paired t, sign-flip permutation).
/// Round 1 evaluates models trained on round 0's shared demonstrations, so it is never in it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyTable {
    /// `[A, B]`: the endpoint is A − B.
    pub primary: [Method; 2],
    /// The first round in the endpoint (2 or later).
    #[serde(default = "default_from_round")]
    pub from_round: u32,
    /// The effect (in success-rate points, 0.05 = five points) the study is sized to detect.
    pub effect: f64,
    /// The two-sided level of the primary test.
    #[serde(default = "default_alpha")]
    pub alpha: f64,
    /// The power the study is sized for at `effect`.
    #[serde(default = "default_power")]
    pub power: f64,
}

fn default_from_round() -> u32 {
    2
}

fn default_alpha() -> f64 {
    0.05
}

fn default_power() -> f64 {
    0.8
}

/// What an arm's collection round is matched on (`budget_match`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BudgetMatch {
    /// `"episodes"`: every arm runs its M collection episodes.
    #[default]
    Episodes,
    /// `{ human_frames = H }`: an arm's round stops before an episode once its collection and
    /// counterfactual episodes hold H frames under the operator's control (or at M episodes).
    HumanFrames(u64),
    /// `{ operator_seconds = S }`: the same in seconds of robot time under the operator's
    /// control (the robot's waits for them, resets and labels, are wall clock: they are in the
    /// time split, not here, so that a resumed campaign ends its rounds where a straight one
    /// does).
    OperatorSeconds(f64),
}

impl BudgetMatch {
    fn is_episodes(&self) -> bool {
        *self == BudgetMatch::Episodes
    }
}

/// Which states a round evaluates.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Grid {
    /// A fresh block of the Sobol sequence per round, never reused.
    #[default]
    Fresh,
    /// The same block every round: each round's models are measured on the same states.
    Fixed,
}

impl Grid {
    fn is_fresh(&self) -> bool {
        *self == Grid::Fresh
    }
}

fn one() -> u32 {
    1
}

fn is_one(v: &u32) -> bool {
    *v == 1
}

/// The `[sim]` table.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimTable {
    /// The cameras the simulator renders and every episode records (`[[sim.cameras]]`).
    #[serde(default)]
    pub cameras: Vec<SimCamera>,
    /// What holds the gripper (`sim.arm`).
    #[serde(default, skip_serializing_if = "SimArm::is_floating")]
    pub arm: SimArm,
}

/// What holds the simulator's gripper.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SimArm {
    /// `"floating"`: a floating hand (fast; nearly translation-invariant).
    #[default]
    Floating,
    /// `"panda"`: the Franka Panda on robosuite's mount under robosuite's `OSC_POSE` (needs
    /// robosuite 1.5.2's model files, which `cargo xtask setup` installs).
    Panda,
}

impl SimArm {
    fn is_floating(&self) -> bool {
        *self == SimArm::Floating
    }
}

/// One of the simulator's cameras to render: `agentview` (in front of the table) or
/// `eye_in_hand` (on the hand), at a size (the simulator checks both).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimCamera {
    /// `agentview` or `eye_in_hand`.
    pub name: String,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
}

/// A configuration error: the field and what is wrong with it.
pub type ConfigError = crate::FieldError;

fn bad(field: &str, problem: impl Into<String>) -> ConfigError {
    ConfigError { field: field.into(), problem: problem.into() }
}

impl From<mulligan_franka_ros2::settings::SettingsError> for ConfigError {
    fn from(e: mulligan_franka_ros2::settings::SettingsError) -> Self {
        ConfigError { field: e.field, problem: e.problem }
    }
}

/// The dotted key (`policy.best_of_n`) of the `key = value` line holding byte `at` of `text`.
fn key_at(text: &str, at: usize) -> Option<String> {
    let before = text.get(..at)?;
    let start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = text[start..].lines().next()?;
    let key = line.split('=').next()?.trim();
    if key.is_empty() || key.starts_with('[') || !line.contains('=') {
        return None;
    }
    let headers = before[..start].lines().map(str::trim);
    let section = headers.clone().rev().find(|l| l.starts_with('[')).and_then(|header| {
        if let Some(array) = header.strip_prefix("[[").and_then(|h| h.split("]]").next()) {
            // An array of tables: the index is how many of its headers came before.
            let index = headers.filter(|l| *l == header).count().saturating_sub(1);
            Some(format!("{}[{index}]", array.trim()))
        } else {
            header.strip_prefix('[').and_then(|h| h.split(']').next()).map(|h| h.trim().to_owned())
        }
    });
    // Inside an inline array on the line (`arms = ["a", "b"]`): which element. (A span that
    // starts at the bracket is the whole array's.)
    let value_at = start + line.find('=').map_or(line.len(), |i| i + 1);
    let open = line
        .get(value_at - start..)
        .filter(|v| v.trim_start().starts_with('['))
        .map(|v| value_at + v.find('[').unwrap_or(0));
    let key = match open {
        Some(open) if at > open => {
            let (mut commas, mut quoted) = (0, false);
            for c in text.get(open + 1..at).unwrap_or("").chars() {
                match c {
                    '"' => quoted = !quoted,
                    ',' if !quoted => commas += 1,
                    _ => {}
                }
            }
            format!("{key}[{commas}]")
        }
        _ => key.to_owned(),
    };
    Some(match section {
        Some(s) => format!("{s}.{key}"),
        None => key,
    })
}

impl Config {
    /// Parses and checks a TOML configuration.
    pub fn parse(text: &str) -> Result<Config, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| {
            let field = e.span().and_then(|span| key_at(text, span.start)).unwrap_or_else(|| {
                // Missing or unknown fields are named in the message (`name`).
                e.message().split('`').nth(1).unwrap_or("config").to_owned()
            });
            bad(&field, e.message().trim().replace('\n', " "))
        })?;
        config.check()?;
        Ok(config)
    }

    /// Evaluation episodes per arm and round: K states × `evaluation_draws`.
    pub fn evaluation_episodes(&self) -> u32 {
        self.evaluation * self.evaluation_draws
    }

    /// The evaluation protocol in a few words, for reports.
    pub fn evaluation_protocol(&self) -> String {
        let grid = match self.evaluation_grid {
            Grid::Fresh => "a fresh Sobol block each round",
            Grid::Fixed => "the same Sobol block every round",
        };
        let draws = match self.evaluation_draws {
            1 => String::new(),
            d => format!(", {d} draws each"),
        };
        let last = if self.final_evaluation { ", and once more after the last collection" } else { "" };
        format!(
            "K = {} evaluation states per round ({grid}{draws}, shared by every arm with common random numbers, blinded and interleaved{last})",
            self.evaluation
        )
    }

    fn check_study(&self, study: &StudyTable) -> Result<(), ConfigError> {
        let [a, b] = study.primary;
        for (i, m) in [a, b].into_iter().enumerate() {
            if !self.arms.contains(&m) {
                return Err(bad(&format!("study.primary[{i}]"), format!("{:?} is not one of the arms", m.as_str())));
            }
        }
        if a == b {
            return Err(bad("study.primary[1]", "must differ from the first arm"));
        }
        if study.from_round < 2 || study.from_round > self.rounds {
            return Err(bad(
                "study.from_round",
                format!(
                    "must be in 2..={} (round 1 evaluates the shared round-0 checkpoint; rounds is {}), got {}",
                    self.rounds.max(2),
                    self.rounds,
                    study.from_round
                ),
            ));
        }
        if !(study.effect > 0.0 && study.effect <= 1.0) {
            return Err(bad("study.effect", format!("must be in (0, 1] (success-rate points), got {}", study.effect)));
        }
        if !(study.alpha > 0.0 && study.alpha < 1.0) {
            return Err(bad("study.alpha", format!("must be strictly between 0 and 1, got {}", study.alpha)));
        }
        if !(study.power > study.alpha && study.power < 1.0) {
            return Err(bad(
                "study.power",
                format!("must be above study.alpha ({}) and below 1, got {}", study.alpha, study.power),
            ));
        }
        Ok(())
    }

    /// Checks every field.
    pub fn check(&self) -> Result<(), ConfigError> {
        if self.name.trim().is_empty() {
            return Err(bad("name", "must not be empty"));
        }
        if !mulligan_core::task::valid_id(&self.task) {
            return Err(bad(
                "task",
                format!("{:?} is not a plugin id (letters, digits, - and _; `mulligan tasks` lists them)", self.task),
            ));
        }
        match &self.ros2 {
            Some(_) if self.robot != Robot::FrankaRos2 => {
                return Err(bad(
                    "ros2",
                    format!("is for robot = {FRANKA_ROS2:?} only (this campaign's is {:?})", self.robot.as_str()),
                ));
            }
            Some(ros2) => ros2.check()?,
            None => {}
        }
        if let Some(sim) = &self.sim {
            if self.robot != Robot::MujocoSim {
                return Err(bad(
                    "sim",
                    format!("is for robot = {MUJOCO_SIM:?} only (this campaign's is {:?})", self.robot.as_str()),
                ));
            }
            for (i, c) in sim.cameras.iter().enumerate() {
                if sim.cameras[..i].iter().any(|o| o.name == c.name) {
                    return Err(bad(&format!("sim.cameras[{i}].name"), format!("{:?} is listed twice", c.name)));
                }
            }
        }
        if self.arms.is_empty() {
            return Err(bad("arms", "needs at least one arm"));
        }
        if let Some(study) = &self.study {
            self.check_study(study)?;
        }
        if self.arms.contains(&Method::OracleFailures) && self.robot != Robot::MujocoSim {
            return Err(bad(
                "arms",
                format!(
                    "\"oracle-failures\" diagnoses its model in the simulator: robot = {MUJOCO_SIM:?} only (this campaign's is {:?})",
                    self.robot.as_str()
                ),
            ));
        }
        if let Some(oracle) = &self.oracle {
            if !self.arms.contains(&Method::OracleFailures) {
                return Err(bad("oracle", "is for the \"oracle-failures\" arm, which this campaign does not run"));
            }
            if !(2..=20_000).contains(&oracle.states) {
                return Err(bad("oracle.states", format!("must be in 2..=20000, got {}", oracle.states)));
            }
            if !(1..=64).contains(&oracle.draws) {
                return Err(bad("oracle.draws", format!("must be in 1..=64, got {}", oracle.draws)));
            }
        }
        for (i, arm) in self.arms.iter().enumerate() {
            if self.arms[..i].contains(arm) {
                return Err(bad(&format!("arms[{i}]"), format!("{:?} is listed twice", arm.as_str())));
            }
        }
        let positive = |field: &str, v: u64, max: u64| {
            if v == 0 || v > max { Err(bad(field, format!("must be in 1..={max}, got {v}"))) } else { Ok(()) }
        };
        positive("rounds", u64::from(self.rounds), 100)?;
        positive("budget", u64::from(self.budget), 10_000)?;
        positive("evaluation", u64::from(self.evaluation), 10_000)?;
        positive("evaluation_draws", u64::from(self.evaluation_draws), 100)?;
        match self.budget_match {
            BudgetMatch::Episodes => {}
            BudgetMatch::HumanFrames(h) => positive("budget_match.human_frames", h, 1 << 40)?,
            BudgetMatch::OperatorSeconds(s) if !(s.is_finite() && s > 0.0) => {
                return Err(bad("budget_match.operator_seconds", format!("must be finite and above 0, got {s}")));
            }
            BudgetMatch::OperatorSeconds(_) => {}
        }
        if u64::from(self.evaluation) * u64::from(self.evaluation_draws) > 10_000 {
            return Err(bad(
                "evaluation_draws",
                format!(
                    "evaluation × evaluation_draws must be at most 10000 episodes per arm and round, got {} × {}",
                    self.evaluation, self.evaluation_draws
                ),
            ));
        }
        positive("candidates", u64::from(self.candidates), 1 << 22)?;
        // Caught here, not after a round of episodes: the coverage fill picks up to `budget`
        // states among the candidates.
        if self.candidates < self.budget {
            return Err(bad(
                "candidates",
                format!("must be at least budget ({}) to fill a round, got {}", self.budget, self.candidates),
            ));
        }
        positive("horizon_steps", self.horizon_steps, 100_000)?;
        if self.promotion_cap > self.budget {
            return Err(bad(
                "promotion_cap",
                format!("must not exceed budget ({}), got {}", self.budget, self.promotion_cap),
            ));
        }
        if !(self.hardness_bias.is_finite() && self.hardness_bias >= 0.0) {
            return Err(bad("hardness_bias", format!("must be finite and >= 0, got {}", self.hardness_bias)));
        }
        let p = &self.policy;
        positive("policy.best_of_n", p.best_of_n as u64, 4096)?;
        positive("policy.horizon", p.horizon as u64, 256)?;
        positive("policy.exec_horizon", p.exec_horizon as u64, p.horizon as u64)?;
        positive("policy.ddim_steps", p.ddim_steps as u64, 1000)?;
        if let Some(age) = p.max_frame_age_s
            && !(age.is_finite() && age > 0.0 && age <= 60.0)
        {
            return Err(bad("policy.max_frame_age_s", format!("must be in (0, 60] seconds, got {age}")));
        }
        let t = &self.train;
        positive("train.actor_steps", t.actor_steps as u64, 1_000_000)?;
        positive("train.critic_steps", t.critic_steps as u64, 1_000_000)?;
        positive("train.batch", t.batch as u64, 65_536)?;
        if t.hidden.is_empty() || t.hidden.iter().any(|&h| h == 0 || h > 4096) {
            return Err(bad("train.hidden", "needs 1 or more layers of 1..=4096 units"));
        }
        for (i, c) in t.cameras.iter().enumerate() {
            let field = |f: &str| format!("train.cameras[{i}].{f}");
            if t.cameras[..i].iter().any(|o| o.name == c.name) {
                return Err(bad(&field("name"), format!("{:?} is listed twice", c.name)));
            }
            for (f, v) in [("width", c.width), ("height", c.height)] {
                if !(8..=256).contains(&v) {
                    return Err(bad(&field(f), format!("must be in 8..=256 pixels, got {v}")));
                }
            }
        }
        if let Some(names) = &t.obs {
            if names.is_empty() {
                return Err(bad("train.obs", "names no value (leave it out for the whole observation)"));
            }
            if let Some(i) = (0..names.len()).find(|&i| names[..i].contains(&names[i])) {
                return Err(bad(&format!("train.obs[{i}]"), format!("{:?} is named twice", names[i])));
            }
        }
        if t.command.is_some() && (t.obs.is_some() || !t.cameras.is_empty()) {
            let f = if t.obs.is_some() { "train.obs" } else { "train.cameras" };
            return Err(bad(
                f,
                "is for the built-in trainer: an external train.command says what its models see in their metadata",
            ));
        }
        if let Some(m) = t.timeout_minutes {
            if t.command.is_none() {
                return Err(bad("train.timeout_minutes", "is for an external train.command only"));
            }
            positive("train.timeout_minutes", m, 10_080)?;
        }
        if let Some(command) = &t.command {
            if command.trim().is_empty() {
                return Err(bad("train.command", "must not be empty (leave it out for the built-in trainer)"));
            }
            if let Some(arm) = self.arms.iter().find(|m| m.autonomous()).map(|m| m.as_str()) {
                return Err(bad(
                    "train.command",
                    format!(
                        "{arm:?} chooses the frames its actor imitates itself, which an external trainer's data export does not carry; run the autonomous baselines with the built-in trainer"
                    ),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::net::IpAddr;
    use std::time::Duration;

    use mulligan_franka_ros2::{DdsConfig, FrankaConfig};

    use super::*;

    #[test]
    fn the_default_is_valid() {
        let c = Config::parse(DEFAULT).unwrap();
        assert_eq!(c.task, "square-broad");
        assert!(c.arms.len() >= 2 && c.robot == Robot::MujocoSim);
    }

    #[test]
    fn the_committed_seed_study_is_valid() {
        let c = Config::parse(include_str!("../../runner/campaigns/square-broad-seeds/campaign.toml")).unwrap();
        let methods = c.arms.clone();
        assert_eq!(methods.len(), 5, "{:?}", c.arms);
        assert!(methods.iter().all(|m| !m.autonomous()), "{:?}", c.arms);
        // Every comparison the report makes has both of its arms (but the oracle's bound and the
        // hardness-biased fill, which that study predates).
        let later = |m: Method| m.oracle() || m == Method::HgDaggerMulliganHard;
        for (a, b) in Method::COMPARISONS.into_iter().filter(|(a, _)| !later(*a)) {
            assert!(methods.contains(&a) && methods.contains(&b), "{a:?} against {b:?}");
        }
    }

    /// The Panda's diagnosed campaigns (`runner/campaigns/diagnoses-panda/`): HG-DAgger alone on
    /// the Panda, and the embedded default but where their headers say.
    #[test]
    fn the_committed_panda_diagnoses_are_valid() {
        let default = Config::parse(DEFAULT).unwrap();
        for (text, task, budget, steps) in [
            (include_str!("../../runner/campaigns/diagnoses-panda/square-narrow.toml"), "square-narrow", 100, 30000),
            (include_str!("../../runner/campaigns/diagnoses-panda/square-broad.toml"), "square-broad", 200, 40000),
        ] {
            let c = Config::parse(text).unwrap();
            assert_eq!(c.sim.map(|s| s.arm), Some(SimArm::Panda), "{task}");
            assert_eq!((c.task.as_str(), c.arms.as_slice()), (task, &[Method::HgDagger][..]));
            assert_eq!((c.rounds, c.budget, c.train.actor_steps, c.horizon_steps), (5, budget, steps, 400), "{task}");
            assert_eq!(
                (c.seed, c.evaluation, c.policy, c.train.hidden.as_slice()),
                (default.seed, default.evaluation, default.policy.clone(), &[256, 256][..])
            );
        }
    }

    #[test]
    fn every_method_round_trips_its_name_and_the_ablation_differs_from_mulligan_only_in_cf_demos() {
        for m in Method::ALL {
            assert_eq!(Method::parse(m.as_str()), Some(m));
            let toml: String = toml::to_string(&std::collections::BTreeMap::from([("m", m)])).unwrap();
            assert_eq!(toml.trim(), format!("m = {:?}", m.as_str()));
        }
        let (full, ablation) = (Method::HgDaggerMulligan, Method::HgDaggerMulliganNoCf);
        assert!(full.mulligan_states() && ablation.mulligan_states());
        assert!(full.counterfactual_demos() && !ablation.counterfactual_demos());
        assert_eq!(
            (full.critic(), full.autonomous(), full.imitates()),
            (ablation.critic(), ablation.autonomous(), ablation.imitates())
        );
        assert!(!Method::HgDagger.mulligan_states() && !Method::HgDagger.counterfactual_demos());
        // The hardness-biased arm is Mulligan with its own bias; every other arm keeps the
        // campaign's.
        let hard = Method::HgDaggerMulliganHard;
        assert!(hard.mulligan_states() && hard.counterfactual_demos() && !hard.critic());
        assert_eq!((hard.hardness_bias(0.0), hard.hardness_bias(0.3)), (1.0, 1.0));
        assert_eq!((full.hardness_bias(0.0), full.hardness_bias(0.3)), (0.0, 0.3));
    }

    #[test]
    fn errors_name_the_field() {
        let with = |from: &str, to: &str| {
            assert!(DEFAULT.contains(from), "{from}");
            Config::parse(&DEFAULT.replacen(from, to, 1)).unwrap_err().field
        };
        assert_eq!(with("rounds = ", "rounds = 0 #"), "rounds");
        assert_eq!(with("candidates = 4096", "candidates = 39"), "candidates");
        assert_eq!(with("task = \"square-broad\"", "task = \"../../tmp/evil\""), "task");
        assert_eq!(with("task = \"square-broad\"", "task = \"\""), "task");
        assert_eq!(with("arms = [", "arms = [\"dagger\", "), "arms[0]");
        assert_eq!(with("best_of_n = ", "best_of_n = 0 #"), "policy.best_of_n");
        assert_eq!(with("robot = \"mujoco-sim\"", "robot = \"franka\""), "robot");
        assert_eq!(with("seed = ", "sed = 1\nseed = "), "sed");
        assert_eq!(with("best_of_n = 8", "best_of_n = -1"), "policy.best_of_n");
        assert_eq!(with("ddim_steps = 8", "ddim_steps = 8\nmax_frame_age_s = 0.0"), "policy.max_frame_age_s");
        let aged = DEFAULT.replacen("ddim_steps = 8", "ddim_steps = 8\nmax_frame_age_s = 0.25", 1);
        assert_eq!(Config::parse(&aged).unwrap().policy.max_frame_age_s, Some(0.25));
        assert_eq!(with("hidden = [128, 128]", "hidden = \"wide\""), "train.hidden");
        assert_eq!(with("hidden = [128, 128]", "hidden = [128, 128]\ncommand = \" \""), "train.command");
        let external = DEFAULT.replacen("hidden = [128, 128]", "hidden = [128, 128]\ncommand = \"python train.py\"", 1);
        assert_eq!(Config::parse(&external).unwrap().train.command.as_deref(), Some("python train.py"));
        let with_baseline = external.replacen("arms = [", "arms = [\"filtered-bc\", ", 1);
        assert_eq!(Config::parse(&with_baseline).unwrap_err().field, "train.command");
        let timeout = |m: &str| {
            let text = DEFAULT.replacen("hidden = [128, 128]", &format!("hidden = [128, 128]\n{m}"), 1);
            Config::parse(&text).map_err(|e| e.field)
        };
        assert_eq!(timeout("timeout_minutes = 5").unwrap_err(), "train.timeout_minutes", "no command");
        assert_eq!(timeout("command = \"t\"\ntimeout_minutes = 0").unwrap_err(), "train.timeout_minutes");
        // What the built-in networks see.
        let camera =
            |extra: &str| format!("\n[[train.cameras]]\nname = \"agentview\"\nwidth = 48\nheight = 48\n{extra}");
        let seeing = |obs: &str, cams: &str| {
            let text = DEFAULT.replacen("hidden = [128, 128]", &format!("hidden = [128, 128]\n{obs}"), 1);
            let at = text.find("\n# robot = \"franka-ros2\" only").unwrap();
            Config::parse(&format!("{}{cams}{}", &text[..at], &text[at..])).map_err(|e| e.field)
        };
        let ok = seeing("obs = [\"ee.x\", \"gripper.width\"]", &camera("fit = \"center_crop\"")).unwrap();
        assert_eq!(ok.train.obs.as_deref().map(<[String]>::len), Some(2));
        assert_eq!((ok.train.cameras[0].width, ok.train.cameras[0].fit), (48, Fit::CenterCrop));
        assert_eq!(seeing("", &camera("")).unwrap().train.cameras[0].fit, Fit::Resize);
        assert_eq!(seeing("obs = []", "").unwrap_err(), "train.obs");
        assert_eq!(seeing("obs = [\"ee.x\", \"ee.x\"]", "").unwrap_err(), "train.obs[1]");
        assert_eq!(seeing("", &camera("fit = \"stretch\"")).unwrap_err(), "train.cameras[0].fit");
        assert_eq!(seeing("", &camera("").replace("width = 48", "width = 4")).unwrap_err(), "train.cameras[0].width");
        assert_eq!(seeing("", &format!("{}{}", camera(""), camera(""))).unwrap_err(), "train.cameras[1].name");
        assert_eq!(seeing("command = \"t\"\nobs = [\"ee.x\"]", "").unwrap_err(), "train.obs");
    }

    /// A committed study beside the pre-registered one: its arms and primary endpoint, and the
    /// study's protocol, policy and training. Returns both configurations.
    fn beside_the_study(text: &str, arms: [Method; 2], primary: [Method; 2]) -> (Config, Config) {
        let other = Config::parse(text).unwrap();
        let study = Config::parse(include_str!("../../runner/campaigns/square-broad-study/campaign.toml")).unwrap();
        assert_eq!(other.arms, arms);
        assert_eq!(other.study.as_ref().unwrap().primary, primary);
        let same =
            |c: &Config| (c.rounds, c.budget, c.evaluation, c.evaluation_grid, c.final_evaluation, c.horizon_steps);
        assert_eq!(same(&other), same(&study));
        assert_eq!((other.policy.clone(), other.train.clone()), (study.policy.clone(), study.train.clone()));
        (other, study)
    }

    /// The committed oracle study: the pre-registered study's protocol with the oracle against
    /// HG-DAgger.
    #[test]
    fn the_committed_oracle_study_is_the_studys_protocol() {
        beside_the_study(
            include_str!("../../runner/campaigns/square-broad-oracle/campaign.toml"),
            [Method::HgDagger, Method::OracleFailures],
            [Method::OracleFailures, Method::HgDagger],
        );
    }

    /// The committed hardness study: the pre-registered study's protocol with the biased fill
    /// against the plain one.
    #[test]
    fn the_committed_hardness_study_is_the_studys_protocol() {
        let (hard, study) = beside_the_study(
            include_str!("../../runner/campaigns/square-broad-hardness/campaign.toml"),
            [Method::HgDaggerMulligan, Method::HgDaggerMulliganHard],
            [Method::HgDaggerMulliganHard, Method::HgDaggerMulligan],
        );
        assert_eq!(hard.hardness_bias, study.hardness_bias);
    }

    /// The oracle arm: its `[oracle]` table's defaults, and its errors naming the field.
    #[test]
    fn the_oracle_arm_and_its_table() {
        let arms = DEFAULT.lines().find(|l| l.starts_with("arms = ")).unwrap();
        let with = |extra: &str| {
            Config::parse(&format!(
                "{}\n{extra}\n",
                DEFAULT.replace(arms, "arms = [\"hg-dagger\", \"oracle-failures\"]")
            ))
        };
        let c = with("").unwrap();
        assert!(c.arms[1].oracle() && !c.arms[1].mulligan_states() && !c.arms[1].autonomous());
        assert_eq!(c.oracle.unwrap_or_default(), OracleTable { states: 256, draws: 2 });
        assert_eq!(with("[oracle]\nstates = 64").unwrap().oracle, Some(OracleTable { states: 64, draws: 2 }));
        let field = |t: &str| with(t).unwrap_err().field;
        assert_eq!(field("[oracle]\nstates = 1"), "oracle.states");
        assert_eq!(field("[oracle]\ndraws = 0"), "oracle.draws");
        assert_eq!(field("[oracle]\nrounds = 3"), "oracle.rounds");
        let without = Config::parse(&format!("{DEFAULT}\n[oracle]\nstates = 64\n")).unwrap_err();
        assert_eq!(without.field, "oracle", "no oracle arm");
        let ros = with("").unwrap();
        let mut ros = ros;
        ros.robot = Robot::FrankaRos2;
        assert_eq!(ros.check().unwrap_err().field, "arms", "the oracle needs the simulator");
    }

    /// The commented `[study]` table of the default configuration, uncommented, is valid; its
    /// errors name the field.
    #[test]
    fn a_study_table_declares_the_primary_endpoint() {
        let start = DEFAULT.find("# [study]").expect("the documented table");
        let end = start + DEFAULT[start..].find("\n\n").unwrap();
        let table: String = DEFAULT[start..end]
            .lines()
            .map(|l| l.strip_prefix("# ").unwrap_or(l))
            .filter(|l| !l.starts_with('#'))
            .collect::<Vec<_>>()
            .join("\n");
        let with = |t: &str| Config::parse(&format!("{DEFAULT}\n{t}\n"));
        let study = with(&table).unwrap().study.unwrap();
        assert_eq!(study.primary, [Method::HgDaggerMulligan, Method::HgDagger]);
        assert_eq!((study.from_round, study.effect, study.alpha, study.power), (2, 0.05, 0.05, 0.8));
        let short = with("[study]\nprimary = [\"hil-idql\", \"hg-dagger\"]\neffect = 0.1").unwrap().study.unwrap();
        assert_eq!((short.from_round, short.alpha, short.power), (2, 0.05, 0.8), "defaults");
        let field = |t: &str| with(t).unwrap_err().field;
        let p = "[study]\nprimary = [\"hg-dagger+mulligan\", \"hg-dagger\"]\neffect = 0.05\n";
        assert_eq!(field(&p.replace("hg-dagger\"]", "filtered-bc\"]")), "study.primary[1]", "not an arm");
        assert_eq!(field(&p.replace("hg-dagger\"]", "hg-dagger+mulligan\"]")), "study.primary[1]");
        assert_eq!(field(&p.replace("hg-dagger\"]", "dagger\"]")), "study.primary[1]");
        assert_eq!(field(&format!("{p}from_round = 1")), "study.from_round");
        assert_eq!(field(&format!("{p}from_round = 4")), "study.from_round", "rounds is 3");
        assert_eq!(field(&p.replace("0.05", "0")), "study.effect");
        assert_eq!(field(&format!("{p}alpha = 1.5")), "study.alpha");
        assert_eq!(field(&format!("{p}power = 0.01")), "study.power");
        assert_eq!(field(&format!("{p}sides = 1")), "study.sides");
        // The operator-time budgets.
        let budget = |line: &str| Config::parse(&DEFAULT.replacen("budget = 40", &format!("budget = 40\n{line}"), 1));
        assert_eq!(
            budget("budget_match = { human_frames = 500 }").unwrap().budget_match,
            BudgetMatch::HumanFrames(500)
        );
        assert_eq!(
            budget("budget_match = { operator_seconds = 90.5 }").unwrap().budget_match,
            BudgetMatch::OperatorSeconds(90.5)
        );
        assert_eq!(budget("budget_match = \"episodes\"").unwrap().budget_match, BudgetMatch::Episodes);
        assert_eq!(budget("budget_match = { human_frames = 0 }").unwrap_err().field, "budget_match.human_frames");
        assert_eq!(
            budget("budget_match = { operator_seconds = -1.0 }").unwrap_err().field,
            "budget_match.operator_seconds"
        );
        assert_eq!(budget("budget_match = \"minutes\"").unwrap_err().field, "budget_match");
        // A campaign without the table stores no `study`.
        assert!(serde_json::to_value(Config::parse(DEFAULT).unwrap()).unwrap().get("study").is_none());
    }

    /// The default configuration on the Franka over ROS 2, with `ros2` appended.
    fn franka(ros2: &str) -> Result<Config, ConfigError> {
        let text = DEFAULT.replacen("robot = \"mujoco-sim\"", "robot = \"franka-ros2\"", 1);
        Config::parse(&format!("{text}\n{ros2}"))
    }

    #[test]
    fn franka_ros2_takes_its_defaults_without_a_ros2_table() {
        let c = franka("").unwrap();
        assert_eq!((c.robot.as_str(), &c.ros2), (FRANKA_ROS2, &None));
        let objects = ["nut".to_owned(), "peg".to_owned()];
        let f = Ros2Config::default().franka(&objects).unwrap();
        let defaults = FrankaConfig::new(DdsConfig::new(0));
        assert_eq!(
            (f.dds.clone(), f.control_period, f.state_timeout),
            (defaults.dds.clone(), defaults.control_period, defaults.state_timeout)
        );
        assert_eq!(
            (f.reset_timeout, f.table_in_base, &f.base_frame),
            (defaults.reset_timeout, defaults.table_in_base, &defaults.base_frame)
        );
        let topics: Vec<(&str, &str)> = f.topics.objects.iter().map(|o| (o.name.as_str(), o.topic.as_str())).collect();
        assert_eq!(topics, [("nut", "/mocap/nut/pose"), ("peg", "/mocap/peg/pose")]);
        assert!(f.topics.cameras.is_empty());
        // The stored form of a campaign without the table is unchanged.
        let value = serde_json::to_value(Config::parse(DEFAULT).unwrap()).unwrap();
        assert!(value.get("ros2").is_none());
    }

    /// The commented `[ros2]` table of the default configuration, uncommented, is valid and says
    /// the plugin's real defaults.
    #[test]
    fn the_documented_ros2_table_holds_the_defaults() {
        let start = DEFAULT.find("# [ros2]\n").expect("the documented table");
        let table: String =
            DEFAULT[start..].lines().map(|l| l.strip_prefix("# ").unwrap_or(l)).collect::<Vec<_>>().join("\n");
        let c = franka(&table).unwrap();
        let f = c.ros2.unwrap().franka(&["nut".to_owned()]).unwrap();
        let d = FrankaConfig::new(DdsConfig::new(0));
        let mut topics = d.topics.clone();
        topics.robot_state = Some("/franka_robot_state_broadcaster/robot_state".into());
        assert_eq!((&f.topics.joint_states, &f.topics.status), (&topics.joint_states, &topics.status));
        assert_eq!(f.topics.all()[..11], topics.all()[..11]);
        assert_eq!(f.qos, d.qos);
        assert_eq!(
            (f.linear_scale, f.angular_scale, f.deadband, f.operator_hold),
            (d.linear_scale, d.angular_scale, d.deadband, d.operator_hold)
        );
        assert_eq!(
            (f.control_period, f.state_timeout, f.reset_timeout, &f.base_frame),
            (d.control_period, d.state_timeout, d.reset_timeout, &d.base_frame)
        );
    }

    #[test]
    fn a_ros2_table_sets_the_plugin() {
        let c = franka(
            "[ros2]\ndomain_id = 42\nloopback = true\ncontrol_period_ms = 20\nstate_timeout_ms = 500\n\
             reset_timeout_s = 30\ntable_in_base = [0.5, 0.0, -0.1]\nbase_frame = \"table\"\n\
             [ros2.objects]\npeg = \"/tracker/peg\"\n\
             [[ros2.cameras]]\nname = \"wrist\"\ntopic = \"/wrist/image_raw/compressed\"\ncompressed = true\n\
             [[ros2.cameras]]\nname = \"front\"\ntopic = \"/front/image_raw\"\n",
        )
        .unwrap();
        let ros2 = c.ros2.clone().unwrap();
        let f = ros2.franka(&["nut".to_owned(), "peg".to_owned()]).unwrap();
        assert_eq!(f.dds, DdsConfig::loopback(42));
        assert_eq!((f.control_period, f.state_timeout), (Duration::from_millis(20), Duration::from_millis(500)));
        assert_eq!(
            (f.reset_timeout, f.table_in_base, f.base_frame.as_str()),
            (Duration::from_secs(30), [0.5, 0.0, -0.1], "table")
        );
        let topics: Vec<(&str, &str)> = f.topics.objects.iter().map(|o| (o.name.as_str(), o.topic.as_str())).collect();
        assert_eq!(topics, [("nut", "/mocap/nut/pose"), ("peg", "/tracker/peg")]);
        let cams: Vec<(&str, bool)> = f.topics.cameras.iter().map(|c| (c.name.as_str(), c.compressed)).collect();
        assert_eq!(cams, [("wrist", true), ("front", false)]);
        // It survives the store's JSON round trip.
        let back: Config = serde_json::from_value(serde_json::to_value(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        let f = franka("[ros2]\ninterfaces = [\"10.0.0.2\", \"::1\"]\n").unwrap().ros2.unwrap().franka(&[]).unwrap();
        assert_eq!(f.dds.only_networks, ["10.0.0.2".parse::<IpAddr>().unwrap(), "::1".parse().unwrap()]);
    }

    #[test]
    fn ros2_errors_name_the_key() {
        let field = |ros2: &str| franka(ros2).unwrap_err().field;
        assert_eq!(Config::parse(&format!("{DEFAULT}\n[ros2]\ndomain_id = 1\n")).unwrap_err().field, "ros2");
        assert_eq!(field("[ros2]\ndomain_id = 233\n"), "ros2.domain_id");
        assert_eq!(field("[ros2]\ndomain_id = -1\n"), "ros2.domain_id");
        assert_eq!(field("[ros2]\ndomian_id = 1\n"), "ros2.domian_id");
        assert_eq!(field("[ros2]\nloopback = \"yes\"\n"), "ros2.loopback");
        assert_eq!(field("[ros2]\ninterfaces = [\"127.0.0.1\", \"eth0\"]\n"), "ros2.interfaces[1]");
        assert_eq!(field("[ros2]\nloopback = true\ninterfaces = [\"127.0.0.1\"]\n"), "ros2.interfaces");
        assert_eq!(field("[ros2]\ncontrol_period_ms = 0\n"), "ros2.control_period_ms");
        assert_eq!(field("[ros2]\nstate_timeout_ms = 100000\n"), "ros2.state_timeout_ms");
        assert_eq!(field("[ros2]\nreset_timeout_s = 0\n"), "ros2.reset_timeout_s");
        assert_eq!(field("[ros2]\ntable_in_base = [0.0, 0.0, nan]\n"), "ros2.table_in_base[2]");
        assert_eq!(field("[ros2]\ntable_in_base = [0.0, 0.0]\n"), "ros2.table_in_base");
        assert_eq!(field("[ros2]\nbase_frame = \"\"\n"), "ros2.base_frame");
        assert_eq!(field("[ros2.objects]\nnut = \"mocap/nut\"\n"), "ros2.objects.nut");
        assert_eq!(field("[ros2.objects]\nnut = \"/mocap//nut\"\n"), "ros2.objects.nut");
        assert_eq!(field("[ros2.objects]\nnut = 3\n"), "ros2.objects.nut");
        assert_eq!(field("[[ros2.cameras]]\nname = \"wrist cam\"\ntopic = \"/w\"\n"), "ros2.cameras[0].name");
        let two = "[[ros2.cameras]]\nname = \"w\"\ntopic = \"/w\"\n[[ros2.cameras]]\n";
        assert_eq!(field(&format!("{two}name = \"w\"\ntopic = \"/v\"\n")), "ros2.cameras[1].name");
        assert_eq!(field(&format!("{two}name = \"v\"\ntopic = \"v\"\n")), "ros2.cameras[1].topic");
        assert_eq!(field(&format!("{two}name = \"v\"\ntopic = \"/v\"\nfps = 30\n")), "ros2.cameras[1].fps");
        assert_eq!(field("[ros2.qos.ee_pose]\nreliability = \"reliabel\"\n"), "ros2.qos.ee_pose.reliability");
        assert_eq!(field("[ros2.topics]\nee_target = \"/joint_states\"\n"), "ros2.topics.ee_target");
        let unknown = Ros2Config { objects: Some([("cube".to_owned(), "/c".to_owned())].into()), ..Default::default() };
        assert_eq!(unknown.franka(&["nut".to_owned()]).unwrap_err().field, "ros2.objects.cube");
    }
}
