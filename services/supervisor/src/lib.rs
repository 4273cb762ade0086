//! The supervisor: resolves a pipeline, starts and watches the service processes of a run,
//! restarts crashed ones, stops them in order, and prints the run summary.
pub mod cleanup;
pub mod resolve;
pub mod summary;
pub mod supervise;
pub mod task;
