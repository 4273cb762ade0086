//! The real `rt-vlm` binary against the real `rt-vlm fixture-server` (the acceptance commands), plus the
//! oracle and failure exits. The API key given in the environment must never appear in any output.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_rt-vlm");
const TASK: &str = "Pick up the bag and place it down on the white table.";
const KEY: &str = "sk-e2e-DO-NOT-LEAK-4f1c9a";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../..")
}
fn fixture(rel: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(rel).display().to_string()
}

struct Server {
    child: Child,
    port: u16,
    log: PathBuf,
}
impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn server(replies: &[&str], tag: &str) -> Server {
    let log = std::env::temp_dir().join(format!("rt-vlm-e2e-{}-{tag}.jsonl", std::process::id()));
    let _ = std::fs::remove_file(&log);
    let mut cmd = Command::new(BIN);
    cmd.args(["fixture-server", "--port", "0", "--log"]).arg(&log);
    for r in replies {
        cmd.arg("--replies").arg(fixture(r));
    }
    let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::null()).spawn().unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let v: Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("fixture-server said {line:?}: {e}"));
    Server { child, port: v["port"].as_u64().unwrap() as u16, log }
}

struct Out {
    ok: bool,
    last: Value,
    stderr: String,
    stdout: String,
}

fn vlm(args: &[&str]) -> Out {
    let o = Command::new(BIN).args(args).env("G1RT_ROOT", root()).env("OPENAI_API_KEY", KEY).env("GEMINI_API_KEY", KEY).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    let last = stdout.lines().last().and_then(|l| serde_json::from_str(l).ok()).unwrap_or(Value::Null);
    assert!(!stdout.contains(KEY) && !stderr.contains(KEY), "key leaked:\n{stdout}\n{stderr}");
    Out { ok: o.status.success(), last, stderr, stdout }
}

fn log_lines(s: &Server) -> Vec<Value> {
    // The server writes its log shortly after answering.
    for _ in 0..50 {
        if let Ok(t) = std::fs::read_to_string(&s.log) {
            let v: Vec<Value> = t.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
            if !v.is_empty() {
                std::thread::sleep(std::time::Duration::from_millis(60));
                let t = std::fs::read_to_string(&s.log).unwrap();
                assert!(!t.contains(KEY), "key in the fixture server's log");
                return t.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    panic!("no fixture-server log at {}", s.log.display());
}

fn plan_skills(v: &Value) -> Vec<String> {
    v["plan"].as_array().unwrap().iter().map(|s| s["skill_name"].as_str().unwrap().to_string()).collect()
}

#[test]
fn acceptance_openai_malformed_then_pick_place() {
    let s = server(&["openai/malformed_content.json", "openai/plan_pick_place.json"], "openai");
    let url = format!("http://127.0.0.1:{}/v1", s.port);
    let o = vlm(&["plan", "--task", TASK, "--image", &fixture("scene.png"), "--backend", "openai", "--base-url", &url]);
    assert!(o.ok, "{}", o.stderr);
    assert_eq!(o.last["attempts"], 2, "{}", o.stdout);
    assert_eq!(plan_skills(&o.last), vec!["pick", "place"]);
    assert_eq!(o.last.as_object().unwrap().len(), 2, "exactly plan + attempts");
    assert!(o.stderr.contains("attempt 1 rejected: the reply is not valid JSON"), "{}", o.stderr);
    let log = log_lines(&s);
    assert_eq!(log.len(), 2);
    for r in &log {
        assert_eq!(r["path"], "/v1/chat/completions");
        assert!(r["headers"]["authorization"].as_str().unwrap().starts_with("[redacted"));
        assert!(r["body"]["messages"][1]["content"][1]["image_url"]["url"].as_str().unwrap().starts_with("data:image/jpeg;base64,"));
    }
}

#[test]
fn acceptance_gemini_malformed_then_pick_place() {
    let s = server(&["gemini/malformed_content.json", "gemini/plan_pick_place.json"], "gemini");
    let url = format!("http://127.0.0.1:{}", s.port);
    let o = vlm(&["plan", "--task", TASK, "--image", &fixture("scene.png"), "--backend", "gemini", "--base-url", &url]);
    assert!(o.ok, "{}", o.stderr);
    assert_eq!(o.last["attempts"], 2);
    assert_eq!(plan_skills(&o.last), vec!["pick", "place"]);
    let log = log_lines(&s);
    assert_eq!(log.len(), 2);
    for r in &log {
        assert!(r["path"].as_str().unwrap().ends_with(":generateContent"));
        assert!(r["headers"]["x-goog-api-key"].as_str().unwrap().starts_with("[redacted"));
        assert_eq!(r["body"]["contents"][0]["parts"][1]["inline_data"]["mime_type"], "image/jpeg");
    }
}

#[test]
fn acceptance_place_before_pick_rejected_and_reprompted() {
    let s = server(&["openai/plan_place_before_pick.json", "openai/plan_pick_place.json"], "invalid");
    let url = format!("http://127.0.0.1:{}/v1", s.port);
    let o = vlm(&["plan", "--task", TASK, "--image", &fixture("scene.png"), "--backend", "openai", "--base-url", &url]);
    assert!(o.ok, "{}", o.stderr);
    assert_eq!(o.last["attempts"], 2);
    assert!(o.stderr.contains("attempt 1 rejected: step 1 (`place`) needs `holding(obj)`"), "{}", o.stderr);
    let log = log_lines(&s);
    let retry_text = log[1]["body"]["messages"][1]["content"][0]["text"].as_str().unwrap();
    assert!(retry_text.contains("Your previous reply was rejected: step 1 (`place`) needs `holding(obj)`"));
}

#[test]
fn plan_failure_exits_nonzero_with_reason() {
    let s = server(&["openai/unauthorized_401.json"], "fail");
    let url = format!("http://127.0.0.1:{}/v1", s.port);
    let o = vlm(&["plan", "--task", TASK, "--image", &fixture("scene.png"), "--backend", "openai", "--base-url", &url]);
    assert!(!o.ok);
    assert!(o.stderr.contains("HTTP 401") && o.stderr.contains("Incorrect API key provided"), "{}", o.stderr);
    let o = vlm(&["plan", "--task", TASK, "--image", "/nonexistent.png", "--backend", "oracle"]);
    assert!(!o.ok && o.stderr.contains("/nonexistent.png"), "{}", o.stderr);
}

#[test]
fn oracle_plan_and_verdict() {
    let o = vlm(&["plan", "--task", TASK, "--image", &fixture("scene.png"), "--backend", "oracle", "--facts", &fixture("bag_facts.toml")]);
    assert!(o.ok, "{}", o.stderr);
    assert_eq!(o.last["attempts"], 1);
    assert_eq!(plan_skills(&o.last), vec!["pick", "place"]);
    assert!(o.stderr.contains("privileged"), "{}", o.stderr);
    let q_pick = o.last["plan"][0]["question"].as_str().unwrap().to_string();
    let q_place = o.last["plan"][1]["question"].as_str().unwrap().to_string();
    // frames_pick/predicates.toml: the bag is held.
    let v = vlm(&["verdict", "--question", &q_pick, "--frames", &fixture("frames_pick"), "--backend", "oracle"]);
    assert!(v.ok, "{}", v.stderr);
    assert_eq!(v.last["verdict"], "completed", "{}", v.stdout);
    assert!(v.last["latency_ms"].as_f64().unwrap() >= 0.0);
    assert!(v.stderr.contains("privileged simulator state"));
    let v = vlm(&["verdict", "--question", &q_place, "--frames", &fixture("frames_pick"), "--backend", "oracle"]);
    assert_eq!(v.last["verdict"], "in_progress", "{}", v.stdout);
    assert!(v.last["reason"].as_str().unwrap().contains("on(bag, white table)"));
}

#[test]
fn verdict_samples_at_most_15_frames() {
    let dir = std::env::temp_dir().join(format!("rt-vlm-e2e-frames-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for i in 0..30 {
        std::fs::copy(fixture("scene.png"), dir.join(format!("f{i:03}.png"))).unwrap();
    }
    let s = server(&["gemini/verdict_in_progress.json"], "verdict");
    let url = format!("http://127.0.0.1:{}", s.port);
    let v = vlm(&[
        "verdict",
        "--question",
        "Has the robot picked up the bag?",
        "--frames",
        dir.to_str().unwrap(),
        "--backend",
        "gemini",
        "--base-url",
        &url,
    ]);
    assert!(v.ok, "{}", v.stderr);
    assert_eq!(v.last["verdict"], "in_progress");
    assert_eq!(v.last["reason"], "The hand is still closing around the bag.");
    assert_eq!(v.last.as_object().unwrap().keys().cloned().collect::<Vec<_>>(), vec!["latency_ms", "reason", "verdict"]);
    assert!(v.stderr.contains("15 of 30 frame(s)"), "{}", v.stderr);
    let log = log_lines(&s);
    assert_eq!(log[0]["body"]["contents"][0]["parts"].as_array().unwrap().len(), 16, "question + 15 frames");
    let _ = std::fs::remove_dir_all(&dir);
}
