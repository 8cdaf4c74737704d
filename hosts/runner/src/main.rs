//! `mulligan`: the planner from the shell. Each command reads one JSON request (a file, or
//! standard input) and prints one JSON result. By default the planner runs as the WebAssembly
//! component through `mulligan-host`; `--native` runs the core directly, with identical output.
//! Bad input exits with status 2 and one line on standard error; other failures with 1.
//!
//! `mulligan episodes` and `mulligan show EPISODE` read a campaign store (read-only, safe beside
//! a running recorder) and print text for people, not JSON.
//!
//! `mulligan tasks` lists the installed task plugins; `mulligan card` draws operator reset cards
//! (SVG, PNG, and a PDF for a whole plan); `mulligan robot check` tells whether a campaign's
//! robot is ready.

mod campaign;
mod card;
mod console;
mod export;
mod logging;
mod robot_check;
mod tasks;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use mulligan_core::select::{Outcome, SelectConfig};
use mulligan_core::space::ResetSpace;
use mulligan_host::{HostError, Limits, Planner, PlannerHost};
use serde::Deserialize;
use serde::de::DeserializeOwned;

const EXAMPLES: &str = "\
Examples:
  echo '{\"space\":{\"dimensions\":[{\"name\":\"x\",\"unit\":\"m\",\"low\":0,\"high\":0.3,\"periodic\":false}]},\"seed\":7,\"count\":4}' | mulligan sobol
  mulligan select plan-request.json > plan.json
  echo '{\"successes\":43,\"trials\":50,\"z\":1}' | mulligan stats wilson
  mulligan --native targets lambda-returns request.json
  mulligan tasks
  mulligan card --task square-broad --state 0.05,-0.1,1.2,0.2,0.1 --out card.png";

/// Mulligan's planner: scrambled Sobol states, initial-state selection (Alg. 2), the evaluation
/// statistics and the critic-target math, JSON in and out.
#[derive(Parser)]
#[command(name = "mulligan", version, after_help = EXAMPLES)]
struct Cli {
    /// Run the native core instead of the planner component (the output is identical).
    #[arg(long, global = true)]
    native: bool,
    /// The planner component [default: $MULLIGAN_PLANNER_WASM, else components/planner.wasm in
    /// the target folder this binary was built in, or next to it].
    #[arg(long, global = true, value_name = "PATH")]
    component: Option<PathBuf>,
    /// The task plugins folder [default: $MULLIGAN_PLUGINS, else plugins/ in the target folder
    /// this binary was built in, or next to it].
    #[arg(long, global = true, value_name = "DIR")]
    plugins: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Points `skip .. skip + count` of the scrambled Sobol sequence over a reset space.
    #[command(
        after_help = "Request: {\"space\": {\"dimensions\": [{\"name\", \"unit\", \"low\", \"high\", \"periodic\"}]}, \"seed\": u32, \"skip\": u32 (default 0), \"count\": u32}\nResult: [[value per dimension], ...]\n\nExample:\n  echo '{\"space\":{\"dimensions\":[{\"name\":\"yaw\",\"unit\":\"rad\",\"low\":0,\"high\":6.283185307179586,\"periodic\":true}]},\"seed\":1,\"count\":3}' | mulligan sobol"
    )]
    Sobol {
        /// The request file (default: standard input).
        input: Option<PathBuf>,
    },
    /// Alg. 2: the next round's initial states, each with the reason it was chosen.
    #[command(
        after_help = "Request: {\"space\", \"collected\": [[...]], \"evaluation\": [{\"state\", \"success\", \"failed_stage\"}], \"history\": [...], \"config\": {\"budget\", \"promotion_cap\", \"candidates\", \"seed\", \"hardness_bias\" (0), \"hardness_bandwidth\" (0.2)}}\nResult: [{\"state\", \"reason\": \"promoted-failure\" | \"coverage-fill\", \"evaluation_index\", \"candidate_index\"}]\n\nExample:\n  echo '{\"space\":{\"dimensions\":[{\"name\":\"x\",\"unit\":\"m\",\"low\":0,\"high\":1,\"periodic\":false}]},\"collected\":[[0.5]],\"evaluation\":[{\"state\":[0.2],\"success\":false,\"failed_stage\":0}],\"config\":{\"budget\":3,\"promotion_cap\":1,\"candidates\":256,\"seed\":1}}' | mulligan select"
    )]
    Select {
        /// The request file (default: standard input).
        input: Option<PathBuf>,
    },
    /// Confidence intervals and exact tests.
    #[command(subcommand)]
    Stats(Stats),
    /// Critic-target math.
    #[command(subcommand)]
    Targets(Targets),
    /// Lists a campaign's episodes (one line each).
    Episodes {
        /// The campaign database.
        #[arg(long, value_name = "PATH", default_value = "campaign.sqlite")]
        campaign: PathBuf,
        /// Show evaluation episodes by their blinded label instead of their arm.
        #[arg(long)]
        blind: bool,
    },
    /// Prints one episode's summary: outcome, frames, its MCAP file (sha256 checked), messages
    /// per topic.
    Show {
        /// The episode id (first column of `mulligan episodes`).
        episode: i64,
        /// The campaign database.
        #[arg(long, value_name = "PATH", default_value = "campaign.sqlite")]
        campaign: PathBuf,
        /// Show the blinded label instead of the arm.
        #[arg(long)]
        blind: bool,
    },
    /// Alg. 1 in simulation or on a Franka over ROS 2: create, run (resumable), inspect, report and verify a campaign.
    #[command(subcommand)]
    Campaign(CampaignCommand),
    /// The robot a campaign runs on: `mulligan robot check` tells whether it is ready.
    #[command(subcommand)]
    Robot(RobotCommand),
    /// Seed studies: `mulligan study plan` says how many seeds a question needs.
    #[command(subcommand)]
    Study(StudyCommand),
    /// Writes a campaign's episodes in another tool's format.
    #[command(subcommand)]
    Export(ExportCommand),
    /// Brings another tool's episodes into a campaign.
    #[command(subcommand)]
    Import(ImportCommand),
    /// Serves the operator console of a campaign folder read-only (what its store holds, updated
    /// as another process runs it); `mulligan campaign run --console` serves the live one.
    #[command(
        after_help = "Example:\n  mulligan console --dir my-campaign                  # http://127.0.0.1:7878/\n  mulligan campaign run --dir my-campaign --console   # the live console, where the operator works"
    )]
    Console {
        /// The campaign folder.
        #[arg(long, value_name = "DIR", default_value = "campaign")]
        dir: PathBuf,
        /// The address to serve on.
        #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:7878")]
        bind: std::net::SocketAddr,
        /// The token (required off loopback; one is made and printed if not given).
        #[arg(long)]
        token: Option<String>,
        /// Stop after this many seconds (default: until interrupted).
        #[arg(long, value_name = "S")]
        seconds: Option<f64>,
    },
    /// Lists the installed task plugins with their reset spaces, stages and metrics; `tasks
    /// install` installs one.
    #[command(
        after_help = "Example:\n  mulligan tasks\n  mulligan tasks --json\n  mulligan tasks install target/wasm32-wasip2/release/my_task.wasm"
    )]
    Tasks {
        /// Print the descriptions as JSON.
        #[arg(long)]
        json: bool,
        #[command(subcommand)]
        action: Option<TasksCommand>,
    },
    /// Draws operator reset cards: a to-scale top view of the table with every object at its
    /// pose, for one initial state or for every episode of a plan.
    #[command(
        after_help = "One state (values in the space's units: m, rad; see `mulligan tasks`) to .svg, .png or .pdf:\n  mulligan card --task square-broad --state 0.05,-0.1,1.2,0.2,0.1 --out card.png\nA plan (the output of `mulligan select`, or a JSON list of states) to a folder of SVG + PNG\ncards and one PDF to print:\n  mulligan card --task square-broad --plan plan.json --round 2 --out cards/"
    )]
    Card {
        /// The task plugin's id (see `mulligan tasks`).
        #[arg(long)]
        task: String,
        /// One initial state: comma-separated values, one per dimension.
        #[arg(long, allow_hyphen_values = true, conflicts_with = "plan", required_unless_present = "plan")]
        state: Option<String>,
        /// A plan: a JSON list of picks (`mulligan select`'s output) or of states.
        #[arg(long, value_name = "PATH")]
        plan: Option<PathBuf>,
        /// The round the plan is for (cards are labelled rROUND-eINDEX).
        #[arg(long, default_value_t = 0)]
        round: u32,
        /// The card file (.svg, .png or .pdf) for one state; the output folder for a plan.
        #[arg(long, short, value_name = "PATH")]
        out: PathBuf,
        /// PNG resolution (dots per inch).
        #[arg(long, default_value_t = 150.0)]
        dpi: f64,
    },
}

#[derive(clap::Args)]
struct CampaignArgs {
    /// The campaign folder.
    #[arg(long, value_name = "DIR", default_value = "campaign")]
    dir: PathBuf,
}

/// What a new campaign is made from.
#[derive(clap::Args)]
struct NewCampaignArgs {
    /// The configuration (TOML), for a new campaign [default: the embedded defaults].
    #[arg(long, value_name = "PATH")]
    config: Option<PathBuf>,
    /// Replaces the configuration's seed, for a new campaign (runs of one configuration at
    /// several seeds).
    #[arg(long)]
    seed: Option<u64>,
}

/// The operator console of `campaign run`.
#[derive(clap::Args)]
struct ConsoleArgs {
    /// Serve the operator console while the campaign runs [default address: 127.0.0.1:7878].
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:7878")]
    console: Option<std::net::SocketAddr>,
    /// The console's token (required off loopback; one is made and printed if not given).
    #[arg(long, requires = "console")]
    token: Option<String>,
    /// Seconds an outcome label can be undone before it is sent.
    #[arg(long, value_name = "S", default_value_t = 3.0, requires = "console")]
    undo_seconds: f64,
}

#[derive(Subcommand)]
enum TasksCommand {
    /// Installs a task plugin component into the plugins folder: loads it (its WIT world and
    /// description checked as any load checks them), then writes `ID/ID.wasm` and its manifest
    /// `ID/plugin.toml` (the id and version it describes, its sha256). An installed plugin of the
    /// same id is replaced.
    #[command(
        after_help = "Example:\n  mulligan tasks install target/wasm32-wasip2/release/my_task.wasm\n  mulligan tasks install ../my-task/  # a folder with one .wasm, or with a plugin.toml"
    )]
    Install {
        /// The component (`.wasm`), or a folder holding it (its `plugin.toml`'s component, or its
        /// one `.wasm` file).
        path: PathBuf,
    },
}

#[derive(Subcommand)]
enum ExportCommand {
    /// A LeRobotDataset v3.0 (`meta/`, `data/`; `LeRobotDataset(repo_id, root=OUT)` loads it):
    /// observation.state, action, the human flag as `intervention`, done, success and reward, and
    /// Mulligan's columns (round, purpose, stage; per episode the arm, pick reason, initial state
    /// and outcome). Camera frames become the videos `observation.images.NAME`, encoded by FFmpeg
    /// (`ffmpeg` on PATH, or MULLIGAN_FFMPEG).
    #[command(after_help = "Example:
  mulligan export lerobot --dir my-campaign --out my-dataset
  mulligan export lerobot --dir my-campaign --out demos --purpose demo --rounds 0-0 --video h264")]
    Lerobot {
        /// The campaign folder.
        #[arg(long, value_name = "DIR")]
        dir: PathBuf,
        /// The dataset folder to write (must not exist).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Only this arm's episodes (`base` for the base demonstrations).
        #[arg(long)]
        arm: Option<String>,
        /// Only these rounds: `R` or `A-B`.
        #[arg(long, value_name = "A-B")]
        rounds: Option<String>,
        /// Only episodes run for this: demo, counterfactual, collection, evaluation.
        #[arg(long)]
        purpose: Option<String>,
        /// Only these episodes: the store's ids, comma-separated (an external trainer's data
        /// manifest, `train.json`'s `data_manifest`, lists its episodes' ids).
        #[arg(long, value_name = "IDS")]
        episodes: Option<String>,
        /// Frames per second [default: the robot's control rate; 20 for mujoco-sim and external].
        #[arg(long)]
        fps: Option<u32>,
        /// The cameras' video codec: av1 (LeRobot's default, frames of at least 64×64), h264, or
        /// none (camera frames left out).
        #[arg(long, default_value = "av1")]
        video: String,
    },
}

#[derive(Subcommand)]
enum ImportCommand {
    /// A LeRobot dataset's episodes as the campaign's round-0 demonstrations (recorded with
    /// `lerobot-record` at the campaign's Sobol states, or a Mulligan export): dataset episode i
    /// demonstrates pick i unless `--map` says otherwise; everything is checked before anything
    /// is recorded. `mulligan campaign run` then goes on from there.
    #[command(
        after_help = "Map: [{\"episode\": 3, \"pick\": 0, \"success\": true}, ...] (success and failed_stage where the dataset does not say)\n\nExample:\n  mulligan campaign new --dir my-campaign --config campaign.toml\n  mulligan import lerobot --dir my-campaign --dataset my-demos\n  mulligan campaign run --dir my-campaign"
    )]
    Lerobot {
        /// The campaign folder (made by `mulligan campaign new`).
        #[arg(long, value_name = "DIR")]
        dir: PathBuf,
        /// The LeRobotDataset v3.0 folder.
        #[arg(long, value_name = "DIR")]
        dataset: PathBuf,
        /// Which dataset episode demonstrates which round-0 pick (JSON).
        #[arg(long, value_name = "FILE")]
        map: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum StudyCommand {
    /// From pilot campaigns (one configuration at two or more seeds), the seeds a study needs
    /// for its paired t test on the per-seed endpoint (A − B success over rounds 2..R) to detect
    /// an effect with the given power.
    #[command(after_help = "Example:
  mulligan study plan --pilot runs/seed-1 runs/seed-2 runs/seed-3 --effect 0.05
  mulligan study plan --pilot runs/seed-* --effect 0.1 --arms hil-idql+mulligan,hil-idql --power 0.9")]
    Plan {
        /// The pilot campaign folders (each with its report/summary.json).
        #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
        pilot: Vec<PathBuf>,
        /// The effect to detect, in success-rate points (0.05 = five points).
        #[arg(long)]
        effect: f64,
        /// The endpoint's arms A,B [default: the pilots' [study] primary, else the first
        /// comparison their arms allow].
        #[arg(long, value_name = "A,B")]
        arms: Option<String>,
        /// Two-sided level [default: the pilots' [study] alpha, else 0.05].
        #[arg(long)]
        alpha: Option<f64>,
        /// Power [default: the pilots' [study] power, else 0.8].
        #[arg(long)]
        power: Option<f64>,
    },
}

#[derive(Subcommand)]
enum RobotCommand {
    /// Connects as the campaign would and prints a readiness table: each topic seen or not, its
    /// type, rate and jitter, frames, stamp age, QoS compatibility, camera sizes, the robot's
    /// mode; exits 0 when ready, 1 when not.
    #[command(after_help = "Example:
  mulligan robot check --config campaign.toml
  mulligan robot check --config campaign.toml --seconds 30 --json")]
    Check {
        /// The campaign configuration (its `robot`, `task` and `[ros2]` table).
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
        /// How long to listen.
        #[arg(long, value_name = "S", default_value_t = 10.0)]
        seconds: f64,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum CampaignCommand {
    /// Creates a campaign folder from a configuration (default: the embedded small SQUARE-BROAD campaign).
    #[command(
        after_help = "Example:\n  mulligan campaign new --dir my-campaign --config campaign.toml\n  mulligan campaign new --dir demo            # the embedded defaults (printed by `campaign config`)"
    )]
    New {
        #[command(flatten)]
        at: CampaignArgs,
        #[command(flatten)]
        from: NewCampaignArgs,
    },
    /// Runs the campaign, creating it first if the folder holds none; resumes where it stopped.
    #[command(
        after_help = "Example:\n  mulligan campaign run --dir demo\n  mulligan campaign run --dir demo --progress json 2> log.jsonl"
    )]
    Run {
        #[command(flatten)]
        at: CampaignArgs,
        #[command(flatten)]
        from: NewCampaignArgs,
        /// How progress is shown on standard error.
        #[arg(long, value_enum, default_value = "bar")]
        progress: campaign::progress::Mode,
        #[command(flatten)]
        console: ConsoleArgs,
    },
    /// Prints where the campaign stands: episodes per round, arm and purpose.
    Status {
        #[command(flatten)]
        at: CampaignArgs,
    },
    /// Writes the report folder (index.html, SVG and PNG plots, summary.json).
    Report {
        #[command(flatten)]
        at: CampaignArgs,
        /// The report folder [default: DIR/report].
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
    },
    /// Recomputes every stored plan from its stored inputs and compares them bit for bit.
    Verify {
        #[command(flatten)]
        at: CampaignArgs,
    },
    /// One report over campaigns of the same configuration at different seeds: seed-level
    /// Student-t 95% intervals and paired tests pooled over seeds.
    #[command(
        after_help = "Example:\n  for s in 1 2 3 4 5; do mulligan campaign run --dir runs/seed-$s --config c.toml --seed $s; done\n  mulligan campaign compare --out runs/report runs/seed-*"
    )]
    Compare {
        /// The report folder (index.html, success.svg/png, compare.json).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// The campaign folders (each with its report/summary.json).
        #[arg(required = true, num_args = 2.., value_name = "DIR")]
        dirs: Vec<PathBuf>,
    },
    /// One configuration at many seeds: each seed's campaign (OUT/seed-S) run or resumed by its
    /// own process, up to --jobs at a time, then one compare report over them (OUT/report).
    #[command(
        after_help = "Example:\n  mulligan campaign sweep --config study.toml --seeds 1-20 --jobs 2 --out runs\n  mulligan campaign sweep --config study.toml --seeds 1-20 --out runs   # again: resumes\n  mulligan campaign sweep --config study.toml --seeds 1-40 --out /shared/runs --ray 10.0.0.5:6379"
    )]
    Sweep {
        /// The configuration every seed runs (its seed replaced by each of --seeds).
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
        /// The seeds: 1-40, 3,5,9 or 1-4,10.
        #[arg(long)]
        seeds: String,
        /// The sweep folder.
        #[arg(long, value_name = "DIR", default_value = "sweep")]
        out: PathBuf,
        /// Campaigns run at once (each trains on every core it is given) [default: 1; with
        /// --ray, every seed at once, as the cluster schedules them].
        #[arg(long)]
        jobs: Option<usize>,
        /// Run each seed as a task on the Ray cluster at this address (HOST:PORT); the sweep
        /// folder, the configuration and this binary must be on a filesystem the cluster shares.
        #[arg(long, value_name = "ADDRESS")]
        ray: Option<String>,
        /// The Python with `ray` that submits the tasks [default: $MULLIGAN_PYTHON, else python3].
        #[arg(long, value_name = "PATH", requires = "ray")]
        ray_python: Option<PathBuf>,
        /// CPUs each seed's Ray task asks for.
        #[arg(long, value_name = "N", default_value_t = 1.0, requires = "ray")]
        ray_cpus: f64,
        /// How progress is shown: a line over the whole sweep (bar), nothing (quiet) or JSON.
        #[arg(long, value_enum, default_value = "bar")]
        progress: campaign::progress::Mode,
    },
    /// Whether a round's model fails in clusters of the reset space: it runs hands off in the
    /// simulator on many Sobol states of its own, several times each (nothing is recorded into
    /// the campaign), and the failures are measured out of sample (DIR/diagnoses/rR-ARM/).
    #[command(
        after_help = "Example:\n  mulligan campaign diagnose --dir demo                       # the first arm's last model, 512 states x 4 draws\n  mulligan campaign diagnose --dir demo --arm hg-dagger --round 2 --states 256 --draws 6"
    )]
    Diagnose {
        #[command(flatten)]
        at: CampaignArgs,
        /// The round whose model runs [default: the arm's last trained round].
        #[arg(long)]
        round: Option<u32>,
        /// The arm whose model runs [default: the configuration's first].
        #[arg(long)]
        arm: Option<String>,
        /// Sobol states.
        #[arg(long, default_value_t = 512)]
        states: u32,
        /// Episodes per state (at least 2: half rank the states, half score them).
        #[arg(long, default_value_t = 4)]
        draws: u32,
        /// Nearest states whose failure rate predicts a state's.
        #[arg(long, default_value_t = 8)]
        neighbours: u32,
    },
    /// Prints the embedded default configuration.
    Config,
}

#[derive(Subcommand)]
enum Stats {
    /// Wilson score interval: {"successes", "trials", "z"} → {"low", "high"}.
    #[command(after_help = "Example:\n  echo '{\"successes\":43,\"trials\":50,\"z\":1}' | mulligan stats wilson")]
    Wilson { input: Option<PathBuf> },
    /// Student-t interval of a mean: {"samples", "confidence"} → {"value", "low", "high"}.
    #[command(
        after_help = "Example:\n  echo '{\"samples\":[0.82,0.9,0.86,0.88,0.8],\"confidence\":0.95}' | mulligan stats t"
    )]
    T { input: Option<PathBuf> },
    /// Welch interval of mean(a) − mean(b): {"a", "b", "confidence"} → {"value", "low", "high"}.
    #[command(
        after_help = "Example:\n  echo '{\"a\":[0.9,0.92,0.88],\"b\":[0.8,0.84,0.79],\"confidence\":0.95}' | mulligan stats welch"
    )]
    Welch { input: Option<PathBuf> },
    /// Exact McNemar test on the discordant pairs: {"a_only", "b_only"} → {"p"}.
    #[command(after_help = "Example:\n  echo '{\"a_only\":12,\"b_only\":3}' | mulligan stats mcnemar")]
    Mcnemar { input: Option<PathBuf> },
    /// Fisher's exact test on [[a, b], [c, d]]: {"a", "b", "c", "d"} → {"p"}.
    #[command(after_help = "Example:\n  echo '{\"a\":43,\"b\":7,\"c\":31,\"d\":19}' | mulligan stats fisher")]
    Fisher { input: Option<PathBuf> },
}

#[derive(Subcommand)]
enum Targets {
    /// λ-returns: {"rewards", "discounts", "values", "lambda"} → [G_t per step].
    #[command(
        after_help = "Example:\n  echo '{\"rewards\":[0,0,1],\"discounts\":[0.99,0.99,0],\"values\":[0.5,0.7,0],\"lambda\":0.9}' | mulligan targets lambda-returns"
    )]
    LambdaReturns { input: Option<PathBuf> },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SobolRequest {
    space: ResetSpace,
    seed: u32,
    #[serde(default)]
    skip: u32,
    count: u32,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SelectRequest {
    space: ResetSpace,
    #[serde(default)]
    collected: Vec<Vec<f64>>,
    #[serde(default)]
    evaluation: Vec<Outcome>,
    #[serde(default)]
    history: Vec<Outcome>,
    config: SelectConfig,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WilsonRequest {
    successes: u64,
    trials: u64,
    z: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MeanRequest {
    samples: Vec<f64>,
    confidence: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WelchRequest {
    a: Vec<f64>,
    b: Vec<f64>,
    confidence: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct McnemarRequest {
    a_only: u64,
    b_only: u64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FisherRequest {
    a: u64,
    b: u64,
    c: u64,
    d: u64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LambdaRequest {
    rewards: Vec<f64>,
    discounts: Vec<f64>,
    values: Vec<f64>,
    lambda: f64,
}

#[derive(serde::Serialize)]
struct PValue {
    p: f64,
}

/// Why the command failed: bad input (exit 2) or anything else (exit 1). Either keeps the
/// error it came from with its causes; `{:#}` prints them one after another, as the one line a
/// command fails with.
#[derive(Debug)]
pub(crate) enum Failure {
    Input(anyhow::Error),
    Other(anyhow::Error),
}

/// What a failure's message may be.
pub(crate) trait Message: std::fmt::Display + std::fmt::Debug + Send + Sync + 'static {}
impl<M: std::fmt::Display + std::fmt::Debug + Send + Sync + 'static> Message for M {}

impl Failure {
    /// Bad input, said in `message`.
    pub(crate) fn input(message: impl Message) -> Self {
        Failure::Input(anyhow::Error::msg(message))
    }

    /// Another failure, said in `message`.
    pub(crate) fn other(message: impl Message) -> Self {
        Failure::Other(anyhow::Error::msg(message))
    }

    /// The failure said in the terms of the call that failed, with what it was as the cause.
    pub(crate) fn context(self, context: impl Message) -> Self {
        match self {
            Failure::Input(e) => Failure::Input(e.context(context)),
            Failure::Other(e) => Failure::Other(e.context(context)),
        }
    }

    /// The error with its causes, for people: `context: cause: its cause`.
    pub(crate) fn message(&self) -> String {
        let (Failure::Input(e) | Failure::Other(e)) = self;
        format!("{e:#}")
    }
}

/// A failure that is not bad input, keeping `e` and its causes (the one helper every module of
/// the runner uses).
pub(crate) fn other(e: impl Into<anyhow::Error>) -> Failure {
    Failure::Other(e.into())
}

/// Bad input, keeping `e` and its causes.
pub(crate) fn input(e: impl Into<anyhow::Error>) -> Failure {
    Failure::Input(e.into())
}

/// What went wrong, said in the terms of the call that failed, with the error as its cause.
pub(crate) trait Context<T> {
    /// A failure that is not bad input: `context()`, caused by the error.
    fn or_other<C: Message>(self, context: impl FnOnce() -> C) -> Result<T, Failure>;
    /// Bad input: `context()`, caused by the error.
    fn or_input<C: Message>(self, context: impl FnOnce() -> C) -> Result<T, Failure>;
}

impl<T, E: Into<anyhow::Error>> Context<T> for Result<T, E> {
    fn or_other<C: Message>(self, context: impl FnOnce() -> C) -> Result<T, Failure> {
        self.map_err(|e| Failure::Other(e.into().context(context())))
    }

    fn or_input<C: Message>(self, context: impl FnOnce() -> C) -> Result<T, Failure> {
        self.map_err(|e| Failure::Input(e.into().context(context())))
    }
}

impl From<HostError> for Failure {
    fn from(e: HostError) -> Self {
        match e {
            HostError::Rejected { error, .. } => Failure::Input(error.into()),
            other => Failure::Other(other.into()),
        }
    }
}

/// Where a call runs: the native core, or an instance of the planner component.
enum Backend<'h> {
    Native,
    Hosted(Box<Planner<'h>>),
}

fn native<T>(r: mulligan_core::Result<T>) -> Result<T, Failure> {
    r.map_err(input)
}

fn read_request<T: DeserializeOwned>(input: &Option<PathBuf>) -> Result<T, Failure> {
    let text = match input.as_deref() {
        None => read_stdin()?,
        Some(p) if p == Path::new("-") => read_stdin()?,
        Some(p) => std::fs::read_to_string(p).or_input(|| format!("cannot read {}", p.display()))?,
    };
    serde_json::from_str(&text).or_input(|| "request")
}

fn read_stdin() -> Result<String, Failure> {
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text).or_input(|| "cannot read standard input")?;
    Ok(text)
}

/// The planner component to load: `--component`, `$MULLIGAN_PLANNER_WASM`, or the build's own.
fn component_path(flag: Option<PathBuf>) -> Result<PathBuf, Failure> {
    built_artifact(
        flag,
        "MULLIGAN_PLANNER_WASM",
        "components/planner.wasm",
        "the planner component",
        "build it with `cargo xtask build-components`, pass --component PATH or set MULLIGAN_PLANNER_WASM (or use --native)",
    )
}

/// Something `cargo xtask build-components` builds: the `flag`, else `$VAR`, else `relative` in
/// the target folder this binary was built in, or next to it.
pub(crate) fn built_artifact(
    flag: Option<PathBuf>,
    var: &str,
    relative: &str,
    what: &str,
    hint: &str,
) -> Result<PathBuf, Failure> {
    if let Some(p) = flag.or_else(|| std::env::var_os(var).map(PathBuf::from)) {
        return Ok(p);
    }
    let exe = std::env::current_exe().or_other(|| "cannot locate this binary")?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    let candidates = [dir.join(relative), dir.join("..").join(relative)];
    candidates.iter().find(|p| p.exists()).cloned().ok_or_else(|| {
        Failure::other(format!("{what} is not in {} or {}: {hint}", candidates[0].display(), candidates[1].display()))
    })
}

/// The folder for compiled components: `$XDG_CACHE_HOME/mulligan` or `~/.cache/mulligan`.
fn cache_dir() -> Option<PathBuf> {
    std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .map(|d| d.join("mulligan"))
}

pub(crate) fn print<T: serde::Serialize>(value: &T) -> Result<(), Failure> {
    let text = serde_json::to_string(value).or_other(|| "writing the result")?;
    print_text(&format!("{text}\n"))
}

/// Writes `text` to standard output; a closed pipe (`mulligan tasks | head`) is not an error.
pub(crate) fn print_text(text: &str) -> Result<(), Failure> {
    use std::io::Write;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(other(e).context("writing to standard output")),
        _ => Ok(()),
    }
}

/// `mulligan episodes` / `mulligan show`: the store's reports.
fn store_report(command: &Command) -> Option<Result<(), Failure>> {
    use mulligan_store::report::{episode_summary, episodes_table};
    use mulligan_store::store::{EpisodeId, Store, StoreError};
    let (campaign, episode, blind) = match command {
        Command::Episodes { campaign, blind } => (campaign, None, *blind),
        Command::Show { episode, campaign, blind } => (campaign, Some(*episode), *blind),
        _ => return None,
    };
    let failure = |e: StoreError| match e {
        e @ (StoreError::NotFound { .. } | StoreError::Invalid { .. }) => Failure::Input(e.into()),
        e => Failure::Other(e.into()),
    };
    Some((|| {
        if !campaign.exists() {
            return Err(Failure::input(format!("no campaign store at {} (pass --campaign PATH)", campaign.display())));
        }
        let store = Store::open_read_only(campaign).map_err(failure)?;
        let text = match episode {
            None => episodes_table(&store, blind),
            Some(id) => episode_summary(&store, EpisodeId(id), blind),
        }
        .map_err(failure)?;
        print_text(&text)
    })())
}

fn run(cli: Cli) -> Result<(), Failure> {
    if let Some(result) = store_report(&cli.command) {
        return result;
    }
    if let Command::Campaign(c) = cli.command {
        use campaign::Action;
        let (action, dir, config, seed) = match c {
            CampaignCommand::New { at, from } => (Action::New, at.dir, from.config, from.seed),
            CampaignCommand::Run { at, from, progress, console } => {
                let console = match console.console {
                    None => None,
                    Some(bind) => {
                        if !(console.undo_seconds.is_finite() && (0.0..=60.0).contains(&console.undo_seconds)) {
                            return Err(Failure::input(format!(
                                "--undo-seconds: {} is not between 0 and 60",
                                console.undo_seconds
                            )));
                        }
                        Some(campaign::ConsoleOptions {
                            server: console::server::Options { bind, token: console.token },
                            undo: std::time::Duration::from_secs_f64(console.undo_seconds),
                        })
                    }
                };
                (Action::Run(progress, console), at.dir, from.config, from.seed)
            }
            CampaignCommand::Status { at } => (Action::Status, at.dir, None, None),
            CampaignCommand::Report { at, out } => (Action::Report(out), at.dir, None, None),
            CampaignCommand::Verify { at } => (Action::Verify, at.dir, None, None),
            CampaignCommand::Config => return print_text(campaign::config::DEFAULT),
            CampaignCommand::Sweep { config, seeds, out, jobs, progress, ray, ray_python, ray_cpus } => {
                // Absolute: a Ray worker runs in another folder.
                let absolute = |p: &Path| std::path::absolute(p).or_input(|| format!("cannot resolve {}", p.display()));
                let mut global_args = Vec::new();
                for (flag, value) in [("--plugins", &cli.plugins), ("--component", &cli.component)] {
                    if let Some(v) = value {
                        global_args.extend([flag.to_owned(), absolute(v)?.display().to_string()]);
                    }
                }
                let seeds = campaign::sweep::parse_seeds(&seeds)?;
                let ray = match ray {
                    None => None,
                    Some(address) => {
                        if !(ray_cpus.is_finite() && ray_cpus > 0.0) {
                            return Err(Failure::input(format!("ray-cpus: must be above 0, got {ray_cpus}")));
                        }
                        let python = ray_python
                            .or_else(|| std::env::var_os("MULLIGAN_PYTHON").map(PathBuf::from))
                            .unwrap_or_else(|| PathBuf::from("python3"));
                        Some(campaign::sweep::Ray { address, python, cpus: ray_cpus })
                    }
                };
                let jobs = jobs.unwrap_or(if ray.is_some() { seeds.len().min(64) } else { 1 });
                let request = campaign::sweep::SweepRequest {
                    config: absolute(&config)?,
                    seeds,
                    out: absolute(&out)?,
                    jobs,
                    ray,
                    progress,
                    global_args,
                };
                let exe = std::env::current_exe().or_other(|| "the mulligan binary's path")?;
                return campaign::sweep::sweep(&exe, &request);
            }
            CampaignCommand::Diagnose { at, round, arm, states, draws, neighbours } => {
                let plugins = tasks::plugins_dir(cli.plugins)?;
                let options = campaign::diagnose::Options { round, arm, states, draws, neighbours };
                let dir =
                    std::path::absolute(&at.dir).or_input(|| format!("dir: cannot resolve {}", at.dir.display()))?;
                if !campaign::run::database(&dir).exists() {
                    return Err(Failure::input(format!("dir: no campaign in {}", dir.display())));
                }
                let (d, out) = campaign::diagnose::diagnose(&dir, &options, &plugins, cache_dir().as_deref())?;
                print_text(&d.text())?;
                eprintln!("wrote {}", out.join("index.html").display());
                return Ok(());
            }
            CampaignCommand::Compare { out, dirs } => {
                let endpoints = campaign::seeds::compare(&dirs, &out)?;
                print_text(&endpoints)?;
                eprintln!("wrote {}", out.join("index.html").display());
                return Ok(());
            }
        };
        let plugins = tasks::plugins_dir(cli.plugins)?;
        let planner = component_path(cli.component)?;
        return campaign::command(action, &dir, config.as_deref(), seed, &plugins, &planner, cache_dir().as_deref());
    }
    if let Command::Console { dir, bind, token, seconds } = cli.command {
        let plugins = tasks::plugins_dir(cli.plugins)?;
        return campaign::serve_console(
            &dir,
            &plugins,
            cache_dir().as_deref(),
            console::server::Options { bind, token },
            seconds,
        );
    }
    if let Command::Export(ExportCommand::Lerobot { dir, out, arm, rounds, purpose, episodes, fps, video }) =
        cli.command
    {
        let plugins = tasks::plugins_dir(cli.plugins)?;
        let request = export::Request { dir, out, arm, rounds, purpose, episodes, fps, video };
        return export::lerobot(&request, &plugins, cache_dir().as_deref());
    }
    if let Command::Import(ImportCommand::Lerobot { dir, dataset, map }) = cli.command {
        let plugins = tasks::plugins_dir(cli.plugins)?;
        let planner = component_path(cli.component)?;
        return campaign::import_lerobot(&dir, &dataset, map.as_deref(), &plugins, &planner, cache_dir().as_deref());
    }
    if let Command::Study(StudyCommand::Plan { pilot, effect, arms, alpha, power }) = &cli.command {
        let arms = match arms {
            None => None,
            Some(text) => {
                let names: Vec<&str> = text.split(',').map(str::trim).collect();
                let parsed: Vec<campaign::config::Method> = names
                    .iter()
                    .map(|n| {
                        campaign::config::Method::parse(n)
                            .ok_or_else(|| Failure::input(format!("arms: {n:?} is not an arm")))
                    })
                    .collect::<Result<_, _>>()?;
                match parsed[..] {
                    [a, b] if a != b => Some([a, b]),
                    _ => return Err(Failure::input(format!("arms: give two different arms as A,B, got {text:?}"))),
                }
            }
        };
        let request =
            campaign::seeds::PlanRequest { pilots: pilot, effect: *effect, arms, alpha: *alpha, power: *power };
        return print_text(&campaign::seeds::plan(&request)?);
    }
    if let Command::Robot(RobotCommand::Check { config, seconds, json }) = &cli.command {
        let plugins = tasks::plugins_dir(cli.plugins)?;
        return robot_check::run(config, *seconds, *json, &plugins, cache_dir().as_deref());
    }
    match cli.command {
        Command::Tasks { json, action: None } => {
            return tasks::list(&tasks::plugins_dir(cli.plugins)?, json, cache_dir().as_deref());
        }
        Command::Tasks { json, action: Some(TasksCommand::Install { path }) } => {
            return tasks::install(&path, &tasks::plugins_dir(cli.plugins)?, json);
        }
        Command::Card { task, state, plan, round, out, dpi } => {
            let request = tasks::CardRequest { task, state, plan, round, out, dpi };
            return tasks::cards(&tasks::plugins_dir(cli.plugins)?, request, cache_dir().as_deref());
        }
        _ => {}
    }
    let host;
    let mut backend = if cli.native {
        Backend::Native
    } else {
        let path = component_path(cli.component)?;
        host = PlannerHost::from_file(&path, cache_dir().as_deref(), Limits::default())?;
        Backend::Hosted(Box::new(host.instantiate()?))
    };
    match cli.command {
        Command::Sobol { input } => {
            let r: SobolRequest = read_request(&input)?;
            print(&match &mut backend {
                Backend::Native => native(mulligan_core::sobol::sobol(&r.space, r.seed, r.skip, r.count))?,
                Backend::Hosted(p) => p.sobol(&r.space, r.seed, r.skip, r.count)?,
            })
        }
        Command::Select { input } => {
            let r: SelectRequest = read_request(&input)?;
            print(&match &mut backend {
                Backend::Native => native(mulligan_core::select::select_initial_states(
                    &r.space,
                    &r.collected,
                    &r.evaluation,
                    &r.history,
                    &r.config,
                ))?,
                Backend::Hosted(p) => {
                    p.select_initial_states(&r.space, &r.collected, &r.evaluation, &r.history, &r.config)?
                }
            })
        }
        Command::Stats(test) => stats(test, &mut backend),
        // Handled above.
        Command::Episodes { .. }
        | Command::Show { .. }
        | Command::Tasks { .. }
        | Command::Card { .. }
        | Command::Console { .. }
        | Command::Robot(_)
        | Command::Study(_)
        | Command::Export(_)
        | Command::Import(_)
        | Command::Campaign(_) => Ok(()),
        Command::Targets(Targets::LambdaReturns { input }) => {
            let r: LambdaRequest = read_request(&input)?;
            print(&match &mut backend {
                Backend::Native => {
                    native(mulligan_core::targets::lambda_returns(&r.rewards, &r.discounts, &r.values, r.lambda))?
                }
                Backend::Hosted(p) => p.lambda_returns(&r.rewards, &r.discounts, &r.values, r.lambda)?,
            })
        }
    }
}

fn stats(test: Stats, backend: &mut Backend) -> Result<(), Failure> {
    use mulligan_core::stats as s;
    match test {
        Stats::Wilson { input } => {
            let r: WilsonRequest = read_request(&input)?;
            print(&match backend {
                Backend::Native => native(s::wilson(r.successes, r.trials, r.z))?,
                Backend::Hosted(p) => p.wilson(r.successes, r.trials, r.z)?,
            })
        }
        Stats::T { input } => {
            let r: MeanRequest = read_request(&input)?;
            print(&match backend {
                Backend::Native => native(s::student_t_mean(&r.samples, r.confidence))?,
                Backend::Hosted(p) => p.student_t_mean(&r.samples, r.confidence)?,
            })
        }
        Stats::Welch { input } => {
            let r: WelchRequest = read_request(&input)?;
            print(&match backend {
                Backend::Native => native(s::welch_difference(&r.a, &r.b, r.confidence))?,
                Backend::Hosted(p) => p.welch_difference(&r.a, &r.b, r.confidence)?,
            })
        }
        Stats::Mcnemar { input } => {
            let r: McnemarRequest = read_request(&input)?;
            let p = match backend {
                Backend::Native => native(s::mcnemar_exact(r.a_only, r.b_only))?,
                Backend::Hosted(h) => h.mcnemar_exact(r.a_only, r.b_only)?,
            };
            print(&PValue { p })
        }
        Stats::Fisher { input } => {
            let r: FisherRequest = read_request(&input)?;
            let p = match backend {
                Backend::Native => native(s::fisher_exact(r.a, r.b, r.c, r.d))?,
                Backend::Hosted(h) => h.fisher_exact(r.a, r.b, r.c, r.d)?,
            };
            print(&PValue { p })
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The command's words, e.g. `stats wilson` (global flags skipped, nothing after a flag).
    let command = std::env::args()
        .skip(1)
        .skip_while(|a| a.starts_with("--native") || a.starts_with('-'))
        .take_while(|a| !a.starts_with('-'))
        .take(2)
        .collect::<Vec<_>>()
        .join(" ");
    match logging::level_from_env() {
        Ok(level) => logging::install(level),
        Err(e) => {
            eprintln!("mulligan {command}: {e}");
            return ExitCode::from(2);
        }
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e @ Failure::Input(_)) => {
            eprintln!("mulligan {command}: {}", e.message());
            ExitCode::from(2)
        }
        Err(e @ Failure::Other(_)) => {
            eprintln!("mulligan {command}: {}", e.message());
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failures_keep_their_causes_and_print_them_in_one_line() {
        let io = std::fs::read("/nonexistent/campaign.toml");
        let f = io.or_input(|| "config: cannot read /nonexistent/campaign.toml").unwrap_err();
        let Failure::Input(e) = &f else { panic!("bad input: {f:?}") };
        assert_eq!(e.chain().count(), 2, "the context and the io error");
        assert!(e.root_cause().downcast_ref::<std::io::Error>().is_some());
        assert!(
            f.message().starts_with("config: cannot read /nonexistent/campaign.toml: No such file"),
            "{}",
            f.message()
        );
        let g = other(std::io::Error::other("disk full")).context("writing report/summary.json");
        assert_eq!(g.message(), "writing report/summary.json: disk full");
        assert!(matches!(
            Failure::from(HostError::Rejected {
                component: "square-narrow".into(),
                function: "place",
                error: mulligan_core::Error::InvalidInput { field: "state[0]".into(), reason: "out of range".into() },
            }),
            Failure::Input(_)
        ));
    }
}
