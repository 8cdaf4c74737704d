//! `mulligan-sim-franka`: the simulated Franka node (MuJoCo scene + simulated operator behind
//! the plugin's ROS 2 topics) as its own process.
//!
//! usage: mulligan-sim-franka (--domain N [--loopback] | --ros2 FILE [--domain N]) [--seed S]
//!        [--horizon STEPS] [--objects nut,peg] [--seconds T] [--no-labels]
//!        [--schematic-camera NAME] [--camera NAME:WxH]... [--command-timeout SECONDS]
//!
//! `--ros2 FILE` takes the domain, network, topic names, QoS, base frame and teleoperation
//! scales from a `[ros2]` table (a campaign's TOML, or a file holding just the table's keys), so
//! the node is the one a campaign with that table drives; `--domain` then overrides its domain.
//! `--objects` names the placement's objects whose poses it publishes (on `/mocap/NAME/pose`, or
//! the table's `[ros2.objects]` topics);
//! `--seconds` ends it after T seconds (default: run until killed); `--no-labels` leaves the
//! reset confirmations and the outcomes to an operator UI (the console); `--schematic-camera
//! NAME` publishes a schematic top view on `/camera/NAME/image_raw` (rgb8, 96 × 96); `--camera
//! NAME:WxH` renders the scene's camera NAME (`agentview` or `eye_in_hand`) at W × H pixels and
//! publishes it at the reset and after every step (rgb8, on the table's `[[ros2.cameras]]`
//! topic of that name, else `/camera/NAME/image_raw`; repeat for more cameras);
//! `--command-timeout` is the longest gap between an episode's targets before the arm stops
//! until the next reset (default 2 s; 0: none). Warnings go to standard error.

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use mulligan_franka_ros2::DdsConfig;
use mulligan_franka_ros2::settings::Ros2Settings;
use mulligan_franka_ros2::sim_node::{SimNodeConfig, run};
use mulligan_mujoco_sim::camera::CameraSpec;
use serde::Deserialize;

/// The `[ros2]` table of `path`: its `ros2` table when it has one (a campaign's TOML), else the
/// whole file.
fn ros2_table(path: &str) -> Result<Ros2Settings, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("--ros2 {path}: {e}"))?;
    let value: toml::Table = toml::from_str(&text).map_err(|e| format!("--ros2 {path}: {}", e.message()))?;
    let table = match value.get("ros2") {
        Some(toml::Value::Table(t)) => t.clone(),
        Some(_) => return Err(format!("--ros2 {path}: `ros2` is not a table")),
        None => value,
    };
    Ros2Settings::deserialize(table).map_err(|e| format!("--ros2 {path}: ros2: {}", e.message()))
}

/// `NAME:WxH` (a camera of the scene and its frame size), checked.
fn camera_spec(text: &str) -> Result<CameraSpec, String> {
    let bad = || format!("--camera {text:?}: not NAME:WIDTHxHEIGHT (e.g. agentview:84x84)");
    let (name, size) = text.split_once(':').ok_or_else(bad)?;
    let (w, h) = size.split_once('x').ok_or_else(bad)?;
    let spec = CameraSpec {
        name: name.to_owned(),
        width: w.parse().map_err(|_| bad())?,
        height: h.parse().map_err(|_| bad())?,
    };
    spec.check().map_err(|e| format!("--camera {text:?}: {e}"))?;
    Ok(spec)
}

fn parse() -> Result<(SimNodeConfig, Option<f64>), String> {
    let mut args = std::env::args().skip(1);
    let (mut domain, mut loopback, mut seed, mut horizon, mut objects, mut seconds, mut labels) =
        (None, false, 0u64, None, Vec::new(), None, true);
    let (mut camera, mut table, mut timeout) = (None, None, Some(mulligan_franka_ros2::sim_node::COMMAND_TIMEOUT));
    let mut cameras = Vec::new();
    while let Some(a) = args.next() {
        let mut value = |name: &str| args.next().ok_or_else(|| format!("{name} needs a value"));
        match a.as_str() {
            "--domain" => domain = Some(value("--domain")?.parse::<u16>().map_err(|e| format!("--domain: {e}"))?),
            "--loopback" => loopback = true,
            "--ros2" => table = Some(ros2_table(&value("--ros2")?)?),
            "--no-labels" => labels = false,
            "--schematic-camera" => camera = Some(value("--schematic-camera")?),
            "--camera" => cameras.push(camera_spec(&value("--camera")?)?),
            "--seed" => seed = value("--seed")?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--horizon" => horizon = Some(value("--horizon")?.parse().map_err(|e| format!("--horizon: {e}"))?),
            "--objects" => objects = value("--objects")?.split(',').map(str::to_owned).collect(),
            "--command-timeout" => {
                let v: f64 = value("--command-timeout")?.parse().map_err(|e| format!("--command-timeout: {e}"))?;
                timeout = match v {
                    0.0 => None,
                    v if v.is_finite() && v > 0.0 => Some(Duration::from_secs_f64(v)),
                    _ => return Err(format!("--command-timeout: {v} is not a number of seconds (0: none)")),
                };
            }
            "--seconds" => seconds = Some(value("--seconds")?.parse().map_err(|e| format!("--seconds: {e}"))?),
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    let mut c = match table {
        Some(table) => {
            let plugin = table.franka(&objects).map_err(|e| format!("--ros2: {e}"))?;
            let mut c = SimNodeConfig::matching(&plugin);
            if let Some(d) = domain {
                c.dds.domain_id = d;
            }
            c
        }
        None => {
            let domain = domain.ok_or("--domain (or --ros2) is required")?;
            let dds = if loopback { DdsConfig::loopback(domain) } else { DdsConfig::new(domain) };
            let mut c = SimNodeConfig::new(dds);
            let table = Ros2Settings::default().franka(&objects).map_err(|e| format!("--objects: {e}"))?;
            c.topics.objects = table.topics.objects;
            c
        }
    };
    c.sim.seed = seed;
    c.labels = labels;
    c.schematic_camera = camera;
    c.cameras = cameras;
    c.command_timeout = timeout;
    if let Some(h) = horizon {
        c.sim.horizon = h;
    }
    Ok((c, seconds))
}

/// Warnings and errors on standard error, one line each.
struct Stderr;

impl log::Log for Stderr {
    fn enabled(&self, metadata: &log::Metadata) -> bool {
        metadata.level() <= log::Level::Warn && metadata.target().starts_with("mulligan")
    }

    fn log(&self, record: &log::Record) {
        if self.enabled(record.metadata()) {
            eprintln!("mulligan-sim-franka: {}: {}", record.level(), record.args());
        }
    }

    fn flush(&self) {}
}

fn main() -> ExitCode {
    if log::set_logger(&Stderr).is_ok() {
        log::set_max_level(log::LevelFilter::Warn);
    }
    let (config, seconds) = match parse() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("mulligan-sim-franka: {e}");
            return ExitCode::from(2);
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    if let Some(s) = seconds {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_secs_f64(s));
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
        });
    }
    println!("{{\"topic\": \"ready\"}}");
    match run(&config, &stop) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mulligan-sim-franka: {e}");
            ExitCode::FAILURE
        }
    }
}
