//! Sets the `mulligan` binary's rpath to the MuJoCo library's folder, which the MuJoCo sim
//! plugin's build script finds and passes on (`DEP_MULLIGAN_MUJOCO_LIB_DIR`): a dependency's
//! link arguments do not reach the final binary.

fn main() {
    println!("cargo::rerun-if-env-changed=DEP_MULLIGAN_MUJOCO_LIB_DIR");
    if let Some(dir) = std::env::var_os("DEP_MULLIGAN_MUJOCO_LIB_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.to_string_lossy());
    }
}
