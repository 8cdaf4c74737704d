//! `mulligan campaign sweep`: one configuration at many seeds, each seed a campaign folder
//! `OUT/seed-S` run (or resumed) by its own `mulligan campaign run` process, up to `--jobs` at a
//! time, here or, with `--ray ADDRESS`, as one task each on an existing Ray cluster (through the
//! embedded `sweep_ray.py`; OUT must be on a filesystem the cluster shares), with one progress
//! line over the whole sweep; then one `campaign compare` report over every finished seed in
//! `OUT/report`. A seed that fails is named with its log (`OUT/logs/seed-S.log`, the child's JSON
//! progress and errors, which is also where the progress is read); the others go on, and running
//! the sweep again resumes every seed where it stopped.

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::config::Config;
use super::progress::Mode;
use crate::Context;
use crate::Failure;

/// The most seeds one sweep runs.
pub const MAX_SEEDS: usize = 10_000;

/// What `mulligan campaign sweep` was asked.
pub struct SweepRequest {
    /// The configuration every seed runs.
    pub config: PathBuf,
    /// The seeds.
    pub seeds: Vec<u64>,
    /// The sweep folder.
    pub out: PathBuf,
    /// Campaigns run at once.
    pub jobs: usize,
    /// Where the seeds run: here (`None`) or as tasks on a Ray cluster.
    pub ray: Option<Ray>,
    /// How progress is shown.
    pub progress: Mode,
    /// Arguments every child gets before `campaign` (`--plugins`, `--component`).
    pub global_args: Vec<String>,
}

/// A Ray cluster to run the seeds on.
pub struct Ray {
    /// The cluster's address (`HOST:PORT`, as `ray.init(address=...)` takes it).
    pub address: String,
    /// The Python with `ray` that submits the tasks.
    pub python: PathBuf,
    /// CPUs each seed's task asks for.
    pub cpus: f64,
}

/// The Ray task runner (`python -c` this).
const SWEEP_RAY: &str = include_str!("sweep_ray.py");

/// Parses a seed list: `1-40`, `3,5,9`, `1-4,10` (inclusive ranges), each seed once.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>, Failure> {
    let bad = |why: String| Failure::input(format!("seeds: {why} (write them as 1-40, 3,5,9 or 1-4,10)"));
    let mut seeds = Vec::new();
    let mut seen = BTreeSet::new();
    for part in text.split(',').map(str::trim) {
        let (lo, hi) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let num = |s: &str| s.parse::<u64>().map_err(|_| bad(format!("{s:?} is not a seed")));
        let (lo, hi) = (num(lo)?, num(hi)?);
        if lo > hi {
            return Err(bad(format!("{part:?} runs backwards")));
        }
        if hi - lo >= MAX_SEEDS as u64 || seeds.len() + (hi - lo) as usize >= MAX_SEEDS {
            return Err(bad(format!("more than {MAX_SEEDS} seeds")));
        }
        for s in lo..=hi {
            if !seen.insert(s) {
                return Err(bad(format!("seed {s} is listed twice")));
            }
            seeds.push(s);
        }
    }
    Ok(seeds)
}

/// Where one seed's campaign stands, from its child's JSON progress.
#[derive(Clone, Default)]
struct SeedState {
    round: u64,
    phase: String,
    done: u64,
    total: u64,
}

/// A running seed: its child process and the thread following its log.
struct Running {
    seed: u64,
    child: Child,
    reader: std::thread::JoinHandle<()>,
    stop: Arc<AtomicBool>,
    state: Arc<Mutex<SeedState>>,
}

/// Follows the JSON progress lines appended to `path` into `state`, until `stop` is set and the
/// file has been read to its end.
fn follow(path: PathBuf, state: Arc<Mutex<SeedState>>, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let Ok(file) = std::fs::File::open(&path) else { return };
        let mut reader = BufReader::new(file);
        let mut pending = String::new();
        loop {
            let stopping = stop.load(Ordering::Acquire);
            let mut line = String::new();
            match reader.read_line(&mut line) {
                Ok(0) | Err(_) if stopping => return,
                Ok(0) | Err(_) => std::thread::sleep(Duration::from_millis(100)),
                Ok(_) => {
                    pending.push_str(&line);
                    // A line still being written: wait for the rest of it.
                    if !pending.ends_with('\n') {
                        continue;
                    }
                    let whole = std::mem::take(&mut pending);
                    let Ok(v) = serde_json::from_str::<serde_json::Value>(&whole) else { continue };
                    let Ok(mut s) = state.lock() else { return };
                    match v["event"].as_str() {
                        Some("phase") => {
                            s.round = v["round"].as_u64().unwrap_or(0);
                            s.phase = v["phase"].as_str().unwrap_or("").to_owned();
                            s.done = 0;
                            s.total = v["episodes"].as_u64().unwrap_or(0);
                        }
                        Some("episode") => s.done += 1,
                        _ => {}
                    }
                }
            }
        }
    })
}

/// The folder of `seed`'s campaign in a sweep.
pub fn seed_dir(out: &Path, seed: u64) -> PathBuf {
    out.join(format!("seed-{seed}"))
}

fn start(exe: &Path, req: &SweepRequest, seed: u64) -> Result<Running, Failure> {
    let dir = seed_dir(&req.out, seed);
    let logs = req.out.join("logs");
    std::fs::create_dir_all(&logs).or_other(|| format!("cannot create {}", logs.display()))?;
    let log_path = logs.join(format!("seed-{seed}.log"));
    let log = std::fs::File::create(&log_path).or_other(|| format!("cannot create {}", log_path.display()))?;
    let mut run: Vec<std::ffi::OsString> = vec![exe.into()];
    run.extend(req.global_args.iter().map(Into::into));
    run.extend(["campaign".into(), "run".into(), "--dir".into(), dir.clone().into()]);
    // A campaign already there resumes with its stored configuration (checked by `sweep`).
    if !super::run::database(&dir).exists() {
        run.extend(["--config".into(), req.config.clone().into(), "--seed".into(), seed.to_string().into()]);
    }
    run.extend(["--progress".into(), "json".into()]);
    let mut command = match &req.ray {
        None => Command::new(&run[0]),
        Some(ray) => {
            let mut c = Command::new(&ray.python);
            c.args(["-c", SWEEP_RAY, "--address", &ray.address, "--num-cpus", &ray.cpus.to_string(), "--log"])
                .arg(&log_path)
                .arg("--");
            c
        }
    };
    let args = if req.ray.is_some() { &run[..] } else { &run[1..] };
    let spawned = command.args(args).stdin(Stdio::null()).stdout(Stdio::null()).stderr(log).spawn();
    let program = req.ray.as_ref().map_or(exe, |r| r.python.as_path());
    let child = spawned.or_other(|| format!("cannot start {}", program.display()))?;
    let state = Arc::new(Mutex::new(SeedState::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let reader = follow(log_path, state.clone(), stop.clone());
    Ok(Running { seed, child, reader, stop, state })
}

/// Runs the sweep with the `mulligan` binary at `exe`, then prints the compare report's
/// endpoint lines on standard output (with two or more finished seeds, also when others failed).
pub fn sweep(exe: &Path, req: &SweepRequest) -> Result<(), Failure> {
    let text = std::fs::read_to_string(&req.config).or_input(|| format!("cannot read {}", req.config.display()))?;
    Config::parse(&text).or_input(|| format!("{}", req.config.display()))?;
    if req.seeds.is_empty() {
        return Err(Failure::input("seeds: the sweep has none"));
    }
    if req.jobs == 0 || req.jobs > 64 {
        return Err(Failure::input(format!("jobs: must be in 1..=64, got {}", req.jobs)));
    }
    // Before any seed starts: a seed's campaign already there must be the sweep's (its stored
    // configuration is what resuming runs).
    for &seed in &req.seeds {
        let dir = seed_dir(&req.out, seed);
        if super::run::database(&dir).exists() {
            let (_, text) = super::read_config(Some(&req.config), Some(seed))?;
            let stored = std::fs::read_to_string(dir.join("campaign.toml")).unwrap_or_default();
            if stored != text {
                return Err(Failure::input(format!(
                    "{}: holds a campaign of another configuration than {} at seed {seed} (a sweep resumes only its own; choose another --out)",
                    dir.display(),
                    req.config.display()
                )));
            }
        }
    }
    std::fs::create_dir_all(&req.out).or_other(|| format!("cannot create {}", req.out.display()))?;
    let started = Instant::now();
    let mut queue: std::collections::VecDeque<u64> = req.seeds.iter().copied().collect();
    let mut running: Vec<Running> = Vec::new();
    let (mut finished, mut failed) = (Vec::new(), Vec::new());
    let mut last_line = String::new();
    let mut shown = Instant::now() - Duration::from_secs(60);
    while !queue.is_empty() || !running.is_empty() {
        while running.len() < req.jobs
            && let Some(seed) = queue.pop_front()
        {
            running.push(start(exe, req, seed)?);
        }
        let mut i = 0;
        while i < running.len() {
            match running[i].child.try_wait().or_other(|| "waiting for a seed's campaign")? {
                Some(status) => {
                    let r = running.swap_remove(i);
                    r.stop.store(true, Ordering::Release);
                    let _ = r.reader.join();
                    if status.success() { finished.push(r.seed) } else { failed.push((r.seed, status)) }
                }
                None => i += 1,
            }
        }
        let line = progress_line(req.seeds.len(), &finished, failed.len(), &running, started);
        if req.progress != Mode::Quiet && (line != last_line && shown.elapsed() >= Duration::from_secs(2)) {
            match req.progress {
                Mode::Json => eprintln!(
                    "{}",
                    serde_json::json!({ "event": "sweep", "seeds": req.seeds.len(), "finished": finished.len(),
                        "failed": failed.len(), "running": running.iter().map(|r| {
                            let s = r.state.lock().map(|s| s.clone()).unwrap_or_default();
                            serde_json::json!({ "seed": r.seed, "round": s.round, "phase": s.phase, "episodes": s.done, "of": s.total })
                        }).collect::<Vec<_>>(),
                        "elapsed_s": started.elapsed().as_secs_f64() })
                ),
                _ => eprintln!("{line}"),
            }
            last_line = line;
            shown = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    finished.sort_unstable();
    if req.progress != Mode::Quiet {
        eprintln!(
            "sweep: {} of {} seeds finished in {:.0} s{}",
            finished.len(),
            req.seeds.len(),
            started.elapsed().as_secs_f64(),
            if failed.is_empty() { String::new() } else { format!(", {} failed", failed.len()) }
        );
    }
    if finished.len() >= 2 {
        let dirs: Vec<PathBuf> = finished.iter().map(|&s| seed_dir(&req.out, s)).collect();
        let report = req.out.join("report");
        crate::print_text(&super::seeds::compare(&dirs, &report)?)?;
        if req.progress != Mode::Quiet {
            eprintln!("wrote {}", report.join("index.html").display());
        }
    }
    if !failed.is_empty() {
        let names: Vec<String> = failed
            .iter()
            .map(|(s, status)| {
                format!("seed {s} ({status}; its log: {})", req.out.join(format!("logs/seed-{s}.log")).display())
            })
            .collect();
        return Err(Failure::other(format!(
            "{} of {} seeds failed: {} (run the sweep again to resume them)",
            failed.len(),
            req.seeds.len(),
            names.join(", ")
        )));
    }
    Ok(())
}

/// `sweep: 3/40 seeds finished, 2 running (seed 4: round 2 collect hg-dagger 13/40; …), 0 failed, 5 min`
fn progress_line(total: usize, finished: &[u64], failed: usize, running: &[Running], started: Instant) -> String {
    let now: Vec<String> = running
        .iter()
        .map(|r| {
            let s = r.state.lock().map(|s| s.clone()).unwrap_or_default();
            if s.phase.is_empty() {
                format!("seed {}: starting", r.seed)
            } else if s.total > 0 {
                format!("seed {}: round {} {} {}/{}", r.seed, s.round, s.phase, s.done, s.total)
            } else {
                format!("seed {}: round {} {}", r.seed, s.round, s.phase)
            }
        })
        .collect();
    format!(
        "sweep: {}/{total} seeds finished, {} running ({}), {failed} failed, {:.0} s",
        finished.len(),
        running.len(),
        now.join("; "),
        started.elapsed().as_secs_f64()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_lists_parse_and_bad_ones_are_named() {
        assert_eq!(parse_seeds("1-4").unwrap(), [1, 2, 3, 4]);
        assert_eq!(parse_seeds("3, 5,9").unwrap(), [3, 5, 9]);
        assert_eq!(parse_seeds("1-2,10").unwrap(), [1, 2, 10]);
        assert_eq!(parse_seeds("7").unwrap(), [7]);
        for bad in ["", "a", "4-1", "1-3,2", "1-20000", "-3"] {
            let e = parse_seeds(bad).unwrap_err().message();
            assert!(e.starts_with("seeds:"), "{bad:?}: {e}");
        }
    }
}
