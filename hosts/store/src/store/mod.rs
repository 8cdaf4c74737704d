//! The campaign store: one embedded SQLite database per campaign (see [`crate::schema`]).
//!
//! - Opened in WAL mode with foreign keys on and `synchronous = FULL`, so a committed write
//!   survives a crash of the process (and of the machine).
//! - Every change that touches more than one row runs in one transaction: a rejected write
//!   (bad input, a constraint, an I/O error) leaves the database as it was.
//! - Every row read back is validated (types, enum names, JSON, hashes, invariants); a bad row is
//!   a [`StoreError::Corrupt`] naming its table, column and id, never a panic.
//! - [`Store::open`] is for the campaign's single writer: it takes an exclusive lock (`flock`)
//!   on the lock file `<database>.lock` next to the database (and on the database file, so a
//!   deleted lock file lets no second writer in), held until the [`Store`] is
//!   dropped (the OS releases it when the process dies, even by SIGKILL), so a second writer,
//!   in this process or another, gets [`StoreError::Locked`] naming the database and the lock
//!   file. It then marks episodes left `in_flight` by a crashed run as `aborted`
//!   ([`Store::mark_in_flight_aborted`]). Readers that may run while the writer records use
//!   [`Store::open_read_only`], which takes no lock.
//! - An episode file created just before a crash, before its row existed, is found on the next
//!   [`Store::open`] through the intent the recorder committed first, and moved (never
//!   deleted) to `quarantine/` beside it, with a line in `quarantine/quarantine.log`; see
//!   [`Store::quarantined_on_open`].
//!
//! This module is the [`Store`] and its queries; beside it are the errors (`error`), the hashes
//! (`hash`), the writer's lock (`lock`), the row types with their checked decoding (`rows`) and
//! the time ledger (`time`), all re-exported here.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use mulligan_core::episode::{EpisodeKind, EpisodePurpose};
use rusqlite::{Connection, OptionalExtension, Row, Transaction, params};
use serde_json::Value;

use crate::schema::{MIGRATIONS, SCHEMA_VERSION};

mod error;
mod hash;
mod lock;
mod quarantine;
mod rows;
mod time;

pub use error::{Result, StoreError};
use error::{invalid, sql_err};
use hash::check_sha;
pub use hash::{canonical_json, canonical_sha256, sha256_hex};
pub use lock::lock_path;
use lock::lock_writer;
pub use rows::*;
use rows::{Cols, episode_row};
pub use time::{Activity, TimeSpent};

fn check_nonempty(field: &str, s: &str) -> Result<()> {
    if s.is_empty() { Err(invalid(field, "must not be empty")) } else { Ok(()) }
}

fn now_ms() -> i64 {
    let d = SystemTime::now().duration_since(UNIX_EPOCH).unwrap_or(Duration::ZERO);
    i64::try_from(d.as_millis()).unwrap_or(i64::MAX)
}

fn to_i64(field: &str, n: u64) -> Result<i64> {
    i64::try_from(n).map_err(|_| invalid(field, format!("{n} does not fit the store's 64-bit integers")))
}

/// An open campaign store.
#[derive(Debug)]
pub struct Store {
    conn: Connection,
    path: PathBuf,
    aborted_on_open: Vec<EpisodeId>,
    quarantined_on_open: Vec<Quarantined>,
    /// The writer's lock (`None` when read-only); released when dropped.
    _lock: Option<(File, File)>,
}

impl Store {
    /// Opens the store at `path`, creating the file if it does not exist, applying pending
    /// migrations and marking episodes left `in_flight` as aborted (see
    /// [`Store::aborted_on_open`]). Use it from the campaign's single writer.
    ///
    /// Fails with [`StoreError::Locked`] if another writer (another process, or another `Store`
    /// in this one) has the campaign open.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let lock = lock_writer(&path)?;
        let conn =
            Connection::open(&path).map_err(|source| StoreError::Sqlite { path: path.clone(), op: "open", source })?;
        let mut store =
            Store { conn, path, aborted_on_open: Vec::new(), quarantined_on_open: Vec::new(), _lock: Some(lock) };
        store.configure()?;
        store.migrate()?;
        store.aborted_on_open = store.mark_in_flight_aborted("in flight when the store was reopened")?;
        store.quarantined_on_open = store.quarantine_orphans()?;
        Ok(store)
    }

    /// Opens an existing store read-only, for readers that run beside the writer (listing
    /// episodes, exporting data sets): no migration, no marking of in-flight episodes, every
    /// write fails. The schema version must be this build's.
    pub fn open_read_only(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let flags = rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let conn = Connection::open_with_flags(&path, flags).map_err(|source| StoreError::Sqlite {
            path: path.clone(),
            op: "open read-only",
            source,
        })?;
        let store = Store { conn, path, aborted_on_open: Vec::new(), quarantined_on_open: Vec::new(), _lock: None };
        store.conn.busy_timeout(Duration::from_secs(5)).map_err(store.sql("set busy_timeout"))?;
        let found = store.schema_version()?;
        if found == 0 {
            // No schema at all: an empty file, or a database that is not a campaign store.
            return Err(invalid(
                "schema version",
                format!(
                    "{} is not a Mulligan campaign store (it has no schema: an empty file, or another database)",
                    store.path.display()
                ),
            ));
        }
        if found != i64::from(SCHEMA_VERSION) {
            if found > i64::from(SCHEMA_VERSION) {
                return Err(StoreError::TooNew { path: store.path.clone(), found, supported: SCHEMA_VERSION });
            }
            return Err(invalid(
                "schema version",
                format!(
                    "{} has schema version {found}, this build reads {SCHEMA_VERSION}; open it read-write once to migrate",
                    store.path.display()
                ),
            ));
        }
        Ok(store)
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The episodes [`Store::open`] found `in_flight` and marked aborted.
    pub fn aborted_on_open(&self) -> &[EpisodeId] {
        &self.aborted_on_open
    }

    fn sql(&self, op: &'static str) -> impl FnOnce(rusqlite::Error) -> StoreError + '_ {
        move |source| StoreError::Sqlite { path: self.path.clone(), op, source }
    }

    fn configure(&self) -> Result<()> {
        let mode: String = self
            .conn
            .pragma_update_and_check(None, "journal_mode", "WAL", |r| r.get(0))
            .map_err(self.sql("set journal_mode"))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(invalid("journal_mode", format!("SQLite refused WAL mode (got `{mode}`)")));
        }
        self.conn.pragma_update(None, "foreign_keys", true).map_err(self.sql("enable foreign_keys"))?;
        self.conn.pragma_update(None, "synchronous", "FULL").map_err(self.sql("set synchronous"))?;
        self.conn.busy_timeout(Duration::from_secs(5)).map_err(self.sql("set busy_timeout"))?;
        Ok(())
    }

    /// `PRAGMA user_version`: the number of migrations applied.
    pub fn schema_version(&self) -> Result<i64> {
        self.conn.pragma_query_value(None, "user_version", |r| r.get(0)).map_err(self.sql("read user_version"))
    }

    fn migrate(&mut self) -> Result<()> {
        let found = self.schema_version()?;
        if found > i64::from(SCHEMA_VERSION) || found < 0 {
            return Err(StoreError::TooNew { path: self.path.clone(), found, supported: SCHEMA_VERSION });
        }
        for (i, sql) in MIGRATIONS.iter().enumerate().skip(found as usize) {
            let path = self.path.clone();
            let err = |source| StoreError::Sqlite { path: path.clone(), op: "migrate", source };
            let tx = self.conn.transaction().map_err(err)?;
            tx.execute_batch(sql).map_err(err)?;
            tx.pragma_update(None, "user_version", (i + 1) as i64).map_err(err)?;
            tx.commit().map_err(err)?;
        }
        Ok(())
    }

    fn tx(&mut self) -> Result<(Transaction<'_>, PathBuf)> {
        let path = self.path.clone();
        let tx = self
            .conn
            .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
            .map_err(|source| StoreError::Sqlite { path: path.clone(), op: "begin transaction", source })?;
        Ok((tx, path))
    }

    /// Marks every `in_flight` episode aborted with `reason`, in one transaction; returns them.
    pub fn mark_in_flight_aborted(&mut self, reason: &str) -> Result<Vec<EpisodeId>> {
        let (tx, path) = self.tx()?;
        let err = |op| sql_err(&path, op);
        let ids = {
            let mut stmt =
                tx.prepare("SELECT id FROM episodes WHERE status = 'in_flight' ORDER BY id").map_err(err("abort"))?;
            let ids = stmt.query_map([], |r| r.get::<_, i64>(0)).map_err(err("abort"))?;
            ids.collect::<rusqlite::Result<Vec<_>>>().map_err(err("abort"))?
        };
        tx.execute(
            "UPDATE episodes SET status = 'aborted', abort_reason = ?1, ended_at_ms = ?2 WHERE status = 'in_flight'",
            params![reason, now_ms()],
        )
        .map_err(err("abort"))?;
        tx.commit().map_err(err("commit"))?;
        Ok(ids.into_iter().map(EpisodeId).collect())
    }

    // ----- campaign -----

    /// Sets the campaign (once).
    pub fn init_campaign(&mut self, name: &str, task: &str, config: &Value) -> Result<Campaign> {
        check_nonempty("campaign.name", name)?;
        check_nonempty("campaign.task", task)?;
        if self.campaign()?.is_some() {
            return Err(invalid("campaign", "this store already has a campaign"));
        }
        let created_at_ms = now_ms();
        self.conn
            .execute(
                "INSERT INTO campaign (id, name, task, config_json, created_at_ms) VALUES (1, ?1, ?2, ?3, ?4)",
                params![name, task, canonical_json(config), created_at_ms],
            )
            .map_err(self.sql("insert campaign"))?;
        Ok(Campaign { name: name.to_owned(), task: task.to_owned(), config: config.clone(), created_at_ms })
    }

    /// The campaign, if set.
    pub fn campaign(&self) -> Result<Option<Campaign>> {
        let mut stmt = self.conn.prepare("SELECT * FROM campaign").map_err(self.sql("read campaign"))?;
        let mut rows = stmt.query([]).map_err(self.sql("read campaign"))?;
        let Some(row) = rows.next().map_err(self.sql("read campaign"))? else { return Ok(None) };
        let c = Cols::new(row, "campaign", "id")?;
        Ok(Some(Campaign {
            name: c.nonempty("name")?,
            task: c.nonempty("task")?,
            config: c.json("config_json")?,
            created_at_ms: c.int("created_at_ms")?,
        }))
    }

    // ----- arms, rounds, model versions -----

    /// Adds an arm.
    pub fn add_arm(&mut self, name: &str, method: &str, config: &Value) -> Result<ArmId> {
        check_nonempty("arm.name", name)?;
        check_nonempty("arm.method", method)?;
        self.conn
            .execute(
                "INSERT INTO arms (name, method, config_json) VALUES (?1, ?2, ?3)",
                params![name, method, canonical_json(config)],
            )
            .map_err(self.sql("insert arm"))?;
        Ok(ArmId(self.conn.last_insert_rowid()))
    }

    /// Every arm, by id.
    pub fn arms(&self) -> Result<Vec<Arm>> {
        self.query_all("SELECT * FROM arms ORDER BY id", [], "read arms", |row| {
            let c = Cols::new(row, "arms", "id")?;
            Ok(Arm {
                id: ArmId(c.id),
                name: c.nonempty("name")?,
                method: c.nonempty("method")?,
                config: c.json("config_json")?,
            })
        })
    }

    /// Adds round `index`.
    pub fn add_round(&mut self, index: u32, note: &str) -> Result<RoundId> {
        self.conn
            .execute(
                "INSERT INTO rounds (idx, note, started_at_ms) VALUES (?1, ?2, ?3)",
                params![index, note, now_ms()],
            )
            .map_err(self.sql("insert round"))?;
        Ok(RoundId(self.conn.last_insert_rowid()))
    }

    /// Every round, by index.
    pub fn rounds(&self) -> Result<Vec<Round>> {
        self.query_all("SELECT * FROM rounds ORDER BY idx", [], "read rounds", |row| {
            let c = Cols::new(row, "rounds", "id")?;
            Ok(Round {
                id: RoundId(c.id),
                index: c.u32("idx")?,
                note: c.text("note")?,
                started_at_ms: c.int("started_at_ms")?,
            })
        })
    }

    /// Registers the model an arm was trained to in a round.
    pub fn add_model_version(
        &mut self,
        round: RoundId,
        arm: ArmId,
        name: &str,
        path: &str,
        sha256: &str,
    ) -> Result<ModelVersionId> {
        check_nonempty("model_version.name", name)?;
        check_sha("model_version.sha256", sha256)?;
        self.conn
            .execute(
                "INSERT INTO model_versions (round_id, arm_id, name, path, sha256, created_at_ms)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                params![round.0, arm.0, name, path, sha256, now_ms()],
            )
            .map_err(self.sql("insert model version"))?;
        Ok(ModelVersionId(self.conn.last_insert_rowid()))
    }

    /// The model versions of a round, by arm.
    pub fn model_versions(&self, round: RoundId) -> Result<Vec<ModelVersion>> {
        self.query_all(
            "SELECT * FROM model_versions WHERE round_id = ?1 ORDER BY arm_id",
            [round.0],
            "read model versions",
            |row| {
                let c = Cols::new(row, "model_versions", "id")?;
                Ok(ModelVersion {
                    id: ModelVersionId(c.id),
                    round: RoundId(c.int("round_id")?),
                    arm: ArmId(c.int("arm_id")?),
                    name: c.nonempty("name")?,
                    path: c.text("path")?,
                    sha256: c.sha("sha256")?,
                    created_at_ms: c.int("created_at_ms")?,
                })
            },
        )
    }

    // ----- plans -----

    /// Stores a plan and its picks in one transaction; returns the plan id and the pick ids.
    pub fn add_plan(&mut self, plan: &NewPlan) -> Result<(PlanId, Vec<PickId>)> {
        for (i, p) in plan.picks.iter().enumerate() {
            check_nonempty(&format!("picks[{i}].reason"), &p.reason)?;
        }
        let inputs_json = canonical_json(&plan.inputs);
        let inputs_sha = sha256_hex(inputs_json.as_bytes());
        let created = now_ms();
        let cand: Vec<Option<i64>> = plan
            .picks
            .iter()
            .enumerate()
            .map(|(i, p)| p.candidate_index.map(|n| to_i64(&format!("picks[{i}].candidate_index"), n)).transpose())
            .collect::<Result<_>>()?;
        let eval: Vec<Option<i64>> = plan
            .picks
            .iter()
            .enumerate()
            .map(|(i, p)| p.evaluation_index.map(|n| to_i64(&format!("picks[{i}].evaluation_index"), n)).transpose())
            .collect::<Result<_>>()?;
        let (tx, path) = self.tx()?;
        let err = |op| sql_err(&path, op);
        tx.execute(
            "INSERT INTO plans (round_id, arm_id, purpose, inputs_sha256, inputs_json, created_at_ms)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![plan.round.0, plan.arm.map(|a| a.0), plan.purpose.as_str(), inputs_sha, inputs_json, created],
        )
        .map_err(err("insert plan"))?;
        let plan_id = tx.last_insert_rowid();
        let mut picks = Vec::with_capacity(plan.picks.len());
        {
            let mut stmt = tx
                .prepare(
                    "INSERT INTO picks (plan_id, position, reason, candidate_index, evaluation_index, initial_state_json)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                )
                .map_err(err("insert pick"))?;
            for (i, p) in plan.picks.iter().enumerate() {
                stmt.execute(params![plan_id, i as i64, p.reason, cand[i], eval[i], canonical_json(&p.initial_state)])
                    .map_err(err("insert pick"))?;
                picks.push(PickId(tx.last_insert_rowid()));
            }
        }
        tx.commit().map_err(err("commit plan"))?;
        Ok((PlanId(plan_id), picks))
    }

    /// A plan with its picks; its inputs hash is re-checked.
    pub fn plan(&self, id: PlanId) -> Result<Plan> {
        let plans =
            self.query_all("SELECT * FROM plans WHERE id = ?1", [id.0], "read plan", |row| self.plan_row(row))?;
        plans.into_iter().next().ok_or(StoreError::NotFound { table: "plans", id: id.0 })
    }

    /// The plans of a round, by id.
    pub fn plans(&self, round: RoundId) -> Result<Vec<Plan>> {
        self.query_all("SELECT * FROM plans WHERE round_id = ?1 ORDER BY id", [round.0], "read plans", |row| {
            self.plan_row(row)
        })
    }

    fn plan_row(&self, row: &Row<'_>) -> Result<Plan> {
        let c = Cols::new(row, "plans", "id")?;
        let inputs_json = c.text("inputs_json")?;
        let inputs: Value =
            serde_json::from_str(&inputs_json).map_err(|e| c.corrupt("inputs_json", format!("invalid JSON: {e}")))?;
        let inputs_sha256 = c.sha("inputs_sha256")?;
        if canonical_sha256(&inputs) != inputs_sha256 {
            return Err(c.corrupt("inputs_sha256", "does not match the sha256 of the canonical inputs_json"));
        }
        let id = c.id;
        let picks =
            self.query_all("SELECT * FROM picks WHERE plan_id = ?1 ORDER BY position", [id], "read picks", |row| {
                let c = Cols::new(row, "picks", "id")?;
                Ok(Pick {
                    id: PickId(c.id),
                    position: c.u32("position")?,
                    pick: NewPick {
                        reason: c.nonempty("reason")?,
                        candidate_index: c.opt_u64("candidate_index")?,
                        evaluation_index: c.opt_u64("evaluation_index")?,
                        initial_state: c.json("initial_state_json")?,
                    },
                })
            })?;
        for (i, p) in picks.iter().enumerate() {
            if p.position as usize != i {
                return Err(StoreError::Corrupt {
                    table: "picks",
                    column: "position",
                    id: p.id.0,
                    reason: format!("plan {id} has a gap: expected position {i}, found {}", p.position),
                });
            }
        }
        Ok(Plan {
            id: PlanId(id),
            round: RoundId(c.int("round_id")?),
            arm: c.opt_int("arm_id")?.map(ArmId),
            purpose: c.purpose("purpose")?,
            inputs,
            inputs_sha256,
            created_at_ms: c.int("created_at_ms")?,
            picks,
        })
    }

    // ----- evaluation blocks -----

    /// Adds an evaluation block with its blinding keys (arm → label) in one transaction.
    pub fn add_evaluation_block(
        &mut self,
        round: RoundId,
        plan: Option<PlanId>,
        index: u32,
        keys: &[(ArmId, &str)],
    ) -> Result<BlockId> {
        for (i, (_, label)) in keys.iter().enumerate() {
            check_nonempty(&format!("keys[{i}].label"), label)?;
        }
        let (tx, path) = self.tx()?;
        let err = |op| sql_err(&path, op);
        tx.execute(
            "INSERT INTO evaluation_blocks (round_id, plan_id, idx) VALUES (?1, ?2, ?3)",
            params![round.0, plan.map(|p| p.0), index],
        )
        .map_err(err("insert evaluation block"))?;
        let block = tx.last_insert_rowid();
        for (arm, label) in keys {
            tx.execute(
                "INSERT INTO blinding_keys (block_id, arm_id, label) VALUES (?1, ?2, ?3)",
                params![block, arm.0, label],
            )
            .map_err(err("insert blinding key"))?;
        }
        tx.commit().map_err(err("commit evaluation block"))?;
        Ok(BlockId(block))
    }

    /// The evaluation blocks of a round, by index, with their keys.
    pub fn evaluation_blocks(&self, round: RoundId) -> Result<Vec<EvaluationBlock>> {
        self.query_all(
            "SELECT * FROM evaluation_blocks WHERE round_id = ?1 ORDER BY idx",
            [round.0],
            "read evaluation blocks",
            |row| {
                let c = Cols::new(row, "evaluation_blocks", "id")?;
                let keys = self.query_all(
                    "SELECT * FROM blinding_keys WHERE block_id = ?1 ORDER BY arm_id",
                    [c.id],
                    "read blinding keys",
                    |row| {
                        let k = Cols::new(row, "blinding_keys", "block_id")?;
                        Ok((ArmId(k.int("arm_id")?), k.nonempty("label")?))
                    },
                )?;
                Ok(EvaluationBlock {
                    id: BlockId(c.id),
                    round: RoundId(c.int("round_id")?),
                    plan: c.opt_int("plan_id")?.map(PlanId),
                    index: c.u32("idx")?,
                    keys,
                })
            },
        )
    }

    // ----- episodes -----

    /// Records the start of an episode (status `in_flight`).
    pub fn begin_episode(&mut self, e: &NewEpisode) -> Result<EpisodeId> {
        check_nonempty("episode.mcap_path", &e.mcap_path)?;
        if e.purpose == EpisodePurpose::Evaluation && e.block.is_none() {
            return Err(invalid("episode.block", "an evaluation episode belongs to an evaluation block"));
        }
        let (tx, path) = self.tx()?;
        let err = |op| sql_err(&path, op);
        let label = match e.block {
            None => None,
            Some(b) => Some(
                tx.query_row(
                    "SELECT label FROM blinding_keys WHERE block_id = ?1 AND arm_id = ?2",
                    params![b.0, e.arm.0],
                    |r| r.get::<_, String>(0),
                )
                .optional()
                .map_err(err("read blinding key"))?
                .ok_or_else(|| invalid("episode.block", format!("block {b} has no blinding key for arm {}", e.arm)))?,
            ),
        };
        tx.execute(
            "INSERT INTO episodes (round_id, arm_id, purpose, pick_id, block_id, blinded_label, initial_state_json,
                                   mcap_path, status, started_at_ms)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, 'in_flight', ?9)",
            params![
                e.round.0,
                e.arm.0,
                e.purpose.as_str(),
                e.pick.map(|p| p.0),
                e.block.map(|b| b.0),
                label,
                canonical_json(&e.initial_state),
                e.mcap_path,
                now_ms()
            ],
        )
        .map_err(err("insert episode"))?;
        let id = tx.last_insert_rowid();
        tx.execute("DELETE FROM file_intents WHERE path = ?1", [&e.mcap_path]).map_err(err("clear file intent"))?;
        tx.commit().map_err(err("commit episode"))?;
        Ok(EpisodeId(id))
    }

    /// Closes an `in_flight` episode with its outcome; the data kind is derived with
    /// [`EpisodeKind::classify`] (which rejects e.g. human frames in an evaluation).
    pub fn finish_episode(&mut self, id: EpisodeId, o: &EpisodeOutcome) -> Result<EpisodeKind> {
        check_sha("outcome.mcap_sha256", &o.mcap_sha256)?;
        for (field, x) in [("outcome.duration_s", o.duration_s), ("outcome.wall_duration_s", o.wall_duration_s)] {
            if !(x.is_finite() && x >= 0.0) {
                return Err(invalid(field, format!("{x} is not a finite non-negative number of seconds")));
            }
        }
        if let Some(s) = o.score
            && !s.is_finite()
        {
            return Err(invalid("outcome.score", format!("{s} is not finite")));
        }
        let frames = to_i64("outcome.frames", o.frames)?;
        let human = to_i64("outcome.human_frames", o.human_frames)?;
        let interventions = to_i64("outcome.interventions", o.interventions)?;
        let episode = self.episode(id)?;
        if episode.status != EpisodeStatus::InFlight {
            return Err(invalid("episode", format!("episode {id} is {}, not in_flight", episode.status.as_str())));
        }
        let kind = EpisodeKind::classify(episode.purpose, o.success, o.human_frames as usize, o.frames as usize)
            .map_err(|e| invalid(format!("outcome.{}", e.field()), e.reason()))?;
        let (tx, path) = self.tx()?;
        let err = |op| sql_err(&path, op);
        let n = tx
            .execute(
                "UPDATE episodes SET status = 'finished', kind = ?2, success = ?3, failed_stage = ?4, score = ?5,
                     duration_s = ?6, wall_duration_s = ?7, frames = ?8, human_frames = ?9, interventions = ?10,
                     mcap_sha256 = ?11, ended_at_ms = ?12
                 WHERE id = ?1 AND status = 'in_flight'",
                params![
                    id.0,
                    kind.as_str(),
                    o.success,
                    o.failed_stage,
                    o.score,
                    o.duration_s,
                    o.wall_duration_s,
                    frames,
                    human,
                    interventions,
                    o.mcap_sha256,
                    now_ms()
                ],
            )
            .map_err(err("finish episode"))?;
        if n != 1 {
            return Err(invalid("episode", format!("episode {id} is no longer in_flight")));
        }
        tx.commit().map_err(err("commit finish"))?;
        Ok(kind)
    }

    /// Marks an `in_flight` episode aborted.
    pub fn abort_episode(&mut self, id: EpisodeId, reason: &str) -> Result<()> {
        check_nonempty("abort reason", reason)?;
        let n = self
            .conn
            .execute(
                "UPDATE episodes SET status = 'aborted', abort_reason = ?2, ended_at_ms = ?3
                 WHERE id = ?1 AND status = 'in_flight'",
                params![id.0, reason, now_ms()],
            )
            .map_err(self.sql("abort episode"))?;
        if n == 1 { Ok(()) } else { Err(invalid("episode", format!("episode {id} is not in_flight"))) }
    }

    /// One episode.
    pub fn episode(&self, id: EpisodeId) -> Result<Episode> {
        let mut v = self.query_all("SELECT * FROM episodes WHERE id = ?1", [id.0], "read episode", episode_row)?;
        v.pop().ok_or(StoreError::NotFound { table: "episodes", id: id.0 })
    }

    /// Every episode, by id.
    pub fn episodes(&self) -> Result<Vec<Episode>> {
        self.query_all("SELECT * FROM episodes ORDER BY id", [], "read episodes", episode_row)
    }

    fn query_all<T, P: rusqlite::Params>(
        &self,
        sql: &str,
        params: P,
        op: &'static str,
        mut f: impl FnMut(&Row<'_>) -> Result<T>,
    ) -> Result<Vec<T>> {
        let mut stmt = self.conn.prepare(sql).map_err(self.sql(op))?;
        let mut rows = stmt.query(params).map_err(self.sql(op))?;
        let mut out = Vec::new();
        while let Some(row) = rows.next().map_err(self.sql(op))? {
            out.push(f(row)?);
        }
        Ok(out)
    }

    /// The raw connection, for tests and tools that need SQL the API does not offer.
    #[doc(hidden)]
    pub fn connection(&self) -> &Connection {
        &self.conn
    }
}
