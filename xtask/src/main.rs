//! Project automation, run as `cargo xtask <command>`: the set-up steps, the component builds
//! and the whole test suite, so a fresh machine needs nothing but rustup, cargo and Python 3.
//!
//! - `cargo xtask setup` — installs the Rust targets the build and the tests need, and the
//!   Python test venv: `.venv` at the repository root (`python3 -m venv`, or `$PYTHON -m venv`)
//!   with `tests/python/requirements.txt` and `hosts/python/requirements.txt` installed and the
//!   Python host (`hosts/python`) installed editable, robosuite 1.5.2's wheel without its
//!   dependencies (the Panda's model files), and the `libmujoco.so` link the MuJoCo
//!   sim plugin builds against (`.venv/mujoco-lib`). A stamp file in the venv records the hash
//!   of the requirements, so the install reruns only when they change.
//!   `cargo xtask setup` also installs the browser the console's end-to-end test drives
//!   (Debian's `chromium-headless-shell` with apt, as root, when it is missing) and
//!   `tests/browser`'s npm packages (`npm ci`).
//! - `cargo xtask build-components` — builds every WebAssembly component of the workspace in
//!   release mode: the planner into `target/components/planner.wasm`, each task plugin into
//!   `target/plugins/ID/ID.wasm` with its manifest `plugin.toml` (id, version, WIT package,
//!   sha256).
//! - `cargo xtask campaign [ARGS]` — `setup`, `build-components`, then the main job: `mulligan
//!   campaign run --dir target/campaign ARGS` (a small simulated SQUARE-BROAD campaign on the
//!   embedded defaults; rerun it to resume, delete the folder to start over).
//! - `cargo xtask fuzz [--runs N] [TARGET...]` — the fuzz targets of `tests/fuzz` under
//!   libFuzzer (nightly, cargo-fuzz), 10^6 executions each by default, then their corpus
//!   minimised; `cargo xtask test` replays that corpus on stable.
//! - `cargo xtask test-interop` — the checks against the real `lerobot` (torch, ≈ 3 GB) in a
//!   venv of their own: a tiny campaign exported and loaded with `LeRobotDataset`;
//!   `cargo xtask bench-interop` then times the export against LeRobot's own writer.
//! - `cargo xtask test` — `setup`, `build-components`, the bare-target (`no_std`) build of the
//!   core, every test of the workspace (with `MULLIGAN_COMPONENTS` naming the components'
//!   folder, `MULLIGAN_PLANNER_WASM` the planner, `MULLIGAN_PLUGINS` the task plugins' folder,
//!   `MULLIGAN_PYTHON` the venv's python and `MULLIGAN_SIM_FRANKA` the simulated Franka node),
//!   then the Python host's tests (pytest, against the `mulligan` binary the Rust tests built).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};

/// Rust targets: components are built for wasm32, and the bare target proves the core `no_std`.
const TARGETS: &[&str] = &["wasm32-unknown-unknown", "x86_64-unknown-none"];

/// Every component of the workspace: (package, output name).
const COMPONENTS: &[(&str, &str)] = &[
    ("mulligan-planner-component", "planner"),
    // Deliberately broken task plugins for the host's tests (never installed as plugins).
    ("mulligan-test-misbehaving-task", "test-misbehaving-task"),
    ("mulligan-test-bad-describe-task", "test-bad-describe-task"),
    // A plugin of the frozen 0.1 contract, for the host's adapter.
    ("mulligan-test-legacy-task", "test-legacy-task"),
    // The SDK's example plugin, which the runner's tests install with `mulligan tasks install`.
    ("peg-row", "example-peg-row"),
];

/// The task plugins of the workspace: (package, plugin id). Each is installed as
/// `target/plugins/ID/ID.wasm` with its manifest `plugin.toml`.
const TASK_PLUGINS: &[(&str, &str)] = &[
    ("mulligan-task-square-narrow", "square-narrow"),
    ("mulligan-task-square-broad", "square-broad"),
    ("mulligan-task-thread-nut", "thread-nut"),
    ("mulligan-task-insert-marker", "insert-marker"),
    ("mulligan-task-route-cable", "route-cable"),
];

/// The Python test venv, the requirements installed into it, and the stamp of what was installed.
const VENV: &str = ".venv";
const REQUIREMENTS: &[&str] = &[
    "tests/python/requirements.txt",
    "hosts/python/requirements.txt",
    "plugins/robots/mujoco-sim/requirements.txt",
    "hosts/learn/requirements.txt",
    "plugins/robots/franka-ros2/requirements.txt",
];
/// Installed with `--no-deps` (only the package's files are used): robosuite's model files.
const NO_DEPS: &[&str] = &["plugins/robots/mujoco-sim/robosuite-assets.txt"];
const PYTHON_HOST: &str = "hosts/python";
const STAMP: &str = "mulligan-requirements.stamp";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("setup") => setup(),
        Some("build-components") => setup_rust().and_then(|()| build_components()).map(|_| ()),
        Some("test") => setup().and_then(|()| test()),
        Some("campaign") => setup_core().and_then(|()| campaign(&args[1..])),
        Some("fuzz") => fuzz(&args[1..]),
        Some("test-interop") => setup_core().and_then(|()| test_interop()),
        Some("bench-interop") => setup_core().and_then(|()| test_interop()).and_then(|()| bench_interop()),
        Some("help") | None => {
            println!(
                "usage: cargo xtask <command>\n  setup             install the Rust targets and the Python test venv (.venv)\n  build-components  build the WebAssembly components into target/components/\n  test              setup, build-components, then the whole test suite\n  test-interop      the checks against the real `lerobot` (own venv, torch: about 3 GB)\n  bench-interop     test-interop, then the export's throughput against LeRobot's own writer\n                    and the built-in trainer's steps per second against PyTorch's\n  campaign [ARGS]   setup, build-components, then `mulligan campaign run --dir target/campaign ARGS`\n                    (the embedded small SQUARE-BROAD campaign unless ARGS say otherwise)\n  fuzz [--runs N] [TARGET...]\n                    run the fuzz targets under libFuzzer (nightly, cargo-fuzz; default 10^6\n                    executions each, every target), then minimise their corpus"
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

/// `cargo xtask fuzz [--runs N] [TARGET...]`: each fuzz target of `tests/fuzz` (all by default)
/// under libFuzzer with the nightly toolchain for N executions (default 10^6), starting from and
/// adding to its corpus, which is then minimised (`cargo fuzz cmin`). Installs cargo-fuzz if
/// it is missing. The normal test suite replays that corpus on stable
/// (`tests/fuzz-targets`).
fn fuzz(args: &[String]) -> Result<(), String> {
    let mut runs = 1_000_000u64;
    let mut targets = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--runs" => {
                let v = it.next().ok_or("--runs needs a number")?;
                runs = v.parse().map_err(|e| format!("--runs {v:?}: {e}"))?;
            }
            t => targets.push(t.to_owned()),
        }
    }
    if targets.is_empty() {
        let dir = root().join("tests/fuzz/fuzz_targets");
        let entries = std::fs::read_dir(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        targets =
            entries.filter_map(|e| e.ok()?.path().file_stem().map(|s| s.to_string_lossy().into_owned())).collect();
        targets.sort();
    }
    let nightly = || {
        let mut c = Command::new("cargo");
        c.current_dir(root()).arg("+nightly");
        c
    };
    if !nightly().args(["fuzz", "--version"]).output().is_ok_and(|o| o.status.success()) {
        run(nightly().args(["install", "cargo-fuzz", "--locked"]))?;
    }
    for t in &targets {
        // libFuzzer's default caps, stated: no input may make a target hold 2 GiB, or ask for it in
        // one allocation (no target reads episode files with the `mcap` crate any more, whose
        // readers reserved a string's declared length).
        let limits = ["-rss_limit_mb=2048", "-malloc_limit_mb=2048"];
        let runs = format!("-runs={runs}");
        run(nightly().args(["fuzz", "run", t, "--fuzz-dir", "tests/fuzz", "-O", "--", &runs]).args(limits))?;
        run(nightly().args(["fuzz", "cmin", t, "--fuzz-dir", "tests/fuzz", "-O"]))?;
    }
    Ok(())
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
    let mut c = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    c.current_dir(root());
    c
}

/// The repository root (the parent of this crate). `cargo run` sets `CARGO_MANIFEST_DIR` at run
/// time too; it wins over the compile-time value, which is stale if the binary was built from
/// another checkout sharing the target directory.
fn root() -> PathBuf {
    let manifest_dir = std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    manifest_dir.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// The cargo target directory, honouring `CARGO_TARGET_DIR`.
fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root().join("target"), PathBuf::from)
}

/// The venv's interpreter.
fn venv_python() -> PathBuf {
    python_in(&root().join(VENV))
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

/// Everything: what the main job needs, and the browser the console's tests drive.
fn setup() -> Result<(), String> {
    setup_core()?;
    setup_test_tools()?;
    setup_browser()
}

/// What the main job needs: the Rust targets, the Python venv, the MuJoCo link.
fn setup_core() -> Result<(), String> {
    setup_rust()?;
    setup_venv()?;
    setup_mujoco()
}

/// The headless browser the console's end-to-end test drives: `$MULLIGAN_CHROMIUM`, else
/// Debian's `chromium-headless-shell`; FFmpeg, which the LeRobot export's video tests run
/// (`$MULLIGAN_FFMPEG`, else `ffmpeg` on PATH); and Mesa's EGL with its software renderer, which
/// the simulator's cameras render through. Installed with apt when missing and run as root, in
/// one apt call.
const CHROMIUM: &str = "/usr/bin/chromium-headless-shell";
const BROWSER_TESTS: &str = "tests/browser";

fn setup_test_tools() -> Result<(), String> {
    let chromium = std::env::var_os("MULLIGAN_CHROMIUM").map_or_else(|| PathBuf::from(CHROMIUM), PathBuf::from);
    let ffmpeg = std::env::var_os("MULLIGAN_FFMPEG").map_or_else(|| PathBuf::from("ffmpeg"), PathBuf::from);
    let mut missing = Vec::new();
    if !chromium.exists() {
        missing.push(("chromium-headless-shell", "the console's browser test", "or set MULLIGAN_CHROMIUM"));
    }
    if Command::new(&ffmpeg).arg("-version").stdout(Stdio::null()).stderr(Stdio::null()).status().is_err() {
        missing.push(("ffmpeg", "the LeRobot export's video tests", "or set MULLIGAN_FFMPEG"));
    }
    let libraries = Command::new("ldconfig").arg("-p").output().map(|o| o.stdout).unwrap_or_default();
    let has = |lib: &str| libraries.windows(lib.len()).any(|w| w == lib.as_bytes());
    let dri = ["/usr/lib/x86_64-linux-gnu/dri/swrast_dri.so", "/usr/lib/aarch64-linux-gnu/dri/swrast_dri.so"];
    if !(has("libEGL.so.1") && has("libEGL_mesa.so.0") && dri.iter().any(|p| Path::new(p).exists())) {
        missing.push(("libegl1 libegl-mesa0 libgl1-mesa-dri", "the simulator's cameras", "Mesa's EGL"));
    }
    if missing.is_empty() {
        return Ok(());
    }
    let root_user = Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout.starts_with(b"0\n"));
    let packages: Vec<&str> = missing.iter().flat_map(|m| m.0.split(' ')).collect();
    if !root_user {
        let why: Vec<String> = missing.iter().map(|(p, what, var)| format!("{p} for {what} ({var})")).collect();
        return Err(format!(
            "missing {}: install them (`sudo apt-get install --no-install-recommends {}`)",
            why.join(", "),
            packages.join(" ")
        ));
    }
    run(Command::new("apt-get").args(["update", "-qq"]))?;
    run(Command::new("apt-get")
        .args(["install", "-y", "-qq", "--no-install-recommends"])
        .args(&packages)
        .env("DEBIAN_FRONTEND", "noninteractive"))
}

/// `tests/browser`'s npm packages (`playwright-core`, from its lock file).
fn setup_browser() -> Result<(), String> {
    let dir = root().join(BROWSER_TESTS);
    let lock = std::fs::read(dir.join("package-lock.json"))
        .map_err(|e| format!("cannot read {BROWSER_TESTS}/package-lock.json: {e}"))?;
    let stamp = dir.join("node_modules/.mulligan-lock.stamp");
    let want = fnv1a(&lock);
    if std::fs::read_to_string(&stamp).is_ok_and(|s| s.trim() == want) {
        return Ok(());
    }
    run(Command::new("npm").current_dir(&dir).args(["ci", "--no-audit", "--no-fund", "--loglevel=error"]))
        .map_err(|e| format!("{e}\n(the console's browser test needs Node.js and npm)"))?;
    std::fs::write(&stamp, format!("{want}\n")).map_err(|e| format!("cannot write {}: {e}", stamp.display()))
}

/// The folder `MUJOCO_DYNAMIC_LINK_DIR` names (`.cargo/config.toml`), relative to the root.
const MUJOCO_LINK_DIR: &str = ".venv/mujoco-lib";

/// Links `.venv/mujoco-lib/libmujoco.so` to the wheel's `libmujoco.so.3.17.0` (installed by
/// `plugins/robots/mujoco-sim/requirements.txt`): mujoco-rs links against `libmujoco.so` in
/// `MUJOCO_DYNAMIC_LINK_DIR`; the sim crate's build.rs sets the rpath to the wheel's folder.
fn setup_mujoco() -> Result<(), String> {
    let venv = root().join(VENV);
    let lib = std::fs::read_dir(venv.join("lib"))
        .map_err(|e| format!("cannot read {}: {e}", venv.join("lib").display()))?
        .filter_map(|entry| entry.ok())
        .map(|entry| entry.path().join("site-packages/mujoco/libmujoco.so.3.17.0"))
        .find(|p| p.is_file())
        .ok_or_else(|| format!("no site-packages/mujoco/libmujoco.so.3.17.0 under {}/lib", venv.display()))?;
    let dir = root().join(MUJOCO_LINK_DIR);
    std::fs::create_dir_all(&dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
    let link = dir.join("libmujoco.so");
    if std::fs::read_link(&link).is_ok_and(|t| t == lib) {
        return Ok(());
    }
    let _ = std::fs::remove_file(&link);
    #[cfg(unix)]
    std::os::unix::fs::symlink(&lib, &link).map_err(|e| format!("linking {}: {e}", link.display()))?;
    #[cfg(not(unix))]
    return Err("the MuJoCo sim plugin is set up on Unix only".into());
    eprintln!("{} -> {}", link.display(), lib.display());
    Ok(())
}

fn setup_rust() -> Result<(), String> {
    run(Command::new("rustup").arg("target").arg("add").args(TARGETS))
}

/// Creates `.venv` if it has no interpreter, and installs the requirements and the Python host
/// if the stamp does not match the requirements' (and the host's pyproject's) hash.
fn setup_venv() -> Result<(), String> {
    ensure_venv(&root().join(VENV), REQUIREMENTS, NO_DEPS, Some(PYTHON_HOST))
}

/// The interpreter of the venv at `venv`.
fn python_in(venv: &Path) -> PathBuf {
    if cfg!(windows) { venv.join("Scripts").join("python.exe") } else { venv.join("bin").join("python") }
}

/// Creates the venv `venv` if it has no interpreter, and installs `requirements`, then
/// `no_deps` without their dependencies (and the package at `editable`, editable) when its stamp
/// does not match their hash.
fn ensure_venv(venv: &Path, requirements: &[&str], no_deps: &[&str], editable: Option<&str>) -> Result<(), String> {
    let root = root();
    let mut hashed = Vec::new();
    let project = editable.map(|p| format!("{p}/pyproject.toml"));
    for file in requirements.iter().chain(no_deps).copied().chain(project.as_deref()) {
        let path = root.join(file);
        hashed.extend(std::fs::read(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))?);
    }
    let python = python_in(venv);
    if !python.exists() {
        let base = std::env::var_os("PYTHON").unwrap_or_else(|| "python3".into());
        run(Command::new(base).args(["-m", "venv", "--clear"]).arg(venv)).map_err(|e| {
            format!("{e}\n(the Python tests need Python 3 with the venv module; set PYTHON to use another interpreter)")
        })?;
    }
    let stamp = venv.join(STAMP);
    let want = fnv1a(&hashed);
    if std::fs::read_to_string(&stamp).is_ok_and(|s| s.trim() == want) {
        eprintln!("python venv {} is up to date ({want})", venv.display());
        return Ok(());
    }
    let mut pip = Command::new(&python);
    pip.current_dir(&root).args(["-m", "pip", "install", "--disable-pip-version-check", "--quiet"]);
    for file in requirements {
        pip.arg("-r").arg(root.join(file));
    }
    if let Some(p) = editable {
        pip.arg("-e").arg(root.join(p));
    }
    run(&mut pip)?;
    if !no_deps.is_empty() {
        let mut pip = Command::new(&python);
        pip.current_dir(&root).args(["-m", "pip", "install", "--disable-pip-version-check", "--quiet", "--no-deps"]);
        for file in no_deps {
            pip.arg("-r").arg(root.join(file));
        }
        run(&mut pip)?;
    }
    std::fs::write(&stamp, format!("{want}\n")).map_err(|e| format!("cannot write {}: {e}", stamp.display()))
}

/// `cargo xtask bench-interop`: after `test-interop`, `mulligan export lerobot` of its campaign
/// against LeRobot's own writer on the same frames, three runs each, side by side, and the same
/// with two cameras' AV1 video (`tests/interop/bench_export.py`). Ours is the debug build the
/// tests use, so its speed is a lower bound. Then the built-in trainer against PyTorch
/// (`cargo bench -p mulligan-learn --bench train`) with the venv's torch.
fn bench_interop() -> Result<(), String> {
    let work = target_dir().join("interop");
    run(cargo().args(["build", "--locked", "-q", "-p", "mulligan-lerobot", "--example", "camera_dataset"]))?;
    run(Command::new(python_in(&target_dir().join("interop-venv")))
        .arg(root().join("tests/interop/bench_export.py"))
        .arg(target_dir().join("debug").join("mulligan"))
        .arg(work.join("campaign"))
        .arg(work.join("bench"))
        .arg("--cameras")
        .arg(target_dir().join("debug/examples/camera_dataset"))
        .env("HF_HUB_OFFLINE", "1")
        .env("HF_HOME", work.join("hf")))?;
    // The built-in trainer beside PyTorch (the venv's torch) training the same networks.
    run(cargo()
        .args(["bench", "--locked", "-p", "mulligan-learn", "--bench", "train"])
        .env("MULLIGAN_TORCH_PYTHON", python_in(&target_dir().join("interop-venv"))))
}

/// `cargo xtask test-interop`: the checks that need the real `lerobot` (with torch, about 3 GB;
/// not in the default suite, which checks the same files with pyarrow, pandas and the `mcap`
/// reader). A venv of its own (`target/interop-venv`, `tests/interop/requirements.txt`); a tiny
/// campaign (`tests/campaigns/tiny.toml`) run and exported with `mulligan export lerobot`; the
/// dataset loaded with `LeRobotDataset(..., video_backend="pyav")` and compared value for value
/// with the campaign's recordings, `delta_timestamps` windows included
/// (`tests/python/read_lerobot.py --lerobot`); then a LeRobot Diffusion Policy exported as a
/// contract-2 actor and checked against LeRobot's own outputs.
fn test_interop() -> Result<(), String> {
    let components = build_components()?;
    let venv = target_dir().join("interop-venv");
    ensure_venv(&venv, &["tests/interop/requirements.txt"], &[], None)?;
    run(cargo().args(["build", "--locked", "-p", "mulligan-runner"]))?;
    let work = target_dir().join("interop");
    if work.exists() {
        std::fs::remove_dir_all(&work).map_err(|e| format!("removing {}: {e}", work.display()))?;
    }
    let (campaign, dataset) = (work.join("campaign"), work.join("dataset"));
    let mulligan = || {
        let mut c = Command::new(target_dir().join("debug").join("mulligan"));
        c.env("MULLIGAN_PLANNER_WASM", components.join("planner.wasm"))
            .env("MULLIGAN_PLUGINS", target_dir().join("plugins"))
            .env("XDG_CACHE_HOME", work.join("cache"));
        c
    };
    let config = root().join("tests/campaigns/tiny.toml");
    run(mulligan()
        .args(["campaign", "run", "--progress", "quiet", "--dir"])
        .arg(&campaign)
        .arg("--config")
        .arg(&config)
        .env("MULLIGAN_ORT_DYLIB", ort_dylib()?))?;
    run(mulligan().args(["export", "lerobot", "--dir"]).arg(&campaign).arg("--out").arg(&dataset))?;
    run(Command::new(python_in(&venv))
        .arg(root().join("tests/python/read_lerobot.py"))
        .arg(&dataset)
        .arg(campaign.join("campaign.sqlite"))
        .arg("--lerobot")
        .env("HF_HUB_OFFLINE", "1")
        .env("HF_HOME", work.join("hf")))?;
    // Camera frames: a recorded store with two cameras exported with AV1 video
    // (`hosts/lerobot/examples/camera_dataset.rs`), its frames as LeRobot decodes them.
    let cameras = work.join("cameras");
    run(cargo()
        .args(["run", "--locked", "-q", "-p", "mulligan-lerobot", "--example", "camera_dataset", "--"])
        .arg(&cameras))?;
    run(Command::new(python_in(&venv))
        .arg(root().join("tests/python/read_lerobot.py"))
        .arg(cameras.join("dataset"))
        .arg(cameras.join("campaign/campaign.sqlite"))
        .arg("--lerobot")
        .env("HF_HUB_OFFLINE", "1")
        .env("HF_HOME", work.join("hf")))?;
    // LeRobot's Diffusion Policy as a contract-2 actor: a freshly initialised two-camera policy
    // exported by `hosts/learn/export/lerobot_diffusion.py`, loaded the way the runner loads an
    // actor, and its noise on the same frames, state, chunk and timesteps equal to LeRobot's own.
    let dp = work.join("lerobot-dp");
    std::fs::create_dir_all(&dp).map_err(|e| format!("creating {}: {e}", dp.display()))?;
    run(Command::new(python_in(&venv))
        .arg(root().join("hosts/learn/export/lerobot_diffusion.py"))
        .args(["--fresh", "--out"])
        .arg(dp.join("actor.onnx"))
        .arg("--check")
        .arg(dp.join("expected.json"))
        .env("HF_HUB_OFFLINE", "1")
        .env("HF_HOME", work.join("hf")))?;
    run(cargo()
        .args(["run", "--locked", "-q", "-p", "mulligan-learn", "--example", "check_actor", "--"])
        .arg(dp.join("actor.onnx"))
        .arg(dp.join("expected.json"))
        .env("MULLIGAN_ORT_DYLIB", ort_dylib()?))?;
    // The train.command recipe end to end: a round on the simulator whose actor is a LeRobot
    // Diffusion Policy trained by lerobot-train (two steps: the plumbing, not the skill) on the
    // demonstrations' camera frames and deployed through the runner.
    let dp_campaign = work.join("lerobot-dp-campaign");
    let recipe = root().join("hosts/learn/export/train_lerobot_diffusion.py");
    let layout = "ee.x,ee.y,ee.z,ee.qw,ee.qx,ee.qy,ee.qz,gripper.width,gripper.command";
    let lerobot_args = "--steps=2 --batch_size=2 --save_freq=2 --policy.crop_shape=[84,84] \
                        --policy.down_dims=[32,64] --policy.diffusion_step_embed_dim=32";
    let toml = format!(
        "name = \"lerobot-dp\"\ntask = \"square-broad\"\nrobot = \"mujoco-sim\"\nseed = 4\narms = [\"hg-dagger\"]\n\
         rounds = 1\nbudget = 2\nevaluation = 2\npromotion_cap = 1\ncandidates = 64\nhardness_bias = 0.0\n\
         horizon_steps = 200\n\n[policy]\nbest_of_n = 1\nrerank_from_round = 1\nhorizon = 8\nexec_horizon = 4\n\
         ddim_steps = 4\n\n[train]\nactor_steps = 1\ncritic_steps = 1\nbatch = 8\nhidden = [8]\n\
         command = \"'{}' '{}' --mulligan '{}' --obs-layout {layout} -- {lerobot_args}\"\n\n\
         [[sim.cameras]]\nname = \"agentview\"\nwidth = 96\nheight = 96\n\n\
         [[sim.cameras]]\nname = \"eye_in_hand\"\nwidth = 96\nheight = 96\n",
        python_in(&venv).display(),
        recipe.display(),
        target_dir().join("debug").join("mulligan").display(),
    );
    let dp_config = work.join("lerobot-dp.toml");
    std::fs::write(&dp_config, toml).map_err(|e| format!("writing {}: {e}", dp_config.display()))?;
    run(mulligan()
        .args(["campaign", "run", "--progress", "quiet", "--dir"])
        .arg(&dp_campaign)
        .arg("--config")
        .arg(&dp_config)
        .env("MULLIGAN_ORT_DYLIB", ort_dylib()?)
        .env("HF_HOME", work.join("hf")))?;
    let actor = dp_campaign.join("models/r1-hg-dagger-actor.onnx");
    let bytes = std::fs::read(&actor).map_err(|e| format!("{}: {e}", actor.display()))?;
    if !bytes.windows(15).any(|w| w == b"image.agentview") {
        return Err(format!("{}: not the exported Diffusion Policy (no image.agentview input)", actor.display()));
    }
    eprintln!("xtask: a round ran with a LeRobot Diffusion Policy trained by lerobot-train ({})", actor.display());
    Ok(())
}

/// Builds every component (one cargo invocation) and copies the planner to
/// `target/components/NAME.wasm` and each task plugin to `target/plugins/ID/` with its
/// manifest; returns the components' folder.
fn build_components() -> Result<PathBuf, String> {
    let out = target_dir().join("components");
    std::fs::create_dir_all(&out).map_err(|e| format!("creating {}: {e}", out.display()))?;
    let mut build = cargo();
    build.args(["build", "--locked", "--profile", "component", "--target", "wasm32-unknown-unknown"]);
    for (package, _) in COMPONENTS.iter().chain(TASK_PLUGINS) {
        build.args(["-p", package]);
    }
    run(&mut build)?;
    let built = |package: &str| {
        target_dir().join("wasm32-unknown-unknown/component").join(format!("{}.wasm", package.replace('-', "_")))
    };
    let copy = |from: &Path, to: &Path| -> Result<Vec<u8>, String> {
        let bytes = std::fs::read(from).map_err(|e| format!("reading {}: {e}", from.display()))?;
        std::fs::write(to, &bytes).map_err(|e| format!("writing {}: {e}", to.display()))?;
        eprintln!("  {}: {} bytes", to.display(), bytes.len());
        Ok(bytes)
    };
    for (package, name) in COMPONENTS {
        copy(&built(package), &out.join(format!("{name}.wasm")))?;
    }
    let plugins = target_dir().join("plugins");
    for (package, id) in TASK_PLUGINS {
        let dir = plugins.join(id);
        std::fs::create_dir_all(&dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
        let bytes = copy(&built(package), &dir.join(format!("{id}.wasm")))?;
        let version = package_version(package)?;
        let sha = mulligan_core::hash::sha256_hex(&bytes);
        // The plugins implement the SDK's WIT, the newest.
        let (wit, component) = (mulligan_core::task::manifest::TASK_WIT, format!("{id}.wasm"));
        let manifest = mulligan_core::task::manifest::to_toml(
            "`cargo xtask build-components`",
            id,
            &version,
            wit,
            &component,
            &sha,
        );
        let path = dir.join(mulligan_core::task::manifest::FILE);
        std::fs::write(&path, manifest).map_err(|e| format!("writing {}: {e}", path.display()))?;
    }
    Ok(out)
}

/// The ONNX Runtime library of the venv's `onnxruntime` wheel, as the venv's python reports it.
/// `hosts/learn` loads it at run time; `test` passes it as `MULLIGAN_ORT_DYLIB`, and fails if the
/// wheel (`hosts/learn/requirements.txt`) is missing, so its tests never silently skip.
fn ort_dylib() -> Result<PathBuf, String> {
    let script = "import onnxruntime, pathlib; capi = pathlib.Path(onnxruntime.__file__).parent / 'capi'; \
                  libs = sorted(capi.glob('libonnxruntime.so*')); print(libs[-1] if libs else '')";
    let out = Command::new(venv_python())
        .args(["-c", script])
        .output()
        .map_err(|e| format!("cannot run the venv's python to find ONNX Runtime: {e}"))?;
    let path = String::from_utf8_lossy(&out.stdout).trim().to_string();
    if !out.status.success() || path.is_empty() {
        return Err(format!(
            "no ONNX Runtime library in the venv's onnxruntime wheel (hosts/learn/requirements.txt): {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(PathBuf::from(path))
}

/// The main job: a simulated campaign on the embedded defaults (or `args`), run by the
/// `mulligan` binary with the components, plugins and ONNX Runtime this checkout built.
fn campaign(args: &[String]) -> Result<(), String> {
    let components = build_components()?;
    let mut mulligan = cargo();
    mulligan.args(["run", "--locked", "-p", "mulligan-runner", "--", "campaign", "run"]);
    if !args.iter().any(|a| a == "--dir") {
        mulligan.arg("--dir").arg(target_dir().join("campaign"));
    }
    mulligan
        .args(args)
        .env("MULLIGAN_PLANNER_WASM", components.join("planner.wasm"))
        .env("MULLIGAN_PLUGINS", target_dir().join("plugins"))
        .env("MULLIGAN_ORT_DYLIB", ort_dylib()?);
    run(&mut mulligan)
}

/// The version of a workspace package (they all share the workspace's version).
fn package_version(package: &str) -> Result<String, String> {
    let manifest = root().join("Cargo.toml");
    let text = std::fs::read_to_string(&manifest).map_err(|e| format!("reading {}: {e}", manifest.display()))?;
    let in_package = text.split("[workspace.package]").nth(1).unwrap_or("");
    in_package
        .lines()
        .take_while(|l| !l.starts_with('['))
        .find_map(|l| l.strip_prefix("version = \"").and_then(|v| v.strip_suffix('"')))
        .map(str::to_owned)
        .ok_or_else(|| format!("no version in [workspace.package] of {} (needed for {package})", manifest.display()))
}

fn test() -> Result<(), String> {
    let components = build_components()?;
    let planner = components.join("planner.wasm");
    run(cargo().args([
        "build",
        "--locked",
        "-p",
        "mulligan-core",
        "--no-default-features",
        "--target",
        "x86_64-unknown-none",
    ]))?;
    run(cargo()
        .args(["test", "--workspace", "--locked"])
        // Property tests draw from a fixed seed, so a run is reproducible (override to explore).
        .env("PROPTEST_RNG_SEED", std::env::var("PROPTEST_RNG_SEED").unwrap_or_else(|_| "20261214".into()))
        .env("MULLIGAN_COMPONENTS", &components)
        .env("MULLIGAN_PLANNER_WASM", &planner)
        .env("MULLIGAN_PLUGINS", target_dir().join("plugins"))
        .env("MULLIGAN_PYTHON", venv_python())
        .env("MULLIGAN_ORT_DYLIB", ort_dylib()?)
        // The simulated Franka node the runner's campaign test over ROS 2 drives (built by this
        // `cargo test` for the franka crate's own tests).
        .env("MULLIGAN_SIM_FRANKA", target_dir().join("debug").join("mulligan-sim-franka")))?;
    // `cargo test` built the `mulligan` binary the Python host's parity tests compare against.
    run(Command::new(venv_python())
        .current_dir(root())
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", PYTHON_HOST])
        .env("MULLIGAN_PLANNER_WASM", &planner)
        .env("MULLIGAN_CLI", target_dir().join("debug").join("mulligan")))
}
