//! `[task]`: the pipeline's section of the top layer (task sentence, scene facts, ground-truth
//! conditions, the overrides of the VLM file).

use crate::vlm::VlmConfig;
use rt_common::config::{yes, ConfigError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[task]`: the top layer (services/top, hosted by the supervisor). The VLM backends' settings come from
/// `vlm_config`; the `Option` keys here override the few a pipeline or `--set` changes per run
/// ([`TaskConfig::apply_to`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// The task sentence (`scripts/start … --task TEXT` sets it).
    #[serde(default)]
    pub sentence: String,
    /// VLM settings file (backends, HTTP, monitor sampling).
    #[serde(default = "default_vlm_config")]
    pub vlm_config: PathBuf,
    /// Skill library; none: the one `vlm_config` names.
    #[serde(default)]
    pub library: Option<PathBuf>,
    /// Scene facts for the oracle planner (TOML: types, init, goal).
    #[serde(default)]
    pub facts: Option<PathBuf>,
    /// `openai` | `gemini` | `oracle`; none: `vlm_config`'s.
    #[serde(default)]
    pub planner_backend: Option<String>,
    /// `openai` | `gemini` | `oracle`; none: `vlm_config`'s.
    #[serde(default)]
    pub monitor_backend: Option<String>,
    /// Override of `vlm_config`'s `[openai] base_url` (includes `/v1`).
    #[serde(default)]
    pub openai_base_url: Option<String>,
    /// Override of `vlm_config`'s `[gemini] base_url`.
    #[serde(default)]
    pub gemini_base_url: Option<String>,
    /// Override of `vlm_config`'s `[openai] model`.
    #[serde(default)]
    pub openai_model: Option<String>,
    /// Override of `vlm_config`'s `[gemini] model`.
    #[serde(default)]
    pub gemini_model: Option<String>,
    /// Monitor checks per second of sim time (lockstep) or wall time (realtime); none: `vlm_config`'s.
    #[serde(default)]
    pub monitor_rate_hz: Option<f64>,
    /// Consecutive `completed` verdicts a step needs; none: `vlm_config`'s.
    #[serde(default)]
    pub confirmations: Option<u32>,
    /// A step without a confirmed `completed` within this time has failed; none: `vlm_config`'s.
    #[serde(default)]
    pub step_timeout_s: Option<f64>,
    /// New plans after a failed step or a timeout (the first plan not counted).
    #[serde(default = "default_max_replans")]
    pub max_replans: u32,
    /// A replan first waits this long (s of sim time in lockstep) with the skill off, so that the
    /// planner sees the scene at rest (a bag still sliding off a missed grasp is on no table yet).
    #[serde(default)]
    pub replan_settle_s: f64,
    /// Act on the monitor's `failed` verdict and on timeouts by replanning (false: the paper's
    /// completed / in_progress monitor, a timeout ends the task).
    #[serde(default = "yes")]
    pub use_failed_verdict: bool,
    /// The final check: once every step is done, the monitor checks the whole task (question: the
    /// task sentence; the oracle answers from `goal`) up to this many times; `confirmations` consecutive
    /// `completed` verdicts end the task as done, otherwise the plan has failed and is replanned.
    /// 0: none (the last step's `completed` ends the task, as the paper's selector does).
    #[serde(default)]
    pub final_checks: u32,
    /// What the skill layer does while the final check runs: `hold` (the arms stay at the last
    /// target, no root motion) or `continue` (the last step's skill keeps running, e.g. place finishes
    /// retracting its hands).
    #[serde(default)]
    pub final_check_skill: FinalCheckSkill,
    /// Camera the planner and monitor look through (0 = left).
    #[serde(default)]
    pub camera: u32,
    /// Sim time the robot stands before the scene image is taken and the planner asked.
    #[serde(default = "default_task_start")]
    pub start_after_s: f64,
    /// Sim time the run goes on after the task ended (the outcome settles), then it stops.
    #[serde(default = "default_task_linger")]
    pub linger_s: f64,
    /// Plan skill name → the skill layer's skill (`[hit] skills` name); identity for names not listed.
    #[serde(default)]
    pub skill_map: std::collections::BTreeMap<String, String>,
    /// Named conditions over the sim's privileged object states (services/top/vlm/src/checks.rs).
    #[serde(default)]
    pub conditions: std::collections::BTreeMap<String, Vec<String>>,
    /// Per skill: conditions that all hold when it is done (ground truth, the oracle monitor).
    #[serde(default)]
    pub done_when: std::collections::BTreeMap<String, Vec<String>>,
    /// Per skill: conditions any of which means it failed.
    #[serde(default)]
    pub failed_when: std::collections::BTreeMap<String, Vec<String>>,
    /// Symbolic atom (`holding(bag)`) → condition: the state the oracle planner replans from.
    #[serde(default)]
    pub atoms: std::collections::BTreeMap<String, String>,
    /// Conditions that all hold when the task has succeeded (ground truth); empty: every step completed.
    #[serde(default)]
    pub goal: Vec<String>,
    /// Noisy oracle monitor: probability per check that an `in_progress` answer is replaced by a
    /// premature `completed` (the paper's most dangerous monitor failure).
    #[serde(default)]
    pub oracle_premature_rate: f64,
    /// Seed of the noisy oracle.
    #[serde(default)]
    pub seed: u64,
}

fn default_vlm_config() -> PathBuf {
    "config/vlm.toml".into()
}
fn default_max_replans() -> u32 {
    2
}
fn default_task_start() -> f64 {
    1.0
}
fn default_task_linger() -> f64 {
    1.0
}

/// The backends a planner or monitor can use.
pub const BACKENDS: [&str; 3] = ["openai", "gemini", "oracle"];

impl TaskConfig {
    /// Applies this section's overrides to the VLM file's settings. The one place where the pipeline's
    /// `[task]` and `config/vlm.toml` are merged.
    pub fn apply_to(&self, vlm: &mut VlmConfig) {
        let set = |dst: &mut String, src: &Option<String>| {
            if let Some(v) = src {
                dst.clone_from(v);
            }
        };
        set(&mut vlm.planner.backend, &self.planner_backend);
        set(&mut vlm.monitor.backend, &self.monitor_backend);
        set(&mut vlm.openai.base_url, &self.openai_base_url);
        set(&mut vlm.gemini.base_url, &self.gemini_base_url);
        set(&mut vlm.openai.model, &self.openai_model);
        set(&mut vlm.gemini.model, &self.gemini_model);
        if let Some(l) = &self.library {
            vlm.planner.library = l.display().to_string();
        }
        if let Some(r) = self.monitor_rate_hz {
            vlm.monitor.rate_hz = r;
        }
        if let Some(c) = self.confirmations {
            vlm.monitor.confirmations = c;
        }
        if let Some(t) = self.step_timeout_s {
            vlm.monitor.step_timeout_s = t;
        }
    }

    /// This section with every override set to its effective value in `vlm` (what the resolved
    /// pipeline of a run shows, so every process and every reader sees the values that ran).
    pub fn effective(&self, vlm: &VlmConfig) -> TaskConfig {
        TaskConfig {
            planner_backend: Some(vlm.planner.backend.clone()),
            monitor_backend: Some(vlm.monitor.backend.clone()),
            openai_base_url: Some(vlm.openai.base_url.clone()),
            gemini_base_url: Some(vlm.gemini.base_url.clone()),
            openai_model: Some(vlm.openai.model.clone()),
            gemini_model: Some(vlm.gemini.model.clone()),
            library: Some(vlm.planner.library.clone().into()),
            monitor_rate_hz: Some(vlm.monitor.rate_hz),
            confirmations: Some(vlm.monitor.confirmations),
            step_timeout_s: Some(vlm.monitor.step_timeout_s),
            ..self.clone()
        }
    }

    /// Value checks of `[task]`: it starts within the run (`duration_s`) and looks through one of the
    /// pipeline's cameras (`cameras`: how many it renders, none without `[cameras]`).
    pub fn validate(&self, path: &Path, duration_s: f64, cameras: Option<usize>) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid { path: path.into(), key: key.into(), message };
        if !(self.start_after_s >= 0.0 && self.start_after_s < duration_s) {
            return Err(bad("task.start_after_s", format!("must be in [0, duration_s = {duration_s}) s, found {}", self.start_after_s)));
        }
        if !(0.0..=1.0).contains(&self.oracle_premature_rate) {
            return Err(bad(
                "task.oracle_premature_rate",
                format!("must be a probability in [0, 1], found {}", self.oracle_premature_rate),
            ));
        }
        if !(self.replan_settle_s >= 0.0 && self.replan_settle_s <= 10.0) {
            return Err(bad("task.replan_settle_s", format!("must be in [0, 10] s, found {}", self.replan_settle_s)));
        }
        if self.monitor_rate_hz.is_some_and(|r| !(r > 0.0 && r <= 50.0)) {
            return Err(bad("task.monitor_rate_hz", format!("must be in (0, 50] Hz, found {:?}", self.monitor_rate_hz)));
        }
        for (k, b) in [("task.planner_backend", &self.planner_backend), ("task.monitor_backend", &self.monitor_backend)] {
            if let Some(b) = b {
                if !BACKENDS.contains(&b.as_str()) {
                    return Err(bad(k, format!("unknown backend '{b}' ({})", BACKENDS.join(" | "))));
                }
            }
        }
        if let Some(n) = cameras {
            if self.camera as usize >= n {
                return Err(bad("task.camera", format!("camera {} does not exist ({n} cameras)", self.camera)));
            }
        }
        Ok(())
    }
}

/// `task.final_check_skill`: the skill layer during the final check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FinalCheckSkill {
    /// No skill: the arms hold the last target, the command is zero.
    #[default]
    Hold,
    /// The last step's skill keeps running until the task ends.
    Continue,
}
