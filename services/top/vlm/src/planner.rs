//! The planner: prompt → reply → parse → validate, re-prompting with the reason a bounded number of
//! times. Every request and reply is an event (serde_json) in the outcome's transcript.

use crate::backend::{OutputSchema, Purpose, VlmBackend, VlmError, VlmRequest};
use crate::frames::Jpeg;
use crate::plan::{parse_plan_reply, plan_gemini_schema, plan_json_schema, validate_plan, PlanStep};
use crate::prompts;
use crate::skills::Library;
use serde_json::{json, Value};
use std::sync::Arc;

/// The structured output a plan request asks for (`skill_plan`).
pub fn plan_schema() -> OutputSchema {
    OutputSchema { name: "skill_plan", json_schema: plan_json_schema(), gemini_schema: plan_gemini_schema() }
}

/// A valid plan and how it was obtained.
#[derive(Debug, Clone)]
pub struct PlanOutcome {
    /// The validated steps, in order.
    pub plan: Vec<PlanStep>,
    /// Requests sent, the first included.
    pub attempts: u32,
    /// `vlm_request` / `vlm_reply` / `plan` events, in order (for /supervisor/events).
    pub transcript: Vec<Value>,
}

/// Why the planner gave up; both carry the transcript so far.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// Every attempt's reply was unparsable, refused or invalid.
    #[error("planner: no valid plan after {attempts} attempts; last reply rejected: {last_reason}")]
    Rejected {
        /// Requests sent.
        attempts: u32,
        /// Why the last reply was rejected.
        last_reason: String,
        /// The events up to the failure.
        transcript: Vec<Value>,
    },
    /// A backend error not about the reply's content (transport after the HTTP retries, setup, oracle).
    #[error("planner: request {attempt} failed: {source}")]
    Backend {
        /// The attempt that failed (1-based).
        attempt: u32,
        /// The backend's error.
        source: VlmError,
        /// The events up to the failure.
        transcript: Vec<Value>,
    },
}

impl PlannerError {
    /// The `vlm_request` / `vlm_reply` events up to the failure.
    pub fn transcript(&self) -> &[Value] {
        match self {
            PlannerError::Rejected { transcript, .. } | PlannerError::Backend { transcript, .. } => transcript,
        }
    }
    /// Requests sent, the failed one included.
    pub fn attempts(&self) -> u32 {
        match self {
            PlannerError::Rejected { attempts, .. } => *attempts,
            PlannerError::Backend { attempt, .. } => *attempt,
        }
    }
}

/// The VLM planner: a backend, the skill library it plans with, and its re-prompt bound.
pub struct Planner {
    /// The VLM asked.
    pub backend: Arc<dyn VlmBackend>,
    /// The skills plans may use (prompt and validation).
    pub library: Arc<Library>,
    /// Requests per plan, the first included (≥ 1).
    pub max_attempts: u32,
}

impl Planner {
    /// A planner; `max_attempts` is raised to at least 1.
    pub fn new(backend: Arc<dyn VlmBackend>, library: Arc<Library>, max_attempts: u32) -> Self {
        Planner { backend, library, max_attempts: max_attempts.max(1) }
    }

    /// Plan `task` from the scene images. Re-prompts (a complete request: system prompt, library, task,
    /// images, plus the rejection reason) on an unparsable, refused or invalid reply; transport errors
    /// (after the HTTP retries) end it at once.
    pub fn plan(&self, task: &str, images: &[Jpeg]) -> Result<PlanOutcome, PlannerError> {
        let mut transcript = Vec::new();
        let mut retry: Option<(String, String)> = None;
        let mut last_reason = String::new();
        for attempt in 1..=self.max_attempts {
            let user = prompts::planner_user(&self.library, task, images.len(), retry.as_ref().map(|(r, p)| (r.as_str(), p.as_str())));
            let req = VlmRequest {
                purpose: Purpose::Plan { task: task.to_string() },
                system_prompt: prompts::PLANNER_SYSTEM.to_string(),
                user_prompt: user,
                images: images.to_vec(),
                schema: plan_schema(),
            };
            transcript.push(json!({
                "event": "vlm_request", "purpose": "plan", "attempt": attempt,
                "backend": self.backend.name(), "model": self.backend.model(),
                "system_prompt": req.system_prompt, "user_prompt": req.user_prompt,
                "images": images.len(), "image_bytes": images.iter().map(|i| i.bytes.len()).collect::<Vec<_>>(),
            }));
            let reply = match self.backend.complete(&req) {
                Ok(r) => r,
                Err(e) if e.is_reply_error() => {
                    let reason = e.to_string();
                    transcript
                        .push(json!({"event": "vlm_reply", "purpose": "plan", "attempt": attempt, "accepted": false, "reason": reason}));
                    eprintln!("planner: attempt {attempt} rejected: {reason}");
                    retry = Some((reason.clone(), String::new()));
                    last_reason = reason;
                    continue;
                }
                Err(source) => {
                    transcript.push(json!({"event": "vlm_reply", "purpose": "plan", "attempt": attempt, "accepted": false, "error": source.to_string()}));
                    return Err(PlannerError::Backend { attempt, source, transcript });
                }
            };
            let checked = parse_plan_reply(&reply.text).and_then(|p| validate_plan(&p, &self.library).map(|()| p));
            let mut ev = json!({
                "event": "vlm_reply", "purpose": "plan", "attempt": attempt, "reply": reply.text,
                "latency_ms": reply.latency_ms, "http_tries": reply.http_tries, "privileged_state": reply.privileged_state,
            });
            match checked {
                Ok(plan) => {
                    ev["accepted"] = json!(true);
                    transcript.push(ev);
                    transcript.push(json!({"event": "plan", "attempts": attempt, "plan": plan}));
                    return Ok(PlanOutcome { plan, attempts: attempt, transcript });
                }
                Err(reason) => {
                    ev["accepted"] = json!(false);
                    ev["reason"] = json!(reason);
                    transcript.push(ev);
                    eprintln!("planner: attempt {attempt} rejected: {reason}");
                    retry = Some((reason.clone(), reply.text));
                    last_reason = reason;
                }
            }
        }
        Err(PlannerError::Rejected { attempts: self.max_attempts, last_reason, transcript })
    }
}
