//! Project automation, run as `cargo xtask <command>`: the set-up steps, the component builds
//! and the whole test suite, so a fresh machine needs nothing but rustup, cargo and Python 3.
//!
//! - `cargo xtask setup` — installs the Rust targets the build and the tests need.
//! - `cargo xtask build-components` — builds every WebAssembly component of the workspace in
//!   release mode into `target/components/NAME.wasm` (the planner as `planner.wasm`).
//! - `cargo xtask test` — `setup`, `build-components`, the bare-target (`no_std`) build of the
//!   core, then every test of the workspace (with `MULLIGAN_COMPONENTS` naming the folder).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

/// Rust targets: components are built for wasm32, and the bare target proves the core `no_std`.
const TARGETS: &[&str] = &["wasm32-unknown-unknown", "x86_64-unknown-none"];

/// Every component of the workspace: (package, output name).
const COMPONENTS: &[(&str, &str)] = &[("mulligan-planner-component", "planner")];

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("setup") => setup(),
        Some("build-components") => setup().and_then(|()| build_components()).map(|_| ()),
        Some("test") => setup().and_then(|()| test()),
        Some("help") | None => {
            println!(
                "usage: cargo xtask <command>\n  setup             install the Rust targets the build and tests need\n  build-components  build the WebAssembly components into target/components/\n  test              setup, build-components, then the whole test suite"
            );
            Ok(())
        }
        Some(other) => Err(format!("unknown command {other:?} (try `cargo xtask help`)")),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Runs a command, echoing it, and fails with its exit status.
fn run(command: &mut Command) -> Result<(), String> {
    let shown = format!(
        "{} {}",
        command.get_program().to_string_lossy(),
        command.get_args().map(|a| a.to_string_lossy()).collect::<Vec<_>>().join(" ")
    );
    eprintln!("+ {shown}");
    let status = command.status().map_err(|e| format!("cannot start `{shown}`: {e}"))?;
    if status.success() { Ok(()) } else { Err(format!("`{shown}` failed ({status})")) }
}

fn cargo() -> Command {
    Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
}

/// The workspace root (xtask lives one level below it).
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// The cargo target directory, honouring `CARGO_TARGET_DIR`.
fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root().join("target"), PathBuf::from)
}

fn setup() -> Result<(), String> {
    run(Command::new("rustup").arg("target").arg("add").args(TARGETS))
}

/// Builds every component and copies it to `target/components/NAME.wasm`; returns the folder.
fn build_components() -> Result<PathBuf, String> {
    let out = target_dir().join("components");
    std::fs::create_dir_all(&out).map_err(|e| format!("creating {}: {e}", out.display()))?;
    for (package, name) in COMPONENTS {
        run(cargo().current_dir(root()).args([
            "build",
            "--locked",
            "--profile",
            "component",
            "--target",
            "wasm32-unknown-unknown",
            "-p",
            package,
        ]))?;
        let built =
            target_dir().join("wasm32-unknown-unknown/component").join(format!("{}.wasm", package.replace('-', "_")));
        let dest = out.join(format!("{name}.wasm"));
        std::fs::copy(&built, &dest).map_err(|e| format!("copying {} to {}: {e}", built.display(), dest.display()))?;
        let size = std::fs::metadata(&dest).map(|m| m.len()).unwrap_or(0);
        eprintln!("  {name}.wasm: {size} bytes");
    }
    Ok(out)
}

fn test() -> Result<(), String> {
    let components = build_components()?;
    // The bare-target build proves the core is `no_std`; the test run comes last so that its
    // summary closes the output.
    run(cargo().current_dir(root()).args([
        "build",
        "--locked",
        "-p",
        "mulligan-core",
        "--no-default-features",
        "--target",
        "x86_64-unknown-none",
    ]))?;
    run(cargo().current_dir(root()).args(["test", "--workspace", "--locked"]).env("MULLIGAN_COMPONENTS", &components))
}
