//! The store's errors: one enum, each variant naming the database (and the table, column and id
//! of a bad row), and the helpers that build them.

use std::path::{Path, PathBuf};

/// Errors of the campaign store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// SQLite failed while doing `op` on the database at `path`.
    #[error("campaign store {path}: {op}: {source}")]
    Sqlite {
        /// The database file.
        path: PathBuf,
        /// What the store was doing.
        op: &'static str,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// The file was written by a newer build.
    #[error("campaign store {path}: schema version {found} is newer than this build's {supported}")]
    TooNew {
        /// The database file.
        path: PathBuf,
        /// `PRAGMA user_version` of the file.
        found: i64,
        /// [`SCHEMA_VERSION`].
        supported: u32,
    },
    /// A row read back fails validation.
    #[error("campaign store: corrupt {table}.{column} of row {id}: {reason}")]
    Corrupt {
        /// The table.
        table: &'static str,
        /// The column.
        column: &'static str,
        /// The row's id (rowid; for `blinding_keys`, the block id).
        id: i64,
        /// What is wrong.
        reason: String,
    },
    /// An argument was rejected; nothing was written.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// The offending field.
        field: String,
        /// Why.
        reason: String,
    },
    /// Another writer holds the campaign's lock: a campaign has one writer at a time
    /// ([`Store::open`]); readers use [`Store::open_read_only`], which takes no lock.
    #[error(
        "campaign store {path} is already open for writing by another process or handle (lock file {lock} is \
         locked{holder}); a campaign has a single writer: close the other one, or open read-only to read"
    )]
    Locked {
        /// The database file.
        path: PathBuf,
        /// The lock file.
        lock: PathBuf,
        /// `, held by pid N` when the lock file names its holder, else empty.
        holder: String,
    },
    /// An orphaned episode file (see [`Store::quarantined_on_open`]) could not be moved to its
    /// quarantine folder; the file and its intent row are left as they were.
    #[error("campaign store {path}: cannot quarantine orphaned episode file {file} to {dest}: {op}: {source}")]
    Quarantine {
        /// The database file.
        path: PathBuf,
        /// The orphaned file.
        file: PathBuf,
        /// Where it was to go.
        dest: PathBuf,
        /// What the store was doing.
        op: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// The lock file could not be created or locked.
    #[error("campaign store {path}: lock file {lock}: {op}: {source}")]
    Lock {
        /// The database file.
        path: PathBuf,
        /// The lock file.
        lock: PathBuf,
        /// What the store was doing.
        op: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// A referenced row does not exist.
    #[error("{table} has no row with id {id}")]
    NotFound {
        /// The table.
        table: &'static str,
        /// The missing id.
        id: i64,
    },
}

/// The store's result type.
pub type Result<T, E = StoreError> = std::result::Result<T, E>;

pub(super) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> StoreError {
    StoreError::Invalid { field: field.into(), reason: reason.into() }
}

pub(super) fn sql_err<'a>(path: &'a Path, op: &'static str) -> impl FnOnce(rusqlite::Error) -> StoreError + 'a {
    move |source| StoreError::Sqlite { path: path.to_path_buf(), op, source }
}
