//! Where a campaign's wall-clock time went: one row per timed piece of work (training a model,
//! running an episode, waiting for the operator, planning, writing a report), kept across
//! resumes so `mulligan campaign status` and the report can show the split.

use rusqlite::params;
use serde::Serialize;

use super::error::{Result, invalid};
use super::rows::Cols;
use super::{ArmId, RoundId, Store, check_nonempty, now_ms};

/// What a campaign spent time on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Activity {
    /// Training models (reading the data, the actor's and the critic's steps, an external
    /// trainer's run).
    Training,
    /// Running episodes, from the first observation to the recorded outcome.
    Episodes,
    /// Waiting for the robot and the operator between episodes: resets (a person placing the
    /// objects, on a real robot) and outcome labels.
    Operator,
    /// Choosing initial states (Alg. 2, the Sobol blocks).
    Planning,
    /// Writing reports.
    Reports,
}

impl Activity {
    /// Every activity, in the order reports list them.
    pub const ALL: [Activity; 5] =
        [Activity::Training, Activity::Episodes, Activity::Operator, Activity::Planning, Activity::Reports];

    /// Its name in the store and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Activity::Training => "training",
            Activity::Episodes => "episodes",
            Activity::Operator => "operator",
            Activity::Planning => "planning",
            Activity::Reports => "reports",
        }
    }

    /// The activity named `s`.
    pub fn parse(s: &str) -> Option<Activity> {
        Self::ALL.into_iter().find(|a| a.as_str() == s)
    }
}

/// One timed piece of work.
#[derive(Clone, Debug, PartialEq)]
pub struct TimeSpent {
    /// The round it belongs to, if one.
    pub round: Option<RoundId>,
    /// The arm it belongs to, if one.
    pub arm: Option<ArmId>,
    /// What kind of work.
    pub activity: Activity,
    /// What exactly, within the activity (`actor`, `critic`, `data`, an episode's purpose, ...).
    pub what: String,
    /// Wall-clock seconds.
    pub seconds: f64,
}

impl Store {
    /// Records `t`; `seconds` must be finite and not negative, `what` not empty.
    pub fn add_time_spent(&mut self, t: &TimeSpent) -> Result<()> {
        check_nonempty("time_spent.what", &t.what)?;
        if !(t.seconds.is_finite() && t.seconds >= 0.0) {
            return Err(invalid("time_spent.seconds", format!("must be finite and not negative, got {}", t.seconds)));
        }
        self.conn
            .execute(
                "INSERT INTO time_spent (round_id, arm_id, activity, what, seconds, recorded_at_ms)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                params![t.round.map(|r| r.0), t.arm.map(|a| a.0), t.activity.as_str(), t.what, t.seconds, now_ms()],
            )
            .map_err(self.sql("insert time spent"))?;
        Ok(())
    }

    /// Every timed piece of work, in the order it was recorded.
    pub fn time_spent(&self) -> Result<Vec<TimeSpent>> {
        self.query_all("SELECT * FROM time_spent ORDER BY id", [], "read time spent", |row| {
            let c = Cols::new(row, "time_spent", "id")?;
            let name = c.text("activity")?;
            let activity = Activity::parse(&name).ok_or_else(|| c.corrupt("activity", format!("unknown `{name}`")))?;
            let seconds = c.opt_real("seconds")?.ok_or_else(|| c.corrupt("seconds", "is NULL"))?;
            if !(seconds.is_finite() && seconds >= 0.0) {
                return Err(c.corrupt("seconds", format!("{seconds} is not a duration")));
            }
            Ok(TimeSpent {
                round: c.opt_int("round_id")?.map(RoundId),
                arm: c.opt_int("arm_id")?.map(ArmId),
                activity,
                what: c.nonempty("what")?,
                seconds,
            })
        })
    }
}
