//! Contract-2 models that see cameras, through the whole path a frame takes: the Python script
//! `tests/python/camera_models.py` writes an actor (two cameras, one resized, one centre-cropped)
//! and a critic (one of them) with the `onnx` package and computes their outputs with
//! onnxruntime-python on frames fitted by Pillow; here the same frames go through
//! [`Policy`]'s fitting and ONNX Runtime, and the outputs must agree. Then the errors: a missing
//! camera, a frame too small for its crop, and a policy taking part of the observation by name.

mod common;

use std::path::Path;

use mulligan_learn::{Actor, Critic, Policy, PolicyConfig, PolicyError, SessionOptions};
use mulligan_payload::pixels::Rgb8;

/// Camera `k`'s frame, by the rule `camera_models.py` uses.
fn frame(k: u64, w: u32, h: u32) -> Rgb8 {
    let data = (0..u64::from(w * h * 3)).map(|i| (((i + 1000 * k) * 2_654_435_761) >> 7) as u8).collect();
    Rgb8 { width: w, height: h, data }
}

fn write_models(dir: &Path, shared: bool) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/camera_models.py");
    let mut cmd = std::process::Command::new(common::python());
    cmd.arg(&script).arg(dir);
    if shared {
        cmd.arg("--shared");
    }
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f32> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
}

fn close(got: &[f32], want: &[f32], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= 1e-5 * (1.0 + w.abs()), "{what}[{i}]: {g} against onnxruntime-python's {w}");
    }
}

#[test]
fn camera_models_give_onnxruntime_pythons_outputs_from_the_same_frames() {
    let rt = common::runtime();
    for shared in [false, true] {
        let tmp = tempfile::tempdir().unwrap();
        let want = write_models(tmp.path(), shared);
        let size = |name: &str| {
            let s = want["sizes"][name].as_array().unwrap();
            (s[0].as_u64().unwrap() as u32, s[1].as_u64().unwrap() as u32)
        };
        let ((aw, ah), (ew, eh)) = (size("agentview"), size("eye_in_hand"));
        let (agent, wrist) = (frame(0, aw, ah), frame(1, ew, eh));
        let frames = [("eye_in_hand", &wrist), ("agentview", &agent)];
        let options = SessionOptions::default();
        let mut actor = Actor::load(&rt, &tmp.path().join("actor.onnx"), &options).unwrap();
        assert_eq!(actor.spec().sensors.cameras.len(), 2);
        let t: Vec<i64> = want["t"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
        actor.set_frames(&frames, t.len()).unwrap();
        let noise = actor.predict_noise(&floats(&want["obs"]), &floats(&want["x"]), &t).unwrap();
        close(&noise, &floats(&want["noise"]), &format!("noise (shared {shared})"));
        let mut critic = Critic::load(&rt, &tmp.path().join("critic.onnx"), &options).unwrap();
        critic.set_frames(&frames, t.len()).unwrap();
        let q = critic.q(&floats(&want["obs"]), &floats(&want["action"])).unwrap();
        close(&q, &floats(&want["q"]), &format!("q (shared {shared})"));

        // The whole decision: deterministic for a seed, and the frames matter.
        let mut policy = Policy::new(actor, Some(critic), &PolicyConfig { samples: 4, inference_steps: 3 }).unwrap();
        let names: Vec<&str> = policy.cameras().iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["agentview", "eye_in_hand"]);
        let obs = [0.2, -0.1];
        let a = policy.act_seeing(&obs, &frames, 5).unwrap();
        assert_eq!(a, policy.act_seeing(&obs, &frames, 5).unwrap());
        let other = frame(2, aw, ah);
        let b = policy.act_seeing(&obs, &[("eye_in_hand", &wrist), ("agentview", &other)], 5).unwrap();
        assert_ne!(a.samples, b.samples, "another agentview frame must change the actions");

        // A camera not given, a frame too small for the crop: errors naming the camera.
        match policy.act_seeing(&obs, &[("agentview", &agent)], 5) {
            Err(PolicyError::Camera { camera, problem }) => {
                assert_eq!(camera, "eye_in_hand");
                assert!(problem.contains("no frame"), "{problem}");
            }
            other => panic!("expected a camera error, got {other:?}"),
        }
        let tiny = frame(1, 3, 3);
        match policy.act_seeing(&obs, &[("agentview", &agent), ("eye_in_hand", &tiny)], 5) {
            Err(PolicyError::Camera { camera, problem }) => {
                assert_eq!(camera, "eye_in_hand");
                assert!(problem.contains("crop 4×4 out of a 3×3"), "{problem}");
            }
            other => panic!("expected a camera error, got {other:?}"),
        }
        assert!(matches!(policy.act(&obs, 5), Err(PolicyError::Camera { .. })));

        // The model names its observation values; the robot's layout is searched by name.
        let layout: Vec<String> = ["ee.y", "gripper.width", "ee.x"].iter().map(|s| s.to_string()).collect();
        assert_eq!(policy.observation_indices(&layout).unwrap(), [2, 1]);
        let e = policy.observation_indices(&layout[..2]).unwrap_err().to_string();
        assert!(e.contains("`ee.x`"), "{e}");
        // Bound to that robot, a decision takes the named values from its whole observation.
        assert!(policy.on_robot(&layout[..2]).is_err());
        policy.on_robot(&layout).unwrap();
        let robot_obs = [7.0, f64::from(obs[1]), f64::from(obs[0])];
        assert_eq!(policy.act_on_robot(&robot_obs, &frames, 5).unwrap(), a);
        let e = policy.act_on_robot(&robot_obs[..2], &frames, 5).unwrap_err().to_string();
        assert!(e.contains("has 2 values, its layout 3"), "{e}");
    }
}
