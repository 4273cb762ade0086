//! The real child processes: each service instance is `rt-<service> --pipeline F --run-id R --epoch E
//! --run-dir D`, in its own process group, stdout and stderr to `runs/<id>/<service>.<epoch>.log`.

use crate::ports::{ChildProc, Children, ExitHow, SpawnRequest};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// The executable of a service: `rt-<service>` in `bin_dir` (`rt-tracker` for every `tracker-NAME`).
pub fn binary(bin_dir: &Path, service: &str) -> PathBuf {
    let exe = if service.starts_with("tracker-") { "tracker" } else { service };
    bin_dir.join(format!("rt-{exe}"))
}

/// Starts the service processes of one run.
#[derive(Debug, Clone)]
pub struct ProcessChildren {
    /// Run id (namespace), passed to every instance.
    pub run_id: String,
    /// Run folder: instance logs, reports.
    pub run_dir: PathBuf,
    /// Where the `rt-<service>` binaries are.
    pub bin_dir: PathBuf,
    /// The recorder's MCAP (`--out`), when recording.
    pub record: Option<PathBuf>,
    /// A two-host run: this host (environment `G1RT_HOST` of every instance; the gateway needs it).
    pub host: Option<rt_pipeline::hosts::Host>,
}

/// A started service process.
#[derive(Debug)]
pub struct ProcessChild {
    child: Child,
}

impl ChildProc for ProcessChild {
    fn pid(&self) -> u32 {
        self.child.id()
    }
    fn try_exit(&mut self) -> Option<ExitHow> {
        match self.child.try_wait() {
            Ok(Some(status)) => Some(match (status.success(), status.signal(), status.code()) {
                (true, _, _) => ExitHow::Clean,
                (false, Some(sig), _) => ExitHow::Signal(sig),
                (false, None, code) => ExitHow::Error(code.unwrap_or(-1)),
            }),
            Ok(None) | Err(_) => None,
        }
    }
    fn terminate(&mut self) {
        // SAFETY: kill(2) with the pid of a child we spawned and have not reaped (it cannot have been reused).
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
    }
    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Children for ProcessChildren {
    type Child = ProcessChild;

    fn spawn(&mut self, req: &SpawnRequest) -> anyhow::Result<ProcessChild> {
        let bin = req.binary.map(Path::to_path_buf).unwrap_or_else(|| binary(&self.bin_dir, req.service));
        if !bin.exists() {
            anyhow::bail!("service binary {} not found: run scripts/setup (it builds the release binaries)", bin.display());
        }
        let logf = std::fs::File::create(self.run_dir.join(format!("{}.{}.log", req.service, req.epoch)))?;
        let mut cmd = Command::new(&bin);
        if let Some(st) = req.fsm_resume {
            cmd.env("G1RT_FSM_RESUME", st);
        }
        if let Some(k) = req.policy_slot {
            cmd.env("G1RT_POLICY_SLOT", k.to_string());
        }
        if let Some(k) = req.resume_policy {
            cmd.env("G1RT_FSM_RESUME_POLICY", k.to_string());
        }
        if let Some(h) = self.host {
            cmd.env("G1RT_HOST", h.as_str());
        }
        if let Some(e) = req.run_epoch_ns {
            cmd.env(rt_common::schedule::EPOCH_ENV, e.to_string());
        }
        cmd.arg("--pipeline")
            .arg(req.pipeline_file)
            .arg("--run-id")
            .arg(&self.run_id)
            .arg("--epoch")
            .arg(req.epoch.to_string())
            .arg("--run-dir")
            .arg(&self.run_dir)
            .stdin(Stdio::null())
            .stdout(logf.try_clone()?)
            .stderr(logf)
            // Own process group: a Ctrl-C in the terminal reaches the supervisor only, which then
            // stops the services in order.
            .process_group(0);
        if req.service == "recorder" {
            if let Some(r) = &self.record {
                cmd.arg("--out").arg(r);
            }
        }
        let child = cmd.spawn().map_err(|e| anyhow::anyhow!("cannot start {}: {e}", bin.display()))?;
        Ok(ProcessChild { child })
    }

    fn cleanup_dead_nodes(&mut self) -> (usize, usize) {
        rt_common::ipc::cleanup_dead_nodes(&self.run_id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn children(dir: &Path) -> ProcessChildren {
        ProcessChildren { run_id: "spawn-test".into(), run_dir: dir.to_path_buf(), bin_dir: dir.to_path_buf(), record: None, host: None }
    }

    #[test]
    fn a_missing_binary_is_named_with_what_to_do() {
        let dir = std::env::temp_dir().join(format!("g1rt-spawn-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let req = SpawnRequest {
            service: "tracker",
            epoch: 1,
            pipeline_file: Path::new("p.toml"),
            binary: None,
            fsm_resume: None,
            policy_slot: None,
            resume_policy: None,
            run_epoch_ns: None,
        };
        let e = children(&dir).spawn(&req).expect_err("no rt-tracker there").to_string();
        assert!(e.contains(&dir.join("rt-tracker").display().to_string()) && e.contains("scripts/setup"), "{e}");
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn exit_statuses_map_to_what_the_logs_say() {
        let dir = std::env::temp_dir().join(format!("g1rt-spawn-exit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let mut k = children(&dir);
        let wait = |c: &mut ProcessChild| loop {
            if let Some(h) = c.try_exit() {
                return h;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        };
        // `sh` ignores the --pipeline … arguments after `-c SCRIPT NAME`.
        let mut run = |script: &str, epoch: u32| {
            let f = dir.join(format!("s{epoch}.sh"));
            std::fs::write(&f, format!("#!/bin/sh\n{script}\n")).expect("script");
            std::fs::set_permissions(&f, std::os::unix::fs::PermissionsExt::from_mode(0o755)).expect("chmod");
            k.spawn(&SpawnRequest {
                service: "pd",
                epoch,
                pipeline_file: Path::new("p.toml"),
                binary: Some(&f),
                fsm_resume: None,
                policy_slot: None,
                resume_policy: None,
                run_epoch_ns: None,
            })
            .expect("spawns")
        };
        let mut ok = run("exit 0", 1);
        assert_eq!(wait(&mut ok), ExitHow::Clean);
        let mut err = run("exit 3", 2);
        assert_eq!(wait(&mut err), ExitHow::Error(3));
        let mut long = run("sleep 30", 3);
        assert_eq!(long.try_exit(), None);
        long.kill();
        assert_eq!(wait(&mut long), ExitHow::Signal(9));
        assert_eq!(ExitHow::Signal(9).describe(), "killed (SIGKILL)");
        assert_eq!(ExitHow::Signal(15).describe(), "killed by a signal");
        assert_eq!(ExitHow::Error(3).describe(), "exited with an error");
        // Each instance logs to <service>.<epoch>.log.
        assert!(dir.join("pd.1.log").exists() && dir.join("pd.3.log").exists());
        let _ = std::fs::remove_dir_all(dir);
    }
}
