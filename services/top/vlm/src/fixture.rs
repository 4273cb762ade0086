//! A local HTTP/1.1 server that replays reply fixtures (OpenAI / Gemini wire format bodies) in order and
//! records every request. For the tests, the bench and `rt-vlm fixture-server` (the manual acceptance check).
//!
//! A fixture file is JSON: `{"status": 200, "delay_ms": 0, "headers": {"retry-after": "1"},
//! "body": <reply JSON>}` or `"body_text": "<raw body>"` instead of `body`. Only `body`/`body_text` is
//! required (status defaults to 200).

use serde::Deserialize;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFixture {
    #[serde(default = "ok")]
    status: u16,
    #[serde(default)]
    delay_ms: u64,
    #[serde(default)]
    headers: std::collections::BTreeMap<String, String>,
    #[serde(default)]
    body: Option<serde_json::Value>,
    #[serde(default)]
    body_text: Option<String>,
}
fn ok() -> u16 {
    200
}

/// One reply the server sends: status, extra headers, body, after an optional delay.
#[derive(Debug, Clone)]
pub struct FixtureReply {
    /// HTTP status code.
    pub status: u16,
    /// Wait before replying (ms): for timeout tests.
    pub delay_ms: u64,
    /// Extra headers (name, value), e.g. `retry-after`.
    pub headers: Vec<(String, String)>,
    /// The body, sent as `application/json`.
    pub body: Vec<u8>,
}

impl FixtureReply {
    /// A reply with `body` as its JSON, no delay, no extra headers.
    pub fn json(status: u16, body: &serde_json::Value) -> Self {
        FixtureReply { status, delay_ms: 0, headers: Vec::new(), body: body.to_string().into_bytes() }
    }
    /// Parses a fixture file's JSON; `name` names it in errors.
    pub fn parse(text: &str, name: &str) -> Result<Self, String> {
        let r: RawFixture = serde_json::from_str(text).map_err(|e| format!("fixture {name}: {e}"))?;
        let body = match (r.body, r.body_text) {
            (Some(b), None) => b.to_string().into_bytes(),
            (None, Some(t)) => t.into_bytes(),
            _ => return Err(format!("fixture {name}: exactly one of `body`, `body_text`")),
        };
        Ok(FixtureReply { status: r.status, delay_ms: r.delay_ms, headers: r.headers.into_iter().collect(), body })
    }
    /// Reads and parses the fixture file at `path`.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("fixture {}: {e}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }
    /// Every `*.json` of a folder, in name order.
    pub fn load_dir(dir: &Path) -> Result<Vec<Self>, String> {
        let mut files: Vec<_> = std::fs::read_dir(dir)
            .map_err(|e| format!("fixtures {}: {e}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "json"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(format!("fixtures {}: no .json files", dir.display()));
        }
        files.iter().map(|p| Self::load(p)).collect()
    }
}

/// A request the server received, as read off the wire.
#[derive(Debug, Clone)]
pub struct RecordedRequest {
    /// The HTTP method (`POST`).
    pub method: String,
    /// The request path with its query, e.g. `/v1/chat/completions`.
    pub path: String,
    /// Header names lower-cased.
    pub headers: Vec<(String, String)>,
    /// The body (`content-length` bytes).
    pub body: Vec<u8>,
}

impl RecordedRequest {
    /// The value of header `name` (any case).
    pub fn header(&self, name: &str) -> Option<&str> {
        let n = name.to_ascii_lowercase();
        self.headers.iter().find(|(k, _)| *k == n).map(|(_, v)| v.as_str())
    }
    /// The body parsed as JSON; `None` when it is not JSON.
    pub fn json(&self) -> Option<serde_json::Value> {
        serde_json::from_slice(&self.body).ok()
    }
}

/// After the last fixture: `Cycle` starts over, `Last` repeats the last one, `Exhausted` answers 500.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Replay {
    /// Start over at the first fixture.
    Cycle,
    /// Repeat the last fixture.
    Last,
    /// Answer HTTP 500 (`replies exhausted`).
    Exhausted,
}

/// The running server: a listener thread and one thread per connection; stops when dropped.
pub struct FixtureServer {
    /// The port it listens on (127.0.0.1).
    pub port: u16,
    /// Every request received so far, in arrival order.
    pub requests: Arc<Mutex<Vec<RecordedRequest>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl FixtureServer {
    /// Listen on 127.0.0.1:`port` (0 = any free port) and serve `replies` in order.
    pub fn start(port: u16, replies: Vec<FixtureReply>, replay: Replay) -> std::io::Result<FixtureServer> {
        Self::start_with_hook(port, replies, replay, Arc::new(|_: &RecordedRequest| {}))
    }

    /// As `start`, calling `hook` with each request before its reply goes out (logging).
    pub fn start_with_hook(port: u16, replies: Vec<FixtureReply>, replay: Replay, hook: Hook) -> std::io::Result<FixtureServer> {
        let listener = TcpListener::bind(("127.0.0.1", port))?;
        let port = listener.local_addr()?.port();
        let requests: Arc<Mutex<Vec<RecordedRequest>>> = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let next = Arc::new(AtomicUsize::new(0));
        let replies = Arc::new(replies);
        let (rq, st) = (requests.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            for conn in listener.incoming() {
                if st.load(Ordering::SeqCst) {
                    break;
                }
                let Ok(stream) = conn else { continue };
                let (rq, next, replies, hook) = (rq.clone(), next.clone(), replies.clone(), hook.clone());
                std::thread::spawn(move || {
                    let _ = serve(stream, &rq, &next, &replies, replay, &*hook);
                });
            }
        });
        Ok(FixtureServer { port, requests, stop, thread: Some(thread) })
    }

    /// `http://127.0.0.1:PORT/v1` (the openai backend's base URL).
    pub fn openai_base_url(&self) -> String {
        format!("http://127.0.0.1:{}/v1", self.port)
    }
    /// `http://127.0.0.1:PORT` (the gemini backend's base URL).
    pub fn gemini_base_url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }
    /// A copy of the requests received so far.
    pub fn recorded(&self) -> Vec<RecordedRequest> {
        self.requests.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

impl Drop for FixtureServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        let _ = TcpStream::connect(("127.0.0.1", self.port)); // wake the accept loop
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Called with each request before its reply goes out ([`FixtureServer::start_with_hook`]).
pub type Hook = Arc<dyn Fn(&RecordedRequest) + Send + Sync>;

fn serve(
    stream: TcpStream,
    rq: &Mutex<Vec<RecordedRequest>>,
    next: &AtomicUsize,
    replies: &[FixtureReply],
    replay: Replay,
    hook: &(dyn Fn(&RecordedRequest) + Send + Sync),
) -> std::io::Result<()> {
    stream.set_read_timeout(Some(Duration::from_secs(10)))?;
    let mut reader = BufReader::new(stream.try_clone()?);
    let mut line = String::new();
    if reader.read_line(&mut line)? == 0 {
        return Ok(()); // a wake-up connect
    }
    let mut it = line.split_whitespace();
    let method = it.next().unwrap_or("").to_string();
    let path = it.next().unwrap_or("").to_string();
    let mut headers = Vec::new();
    loop {
        let mut h = String::new();
        if reader.read_line(&mut h)? == 0 {
            break;
        }
        let h = h.trim_end();
        if h.is_empty() {
            break;
        }
        if let Some((k, v)) = h.split_once(':') {
            headers.push((k.trim().to_ascii_lowercase(), v.trim().to_string()));
        }
    }
    let len: usize = headers.iter().find(|(k, _)| k == "content-length").and_then(|(_, v)| v.parse().ok()).unwrap_or(0);
    let mut body = vec![0u8; len];
    reader.read_exact(&mut body)?;
    let req = RecordedRequest { method, path, headers, body };
    hook(&req);
    rq.lock().unwrap_or_else(|p| p.into_inner()).push(req);
    let i = next.fetch_add(1, Ordering::SeqCst);
    let exhausted;
    let reply = match replay {
        _ if i < replies.len() => &replies[i],
        Replay::Cycle => &replies[i % replies.len()],
        Replay::Last => &replies[replies.len() - 1],
        Replay::Exhausted => {
            exhausted = FixtureReply::json(500, &serde_json::json!({"error": {"message": "fixture server: replies exhausted"}}));
            &exhausted
        }
    };
    if reply.delay_ms > 0 {
        std::thread::sleep(Duration::from_millis(reply.delay_ms));
    }
    let mut out = stream;
    let mut head = format!(
        "HTTP/1.1 {} {}\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n",
        reply.status,
        reason(reply.status),
        reply.body.len()
    );
    for (k, v) in &reply.headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str("\r\n");
    out.write_all(head.as_bytes())?;
    out.write_all(&reply.body)?;
    out.flush()
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        401 => "Unauthorized",
        429 => "Too Many Requests",
        500 => "Internal Server Error",
        503 => "Service Unavailable",
        _ => "Status",
    }
}
