//! The heartbeat helper on a real iceoryx2 service: kind, state, pid, counter and the sim time the
//! service reached arrive at a subscriber of `<run>/supervisor/status`.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]
use rt_common::ipc::Heartbeat;
use shared_types::{ServiceKind, ServiceState};

#[test]
fn a_beat_carries_kind_state_counter_and_sim_time() {
    let run = format!("hb-{}", std::process::id());
    let node = rt_common::ipc::node(&run, "t").unwrap();
    let sub = rt_common::topics::SERVICE_STATUS.subscriber(&node, &run, 8).unwrap();
    let mut hb = Heartbeat::new(&node, &run, ServiceKind::Recorder, 3).unwrap();
    hb.beat_at(ServiceState::Running, 42, 1_500_000_000);
    hb.beat(ServiceState::Stopping, 43);
    let mut got = Vec::new();
    for _ in 0..200 {
        sub.refresh();
        while let Some(s) = sub.recv().unwrap() {
            got.push(s);
        }
        if got.len() == 2 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(got.len(), 2, "both beats arrive");
    assert_eq!(got[0].kind(), Ok(ServiceKind::Recorder));
    assert_eq!(got[0].state(), Ok(ServiceState::Running));
    assert_eq!((got[0].counter, got[0].header.sim_time_ns, got[0].header.epoch), (42, 1_500_000_000, 3));
    assert_eq!(got[0].pid, std::process::id());
    assert_eq!((got[1].counter, got[1].header.sim_time_ns), (43, 0), "a plain beat has no sim time");
}
