//! The simulator's cameras: `agentview` and `eye_in_hand` rendered headless (EGL, Mesa's
//! software OpenGL here) at the reset and after every step, at their sizes, showing the scene
//! (not a blank frame), the wrist view following the hand, the same bytes for the same seed and
//! actions in two robots, and bad cameras refused naming them. The frames are also written as
//! PNG into `CARGO_TARGET_TMPDIR/sim-cameras/` to look at.

mod common;

use common::states;
use mulligan_mujoco_sim::camera::CameraSpec;
use mulligan_mujoco_sim::{SimConfig, SimRobot};
use mulligan_robot::{EpisodePurpose, Robot};
use mulligan_task_square::SquareBroad;

fn specs() -> Vec<CameraSpec> {
    vec![
        CameraSpec { name: "agentview".into(), width: 84, height: 84 },
        CameraSpec { name: "eye_in_hand".into(), width: 64, height: 48 },
    ]
}

/// Per channel, the spread of a frame's values (0 for a blank one).
fn spread(rgb: &[u8]) -> f64 {
    let n = rgb.len() as f64;
    let mean = rgb.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    (rgb.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n).sqrt()
}

fn save(name: &str, rgb: &[u8], (w, h): (u32, u32)) {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("sim-cameras");
    std::fs::create_dir_all(&dir).unwrap();
    let file = std::fs::File::create(dir.join(format!("{name}.png"))).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header().unwrap().write_image_data(rgb).unwrap();
}

/// Frames of `steps` demonstration steps from the first Sobol state, by camera.
fn episode(steps: usize) -> Vec<Vec<Vec<u8>>> {
    let (_, placement) = states(&SquareBroad, 3, 1).remove(0);
    let mut robot = SimRobot::new(SimConfig { seed: 4, ..SimConfig::default() }).with_cameras(specs()).unwrap();
    robot.reset(&placement, EpisodePurpose::Demo).unwrap();
    let mut frames = vec![Vec::new(), Vec::new()];
    for f in robot.take_frames() {
        assert_eq!(f.time, 0.0);
        frames[f.camera].push(f.rgb);
    }
    for _ in 0..steps {
        robot.step(None).unwrap();
        for f in robot.take_frames() {
            frames[f.camera].push(f.rgb);
        }
    }
    frames
}

#[test]
fn cameras_render_the_scene_at_every_step_the_same_for_the_same_seed() {
    let frames = episode(30);
    for (c, spec) in specs().iter().enumerate() {
        assert_eq!(frames[c].len(), 31, "{}: a frame at the reset and one per step", spec.name);
        for f in &frames[c] {
            assert_eq!(f.len(), (spec.width * spec.height * 3) as usize, "{}", spec.name);
        }
        assert!(spread(&frames[c][0]) > 10.0, "{}: a blank frame (spread {:.1})", spec.name, spread(&frames[c][0]));
        save(&format!("{}-first", spec.name), &frames[c][0], (spec.width, spec.height));
        save(&format!("{}-last", spec.name), &frames[c][30], (spec.width, spec.height));
    }
    // The wrist camera moves with the hand; the front camera sees the hand move too.
    for (camera, spec) in frames.iter().zip(specs()) {
        assert_ne!(camera[0], camera[30], "{}: nothing moved", spec.name);
    }
    // Same seed, same actions: the same bytes.
    assert!(episode(30) == frames, "a second robot rendered other bytes");
}

/// The cameras, the light and the colours are for rendering only: the scene without them
/// steps to the same state bit for bit (the hand carried by its mocap target, the nut
/// settling), so adding them changed no campaign.
#[test]
fn the_cameras_light_and_colours_change_no_physics() {
    use mujoco_rs::prelude::*;
    let (_, placement) = states(&SquareBroad, 3, 1).remove(0);
    let xml = mulligan_mujoco_sim::scene::SceneSpec::from_placement(&placement).unwrap().mjcf();
    let mut bare = String::new();
    let mut in_visual = false;
    for line in xml.lines() {
        let t = line.trim_start();
        in_visual |= t.starts_with("<visual>");
        let drop = in_visual || t.starts_with("<light") || t.starts_with("<camera");
        in_visual &= !t.starts_with("</visual>");
        if !drop {
            // Every ` rgba="…"` attribute out.
            let mut l = line.to_owned();
            while let Some(at) = l.find(" rgba=\"") {
                let end = l[at + 7..].find('"').map_or(l.len(), |e| at + 8 + e);
                l.replace_range(at..end, "");
            }
            bare.push_str(&l);
            bare.push('\n');
        }
    }
    assert!(xml.contains("<camera") && !bare.contains("<camera") && !bare.contains("rgba") && !bare.contains("<light"));
    let trajectory = |xml: &str| -> Vec<f64> {
        let model = MjModel::from_xml_string(xml).unwrap();
        let mut data = MjData::new(&model);
        let mut out = Vec::new();
        for k in 0..600 {
            data.mocap_pos_mut()[0][0] = -0.10 + 0.0002 * f64::from(k);
            data.step();
            out.extend_from_slice(data.qpos());
        }
        out
    };
    let (a, b) = (trajectory(&xml), trajectory(&bare));
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()) && a.len() == b.len(), "the trajectories differ");
}

#[test]
fn a_camera_the_scenes_lack_or_a_bad_size_is_refused_naming_it() {
    let robot = |name: &str, width: u32| {
        SimRobot::new(SimConfig::default()).with_cameras(vec![CameraSpec { name: name.into(), width, height: 64 }])
    };
    let e = robot("birdseye", 64).err().expect("an unknown camera");
    assert!(e.to_string().contains("\"birdseye\"") && e.to_string().contains("agentview"), "{e}");
    let e = robot("agentview", 4096).err().expect("too wide");
    assert!(e.to_string().contains("width 4096"), "{e}");
}
