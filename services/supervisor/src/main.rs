//! `rt-supervisor`: the entry point behind `scripts/start`.
use clap::Parser;
use rt_common::config::Mode;
use rt_common::time::monotonic_ns;
use rt_supervisor::{resolve, supervise};
use std::path::PathBuf;

/// Run a pipeline: `scripts/start [PIPELINE] [--duration S] [--lockstep | --realtime] [--record FILE.mcap] [--video FILE.mp4] [--set KEY=VALUE]... [--host robot|offboard] [--check]`.
#[derive(Parser, Debug)]
#[command(name = "scripts/start", version, about)]
struct Cli {
    /// Pipeline name in config/pipelines/ or a path to a .toml.
    #[arg(default_value = "walk-g1")]
    pipeline: String,
    /// Sim seconds (default: the pipeline's).
    #[arg(long)]
    duration: Option<f64>,
    /// Lockstep mode (deterministic).
    #[arg(long, conflicts_with = "realtime")]
    lockstep: bool,
    /// Realtime mode (wall-clock paced).
    #[arg(long)]
    realtime: bool,
    /// Record to this MCAP file.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Render a chase camera following the pelvis into this H.264 MP4 (`[video]`: size, rate, view);
    /// same as --set video.out=FILE.mp4. A frame is saved as video_frame.png in the run folder.
    #[arg(long)]
    video: Option<PathBuf>,
    /// Override a pipeline key: dotted path = TOML value.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// The task sentence for the top layer (pipelines with [task]; same as --set task.sentence=…).
    #[arg(long)]
    task: Option<String>,
    /// Validate the pipeline and everything it refers to, then exit.
    #[arg(long)]
    check: bool,
    /// Run id (namespace); default: <timestamp>-<pipeline> (with `-<host>` on a two-host run).
    #[arg(long)]
    run_id: Option<String>,
    /// A two-host run (pipelines with `[hosts]`): start this host's services and its gateway — `robot` (sim or
    /// bridge, PD, tracker, recorder) or `offboard` (the skill layer). Realtime only.
    #[arg(long, value_parser = ["robot", "offboard"])]
    host: Option<String>,
}

fn root() -> PathBuf {
    std::env::var_os("G1RT_ROOT").map(PathBuf::from).unwrap_or_else(|| std::env::current_dir().expect("cwd"))
}

fn timestamp() -> String {
    let mut t: libc::time_t = 0;
    // SAFETY: time and gmtime_r write into valid locals.
    let tm = unsafe {
        libc::time(&mut t);
        let mut tm: libc::tm = std::mem::zeroed();
        libc::gmtime_r(&t, &mut tm);
        tm
    };
    let ms = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.subsec_millis()).unwrap_or(0);
    format!("{:04}{:02}{:02}T{:02}{:02}{:02}{:03}", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, ms)
}

/// Creates `runs/<stem>` (or `<stem>-2`, `-3`, … when two runs start in the same millisecond): the
/// folder's creation is the claim, so two supervisors never share a run id.
fn new_run_dir(runs: &std::path::Path, stem: &str) -> std::io::Result<(String, PathBuf)> {
    std::fs::create_dir_all(runs)?;
    for n in 1..1000 {
        let id = if n == 1 { stem.to_string() } else { format!("{stem}-{n}") };
        match std::fs::create_dir(runs.join(&id)) {
            Ok(()) => return Ok((id.clone(), runs.join(id))),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::other(format!("no free run folder {stem}-N under {}", runs.display())))
}

fn main() {
    let t0_ns = monotonic_ns();
    let cli = Cli::parse();
    match real_main(cli, t0_ns) {
        Ok(summary) => {
            println!("{summary}");
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    }
}

fn real_main(cli: Cli, t0_ns: u64) -> anyhow::Result<serde_json::Value> {
    let root = root();
    std::env::set_current_dir(&root)?;
    let host = cli.host.as_deref().map(rt_pipeline::hosts::Host::parse).transpose().map_err(anyhow::Error::msg)?;
    let mode = if cli.lockstep {
        Some(Mode::Lockstep)
    } else if cli.realtime || host.is_some() {
        // Two hosts run in realtime: the lockstep gates do not cross hosts.
        Some(Mode::Realtime)
    } else {
        None
    };
    let mut sets = cli.sets.clone();
    if let Some(v) = &cli.video {
        let v = if v.is_absolute() { v.clone() } else { root.join(v) };
        sets.push(format!("video.out={}", toml::Value::String(v.display().to_string())));
    }
    if let Some(t) = &cli.task {
        sets.push(format!("task.sentence={}", toml::Value::String(t.clone())));
    }
    let r = resolve::resolve(&root, &cli.pipeline, &sets, cli.duration, mode).map_err(|e| anyhow::anyhow!(e))?;
    if let Some(h) = host {
        resolve::check_host(&r, h, cli.lockstep).map_err(|e| anyhow::anyhow!(e))?;
    }
    let bin_dir = std::env::current_exe()?.parent().map(|p| p.to_path_buf()).unwrap_or_else(|| root.join("target/release"));
    if cli.check {
        return rt_supervisor::supervise::check(&r, &bin_dir);
    }
    if host != Some(rt_pipeline::hosts::Host::Offboard) {
        rt_supervisor::supervise::check_policies_against_profile(&r.pipeline, &bin_dir)?;
    }
    rt_common::signals::install();
    let (run_id, run_dir) = match cli.run_id {
        Some(id) => {
            let d = root.join("runs").join(&id);
            std::fs::create_dir_all(&d)?;
            (id, d)
        }
        None => {
            let suffix = host.map(|h| format!("-{}", h.as_str())).unwrap_or_default();
            new_run_dir(&root.join("runs"), &format!("{}-{}{suffix}", timestamp(), r.pipeline.name))?
        }
    };
    let pipeline_file = run_dir.join("pipeline.resolved.toml");
    std::fs::write(&pipeline_file, &r.text)?;
    let record = cli.record.map(|p| if p.is_absolute() { p } else { root.join(p) });
    let spec = supervise::RunSpec {
        run_id,
        run_dir: run_dir.clone(),
        pipeline_file,
        pipeline: r.pipeline,
        top: r.top,
        record,
        bin_dir,
        t0_ns,
        host,
    };
    eprintln!("supervisor: run {} → {}", spec.run_id, run_dir.display());
    let result = supervise::run(&spec);
    // Every process of the run has exited and the supervisor's node is dropped: leave nothing of
    // this run in /dev/shm or /tmp/iceoryx2.
    let leftovers =
        if rt_common::ipc::remove_namespace_if_unused(&spec.run_id) { 0 } else { rt_supervisor::cleanup::files_of_run(&spec.run_id).len() };
    let mut summary = result?;
    summary["ipc_leftover_files"] = serde_json::json!(rt_supervisor::cleanup::files_of_run(&spec.run_id).len().max(leftovers));
    let summary_file = run_dir.join("summary.json");
    std::fs::write(&summary_file, serde_json::to_vec_pretty(&summary)?)?;
    // One human line on stderr; the JSON stays the last stdout line.
    let shown = summary_file.strip_prefix(&root).unwrap_or(&summary_file);
    eprintln!("{}", rt_supervisor::summary::headline(&summary, &shown.display().to_string()));
    Ok(summary)
}
