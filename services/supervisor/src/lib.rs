//! The supervisor: resolves a pipeline, starts and watches the service processes of a run,
//! restarts crashed ones, swaps them live, stops them in order, and prints the run summary.
//!
//! Process management ([`machine`], [`slot`], [`swap`], [`spawn`], [`supervise`], [`summary`]) names no
//! part of the top layer: pipelines with `[task]` reach it through [`top`] only, compiled with the `top`
//! feature (default on).
#![warn(missing_docs)]

pub mod cleanup;
pub mod logger;
pub mod machine;
pub mod ports;
pub mod resolve;
pub mod slot;
pub mod spawn;
pub mod summary;
pub mod supervise;
pub mod swap;
pub mod top;

pub use logger::{fit_event, Logger};
