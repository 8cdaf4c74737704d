//! Hashes the store keeps and checks: sha256 of files as lower-case hex, and the canonical JSON
//! (and its sha256) of a plan's inputs.

pub use mulligan_core::hash::sha256_hex;
use serde_json::Value;

use super::error::{Result, invalid};

/// The canonical serialization of planner inputs: compact JSON with object keys sorted
/// (serde_json's map is ordered), numbers as serde_json prints them (shortest round-trip form).
pub fn canonical_json(value: &Value) -> String {
    // A `Value` always serializes (its keys are strings).
    value.to_string()
}

/// The sha256 of [`canonical_json`]`(inputs)`: the `inputs_sha256` of a plan.
pub fn canonical_sha256(inputs: &Value) -> String {
    sha256_hex(canonical_json(inputs).as_bytes())
}

pub(super) fn is_sha256_hex(s: &str) -> bool {
    s.len() == 64 && s.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
}

pub(super) fn check_sha(field: &str, s: &str) -> Result<()> {
    if is_sha256_hex(s) { Ok(()) } else { Err(invalid(field, format!("`{s}` is not 64 lower-case hex digits"))) }
}
