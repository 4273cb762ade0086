//! Two processes: this test publishes RobotInfo, RobotStates and MotorCommands over iceoryx2 in its
//! own run namespace (with the sim's lockstep flow control: wait while more than half the recorder's
//! buffer is unacked); the `rt-recorder` process records them.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

mod common;

use common::*;
use rt_common::ipc::{self, Pub, Qos, Sub};
use rt_common::topics as ipc_topics;
use rt_recorder::reader;
use rt_recorder::writer::topics;
use shared_types::{Control, ControlKind, MotorCommand, RecorderAck, RobotInfo, RobotState, ServiceKind, ServiceState, ServiceStatus};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Run {
    id: String,
    dir: std::path::PathBuf,
    out: std::path::PathBuf,
    child: Child,
}

fn start(tag: &str) -> Run {
    start_with(tag, MIN_PIPELINE)
}

fn start_with(tag: &str, pipeline_text: &str) -> Run {
    let dir = scratch(tag);
    let pipeline = dir.join("pipeline.toml");
    std::fs::write(&pipeline, pipeline_text).unwrap();
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().subsec_nanos();
    let id = format!("rectest-{tag}-{}-{}", std::process::id(), nanos % 1_000_000);
    let out = dir.join("rec.mcap");
    let child = Command::new(env!("CARGO_BIN_EXE_rt-recorder"))
        .args(["--pipeline", pipeline.to_str().unwrap(), "--run-id", &id, "--epoch", "1", "--run-dir", dir.to_str().unwrap()])
        .args(["--out", out.to_str().unwrap()])
        .env("G1RT_GIT", "feedface")
        .stderr(Stdio::from(std::fs::File::create(dir.join("recorder.log")).unwrap()))
        .spawn()
        .unwrap();
    Run { id, dir, out, child }
}

fn wait_until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_micros(200));
    }
}

struct Publisher {
    info: Pub<RobotInfo>,
    states: Pub<RobotState>,
    commands: Pub<MotorCommand>,
    acks: Sub<RecorderAck>,
    status: Sub<ServiceStatus>,
    control: Pub<Control>,
    last_ack: Option<u64>,
}

impl Publisher {
    fn new(node: &ipc::RtNode, run: &str) -> Self {
        Self {
            info: ipc_topics::ROBOT_INFO.publisher(node, run, 1).unwrap(),
            states: ipc_topics::ROBOT_STATE.publisher(node, run, 1).unwrap(),
            commands: ipc_topics::MOTOR_COMMAND.publisher(node, run, 1).unwrap(),
            acks: ipc_topics::RECORDER_ACK.subscriber_max_buffer(node, run).unwrap(),
            status: ipc_topics::SERVICE_STATUS.subscriber_max_buffer(node, run).unwrap(),
            control: ipc_topics::CONTROL.publisher(node, run, 1).unwrap(),
            last_ack: None,
        }
    }

    fn wait_ready(&mut self) {
        wait_until("recorder READY", Duration::from_secs(10), || {
            while let Some(s) = self.status.recv().unwrap() {
                if s.kind() == Ok(ServiceKind::Recorder) && s.state() == Ok(ServiceState::Ready) {
                    assert_eq!(s.header.epoch, 1);
                    return true;
                }
            }
            false
        });
    }

    fn poll_acks(&mut self) {
        while let Some(a) = self.acks.recv().unwrap() {
            self.last_ack = Some(a.taken_through_seq);
        }
    }

    /// Publishes states 0..n (and a command per state), never more than half the recorder's buffer
    /// ahead of its ack, as the sim does in lockstep. Returns the most states ever unacked.
    fn publish(&mut self, n: u64, end: bool) -> u64 {
        let half = (Qos::STREAM.max_buffer / 2) as u64;
        let mut max_unacked = 0;
        for k in 0..n {
            let t0 = Instant::now();
            loop {
                self.poll_acks();
                let acked = self.last_ack.map_or(0, |a| a + 1);
                if k - acked.min(k) <= half {
                    max_unacked = max_unacked.max(k - acked.min(k));
                    break;
                }
                assert!(t0.elapsed() < Duration::from_secs(10), "no ack progress at state {k} (ack {:?})", self.last_ack);
                std::thread::yield_now();
            }
            self.states.send(&state(k, if end { n - 1 } else { u64::MAX })).unwrap();
            self.commands.send(&command(k)).unwrap();
        }
        max_unacked
    }
}

#[test]
fn recorder_killed_mid_run_leaves_a_readable_file() {
    let mut run = start("kill");
    let node = ipc::node(&run.id, "testpub").unwrap();
    let mut p = Publisher::new(&node, &run.id);
    p.wait_ready();
    p.info.send(&robot_info()).unwrap();
    let n = 2000u64;
    let max_unacked = p.publish(n, false);
    wait_until("every state acked", Duration::from_secs(10), || {
        p.poll_acks();
        p.last_ack == Some(n - 1)
    });
    // flush_ms = 50 in the pipeline: after a few flush periods everything taken is on disk.
    std::thread::sleep(Duration::from_millis(250));
    run.child.kill().unwrap(); // SIGKILL
    run.child.wait().unwrap();

    let buf = std::fs::read(&run.out).unwrap();
    let info = reader::info(&buf);
    assert!(!info.finished, "a killed recorder writes no summary");
    assert_eq!(info.topics[topics::BASE_POSE].messages, n, "{info:?}");
    assert_eq!(info.topics[topics::TORQUES].messages, n);
    assert_eq!(info.topics[topics::JOINT_STATES].messages, n / DECIMATION);
    let poses = reader::base_poses(&buf).unwrap();
    assert!(poses
        .iter()
        .enumerate()
        .all(|(k, pose)| pose.sim_ns == k as u64 * DT_NS && pose.pos[0] == state(k as u64, 0).base_pos_in_world_m[0]));
    let js = reader::topic_json(&buf, topics::JOINT_STATES).unwrap();
    assert_eq!(js[0]["name"][0], joint_name(0), "names from RobotInfo");
    assert_eq!(reader::metadata(&buf)["run"]["git_commit"], "feedface");
    eprintln!("kill test: max unacked states {max_unacked}");
    drop(p);
    drop(node);
    let (dead, cleaned) = ipc::cleanup_dead_nodes(&run.id);
    eprintln!("cleaned {cleaned}/{dead} dead nodes");
    cleanup(&run.dir);
    remove_namespace_shm(&run.id);
}

#[test]
fn recorder_finishes_on_end_and_reports_throughput() {
    let mut run = start("end");
    let node = ipc::node(&run.id, "testpub").unwrap();
    let mut p = Publisher::new(&node, &run.id);
    p.wait_ready();
    p.info.send(&robot_info()).unwrap();
    let n = 6000u64;
    let t0 = Instant::now();
    let max_unacked = p.publish(n, true);
    let pub_s = t0.elapsed().as_secs_f64();
    let status = loop {
        if let Some(s) = run.child.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(15), "recorder did not stop after END");
        std::thread::sleep(Duration::from_millis(5));
    };
    let total_s = t0.elapsed().as_secs_f64();
    assert!(status.success(), "{status:?}: {}", std::fs::read_to_string(run.dir.join("recorder.log")).unwrap_or_default());
    let buf = std::fs::read(&run.out).unwrap();
    let info = reader::info(&buf);
    assert!(info.finished);
    assert_eq!(info.topics[topics::BASE_POSE].messages, n);
    assert_eq!(info.topics[topics::TORQUES].messages, n);
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(run.dir.join("recorder.1.json")).unwrap()).unwrap();
    assert_eq!(report["stop_reason"], "end");
    assert_eq!(report["taken"]["states"], n);
    assert_eq!(report["taken"]["state_gaps"], 0);
    assert_eq!(report["last_ack"], n - 1);
    assert_eq!(report["topics"]["/sim/base_pose"], n);
    let msgs = report["messages"].as_u64().unwrap();
    eprintln!(
        "two-process throughput: {n} states + {n} commands published in {pub_s:.3} s ({:.0} states/s); recorder wrote {msgs} messages, {} bytes; {:.0} msg/s over the publish time; recorder says {:.0} msg/s; flush max {} ms; max unacked {max_unacked}; total incl. linger+finish {total_s:.3} s",
        n as f64 / pub_s,
        report["bytes"],
        msgs as f64 / pub_s,
        report["messages_per_s"].as_f64().unwrap(),
        report["flush_ms_max"],
    );
    drop(p);
    drop(node);
    cleanup(&run.dir);
    remove_namespace_shm(&run.id);
}

#[test]
fn recorder_finishes_on_sigterm() {
    let mut run = start("term");
    let node = ipc::node(&run.id, "testpub").unwrap();
    let mut p = Publisher::new(&node, &run.id);
    p.wait_ready();
    p.info.send(&robot_info()).unwrap();
    p.publish(50, false);
    // SAFETY: kill with a pid of our own child.
    assert_eq!(unsafe { libc::kill(run.child.id() as i32, libc::SIGTERM) }, 0);
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = run.child.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "recorder did not stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(5));
    };
    assert!(status.success(), "{status:?}");
    let buf = std::fs::read(&run.out).unwrap();
    let info = reader::info(&buf);
    assert!(info.finished);
    assert_eq!(info.topics[topics::BASE_POSE].messages, 50);
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(run.dir.join("recorder.1.json")).unwrap()).unwrap();
    assert_eq!(report["stop_reason"], "signal");
    drop(p);
    drop(node);
    cleanup(&run.dir);
    remove_namespace_shm(&run.id);
}

#[test]
fn recorder_stops_on_control_stop() {
    let mut run = start("stop");
    let node = ipc::node(&run.id, "testpub").unwrap();
    let mut p = Publisher::new(&node, &run.id);
    p.wait_ready();
    p.info.send(&robot_info()).unwrap();
    p.publish(100, false);
    p.control.send(&Control::new(ControlKind::Stop, None)).unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = run.child.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "recorder did not stop on STOP");
        std::thread::sleep(Duration::from_millis(5));
    };
    assert!(status.success());
    let buf = std::fs::read(&run.out).unwrap();
    let info = reader::info(&buf);
    assert!(info.finished);
    assert_eq!(info.topics[topics::BASE_POSE].messages, 100, "everything before STOP drained");
    drop(p);
    drop(node);
    cleanup(&run.dir);
    remove_namespace_shm(&run.id);
}

fn cpu_ticks(pid: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let fields: Vec<&str> = stat.rsplit_once(')').unwrap().1.split_whitespace().collect();
    fields[11].parse::<u64>().unwrap() + fields[12].parse::<u64>().unwrap()
}

/// CPU the recorder takes while states come at 200 Hz for 3 s (printed; `--ignored` to run).
#[test]
#[ignore = "a measurement, not a check: prints the recorder's CPU share (scripts/bench has the figures); run with --ignored"]
fn cpu_at_200_hz() {
    for mode in ["lockstep", "realtime"] {
        let mut run = start_with(&format!("cpu-{mode}"), &MIN_PIPELINE.replace("mode = \"lockstep\"", &format!("mode = \"{mode}\"")));
        let node = ipc::node(&run.id, "testpub").unwrap();
        let mut p = Publisher::new(&node, &run.id);
        p.wait_ready();
        p.info.send(&robot_info()).unwrap();
        let pid = run.child.id();
        let a = cpu_ticks(pid);
        let t0 = Instant::now();
        let n = 600u64;
        let start = rt_common::time::monotonic_ns();
        for k in 0..n {
            rt_common::time::sleep_until_ns(start + k * DT_NS);
            p.states.send(&state(k, n - 1)).unwrap();
            p.commands.send(&command(k)).unwrap();
        }
        let b = cpu_ticks(pid);
        let s = t0.elapsed().as_secs_f64();
        eprintln!("{mode}: recorder CPU at 200 Hz: {:.1} % of one core", (b - a) as f64 / 100.0 / s * 100.0);
        run.child.wait().unwrap();
        drop(p);
        drop(node);
        cleanup(&run.dir);
        remove_namespace_shm(&run.id);
    }
}
