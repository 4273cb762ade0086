//! Host-to-host gateway (two-host runs): chosen iceoryx2 services forwarded over **Zenoh** between the robot
//! computer and an off-board host. One gateway process per host; each carries exactly the services its
//! config names ([`route`]), as payload bytes plus iceoryx2 type name ([`wire`]), camera frames raw or JPEG
//! ([`codec`]), over one Zenoh peer session ([`link`]); [`gateway`] is the loop and the link's liveness;
//! [`service`] runs it as a service of a split pipeline (`scripts/start PIPELINE --host robot|offboard`).
//! Why a gateway of our own on `zenoh` 1.x rather than iceoryx2's Zenoh tunnel: README.md of this crate.
#![warn(missing_docs)]

pub mod codec;
pub mod gateway;
pub mod link;
pub mod netns;
pub mod route;
pub mod service;
pub mod wire;

use thiserror::Error;

/// What can go wrong in a gateway.
#[derive(Debug, Error)]
pub enum GatewayError {
    /// Bad configuration.
    #[error("gateway config: {0}")]
    Config(String),
    /// A service the gateway was not configured to carry.
    #[error("service {path:?} is not forwarded ({dir}): add it to the gateway's {dir} list, or run its peer on this host")]
    NotForwarded {
        /// The topic path.
        path: String,
        /// "in" or "out".
        dir: &'static str,
    },
    /// A path that is no topic of the runtime.
    #[error("{path:?} is not a service the gateway can carry (one of {known}, camera/<id>)", known = route::TYPED_PATHS.join(", "))]
    UnknownService {
        /// The path.
        path: String,
    },
    /// iceoryx2.
    #[error(transparent)]
    Ipc(#[from] rt_common::ipc::IpcError),
    /// A message from the peer refused.
    #[error("{path}: {e}")]
    Wire {
        /// The topic path.
        path: String,
        /// Why.
        e: wire::WireError,
    },
    /// Frame encoding or decoding.
    #[error("{path}: {detail}")]
    Codec {
        /// The topic path.
        path: String,
        /// Why.
        detail: String,
    },
    /// Zenoh.
    #[error("zenoh: {0}")]
    Link(String),
}
