//! `rt-ctl` (behind `scripts/ctl`): talks to a running supervisor over iceoryx2.
//!
//! ```text
//! scripts/ctl [--run ID | --host robot|offboard] status | state | passive | soft_start | stand | engage | damp | resume |
//! swap SERVICE [--set K=V]… | cmd VX VY YAW_RATE | reset | skill NAME|none
//! ```
//! Prints exactly one JSON object on stdout; exit code non-zero when the request failed.
use rt_common::ipc;
use rt_common::time::monotonic_ns;
use rt_common::topics;
use shared_types::{CtlKind, CtlRequest, Payload};
use std::path::PathBuf;

fn fail(msg: &str) -> ! {
    eprintln!("ctl: {msg}");
    println!("{}", serde_json::json!({"ok": false, "error": msg}));
    std::process::exit(1);
}

fn root() -> PathBuf {
    std::env::var_os("G1RT_ROOT").map(PathBuf::from).unwrap_or_else(|| std::env::current_dir().expect("cwd"))
}

fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/cmdline")).map(|c| c.contains("rt-supervisor")).unwrap_or(false)
}

/// The most recently started supervisor that is still running (or the one of `--run`; with `--host`, the newest
/// of a two-host run's supervisors on that host).
fn find_run(want: Option<&str>, host: Option<&str>) -> Result<String, String> {
    let runs = root().join("runs");
    let mut best: Option<(std::time::SystemTime, String)> = None;
    for e in std::fs::read_dir(&runs).map_err(|e| format!("no runs folder {}: {e}", runs.display()))?.flatten() {
        let f = e.path().join("supervisor.json");
        let Ok(text) = std::fs::read_to_string(&f) else { continue };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else { continue };
        let id = v["run_id"].as_str().unwrap_or_default().to_string();
        let pid = v["pid"].as_u64().unwrap_or(0) as u32;
        if let Some(w) = want {
            if id == w {
                return if alive(pid) { Ok(id) } else { Err(format!("run {w}: its supervisor (pid {pid}) is not running")) };
            }
            continue;
        }
        if !alive(pid) || host.is_some_and(|h| v["host"].as_str() != Some(h)) {
            continue;
        }
        let t = std::fs::metadata(&f).and_then(|m| m.modified()).unwrap_or(std::time::UNIX_EPOCH);
        if best.as_ref().map(|b| t > b.0).unwrap_or(true) {
            best = Some((t, id));
        }
    }
    match (want, best) {
        (Some(w), _) => Err(format!("no run '{w}' under {}", runs.display())),
        (None, Some((_, id))) => Ok(id),
        (None, None) => Err(match host {
            Some(h) => format!("no running supervisor of a two-host run on host '{h}' (scripts/start PIPELINE --host {h})"),
            None => "no running supervisor found (start one with scripts/start)".into(),
        }),
    }
}

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut run = None;
    if args.first().map(String::as_str) == Some("--run") {
        if args.len() < 2 {
            fail("--run needs an ID");
        }
        run = Some(args.remove(1));
        args.remove(0);
    }
    let mut host = None;
    if args.first().map(String::as_str) == Some("--host") {
        match args.get(1).map(String::as_str) {
            Some(h @ ("robot" | "offboard")) => host = Some(h.to_string()),
            _ => fail("--host needs robot or offboard"),
        }
        args.drain(..2);
    }
    let usage =
        "usage: scripts/ctl [--run ID | --host robot|offboard] status | state | passive | soft_start | stand | engage | damp | resume | switch POLICY | fallback | hoist engage|release | swap SERVICE [--set K=V]... | cmd VX VY YAW_RATE | reset | skill NAME|none";
    let Some(verb) = args.first().cloned() else { fail(usage) };
    let mut req = CtlRequest::zeroed();
    req.request_id = (monotonic_ns() ^ ((std::process::id() as u64) << 40)) | 1;
    let mut timeout_s = 5.0;
    match verb.as_str() {
        "status" => req.set_kind(CtlKind::Status),
        "damp" => req.set_kind(CtlKind::Damp),
        "resume" => req.set_kind(CtlKind::Resume),
        "reset" => req.set_kind(CtlKind::Reset),
        "engage" => req.set_kind(CtlKind::Engage),
        "state" => req.set_kind(CtlKind::State),
        "passive" => req.set_kind(CtlKind::Passive),
        "soft_start" => req.set_kind(CtlKind::SoftStart),
        "stand" => req.set_kind(CtlKind::Stand),
        "fallback" => req.set_kind(CtlKind::Fallback),
        "switch" => {
            req.set_kind(CtlKind::Switch);
            let Some(name) = args.get(1) else {
                fail("usage: scripts/ctl switch POLICY (a policy of the pipeline: `scripts/ctl state` lists them)")
            };
            req.service = shared_types::name_to_bytes(name).unwrap_or_else(|e| fail(&e));
        }
        "hoist" => {
            req.set_kind(CtlKind::Hoist);
            req.args[0] = match args.get(1).map(String::as_str) {
                Some("engage") => 1.0,
                Some("release") => 0.0,
                _ => fail("usage: scripts/ctl hoist engage|release (a MuJoCo pipeline's [sim.hoist])"),
            };
        }
        "cmd" => {
            req.set_kind(CtlKind::Cmd);
            if args.len() != 4 {
                fail("usage: scripts/ctl cmd VX VY YAW_RATE (m/s, m/s, rad/s)");
            }
            for i in 0..3 {
                req.args[i] = args[i + 1].parse().unwrap_or_else(|_| fail(&format!("cmd: '{}' is not a number", args[i + 1])));
            }
        }
        "skill" => {
            req.set_kind(CtlKind::Skill);
            let Some(name) = args.get(1) else { fail("usage: scripts/ctl skill NAME|none (a skill of the pipeline's [hit] skills)") };
            req.service = shared_types::name_to_bytes(name).unwrap_or_else(|e| fail(&e));
        }
        "swap" => {
            req.set_kind(CtlKind::Swap);
            timeout_s = 120.0;
            let Some(svc) = args.get(1) else { fail("usage: scripts/ctl swap SERVICE [--set K=V]...") };
            req.service = shared_types::name_to_bytes(svc).unwrap_or_else(|e| fail(&e));
            let mut sets = Vec::new();
            let mut i = 2;
            while i < args.len() {
                match args[i].as_str() {
                    "--set" if i + 1 < args.len() => {
                        sets.push(args[i + 1].clone());
                        i += 2;
                    }
                    a if a.starts_with("--set=") => {
                        sets.push(a["--set=".len()..].to_string());
                        i += 1;
                    }
                    a => fail(&format!("swap: unexpected argument '{a}'")),
                }
            }
            req.text_len = shared_types::write_text(&mut req.text, &sets.join("\n")) as u32;
        }
        other => fail(&format!("unknown command '{other}'; {usage}")),
    }
    let run_id = find_run(run.as_deref(), host.as_deref()).unwrap_or_else(|e| fail(&e));
    eprintln!("ctl: run {run_id}");
    let node = ipc::node(&run_id, &format!("ctl-{}", std::process::id())).unwrap_or_else(|e| fail(&e.to_string()));
    // Subscribe to replies before asking, so the reply cannot be missed.
    let resp = topics::CTL_RESPONSE.subscriber(&node, &run_id, 16).unwrap_or_else(|e| fail(&e.to_string()));
    let mut pubr = topics::CTL_REQUEST.publisher(&node, &run_id, 0).unwrap_or_else(|e| fail(&e.to_string()));
    // Drop a reply from history (another client's).
    while let Ok(Some(_)) = resp.recv() {}
    pubr.send(&req).unwrap_or_else(|e| fail(&e.to_string()));
    let t0 = monotonic_ns();
    loop {
        match resp.recv() {
            Ok(Some(r)) if r.request_id == req.request_id => {
                let text = shared_types::read_text(&r.json, r.len as usize);
                println!("{text}");
                std::process::exit(if r.ok == 1 { 0 } else { 1 });
            }
            Ok(_) => {}
            Err(e) => fail(&e.to_string()),
        }
        if (monotonic_ns() - t0) as f64 * 1e-9 > timeout_s {
            fail(&format!("no reply from the supervisor of {run_id} within {timeout_s} s"));
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
}
