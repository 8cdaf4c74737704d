//! Episode recorder: a deterministic episode is recorded, then read back by the Rust `mcap`
//! reader and by the Python `mcap` + `mcap-ros2-support` packages (interop), and checked against
//! the store row (frame counts, sha256). Also: back-pressure accounting, errors that leave
//! nothing behind, and reading a file whose writer never finished.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use mulligan_core::episode::{EpisodeKind, EpisodePurpose, FrameSource};
use mulligan_store::cdr::{CompressedImage, Header, Image, JointState, PoseStamped, Time};
use mulligan_store::recorder::{Camera, RecordError, StageEventKind, TOPIC_NAMES, file_sha256};
use mulligan_store::store::{ArmId, EpisodeStatus, NewEpisode, RoundId};
use mulligan_store::{Outcome, Record, Recorder, RecorderOptions, Store};
use serde_json::{Value, json};

mod common;

const STEPS: u64 = 40;
const JOINTS_PER_STEP: u64 = 3;
const STEP_NS: u64 = 50_000_000;

/// Per topic, the (log time, decoded value) of every message, in order.
type Expected = BTreeMap<&'static str, Vec<(u64, Value)>>;
/// Per topic, the (log time, sequence, message encoding, bytes) of every message read.
type Messages = BTreeMap<String, Vec<(u64, u32, String, Vec<u8>)>>;

struct Campaign {
    dir: tempfile::TempDir,
    store: Store,
    arm: ArmId,
    round: RoundId,
}

fn campaign() -> Campaign {
    let dir = tempfile::tempdir().unwrap();
    let mut store = Store::open(dir.path().join("campaign.sqlite")).unwrap();
    store.init_campaign("c", "square_narrow", &json!({})).unwrap();
    let arm = store.add_arm("ours", "mulligan", &json!({})).unwrap();
    let round = store.add_round(1, "").unwrap();
    Campaign { dir, store, arm, round }
}

fn new_episode(c: &Campaign, name: &str) -> NewEpisode {
    NewEpisode {
        round: c.round,
        arm: c.arm,
        purpose: EpisodePurpose::Collection,
        pick: None,
        block: None,
        initial_state: json!({"x": 0.125, "theta": -1.5}),
        mcap_path: c.dir.path().join(format!("{name}.mcap")).to_string_lossy().into_owned(),
    }
}

fn joint_state(k: u64) -> JointState {
    let t = k * STEP_NS / JOINTS_PER_STEP;
    JointState {
        header: Header {
            stamp: Time::from_nanos(t),
            frame_id: if k.is_multiple_of(2) { "base".into() } else { "".into() },
        },
        name: vec!["joint1".into(), "j2".into(), "finger_joint_long_name".into()],
        position: vec![k as f64 * 0.5, -0.25, 1e-3],
        velocity: if k.is_multiple_of(3) { vec![] } else { vec![0.75, 1.0, -2.0] },
        effort: vec![f64::from(k as u32) / 8.0],
    }
}

fn gripper_command(step: u64) -> JointState {
    JointState {
        header: Header { stamp: Time::from_nanos(step * STEP_NS), frame_id: String::new() },
        name: vec!["gripper".into()],
        position: vec![if step < 20 { 0.08 } else { 0.0 }],
        velocity: vec![],
        effort: vec![20.0],
    }
}

/// Records the sample episode (a correction: steps 10..20 are human); returns what a reader
/// must find, per topic, as (log_time, decoded value).
fn record_sample(c: &mut Campaign, name: &str, options: &RecorderOptions) -> (Recorder, Expected) {
    let mut expect = Expected::new();
    let e = new_episode(c, name);
    let mut rec = Recorder::start(&mut c.store, &e, "square_narrow", "0.3.1", options).unwrap();
    expect.entry("/mulligan/header").or_default().push((
        0,
        json!({"task": "square_narrow", "plugin_version": "0.3.1", "initial_state": {"x": 0.125, "theta": -1.5},
               "arm_label": "ours", "episode_id": rec.episode().0, "purpose": "collection"}),
    ));
    let mut put = |rec: &mut Recorder, t: u64, r: Record, topic: &'static str, v: Value| {
        rec.record(t, r).unwrap();
        expect.entry(topic).or_default().push((t, v));
    };
    for step in 0..STEPS {
        let t = step * STEP_NS;
        for j in 0..JOINTS_PER_STEP {
            let k = step * JOINTS_PER_STEP + j;
            let js = joint_state(k);
            let v = json!({"sec": js.header.stamp.sec, "nanosec": js.header.stamp.nanosec, "frame_id": js.header.frame_id,
                           "name": js.name, "position": js.position, "velocity": js.velocity, "effort": js.effort});
            put(&mut rec, t + j, Record::JointState(js), "/robot/joint_states", v);
        }
        let pose = PoseStamped {
            header: Header { stamp: Time::from_nanos(t), frame_id: "world".into() },
            position: [step as f64, 0.5, -0.5],
            orientation: [0.0, 0.0, 0.0, 1.0],
        };
        put(
            &mut rec,
            t,
            Record::Pose(pose),
            "/robot/ee_pose",
            json!({"sec": (t / 1_000_000_000), "nanosec": (t % 1_000_000_000), "frame_id": "world",
                   "position": [step as f64, 0.5, -0.5], "orientation": [0.0, 0.0, 0.0, 1.0]}),
        );
        // Commands: the end-effector target (every step) and the gripper (every other step).
        let target = PoseStamped {
            header: Header { stamp: Time::from_nanos(t), frame_id: "base".into() },
            position: [0.25 + step as f64 * 1e-3, -0.125, 0.5],
            orientation: [1.0, 0.0, 0.0, 0.0],
        };
        put(
            &mut rec,
            t,
            Record::PoseCommand(target),
            "/robot/command/ee_pose",
            json!({"sec": (t / 1_000_000_000), "nanosec": (t % 1_000_000_000), "frame_id": "base",
                   "position": [0.25 + step as f64 * 1e-3, -0.125, 0.5], "orientation": [1.0, 0.0, 0.0, 0.0]}),
        );
        if step % 2 == 0 {
            let g = gripper_command(step);
            let v = json!({"sec": g.header.stamp.sec, "nanosec": g.header.stamp.nanosec, "frame_id": "",
                           "name": ["gripper"], "position": g.position, "velocity": [], "effort": [20.0]});
            put(&mut rec, t, Record::GripperCommand(g), "/robot/command/gripper", v);
        }
        let obs = vec![step as f64 / 4.0, -(step as f64), 3.0e10];
        put(
            &mut rec,
            t,
            Record::Observation { step, values: obs.clone() },
            "/mulligan/observation",
            json!({"step": step, "values": obs}),
        );
        if step == 10 || step == 20 {
            let event = if step == 10 { "start" } else { "stop" };
            put(
                &mut rec,
                t,
                Record::Intervention { step, start: step == 10 },
                "/mulligan/intervention",
                json!({"step": step, "event": event}),
            );
        }
        if step == 30 {
            put(
                &mut rec,
                t,
                Record::Counterfactual { step, note: "from here".into() },
                "/mulligan/counterfactual",
                json!({"step": step, "note": "from here"}),
            );
        }
        if step % 5 == 0 && !(10..20).contains(&step) {
            let chunk = vec![vec![0.5, step as f64], vec![0.25, -1.0]];
            let scores = vec![0.125, 0.875, 0.5];
            put(
                &mut rec,
                t,
                Record::ActionChunk { step, chunk: chunk.clone(), bon_scores: scores.clone(), chosen: 1 },
                "/mulligan/action_chunk",
                json!({"step": step, "chunk": chunk, "bon_scores": scores, "chosen": 1}),
            );
        }
        if step % 13 == 0 {
            let (stage, event) = ("reach", if step == 0 { StageEventKind::Enter } else { StageEventKind::Complete });
            let ev = if step == 0 { "enter" } else { "complete" };
            put(
                &mut rec,
                t,
                Record::Stage { step, stage: stage.into(), event },
                "/mulligan/stage",
                json!({"step": step, "stage": stage, "event": ev}),
            );
        }
        if step % 10 == 3 {
            for (camera, cam) in options.cameras.iter().enumerate() {
                let header = Header { stamp: Time::from_nanos(t), frame_id: cam.name.clone() };
                let data: Vec<u8> = (0..36u64).map(|i| ((i * 7 + step + camera as u64) % 256) as u8).collect();
                let (record, value) = if cam.compressed {
                    let v = json!({"sec": 0, "nanosec": t, "frame_id": cam.name, "format": "jpeg", "data": data});
                    (
                        Record::CompressedImage {
                            camera,
                            image: CompressedImage { header, format: "jpeg".into(), data },
                        },
                        v,
                    )
                } else {
                    let v = json!({"sec": 0, "nanosec": t, "frame_id": cam.name, "height": 3, "width": 4,
                                   "encoding": "rgb8", "is_bigendian": 0, "step": 12, "data": data});
                    let image = Image {
                        header,
                        height: 3,
                        width: 4,
                        encoding: "rgb8".into(),
                        is_bigendian: false,
                        step: 12,
                        data,
                    };
                    (Record::Image { camera, image }, v)
                };
                let topic: &'static str = Box::leak(cam.topic().into_boxed_str());
                put(&mut rec, t, record, topic, v_fix(value, t));
            }
        }
        let source = if (10..20).contains(&step) { FrameSource::Human } else { FrameSource::Policy };
        let action = vec![step as f64 * 0.125, 1.0];
        put(
            &mut rec,
            t,
            Record::Action { step, source, values: action.clone() },
            "/mulligan/action",
            json!({"step": step, "source": source.as_str(), "values": action}),
        );
    }
    (rec, expect)
}

/// Splits `nanosec` of an expected image value into sec + nanosec.
fn v_fix(mut v: Value, t: u64) -> Value {
    v["sec"] = json!(t / 1_000_000_000);
    v["nanosec"] = json!(t % 1_000_000_000);
    v
}

fn cameras() -> Vec<Camera> {
    vec![Camera { name: "wrist".into(), compressed: false }, Camera { name: "front".into(), compressed: true }]
}

fn outcome() -> Outcome {
    Outcome { success: true, failed_stage: None, score: Some(1.0), duration_s: STEPS as f64 * 0.05 }
}

/// Reads every message with the Rust reader: topic → [(log_time, sequence, encoding, bytes)].
fn read_all(path: &Path) -> Messages {
    let bytes = std::fs::read(path).unwrap();
    let mut out = Messages::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        out.entry(m.channel.topic.clone()).or_default().push((
            m.log_time,
            m.sequence,
            m.channel.message_encoding.clone(),
            m.data.into_owned(),
        ));
    }
    out
}

#[test]
fn records_an_episode_that_the_rust_reader_decodes() {
    let mut c = campaign();
    let (rec, expect) = record_sample(&mut c, "e1", &RecorderOptions { cameras: cameras(), ..Default::default() });
    let path = rec.path().to_path_buf();
    let r = rec.finish(&mut c.store, &outcome()).unwrap();
    assert_eq!(r.kind, EpisodeKind::Correction);
    assert_eq!((r.frames, r.human_frames, r.interventions), (STEPS, 10, 1));
    assert_eq!(r.backpressure.sent, expect.values().map(|v| v.len() as u64).sum::<u64>() - 1);
    let (sha, bytes) = file_sha256(&path).unwrap();
    assert_eq!((sha.as_str(), bytes), (r.sha256.as_str(), r.bytes));

    let ep = c.store.episode(r.episode).unwrap();
    assert_eq!(ep.status, EpisodeStatus::Finished);
    let fin = ep.finished.unwrap();
    assert_eq!(fin.outcome.mcap_sha256, sha);
    assert_eq!((fin.outcome.frames, fin.outcome.human_frames, fin.outcome.interventions), (STEPS, 10, 1));
    assert_eq!(fin.kind, EpisodeKind::Correction);

    let got = read_all(&path);
    assert_eq!(r.topics.len(), TOPIC_NAMES.len() + 2);
    assert_eq!(r.topics[TOPIC_NAMES.len()..], ["/camera/wrist/image_raw", "/camera/front/image_raw/compressed"]);
    assert_eq!(got.len(), r.topics.len());
    for (i, topic) in r.topics.iter().enumerate() {
        let want = &expect[topic.as_str()];
        let have = &got[topic];
        assert_eq!(have.len(), want.len(), "{topic}");
        assert_eq!(r.messages[i], want.len() as u64, "{topic}");
        for (k, ((t, seq, enc, data), (wt, wv))) in have.iter().zip(want).enumerate() {
            assert_eq!((*t, *seq as usize), (*wt, k), "{topic}");
            if enc == "json" {
                let v: Value = serde_json::from_slice(data).unwrap();
                assert_eq!(&v, wv, "{topic}[{k}]");
            } else {
                assert_eq!(enc, "cdr");
                assert_eq!(&data[..4], &[0, 1, 0, 0]);
            }
        }
    }
    // The CDR bytes of joint states are exactly the encoder's.
    for (k, (_, _, _, data)) in got["/robot/joint_states"].iter().enumerate() {
        assert_eq!(data, &joint_state(k as u64).encode(Vec::new()));
    }
    // So are those of the commands (the encoder's layout is tested byte by byte in `cdr`).
    for (k, (_, _, _, data)) in got["/robot/command/gripper"].iter().enumerate() {
        assert_eq!(data, &gripper_command(2 * k as u64).encode(Vec::new()));
    }
    assert_eq!(got["/robot/command/ee_pose"].len(), STEPS as usize);
    for (step, (_, _, _, data)) in got["/robot/command/ee_pose"].iter().enumerate() {
        let t = step as u64 * STEP_NS;
        let target = PoseStamped {
            header: Header { stamp: Time::from_nanos(t), frame_id: "base".into() },
            position: [0.25 + step as f64 * 1e-3, -0.125, 0.5],
            orientation: [1.0, 0.0, 0.0, 0.0],
        };
        assert_eq!(data, &target.encode(Vec::new()));
    }
}

#[test]
fn python_mcap_reads_every_channel() {
    let mut c = campaign();
    let opts = RecorderOptions { chunk_size: 4096, cameras: cameras(), ..Default::default() };
    let (rec, expect) = record_sample(&mut c, "interop", &opts);
    let path = rec.path().to_path_buf();
    rec.finish(&mut c.store, &outcome()).unwrap();
    python_reads(&c, &path, &expect);
}

/// Runs `read_episode.py` on `path`: every message decoded and compared with `expect`, the
/// summary, the chunk and message indexes and the CRCs checked.
fn python_reads(c: &Campaign, path: &Path, expect: &Expected) -> String {
    let expected: BTreeMap<&str, Value> = expect
        .iter()
        .map(|(topic, v)| (*topic, v.iter().map(|(t, m)| json!({"log_time": t, "value": m})).collect()))
        .collect();
    let expect_path = c.dir.path().join("expected.json");
    std::fs::write(&expect_path, serde_json::to_vec(&expected).unwrap()).unwrap();
    common::run_python("read_episode.py", &[path, &expect_path])
}

/// A file of many chunks (the recorder assembles and compresses them itself) reads back
/// message for message, linearly and through its indexes, with the `mcap` crate and with
/// Python; its summary statistics and chunk indexes agree with what is in the file.
#[test]
fn a_file_of_many_chunks_reads_back_through_its_indexes() {
    let mut c = campaign();
    let opts = RecorderOptions { chunk_size: 2048, batch: 7, cameras: cameras(), ..Default::default() };
    let (mut rec, mut expect) = record_sample(&mut c, "chunks", &opts);
    // Then many small messages, log times not monotonic across topics.
    let n = 6000;
    for k in 0..n {
        let step = STEPS + k;
        let t = step * STEP_NS;
        let values = vec![k as f64 * 0.5, -1.0 / (k + 1) as f64];
        rec.record(t + 7, Record::Observation { step, values: values.clone() }).unwrap();
        expect.entry("/mulligan/observation").or_default().push((t + 7, json!({"step": step, "values": values})));
        let source = if k % 3 == 0 { FrameSource::Human } else { FrameSource::Policy };
        rec.record(t, Record::Action { step, source, values: vec![k as f64] }).unwrap();
        expect
            .entry("/mulligan/action")
            .or_default()
            .push((t, json!({"step": step, "source": source.as_str(), "values": [k as f64]})));
    }
    let path = rec.path().to_path_buf();
    let r = rec.finish(&mut c.store, &outcome()).unwrap();
    let total: u64 = expect.values().map(|v| v.len() as u64).sum();

    // Linear read: every message, in order, with its sequence number.
    let got = read_all(&path);
    assert_eq!(got.len(), expect.len());
    for (topic, want) in &expect {
        let have = &got[*topic];
        assert_eq!(have.len(), want.len(), "{topic}");
        for (k, ((t, seq, enc, data), (wt, wv))) in have.iter().zip(want).enumerate() {
            assert_eq!((*t, *seq as usize), (*wt, k), "{topic}[{k}]");
            if enc == "json" {
                assert_eq!(&serde_json::from_slice::<Value>(data).unwrap(), wv, "{topic}[{k}]");
            }
        }
    }

    // Every CRC checks out: each chunk's, the data section's and the summary section's.
    let bytes = std::fs::read(&path).unwrap();
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true),
    );
    let mut cursor = std::io::Cursor::new(&bytes[..]);
    let mut messages = 0;
    while let Some(event) = reader.next_event() {
        match event.unwrap() {
            LinearReadEvent::ReadRequest(n) => {
                let k = cursor.read(reader.insert(n)).unwrap();
                reader.notify_read(k);
            }
            LinearReadEvent::Record { opcode, data } => {
                mcap::parse_record(opcode, data).unwrap();
                messages += u64::from(opcode == mcap::records::op::MESSAGE);
            }
        }
    }
    assert_eq!(messages, total);

    // The summary: statistics, and chunk indexes whose message indexes find every message.
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, total);
    assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
    assert!(summary.chunk_indexes.len() > 200, "{} chunks", summary.chunk_indexes.len());
    assert_eq!(stats.channel_count as usize, r.topics.len());
    // Joint states and the gripper command share a schema, so do the two pose topics.
    assert_eq!(usize::from(stats.schema_count), r.topics.len() - 2);
    let by_topic: BTreeMap<&str, u64> =
        stats.channel_message_counts.iter().map(|(id, n)| (summary.channels[id].topic.as_str(), *n)).collect();
    let want: BTreeMap<&str, u64> = expect.iter().map(|(t, v)| (*t, v.len() as u64)).collect();
    assert_eq!(by_topic, want);
    let times = expect.values().flatten().map(|(t, _)| *t);
    assert_eq!(
        (stats.message_start_time, stats.message_end_time),
        (times.clone().min().unwrap(), times.max().unwrap())
    );
    let mut indexed: BTreeMap<String, Vec<(u64, u32, Vec<u8>)>> = BTreeMap::new();
    for (i, ci) in summary.chunk_indexes.iter().enumerate() {
        assert_eq!(ci.compression, "zstd");
        let streamed: Vec<_> = summary.stream_chunk(&bytes, ci).unwrap().map(Result::unwrap).collect();
        let entries = summary.read_message_indexes(&bytes, ci).unwrap();
        assert_eq!(entries.values().map(Vec::len).sum::<usize>(), streamed.len(), "chunk {i}");
        let (lo, hi) = streamed.iter().fold((u64::MAX, 0), |(lo, hi), m| (lo.min(m.log_time), hi.max(m.log_time)));
        assert_eq!((ci.message_start_time, ci.message_end_time), (lo, hi), "chunk {i}");
        for (channel, entries) in entries {
            // Every index entry finds its message (seek_message decompresses the chunk: only
            // the first and the last entry of each channel are sought).
            for e in [entries.first(), entries.last()].into_iter().flatten() {
                let m = summary.seek_message(&bytes, ci, e).unwrap();
                assert_eq!((m.channel.id, m.log_time), (channel.id, e.log_time), "chunk {i}");
            }
        }
        for m in streamed {
            indexed.entry(m.channel.topic.clone()).or_default().push((m.log_time, m.sequence, m.data.into_owned()));
        }
    }
    for (topic, messages) in &got {
        let linear: Vec<_> = messages.iter().map(|(t, seq, _, data)| (*t, *seq, data.clone())).collect();
        assert_eq!(indexed[topic], linear, "{topic}");
    }

    let out = python_reads(&c, &path, &expect);
    assert!(out.contains(&format!("in {} zstd chunks", summary.chunk_indexes.len())), "{out}");
}

#[test]
fn back_pressure_is_counted_not_lost() {
    let mut c = campaign();
    for batch in [1, 128] {
        // One batch fits the queue: the writer (encoding, compressing) is slower than the sender.
        let opts = RecorderOptions { capacity: 1, batch, ..Default::default() };
        let e = new_episode(&c, &format!("bp{batch}"));
        let mut rec = Recorder::start(&mut c.store, &e, "t", "v", &opts).unwrap();
        let n = 50_000;
        for step in 0..n {
            rec.record(step, Record::Observation { step, values: vec![1.0; 8] }).unwrap();
        }
        rec.record(n, Record::Action { step: 0, source: FrameSource::Policy, values: vec![] }).unwrap();
        let path = rec.path().to_path_buf();
        let r = rec.finish(&mut c.store, &outcome()).unwrap();
        let b = r.backpressure;
        assert_eq!(b.sent, n + 1, "batch {batch}");
        assert!(b.waited > 0 && b.waited <= n + 1, "batch {batch}: {b:?}");
        assert!(b.max_wait <= b.total_wait);
        // Nothing was dropped.
        assert_eq!(read_all(&path)["/mulligan/observation"].len() as u64, n);
    }
}

#[test]
fn an_outcome_the_store_rejects_aborts_the_episode_and_keeps_the_file() {
    let mut c = campaign();
    let e = new_episode(&c, "noframes");
    let mut rec = Recorder::start(&mut c.store, &e, "t", "v", &RecorderOptions::default()).unwrap();
    rec.record(0, Record::Observation { step: 0, values: vec![] }).unwrap();
    let path = rec.path().to_path_buf();
    // No actions were recorded: an episode needs at least one frame.
    let err = rec.finish(&mut c.store, &outcome()).unwrap_err();
    assert!(matches!(err, RecordError::Store(_)), "{err}");
    let ep = &c.store.episodes().unwrap()[0];
    assert_eq!(ep.status, EpisodeStatus::Aborted);
    assert!(ep.abort_reason.as_deref().unwrap().contains("at least one frame"), "{:?}", ep.abort_reason);
    assert_eq!(read_all(&path)["/mulligan/observation"].len(), 1);
}

#[test]
fn a_failed_start_leaves_nothing_behind() {
    let mut c = campaign();
    // The directory does not exist: a clear I/O error naming the file, no store row.
    let mut e = new_episode(&c, "x");
    e.mcap_path = c.dir.path().join("missing/x.mcap").to_string_lossy().into_owned();
    match Recorder::start(&mut c.store, &e, "t", "v", &RecorderOptions::default()) {
        Err(RecordError::Io { path, op, .. }) => {
            assert_eq!((path.as_path(), op), (Path::new(&e.mcap_path), "create"));
        }
        other => panic!("expected Io, got {other:?}"),
    }
    // The store rejects the episode (evaluation without block): the file is removed again.
    let mut e = new_episode(&c, "y");
    e.purpose = EpisodePurpose::Evaluation;
    assert!(matches!(
        Recorder::start(&mut c.store, &e, "t", "v", &RecorderOptions::default()),
        Err(RecordError::Store(_))
    ));
    assert!(!Path::new(&e.mcap_path).exists());
    // An existing file is never overwritten.
    let e = new_episode(&c, "z");
    std::fs::write(&e.mcap_path, b"keep").unwrap();
    assert!(Recorder::start(&mut c.store, &e, "t", "v", &RecorderOptions::default()).is_err());
    assert_eq!(std::fs::read(&e.mcap_path).unwrap(), b"keep");
    assert!(c.store.episodes().unwrap().is_empty());
    // No intent to create a file is left behind, so reopening quarantines nothing.
    let intents: i64 = c.store.connection().query_row("SELECT count(*) FROM file_intents", [], |r| r.get(0)).unwrap();
    assert_eq!(intents, 0);
    let db = c.store.path().to_path_buf();
    drop(c.store);
    let store = Store::open(&db).unwrap();
    assert!(store.quarantined_on_open().is_empty());
    assert_eq!(std::fs::read(&e.mcap_path).unwrap(), b"keep");
}

/// A kill between creating the file and inserting the row (simulated: the hook panics there,
/// and the row-less intent is what a SIGKILL leaves; `tests/crash.rs` does it with SIGKILL):
/// the next open moves the file to quarantine, logs it and reports it; an intent whose file
/// never got created is just cleared.
#[test]
fn an_orphaned_file_is_quarantined_on_open() {
    let mut c = campaign();
    fn stop(_: &Path) {
        panic!("stopped after creating the file");
    }
    let e = new_episode(&c, "orphan");
    let opts = RecorderOptions { on_file_created: Some(stop), ..Default::default() };
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let _ = Recorder::start(&mut c.store, &e, "t", "v", &opts);
    }));
    assert!(r.is_err());
    assert!(Path::new(&e.mcap_path).exists());
    // A second orphan with the same name in an earlier quarantine gets a suffix.
    std::fs::create_dir_all(c.dir.path().join("quarantine")).unwrap();
    std::fs::write(c.dir.path().join("quarantine/orphan.mcap"), b"older").unwrap();
    let db = c.store.path().to_path_buf();
    drop(c.store);
    let store = Store::open(&db).unwrap();
    let q = store.quarantined_on_open();
    assert_eq!(q.len(), 1, "{q:?}");
    assert_eq!(q[0].file, Path::new(&e.mcap_path));
    assert_eq!(q[0].moved_to, c.dir.path().join("quarantine/orphan.mcap.1"));
    assert!(!Path::new(&e.mcap_path).exists() && q[0].moved_to.exists());
    assert_eq!(std::fs::read(c.dir.path().join("quarantine/orphan.mcap")).unwrap(), b"older");
    let log = std::fs::read_to_string(c.dir.path().join("quarantine/quarantine.log")).unwrap();
    assert_eq!(log.lines().count(), 1);
    assert!(log.contains(&e.mcap_path) && log.contains("orphan.mcap.1"), "{log}");
    assert!(store.episodes().unwrap().is_empty());
    drop(store);
    // Reported once: the intent is gone.
    assert!(Store::open(&db).unwrap().quarantined_on_open().is_empty());
}

#[test]
fn abort_closes_the_file_and_marks_the_row() {
    let mut c = campaign();
    let e = new_episode(&c, "a");
    let mut rec = Recorder::start(&mut c.store, &e, "t", "v", &RecorderOptions::default()).unwrap();
    rec.record(5, Record::Action { step: 0, source: FrameSource::Policy, values: vec![0.0] }).unwrap();
    let (id, path) = (rec.episode(), rec.path().to_path_buf());
    rec.abort(&mut c.store, "e-stop").unwrap();
    let ep = c.store.episode(id).unwrap();
    assert_eq!((ep.status, ep.abort_reason.as_deref()), (EpisodeStatus::Aborted, Some("e-stop")));
    assert_eq!(read_all(&path)["/mulligan/action"].len(), 1);
}

#[test]
fn a_file_whose_writer_never_finished_is_readable_up_to_its_last_chunk() {
    let mut c = campaign();
    let (rec, expect) = record_sample(&mut c, "cut", &RecorderOptions { chunk_size: 2048, ..Default::default() });
    let path = rec.path().to_path_buf();
    rec.finish(&mut c.store, &outcome()).unwrap();
    let full = std::fs::read(&path).unwrap();
    let total: usize = expect.values().map(Vec::len).sum();
    // Cut the file at many points (as a killed writer would leave it): every prefix is readable
    // up to its last complete chunk, and longer prefixes never yield fewer messages.
    let cut_path = c.dir.path().join("cut-prefix.mcap");
    let mut last = 0;
    for cut in (8..full.len()).step_by(97) {
        std::fs::write(&cut_path, &full[..cut]).unwrap();
        let n = read_prefix(&cut_path);
        assert!(n >= last, "cut at {cut}: {n} < {last}");
        last = n;
    }
    assert!(last > total / 2, "{last} of {total}");
}

/// Messages readable from a possibly truncated file (stops at the first bad record).
fn read_prefix(path: &Path) -> usize {
    let bytes = std::fs::read(path).unwrap();
    let Ok(stream) = mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into()) else {
        return 0;
    };
    stream.take_while(Result::is_ok).count()
}

#[test]
fn camera_records_must_match_the_configured_cameras() {
    let mut c = campaign();
    let e = new_episode(&c, "cams");
    let opts = RecorderOptions { cameras: cameras(), ..Default::default() };
    let mut rec = Recorder::start(&mut c.store, &e, "t", "v", &opts).unwrap();
    let raw = Record::Image { camera: 1, image: Image::default() };
    assert!(matches!(rec.record(0, raw), Err(RecordError::Invalid { field: "camera", .. })));
    let none = Record::CompressedImage { camera: 2, image: CompressedImage::default() };
    assert!(matches!(rec.record(0, none), Err(RecordError::Invalid { field: "camera", .. })));
    rec.record(0, Record::Image { camera: 0, image: Image::default() }).unwrap();
    rec.abort(&mut c.store, "test").unwrap();
    for bad in
        [vec![Camera { name: "a/b".into(), compressed: false }], vec![cameras()[0].clone(), cameras()[0].clone()]]
    {
        let e = new_episode(&c, "bad");
        let opts = RecorderOptions { cameras: bad, ..Default::default() };
        assert!(matches!(
            Recorder::start(&mut c.store, &e, "t", "v", &opts),
            Err(RecordError::Invalid { field: "cameras", .. })
        ));
        assert!(!Path::new(&e.mcap_path).exists());
    }
}

#[test]
fn reports_list_and_show_episodes() {
    use mulligan_store::report::{episode_summary, episodes_table};
    let mut c = campaign();
    let (rec, _) = record_sample(&mut c, "shown", &RecorderOptions::default());
    let id = rec.episode();
    rec.finish(&mut c.store, &outcome()).unwrap();
    let e = new_episode(&c, "aborted");
    let rec = Recorder::start(&mut c.store, &e, "t", "v", &RecorderOptions::default()).unwrap();
    let aborted = rec.episode();
    rec.abort(&mut c.store, "e-stop pressed").unwrap();

    let table = episodes_table(&c.store, false).unwrap();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 3, "{table}");
    assert!(lines[0].starts_with("id  round  arm"), "{table}");
    let row: Vec<&str> = lines[1].split_whitespace().collect();
    assert_eq!(
        row,
        ["1", "1", "ours", "collection", "correction", "finished", "success", "40", "10", "1", "2.0"],
        "{table}"
    );
    let row: Vec<&str> = lines[2].split_whitespace().collect();
    assert_eq!(&row[..6], ["2", "1", "ours", "collection", "-", "aborted"], "{table}");

    let shown = episode_summary(&c.store, id, false).unwrap();
    assert!(shown.contains("kind           correction"), "{shown}");
    assert!(shown.contains("frames         40 (10 human, 1 interventions)"), "{shown}");
    assert!(shown.contains("(matches)"), "{shown}");
    assert!(shown.contains(&format!("  {:>8}  /robot/joint_states", STEPS * JOINTS_PER_STEP)), "{shown}");
    let shown = episode_summary(&c.store, aborted, false).unwrap();
    assert!(shown.contains("aborted        e-stop pressed"), "{shown}");
    // Blind listings show the blinded label of an evaluation episode, not its arm.
    let block = c.store.add_evaluation_block(c.round, None, 0, &[(c.arm, "B")]).unwrap();
    let mut e = new_episode(&c, "eval");
    e.purpose = EpisodePurpose::Evaluation;
    e.block = Some(block);
    let eval = c.store.begin_episode(&e).unwrap();
    let blind = episodes_table(&c.store, true).unwrap();
    let row: Vec<&str> = blind.lines().nth(3).unwrap().split_whitespace().collect();
    assert_eq!(&row[..6], ["3", "1", "[B]", "evaluation", "-", "in_flight"], "{blind}");
    assert!(episodes_table(&c.store, false).unwrap().lines().nth(3).unwrap().contains("ours"));
    let shown = episode_summary(&c.store, eval, true).unwrap();
    assert!(shown.contains("[B]") && !shown.contains("ours"), "{shown}");
    assert!(shown.contains("unreadable"), "{shown}");
    // Tampering shows.
    let path = c.store.episode(id).unwrap().mcap_path;
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[20] ^= 0xff;
    std::fs::write(&path, &bytes).unwrap();
    assert!(episode_summary(&c.store, id, false).unwrap().contains("MISMATCH"));
    // A finished recording whose records were altered (the most significant byte of the first
    // record's length, after the 8-byte magic and its opcode) is not called unfinished.
    bytes[16] ^= 0x7f;
    std::fs::write(&path, &bytes).unwrap();
    let shown = episode_summary(&c.store, id, false).unwrap();
    assert!(shown.contains("MISMATCH") && shown.contains("not a readable MCAP file"), "{shown}");
    assert!(!shown.contains("did not finish"), "{shown}");
}

#[test]
fn camera_frames_are_bounded_by_the_byte_budget() {
    let mut c = campaign();
    let budget = 400_000;
    let opts = RecorderOptions {
        max_queued_bytes: budget,
        cameras: vec![Camera { name: "wrist".into(), compressed: false }],
        ..Default::default()
    };
    let e = new_episode(&c, "budget");
    let mut rec = Recorder::start(&mut c.store, &e, "t", "v", &opts).unwrap();
    let n = 200;
    let frame_bytes = 100_000;
    // Made once: the sender must be much faster than the writer for the budget to matter.
    let frame: Vec<u8> = (0..frame_bytes).map(|i| ((i as u64 * 31) % 251) as u8).collect();
    for step in 0..n {
        let data = frame.clone();
        let image = Image {
            height: 1,
            width: frame_bytes as u32,
            encoding: "mono8".into(),
            step: frame_bytes as u32,
            data,
            ..Default::default()
        };
        rec.record(step, Record::Image { camera: 0, image }).unwrap();
    }
    rec.record(n, Record::Action { step: 0, source: FrameSource::Policy, values: vec![] }).unwrap();
    let path = rec.path().to_path_buf();
    let r = rec.finish(&mut c.store, &outcome()).unwrap();
    let b = r.backpressure;
    assert!(b.max_queued_bytes <= budget + frame_bytes as u64 + 64, "{b:?}");
    assert!(b.max_queued_bytes > 0 && b.waited > 0, "{b:?}");
    assert_eq!(read_all(&path)["/camera/wrist/image_raw"].len() as u64, n);
}
