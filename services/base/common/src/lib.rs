//! Plumbing shared by every service of the runtime: config parsing and the robot file, iceoryx2 node and
//! service setup with one QoS table, absolute-deadline timing, waiting strategies, and the small
//! JSON reports each service leaves in the run folder for the supervisor's summary.

#![warn(missing_docs)]

pub mod config;
pub mod frames;
pub mod ipc;
pub mod report;
pub mod schedule;
pub mod steal;
pub mod time;
pub mod topics;

/// Common command line of every service process (the supervisor passes these).
#[derive(Debug, Clone)]
pub struct ServiceArgs {
    /// Resolved pipeline TOML.
    pub pipeline: std::path::PathBuf,
    /// The run's namespace.
    pub run_id: String,
    /// Instance epoch (assigned by the supervisor).
    pub epoch: u32,
    /// Run folder (reports and logs).
    pub run_dir: std::path::PathBuf,
    /// `--check`: validate config and models, then exit without joining the run.
    pub check: bool,
    /// Extra `--key value` pairs a service defines itself (e.g. the recorder's `--out`).
    pub extra: Vec<(String, String)>,
}

impl ServiceArgs {
    /// Parses `--pipeline P --run-id R --epoch E --run-dir D` from the process arguments.
    pub fn from_env() -> Result<Self, String> {
        let args: Vec<String> = std::env::args().skip(1).collect();
        Self::parse(&args)
    }

    /// Parses the argument list (without the program name).
    pub fn parse(args: &[String]) -> Result<Self, String> {
        let mut pipeline = None;
        let mut run_id = None;
        let mut epoch = 1u32;
        let mut run_dir = None;
        let mut check = false;
        let mut extra = Vec::new();
        let mut it = args.iter();
        while let Some(a) = it.next() {
            let mut val = || it.next().cloned().ok_or_else(|| format!("{a} needs a value"));
            match a.as_str() {
                "--pipeline" => pipeline = Some(val()?),
                "--run-id" => run_id = Some(val()?),
                "--epoch" => epoch = val()?.parse().map_err(|e| format!("--epoch: {e}"))?,
                "--run-dir" => run_dir = Some(val()?),
                "--check" => check = true,
                "--out" => extra.push(("--out".to_string(), val()?)),
                "-h" | "--help" => {
                    return Err("usage: --pipeline RESOLVED.toml --run-id ID [--epoch N] [--run-dir DIR] (started by the supervisor)".into())
                }
                other => return Err(format!("unknown argument '{other}'")),
            }
        }
        let pipeline = pipeline.ok_or("missing --pipeline")?;
        let run_id = if check { run_id.unwrap_or_else(|| "check".into()) } else { run_id.ok_or("missing --run-id")? };
        let run_dir = run_dir.map(Into::into).unwrap_or_else(std::env::temp_dir);
        Ok(Self { pipeline: pipeline.into(), run_id, epoch, run_dir, check, extra })
    }

    /// The value of an extra argument.
    pub fn extra(&self, key: &str) -> Option<&str> {
        self.extra.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }
}

/// Asks the kernel to SIGTERM this process when its parent (the supervisor) dies, so no real-time
/// process outlives a killed supervisor. Returns false where not supported.
pub fn die_with_parent() -> bool {
    // SAFETY: prctl with PR_SET_PDEATHSIG takes a signal number and has no memory effects.
    let rc = unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong, 0, 0, 0) };
    // The parent may already be gone (reparented to init) before prctl took effect.
    // SAFETY: getppid has no preconditions.
    if unsafe { libc::getppid() } == 1 {
        return false;
    }
    rc == 0
}

/// Process-wide stop flag set by SIGINT/SIGTERM.
pub mod signals {
    use std::sync::atomic::{AtomicBool, Ordering};
    static STOP: AtomicBool = AtomicBool::new(false);

    extern "C" fn on_signal(_sig: libc::c_int) {
        STOP.store(true, Ordering::SeqCst);
    }

    /// Installs handlers for SIGINT and SIGTERM that set the stop flag.
    pub fn install() {
        // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
        unsafe {
            libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
            libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
        }
    }

    /// True once a stop signal arrived.
    pub fn stop_requested() -> bool {
        STOP.load(Ordering::Relaxed)
    }
}

/// The `main` of a service process: parent-death signal, signal handlers, arguments, `--check`,
/// the run, namespace cleanup when this process is the last of the run, and the report
/// (`<service>.<epoch>.json` in the run folder). Exit codes: 2 bad arguments, 1 error.
pub fn service_main<R: serde::Serialize>(
    service: &str,
    check: impl FnOnce(&ServiceArgs) -> Result<String, String>,
    run: impl FnOnce(&ServiceArgs) -> Result<R, String>,
) {
    die_with_parent();
    signals::install();
    let args = match ServiceArgs::from_env() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("rt-{service}: {e}");
            std::process::exit(2);
        }
    };
    if args.check {
        match check(&args) {
            Ok(msg) => {
                if !msg.is_empty() {
                    eprintln!("{msg}");
                }
                return;
            }
            Err(e) => {
                eprintln!("rt-{service}: {e}");
                std::process::exit(1);
            }
        }
    }
    let result = run(&args);
    // The last process of a run to exit (e.g. after the supervisor was killed) removes what is
    // left of the run's iceoryx2 namespace.
    ipc::remove_namespace_if_unused(&args.run_id);
    match result {
        Ok(report) => {
            if let Err(e) = report::write_report(&args.run_dir, service, args.epoch, &report) {
                eprintln!("rt-{service}: cannot write report: {e}");
            }
        }
        Err(e) => {
            eprintln!("rt-{service}: error: {e}");
            std::process::exit(1);
        }
    }
}
