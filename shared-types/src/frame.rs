//! Camera frames: the header that travels with a `[u8]` frame payload (as iceoryx2 user header),
//! and the checks a receiver runs before touching the bytes. A malformed or oversized frame is
//! rejected with the reason, never read out of bounds.

use crate::{Header, HeaderError, LAYOUT_VERSION};
use iceoryx2::prelude::ZeroCopySend;

/// Frame encodings.
pub mod encoding {
    /// 8-bit RGB, 3 bytes per pixel.
    pub const RGB8: u32 = 1;
    /// 8-bit BGR, 3 bytes per pixel.
    pub const BGR8: u32 = 2;
    /// 8-bit grey, 1 byte per pixel.
    pub const MONO8: u32 = 3;
    /// JPEG, any size up to the limit.
    pub const JPEG: u32 = 4;
    /// Name of an encoding (foxglove.RawImage / CompressedImage names).
    pub fn name(e: u32) -> Option<&'static str> {
        match e {
            RGB8 => Some("rgb8"),
            BGR8 => Some("bgr8"),
            MONO8 => Some("mono8"),
            JPEG => Some("jpeg"),
            _ => None,
        }
    }
    /// Bytes per pixel of a raw encoding (None for compressed or unknown).
    pub fn bytes_per_pixel(e: u32) -> Option<u32> {
        match e {
            RGB8 | BGR8 => Some(3),
            MONO8 => Some(1),
            _ => None,
        }
    }
}

/// Largest width or height accepted.
pub const MAX_SIDE_PX: u32 = 8192;

/// Header of one camera frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("g1rt.FrameHeader.v1")]
pub struct FrameHeader {
    /// Common header (seq, sim time, wall time, layout version, epoch).
    pub header: Header,
    /// Camera index (0 = left, 1 = right).
    pub camera_id: u32,
    /// Width, px.
    pub width_px: u32,
    /// Height, px.
    pub height_px: u32,
    /// [`encoding`].
    pub encoding: u32,
    /// Bytes per row (raw encodings; ≥ width × bytes per pixel).
    pub stride_bytes: u32,
    /// Bytes of image data in the payload.
    pub data_bytes: u32,
}

/// Why a frame was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Writer of another layout.
    #[error(transparent)]
    Layout(#[from] HeaderError),
    /// Unknown encoding id.
    #[error("unknown frame encoding {0}")]
    UnknownEncoding(u32),
    /// Zero or oversized dimensions.
    #[error("frame size {width}×{height} px is outside 1..={max} px per side")]
    BadSize {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Limit.
        max: u32,
    },
    /// Row stride smaller than a row.
    #[error("stride {stride} bytes is smaller than a row of {row} bytes")]
    StrideTooSmall {
        /// Stride.
        stride: u32,
        /// Row bytes.
        row: u64,
    },
    /// The header's size doesn't match what the encoding needs.
    #[error("frame declares {declared} bytes of data, {width}×{height} {enc} needs {needed}")]
    SizeMismatch {
        /// Declared.
        declared: u32,
        /// Needed.
        needed: u64,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Encoding.
        enc: &'static str,
    },
    /// More data than the receiver accepts.
    #[error("frame of {bytes} bytes exceeds the limit of {limit} bytes")]
    Oversized {
        /// Declared bytes.
        bytes: u64,
        /// Limit.
        limit: u64,
    },
    /// The payload is shorter than the header declares.
    #[error("frame payload holds {payload} bytes, the header declares {declared}")]
    Truncated {
        /// Bytes in the payload.
        payload: u64,
        /// Declared.
        declared: u64,
    },
}

impl FrameHeader {
    /// Checks the header against the payload it came with and the receiver's limit.
    pub fn validate(&self, payload_len: usize, limit_bytes: usize) -> Result<(), FrameError> {
        self.header.check("FrameHeader")?;
        let enc = encoding::name(self.encoding).ok_or(FrameError::UnknownEncoding(self.encoding))?;
        let (w, h) = (self.width_px, self.height_px);
        if w == 0 || h == 0 || w > MAX_SIDE_PX || h > MAX_SIDE_PX {
            return Err(FrameError::BadSize { width: w, height: h, max: MAX_SIDE_PX });
        }
        if self.data_bytes as u64 > limit_bytes as u64 {
            return Err(FrameError::Oversized { bytes: self.data_bytes as u64, limit: limit_bytes as u64 });
        }
        if let Some(bpp) = encoding::bytes_per_pixel(self.encoding) {
            let row = w as u64 * bpp as u64;
            if (self.stride_bytes as u64) < row {
                return Err(FrameError::StrideTooSmall { stride: self.stride_bytes, row });
            }
            let needed = self.stride_bytes as u64 * h as u64;
            if needed != self.data_bytes as u64 {
                return Err(FrameError::SizeMismatch { declared: self.data_bytes, needed, width: w, height: h, enc });
            }
        } else if self.data_bytes == 0 {
            return Err(FrameError::SizeMismatch { declared: 0, needed: 1, width: w, height: h, enc });
        }
        if (payload_len as u64) < self.data_bytes as u64 {
            return Err(FrameError::Truncated { payload: payload_len as u64, declared: self.data_bytes as u64 });
        }
        Ok(())
    }

    /// A header for a raw frame of this size (stride = width × bpp).
    pub fn raw(camera_id: u32, width_px: u32, height_px: u32, enc: u32) -> Self {
        let bpp = encoding::bytes_per_pixel(enc).unwrap_or(1);
        Self {
            header: Header { layout_version: LAYOUT_VERSION, ..Default::default() },
            camera_id,
            width_px,
            height_px,
            encoding: enc,
            stride_bytes: width_px * bpp,
            data_bytes: width_px * bpp * height_px,
        }
    }
}

/// Counts of accepted and rejected frames, by reason (no allocation).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct FrameStats {
    /// Accepted.
    pub accepted: u64,
    /// Rejected: layout, encoding, size, stride, size mismatch, oversized, truncated.
    pub rejected: [u64; 7],
}

impl FrameStats {
    /// Validates and counts.
    pub fn check(&mut self, h: &FrameHeader, payload_len: usize, limit: usize) -> Result<(), FrameError> {
        let r = h.validate(payload_len, limit);
        match &r {
            Ok(()) => self.accepted += 1,
            Err(e) => {
                let i = match e {
                    FrameError::Layout(_) => 0,
                    FrameError::UnknownEncoding(_) => 1,
                    FrameError::BadSize { .. } => 2,
                    FrameError::StrideTooSmall { .. } => 3,
                    FrameError::SizeMismatch { .. } => 4,
                    FrameError::Oversized { .. } => 5,
                    FrameError::Truncated { .. } => 6,
                };
                self.rejected[i] += 1;
            }
        }
        r
    }
    /// Total rejected.
    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }
}
