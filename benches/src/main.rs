//! `rt-bench`: the performance figures behind `scripts/bench`.
//!
//! `rt-bench run [--quick] [--only SECTION,…]` is the orchestrator; the other subcommands are the
//! child processes it starts (IPC subscriber/publisher, one PD-loop row, the CPU load generator)
//! and `ipc`, which runs IPC cases and prints their rows.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Parser, Subcommand};
use rt_bench::ipc::{self, Case, Payload, Transport};
use rt_bench::{orchestrate, pd_loop, report};

#[derive(Parser)]
#[command(name = "rt-bench", about = "IPC latency, PD loop jitter and pipeline latency benches")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// A CPU argument: a number, or "-" for not pinned.
fn cpu_arg(s: &str) -> Result<Option<usize>> {
    if s == "-" || s.is_empty() {
        Ok(None)
    } else {
        Ok(Some(s.parse().map_err(|e| anyhow::anyhow!("--cpu '{s}': {e}"))?))
    }
}

#[derive(clap::Args, Clone)]
struct CaseArgs {
    #[arg(long)]
    transport: String,
    #[arg(long)]
    payload: String,
    #[arg(long)]
    run_id: String,
    #[arg(long)]
    samples: u64,
    #[arg(long, default_value_t = 100)]
    warmup: u64,
    #[arg(long)]
    rate_hz: f64,
    /// CPU of this side ("-": not pinned).
    #[arg(long, default_value = "-")]
    cpu: String,
    /// CPU of the other side ("-": not pinned).
    #[arg(long, default_value = "-")]
    peer_cpu: String,
    #[arg(long, default_value_t = 0)]
    port: u16,
}

impl CaseArgs {
    fn case(&self) -> Result<Case> {
        Ok(Case {
            transport: Transport::parse(&self.transport)?,
            payload: Payload::parse(&self.payload)?,
            run_id: self.run_id.clone(),
            samples: self.samples,
            warmup: self.warmup,
            rate_hz: self.rate_hz,
            cpu: cpu_arg(&self.cpu)?,
            peer_cpu: cpu_arg(&self.peer_cpu)?,
            port: self.port,
        })
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the sections and write latest.json, latest.md and the PNG plots.
    Run {
        /// Fewer samples (5 s per pd_loop row, pipeline 10 s): under 2 minutes.
        #[arg(long)]
        quick: bool,
        /// Only these sections (comma-separated): ipc pd_loop pipeline lockstep camera hit monitor bridge gateway.
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
        /// Output folder.
        #[arg(long, default_value = "bench-results")]
        out: PathBuf,
        /// Repository root (scripts/start lives there).
        #[arg(long, default_value = ".")]
        root: PathBuf,
        /// Override: recorded messages per IPC case (both payloads).
        #[arg(long)]
        ipc_samples: Option<u64>,
        /// Override: measured seconds per pd_loop row.
        #[arg(long)]
        pd_seconds: Option<f64>,
        /// Do not pin publisher and subscriber to different cores.
        #[arg(long)]
        no_pin: bool,
    },
    /// Run IPC cases and print one JSON row per case.
    Ipc {
        /// A transport name or "all".
        #[arg(long, default_value = "all")]
        transport: String,
        /// A payload name or "all".
        #[arg(long, default_value = "all")]
        payload: String,
        #[arg(long, default_value_t = 2000)]
        samples: u64,
        #[arg(long, default_value_t = 100)]
        warmup: u64,
        /// Publisher rate (default: 1000 Hz joint_targets, 250 Hz frame_pair).
        #[arg(long)]
        rate_hz: Option<f64>,
        /// Pin publisher and subscriber to different cores.
        #[arg(long)]
        pin: bool,
    },
    /// (child) IPC subscriber: prints "READY <port>", then one JSON line.
    IpcSub(CaseArgs),
    /// (child) IPC publisher.
    IpcPub(CaseArgs),
    /// (child) One PD-loop row: prints one JSON line.
    PdRow {
        #[arg(long)]
        timing: String,
        #[arg(long)]
        sched: String,
        #[arg(long)]
        load: String,
        #[arg(long)]
        seconds: f64,
        #[arg(long, default_value_t = 0.25)]
        warmup_s: f64,
        /// Hold /dev/cpu_dma_latency at 0 during the row (investigation; the PD service does not).
        #[arg(long)]
        dma_latency_zero: bool,
        #[arg(long, default_value = "-")]
        cpu: String,
    },
    /// (child) The gateway section's probe: sends (or receives and prints one JSON row of) joint targets or
    /// camera frame pairs stamped with their send time.
    GatewayProbe {
        /// send | recv.
        #[arg(long)]
        role: String,
        #[arg(long)]
        run: String,
        /// joint_targets | frame_pair.
        #[arg(long)]
        payload: String,
        #[arg(long)]
        samples: u64,
        #[arg(long, default_value_t = 0)]
        warmup: u64,
        #[arg(long, default_value_t = 500.0)]
        rate_hz: f64,
        /// send: wait this long first (the peer host's gateway connects).
        #[arg(long, default_value_t = 0.0)]
        delay_s: f64,
        /// recv: give up after this long.
        #[arg(long, default_value_t = 30.0)]
        timeout_s: f64,
    },
    /// (child) CPU load generator: busy-loops until killed.
    Load {
        #[arg(long, default_value = "-")]
        cpu: String,
    },
    /// (child, also a test tool) A stand-in robot on DDS: a standing G1's rt/lowstate at a fixed rate,
    /// every rt/lowcmd taken and CRC-checked; prints one JSON line.
    DdsPeer {
        #[arg(long, default_value_t = 1)]
        domain: u16,
        /// Loopback only for tests and benches.
        #[arg(long, default_value = "lo")]
        interface: String,
        #[arg(long, default_value_t = 500.0)]
        rate_hz: f64,
        #[arg(long)]
        duration_s: f64,
        #[arg(long, default_value_t = 5)]
        mode_machine: u8,
        /// zero | good | bad.
        #[arg(long, default_value = "zero")]
        crc: String,
    },
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Run { quick, only, out, root, ipc_samples, pd_seconds, no_pin } => {
            report::run(&report::RunArgs { quick, only, out, root, ipc_samples, pd_seconds, pin: !no_pin })
        }
        Cmd::Ipc { transport, payload, samples, warmup, rate_hz, pin } => {
            let ts: Vec<Transport> = if transport == "all" { Transport::ALL.to_vec() } else { vec![Transport::parse(&transport)?] };
            let ps: Vec<Payload> = if payload == "all" { Payload::ALL.to_vec() } else { vec![Payload::parse(&payload)?] };
            let exe = orchestrate::self_exe();
            for p in ps {
                let rate = rate_hz.unwrap_or(match p {
                    Payload::JointTargets => 1000.0,
                    Payload::FramePair => 250.0,
                });
                for &t in &ts {
                    let r = orchestrate::ipc_case(&exe, t, p, samples, warmup, rate, pin)?;
                    println!("{}", serde_json::to_string(&r)?);
                }
            }
            Ok(())
        }
        Cmd::IpcSub(a) => {
            let c = a.case()?;
            let r = ipc::run_sub(&c, |port| {
                println!("READY {port}");
                let _ = std::io::stdout().flush();
            })?;
            println!("{}", serde_json::to_string(&r)?);
            Ok(())
        }
        Cmd::IpcPub(a) => ipc::run_pub(&a.case()?),
        Cmd::PdRow { timing, sched, load, seconds, warmup_s, cpu, dma_latency_zero } => {
            let absolute = match timing.as_str() {
                "absolute" => true,
                "relative" => false,
                o => bail!("--timing absolute|relative, not '{o}'"),
            };
            let fifo = match sched.as_str() {
                "fifo" => true,
                "other" => false,
                o => bail!("--sched fifo|other, not '{o}'"),
            };
            let load = match load.as_str() {
                "cpu" => true,
                "none" => false,
                o => bail!("--load none|cpu, not '{o}'"),
            };
            let r = pd_loop::run_row(&pd_loop::RowArgs { absolute, fifo, load, seconds, warmup_s, cpu: cpu_arg(&cpu)?, dma_latency_zero })?;
            println!("{}", serde_json::to_string(&r)?);
            Ok(())
        }
        Cmd::GatewayProbe { role, run, payload, samples, warmup, rate_hz, delay_s, timeout_s } => {
            let p = rt_bench::gateway::Probe::parse(&payload)?;
            match role.as_str() {
                "send" => rt_bench::gateway::run_send(&run, p, samples, warmup, rate_hz, delay_s),
                "recv" => {
                    println!("{}", serde_json::to_string(&rt_bench::gateway::run_recv(&run, p, samples, warmup, timeout_s)?)?);
                    Ok(())
                }
                o => bail!("--role send|recv, not {o:?}"),
            }
        }
        Cmd::Load { cpu } => pd_loop::load_forever(cpu_arg(&cpu)?),
        Cmd::DdsPeer { domain, interface, rate_hz, duration_s, mode_machine, crc } => {
            let plan = rt_bench::dds_peer::PeerPlan { domain_id: domain, interface, rate_hz, duration_s, mode_machine, crc };
            println!("{}", serde_json::to_string(&rt_bench::dds_peer::run(&plan)?)?);
            Ok(())
        }
    }
}
