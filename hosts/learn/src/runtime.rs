//! ONNX Runtime, loaded at run time (`ort` with `load-dynamic`) from the shared library inside the
//! PyPI `onnxruntime` wheel that `cargo xtask setup` installs into `.venv`
//! (`onnxruntime/capi/libonnxruntime.so.<version>`).
//!
//! Where the library is: [`find_library`] — `$MULLIGAN_ORT_DYLIB` (set by `cargo xtask test`),
//! else the repository's `.venv`. [`Runtime::load`] loads it once per process with
//! `ort::init_from`; a missing file, a library that is not ONNX Runtime or one older than the API
//! `ort` needs is a [`RuntimeError`], never a panic. Sessions use `GraphOptimizationLevel::All`
//! and, by default, one intra-op thread.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::{TensorElementType, ValueType};

use crate::contract::{ElemType, Signature, TensorSig};

/// The environment variable naming the ONNX Runtime library.
pub const DYLIB_ENV: &str = "MULLIGAN_ORT_DYLIB";

/// Errors finding or loading ONNX Runtime, or creating a session.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// No library was found.
    #[error(
        "ONNX Runtime library not found: set {DYLIB_ENV} to onnxruntime/capi/libonnxruntime.so.* of the PyPI `onnxruntime` wheel, or run `cargo xtask setup` to install it into .venv (looked in: {looked})"
    )]
    NotFound {
        /// Where it looked.
        looked: String,
    },
    /// The library could not be loaded or is not a usable ONNX Runtime.
    #[error("ONNX Runtime library {path}: {reason}")]
    Load {
        /// The library.
        path: PathBuf,
        /// Why (from the loader or from `ort`).
        reason: String,
    },
    /// ONNX Runtime was loaded from another file earlier in this process.
    #[error("ONNX Runtime is already loaded from {loaded} in this process; cannot load {requested}")]
    AlreadyLoaded {
        /// The loaded library.
        loaded: PathBuf,
        /// The one asked for now.
        requested: PathBuf,
    },
    /// ONNX Runtime refused the model or failed to run it.
    #[error("ONNX Runtime: {what}: {message}")]
    Ort {
        /// What was being done (e.g. `loading actor.onnx`).
        what: String,
        /// ONNX Runtime's message.
        message: String,
    },
}

/// Session options.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SessionOptions {
    /// Intra-op threads (default 1: one core per policy).
    pub intra_threads: usize,
}

impl Default for SessionOptions {
    fn default() -> Self {
        Self { intra_threads: 1 }
    }
}

/// A loaded ONNX Runtime (one per process).
#[derive(Clone, Debug)]
pub struct Runtime {
    env: ort::environment::Environment,
    path: PathBuf,
}

static RUNTIME: OnceLock<Runtime> = OnceLock::new();
static LOADING: Mutex<()> = Mutex::new(());

fn venv_candidates(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for lib in ["lib", "lib64"] {
        let Ok(entries) = std::fs::read_dir(root.join(".venv").join(lib)) else { continue };
        for e in entries.flatten() {
            let capi = e.path().join("site-packages").join("onnxruntime").join("capi");
            let Ok(files) = std::fs::read_dir(&capi) else { continue };
            let mut libs: Vec<PathBuf> = files
                .flatten()
                .map(|f| f.path())
                .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("libonnxruntime.so")))
                .collect();
            libs.sort();
            // Prefer the versioned file (`libonnxruntime.so.1.31.1`), the one the wheel ships.
            out.extend(libs.into_iter().rev());
        }
    }
    out
}

/// The ONNX Runtime library to load: `$MULLIGAN_ORT_DYLIB` if set (it must exist), else the
/// first `libonnxruntime.so*` of the onnxruntime wheel in the repository's `.venv`.
pub fn find_library() -> Result<PathBuf, RuntimeError> {
    if let Some(p) = std::env::var_os(DYLIB_ENV) {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(RuntimeError::NotFound { looked: format!("{DYLIB_ENV}={} (no such file)", p.display()) })
        };
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    venv_candidates(&root).into_iter().next().ok_or_else(|| RuntimeError::NotFound {
        looked: format!("{DYLIB_ENV} (unset), {}/.venv/lib*/python*/site-packages/onnxruntime/capi", root.display()),
    })
}

impl Runtime {
    /// Loads ONNX Runtime from [`find_library`].
    pub fn from_env() -> Result<Self, RuntimeError> {
        Self::load(&find_library()?)
    }

    /// Loads ONNX Runtime from `path` (once per process; later calls with the same path return
    /// the same runtime, with another path [`RuntimeError::AlreadyLoaded`]).
    pub fn load(path: &Path) -> Result<Self, RuntimeError> {
        let _guard = LOADING.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let canonical =
            path.canonicalize().map_err(|e| RuntimeError::Load { path: path.to_path_buf(), reason: e.to_string() })?;
        if let Some(rt) = RUNTIME.get() {
            return if rt.path == canonical {
                Ok(rt.clone())
            } else {
                Err(RuntimeError::AlreadyLoaded { loaded: rt.path.clone(), requested: canonical })
            };
        }
        let load = |reason: String| RuntimeError::Load { path: canonical.clone(), reason };
        let builder = ort::init_from(&canonical).map_err(|e| load(e.to_string()))?;
        let env = builder.build().map_err(|e| load(e.to_string()))?;
        let rt = Runtime { env, path: canonical };
        Ok(RUNTIME.get_or_init(|| rt).clone())
    }

    /// The loaded library.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A session for the ONNX model bytes `model` (`what` names it in errors).
    pub fn session(&self, model: &[u8], options: &SessionOptions, what: &str) -> Result<Session, RuntimeError> {
        let e = |m: String| RuntimeError::Ort { what: format!("loading {what}"), message: m };
        if options.intra_threads == 0 {
            return Err(e("intra_threads must be at least 1".into()));
        }
        Session::builder(&self.env)
            .map_err(|x| e(x.to_string()))?
            .with_optimization_level(GraphOptimizationLevel::All)
            .map_err(|x| e(x.to_string()))?
            .with_intra_threads(options.intra_threads)
            .map_err(|x| e(x.to_string()))?
            .commit_from_memory(model)
            .map_err(|x| e(x.to_string()))
    }
}

fn elem(ty: &ValueType) -> (ElemType, Option<Vec<Option<i64>>>) {
    match ty {
        ValueType::Tensor { ty, shape, .. } => {
            let e = match ty {
                TensorElementType::Float32 => ElemType::F32,
                TensorElementType::Int64 => ElemType::I64,
                TensorElementType::Uint8 => ElemType::U8,
                other => ElemType::Other(format!("{other:?}")),
            };
            let dims = shape.iter().map(|&d| (d >= 0).then_some(d)).collect();
            (e, Some(dims))
        }
        other => (ElemType::Other(format!("{other:?}")), None),
    }
}

/// The contract-relevant signature of a loaded session.
pub fn session_signature(session: &Session) -> Result<Signature, RuntimeError> {
    let tensors = |list: &[ort::value::Outlet]| {
        list.iter()
            .map(|o| {
                let (elem, dims) = elem(o.dtype());
                TensorSig { name: o.name().to_string(), elem, dims }
            })
            .collect()
    };
    let e = |x: ort::Error| RuntimeError::Ort { what: "reading model metadata".into(), message: x.to_string() };
    let meta = session.metadata().map_err(e)?;
    let mut metadata = std::collections::BTreeMap::new();
    for key in meta.custom_keys().map_err(e)? {
        if let Some(v) = meta.custom(&key) {
            metadata.insert(key, v);
        }
    }
    Ok(Signature { inputs: tensors(session.inputs()), outputs: tensors(session.outputs()), metadata })
}
