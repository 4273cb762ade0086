//! Camera frames on the link: raw (the RGB8 bytes as rendered) or JPEG (`image`'s baseline encoder, quality
//! from the config). Each host's processes see raw RGB8 only: the receiving gateway decodes JPEG before it
//! publishes, so a skill reads the same layout either way — but not the same pixels (JPEG is lossy), which is
//! why a skill's success over a JPEG link is measured with JPEG frames.

use image::codecs::jpeg::{JpegDecoder, JpegEncoder};
use image::{ColorType, ImageDecoder};
use shared_types::frame::{encoding, FrameHeader};

/// How frames cross the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameCodec {
    /// As rendered.
    Raw,
    /// JPEG of this quality (1–100).
    Jpeg {
        /// Encoder quality.
        quality: u8,
    },
}

impl FrameCodec {
    /// `raw` or `jpeg` (with `quality`), as the config spells it.
    pub fn parse(name: &str, quality: u8) -> Result<Self, String> {
        match name {
            "raw" => Ok(Self::Raw),
            "jpeg" if (1..=100).contains(&quality) => Ok(Self::Jpeg { quality }),
            "jpeg" => Err(format!("jpeg quality {quality} is not in 1..=100")),
            other => Err(format!("frame encoding {other:?} is not one of raw, jpeg")),
        }
    }

    /// Appends the link's form of the image `data` (described by `h`) to `out` and updates `h` to describe it.
    pub fn encode(self, h: &mut FrameHeader, data: &[u8], out: &mut Vec<u8>) -> Result<(), String> {
        match self {
            Self::Jpeg { quality } if h.encoding == encoding::RGB8 => {
                let (w, ht) = (h.width_px, h.height_px);
                let row = w as usize * 3;
                let stride = (h.stride_bytes as usize).max(row);
                let start = out.len();
                let mut enc = JpegEncoder::new_with_quality(&mut *out, quality);
                if stride == row {
                    enc.encode(&data[..row * ht as usize], w, ht, ColorType::Rgb8).map_err(|e| format!("jpeg encode: {e}"))?;
                } else {
                    let packed: Vec<u8> = data.chunks(stride).take(ht as usize).flat_map(|r| r[..row].iter().copied()).collect();
                    enc.encode(&packed, w, ht, ColorType::Rgb8).map_err(|e| format!("jpeg encode: {e}"))?;
                }
                h.encoding = encoding::JPEG;
                h.data_bytes = (out.len() - start) as u32;
                h.stride_bytes = 0;
                Ok(())
            }
            // Raw, or a frame that is not RGB8 (already compressed, mono…): as it is.
            _ => {
                out.extend_from_slice(data);
                Ok(())
            }
        }
    }

    /// A frame from the link: JPEG is decoded into `scratch` (RGB8, `h` updated to describe it); anything else
    /// is used as it came (`scratch` left empty).
    pub fn decode(h: &mut FrameHeader, data: &[u8], scratch: &mut Vec<u8>) -> Result<(), String> {
        scratch.clear();
        if h.encoding != encoding::JPEG {
            if data.len() != h.data_bytes as usize {
                return Err(format!("frame says {} bytes, {} came", h.data_bytes, data.len()));
            }
            return Ok(());
        }
        let dec = JpegDecoder::new(std::io::Cursor::new(data)).map_err(|e| format!("jpeg decode: {e}"))?;
        let (w, ht) = dec.dimensions();
        if (w, ht) != (h.width_px, h.height_px) || dec.color_type() != ColorType::Rgb8 {
            return Err(format!("jpeg of {w}×{ht} {:?}, the header says {}×{} rgb8", dec.color_type(), h.width_px, h.height_px));
        }
        scratch.resize(dec.total_bytes() as usize, 0);
        dec.read_image(scratch).map_err(|e| format!("jpeg decode: {e}"))?;
        h.encoding = encoding::RGB8;
        h.stride_bytes = w * 3;
        h.data_bytes = scratch.len() as u32;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: u32, h: u32) -> (FrameHeader, Vec<u8>) {
        let mut px = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h {
            for x in 0..w {
                px.extend_from_slice(&[(x * 255 / w) as u8, (y * 255 / h) as u8, ((x + y) % 32 * 8) as u8]);
            }
        }
        let hd = FrameHeader {
            width_px: w,
            height_px: h,
            encoding: encoding::RGB8,
            stride_bytes: w * 3,
            data_bytes: w * h * 3,
            ..Default::default()
        };
        (hd, px)
    }

    #[test]
    fn jpeg_frames_come_back_as_rgb8_of_the_same_size_and_close_pixels() {
        let (h0, px) = frame(320, 240);
        let mut h = h0;
        let mut wire = Vec::new();
        FrameCodec::Jpeg { quality: 85 }.encode(&mut h, &px, &mut wire).unwrap();
        assert_eq!(h.encoding, encoding::JPEG);
        assert!(wire.len() < px.len() / 5, "{} bytes of JPEG for {} raw", wire.len(), px.len());
        let mut out = Vec::new();
        FrameCodec::decode(&mut h, &wire, &mut out).unwrap();
        assert_eq!((h.encoding, h.width_px, h.height_px, h.data_bytes), (encoding::RGB8, 320, 240, 320 * 240 * 3));
        let mean_err: f64 = px.iter().zip(&out).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>() / px.len() as f64;
        assert!(mean_err < 4.0, "mean abs error {mean_err}");
        assert!(mean_err > 0.0, "JPEG is lossy: identical pixels would mean no compression happened");
    }

    #[test]
    fn raw_passes_unchanged_and_bad_input_is_named() {
        let (mut h, px) = frame(8, 4);
        let mut wire = Vec::new();
        FrameCodec::Raw.encode(&mut h, &px, &mut wire).unwrap();
        assert_eq!(wire, px);
        let mut s = Vec::new();
        FrameCodec::decode(&mut h, &wire, &mut s).unwrap();
        assert!(s.is_empty());
        assert!(FrameCodec::decode(&mut h, &wire[..10], &mut s).unwrap_err().contains("96 bytes, 10 came"));
        let mut j = FrameHeader { encoding: encoding::JPEG, width_px: 8, height_px: 4, ..Default::default() };
        assert!(FrameCodec::decode(&mut j, b"not a jpeg", &mut s).unwrap_err().starts_with("jpeg decode"));
        assert_eq!(FrameCodec::parse("jpeg", 80), Ok(FrameCodec::Jpeg { quality: 80 }));
        assert!(FrameCodec::parse("png", 80).unwrap_err().contains("raw, jpeg"));
        assert!(FrameCodec::parse("jpeg", 0).is_err());
    }
}
