//! The `mulligan` command end to end: native and component output identical on random requests,
//! the help examples run, bad input exits 2 with one line naming the field, a missing component
//! is a clear error. Needs the planner component (`cargo xtask build-components`; `cargo xtask
//! test` names its folder in `MULLIGAN_COMPONENTS`).

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use mulligan_core::rng::SplitMix64;

fn component() -> PathBuf {
    let dir = std::env::var_os("MULLIGAN_COMPONENTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/components"));
    let path = dir.join("planner.wasm");
    assert!(path.exists(), "{} is missing: run `cargo xtask build-components`", path.display());
    path
}

fn mulligan(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mulligan"))
        .args(args)
        .env("MULLIGAN_PLANNER_WASM", component())
        .env("XDG_CACHE_HOME", std::env::temp_dir().join("mulligan-cli-test-cache"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("mulligan starts");
    child.stdin.take().unwrap().write_all(stdin.as_bytes()).unwrap();
    child.wait_with_output().unwrap()
}

/// Runs a request both ways; both must succeed with the same bytes, or both fail alike.
fn both(args: &[&str], request: &str) -> String {
    let hosted = mulligan(args, request);
    let mut native_args = vec!["--native"];
    native_args.extend_from_slice(args);
    let native = mulligan(&native_args, request);
    assert_eq!(
        hosted.status.code(),
        native.status.code(),
        "{args:?} {request}\n{}",
        String::from_utf8_lossy(&hosted.stderr)
    );
    assert_eq!(hosted.stdout, native.stdout, "{args:?} {request}");
    assert_eq!(hosted.stderr, native.stderr, "{args:?} {request}");
    String::from_utf8(hosted.stdout).unwrap()
}

fn space_json(g: &mut SplitMix64) -> String {
    let d = 1 + g.below(4);
    let dims: Vec<String> = (0..d)
        .map(|k| {
            let low = g.next_f64() * 2.0 - 1.0;
            let high = low + 0.05 + g.next_f64();
            format!(r#"{{"name":"d{k}","unit":"m","low":{low},"high":{high},"periodic":{}}}"#, g.next_f64() < 0.3)
        })
        .collect();
    format!(r#"{{"dimensions":[{}]}}"#, dims.join(","))
}

#[test]
fn native_and_component_print_the_same_bytes() {
    let mut g = SplitMix64::new(2026);
    for _ in 0..12 {
        let space = space_json(&mut g);
        let out = both(
            &["sobol"],
            &format!(r#"{{"space":{space},"seed":{},"skip":{},"count":5}}"#, g.below(1000), g.below(100_000)),
        );
        assert!(out.starts_with("[["), "{out}");
        // Use those points as collected states and evaluation outcomes for a selection.
        let points: Vec<Vec<f64>> = serde_json::from_str(&out).unwrap();
        let evaluation: Vec<String> = points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                format!(
                    r#"{{"state":{},"success":{},"failed_stage":{}}}"#,
                    serde_json::to_string(p).unwrap(),
                    i % 2 == 0,
                    if i % 2 == 0 { "null".into() } else { (i % 3).to_string() }
                )
            })
            .collect();
        let request = format!(
            r#"{{"space":{space},"collected":{out},"evaluation":[{}],"config":{{"budget":6,"promotion_cap":2,"candidates":512,"seed":{}}}}}"#,
            evaluation.join(","),
            g.below(1 << 20)
        );
        let plan: Vec<serde_json::Value> = serde_json::from_str(&both(&["select"], &request)).unwrap();
        assert_eq!(plan.len(), 6);
        let k = g.below(40);
        both(
            &["stats", "wilson"],
            &format!(r#"{{"successes":{k},"trials":{},"z":{}}}"#, k + 1 + g.below(40), 0.5 + g.next_f64()),
        );
        let samples: Vec<f64> = (0..2 + g.below(10)).map(|_| g.next_f64()).collect();
        let other: Vec<f64> = (0..2 + g.below(10)).map(|_| g.next_f64()).collect();
        let (s, o) = (serde_json::to_string(&samples).unwrap(), serde_json::to_string(&other).unwrap());
        both(&["stats", "t"], &format!(r#"{{"samples":{s},"confidence":0.95}}"#));
        both(&["stats", "welch"], &format!(r#"{{"a":{s},"b":{o},"confidence":0.9}}"#));
        both(&["stats", "mcnemar"], &format!(r#"{{"a_only":{},"b_only":{}}}"#, g.below(30), g.below(30)));
        both(
            &["stats", "fisher"],
            &format!(r#"{{"a":{},"b":{},"c":{},"d":{}}}"#, g.below(30), g.below(30), g.below(30), g.below(30)),
        );
        let n = samples.len();
        let disc: Vec<f64> = (0..n).map(|i| if i + 1 == n { 0.0 } else { 0.99 }).collect();
        let vals: Vec<f64> = (0..n).map(|_| g.next_f64()).collect();
        both(
            &["targets", "lambda-returns"],
            &format!(
                r#"{{"rewards":{s},"discounts":{},"values":{},"lambda":{}}}"#,
                serde_json::to_string(&disc).unwrap(),
                serde_json::to_string(&vals).unwrap(),
                g.next_f64()
            ),
        );
    }
}

/// The largest Sobol request the caps allow (2^22 values) gives the same bytes natively and in
/// the component, under the component's default limits.
#[test]
fn the_largest_allowed_sobol_request_is_the_same_both_ways() {
    let request = r#"{"space":{"dimensions":[{"name":"a","unit":"","low":0,"high":1,"periodic":false},{"name":"b","unit":"","low":0,"high":1,"periodic":true},{"name":"c","unit":"","low":-1,"high":1,"periodic":false},{"name":"d","unit":"","low":0,"high":6,"periodic":true}]},"seed":3,"count":1048576}"#;
    let out = both(&["sobol"], request);
    assert_eq!(out.lines().count(), 1);
    assert!(out.len() > 40_000_000, "{} bytes", out.len());
}

#[test]
fn every_help_example_runs() {
    let help =
        String::from_utf8(Command::new(env!("CARGO_BIN_EXE_mulligan")).arg("--help").output().unwrap().stdout).unwrap();
    assert!(help.contains("Examples:"));
    let mut ran = 0;
    for command in [
        vec!["sobol"],
        vec!["select"],
        vec!["stats", "wilson"],
        vec!["stats", "t"],
        vec!["stats", "welch"],
        vec!["stats", "mcnemar"],
        vec!["stats", "fisher"],
        vec!["targets", "lambda-returns"],
    ] {
        let mut args = command.clone();
        args.push("--help");
        let text = String::from_utf8(Command::new(env!("CARGO_BIN_EXE_mulligan")).args(&args).output().unwrap().stdout)
            .unwrap();
        let example = text
            .lines()
            .find(|l| l.trim_start().starts_with("echo '"))
            .unwrap_or_else(|| panic!("{command:?} --help has no example"));
        let json = example.split('\'').nth(1).unwrap();
        let invocation = example.split('|').nth(1).unwrap().split_whitespace().skip(1).collect::<Vec<_>>();
        assert_eq!(invocation, command, "{example}");
        let out = both(&command, json);
        assert!(!out.trim().is_empty());
        ran += 1;
    }
    assert_eq!(ran, 8);
}

#[test]
fn bad_input_exits_2_with_one_line_naming_the_field() {
    for (args, request, expect) in [
        (vec!["sobol"], r#"{"space":{"dimensions":[]},"seed":1,"count":2}"#, "dimensions"),
        (
            vec!["sobol"],
            r#"{"space":{"dimensions":[{"name":"x","unit":"m","low":1,"high":0,"periodic":false}]},"seed":1,"count":2}"#,
            "dimensions[0].high",
        ),
        (
            vec!["select"],
            r#"{"space":{"dimensions":[{"name":"x","unit":"m","low":0,"high":1,"periodic":false}]},"collected":[[2.0]],"config":{"budget":2,"promotion_cap":0,"candidates":16,"seed":1}}"#,
            "collected[0][0]",
        ),
        (
            vec!["select"],
            r#"{"space":{"dimensions":[{"name":"x","unit":"m","low":0,"high":1,"periodic":false}]},"config":{"budget":20,"promotion_cap":0,"candidates":16,"seed":1}}"#,
            "config.candidates",
        ),
        (vec!["stats", "wilson"], r#"{"successes":5,"trials":4,"z":1}"#, "successes"),
        (vec!["stats", "t"], r#"{"samples":[1.0],"confidence":0.95}"#, "samples"),
        (vec!["stats", "t"], r#"{"samples":[1.0, 2.0]}"#, "confidence"),
        (vec!["stats", "fisher"], r#"{"a":1,"b":2,"c":3}"#, "`d`"),
        (
            vec!["targets", "lambda-returns"],
            r#"{"rewards":[1],"discounts":[1,1],"values":[0],"lambda":0.5}"#,
            "discounts",
        ),
        (vec!["stats", "mcnemar"], "not json", "request"),
        // Beyond the caps: the same error at once, natively and in the component (one policy).
        (
            vec!["sobol"],
            r#"{"space":{"dimensions":[{"name":"x","unit":"m","low":0,"high":1,"periodic":false}]},"seed":1,"count":4194305}"#,
            "count",
        ),
        (
            vec!["select"],
            r#"{"space":{"dimensions":[{"name":"x","unit":"m","low":0,"high":1,"periodic":false}]},"config":{"budget":70000,"promotion_cap":0,"candidates":70000,"seed":1}}"#,
            "config.budget",
        ),
        // Misspelled or missing keys inside the request are errors, not defaults.
        (
            vec!["select"],
            r#"{"space":{"dimensions":[{"name":"x","unit":"m","low":0,"high":1,"periodic":false}]},"config":{"bugdet":2,"budget":2,"promotion_cap":0,"candidates":16,"seed":1}}"#,
            "bugdet",
        ),
        (
            vec!["select"],
            r#"{"space":{"dimensions":[{"name":"x","unit":"m","low":0,"high":1,"periodic":false}]},"config":{"budget":2,"promotion_cap":0,"candidates":16}}"#,
            "seed",
        ),
        (
            vec!["sobol"],
            r#"{"space":{"dimensions":[{"name":"x","unit":"m","low":0,"high":1,"periodic":false,"peridoic":true}]},"seed":1,"count":2}"#,
            "peridoic",
        ),
        (
            vec!["select"],
            r#"{"space":{"dimensions":[{"name":"x","unit":"m","low":0,"high":1,"periodic":false}]},"evaluation":[{"state":[0.5],"success":false,"failed_stgae":1}],"config":{"budget":2,"promotion_cap":0,"candidates":16,"seed":1}}"#,
            "failed_stgae",
        ),
    ] {
        for native in [false, true] {
            let mut a = if native { vec!["--native"] } else { vec![] };
            a.extend(args.iter().copied());
            let out = mulligan(&a, request);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{a:?} {request}: {err}");
            assert!(out.stdout.is_empty());
            assert_eq!(err.lines().count(), 1, "{err}");
            assert!(err.contains(expect), "{a:?}: {err} should name {expect}");
        }
    }
}

/// `mulligan robot check` on a simulated campaign is ready at once; its bad input (the
/// `[ros2]` table's, the flags') exits 2 with one line naming the key.
#[test]
fn robot_check_is_ready_on_the_simulator_and_names_bad_keys() {
    let dir = tempfile::tempdir().expect("tempdir");
    let default = String::from_utf8(mulligan(&["campaign", "config"], "").stdout).expect("utf-8");
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).expect("write");
        p.to_string_lossy().into_owned()
    };
    let sim = write("sim.toml", &default);
    let out = mulligan(&["robot", "check", "--config", &sim], "");
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("mujoco-sim") && text.trim_end().ends_with("ready"), "{text}");
    let franka = default.replacen("robot = \"mujoco-sim\"", "robot = \"franka-ros2\"", 1);
    for (table, expect) in [
        ("[ros2.qos.ee_pose]\nreliability = \"reliabel\"\n", "ros2.qos.ee_pose.reliability"),
        ("[ros2.qos.ee_pose]\ndurability = \"persistent\"\n", "ros2.qos.ee_pose.durability"),
        ("[ros2.topics]\nee_target = \"/joint_states\"\n", "ros2.topics.ee_target"),
        ("[ros2.topics]\njoint_state = \"/js\"\n", "ros2.topics.joint_state"),
        ("[ros2.teleop]\ndeadband = -1.0\n", "ros2.teleop.deadband"),
    ] {
        let bad = write("bad.toml", &format!("{franka}\n{table}"));
        let out = mulligan(&["robot", "check", "--config", &bad], "");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{table}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(expect), "{table}: {err} should name {expect}");
    }
    let out = mulligan(&["robot", "check", "--config", &sim, "--seconds", "0"], "");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--seconds"));
    let out = mulligan(&["robot", "check", "--config", "/nonexistent/campaign.toml"], "");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/campaign.toml"));
}

#[test]
fn a_missing_component_is_a_clear_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_mulligan"))
        .args(["--component", "/nonexistent/planner.wasm", "stats", "wilson"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("/nonexistent/planner.wasm") && err.contains("cannot load"), "{err}");
}

#[test]
fn the_readme_command_line_examples_run() {
    let readme =
        std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../docs/hosting.md")).unwrap();
    let section = readme.split("**The command line**").nth(1).expect("docs/hosting.md has a command-line example");
    let block = section.split("```sh\n").nth(1).and_then(|b| b.split("```").next()).expect("a sh block");
    let bin_dir = PathBuf::from(env!("CARGO_BIN_EXE_mulligan")).parent().unwrap().to_path_buf();
    let path = format!("{}:{}", bin_dir.display(), std::env::var("PATH").unwrap_or_default());
    let mut ran = 0;
    for line in block.lines().filter(|l| !l.trim().is_empty()) {
        let out = Command::new("sh")
            .args(["-c", line])
            .env("PATH", &path)
            .env("MULLIGAN_PLANNER_WASM", component())
            .env("XDG_CACHE_HOME", std::env::temp_dir().join("mulligan-cli-test-cache"))
            .output()
            .unwrap();
        assert!(out.status.success(), "{line}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(!out.stdout.is_empty(), "{line}");
        ran += 1;
    }
    assert!(ran >= 2);
}

#[test]
fn tasks_install_writes_the_manifest_and_refuses_what_is_not_a_task_plugin() {
    let built = std::env::var_os("MULLIGAN_PLUGINS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/plugins"));
    let tmp = tempfile::tempdir().expect("tempdir");
    // A component built elsewhere, under another name: the id comes from its description.
    let wasm = tmp.path().join("my_task.wasm");
    std::fs::copy(built.join("square-narrow/square-narrow.wasm"), &wasm).expect("copy the built plugin");
    let plugins = tmp.path().join("plugins");
    let p = plugins.to_str().expect("utf-8");
    let out = mulligan(&["tasks", "install", wasm.to_str().expect("utf-8"), "--plugins", p], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).starts_with("installed square-narrow 0.1.0 into"));
    let manifest = std::fs::read_to_string(plugins.join("square-narrow/plugin.toml")).expect("the manifest");
    let sha = mulligan_store::store::sha256_hex(&std::fs::read(&wasm).expect("read"));
    assert!(manifest.contains(&format!("sha256 = \"{sha}\"")) && manifest.contains("wit = \"mulligan:task@0.2.0\""));
    // It loads as any plugin does; installing again (from its folder) replaces it.
    let listed = mulligan(&["tasks", "--json", "--plugins", p], "");
    let infos: serde_json::Value = serde_json::from_slice(&listed.stdout).expect("json");
    assert_eq!(infos[0]["id"], "square-narrow", "{infos}");
    let again =
        mulligan(&["tasks", "install", plugins.join("square-narrow").to_str().expect("utf-8"), "--plugins", p], "");
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    // Not task plugins: exit 2, one line naming the file and what is wrong; nothing installed.
    let components = component().parent().expect("the components folder").to_path_buf();
    let garbage = tmp.path().join("garbage.wasm");
    std::fs::write(&garbage, b"\0asm not really").expect("write");
    for (file, why) in [
        (components.join("planner.wasm"), "planner.wasm"),
        (components.join("test-bad-describe-task.wasm"), "stages[1].name"),
        (garbage.clone(), "garbage.wasm"),
        (tmp.path().join("missing.wasm"), "missing.wasm"),
        (tmp.path().to_path_buf(), "holds 2 .wasm files"),
    ] {
        let out = mulligan(&["tasks", "install", file.to_str().expect("utf-8"), "--plugins", p], "");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {err}", file.display());
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(why), "{}: {err}", file.display());
    }
    let installed: Vec<_> = std::fs::read_dir(&plugins).expect("plugins").collect();
    assert_eq!(installed.len(), 1, "only square-narrow: {installed:?}");
}
