//! The store's rows: the ids, the row types the API reads and writes, and the decoding of a
//! row, column by column, with every value checked (a bad one is [`StoreError::Corrupt`] naming
//! its table, column and id).

use std::path::PathBuf;

use mulligan_core::episode::{EpisodeKind, EpisodePurpose};
use rusqlite::Row;
use rusqlite::types::ValueRef;
use serde_json::Value;

use super::error::{Result, StoreError};
use super::hash::is_sha256_hex;

macro_rules! id_type {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
        pub struct $name(pub i64);
        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                self.0.fmt(f)
            }
        }
    };
}

id_type!(
    /// A row of `arms`.
    ArmId
);
id_type!(
    /// A row of `rounds`.
    RoundId
);
id_type!(
    /// A row of `plans`.
    PlanId
);
id_type!(
    /// A row of `picks`.
    PickId
);
id_type!(
    /// A row of `evaluation_blocks`.
    BlockId
);
id_type!(
    /// A row of `episodes`.
    EpisodeId
);
id_type!(
    /// A row of `model_versions`.
    ModelVersionId
);

/// The campaign (one per database).
#[derive(Clone, Debug, PartialEq)]
pub struct Campaign {
    /// Its name.
    pub name: String,
    /// The task plugin it runs.
    pub task: String,
    /// Free-form configuration.
    pub config: Value,
    /// Creation time, Unix milliseconds.
    pub created_at_ms: i64,
}

/// An arm: one method under comparison.
#[derive(Clone, Debug, PartialEq)]
pub struct Arm {
    /// Its id.
    pub id: ArmId,
    /// Its unique name.
    pub name: String,
    /// The method it runs.
    pub method: String,
    /// Free-form configuration.
    pub config: Value,
}

/// A campaign-wide round.
#[derive(Clone, Debug, PartialEq)]
pub struct Round {
    /// Its id.
    pub id: RoundId,
    /// Its index (0 = the base demonstrations).
    pub index: u32,
    /// A free-form note.
    pub note: String,
    /// Start time, Unix milliseconds.
    pub started_at_ms: i64,
}

/// A trained model of one arm in one round.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelVersion {
    /// Its id.
    pub id: ModelVersionId,
    /// The round it was trained for.
    pub round: RoundId,
    /// The arm it belongs to.
    pub arm: ArmId,
    /// Its name.
    pub name: String,
    /// Where the artifact is.
    pub path: String,
    /// The artifact's sha256.
    pub sha256: String,
    /// Registration time, Unix milliseconds.
    pub created_at_ms: i64,
}

/// One pick of a plan, to insert.
#[derive(Clone, Debug, PartialEq)]
pub struct NewPick {
    /// Why the planner picked it (e.g. `coverage`, `failure`, `evaluation`).
    pub reason: String,
    /// The index in the candidate set, if it came from one.
    pub candidate_index: Option<u64>,
    /// The index in the evaluation sequence, if it is an evaluation state.
    pub evaluation_index: Option<u64>,
    /// The initial state.
    pub initial_state: Value,
}

/// A stored pick.
#[derive(Clone, Debug, PartialEq)]
pub struct Pick {
    /// Its id.
    pub id: PickId,
    /// Its position in the plan (0-based, dense).
    pub position: u32,
    /// The pick itself.
    pub pick: NewPick,
}

/// A plan (one planner run) to insert, with its picks.
#[derive(Clone, Debug, PartialEq)]
pub struct NewPlan {
    /// The round.
    pub round: RoundId,
    /// The arm, or `None` for a plan shared by every arm (evaluation).
    pub arm: Option<ArmId>,
    /// What the picks will be run as.
    pub purpose: EpisodePurpose,
    /// The planner's inputs; stored canonically with their sha256 so the plan can be recomputed.
    pub inputs: Value,
    /// The picks, in order.
    pub picks: Vec<NewPick>,
}

/// A stored plan.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Its id.
    pub id: PlanId,
    /// The round.
    pub round: RoundId,
    /// The arm (`None` = shared).
    pub arm: Option<ArmId>,
    /// What the picks are run as.
    pub purpose: EpisodePurpose,
    /// The planner inputs.
    pub inputs: Value,
    /// [`canonical_sha256`] of the inputs (checked on read).
    pub inputs_sha256: String,
    /// Creation time, Unix milliseconds.
    pub created_at_ms: i64,
    /// The picks, by position.
    pub picks: Vec<Pick>,
}

/// A stored evaluation block with its blinding keys.
#[derive(Clone, Debug, PartialEq)]
pub struct EvaluationBlock {
    /// Its id.
    pub id: BlockId,
    /// The round.
    pub round: RoundId,
    /// The plan whose picks it evaluates, if any.
    pub plan: Option<PlanId>,
    /// Its index within the round.
    pub index: u32,
    /// (arm, blinded label), by arm id.
    pub keys: Vec<(ArmId, String)>,
}

/// An episode to begin (status `in_flight`).
#[derive(Clone, Debug, PartialEq)]
pub struct NewEpisode {
    /// The round.
    pub round: RoundId,
    /// The arm.
    pub arm: ArmId,
    /// What it is run for.
    pub purpose: EpisodePurpose,
    /// The plan pick it runs, if any.
    pub pick: Option<PickId>,
    /// The evaluation block, if any; the blinded label is then the block's key for the arm.
    pub block: Option<BlockId>,
    /// The initial state.
    pub initial_state: Value,
    /// Where its MCAP file is written (unique per episode).
    pub mcap_path: String,
}

/// How a finished episode went.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeOutcome {
    /// Whether the task was completed.
    pub success: bool,
    /// The stage it failed in, if it failed and that is known.
    pub failed_stage: Option<String>,
    /// A task score, if the task defines one.
    pub score: Option<f64>,
    /// Episode length in robot (or simulation) time, seconds.
    pub duration_s: f64,
    /// Wall-clock length, seconds.
    pub wall_duration_s: f64,
    /// Number of frames (control steps).
    pub frames: u64,
    /// Frames controlled by a human.
    pub human_frames: u64,
    /// Number of operator take-overs.
    pub interventions: u64,
    /// The sha256 of the closed MCAP file.
    pub mcap_sha256: String,
}

/// An episode's status.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EpisodeStatus {
    /// Being recorded (or its recorder crashed and the store has not been reopened yet).
    InFlight,
    /// Closed cleanly; its outcome and MCAP hash are set.
    Finished,
    /// Stopped without an outcome.
    Aborted,
}

impl EpisodeStatus {
    /// The stable name (`in_flight`, `finished`, `aborted`).
    pub const fn as_str(self) -> &'static str {
        match self {
            EpisodeStatus::InFlight => "in_flight",
            EpisodeStatus::Finished => "finished",
            EpisodeStatus::Aborted => "aborted",
        }
    }

    /// The status named `name`.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "in_flight" => Some(EpisodeStatus::InFlight),
            "finished" => Some(EpisodeStatus::Finished),
            "aborted" => Some(EpisodeStatus::Aborted),
            _ => None,
        }
    }
}

/// A finished episode's result, as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct FinishedEpisode {
    /// The paper's data kind, derived from purpose, outcome and human frames.
    pub kind: EpisodeKind,
    /// The outcome.
    pub outcome: EpisodeOutcome,
}

/// A stored episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Its id.
    pub id: EpisodeId,
    /// The round.
    pub round: RoundId,
    /// The arm.
    pub arm: ArmId,
    /// What it was run for.
    pub purpose: EpisodePurpose,
    /// The pick it ran.
    pub pick: Option<PickId>,
    /// The evaluation block.
    pub block: Option<BlockId>,
    /// The blinded label (set with `block`).
    pub blinded_label: Option<String>,
    /// The initial state.
    pub initial_state: Value,
    /// Its MCAP file.
    pub mcap_path: String,
    /// Its status.
    pub status: EpisodeStatus,
    /// Start time, Unix milliseconds.
    pub started_at_ms: i64,
    /// End time (finished or aborted), Unix milliseconds.
    pub ended_at_ms: Option<i64>,
    /// The result, when finished.
    pub finished: Option<FinishedEpisode>,
    /// Why it was aborted, when aborted.
    pub abort_reason: Option<String>,
}

/// Reads and validates the columns of one row.
pub(super) struct Cols<'r, 's> {
    row: &'r Row<'s>,
    table: &'static str,
    pub(super) id: i64,
}

impl<'r, 's> Cols<'r, 's> {
    pub(super) fn new(row: &'r Row<'s>, table: &'static str, id_column: &'static str) -> Result<Self> {
        let mut c = Cols { row, table, id: -1 };
        c.id = c.int(id_column)?;
        Ok(c)
    }

    pub(super) fn corrupt(&self, column: &'static str, reason: impl Into<String>) -> StoreError {
        StoreError::Corrupt { table: self.table, column, id: self.id, reason: reason.into() }
    }

    pub(super) fn value(&self, column: &'static str) -> Result<ValueRef<'r>> {
        self.row.get_ref(column).map_err(|e| self.corrupt(column, e.to_string()))
    }

    pub(super) fn opt_int(&self, column: &'static str) -> Result<Option<i64>> {
        match self.value(column)? {
            ValueRef::Null => Ok(None),
            ValueRef::Integer(i) => Ok(Some(i)),
            other => Err(self.corrupt(column, format!("expected an integer, found {:?}", other.data_type()))),
        }
    }

    pub(super) fn int(&self, column: &'static str) -> Result<i64> {
        self.opt_int(column)?.ok_or_else(|| self.corrupt(column, "is NULL"))
    }

    pub(super) fn opt_u64(&self, column: &'static str) -> Result<Option<u64>> {
        self.opt_int(column)?
            .map(|i| u64::try_from(i).map_err(|_| self.corrupt(column, format!("{i} is negative"))))
            .transpose()
    }

    pub(super) fn u32(&self, column: &'static str) -> Result<u32> {
        let i = self.int(column)?;
        u32::try_from(i).map_err(|_| self.corrupt(column, format!("{i} is not in 0..2^32")))
    }

    pub(super) fn opt_real(&self, column: &'static str) -> Result<Option<f64>> {
        match self.value(column)? {
            ValueRef::Null => Ok(None),
            ValueRef::Real(x) if x.is_finite() => Ok(Some(x)),
            ValueRef::Integer(i) => Ok(Some(i as f64)),
            other => Err(self.corrupt(column, format!("expected a finite real, found {other:?}"))),
        }
    }

    pub(super) fn opt_text(&self, column: &'static str) -> Result<Option<String>> {
        match self.value(column)? {
            ValueRef::Null => Ok(None),
            ValueRef::Text(t) => std::str::from_utf8(t)
                .map(|s| Some(s.to_owned()))
                .map_err(|e| self.corrupt(column, format!("not UTF-8: {e}"))),
            other => Err(self.corrupt(column, format!("expected text, found {:?}", other.data_type()))),
        }
    }

    pub(super) fn text(&self, column: &'static str) -> Result<String> {
        self.opt_text(column)?.ok_or_else(|| self.corrupt(column, "is NULL"))
    }

    pub(super) fn nonempty(&self, column: &'static str) -> Result<String> {
        let s = self.text(column)?;
        if s.is_empty() { Err(self.corrupt(column, "is empty")) } else { Ok(s) }
    }

    pub(super) fn json(&self, column: &'static str) -> Result<Value> {
        let s = self.text(column)?;
        serde_json::from_str(&s).map_err(|e| self.corrupt(column, format!("invalid JSON: {e}")))
    }

    pub(super) fn sha(&self, column: &'static str) -> Result<String> {
        let s = self.text(column)?;
        if is_sha256_hex(&s) { Ok(s) } else { Err(self.corrupt(column, format!("`{s}` is not a sha256"))) }
    }

    pub(super) fn purpose(&self, column: &'static str) -> Result<EpisodePurpose> {
        let s = self.text(column)?;
        EpisodePurpose::parse(&s).map_err(|e| self.corrupt(column, e.reason().to_owned()))
    }
}

/// An orphaned episode file that [`Store::open`] moved to quarantine
/// (see [`Store::quarantined_on_open`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Quarantined {
    /// Where it was.
    pub file: PathBuf,
    /// Where it is now.
    pub moved_to: PathBuf,
    /// Its size.
    pub bytes: u64,
}

pub(super) fn episode_row(row: &Row<'_>) -> Result<Episode> {
    let c = Cols::new(row, "episodes", "id")?;
    let status_s = c.text("status")?;
    let status =
        EpisodeStatus::parse(&status_s).ok_or_else(|| c.corrupt("status", format!("unknown status `{status_s}`")))?;
    let block = c.opt_int("block_id")?.map(BlockId);
    let blinded_label = c.opt_text("blinded_label")?;
    if block.is_some() != blinded_label.is_some() {
        return Err(c.corrupt("blinded_label", "must be set exactly when block_id is"));
    }
    let purpose = c.purpose("purpose")?;
    let finished = match status {
        EpisodeStatus::Finished => {
            let kind_s = c.text("kind")?;
            let kind = EpisodeKind::parse(&kind_s).map_err(|e| c.corrupt("kind", e.reason().to_owned()))?;
            let success = match c.int("success")? {
                0 => false,
                1 => true,
                n => return Err(c.corrupt("success", format!("{n} is not 0 or 1"))),
            };
            let need = |col| c.opt_u64(col)?.ok_or_else(|| c.corrupt(col, "is NULL in a finished episode"));
            let need_real = |col| c.opt_real(col)?.ok_or_else(|| c.corrupt(col, "is NULL in a finished episode"));
            let outcome = EpisodeOutcome {
                success,
                failed_stage: c.opt_text("failed_stage")?,
                score: c.opt_real("score")?,
                duration_s: need_real("duration_s")?,
                wall_duration_s: need_real("wall_duration_s")?,
                frames: need("frames")?,
                human_frames: need("human_frames")?,
                interventions: need("interventions")?,
                mcap_sha256: c.sha("mcap_sha256")?,
            };
            let derived =
                EpisodeKind::classify(purpose, success, outcome.human_frames as usize, outcome.frames as usize)
                    .map_err(|e| c.corrupt("human_frames", e.reason().to_owned()))?;
            if derived != kind {
                return Err(c.corrupt("kind", format!("`{kind}` but purpose, outcome and frames give `{derived}`")));
            }
            Some(FinishedEpisode { kind, outcome })
        }
        _ => None,
    };
    let abort_reason = c.opt_text("abort_reason")?;
    if status == EpisodeStatus::Aborted && abort_reason.is_none() {
        return Err(c.corrupt("abort_reason", "is NULL in an aborted episode"));
    }
    Ok(Episode {
        id: EpisodeId(c.id),
        round: RoundId(c.int("round_id")?),
        arm: ArmId(c.int("arm_id")?),
        purpose,
        pick: c.opt_int("pick_id")?.map(PickId),
        block,
        blinded_label,
        initial_state: c.json("initial_state_json")?,
        mcap_path: c.nonempty("mcap_path")?,
        status,
        started_at_ms: c.int("started_at_ms")?,
        ended_at_ms: c.opt_int("ended_at_ms")?,
        finished,
        abort_reason,
    })
}
