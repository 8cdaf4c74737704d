//! External trainers: the round's data and manifest are written, the command runs, and what it
//! returns is checked against the contract — with a Rust-side fake (copying models this crate
//! exported) and a Python trainer that writes its models with the `onnx` package.

mod common;

use std::path::Path;
use std::time::Duration;

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_learn::contract::Dims;
use mulligan_learn::ddim::DdimConfig;
use mulligan_learn::external::{ExternalError, ExternalJob, run_external};
use mulligan_learn::nn::{ActorNet, ActorShape, CriticNet, CriticShape, Standardize};
use mulligan_learn::onnx::{export_actor, export_critic};
use mulligan_learn::{Actor, ActorSpec, Critic, CriticSpec, Policy, PolicyConfig, SessionOptions};
use mulligan_store::store::NewEpisode;
use mulligan_store::{Outcome, Record, Recorder, RecorderOptions, Store};
use serde_json::json;

const O: usize = 3;
const A: usize = 2;

fn store(dir: &Path) -> Store {
    let mut store = Store::open(dir.join("campaign.sqlite")).unwrap();
    let arm = store.add_arm("ours", "mulligan", &json!({})).unwrap();
    let round = store.add_round(0, "base").unwrap();
    for (i, (purpose, source, success)) in [
        (EpisodePurpose::Demo, FrameSource::Human, true),
        (EpisodePurpose::Demo, FrameSource::Human, true),
        (EpisodePurpose::Collection, FrameSource::Policy, false),
    ]
    .into_iter()
    .enumerate()
    {
        let ep = NewEpisode {
            round,
            arm,
            purpose,
            pick: None,
            block: None,
            initial_state: json!({"x": i}),
            mcap_path: dir.join(format!("ep-{i}.mcap")).to_string_lossy().into_owned(),
        };
        let mut rec = Recorder::start(&mut store, &ep, "synthetic", "0.1.0", &RecorderOptions::default()).unwrap();
        for step in 0..5u64 {
            let t = step * 50_000_000;
            rec.record(t, Record::Observation { step, values: vec![step as f64, i as f64, 0.5] }).unwrap();
            rec.record(t, Record::Action { step, source, values: vec![0.1 * step as f64, -0.2] }).unwrap();
        }
        rec.finish(&mut store, &Outcome { success, failed_stage: None, score: None, duration_s: 0.25 }).unwrap();
    }
    store
}

fn models(dir: &Path, act_dim: usize) -> (Vec<u8>, Vec<u8>) {
    let dims = Dims { obs_dim: O, act_dim, horizon: 4, exec_horizon: 2 };
    let norm = |n| Standardize { mean: vec![0.0; n], inv_std: vec![1.0; n] };
    let actor = ActorNet::new(
        ActorShape { obs_dim: O, act_dim, horizon: 4, time_embed: 8, hidden: vec![16], cameras: vec![] },
        norm(O),
        &DdimConfig::default(),
        1,
    )
    .unwrap();
    let spec = ActorSpec {
        dims,
        sensors: Default::default(),
        scheduler: DdimConfig::default(),
        action_low: vec![-1.0; act_dim],
        action_high: vec![1.0; act_dim],
    };
    let shape = CriticShape {
        obs_dim: O,
        act_dim,
        exec_horizon: 2,
        hidden: vec![16],
        bins: 11,
        v_min: 0.0,
        v_max: 1.0,
        cameras: vec![],
    };
    let critic = CriticNet::new(shape, norm(O), norm(2 * act_dim), 2).unwrap();
    let (a, c) = (
        export_actor(&actor, &spec).unwrap(),
        export_critic(&critic, &CriticSpec { dims, sensors: Default::default() }).unwrap(),
    );
    std::fs::write(dir.join("actor.onnx"), &a).unwrap();
    std::fs::write(dir.join("critic.onnx"), &c).unwrap();
    (a, c)
}

fn job(command: String) -> ExternalJob {
    ExternalJob {
        command,
        round: 1,
        seed: 7,
        horizon: 4,
        exec_horizon: 2,
        critic: true,
        timeout: Duration::from_secs(120),
    }
}

#[test]
fn copied_models_are_validated() {
    let dir = tempfile::tempdir().unwrap();
    let store = store(dir.path());
    let good = dir.path().join("good");
    std::fs::create_dir(&good).unwrap();
    models(&good, A);
    let cp = |src: &Path| format!("cp '{0}/actor.onnx' actor.onnx && cp '{0}/critic.onnx' critic.onnx", src.display());
    let out = run_external(&store, &store.episodes().unwrap(), &dir.path().join("r1"), &job(cp(&good))).unwrap();
    assert_eq!(out.actor.dims, Dims { obs_dim: O, act_dim: A, horizon: 4, exec_horizon: 2 });
    assert!(out.critic.is_some());
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&out.manifest_path).unwrap()).unwrap();
    assert_eq!(
        (m["format"].as_str(), m["round"].as_u64(), m["seed"].as_u64()),
        (Some("mulligan-train"), Some(1), Some(7))
    );
    assert_eq!((m["frames"].as_u64(), m["d_h_frames"].as_u64(), m["episodes"].as_u64()), (Some(15), Some(10), Some(3)));
    assert_eq!((m["observation_dim"].as_u64(), m["action_dim"].as_u64()), (Some(3), Some(2)));
    assert!(Path::new(m["data_manifest"].as_str().unwrap()).is_file());

    // Models of another action size: refused, naming the field.
    let wrong = dir.path().join("wrong");
    std::fs::create_dir(&wrong).unwrap();
    models(&wrong, 3);
    match run_external(&store, &store.episodes().unwrap(), &dir.path().join("r2"), &job(cp(&wrong))).unwrap_err() {
        ExternalError::Contract { model: "actor", source, .. } => assert_eq!(source.field, "metadata mulligan.act_dim"),
        other => panic!("{other}"),
    }
    // A failing command, one that writes nothing, and one that writes junk.
    let err = run_external(
        &store,
        &store.episodes().unwrap(),
        &dir.path().join("r3"),
        &job("echo training >&2; exit 3".into()),
    )
    .unwrap_err();
    assert!(matches!(&err, ExternalError::Command { log_tail, .. } if log_tail.contains("training")), "{err}");
    let err =
        run_external(&store, &store.episodes().unwrap(), &dir.path().join("r4"), &job("true".into())).unwrap_err();
    assert!(matches!(err, ExternalError::Missing { model: "actor", .. }), "{err}");
    let err = run_external(
        &store,
        &store.episodes().unwrap(),
        &dir.path().join("r5"),
        &job(format!("{} && echo junk > critic.onnx", cp(&good))),
    )
    .unwrap_err();
    assert!(matches!(err, ExternalError::Onnx(_)), "{err}");
    // An actor-only round does not need a critic.
    let only = ExternalJob { critic: false, ..job(format!("cp '{}/actor.onnx' actor.onnx", good.display())) };
    assert!(run_external(&store, &store.episodes().unwrap(), &dir.path().join("r6"), &only).unwrap().critic.is_none());
}

#[test]
fn python_trainer_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let store = store(dir.path());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/fake_trainer.py");
    let cmd = format!("'{}' '{}'", common::python().display(), script.display());
    let out = run_external(&store, &store.episodes().unwrap(), &dir.path().join("r1"), &job(cmd.clone())).unwrap();
    // What it returned deploys: best-of-N through ONNX Runtime.
    let rt = common::runtime();
    let opts = SessionOptions::default();
    let actor = Actor::load(&rt, &out.actor_path, &opts).unwrap();
    let (cpath, _) = out.critic.clone().unwrap();
    let critic = Critic::load(&rt, &cpath, &opts).unwrap();
    let mut p = Policy::new(actor, Some(critic), &PolicyConfig { samples: 4, inference_steps: 8 }).unwrap();
    let d = p.act(&[0.0, 1.0, 0.5], 3).unwrap();
    assert_eq!(d.executed.len(), 2 * A);
    // The same trainer breaking one metadata field is refused, naming it.
    let broken = format!("{cmd} --break=mulligan.beta_schedule=cosine");
    match run_external(&store, &store.episodes().unwrap(), &dir.path().join("r2"), &job(broken)).unwrap_err() {
        ExternalError::Contract { model: "actor", source, .. } => {
            assert_eq!(source.field, "metadata mulligan.beta_schedule")
        }
        other => panic!("{other}"),
    }
}

#[test]
fn training_set_from_the_store() {
    let dir = tempfile::tempdir().unwrap();
    let store = store(dir.path());
    let data = mulligan_learn::data::TrainingSet::from_store(&store).unwrap();
    assert_eq!((data.obs_dim(), data.act_dim(), data.frames(), data.d_h_frames()), (O, A, 15, 10));
    let eps = data.episodes();
    assert_eq!(eps.len(), 3);
    // Sparse reward at the last frame of a success, which terminates; the failure is truncated.
    assert_eq!(eps[0].rewards, [0.0, 0.0, 0.0, 0.0, 1.0]);
    assert!(eps[0].terminated && !eps[2].terminated);
    assert_eq!(eps[2].rewards, [0.0; 5]);
    assert!(eps[2].in_d_h.iter().all(|b| !b));
    assert_eq!(&eps[1].obs[3..6], [1.0, 1.0, 0.5]);
    // Chunks for the actor come from D_h only; the critic sees every frame.
    assert_eq!(data.bc_samples(4).len, 10);
    assert_eq!(data.critic_samples(2).len, 15);
    let targets = mulligan_learn::train::lambda_targets(&data, &[0.5; 15], 0.9, 2, 0.0).unwrap();
    // λ = 0: one chunk target. Episode 0, frame 4 (last chunk, terminal): r = 1.
    assert!((targets[4] - 1.0).abs() < 1e-12);
    // Frame 3: chunk 3..5 holds the reward at its second step: 0.9 · 1, then terminal.
    assert!((targets[3] - 0.9).abs() < 1e-12);
    // Frame 0: no reward in 0..2, bootstrap γ² V(s_2) = 0.81 · 0.5.
    assert!((targets[0] - 0.405).abs() < 1e-12);
    // The failure's last chunk is truncated: it bootstraps from V at the last frame.
    assert!((targets[10 + 4] - 0.9 * 0.5).abs() < 1e-12);
}
