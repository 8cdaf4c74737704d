//! Project automation, run as `cargo xtask <command>`: the set-up steps and the whole test
//! suite, so a fresh machine needs nothing but rustup, cargo and Python 3.
//!
//! - `cargo xtask setup` — installs the Rust targets the tests need, and the Python test venv:
//!   `.venv` at the repository root (`python3 -m venv`, or `$PYTHON -m venv`) with
//!   `tests/python/requirements.txt` installed. A stamp file in the venv records the hash of the
//!   requirements it was installed from, so the install reruns only when they change.
//! - `cargo xtask test`  — `setup`, then every test of the workspace (with `MULLIGAN_PYTHON` set
//!   to the venv's python, which the interop tests run) and the bare-target (`no_std`) build of
//!   the core.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

/// Rust targets the suite builds for: the bare target proves the core is `no_std`.
const TARGETS: &[&str] = &["x86_64-unknown-none"];

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("setup") => setup(),
        Some("test") => setup().and_then(|()| test()),
        Some("help") | None => {
            println!(
                "usage: cargo xtask <setup|test>\n  setup  install the Rust targets and the Python test venv (.venv) the tests need\n  test   setup, then the whole test suite"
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
fn run(program: &str, args: &[&str]) -> Result<(), String> {
    run_with(Command::new(program), program, args)
}

fn run_with(mut cmd: Command, program: &str, args: &[&str]) -> Result<(), String> {
    eprintln!("+ {program} {}", args.join(" "));
    let status = cmd.args(args).status().map_err(|e| format!("cannot start {program}: {e}"))?;
    if status.success() { Ok(()) } else { Err(format!("`{program} {}` failed ({status})", args.join(" "))) }
}

/// The repository root (the parent of this crate). `cargo run` sets `CARGO_MANIFEST_DIR` at run
/// time too; it wins over the compile-time value, which is stale if the binary was built from
/// another checkout sharing the target directory.
fn root() -> PathBuf {
    let manifest_dir = std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    manifest_dir.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."))
}

/// The Python test venv and the requirements installed into it.
const VENV: &str = ".venv";
const REQUIREMENTS: &str = "tests/python/requirements.txt";
const STAMP: &str = "mulligan-requirements.stamp";

/// The venv's interpreter.
fn venv_python() -> PathBuf {
    let venv = root().join(VENV);
    if cfg!(windows) { venv.join("Scripts").join("python.exe") } else { venv.join("bin").join("python") }
}

/// FNV-1a (64-bit) of `bytes`, as hex: a change detector for the stamp, not a security hash.
fn fnv1a(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn setup() -> Result<(), String> {
    let mut args = vec!["target", "add"];
    args.extend_from_slice(TARGETS);
    run("rustup", &args)?;
    setup_venv()
}

/// Creates `.venv` if it has no interpreter, and installs the requirements if the stamp does not
/// match their hash.
fn setup_venv() -> Result<(), String> {
    let root = root();
    let req_path = root.join(REQUIREMENTS);
    let req = std::fs::read(&req_path).map_err(|e| format!("cannot read {}: {e}", req_path.display()))?;
    let python = venv_python();
    let venv = root.join(VENV);
    if !python.exists() {
        let base = std::env::var("PYTHON").unwrap_or_else(|_| "python3".to_owned());
        let venv_s = venv.to_string_lossy().into_owned();
        run(&base, &["-m", "venv", "--clear", &venv_s]).map_err(|e| {
            format!("{e}\n(the Python tests need Python 3 with the venv module; set PYTHON to use another interpreter)")
        })?;
    }
    let stamp = venv.join(STAMP);
    let want = fnv1a(&req);
    if std::fs::read_to_string(&stamp).is_ok_and(|s| s.trim() == want) {
        eprintln!("python venv {} is up to date ({REQUIREMENTS} {want})", venv.display());
        return Ok(());
    }
    let py = python.to_string_lossy().into_owned();
    let req_s = req_path.to_string_lossy().into_owned();
    run(&py, &["-m", "pip", "install", "--disable-pip-version-check", "--quiet", "-r", &req_s])?;
    std::fs::write(&stamp, format!("{want}\n")).map_err(|e| format!("cannot write {}: {e}", stamp.display()))
}

fn test() -> Result<(), String> {
    let mut cargo_test = Command::new("cargo");
    cargo_test.env("MULLIGAN_PYTHON", venv_python());
    run_with(cargo_test, "cargo", &["test", "--workspace", "--locked"])?;
    run(
        "cargo",
        &["build", "--locked", "-p", "mulligan-core", "--no-default-features", "--target", "x86_64-unknown-none"],
    )
}
