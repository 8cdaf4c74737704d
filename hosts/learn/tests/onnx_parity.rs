//! The exported ONNX graphs compute the trainer's own forward passes (ONNX Runtime vs candle,
//! within 1e-4), with and without cameras (the convolutional encoders and their spatial softmax,
//! images shared), load through the contract checks, and best-of-N is deterministic per seed.

mod common;

use candle_core::{Device, Tensor};
use mulligan_learn::contract::Dims;
use mulligan_learn::contract::ImageBatch;
use mulligan_learn::ddim::DdimConfig;
use mulligan_learn::nn::{ActorNet, ActorShape, CriticNet, CriticShape, Standardize};
use mulligan_learn::onnx::{export_actor, export_critic};
use mulligan_learn::rng::Gaussian;
use mulligan_learn::{
    Actor, ActorSpec, CameraInput, Critic, CriticSpec, Policy, PolicyConfig, PolicyError, Sensors, SessionOptions,
};
use mulligan_payload::pixels::Rgb8;
use mulligan_payload::resample::Fit;

const O: usize = 5;
const A: usize = 3;
const H: usize = 6;
const HE: usize = 2;

fn norm(dim: usize, seed: u64) -> Standardize {
    let mut g = Gaussian::new(seed);
    Standardize {
        mean: (0..dim).map(|_| g.next_f64() as f32).collect(),
        inv_std: (0..dim).map(|_| (0.5 + g.uniform()) as f32).collect(),
    }
}

fn actor() -> (ActorNet, ActorSpec) {
    let shape =
        ActorShape { obs_dim: O, act_dim: A, horizon: H, time_embed: 16, hidden: vec![32, 32], cameras: vec![] };
    let net = ActorNet::new(shape, norm(O, 1), &DdimConfig::default(), 11).unwrap();
    let spec = ActorSpec {
        dims: Dims { obs_dim: O, act_dim: A, horizon: H, exec_horizon: HE },
        sensors: Default::default(),
        scheduler: DdimConfig::default(),
        action_low: vec![-1.0, -0.5, 0.0],
        action_high: vec![1.0, 0.5, 2.0],
    };
    (net, spec)
}

fn critic() -> (CriticNet, CriticSpec) {
    let shape = CriticShape {
        obs_dim: O,
        act_dim: A,
        exec_horizon: HE,
        hidden: vec![32, 32],
        bins: 21,
        v_min: 0.0,
        v_max: 1.0,
        cameras: vec![],
    };
    let net = CriticNet::new(shape, norm(O, 2), norm(HE * A, 3), 12).unwrap();
    (
        net,
        CriticSpec { dims: Dims { obs_dim: O, act_dim: A, horizon: H, exec_horizon: HE }, sensors: Default::default() },
    )
}

fn randn(n: usize, seed: u64) -> Vec<f32> {
    let mut v = vec![0.0; n];
    Gaussian::new(seed).fill(&mut v);
    v
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// The candle actor's prediction for a batch of `b` (what the ONNX graph must equal).
fn candle_actor(net: &ActorNet, obs: &[f32], images: &[Tensor], x: &[f32], t: &[i64], b: usize) -> Vec<f32> {
    let dev = Device::Cpu;
    let steps: Vec<f32> = t.iter().map(|&v| v as f32).collect();
    net.forward(
        &Tensor::from_slice(obs, (b, O), &dev).unwrap(),
        images,
        &Tensor::from_slice(x, (b, H * A), &dev).unwrap(),
        &Tensor::from_vec(steps, b, &dev).unwrap(),
    )
    .unwrap()
    .flatten_all()
    .unwrap()
    .to_vec1::<f32>()
    .unwrap()
}

#[test]
fn actor_onnx_matches_candle() {
    let rt = common::runtime();
    let (net, spec) = actor();
    let bytes = export_actor(&net, &spec).unwrap();
    let mut ort_actor = Actor::from_bytes(&rt, &bytes, &SessionOptions::default(), "actor").unwrap();
    assert_eq!(ort_actor.spec(), &spec);
    let b = 7;
    let obs = randn(b * O, 20);
    let x = randn(b * H * A, 21);
    let t: Vec<i64> = (0..b as i64).map(|i| i * 13 % 100).collect();
    let got = ort_actor.predict_noise(&obs, &x, &t).unwrap();
    let want = candle_actor(&net, &obs, &[], &x, &t, b);
    let d = max_diff(&got, &want);
    assert!(d < 1e-4, "max |ort - candle| = {d}");
    assert!(want.iter().any(|v| v.abs() > 1e-2), "degenerate outputs");
}

#[test]
fn critic_onnx_matches_candle() {
    let rt = common::runtime();
    let (net, spec) = critic();
    let bytes = export_critic(&net, &spec).unwrap();
    let mut c = Critic::from_bytes(&rt, &bytes, &SessionOptions::default(), "critic").unwrap();
    let b = 9;
    let obs = randn(b * O, 30);
    let a = randn(b * HE * A, 31);
    let got = c.q(&obs, &a).unwrap();
    let dev = Device::Cpu;
    let want = net
        .q_forward(
            &net.state(&Tensor::from_slice(&obs, (b, O), &dev).unwrap(), &[]).unwrap(),
            &Tensor::from_slice(&a, (b, HE * A), &dev).unwrap(),
        )
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let d = max_diff(&got, &want);
    assert!(d < 1e-4, "max |ort - candle| = {d}");
}

/// Two cameras of different sizes (one odd, so the convolutions' sides round), a resize rule.
fn cameras() -> Vec<CameraInput> {
    vec![
        CameraInput { name: "agentview".into(), width: 20, height: 15, fit: Fit::Resize },
        CameraInput { name: "eye_in_hand".into(), width: 12, height: 12, fit: Fit::Resize },
    ]
}

fn seeing_sensors() -> Sensors {
    Sensors {
        cameras: cameras(),
        obs_layout: Some((0..O).map(|i| format!("v{i}")).collect()),
        image_batch: ImageBatch::Shared,
    }
}

/// A camera frame of the camera's input size, its bytes drawn from `seed`.
fn frame(c: &CameraInput, seed: u64) -> Rgb8 {
    let mut g = Gaussian::new(seed);
    let data = (0..c.width * c.height * 3).map(|_| (g.uniform() * 256.0) as u8).collect();
    Rgb8 { width: c.width, height: c.height, data }
}

/// The frames repeated for a batch of `b` as candle takes them (f32 0..=255, channel first).
fn image_tensors(frames: &[Rgb8], b: usize) -> Vec<Tensor> {
    frames
        .iter()
        .map(|f| {
            let chw = f.to_chw();
            let rows: Vec<f32> = (0..b).flat_map(|_| chw.iter().map(|&v| f32::from(v))).collect();
            Tensor::from_vec(rows, (b, 3, f.height as usize, f.width as usize), &Device::Cpu).unwrap()
        })
        .collect()
}

#[test]
fn networks_that_see_match_onnx_runtime_with_images_shared() {
    let rt = common::runtime();
    let dev = Device::Cpu;
    let shape = ActorShape { obs_dim: O, act_dim: A, horizon: H, time_embed: 16, hidden: vec![32], cameras: cameras() };
    let net = ActorNet::new(shape, norm(O, 1), &DdimConfig::default(), 21).unwrap();
    let spec = ActorSpec { sensors: seeing_sensors(), ..actor().1 };
    let bytes = export_actor(&net, &spec).unwrap();
    let mut ort_actor = Actor::from_bytes(&rt, &bytes, &SessionOptions::default(), "actor").unwrap();
    assert_eq!(ort_actor.spec(), &spec);
    let frames: Vec<Rgb8> = cameras().iter().enumerate().map(|(k, c)| frame(c, 50 + k as u64)).collect();
    let given: Vec<(&str, &Rgb8)> = vec![("eye_in_hand", &frames[1]), ("agentview", &frames[0])];
    let b = 5;
    ort_actor.set_frames(&given, b).unwrap();
    let obs = randn(b * O, 22);
    let x = randn(b * H * A, 23);
    let t: Vec<i64> = (0..b as i64).map(|i| i * 17 % 100).collect();
    let got = ort_actor.predict_noise(&obs, &x, &t).unwrap();
    let want = candle_actor(&net, &obs, &image_tensors(&frames, b), &x, &t, b);
    let d = max_diff(&got, &want);
    assert!(d < 1e-4, "actor: max |ort - candle| = {d}");
    // The images matter: another agentview frame changes the prediction.
    let other = frame(&cameras()[0], 99);
    ort_actor.set_frames(&[("agentview", &other), ("eye_in_hand", &frames[1])], b).unwrap();
    let changed = ort_actor.predict_noise(&obs, &x, &t).unwrap();
    assert!(max_diff(&changed, &got) > 1e-4, "the agentview frame does not reach the output");

    let cshape = CriticShape { cameras: cameras(), ..critic().0.shape };
    let cnet = CriticNet::new(cshape, norm(O, 2), norm(HE * A, 3), 22).unwrap();
    let cspec = CriticSpec { sensors: seeing_sensors(), ..critic().1 };
    let cbytes = export_critic(&cnet, &cspec).unwrap();
    let mut c = Critic::from_bytes(&rt, &cbytes, &SessionOptions::default(), "critic").unwrap();
    c.set_frames(&given, b).unwrap();
    let a = randn(b * HE * A, 24);
    let got = c.q(&obs, &a).unwrap();
    let state = cnet.state(&Tensor::from_slice(&obs, (b, O), &dev).unwrap(), &image_tensors(&frames, b)).unwrap();
    let want =
        cnet.q_forward(&state, &Tensor::from_slice(&a, (b, HE * A), &dev).unwrap()).unwrap().to_vec1::<f32>().unwrap();
    let d = max_diff(&got, &want);
    assert!(d < 1e-4, "critic: max |ort - candle| = {d}");
    // A whole decision with both, images given once.
    let mut p = Policy::new(ort_actor, Some(c), &PolicyConfig { samples: 4, inference_steps: 3 }).unwrap();
    let d1 = p.act_seeing(&randn(O, 25), &given, 3).unwrap();
    assert_eq!(d1, p.act_seeing(&randn(O, 25), &given, 3).unwrap());
    assert_eq!(d1.q.len(), 4);
}

#[test]
fn best_of_n_is_seeded_and_picks_the_argmax() {
    let rt = common::runtime();
    let (an, aspec) = actor();
    let (cn, cspec) = critic();
    let abytes = export_actor(&an, &aspec).unwrap();
    let cbytes = export_critic(&cn, &cspec).unwrap();
    let opts = SessionOptions::default();
    let mk = || {
        Policy::new(
            Actor::from_bytes(&rt, &abytes, &opts, "actor").unwrap(),
            Some(Critic::from_bytes(&rt, &cbytes, &opts, "critic").unwrap()),
            &PolicyConfig { samples: 8, inference_steps: 10 },
        )
        .unwrap()
    };
    let (mut p1, mut p2) = (mk(), mk());
    let obs = randn(O, 40);
    let d1 = p1.act(&obs, 5).unwrap();
    let d2 = p2.act(&obs, 5).unwrap();
    assert_eq!(d1, d2, "same inputs and seed must give the same decision");
    let d3 = p1.act(&obs, 6).unwrap();
    assert_ne!(d1.samples, d3.samples);
    assert_eq!(d1.q.len(), 8);
    let best = d1.q.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
    assert_eq!(d1.q[d1.index], best);
    assert_eq!(d1.chunk, d1.samples[d1.index * H * A..(d1.index + 1) * H * A]);
    assert_eq!(d1.executed, d1.chunk[..HE * A]);
    // Actions are in action units: within the declared bounds (clip_sample keeps x0 in [-1, 1]).
    for s in d1.samples.chunks_exact(A) {
        for ((v, lo), hi) in s.iter().zip(&aspec.action_low).zip(&aspec.action_high) {
            assert!(*v >= lo - 1e-4 && *v <= hi + 1e-4, "{v} outside [{lo}, {hi}]");
        }
    }
    // The critic scores what was executed: recompute Q of the chosen prefixes directly.
    let first: Vec<f32> = d1.samples.chunks_exact(H * A).flat_map(|c| c[..HE * A].to_vec()).collect();
    let obs_b: Vec<f32> = (0..8).flat_map(|_| obs.clone()).collect();
    let q = p1.critic_mut().unwrap().q(&obs_b, &first).unwrap();
    assert_eq!(q, d1.q);
}

#[test]
fn actor_only_and_bad_inputs() {
    let rt = common::runtime();
    let (an, aspec) = actor();
    let (cn, mut cspec) = critic();
    let abytes = export_actor(&an, &aspec).unwrap();
    let opts = SessionOptions::default();
    let actor = || Actor::from_bytes(&rt, &abytes, &opts, "actor").unwrap();
    let cfg = PolicyConfig { samples: 1, inference_steps: 4 };
    let mut p = Policy::new(actor(), None, &cfg).unwrap();
    let d = p.act(&randn(O, 1), 1).unwrap();
    assert!(d.q.is_empty());
    assert_eq!(d.chunk.len(), H * A);
    let err = Policy::new(actor(), None, &PolicyConfig { samples: 4, inference_steps: 4 }).unwrap_err();
    assert!(matches!(err, PolicyError::Input { field: "samples", .. }), "{err}");
    let err = p.act(&randn(O + 1, 1), 1).unwrap_err();
    assert!(matches!(err, PolicyError::Input { field: "obs", .. }), "{err}");
    let mut bad = randn(O, 1);
    bad[2] = f32::NAN;
    assert!(matches!(p.act(&bad, 1).unwrap_err(), PolicyError::Input { field: "obs", .. }));
    // A critic of another act_dim does not pair with the actor... (rebuild with exec_horizon 3).
    cspec.dims.exec_horizon = 3;
    let shape = CriticShape { exec_horizon: 3, ..cn.shape.clone() };
    let cn3 = CriticNet::new(shape, cn.obs_norm.clone(), norm(3 * A, 3), 1).unwrap();
    let c3 = Critic::from_bytes(&rt, &export_critic(&cn3, &cspec).unwrap(), &opts, "critic").unwrap();
    match Policy::new(actor(), Some(c3), &cfg).unwrap_err() {
        PolicyError::Contract(e) => assert_eq!(e.field, "metadata mulligan.exec_horizon"),
        other => panic!("{other}"),
    }
    // A model whose metadata breaks the contract is refused on load, naming the field.
    let broken = mulligan_learn::onnx::with_metadata(&abytes, &[("mulligan.horizon", Some("7"))]).unwrap();
    match Actor::from_bytes(&rt, &broken, &opts, "actor").unwrap_err() {
        PolicyError::Contract(e) => assert_eq!(e.field, "input noisy_action"),
        other => panic!("{other}"),
    }
    let broken = mulligan_learn::onnx::with_metadata(&abytes, &[("mulligan.beta_schedule", None)]).unwrap();
    match Actor::from_bytes(&rt, &broken, &opts, "actor").unwrap_err() {
        PolicyError::Contract(e) => assert_eq!(e.field, "metadata mulligan.beta_schedule"),
        other => panic!("{other}"),
    }
    // A critic is not an actor.
    let cb = export_critic(&cn, &critic().1).unwrap();
    match Actor::from_bytes(&rt, &cb, &opts, "critic as actor").unwrap_err() {
        PolicyError::Contract(e) => assert_eq!(e.field, "metadata mulligan.role"),
        other => panic!("{other}"),
    }
    // ONNX Runtime loads once per process: the same library again is fine, another is refused.
    assert_eq!(mulligan_learn::Runtime::load(rt.path()).unwrap().path(), rt.path());
    let other = std::env::current_exe().unwrap();
    assert!(matches!(
        mulligan_learn::Runtime::load(&other).unwrap_err(),
        mulligan_learn::RuntimeError::AlreadyLoaded { .. }
    ));
    // Not an ONNX file at all: ONNX Runtime's error, not a panic.
    assert!(matches!(Actor::from_bytes(&rt, b"not onnx", &opts, "junk").unwrap_err(), PolicyError::Runtime(_)));
}
