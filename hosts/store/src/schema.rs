//! The campaign database's schema and its versioned migrations.
//!
//! `PRAGMA user_version` holds the number of migrations applied. Each migration runs in its own
//! transaction together with the `user_version` bump, so a crash mid-migration leaves the previous
//! version intact. Migrations are append-only: never edit a released one, add the next.
//!
//! Tables are `STRICT` (SQLite checks column types) and carry `CHECK` constraints for the enums
//! and invariants; the Rust side validates every row it reads back as well, because a file may
//! have been written by another tool.

/// The migrations, in order; `MIGRATIONS[i]` takes the schema from version `i` to `i + 1`.
pub(crate) const MIGRATIONS: &[&str] = &[V1, V2, V3];

/// The schema version this build writes and reads.
pub const SCHEMA_VERSION: u32 = MIGRATIONS.len() as u32;

const V1: &str = r#"
CREATE TABLE campaign (
    id            INTEGER PRIMARY KEY CHECK (id = 1),
    name          TEXT NOT NULL CHECK (length(name) > 0),
    task          TEXT NOT NULL CHECK (length(task) > 0),
    config_json   TEXT NOT NULL,
    created_at_ms INTEGER NOT NULL
) STRICT;

CREATE TABLE arms (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL UNIQUE CHECK (length(name) > 0),
    method      TEXT NOT NULL CHECK (length(method) > 0),
    config_json TEXT NOT NULL
) STRICT;

-- Rounds are campaign-wide: in round r every arm is evaluated (on shared, blinded blocks) and
-- collects data; round 0 is the base demonstration set D_0.
CREATE TABLE rounds (
    id            INTEGER PRIMARY KEY,
    idx           INTEGER NOT NULL UNIQUE CHECK (idx >= 0),
    note          TEXT NOT NULL,
    started_at_ms INTEGER NOT NULL
) STRICT;

CREATE TABLE model_versions (
    id            INTEGER PRIMARY KEY,
    round_id      INTEGER NOT NULL REFERENCES rounds(id),
    arm_id        INTEGER NOT NULL REFERENCES arms(id),
    name          TEXT NOT NULL CHECK (length(name) > 0),
    path          TEXT NOT NULL,
    sha256        TEXT NOT NULL CHECK (length(sha256) = 64),
    created_at_ms INTEGER NOT NULL,
    UNIQUE (round_id, arm_id)
) STRICT;

-- A plan is one run of the planner; arm_id is NULL for a plan shared by all arms (evaluation).
CREATE TABLE plans (
    id            INTEGER PRIMARY KEY,
    round_id      INTEGER NOT NULL REFERENCES rounds(id),
    arm_id        INTEGER REFERENCES arms(id),
    purpose       TEXT NOT NULL CHECK (purpose IN ('demo', 'counterfactual', 'collection', 'evaluation')),
    inputs_sha256 TEXT NOT NULL CHECK (length(inputs_sha256) = 64),
    inputs_json   TEXT NOT NULL,
    created_at_ms INTEGER NOT NULL
) STRICT;

CREATE TABLE picks (
    id                 INTEGER PRIMARY KEY,
    plan_id            INTEGER NOT NULL REFERENCES plans(id),
    position           INTEGER NOT NULL CHECK (position >= 0),
    reason             TEXT NOT NULL CHECK (length(reason) > 0),
    candidate_index    INTEGER CHECK (candidate_index >= 0),
    evaluation_index   INTEGER CHECK (evaluation_index >= 0),
    initial_state_json TEXT NOT NULL,
    UNIQUE (plan_id, position)
) STRICT;

CREATE TABLE evaluation_blocks (
    id       INTEGER PRIMARY KEY,
    round_id INTEGER NOT NULL REFERENCES rounds(id),
    plan_id  INTEGER REFERENCES plans(id),
    idx      INTEGER NOT NULL CHECK (idx >= 0),
    UNIQUE (round_id, idx)
) STRICT;

-- Which blinded label stands for which arm in an evaluation block.
CREATE TABLE blinding_keys (
    block_id INTEGER NOT NULL REFERENCES evaluation_blocks(id),
    arm_id   INTEGER NOT NULL REFERENCES arms(id),
    label    TEXT NOT NULL CHECK (length(label) > 0),
    PRIMARY KEY (block_id, arm_id),
    UNIQUE (block_id, label)
) STRICT;

CREATE TABLE episodes (
    id                  INTEGER PRIMARY KEY,
    round_id            INTEGER NOT NULL REFERENCES rounds(id),
    arm_id              INTEGER NOT NULL REFERENCES arms(id),
    purpose             TEXT NOT NULL CHECK (purpose IN ('demo', 'counterfactual', 'collection', 'evaluation')),
    pick_id             INTEGER REFERENCES picks(id),
    block_id            INTEGER REFERENCES evaluation_blocks(id),
    blinded_label       TEXT,
    initial_state_json  TEXT NOT NULL,
    mcap_path           TEXT NOT NULL UNIQUE,
    status              TEXT NOT NULL CHECK (status IN ('in_flight', 'finished', 'aborted')),
    started_at_ms       INTEGER NOT NULL,
    -- Set when finished:
    kind                TEXT CHECK (kind IN ('demo', 'counterfactual', 'correction', 'autonomous_success',
                                             'autonomous_failure', 'evaluation')),
    success             INTEGER CHECK (success IN (0, 1)),
    failed_stage        TEXT,
    score               REAL,
    duration_s          REAL CHECK (duration_s >= 0),
    wall_duration_s     REAL CHECK (wall_duration_s >= 0),
    frames              INTEGER CHECK (frames > 0),
    human_frames        INTEGER CHECK (human_frames >= 0 AND human_frames <= frames),
    interventions       INTEGER CHECK (interventions >= 0),
    mcap_sha256         TEXT CHECK (length(mcap_sha256) = 64),
    ended_at_ms         INTEGER,
    -- Set when aborted:
    abort_reason        TEXT,
    CHECK ((block_id IS NULL) = (blinded_label IS NULL)),
    CHECK (status <> 'finished' OR (kind IS NOT NULL AND success IS NOT NULL AND frames IS NOT NULL
           AND human_frames IS NOT NULL AND interventions IS NOT NULL AND duration_s IS NOT NULL
           AND wall_duration_s IS NOT NULL AND mcap_sha256 IS NOT NULL AND ended_at_ms IS NOT NULL)),
    CHECK (status <> 'aborted' OR (abort_reason IS NOT NULL AND ended_at_ms IS NOT NULL))
) STRICT;

CREATE INDEX episodes_by_round_arm ON episodes (round_id, arm_id);
CREATE INDEX episodes_by_status ON episodes (status);
"#;

/// Version 2: intents to create episode files, so a file created just before a crash, with no
/// episode row yet, is found on the next open (see [`crate::store::Store::quarantined_on_open`]).
const V2: &str = r#"
-- A file the recorder is about to create: committed before the file is created, deleted in the
-- transaction that inserts its episode. A row left behind means the process stopped in between.
CREATE TABLE file_intents (
    path          TEXT PRIMARY KEY CHECK (length(path) > 0),
    created_at_ms INTEGER NOT NULL
) STRICT;
"#;

/// Version 3: where a campaign's wall-clock time went, one row per timed piece of work (see
/// [`crate::store::TimeSpent`]).
const V3: &str = r#"
-- round_id and arm_id are NULL where the work belongs to no one round or arm (round 1's shared
-- checkpoint has no arm; a report no round).
CREATE TABLE time_spent (
    id             INTEGER PRIMARY KEY,
    round_id       INTEGER REFERENCES rounds(id),
    arm_id         INTEGER REFERENCES arms(id),
    activity       TEXT NOT NULL CHECK (activity IN ('training', 'episodes', 'operator', 'planning', 'reports')),
    what           TEXT NOT NULL CHECK (length(what) > 0),
    seconds        REAL NOT NULL CHECK (seconds >= 0),
    recorded_at_ms INTEGER NOT NULL
) STRICT;
"#;
