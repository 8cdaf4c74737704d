//! The task-plugin commands: where the plugins are, `mulligan tasks` (what is installed, with
//! spaces and stages) and `mulligan card` (reset cards for one state or a whole plan).

use std::path::{Path, PathBuf};

use mulligan_core::task::{Metric, Placement, TaskInfo};
use mulligan_host::{Limits, TaskHost, task::discover};
use serde_json::Value;

use crate::Failure;
use crate::card::{self, Card};
use crate::{Context, other};

/// The plugins folder: `--plugins`, `$MULLIGAN_PLUGINS`, or `plugins/` in the target folder
/// this binary was built in (where `cargo xtask build-components` installs them) or next to it.
pub fn plugins_dir(flag: Option<PathBuf>) -> Result<PathBuf, Failure> {
    crate::built_artifact(
        flag,
        "MULLIGAN_PLUGINS",
        "plugins",
        "the task plugins folder",
        "build the plugins with `cargo xtask build-components`, or pass --plugins DIR (or set MULLIGAN_PLUGINS)",
    )
}

/// Loads the plugin `id` from `plugins`; an unknown id lists the installed ones.
pub fn load(plugins: &Path, id: &str, cache: Option<&Path>) -> Result<TaskHost, Failure> {
    if !mulligan_host::task::valid_id(id) {
        return Err(Failure::input(format!(
            "task: {id:?} is not a plugin id (letters, digits, - and _; `mulligan tasks` lists them)"
        )));
    }
    let dir = plugins.join(id);
    if !dir.join(mulligan_host::task::MANIFEST).is_file() {
        let installed: Vec<String> = discover(plugins)
            .map_err(other)?
            .iter()
            .filter_map(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        return Err(Failure::input(format!(
            "task: no plugin {id:?} in {} (installed: {})",
            plugins.display(),
            if installed.is_empty() { "none".into() } else { installed.join(", ") }
        )));
    }
    TaskHost::from_dir(&dir, cache, Limits::TASK).map_err(other)
}

/// `mulligan tasks install PATH`: `path` (a component, or a folder holding one) installed into
/// `plugins`; prints what was installed where (as JSON with `json`).
pub fn install(path: &Path, plugins: &Path, json: bool) -> Result<(), Failure> {
    let component = component_in(path)?;
    std::fs::create_dir_all(plugins).or_other(|| format!("--plugins {}: cannot create it", plugins.display()))?;
    let (manifest, dir) = mulligan_host::task::install(&component, plugins).map_err(|e| match e {
        // A component that is not a valid task plugin is bad input; a write that failed is not.
        mulligan_host::HostError::Manifest { .. } => Failure::Other(e.into()),
        other => Failure::input(format!("{}: {other}", component.display())),
    })?;
    if json {
        return crate::print(&serde_json::json!({
            "id": manifest.id, "version": manifest.version, "sha256": manifest.sha256, "dir": dir,
        }));
    }
    crate::print_text(&format!(
        "installed {} {} into {} (sha256 {})\n",
        manifest.id,
        manifest.version,
        dir.display(),
        manifest.sha256
    ))
}

/// The component `path` names: the file itself, or in a folder its `plugin.toml`'s component,
/// else its one `.wasm` file.
fn component_in(path: &Path) -> Result<PathBuf, Failure> {
    let bad = |why: String| Failure::input(format!("{}: {why}", path.display()));
    let meta = std::fs::metadata(path).map_err(|e| bad(e.to_string()))?;
    if meta.is_file() {
        return Ok(path.to_path_buf());
    }
    if !meta.is_dir() {
        return Err(bad("not a file or a folder".into()));
    }
    if path.join(mulligan_host::task::MANIFEST).is_file() {
        let manifest = mulligan_host::task::Manifest::read(path).map_err(|e| bad(e.to_string()))?;
        return Ok(path.join(manifest.component));
    }
    let mut wasm: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| bad(e.to_string()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "wasm") && p.is_file())
        .collect();
    match wasm.len() {
        1 => Ok(wasm.remove(0)),
        0 => Err(bad("holds no plugin.toml and no .wasm file".into())),
        n => Err(bad(format!("holds {n} .wasm files and no plugin.toml: name the component"))),
    }
}

/// `mulligan tasks`: every installed plugin, with its space and stages (text, or JSON).
pub fn list(plugins: &Path, json: bool, cache: Option<&Path>) -> Result<(), Failure> {
    let mut infos = Vec::new();
    for dir in discover(plugins).map_err(other)? {
        let host = TaskHost::from_dir(&dir, cache, Limits::TASK).map_err(other)?;
        infos.push(host.info().clone());
    }
    if json {
        return crate::print(&infos);
    }
    let mut text = String::new();
    if infos.is_empty() {
        text = format!("no task plugins in {}\n", plugins.display());
    }
    for info in &infos {
        text += &describe(info);
    }
    crate::print_text(&text)
}

/// The text `mulligan tasks` prints for one task.
pub fn describe(info: &TaskInfo) -> String {
    let mut s = format!("{} {} — {}\n", info.id, info.version, info.name);
    s += &format!("  table  {:.2} × {:.2} m\n", info.table.width, info.table.depth);
    s += "  space\n";
    for d in info.space.dimensions() {
        let periodic = if d.periodic { "  (periodic)" } else { "" };
        s += &format!("    {:<12} {:>9.4} … {:<9.4} {}{periodic}\n", d.name, d.low, d.high, d.unit);
    }
    s += "  stages\n";
    for (i, st) in info.stages.iter().enumerate() {
        s += &format!("    {i}  {:<8} {}\n", st.name, st.description);
    }
    s += &match &info.metric {
        Metric::Binary => "  metric binary (success or failure)\n".to_string(),
        Metric::PartialCredit { unit, max } => format!("  metric partial credit, 0–{max} {unit}\n"),
    };
    s
}

/// One state of a plan: its values and, for picks from `mulligan select`, the reason.
struct PlanEntry {
    state: Vec<f64>,
    reason: Option<String>,
}

/// Reads a plan: a JSON list of picks (objects with `state` and `reason`, as `mulligan select`
/// prints) or of bare states.
fn read_plan(path: &Path) -> Result<Vec<PlanEntry>, Failure> {
    let text = std::fs::read_to_string(path).or_input(|| format!("cannot read {}", path.display()))?;
    let value: Value = serde_json::from_str(&text).or_input(|| "plan")?;
    let items = value.as_array().ok_or_else(|| Failure::input("plan: must be a JSON list of picks or states"))?;
    if items.is_empty() {
        return Err(Failure::input("plan: is empty"));
    }
    let numbers = |v: &Value, field: String| -> Result<Vec<f64>, Failure> {
        let list = v.as_array().ok_or_else(|| Failure::input(format!("{field}: must be a list of numbers")))?;
        list.iter()
            .enumerate()
            .map(|(i, x)| x.as_f64().ok_or_else(|| Failure::input(format!("{field}[{i}]: must be a number, got {x}"))))
            .collect()
    };
    items
        .iter()
        .enumerate()
        .map(|(i, item)| match item {
            Value::Array(_) => Ok(PlanEntry { state: numbers(item, format!("plan[{i}]"))?, reason: None }),
            Value::Object(o) => {
                let state = o.get("state").ok_or_else(|| Failure::input(format!("plan[{i}].state: missing")))?;
                let reason = match o.get("reason") {
                    None | Some(Value::Null) => None,
                    Some(Value::String(r)) => Some(r.replace('-', " ")),
                    Some(other) => {
                        return Err(Failure::input(format!("plan[{i}].reason: must be a string, got {other}")));
                    }
                };
                Ok(PlanEntry { state: numbers(state, format!("plan[{i}].state"))?, reason })
            }
            other => Err(Failure::input(format!("plan[{i}]: must be a pick or a list of numbers, got {other}"))),
        })
        .collect()
}

/// Parses `--state`: comma-separated numbers.
fn parse_state(text: &str) -> Result<Vec<f64>, Failure> {
    text.split(',')
        .enumerate()
        .map(|(i, v)| {
            v.trim()
                .parse::<f64>()
                .map_err(|e| Failure::input(format!("state[{i}]: {:?} is not a number ({e})", v.trim())))
        })
        .collect()
}

/// What `mulligan card` was asked for.
pub struct CardRequest {
    /// The task plugin's id.
    pub task: String,
    /// One state (`--state`), or
    pub state: Option<String>,
    /// a plan file (`--plan`).
    pub plan: Option<PathBuf>,
    /// The round the plan is for (ids `rROUND-eINDEX`).
    pub round: u32,
    /// A file (one state: `.svg`, `.png` or `.pdf`) or a folder (a plan).
    pub out: PathBuf,
    /// PNG resolution.
    pub dpi: f64,
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), Failure> {
    std::fs::write(path, bytes).or_other(|| format!("cannot write {}", path.display()))
}

/// `mulligan card`.
pub fn cards(plugins: &Path, request: CardRequest, cache: Option<&Path>) -> Result<(), Failure> {
    if !(request.dpi >= 30.0 && request.dpi <= 1200.0) {
        return Err(Failure::input(format!("dpi: must be in [30, 1200], got {}", request.dpi)));
    }
    let host = load(plugins, &request.task, cache)?;
    let mut plugin = host.instantiate().map_err(other)?;
    let info = host.info().clone();
    let entries = match (&request.state, &request.plan) {
        (Some(s), None) => vec![PlanEntry { state: parse_state(s)?, reason: None }],
        (None, Some(p)) => read_plan(p)?,
        _ => return Err(Failure::input("give either --state V,V,... or --plan PLAN.json")),
    };
    let mut placements: Vec<Placement> = Vec::with_capacity(entries.len());
    for (i, e) in entries.iter().enumerate() {
        let placement = plugin.place(&e.state).map_err(|err| match err {
            mulligan_host::HostError::Rejected { error, .. } if request.plan.is_some() => {
                Failure::input(format!("plan[{i}]: {error}"))
            }
            mulligan_host::HostError::Rejected { error, .. } => Failure::Input(error.into()),
            other => Failure::Other(other.into()),
        })?;
        placements.push(placement);
    }
    let fonts = card::fonts();
    let total = entries.len();
    let make = |i: usize| Card {
        info: &info,
        state: &entries[i].state,
        placement: &placements[i],
        id: format!("r{}-e{:02}", request.round, i + 1),
        index: (i + 1, total),
        reason: entries[i].reason.clone(),
        previous: (i > 0).then(|| (&placements[i - 1], format!("r{}-e{:02}", request.round, i))),
    };
    if request.plan.is_none() {
        let svg = card::svg(&make(0));
        let ext = request.out.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        match ext.as_str() {
            "svg" => write(&request.out, svg.as_bytes())?,
            "png" => {
                let png = card::render(&svg, request.dpi, &fonts)
                    .map_err(Failure::other)?
                    .encode_png()
                    .or_other(|| "encoding the PNG")?;
                write(&request.out, &png)?
            }
            "pdf" => {
                write(&request.out, &card::pdf(&[card::render(&svg, card::PDF_DPI, &fonts).map_err(Failure::other)?]))?
            }
            _ => return Err(Failure::input(format!("out: {} must end in .svg, .png or .pdf", request.out.display()))),
        }
        eprintln!("wrote {}", request.out.display());
        return Ok(());
    }
    std::fs::create_dir_all(&request.out).or_other(|| format!("cannot create {}", request.out.display()))?;
    let mut pages = Vec::with_capacity(total);
    for i in 0..total {
        let c = make(i);
        let svg = card::svg(&c);
        let stem = request.out.join(format!("card-{}", c.id));
        write(&stem.with_extension("svg"), svg.as_bytes())?;
        let png = card::render(&svg, request.dpi, &fonts).map_err(Failure::other)?;
        write(&stem.with_extension("png"), &png.encode_png().or_other(|| "encoding the PNG")?)?;
        pages.push(card::render(&svg, card::PDF_DPI, &fonts).map_err(Failure::other)?);
        eprint!("\rcard {}/{total}", i + 1);
    }
    let pdf = request.out.join(format!("cards-r{}.pdf", request.round));
    write(&pdf, &card::pdf(&pages))?;
    eprintln!(
        "\rwrote {total} cards (SVG and PNG) and {} to {}",
        pdf.file_name().map(|n| n.to_string_lossy()).unwrap_or_default(),
        request.out.display()
    );
    Ok(())
}
