//! Camera frame → model input: the one copy after rendering. The 25 Hz loop never touches pixels;
//! the inference thread converts each frame straight from the shared-memory sample (RGB8 rows,
//! `stride_bytes` apart) into the preallocated `image` tensor (f32 CHW in [0, 1]).

use shared_types::frame::{encoding, FrameHeader};

/// Why a frame cannot feed the model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameInputError {
    /// Not RGB8.
    #[error("camera {camera}: frame encoding {found} — the skill needs rgb8")]
    Encoding {
        /// Camera id.
        camera: u32,
        /// Encoding name or id.
        found: String,
    },
    /// Size differs from the contract.
    #[error("camera {camera}: frame is {found_w}×{found_h} px, the skill's contract says {want_w}×{want_h}")]
    Size {
        /// Camera id.
        camera: u32,
        /// Found.
        found_w: u32,
        /// Found.
        found_h: u32,
        /// Contract.
        want_w: u32,
        /// Contract.
        want_h: u32,
    },
    /// Fewer bytes than the header says.
    #[error("camera {camera}: frame payload has {have} bytes, needs {need}")]
    Short {
        /// Camera id.
        camera: u32,
        /// Bytes present.
        have: usize,
        /// Bytes needed.
        need: usize,
    },
}

/// Writes one RGB8 frame into `out` (3 × H × W f32, channel-major, values / 255). This is the only
/// place pixels are copied after rendering.
#[inline]
pub fn frame_into_chw(hdr: &FrameHeader, bytes: &[u8], want_w: u32, want_h: u32, out: &mut [f32]) -> Result<(), FrameInputError> {
    if hdr.encoding != encoding::RGB8 {
        return Err(FrameInputError::Encoding {
            camera: hdr.camera_id,
            found: encoding::name(hdr.encoding).map(str::to_string).unwrap_or_else(|| hdr.encoding.to_string()),
        });
    }
    if hdr.width_px != want_w || hdr.height_px != want_h {
        return Err(FrameInputError::Size { camera: hdr.camera_id, found_w: hdr.width_px, found_h: hdr.height_px, want_w, want_h });
    }
    let (w, h) = (want_w as usize, want_h as usize);
    let stride = (hdr.stride_bytes as usize).max(3 * w);
    let need = stride * (h - 1) + 3 * w;
    if bytes.len() < need {
        return Err(FrameInputError::Short { camera: hdr.camera_id, have: bytes.len(), need });
    }
    assert_eq!(out.len(), 3 * w * h, "image tensor slot size");
    let plane = w * h;
    let (r, rest) = out.split_at_mut(plane);
    let (g, b) = rest.split_at_mut(plane);
    const INV: f32 = 1.0 / 255.0;
    for y in 0..h {
        let row = &bytes[y * stride..y * stride + 3 * w];
        let o = y * w;
        for (x, px) in row.chunks_exact(3).enumerate() {
            r[o + x] = px[0] as f32 * INV;
            g[o + x] = px[1] as f32 * INV;
            b[o + x] = px[2] as f32 * INV;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hdr(w: u32, h: u32, stride: u32) -> FrameHeader {
        FrameHeader {
            camera_id: 1,
            width_px: w,
            height_px: h,
            encoding: encoding::RGB8,
            stride_bytes: stride,
            data_bytes: stride * h,
            ..Default::default()
        }
    }

    #[test]
    fn rgb_rows_with_padding_become_chw_planes() {
        let (w, h, stride) = (3u32, 2u32, 12u32);
        let mut bytes = vec![0u8; (stride * h) as usize];
        for y in 0..h as usize {
            for x in 0..w as usize {
                let p = y * stride as usize + 3 * x;
                bytes[p] = (10 * (y * 3 + x)) as u8;
                bytes[p + 1] = 255;
                bytes[p + 2] = 0;
            }
        }
        let mut out = vec![-1.0f32; 18];
        frame_into_chw(&hdr(w, h, stride), &bytes, w, h, &mut out).unwrap();
        assert!((out[4] - 40.0 / 255.0).abs() < 1e-7, "R of (x=1, y=1)");
        assert!(out[6..12].iter().all(|&v| v == 1.0), "G plane");
        assert!(out[12..].iter().all(|&v| v == 0.0), "B plane");
    }

    #[test]
    fn wrong_size_encoding_and_short_payloads_are_named() {
        let mut out = vec![0.0f32; 3 * 320 * 240];
        let e = frame_into_chw(&hdr(640, 480, 1920), &vec![0; 1920 * 480], 320, 240, &mut out).unwrap_err().to_string();
        assert!(e.contains("640×480") && e.contains("320×240"), "{e}");
        let mut h = hdr(320, 240, 960);
        h.encoding = encoding::MONO8;
        let e = frame_into_chw(&h, &vec![0; 960 * 240], 320, 240, &mut out).unwrap_err().to_string();
        assert!(e.contains("mono8") && e.contains("rgb8"), "{e}");
        let e = frame_into_chw(&hdr(320, 240, 960), &[0; 100], 320, 240, &mut out).unwrap_err().to_string();
        assert!(e.contains("100 bytes"), "{e}");
    }
}
