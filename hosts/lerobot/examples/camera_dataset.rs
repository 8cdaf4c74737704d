//! Writes a campaign store with camera frames (`tests/support/cameras.rs`) into `DIR/campaign`
//! and exports it with AV1 video into `DIR/dataset`, for `cargo xtask test-interop` to load
//! with the real LeRobot; with `--export-only OUT`, exports the store already in `DIR/campaign`
//! into `OUT` and prints the seconds it took (`cargo xtask bench-interop`).
//!
//! Usage: `camera_dataset DIR [--episodes N] [--steps N] [--export-only OUT]` (`ffmpeg` on PATH
//! or MULLIGAN_FFMPEG).

#[path = "../tests/support/cameras.rs"]
mod cameras;

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: camera_dataset DIR [--episodes N] [--steps N] [--export-only OUT]";
    let dir = PathBuf::from(args.first().ok_or(usage)?);
    let option = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1));
    let number = |name: &str, default: u64| -> Result<u64, String> {
        option(name).map_or(Ok(default), |v| v.parse().map_err(|_| format!("{name}: {v:?} is not a number")))
    };
    let campaign = dir.join("campaign");
    let (out, create) = match option("--export-only") {
        Some(out) => (PathBuf::from(out), false),
        None => (dir.join("dataset"), true),
    };
    if create {
        std::fs::create_dir_all(&campaign)?;
        let episodes = u32::try_from(number("--episodes", 3)?)?;
        cameras::campaign(&campaign, episodes, number("--steps", 40)?, |_| (true, true));
    }
    let store = mulligan_store::store::Store::open_read_only(campaign.join("campaign.sqlite"))?;
    let ffmpeg = std::env::var_os("MULLIGAN_FFMPEG").map_or_else(|| PathBuf::from("ffmpeg"), PathBuf::from);
    let options = mulligan_lerobot::ExportOptions {
        fps: 20,
        task: "cameras: a synthetic campaign".into(),
        robot_type: "mujoco-sim".into(),
        stages: vec!["grasp".into(), "insert".into()],
        selection: Default::default(),
        video: Some(mulligan_lerobot::Video { codec: mulligan_lerobot::Codec::Av1, ffmpeg }),
    };
    let t = std::time::Instant::now();
    let written = mulligan_lerobot::export(&store, &options, &out)?;
    let seconds = t.elapsed().as_secs_f64();
    println!(
        "{{\"episodes\": {}, \"frames\": {}, \"cameras\": {:?}, \"seconds\": {seconds}}}",
        written.episodes, written.frames, written.cameras
    );
    Ok(())
}
