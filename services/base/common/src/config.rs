//! What every config file shares: the error type naming file and key, TOML parsing that reports the
//! dotted key of a schema error, the clocking [`Mode`], and the robot file (`config/robots/NAME.toml`).
//! The pipeline file's sections are each layer's own (crates `rt-io-config`, `rt-low-config`,
//! `rt-mid-config`, `rt-top-config`), assembled by `rt-pipeline`.
//!
//! Every table rejects unknown keys; errors name the file, the dotted key and what was expected.
//! Relative paths are relative to the repository root (the working directory of `scripts/start`).

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A config error naming the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// TOML syntax error.
    #[error("{path}: TOML syntax error: {message}")]
    Syntax {
        /// File.
        path: PathBuf,
        /// Parser message (with line and column).
        message: String,
    },
    /// Unknown key or wrong type.
    #[error("{path}: key `{key}`: {message}")]
    Schema {
        /// File.
        path: PathBuf,
        /// Dotted key path.
        key: String,
        /// What was wrong and what was expected.
        message: String,
    },
    /// A value that parses but makes no sense.
    #[error("{path}: key `{key}`: {message}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// Dotted key path.
        key: String,
        /// Why.
        message: String,
    },
}

/// Parses TOML text into `T`, reporting the dotted key of a schema error.
pub fn parse_toml<T: serde::de::DeserializeOwned>(path: &Path, text: &str) -> Result<T, ConfigError> {
    let value: toml::Value = toml::from_str(text).map_err(|e| ConfigError::Syntax { path: path.into(), message: e.to_string() })?;
    from_value(path, value)
}

/// Converts a parsed TOML value into `T`, reporting the dotted key of a schema error.
pub fn from_value<T: serde::de::DeserializeOwned>(path: &Path, value: toml::Value) -> Result<T, ConfigError> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let key = e.path().to_string();
        ConfigError::Schema { path: path.into(), key: if key == "." { "<root>".into() } else { key }, message: e.into_inner().to_string() }
    })
}

/// Reads and parses a TOML file into `T`.
pub fn load_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.into(), source })?;
    parse_toml(path, &text)
}

/// Serde default `1` (decimations, every-N counters): `#[serde(default = "one")]` after
/// `use rt_common::config::one`.
pub fn one() -> u32 {
    1
}

/// Serde default `true`.
pub fn yes() -> bool {
    true
}

/// How the processes are clocked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The sim advances only when every consumer has answered for the current tick. Deterministic.
    Lockstep,
    /// Paced by the wall clock with absolute deadlines; nobody waits for a slow consumer.
    Realtime,
}

impl Mode {
    /// "lockstep" | "realtime".
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

/// A robot file: which MJCF, which joints in which order, where the IMU is.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Robot name.
    pub name: String,
    /// MJCF (with a floor) to load.
    pub mjcf: PathBuf,
    /// Expected actuated joints (MJCF joint names) in robot order; the sim refuses a model whose
    /// actuators drive other joints or another order.
    pub joints: Vec<String>,
    /// Floating-base body.
    #[serde(default = "default_base")]
    pub base_body: String,
    /// Torso body (secondary IMU).
    #[serde(default)]
    pub torso_body: Option<String>,
    /// Pelvis IMU sensors (framequat, gyro, accelerometer names); absent → from the free joint.
    #[serde(default)]
    pub imu_quat_sensor: Option<String>,
    /// Gyro sensor.
    #[serde(default)]
    pub imu_gyro_sensor: Option<String>,
    /// Accelerometer sensor.
    #[serde(default)]
    pub imu_accel_sensor: Option<String>,
    /// Per-joint torque limits that lower the MJCF's, N·m (a value above the MJCF's is an error).
    #[serde(default)]
    pub torque_limits_nm: std::collections::BTreeMap<String, f64>,
    /// The robot's default joint pose in robot order, rad (one value per `joints` entry): where the
    /// sim starts unless a pipeline's `sim.init_q_rad` overrides it; absent → the MJCF's qpos0/keyframe.
    #[serde(default)]
    pub default_q_rad: Option<Vec<f64>>,
}

fn default_base() -> String {
    "pelvis".into()
}
