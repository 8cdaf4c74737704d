//! A campaign's episodes as a **LeRobotDataset v3.0** ([`export`]), the format of LeRobot 0.4
//! (`lerobot-record`, `LeRobotDataset(repo_id, root=DIR)`), and a LeRobot dataset's episodes
//! read back frame by frame ([`read`]) for `mulligan import lerobot`.
//!
//! # Layout
//!
//! | file | what |
//! |---|---|
//! | `meta/info.json` | `codebase_version` `v3.0`, `fps`, totals, path templates, and `features` (every data column's dtype, shape, names) |
//! | `meta/stats.json` | per feature: `min`, `max`, `mean`, `std`, `count`, `q01` … `q99` over every frame |
//! | `meta/tasks.parquet` | the task string as the pandas index (`index_columns: ["task"]`), `task_index` |
//! | `meta/episodes/chunk-000/file-000.parquet` | per episode: `episode_index`, `tasks`, `length`, `data/chunk_index`, `data/file_index`, `dataset_from_index`, `dataset_to_index`, and Mulligan's `mulligan/*` (episode id, round, arm, purpose, pick reason, initial state, success, failed stage, duration, stage events as JSON) |
//! | `data/chunk-CCC/file-FFF.parquet` | per frame, below; whole episodes per file, a new file every [`FRAMES_PER_FILE`] frames |
//!
//! Per frame: `observation.state` and `action` (float32, what LeRobot policies train on; the
//! state's `names` in `info.json` are the observation's, where every exported recording's header
//! gives the same ones),
//! `timestamp` (`frame_index / fps`), `frame_index`, `episode_index`, `index` (the global row),
//! `task_index`, `next.done`, `next.success` (the last frame of a success), `next.reward` (1
//! there, else 0), the human flag as `intervention` and `complementary_info.is_intervention`,
//! and Mulligan's `mulligan.observation` and `mulligan.action` (float64: the recorded values
//! exactly, so export and import round-trip), `mulligan.stage` (the furthest stage held, from the
//! recording's stage events; −1 before the first), `mulligan.round`, `mulligan.purpose` and `mulligan.episode` (the store's id).
//!
//! Camera frames (`/camera/NAME/image_raw`, raw or compressed) become the video features
//! `observation.images.NAME` in `videos/observation.images.NAME/chunk-CCC/file-FFF.mp4`, one file
//! per data file ([`video`]), with each episode's `videos/KEY/{chunk_index, file_index,
//! from_timestamp, to_timestamp}` in `meta/episodes`. Without [`ExportOptions::video`] they are
//! left out ([`Exported::cameras_left_out`] counts the episodes that had them).

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array, RecordBatch, StringArray,
};
use arrow_schema::{DataType, Field, Schema};
use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_store::dataset::{DatasetError, Frame};
use mulligan_store::store::{EpisodeStatus, Store, StoreError};
use parquet::arrow::ArrowWriter;
use parquet::file::properties::WriterProperties;
use serde_json::{Value, json};

mod read;
pub mod video;
pub use read::{EpisodeMeta, LeRobotEpisode, read};
pub use video::{Codec, Video};

/// The format version written.
pub const CODEBASE_VERSION: &str = "v3.0";
/// Frames per data file (whole episodes; a file ends at the first episode boundary past this).
pub const FRAMES_PER_FILE: usize = 100_000;
/// Files per chunk folder (LeRobot's `chunks_size`).
pub const CHUNKS_SIZE: usize = 1000;
/// The action's components, in [`mulligan_core`]'s order (end-effector deltas, then gripper).
pub const ACTION_NAMES: [&str; 7] =
    ["delta_pos.x", "delta_pos.y", "delta_pos.z", "delta_rot.x", "delta_rot.y", "delta_rot.z", "gripper"];

/// Why an export or a read failed.
#[derive(Debug, thiserror::Error)]
pub enum LeRobotError {
    /// The campaign store could not be read.
    #[error("store: {0}")]
    Store(#[from] StoreError),
    /// An episode's recording could not be read.
    #[error("episode data: {0}")]
    Dataset(#[from] DatasetError),
    /// A file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Parquet or arrow refused the data.
    #[error("{path}: {message}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// FFmpeg could not write a video file.
    #[error("{path}: {message}")]
    Video {
        /// The file.
        path: PathBuf,
        /// Why (FFmpeg's message).
        message: String,
    },
    /// A bad argument or dataset, naming the field.
    #[error("{field}: {message}")]
    Invalid {
        /// The option, file or column at fault.
        field: String,
        /// Why.
        message: String,
    },
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> LeRobotError {
    LeRobotError::Invalid { field: field.into(), message: message.into() }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LeRobotError + '_ {
    move |source| LeRobotError::Io { path: path.to_path_buf(), source }
}

fn pq(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> LeRobotError + '_ {
    move |e| LeRobotError::Parquet { path: path.to_path_buf(), message: e.to_string() }
}

/// Which episodes to export.
#[derive(Clone, Debug, Default)]
pub struct Selection {
    /// Only this arm's (by name; the base demonstrations are `base`).
    pub arm: Option<String>,
    /// Only these rounds (inclusive).
    pub rounds: Option<(u32, u32)>,
    /// Only episodes run for this.
    pub purpose: Option<EpisodePurpose>,
    /// Only these episodes (the store's ids, as an external trainer's data manifest lists them);
    /// each must be a finished episode of the campaign.
    pub episodes: Option<Vec<i64>>,
}

/// What to write besides the episodes.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    /// Frames per second (the robot's control rate).
    pub fps: u32,
    /// The task instruction every frame carries (LeRobot's `task`).
    pub task: String,
    /// `robot_type` in `info.json`.
    pub robot_type: String,
    /// The task's stage names, in order (`mulligan.stage` indexes them).
    pub stages: Vec<String>,
    /// Which episodes.
    pub selection: Selection,
    /// How camera frames are written (`None`: left out).
    pub video: Option<Video>,
}

/// What an export wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Exported {
    /// Episodes written.
    pub episodes: usize,
    /// Frames written.
    pub frames: usize,
    /// Finished episodes selected but left out because they have no frames.
    pub frameless: usize,
    /// Data files written.
    pub files: usize,
    /// Episodes whose camera frames were left out ([`ExportOptions::video`] was `None`).
    pub cameras_left_out: usize,
    /// The cameras written as video.
    pub cameras: Vec<String>,
}

/// One exported episode's rows.
struct Episode {
    store_id: i64,
    round: u32,
    arm: String,
    purpose: EpisodePurpose,
    pick_reason: Option<String>,
    initial_state: Vec<f64>,
    success: bool,
    failed_stage: Option<String>,
    duration_s: f64,
    stage_events: Vec<mulligan_store::dataset::StageRecord>,
    frames: Vec<Frame>,
    /// The store's row (the video pass reads its recording again).
    row: mulligan_store::store::Episode,
    /// The cameras its recording has frames of.
    cameras: Vec<String>,
    /// The names of its observation's values, if its recording's header gives them.
    layout: Option<Vec<String>>,
}

/// Writes the selected finished episodes of the campaign in `store` as a LeRobotDataset v3.0 in
/// `out` (which must not exist; it is written beside it and renamed into place, so it is whole
/// or absent). Observations must have one length across the episodes.
pub fn export(store: &Store, options: &ExportOptions, out: &Path) -> Result<Exported, LeRobotError> {
    if out.exists() {
        return Err(invalid("--out", format!("{} exists (an export writes a new folder)", out.display())));
    }
    if !(1..=1000).contains(&options.fps) {
        return Err(invalid("--fps", format!("{} is not a control rate (1 to 1000 frames per second)", options.fps)));
    }
    let rounds: BTreeMap<i64, u32> = store.rounds()?.into_iter().map(|r| (r.id.0, r.index)).collect();
    let arms: BTreeMap<i64, String> = store.arms()?.into_iter().map(|a| (a.id.0, a.name)).collect();
    if let Some(a) = &options.selection.arm
        && !arms.values().any(|n| n == a)
    {
        let names: Vec<&str> = arms.values().map(String::as_str).collect();
        return Err(invalid("--arm", format!("{a:?} is not an arm of this campaign ({})", names.join(", "))));
    }
    let mut reasons: BTreeMap<i64, String> = BTreeMap::new();
    for &round in rounds.keys() {
        for plan in store.plans(mulligan_store::store::RoundId(round))? {
            reasons.extend(plan.picks.into_iter().map(|p| (p.id.0, p.pick.reason)));
        }
    }
    let sel = &options.selection;
    let all = store.episodes()?;
    if let Some(id) =
        sel.episodes.iter().flatten().find(|id| {
            !all.iter().any(|e| e.id.0 == **id && e.status == EpisodeStatus::Finished && e.finished.is_some())
        })
    {
        return Err(invalid("--episodes", format!("{id} is not a finished episode of this campaign")));
    }
    let mut episodes = Vec::new();
    let mut frameless = 0;
    for ep in all {
        let Some(fin) = ep.finished.as_ref().filter(|_| ep.status == EpisodeStatus::Finished) else { continue };
        let round = rounds.get(&ep.round.0).copied().unwrap_or(0);
        let arm = arms.get(&ep.arm.0).cloned().unwrap_or_default();
        if sel.arm.as_ref().is_some_and(|a| *a != arm)
            || sel.rounds.is_some_and(|(lo, hi)| !(lo..=hi).contains(&round))
            || sel.purpose.is_some_and(|p| p != ep.purpose)
            || sel.episodes.as_ref().is_some_and(|ids| !ids.contains(&ep.id.0))
        {
            continue;
        }
        // Read and parsed once: the frames, the recording's own stage records, its cameras and
        // the observation's names.
        let Some(recording) = mulligan_store::dataset::recording(store, &ep)? else { continue };
        let frames = recording.frames(&fin.outcome)?;
        let stage_events = recording.stage_records()?;
        let cameras: Vec<String> = recording.camera_frames(&[])?.into_keys().map(str::to_owned).collect();
        if frames.is_empty() {
            frameless += 1;
            continue;
        }
        let initial_state: Vec<f64> =
            ep.initial_state.as_array().into_iter().flatten().filter_map(Value::as_f64).collect();
        episodes.push(Episode {
            store_id: ep.id.0,
            round,
            arm,
            purpose: ep.purpose,
            pick_reason: ep.pick.and_then(|p| reasons.get(&p.0).cloned()),
            initial_state,
            success: fin.outcome.success,
            failed_stage: fin.outcome.failed_stage.clone(),
            duration_s: fin.outcome.duration_s,
            stage_events,
            frames,
            cameras,
            layout: recording.observation_layout().ok(),
            row: ep,
        });
    }
    if episodes.is_empty() {
        return Err(invalid("--dir", "no finished episode with frames matches the selection"));
    }
    let obs_dim = episodes[0].frames[0].observation.len();
    for e in &episodes {
        for f in &e.frames {
            if f.observation.len() != obs_dim || f.action.len() != ACTION_NAMES.len() {
                return Err(invalid(
                    format!("episode {} step {}", e.store_id, f.step),
                    format!(
                        "{} observation and {} action values (the first frame has {obs_dim} and {})",
                        f.observation.len(),
                        f.action.len(),
                        ACTION_NAMES.len()
                    ),
                ));
            }
        }
    }
    let partial = sibling(out, ".partial");
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(io(&partial))?;
    }
    // Every camera any episode has; with video, every episode must have each.
    let mut names: Vec<String> = episodes.iter().flat_map(|e| e.cameras.iter().cloned()).collect();
    names.sort();
    names.dedup();
    let (mut tracks, cameras_left_out) = match &options.video {
        Some(_) => (names.iter().map(|n| video::CameraTrack::new(n)).collect(), 0),
        None => (Vec::new(), episodes.iter().filter(|e| !e.cameras.is_empty()).count()),
    };
    let written = write_dataset(&partial, store, &episodes, options, obs_dim, &mut tracks);
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&partial);
    }
    let written = written?;
    std::fs::rename(&partial, out).map_err(io(out))?;
    Ok(Exported { frameless, cameras_left_out, ..written })
}

fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(suffix);
    path.with_file_name(name)
}

/// The data files' features: (name, dtype, shape, names).
fn features(obs_dim: usize, names: Value) -> Vec<(&'static str, &'static str, usize, Value)> {
    let actions = json!(ACTION_NAMES);
    vec![
        ("observation.state", "float32", obs_dim, names.clone()),
        ("action", "float32", ACTION_NAMES.len(), actions.clone()),
        ("timestamp", "float32", 1, Value::Null),
        ("frame_index", "int64", 1, Value::Null),
        ("episode_index", "int64", 1, Value::Null),
        ("index", "int64", 1, Value::Null),
        ("task_index", "int64", 1, Value::Null),
        ("next.done", "bool", 1, Value::Null),
        ("next.success", "bool", 1, Value::Null),
        ("next.reward", "float32", 1, Value::Null),
        ("intervention", "bool", 1, Value::Null),
        ("complementary_info.is_intervention", "bool", 1, Value::Null),
        ("mulligan.observation", "float64", obs_dim, names),
        ("mulligan.action", "float64", ACTION_NAMES.len(), actions),
        ("mulligan.stage", "int64", 1, Value::Null),
        ("mulligan.round", "int64", 1, Value::Null),
        ("mulligan.purpose", "string", 1, Value::Null),
        ("mulligan.episode", "int64", 1, Value::Null),
    ]
}

/// One data column, as numbers for the statistics (strings have none).
struct Column {
    name: &'static str,
    width: usize,
    values: Vec<f64>,
    strings: Vec<String>,
}

fn write_dataset(
    root: &Path,
    store: &Store,
    episodes: &[Episode],
    options: &ExportOptions,
    obs_dim: usize,
    tracks: &mut [video::CameraTrack],
) -> Result<Exported, LeRobotError> {
    // The observation's names, where every episode's recording gives the same ones.
    let layout = episodes
        .first()
        .and_then(|e| e.layout.as_ref())
        .filter(|l| l.len() == obs_dim && episodes.iter().all(|e| e.layout.as_ref() == Some(*l)));
    let feats = features(obs_dim, layout.map_or(Value::Null, |l| json!(l)));
    let mut columns: Vec<Column> = feats
        .iter()
        .map(|&(name, _, width, _)| Column { name, width, values: Vec::new(), strings: Vec::new() })
        .collect();
    let col = |name: &str| feats.iter().position(|f| f.0 == name).unwrap_or(usize::MAX);
    let mut index = 0i64;
    let mut rows = Vec::new(); // per episode: (from, to, file)
    let mut files: Vec<(usize, usize)> = Vec::new(); // (first episode, first row)
    let mut file_rows = 0usize;
    for (ei, e) in episodes.iter().enumerate() {
        if files.is_empty() || file_rows >= FRAMES_PER_FILE {
            files.push((ei, index as usize));
            file_rows = 0;
        }
        let from = index;
        let mut held = vec![false; options.stages.len()];
        let mut events = e.stage_events.iter().peekable();
        for (k, f) in e.frames.iter().enumerate() {
            while let Some(ev) = events.next_if(|ev| ev.step <= f.step) {
                if let Some(i) = options.stages.iter().position(|n| *n == ev.stage) {
                    held[i] = ev.event == "complete";
                }
            }
            let human = f.source == FrameSource::Human;
            let last = k + 1 == e.frames.len();
            let stage = held.iter().rposition(|&h| h).map_or(-1.0, |i| i as f64);
            let push = |c: &mut Vec<Column>, name: &str, v: &[f64]| {
                if let Some(c) = c.get_mut(col(name)) {
                    c.values.extend_from_slice(v);
                }
            };
            push(
                &mut columns,
                "observation.state",
                &f.observation.iter().map(|&v| f64::from(v as f32)).collect::<Vec<_>>(),
            );
            push(&mut columns, "action", &f.action.iter().map(|&v| f64::from(v as f32)).collect::<Vec<_>>());
            push(&mut columns, "timestamp", &[f64::from(k as f32 / options.fps as f32)]);
            push(&mut columns, "frame_index", &[k as f64]);
            push(&mut columns, "episode_index", &[ei as f64]);
            push(&mut columns, "index", &[index as f64]);
            push(&mut columns, "task_index", &[0.0]);
            push(&mut columns, "next.done", &[f64::from(u8::from(last))]);
            push(&mut columns, "next.success", &[f64::from(u8::from(last && e.success))]);
            push(&mut columns, "next.reward", &[f.reward]);
            push(&mut columns, "intervention", &[f64::from(u8::from(human))]);
            push(&mut columns, "complementary_info.is_intervention", &[f64::from(u8::from(human))]);
            push(&mut columns, "mulligan.observation", &f.observation);
            push(&mut columns, "mulligan.action", &f.action);
            push(&mut columns, "mulligan.stage", &[stage]);
            push(&mut columns, "mulligan.round", &[f64::from(e.round)]);
            push(&mut columns, "mulligan.episode", &[e.store_id as f64]);
            if let Some(c) = columns.get_mut(col("mulligan.purpose")) {
                c.strings.push(e.purpose.as_str().to_owned());
            }
            index += 1;
            file_rows += 1;
        }
        rows.push((from, index, files.len() - 1));
    }
    let total = index as usize;
    // The data files: whole episodes, rows `first_row .. next file's first_row`.
    for (fi, &(_, first)) in files.iter().enumerate() {
        let end = files.get(fi + 1).map_or(total, |&(_, r)| r);
        let path = root.join(data_path(fi));
        let fields: Vec<Field> = feats.iter().map(|&(name, dtype, width, _)| field(name, dtype, width)).collect();
        let arrays: Vec<ArrayRef> = feats
            .iter()
            .zip(&columns)
            .map(|(&(_, dtype, width, _), c)| array(dtype, width, c, first, end))
            .collect::<Result<_, _>>()
            .map_err(|e| pq(&path)(&e))?;
        write_parquet(&path, Schema::new(fields), arrays)?;
    }
    // The videos: per data file, every camera's frames of its episodes.
    if let Some(v) = options.video.as_ref().filter(|_| !tracks.is_empty()) {
        for fi in 0..files.len() {
            let mut videos = video::FileVideos::new(v, options.fps, root, fi);
            for (e, _) in episodes.iter().zip(&rows).filter(|(_, r)| r.2 == fi) {
                let recording = mulligan_store::dataset::recording(store, &e.row)?
                    .ok_or_else(|| invalid(format!("episode {}", e.store_id), "is no longer finished"))?;
                videos.episode(tracks, e.store_id, &recording, &e.frames)?;
            }
            videos.finish()?;
        }
    }
    // meta/tasks.parquet: the task string as the pandas index.
    let tasks = root.join("meta/tasks.parquet");
    let pandas = json!({
        "index_columns": ["task"], "column_indexes": [],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null},
        ],
    });
    // In the arrow schema's metadata, which pyarrow reads back (a bare key-value entry beside
    // `ARROW:schema` is not), so pandas makes `task` the index.
    let schema = Schema::new_with_metadata(
        vec![Field::new("task_index", DataType::Int64, false), Field::new("task", DataType::Utf8, false)],
        std::collections::HashMap::from([("pandas".to_owned(), pandas.to_string())]),
    );
    write_parquet(
        &tasks,
        schema,
        vec![Arc::new(Int64Array::from(vec![0i64])), Arc::new(StringArray::from(vec![options.task.clone()]))],
    )?;
    // meta/episodes: one row per episode, in episode_index order.
    let episodes_path = root.join("meta/episodes/chunk-000/file-000.parquet");
    let n = episodes.len();
    let ints = |f: &dyn Fn(usize) -> i64| -> ArrayRef { Arc::new(Int64Array::from((0..n).map(f).collect::<Vec<_>>())) };
    let strs = |f: &dyn Fn(&Episode) -> Option<String>| -> ArrayRef {
        Arc::new(StringArray::from(episodes.iter().map(f).collect::<Vec<_>>()))
    };
    let mut tasks_list = ListBuilder::new(StringBuilder::new());
    let mut state_list = arrow_array::builder::ListBuilder::new(arrow_array::builder::Float64Builder::new());
    for e in episodes {
        tasks_list.values().append_value(&options.task);
        tasks_list.append(true);
        state_list.values().append_slice(&e.initial_state);
        state_list.append(true);
    }
    let mut episode_fields = vec![
        Field::new("episode_index", DataType::Int64, false),
        Field::new("tasks", DataType::List(Arc::new(Field::new("item", DataType::Utf8, true))), true),
        Field::new("length", DataType::Int64, false),
        Field::new("data/chunk_index", DataType::Int64, false),
        Field::new("data/file_index", DataType::Int64, false),
        Field::new("dataset_from_index", DataType::Int64, false),
        Field::new("dataset_to_index", DataType::Int64, false),
        Field::new("meta/episodes/chunk_index", DataType::Int64, false),
        Field::new("meta/episodes/file_index", DataType::Int64, false),
        Field::new("mulligan/episode_id", DataType::Int64, false),
        Field::new("mulligan/round", DataType::Int64, false),
        Field::new("mulligan/arm", DataType::Utf8, true),
        Field::new("mulligan/purpose", DataType::Utf8, true),
        Field::new("mulligan/pick_reason", DataType::Utf8, true),
        Field::new(
            "mulligan/initial_state",
            DataType::List(Arc::new(Field::new("item", DataType::Float64, true))),
            true,
        ),
        Field::new("mulligan/success", DataType::Boolean, false),
        Field::new("mulligan/failed_stage", DataType::Utf8, true),
        Field::new("mulligan/duration_s", DataType::Float64, false),
        Field::new("mulligan/stage_events", DataType::Utf8, true),
    ];
    let mut episode_arrays: Vec<ArrayRef> = vec![
        ints(&|i| i as i64),
        Arc::new(tasks_list.finish()),
        ints(&|i| episodes[i].frames.len() as i64),
        ints(&|i| (rows[i].2 / CHUNKS_SIZE) as i64),
        ints(&|i| (rows[i].2 % CHUNKS_SIZE) as i64),
        ints(&|i| rows[i].0),
        ints(&|i| rows[i].1),
        ints(&|_| 0),
        ints(&|_| 0),
        ints(&|i| episodes[i].store_id),
        ints(&|i| i64::from(episodes[i].round)),
        strs(&|e| Some(e.arm.clone())),
        strs(&|e| Some(e.purpose.as_str().to_owned())),
        strs(&|e| e.pick_reason.clone()),
        Arc::new(state_list.finish()),
        Arc::new(BooleanArray::from(episodes.iter().map(|e| e.success).collect::<Vec<_>>())),
        strs(&|e| e.failed_stage.clone()),
        Arc::new(Float64Array::from(episodes.iter().map(|e| e.duration_s).collect::<Vec<_>>())),
        strs(&|e| {
            let events: Value =
                e.stage_events.iter().map(|r| json!({"step": r.step, "stage": r.stage, "event": r.event})).collect();
            Some(events.to_string())
        }),
    ];
    // Each episode's place in its camera videos: the data file's video, from its first row.
    let fps = f64::from(options.fps);
    let starts: Vec<i64> = files.iter().map(|&(_, r)| r as i64).collect();
    for t in tracks.iter() {
        let key = video::feature_key(&t.name);
        for (suffix, dtype) in [
            ("chunk_index", DataType::Int64),
            ("file_index", DataType::Int64),
            ("from_timestamp", DataType::Float64),
            ("to_timestamp", DataType::Float64),
        ] {
            episode_fields.push(Field::new(format!("videos/{key}/{suffix}"), dtype, false));
        }
        episode_arrays.push(ints(&|i| (rows[i].2 / CHUNKS_SIZE) as i64));
        episode_arrays.push(ints(&|i| (rows[i].2 % CHUNKS_SIZE) as i64));
        let at = |row: i64, i: usize| (row - starts[rows[i].2]) as f64 / fps;
        episode_arrays.push(Arc::new(Float64Array::from((0..n).map(|i| at(rows[i].0, i)).collect::<Vec<_>>())));
        episode_arrays.push(Arc::new(Float64Array::from((0..n).map(|i| at(rows[i].1, i)).collect::<Vec<_>>())));
    }
    write_parquet(&episodes_path, Schema::new(episode_fields), episode_arrays)?;
    // meta/info.json and meta/stats.json.
    let mut feature_json = serde_json::Map::new();
    for (name, dtype, width, names) in &feats {
        feature_json.insert((*name).into(), json!({"dtype": dtype, "shape": [width], "names": names}));
    }
    if let Some(v) = &options.video {
        for t in tracks.iter() {
            feature_json.insert(video::feature_key(&t.name), t.feature(v.codec, options.fps));
        }
    }
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": options.robot_type,
        "total_episodes": n,
        "total_frames": total,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": options.fps,
        "splits": {"train": format!("0:{n}")},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": feature_json,
    });
    write_json(&root.join("meta/info.json"), &info)?;
    let mut stats = serde_json::Map::new();
    for c in columns.iter().filter(|c| c.strings.is_empty()) {
        stats.insert(c.name.into(), column_stats(c));
    }
    for t in tracks.iter() {
        stats.insert(video::feature_key(&t.name), t.stats());
    }
    write_json(&root.join("meta/stats.json"), &Value::Object(stats))?;
    Ok(Exported {
        episodes: n,
        frames: total,
        frameless: 0,
        files: files.len(),
        cameras_left_out: 0,
        cameras: tracks.iter().map(|t| t.name.clone()).collect(),
    })
}

/// `data/chunk-CCC/file-FFF.parquet` of the `i`-th data file.
pub fn data_path(i: usize) -> String {
    format!("data/chunk-{:03}/file-{:03}.parquet", i / CHUNKS_SIZE, i % CHUNKS_SIZE)
}

fn item(dtype: &DataType) -> Arc<Field> {
    Arc::new(Field::new("item", dtype.clone(), true))
}

fn arrow_type(dtype: &str) -> DataType {
    match dtype {
        "float32" => DataType::Float32,
        "float64" => DataType::Float64,
        "int64" => DataType::Int64,
        "bool" => DataType::Boolean,
        _ => DataType::Utf8,
    }
}

/// A feature's column: a scalar for shape `[1]`, a fixed-size list otherwise.
fn field(name: &str, dtype: &str, width: usize) -> Field {
    let t = arrow_type(dtype);
    if width == 1 {
        Field::new(name, t, false)
    } else {
        Field::new(name, DataType::FixedSizeList(item(&t), width as i32), false)
    }
}

fn array(dtype: &str, width: usize, c: &Column, first: usize, end: usize) -> Result<ArrayRef, String> {
    let t = arrow_type(dtype);
    let values = c.values.get(first * width..end * width).unwrap_or_default();
    let flat: ArrayRef = match &t {
        DataType::Float32 => Arc::new(Float32Array::from(values.iter().map(|&v| v as f32).collect::<Vec<_>>())),
        DataType::Float64 => Arc::new(Float64Array::from(values.to_vec())),
        DataType::Int64 => Arc::new(Int64Array::from(values.iter().map(|&v| v as i64).collect::<Vec<_>>())),
        DataType::Boolean => Arc::new(BooleanArray::from(values.iter().map(|&v| v != 0.0).collect::<Vec<_>>())),
        _ => Arc::new(StringArray::from(c.strings.get(first..end).unwrap_or_default().to_vec())),
    };
    if width == 1 {
        return Ok(flat);
    }
    FixedSizeListArray::try_new(item(&t), width as i32, flat, None)
        .map(|a| Arc::new(a) as ArrayRef)
        .map_err(|e| format!("{}: {e}", c.name))
}

fn write_parquet(path: &Path, schema: Schema, arrays: Vec<ArrayRef>) -> Result<(), LeRobotError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let schema = Arc::new(schema);
    let batch = RecordBatch::try_new(schema.clone(), arrays).map_err(|e| pq(path)(&e))?;
    let file = File::create(path).map_err(io(path))?;
    let props = WriterProperties::builder().set_compression(parquet::basic::Compression::SNAPPY).build();
    let mut writer = ArrowWriter::try_new(file, schema, Some(props)).map_err(|e| pq(path)(&e))?;
    writer.write(&batch).map_err(|e| pq(path)(&e))?;
    writer.close().map_err(|e| pq(path)(&e))?;
    Ok(())
}

fn write_json(path: &Path, value: &Value) -> Result<(), LeRobotError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let text = serde_json::to_string_pretty(value).map_err(|e| pq(path)(&e))?;
    std::fs::write(path, text).map_err(io(path))
}

/// LeRobot's statistics of a column: per component min, max, mean, std (population), the
/// quantiles 1, 10, 50, 90 and 99 % (linear interpolation, numpy's default), and the count.
fn column_stats(c: &Column) -> Value {
    let n = c.values.len().checked_div(c.width).unwrap_or(0);
    let mut out = serde_json::Map::new();
    let per = |f: &dyn Fn(&mut Vec<f64>) -> f64| -> Value {
        (0..c.width)
            .map(|j| {
                let mut v: Vec<f64> = (0..n).map(|i| c.values[i * c.width + j]).collect();
                f(&mut v)
            })
            .collect()
    };
    out.insert("min".into(), per(&|v| v.iter().copied().fold(f64::INFINITY, f64::min)));
    out.insert("max".into(), per(&|v| v.iter().copied().fold(f64::NEG_INFINITY, f64::max)));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    out.insert("mean".into(), per(&|v| mean(v)));
    out.insert(
        "std".into(),
        per(&|v| {
            let m = mean(v);
            (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len().max(1) as f64).sqrt()
        }),
    );
    for (key, q) in [("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)] {
        out.insert(key.into(), per(&|v| quantile(v, q)));
    }
    out.insert("count".into(), json!([n]));
    Value::Object(out)
}

/// The `q` quantile of `v` with linear interpolation between order statistics (numpy's
/// `method="linear"`); 0 for an empty column.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let pos = q * (v.len() - 1) as f64;
    let (lo, frac) = (pos.floor() as usize, pos - pos.floor());
    let hi = (lo + 1).min(v.len() - 1);
    v[lo] + frac * (v[hi] - v[lo])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-episode dataset of two frames whose data file has `columns`.
    fn dataset(dir: &Path, columns: Vec<(&str, ArrayRef)>, total_frames: usize) {
        let fields: Vec<Field> =
            columns.iter().map(|(n, a)| Field::new(*n, a.data_type().clone(), false)).collect::<Vec<_>>();
        let arrays = columns.into_iter().map(|(_, a)| a).collect();
        write_parquet(&dir.join(data_path(0)), Schema::new(fields), arrays).unwrap();
        let info = json!({"codebase_version": "v3.0", "fps": 20, "total_frames": total_frames});
        write_json(&dir.join("meta/info.json"), &info).unwrap();
    }

    fn vectors(rows: &[[f32; 7]]) -> ArrayRef {
        let flat = Float32Array::from(rows.iter().flatten().copied().collect::<Vec<_>>());
        Arc::new(FixedSizeListArray::try_new(item(&DataType::Float32), 7, Arc::new(flat), None).unwrap())
    }

    #[test]
    fn datasets_missing_a_column_or_of_the_wrong_shape_are_refused_naming_it() {
        let ints = |v: Vec<i64>| -> ArrayRef { Arc::new(Int64Array::from(v)) };
        let good = || {
            vec![
                ("episode_index", ints(vec![0, 0])),
                ("frame_index", ints(vec![0, 1])),
                ("index", ints(vec![0, 1])),
                ("observation.state", vectors(&[[0.0; 7], [1.0; 7]])),
                ("action", vectors(&[[0.0; 7], [0.0; 7]])),
            ]
        };
        let case = |columns: Vec<(&str, ArrayRef)>, total: usize| {
            let tmp = tempfile::tempdir().unwrap();
            dataset(tmp.path(), columns, total);
            read(tmp.path())
        };
        let (fps, eps) = case(good(), 2).unwrap();
        assert_eq!((fps, eps.len(), eps[0].frames.len(), eps[0].frames[1].0), (20, 1, 2, FrameSource::Human));
        let field = |r: Result<(u32, Vec<LeRobotEpisode>), LeRobotError>| match r {
            Err(LeRobotError::Invalid { field, message }) => format!("{field}: {message}"),
            other => panic!("not refused: {other:?}"),
        };
        let mut missing = good();
        missing.remove(0);
        assert!(field(case(missing, 2)).ends_with("episode_index: no such column"));
        let mut float_index = good();
        float_index[1] = ("frame_index", Arc::new(Float64Array::from(vec![0.0, 1.0])));
        assert!(field(case(float_index, 2)).contains("frame_index: Float64 where int64"));
        let mut gap = good();
        gap[1] = ("frame_index", ints(vec![0, 2]));
        assert!(field(case(gap, 2)).contains("episode 0 frame 2 where frame 1 was next"));
        assert!(field(case(good(), 3)).contains("total_frames: 3, the data files hold 2"));
        let mut strings = good();
        strings[3] = ("observation.state", Arc::new(StringArray::from(vec!["a", "b"])));
        assert!(field(case(strings, 2)).contains("observation.state: Utf8 where a list of floats"));
    }

    #[test]
    fn quantiles_are_numpys_linear_ones() {
        // numpy 2.3: np.quantile([3, 1, 4, 1, 5, 9, 2, 6], [0.01, 0.1, 0.5, 0.9, 0.99])
        let want = [1.0, 1.0, 3.5, 6.899999999999999, 8.79];
        for (q, w) in [0.01, 0.1, 0.5, 0.9, 0.99].into_iter().zip(want) {
            let got = quantile(&mut [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0], q);
            assert!((got - w).abs() < 1e-12, "q{q}: {got} vs {w}");
        }
    }
}
