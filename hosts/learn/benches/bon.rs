//! `cargo bench -p mulligan-learn --bench bon`: one best-of-N step (N = 32 chunks, 16 DDIM steps:
//! 16 batched actor calls and one critic call) on one core with the reference actor and critic,
//! against onnxruntime-python running the same two ONNX files with the same batches in
//! `benches/bon_baseline.py` (same run); the same with two 96 × 96 cameras through a small
//! convolutional encoder, images batched per sample and shared (contract 2); then the trainer's
//! throughput at the reference sizes, and its step time with two 48 × 48 cameras through the
//! built-in encoders beside the same networks without them.
//!
//! Reference sizes: observation 32, action 7, H = 16, h = 8; actor MLP 256-256 with a 32-wide
//! timestep embedding; critic MLPs 256-256 (rescaling, Q). Goal: ≤ 5 ms median, ≤ 10 ms p99,
//! ≤ 1.1× the Python baseline. Needs the ONNX Runtime library (`MULLIGAN_ORT_DYLIB` or `.venv`)
//! and the venv's python (`MULLIGAN_PYTHON` or `.venv/bin/python`).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use mulligan_learn::CameraInput;
use mulligan_learn::contract::Dims;
use mulligan_learn::contract::ImageBatch;
use mulligan_learn::data::{Episode, TrainingSet};
use mulligan_learn::ddim::{DdimConfig, DdimSchedule};
use mulligan_learn::nn::{ActorNet, ActorShape, CriticNet, CriticShape, Standardize};
use mulligan_learn::onnx::{export_actor, export_critic};
use mulligan_learn::rng::Gaussian;
use mulligan_learn::train::{ActorConfig, CriticConfig, train_actor, train_critic};
use mulligan_learn::{Actor, ActorSpec, Critic, CriticSpec, Frame, Policy, PolicyConfig, Runtime, SessionOptions};
use mulligan_payload::pixels::Rgb8;
use mulligan_payload::resample::Fit;

const O: usize = 32;
const A: usize = 7;
const H: usize = 16;
const HE: usize = 8;
const N: usize = 32;
const STEPS: usize = 16;
const ITERS: usize = 400;

type Error = Box<dyn std::error::Error>;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn python() -> PathBuf {
    std::env::var_os("MULLIGAN_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python"))
}

/// One best-of-N benchmark: two ONNX files, the observation, the camera frames, iterations.
struct Case {
    label: String,
    actor: PathBuf,
    critic: PathBuf,
    obs: Vec<f32>,
    frames: Vec<(String, Rgb8)>,
    iters: usize,
}

/// What a case should reach: rust/python ratio (median and p99) at most `ratio`, and the Rust
/// side's median and p99 at most these many ms.
struct Goal {
    ratio: f64,
    median_ms: f64,
    p99_ms: f64,
}

/// Times `case` through [`Policy::act_seeing`] and through onnxruntime-python
/// (`benches/bon_baseline.py`) in the same run, checks both make the same decision for one
/// noise, and prints the ratio and whether `goal` was met.
fn side_by_side(rt: &Runtime, case: &Case, tmp: &Path, goal: &Goal) -> Result<(), Error> {
    let opts = SessionOptions { intra_threads: 1 };
    let mut policy = Policy::new(
        Actor::load(rt, &case.actor, &opts)?,
        Some(Critic::load(rt, &case.critic, &opts)?),
        &PolicyConfig { samples: N, inference_steps: STEPS },
    )?;
    let frames: Vec<Frame> = case.frames.iter().map(|(n, f)| (n.as_str(), f)).collect();
    let warmup = (case.iters / 10).max(3);
    for i in 0..warmup as u64 {
        policy.act_seeing(&case.obs, &frames, i)?;
    }
    let mut times = Vec::with_capacity(case.iters);
    for i in 0..case.iters as u64 {
        let t = Instant::now();
        std::hint::black_box(policy.act_seeing(&case.obs, &frames, i)?);
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    let (med, p99) = (percentile(&times, 0.5), percentile(&times, 0.99));
    println!("{} (rust, ort): N={N}, {STEPS} DDIM steps, 1 thread: median {med:.3} ms, p99 {p99:.3} ms", case.label);

    // The same graphs, batches, images and DDIM update from onnxruntime-python.
    let spec = policy.actor().spec().clone();
    let schedule = DdimSchedule::new(&spec.scheduler, STEPS)?;
    let coeffs: Vec<serde_json::Value> = schedule
        .steps()
        .iter()
        .map(|c| {
            serde_json::json!([
                c.timestep,
                c.sqrt_alpha,
                c.sqrt_one_minus_alpha,
                c.sqrt_alpha_prev,
                c.sqrt_one_minus_alpha_prev
            ])
        })
        .collect();
    let d = spec.dims;
    // A cross-check that both sides compute the same step: seed 0's noise, decision and chunk.
    let check = policy.act_seeing(&case.obs, &frames, 0)?;
    let mut noise = vec![0f32; N * d.horizon * d.act_dim];
    Gaussian::new(0).fill(&mut noise);
    let mut images = serde_json::Map::new();
    for (name, f) in &case.frames {
        let path = tmp.join(format!("{name}.rgb"));
        std::fs::write(&path, &f.data)?;
        images.insert(name.clone(), serde_json::json!({"path": path, "width": f.width, "height": f.height}));
    }
    let batch = if spec.sensors.image_batch == ImageBatch::Shared { "shared" } else { "per_sample" };
    let job = serde_json::json!({"actor": case.actor, "critic": case.critic, "n": N, "obs": case.obs,
        "obs_dim": d.obs_dim, "act_dim": d.act_dim, "check_noise": noise, "images": images, "image_batch": batch,
        "horizon": d.horizon, "exec_horizon": d.exec_horizon, "steps": coeffs, "iters": case.iters, "warmup": warmup});
    let job_path = tmp.join("job.json");
    std::fs::write(&job_path, serde_json::to_vec(&job)?)?;
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/bon_baseline.py");
    let out = Command::new(python()).arg(&script).arg(&job_path).output()?;
    if !out.status.success() {
        return Err(format!("baseline failed: {}", String::from_utf8_lossy(&out.stderr)).into());
    }
    let base: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let (bmed, bp99) = (base["median_ms"].as_f64().unwrap_or(f64::NAN), base["p99_ms"].as_f64().unwrap_or(f64::NAN));
    println!("{} (python, onnxruntime {}): median {bmed:.3} ms, p99 {bp99:.3} ms", case.label, base["ort_version"]);
    let py_chunk: Vec<f64> =
        base["check_chunk"].as_array().map(|v| v.iter().filter_map(|x| x.as_f64()).collect()).unwrap_or_default();
    let diff = check.chunk.iter().zip(&py_chunk).map(|(a, b)| (f64::from(*a) - b).abs()).fold(0.0, f64::max);
    println!(
        "same computation: chosen sample {} (rust) vs {} (python), max |chunk difference| {diff:.2e} over {} values",
        check.index,
        base["check_index"],
        py_chunk.len()
    );
    let (rm, rp) = (med / bmed, p99 / bp99);
    let met = rm <= goal.ratio && rp <= goal.ratio && med <= goal.median_ms && p99 <= goal.p99_ms;
    println!(
        "ratio rust/python: median {rm:.3}x, p99 {rp:.3}x (goal <= {:.1}x, median <= {} ms, p99 <= {} ms: {})",
        goal.ratio,
        goal.median_ms,
        goal.p99_ms,
        if met { "met" } else { "not met" }
    );
    Ok(())
}

fn main() -> Result<(), Error> {
    let dir = tempfile::tempdir()?;
    let norm = |n| Standardize { mean: vec![0.0; n], inv_std: vec![1.0; n] };
    let dims = Dims { obs_dim: O, act_dim: A, horizon: H, exec_horizon: HE };
    let actor = ActorNet::new(
        ActorShape { obs_dim: O, act_dim: A, horizon: H, time_embed: 32, hidden: vec![256, 256], cameras: vec![] },
        norm(O),
        &DdimConfig::default(),
        1,
    )?;
    let aspec = ActorSpec {
        dims,
        sensors: Default::default(),
        scheduler: DdimConfig::default(),
        action_low: vec![-1.0; A],
        action_high: vec![1.0; A],
    };
    let cshape = CriticShape {
        obs_dim: O,
        act_dim: A,
        exec_horizon: HE,
        hidden: vec![256, 256],
        bins: 51,
        v_min: 0.0,
        v_max: 1.0,
        cameras: vec![],
    };
    let critic = CriticNet::new(cshape, norm(O), norm(HE * A), 2)?;
    let (apath, cpath) = (dir.path().join("actor.onnx"), dir.path().join("critic.onnx"));
    std::fs::write(&apath, export_actor(&actor, &aspec)?)?;
    std::fs::write(&cpath, export_critic(&critic, &CriticSpec { dims, sensors: Default::default() })?)?;

    let rt = Runtime::from_env()?;
    let mut obs = vec![0f32; O];
    Gaussian::new(3).fill(&mut obs);
    let mlp = Case { label: "bon".into(), actor: apath, critic: cpath, obs, frames: Vec::new(), iters: ITERS };
    side_by_side(&rt, &mlp, dir.path(), &Goal { ratio: 1.1, median_ms: 5.0, p99_ms: 10.0 })?;

    // With two 96 x 96 cameras through a small convolutional encoder (tests/python/camera_models.py
    // --bench), images batched per sample (encoded N times per denoising step) and shared (once).
    for (shared, iters) in [(true, 100), (false, 10)] {
        let models = dir.path().join(if shared { "shared" } else { "per-sample" });
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/camera_models.py");
        let mut cmd = Command::new(python());
        cmd.arg(&script).arg("--bench").arg(&models);
        if shared {
            cmd.arg("--shared");
        }
        let out = cmd.output()?;
        if !out.status.success() {
            return Err(format!("camera_models.py --bench: {}", String::from_utf8_lossy(&out.stderr)).into());
        }
        let frames = ["agentview", "eye_in_hand"]
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let data = (0..96 * 96 * 3u64).map(|i| (((i + 1000 * k as u64) * 2_654_435_761) >> 7) as u8).collect();
                (name.to_string(), Rgb8 { width: 96, height: 96, data })
            })
            .collect();
        let mut obs = vec![0f32; 9];
        Gaussian::new(5).fill(&mut obs);
        let case = Case {
            label: format!(
                "bon with 2 cameras 96x96, conv encoder, images {}",
                if shared { "shared" } else { "per sample" }
            ),
            actor: models.join("actor.onnx"),
            critic: models.join("critic.onnx"),
            obs,
            frames,
            iters,
        };
        // Within the 10 Hz control period of a camera policy.
        side_by_side(&rt, &case, dir.path(), &Goal { ratio: 1.0, median_ms: 100.0, p99_ms: 100.0 })?;
    }

    // Training throughput at the reference sizes (synthetic data, 64 episodes of 50 frames).
    let mut g = Gaussian::new(4);
    let episodes: Vec<Episode> = (0..64)
        .map(|i| {
            let t = 50;
            let mut obs = vec![0f32; t * O];
            let mut act = vec![0f32; t * A];
            g.fill(&mut obs);
            g.fill(&mut act);
            let mut rewards = vec![0.0; t];
            rewards[t - 1] = f64::from(i % 2 == 0);
            Episode { obs, actions: act, rewards, terminated: i % 2 == 0, in_d_h: vec![i % 2 == 0; t] }
        })
        .collect();
    let data = TrainingSet::new(O, A, episodes)?;
    // The same frames with two 48 × 48 cameras (the built-in encoders), and without, at batch 64.
    let frames = data.frames();
    let cams: Vec<CameraInput> = ["agentview", "eye_in_hand"]
        .iter()
        .map(|n| CameraInput { name: n.to_string(), width: 48, height: 48, fit: Fit::Resize })
        .collect();
    let pixels: Vec<Vec<u8>> = (0..2)
        .map(|k| (0..frames * 3 * 48 * 48).map(|i| ((i * 2_654_435_761 + k * 977) >> 9) as u8).collect())
        .collect();
    let seeing = data.clone().with_images(cams, pixels)?;
    let acfg =
        ActorConfig { horizon: H, exec_horizon: HE, steps: 30, batch: 256, report_every: 0, ..Default::default() };
    let ccfg =
        CriticConfig { horizon: H, exec_horizon: HE, steps: 30, batch: 256, report_every: 0, ..Default::default() };
    // candle's CPU matmul uses RAYON_NUM_THREADS threads (default: every core); on a shared
    // 2-core machine one thread can be much faster, so both are shown unless the variable is set.
    let settings: &[Option<&str>] =
        if std::env::var_os("RAYON_NUM_THREADS").is_some() { &[None] } else { &[None, Some("1")] };
    for setting in settings {
        if let Some(v) = setting {
            // SAFETY: no other thread of this process reads or writes the environment now.
            unsafe { std::env::set_var("RAYON_NUM_THREADS", v) };
        }
        let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "all cores".into());
        let a = train_actor(&data, &acfg, &mut |_| {})?;
        let c = train_critic(&data, &ccfg, &mut |_| {})?;
        println!(
            "training throughput (batch 256, 256-256 MLPs, candle threads: {threads}): actor {:.0} samples/s, critic {:.0} samples/s",
            a.report.samples_per_sec, c.report.samples_per_sec
        );
        let small = |steps| {
            (ActorConfig { steps, batch: 64, ..acfg.clone() }, CriticConfig { steps, batch: 64, ..ccfg.clone() })
        };
        let (sa, sc) = small(10);
        let blind = (train_actor(&data, &sa, &mut |_| {})?, train_critic(&data, &sc, &mut |_| {})?);
        let seen = (train_actor(&seeing, &sa, &mut |_| {})?, train_critic(&seeing, &sc, &mut |_| {})?);
        let ms = |r: &mulligan_learn::train::TrainReport| 64.0 * 1e3 / r.samples_per_sec;
        println!(
            "training with two 48x48 cameras (batch 64, candle threads: {threads}): actor {:.1} ms/step ({:.1}x the {:.1} ms without cameras), critic {:.1} ms/step ({:.1}x the {:.1} ms; its 10 steps include one refresh of V over all 3,200 frames)",
            ms(&seen.0.report),
            ms(&seen.0.report) / ms(&blind.0.report),
            ms(&blind.0.report),
            ms(&seen.1.report),
            ms(&seen.1.report) / ms(&blind.1.report),
            ms(&blind.1.report)
        );
    }
    Ok(())
}
