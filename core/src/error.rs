//! The one error type of the core: every rejection names the field that is wrong and why.

use alloc::string::String;
use core::fmt;

/// What went wrong, with the path of the offending field (for example `dimensions[2].high` or
/// `evaluation[7].state[1]`) and a short reason. Mirrors the planner WIT's `error` variant.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Error {
    /// The reset space itself is malformed (no dimensions, bad bounds, duplicate names, ...).
    InvalidSpace {
        /// Path of the offending field.
        field: String,
        /// Why it was rejected.
        reason: String,
    },
    /// An argument other than the space is malformed (a state, an outcome, a config value, ...).
    InvalidInput {
        /// Path of the offending field.
        field: String,
        /// Why it was rejected.
        reason: String,
    },
}

impl Error {
    /// An [`Error::InvalidSpace`] for `field`.
    pub fn space(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidSpace { field: field.into(), reason: reason.into() }
    }

    /// An [`Error::InvalidInput`] for `field`.
    pub fn input(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidInput { field: field.into(), reason: reason.into() }
    }

    /// The path of the offending field.
    pub fn field(&self) -> &str {
        match self {
            Error::InvalidSpace { field, .. } | Error::InvalidInput { field, .. } => field,
        }
    }

    /// Why the field was rejected.
    pub fn reason(&self) -> &str {
        match self {
            Error::InvalidSpace { reason, .. } | Error::InvalidInput { reason, .. } => reason,
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::InvalidSpace { field, reason } => write!(f, "invalid reset space: {field}: {reason}"),
            Error::InvalidInput { field, reason } => write!(f, "invalid input: {field}: {reason}"),
        }
    }
}

impl core::error::Error for Error {}

/// In tests: the field an `InvalidInput` names (panics on anything else).
#[cfg(test)]
pub(crate) fn invalid_input_field<T: core::fmt::Debug>(r: Result<T>) -> String {
    match r {
        Err(Error::InvalidInput { field, .. }) => field,
        other => panic!("expected InvalidInput, got {other:?}"),
    }
}

/// Result alias used throughout the core.
pub type Result<T, E = Error> = core::result::Result<T, E>;
