//! `mulligan robot check --config F`: is the campaign's robot ready? For `franka-ros2` it joins
//! the DDS domain as the campaign would (the task's tracked objects, the `[ros2]` table's
//! topics, QoS and frames) and prints the plugin's readiness table
//! ([`mulligan_franka_ros2::check`]); `mujoco-sim` runs in this process and is always ready.
//! Exit status: 0 ready, 1 not ready, 2 a bad configuration.

use std::path::Path;
use std::time::Duration;

use crate::Failure;
use crate::campaign::config::{Config, EXTERNAL, MUJOCO_SIM, Robot};
use crate::{Context, other};

/// Runs the check and prints its table (or JSON).
pub fn run(config: &Path, seconds: f64, json: bool, plugins: &Path, cache: Option<&Path>) -> Result<(), Failure> {
    if !(seconds.is_finite() && (0.5..=3600.0).contains(&seconds)) {
        return Err(Failure::input(format!("--seconds: must be in [0.5, 3600], got {seconds}")));
    }
    let text = std::fs::read_to_string(config).or_input(|| format!("--config {}", config.display()))?;
    let config = Config::parse(&text).or_input(|| "config")?;
    match config.robot {
        Robot::MujocoSim | Robot::External => {
            let (name, what) = match config.robot {
                Robot::External => (EXTERNAL, "the lab's code runs the episodes through the runner's /v1/ API"),
                _ => (MUJOCO_SIM, "simulated in this process"),
            };
            if json {
                println!("{}", serde_json::json!({"robot": name, "ready": true, "topics": []}));
            } else {
                println!("robot {name}: {what}, nothing to connect\n\nready");
            }
            Ok(())
        }
        Robot::FrankaRos2 => {
            // The objects the campaign would track: those of the task's placements.
            let host = crate::tasks::load(plugins, &config.task, cache)?;
            let mut task = host.instantiate().map_err(other)?;
            let middle: Vec<f64> = host.info().space.dimensions().iter().map(|d| 0.5 * (d.low + d.high)).collect();
            let placement = task.place(&middle).or_other(|| format!("task {}", config.task))?;
            let objects: Vec<String> = placement.objects.iter().map(|o| o.name.clone()).collect();
            let franka = config.ros2.clone().unwrap_or_default().franka(&objects).or_input(|| "config")?;
            if !json {
                eprintln!(
                    "listening {seconds:.0} s on DDS domain {} for the {} topics of {:?}…",
                    franka.dds.domain_id,
                    franka.endpoints().len(),
                    config.name
                );
            }
            let report = mulligan_franka_ros2::check::check(&franka, Duration::from_secs_f64(seconds))
                .or_other(|| "the Franka over ROS 2")?;
            if json {
                let text = serde_json::to_string_pretty(&report).map_err(other)?;
                println!("{text}");
            } else {
                print!("{}", report.table());
            }
            if report.ready {
                Ok(())
            } else {
                let failed = report.topics.iter().filter(|t| t.status == mulligan_franka_ros2::check::Status::Fail);
                let keys: Vec<&str> = failed.map(|t| t.key.as_str()).collect();
                Err(Failure::other(format!("not ready: {}", keys.join(", "))))
            }
        }
    }
}
