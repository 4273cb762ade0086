//! The monitor's single check: frames + the current step's question → verdict (with its latency and an
//! event for /supervisor/events). The loop around it (rate, confirmations, step timeout) is the caller's.

use crate::backend::{OutputSchema, Purpose, VlmBackend, VlmError, VlmRequest};
use crate::frames::Jpeg;
use crate::plan::extract_json;
use crate::prompts;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::time::Instant;

/// The monitor's answer about the active step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The step has achieved its outcome.
    Completed,
    /// Not yet, and nothing has gone wrong.
    InProgress,
    /// The step can no longer succeed.
    Failed,
}

impl Verdict {
    /// The wire labels, in variant order (the schema's `enum`).
    pub const LABELS: [&'static str; 3] = ["completed", "in_progress", "failed"];
    /// The wire label: `completed` | `in_progress` | `failed`.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Completed => "completed",
            Verdict::InProgress => "in_progress",
            Verdict::Failed => "failed",
        }
    }
    /// The verdict with wire label `s` (surrounding whitespace ignored).
    pub fn parse(s: &str) -> Option<Verdict> {
        match s.trim() {
            "completed" => Some(Verdict::Completed),
            "in_progress" => Some(Verdict::InProgress),
            "failed" => Some(Verdict::Failed),
            _ => None,
        }
    }
}

/// One check's result: the verdict, why, how long it took, and its event.
#[derive(Debug, Clone)]
pub struct VerdictOutcome {
    /// The verdict.
    pub verdict: Verdict,
    /// The model's reason for it.
    pub reason: String,
    /// From building the request to the parsed verdict (HTTP retries included).
    pub latency_ms: f64,
    /// The verdict came from simulator ground truth (the oracle), not from the frames.
    pub privileged_state: bool,
    /// `{"event":"verdict", question, verdict, reason, latency_ms, backend, model, frames, reply, …}`.
    pub event: Value,
}

/// The structured output a verdict request asks for (`skill_verdict`: verdict and reason).
pub fn verdict_schema() -> OutputSchema {
    OutputSchema {
        name: "skill_verdict",
        json_schema: json!({
            "type": "object",
            "properties": {
                "verdict": {"type": "string", "enum": Verdict::LABELS},
                "reason": {"type": "string"}
            },
            "required": ["verdict", "reason"],
            "additionalProperties": false
        }),
        gemini_schema: json!({
            "type": "OBJECT",
            "properties": {
                "verdict": {"type": "STRING", "format": "enum", "enum": Verdict::LABELS},
                "reason": {"type": "STRING"}
            },
            "required": ["verdict", "reason"],
            "propertyOrdering": ["verdict", "reason"]
        }),
    }
}

/// Parse `{"verdict": "completed|in_progress|failed", "reason": "…"}`.
pub fn parse_verdict_reply(text: &str) -> Result<(Verdict, String), String> {
    let v: Value = serde_json::from_str(extract_json(text)).map_err(|e| format!("the reply is not valid JSON ({e})"))?;
    let o = v.as_object().ok_or("the reply's root is not a JSON object")?;
    let label = o.get("verdict").and_then(|v| v.as_str()).ok_or("field `verdict` is missing or not a string")?;
    let verdict = Verdict::parse(label).ok_or(format!("verdict `{label}` is not one of completed, in_progress, failed"))?;
    let reason = o.get("reason").and_then(|v| v.as_str()).unwrap_or("").trim().to_string();
    Ok((verdict, reason))
}

/// Ask the backend the step's question about `frames` (oldest first). One request (the backend's HTTP
/// retries aside); an unusable reply is an error, the caller asks again at its next tick.
pub fn ask_verdict(backend: &dyn VlmBackend, question: &str, frames: &[Jpeg]) -> Result<VerdictOutcome, VlmError> {
    let t0 = Instant::now();
    let req = VlmRequest {
        purpose: Purpose::Verdict { question: question.to_string() },
        system_prompt: prompts::MONITOR_SYSTEM.to_string(),
        user_prompt: prompts::monitor_user(question, frames.len()),
        images: frames.to_vec(),
        schema: verdict_schema(),
    };
    let reply = backend.complete(&req)?;
    let (verdict, reason) =
        parse_verdict_reply(&reply.text).map_err(|message| VlmError::BadContent { backend: backend.name(), message })?;
    let latency_ms = t0.elapsed().as_secs_f64() * 1e3;
    let event = json!({
        "event": "verdict", "question": question, "verdict": verdict.as_str(), "reason": reason,
        "latency_ms": latency_ms, "backend": backend.name(), "model": backend.model(),
        "frames": frames.len(), "http_tries": reply.http_tries, "privileged_state": reply.privileged_state,
        "system_prompt": req.system_prompt, "user_prompt": req.user_prompt, "reply": reply.text,
    });
    Ok(VerdictOutcome { verdict, reason, latency_ms, privileged_state: reply.privileged_state, event })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_verdicts() {
        assert_eq!(parse_verdict_reply(r#"{"verdict":"in_progress","reason":"moving"}"#).unwrap(), (Verdict::InProgress, "moving".into()));
        assert_eq!(
            parse_verdict_reply(r#"{"verdict":"done","reason":""}"#).unwrap_err(),
            "verdict `done` is not one of completed, in_progress, failed"
        );
        assert!(parse_verdict_reply("{\"verdict\": \"compl").unwrap_err().starts_with("the reply is not valid JSON"));
        assert_eq!(serde_json::to_string(&Verdict::InProgress).unwrap(), "\"in_progress\"");
    }
}
