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
//! The export is written to a temporary sibling directory and renamed into place, so `dir`
//! either does not exist or holds a complete export. Every frame must have the same observation
//! and action lengths (an error names the first that differs).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde_json::json;

use crate::dataset::{DatasetError, d_all};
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

/// The bytes of a version-1.0 `.npy` file holding `data` (already little-endian) of `descr`
/// and `shape`.
fn npy(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let dims = match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(usize::to_string).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {dims}, }}");
    // magic (6) + version (2) + header length (2) + header, padded to 64 bytes, ending in \n.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

fn le<T: Copy, const K: usize>(v: &[T], f: impl Fn(T) -> [u8; K]) -> Vec<u8> {
    v.iter().flat_map(|&x| f(x)).collect()
}

/// Exports D_all (with the D_h index) of the store's finished episodes to the new directory
/// `dir` (see the module docs for the format).
pub fn export(store: &Store, dir: &Path) -> Result<ExportSummary, ExportError> {
    if dir.exists() {
        return Err(ExportError::Exists(dir.to_path_buf()));
    }
    let (mut episode, mut step, mut source, mut reward) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut done, mut terminated, mut stage, mut in_d_h) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut obs, mut act) = (Vec::new(), Vec::new());
    let mut dims: Option<(usize, usize)> = None;
    let mut stages: Vec<String> = Vec::new();
    let mut stage_ids: BTreeMap<String, i32> = BTreeMap::new();
    let mut rows_of: BTreeMap<EpisodeId, (usize, usize)> = BTreeMap::new();
    for frame in d_all(store)? {
        let f = frame?;
        let (od, ad) = *dims.get_or_insert((f.observation.len(), f.action.len()));
        for (column, expected, found) in [("observation", od, f.observation.len()), ("action", ad, f.action.len())] {
            if found != expected {
                return Err(ExportError::Ragged { episode: f.episode, step: f.step, column, expected, found });
            }
        }
        let row = episode.len();
        rows_of.entry(f.episode).or_insert((row, 0)).1 += 1;
        episode.push(f.episode.0);
        step.push(i64::try_from(f.step).unwrap_or(i64::MAX));
        source.push(u8::from(f.source == mulligan_core::episode::FrameSource::Human));
        reward.push(f.reward);
        done.push(u8::from(f.done));
        terminated.push(u8::from(f.terminated));
        in_d_h.push(u8::from(f.in_d_h));
        stage.push(match f.stage {
            None => -1,
            Some(s) => *stage_ids.entry(s.clone()).or_insert_with(|| {
                stages.push(s);
                (stages.len() - 1) as i32
            }),
        });
        obs.extend_from_slice(&f.observation);
        act.extend_from_slice(&f.action);
    }
    let n = episode.len();
    let (od, ad) = dims.unwrap_or((0, 0));
    let d_h_index: Vec<i64> = in_d_h.iter().enumerate().filter(|(_, b)| **b == 1).map(|(i, _)| i as i64).collect();

    let columns: Vec<(&str, &str, Vec<usize>, Vec<u8>)> = vec![
        ("episode", "<i8", vec![n], le(&episode, i64::to_le_bytes)),
        ("step", "<i8", vec![n], le(&step, i64::to_le_bytes)),
        ("source", "|u1", vec![n], source),
        ("observation", "<f8", vec![n, od], le(&obs, f64::to_le_bytes)),
        ("action", "<f8", vec![n, ad], le(&act, f64::to_le_bytes)),
        ("reward", "<f8", vec![n], le(&reward, f64::to_le_bytes)),
        ("done", "|b1", vec![n], done),
        ("terminated", "|b1", vec![n], terminated),
        ("stage", "<i4", vec![n], le(&stage, i32::to_le_bytes)),
        ("in_d_h", "|b1", vec![n], in_d_h),
        ("d_h_index", "<i8", vec![d_h_index.len()], le(&d_h_index, i64::to_le_bytes)),
    ];
    let mut episodes = Vec::new();
    for ep in store.episodes()? {
        if let (Some((first_row, frames)), Some(fin)) = (rows_of.get(&ep.id), ep.finished.as_ref()) {
            episodes.push(json!({"id": ep.id.0, "purpose": ep.purpose.as_str(), "kind": fin.kind.as_str(),
                                 "success": fin.outcome.success, "first_row": first_row, "frames": frames}));
        }
    }
    let manifest = json!({
        "format": "mulligan-dataset",
        "version": 1,
        "frames": n,
        "d_h_frames": d_h_index.len(),
        "observation_dim": od,
        "action_dim": ad,
        "source_codes": ["policy", "human"],
        "stages": stages,
        "columns": columns.iter().map(|(name, descr, shape, _)| {
            (format!("{name}.npy"), json!({"dtype": descr, "shape": shape}))
        }).collect::<serde_json::Map<_, _>>(),
        "episodes": episodes,
    });

    let name = dir.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "export".into());
    let tmp = dir.with_file_name(format!(".{name}.partial-{}", std::process::id()));
    let io = |path: &Path, op| {
        let path = path.to_path_buf();
        move |source| ExportError::Io { path, op, source }
    };
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(io(&tmp, "create directory"))?;
    let write = |file: &str, bytes: &[u8]| -> Result<(), ExportError> {
        let path = tmp.join(file);
        let mut f = std::fs::File::create(&path).map_err(io(&path, "create"))?;
        f.write_all(bytes).map_err(io(&path, "write"))?;
        f.sync_all().map_err(io(&path, "sync"))
    };
    let result = (|| {
        for (name, descr, shape, data) in &columns {
            write(&format!("{name}.npy"), &npy(descr, shape, data))?;
        }
        let text = serde_json::to_string_pretty(&manifest).unwrap_or_default();
        write("manifest.json", text.as_bytes())?;
        std::fs::rename(&tmp, dir).map_err(io(dir, "rename into place"))
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result?;
    Ok(ExportSummary { frames: n, d_h_frames: d_h_index.len(), episodes: episodes.len() })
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
