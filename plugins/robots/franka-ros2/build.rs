//! With the `sim` feature, sets the rpath of this crate's binaries (the sim node, tests,
//! benches) to the folder of the MuJoCo library, as `mulligan-mujoco-sim`'s build.rs does for
//! its own: a dependency's link arguments do not reach the final binary. The library is the one
//! `cargo xtask setup` links at `.venv/mujoco-lib/libmujoco.so` (`MUJOCO_DYNAMIC_LINK_DIR`).

use std::path::{Path, PathBuf};

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo::rerun-if-changed=build.rs");
    if std::env::var_os("CARGO_FEATURE_SIM").is_none() {
        return;
    }
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default());
    let root = manifest.ancestors().nth(3).map_or_else(|| manifest.clone(), Path::to_path_buf);
    let dir =
        std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR").map(PathBuf::from).unwrap_or_else(|| root.join(".venv/mujoco-lib"));
    let link = dir.join("libmujoco.so");
    // mulligan-mujoco-sim's build script already fails with instructions when it is missing.
    if let Some(lib_dir) = std::fs::canonicalize(&link).ok().and_then(|l| l.parent().map(Path::to_path_buf)) {
        println!("cargo::rerun-if-changed={}", link.display());
        println!("cargo::rustc-link-arg=-Wl,-rpath,{}", lib_dir.display());
    }
}
