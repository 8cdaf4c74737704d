//! Export of a campaign's training sets to a directory that a PyTorch (or any numpy) trainer
//! reads without Rust: one `.npy` file per column plus `manifest.json`.
//!
//! # Format `mulligan-dataset`, version 1
//!
//! Rows are the frames of D_all ([`crate::dataset::d_all`]), ordered by episode id then step.
//!
//! | file               | dtype     | shape                  | content                                      |
//! |--------------------|-----------|------------------------|----------------------------------------------|
//! | `episode.npy`      | `<i8`     | `(N,)`                 | episode id (store row id)                    |
//! | `step.npy`         | `<i8`     | `(N,)`                 | control step                                 |
//! | `source.npy`       | `\|u1`    | `(N,)`                 | 0 = policy, 1 = human (`source_codes`)       |
//! | `observation.npy`  | `<f8`     | `(N, observation_dim)` | observation vector (NaN where non-finite)    |
//! | `action.npy`       | `<f8`     | `(N, action_dim)`      | executed action                              |
//! | `reward.npy`       | `<f8`     | `(N,)`                 | sparse reward: 1 at the last frame of a success |
//! | `done.npy`         | `\|b1`    | `(N,)`                 | last frame of its episode                    |
//! | `terminated.npy`   | `\|b1`    | `(N,)`                 | last frame of a success (true terminal)      |
//! | `stage.npy`        | `<i4`     | `(N,)`                 | current stage, index into `stages`; -1 = none |
//! | `in_d_h.npy`       | `\|b1`    | `(N,)`                 | frame belongs to D_h                         |
//! | `d_h_index.npy`    | `<i8`     | `(M,)`                 | the rows of D_h, ascending                   |
//!
//! `manifest.json`: `format`, `version`, `frames` (N), `d_h_frames` (M), `observation_dim`,
//! `action_dim`, `source_codes` (`["policy", "human"]`), `stages` (names), `columns` (file →
//! `{dtype, shape}`), and `episodes`: per exported episode its `id`, `purpose`, `kind`, `success`,
//! `first_row` and `frames`.
//!
//! The export is streamed (memory bounded by one episode; see [`export`]) and written to a
//! temporary sibling directory and renamed into place, so `dir`
//! either does not exist or holds a complete export. Every frame must have the same observation
//! and action lengths (an error names the first that differs).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde_json::json;

use crate::dataset::{DatasetError, episode_frames};
use crate::store::{EpisodeId, Store, StoreError};

/// Errors of an export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Reading the frames failed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The destination exists already.
    #[error("export directory {0} exists already")]
    Exists(PathBuf),
    /// Writing failed.
    #[error("export {path}: {op}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What the export was doing.
        op: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// The episode files held a different number of frames than the store's rows say (each
    /// file is checked against its row, so this means the store changed under the export).
    #[error("export: the store's rows count {expected} frames, the episode files held {found}")]
    FrameCount {
        /// Frames per the store.
        expected: usize,
        /// Frames read.
        found: usize,
    },
    /// A frame's vector length differs from the first frame's.
    #[error("episode {episode} step {step}: {column} has {found} values, earlier frames have {expected}")]
    Ragged {
        /// The episode.
        episode: EpisodeId,
        /// The step.
        step: u64,
        /// `observation` or `action`.
        column: &'static str,
        /// The first frame's length.
        expected: usize,
        /// This frame's length.
        found: usize,
    },
}

/// What an export wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExportSummary {
    /// Frames of D_all.
    pub frames: usize,
    /// Frames of D_h.
    pub d_h_frames: usize,
    /// Episodes exported.
    pub episodes: usize,
}

/// The header of a version-1.0 `.npy` file of `descr` and `shape`: magic, version, length and
/// the header dict, padded with spaces so the data starts at a multiple of 64 bytes.
fn npy_header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims = match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(usize::to_string).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {dims}, }}");
    // magic (6) + version (2) + header length (2) + header, padded to 64 bytes, ending in \n.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out
}

/// The bytes of a `.npy` file holding `data` (already little-endian).
#[cfg(test)]
fn npy(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let mut out = npy_header(descr, shape);
    out.extend_from_slice(data);
    out
}

/// The per-frame columns, in file order: (name, dtype).
const COLUMNS: [(&str, &str); 10] = [
    ("episode", "<i8"),
    ("step", "<i8"),
    ("source", "|u1"),
    ("observation", "<f8"),
    ("action", "<f8"),
    ("reward", "<f8"),
    ("done", "|b1"),
    ("terminated", "|b1"),
    ("stage", "<i4"),
    ("in_d_h", "|b1"),
];
const C_OBS: usize = 3;
const C_ACT: usize = 4;

fn column_shape(column: usize, n: usize, (od, ad): (usize, usize)) -> Vec<usize> {
    match column {
        C_OBS => vec![n, od],
        C_ACT => vec![n, ad],
        _ => vec![n],
    }
}

type Out = std::io::BufWriter<std::fs::File>;

/// An open output file and its path (for errors).
struct Sink {
    path: PathBuf,
    w: Out,
}

impl Sink {
    fn create(path: PathBuf) -> Result<Self, ExportError> {
        let f = std::fs::File::create(&path).map_err(|source| ExportError::Io {
            path: path.clone(),
            op: "create",
            source,
        })?;
        Ok(Sink { path, w: std::io::BufWriter::with_capacity(1 << 16, f) })
    }

    fn put(&mut self, bytes: &[u8]) -> Result<(), ExportError> {
        self.w.write_all(bytes).map_err(|source| ExportError::Io { path: self.path.clone(), op: "write", source })
    }

    /// Flushes and syncs the file.
    fn close(self) -> Result<(), ExportError> {
        let path = self.path;
        let f = self.w.into_inner().map_err(|e| ExportError::Io {
            path: path.clone(),
            op: "write",
            source: e.into_error(),
        })?;
        f.sync_all().map_err(|source| ExportError::Io { path, op: "sync", source })
    }
}

/// Exports D_all (with the D_h index) of the store's finished episodes to the new directory
/// `dir` (see the module docs for the format).
///
/// Streamed: the row count comes first from the store (the frame counts of the finished
/// episodes; each episode's file is checked against its count as it is read), so every `.npy`
/// header is written with its final shape before the rows, which are written one by one. Memory
/// is bounded by one episode's frames; `d_h_index` is spooled to a file and copied behind its
/// header at the end.
pub fn export(store: &Store, dir: &Path) -> Result<ExportSummary, ExportError> {
    // One snapshot of the episode list, for the count and the rows alike.
    export_episodes(store, &store.episodes()?, dir)
}

/// Exports the frames of `episodes` (finished ones; others contribute no rows) to the new
/// directory `dir`, like [`export`] does for every episode of the store: a campaign exports one
/// arm's training data.
pub fn export_episodes(
    store: &Store,
    episodes: &[crate::store::Episode],
    dir: &Path,
) -> Result<ExportSummary, ExportError> {
    if dir.exists() {
        return Err(ExportError::Exists(dir.to_path_buf()));
    }
    let n: u64 = episodes.iter().filter_map(|e| e.finished.as_ref()).map(|f| f.outcome.frames).sum();
    let n = usize::try_from(n).unwrap_or(usize::MAX);

    let name = dir.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "export".into());
    let tmp = dir.with_file_name(format!(".{name}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|source| ExportError::Io {
        path: tmp.clone(),
        op: "create directory",
        source,
    })?;
    let result = write_export(store, episodes, n, &tmp).and_then(|summary| {
        std::fs::rename(&tmp, dir).map_err(|source| ExportError::Io {
            path: dir.to_path_buf(),
            op: "rename into place",
            source,
        })?;
        Ok(summary)
    });
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result
}

fn write_export(
    store: &Store,
    episodes: &[crate::store::Episode],
    n: usize,
    tmp: &Path,
) -> Result<ExportSummary, ExportError> {
    let mut sinks: Option<Vec<Sink>> = None;
    let open = |dims: (usize, usize)| -> Result<Vec<Sink>, ExportError> {
        let mut v = Vec::with_capacity(COLUMNS.len());
        for (i, (name, descr)) in COLUMNS.iter().enumerate() {
            let mut s = Sink::create(tmp.join(format!("{name}.npy")))?;
            s.put(&npy_header(descr, &column_shape(i, n, dims)))?;
            v.push(s);
        }
        Ok(v)
    };
    let spool_path = tmp.join(".d_h_index.data");
    let mut spool = Sink::create(spool_path.clone())?;
    let mut dims: Option<(usize, usize)> = None;
    let mut stages: Vec<String> = Vec::new();
    let mut stage_ids: BTreeMap<String, i32> = BTreeMap::new();
    let mut rows_of: BTreeMap<EpisodeId, (usize, usize)> = BTreeMap::new();
    let (mut row, mut m) = (0usize, 0usize);
    let mut buf: Vec<u8> = Vec::new();
    for ep in episodes {
        for f in episode_frames(store, ep)? {
            let (od, ad) = *dims.get_or_insert((f.observation.len(), f.action.len()));
            for (column, expected, found) in [("observation", od, f.observation.len()), ("action", ad, f.action.len())]
            {
                if found != expected {
                    return Err(ExportError::Ragged { episode: f.episode, step: f.step, column, expected, found });
                }
            }
            if sinks.is_none() {
                sinks = Some(open((od, ad))?);
            }
            // Opened just above: `get_or_insert_with` never inserts here.
            let s = sinks.get_or_insert_with(Vec::new);
            rows_of.entry(f.episode).or_insert((row, 0)).1 += 1;
            let stage = match f.stage {
                None => -1,
                Some(name) => *stage_ids.entry(name.clone()).or_insert_with(|| {
                    stages.push(name);
                    (stages.len() - 1) as i32
                }),
            };
            s[0].put(&f.episode.0.to_le_bytes())?;
            s[1].put(&i64::try_from(f.step).unwrap_or(i64::MAX).to_le_bytes())?;
            s[2].put(&[u8::from(f.source == mulligan_core::episode::FrameSource::Human)])?;
            buf.clear();
            buf.extend(f.observation.iter().flat_map(|x| x.to_le_bytes()));
            s[C_OBS].put(&buf)?;
            buf.clear();
            buf.extend(f.action.iter().flat_map(|x| x.to_le_bytes()));
            s[C_ACT].put(&buf)?;
            s[5].put(&f.reward.to_le_bytes())?;
            s[6].put(&[u8::from(f.done)])?;
            s[7].put(&[u8::from(f.terminated)])?;
            s[8].put(&stage.to_le_bytes())?;
            s[9].put(&[u8::from(f.in_d_h)])?;
            if f.in_d_h {
                spool.put(&(row as i64).to_le_bytes())?;
                m += 1;
            }
            row += 1;
        }
    }
    if row != n {
        return Err(ExportError::FrameCount { expected: n, found: row });
    }
    let dims = dims.unwrap_or((0, 0));
    let sinks = match sinks {
        Some(s) => s,
        None => open(dims)?,
    };
    for s in sinks {
        s.close()?;
    }
    spool.close()?;
    let mut d_h = Sink::create(tmp.join("d_h_index.npy"))?;
    d_h.put(&npy_header("<i8", &[m]))?;
    let mut from = std::fs::File::open(&spool_path).map_err(|source| ExportError::Io {
        path: spool_path.clone(),
        op: "open",
        source,
    })?;
    std::io::copy(&mut from, &mut d_h.w).map_err(|source| ExportError::Io {
        path: d_h.path.clone(),
        op: "write",
        source,
    })?;
    d_h.close()?;
    std::fs::remove_file(&spool_path).map_err(|source| ExportError::Io {
        path: spool_path.clone(),
        op: "remove",
        source,
    })?;

    let mut manifest_episodes = Vec::new();
    for ep in episodes {
        if let (Some((first_row, frames)), Some(fin)) = (rows_of.get(&ep.id), ep.finished.as_ref()) {
            manifest_episodes.push(json!({"id": ep.id.0, "purpose": ep.purpose.as_str(), "kind": fin.kind.as_str(),
                                 "success": fin.outcome.success, "first_row": first_row, "frames": frames}));
        }
    }
    let mut columns: serde_json::Map<String, serde_json::Value> = COLUMNS
        .iter()
        .enumerate()
        .map(|(i, (name, descr))| (format!("{name}.npy"), json!({"dtype": descr, "shape": column_shape(i, n, dims)})))
        .collect();
    columns.insert("d_h_index.npy".into(), json!({"dtype": "<i8", "shape": [m]}));
    let manifest = json!({
        "format": "mulligan-dataset",
        "version": 1,
        "frames": n,
        "d_h_frames": m,
        "observation_dim": dims.0,
        "action_dim": dims.1,
        "source_codes": ["policy", "human"],
        "stages": stages,
        "columns": columns,
        "episodes": manifest_episodes,
    });
    let mut out = Sink::create(tmp.join("manifest.json"))?;
    out.put(serde_json::to_string_pretty(&manifest).unwrap_or_default().as_bytes())?;
    out.close()?;
    Ok(ExportSummary { frames: n, d_h_frames: m, episodes: manifest_episodes.len() })
}

#[cfg(test)]
mod tests {
    use super::npy;

    #[test]
    fn npy_header_is_aligned() {
        for shape in [&[0usize][..], &[3], &[12345, 7], &[1, 2, 3]] {
            let b = npy("<f8", shape, &[]);
            assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
            let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
            assert_eq!((10 + hl) % 64, 0);
            assert_eq!(b.len(), 10 + hl);
            assert_eq!(b[b.len() - 1], b'\n');
        }
        let b = npy("|u1", &[2], &[7, 9]);
        assert!(std::str::from_utf8(&b[10..b.len() - 2]).unwrap().contains("'shape': (2,)"));
        assert_eq!(&b[b.len() - 2..], &[7, 9]);
    }
}
