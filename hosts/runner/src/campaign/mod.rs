//! `mulligan campaign new|run|status|report|verify|compare|sweep|diagnose`: Alg. 1 on a campaign folder
//! (`campaign.toml`, `campaign.sqlite`, `episodes/*.mcap`, `models/*.onnx`, `report/`), in
//! simulation or on the Franka over ROS 2 ([`robot`]), one report over several seeds'
//! campaigns ([`seeds`]), many seeds run as one sweep ([`sweep`]), and whether a round's model
//! fails in clusters of the reset space ([`diagnose`]).

pub use mulligan_campaign::config;
pub mod diagnose;
pub mod episode;
pub mod external;
pub mod import;
pub mod models;
pub mod plan;
pub mod plots;
pub mod progress;
pub mod report;
pub mod robot;
pub mod run;
pub mod seeds;
pub mod sweep;
pub mod time;
pub mod train;
pub mod verify;
pub mod vision;

use std::path::{Path, PathBuf};

use mulligan_host::{Limits, PlannerHost};

use crate::Failure;
use crate::{Context, other};
use config::Config;

/// The pseudo-arm that owns round 0's demonstrations (every arm's data includes them).
pub const BASE_ARM: &str = "base";

/// What `mulligan campaign` was asked to do.
pub enum Action {
    /// Create the campaign folder from a configuration.
    New,
    /// Create it if needed, then run or resume it (with the operator console, if asked for).
    Run(progress::Mode, Option<ConsoleOptions>),
    /// Print where it stands.
    Status,
    /// Write the report folder.
    Report(Option<PathBuf>),
    /// Recompute every stored plan and compare.
    Verify,
}

/// The operator console of a run.
pub struct ConsoleOptions {
    /// Where it listens.
    pub server: crate::console::server::Options,
    /// How long an outcome label can be undone.
    pub undo: std::time::Duration,
}

impl Default for ConsoleOptions {
    /// `--console`'s defaults: 127.0.0.1:7878, no token, 3 s to undo a label.
    fn default() -> Self {
        ConsoleOptions {
            server: crate::console::server::Options {
                bind: std::net::SocketAddr::from(([127, 0, 0, 1], 7878)),
                token: None,
            },
            undo: std::time::Duration::from_secs(3),
        }
    }
}

/// The configuration at `path` (default: the embedded one) and the text to store with the
/// campaign; `seed` replaces its seed (the stored text is then the configuration re-written).
pub(crate) fn read_config(path: Option<&Path>, seed: Option<u64>) -> Result<(Config, String), Failure> {
    let text = match path {
        None => config::DEFAULT.to_owned(),
        Some(p) => std::fs::read_to_string(p).or_input(|| format!("cannot read {}", p.display()))?,
    };
    let mut config = Config::parse(&text).or_input(|| "config")?;
    let Some(seed) = seed else { return Ok((config, text)) };
    config.seed = seed;
    let from = path.map_or_else(|| "the embedded defaults".to_owned(), |p| p.display().to_string());
    let body = toml::to_string(&config).or_other(|| "config")?;
    Ok((config, format!("# {from} with --seed {seed}\n{body}")))
}

/// Runs `action` on the campaign in `dir`.
pub fn command(
    action: Action,
    dir: &Path,
    config: Option<&Path>,
    seed: Option<u64>,
    plugins: &Path,
    planner: &Path,
    cache: Option<&Path>,
) -> Result<(), Failure> {
    // Episode files are stored by absolute path: a relative `--dir` would be resolved twice
    // (against the working directory when written, against the store's folder when read).
    let dir = &std::path::absolute(dir).or_input(|| format!("dir: cannot resolve {}", dir.display()))?;
    let exists = run::database(dir).exists();
    match action {
        Action::New => {
            let (config, text) = read_config(config, seed)?;
            crate::tasks::load(plugins, &config.task, cache)?;
            run::create(dir, &config, &text)?;
            eprintln!(
                "created campaign {:?} in {} (run it with `mulligan campaign run --dir {}`)",
                config.name,
                dir.display(),
                dir.display()
            );
            Ok(())
        }
        Action::Run(mode, console) => {
            if !exists {
                let (config, text) = read_config(config, seed)?;
                crate::tasks::load(plugins, &config.task, cache)?;
                run::create(dir, &config, &text)?;
            } else if config.is_some() || seed.is_some() {
                return Err(Failure::input(format!(
                    "config: {} already holds a campaign; its stored configuration is used (drop --config and --seed)",
                    dir.display()
                )));
            }
            let stored = stored_config(dir)?;
            // What the plugins report (safety stops, rejected messages) is on file afterwards.
            crate::logging::to_file(&dir.join("campaign.log")).map_err(Failure::other)?;
            log::info!("running campaign {:?} in {} on {}", stored.name, dir.display(), stored.robot);
            let task = crate::tasks::load(plugins, &stored.task, cache)?;
            let planner_host = PlannerHost::from_file(planner, cache, Limits::default()).map_err(other)?;
            let runtime = mulligan_learn::Runtime::from_env().or_other(|| "ONNX Runtime")?;
            let mut campaign = run::Campaign::open(dir, &task, planner_host.instantiate().map_err(other)?)?;
            let mut progress = progress::Progress::new(mode);
            // The console lives as long as the run; dropping the server stops it. An external
            // robot's episode API is served by it, so it runs then even without `--console`.
            let external = campaign.external();
            let console = match (console, &external) {
                (None, Some(_)) => Some(ConsoleOptions::default()),
                (c, _) => c,
            };
            let _server = match console {
                Some(options) => {
                    let c = live_console(&stored, task.info(), options.undo)?;
                    let server = crate::console::server::serve(c.clone(), external.clone(), &options.server)
                        .or_input(|| "--console")?;
                    announce(&server, mode, external.is_some());
                    campaign.console = Some(c);
                    Some(server)
                }
                None => None,
            };
            let result = campaign.run(&runtime, &mut progress);
            if let Some(x) = &external {
                x.complete();
            }
            if let (Err(e), Some(c)) = (&result, &campaign.console) {
                c.message(&format!("the campaign stopped: {}", e.message()));
            }
            if let (Some(c), progress::Mode::Json) = (&campaign.console, mode) {
                eprintln!("{}", serde_json::json!({ "event": "console-timings", "timings": c.timings() }));
            }
            result?;
            drop(campaign);
            let out = dir.join("report");
            let started = std::time::Instant::now();
            report::write(dir, &out, plugins, cache)?;
            // Counted in the ledger (and so in the next report and `campaign status`).
            let seconds = started.elapsed().as_secs_f64();
            mulligan_store::store::Store::open(run::database(dir))
                .and_then(|mut s| {
                    s.add_time_spent(&mulligan_store::store::TimeSpent {
                        round: None,
                        arm: None,
                        activity: mulligan_store::store::Activity::Reports,
                        what: "report".into(),
                        seconds,
                    })
                })
                .map_err(other)?;
            eprintln!("campaign complete; the report is {}", out.join("index.html").display());
            Ok(())
        }
        Action::Status => {
            need(exists, dir)?;
            crate::print_text(&report::status(dir)?)
        }
        Action::Report(out) => {
            need(exists, dir)?;
            let out = out.unwrap_or_else(|| dir.join("report"));
            report::write(dir, &out, plugins, cache)?;
            eprintln!("wrote {}", out.join("index.html").display());
            Ok(())
        }
        Action::Verify => {
            need(exists, dir)?;
            let planner_host = PlannerHost::from_file(planner, cache, Limits::default()).map_err(other)?;
            let text = verify::verify(dir, &planner_host)?;
            crate::print_text(&text)
        }
    }
}

/// `mulligan import lerobot`: a dataset's episodes as the round-0 demonstrations of the
/// campaign in `dir`.
pub fn import_lerobot(
    dir: &Path,
    dataset: &Path,
    map: Option<&Path>,
    plugins: &Path,
    planner: &Path,
    cache: Option<&Path>,
) -> Result<(), Failure> {
    let dir = &std::path::absolute(dir).or_input(|| format!("dir: cannot resolve {}", dir.display()))?;
    need(run::database(dir).exists(), dir)?;
    let stored = stored_config(dir)?;
    let task = crate::tasks::load(plugins, &stored.task, cache)?;
    let planner_host = PlannerHost::from_file(planner, cache, Limits::default()).map_err(other)?;
    let mut campaign = run::Campaign::open(dir, &task, planner_host.instantiate().map_err(other)?)?;
    let picks = campaign.import_lerobot(dataset, map)?;
    eprintln!(
        "imported {} episode(s) of {} as the round-0 demonstrations of picks {:?} (`mulligan campaign run --dir {}` goes on from there)",
        picks.len(),
        dataset.display(),
        picks,
        dir.display()
    );
    Ok(())
}

/// The console of a run of `config`: the operator's UI over ROS 2 on the Franka, a dashboard
/// of the simulated operator in the simulator.
fn live_console(
    config: &Config,
    info: &mulligan_core::task::TaskInfo,
    undo: std::time::Duration,
) -> Result<crate::console::Console, Failure> {
    use crate::console::Console;
    if config.robot == config::Robot::FrankaRos2 {
        let franka = config.ros2.clone().unwrap_or_default().franka(&[]).or_input(|| "config")?;
        let ui = mulligan_franka_ros2::operator_ui::OperatorUi::new(&franka.dds, &franka.topics, &franka.qos)
            .or_other(|| "the console's ROS 2 node")?;
        Ok(Console::franka(&config.name, info, config.rounds, ui, undo))
    } else {
        Ok(Console::simulator(&config.name, info, config.rounds))
    }
}

/// Prints where the console is (a JSON line for `--progress json`), and the episode API when the
/// robot is external.
fn announce(server: &crate::console::server::Server, mode: progress::Mode, external: bool) {
    let url = server.url();
    let api = format!("http://{}/v1/", server.addr);
    if mode == progress::Mode::Json {
        let mut line = serde_json::json!({ "event": "console", "url": url, "addr": server.addr.to_string() });
        if external {
            line["api"] = serde_json::json!(api);
        }
        eprintln!("{line}");
    } else {
        eprintln!("operator console: {url}");
        if external {
            eprintln!("episode API for the lab's code: {api} (GET {api}episodes/next)");
        }
        if server.token.is_some() {
            eprintln!("  (the token in that URL is needed by every browser that opens it)");
        }
    }
}

/// `mulligan console --dir`: the console of a campaign that does not run in this process,
/// read-only, refreshed from its store every second, for `seconds` (default: until killed).
pub fn serve_console(
    dir: &Path,
    plugins: &Path,
    cache: Option<&Path>,
    options: crate::console::server::Options,
    seconds: Option<f64>,
) -> Result<(), Failure> {
    need(run::database(dir).exists(), dir)?;
    let stored = stored_config(dir)?;
    let task = crate::tasks::load(plugins, &stored.task, cache)?;
    let console = crate::console::Console::read_only(&stored.name, task.info(), stored.rounds);
    let server = crate::console::server::serve(console.clone(), None, &options).or_input(|| "--bind")?;
    announce(&server, progress::Mode::Bar, false);
    eprintln!(
        "  (read-only: what the store holds, refreshed every second; `campaign run --console` serves the live one)"
    );
    let until = seconds.map(|s| std::time::Instant::now() + std::time::Duration::from_secs_f64(s.max(0.0)));
    loop {
        let store = mulligan_store::store::Store::open_read_only(run::database(dir)).map_err(other)?;
        let (round, phase, done, total, recent) = crate::console::from_store(&store, &stored)?;
        console.store_view(round, &phase, done, total, recent);
        drop(store);
        if until.is_some_and(|u| std::time::Instant::now() >= u) {
            return Ok(());
        }
        std::thread::sleep(std::time::Duration::from_secs(1));
    }
}

fn need(exists: bool, dir: &Path) -> Result<(), Failure> {
    if exists {
        Ok(())
    } else {
        Err(Failure::input(format!("dir: no campaign in {} (create one with `mulligan campaign new`)", dir.display())))
    }
}

/// The configuration stored with the campaign in `dir`.
pub fn stored_config(dir: &Path) -> Result<Config, Failure> {
    let store = mulligan_store::store::Store::open_read_only(run::database(dir)).map_err(other)?;
    let campaign = store.campaign().map_err(other)?.ok_or_else(|| Failure::other("the store holds no campaign"))?;
    serde_json::from_value(campaign.config).or_other(|| "the stored configuration")
}
