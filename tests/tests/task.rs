//! The top layer live: the supervisor's planner, monitor and skill selector drive the skill layer of a
//! running pipeline (vlm-hit-g1, lockstep, head cameras) against a local HTTP server replaying
//! hand-written OpenAI / Gemini replies (services/top/vlm/tests/fixtures/README.md). They check the plan
//! retry, the step sequence and timing, what each request carried (images, the rejection reason, the
//! key), the events in the run folder and the recording, replanning after `failed`, the step timeout,
//! and that the API key appears nowhere in the run folder or the MCAP.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use rt_tests::{root, start_raw, summary_of, tmp};
use rt_vlm::fixture::{FixtureReply, FixtureServer, RecordedRequest, Replay};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;

const KEY: &str = "sk-g1rt-e2e-SECRET-7f3a9c1d2e";

fn fx(rel: &str) -> FixtureReply {
    FixtureReply::load(&root().join("services/top/vlm/tests/fixtures").join(rel)).unwrap()
}

/// `scripts/start vlm-hit-g1` with both backends on `server`, the key in the environment.
fn run_task(backend: &str, server: &FixtureServer, extra: &[&str], record: &Path) -> Value {
    let url_key = if backend == "openai" { "task.openai_base_url" } else { "task.gemini_base_url" };
    let url = if backend == "openai" { server.openai_base_url() } else { server.gemini_base_url() };
    let mut args: Vec<String> = vec![
        "vlm-hit-g1".into(),
        "--duration".into(),
        "10".into(),
        "--record".into(),
        record.display().to_string(),
        "--set".into(),
        format!("task.planner_backend={backend}"),
        "--set".into(),
        format!("task.monitor_backend={backend}"),
        "--set".into(),
        format!("{url_key}=\"{url}\""),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let env_key = if backend == "openai" { "OPENAI_API_KEY" } else { "GEMINI_API_KEY" };
    let out = Command::new(root().join("scripts/start")).args(&args).env(env_key, KEY).current_dir(root()).output().expect("scripts/start");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "scripts/start {args:?} failed:\n{stderr}");
    eprintln!("{}", stderr.lines().filter(|l| l.contains("task:")).collect::<Vec<_>>().join("\n"));
    summary_of(&out.stdout).unwrap_or_else(|| panic!("no summary; stderr:\n{stderr}"))
}

fn images_in(r: &RecordedRequest) -> usize {
    let b = r.json().unwrap();
    if let Some(msgs) = b["messages"].as_array() {
        msgs.iter().filter_map(|m| m["content"].as_array()).flatten().filter(|c| c["type"] == "image_url").count()
    } else {
        b["contents"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|c| c["parts"].as_array().unwrap())
            .filter(|p| p.get("inline_data").is_some())
            .count()
    }
}

fn text_of(r: &RecordedRequest) -> String {
    String::from_utf8_lossy(&r.body).into_owned()
}

fn events(run_dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(run_dir.join("events.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// `/supervisor/events` of a recording: (message timestamp ns = sim time, the event JSON).
fn mcap_events(mcap: &Path) -> Vec<(u64, Value)> {
    let out = Command::new(root().join("target/release/rt-mcap")).arg("topic").arg(mcap).arg("/supervisor/events").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap();
            let ev =
                serde_json::from_str(v["message"].as_str().expect("foxglove.Log message")).expect("each event message is one JSON object");
            (v["timestamp_ns"].as_u64().unwrap_or(0), ev)
        })
        .collect()
}

/// Every file under `dir` (and the MCAP) searched for `needle`, bytes.
fn files_containing(paths: &[PathBuf], needle: &str) -> (usize, Vec<String>) {
    let mut n = 0;
    let mut hits = Vec::new();
    let mut stack: Vec<PathBuf> = paths.to_vec();
    while let Some(p) = stack.pop() {
        if p.is_dir() {
            stack.extend(std::fs::read_dir(&p).unwrap().filter_map(|e| e.ok().map(|e| e.path())));
        } else if let Ok(b) = std::fs::read(&p) {
            n += 1;
            if b.windows(needle.len()).any(|w| w == needle.as_bytes()) {
                hits.push(p.display().to_string());
            }
        }
    }
    (n, hits)
}

fn step(s: &Value, i: usize) -> (&str, &str, f64) {
    let st = &s["task"]["steps"][i];
    (st["skill"].as_str().unwrap(), st["verdict"].as_str().unwrap(), st["duration_s"].as_f64().unwrap_or(f64::NAN))
}

#[test]
fn the_top_layer_plans_switches_skills_and_monitors_against_a_local_openai_server() {
    let replies = [
        "openai/malformed_content.json",
        "openai/plan_pick_place.json",
        "openai/verdict_in_progress.json",
        "openai/verdict_completed.json",
        "openai/verdict_in_progress.json",
        "openai/verdict_completed.json",
    ];
    let server = FixtureServer::start(0, replies.iter().map(|r| fx(r)).collect(), Replay::Exhausted).unwrap();
    let mcap = tmp("task_openai.mcap");
    let s = run_task("openai", &server, &[], &mcap);
    let t = &s["task"];
    eprintln!("task: {}", serde_json::to_string(&t["steps"]).unwrap());
    // vlm-hit-g1 has no ground truth (no scene, no goal): the monitor says done, but that is never a success.
    assert_eq!(t["monitor_success"], true, "{t}");
    assert_eq!((t["success"].clone(), t["judged_by_ground_truth"].clone()), (json!(false), json!(false)), "{t}");
    assert_eq!(t["plans"], 1);
    assert_eq!(t["replans"], 0);
    assert_eq!(s["fell"], false);
    // The plan: pick → place, after a malformed first reply.
    let skills: Vec<&str> = t["plan"].as_array().unwrap().iter().map(|p| p["skill_name"].as_str().unwrap()).collect();
    assert_eq!(skills, ["pick", "place"]);
    // Planned at 1.0 s; each step: in_progress at +1 s, completed at +2 s (1 Hz monitor, sim time).
    assert_eq!(step(&s, 0), ("pick", "completed", 2.0));
    assert_eq!(step(&s, 1), ("place", "completed", 2.0));
    assert_eq!(t["steps"][0]["started_s"], 1.0);
    // The skill layer got a SET_SKILL per step and one `none` at the end.
    assert_eq!(s["hit"]["switches"], 3, "{}", s["hit"]);

    let reqs = server.recorded();
    assert_eq!(reqs.len(), 6, "2 plan requests + 4 verdict requests");
    for r in &reqs {
        assert_eq!(r.path, "/v1/chat/completions");
        assert_eq!(r.header("authorization"), Some(format!("Bearer {KEY}").as_str()), "the key from OPENAI_API_KEY is sent");
    }
    // Each plan request is complete (image included); the retry carries the rejection reason.
    assert_eq!(images_in(&reqs[0]), 1);
    assert_eq!(images_in(&reqs[1]), 1);
    assert!(
        !text_of(&reqs[0]).contains("was rejected") && text_of(&reqs[1]).contains("rejected"),
        "{}",
        &text_of(&reqs[1])[..400.min(reqs[1].body.len())]
    );
    // Verdicts on 10–15 frames sampled from the last 1.5 s of the live left camera.
    for r in &reqs[2..] {
        let n = images_in(r);
        assert!((10..=15).contains(&n), "verdict request with {n} frames");
        assert_eq!(r.json().unwrap()["response_format"]["json_schema"]["name"], "skill_verdict");
    }

    // Events: the run folder holds every one whole; the recording the same sequence, each one JSON object.
    let run_dir = PathBuf::from(s["run_dir"].as_str().unwrap());
    let ev = events(&run_dir);
    let kinds: Vec<&str> = ev.iter().map(|e| e["event"].as_str().unwrap()).collect();
    for k in ["vlm_request", "vlm_reply", "plan", "step_start", "verdict", "step_end", "task_end"] {
        assert!(kinds.contains(&k), "no `{k}` event in {kinds:?}");
    }
    assert_eq!(kinds.iter().filter(|k| **k == "verdict").count(), 4);
    assert_eq!(kinds.iter().filter(|k| **k == "vlm_request").count(), 2);
    for v in ev.iter().filter(|e| e["event"] == "verdict") {
        assert!(v["latency_ms"].as_f64().unwrap() > 0.0);
        assert!(v["frames"].as_u64().unwrap() >= 10);
    }
    let rec = mcap_events(&mcap);
    let rec_kinds: Vec<&str> = rec.iter().map(|(_, e)| e["event"].as_str().unwrap()).collect();
    // Each decision's message is stamped with its sim time.
    for (ts, e) in rec.iter().filter(|(_, e)| e["event"] == "verdict" || e["event"] == "step_start") {
        assert_eq!(*ts, (e["sim_time_s"].as_f64().unwrap() * 1e9).round() as u64, "{e}");
    }
    // The skill layer's q_ref is recorded at 25 Hz (the expert's actions in a demonstration).
    let out = Command::new(root().join("target/release/rt-mcap")).arg("info").arg(&mcap).output().unwrap();
    let info: Value = serde_json::from_slice(&out.stdout).unwrap();
    let q_refs = info["topics"]["/hit/q_ref"]["messages"].as_f64().unwrap();
    let sim_s = s["sim_time_s"].as_f64().unwrap();
    assert!((q_refs - 25.0 * sim_s).abs() <= 2.0, "{q_refs} /hit/q_ref messages in {sim_s} s");
    for k in ["vlm_request", "plan", "step_start", "verdict", "step_end", "task_end"] {
        assert_eq!(
            rec_kinds.iter().filter(|x| **x == k).count(),
            kinds.iter().filter(|x| **x == k).count(),
            "`{k}` events: run folder vs MCAP"
        );
    }

    // The key appears nowhere in the run folder or the recording (it was in play: every request had it).
    let (searched, hits) = files_containing(&[run_dir.clone(), mcap.clone()], KEY);
    eprintln!("key search: {searched} files (run folder + MCAP), {} containing the key", hits.len());
    assert!(searched >= 5, "searched only {searched} files");
    assert!(hits.is_empty(), "the API key was written to {hits:?}");
}

#[test]
fn the_top_layer_speaks_gemini_and_replans_after_failed_then_times_out() {
    // failed → replan; the second plan's first step never completes: timeout (3 s) → no replans left.
    let replies = [
        "gemini/plan_pick_place.json",
        "gemini/verdict_failed.json",
        "gemini/server_error_500.json",
        "gemini/plan_pick_place.json",
        "gemini/verdict_in_progress.json",
    ];
    let server = FixtureServer::start(0, replies.iter().map(|r| fx(r)).collect(), Replay::Last).unwrap();
    let mcap = tmp("task_gemini.mcap");
    let s = run_task("gemini", &server, &["--set", "task.max_replans=1", "--set", "task.step_timeout_s=3.0"], &mcap);
    let t = &s["task"];
    eprintln!("task: {}", serde_json::to_string(&t["steps"]).unwrap());
    assert_eq!(t["success"], false, "{t}");
    assert_eq!(t["plans"], 2);
    assert_eq!(t["replans"], 1);
    assert_eq!(t["failure"], "skill");
    assert!(
        t["reason"].as_str().unwrap().contains("timed out") && t["reason"].as_str().unwrap().contains("no replans left"),
        "{}",
        t["reason"]
    );
    assert_eq!(step(&s, 0), ("pick", "failed", 1.0));
    let (skill, verdict, d) = step(&s, 1);
    assert_eq!((skill, verdict), ("pick", "timeout"));
    assert!(d > 3.0 && d <= 4.0, "timed out after {d} s");
    assert_eq!(t["steps"][1]["plan"], 2);
    let reqs = server.recorded();
    assert!(reqs.iter().all(|r| r.path.contains(":generateContent") && r.header("x-goog-api-key") == Some(KEY)));
    // The replan is a complete request from the current image; the 500 before it was retried.
    let plan_reqs: Vec<&RecordedRequest> = reqs.iter().filter(|r| text_of(r).contains("\"plan\"")).collect();
    assert!(plan_reqs.len() >= 3, "first plan + the replan and its retry after 500: {}", plan_reqs.len());
    assert!(plan_reqs.iter().all(|r| images_in(r) == 1));
    let run_dir = PathBuf::from(s["run_dir"].as_str().unwrap());
    let ev = events(&run_dir);
    let replan: Vec<&Value> = ev.iter().filter(|e| e["event"] == "replan").collect();
    assert_eq!(replan.len(), 1);
    assert!(replan[0]["reason"].as_str().unwrap().contains("failed"));
    let (_, hits) = files_containing(&[run_dir, mcap], KEY);
    assert!(hits.is_empty(), "the API key was written to {hits:?}");
}

/// task-g1 with the oracle (privileged checks on the task scene), every skill the tiny plumbing model
/// (it does none of them), and a monitor that always answers `completed` early: each premature
/// completion is counted as such (ground truth `in_progress`), place then fails by ground truth and the
/// selector replans from the sim's state; the failure is put down to the monitor; and two runs with the
/// same seed take the same decisions at the same sim times. 10 s: the replan waits task-g1's
/// `replan_settle_s` (1.5 s) before the second plan, whose place must fail before the run ends.
#[test]
fn task_g1_oracle_premature_completions_are_monitor_failures_and_runs_repeat() {
    let args = [
        "task-g1",
        "--duration",
        "10",
        "--set",
        "task.oracle_premature_rate=1.0",
        "--set",
        "task.max_replans=1",
        "--set",
        "hit.skills=[{ name = \"tiny\", model = \"config/skills/hit_tiny.onnx\" }]",
        "--set",
        "task.skill_map={ push = \"tiny\", pick = \"tiny\", place = \"tiny\" }",
    ];
    let run = || {
        let out = start_raw(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        summary_of(&out.stdout).unwrap()
    };
    let a = run();
    let t = &a["task"];
    eprintln!("task: {}", serde_json::to_string(&t["steps"]).unwrap());
    assert_eq!(t["planner_backend"], "oracle");
    assert_eq!(t["success"], false);
    assert_eq!(t["failure"], "monitor");
    assert_eq!(t["plans"], 2);
    let got: Vec<(&str, &str, &str)> = t["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (s["skill"].as_str().unwrap(), s["verdict"].as_str().unwrap(), s["ground_truth"].as_str().unwrap()))
        .collect();
    let one = [("push", "completed", "in_progress"), ("pick", "completed", "in_progress"), ("place", "failed", "failed")];
    assert_eq!(got, [one, one].concat());
    assert_eq!(t["premature_verdicts"], 4);
    assert_eq!(a["fell"], false);
    // The oracle's events say it used privileged state.
    let ev = events(Path::new(a["run_dir"].as_str().unwrap()));
    assert!(ev.iter().filter(|e| e["event"] == "verdict").all(|e| e["privileged_state"] == true));
    // Same seed, same decisions at the same sim times.
    let b = run();
    let decisions = |s: &Value| -> Vec<(String, String)> {
        events(Path::new(s["run_dir"].as_str().unwrap()))
            .iter()
            .filter(|e| e["event"] == "verdict" || e["event"] == "step_start")
            .map(|e| (e["sim_time_s"].to_string(), e["verdict"].as_str().or(e["skill"].as_str()).unwrap_or("").to_string()))
            .collect()
    };
    assert_eq!(b["task"]["steps"], a["task"]["steps"]);
    assert_eq!(decisions(&b), decisions(&a));
    assert!(decisions(&a).len() >= 12);
}
