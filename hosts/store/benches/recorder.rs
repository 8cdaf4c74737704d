//! Recorder benchmark (a bench binary: prints, asserts nothing). Issue #5's checks:
//!
//! 1. Throughput of small messages (an `Observation` of 8 floats) through [`Recorder`], from
//!    the first `record` to the closed, hashed, committed file — printed next to two baselines
//!    run in the same process: the `mcap` crate writing the same pre-encoded JSON on one thread,
//!    and the Python `mcap` writer (`tests/python/bench_writer.py`, if the venv exists); and
//!    the recorder's own MCAP writer alone, like the `mcap` crate baseline (the part of the
//!    recorder that replaced the crate's writer).
//! 2. A real-time run: a 1 kHz `JointState` stream plus three 30 Hz 640×480 rgb8 cameras for
//!    `--seconds` (default 5; issue #5's check is `--seconds 60`): the control thread's
//!    `record` latency (p50 / p99 / max), the messages that waited on a full queue, and the
//!    dropped messages (sent minus those the file's summary statistics count; 0 unless the
//!    recorder lost something).
//!
//! Each part ends with a `goal` line saying whether issue #5's check was met: ≥ 1 M small
//! messages/s; zero dropped frames and `record` p99 ≤ 100 µs (the control thread's longest
//! block, p99 over every call).
//!
//! `cargo bench -p mulligan-store --bench recorder -- [--messages N] [--seconds S] [--level L] [--only throughput|realtime]`
//!
//! `--level` is the zstd level of the throughput run, for the recorder and the mcap-crate
//! baseline alike (default: the recorder's default; the Python writer uses its own default).

use std::path::Path;
use std::time::{Duration, Instant};

use mulligan_core::episode::EpisodePurpose;
use mulligan_store::cdr::{Header, Image, JointState, Time};
use mulligan_store::mcap_writer::McapWriter;
use mulligan_store::recorder::Camera;
use mulligan_store::store::NewEpisode;
use mulligan_store::{Outcome, Record, Recorder, RecorderOptions, Store};
use serde_json::json;

fn arg(name: &str, default: u64) -> u64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// CPU time of this process so far (user + system, all threads), from `/proc/self/stat`
/// (10 ms ticks); 0 where there is no procfs.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command name (which is in parentheses): state is field 3, utime 14, stime 15.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<f64> = rest.split_whitespace().filter_map(|x| x.parse().ok()).collect();
    // `rest` starts at field 3 (state, not a number, filtered out): utime is f[10], stime f[11].
    f.get(10).zip(f.get(11)).map_or(0.0, |(u, s)| (u + s) / 100.0)
}

fn store(dir: &Path) -> Store {
    let mut s = Store::open(dir.join("bench.sqlite")).expect("open store");
    s.add_arm("bench", "bench", &json!({})).expect("arm");
    s.add_round(0, "").expect("round");
    s
}

fn episode(s: &Store, dir: &Path, name: &str) -> NewEpisode {
    NewEpisode {
        round: s.rounds().expect("rounds")[0].id,
        arm: s.arms().expect("arms")[0].id,
        purpose: EpisodePurpose::Collection,
        pick: None,
        block: None,
        initial_state: json!({}),
        mcap_path: dir.join(format!("{name}.mcap")).to_string_lossy().into_owned(),
    }
}

fn values(i: u64) -> Vec<f64> {
    vec![0.5, -1.25, 3.0, (i % 97) as f64, 0.0, 1.0, 2.0, 4.0]
}

fn throughput(dir: &Path, n: u64) {
    let mut s = store(dir);
    let e = episode(&s, dir, "throughput");
    let defaults = RecorderOptions::default();
    let level = arg("--level", u64::from(defaults.compression_level)) as u32;
    let threads = arg("--zstd-threads", u64::from(defaults.compression_threads)) as u32;
    let opts =
        RecorderOptions { capacity: 1 << 16, compression_level: level, compression_threads: threads, ..defaults };
    let mut rec = Recorder::start(&mut s, &e, "bench", "0", &opts).expect("start");
    let t0 = Instant::now();
    let cpu0 = cpu_seconds();
    for i in 0..n {
        rec.record(i, Record::Observation { step: i, values: values(i) }).expect("record");
    }
    rec.record(n, Record::Action { step: 0, source: mulligan_core::episode::FrameSource::Policy, values: vec![] })
        .expect("record");
    let queued = t0.elapsed();
    let r = rec
        .finish(&mut s, &Outcome { success: true, failed_stage: None, score: None, duration_s: 1.0 })
        .expect("finish");
    let total = t0.elapsed();
    let cpu = cpu_seconds() - cpu0;
    let ours = n as f64 / total.as_secs_f64();
    let goal = if ours >= 1e6 { "MET" } else { "NOT MET" };
    println!(
        "recorder (zstd level {level}, {threads} zstd worker threads): {n} small messages in {:.3} s = {:.2} M msg/s (queued in {:.3} s; {} waited on a full queue; {:.1} MB file; {:.2} µs CPU per message, all threads)",
        total.as_secs_f64(),
        ours / 1e6,
        queued.as_secs_f64(),
        r.backpressure.waited,
        r.bytes as f64 / 1e6,
        cpu * 1e6 / n as f64
    );

    // Baseline 1: the mcap crate on one thread, the same JSON pre-encoded.
    let payloads: Vec<Vec<u8>> =
        (0..4096).map(|i| serde_json::to_vec(&json!({"step": i, "values": values(i)})).expect("json")).collect();
    let file = std::fs::File::create(dir.join("baseline.mcap")).expect("create");
    let t0 = Instant::now();
    let cpu0 = cpu_seconds();
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(level)
        .compression_threads(0)
        .chunk_size(Some(1 << 20))
        .create(std::io::BufWriter::new(file))
        .expect("writer");
    let schema = w.add_schema("mulligan.Observation", "jsonschema", b"{\"type\":\"object\"}").expect("schema");
    let ch = w.add_channel(schema, "/mulligan/observation", "json", &Default::default()).expect("channel");
    for i in 0..n {
        let h = mcap::records::MessageHeader { channel_id: ch, sequence: i as u32, log_time: i, publish_time: i };
        w.write_to_known_channel(&h, &payloads[(i % 4096) as usize]).expect("write");
    }
    w.finish().expect("finish");
    let base = n as f64 / t0.elapsed().as_secs_f64();
    let base_cpu = cpu_seconds() - cpu0;
    println!(
        "baseline mcap crate (zstd level {level}, no workers), one thread, pre-encoded: {:.2} M msg/s ({:.2} µs CPU per message); recorder/baseline = {:.2}",
        base / 1e6,
        base_cpu * 1e6 / n as f64,
        ours / base
    );

    // The recorder's own MCAP writer alone, the same way (what replaced the mcap crate's writer).
    let file = std::fs::File::create(dir.join("own.mcap")).expect("create");
    let t0 = Instant::now();
    let cpu0 = cpu_seconds();
    let mut w = McapWriter::new(std::io::BufWriter::new(file), "bench", 1 << 20, level, 0).expect("writer");
    let schema = w.add_schema("mulligan.Observation", "jsonschema", b"{\"type\":\"object\"}").expect("schema");
    let ch = w.add_channel(schema, "/mulligan/observation", "json").expect("channel");
    for i in 0..n {
        w.write_message(ch, i as u32, i, i, &payloads[(i % 4096) as usize]).expect("write");
    }
    w.finish().expect("finish");
    let own = n as f64 / t0.elapsed().as_secs_f64();
    let own_cpu = cpu_seconds() - cpu0;
    println!(
        "the recorder's MCAP writer alone, one thread, pre-encoded: {:.2} M msg/s ({:.2} µs CPU per message); own writer/mcap crate = {:.2} (CPU per message {:.2})",
        own / 1e6,
        own_cpu * 1e6 / n as f64,
        own / base,
        own_cpu / base_cpu
    );

    // Baseline 2: the Python mcap writer.
    let python = std::env::var_os("MULLIGAN_PYTHON")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/python/bench_writer.py");
    match std::process::Command::new(&python).arg(&script).arg(n.to_string()).arg(dir.join("python.mcap")).output() {
        Ok(out) if out.status.success() => {
            let text = String::from_utf8_lossy(&out.stdout);
            if let Some(secs) = text.split_whitespace().nth(1).and_then(|s| s.parse::<f64>().ok()) {
                let py = n as f64 / secs;
                println!("baseline Python mcap writer: {:.2} M msg/s; recorder/python = {:.1}", py / 1e6, ours / py);
            }
        }
        Ok(out) => println!("Python baseline failed: {}", String::from_utf8_lossy(&out.stderr)),
        Err(e) => println!("Python baseline not run ({}: {e}); run `cargo xtask setup`", python.display()),
    }
    println!("goal >= 1 M small messages/s: {goal} ({:.2} M msg/s)", ours / 1e6);
}

fn realtime(dir: &Path, seconds: u64) {
    let mut s = store(dir);
    let e = episode(&s, dir, "realtime");
    let cameras = (0..3).map(|i| Camera { name: format!("cam{i}"), compressed: false }).collect();
    let opts = RecorderOptions { capacity: 512, cameras, ..Default::default() };
    let mut rec = Recorder::start(&mut s, &e, "bench", "0", &opts).expect("start");
    let frame: Vec<u8> = (0..640 * 480 * 3).map(|i: u32| ((i / 3) % 640 / 3 + (i % 3) * 40) as u8).collect();
    let mut lat: Vec<u32> = Vec::with_capacity((seconds * 1100) as usize);
    let mut joint_lat: Vec<u32> = Vec::with_capacity((seconds * 1000) as usize);
    let start = Instant::now();
    let mut next_cam = [0u64; 3];
    let mut sent = vec![0u64; 3];
    for tick in 0..seconds * 1000 {
        let due = Duration::from_micros(tick * 1000);
        // Sleep until shortly before the tick, then spin (keeps a core free, ticks on time).
        if let Some(rest) = due.checked_sub(start.elapsed()).and_then(|d| d.checked_sub(Duration::from_micros(200))) {
            std::thread::sleep(rest);
        }
        while start.elapsed() < due {
            std::hint::spin_loop();
        }
        let t_ns = tick * 1_000_000;
        let js = JointState {
            header: Header { stamp: Time::from_nanos(t_ns), frame_id: "base".into() },
            name: (0..7).map(|j| format!("joint{j}")).collect(),
            position: vec![tick as f64 * 1e-3; 7],
            velocity: vec![0.1; 7],
            effort: vec![0.0; 7],
        };
        let t = Instant::now();
        rec.record(t_ns, Record::JointState(js)).expect("record");
        let dt = t.elapsed().as_nanos() as u32;
        lat.push(dt);
        joint_lat.push(dt);
        for (cam, next) in next_cam.iter_mut().enumerate() {
            if tick * 30 >= *next * 1000 {
                *next += 1;
                let image = Image {
                    header: Header { stamp: Time::from_nanos(t_ns), frame_id: format!("cam{cam}") },
                    height: 480,
                    width: 640,
                    encoding: "rgb8".into(),
                    is_bigendian: false,
                    step: 640 * 3,
                    data: frame.clone(),
                };
                let t = Instant::now();
                rec.record(t_ns, Record::Image { camera: cam, image }).expect("record");
                lat.push(t.elapsed().as_nanos() as u32);
                sent[cam] += 1;
            }
        }
    }
    rec.record(0, Record::Action { step: 0, source: mulligan_core::episode::FrameSource::Policy, values: vec![] })
        .expect("record");
    let r = rec
        .finish(&mut s, &Outcome { success: true, failed_stage: None, score: None, duration_s: seconds as f64 })
        .expect("finish");
    // What the file holds, by its summary statistics.
    let bytes = std::fs::read(&r.path).expect("read the file");
    let summary = mcap::Summary::read(&bytes).expect("summary").expect("a summary section");
    let stats = summary.stats.as_ref().expect("statistics");
    let in_file = |topic: &str| {
        summary.channels.values().find(|c| c.topic == topic).and_then(|c| stats.channel_message_counts.get(&c.id))
    };
    sent.push(seconds * 1000);
    let topics: Vec<String> =
        (0..3).map(|i| format!("/camera/cam{i}/image_raw")).chain(["/robot/joint_states".into()]).collect();
    let dropped: u64 = topics.iter().zip(&sent).map(|(t, n)| n - in_file(t).copied().unwrap_or(0).min(*n)).sum();
    lat.sort_unstable();
    joint_lat.sort_unstable();
    let q = |p: f64| lat[((lat.len() - 1) as f64 * p) as usize] as f64 / 1e3;
    let qj = |p: f64| joint_lat[((joint_lat.len() - 1) as f64 * p) as usize] as f64 / 1e3;
    let over = lat.iter().filter(|&&ns| ns > 100_000).count();
    let topic_counts: Vec<String> =
        r.topics.iter().zip(&r.messages).filter(|(_, n)| **n > 0).map(|(t, n)| format!("{t}={n}")).collect();
    println!(
        "real time {seconds} s (1 kHz joint states + 3 × 30 Hz 640×480 rgb8): record() p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs ({over} of {} calls over 100 µs; joint states alone: p99 {:.1} µs, max {:.1} µs); \
         {} of {} messages waited on a full queue (max wait {:.1} µs), {dropped} dropped; {:.1} MB file; {}",
        q(0.5),
        q(0.99),
        q(0.999),
        q(1.0),
        lat.len(),
        qj(0.99),
        qj(1.0),
        r.backpressure.waited,
        r.backpressure.sent,
        r.backpressure.max_wait.as_secs_f64() * 1e6,
        r.bytes as f64 / 1e6,
        topic_counts.join(" ")
    );
    let p99 = q(0.99);
    let met = |ok: bool| if ok { "MET" } else { "NOT MET" };
    println!(
        "goal zero dropped frames: {} ({dropped} of {} camera frames and joint states missing from the file); \
         goal control thread blocked <= 100 µs p99: {} (record() p99 {p99:.1} µs, max {:.1} µs)",
        met(dropped == 0),
        sent.iter().sum::<u64>(),
        met(p99 <= 100.0),
        q(1.0)
    );
}

fn main() {
    let dir = std::env::temp_dir().join(format!("mulligan-store-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    for sub in ["throughput", "realtime"] {
        std::fs::create_dir_all(dir.join(sub)).expect("temp dir");
    }
    let args: Vec<String> = std::env::args().collect();
    let only = args.iter().position(|a| a == "--only").and_then(|i| args.get(i + 1)).map(String::as_str);
    if only.is_none_or(|o| o == "throughput") {
        throughput(&dir.join("throughput"), arg("--messages", 2_000_000));
    }
    if only.is_none_or(|o| o == "realtime") {
        realtime(&dir.join("realtime"), arg("--seconds", 5));
    }
    let _ = std::fs::remove_dir_all(&dir);
}
