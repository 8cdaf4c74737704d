//! `mulligan export lerobot`: a campaign's finished episodes as a LeRobotDataset v3.0
//! ([`mulligan_lerobot`]), with the task's instruction and stages from its plugin and the frame
//! rate from the campaign's robot.

use std::path::{Path, PathBuf};

use mulligan_core::episode::EpisodePurpose;
use mulligan_lerobot::{Codec, ExportOptions, Selection, Video};

use crate::campaign::config::Robot;
use crate::{Context, Failure, other};

/// What `mulligan export lerobot` was asked.
pub struct Request {
    pub dir: PathBuf,
    pub out: PathBuf,
    pub arm: Option<String>,
    pub rounds: Option<String>,
    pub purpose: Option<String>,
    /// Store episode ids, comma-separated.
    pub episodes: Option<String>,
    pub fps: Option<u32>,
    /// `av1`, `h264` or `none`.
    pub video: String,
}

/// `R` or `A-B` (inclusive).
fn rounds(text: &str) -> Result<(u32, u32), Failure> {
    let bad = || Failure::input(format!("--rounds: {text:?} is not R or A-B (round numbers, A <= B)"));
    let (a, b) = text.split_once('-').unwrap_or((text, text));
    let (a, b): (u32, u32) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
    if a > b {
        return Err(bad());
    }
    Ok((a, b))
}

/// `--episodes`: comma-separated episode ids.
fn episode_ids(text: &str) -> Result<Vec<i64>, Failure> {
    text.split(',')
        .map(|id| {
            id.trim().parse::<i64>().ok().filter(|&id| id > 0).ok_or_else(|| {
                Failure::input(format!("--episodes: {id:?} is not an episode id (comma-separated ids, e.g. 3,4,9)"))
            })
        })
        .collect()
}

/// `--video`: the codec and FFmpeg (`MULLIGAN_FFMPEG`, else `ffmpeg` on PATH), or none.
fn video(text: &str) -> Result<Option<Video>, Failure> {
    if text == "none" {
        return Ok(None);
    }
    let codec =
        Codec::parse(text).ok_or_else(|| Failure::input(format!("--video: {text:?} is not av1, h264 or none")))?;
    let ffmpeg = std::env::var_os("MULLIGAN_FFMPEG").map_or_else(|| PathBuf::from("ffmpeg"), PathBuf::from);
    Ok(Some(Video { codec, ffmpeg }))
}

/// Writes the dataset and says what it holds.
pub fn lerobot(r: &Request, plugins: &Path, cache: Option<&Path>) -> Result<(), Failure> {
    let db = crate::campaign::run::database(&r.dir);
    if !db.exists() {
        return Err(Failure::input(format!("--dir: no campaign in {}", r.dir.display())));
    }
    let config = crate::campaign::stored_config(&r.dir)?;
    let task = crate::tasks::load(plugins, &config.task, cache)?;
    let info = task.info();
    let purpose = r.purpose.as_deref().map(EpisodePurpose::parse).transpose().or_input(|| "--purpose")?;
    let fps = match (r.fps, config.robot) {
        (Some(f), _) => f,
        (None, Robot::FrankaRos2) => {
            let ms = config.ros2.as_ref().and_then(|t| t.control_period_ms).unwrap_or(50).max(1);
            (1000 / ms).max(1) as u32
        }
        // The simulator's 20 Hz control rate (25 physics steps of 2 ms); external robots say theirs.
        (None, _) => {
            (1.0 / (mulligan_mujoco_sim::scene::TIMESTEP * mulligan_mujoco_sim::scene::SUBSTEPS as f64)).round() as u32
        }
    };
    let options = ExportOptions {
        fps,
        task: format!("{}: {}", info.name, info.description),
        robot_type: config.robot.as_str().to_owned(),
        stages: info.stages.iter().map(|s| s.name.clone()).collect(),
        selection: Selection {
            arm: r.arm.clone(),
            rounds: r.rounds.as_deref().map(rounds).transpose()?,
            purpose,
            episodes: r.episodes.as_deref().map(episode_ids).transpose()?,
        },
        video: video(&r.video)?,
    };
    let store = mulligan_store::store::Store::open_read_only(&db).map_err(other)?;
    let written = mulligan_lerobot::export(&store, &options, &r.out).map_err(|e| match e {
        mulligan_lerobot::LeRobotError::Invalid { .. } => crate::input(e),
        e => other(e),
    })?;
    eprintln!(
        "wrote {} episodes, {} frames at {fps} fps into {} ({} data file(s))",
        written.episodes,
        written.frames,
        r.out.display(),
        written.files
    );
    if written.frameless > 0 {
        eprintln!("  left out {} episode(s) reported without frames", written.frameless);
    }
    if !written.cameras.is_empty() {
        eprintln!("  cameras as {} video: {}", r.video, written.cameras.join(", "));
    }
    if written.cameras_left_out > 0 {
        eprintln!("  the camera frames of {} episode(s) are left out (--video none)", written.cameras_left_out);
    }
    Ok(())
}
