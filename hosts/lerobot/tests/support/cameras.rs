//! A campaign store of recorded episodes with camera frames, written through the episode
//! recorder as the runner records them, for the video export's tests and for `cargo xtask
//! test-interop` (`examples/camera_dataset.rs`): two cameras, `front` raw `rgb8` and `wrist`
//! compressed PNG, each at its own rate and out of step with the 20 Hz control loop, and
//! smooth pictures that change with the camera's frame number (so a frame taken from the wrong
//! time is seen).

use std::path::Path;

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_payload::cdr::{CompressedImage, Header, Image, Time};
use mulligan_store::recorder::{Camera, Outcome, Record, Recorder, RecorderOptions};
use mulligan_store::store::{NewEpisode, Store};
use serde_json::json;

/// The control period (ns) and the cameras' frame periods (ns).
pub const CONTROL_NS: u64 = 50_000_000;
pub const FRONT_NS: u64 = 33_000_000;
pub const WRIST_NS: u64 = 70_000_000;
/// Frame sizes (SVT-AV1 takes 64×64 and up).
pub const FRONT: (u32, u32) = (96, 64);
pub const WRIST: (u32, u32) = (64, 64);

/// Camera `camera`'s `n`-th picture: smooth waves whose phases move with `n`.
pub fn picture(camera: u32, n: u64, (w, h): (u32, u32)) -> Vec<u8> {
    let (c, n) = (f64::from(camera), n as f64);
    let mut data = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            let (x, y) = (f64::from(x), f64::from(y));
            data.extend([
                (128.0 + 90.0 * (0.09 * x + 0.8 * n + c).sin()) as u8,
                (128.0 + 90.0 * (0.11 * y - 0.6 * n + 2.0 * c).sin()) as u8,
                (128.0 + 60.0 * (0.05 * (x + y) + 0.5 * n).cos()) as u8,
            ]);
        }
    }
    data
}

fn png(rgb: &[u8], (w, h): (u32, u32)) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().expect("png header");
    writer.write_image_data(rgb).expect("png data");
    drop(writer);
    out
}

/// Records `episodes` episodes of `steps` control steps each (episode `i` starts its cameras
/// `i` ms late) into a new store in `dir`; returns the store's path. `cameras(i)` says which
/// cameras episode `i` records (`front`, `wrist`).
pub fn campaign(dir: &Path, episodes: u32, steps: u64, cameras: impl Fn(u32) -> (bool, bool)) -> std::path::PathBuf {
    let db = dir.join("campaign.sqlite");
    let mut store = Store::open(&db).expect("open the store");
    store.init_campaign("cameras", "square-broad", &json!({})).expect("campaign");
    let arm = store.add_arm("base", "base-demos", &json!({})).expect("arm");
    let round = store.add_round(0, "base demonstrations").expect("round");
    std::fs::create_dir_all(dir.join("episodes")).expect("episodes folder");
    for i in 0..episodes {
        let (front, wrist) = cameras(i);
        let mut list = Vec::new();
        if front {
            list.push(Camera { name: "front".into(), compressed: false });
        }
        if wrist {
            list.push(Camera { name: "wrist".into(), compressed: true });
        }
        let new = NewEpisode {
            round,
            arm,
            purpose: EpisodePurpose::Collection,
            pick: None,
            block: None,
            initial_state: json!([0.1 * f64::from(i), 0.0]),
            mcap_path: dir.join(format!("episodes/{i:05}.mcap")).to_string_lossy().into_owned(),
        };
        let options = RecorderOptions { cameras: list.clone(), ..RecorderOptions::default() };
        let mut rec = Recorder::start(&mut store, &new, "square-broad", "0", &options).expect("recorder");
        let end = steps * CONTROL_NS;
        let late = u64::from(i) * 1_000_000;
        let mut events: Vec<(u64, Record)> = Vec::new();
        for step in 0..steps {
            let t = step * CONTROL_NS;
            let values = vec![step as f64 * 0.01, f64::from(i)];
            events.push((t, Record::Observation { step, values }));
            let source = if step % 3 == 0 { FrameSource::Human } else { FrameSource::Policy };
            events.push((t + 1, Record::Action { step, source, values: vec![0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] }));
        }
        for (index, camera) in list.iter().enumerate() {
            let (period, size) = if camera.name == "front" { (FRONT_NS, FRONT) } else { (WRIST_NS, WRIST) };
            let mut n = 0;
            while late + n * period < end {
                let t = late + n * period;
                let header = Header { stamp: Time::from_nanos(t), frame_id: camera.name.clone() };
                let rgb = picture(if camera.name == "front" { 0 } else { 1 }, n, size);
                let record = if camera.compressed {
                    Record::CompressedImage {
                        camera: index,
                        image: CompressedImage { header, format: "png".into(), data: png(&rgb, size) },
                    }
                } else {
                    Record::Image {
                        camera: index,
                        image: Image {
                            header,
                            height: size.1,
                            width: size.0,
                            encoding: "rgb8".into(),
                            is_bigendian: false,
                            step: size.0 * 3,
                            data: rgb,
                        },
                    }
                };
                events.push((t, record));
                n += 1;
            }
        }
        events.sort_by_key(|(t, _)| *t);
        for (t, r) in events {
            rec.record(t, r).expect("record");
        }
        let outcome = Outcome { success: i % 2 == 0, failed_stage: None, score: None, duration_s: end as f64 * 1e-9 };
        rec.finish(&mut store, &outcome).expect("finish");
    }
    db
}
