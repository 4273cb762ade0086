//! Monitor decision latency for `scripts/bench`'s `monitor` section.

use crate::backend::{GeminiBackend, OpenAiBackend, VlmBackend};
use crate::config::VlmConfig;
use crate::fixture::{FixtureReply, FixtureServer, Replay};
use crate::frames::Jpeg;
use crate::monitor::ask_verdict;
use crate::oracle::{OracleBackend, OracleWorld};
use crate::plan::{step_for, Grounded, State};
use crate::skills::{Library, Literal};
use serde_json::{json, Value};
use std::time::Instant;

/// Frames per monitor check.
pub const FRAMES: usize = 12;
/// Width of each test frame (px).
pub const WIDTH_PX: u32 = 320;
/// Height of each test frame (px).
pub const HEIGHT_PX: u32 = 240;

/// The `p`-th percentile of `sorted` (ms, rounded to µs); `None` (JSON `null`) without samples.
fn percentile_ms(sorted: &[f64], p: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let i = ((p / 100.0) * last as f64).round() as usize;
    Some((sorted[i.min(last)] * 1000.0).round() / 1000.0)
}

fn row(backend: &str, mut lat_ms: Vec<f64>, detail: Value) -> Value {
    lat_ms.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    json!({"backend": backend, "p50_ms": percentile_ms(&lat_ms, 50.0), "p95_ms": percentile_ms(&lat_ms, 95.0),
           "samples": lat_ms.len(), "detail": detail})
}

/// A moving test pattern: 12 RGB8 frames of 320×240.
fn frames_rgb(seed: usize) -> Vec<Vec<u8>> {
    (0..FRAMES)
        .map(|f| {
            let mut v = vec![0u8; (WIDTH_PX * HEIGHT_PX * 3) as usize];
            for y in 0..HEIGHT_PX as usize {
                for x in 0..WIDTH_PX as usize {
                    let i = (y * WIDTH_PX as usize + x) * 3;
                    v[i] = ((x + f * 7 + seed) % 256) as u8;
                    v[i + 1] = ((y * 2 + f) % 256) as u8;
                    v[i + 2] = (((x ^ y) + seed) % 256) as u8;
                }
            }
            v
        })
        .collect()
}

/// Monitor decision latency: p50/p95 over `samples` checks for `oracle` (in process, predicates only:
/// the oracle reads no frames, so no encoding) and for the local fixture server in the `openai` and
/// `gemini` wire formats over loopback (each sample: JPEG-encode 12 frames of 320×240 at quality 80,
/// build the request with data-URL / inline_data images, POST, parse the verdict).
/// Returns exactly the interfaces.md rows `[{"backend","p50_ms","p95_ms","samples"}, …]` (oracle, openai,
/// gemini); a backend that failed has `samples` 0 (its error on stderr). `monitor_rows_detailed` adds a
/// `detail` object per row (JPEG encode p50, request bytes, errors).
pub fn monitor_rows(samples: usize) -> Value {
    let mut v = monitor_rows_detailed(samples);
    for r in v.as_array_mut().expect("monitor_rows_detailed returns an array") {
        if let Some(e) = r["detail"]["error"].as_str() {
            eprintln!("bench monitor {}: {e}", r["backend"]);
        }
        r.as_object_mut().expect("every row is an object").remove("detail");
    }
    v
}

/// [`monitor_rows`] with each row's `detail` object kept (JPEG encode p50, request bytes, errors).
pub fn monitor_rows_detailed(samples: usize) -> Value {
    let samples = samples.max(1);
    let lib = Library::builtin();
    let q = step_for(&lib, &Grounded { skill: "pick".into(), values: vec!["bag".into(), "box".into()] }).question;
    let mut rows = Vec::new();

    // oracle
    let oracle = OracleBackend::new(lib.clone(), None, 8);
    oracle
        .set_world(OracleWorld { state: State::from_literals(&[Literal::parse("holding(bag)").expect("literal")]), ..Default::default() });
    let mut lat = Vec::new();
    let mut err = None;
    for _ in 0..samples {
        let t0 = Instant::now();
        match ask_verdict(&oracle, &q, &[]) {
            Ok(_) => lat.push(t0.elapsed().as_secs_f64() * 1e3),
            Err(e) => err = Some(e.to_string()),
        }
    }
    rows.push(row("oracle", lat, json!({"frames": 0, "privileged_state": true, "error": err})));

    let verdict = json!({"verdict": "in_progress", "reason": "the hand is closing around the bag"}).to_string();
    let openai_reply = json!({
        "id": "chatcmpl-bench", "object": "chat.completion", "created": 0, "model": "gpt-4o",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": verdict, "refusal": null}, "finish_reason": "stop"}]
    });
    let gemini_reply = json!({
        "candidates": [{"content": {"parts": [{"text": verdict}], "role": "model"}, "finishReason": "STOP", "index": 0}],
        "modelVersion": "gemini-2.5-flash-lite"
    });
    let rgb = frames_rgb(0);
    for (name, reply) in [("openai", openai_reply), ("gemini", gemini_reply)] {
        let server = match FixtureServer::start(0, vec![FixtureReply::json(200, &reply)], Replay::Cycle) {
            Ok(s) => s,
            Err(e) => {
                rows.push(row(name, Vec::new(), json!({"error": format!("fixture server: {e}")})));
                continue;
            }
        };
        let mut cfg = VlmConfig::default();
        cfg.openai.base_url = server.openai_base_url();
        cfg.gemini.base_url = server.gemini_base_url();
        cfg.openai.api_key_env = "RT_VLM_BENCH_NO_KEY".into();
        cfg.gemini.api_key_env = "RT_VLM_BENCH_NO_KEY".into();
        cfg.http.max_retries = 0;
        let backend: Box<dyn VlmBackend> = match name {
            "openai" => Box::new(OpenAiBackend::new(&cfg.openai, &cfg.http).expect("client")),
            _ => Box::new(GeminiBackend::new(&cfg.gemini, &cfg.http).expect("client")),
        };
        let (mut lat, mut enc, mut err) = (Vec::new(), Vec::new(), None);
        let mut request_bytes = 0usize;
        for _ in 0..samples {
            let t0 = Instant::now();
            let frames: Result<Vec<Jpeg>, _> = rgb.iter().map(|f| Jpeg::from_rgb8(f, WIDTH_PX, HEIGHT_PX, 80)).collect();
            let t_enc = t0.elapsed().as_secs_f64() * 1e3;
            let r = frames.map_err(|e| e.to_string()).and_then(|f| ask_verdict(backend.as_ref(), &q, &f).map_err(|e| e.to_string()));
            match r {
                Ok(_) => {
                    lat.push(t0.elapsed().as_secs_f64() * 1e3);
                    enc.push(t_enc);
                }
                Err(e) => err = Some(e),
            }
        }
        if let Some(last) = server.recorded().last() {
            request_bytes = last.body.len();
        }
        enc.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        rows.push(row(
            name,
            lat,
            json!({"frames": FRAMES, "width": WIDTH_PX, "height": HEIGHT_PX, "jpeg_quality": 80,
                   "encode_ms_p50": percentile_ms(&enc, 50.0), "request_bytes": request_bytes,
                   "transport": "fixture server over loopback", "error": err}),
        ));
    }
    Value::Array(rows)
}

#[cfg(test)]
mod tests {
    #[test]
    fn rows_for_three_backends() {
        let v = super::monitor_rows(3);
        for r in v.as_array().unwrap() {
            let mut keys: Vec<&String> = r.as_object().unwrap().keys().collect();
            keys.sort();
            assert_eq!(keys, vec!["backend", "p50_ms", "p95_ms", "samples"]);
        }
        let v = super::monitor_rows_detailed(3);
        let rows = v.as_array().unwrap();
        assert_eq!(rows.iter().map(|r| r["backend"].as_str().unwrap()).collect::<Vec<_>>(), vec!["oracle", "openai", "gemini"]);
        for r in rows {
            assert_eq!(r["samples"], 3, "{r}");
            assert!(r["p95_ms"].as_f64().unwrap() >= r["p50_ms"].as_f64().unwrap());
        }
        assert!(rows[1]["detail"]["request_bytes"].as_u64().unwrap() > 12 * 1000);
    }
}
