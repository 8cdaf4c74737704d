//! The bodies of Mulligan's fuzz targets: each takes arbitrary bytes and feeds them to one of the
//! parsers and decoders that read input from outside, and what they lead to. A target may see an
//! error; it must never see a panic, a hang or an unbounded allocation. `tests/fuzz`
//! (cargo-fuzz, nightly) runs them under libFuzzer. This crate's test replays the corpus that
//! fuzzing left in `tests/fuzz/corpus/TARGET/` on stable Rust, in the normal test suite.
//!
//! The targets:
//! - [`ros2_message`]: CDR decoding of every ROS 2 message type the Franka plugin reads, as its
//!   subscriptions decode them (a 4-byte representation header, then the CDR body), then the
//!   plugin's validation;
//! - [`operator_text`]: the operator-event texts and the reset-request JSON;
//! - [`ros2_settings`]: the `[ros2]` TOML table, checked and turned into the plugin's settings;
//! - [`planner_request`]: a planner request (JSON), run through the core's checks and, when it
//!   is small, through Sobol and the selection;
//! - [`task_output`]: what a task plugin returns (its description, a placement, an outcome),
//!   through the host's validation;
//! - [`episode_recording`]: an episode's MCAP bytes, read into training frames;
//! - [`campaign_config`]: a `campaign.toml`, checked, then stored and read back as the store does;
//! - [`campaign_summary`]: a `report/summary.json`, as `mulligan campaign compare` reads it.

use mulligan_core::select::{Outcome, SelectConfig};
use mulligan_core::space::ResetSpace;
use mulligan_core::task::{Placement, StageEvent, TaskInfo, TaskOutcome};
use mulligan_franka_ros2::msg::{self, Limits};
use ros2_client::dds::rustdds::RepresentationIdentifier;
use ros2_client::dds::rustdds::serialization::deserialize_from_cdr_with_rep_id;
use serde::de::DeserializeOwned;

/// A target's body.
pub type Target = fn(&[u8]);

/// The targets by name, as `tests/fuzz/fuzz_targets/NAME.rs` and the corpus folders name them.
pub const TARGETS: [(&str, Target); 8] = [
    ("ros2_message", ros2_message),
    ("operator_text", operator_text),
    ("ros2_settings", ros2_settings),
    ("planner_request", planner_request),
    ("task_output", task_output),
    ("episode_recording", episode_recording),
    ("campaign_config", campaign_config),
    ("campaign_summary", campaign_summary),
];

fn decode<T: DeserializeOwned>(data: &[u8]) -> Option<T> {
    let (head, body) = data.split_at_checked(4)?;
    let rep = RepresentationIdentifier::from_bytes(&head[..2]).ok()?;
    deserialize_from_cdr_with_rep_id::<T>(body, rep).ok().map(|(m, _)| m)
}

/// The first byte picks the message type; the rest is what a DDS sample would carry.
pub fn ros2_message(data: &[u8]) {
    let Some((&kind, data)) = data.split_first() else { return };
    let limits = Limits::default();
    let t = "/fuzz";
    let mut last = 0;
    match kind % 8 {
        0 => {
            if let Some(m) = decode::<msg::JointState>(data) {
                let _ = msg::validate_joint_state(t, &m, &limits);
                let _ = msg::check_order(t, &m.header, &mut last);
            }
        }
        1 => {
            if let Some(m) = decode::<msg::PoseStamped>(data) {
                let _ = msg::validate_pose(t, &m, &limits);
                let _ = msg::check_frame(t, &m.header, Some("fr3_link0"));
            }
        }
        2 => {
            if let Some(m) = decode::<msg::Twist>(data) {
                let _ = msg::validate_twist(t, &m, &limits);
            }
        }
        3 => {
            if let Some(m) = decode::<msg::Joy>(data) {
                let _ = msg::validate_joy(t, &m);
            }
        }
        4 => {
            if let Some(m) = decode::<msg::StringMsg>(data) {
                let _ = mulligan_franka_ros2::events::OperatorText::parse(&m.data);
            }
        }
        5 => {
            if let Some(m) = decode::<msg::Image>(data) {
                let _ = msg::validate_image(t, &m);
            }
        }
        6 => {
            if let Some(m) = decode::<msg::CompressedImage>(data) {
                let _ = msg::validate_compressed_image(t, &m);
            }
        }
        _ => {
            if let Some(m) = decode::<msg::FrankaRobotState>(data)
                && let Ok(mode) = msg::validate_robot_state(t, &m)
            {
                let _ = msg::robot_state_stop(mode, &m);
            }
        }
    }
}

/// An operator-event text, or a reset request.
pub fn operator_text(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(t) = mulligan_franka_ros2::events::OperatorText::parse(text) {
        // What parses prints back to the same event.
        assert_eq!(mulligan_franka_ros2::events::OperatorText::parse(&t.to_text()), Ok(t.clone()), "{text:?}");
    }
    if let Ok(r) = serde_json::from_str::<mulligan_franka_ros2::events::ResetRequest>(text) {
        let _ = r.purpose();
    }
}

/// A `[ros2]` table.
pub fn ros2_settings(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(s) = toml::from_str::<mulligan_franka_ros2::settings::Ros2Settings>(text)
        && let Ok(c) = s.franka(&["nut".to_owned(), "peg".to_owned()])
    {
        assert!(c.topics.duplicate().is_none(), "{text:?}");
        let _ = c.endpoints();
    }
}

#[derive(serde::Deserialize)]
struct PlannerRequest {
    space: ResetSpace,
    #[serde(default)]
    collected: Vec<Vec<f64>>,
    #[serde(default)]
    evaluation: Vec<Outcome>,
    #[serde(default)]
    history: Vec<Outcome>,
    config: SelectConfig,
    #[serde(default)]
    count: u32,
}

/// A planner request: the selection's inputs, and a Sobol count.
pub fn planner_request(data: &[u8]) {
    let Ok(r) = serde_json::from_slice::<PlannerRequest>(data) else { return };
    // Small requests only: the caps bound the work, but a fuzzer needs thousands of runs a second.
    if r.count <= 256 {
        let _ = mulligan_core::sobol::sobol(&r.space, r.config.seed, 0, r.count);
    }
    if r.config.candidates <= 512
        && r.config.budget <= 64
        && let Ok(plan) =
            mulligan_core::select::select_initial_states(&r.space, &r.collected, &r.evaluation, &r.history, &r.config)
    {
        assert_eq!(plan.len(), r.config.budget as usize);
        let _ = mulligan_core::select::replace_with_counterfactual(&plan, 0);
    }
}

#[derive(serde::Deserialize)]
#[serde(untagged)]
enum TaskOutput {
    Info(TaskInfo),
    Placement { info: TaskInfo, placement: Placement },
    Outcome { info: TaskInfo, events: Vec<StageEvent>, outcome: TaskOutcome },
}

/// What a task plugin returns, as JSON: a description, or one with a placement or an outcome.
pub fn task_output(data: &[u8]) {
    use mulligan_core::task::{validate_events, validate_info, validate_outcome, validate_placement};
    let Ok(out) = serde_json::from_slice::<TaskOutput>(data) else { return };
    match out {
        TaskOutput::Info(info) => {
            let _ = validate_info(&info);
        }
        TaskOutput::Placement { info, placement } => {
            if validate_info(&info).is_ok() {
                let _ = validate_placement(&info.table, &placement);
            }
        }
        TaskOutput::Outcome { info, events, outcome } => {
            if validate_info(&info).is_ok() {
                let _ = validate_events(info.stages.len(), &events);
                let _ = validate_outcome(&info, &outcome);
            }
        }
    }
}

/// An episode's recording (MCAP), read into frames; the first byte says how many frames the
/// store claims (the count the file must match).
pub fn episode_recording(data: &[u8]) {
    let Some((&frames, bytes)) = data.split_first() else { return };
    let outcome = mulligan_store::store::EpisodeOutcome {
        success: frames % 2 == 0,
        failed_stage: None,
        score: None,
        duration_s: 1.0,
        wall_duration_s: 1.0,
        frames: u64::from(frames / 2),
        human_frames: 0,
        interventions: 0,
        mcap_sha256: String::new(),
    };
    let path = std::path::Path::new("fuzz.mcap");
    let _ = mulligan_store::dataset::frames_of_recording(bytes, mulligan_store::store::EpisodeId(1), path, &outcome);
}

/// A campaign configuration. One that is accepted must come back the same when it is written out
/// as TOML and read again (the store keeps it as TOML, and a resumed campaign reads it back).
pub fn campaign_config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(config) = mulligan_campaign::config::Config::parse(text) else { return };
    let stored = toml::to_string(&config).expect("an accepted configuration serializes");
    match mulligan_campaign::config::Config::parse(&stored) {
        Ok(again) => assert_eq!(again, config, "{text:?} -> {stored:?}"),
        Err(e) => panic!("{text:?} was accepted but its stored form is not: {e}\n{stored}"),
    }
}

/// A campaign summary: checked; an accepted one agrees with itself on its configuration.
pub fn campaign_summary(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(summary) = mulligan_campaign::summary::parse(text) {
        assert_eq!(mulligan_campaign::summary::first_difference(&summary, &summary, ""), None);
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    /// Every input of the committed corpus runs through its target without a panic (the short
    /// run of the fuzz targets in the normal test suite).
    #[test]
    fn the_corpus_replays_without_a_panic() {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus");
        let mut total = 0;
        for (name, target) in super::TARGETS {
            let dir = root.join(name);
            let entries = std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
            let mut n = 0;
            for entry in entries {
                let path = entry.expect("a corpus entry").path();
                let bytes = std::fs::read(&path).expect("a corpus file");
                target(&bytes);
                n += 1;
            }
            assert!(n > 0, "{name}: an empty corpus");
            total += n;
        }
        eprintln!("{total} corpus inputs replayed");
    }

    /// The short fuzz run of the normal test suite (stable Rust, no coverage guidance): for each
    /// target, seeded random mutations of its corpus (bits flipped, bytes set, inserted and
    /// deleted, a cut, a slice repeated), each run through the target. The same inputs every
    /// run; `cargo xtask fuzz` is the real, coverage-guided fuzzing.
    #[test]
    fn seeded_mutations_of_the_corpus_run_without_a_panic() {
        const PER_TARGET: usize = 5000;
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus");
        let mut rng = mulligan_core::rng::SplitMix64::new(20261217);
        for (name, target) in super::TARGETS {
            let mut files: Vec<PathBuf> = std::fs::read_dir(root.join(name))
                .expect("a corpus folder")
                .map(|e| e.expect("an entry").path())
                .collect();
            files.sort();
            for _ in 0..PER_TARGET {
                let mut input = std::fs::read(&files[rng.below(files.len() as u64) as usize]).expect("a corpus file");
                for _ in 0..=rng.below(4) {
                    mutate(&mut input, &mut rng);
                }
                target(&input);
            }
        }
    }

    fn mutate(input: &mut Vec<u8>, rng: &mut mulligan_core::rng::SplitMix64) {
        let at = |rng: &mut mulligan_core::rng::SplitMix64, len: usize| rng.below(len.max(1) as u64) as usize;
        let byte = |rng: &mut mulligan_core::rng::SplitMix64| rng.below(256) as u8;
        match rng.below(6) {
            0 if !input.is_empty() => {
                let i = at(rng, input.len());
                input[i] ^= 1 << rng.below(8);
            }
            1 if !input.is_empty() => {
                let i = at(rng, input.len());
                // Bytes that matter to parsers more often than not.
                input[i] = [0, 0xff, 0x7f, 0x80, b'"', b'[', b'=', b'\n', byte(rng)][rng.below(9) as usize];
            }
            2 => {
                let i = at(rng, input.len() + 1);
                let b = byte(rng);
                input.insert(i.min(input.len()), b);
            }
            3 if !input.is_empty() => {
                let i = at(rng, input.len());
                input.remove(i);
            }
            4 => {
                let i = at(rng, input.len() + 1);
                input.truncate(i);
            }
            _ if !input.is_empty() => {
                let (i, n) = (at(rng, input.len()), 1 + rng.below(16) as usize);
                let slice: Vec<u8> = input[i..(i + n).min(input.len())].to_vec();
                let j = at(rng, input.len());
                input.splice(j..j, slice);
            }
            _ => input.push(byte(rng)),
        }
    }
}
