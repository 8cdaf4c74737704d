//! Runs an external trainer's shell command so that it cannot outlive or outrun the campaign:
//!
//! - it leads its own process group, and everything in the group is killed together (its
//!   Python, its data-loader workers): on the timeout, and when the runner dies (the shell gets
//!   `SIGKILL` as its parent-death signal, and the group's id is kept in `train.pid` so the next
//!   run kills whatever is left of it before it starts, checking the process's start time so a
//!   reused id is never hit);
//! - its output goes through a pipe into `train.log`, bounded: the first [`LOG_HEAD`] bytes and
//!   the last [`LOG_TAIL`] are kept, with a line saying how much was left out between.

use std::io::{Read, Write};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Bytes of output kept from the start of the run.
pub const LOG_HEAD: usize = 8 << 20;
/// Bytes of output kept from the end of the run.
pub const LOG_TAIL: usize = 1 << 20;

/// How a supervised command ended.
#[derive(Debug)]
pub enum Ended {
    /// It exited (successfully or not) within the timeout.
    Exited(ExitStatus),
    /// It ran past the timeout; its whole process group was killed.
    TimedOut,
}

/// The start time of process `pid` (clock ticks since boot, `/proc/PID/stat` field 22), if
/// it runs.
fn start_time(pid: i32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let rest = &stat[stat.rfind(')')? + 2..];
    rest.split_whitespace().nth(19)?.parse().ok()
}

fn kill_group(pgid: i32) {
    if pgid > 1 {
        // SAFETY: kill(2) with a negative pid signals the process group; no memory is involved.
        unsafe { libc::kill(-pgid, libc::SIGKILL) };
    }
}

/// The process group of the command running in `work_dir` (its `train.pid`: group id and
/// start time), if that process still runs with the same start time (not a reused pid).
pub fn running_group(work_dir: &Path) -> Option<i32> {
    let text = std::fs::read_to_string(work_dir.join("train.pid")).ok()?;
    let mut words = text.split_whitespace();
    let pgid: i32 = words.next()?.parse().ok()?;
    let started: u64 = words.next()?.parse().ok()?;
    (start_time(pgid) == Some(started)).then_some(pgid)
}

/// Kills what is left of an earlier run in `work_dir` ([`running_group`]). Returns whether it
/// killed.
pub fn kill_leftover(work_dir: &Path) -> bool {
    match running_group(work_dir) {
        Some(pgid) => {
            kill_group(pgid);
            true
        }
        None => false,
    }
}

/// Copies `from` into `log`, keeping the first [`LOG_HEAD`] and last [`LOG_TAIL`] bytes.
fn bounded_copy(mut from: impl Read, log: &mut std::fs::File) -> std::io::Result<()> {
    let mut buf = [0u8; 64 << 10];
    let (mut written, mut dropped) = (0usize, 0u64);
    let mut tail: std::collections::VecDeque<u8> = std::collections::VecDeque::new();
    loop {
        let n = match from.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        let head = n.min(LOG_HEAD - written);
        log.write_all(&buf[..head])?;
        written += head;
        tail.extend(&buf[head..n]);
        while tail.len() > LOG_TAIL {
            tail.pop_front();
            dropped += 1;
        }
    }
    if dropped > 0 {
        writeln!(log, "\n[... {dropped} bytes of output left out ...]")?;
    }
    let (a, b) = tail.as_slices();
    log.write_all(a)?;
    log.write_all(b)
}

/// Runs `sh -c command` in `work_dir` with `env`, its stdout and stderr into `log_path`
/// (bounded), for at most `timeout`.
pub fn run(
    command: &str,
    work_dir: &Path,
    env: &[(&str, &std::ffi::OsStr)],
    log_path: &Path,
    timeout: Duration,
) -> std::io::Result<Ended> {
    let mut log = std::fs::File::create(log_path)?;
    let (reader, writer) = std::io::pipe()?;
    let mut cmd = Command::new("sh");
    cmd.arg("-c").arg(command).current_dir(work_dir).stdin(Stdio::null());
    cmd.stdout(writer.try_clone()?).stderr(writer);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.process_group(0);
    // SAFETY: between fork and exec only async-signal-safe calls: prctl(2).
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            Ok(())
        });
    }
    let mut child = cmd.spawn()?;
    // The command holds the pipe's only writers now: the copy ends when the whole group has
    // closed it (exited, or killed).
    drop(cmd);
    let pgid = child.id() as i32;
    if let Some(started) = start_time(pgid) {
        std::fs::write(work_dir.join("train.pid"), format!("{pgid} {started}\n"))?;
    }
    let copier = std::thread::spawn(move || bounded_copy(reader, &mut log));
    let deadline = Instant::now() + timeout;
    let ended = loop {
        if let Some(status) = child.try_wait()? {
            break Ended::Exited(status);
        }
        if Instant::now() >= deadline {
            kill_group(pgid);
            let _ = child.wait();
            break Ended::TimedOut;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    // Whatever the shell left running in its group goes with it.
    kill_group(pgid);
    let _ = std::fs::remove_file(work_dir.join("train.pid"));
    copier.join().map_err(|_| std::io::Error::other("the log copier panicked"))??;
    Ok(ended)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_command_past_its_timeout_is_killed_with_its_children() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("train.log");
        let t = Instant::now();
        // The shell starts a grandchild that would outlive it.
        let ended = run("sleep 30 & echo started; wait", dir.path(), &[], &log, Duration::from_millis(500)).unwrap();
        assert!(matches!(ended, Ended::TimedOut), "{ended:?}");
        assert!(t.elapsed() < Duration::from_secs(10), "the grandchild held the log open");
        assert_eq!(std::fs::read_to_string(&log).unwrap(), "started\n");
        assert!(!dir.path().join("train.pid").exists());
    }

    #[test]
    fn output_is_bounded_to_its_head_and_tail() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("train.log");
        let total = LOG_HEAD + LOG_TAIL + 5_000_000;
        let cmd = format!("head -c {total} /dev/zero | tr '\\0' x; echo END");
        let ended = run(&cmd, dir.path(), &[], &log, Duration::from_secs(60)).unwrap();
        assert!(matches!(ended, Ended::Exited(s) if s.success()), "{ended:?}");
        let text = std::fs::read_to_string(&log).unwrap();
        assert!(text.len() < LOG_HEAD + LOG_TAIL + 100, "{}", text.len());
        assert!(text.contains("bytes of output left out") && text.ends_with("END\n"));
    }

    #[test]
    fn a_leftover_group_is_killed_only_if_it_is_the_same_process() {
        let dir = tempfile::tempdir().unwrap();
        let mut child = Command::new("sleep").arg("30").process_group(0).spawn().unwrap();
        let pid = child.id() as i32;
        let started = start_time(pid).unwrap();
        // A reused id (another start time) is left alone.
        std::fs::write(dir.path().join("train.pid"), format!("{pid} {}\n", started + 1)).unwrap();
        assert!(!kill_leftover(dir.path()));
        assert!(child.try_wait().unwrap().is_none());
        std::fs::write(dir.path().join("train.pid"), format!("{pid} {started}\n")).unwrap();
        assert!(kill_leftover(dir.path()));
        let status = child.wait().unwrap();
        assert!(!status.success());
        assert!(!kill_leftover(&dir.path().join("nothing")));
    }
}
