//! rt-vlm: the top layer of the paper's hierarchy — the VLM planner (task + scene image(s) + skill
//! library → a validated plan of grounded skill steps) and the skill monitor's check (frames + the
//! step's question → completed / in_progress / failed), over OpenAI-compatible, Gemini and oracle
//! backends. The supervisor hosts the loop; `scripts/vlm` runs each piece on its own.

#![warn(missing_docs)]

pub mod backend;
pub mod bench;
pub mod checks;
pub mod config;
pub mod fixture;
pub mod frames;
pub mod monitor;
pub mod oracle;
pub mod plan;
pub mod planner;
pub mod prompts;
pub mod selector;
pub mod skills;

pub use backend::{GeminiBackend, OpenAiBackend, VlmBackend, VlmError, VlmReply, VlmRequest};
pub use checks::{SkillChecks, Truth, World};
pub use config::VlmConfig;
pub use frames::{sample_even, FrameRing, Jpeg, TimedFrame};
pub use monitor::{ask_verdict, Verdict, VerdictOutcome};
pub use oracle::{OracleBackend, OracleWorld};
pub use plan::{Facts, PlanStep};
pub use planner::{PlanOutcome, Planner, PlannerError};
pub use selector::{Action, Selector, SelectorConfig};
pub use skills::Library;

use std::sync::Arc;

/// Build a backend by name from the config (`openai` | `gemini` | `oracle`).
pub fn make_backend(name: &str, cfg: &VlmConfig, library: &Library, facts: Option<Facts>) -> Result<Arc<dyn VlmBackend>, VlmError> {
    Ok(match name {
        "openai" => Arc::new(OpenAiBackend::new(&cfg.openai, &cfg.http)?),
        "gemini" => Arc::new(GeminiBackend::new(&cfg.gemini, &cfg.http)?),
        "oracle" => Arc::new(OracleBackend::new(library.clone(), facts, cfg.planner.oracle_max_steps)),
        other => return Err(VlmError::Setup { backend: "vlm", message: format!("unknown backend `{other}` (openai | gemini | oracle)") }),
    })
}
