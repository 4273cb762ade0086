//! The Zenoh side of a gateway: one peer session over TCP (one host listens, the other connects; multicast
//! scouting off, so only the configured addresses are used), one publisher per forwarded path, one subscriber
//! for everything the peer sends, and the link's liveness from the peer's heartbeats.
//!
//! Key expressions: `g1rt/<link>/<side>/<topic path>` — `link` names the pair of gateways (both hosts' configs
//! say the same), `side` is the sender's (`robot` | `offboard`); each host's run namespace stays local.

use crate::route::Link;
use crate::GatewayError;
use std::collections::HashMap;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::Wait;

/// Where the session listens and whom it connects to (Zenoh endpoints, e.g. `tcp/10.0.0.2:7447`).
#[derive(Debug, Clone, Default)]
pub struct Endpoints {
    /// Listen here.
    pub listen: Vec<String>,
    /// Connect there (retried until the peer is up, and again after the link drops).
    pub connect: Vec<String>,
}

/// The Zenoh configuration of a gateway session.
pub fn zenoh_config(ep: &Endpoints) -> Result<zenoh::Config, GatewayError> {
    if ep.listen.is_empty() && ep.connect.is_empty() {
        return Err(GatewayError::Config("a gateway needs --listen or --connect (a Zenoh endpoint such as tcp/10.0.0.2:7447)".into()));
    }
    let mut c = zenoh::Config::default();
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v).map_err(|e| GatewayError::Config(format!("zenoh config {k} = {v}: {e}")))
    };
    set(&mut c, "mode", "\"peer\"")?;
    set(&mut c, "listen/endpoints", &json(&ep.listen))?;
    set(&mut c, "connect/endpoints", &json(&ep.connect))?;
    set(&mut c, "connect/exit_on_failure", "false")?;
    set(&mut c, "connect/timeout_ms", "-1")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    Ok(c)
}

/// The sender side of a topic path: what congestion does and how urgent it is. Every path drops under
/// congestion (the gateway's loop never waits for the link); frames at a lower priority than state and q_ref.
fn qos_for(path: &str) -> (CongestionControl, Priority) {
    if path.starts_with("camera/") {
        (CongestionControl::Drop, Priority::DataHigh)
    } else if matches!(path, "hit/q_ref" | "hit/gains" | "sim/state" | "tracker/targets") {
        (CongestionControl::Drop, Priority::RealTime)
    } else {
        // Never Block: during an outage the TX queue fills and a blocking put would stall the whole loop (the
        // link watch included: measured, the robot's end never saw the 2 s cut). What an outage drops is
        // periodic (status, heartbeats) or re-sent on link-up (the robot description).
        (CongestionControl::Drop, Priority::InteractiveHigh)
    }
}

/// A gateway's Zenoh session.
pub struct ZenohLink {
    session: zenoh::Session,
    prefix_out: String,
    prefix_in: String,
    pubs: HashMap<String, Publisher<'static>>,
    sub: Subscriber<FifoChannelHandler<Sample>>,
}

impl ZenohLink {
    /// Opens the session for link `link`, this host being `side` and the peer `peer_side`.
    pub fn open(ep: &Endpoints, link: &str, side: &str, peer_side: &str) -> Result<Self, GatewayError> {
        let z = |e: zenoh::Error| GatewayError::Link(e.to_string());
        let session = zenoh::open(zenoh_config(ep)?).wait().map_err(z)?;
        let prefix_out = format!("g1rt/{link}/{side}");
        let prefix_in = format!("g1rt/{link}/{peer_side}");
        let sub = session.declare_subscriber(format!("{prefix_in}/**")).with(zenoh::handlers::FifoChannel::new(4096)).wait().map_err(z)?;
        Ok(Self { session, prefix_out, prefix_in, pubs: HashMap::new(), sub })
    }

    /// Declares the publisher of `path` (before the loop: no allocation per message after this).
    pub fn declare(&mut self, path: &str) -> Result<(), GatewayError> {
        let (cc, pr) = qos_for(path);
        let p = self
            .session
            .declare_publisher(format!("{}/{path}", self.prefix_out))
            .congestion_control(cc)
            .priority(pr)
            .express(true)
            .wait()
            .map_err(|e| GatewayError::Link(e.to_string()))?;
        self.pubs.insert(path.to_string(), p);
        Ok(())
    }

    /// The next message from the peer: (topic path, bytes), waiting up to `timeout` for one.
    pub fn next(&self, timeout: std::time::Duration) -> Result<Option<(String, Vec<u8>)>, GatewayError> {
        let s = if timeout.is_zero() { self.sub.try_recv() } else { self.sub.recv_timeout(timeout) };
        let Some(s) = s.map_err(|e| GatewayError::Link(e.to_string()))? else { return Ok(None) };
        let key = s.key_expr().as_str();
        let path = key.strip_prefix(&self.prefix_in).and_then(|p| p.strip_prefix('/')).unwrap_or(key).to_string();
        Ok(Some((path, s.payload().to_bytes().into_owned())))
    }
}

impl Link for ZenohLink {
    fn put(&mut self, path: &str, msg: &[u8]) -> Result<(), GatewayError> {
        let p = self.pubs.get(path).ok_or_else(|| GatewayError::NotForwarded { path: path.into(), dir: "out" })?;
        p.put(msg).wait().map_err(|e| GatewayError::Link(e.to_string()))
    }
}
