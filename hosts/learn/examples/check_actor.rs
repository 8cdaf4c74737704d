//! `cargo run -p mulligan-learn --example check_actor -- ACTOR.onnx EXPECTED.json [--tolerance T]`:
//! loads an exported actor the way the runner does (the contract checked field by field), feeds
//! it the inputs its exporter wrote in `EXPECTED.json` — each camera's raw frame fitted by the
//! model's own crop/resize rule, the observation, the noisy chunk and the timesteps — and
//! compares the predicted noise with the exporter's (`|ours − theirs| ≤ T·(1 + |theirs|)`,
//! default T = 1e-4). Prints the contract and one JSON line; exits 1 on a mismatch.
//!
//! `EXPECTED.json`: `{"obs": [B·obs_dim], "x": [B·H·act_dim], "t": [B], "noise": [B·H·act_dim],
//! "frames": {"CAMERA": {"width": W, "height": H, "data": [W·H·3 bytes, RGB rows]}}}`.
//! `hosts/learn/export/lerobot_diffusion.py --check` writes one for a LeRobot Diffusion Policy.

use std::process::ExitCode;

use mulligan_learn::{Actor, Runtime, SessionOptions};
use mulligan_payload::pixels::Rgb8;
use serde_json::Value;

type Error = Box<dyn std::error::Error>;

fn floats(v: &Value, field: &str) -> Result<Vec<f32>, Error> {
    let list = v.get(field).and_then(Value::as_array).ok_or_else(|| format!("{field}: not a list"))?;
    list.iter()
        .enumerate()
        .map(|(i, x)| x.as_f64().map(|x| x as f32).ok_or_else(|| format!("{field}[{i}]: not a number").into()))
        .collect()
}

fn frames(v: &Value) -> Result<Vec<(String, Rgb8)>, Error> {
    let Some(map) = v.get("frames").and_then(Value::as_object) else { return Ok(Vec::new()) };
    let mut out = Vec::new();
    for (name, f) in map {
        let side = |key: &str| -> Result<u32, Error> {
            let n = f.get(key).and_then(Value::as_u64).ok_or_else(|| format!("frames.{name}.{key}: not a size"))?;
            u32::try_from(n).map_err(|_| format!("frames.{name}.{key}: {n} is too large").into())
        };
        let (width, height) = (side("width")?, side("height")?);
        let data: Vec<u8> = f
            .get("data")
            .and_then(Value::as_array)
            .ok_or_else(|| format!("frames.{name}.data: not a list"))?
            .iter()
            .map(|b| b.as_u64().and_then(|b| u8::try_from(b).ok()))
            .collect::<Option<_>>()
            .ok_or_else(|| format!("frames.{name}.data: not bytes"))?;
        if data.len() != width as usize * height as usize * 3 {
            return Err(format!("frames.{name}.data: {} bytes for {width}×{height} RGB", data.len()).into());
        }
        out.push((name.clone(), Rgb8 { width, height, data }));
    }
    Ok(out)
}

fn run() -> Result<bool, Error> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (model, expected) = match &args[..] {
        [m, e] | [m, e, _, _] => (m, e),
        _ => return Err("usage: check_actor ACTOR.onnx EXPECTED.json [--tolerance T]".into()),
    };
    let tolerance: f32 = match &args[..] {
        [_, _, flag, t] if flag == "--tolerance" => t.parse().map_err(|e| format!("--tolerance {t}: {e}"))?,
        [_, _] => 1e-4,
        _ => return Err("usage: check_actor ACTOR.onnx EXPECTED.json [--tolerance T]".into()),
    };
    let rt = Runtime::from_env()?;
    let mut actor = Actor::load(&rt, std::path::Path::new(model), &SessionOptions::default())?;
    let spec = actor.spec();
    let d = spec.dims;
    println!(
        "{model}: obs_dim {}, act_dim {}, H {}, h {}, images {:?}",
        d.obs_dim, d.act_dim, d.horizon, d.exec_horizon, spec.sensors.image_batch
    );
    for c in &spec.sensors.cameras {
        println!("  camera {}: {}×{} ({})", c.name, c.width, c.height, c.fit.as_str());
    }
    if let Some(layout) = &spec.sensors.obs_layout {
        println!("  observation: {}", layout.join(", "));
    }
    let want: Value = serde_json::from_slice(&std::fs::read(expected).map_err(|e| format!("{expected}: {e}"))?)
        .map_err(|e| format!("{expected}: {e}"))?;
    let t: Vec<i64> = want
        .get("t")
        .and_then(Value::as_array)
        .and_then(|v| v.iter().map(Value::as_i64).collect())
        .ok_or("t: not a list of integers")?;
    let frames = frames(&want)?;
    let views: Vec<mulligan_learn::Frame> = frames.iter().map(|(n, f)| (n.as_str(), f)).collect();
    actor.set_frames(&views, t.len())?;
    let ours = actor.predict_noise(&floats(&want, "obs")?, &floats(&want, "x")?, &t)?;
    let theirs = floats(&want, "noise")?;
    if ours.len() != theirs.len() {
        return Err(format!("noise: {} values, the exporter's {}", ours.len(), theirs.len()).into());
    }
    let (mut worst, mut at) = (0f32, 0);
    for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
        let excess = (a - b).abs() / (1.0 + b.abs());
        if excess > worst {
            (worst, at) = (excess, i);
        }
    }
    let ok = worst <= tolerance;
    println!(
        "{}",
        serde_json::json!({"values": ours.len(), "max_scaled_difference": worst, "at": at,
            "ours": ours.get(at), "theirs": theirs.get(at), "tolerance": tolerance, "ok": ok})
    );
    Ok(ok)
}

fn main() -> ExitCode {
    match run() {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("check_actor: {e}");
            ExitCode::from(2)
        }
    }
}
