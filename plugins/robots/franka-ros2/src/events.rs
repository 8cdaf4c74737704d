//! The operator-event and reset-request texts exchanged over `std_msgs/String` topics.
//!
//! Operator events (from the operator's UI, a foot pedal node, or the simulated Franka node),
//! one per message on [`crate::config::Topics::operator_events`]:
//!
//! | text                       | meaning                                                     |
//! |----------------------------|-------------------------------------------------------------|
//! | `reset_confirmed EPISODE`  | the scene matches the reset card of reset request `EPISODE` |
//! | `success`                  | the episode succeeded (it ends)                             |
//! | `failure STAGE`            | it failed; `STAGE` is the earliest stage not held (it ends) |
//! | `counterfactual`           | the operator asks for a counterfactual demonstration        |
//! | `stage STAGE reached`      | a stage was reached (`lost`: a reached stage was lost)      |
//!
//! A reset request (runner → operator UI / simulator, on [`crate::config::Topics::reset_request`])
//! is a JSON object `{"episode": N, "purpose": "collection", "placement": {...}}` with the task
//! model's `Placement`.

use mulligan_core::task::{EventKind, Placement};
use mulligan_robot::EpisodePurpose;
use serde::{Deserialize, Serialize};

/// One parsed operator event.
#[derive(Clone, Debug, PartialEq)]
pub enum OperatorText {
    /// The reset of request `episode` is done.
    ResetConfirmed(u64),
    /// The episode succeeded.
    Success,
    /// The episode failed at `stage`.
    Failure(u32),
    /// A counterfactual demonstration is requested.
    Counterfactual,
    /// A stage event.
    Stage(u32, EventKind),
}

impl OperatorText {
    /// Parses one event text; the error says what is wrong with it.
    pub fn parse(text: &str) -> Result<Self, String> {
        let words: Vec<&str> = text.split_whitespace().collect();
        let number = |w: &str, what: &str| w.parse::<u64>().map_err(|_| format!("{what} {w:?} is not a number"));
        let stage =
            |w: &str| number(w, "stage").and_then(|n| u32::try_from(n).map_err(|_| format!("stage {n} is too large")));
        match words.as_slice() {
            ["reset_confirmed", n] => Ok(OperatorText::ResetConfirmed(number(n, "episode")?)),
            ["success"] => Ok(OperatorText::Success),
            ["failure", s] => Ok(OperatorText::Failure(stage(s)?)),
            ["counterfactual"] => Ok(OperatorText::Counterfactual),
            ["stage", s, "reached"] => Ok(OperatorText::Stage(stage(s)?, EventKind::Reached)),
            ["stage", s, "lost"] => Ok(OperatorText::Stage(stage(s)?, EventKind::Lost)),
            _ => Err(format!("unknown operator event {:?}", truncate(text))),
        }
    }

    /// The event's text.
    pub fn to_text(&self) -> String {
        match self {
            OperatorText::ResetConfirmed(n) => format!("reset_confirmed {n}"),
            OperatorText::Success => "success".into(),
            OperatorText::Failure(s) => format!("failure {s}"),
            OperatorText::Counterfactual => "counterfactual".into(),
            OperatorText::Stage(s, EventKind::Reached) => format!("stage {s} reached"),
            OperatorText::Stage(s, EventKind::Lost) => format!("stage {s} lost"),
        }
    }
}

fn truncate(s: &str) -> String {
    s.chars().take(60).collect()
}

/// A reset request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResetRequest {
    /// The plugin's episode counter (echoed by `reset_confirmed`).
    pub episode: u64,
    /// `demo`, `counterfactual`, `collection` or `evaluation`.
    pub purpose: String,
    /// The initial state to set up.
    pub placement: Placement,
}

impl ResetRequest {
    /// The purpose, parsed.
    pub fn purpose(&self) -> Result<EpisodePurpose, String> {
        EpisodePurpose::parse(&self.purpose).map_err(|e| format!("purpose: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn texts_round_trip_and_bad_ones_say_why() {
        for e in [
            OperatorText::ResetConfirmed(3),
            OperatorText::Success,
            OperatorText::Failure(1),
            OperatorText::Counterfactual,
            OperatorText::Stage(0, EventKind::Reached),
            OperatorText::Stage(1, EventKind::Lost),
        ] {
            assert_eq!(OperatorText::parse(&e.to_text()), Ok(e));
        }
        assert_eq!(OperatorText::parse("failure x"), Err("stage \"x\" is not a number".into()));
        assert!(OperatorText::parse("launch").unwrap_err().contains("unknown operator event"));
        assert!(OperatorText::parse("stage 99999999999 reached").unwrap_err().contains("too large"));
    }
}
