//! The DDIM scheduler and the DIVL value loss against the fixtures written by
//! `fixtures/gen_fixtures.py` (numpy / scipy / jax; see its docstring for what each oracle is).

use mulligan_learn::ddim::{BetaSchedule, DdimConfig, DdimSchedule};
use mulligan_learn::train::divl_loss;
use serde_json::Value;

fn fixture(name: &str) -> Value {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures").join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

#[test]
fn ddim_matches_the_numpy_reference() {
    let f = fixture("ddim.json");
    let cases = f["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 3);
    for case in cases {
        let c = &case["config"];
        let cfg = DdimConfig {
            num_train_timesteps: c["num_train_timesteps"].as_u64().unwrap() as usize,
            beta_schedule: BetaSchedule::parse(c["beta_schedule"].as_str().unwrap()).unwrap(),
            beta_start: c["beta_start"].as_f64().unwrap(),
            beta_end: c["beta_end"].as_f64().unwrap(),
            clip_sample: c["clip_sample"].as_bool().unwrap(),
            clip_sample_range: c["clip_sample_range"].as_f64().unwrap(),
            set_alpha_to_one: c["set_alpha_to_one"].as_bool().unwrap(),
            steps_offset: c["steps_offset"].as_u64().unwrap() as usize,
        };
        let name = cfg.beta_schedule.as_str();
        let ac = cfg.alphas_cumprod();
        for (i, (a, b)) in ac.iter().zip(floats(&case["alphas_cumprod"])).enumerate() {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1e-300) + 1e-15, "{name}: alphas_cumprod[{i}] {a} vs {b}");
        }
        let n = case["num_inference_steps"].as_u64().unwrap() as usize;
        let s = DdimSchedule::new(&cfg, n).unwrap();
        let ts: Vec<i64> = case["timesteps"].as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect();
        assert_eq!(s.steps().iter().map(|c| c.timestep).collect::<Vec<_>>(), ts, "{name}: timesteps");
        for (j, (c, p)) in s.steps().iter().zip(floats(&case["alpha_prev"])).enumerate() {
            assert!((c.sqrt_alpha_prev.powi(2) - p).abs() < 1e-12, "{name}: alpha_prev[{j}]");
        }
        // Each step from the reference state (f32 arithmetic vs the f64 reference).
        let traj: Vec<Vec<f64>> = case["trajectory"].as_array().unwrap().iter().map(floats).collect();
        let eps: Vec<Vec<f64>> = case["eps"].as_array().unwrap().iter().map(floats).collect();
        for j in 0..n {
            let mut x: Vec<f32> = traj[j].iter().map(|&v| v as f32).collect();
            let e: Vec<f32> = eps[j].iter().map(|&v| v as f32).collect();
            s.step(j, &e, &mut x);
            for (k, (a, b)) in x.iter().zip(&traj[j + 1]).enumerate() {
                let tol = 1e-4 * (1.0 + b.abs());
                assert!((f64::from(*a) - b).abs() <= tol, "{name}: step {j} value {k}: {a} vs {b}");
            }
        }
    }
}

#[test]
fn divl_loss_matches_the_reference() {
    let f = fixture("divl.json");
    for (i, case) in f["cases"].as_array().unwrap().iter().enumerate() {
        let logits: Vec<f32> = floats(&case["logits"]).into_iter().map(|v| v as f32).collect();
        let got = divl_loss(
            &logits,
            case["bins"].as_u64().unwrap() as u32,
            &floats(&case["q"]),
            case["v_min"].as_f64().unwrap(),
            case["v_max"].as_f64().unwrap(),
            case["sigma"].as_f64().unwrap(),
            case["tau"].as_f64().unwrap(),
        )
        .unwrap();
        let want = case["loss"].as_f64().unwrap();
        assert!((got - want).abs() <= 1e-5 * want.abs(), "case {i}: {got} vs {want}");
    }
}
