//! Crash safety: a child process records episodes and commits plans into one campaign until it
//! is killed with SIGKILL at a random moment; this repeats (bounded in count and time). After
//! every kill the store must open and be consistent: nothing is left `in_flight` (at most the one
//! episode in flight is marked aborted), every finished episode is intact (sha256 matches, frame
//! counts match) and was not lost since the previous round, every aborted episode's file is
//! readable up to its last complete chunk, and every plan has all of its picks or does not exist.
//!
//! Some kills (chosen from the seed) land exactly between the creation of an episode file and
//! the insertion of its row (the child pauses there through a test hook and says so): the
//! reopened store must move that orphaned file to `quarantine/`, log it and report it; no file
//! without a row may remain beside the database.
//!
//! The child is this test binary itself, re-run with `MULLIGAN_STORE_CRASH_CHILD` set
//! ([`crash_child_process`] does nothing without it).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_store::cdr::{Header, JointState, Time};
use mulligan_store::dataset::episode_frames;
use mulligan_store::recorder::file_sha256;
use mulligan_store::store::{EpisodeStatus, NewEpisode, NewPick, NewPlan};
use mulligan_store::{Outcome, Record, Recorder, RecorderOptions, Store};
use serde_json::json;

const CHILD_ENV: &str = "MULLIGAN_STORE_CRASH_CHILD";
/// When set to `k`, the child pauses (until killed) inside its `k`-th `Recorder::start`, after
/// creating the file and before inserting the row.
const PAUSE_ENV: &str = "MULLIGAN_STORE_CRASH_PAUSE_IN_START";

fn pause_in_start(path: &Path) {
    static STARTS: AtomicU64 = AtomicU64::new(0);
    let n = STARTS.fetch_add(1, Ordering::Relaxed);
    if std::env::var(PAUSE_ENV).ok().and_then(|s| s.parse::<u64>().ok()) == Some(n) {
        eprintln!("CREATED {}", path.display());
        std::thread::sleep(Duration::from_secs(20));
    }
}
const PICKS_PER_PLAN: usize = 5;

/// xorshift64*: the test's only randomness, from a printed seed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// The child: records episodes (and commits a plan before each) until killed.
fn child(dir: &Path) {
    let started = Instant::now();
    let mut store = Store::open(dir.join("campaign.sqlite")).expect("child: open store");
    let arm = match store.arms().expect("child: arms").first() {
        Some(a) => a.id,
        None => store.add_arm("ours", "mulligan", &json!({})).expect("child: add arm"),
    };
    let round = match store.rounds().expect("child: rounds").first() {
        Some(r) => r.id,
        None => store.add_round(0, "").expect("child: add round"),
    };
    let pid = std::process::id();
    let opts = RecorderOptions {
        chunk_size: 4096,
        flush_interval: Duration::from_millis(2),
        on_file_created: Some(pause_in_start),
        ..Default::default()
    };
    for n in 0u64.. {
        // Never outlive a parent that died.
        if started.elapsed() > Duration::from_secs(30) {
            return;
        }
        let picks = (0..PICKS_PER_PLAN)
            .map(|i| NewPick {
                reason: "coverage".into(),
                candidate_index: Some(i as u64),
                evaluation_index: None,
                initial_state: json!([i, n]),
            })
            .collect();
        let plan =
            NewPlan { round, arm: Some(arm), purpose: EpisodePurpose::Collection, inputs: json!({"n": n}), picks };
        store.add_plan(&plan).expect("child: add plan");
        let e = NewEpisode {
            round,
            arm,
            purpose: EpisodePurpose::Collection,
            pick: None,
            block: None,
            initial_state: json!({"pid": pid, "n": n}),
            mcap_path: dir.join(format!("ep-{pid}-{n}.mcap")).to_string_lossy().into_owned(),
        };
        let mut rec = Recorder::start(&mut store, &e, "t", "1", &opts).expect("child: start");
        let steps = 50 + n % 150;
        for step in 0..steps {
            let t = step * 1_000_000;
            for j in 0..4 {
                let js = JointState {
                    header: Header { stamp: Time::from_nanos(t + j), frame_id: "base".into() },
                    name: vec!["a".into(), "b".into()],
                    position: vec![step as f64, j as f64],
                    velocity: vec![0.0; 2],
                    effort: vec![],
                };
                rec.record(t + j, Record::JointState(js)).expect("child: record");
            }
            rec.record(t, Record::Observation { step, values: vec![step as f64; 6] }).expect("child: record");
            let source = if step % 7 < 2 { FrameSource::Human } else { FrameSource::Policy };
            rec.record(t, Record::Action { step, source, values: vec![0.5; 3] }).expect("child: record");
            if step % 16 == 0 {
                std::thread::sleep(Duration::from_micros(300));
            }
        }
        let outcome = Outcome { success: n % 3 != 0, failed_stage: None, score: None, duration_s: steps as f64 * 1e-3 };
        rec.finish(&mut store, &outcome).expect("child: finish");
    }
}

/// Entry point of the child process; a no-op in a normal test run.
#[test]
fn crash_child_process() {
    if let Some(dir) = std::env::var_os(CHILD_ENV) {
        child(Path::new(&dir));
    }
}

/// Messages readable from a possibly truncated file; checks each channel's sequence numbers are
/// 0, 1, 2, … (a prefix, nothing skipped).
fn readable_prefix(path: &Path) -> usize {
    let bytes = std::fs::read(path).unwrap();
    let Ok(stream) = mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into()) else {
        return 0;
    };
    let mut next: BTreeMap<u16, u32> = BTreeMap::new();
    let mut n = 0;
    for m in stream {
        let Ok(m) = m else { break };
        let seq = next.entry(m.channel.id).or_default();
        assert_eq!(m.sequence, *seq, "{}: {} skipped a message", path.display(), m.channel.topic);
        *seq += 1;
        n += 1;
    }
    n
}

#[test]
fn sigkill_at_random_points_loses_nothing_committed() {
    let seed = std::env::var("MULLIGAN_CRASH_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0x5eed_c0de_u64);
    eprintln!("crash test seed {seed} (set MULLIGAN_CRASH_SEED to replay)");
    let mut rng = Rng(seed | 1);
    let dir = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    let deadline = Instant::now() + Duration::from_secs(25);
    let mut finished_before: BTreeMap<i64, String> = BTreeMap::new();
    let (mut kills, mut aborted_total, mut mid_file_kills) = (0, 0, 0);
    let mut window_kills = 0;
    while kills < 30 && Instant::now() < deadline {
        // One kill in four, inside Recorder::start between creating the file and the row.
        let pause_at = (rng.below(4) == 0).then(|| rng.below(3));
        let mut cmd = Command::new(&exe);
        cmd.args(["--exact", "crash_child_process", "--test-threads=1", "--nocapture"])
            .env(CHILD_ENV, dir.path())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        if let Some(k) = pause_at {
            cmd.env(PAUSE_ENV, k.to_string());
        }
        let mut child = cmd.spawn().unwrap();
        let mut orphan = None;
        if pause_at.is_some() {
            let stderr = child.stderr.take().unwrap();
            let (tx, rx) = std::sync::mpsc::channel();
            std::thread::spawn(move || {
                for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                    if let Some(p) = line.strip_prefix("CREATED ") {
                        let _ = tx.send(p.to_owned());
                    }
                }
            });
            match rx.recv_timeout(Duration::from_secs(20)) {
                Ok(p) => orphan = Some(p),
                Err(_) => {
                    let _ = child.kill();
                    panic!("the child never paused in Recorder::start");
                }
            }
        } else {
            std::thread::sleep(Duration::from_millis(30 + rng.below(300)));
            if let Ok(Some(status)) = child.try_wait() {
                let out = child.wait_with_output().unwrap();
                panic!("the child exited before it was killed ({status}):\n{}", String::from_utf8_lossy(&out.stderr));
            }
        }
        child.kill().unwrap(); // SIGKILL on Unix
        child.wait().unwrap();
        kills += 1;

        let store = Store::open(dir.path().join("campaign.sqlite")).unwrap();
        assert!(store.aborted_on_open().len() <= 1, "{:?}", store.aborted_on_open());
        if let Some(orphan) = &orphan {
            window_kills += 1;
            let q = store.quarantined_on_open();
            assert_eq!(q.len(), 1, "{q:?}");
            assert_eq!(q[0].file, Path::new(orphan));
            assert!(!q[0].file.exists() && q[0].moved_to.exists(), "{q:?}");
            assert_eq!(q[0].moved_to.parent(), Some(dir.path().join("quarantine").as_path()));
            let log = std::fs::read_to_string(dir.path().join("quarantine/quarantine.log")).unwrap();
            assert!(log.lines().last().is_some_and(|l| l.contains(orphan.as_str())), "{log}");
            assert!(store.aborted_on_open().is_empty(), "the killed start had no row yet");
        } else {
            // A random kill may hit the window too; then it is handled the same way.
            assert!(store.quarantined_on_open().len() <= 1, "{:?}", store.quarantined_on_open());
        }
        let intents: i64 = store.connection().query_row("SELECT count(*) FROM file_intents", [], |r| r.get(0)).unwrap();
        assert_eq!(intents, 0, "file intents left after open");
        aborted_total += store.aborted_on_open().len();
        let episodes = store.episodes().unwrap();
        let mut finished = BTreeMap::new();
        for ep in &episodes {
            let path = Path::new(&ep.mcap_path);
            match ep.status {
                EpisodeStatus::InFlight => panic!("episode {} still in flight after reopening", ep.id),
                EpisodeStatus::Finished => {
                    let sha = &ep.finished.as_ref().unwrap().outcome.mcap_sha256;
                    assert_eq!(&file_sha256(path).unwrap().0, sha, "episode {}", ep.id);
                    let frames = episode_frames(&store, ep).unwrap();
                    assert_eq!(frames.len() as u64, ep.finished.as_ref().unwrap().outcome.frames);
                    finished.insert(ep.id.0, sha.clone());
                }
                EpisodeStatus::Aborted => {
                    assert!(path.exists(), "aborted episode {} has no file", ep.id);
                    if store.aborted_on_open().contains(&ep.id) && readable_prefix(path) > 1 {
                        mid_file_kills += 1;
                    }
                }
            }
        }
        for (id, sha) in &finished_before {
            assert_eq!(finished.get(id), Some(sha), "finished episode {id} lost or changed");
        }
        finished_before = finished;
        for round in store.rounds().unwrap() {
            for plan in store.plans(round.id).unwrap() {
                assert_eq!(plan.picks.len(), PICKS_PER_PLAN, "plan {} is partial", plan.id);
            }
        }
        // Files without a row (a kill between creating the file and inserting the row) were
        // moved to quarantine by the open: none may remain.
        let rows: std::collections::BTreeSet<_> = episodes.iter().map(|e| e.mcap_path.clone()).collect();
        let orphans = std::fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .filter(|p| !rows.contains(p.to_string_lossy().as_ref()))
            .count();
        assert_eq!(orphans, 0, "{orphans} files without a row beside the database after reopening");
    }
    eprintln!(
        "{kills} kills: {} finished episodes intact, {aborted_total} aborted on reopen ({mid_file_kills} mid-file), \
         {window_kills} between file and row (quarantined)",
        finished_before.len()
    );
    assert!(window_kills > 0, "no kill landed between creating a file and its row");
    assert!(kills >= 5, "only {kills} kills in the time budget");
    assert!(!finished_before.is_empty(), "no episode finished: kills came too early to test anything");
    assert!(aborted_total > 0, "no kill hit an episode in flight");
}
