//! The gateway's message on the link: an envelope around one iceoryx2 sample's bytes.
//!
//! ```text
//! "G1GW" | wire version u16 | kind u8 | 0 u8 | sent_mono_ns u64 | type name len u16 | type name | body
//! ```
//! `kind` says what `body` is: a typed payload's bytes ([`Kind::Typed`]: exactly `size_of::<T>()`), or a camera
//! frame ([`Kind::Frame`]: the `FrameHeader`'s bytes, then the image, raw or JPEG as the header's `encoding` says).
//! The type name is iceoryx2's (`g1rt.RobotState.v2`…): a receiver built from other `shared-types` refuses the
//! message by name instead of reading it as its own type. `sent_mono_ns` is the sending gateway's
//! `CLOCK_MONOTONIC` — only for the link's own figures (the receiver never trusts the sender's clock for
//! staleness, see [`crate::route`]).

use thiserror::Error;

/// Envelope magic.
pub const MAGIC: [u8; 4] = *b"G1GW";
/// Wire version; a peer with another one is refused.
pub const WIRE_VERSION: u16 = 1;
/// Bytes before the type name.
const FIXED: usize = 4 + 2 + 1 + 1 + 8 + 2;

/// What the body is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// A fixed-size payload's bytes.
    Typed = 0,
    /// `FrameHeader` bytes, then the image.
    Frame = 1,
    /// The gateway's heartbeat (body: the sender's side name).
    Heartbeat = 2,
}

/// Why a message from the link was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum WireError {
    /// Shorter than its own header says.
    #[error("message of {0} bytes is shorter than its envelope")]
    Short(usize),
    /// Not a gateway message.
    #[error("not a g1rt gateway message (magic {0:02x?})")]
    Magic([u8; 4]),
    /// Another wire version.
    #[error("peer gateway speaks wire version {found}, this one {WIRE_VERSION}: run the same build on both hosts")]
    Version {
        /// The peer's.
        found: u16,
    },
    /// Unknown kind byte.
    #[error("unknown message kind {0}")]
    Kind(u8),
    /// Another payload type (or layout version) than this host's for the same service.
    #[error("payload type {found:?} from the peer, {expected:?} here: both hosts must run the same shared-types")]
    TypeName {
        /// This host's.
        expected: String,
        /// The peer's.
        found: String,
    },
    /// A typed body of the wrong size.
    #[error("{type_name}: body of {found} bytes, {expected} expected")]
    Size {
        /// The type.
        type_name: String,
        /// Its size here.
        expected: usize,
        /// The body's.
        found: usize,
    },
}

/// A decoded envelope, borrowing the message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Envelope<'a> {
    /// What the body is.
    pub kind: Kind,
    /// The sending gateway's monotonic clock at send, ns.
    pub sent_mono_ns: u64,
    /// iceoryx2 type name of the payload (frames: of the `FrameHeader`).
    pub type_name: &'a str,
    /// The body.
    pub body: &'a [u8],
}

/// Writes the envelope for `type_name` into `out` (cleared first) and returns where the body starts; the
/// caller appends the body.
pub fn begin(out: &mut Vec<u8>, kind: Kind, sent_mono_ns: u64, type_name: &str) -> usize {
    out.clear();
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&WIRE_VERSION.to_le_bytes());
    out.push(kind as u8);
    out.push(0);
    out.extend_from_slice(&sent_mono_ns.to_le_bytes());
    let name = &type_name.as_bytes()[..type_name.len().min(u16::MAX as usize)];
    out.extend_from_slice(&(name.len() as u16).to_le_bytes());
    out.extend_from_slice(name);
    out.len()
}

/// Reads an envelope.
pub fn decode(msg: &[u8]) -> Result<Envelope<'_>, WireError> {
    if msg.len() < FIXED {
        return Err(WireError::Short(msg.len()));
    }
    let magic: [u8; 4] = msg[..4].try_into().unwrap_or_default();
    if magic != MAGIC {
        return Err(WireError::Magic(magic));
    }
    let version = u16::from_le_bytes([msg[4], msg[5]]);
    if version != WIRE_VERSION {
        return Err(WireError::Version { found: version });
    }
    let kind = match msg[6] {
        0 => Kind::Typed,
        1 => Kind::Frame,
        2 => Kind::Heartbeat,
        k => return Err(WireError::Kind(k)),
    };
    let sent_mono_ns = u64::from_le_bytes(msg[8..16].try_into().unwrap_or_default());
    let name_len = u16::from_le_bytes([msg[16], msg[17]]) as usize;
    if msg.len() < FIXED + name_len {
        return Err(WireError::Short(msg.len()));
    }
    let type_name = std::str::from_utf8(&msg[FIXED..FIXED + name_len]).map_err(|_| WireError::Short(msg.len()))?;
    Ok(Envelope { kind, sent_mono_ns, type_name, body: &msg[FIXED + name_len..] })
}

impl Envelope<'_> {
    /// The body, checked to be a `expected_name` of `expected_size` bytes.
    pub fn typed_body(&self, expected_name: &str, expected_size: usize) -> Result<&[u8], WireError> {
        if self.type_name != expected_name {
            return Err(WireError::TypeName { expected: expected_name.into(), found: self.type_name.into() });
        }
        if self.body.len() != expected_size {
            return Err(WireError::Size { type_name: expected_name.into(), expected: expected_size, found: self.body.len() });
        }
        Ok(self.body)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_envelope_round_trips_and_every_corruption_is_refused_by_name() {
        let mut m = Vec::new();
        let at = begin(&mut m, Kind::Typed, 42, "g1rt.JointTargets.v3");
        m.extend_from_slice(&[1, 2, 3, 4]);
        let e = decode(&m).unwrap();
        assert_eq!((e.kind, e.sent_mono_ns, e.type_name, e.body), (Kind::Typed, 42, "g1rt.JointTargets.v3", &[1u8, 2, 3, 4][..]));
        assert_eq!(at, m.len() - 4);
        assert_eq!(e.typed_body("g1rt.JointTargets.v3", 4).unwrap(), &[1, 2, 3, 4]);
        let wrong = e.typed_body("g1rt.JointTargets.v4", 4).unwrap_err();
        assert!(wrong.to_string().contains("g1rt.JointTargets.v3") && wrong.to_string().contains("same shared-types"), "{wrong}");
        assert!(matches!(e.typed_body("g1rt.JointTargets.v3", 8), Err(WireError::Size { expected: 8, found: 4, .. })));
        assert_eq!(decode(&m[..10]), Err(WireError::Short(10)));
        assert_eq!(decode(&m[..20]), Err(WireError::Short(20)), "the type name runs past the end");
        let mut bad = m.clone();
        bad[0] = b'X';
        assert!(matches!(decode(&bad), Err(WireError::Magic(_))));
        let mut v2 = m.clone();
        v2[4] = 2;
        assert!(decode(&v2).unwrap_err().to_string().contains("wire version 2"));
        let mut k = m.clone();
        k[6] = 9;
        assert_eq!(decode(&k), Err(WireError::Kind(9)));
    }
}
