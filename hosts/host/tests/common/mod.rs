//! Shared by the host's integration tests: where the built planner component is.

use std::path::PathBuf;

/// `$MULLIGAN_COMPONENTS/planner.wasm`, else the workspace's `target/components/planner.wasm`;
/// fails (never skips) with the command to build it when it is missing.
pub fn component_path() -> PathBuf {
    let dir = std::env::var_os("MULLIGAN_COMPONENTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/components"));
    let path = dir.join("planner.wasm");
    assert!(path.exists(), "{} is missing: run `cargo xtask build-components` (or `cargo xtask test`)", path.display());
    path
}
