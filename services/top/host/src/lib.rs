//! `rt-top-host`: the paper's top layer as the supervisor process hosts it (pipelines with `[task]`).
//!
//! The pure logic (planner, verdicts, selector, privileged checks) is in `rt-vlm`; this crate wires it to
//! the run: a frame-grabber thread, the task thread (planner / monitor / selector, SET_SKILL and STOP on
//! `<run>/supervisor/control`, the lockstep gate's `<run>/supervisor/task_ack`), and the summary's `task`.
//! `rt-supervisor` links it behind its `top` feature; nothing of the process manager depends on it.
#![warn(missing_docs)]

pub mod task;

pub use task::{RgbFrame, TaskMsg, TaskSetup, TaskThreads};
