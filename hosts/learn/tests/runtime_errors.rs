//! A missing or wrong ONNX Runtime library is an error, not a panic. (Its own test binary: a
//! process loads ONNX Runtime at most once, and this one never loads a real one.)

use std::path::Path;

use mulligan_learn::{Runtime, RuntimeError};

#[test]
fn missing_and_wrong_libraries_are_errors() {
    let err = Runtime::load(Path::new("/nonexistent/libonnxruntime.so.1.31.1")).unwrap_err();
    assert!(matches!(err, RuntimeError::Load { .. }), "{err}");
    assert!(err.to_string().contains("/nonexistent/libonnxruntime.so.1.31.1"), "{err}");
    // A shared library that is not ONNX Runtime (the C library is in every Linux process).
    let libc = ["/lib/x86_64-linux-gnu/libc.so.6", "/usr/lib/x86_64-linux-gnu/libc.so.6", "/lib64/libc.so.6"]
        .into_iter()
        .map(Path::new)
        .find(|p| p.exists())
        .expect("no libc.so.6 to use as a wrong library");
    let err = Runtime::load(libc).unwrap_err();
    assert!(err.to_string().contains("OrtGetApiBase"), "{err}");
    // Not a shared library at all.
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("libonnxruntime.so");
    std::fs::write(&junk, b"not a library").unwrap();
    assert!(matches!(Runtime::load(&junk).unwrap_err(), RuntimeError::Load { .. }));
    // The env variable pointing nowhere is reported as such.
    // SAFETY: this test binary runs this one test; nothing else reads the environment meanwhile.
    unsafe { std::env::set_var(mulligan_learn::runtime::DYLIB_ENV, "/nonexistent/lib.so") };
    let err = Runtime::from_env().unwrap_err();
    assert!(matches!(err, RuntimeError::NotFound { .. }), "{err}");
    assert!(err.to_string().contains("MULLIGAN_ORT_DYLIB"), "{err}");
}
