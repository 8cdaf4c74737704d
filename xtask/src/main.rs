//! Project automation, run as `cargo xtask <command>`: the set-up steps and the whole test
//! suite, so a fresh machine needs nothing but rustup, cargo and Python 3.
//!
//! - `cargo xtask setup` — installs the Rust targets the tests need.
//! - `cargo xtask test`  — `setup`, then every test of the workspace and the bare-target
//!   (`no_std`) build of the core.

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
                "usage: cargo xtask <setup|test>\n  setup  install the Rust targets the tests need\n  test   setup, then the whole test suite"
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
    eprintln!("+ {program} {}", args.join(" "));
    let status = Command::new(program).args(args).status().map_err(|e| format!("cannot start {program}: {e}"))?;
    if status.success() { Ok(()) } else { Err(format!("`{program} {}` failed ({status})", args.join(" "))) }
}

fn setup() -> Result<(), String> {
    let mut args = vec!["target", "add"];
    args.extend_from_slice(TARGETS);
    run("rustup", &args)
}

fn test() -> Result<(), String> {
    // The bare-target build proves the core is `no_std`; the test run comes last so that its
    // summary closes the output.
    run(
        "cargo",
        &["build", "--locked", "-p", "mulligan-core", "--no-default-features", "--target", "x86_64-unknown-none"],
    )?;
    run("cargo", &["test", "--workspace", "--locked"])
}
