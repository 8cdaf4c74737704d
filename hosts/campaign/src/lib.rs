//! A Mulligan campaign's own files, read and checked: [`config`] is its configuration
//! (`campaign.toml`; the embedded default is [`config::DEFAULT`]), [`summary`] its
//! `report/summary.json` as `mulligan campaign compare` reads it. Both are input from outside
//! (a user edits the first, any tool may write the second), so every field is checked and an
//! error names it ([`FieldError`]). The runner writes and uses them; the fuzz targets read them.

pub mod config;
pub mod summary;

/// A field of a campaign file that is missing, malformed or out of range.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct FieldError {
    /// The field (`policy.best_of_n`, `results.arms.A[1].evaluation.rate`, ...), or `config` for a
    /// syntax error.
    pub field: String,
    /// What is wrong.
    pub problem: String,
}

impl FieldError {
    pub(crate) fn new(field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self { field: field.into(), problem: problem.into() }
    }
}
