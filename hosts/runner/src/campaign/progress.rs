//! Progress of a running campaign on standard error: a line per round and phase with episode
//! counts, success so far and an ETA (`bar`), nothing but errors (`quiet`), or one JSON object
//! per event (`json`) for scripts.

use std::io::Write;
use std::time::Instant;

use mulligan_core::episode::EpisodePurpose;

/// How progress is shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// A progress line per phase (redrawn in place on a terminal).
    Bar,
    /// Nothing but errors.
    Quiet,
    /// One JSON object per line.
    Json,
}

/// The progress reporter.
pub struct Progress {
    mode: Mode,
    round: u32,
    phase: String,
    total: usize,
    done: usize,
    successes: usize,
    run: usize,
    started: Instant,
    tty: bool,
    /// When the last training progress line or event was written (at most one per
    /// [`TRAINING_EVERY`], so long training shows it is alive without flooding the log).
    training_shown: Option<Instant>,
}

/// How often long training is reported, at most (`json` events; `bar` lines off a terminal).
pub const TRAINING_EVERY: std::time::Duration = std::time::Duration::from_secs(10);

impl Progress {
    /// A reporter in `mode`.
    pub fn new(mode: Mode) -> Self {
        use std::io::IsTerminal;
        Progress {
            mode,
            round: 0,
            phase: String::new(),
            total: 0,
            done: 0,
            successes: 0,
            run: 0,
            started: Instant::now(),
            tty: std::io::stderr().is_terminal(),
            training_shown: None,
        }
    }

    fn json(&self, value: serde_json::Value) {
        let _ = writeln!(std::io::stderr().lock(), "{value}");
    }

    fn line(&self) {
        let rate =
            if self.run > 0 { format!("{:.0}%", 100.0 * self.successes as f64 / self.run as f64) } else { "-".into() };
        let elapsed = self.started.elapsed().as_secs_f64();
        let eta = if self.run > 0 && self.total > self.done {
            format!("ETA {:.0} s", elapsed / self.run as f64 * (self.total - self.done) as f64)
        } else {
            String::new()
        };
        let text = format!(
            "round {} · {:<28} {:>4}/{:<4} episodes · success {rate:>4} · {eta}",
            self.round, self.phase, self.done, self.total
        );
        let mut err = std::io::stderr().lock();
        if self.tty {
            let _ = write!(err, "\r\x1b[2K{text}");
        } else if self.done == self.total {
            let _ = writeln!(err, "{text}");
        }
    }

    /// A new phase of `round` with `total` episodes.
    pub fn phase(&mut self, round: u32, phase: &str, total: usize) {
        if self.tty && self.mode == Mode::Bar && !self.phase.is_empty() {
            eprintln!();
        }
        (self.round, self.phase, self.total, self.done, self.successes, self.run) =
            (round, phase.into(), total, 0, 0, 0);
        self.started = Instant::now();
        match self.mode {
            Mode::Bar => self.line(),
            Mode::Json => {
                self.json(serde_json::json!({ "event": "phase", "round": round, "phase": phase, "episodes": total }))
            }
            Mode::Quiet => {}
        }
    }

    /// An episode of the phase finished.
    pub fn episode(&mut self, r: &EpisodeReport) {
        self.done += 1;
        self.run += 1;
        self.successes += usize::from(r.success);
        match self.mode {
            Mode::Bar => self.line(),
            Mode::Json => self.json(
                serde_json::json!({ "event": "episode", "round": self.round, "phase": self.phase, "episode": r }),
            ),
            Mode::Quiet => {}
        }
    }

    /// An episode of the phase that is not recorded finished (the oracle's diagnosis): counted
    /// on the bar; the JSON log has the phase's count, not each one.
    pub fn unrecorded(&mut self, success: bool) {
        self.done += 1;
        self.run += 1;
        self.successes += usize::from(success);
        if self.mode == Mode::Bar {
            self.line();
        }
    }

    /// An episode of the phase was already done (a resumed campaign).
    pub fn skip(&mut self) {
        self.done += 1;
        if self.mode == Mode::Bar {
            self.line();
        }
    }

    /// Training progress of `model`.
    pub fn training(&mut self, model: &str, step: usize, steps: usize, loss: f64) {
        if self.mode == Mode::Bar && self.tty {
            let _ = write!(
                std::io::stderr().lock(),
                "\r\x1b[2Kround {} · {:<28} {model} step {step}/{steps} · loss {loss:.4}",
                self.round,
                self.phase
            );
            return;
        }
        let Some(event) = self.training_event(model, step, steps, loss, Instant::now()) else { return };
        match self.mode {
            Mode::Json => self.json(event),
            Mode::Bar => {
                eprintln!("round {} · {} · {model} step {step}/{steps} · loss {loss:.4}", self.round, self.phase)
            }
            Mode::Quiet => {}
        }
    }

    /// The training event to show at `now`, if any: `trained` at the last step, `training` at
    /// most once per [`TRAINING_EVERY`] before it (the first after [`TRAINING_EVERY`] of it).
    fn training_event(
        &mut self,
        model: &str,
        step: usize,
        steps: usize,
        loss: f64,
        now: Instant,
    ) -> Option<serde_json::Value> {
        let (round, phase) = (self.round, &self.phase);
        if step == steps {
            self.training_shown = None;
            return Some(
                serde_json::json!({ "event": "trained", "round": round, "phase": phase, "model": model, "steps": steps, "loss": loss }),
            );
        }
        let since = *self.training_shown.get_or_insert(now);
        if now.duration_since(since) < TRAINING_EVERY {
            return None;
        }
        self.training_shown = Some(now);
        Some(
            serde_json::json!({ "event": "training", "round": round, "phase": phase, "model": model, "step": step, "steps": steps, "loss": loss }),
        )
    }

    /// A remark worth a line.
    pub fn note(&mut self, text: &str) {
        match self.mode {
            Mode::Bar => eprintln!("\n{text}"),
            Mode::Json => self.json(serde_json::json!({ "event": "note", "text": text })),
            Mode::Quiet => {}
        }
    }

    /// `seconds` of work on `activity` (`what` exactly, for `arm` if it belongs to one) of the
    /// current round: a `time` event in the JSON log (episodes carry theirs in their own event).
    pub fn time(&mut self, arm: Option<&str>, activity: &str, what: &str, seconds: f64) {
        if self.mode == Mode::Json {
            self.json(serde_json::json!({
                "event": "time", "round": self.round, "arm": arm, "activity": activity, "what": what, "seconds": seconds
            }));
        }
    }

    /// The campaign is complete: where its time went (every run of it), as the last line.
    pub fn finish(&mut self, time: &super::time::Split) {
        match self.mode {
            Mode::Bar => eprint!("\n{}", time.text()),
            Mode::Json => self.json(serde_json::json!({ "event": "finished", "time": time.json() })),
            Mode::Quiet => {}
        }
    }
}

/// What one episode did, for progress and logs.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EpisodeReport {
    /// What it was run for.
    #[serde(serialize_with = "purpose_name")]
    pub purpose: EpisodePurpose,
    /// Whether the task was completed.
    pub success: bool,
    /// The stage it failed at.
    pub failed_stage: Option<String>,
    /// Frames.
    pub frames: u64,
    /// Human frames.
    pub human_frames: u64,
    /// Take-overs.
    pub interventions: u64,
    /// The operator asked for a counterfactual demonstration.
    pub counterfactual_requested: bool,
    /// Wall-clock seconds, from the first observation to the recorded outcome.
    pub wall_s: f64,
    /// Wall-clock seconds waiting for the robot and the operator: the reset (placing the
    /// objects) and the outcome label.
    pub waited_s: f64,
    /// Messages the robot plugin rejected during the episode (left out of the JSON when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub robot_rejected: u64,
    /// Records the robot plugin dropped during the episode (left out when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub robot_dropped_records: u64,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

fn purpose_name<S: serde::Serializer>(p: &EpisodePurpose, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(p.as_str())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_training_is_reported_every_ten_seconds_and_at_its_end() {
        let mut p = Progress::new(Mode::Json);
        let t0 = Instant::now();
        let at = |s: u64| t0 + std::time::Duration::from_secs(s);
        assert_eq!(p.training_event("actor", 50, 1000, 0.5, at(0)), None);
        assert_eq!(p.training_event("actor", 100, 1000, 0.5, at(9)), None);
        let e = p.training_event("actor", 150, 1000, 0.4, at(10)).unwrap();
        assert_eq!((e["event"].as_str(), e["step"].as_u64()), (Some("training"), Some(150)));
        assert_eq!(p.training_event("actor", 200, 1000, 0.4, at(15)), None);
        assert!(p.training_event("actor", 250, 1000, 0.4, at(20)).is_some());
        assert_eq!(p.training_event("actor", 1000, 1000, 0.3, at(21)).unwrap()["event"], "trained");
        // The next model starts its own clock.
        assert_eq!(p.training_event("critic", 50, 100, 0.9, at(40)), None);
    }
}
