//! The lockstep hand-over between the physics thread and a render thread (head cameras, the video): the physics
//! thread requests a frame of the state it just published once the render thread has taken the previous
//! snapshot, and before END waits until every requested frame is done. Counters only; the snapshot itself is
//! the caller's (a seqlock). Shared by [`crate::camera`] and [`crate::video`].

use rt_common::time::{monotonic_ns, Backoff};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// The counters and flags both sides read.
#[derive(Debug, Default)]
pub struct FrameGate {
    /// Lockstep: frames requested by the physics thread.
    pub requested: AtomicU64,
    /// Lockstep: frames whose snapshot the render thread has copied.
    pub taken: AtomicU64,
    /// Lockstep: frames rendered and delivered (published, or piped to the encoder).
    pub done: AtomicU64,
    /// The physics side asks the render thread to finish.
    pub stop: AtomicBool,
    /// The render thread gave up (its report says why): the physics side stops waiting for it.
    pub failed: AtomicBool,
}

impl FrameGate {
    /// Physics side, at a frame's state: waits until the previous request's snapshot was taken (the wait is
    /// added to `wait_ns`); Some(this request's number) when the caller may write the snapshot and then
    /// [`request`](Self::request) it, None when the render thread failed or the run is stopping.
    pub fn wait_for_taken(&self, wait_ns: &mut u64) -> Option<u64> {
        let w0 = monotonic_ns();
        let mut b = Backoff::new();
        let req = self.requested.load(Ordering::Relaxed);
        while self.taken.load(Ordering::Acquire) < req {
            if self.failed.load(Ordering::Relaxed) || rt_common::signals::stop_requested() {
                return None;
            }
            b.snooze();
        }
        *wait_ns += monotonic_ns() - w0;
        Some(req)
    }

    /// Physics side: the snapshot of request `req` (from [`wait_for_taken`](Self::wait_for_taken)) is written.
    pub fn request(&self, req: u64) {
        self.requested.store(req + 1, Ordering::Release);
    }

    /// Physics side, before END: waits until every requested frame is done (2 s at most once the run is
    /// stopping), the wait added to `wait_ns`.
    pub fn drain(&self, wait_ns: &mut u64) {
        let w0 = monotonic_ns();
        let mut b = Backoff::new();
        let req = self.requested.load(Ordering::Relaxed);
        while self.done.load(Ordering::Acquire) < req && !self.failed.load(Ordering::Relaxed) {
            if rt_common::signals::stop_requested() && monotonic_ns() - w0 > 2_000_000_000 {
                break;
            }
            b.snooze();
        }
        *wait_ns += monotonic_ns() - w0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_waits_for_the_previous_snapshot_and_drain_for_every_frame() {
        let g = FrameGate::default();
        let mut waited = 0;
        assert_eq!(g.wait_for_taken(&mut waited), Some(0), "nothing requested yet: no wait");
        g.request(0);
        g.taken.store(1, Ordering::Release);
        assert_eq!(g.wait_for_taken(&mut waited), Some(1));
        g.request(1);
        g.failed.store(true, Ordering::Release);
        assert_eq!(g.wait_for_taken(&mut waited), None, "a failed render thread is not waited for");
        g.drain(&mut waited); // failed: returns at once
        assert_eq!(g.requested.load(Ordering::Relaxed), 2);
    }
}
