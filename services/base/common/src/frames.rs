//! Camera frames over iceoryx2: a `[u8]` slice payload with a [`FrameHeader`] user header, on
//! `<run>/camera/<id>`, opened through [`crate::topics::CAMERA`].
//!
//! * [`FramePub`] loans a slice of exactly `data_bytes` from shared memory, lets the caller write
//!   the pixels **in place** (the sim's renderer reads the framebuffer straight into the loan),
//!   stamps the header (seq, epoch, layout version, wall time) and sends. No intermediate buffer.
//! * [`FrameSub`] hands out frames **borrowed from the shared-memory sample**: the header is
//!   validated with [`FrameHeader::validate`] (layout version, encoding, size, stride, declared vs
//!   received bytes, the receiver's limit) before the bytes are exposed; malformed or oversized
//!   frames are skipped and counted by reason ([`FrameStats`]).
//!
//! Zero-copy consumption (e.g. straight into an ONNX input tensor):
//!
//! ```ignore
//! let mut sub = topics::CAMERA.subscriber(&node, run, 0, 4, 640 * 480 * 3)?;
//! // Either a closure over the borrowed header and bytes…
//! sub.recv_with(|hdr, rgb| fill_tensor(hdr.width_px, hdr.height_px, hdr.stride_bytes, rgb))?;
//! // …or the sample guard itself (the bytes stay in shared memory while it lives).
//! if let Some(f) = sub.recv()? { use_frame(f.header(), f.data()); }
//! ```
//!
//! Every process opens a frame service with [`Qos::FRAMES`] and the same maximum frame size
//! semantics (the publisher's slice length is fixed at creation: `AllocationStrategy::Static`).

use crate::ipc::{IpcError, Qos, RtNode, Svc};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shared_types::frame::{FrameError, FrameHeader, FrameStats};
use shared_types::LAYOUT_VERSION;
use std::mem::MaybeUninit;

/// An opened frame service.
pub type FrameService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, [u8], FrameHeader>;
/// A received frame: the iceoryx2 sample (its bytes stay in shared memory while it lives).
pub type RawFrameSample = iceoryx2::sample::Sample<Svc, [u8], FrameHeader>;

/// Opens (or creates) the frame service `name` with the QoS table's settings for frames.
pub fn open_frames(node: &RtNode, name: &str) -> Result<FrameService, IpcError> {
    let qos = Qos::FRAMES;
    let sname = ServiceName::new(name).map_err(|e| IpcError::Service {
        service: name.into(),
        payload: "[u8]+FrameHeader",
        detail: format!("{e:?}"),
    })?;
    node.service_builder(&sname)
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeader>()
        .subscriber_max_buffer_size(qos.max_buffer)
        .history_size(qos.history)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(32)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::Service { service: name.into(), payload: "[u8]+FrameHeader", detail: format!("{e:?}") })
}

/// Publishes frames of at most `max_bytes` each, written in place into the shared-memory loan.
pub struct FramePub {
    inner: iceoryx2::port::publisher::Publisher<Svc, [u8], FrameHeader>,
    service: String,
    seq: u64,
    epoch: u32,
    max_bytes: usize,
    _svc: FrameService,
}

impl FramePub {
    /// A publisher on `name` whose frames hold at most `max_bytes` of data.
    pub fn new(node: &RtNode, name: &str, max_bytes: usize, epoch: u32) -> Result<Self, IpcError> {
        let svc = open_frames(node, name)?;
        let inner = svc
            .publisher_builder()
            .initial_max_slice_len(max_bytes.max(1))
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(2)
            .create()
            .map_err(|e| IpcError::Port { port: "publisher", service: name.into(), detail: format!("{e:?}") })?;
        Ok(Self { inner, service: name.into(), seq: 0, epoch, max_bytes, _svc: svc })
    }

    fn stamp(&self, hdr: &mut FrameHeader) {
        hdr.header.seq = self.seq;
        hdr.header.epoch = self.epoch;
        hdr.header.layout_version = LAYOUT_VERSION;
        if hdr.header.wall_time_ns == 0 {
            hdr.header.wall_time_ns = crate::time::monotonic_ns();
        }
    }

    /// Loans `hdr.data_bytes` of shared memory, calls `fill` with the **uninitialised** loan, then
    /// stamps the header and sends. `fill` may adjust the header (e.g. the wall time of the read).
    ///
    /// # Safety
    /// `fill` must initialise every byte of the slice when it returns `Ok` (e.g. `glReadPixels`
    /// through the slice's pointer). On `Err` nothing is sent.
    pub unsafe fn send_uninit<E>(
        &mut self,
        mut hdr: FrameHeader,
        fill: impl FnOnce(&mut [MaybeUninit<u8>], &mut FrameHeader) -> Result<(), E>,
    ) -> Result<Result<(), E>, IpcError> {
        let n = hdr.data_bytes as usize;
        if n > self.max_bytes {
            return Err(IpcError::Send {
                service: self.service.clone(),
                detail: format!("frame of {n} bytes exceeds this publisher's {} bytes", self.max_bytes),
            });
        }
        let _ = self.inner.update_connections();
        let mut sample =
            self.inner.loan_slice_uninit(n).map_err(|e| IpcError::Send { service: self.service.clone(), detail: format!("{e:?}") })?;
        if let Err(e) = fill(sample.payload_mut(), &mut hdr) {
            return Ok(Err(e));
        }
        self.stamp(&mut hdr);
        *sample.user_header_mut() = hdr;
        // SAFETY: the caller's `fill` initialised every byte (this function's contract).
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|e| IpcError::Send { service: self.service.clone(), detail: format!("{e:?}") })?;
        self.seq += 1;
        Ok(Ok(()))
    }

    /// Safe variant: the loan is zeroed first, then `fill` writes the pixels in place.
    pub fn send_with(&mut self, hdr: FrameHeader, fill: impl FnOnce(&mut [u8])) -> Result<(), IpcError> {
        // SAFETY: every byte is written (zero) before `fill` sees the slice as initialised.
        unsafe {
            self.send_uninit(hdr, |buf, _| {
                for b in buf.iter_mut() {
                    b.write(0);
                }
                let p = buf.as_mut_ptr().cast::<u8>();
                fill(std::slice::from_raw_parts_mut(p, buf.len()));
                Ok::<(), ()>(())
            })?
        }
        .ok();
        Ok(())
    }

    /// Frames sent.
    pub fn sent(&self) -> u64 {
        self.seq
    }

    /// Largest frame, bytes.
    pub fn max_bytes(&self) -> usize {
        self.max_bytes
    }

    /// Re-reads the subscriber list.
    pub fn refresh(&self) {
        let _ = self.inner.update_connections();
    }

    /// This port's id (a gateway skips its own frames).
    pub fn port_id(&self) -> iceoryx2::identifiers::UniquePublisherId {
        self.inner.id()
    }
}

/// A validated frame borrowed from shared memory.
pub struct Frame {
    sample: RawFrameSample,
}

impl Frame {
    /// The validated header.
    pub fn header(&self) -> &FrameHeader {
        self.sample.user_header()
    }
    /// The id of the publisher that sent it.
    pub fn publisher_id(&self) -> iceoryx2::identifiers::UniquePublisherId {
        self.sample.header().publisher_id()
    }
    /// The image bytes (`header().data_bytes` of them), in shared memory.
    pub fn data(&self) -> &[u8] {
        &self.sample.payload()[..self.sample.user_header().data_bytes as usize]
    }
}

/// Receives frames, validating each header before exposing the bytes.
pub struct FrameSub {
    inner: iceoryx2::port::subscriber::Subscriber<Svc, [u8], FrameHeader>,
    service: String,
    svc: FrameService,
    limit_bytes: usize,
    stats: FrameStats,
    last_error: Option<FrameError>,
}

impl FrameSub {
    /// A subscriber with `buffer` slots (≤ [`Qos::FRAMES`]'s max) that rejects frames larger than
    /// `limit_bytes`.
    pub fn new(node: &RtNode, name: &str, buffer: usize, limit_bytes: usize) -> Result<Self, IpcError> {
        let svc = open_frames(node, name)?;
        let inner = svc.subscriber_builder().buffer_size(buffer.clamp(1, Qos::FRAMES.max_buffer)).create().map_err(|e| IpcError::Port {
            port: "subscriber",
            service: name.into(),
            detail: format!("{e:?}"),
        })?;
        Ok(Self { inner, service: name.into(), svc, limit_bytes, stats: FrameStats::default(), last_error: None })
    }

    /// The next valid frame, if any. Malformed frames before it are skipped and counted.
    pub fn recv(&mut self) -> Result<Option<Frame>, IpcError> {
        loop {
            let s = self.inner.receive().map_err(|e| IpcError::Receive { service: self.service.clone(), detail: format!("{e:?}") })?;
            let Some(s) = s else { return Ok(None) };
            let hdr = *s.user_header();
            match self.stats.check(&hdr, s.payload().len(), self.limit_bytes) {
                Ok(()) => return Ok(Some(Frame { sample: s })),
                Err(e) => self.last_error = Some(e),
            }
        }
    }

    /// Calls `f` with the next valid frame's header and bytes, both borrowed from the shared-memory
    /// sample (no copy); the sample is released when `f` returns. `Ok(None)`: no frame waiting.
    pub fn recv_with<R>(&mut self, f: impl FnOnce(&FrameHeader, &[u8]) -> R) -> Result<Option<R>, IpcError> {
        Ok(self.recv()?.map(|fr| f(fr.header(), fr.data())))
    }

    /// Accepted and rejected counts.
    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// Why the last rejected frame was rejected.
    pub fn last_error(&self) -> Option<&FrameError> {
        self.last_error.as_ref()
    }

    /// Publishers connected.
    pub fn publishers(&self) -> usize {
        self.svc.dynamic_config().number_of_publishers()
    }

    /// Refreshes connections.
    pub fn refresh(&self) {
        let _ = self.inner.update_connections();
    }
}
