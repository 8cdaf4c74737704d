//! Shared helpers of the integration tests.
#![allow(dead_code)]

use mulligan_learn::Runtime;

/// ONNX Runtime for the tests: `$MULLIGAN_ORT_DYLIB` (set by `cargo xtask test`) or the repo's
/// `.venv`. A missing library fails the test — it never skips.
pub fn runtime() -> Runtime {
    match Runtime::from_env() {
        Ok(rt) => rt,
        Err(e) => panic!("this test needs ONNX Runtime: {e}"),
    }
}

/// The Python interpreter with the repo's requirements: `$MULLIGAN_PYTHON` or the repo's `.venv`.
pub fn python() -> std::path::PathBuf {
    if let Some(p) = std::env::var_os("MULLIGAN_PYTHON") {
        return p.into();
    }
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    assert!(
        p.exists(),
        "this test needs the venv's python ({}): run `cargo xtask setup` or set MULLIGAN_PYTHON",
        p.display()
    );
    p
}
