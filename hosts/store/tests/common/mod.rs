//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The project venv's python (`MULLIGAN_PYTHON`, else `.venv` at the repository root). Panics
/// with instructions if there is none: tests that need Python never skip.
pub fn venv_python() -> PathBuf {
    if let Some(p) = std::env::var_os("MULLIGAN_PYTHON") {
        return PathBuf::from(p);
    }
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    assert!(
        p.exists(),
        "this test needs the project's Python venv: {} does not exist. Run `cargo xtask setup` \
         (or set MULLIGAN_PYTHON to a python with tests/python/requirements.txt installed)",
        p.display()
    );
    p
}

/// Runs `tests/python/<script>` with `args` in the venv; panics with its output if it fails.
/// Returns its stdout.
pub fn run_python(script: &str, args: &[&Path]) -> String {
    let python = venv_python();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/python").join(script);
    let out = Command::new(&python)
        .arg(&script)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{} failed ({})\nstdout:\n{stdout}\nstderr:\n{stderr}", script.display(), out.status);
    assert!(stdout.contains("ok:"), "{stdout}");
    stdout
}
