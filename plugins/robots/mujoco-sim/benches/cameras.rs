//! The simulator's camera rendering against MuJoCo's Python renderer (`mujoco.Renderer`, EGL)
//! on the same scene, in the same run: both render `agentview` and `eye_in_hand` at 84×84 from
//! the SQUARE-BROAD scene's model (the MJCF the simulator builds, written to a file for Python),
//! alternating three rounds each. Prints frames per second for both and the ratio (#17 wants
//! ours no slower). `cargo bench -p mulligan-mujoco-sim --bench cameras` with the venv's Python
//! (`MULLIGAN_PYTHON`, else `.venv/bin/python`: the `mujoco` wheel).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use mulligan_core::task::{Point, Pose};
use mulligan_mujoco_sim::camera::{CameraSpec, Cameras, NAMES};
use mulligan_mujoco_sim::scene::SceneSpec;
use mulligan_mujoco_sim::sim::Sim;

const SIDE: u32 = 84;
const FRAMES: u32 = 600;

const PYTHON: &str = r#"
import sys, time
import mujoco
xml, frames, side = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
model = mujoco.MjModel.from_xml_path(xml)
data = mujoco.MjData(model)
mujoco.mj_forward(model, data)
renderer = mujoco.Renderer(model, side, side)
cameras = ["agentview", "eye_in_hand"]
for c in cameras:
    renderer.update_scene(data, camera=c); renderer.render()
start = time.perf_counter()
for i in range(frames // 2):
    for c in cameras:
        renderer.update_scene(data, camera=c)
        renderer.render()
print(frames / (time.perf_counter() - start))
"#;

fn ours(sim: &mut Sim, cameras: &mut Cameras) -> Result<f64, Box<dyn std::error::Error>> {
    let start = Instant::now();
    for _ in 0..FRAMES / 2 {
        std::hint::black_box(cameras.render(sim)?);
    }
    Ok(f64::from(FRAMES) / start.elapsed().as_secs_f64())
}

fn python(python: &PathBuf, xml: &std::path::Path) -> Result<f64, Box<dyn std::error::Error>> {
    let out = std::process::Command::new(python)
        .args(["-c", PYTHON])
        .arg(xml)
        .args([FRAMES.to_string(), SIDE.to_string()])
        .env("MUJOCO_GL", "egl")
        .output()?;
    if !out.status.success() {
        return Err(format!("python: {}", String::from_utf8_lossy(&out.stderr)).into());
    }
    Ok(String::from_utf8_lossy(&out.stdout).trim().parse()?)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let placement =
        mulligan_task_square::placement(Pose { x: -0.05, y: 0.1, z: 0.0, yaw: 0.4 }, Point { x: 0.2, y: -0.1 });
    let spec = SceneSpec::from_placement(&placement)?;
    let dir = std::env::temp_dir().join(format!("mulligan-camera-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let xml = dir.join("scene.xml");
    std::fs::write(&xml, spec.mjcf())?;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../..");
    let py = std::env::var_os("MULLIGAN_PYTHON").map_or_else(|| root.join(".venv/bin/python"), PathBuf::from);
    let mut sim = Sim::new(&spec)?;
    let specs: Vec<CameraSpec> =
        NAMES.iter().map(|n| CameraSpec { name: (*n).into(), width: SIDE, height: SIDE }).collect();
    let mut cameras = Cameras::new(&sim, &specs)?;
    ours(&mut sim, &mut cameras)?;
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        a.push(ours(&mut sim, &mut cameras)?);
        b.push(python(&py, &xml)?);
        std::thread::sleep(Duration::from_millis(100));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (ours, theirs) = (median(&mut a), median(&mut b));
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "cameras (2 x {SIDE}x{SIDE}, SQUARE-BROAD): ours {ours:.0} frames/s, mujoco.Renderer (Python, EGL) {theirs:.0} frames/s; ratio {:.2}x (goal >= 1: {})",
        ours / theirs,
        if ours >= theirs { "met" } else { "NOT met" }
    );
    Ok(())
}
