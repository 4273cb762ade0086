//! Two real network stacks: the robot and offboard gateways in two network namespaces joined by a veth pair,
//! each with a private /dev/shm and /tmp (rt_gateway::netns). The link comes up, is cut for 2 s (`ip link set
//! … down` on the robot's end), and comes back: both sides report the loss after their timeout and the
//! recovery, on this machine's one monotonic clock; the figures are printed.
//!
//! Needs root and iproute2 (network and mount namespaces): `#[ignore]`d for that reason; run it with
//! `cargo test --release -p rt-gateway --test netns -- --ignored --nocapture` as root.

use rt_common::time::monotonic_ns;
use rt_gateway::netns::TwoHosts;
use serde_json::Value;
use std::time::Duration;

const TIMEOUT_MS: u64 = 300;

fn gateway(hosts: &TwoHosts, robot: bool, report: &std::path::Path) -> std::process::Child {
    let exe = env!("CARGO_BIN_EXE_rt-gateway");
    let (side, ep, routes) = if robot {
        ("robot", format!("--listen tcp/{}:7447", hosts.robot_addr), "--out sim/state --in hit/q_ref")
    } else {
        ("offboard", format!("--connect tcp/{}:7447", hosts.robot_addr), "--in sim/state --out hit/q_ref")
    };
    let script = format!(
        "exec {exe} --run cut{side} --link cut --side {side} {ep} {routes} --link-timeout-ms {TIMEOUT_MS} --report {} 2>{}.log",
        report.display(),
        report.display()
    );
    hosts.on(robot, &script).spawn().expect("ip netns exec")
}

fn events(report: &std::path::Path) -> Vec<(u64, bool)> {
    let v: Value = serde_json::from_str(&std::fs::read_to_string(report).expect("report")).expect("report JSON");
    let ev = v["link_events"].as_array().expect("link_events");
    ev.iter().map(|e| (e["at_ns"].as_u64().expect("at_ns"), e["up"].as_bool().expect("up"))).collect()
}

#[test]
#[ignore = "needs root and iproute2 (network and mount namespaces); run with --ignored as root"]
fn a_two_second_link_cut_is_seen_on_both_hosts_and_both_recover() {
    let hosts = TwoHosts::make("g1gwt", 9).expect("two network namespaces (root and iproute2 needed)");
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let (rr, ro) = (dir.join("netns-robot.json"), dir.join("netns-offboard.json"));
    let _ = (std::fs::remove_file(&rr), std::fs::remove_file(&ro));
    let mut r = gateway(&hosts, true, &rr);
    let mut o = gateway(&hosts, false, &ro);
    std::thread::sleep(Duration::from_secs(3));
    let cut_ns = monotonic_ns();
    hosts.set_link(false).unwrap();
    std::thread::sleep(Duration::from_secs(2));
    hosts.set_link(true).unwrap();
    let back_ns = monotonic_ns();
    std::thread::sleep(Duration::from_secs(8));
    for c in [&mut r, &mut o] {
        // SAFETY: kill with a pid of our own child.
        unsafe { libc::kill(c.id() as i32, libc::SIGINT) };
        let _ = c.wait();
    }
    for (side, report) in [("robot", &rr), ("offboard", &ro)] {
        let ev = events(report);
        println!(
            "{side}: link events (ms from the cut): {:?}",
            ev.iter().map(|&(t, up)| ((t as f64 - cut_ns as f64) * 1e-6, up)).collect::<Vec<_>>()
        );
        assert!(ev.len() >= 3 && ev[0].1 && !ev[1].1 && ev[2].1, "{side}: up, down, up expected: {ev:?}");
        assert!(ev[0].0 < cut_ns, "{side}: up before the cut");
        let lost_ms = (ev[1].0 - cut_ns) as f64 * 1e-6;
        let recovered_ms = (ev[2].0 as f64 - back_ns as f64) * 1e-6;
        println!(
            "{side}: link lost {lost_ms:.0} ms after the cut (timeout {TIMEOUT_MS} ms), back {recovered_ms:.0} ms after the link returned"
        );
        // The peer's last heartbeat (every 100 ms) came up to one period before the cut.
        assert!(lost_ms >= (TIMEOUT_MS - 100) as f64 && lost_ms < 2000.0, "{side}: loss seen {lost_ms} ms after the cut");
        assert!((0.0..8000.0).contains(&recovered_ms), "{side}: recovered {recovered_ms} ms after the link returned");
    }
}
