//! iceoryx2 service names outside the typed topic table. Every publish-subscribe topic (name, payload
//! type, QoS) is an entry of `rt_common::topics`, through which every process opens it; what is left
//! here is the one service that is not a topic. Every name is prefixed with the run's namespace
//! (`run_id`), so runs side by side never meet; the iceoryx2 file prefix is per run as well (see
//! `rt-common`).

/// The run's lock (an event service without payload): a second supervisor in the same namespace fails
/// to create it.
pub fn run_lock(run: &str) -> String {
    format!("{run}/supervisor/lock")
}
