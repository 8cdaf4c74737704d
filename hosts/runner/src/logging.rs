//! The `mulligan` binary's logger: what the libraries report through `log` (the Franka plugin's
//! safety stops and rejected messages, the console's errors, the sim node's warnings) goes to
//! standard error at `MULLIGAN_LOG`'s level (`error`, `warn` — the default —, `info`, `debug`,
//! `trace`, `off`; other crates' records only at `error`, or at `debug` and finer) and, while a campaign runs, also to `campaign.log` in its folder (appended,
//! one line per record, with the time and level), so a stop on the robot is on file afterwards.

use std::io::Write;
use std::path::Path;
use std::sync::{Mutex, OnceLock, PoisonError};

use log::{LevelFilter, Log, Metadata, Record};

struct Logger {
    level: LevelFilter,
    file: Mutex<Option<std::fs::File>>,
}

static LOGGER: OnceLock<Logger> = OnceLock::new();

/// The level `MULLIGAN_LOG` names (default `warn`); an unknown name is an error naming it.
pub fn level_from_env() -> Result<LevelFilter, String> {
    match std::env::var("MULLIGAN_LOG") {
        Err(_) => Ok(LevelFilter::Warn),
        Ok(v) => v
            .parse::<LevelFilter>()
            .map_err(|_| format!("MULLIGAN_LOG: {v:?} is not one of off, error, warn, info, debug, trace")),
    }
}

/// Installs the logger at `level` (once per process; later calls change nothing).
pub fn install(level: LevelFilter) {
    let logger = LOGGER.get_or_init(|| Logger { level, file: Mutex::new(None) });
    if log::set_logger(logger).is_ok() {
        log::set_max_level(level);
    }
}

/// From now on, records also go to `path` (appended); an error says why it cannot be opened.
pub fn to_file(path: &Path) -> Result<(), String> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    if let Some(l) = LOGGER.get() {
        *l.file.lock().unwrap_or_else(PoisonError::into_inner) = Some(file);
    }
    Ok(())
}

fn line(record: &Record) -> String {
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    format!("{:.3} {:<5} {}: {}\n", now.as_secs_f64(), record.level(), record.target(), record.args())
}

impl Log for Logger {
    /// Our crates at the level; dependencies (RustDDS's discovery chatter, hyper) only their
    /// errors unless the level is `debug` or finer.
    fn enabled(&self, metadata: &Metadata) -> bool {
        let ours = metadata.target().starts_with("mulligan");
        metadata.level() <= self.level
            && (ours || metadata.level() == log::Level::Error || self.level >= LevelFilter::Debug)
    }

    fn log(&self, record: &Record) {
        if !self.enabled(record.metadata()) {
            return;
        }
        let text = line(record);
        let _ = std::io::stderr().lock().write_all(text.as_bytes());
        if let Some(f) = self.file.lock().unwrap_or_else(PoisonError::into_inner).as_mut() {
            let _ = f.write_all(text.as_bytes());
        }
    }

    fn flush(&self) {
        if let Some(f) = self.file.lock().unwrap_or_else(PoisonError::into_inner).as_mut() {
            let _ = f.flush();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_at_the_level_go_to_the_file_and_the_rest_do_not() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("campaign.log");
        install(LevelFilter::Warn);
        to_file(&path).unwrap();
        log::error!(target: "mulligan_franka_ros2::plugin", "safety stop: no robot state for longer than 100 ms");
        log::warn!("rejected: a message");
        log::info!("not at this level");
        log::warn!(target: "rustdds::rtps::writer", "a dependency's chatter");
        log::logger().flush();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("ERROR mulligan_franka_ros2::plugin: safety stop: no robot state"), "{text}");
        assert!(text.contains("WARN ") && text.contains("rejected: a message"), "{text}");
        assert!(!text.contains("not at this level") && !text.contains("chatter"), "{text}");
        assert!(to_file(&dir.path().join("no/such/folder/x.log")).unwrap_err().contains("cannot open"));
    }

    #[test]
    fn the_level_comes_from_mulligan_log() {
        // Only this test touches the variable.
        unsafe { std::env::set_var("MULLIGAN_LOG", "loud") };
        assert!(level_from_env().unwrap_err().contains("MULLIGAN_LOG"));
        unsafe { std::env::set_var("MULLIGAN_LOG", "debug") };
        assert_eq!(level_from_env(), Ok(LevelFilter::Debug));
        unsafe { std::env::remove_var("MULLIGAN_LOG") };
        assert_eq!(level_from_env(), Ok(LevelFilter::Warn));
    }
}
