//! Where a campaign's time went: the store's time ledger (`mulligan_store::store::TimeSpent`,
//! kept across resumes) summed per activity, and training per round and arm, for `campaign
//! status`, the report and the JSON progress log's `finished` event.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use mulligan_store::store::{Activity, Store, TimeSpent};
use serde_json::{Value, json};

use super::BASE_ARM;
use crate::{Failure, other};

/// What a row of training time is labelled with when it belongs to no arm: round 1's checkpoint,
/// shared by every arm.
const SHARED: &str = "shared checkpoint";

/// A campaign's time, summed.
#[derive(Debug, PartialEq)]
pub struct Split {
    /// Seconds per activity, every activity listed ([`Activity::ALL`]'s order).
    pub activities: Vec<(Activity, f64)>,
    /// Training seconds per round and arm (the arm's name, or the shared checkpoint), and per
    /// part (`data`, `actor`, `critic`, `external`).
    pub training: BTreeMap<(u32, String), BTreeMap<String, f64>>,
}

impl Split {
    /// The split of `store`'s ledger.
    pub fn of(store: &Store) -> Result<Split, Failure> {
        let rounds = store.rounds().map_err(other)?;
        let arms = store.arms().map_err(other)?;
        let rows = store.time_spent().map_err(other)?;
        Ok(Self::from_rows(
            &rows,
            |r| rounds.iter().find(|x| x.id == r).map(|x| x.index),
            |a| arms.iter().find(|x| x.id == a).map(|x| x.name.clone()),
        ))
    }

    fn from_rows(
        rows: &[TimeSpent],
        round_index: impl Fn(mulligan_store::store::RoundId) -> Option<u32>,
        arm_name: impl Fn(mulligan_store::store::ArmId) -> Option<String>,
    ) -> Split {
        let mut activities: Vec<(Activity, f64)> = Activity::ALL.iter().map(|&a| (a, 0.0)).collect();
        let mut training: BTreeMap<(u32, String), BTreeMap<String, f64>> = BTreeMap::new();
        for r in rows {
            if let Some(slot) = activities.iter_mut().find(|(a, _)| *a == r.activity) {
                slot.1 += r.seconds;
            }
            if r.activity == Activity::Training {
                let round = r.round.and_then(&round_index).unwrap_or(0);
                let arm = r.arm.and_then(&arm_name).filter(|n| n != BASE_ARM).unwrap_or_else(|| SHARED.into());
                *training.entry((round, arm)).or_default().entry(r.what.clone()).or_default() += r.seconds;
            }
        }
        Split { activities, training }
    }

    /// Every activity's seconds together.
    pub fn total_s(&self) -> f64 {
        self.activities.iter().map(|(_, s)| s).sum()
    }

    /// As JSON: `total_s`, `activities` (seconds by name) and `training` (a row per round and arm
    /// with its parts' seconds).
    pub fn json(&self) -> Value {
        let activities: serde_json::Map<String, Value> =
            self.activities.iter().map(|(a, s)| (a.as_str().to_owned(), json!(s))).collect();
        let training: Vec<Value> = self
            .training
            .iter()
            .map(|((round, arm), parts)| {
                json!({ "round": round, "arm": arm, "seconds": parts.values().sum::<f64>(), "parts": parts })
            })
            .collect();
        json!({ "total_s": self.total_s(), "activities": activities, "training": training })
    }

    /// As text, for `campaign status`.
    pub fn text(&self) -> String {
        let total = self.total_s();
        let share = |s: f64| if total > 0.0 { 100.0 * s / total } else { 0.0 };
        let mut out = format!("time: {total:.1} s of work recorded (wall clock, across resumes)\n");
        for (a, s) in &self.activities {
            let _ = writeln!(out, "  {:<10} {s:>9.1} s {:>5.1}%  {}", a.as_str(), share(*s), describe(*a));
        }
        if !self.training.is_empty() {
            out += "  training by round and arm:\n";
            for ((round, arm), parts) in &self.training {
                let detail: Vec<String> = parts.iter().map(|(p, s)| format!("{p} {s:.1}")).collect();
                let _ = writeln!(
                    out,
                    "    round {round}  {arm:<22} {:>8.1} s  ({})",
                    parts.values().sum::<f64>(),
                    detail.join(", ")
                );
            }
        }
        out
    }

    /// As an HTML section, for the report.
    pub fn html(&self) -> String {
        let total = self.total_s();
        let share = |s: f64| if total > 0.0 { 100.0 * s / total } else { 0.0 };
        let mut html = format!(
            "<h2>Where the time went</h2><p>{total:.1} s of work recorded (wall clock on the machine that ran it, kept across resumes; this report's own writing is counted in the next one).</p><table><tr><th>activity</th><th>seconds</th><th>share</th><th style=\"text-align:left\">what it is</th></tr>"
        );
        for (a, s) in &self.activities {
            let _ = write!(
                html,
                "<tr><td>{}</td><td>{s:.1}</td><td>{:.1}%</td><td style=\"text-align:left\">{}</td></tr>",
                a.as_str(),
                share(*s),
                describe(*a)
            );
        }
        html += "</table>";
        if !self.training.is_empty() {
            html += "<h3>Training by round and arm</h3><table><tr><th>round</th><th>arm</th><th>seconds</th><th style=\"text-align:left\">parts</th></tr>";
            for ((round, arm), parts) in &self.training {
                let detail: Vec<String> = parts.iter().map(|(p, s)| format!("{p} {s:.1} s")).collect();
                let _ = write!(
                    html,
                    "<tr><td>{round}</td><td>{arm}</td><td>{:.1}</td><td style=\"text-align:left\">{}</td></tr>",
                    parts.values().sum::<f64>(),
                    detail.join(", ")
                );
            }
            html += "</table>";
        }
        html
    }
}

/// What an activity's time is, in a few words.
fn describe(a: Activity) -> &'static str {
    match a {
        Activity::Training => "reading the data and training the models",
        Activity::Episodes => "running episodes (policy, robot, recording)",
        Activity::Operator => "resets and outcome labels: waiting for the robot and the operator",
        Activity::Planning => "choosing initial states (Alg. 2, Sobol blocks)",
        Activity::Reports => "writing reports",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mulligan_store::store::{ArmId, RoundId};

    fn row(round: Option<i64>, arm: Option<i64>, activity: Activity, what: &str, seconds: f64) -> TimeSpent {
        TimeSpent { round: round.map(RoundId), arm: arm.map(ArmId), activity, what: what.into(), seconds }
    }

    #[test]
    fn rows_sum_per_activity_and_training_per_round_and_arm() {
        let rows = [
            row(Some(10), None, Activity::Training, "actor", 3.0),
            row(Some(10), None, Activity::Training, "critic", 1.0),
            row(Some(11), Some(2), Activity::Training, "actor", 2.0),
            row(Some(11), Some(2), Activity::Training, "actor", 0.5),
            row(Some(11), Some(2), Activity::Episodes, "evaluation", 4.0),
            row(None, None, Activity::Reports, "report", 0.5),
        ];
        let round = |r: RoundId| Some(r.0 as u32 - 9);
        let arm = |a: ArmId| (a.0 == 2).then(|| "hg-dagger".to_string());
        let s = Split::from_rows(&rows, round, arm);
        assert_eq!(s.total_s(), 11.0);
        assert_eq!(s.activities[0], (Activity::Training, 6.5));
        assert_eq!(s.activities[1], (Activity::Episodes, 4.0));
        assert_eq!(s.activities[4], (Activity::Reports, 0.5));
        assert_eq!(s.training[&(1, SHARED.to_string())]["critic"], 1.0);
        assert_eq!(s.training[&(2, "hg-dagger".to_string())]["actor"], 2.5);
        let j = s.json();
        assert_eq!((j["total_s"].as_f64(), j["activities"]["operator"].as_f64()), (Some(11.0), Some(0.0)));
        assert_eq!(j["training"][1]["seconds"].as_f64(), Some(2.5));
        let t = s.text();
        assert!(t.contains("training         6.5 s  59.1%"), "{t}");
        assert!(t.contains("round 2  hg-dagger") && t.contains("actor 2.5"), "{t}");
        assert!(s.html().contains("<td>shared checkpoint</td>"));
    }
}
