//! Learning on a small synthetic task (no simulator): the actor's BC loss falls and its samples
//! match the demonstrated action distribution; the critic ranks a known-good chunk above a
//! known-bad one; best-of-N with the critic beats the actor alone.
//!
//! The task: a state s ∈ [−1, 1]² (observation `[s0, s1, 0]`); the decisive chunk is the first
//! h = 2 actions, `a = g(s) + δ` with a per-episode offset δ; the episode succeeds with probability
//! `exp(−|δ|²/(2·0.2²))`. After the chunk the observation shows the outcome (`[s0, s1, +1]` on
//! track, `[s0, s1, −1]` dropped); a success gets reward 1 two frames later and terminates, a
//! failure stays dropped for 10 frames and is truncated. Human attempts draw δ ~ N(0, 0.25²I);
//! their successes are D_h. Policy rollouts draw δ ~ N(0, 0.35²I) and go to D_all only.

mod common;

use mulligan_learn::data::{Episode, TrainingSet};
use mulligan_learn::onnx::{export_actor, export_critic};
use mulligan_learn::rng::Gaussian;
use mulligan_learn::train::{ActorConfig, CriticConfig, Progress, train_actor, train_critic};
use mulligan_learn::{Actor, Critic, Policy, PolicyConfig, SessionOptions};

const SIGMA_SUCCESS: f64 = 0.2;

fn g(s: [f32; 2]) -> [f32; 2] {
    [0.5 * s[0], -0.5 * s[1] + 0.2 * s[0]]
}

fn p_success(d: [f64; 2]) -> f64 {
    (-(d[0] * d[0] + d[1] * d[1]) / (2.0 * SIGMA_SUCCESS * SIGMA_SUCCESS)).exp()
}

fn episode(rng: &mut Gaussian, spread: f64, human: bool) -> (Episode, [f64; 2], bool) {
    let s = [(rng.uniform() * 2.0 - 1.0) as f32, (rng.uniform() * 2.0 - 1.0) as f32];
    let d = [rng.next_f64() * spread, rng.next_f64() * spread];
    let success = rng.uniform() < p_success(d);
    let a = g(s);
    let act = [a[0] + d[0] as f32, a[1] + d[1] as f32];
    let tail = if success { 2 } else { 10 };
    let mut obs = vec![s[0], s[1], 0.0, s[0], s[1], 0.0];
    let mut actions = vec![act[0], act[1], act[0], act[1]];
    for _ in 0..tail {
        obs.extend([s[0], s[1], if success { 1.0 } else { -1.0 }]);
        actions.extend([0.0, 0.0]);
    }
    let t = 2 + tail;
    let mut rewards = vec![0.0; t];
    if success {
        rewards[t - 1] = 1.0;
    }
    let in_d_h = vec![human && success; t];
    (Episode { obs, actions, rewards, terminated: success, in_d_h }, d, success)
}

#[test]
fn actor_critic_and_best_of_n_learn_the_task() {
    let mut rng = Gaussian::new(2026);
    let mut episodes = Vec::new();
    let mut demo_offsets = Vec::new();
    for _ in 0..500 {
        let (e, d, ok) = episode(&mut rng, 0.25, true);
        if ok {
            demo_offsets.push(d);
        }
        episodes.push(e);
    }
    for _ in 0..700 {
        episodes.push(episode(&mut rng, 0.35, false).0);
    }
    let data = TrainingSet::new(3, 2, episodes).unwrap();
    assert!(data.d_h_frames() > 600, "{} D_h frames", data.d_h_frames());

    let mut reports: Vec<Progress> = Vec::new();
    let actor_cfg = ActorConfig {
        horizon: 4,
        exec_horizon: 2,
        hidden: vec![64, 64],
        time_embed: 16,
        steps: 6000,
        batch: 128,
        lr: 2e-3,
        seed: 1,
        report_every: 2000,
        ..Default::default()
    };
    let actor = train_actor(&data, &actor_cfg, &mut |p| reports.push(*p)).unwrap();
    eprintln!("actor: {:.0} samples/s", actor.report.samples_per_sec);
    let l = &actor.report.losses;
    let first: f64 = l[..20].iter().sum::<f64>() / 20.0;
    let last: f64 = l[l.len() - 100..].iter().sum::<f64>() / 100.0;
    assert!(last < 0.6 * first, "BC loss did not fall: first {first:.4}, last {last:.4}");
    assert_eq!(reports.iter().map(|p| p.step).collect::<Vec<_>>(), [2000, 4000, 6000]);

    let critic_cfg = CriticConfig {
        horizon: 4,
        exec_horizon: 2,
        hidden: vec![64, 64],
        bins: 41,
        gamma: 0.9,
        steps: 600,
        batch: 128,
        lr: 2e-3,
        lambda_anneal_steps: 300,
        target_interval: 20,
        seed: 2,
        report_every: 0,
        ..Default::default()
    };
    let critic = train_critic(&data, &critic_cfg, &mut |_| {}).unwrap();
    eprintln!("critic: {:.0} samples/s", critic.report.samples_per_sec);

    let rt = common::runtime();
    let opts = SessionOptions::default();
    let abytes = export_actor(&actor.net, &actor.spec).unwrap();
    let cbytes = export_critic(&critic.net, &critic.spec).unwrap();
    let mk_actor = || Actor::from_bytes(&rt, &abytes, &opts, "actor").unwrap();
    let mut critic_session = Critic::from_bytes(&rt, &cbytes, &opts, "critic").unwrap();

    // The critic ranks the known-good chunk (δ = 0) above known-bad ones (|δ| = 0.5).
    let mut eval = Gaussian::new(99);
    let states: Vec<[f32; 2]> =
        (0..40).map(|_| [(eval.uniform() * 2.0 - 1.0) as f32, (eval.uniform() * 2.0 - 1.0) as f32]).collect();
    for s in &states {
        let a = g(*s);
        let obs = [s[0], s[1], 0.0];
        let chunk = |d: [f32; 2]| vec![a[0] + d[0], a[1] + d[1], a[0] + d[0], a[1] + d[1]];
        for bad in [[0.5, 0.0], [0.0, -0.5], [-0.35, 0.35]] {
            let q = critic_session.q(&[obs, obs].concat(), &[chunk([0.0, 0.0]), chunk(bad)].concat()).unwrap();
            assert!(q[0] > q[1], "state {s:?}: Q(good) = {} <= Q(bad {bad:?}) = {}", q[0], q[1]);
        }
    }

    // Actor alone vs best-of-16 with the critic, on the same states and seeds.
    let mut alone = Policy::new(mk_actor(), None, &PolicyConfig { samples: 1, inference_steps: 16 }).unwrap();
    let mut bon =
        Policy::new(mk_actor(), Some(critic_session), &PolicyConfig { samples: 16, inference_steps: 16 }).unwrap();
    let offset = |s: &[f32; 2], exec: &[f32]| {
        let a = g(*s);
        let d0 = (f64::from(exec[0] - a[0]) + f64::from(exec[2] - a[0])) / 2.0;
        let d1 = (f64::from(exec[1] - a[1]) + f64::from(exec[3] - a[1])) / 2.0;
        [d0, d1]
    };
    let (mut p_alone, mut p_bon) = (0.0, 0.0);
    let mut sampled = Vec::new();
    for (i, s) in states.iter().enumerate() {
        let obs = [s[0], s[1], 0.0];
        for k in 0..5u64 {
            let seed = (i as u64) * 100 + k;
            let d = alone.act(&obs, seed).unwrap();
            let o = offset(s, &d.executed);
            sampled.push(o);
            p_alone += p_success(o);
            p_bon += p_success(offset(s, &bon.act(&obs, seed).unwrap().executed));
        }
    }
    let n = (states.len() * 5) as f64;
    let (p_alone, p_bon) = (p_alone / n, p_bon / n);

    // The actor's samples match the demonstrated offsets (mean ~0, spread like D_h's).
    let moments = |xs: &[[f64; 2]], j: usize| {
        let m = xs.iter().map(|x| x[j]).sum::<f64>() / xs.len() as f64;
        let v = xs.iter().map(|x| (x[j] - m).powi(2)).sum::<f64>() / xs.len() as f64;
        (m, v.sqrt())
    };
    for j in 0..2 {
        let (dm, ds) = moments(&demo_offsets, j);
        let (sm, ss) = moments(&sampled, j);
        eprintln!("dim {j}: demos mean {dm:+.3} std {ds:.3}; actor samples mean {sm:+.3} std {ss:.3}");
        assert!((sm - dm).abs() < 0.06, "dim {j}: sample mean {sm:.3} vs demos {dm:.3}");
        assert!(ss > 0.6 * ds && ss < 1.5 * ds, "dim {j}: sample std {ss:.3} vs demos {ds:.3}");
    }
    eprintln!("success probability: actor alone {p_alone:.3}, best-of-16 {p_bon:.3}");
    assert!(p_bon > p_alone + 0.08, "BoN {p_bon:.3} does not beat the actor alone {p_alone:.3}");
}

#[test]
fn training_is_reproducible_and_stops_on_nan() {
    let mut rng = Gaussian::new(5);
    let episodes: Vec<Episode> = (0..40).map(|_| episode(&mut rng, 0.25, true).0).collect();
    let data = TrainingSet::new(3, 2, episodes).unwrap();
    let cfg = ActorConfig {
        horizon: 4,
        exec_horizon: 2,
        hidden: vec![16],
        time_embed: 8,
        steps: 20,
        batch: 32,
        seed: 9,
        ..Default::default()
    };
    // The same models from one thread and from two (the trainer splits each minibatch in two
    // fixed halves, whatever the thread count).
    let pool = |n: usize| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
    let a = pool(1).install(|| train_actor(&data, &cfg, &mut |_| {})).unwrap();
    let b = pool(2).install(|| train_actor(&data, &cfg, &mut |_| {})).unwrap();
    assert_eq!(a.report.losses, b.report.losses);
    assert_eq!(export_actor(&a.net, &a.spec).unwrap(), export_actor(&b.net, &b.spec).unwrap());
    let c = train_actor(&data, &ActorConfig { seed: 10, ..cfg.clone() }, &mut |_| {}).unwrap();
    assert_ne!(a.report.losses, c.report.losses);
    let ccfg = CriticConfig {
        horizon: 4,
        exec_horizon: 2,
        hidden: vec![16],
        bins: 11,
        steps: 20,
        batch: 32,
        seed: 3,
        ..Default::default()
    };
    let x = pool(1).install(|| train_critic(&data, &ccfg, &mut |_| {})).unwrap();
    let y = pool(2).install(|| train_critic(&data, &ccfg, &mut |_| {})).unwrap();
    assert_eq!(x.report.losses, y.report.losses);
    assert_eq!(export_critic(&x.net, &x.spec).unwrap(), export_critic(&y.net, &y.spec).unwrap());
    // An odd batch, one of one row (an empty half), still trains.
    for batch in [1, 33] {
        train_critic(&data, &CriticConfig { batch, ..ccfg.clone() }, &mut |_| {}).unwrap();
        train_actor(&data, &ActorConfig { batch, ..cfg.clone() }, &mut |_| {}).unwrap();
    }

    // A learning rate that blows the weights up ends in a typed error, not NaN weights.
    let err = train_actor(&data, &ActorConfig { lr: 1e30, steps: 200, ..cfg.clone() }, &mut |_| {}).unwrap_err();
    assert!(matches!(err, mulligan_learn::train::TrainError::NonFinite { model: "actor", .. }), "{err}");
    // Bad settings are named.
    let err = train_critic(&data, &CriticConfig { tau: 0.4, ..ccfg.clone() }, &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("`tau`"), "{err}");
    let err = train_critic(&data, &CriticConfig { v_max: -1.0, ..ccfg.clone() }, &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("`v_max`"), "{err}");
    let err = train_critic(&data, &CriticConfig { lambda_anneal_steps: 0, ..ccfg.clone() }, &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("`lambda_anneal_steps`"), "{err}");
    let err = train_actor(&data, &ActorConfig { exec_horizon: 5, ..cfg }, &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("`exec_horizon`"), "{err}");
}

/// A 16×16 frame, dark but for a bright 3×3 dot centred at `(x, y)` ∈ [−1, 1]² (image
/// coordinates: x to the right, y down), channel first as a training set holds it.
fn dot_image(x: f32, y: f32) -> Vec<u8> {
    const N: usize = 16;
    let (cx, cy) =
        (((x + 1.0) * 0.5 * (N - 1) as f32).round() as i64, ((y + 1.0) * 0.5 * (N - 1) as f32).round() as i64);
    let mut out = vec![20u8; 3 * N * N];
    for c in 0..3 {
        for r in 0..N as i64 {
            for col in 0..N as i64 {
                if (r - cy).abs() <= 1 && (col - cx).abs() <= 1 {
                    out[c * N * N + (r * N as i64 + col) as usize] = 230;
                }
            }
        }
    }
    out
}

/// The built-in networks see: where to reach is shown only in a camera's image (a dot at the
/// target), the observation is the same in every frame. The actor trained through its
/// convolutional encoder puts its chunks near the dot, which it cannot without the image; the
/// critic trains on the same images; both export to contract 2 (the camera named, the
/// observation's layout, images shared), load through the contract checks, and are the same
/// bytes for the same seed.
#[test]
fn the_built_in_networks_learn_from_a_cameras_pixels() {
    use mulligan_learn::CameraInput;
    use mulligan_payload::pixels::Rgb8;
    use mulligan_payload::resample::Fit;

    let mut rng = Gaussian::new(77);
    let (mut episodes, mut images, mut targets) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..120 {
        let p = [(rng.uniform() * 1.6 - 0.8) as f32, (rng.uniform() * 1.6 - 0.8) as f32];
        let t = 3;
        for _ in 0..t {
            images.extend(dot_image(p[0], p[1]));
        }
        let obs = [0.5, -0.25].repeat(t);
        let actions = p.repeat(t);
        let mut rewards = vec![0.0; t];
        rewards[t - 1] = 1.0;
        episodes.push(Episode { obs, actions, rewards, terminated: true, in_d_h: vec![true; t] });
        targets.push(p);
    }
    let camera = CameraInput { name: "agentview".into(), width: 16, height: 16, fit: Fit::Resize };
    let names = vec!["ee.x".to_string(), "ee.y".to_string()];
    let data = TrainingSet::new(
        3,
        2,
        episodes
            .iter()
            .map(|e| Episode { obs: e.obs.chunks(2).flat_map(|r| [r[0], r[1], 9.0]).collect(), ..e.clone() })
            .collect(),
    )
    .unwrap()
    .select_observation(&["ee.x".into(), "ee.y".into(), "nut.x".into()], &names)
    .unwrap()
    .with_images(vec![camera.clone()], vec![images])
    .unwrap();
    assert_eq!((data.obs_dim(), data.obs_layout()), (2, Some(&names[..])));
    let cfg = ActorConfig {
        horizon: 2,
        exec_horizon: 1,
        hidden: vec![64, 64],
        time_embed: 8,
        steps: 600,
        batch: 64,
        lr: 2e-3,
        seed: 3,
        report_every: 0,
        ..Default::default()
    };
    let a = train_actor(&data, &cfg, &mut |_| {}).unwrap();
    let ccfg = CriticConfig {
        horizon: 2,
        exec_horizon: 1,
        hidden: vec![16],
        bins: 11,
        steps: 30,
        batch: 32,
        target_interval: 10,
        seed: 4,
        report_every: 0,
        ..Default::default()
    };
    let c = train_critic(&data, &ccfg, &mut |_| {}).unwrap();
    assert!(c.report.losses.iter().all(|l| l.is_finite()));
    let abytes = export_actor(&a.net, &a.spec).unwrap();
    let cbytes = export_critic(&c.net, &c.spec).unwrap();
    // Deterministic for the seed.
    let again = train_actor(&data, &ActorConfig { steps: 20, ..cfg.clone() }, &mut |_| {}).unwrap();
    let twice = train_actor(&data, &ActorConfig { steps: 20, ..cfg.clone() }, &mut |_| {}).unwrap();
    assert_eq!(export_actor(&again.net, &again.spec).unwrap(), export_actor(&twice.net, &twice.spec).unwrap());

    let rt = common::runtime();
    let opts = SessionOptions::default();
    let actor = Actor::from_bytes(&rt, &abytes, &opts, "actor").unwrap();
    let sensors = &actor.spec().sensors;
    assert_eq!((sensors.cameras.as_slice(), sensors.obs_layout.as_deref()), (&[camera][..], Some(&names[..])));
    let critic = Critic::from_bytes(&rt, &cbytes, &opts, "critic").unwrap();
    let mut policy = Policy::new(actor, Some(critic), &PolicyConfig { samples: 4, inference_steps: 10 }).unwrap();
    // Held-out dots: the chosen chunk's first action against the dot, and against the mean
    // target (what an actor blind to the image can do at best).
    let (mut err, mut blind) = (0.0f64, 0.0f64);
    let mean = [
        targets.iter().map(|t| f64::from(t[0])).sum::<f64>() / targets.len() as f64,
        targets.iter().map(|t| f64::from(t[1])).sum::<f64>() / targets.len() as f64,
    ];
    let trials = 20;
    for i in 0..trials {
        let p = [(rng.uniform() * 1.6 - 0.8) as f32, (rng.uniform() * 1.6 - 0.8) as f32];
        let px = dot_image(p[0], p[1]);
        // Channel first back to rows of RGB pixels, as a camera gives them.
        let n = 16 * 16;
        let rgb: Vec<u8> = (0..n).flat_map(|j| [px[j], px[n + j], px[2 * n + j]]).collect();
        let frame = Rgb8 { width: 16, height: 16, data: rgb };
        let d = policy.act_seeing(&[0.5, -0.25], &[("agentview", &frame)], i).unwrap();
        for k in 0..2 {
            err += (f64::from(d.executed[k]) - f64::from(p[k])).abs();
            blind += (mean[k] - f64::from(p[k])).abs();
        }
    }
    eprintln!("pixels: mean error {:.3}, blind to the image {:.3}", err / 40.0, blind / 40.0);
    assert!(err < 0.5 * blind, "mean error {:.3} against {:.3} blind to the image", err / 40.0, blind / 40.0);
}
