//! The supervisor's log: human lines on stderr, in `supervisor.log` and on `/supervisor/log`; machine
//! events in `events.jsonl`, `supervisor.log` and on `/supervisor/events`.

use rt_common::ipc::Pub;
use shared_types::{LogKind, LogLine, Payload};
use std::io::Write;
use std::path::Path;

/// Logs to stderr, the run folder and `/supervisor/log`.
pub struct Logger {
    log: Option<Pub<LogLine>>,
    file: Option<std::fs::File>,
    events: Option<std::fs::File>,
    /// Sim time of the newest robot state seen: the message timestamp of what is published.
    pub sim_ns: u64,
}

/// `v` (serialised as `s`) cut to at most `max` bytes: the longest string fields are shortened until
/// it fits.
pub fn fit_event(mut v: serde_json::Value, s: String, max: usize) -> String {
    if s.len() <= max {
        return s;
    }
    for _ in 0..16 {
        let Some(o) = v.as_object_mut() else { break };
        o.insert("truncated".into(), serde_json::Value::Bool(true));
        let longest = o.iter().filter_map(|(k, x)| x.as_str().map(|t| (k.clone(), t.len()))).max_by_key(|(_, n)| *n);
        let over = v.to_string().len().saturating_sub(max);
        let Some((k, n)) = longest else { break };
        let keep = n.saturating_sub(over + 64);
        let Some(o) = v.as_object_mut() else { break };
        let t = o[&k].as_str().unwrap_or("").to_string();
        let mut cut = keep.min(t.len());
        while !t.is_char_boundary(cut) {
            cut -= 1;
        }
        o.insert(k, serde_json::Value::String(format!("{}…[{} bytes cut]", &t[..cut], t.len() - cut)));
        let out = v.to_string();
        if out.len() <= max {
            return out;
        }
    }
    serde_json::json!({"event": v.get("event").cloned().unwrap_or_default(), "truncated": true, "bytes": s.len()}).to_string()
}

impl Logger {
    /// Logs to `log` (the run's `/supervisor/log` publisher, if any) and to `supervisor.log` and
    /// `events.jsonl` in `run_dir` (skipped when they cannot be created).
    pub fn new(log: Option<Pub<LogLine>>, run_dir: &Path) -> Logger {
        Logger {
            log,
            file: std::fs::File::create(run_dir.join("supervisor.log")).ok(),
            events: std::fs::File::create(run_dir.join("events.jsonl")).ok(),
            sim_ns: 0,
        }
    }
    /// A human line.
    pub fn info(&mut self, msg: &str) {
        eprintln!("supervisor: {msg}");
        if let Some(f) = self.file.as_mut() {
            let _ = writeln!(f, "{msg}");
        }
        self.publish(LogKind::Log, 2, msg, self.sim_ns);
    }
    /// A machine event (JSON object with an "event" field): whole in the run folder's `events.jsonl`
    /// and `supervisor.log`; on `/supervisor/events` shortened to fit a [`LogLine`] if it must be
    /// (the longest strings cut, `"truncated": true`), so every message stays one valid JSON object.
    pub fn event(&mut self, v: serde_json::Value) {
        let s = v.to_string();
        if let Some(f) = self.file.as_mut() {
            let _ = writeln!(f, "EVENT {s}");
        }
        if let Some(f) = self.events.as_mut() {
            let _ = writeln!(f, "{s}");
        }
        // The event's own sim time when it has one (task-layer decisions), else the newest state's.
        let sim_ns = v.get("sim_time_s").and_then(|t| t.as_f64()).filter(|t| *t >= 0.0).map(|t| (t * 1e9).round() as u64);
        let fitted = fit_event(v, s, shared_types::LOG_TEXT_BYTES);
        self.publish(LogKind::Event, 2, &fitted, sim_ns.unwrap_or(self.sim_ns));
    }
    fn publish(&mut self, kind: LogKind, level: u32, text: &str, sim_ns: u64) {
        if let Some(p) = self.log.as_mut() {
            let mut l = LogLine::zeroed();
            l.header.sim_time_ns = sim_ns;
            l.set_kind(kind);
            l.level = level;
            l.set_text(text);
            let _ = p.send(&l);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_event_cuts_the_longest_string_and_stays_valid_json() {
        let v = serde_json::json!({"event": "prompt", "text": "x".repeat(5000), "short": "abc"});
        let s = v.to_string();
        let out = fit_event(v, s.clone(), 1000);
        assert!(out.len() <= 1000, "{} bytes", out.len());
        let back: serde_json::Value = serde_json::from_str(&out).expect("valid JSON");
        assert_eq!(back["event"], "prompt");
        assert_eq!(back["truncated"], true);
        assert_eq!(back["short"], "abc");
        assert!(back["text"].as_str().expect("text").contains("bytes cut]"));
        // Short enough: unchanged.
        let small = serde_json::json!({"event": "x"});
        assert_eq!(fit_event(small.clone(), small.to_string(), 1000), small.to_string());
    }
}
