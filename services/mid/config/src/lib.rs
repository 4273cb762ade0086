//! The mid layer's sections of the pipeline file: `[hit]` (the skill layer: which skills, how chunks are
//! executed, its real-time settings) and `[skills]` (scripted experts or the learned HIT models). The
//! pipeline (crate `rt-pipeline`) embeds these structs as they are; each rejects unknown keys.

#![warn(missing_docs)]

use rt_common::config::{one, yes};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// How consecutive action chunks are executed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChunkMode {
    /// Play each chunk to its end, then the next (the seed paper).
    OpenLoop,
    /// ACT temporal ensemble: per output step, the weighted mean of every prediction made for it.
    TemporalEnsemble,
    /// Crossfade from the old chunk to a new one over `blend_steps`.
    Blend,
}

/// One skill: a name and either an ONNX model whose metadata carries its contract (`backend =
/// "onnx"`, the default) or a scripted expert (`backend = "scripted"`, `script = "pick"`, its
/// parameters in `params`; see services/mid/hit/README.md).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkillConfig {
    /// Skill name (the planner's `skill_name`).
    pub name: String,
    /// ONNX model (contract in its metadata; see services/mid/hit/README.md); `onnx` backend only.
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// Where the chunks come from.
    #[serde(default)]
    pub backend: SkillBackend,
    /// `scripted` backend: which script (`push`, `pick`, `place`).
    #[serde(default)]
    pub script: Option<String>,
    /// `scripted` backend: the script's parameters (name → number; the script refuses names it
    /// does not know, listing those it does).
    #[serde(default)]
    pub params: std::collections::BTreeMap<String, f64>,
    /// Any backend: arm kp while the skill is active, N·m/rad — 7 values (shoulder pitch,
    /// roll, yaw, elbow, wrist roll, pitch, yaw; both arms) or 14 (left then right); none: the
    /// locomotion policy's.
    #[serde(default)]
    pub arm_kp_nm_rad: Option<Vec<f64>>,
    /// Any backend: arm kd while the skill is active, N·m·s/rad (as `arm_kp_nm_rad`).
    #[serde(default)]
    pub arm_kd_nm_s_rad: Option<Vec<f64>>,
}

/// Skill backend.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SkillBackend {
    /// An ONNX HIT model.
    #[default]
    Onnx,
    /// A scripted expert on the sim's privileged object poses (services/mid/hit/src/scripted.rs).
    Scripted,
}

/// `[hit]`: the skill layer.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HitConfig {
    /// Skills loaded at start.
    pub skills: Vec<SkillConfig>,
    /// Skill active at start (none: q_ref holds the start pose until the supervisor picks one).
    #[serde(default)]
    pub active: Option<String>,
    /// Chunk execution.
    #[serde(default = "default_chunk_mode")]
    pub mode: ChunkMode,
    /// `temporal_ensemble`: weights exp(−k·i), i = 0 the oldest prediction.
    #[serde(default = "default_ensemble_k")]
    pub ensemble_k: f64,
    /// `blend`: output steps over which a new chunk fades in.
    #[serde(default = "default_blend_steps")]
    pub blend_steps: u32,
    /// Skill switch: output steps over which q_ref moves from where it is to the new skill's.
    #[serde(default = "default_switch_steps")]
    pub switch_blend_steps: u32,
    /// ONNX Runtime intra-op threads of the inference thread.
    #[serde(default = "one")]
    pub intra_threads: u32,
    /// Realtime: pin the 25 Hz output loop to this CPU.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Realtime: SCHED_FIFO for the 25 Hz output loop (the inference thread stays normal priority).
    #[serde(default = "yes")]
    pub sched_fifo: bool,
    /// Realtime: its priority.
    #[serde(default = "default_hit_prio")]
    pub priority: i32,
    /// Skill switches by sim time without a task layer, `[[t_s, "skill" | "none"], …]` (demos and
    /// tests: e.g. pick, then place); each applies at the first 25 Hz step after `t_s`.
    #[serde(default)]
    pub sequence: Vec<(f64, String)>,
    /// Realtime: with no robot state for this long (this host's clock; the link to the robot lost on a
    /// two-host run), the skill layer pauses — no steps, no queries — and resumes with a fresh chunk from the
    /// newest inputs when states arrive again. ms.
    #[serde(default = "default_pause_after_ms")]
    pub pause_after_ms: f64,
}

fn default_pause_after_ms() -> f64 {
    200.0
}

fn default_chunk_mode() -> ChunkMode {
    ChunkMode::OpenLoop
}
fn default_ensemble_k() -> f64 {
    0.01
}
fn default_blend_steps() -> u32 {
    10
}
fn default_switch_steps() -> u32 {
    10
}
fn default_hit_prio() -> i32 {
    55
}

/// `[skills]`: `backend = "scripted"` keeps `[hit] skills` as written; `backend = "hit"` makes every
/// skill the HIT model `<hit_models_dir>/<name>.onnx` (trained from demonstrations by
/// scripts/hit/train_skills.py), resolved before any service starts.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkillsSelect {
    /// `scripted` | `hit`.
    #[serde(default = "default_skills_backend")]
    pub backend: String,
    /// Folder of the learned skills.
    #[serde(default = "default_hit_models_dir")]
    pub hit_models_dir: PathBuf,
}

fn default_skills_backend() -> String {
    "scripted".into()
}
fn default_hit_models_dir() -> PathBuf {
    "config/skills/learned".into()
}
