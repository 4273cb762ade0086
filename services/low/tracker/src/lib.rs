//! rt-tracker: runs an ONNX tracking policy described by a TOML spec (`config/policies/*.toml`).
//!
//! * [`spec`] — the spec schema (no per-policy Rust code: a new policy is a new TOML file).
//! * [`model`] — ONNX Runtime (loaded from `ORT_DYLIB_PATH`), tensor contract check, in-place inputs.
//! * [`tracker`] — observation → policy → joint targets, recurrent state, gait phase, motion reference.
//! * [`service`] — the process: iceoryx2 wiring, the tick protocol, heartbeat, report.

#![warn(missing_docs)]

pub mod dart;
pub mod goal_watch;
pub mod math;
pub mod model;
pub mod service;
pub mod spec;
pub mod stats;
pub mod tracker;
pub mod wake;

pub use spec::PolicySpec;
pub use tracker::{Policy, TickInfo, Tracker, TrackerOptions};

/// Errors of the tracker, each naming what it is about.
#[derive(Debug, thiserror::Error)]
pub enum TrackerError {
    /// The spec (or the pipeline) is wrong.
    #[error(transparent)]
    Spec(#[from] rt_common::config::ConfigError),
    /// ONNX Runtime could not be loaded.
    #[error("ONNX Runtime: {0}")]
    Runtime(String),
    /// The model could not be loaded or run.
    #[error("model {model}: {message}")]
    Model {
        /// Model file.
        model: String,
        /// What went wrong.
        message: String,
    },
    /// A tensor of the model differs from the spec.
    #[error("model {model} does not match its spec: tensor '{tensor}': expected {expected}, found {found}")]
    Contract {
        /// Model file.
        model: String,
        /// Tensor name.
        tensor: String,
        /// What the spec says.
        expected: String,
        /// What the model has.
        found: String,
    },
    /// The observation terms do not add up to the observation input.
    #[error("spec {spec}: observation size mismatch: input '{tensor}' takes {expected} values, the terms give {found} ({layout})")]
    ObsSize {
        /// Spec file.
        spec: String,
        /// Observation tensor.
        tensor: String,
        /// Its size.
        expected: usize,
        /// Sum of the terms × history.
        found: usize,
        /// The terms.
        layout: String,
    },
    /// Joint mapping.
    #[error("joint map: {0}")]
    Joint(String),
}
