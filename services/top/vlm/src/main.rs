//! `rt-vlm` (scripts/vlm): plan | verdict | fixture-server. Human text on stderr, the result as the last
//! stdout line, non-zero exit on failure.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use rt_vlm::fixture::{FixtureReply, FixtureServer, Replay};
use rt_vlm::frames::{list_frames, load_frames_dir, Jpeg};
use rt_vlm::oracle::{OracleBackend, PredicatesFile};
use rt_vlm::{ask_verdict, make_backend, Facts, Library, Planner, VlmBackend, VlmConfig};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Parser)]
#[command(name = "rt-vlm", about = "VLM planner and skill monitor (the paper's top layer) on their own")]
struct Cli {
    /// VLM config (default: $G1RT_ROOT/config/vlm.toml, else built-in defaults).
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Args)]
struct BackendArgs {
    /// openai | gemini | oracle (default: the config's planner.backend / monitor.backend).
    #[arg(long)]
    backend: Option<String>,
    /// openai: includes /v1; gemini: the host root.
    #[arg(long)]
    base_url: Option<String>,
    #[arg(long)]
    model: Option<String>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Plan a task from scene image(s): last stdout line {"plan":[...],"attempts":N}.
    Plan {
        #[arg(long)]
        task: String,
        /// Scene image (PNG or JPEG); repeat for several.
        #[arg(long, required = true)]
        image: Vec<PathBuf>,
        #[command(flatten)]
        b: BackendArgs,
        /// Scene facts for the oracle planner (TOML or JSON: types, init, goal).
        #[arg(long)]
        facts: Option<PathBuf>,
        /// Requests at most (default: planner.max_attempts).
        #[arg(long)]
        max_attempts: Option<u32>,
        /// Write the transcript (request/reply events, JSON lines) here.
        #[arg(long)]
        transcript: Option<PathBuf>,
    },
    /// Ask the monitor's question about a folder of frames: last stdout line {"verdict","reason","latency_ms"}.
    Verdict {
        #[arg(long)]
        question: String,
        /// PNG/JPEG files; name order is time order; more than monitor.frames_max are sampled evenly.
        #[arg(long)]
        frames: PathBuf,
        #[command(flatten)]
        b: BackendArgs,
        /// oracle: simulator predicates (TOML/JSON: state, expect?, failure?); default FRAMES/predicates.toml|json.
        #[arg(long)]
        facts: Option<PathBuf>,
    },
    /// Print the bench's `monitor` rows (rt_vlm::bench::monitor_rows) as one JSON line.
    BenchMonitor {
        #[arg(long, default_value_t = 50)]
        samples: usize,
    },
    /// Serve reply fixtures in order on 127.0.0.1 (manual acceptance checks); prints {"port":P,…}.
    FixtureServer {
        #[arg(long, default_value_t = 0)]
        port: u16,
        /// A fixture file, or a folder of them (*.json, name order); repeat to append, in order.
        #[arg(long, required = true)]
        replies: Vec<PathBuf>,
        /// After the last fixture: exhausted (HTTP 500) | last | cycle.
        #[arg(long, default_value = "exhausted")]
        replay: String,
        /// Append each request as a JSON line (auth headers redacted).
        #[arg(long)]
        log: Option<PathBuf>,
        /// Exit after answering this many requests.
        #[arg(long)]
        max_requests: Option<usize>,
    },
}

fn root() -> PathBuf {
    std::env::var_os("G1RT_ROOT").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("."))
}

fn load_config(path: &Option<PathBuf>) -> Result<VlmConfig> {
    match path {
        Some(p) => Ok(VlmConfig::load(p)?),
        None => {
            let p = root().join("config/vlm.toml");
            if p.exists() {
                Ok(VlmConfig::load(&p)?)
            } else {
                Ok(VlmConfig::default())
            }
        }
    }
}

fn apply_overrides(cfg: &mut VlmConfig, backend: &str, b: &BackendArgs) {
    match backend {
        "openai" => {
            if let Some(u) = &b.base_url {
                cfg.openai.base_url = u.clone();
            }
            if let Some(m) = &b.model {
                cfg.openai.model = m.clone();
            }
        }
        "gemini" => {
            if let Some(u) = &b.base_url {
                cfg.gemini.base_url = u.clone();
            }
            if let Some(m) = &b.model {
                cfg.gemini.model = m.clone();
            }
        }
        _ => {}
    }
}

fn load_library(cfg: &VlmConfig) -> Result<Library> {
    let p = Path::new(&cfg.planner.library);
    let p = if p.is_absolute() { p.to_path_buf() } else { root().join(p) };
    Ok(Library::load(&p)?)
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("rt-vlm: error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    let mut cfg = load_config(&cli.config)?;
    match cli.cmd {
        Cmd::Plan { task, image, b, facts, max_attempts, transcript } => {
            let backend_name = b.backend.clone().unwrap_or_else(|| cfg.planner.backend.clone());
            apply_overrides(&mut cfg, &backend_name, &b);
            let lib = load_library(&cfg)?;
            let facts = facts.map(|p| Facts::load(&p).map_err(anyhow::Error::msg)).transpose()?;
            if backend_name == "oracle" {
                eprintln!("planner: oracle backend: solving from the scene facts (privileged state), not the image");
            }
            let backend = make_backend(&backend_name, &cfg, &lib, facts)?;
            let images = image.iter().map(|p| Jpeg::from_file(p, cfg.monitor.jpeg_quality)).collect::<Result<Vec<_>, _>>()?;
            eprintln!("planner: {} ({}), {} image(s), task: {task}", backend.name(), backend.model(), images.len());
            let planner = Planner::new(backend, Arc::new(lib), max_attempts.unwrap_or(cfg.planner.max_attempts));
            let result = planner.plan(&task, &images);
            let tr = match &result {
                Ok(o) => &o.transcript[..],
                Err(e) => e.transcript(),
            };
            if let Some(path) = transcript {
                let mut f = std::fs::File::create(&path).with_context(|| format!("transcript {}", path.display()))?;
                for ev in tr {
                    writeln!(f, "{ev}")?;
                }
            }
            let o = result?;
            for (i, s) in o.plan.iter().enumerate() {
                eprintln!("  {}. {}: {}  [{}]", i + 1, s.skill_name, s.description, s.question);
            }
            println!("{}", json!({"plan": o.plan, "attempts": o.attempts}));
        }
        Cmd::Verdict { question, frames, b, facts } => {
            let backend_name = b.backend.clone().unwrap_or_else(|| cfg.monitor.backend.clone());
            apply_overrides(&mut cfg, &backend_name, &b);
            let lib = load_library(&cfg)?;
            let backend: Arc<dyn VlmBackend> = if backend_name == "oracle" {
                let pred_path = match facts {
                    Some(p) => p,
                    None => {
                        ["predicates.toml", "predicates.json"].iter().map(|n| frames.join(n)).find(|p| p.exists()).ok_or_else(|| {
                            anyhow::anyhow!(
                                "oracle verdict needs simulator predicates: --facts FILE or {}/predicates.toml",
                                frames.display()
                            )
                        })?
                    }
                };
                let world = PredicatesFile::load(&pred_path).and_then(|p| p.world()).map_err(anyhow::Error::msg)?;
                eprintln!("monitor: oracle backend: answering from privileged simulator state ({}), not the frames", pred_path.display());
                let o = OracleBackend::new(lib, None, cfg.planner.oracle_max_steps);
                o.set_world(world);
                Arc::new(o)
            } else {
                make_backend(&backend_name, &cfg, &lib, None)?
            };
            let n_files = list_frames(&frames)?.len();
            let imgs = load_frames_dir(&frames, cfg.monitor.frames_max, cfg.monitor.jpeg_quality)?;
            if imgs.len() < cfg.monitor.frames_min {
                eprintln!("monitor: only {} frame(s) in {} (monitor.frames_min {})", imgs.len(), frames.display(), cfg.monitor.frames_min);
            }
            eprintln!("monitor: {} ({}), {} of {n_files} frame(s)", backend.name(), backend.model(), imgs.len());
            let v = ask_verdict(backend.as_ref(), &question, &imgs)?;
            eprintln!("monitor: {} — {}", v.verdict.as_str(), v.reason);
            println!("{}", json!({"verdict": v.verdict, "reason": v.reason, "latency_ms": (v.latency_ms * 1000.0).round() / 1000.0}));
        }
        Cmd::BenchMonitor { samples } => {
            println!("{}", rt_vlm::bench::monitor_rows_detailed(samples));
        }
        Cmd::FixtureServer { port, replies, replay, log, max_requests } => {
            let replay = match replay.as_str() {
                "exhausted" => Replay::Exhausted,
                "last" => Replay::Last,
                "cycle" => Replay::Cycle,
                other => bail!("--replay `{other}`: expected exhausted | last | cycle"),
            };
            let mut fixtures = Vec::new();
            for r in &replies {
                if r.is_dir() {
                    fixtures.extend(FixtureReply::load_dir(r).map_err(anyhow::Error::msg)?);
                } else {
                    fixtures.push(FixtureReply::load(r).map_err(anyhow::Error::msg)?);
                }
            }
            let n = fixtures.len();
            let log_file = match &log {
                Some(p) => Some(std::sync::Mutex::new(
                    std::fs::OpenOptions::new().create(true).append(true).open(p).with_context(|| format!("--log {}", p.display()))?,
                )),
                None => None,
            };
            let hook: rt_vlm::fixture::Hook = Arc::new(move |r: &rt_vlm::fixture::RecordedRequest| {
                let headers: serde_json::Map<String, serde_json::Value> = r
                    .headers
                    .iter()
                    .map(|(k, v)| {
                        let v = if k == "authorization" || k == "x-goog-api-key" {
                            format!("[redacted, {} chars]", v.len())
                        } else {
                            v.clone()
                        };
                        (k.clone(), json!(v))
                    })
                    .collect();
                eprintln!("fixture-server: {} {} ({} bytes)", r.method, r.path, r.body.len());
                if let Some(f) = &log_file {
                    let mut f = f.lock().unwrap_or_else(|p| p.into_inner());
                    let _ = writeln!(f, "{}", json!({"method": r.method, "path": r.path, "headers": headers, "body": r.json()}));
                    let _ = f.flush();
                }
            });
            let server = FixtureServer::start_with_hook(port, fixtures, replay, hook)?;
            eprintln!("fixture-server: {n} replies on 127.0.0.1:{}", server.port);
            println!(
                "{}",
                json!({"port": server.port, "openai_base_url": server.openai_base_url(), "gemini_base_url": server.gemini_base_url()})
            );
            std::io::stdout().flush()?;
            loop {
                std::thread::sleep(std::time::Duration::from_millis(20));
                if max_requests.is_some_and(|m| server.recorded().len() >= m) {
                    std::thread::sleep(std::time::Duration::from_millis(200)); // let the last reply go out
                    break;
                }
            }
        }
    }
    Ok(())
}
