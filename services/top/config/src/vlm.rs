//! `config/vlm.toml`: backends (model names, key variable names, base URLs), HTTP limits, planner and
//! monitor settings. Every field has a default; unknown keys are errors naming the file. The pipeline's
//! `[task]` overrides a few of them per run ([`crate::TaskConfig::apply_to`], the one place that merges).

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Why a VLM file cannot be used; names the file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("vlm config {path}: cannot read: {source}")]
    Read {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// Syntax, an unknown key, a wrong type or a value out of range.
    #[error("vlm config {path}: {message}")]
    Parse {
        /// File.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
}

/// A whole VLM file.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct VlmConfig {
    /// `[planner]`: task sentence + image → plan.
    pub planner: PlannerConfig,
    /// `[monitor]`: frames + verification question → verdict.
    pub monitor: MonitorConfig,
    /// `[http]`: timeouts and retries of both HTTP backends.
    pub http: HttpConfig,
    /// `[openai]`: the OpenAI-compatible Chat Completions backend.
    pub openai: OpenAiConfig,
    /// `[gemini]`: the Gemini generateContent backend.
    pub gemini: GeminiConfig,
}

/// `[planner]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// `openai` | `gemini` | `oracle`.
    pub backend: String,
    /// Requests per plan, the first included (each retry re-sends everything plus the reason).
    pub max_attempts: u32,
    /// Skill library, relative to the repository root.
    pub library: String,
    /// Oracle planner search depth.
    pub oracle_max_steps: usize,
}

/// `[monitor]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MonitorConfig {
    /// `openai` | `gemini` | `oracle`.
    pub backend: String,
    /// Checks per second (sim time in lockstep, wall time in realtime).
    pub rate_hz: f64,
    /// Frames of the last this many seconds are sampled for a check, s.
    pub window_s: f64,
    /// Fewest frames a check sends (fewer in the window: the check waits).
    pub frames_min: usize,
    /// Most frames a check sends (sampled evenly from the window).
    pub frames_max: usize,
    /// JPEG quality of the frames sent, 1–100.
    pub jpeg_quality: u8,
    /// Frames are scaled to at most this width before encoding (0 = as rendered).
    pub max_width_px: u32,
    /// Consecutive `completed` verdicts required before a step counts as done.
    pub confirmations: u32,
    /// A step with no `completed` within this time counts as failed.
    pub step_timeout_s: f64,
}

/// `[http]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HttpConfig {
    /// Whole-request timeout (connect + send + reply).
    pub timeout_ms: u64,
    /// TCP + TLS connect timeout.
    pub connect_timeout_ms: u64,
    /// Retries after the first try on 429, 5xx, timeouts and connection errors.
    pub max_retries: u32,
    /// Delay before the first retry (doubles per retry).
    pub backoff_initial_ms: u64,
    /// Longest delay between retries.
    pub backoff_max_ms: u64,
    /// Longest `Retry-After` honoured; longer ones are capped to this.
    pub retry_after_max_ms: u64,
}

/// `[openai]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OpenAiConfig {
    /// Includes `/v1`.
    pub base_url: String,
    /// Model name sent in every request.
    pub model: String,
    /// Name of the environment variable holding the key; unset → no Authorization header.
    pub api_key_env: String,
    /// `low` | `high` | `auto`.
    pub image_detail: String,
    /// Sampling temperature; none: the server's default.
    pub temperature: Option<f64>,
}

/// `[gemini]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeminiConfig {
    /// Host root (`/v1beta/models/…` is appended).
    pub base_url: String,
    /// Model name (part of the request path).
    pub model: String,
    /// Name of the environment variable holding the key; unset → no key sent.
    pub api_key_env: String,
    /// Sampling temperature; none: the server's default.
    pub temperature: Option<f64>,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig { backend: "openai".into(), max_attempts: 3, library: "config/skills/library.toml".into(), oracle_max_steps: 8 }
    }
}
impl Default for MonitorConfig {
    fn default() -> Self {
        MonitorConfig {
            backend: "gemini".into(),
            rate_hz: 1.0,
            window_s: 1.5,
            frames_min: 10,
            frames_max: 15,
            jpeg_quality: 80,
            max_width_px: 0,
            confirmations: 1,
            step_timeout_s: 60.0,
        }
    }
}
impl Default for HttpConfig {
    fn default() -> Self {
        HttpConfig {
            timeout_ms: 30_000,
            connect_timeout_ms: 5_000,
            max_retries: 3,
            backoff_initial_ms: 500,
            backoff_max_ms: 8_000,
            retry_after_max_ms: 30_000,
        }
    }
}
impl Default for OpenAiConfig {
    fn default() -> Self {
        OpenAiConfig {
            base_url: "https://api.openai.com/v1".into(),
            model: "gpt-4o".into(),
            api_key_env: "OPENAI_API_KEY".into(),
            image_detail: "auto".into(),
            temperature: Some(0.0),
        }
    }
}
impl Default for GeminiConfig {
    fn default() -> Self {
        GeminiConfig {
            base_url: "https://generativelanguage.googleapis.com".into(),
            model: "gemini-2.5-flash-lite".into(),
            api_key_env: "GEMINI_API_KEY".into(),
            temperature: Some(0.0),
        }
    }
}

impl VlmConfig {
    /// Reads and checks a VLM file.
    pub fn load(path: &Path) -> Result<VlmConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }
    /// Parses and checks VLM file text (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<VlmConfig, ConfigError> {
        let c: VlmConfig = toml::from_str(text).map_err(|e| ConfigError::Parse { path: path.to_path_buf(), message: e.to_string() })?;
        let bad = |m: String| Err(ConfigError::Parse { path: path.to_path_buf(), message: m });
        if c.planner.max_attempts == 0 {
            return bad("planner.max_attempts must be ≥ 1".into());
        }
        if !(1..=c.monitor.frames_max).contains(&c.monitor.frames_min) {
            return bad(format!("monitor.frames_min ({}) must be in 1..=frames_max ({})", c.monitor.frames_min, c.monitor.frames_max));
        }
        if !(c.monitor.window_s > 0.0 && c.monitor.rate_hz > 0.0) {
            return bad("monitor.window_s and monitor.rate_hz must be > 0".into());
        }
        for b in [&c.planner.backend, &c.monitor.backend] {
            if !matches!(b.as_str(), "openai" | "gemini" | "oracle") {
                return bad(format!("backend `{b}`: expected openai | gemini | oracle"));
            }
        }
        if !matches!(c.openai.image_detail.as_str(), "low" | "high" | "auto") {
            return bad(format!("openai.image_detail `{}`: expected low | high | auto", c.openai.image_detail));
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_parses() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/vlm.toml");
        let c = VlmConfig::load(&p).unwrap();
        assert_eq!(c.planner.max_attempts, 3);
        assert_eq!(c.openai.api_key_env, "OPENAI_API_KEY");
        assert_eq!(c.gemini.api_key_env, "GEMINI_API_KEY");
    }

    #[test]
    fn unknown_key_is_named() {
        let e = VlmConfig::parse("[openai]\nmodle = 'x'\n", Path::new("v.toml")).unwrap_err().to_string();
        assert!(e.contains("v.toml") && e.contains("modle"), "{e}");
        let e = VlmConfig::parse("[planner]\nmax_attempts = 0\n", Path::new("v.toml")).unwrap_err().to_string();
        assert!(e.contains("max_attempts"), "{e}");
    }
}
