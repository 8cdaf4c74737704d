//! The video export: a store with two cameras (`support/cameras.rs`) exported with AV1 and
//! with H.264, its videos decoded again by FFmpeg and every video frame compared with the camera
//! frame the export must have chosen (the latest at or before the dataset frame's observation);
//! `info.json`, `meta/episodes` and `stats.json` entries of the cameras; and the refusals (an
//! episode without a camera the others have, no FFmpeg) that leave no dataset behind; the same
//! files checked in Python too (`tests/python/read_lerobot.py`: PyAV, Pillow, `mcap`). Needs
//! `ffmpeg` and the venv (`cargo xtask setup`; MULLIGAN_FFMPEG and MULLIGAN_PYTHON name others).

#[path = "support/cameras.rs"]
mod cameras;

use std::path::{Path, PathBuf};

use mulligan_lerobot::{Codec, ExportOptions, LeRobotError, Video};
use mulligan_store::store::Store;
use serde_json::Value;

fn ffmpeg() -> PathBuf {
    std::env::var_os("MULLIGAN_FFMPEG").map_or_else(|| PathBuf::from("ffmpeg"), PathBuf::from)
}

fn options(video: Option<Video>) -> ExportOptions {
    ExportOptions {
        fps: 20,
        task: "cameras: a synthetic campaign".into(),
        robot_type: "mujoco-sim".into(),
        stages: vec!["grasp".into(), "insert".into()],
        selection: Default::default(),
        video,
    }
}

/// Every frame of a video as RGB, decoded by FFmpeg.
fn decoded(path: &Path, (w, h): (u32, u32)) -> Vec<Vec<u8>> {
    let out = std::process::Command::new(ffmpeg())
        .args(["-hide_banner", "-loglevel", "error", "-i"])
        .arg(path)
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .output()
        .expect("run ffmpeg");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    out.stdout.chunks_exact((w * h * 3) as usize).map(<[u8]>::to_vec).collect()
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The venv's Python (`MULLIGAN_PYTHON`, else the project's `.venv`, which `cargo xtask setup`
/// makes).
fn python() -> PathBuf {
    let p = std::env::var_os("MULLIGAN_PYTHON").map_or_else(|| root().join(".venv/bin/python"), PathBuf::from);
    assert!(p.exists(), "no {} (run `cargo xtask setup`, or set MULLIGAN_PYTHON)", p.display());
    p
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

const EPISODES: u32 = 2;
const STEPS: u64 = 30;

#[test]
fn cameras_become_videos_with_the_frame_of_each_dataset_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let db = cameras::campaign(tmp.path(), EPISODES, STEPS, |_| (true, true));
    let store = Store::open_read_only(&db).unwrap();
    for codec in [Codec::Av1, Codec::H264] {
        let out = tmp.path().join(format!("dataset-{}", codec.as_str()));
        let written =
            mulligan_lerobot::export(&store, &options(Some(Video { codec, ffmpeg: ffmpeg() })), &out).unwrap();
        assert_eq!((written.cameras.clone(), written.cameras_left_out), (vec!["front".into(), "wrist".into()], 0));
        let info = json(&out.join("meta/info.json"));
        let stats = json(&out.join("meta/stats.json"));
        for (camera, index, period, size) in
            [("front", 0, cameras::FRONT_NS, cameras::FRONT), ("wrist", 1, cameras::WRIST_NS, cameras::WRIST)]
        {
            let key = format!("observation.images.{camera}");
            let f = &info["features"][&key];
            assert_eq!(f["dtype"], "video", "{f}");
            assert_eq!(f["shape"], serde_json::json!([size.1, size.0, 3]), "{f}");
            assert_eq!(
                (f["info"]["video.codec"].as_str(), f["info"]["video.fps"].as_u64()),
                (Some(codec.as_str()), Some(20))
            );
            let s = &stats[&key];
            assert_eq!(s["count"], serde_json::json!([u64::from(EPISODES) * STEPS]), "{s}");
            for c in 0..3 {
                let (lo, mean, hi) = (
                    s["min"][c][0][0].as_f64().unwrap(),
                    s["mean"][c][0][0].as_f64().unwrap(),
                    s["max"][c][0][0].as_f64().unwrap(),
                );
                assert!(0.0 <= lo && lo <= mean && mean <= hi && hi <= 1.0, "{key} channel {c}: {s}");
            }
            let frames = decoded(&out.join(format!("videos/{key}/chunk-000/file-000.mp4")), size);
            assert_eq!(frames.len() as u64, u64::from(EPISODES) * STEPS, "{key}");
            for e in 0..EPISODES {
                let late = u64::from(e) * 1_000_000;
                for k in 0..STEPS {
                    let t = k * cameras::CONTROL_NS;
                    // The latest camera frame at or before the observation; the first before any.
                    let n = if t < late { 0 } else { (t - late) / period };
                    let want = cameras::picture(index, n, size);
                    let got = &frames[(u64::from(e) * STEPS + k) as usize];
                    let mean: f64 =
                        got.iter().zip(&want).map(|(&a, &b)| f64::from(a.abs_diff(b))).sum::<f64>() / want.len() as f64;
                    // Lossy coding keeps a frame within a few levels; the neighbouring frames
                    // differ by several times more.
                    let other = cameras::picture(index, n + 1, size);
                    let off: f64 = got.iter().zip(&other).map(|(&a, &b)| f64::from(a.abs_diff(b))).sum::<f64>()
                        / want.len() as f64;
                    assert!(
                        mean < 6.0 && mean * 3.0 < off,
                        "{key} episode {e} frame {k}: {mean:.2} from its camera frame, {off:.2} from the next"
                    );
                }
            }
        }
        // The same files through PyAV, Pillow and the `mcap` reader (tests/python/read_lerobot.py).
        let check = std::process::Command::new(python())
            .arg(root().join("tests/python/read_lerobot.py"))
            .arg(&out)
            .arg(&db)
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&check.stdout);
        assert!(check.status.success(), "{said}{}", String::from_utf8_lossy(&check.stderr));
        assert!(said.contains(&format!("\"camera_frames\": {}", 2 * EPISODES as u64 * STEPS)), "{said}");
        // Each episode's place in the videos.
        let file = std::fs::File::open(out.join("meta/episodes/chunk-000/file-000.parquet")).unwrap();
        let batch = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
            .unwrap()
            .build()
            .unwrap()
            .next()
            .unwrap()
            .unwrap();
        let column = |name: &str| -> Vec<f64> {
            let c = batch.column_by_name(name).unwrap_or_else(|| panic!("meta/episodes has no {name}"));
            match c.as_any().downcast_ref::<arrow_array::Float64Array>() {
                Some(a) => a.values().to_vec(),
                None => c
                    .as_any()
                    .downcast_ref::<arrow_array::Int64Array>()
                    .unwrap()
                    .values()
                    .iter()
                    .map(|&v| v as f64)
                    .collect(),
            }
        };
        for camera in ["front", "wrist"] {
            let key = format!("videos/observation.images.{camera}");
            let seconds = STEPS as f64 / 20.0;
            let from: Vec<f64> = (0..EPISODES).map(|e| f64::from(e) * seconds).collect();
            assert_eq!(column(&format!("{key}/from_timestamp")), from);
            assert_eq!(column(&format!("{key}/to_timestamp")), from.iter().map(|f| f + seconds).collect::<Vec<_>>());
            assert_eq!(column(&format!("{key}/file_index")), vec![0.0; EPISODES as usize]);
        }
    }
    // Without video the camera frames are left out, and said so.
    let out = tmp.path().join("no-video");
    let written = mulligan_lerobot::export(&store, &options(None), &out).unwrap();
    assert_eq!((written.cameras.len(), written.cameras_left_out), (0, EPISODES as usize));
    assert!(!out.join("videos").exists());
    assert!(json(&out.join("meta/info.json"))["features"].get("observation.images.front").is_none());
}

#[test]
fn an_export_that_cannot_write_its_videos_leaves_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    // Episode 1 has no wrist camera.
    let db = cameras::campaign(tmp.path(), 2, 6, |i| (true, i == 0));
    let store = Store::open_read_only(&db).unwrap();
    let out = tmp.path().join("dataset");
    let video = |ffmpeg: PathBuf| Some(Video { codec: Codec::H264, ffmpeg });
    let e = mulligan_lerobot::export(&store, &options(video(ffmpeg())), &out).unwrap_err();
    assert!(
        matches!(&e, LeRobotError::Invalid { field, message } if field == "episode 2" && message.contains("\"wrist\"")),
        "{e}"
    );
    assert!(!out.exists() && !tmp.path().join("dataset.partial").exists());
    let e = mulligan_lerobot::export(&store, &options(video("/nonexistent/ffmpeg".into())), &out).unwrap_err();
    assert!(
        matches!(&e, LeRobotError::Invalid { field, message } if field == "--video" && message.contains("--video none")),
        "{e}"
    );
    assert!(!out.exists() && !tmp.path().join("dataset.partial").exists());
}
