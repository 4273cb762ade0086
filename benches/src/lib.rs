//! Performance figures of the runtime (`scripts/bench`): two-process IPC one-way latency over
//! iceoryx2 (busy-poll and event wake-up), Unix and TCP sockets and an in-process crossbeam floor;
//! the PD loop's period error; the pipeline latency from a realtime run. See benches/README.md.

pub mod dds_peer;
pub mod eval;
pub mod eval_table;
pub mod gateway;
pub mod hist;
pub mod hit;
pub mod ipc;
pub mod orchestrate;
pub mod pd_loop;
pub mod plot;
pub mod report;
/// Hypervisor steal time over an interval (moved to `rt_common`: realtime summaries record it too).
pub use rt_common::steal;
