//! Test helpers (also included by `hosts/runner/tests/campaign_ros2.rs`): the Python interpreter
//! with cyclonedds (`MULLIGAN_PYTHON`, else the repository's `.venv`), a loopback-only
//! `CYCLONEDDS_URI`, peer processes whose JSON-line stdout is collected, and a private network
//! namespace for a whole test.
//!
//! **Network namespace.** [`in_netns`] re-runs the calling test alone in a fresh network
//! namespace (`unshare -n`, root only; `lo` brought up), so the test's participants and its
//! peers share a loopback nobody else is on. Where `unshare -n` is not permitted the test runs
//! in the current namespace, still bound to loopback and on its own domain id.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::Value;

/// The repository root: the nearest folder above the crate holding `Cargo.lock` (this module is
/// also included by other crates' tests, e.g. the runner's campaign test over ROS 2).
pub fn root() -> PathBuf {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    manifest.ancestors().find(|d| d.join("Cargo.lock").is_file()).unwrap_or(&manifest).to_path_buf()
}

/// The Python with the test requirements; panics (the test fails) when there is none.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("MULLIGAN_PYTHON") {
        return PathBuf::from(p);
    }
    let p = root().join(".venv/bin/python");
    assert!(
        p.is_file(),
        "no Python test venv at {} (run `cargo xtask setup`) and MULLIGAN_PYTHON is unset",
        p.display()
    );
    p
}

/// A Cyclone DDS configuration bound to loopback, unicast discovery to 127.0.0.1.
pub const CYCLONE_LOOPBACK: &str = "<CycloneDDS><Domain Id=\"any\"><General><Interfaces>\
<NetworkInterface address=\"127.0.0.1\"/></Interfaces><AllowMulticast>false</AllowMulticast></General>\
<Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>\
<Peers><Peer Address=\"127.0.0.1\"/></Peers></Discovery></Domain></CycloneDDS>";

/// A peer process whose stdout lines (JSON) are collected.
pub struct Peer {
    child: Child,
    lines: Arc<Mutex<Vec<Value>>>,
    stderr: Arc<Mutex<String>>,
    name: String,
}

impl Peer {
    /// Starts `python tests/python/SCRIPT ARGS` with the loopback Cyclone config.
    pub fn python(script: &str, args: &[String]) -> Peer {
        // This module's own folder, also when another crate's tests include it.
        let dir = root().join("plugins/robots/franka-ros2/tests/python");
        let mut cmd = Command::new(python());
        cmd.arg("-u").arg(dir.join(script)).args(args).current_dir(&dir).env("CYCLONEDDS_URI", CYCLONE_LOOPBACK);
        Peer::spawn(cmd, script)
    }

    /// Starts `cmd` with piped stdout and stderr.
    pub fn spawn(mut cmd: Command, name: &str) -> Peer {
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).stdin(Stdio::null());
        let mut child = cmd.spawn().unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let lines = Arc::new(Mutex::new(Vec::new()));
        let stderr = Arc::new(Mutex::new(String::new()));
        let out = child.stdout.take().expect("piped stdout");
        let err = child.stderr.take().expect("piped stderr");
        {
            let lines = lines.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines().map_while(Result::ok) {
                    match serde_json::from_str::<Value>(&line) {
                        Ok(v) => lines.lock().unwrap().push(v),
                        Err(_) => eprintln!("peer stdout: {line}"),
                    }
                }
            });
        }
        {
            let stderr = stderr.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(err).lines().map_while(Result::ok) {
                    eprintln!("peer: {line}");
                    let mut s = stderr.lock().unwrap();
                    s.push_str(&line);
                    s.push('\n');
                }
            });
        }
        Peer { child, lines, stderr, name: name.to_owned() }
    }

    /// Lines so far.
    pub fn lines(&self) -> Vec<Value> {
        self.lines.lock().unwrap().clone()
    }

    /// Lines of `topic` so far.
    pub fn topic(&self, topic: &str) -> Vec<Value> {
        self.lines().into_iter().filter(|v| v["topic"] == topic).collect()
    }

    /// Waits until a line satisfies `f`; panics with the peer's stderr after `timeout`, or if
    /// the peer exits first.
    pub fn wait_for(&mut self, timeout: Duration, what: &str, f: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(v) = self.lines().into_iter().find(|v| f(v)) {
                return v;
            }
            if let Ok(Some(status)) = self.child.try_wait() {
                std::thread::sleep(Duration::from_millis(200));
                if let Some(v) = self.lines().into_iter().find(|v| f(v)) {
                    return v;
                }
                panic!("{} exited ({status}) before {what}; stderr:\n{}", self.name, self.stderr.lock().unwrap());
            }
            assert!(
                Instant::now() < deadline,
                "{}: no {what} within {timeout:?}; stderr:\n{}",
                self.name,
                self.stderr.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Whether the process is still running.
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// Its stderr so far.
    pub fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs the test `name` (this binary, `--exact`) in a private network namespace and returns
/// `true` when it did (the caller returns at once: the re-run did the work and its result is
/// asserted here); returns `false` when already inside one or when `unshare -n` is not
/// permitted, and the caller runs the test body itself.
pub fn in_netns(name: &str) -> bool {
    if std::env::var_os("MULLIGAN_IN_NETNS").is_some() {
        return false;
    }
    let probe = Command::new("unshare").args(["-n", "true"]).stdout(Stdio::null()).stderr(Stdio::null()).status();
    if !probe.is_ok_and(|s| s.success()) {
        eprintln!("unshare -n not permitted here: running {name} in the current network namespace (loopback only)");
        return false;
    }
    let exe = std::env::current_exe().expect("test binary path");
    let status = Command::new("unshare")
        .arg("-n")
        .arg("sh")
        .arg("-c")
        .arg("ip link set lo up && exec \"$0\" \"$1\" --exact --nocapture --test-threads=1")
        .arg(&exe)
        .arg(name)
        .env("MULLIGAN_IN_NETNS", "1")
        .status()
        .expect("unshare");
    assert!(status.success(), "{name} failed in its network namespace ({status})");
    true
}

/// A test's own DDS domain (tests run in parallel: no two share one).
pub fn domain(offset: u16) -> u16 {
    100 + offset
}
