//! The gateway loop and the link's liveness.
//!
//! Each [`Gateway::step`] sends every local sample waiting on an Out route, delivers the peer's messages to
//! their In routes, sends a heartbeat every `heartbeat_ms` and updates the link state: the link is up while
//! anything from the peer arrived within `link_timeout_ms` (the receiver's own clock), down otherwise. The
//! loop itself never blocks longer than `idle_wait` (the wait for the peer's next message).

use crate::route::{Link, Route};
use crate::wire::{self, Kind};
use crate::GatewayError;
use serde::Serialize;

/// Path of the heartbeat messages.
pub const HEARTBEAT_PATH: &str = "_heartbeat";

/// Messages from the peer (the Zenoh subscriber; a queue in tests).
pub trait Source {
    /// The next (topic path, bytes), waiting at most `timeout`.
    fn next(&mut self, timeout: std::time::Duration) -> Result<Option<(String, Vec<u8>)>, GatewayError>;
}

impl Source for crate::link::ZenohLink {
    fn next(&mut self, timeout: std::time::Duration) -> Result<Option<(String, Vec<u8>)>, GatewayError> {
        crate::link::ZenohLink::next(self, timeout)
    }
}

/// A change of the link's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LinkEvent {
    /// Monotonic ns of this host.
    pub at_ns: u64,
    /// Up (true) or down.
    pub up: bool,
}

/// The link's liveness on the receiver's clock.
#[derive(Debug, Clone)]
pub struct LinkWatch {
    timeout_ns: u64,
    last_rx_ns: Option<u64>,
    up: bool,
}

impl LinkWatch {
    /// Down until the peer's first message; down again `timeout_ns` after its last.
    pub fn new(timeout_ns: u64) -> Self {
        Self { timeout_ns, last_rx_ns: None, up: false }
    }

    /// Something from the peer arrived at `now_ns`; Some(event) when that brings the link up.
    pub fn on_rx(&mut self, now_ns: u64) -> Option<LinkEvent> {
        self.last_rx_ns = Some(now_ns);
        (!std::mem::replace(&mut self.up, true)).then_some(LinkEvent { at_ns: now_ns, up: true })
    }

    /// Some(event) when the peer has been silent for the timeout.
    pub fn poll(&mut self, now_ns: u64) -> Option<LinkEvent> {
        let silent = self.last_rx_ns.is_some_and(|t| now_ns.saturating_sub(t) > self.timeout_ns);
        (self.up && silent).then(|| {
            self.up = false;
            LinkEvent { at_ns: now_ns, up: false }
        })
    }

    /// Up now.
    pub fn is_up(&self) -> bool {
        self.up
    }
}

/// Per-route figures.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RouteStats {
    /// Topic path.
    pub path: String,
    /// Samples sent to the peer.
    pub out: u64,
    /// Messages of the peer published here.
    pub delivered: u64,
    /// Messages of the peer refused (the last reason in `last_error`).
    pub refused: u64,
    /// Why the last one was refused.
    pub last_error: Option<String>,
}

/// The gateway's report (its `report.json`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct GatewayReport {
    /// This host's side.
    pub side: String,
    /// One per route.
    pub routes: Vec<RouteStats>,
    /// Messages for paths this gateway does not carry in (each named once in `unrouted_paths`).
    pub unrouted: u64,
    /// Those paths.
    pub unrouted_paths: Vec<String>,
    /// Link state changes.
    pub link_events: Vec<LinkEvent>,
    /// Heartbeats sent.
    pub heartbeats: u64,
}

/// One host's gateway: its routes, the link and the watch.
pub struct Gateway<L: Link + Source> {
    routes: Vec<Box<dyn Route>>,
    link: L,
    watch: LinkWatch,
    heartbeat_ns: u64,
    next_beat_ns: u64,
    buf: Vec<u8>,
    report: GatewayReport,
}

impl<L: Link + Source> Gateway<L> {
    /// A gateway on `link` with `routes`, beating every `heartbeat_ns`, the link down after `link_timeout_ns`.
    pub fn new(side: &str, routes: Vec<Box<dyn Route>>, link: L, heartbeat_ns: u64, link_timeout_ns: u64) -> Self {
        let report = GatewayReport {
            side: side.into(),
            routes: routes.iter().map(|r| RouteStats { path: r.path().into(), ..Default::default() }).collect(),
            ..Default::default()
        };
        Self {
            routes,
            link,
            watch: LinkWatch::new(link_timeout_ns),
            heartbeat_ns,
            next_beat_ns: 0,
            buf: Vec::with_capacity(1 << 20),
            report,
        }
    }

    /// One pass: Out routes, the peer's messages (waiting up to `idle_wait` when nothing went out), heartbeat,
    /// link state. Returns the messages moved and the link event of this pass, if any.
    pub fn step(&mut self, now_ns: impl Fn() -> u64, idle_wait: std::time::Duration) -> Result<(usize, Option<LinkEvent>), GatewayError> {
        let mut moved = 0;
        for (r, st) in self.routes.iter_mut().zip(self.report.routes.iter_mut()) {
            let n = r.pump(&mut self.link, &mut self.buf, now_ns())?;
            st.out += n as u64;
            moved += n;
        }
        let mut wait = if moved == 0 { idle_wait } else { std::time::Duration::ZERO };
        let mut event = None;
        while let Some((path, msg)) = self.link.next(wait)? {
            wait = std::time::Duration::ZERO;
            let now = now_ns();
            if let Some(e) = self.watch.on_rx(now) {
                event = Some(e);
                self.report.link_events.push(e);
                // The peer (re)connected: what it may have missed of the latched services, again.
                for r in self.routes.iter_mut() {
                    r.resend_latched(&mut self.link, &mut self.buf, now)?;
                }
            }
            moved += self.deliver(&path, &msg, now) as usize;
        }
        let now = now_ns();
        if now >= self.next_beat_ns {
            self.next_beat_ns = now + self.heartbeat_ns;
            wire::begin(&mut self.buf, Kind::Heartbeat, now, "");
            self.buf.extend_from_slice(self.report.side.as_bytes());
            self.link.put(HEARTBEAT_PATH, &self.buf)?;
            self.report.heartbeats += 1;
        }
        if let Some(e) = self.watch.poll(now) {
            event = Some(e);
            self.report.link_events.push(e);
        }
        Ok((moved, event))
    }

    /// One message of the peer: true when published here.
    fn deliver(&mut self, path: &str, msg: &[u8], now_ns: u64) -> bool {
        if path == HEARTBEAT_PATH {
            return false;
        }
        let Some(i) = self.routes.iter().position(|r| r.path() == path) else {
            self.report.unrouted += 1;
            if !self.report.unrouted_paths.iter().any(|p| p == path) {
                eprintln!("rt-gateway: the peer sends {path:?}, which this gateway does not carry in (ignored; add it to the in list)");
                self.report.unrouted_paths.push(path.into());
            }
            return false;
        };
        let r =
            wire::decode(msg).map_err(|e| GatewayError::Wire { path: path.into(), e }).and_then(|env| self.routes[i].deliver(&env, now_ns));
        let st = &mut self.report.routes[i];
        match r {
            Ok(()) => {
                st.delivered += 1;
                true
            }
            Err(e) => {
                if st.refused == 0 {
                    eprintln!("rt-gateway: refused a message: {e}");
                }
                st.refused += 1;
                st.last_error = Some(e.to_string());
                false
            }
        }
    }

    /// Link up now.
    pub fn link_up(&self) -> bool {
        self.watch.is_up()
    }

    /// The figures so far.
    pub fn report(&self) -> &GatewayReport {
        &self.report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn the_link_is_down_until_the_peer_speaks_and_again_after_its_timeout() {
        let mut w = LinkWatch::new(500 * MS);
        assert_eq!(w.poll(10 * MS), None, "never up: no down event");
        assert_eq!(w.on_rx(100 * MS), Some(LinkEvent { at_ns: 100 * MS, up: true }));
        assert_eq!(w.on_rx(200 * MS), None, "already up");
        assert_eq!(w.poll(700 * MS), None, "exactly the timeout: still up");
        assert_eq!(w.poll(701 * MS), Some(LinkEvent { at_ns: 701 * MS, up: false }));
        assert_eq!(w.poll(800 * MS), None, "one event per change");
        assert!(!w.is_up());
        assert_eq!(w.on_rx(2_000 * MS), Some(LinkEvent { at_ns: 2_000 * MS, up: true }), "recovers");
    }
}
