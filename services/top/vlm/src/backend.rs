//! VLM backends: one trait, three implementations (OpenAI Chat Completions, Gemini generateContent,
//! and the offline oracle), and the HTTP retry loop the two remote ones share.
//!
//! API keys are read from the environment variable the config names, sent only in the auth header, and
//! scrubbed from every error text (`redact`); they never appear in events, logs or errors.

use crate::config::{GeminiConfig, HttpConfig, OpenAiConfig};
use crate::frames::Jpeg;
use serde_json::{json, Value};
use std::time::{Duration, Instant};

/// Why a VLM request failed; texts never contain the API key.
#[derive(Debug, thiserror::Error)]
pub enum VlmError {
    /// A non-2xx status: at once for a client error, after the retries for 429 and 5xx.
    #[error("{backend}: POST {url}: HTTP {status} after {tries} tries: {body_excerpt}")]
    Http {
        /// `openai` | `gemini`.
        backend: &'static str,
        /// The endpoint posted to.
        url: String,
        /// The HTTP status of the last try.
        status: u16,
        /// Tries made, the first included.
        tries: u32,
        /// The start of the reply body (at most 300 characters).
        body_excerpt: String,
    },
    /// No reply within the timeout, on the last try.
    #[error("{backend}: POST {url}: no reply within {timeout_ms} ms ({tries} tries)")]
    Timeout {
        /// `openai` | `gemini`.
        backend: &'static str,
        /// The endpoint posted to.
        url: String,
        /// The per-try timeout (`[http] timeout_ms`).
        timeout_ms: u64,
        /// Tries made, the first included.
        tries: u32,
    },
    /// A connection or request error (DNS, refused, TLS, ...), with its source chain.
    #[error("{backend}: POST {url}: {message} ({tries} tries)")]
    Transport {
        /// `openai` | `gemini`.
        backend: &'static str,
        /// The endpoint posted to.
        url: String,
        /// The error and its sources.
        message: String,
        /// Tries made, the first included.
        tries: u32,
    },
    /// A 2xx reply that is not the API's JSON (no choices, no candidates, an error object, not JSON...).
    #[error("{backend}: reply is not in the {backend} wire format: {message}")]
    WireFormat {
        /// `openai` | `gemini`.
        backend: &'static str,
        /// What is missing or wrong.
        message: String,
    },
    /// The model declined: an OpenAI `refusal`, a blocked Gemini prompt or a safety stop.
    #[error("{backend}: the model refused: {text}")]
    Refusal {
        /// `openai` | `gemini`.
        backend: &'static str,
        /// The refusal text or the block reason.
        text: String,
    },
    /// Reply text that does not parse as the schema's JSON or breaks its rules.
    #[error("{backend}: reply content rejected: {message}")]
    BadContent {
        /// `openai` | `gemini` | `oracle`.
        backend: &'static str,
        /// Why the content was rejected.
        message: String,
    },
    /// The backend could not be set up (unknown name, HTTP client construction).
    #[error("{backend}: {message}")]
    Setup {
        /// `openai` | `gemini` (`vlm`: no backend has that name).
        backend: &'static str,
        /// What went wrong.
        message: String,
    },
    /// The oracle cannot answer (no scene facts, no plan found, no world state for a verdict).
    #[error("oracle: {0}")]
    Oracle(String),
}

impl VlmError {
    /// Errors about the reply's content (the planner re-prompts on these); the rest are transport or setup.
    pub fn is_reply_error(&self) -> bool {
        matches!(self, VlmError::WireFormat { .. } | VlmError::Refusal { .. } | VlmError::BadContent { .. })
    }
}

/// What a request is for: the oracle answers from this instead of the prompt text.
#[derive(Debug, Clone)]
pub enum Purpose {
    /// A plan for the task.
    Plan {
        /// The task, as the operator gave it.
        task: String,
    },
    /// A monitor verdict on a skill step.
    Verdict {
        /// The step's question (its success check).
        question: String,
    },
}

/// Which structured-output schema a request asks for.
#[derive(Debug, Clone)]
pub struct OutputSchema {
    /// The schema's name (OpenAI's `json_schema.name`).
    pub name: &'static str,
    /// JSON Schema (OpenAI strict json_schema).
    pub json_schema: Value,
    /// OpenAPI-subset schema (Gemini responseSchema).
    pub gemini_schema: Value,
}

/// One request to a VLM: prompts, images and the structured output asked for.
#[derive(Debug, Clone)]
pub struct VlmRequest {
    /// What it is for (the oracle answers from this).
    pub purpose: Purpose,
    /// The system prompt (role and rules).
    pub system_prompt: String,
    /// The user prompt (task or question, and context).
    pub user_prompt: String,
    /// Camera frames or scene images, in order.
    pub images: Vec<Jpeg>,
    /// The JSON the reply must be.
    pub schema: OutputSchema,
}

/// A backend's answer to a [`VlmRequest`].
#[derive(Debug, Clone)]
pub struct VlmReply {
    /// The model's text (should be the JSON the schema asks for).
    pub text: String,
    /// From sending the request to having the reply text, HTTP retries included.
    pub latency_ms: f64,
    /// HTTP tries it took (1 = first try succeeded; 0 for the oracle).
    pub http_tries: u32,
    /// The answer came from simulator / scene ground truth, not from looking at the images.
    pub privileged_state: bool,
}

/// A VLM that answers [`VlmRequest`]s: a remote API or the oracle.
pub trait VlmBackend: Send + Sync {
    /// `openai` | `gemini` | `oracle`.
    fn name(&self) -> &'static str;
    /// The model name as configured (events and reports).
    fn model(&self) -> String;
    /// Sends the request and waits for the reply (blocking; HTTP retries included).
    fn complete(&self, req: &VlmRequest) -> Result<VlmReply, VlmError>;
}

/// Replace every occurrence of the key by `[redacted]`.
pub fn redact(key: Option<&str>, s: &str) -> String {
    match key {
        Some(k) if k.len() >= 4 => s.replace(k, "[redacted]"),
        _ => s.to_string(),
    }
}

fn key_from_env(var: &str) -> Option<String> {
    std::env::var(var).ok().filter(|k| !k.trim().is_empty())
}

/// The HTTP side shared by the remote backends.
pub struct HttpClient {
    client: reqwest::blocking::Client,
    cfg: HttpConfig,
    backend: &'static str,
}

impl HttpClient {
    /// A client with the config's timeouts; `backend` names it in errors and retry messages.
    pub fn new(cfg: &HttpConfig, backend: &'static str) -> Result<HttpClient, VlmError> {
        let client = reqwest::blocking::Client::builder()
            .timeout(Duration::from_millis(cfg.timeout_ms))
            .connect_timeout(Duration::from_millis(cfg.connect_timeout_ms))
            .build()
            .map_err(|e| VlmError::Setup { backend, message: format!("HTTP client: {e}") })?;
        Ok(HttpClient { client, cfg: cfg.clone(), backend })
    }

    fn backoff_ms(&self, retry: u32) -> u64 {
        self.cfg.backoff_initial_ms.saturating_mul(1u64 << retry.min(20)).min(self.cfg.backoff_max_ms)
    }

    /// POST JSON with bounded retries: 429 (honouring a `Retry-After` in seconds, capped), 5xx, timeouts
    /// and connection errors back off exponentially; other statuses fail at once. Returns the reply JSON
    /// and the number of tries.
    pub fn post_json(&self, url: &str, headers: &[(&str, String)], body: &Value, key: Option<&str>) -> Result<(Value, u32), VlmError> {
        let backend = self.backend;
        let mut tries = 0u32;
        loop {
            tries += 1;
            let mut rb = self.client.post(url).json(body);
            for (k, v) in headers {
                rb = rb.header(*k, v);
            }
            let last = tries > self.cfg.max_retries;
            let wait_ms: u64 = match rb.send() {
                Ok(resp) => {
                    let status = resp.status().as_u16();
                    let retry_after_ms = resp
                        .headers()
                        .get("retry-after")
                        .and_then(|v| v.to_str().ok())
                        .and_then(|v| v.trim().parse::<f64>().ok())
                        .map(|s| ((s.max(0.0) * 1000.0) as u64).min(self.cfg.retry_after_max_ms));
                    let text = resp.text().unwrap_or_default();
                    if (200..300).contains(&status) {
                        let v: Value = serde_json::from_str(&text).map_err(|e| VlmError::WireFormat {
                            backend,
                            message: redact(key, &format!("body is not JSON ({e}): {}", excerpt(&text))),
                        })?;
                        return Ok((v, tries));
                    }
                    let retryable = status == 429 || status >= 500;
                    if !retryable || last {
                        return Err(VlmError::Http {
                            backend,
                            url: url.to_string(),
                            status,
                            tries,
                            body_excerpt: redact(key, &excerpt(&text)),
                        });
                    }
                    let w = if status == 429 { retry_after_ms.unwrap_or(self.backoff_ms(tries - 1)) } else { self.backoff_ms(tries - 1) };
                    eprintln!("{backend}: HTTP {status}, retry {tries}/{} in {w} ms", self.cfg.max_retries);
                    w
                }
                Err(e) => {
                    if last || !(e.is_timeout() || e.is_connect() || e.is_request()) {
                        return Err(if e.is_timeout() {
                            VlmError::Timeout { backend, url: url.to_string(), timeout_ms: self.cfg.timeout_ms, tries }
                        } else {
                            VlmError::Transport { backend, url: url.to_string(), message: redact(key, &error_chain(&e)), tries }
                        });
                    }
                    let w = self.backoff_ms(tries - 1);
                    let what = if e.is_timeout() { "timeout".to_string() } else { redact(key, &error_chain(&e)) };
                    eprintln!("{backend}: {what}, retry {tries}/{} in {w} ms", self.cfg.max_retries);
                    w
                }
            };
            std::thread::sleep(Duration::from_millis(wait_ms));
        }
    }
}

fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        s.push_str(": ");
        s.push_str(&c.to_string());
        src = c.source();
    }
    s
}

fn excerpt(s: &str) -> String {
    let s = s.trim();
    if s.chars().count() > 300 {
        format!("{}…", s.chars().take(300).collect::<String>())
    } else {
        s.to_string()
    }
}

/// OpenAI Chat Completions (OpenAI, Ollama, vLLM, llama.cpp server): data-URL images, strict json_schema.
pub struct OpenAiBackend {
    http: HttpClient,
    cfg: OpenAiConfig,
    key: Option<String>,
}

impl OpenAiBackend {
    /// A backend for `cfg`; the API key is read from `cfg.api_key_env` (none: no auth header, for local servers).
    pub fn new(cfg: &OpenAiConfig, http: &HttpConfig) -> Result<Self, VlmError> {
        Ok(OpenAiBackend { http: HttpClient::new(http, "openai")?, cfg: cfg.clone(), key: key_from_env(&cfg.api_key_env) })
    }

    /// The Chat Completions endpoint: `{base_url}/chat/completions`.
    pub fn url(&self) -> String {
        format!("{}/chat/completions", self.cfg.base_url.trim_end_matches('/'))
    }

    /// The Chat Completions request JSON: system and user messages, images as data URLs, strict json_schema.
    pub fn request_body(&self, req: &VlmRequest) -> Value {
        let mut content = vec![json!({"type": "text", "text": req.user_prompt})];
        for img in &req.images {
            content.push(json!({"type": "image_url", "image_url": {"url": img.data_url(), "detail": self.cfg.image_detail}}));
        }
        let mut body = json!({
            "model": self.cfg.model,
            "messages": [
                {"role": "system", "content": req.system_prompt},
                {"role": "user", "content": content}
            ],
            "response_format": {
                "type": "json_schema",
                "json_schema": {"name": req.schema.name, "strict": true, "schema": req.schema.json_schema}
            }
        });
        if let Some(t) = self.cfg.temperature {
            body["temperature"] = json!(t);
        }
        body
    }

    /// The text of a Chat Completions reply; a `refusal` is an error carrying its text.
    pub fn reply_text(v: &Value) -> Result<String, VlmError> {
        let wf = |m: &str| VlmError::WireFormat { backend: "openai", message: m.to_string() };
        if let Some(err) = v.get("error") {
            return Err(wf(&format!("error object: {}", excerpt(&err.to_string()))));
        }
        let choice = v.get("choices").and_then(|c| c.get(0)).ok_or_else(|| wf("no choices[0]"))?;
        let msg = choice.get("message").ok_or_else(|| wf("choices[0] has no message"))?;
        if let Some(r) = msg.get("refusal").and_then(|r| r.as_str()) {
            return Err(VlmError::Refusal { backend: "openai", text: r.to_string() });
        }
        match msg.get("content") {
            Some(Value::String(s)) => Ok(s.clone()),
            _ => {
                let fr = choice.get("finish_reason").and_then(|f| f.as_str()).unwrap_or("?");
                Err(wf(&format!("choices[0].message.content is not a string (finish_reason {fr})")))
            }
        }
    }
}

impl VlmBackend for OpenAiBackend {
    fn name(&self) -> &'static str {
        "openai"
    }
    fn model(&self) -> String {
        self.cfg.model.clone()
    }
    fn complete(&self, req: &VlmRequest) -> Result<VlmReply, VlmError> {
        let t0 = Instant::now();
        let mut headers = Vec::new();
        if let Some(k) = &self.key {
            headers.push(("authorization", format!("Bearer {k}")));
        }
        let (v, tries) = self.http.post_json(&self.url(), &headers, &self.request_body(req), self.key.as_deref())?;
        let text = Self::reply_text(&v).map_err(|e| redact_err(e, self.key.as_deref()))?;
        Ok(VlmReply { text, latency_ms: t0.elapsed().as_secs_f64() * 1e3, http_tries: tries, privileged_state: false })
    }
}

fn redact_err(e: VlmError, key: Option<&str>) -> VlmError {
    match e {
        VlmError::WireFormat { backend, message } => VlmError::WireFormat { backend, message: redact(key, &message) },
        VlmError::Refusal { backend, text } => VlmError::Refusal { backend, text: redact(key, &text) },
        other => other,
    }
}

/// Gemini generateContent: inline_data images, responseMimeType application/json + responseSchema.
pub struct GeminiBackend {
    http: HttpClient,
    cfg: GeminiConfig,
    key: Option<String>,
}

impl GeminiBackend {
    /// A backend for `cfg`; the API key is read from `cfg.api_key_env` (none: no key header).
    pub fn new(cfg: &GeminiConfig, http: &HttpConfig) -> Result<Self, VlmError> {
        Ok(GeminiBackend { http: HttpClient::new(http, "gemini")?, cfg: cfg.clone(), key: key_from_env(&cfg.api_key_env) })
    }

    /// The generateContent endpoint: `{base_url}/v1beta/models/{model}:generateContent`.
    pub fn url(&self) -> String {
        format!("{}/v1beta/models/{}:generateContent", self.cfg.base_url.trim_end_matches('/'), self.cfg.model)
    }

    /// The generateContent request JSON: system instruction, user parts with inline JPEGs, responseSchema.
    pub fn request_body(&self, req: &VlmRequest) -> Value {
        let mut parts = vec![json!({"text": req.user_prompt})];
        for img in &req.images {
            parts.push(json!({"inline_data": {"mime_type": Jpeg::MIME, "data": img.base64()}}));
        }
        let mut gen = json!({"responseMimeType": "application/json", "responseSchema": req.schema.gemini_schema});
        if let Some(t) = self.cfg.temperature {
            gen["temperature"] = json!(t);
        }
        json!({
            "system_instruction": {"parts": [{"text": req.system_prompt}]},
            "contents": [{"role": "user", "parts": parts}],
            "generationConfig": gen
        })
    }

    /// The text of a generateContent reply; a blocked prompt or a safety stop is a refusal.
    pub fn reply_text(v: &Value) -> Result<String, VlmError> {
        let wf = |m: &str| VlmError::WireFormat { backend: "gemini", message: m.to_string() };
        if let Some(err) = v.get("error") {
            return Err(wf(&format!("error object: {}", excerpt(&err.to_string()))));
        }
        if let Some(r) = v.pointer("/promptFeedback/blockReason").and_then(|r| r.as_str()) {
            return Err(VlmError::Refusal { backend: "gemini", text: format!("prompt blocked ({r})") });
        }
        let cand = v.get("candidates").and_then(|c| c.get(0)).ok_or_else(|| wf("no candidates[0]"))?;
        let finish = cand.get("finishReason").and_then(|f| f.as_str()).unwrap_or("");
        if matches!(finish, "SAFETY" | "RECITATION" | "BLOCKLIST" | "PROHIBITED_CONTENT" | "SPII") {
            return Err(VlmError::Refusal { backend: "gemini", text: format!("generation stopped ({finish})") });
        }
        let parts = cand
            .pointer("/content/parts")
            .and_then(|p| p.as_array())
            .ok_or_else(|| wf(&format!("candidates[0] has no content.parts (finishReason {finish})")))?;
        let text: String = parts.iter().filter_map(|p| p.get("text").and_then(|t| t.as_str())).collect();
        if text.is_empty() {
            return Err(wf("candidates[0].content.parts has no text"));
        }
        Ok(text)
    }
}

impl VlmBackend for GeminiBackend {
    fn name(&self) -> &'static str {
        "gemini"
    }
    fn model(&self) -> String {
        self.cfg.model.clone()
    }
    fn complete(&self, req: &VlmRequest) -> Result<VlmReply, VlmError> {
        let t0 = Instant::now();
        let mut headers = Vec::new();
        if let Some(k) = &self.key {
            headers.push(("x-goog-api-key", k.clone()));
        }
        let (v, tries) = self.http.post_json(&self.url(), &headers, &self.request_body(req), self.key.as_deref())?;
        let text = Self::reply_text(&v).map_err(|e| redact_err(e, self.key.as_deref()))?;
        Ok(VlmReply { text, latency_ms: t0.elapsed().as_secs_f64() * 1e3, http_tries: tries, privileged_state: false })
    }
}
