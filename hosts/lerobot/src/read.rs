//! Reads a LeRobotDataset v3.0 back, episode by episode: Mulligan's own exports (exact, from the
//! float64 `mulligan.*` columns) and datasets recorded by LeRobot (`observation.state`,
//! `action`, and `intervention` or `complementary_info.is_intervention` where present; frames
//! without a flag are the human's, as in `lerobot-record`'s teleoperated demonstrations). Every
//! column is checked: a missing one, a wrong type or length, or an episode out of order is an
//! error naming it.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::Path;

use arrow_array::{
    Array, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array, ListArray, RecordBatch,
    StringArray,
};
use arrow_schema::DataType;
use mulligan_core::episode::FrameSource;
use mulligan_store::dataset::StageRecord;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;

use super::{LeRobotError, invalid, io, pq};

/// One episode of a dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct LeRobotEpisode {
    /// Its `episode_index`.
    pub index: i64,
    /// Per frame: who acted, the observation and the action (as recorded: float64 where the
    /// dataset has Mulligan's columns, else LeRobot's float32 widened).
    pub frames: Vec<(FrameSource, Vec<f64>, Vec<f64>)>,
    /// `next.success` on the last frame, where the dataset has it.
    pub success: Option<bool>,
    /// The current stage per frame (`mulligan.stage`, −1 none), where the dataset has it.
    pub stages: Option<Vec<i64>>,
    /// What Mulligan's export says of the episode (`meta/episodes`' `mulligan/*` columns), if
    /// the dataset is one.
    pub mulligan: Option<EpisodeMeta>,
}

/// Mulligan's per-episode columns of an export.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeMeta {
    /// The initial state.
    pub initial_state: Vec<f64>,
    /// Whether it was a success.
    pub success: bool,
    /// Its length (s).
    pub duration_s: f64,
    /// Its stage records, in order.
    pub stage_events: Vec<StageRecord>,
}

/// The episodes of the dataset in `root`, in `episode_index` order, with its `fps`.
pub fn read(root: &Path) -> Result<(u32, Vec<LeRobotEpisode>), LeRobotError> {
    let info_path = root.join("meta/info.json");
    let info: Value = serde_json::from_slice(&std::fs::read(&info_path).map_err(io(&info_path))?)
        .map_err(|e| invalid("meta/info.json", e.to_string()))?;
    let version = info["codebase_version"].as_str().unwrap_or("");
    if !version.starts_with("v3.") {
        return Err(invalid("meta/info.json: codebase_version", format!("{version:?}; this reads LeRobotDataset v3")));
    }
    let fps = info["fps"]
        .as_u64()
        .filter(|&f| (1..=1000).contains(&f))
        .ok_or_else(|| invalid("meta/info.json: fps", format!("{} is not a frame rate", info["fps"])))?
        as u32;
    let total = info["total_frames"].as_u64().ok_or_else(|| invalid("meta/info.json: total_frames", "missing"))?;
    let mut by_episode: BTreeMap<i64, LeRobotEpisode> = BTreeMap::new();
    let mut rows = 0u64;
    each_batch(&root.join("data"), &mut |batch, path| {
        read_batch(batch, path, rows, &mut by_episode)?;
        rows += batch.num_rows() as u64;
        Ok(())
    })?;
    if rows != total {
        return Err(invalid("meta/info.json: total_frames", format!("{total}, the data files hold {rows} frames")));
    }
    let meta_dir = root.join("meta/episodes");
    if meta_dir.is_dir() {
        each_batch(&meta_dir, &mut |batch, path| read_meta(batch, path, &mut by_episode))?;
    }
    Ok((fps, by_episode.into_values().collect()))
}

/// Calls `f` with every record batch of the `*/*.parquet` files under `dir`, in path order.
fn each_batch(
    dir: &Path,
    f: &mut dyn FnMut(&RecordBatch, &Path) -> Result<(), LeRobotError>,
) -> Result<(), LeRobotError> {
    let mut files = glob_parquet(dir)?;
    files.sort();
    for path in &files {
        let file = File::open(path).map_err(io(path))?;
        let reader = ParquetRecordBatchReaderBuilder::try_new(file)
            .map_err(|e| pq(path)(&e))?
            .build()
            .map_err(|e| pq(path)(&e))?;
        for batch in reader {
            f(&batch.map_err(|e| pq(path)(&e))?, path)?;
        }
    }
    Ok(())
}

fn glob_parquet(dir: &Path) -> Result<Vec<std::path::PathBuf>, LeRobotError> {
    let mut out = Vec::new();
    for chunk in std::fs::read_dir(dir).map_err(io(dir))? {
        let chunk = chunk.map_err(io(dir))?.path();
        if chunk.is_dir() {
            for f in std::fs::read_dir(&chunk).map_err(io(&chunk))? {
                let f = f.map_err(io(&chunk))?.path();
                if f.extension().is_some_and(|e| e == "parquet") {
                    out.push(f);
                }
            }
        }
    }
    Ok(out)
}

fn column<'b>(batch: &'b RecordBatch, name: &str) -> Option<&'b dyn Array> {
    batch.column_by_name(name).map(|c| c.as_ref())
}

fn need<'b>(batch: &'b RecordBatch, name: &str, path: &Path) -> Result<&'b dyn Array, LeRobotError> {
    column(batch, name).ok_or_else(|| invalid(format!("{}: {name}", path.display()), "no such column"))
}

fn ints(a: &dyn Array, field: &str) -> Result<Vec<i64>, LeRobotError> {
    a.as_any()
        .downcast_ref::<Int64Array>()
        .map(|x| x.values().to_vec())
        .ok_or_else(|| invalid(field, format!("{} where int64 was expected", a.data_type())))
}

fn bools(a: &dyn Array, field: &str) -> Result<Vec<bool>, LeRobotError> {
    let b = a
        .as_any()
        .downcast_ref::<BooleanArray>()
        .ok_or_else(|| invalid(field, format!("{} where bool was expected", a.data_type())))?;
    Ok((0..b.len()).map(|i| b.value(i)).collect())
}

/// Rows of a list column (fixed-size or not) of float32 or float64 values, widened to f64.
fn vectors(a: &dyn Array, field: &str) -> Result<Vec<Vec<f64>>, LeRobotError> {
    let bad = || invalid(field, format!("{} where a list of floats was expected", a.data_type()));
    let (values, offsets): (&dyn Array, Vec<(usize, usize)>) =
        if let Some(l) = a.as_any().downcast_ref::<FixedSizeListArray>() {
            let w = l.value_length() as usize;
            (l.values().as_ref(), (0..l.len()).map(|i| (i * w, w)).collect())
        } else if let Some(l) = a.as_any().downcast_ref::<ListArray>() {
            let o = l.value_offsets();
            (l.values().as_ref(), (0..l.len()).map(|i| (o[i] as usize, (o[i + 1] - o[i]) as usize)).collect())
        } else {
            return Err(bad());
        };
    let flat: Vec<f64> = match values.data_type() {
        DataType::Float32 => values
            .as_any()
            .downcast_ref::<Float32Array>()
            .ok_or_else(bad)?
            .values()
            .iter()
            .map(|&v| f64::from(v))
            .collect(),
        DataType::Float64 => values.as_any().downcast_ref::<Float64Array>().ok_or_else(bad)?.values().to_vec(),
        _ => return Err(bad()),
    };
    offsets.into_iter().map(|(s, n)| flat.get(s..s + n).map(<[f64]>::to_vec).ok_or_else(bad)).collect()
}

fn read_batch(
    batch: &RecordBatch,
    path: &Path,
    first_row: u64,
    episodes: &mut BTreeMap<i64, LeRobotEpisode>,
) -> Result<(), LeRobotError> {
    let name = |c: &str| format!("{}: {c}", path.display());
    let ep = ints(need(batch, "episode_index", path)?, &name("episode_index"))?;
    let frame = ints(need(batch, "frame_index", path)?, &name("frame_index"))?;
    let index = ints(need(batch, "index", path)?, &name("index"))?;
    let (obs_col, act_col) = match (column(batch, "mulligan.observation"), column(batch, "mulligan.action")) {
        (Some(o), Some(a)) => (("mulligan.observation", o), ("mulligan.action", a)),
        _ => (("observation.state", need(batch, "observation.state", path)?), ("action", need(batch, "action", path)?)),
    };
    let obs = vectors(obs_col.1, &name(obs_col.0))?;
    let act = vectors(act_col.1, &name(act_col.0))?;
    let human = match column(batch, "intervention").or(column(batch, "complementary_info.is_intervention")) {
        Some(c) => Some(bools(c, &name("intervention"))?),
        None => None,
    };
    let success = column(batch, "next.success").map(|c| bools(c, &name("next.success"))).transpose()?;
    let stage = column(batch, "mulligan.stage").map(|c| ints(c, &name("mulligan.stage"))).transpose()?;
    for i in 0..batch.num_rows() {
        if index[i] != (first_row + i as u64) as i64 {
            return Err(invalid(name("index"), format!("row {} has index {}", first_row + i as u64, index[i])));
        }
        let e = episodes.entry(ep[i]).or_insert_with(|| LeRobotEpisode {
            index: ep[i],
            frames: Vec::new(),
            success: None,
            stages: stage.as_ref().map(|_| Vec::new()),
            mulligan: None,
        });
        if frame[i] != e.frames.len() as i64 {
            return Err(invalid(
                name("frame_index"),
                format!("episode {} frame {} where frame {} was next", ep[i], frame[i], e.frames.len()),
            ));
        }
        let source = match &human {
            Some(h) if !h[i] => FrameSource::Policy,
            _ => FrameSource::Human,
        };
        e.frames.push((source, obs[i].clone(), act[i].clone()));
        if let Some(s) = &success {
            e.success = Some(s[i]);
        }
        if let (Some(st), Some(v)) = (&mut e.stages, &stage) {
            st.push(v[i]);
        }
    }
    Ok(())
}

/// Mulligan's columns of an episodes file, where they are there.
fn read_meta(
    batch: &RecordBatch,
    path: &Path,
    episodes: &mut BTreeMap<i64, LeRobotEpisode>,
) -> Result<(), LeRobotError> {
    let name = |c: &str| format!("{}: {c}", path.display());
    let (Some(state), Some(success), Some(duration), Some(events)) = (
        column(batch, "mulligan/initial_state"),
        column(batch, "mulligan/success"),
        column(batch, "mulligan/duration_s"),
        column(batch, "mulligan/stage_events"),
    ) else {
        return Ok(());
    };
    let index = ints(need(batch, "episode_index", path)?, &name("episode_index"))?;
    let state = vectors(state, &name("mulligan/initial_state"))?;
    let success = bools(success, &name("mulligan/success"))?;
    let duration = duration
        .as_any()
        .downcast_ref::<Float64Array>()
        .ok_or_else(|| invalid(name("mulligan/duration_s"), "not float64"))?;
    let events = events
        .as_any()
        .downcast_ref::<StringArray>()
        .ok_or_else(|| invalid(name("mulligan/stage_events"), "not a string"))?;
    for i in 0..batch.num_rows() {
        let e = episodes.get_mut(&index[i]).ok_or_else(|| {
            invalid(name("episode_index"), format!("episode {} has no frames in the data files", index[i]))
        })?;
        let parsed: Value = serde_json::from_str(events.value(i))
            .map_err(|err| invalid(name("mulligan/stage_events"), format!("episode {}: {err}", index[i])))?;
        let stage_events = parsed
            .as_array()
            .into_iter()
            .flatten()
            .map(|r| match (r["step"].as_u64(), r["stage"].as_str(), r["event"].as_str()) {
                (Some(step), Some(stage), Some(event)) => {
                    Ok(StageRecord { step, stage: stage.to_owned(), event: event.to_owned() })
                }
                _ => Err(invalid(name("mulligan/stage_events"), format!("episode {}: {r}", index[i]))),
            })
            .collect::<Result<_, _>>()?;
        e.mulligan = Some(EpisodeMeta {
            initial_state: state[i].clone(),
            success: success[i],
            duration_s: duration.value(i),
            stage_events,
        });
    }
    Ok(())
}
