//! Sets the rpath of every binary of this crate (tests, examples, benches) to the folder of the
//! MuJoCo library mujoco-rs links against, so they run without `LD_LIBRARY_PATH`. A dependency's
//! link arguments do not reach the final binary, so this crate must say it itself.
//!
//! The library comes from the PyPI wheel `mujoco==3.17.0` (`requirements.txt` here);
//! `cargo xtask setup` installs it into the repository's `.venv` and links
//! `.venv/mujoco-lib/libmujoco.so` to it, the folder `.cargo/config.toml` names as
//! `MUJOCO_DYNAMIC_LINK_DIR` (an environment variable of the same name wins). The linked binary
//! asks for the library's soname, `libmujoco.so.3.17.0`, so the rpath points at the wheel's
//! folder (the link's target), not at the link. The folder is also passed on (`links`
//! metadata `lib_dir`) so a dependent's build script can set its binaries' rpath the same way.

use std::path::{Path, PathBuf};

const SONAME: &str = "libmujoco.so.3.17.0";

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo::rerun-if-changed=build.rs");
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default());
    let root = manifest.ancestors().nth(3).map_or_else(|| manifest.clone(), Path::to_path_buf);
    let dir =
        std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR").map(PathBuf::from).unwrap_or_else(|| root.join(".venv/mujoco-lib"));
    let link = dir.join("libmujoco.so");
    // Fallback: the wheel inside the repository's venv, when the link folder is not there.
    let found = std::fs::canonicalize(&link).ok().or_else(|| {
        std::fs::read_dir(root.join(".venv/lib"))
            .ok()?
            .filter_map(|e| e.ok())
            .map(|e| e.path().join("site-packages/mujoco").join(SONAME))
            .find(|p| p.is_file())
    });
    let Some(lib) = found else {
        panic!(
            "\n\nmulligan-mujoco-sim: MuJoCo 3.17.0 not found (no {} and no .venv/lib/python*/site-packages/mujoco/{SONAME}).\n\
             Run `cargo xtask setup` at the repository root: it installs the `mujoco==3.17.0` wheel into .venv\n\
             and makes the libmujoco.so link that MUJOCO_DYNAMIC_LINK_DIR names.\n",
            link.display()
        );
    };
    let lib_dir = lib.parent().unwrap_or(&dir);
    println!("cargo::rerun-if-changed={}", link.display());
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}", lib_dir.display());
    println!("cargo::rustc-link-search=native={}", dir.display());
    // robosuite's model files for the Panda (`cargo xtask setup` installs the wheel into .venv
    // without its dependencies): their folder is the default when MULLIGAN_ROBOSUITE_ASSETS is
    // not set at run time.
    let assets = std::fs::read_dir(root.join(".venv/lib")).ok().and_then(|dir| {
        dir.filter_map(|e| e.ok())
            .map(|e| e.path().join("site-packages/robosuite/models/assets"))
            .find(|p| p.join("robots/panda/robot.xml").is_file())
    });
    println!("cargo::rerun-if-changed={}", root.join(".venv/lib").display());
    if let Some(a) = assets {
        println!("cargo::rerun-if-changed={}", a.display());
        println!("cargo::rustc-env=MULLIGAN_ROBOSUITE_ASSETS_BUILT={}", a.display());
    }
    // For the build scripts of crates that depend on this one (their binaries need the rpath
    // too): `DEP_MULLIGAN_MUJOCO_LIB_DIR`.
    println!("cargo::metadata=lib_dir={}", lib_dir.display());
}
