//! Runs the bench harness briefly (a few hundred samples per IPC case, two short pd_loop rows'
//! worth of every row) into a temporary folder and checks the JSON is complete and sane. Never
//! asserts on speed.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn out_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rt-bench-test-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn bench(args: &[&str], out: &Path) -> std::process::Output {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    Command::new(env!("CARGO_BIN_EXE_rt-bench"))
        .arg("run")
        .args(args)
        .args(["--out", out.to_str().unwrap(), "--root", root.to_str().unwrap()])
        .output()
        .expect("run rt-bench")
}

fn u(v: &Value, k: &str) -> u64 {
    v[k].as_u64().unwrap_or_else(|| panic!("{k} missing or not an integer in {v}"))
}

#[test]
fn ipc_and_pd_loop_json_is_complete_and_sane() {
    let out = out_dir("all");
    let o = bench(&["--only", "ipc,pd_loop", "--ipc-samples", "300", "--pd-seconds", "0.5"], &out);
    assert!(o.status.success(), "rt-bench failed: {}", String::from_utf8_lossy(&o.stderr));
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(out.join("latest.json")).unwrap()).unwrap();

    // machine
    assert!(u(&doc["machine"], "cpus") >= 1);
    assert!(!doc["machine"]["kernel"].as_str().unwrap().is_empty());
    assert!(doc["machine"]["git"].is_string());

    // ipc: every transport for both payloads, ordered percentiles, counts and sizes as asked
    let rows = doc["ipc"].as_array().unwrap();
    assert_eq!(rows.len(), 10, "{rows:?}");
    for p in ["joint_targets", "frame_pair"] {
        for t in ["iceoryx2", "iceoryx2_event", "uds", "tcp", "crossbeam"] {
            let r = rows.iter().find(|r| r["transport"] == t && r["payload"] == p).unwrap_or_else(|| panic!("{t} {p} missing"));
            assert!(r.get("error").is_none(), "{t} {p}: {r}");
            assert_eq!(u(r, "samples"), 300, "{t} {p}");
            let bytes = if p == "joint_targets" { core::mem::size_of::<shared_types::JointTargets>() as u64 } else { 1_843_200 };
            assert_eq!(u(r, "bytes"), bytes, "{t} {p}");
            let q = [u(r, "p50_ns"), u(r, "p90_ns"), u(r, "p99_ns"), u(r, "p999_ns"), u(r, "max_ns")];
            assert!(q[0] > 0, "{t} {p}: zero p50");
            assert!(q.windows(2).all(|w| w[0] <= w[1]), "{t} {p}: percentiles out of order {q:?}");
        }
    }

    // pd_loop: 8 rows, every combination, sane
    let rows = doc["pd_loop"].as_array().unwrap();
    assert_eq!(rows.len(), 8);
    for timing in ["absolute", "relative"] {
        for sched in ["fifo", "other"] {
            for load in ["none", "cpu"] {
                let r = rows
                    .iter()
                    .find(|r| r["timing"] == timing && r["sched"] == sched && r["load"] == load)
                    .unwrap_or_else(|| panic!("{timing} {sched} {load} missing"));
                assert!(r.get("error").is_none(), "{r}");
                let skipped = r["skipped"].as_bool().unwrap();
                if skipped {
                    assert_eq!(sched, "fifo", "only SCHED_FIFO rows may be skipped");
                    // Nothing measured: null figures, never 0.
                    for k in ["samples", "p50_ns", "p99_ns", "max_ns", "missed"] {
                        assert!(r[k].is_null(), "skipped row with {k} = {}: {r}", r[k]);
                    }
                    continue;
                }
                u(r, "missed");
                // 0.5 s at 200 Hz: 100 ticks, the first after warm-up has no period yet.
                assert!((95..=101).contains(&u(r, "samples")), "{r}");
                assert!(u(r, "p50_ns") <= u(r, "p99_ns") && u(r, "p99_ns") <= u(r, "max_ns"), "{r}");
            }
        }
    }

    // the other sections keep the layout
    for k in ["pipeline", "camera", "hit", "monitor"] {
        assert!(doc.get(k).is_some(), "{k} missing");
    }
    assert!(doc["camera"].is_array() && doc["monitor"].is_array());
    let md = std::fs::read_to_string(out.join("latest.md")).unwrap();
    assert!(md.contains("## IPC one-way latency") && md.contains("## PD loop") && md.contains("## Acceptance"));

    // --only monitor replaces just that section: oracle, openai, gemini rows with samples
    let o = bench(&["--only", "monitor", "--quick"], &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let docm: Value = serde_json::from_str(&std::fs::read_to_string(out.join("latest.json")).unwrap()).unwrap();
    assert_eq!(docm["ipc"], doc["ipc"]);
    let rows = docm["monitor"].as_array().unwrap();
    for b in ["oracle", "openai", "gemini"] {
        let r = rows.iter().find(|r| r["backend"] == b).unwrap_or_else(|| panic!("{b} row missing: {rows:?}"));
        assert!(u(r, "samples") > 0 && r["p50_ms"].as_f64().unwrap() <= r["p95_ms"].as_f64().unwrap(), "{r}");
    }

    // --only pd_loop replaces just that section and keeps ipc
    let o = bench(&["--only", "pd_loop", "--pd-seconds", "0.2"], &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc2: Value = serde_json::from_str(&std::fs::read_to_string(out.join("latest.json")).unwrap()).unwrap();
    assert_eq!(doc2["ipc"], doc["ipc"]);
    assert_ne!(doc2["pd_loop"], doc["pd_loop"]);
    let _ = std::fs::remove_dir_all(&out);
}
