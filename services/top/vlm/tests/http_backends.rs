//! The OpenAI and Gemini backends, the planner's re-prompting and the monitor's verdicts against the
//! in-process fixture server replaying hand-written wire-format replies (tests/fixtures/README.md).
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use rt_vlm::backend::VlmError;
use rt_vlm::fixture::{FixtureReply, FixtureServer, RecordedRequest, Replay};
use rt_vlm::monitor::verdict_schema;
use rt_vlm::plan::{plan_gemini_schema, plan_json_schema};
use rt_vlm::{ask_verdict, GeminiBackend, Jpeg, Library, OpenAiBackend, Planner, PlannerError, Verdict, VlmBackend, VlmConfig};
use serde_json::Value;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

const TASK: &str = "Pick up the bag and place it down on the white table.";

fn fx(rel: &str) -> FixtureReply {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(rel);
    FixtureReply::load(&p).unwrap()
}

fn scene() -> Jpeg {
    Jpeg::from_file(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/scene.png"), 80).unwrap()
}

/// A config pointing both backends at `server`, with fast HTTP limits and key variable `key_env`.
fn cfg(server: &FixtureServer, key_env: &str) -> VlmConfig {
    let mut c = VlmConfig::default();
    c.openai.base_url = server.openai_base_url();
    c.gemini.base_url = server.gemini_base_url();
    c.openai.api_key_env = key_env.into();
    c.gemini.api_key_env = key_env.into();
    c.http.timeout_ms = 400;
    c.http.connect_timeout_ms = 400;
    c.http.max_retries = 2;
    c.http.backoff_initial_ms = 10;
    c.http.backoff_max_ms = 40;
    c.http.retry_after_max_ms = 2000;
    c
}

fn serve(files: &[&str]) -> FixtureServer {
    FixtureServer::start(0, files.iter().map(|f| fx(f)).collect(), Replay::Exhausted).unwrap()
}

fn openai(c: &VlmConfig) -> Arc<dyn VlmBackend> {
    Arc::new(OpenAiBackend::new(&c.openai, &c.http).unwrap())
}
fn gemini(c: &VlmConfig) -> Arc<dyn VlmBackend> {
    Arc::new(GeminiBackend::new(&c.gemini, &c.http).unwrap())
}

fn planner(b: Arc<dyn VlmBackend>) -> Planner {
    Planner::new(b, Arc::new(Library::builtin()), 3)
}

fn skills(plan: &[rt_vlm::PlanStep]) -> Vec<&str> {
    plan.iter().map(|s| s.skill_name.as_str()).collect()
}

/// The user text of an OpenAI request and its image URLs.
fn openai_user(r: &RecordedRequest) -> (String, Vec<String>) {
    let v = r.json().unwrap();
    let content = v["messages"][1]["content"].as_array().unwrap();
    let text = content.iter().filter(|p| p["type"] == "text").map(|p| p["text"].as_str().unwrap().to_string()).collect();
    let urls = content.iter().filter(|p| p["type"] == "image_url").map(|p| p["image_url"]["url"].as_str().unwrap().to_string()).collect();
    (text, urls)
}

#[test]
fn openai_plan_retries_after_malformed_reply_with_full_request() {
    std::env::set_var("RT_VLM_T1_KEY", "sk-test-T1-5ecret-value");
    let s = serve(&["openai/malformed_content.json", "openai/plan_pick_place.json"]);
    let o = planner(openai(&cfg(&s, "RT_VLM_T1_KEY"))).plan(TASK, &[scene()]).unwrap();
    assert_eq!(o.attempts, 2);
    assert_eq!(skills(&o.plan), vec!["pick", "place"]);
    let reqs = s.recorded();
    assert_eq!(reqs.len(), 2);
    for r in &reqs {
        assert_eq!(r.method, "POST");
        assert_eq!(r.path, "/v1/chat/completions");
        assert_eq!(r.header("authorization"), Some("Bearer sk-test-T1-5ecret-value"));
        let v = r.json().unwrap();
        assert_eq!(v["model"], "gpt-4o");
        assert_eq!(v["messages"][0]["role"], "system");
        assert!(v["messages"][0]["content"].as_str().unwrap().contains("\"question\""));
        assert_eq!(v["response_format"]["type"], "json_schema");
        assert_eq!(v["response_format"]["json_schema"]["strict"], true);
        assert_eq!(v["response_format"]["json_schema"]["schema"], plan_json_schema());
        let (text, urls) = openai_user(r);
        assert!(text.contains(TASK) && text.contains("name: \"place\""), "library and task in every request");
        assert_eq!(urls.len(), 1);
        assert!(urls[0].starts_with("data:image/jpeg;base64,/9j/"));
    }
    let (retry_text, _) = openai_user(&reqs[1]);
    assert!(retry_text.contains("Your previous reply was rejected: the reply is not valid JSON"), "{retry_text}");
    assert!(!openai_user(&reqs[0]).0.contains("rejected"));
    // Transcript: request, reply(rejected), request, reply(accepted), plan — and no key anywhere.
    let events: Vec<&str> = o.transcript.iter().map(|e| e["event"].as_str().unwrap()).collect();
    assert_eq!(events, vec!["vlm_request", "vlm_reply", "vlm_request", "vlm_reply", "plan"]);
    assert_eq!(o.transcript[1]["accepted"], false);
    assert!(!serde_json::to_string(&o.transcript).unwrap().contains("5ecret"));
}

#[test]
fn no_auth_header_when_key_unset() {
    let s = serve(&["openai/plan_pick_place.json", "gemini/plan_pick_place.json"]);
    let c = cfg(&s, "RT_VLM_UNSET_KEY_VARIABLE");
    assert_eq!(planner(openai(&c)).plan(TASK, &[scene()]).unwrap().attempts, 1);
    assert_eq!(planner(gemini(&c)).plan(TASK, &[scene()]).unwrap().attempts, 1);
    let reqs = s.recorded();
    assert_eq!(reqs[0].header("authorization"), None);
    assert_eq!(reqs[1].header("x-goog-api-key"), None);
    assert_eq!(reqs[1].header("authorization"), None);
}

#[test]
fn place_before_pick_is_rejected_and_reprompted_with_the_reason() {
    let s = serve(&["openai/plan_place_before_pick.json", "openai/plan_pick_place.json"]);
    let o = planner(openai(&cfg(&s, "RT_VLM_UNSET"))).plan(TASK, &[scene()]).unwrap();
    assert_eq!(o.attempts, 2);
    assert_eq!(skills(&o.plan), vec!["pick", "place"]);
    let reqs = s.recorded();
    let (t, urls) = openai_user(&reqs[1]);
    assert!(t.contains("rejected: step 1 (`place`) needs `holding(obj)`"), "{t}");
    assert!(t.contains("it is made true only by `pick`"), "{t}");
    assert_eq!(urls.len(), 1, "the retry re-sends the image");
    assert_eq!(o.transcript[1]["reason"].as_str().unwrap().split(" (").next().unwrap(), "step 1");
}

#[test]
fn unknown_skill_and_missing_question_are_reprompted() {
    let s = serve(&["openai/plan_unknown_skill.json", "openai/plan_missing_question.json", "openai/plan_pick_place.json"]);
    let o = planner(openai(&cfg(&s, "RT_VLM_UNSET"))).plan(TASK, &[scene()]).unwrap();
    assert_eq!(o.attempts, 3);
    let reqs = s.recorded();
    assert!(openai_user(&reqs[1]).0.contains("rejected: step 2: unknown skill `throw`; the library has only: pick, place, push"));
    assert!(openai_user(&reqs[2]).0.contains("rejected: step 2: field `question` is missing"));
}

#[test]
fn gives_up_after_max_attempts() {
    let s = FixtureServer::start(0, vec![fx("openai/plan_place_before_pick.json")], Replay::Last).unwrap();
    let e = planner(openai(&cfg(&s, "RT_VLM_UNSET"))).plan(TASK, &[scene()]).unwrap_err();
    match &e {
        PlannerError::Rejected { attempts, last_reason, transcript } => {
            assert_eq!(*attempts, 3);
            assert!(last_reason.starts_with("step 1 (`place`)"));
            assert_eq!(transcript.len(), 6);
        }
        other => panic!("{other}"),
    }
    assert_eq!(s.recorded().len(), 3);
    assert!(e.to_string().contains("after 3 attempts"));
}

#[test]
fn refusal_is_an_error_with_its_text_and_reprompted() {
    let s = serve(&["openai/refusal.json", "openai/plan_pick_place.json"]);
    let o = planner(openai(&cfg(&s, "RT_VLM_UNSET"))).plan(TASK, &[scene()]).unwrap();
    assert_eq!(o.attempts, 2);
    assert!(o.transcript[1]["reason"].as_str().unwrap().contains("the model refused: I'm sorry, I can't help with that request."));
    // Directly: the backend error carries the text.
    let s = serve(&["openai/refusal.json"]);
    let c = cfg(&s, "RT_VLM_UNSET");
    let e = ask_verdict(openai(&c).as_ref(), "Is the bag held?", &[scene()]).unwrap_err();
    assert!(matches!(&e, VlmError::Refusal { text, .. } if text == "I'm sorry, I can't help with that request."), "{e}");
}

#[test]
fn http_429_honours_retry_after() {
    let s = serve(&["openai/rate_limited_429.json", "openai/verdict_completed.json"]);
    let c = cfg(&s, "RT_VLM_UNSET");
    let t0 = Instant::now();
    let v = ask_verdict(openai(&c).as_ref(), "Is the bag held?", &[scene()]).unwrap();
    let waited_s = t0.elapsed().as_secs_f64();
    assert_eq!(v.verdict, Verdict::Completed);
    assert_eq!(v.event["http_tries"], 2);
    assert!(waited_s >= 0.95, "Retry-After: 1 honoured (backoff alone would be 10 ms): {waited_s}");
    assert_eq!(s.recorded().len(), 2);
}

#[test]
fn http_500_retried_then_bounded() {
    let s = serve(&["openai/server_error_500.json", "openai/verdict_in_progress.json"]);
    let c = cfg(&s, "RT_VLM_UNSET");
    let v = ask_verdict(openai(&c).as_ref(), "Is the bag held?", &[scene()]).unwrap();
    assert_eq!((v.verdict, v.event["http_tries"].as_u64()), (Verdict::InProgress, Some(2)));

    let s = FixtureServer::start(0, vec![fx("gemini/server_error_500.json")], Replay::Last).unwrap();
    let c = cfg(&s, "RT_VLM_UNSET");
    let e = ask_verdict(gemini(&c).as_ref(), "Is the bag held?", &[scene()]).unwrap_err();
    assert!(matches!(e, VlmError::Http { status: 500, tries: 3, .. }), "{e}");
    assert_eq!(s.recorded().len(), 3, "1 try + max_retries 2");
}

#[test]
fn http_401_is_not_retried() {
    let s = serve(&["openai/unauthorized_401.json", "openai/plan_pick_place.json"]);
    let e = planner(openai(&cfg(&s, "RT_VLM_UNSET"))).plan(TASK, &[scene()]).unwrap_err();
    match &e {
        PlannerError::Backend { attempt: 1, source: VlmError::Http { status: 401, tries: 1, body_excerpt, .. }, .. } => {
            assert!(body_excerpt.contains("Incorrect API key provided"))
        }
        other => panic!("{other}"),
    }
    assert_eq!(s.recorded().len(), 1);
}

#[test]
fn timeout_is_retried_and_bounded() {
    let s = serve(&["openai/timeout.json", "openai/plan_pick_place.json"]);
    let o = planner(openai(&cfg(&s, "RT_VLM_UNSET"))).plan(TASK, &[scene()]).unwrap();
    assert_eq!(o.attempts, 1, "a timeout is an HTTP retry, not a planner attempt");
    // Two tries: the first gave up at the 400 ms timeout instead of waiting for the 1500 ms reply (which
    // would have been a success in one try). No wall-clock bound: this VM's steal time makes those flake.
    assert_eq!(o.transcript[1]["http_tries"], 2);

    let s = FixtureServer::start(0, vec![fx("gemini/timeout.json")], Replay::Last).unwrap();
    let mut c = cfg(&s, "RT_VLM_UNSET");
    c.http.max_retries = 1;
    let e = ask_verdict(gemini(&c).as_ref(), "Is the bag held?", &[scene()]).unwrap_err();
    assert!(matches!(e, VlmError::Timeout { timeout_ms: 400, tries: 2, .. }), "{e}");
}

#[test]
fn malformed_http_body_is_reprompted() {
    let s = serve(&["openai/malformed_body.json", "openai/plan_pick_place.json"]);
    let o = planner(openai(&cfg(&s, "RT_VLM_UNSET"))).plan(TASK, &[scene()]).unwrap();
    assert_eq!(o.attempts, 2);
    assert!(o.transcript[1]["reason"].as_str().unwrap().contains("not in the openai wire format: body is not JSON"));
}

#[test]
fn gemini_plan_retries_after_malformed_reply() {
    std::env::set_var("RT_VLM_T2_KEY", "AIza-test-T2-5ecret-value");
    let s = serve(&["gemini/malformed_content.json", "gemini/blocked.json", "gemini/plan_pick_place.json"]);
    let o = planner(gemini(&cfg(&s, "RT_VLM_T2_KEY"))).plan(TASK, &[scene(), scene()]).unwrap();
    assert_eq!(o.attempts, 3);
    assert_eq!(skills(&o.plan), vec!["pick", "place"]);
    assert!(o.transcript[3]["reason"].as_str().unwrap().contains("the model refused: prompt blocked (SAFETY)"));
    let reqs = s.recorded();
    assert_eq!(reqs.len(), 3);
    for r in &reqs {
        assert_eq!(r.path, "/v1beta/models/gemini-2.5-flash-lite:generateContent");
        assert_eq!(r.header("x-goog-api-key"), Some("AIza-test-T2-5ecret-value"));
        assert_eq!(r.header("authorization"), None);
        let v = r.json().unwrap();
        assert_eq!(v["generationConfig"]["responseMimeType"], "application/json");
        assert_eq!(v["generationConfig"]["responseSchema"], plan_gemini_schema());
        assert!(v["system_instruction"]["parts"][0]["text"].as_str().unwrap().contains("video"));
        let parts = v["contents"][0]["parts"].as_array().unwrap();
        assert!(parts[0]["text"].as_str().unwrap().contains(TASK));
        let imgs: Vec<&Value> = parts.iter().filter(|p| p.get("inline_data").is_some()).collect();
        assert_eq!(imgs.len(), 2, "both images in every request");
        for i in imgs {
            assert_eq!(i["inline_data"]["mime_type"], "image/jpeg");
            assert!(i["inline_data"]["data"].as_str().unwrap().starts_with("/9j/"));
        }
    }
    assert!(reqs[1].json().unwrap()["contents"][0]["parts"][0]["text"].as_str().unwrap().contains("rejected: the reply is not valid JSON"));
}

#[test]
fn verdicts_in_both_formats_with_enum_schema() {
    let s = serve(&["openai/verdict_completed.json", "gemini/verdict_failed.json"]);
    let c = cfg(&s, "RT_VLM_UNSET");
    let frames: Vec<Jpeg> = (0..12).map(|_| scene()).collect();
    let v = ask_verdict(openai(&c).as_ref(), "Has the robot picked up the bag?", &frames).unwrap();
    assert_eq!(v.verdict, Verdict::Completed);
    assert_eq!(v.reason, "The bag is held clear of the box in the last frames.");
    assert!(v.latency_ms > 0.0 && v.latency_ms < 1000.0);
    assert_eq!(v.event["frames"], 12);
    let g = ask_verdict(gemini(&c).as_ref(), "Has the robot picked up the bag?", &frames).unwrap();
    assert_eq!(g.verdict, Verdict::Failed);
    let reqs = s.recorded();
    let o = reqs[0].json().unwrap();
    assert_eq!(o["response_format"]["json_schema"]["schema"], verdict_schema().json_schema);
    assert_eq!(
        o["response_format"]["json_schema"]["schema"]["properties"]["verdict"]["enum"],
        serde_json::json!(["completed", "in_progress", "failed"])
    );
    assert_eq!(openai_user(&reqs[0]).1.len(), 12);
    let gq = reqs[1].json().unwrap();
    assert_eq!(
        gq["generationConfig"]["responseSchema"]["properties"]["verdict"]["enum"],
        serde_json::json!(["completed", "in_progress", "failed"])
    );
    assert_eq!(gq["contents"][0]["parts"].as_array().unwrap().len(), 13);
}

#[test]
fn key_echoed_by_a_server_is_redacted_from_errors() {
    std::env::set_var("RT_VLM_T3_KEY", "sk-test-T3-5ecret-value");
    let echo = FixtureReply::json(400, &serde_json::json!({"error": {"message": "bad key sk-test-T3-5ecret-value"}}));
    let s = FixtureServer::start(0, vec![echo], Replay::Last).unwrap();
    let c = cfg(&s, "RT_VLM_T3_KEY");
    let e = planner(openai(&c)).plan(TASK, &[scene()]).unwrap_err();
    let text = format!("{e} {:?} {}", e, serde_json::to_string(e.transcript()).unwrap());
    assert!(text.contains("HTTP 400") && text.contains("[redacted]"), "{text}");
    assert!(!text.contains("5ecret"), "{text}");
}
