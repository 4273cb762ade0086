//! rt-onnx: ONNX Runtime for every model of the runtime (the tracker's policies, the skill layer's
//! HIT skills) — the `ort` `load-dynamic` library from `ORT_DYLIB_PATH` loaded once per process
//! ([`init_runtime`]), sessions built with the thread counts a caller asks for ([`build_session`]) and
//! the model's metadata ([`read_metadata`]). Each caller checks its own tensor contract.

#![warn(missing_docs)]

pub use ort;

use ort::environment::Environment;
use ort::session::Session;
use ort::value::Outlet;
use std::collections::HashMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

/// How to get ONNX Runtime, appended to every load error.
pub const SETUP_HINT: &str =
    "run scripts/setup, then `source scripts/env.sh` (it sets ORT_DYLIB_PATH to build/lib/libonnxruntime.so.1.31.1)";

/// The name of the process-wide ONNX Runtime environment (ONNX Runtime's log id).
pub const ENVIRONMENT_NAME: &str = "g1rt";

/// Why ONNX Runtime or a model session is not available, each naming what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum OnnxError {
    /// `ORT_DYLIB_PATH` is not set.
    #[error("ORT_DYLIB_PATH is not set; {SETUP_HINT}")]
    DylibUnset,
    /// `ORT_DYLIB_PATH` names a file that does not exist.
    #[error("ONNX Runtime library {} (ORT_DYLIB_PATH) does not exist; {SETUP_HINT}", path.display())]
    DylibMissing {
        /// The path `ORT_DYLIB_PATH` gave.
        path: PathBuf,
    },
    /// The library exists but did not load.
    #[error("cannot load ONNX Runtime from {}: {message}; {SETUP_HINT}", path.display())]
    DylibLoad {
        /// The library.
        path: PathBuf,
        /// ONNX Runtime's (or the loader's) message.
        message: String,
    },
    /// The environment could not be created.
    #[error("cannot create the ONNX Runtime environment: {0}")]
    Environment(String),
    /// A session step failed (`stage`: session builder, intra threads, inter threads, cannot load).
    #[error("{stage}: {message}")]
    Session {
        /// Which step of building the session.
        stage: &'static str,
        /// ONNX Runtime's message.
        message: String,
    },
}

static ENV: OnceLock<Environment> = OnceLock::new();
static ENV_INIT: Mutex<()> = Mutex::new(());

/// The library `ORT_DYLIB_PATH` (given as `value`) names, checked to exist.
pub fn dylib_path(value: Option<&OsStr>) -> Result<PathBuf, OnnxError> {
    let path = PathBuf::from(value.ok_or(OnnxError::DylibUnset)?);
    if !path.exists() {
        return Err(OnnxError::DylibMissing { path });
    }
    Ok(path)
}

/// Loads ONNX Runtime from `ORT_DYLIB_PATH` once per process and returns its environment.
pub fn init_runtime() -> Result<&'static Environment, OnnxError> {
    if let Some(e) = ENV.get() {
        return Ok(e);
    }
    let _guard = ENV_INIT.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(e) = ENV.get() {
        return Ok(e);
    }
    let path = dylib_path(std::env::var_os("ORT_DYLIB_PATH").as_deref())?;
    let env = ort::init_from(&path)
        .map_err(|e| OnnxError::DylibLoad { path: path.clone(), message: e.to_string() })?
        .with_name(ENVIRONMENT_NAME)
        .build()
        .map_err(|e| OnnxError::Environment(e.to_string()))?;
    Ok(ENV.get_or_init(|| env))
}

/// Session settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SessionConfig {
    /// Intra-op threads (at least 1).
    pub intra_threads: usize,
    /// Inter-op threads (at least 1).
    pub inter_threads: usize,
}

impl Default for SessionConfig {
    /// Single-threaded: the services share a small machine.
    fn default() -> Self {
        Self { intra_threads: 1, inter_threads: 1 }
    }
}

/// Maps an `ort` error of building step `stage` (`ort::Error<R>` carries what failed to build).
fn stage<E: std::fmt::Display>(stage: &'static str) -> impl Fn(E) -> OnnxError {
    move |e| OnnxError::Session { stage, message: e.to_string() }
}

/// A session for the model at `path` (ONNX Runtime's default graph optimisations) in the process's
/// environment ([`init_runtime`]). The caller checks that `path` exists first, with its own hint.
pub fn build_session(path: &Path, cfg: SessionConfig) -> Result<Session, OnnxError> {
    let env = init_runtime()?;
    Session::builder(env)
        .map_err(stage("session builder"))?
        .with_intra_threads(cfg.intra_threads.max(1))
        .map_err(stage("intra threads"))?
        .with_inter_threads(cfg.inter_threads.max(1))
        .map_err(stage("inter threads"))?
        .commit_from_file(path)
        .map_err(stage("cannot load"))
}

/// The model's custom metadata (`metadata_props`); empty when the model has none or it cannot be read.
pub fn read_metadata(session: &Session) -> HashMap<String, String> {
    let mut out = HashMap::new();
    if let Ok(md) = session.metadata() {
        for k in md.custom_keys().unwrap_or_default() {
            if let Some(v) = md.custom(&k) {
                out.insert(k, v);
            }
        }
    }
    out
}

/// Name and shape (−1: dynamic; empty: not a tensor) of each input or output.
pub fn outlet_shapes(outlets: &[Outlet]) -> Vec<(String, Vec<i64>)> {
    outlets.iter().map(|o| (o.name().to_string(), o.dtype().tensor_shape().map(|s| s.to_vec()).unwrap_or_default())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../..")
    }

    #[test]
    fn an_unset_ort_dylib_path_says_how_to_fix_it() {
        let e = dylib_path(None).unwrap_err();
        assert!(matches!(e, OnnxError::DylibUnset));
        let m = e.to_string();
        assert!(m.contains("ORT_DYLIB_PATH is not set") && m.contains("scripts/setup"), "{m}");
    }

    #[test]
    fn a_missing_library_is_named_by_its_path() {
        let e = dylib_path(Some(OsStr::new("/nonexistent/libonnxruntime.so"))).unwrap_err();
        let m = e.to_string();
        assert!(matches!(e, OnnxError::DylibMissing { .. }), "{e:?}");
        assert!(m.contains("/nonexistent/libonnxruntime.so") && m.contains("does not exist") && m.contains("scripts/setup"), "{m}");
    }

    #[test]
    fn an_existing_file_is_accepted_as_the_library_path() {
        let p = root().join("Cargo.toml");
        assert_eq!(dylib_path(Some(p.as_os_str())).unwrap(), p);
    }

    /// Needs ONNX Runtime (`source scripts/env.sh`): fails with the load error otherwise.
    #[test]
    fn the_tiny_skill_loads_and_its_metadata_and_shapes_are_read() {
        let s = build_session(&root().join("config/skills/hit_tiny.onnx"), SessionConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        let md = read_metadata(&s);
        assert_eq!(md.get("g1rt.contract").map(String::as_str), Some("hit/2"), "{md:?}");
        assert_eq!(md.get("g1rt.chunk").map(String::as_str), Some("50"), "{md:?}");
        let ins = outlet_shapes(s.inputs());
        let qpos = ins.iter().find(|(n, _)| n == "qpos").expect("a qpos input");
        assert_eq!(qpos.1, vec![1, 29]);
        let outs = outlet_shapes(s.outputs());
        assert_eq!(outs.iter().find(|(n, _)| n == "actions").map(|o| o.1.clone()), Some(vec![1, 50, 17]));
        assert_eq!(outs.iter().find(|(n, _)| n == "root_command").map(|o| o.1.clone()), Some(vec![1, 50, 3]));
    }

    #[test]
    fn a_model_that_is_not_onnx_is_refused_at_the_load_stage() {
        let e = build_session(&root().join("Cargo.toml"), SessionConfig::default()).unwrap_err();
        assert!(matches!(e, OnnxError::Session { stage: "cannot load", .. }), "{e:?}");
        assert!(e.to_string().starts_with("cannot load: "), "{e}");
    }
}
