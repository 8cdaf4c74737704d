//! Control-loop timing through ROS 2: the plugin at 50 Hz control steps executing 5-step chunks
//! (10 Hz chunk queries) against a robot peer (its own RustDDS participant, loopback) publishing
//! the robot state at 1 kHz. Prints loop-period jitter (step and chunk periods) and
//! state-to-command latency (the `header.stamp` of the state the command's observation came
//! from → the command's arrival at the peer), p50 / p99.
//!
//! `cargo bench -p mulligan-franka-ros2 -- [--seconds 10]`

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mulligan_core::task::{PlacedObject, Placement, Pose};
use mulligan_franka_ros2::events::{OperatorText, ResetRequest};
use mulligan_franka_ros2::msg::{self, Header, JointState, PoseStamped, StringMsg, types};
use mulligan_franka_ros2::transport::Transport;
use mulligan_franka_ros2::{DdsConfig, FrankaConfig, FrankaRos2};
use mulligan_robot::{Action, EpisodePurpose, Robot};

const DOMAIN: u16 = 190;

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// The robot: state at 1 kHz, confirms resets, timestamps the commands it receives.
fn robot_peer(stop: Arc<AtomicBool>, received: Arc<Mutex<HashMap<u64, u64>>>) {
    let config = FrankaConfig::new(DdsConfig::loopback(DOMAIN));
    let t = config.topics.clone();
    let q = config.qos;
    let mut tr = Transport::new(&DdsConfig { node_name: "bench_robot".into(), ..DdsConfig::loopback(DOMAIN) })
        .expect("peer transport");
    let ee = tr.publisher::<PoseStamped>(&t.ee_pose, types::POSE_STAMPED, q.ee_pose.profile()).expect("pub");
    let grip =
        tr.publisher::<JointState>(&t.gripper_state, types::JOINT_STATE, q.gripper_state.profile()).expect("pub");
    let events =
        tr.publisher::<StringMsg>(&t.operator_events, types::STRING, q.operator_events.profile()).expect("pub");
    let targets =
        tr.subscription::<PoseStamped>(&t.ee_target, types::POSE_STAMPED, q.ee_target.profile()).expect("sub");
    let resets = tr.subscription::<StringMsg>(&t.reset_request, types::STRING, q.reset_request.profile()).expect("sub");
    let period = Duration::from_millis(1);
    let mut next = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        let h = Header { stamp: msg::now_stamp(), frame_id: "fr3_link0".into() };
        let _ =
            ee.publish(PoseStamped { header: h.clone(), position: [0.4, 0.0, 0.3], orientation: [0.0, 0.0, 0.0, 1.0] });
        let _ = grip.publish(JointState {
            header: h,
            name: vec!["f1".into(), "f2".into()],
            position: vec![0.04, 0.04],
            ..Default::default()
        });
        while let Ok(Some((r, _))) = resets.take() {
            if let Ok(req) = serde_json::from_str::<ResetRequest>(&r.data) {
                let _ = events.publish(StringMsg { data: OperatorText::ResetConfirmed(req.episode).to_text() });
            }
        }
        while let Ok(Some((m, _))) = targets.take() {
            let now = msg::stamp_nanos(msg::now_stamp());
            received.lock().unwrap().insert(msg::stamp_nanos(m.header.stamp), now);
        }
        next += period;
        // Busy-wait the last 200 µs: a 1 kHz publisher needs better than sleep's granularity.
        loop {
            let now = Instant::now();
            if now >= next {
                break;
            }
            if next - now > Duration::from_micros(200) {
                std::thread::sleep(next - now - Duration::from_micros(200));
            } else {
                std::hint::spin_loop();
            }
        }
        // While targets arrive only every 20 ms, also poll them often enough between states.
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seconds: f64 = args
        .iter()
        .position(|a| a == "--seconds")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(10.0);
    let stop = Arc::new(AtomicBool::new(false));
    let received = Arc::new(Mutex::new(HashMap::new()));
    let peer = {
        let (stop, received) = (stop.clone(), received.clone());
        std::thread::spawn(move || robot_peer(stop, received))
    };
    let mut config = FrankaConfig::new(DdsConfig::loopback(DOMAIN));
    config.control_period = Duration::from_millis(20);
    config.reset_timeout = Duration::from_secs(30);
    let mut robot = FrankaRos2::new(config).expect("plugin");
    let placement = Placement {
        objects: vec![PlacedObject {
            name: "nut".into(),
            kind: "square-nut".into(),
            pose: Pose { x: 0.0, y: 0.0, z: 0.0, yaw: 0.0 },
            height: 0.01,
            outlines: Vec::new(),
        }],
    };
    robot.reset(&placement, EpisodePurpose::Evaluation).expect("reset");
    let chunk = vec![Action { delta_pos: [0.001, 0.0, 0.0], delta_rot: [0.0; 3], gripper: -1.0 }; 5];
    let mut step_ends = Vec::new();
    let mut chunk_starts = Vec::new();
    let mut basis: Vec<(u64, u64)> = Vec::new();
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        chunk_starts.push(Instant::now());
        for a in &chunk {
            robot.step(Some(a)).expect("step");
            step_ends.push(Instant::now());
            if let Some(t) = robot.last_timing() {
                basis.push((msg::stamp_nanos(t.command_stamp), msg::stamp_nanos(t.state_stamp)));
            }
            let _ = robot.take_records();
        }
    }
    let overruns = robot.overruns();
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    drop(robot);
    let _ = peer.join();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let mut step_jitter: Vec<f64> = step_ends.windows(2).map(|w| (ms(w[1] - w[0]) - 20.0).abs()).collect();
    let mut chunk_jitter: Vec<f64> = chunk_starts.windows(2).map(|w| (ms(w[1] - w[0]) - 100.0).abs()).collect();
    let rx = received.lock().unwrap();
    let mut latency: Vec<f64> = basis
        .iter()
        .skip(1) // the first command's observation is the reset's
        .filter_map(|(cmd, state)| rx.get(cmd).map(|at| (*at as f64 - *state as f64) / 1e6))
        .collect();
    let lost = basis.len().saturating_sub(1) - latency.len();
    println!(
        "control loop through ROS 2 (RustDDS, loopback): {seconds:.0} s, 50 Hz steps, 5-step chunks (10 Hz queries), state at 1 kHz"
    );
    println!(
        "  steps {}, chunks {}, overruns {overruns}, commands not seen by the peer {lost}",
        step_ends.len(),
        chunk_starts.len()
    );
    println!(
        "  step period jitter   |T - 20 ms|:  p50 {:.3} ms  p99 {:.3} ms",
        pct(&mut step_jitter, 0.5),
        pct(&mut step_jitter, 0.99)
    );
    println!(
        "  chunk period jitter  |T - 100 ms|: p50 {:.3} ms  p99 {:.3} ms",
        pct(&mut chunk_jitter, 0.5),
        pct(&mut chunk_jitter, 0.99)
    );
    println!(
        "  state-to-command latency (state stamp → command at the robot): p50 {:.3} ms  p99 {:.3} ms",
        pct(&mut latency, 0.5),
        pct(&mut latency, 0.99)
    );
}
