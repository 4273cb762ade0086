//! Images for the VLMs: JPEG encoding of RGB8 frames, loading scene images / frame folders, and the
//! monitor's even sampling of the last `window_s` of a timestamped frame ring.

use base64::Engine;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};

/// An image that cannot be encoded or loaded.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// An RGB8 buffer whose length is not width × height × 3.
    #[error("frame {width_px}x{height_px}: RGB8 buffer has {got} bytes, expected {expected}")]
    Size {
        /// Frame width (px).
        width_px: u32,
        /// Frame height (px).
        height_px: u32,
        /// The buffer's length (bytes).
        got: usize,
        /// width × height × 3 (bytes).
        expected: usize,
    },
    /// The JPEG encoder failed (its message).
    #[error("JPEG encoding failed: {0}")]
    Encode(String),
    /// An image file that cannot be read or decoded.
    #[error("image {path}: {message}")]
    File {
        /// The image file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A frames folder that cannot be read or holds no images.
    #[error("frames folder {path}: {message}")]
    Dir {
        /// The folder.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// A JPEG-encoded image, as sent to the APIs.
#[derive(Debug, Clone)]
pub struct Jpeg {
    /// The JPEG file's bytes.
    pub bytes: Vec<u8>,
    /// Image width (px).
    pub width_px: u32,
    /// Image height (px).
    pub height_px: u32,
}

impl Jpeg {
    /// The MIME type sent with it.
    pub const MIME: &'static str = "image/jpeg";

    /// Encode an RGB8 frame (row-major, 3 bytes a pixel). `quality` 1–100.
    pub fn from_rgb8(rgb: &[u8], width_px: u32, height_px: u32, quality: u8) -> Result<Jpeg, FrameError> {
        let expected = width_px as usize * height_px as usize * 3;
        if rgb.len() != expected {
            return Err(FrameError::Size { width_px, height_px, got: rgb.len(), expected });
        }
        let mut bytes = Vec::with_capacity(expected / 8);
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100))
            .encode(rgb, width_px, height_px, image::ColorType::Rgb8)
            .map_err(|e| FrameError::Encode(e.to_string()))?;
        Ok(Jpeg { bytes, width_px, height_px })
    }

    /// As `from_rgb8`, first scaling the frame down to at most `max_width_px` wide (aspect kept;
    /// 0 = no scaling) — `monitor.max_width_px`.
    pub fn from_rgb8_scaled(rgb: &[u8], width_px: u32, height_px: u32, max_width_px: u32, quality: u8) -> Result<Jpeg, FrameError> {
        if max_width_px == 0 || width_px <= max_width_px {
            return Jpeg::from_rgb8(rgb, width_px, height_px, quality);
        }
        let expected = width_px as usize * height_px as usize * 3;
        let img = image::RgbImage::from_raw(width_px, height_px, rgb.to_vec()).ok_or(FrameError::Size {
            width_px,
            height_px,
            got: rgb.len(),
            expected,
        })?;
        let h = ((height_px as u64 * max_width_px as u64) / width_px as u64).max(1) as u32;
        let small = image::imageops::resize(&img, max_width_px, h, image::imageops::FilterType::Triangle);
        Jpeg::from_rgb8(small.as_raw(), max_width_px, h, quality)
    }

    /// Load a PNG or JPEG file. JPEG bytes are passed through; anything else is decoded and re-encoded.
    pub fn from_file(path: &Path, quality: u8) -> Result<Jpeg, FrameError> {
        let ferr = |message: String| FrameError::File { path: path.to_path_buf(), message };
        let bytes = std::fs::read(path).map_err(|e| ferr(format!("cannot read: {e}")))?;
        let img = image::load_from_memory(&bytes).map_err(|e| ferr(format!("not a PNG/JPEG image: {e}")))?;
        let (w, h) = (img.width(), img.height());
        if bytes.starts_with(&[0xFF, 0xD8]) {
            return Ok(Jpeg { bytes, width_px: w, height_px: h });
        }
        let rgb = img.to_rgb8();
        Jpeg::from_rgb8(rgb.as_raw(), w, h, quality).map_err(|e| ferr(e.to_string()))
    }

    /// The bytes in standard base64 (Gemini's `inline_data`).
    pub fn base64(&self) -> String {
        base64::engine::general_purpose::STANDARD.encode(&self.bytes)
    }

    /// A `data:image/jpeg;base64,…` URL (OpenAI's `image_url`).
    pub fn data_url(&self) -> String {
        format!("data:{};base64,{}", Self::MIME, self.base64())
    }
}

/// The image files of a folder (`.png`, `.jpg`, `.jpeg`), in name order (= time order).
pub fn list_frames(dir: &Path) -> Result<Vec<PathBuf>, FrameError> {
    let derr = |message: String| FrameError::Dir { path: dir.to_path_buf(), message };
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| derr(format!("cannot read: {e}")))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()).is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(derr("no .png/.jpg/.jpeg files".into()));
    }
    Ok(files)
}

/// `n` indices spread evenly over `0..len` (first and last included); all of them when `len <= n`.
pub fn even_indices(len: usize, n: usize) -> Vec<usize> {
    if len <= n {
        return (0..len).collect();
    }
    if n == 1 {
        return vec![len - 1];
    }
    (0..n).map(|i| (i * (len - 1) + (n - 1) / 2) / (n - 1)).collect()
}

/// Load a frames folder for a verdict: name order, sampled evenly down to `max_n` files.
pub fn load_frames_dir(dir: &Path, max_n: usize, quality: u8) -> Result<Vec<Jpeg>, FrameError> {
    let files = list_frames(dir)?;
    even_indices(files.len(), max_n).into_iter().map(|i| Jpeg::from_file(&files[i], quality)).collect()
}

/// A frame with its capture time.
#[derive(Debug, Clone)]
pub struct TimedFrame<T> {
    /// Capture time (ns).
    pub stamp_ns: u64,
    /// The frame.
    pub frame: T,
}

/// Up to `n` frames spread evenly in time over the last `window_s` of `ring` (sorted by `stamp_ns`,
/// oldest first), the newest frame always included. Fewer when the window holds fewer frames.
pub fn sample_even<T>(ring: &[TimedFrame<T>], window_s: f64, n: usize) -> Vec<&TimedFrame<T>> {
    let Some(last) = ring.last() else { return Vec::new() };
    if n == 0 {
        return Vec::new();
    }
    let window_ns = (window_s.max(0.0) * 1e9) as u64;
    let start_ns = last.stamp_ns.saturating_sub(window_ns);
    let first = ring.partition_point(|f| f.stamp_ns < start_ns);
    let cands = &ring[first..];
    let m = cands.len();
    if m <= n {
        return cands.iter().collect();
    }
    // Targets evenly over [start_ns, last]; for each the nearest frame not yet taken, leaving room
    // for the remaining picks.
    let mut out = Vec::with_capacity(n);
    let mut next_free = 0usize;
    for i in 0..n {
        let target =
            if n == 1 { last.stamp_ns } else { start_ns + ((last.stamp_ns - start_ns) as u128 * i as u128 / (n - 1) as u128) as u64 };
        let max_idx = m - (n - i);
        let mut j = cands.partition_point(|f| f.stamp_ns < target).clamp(next_free, max_idx);
        if j > next_free && (target.abs_diff(cands[j - 1].stamp_ns) <= target.abs_diff(cands[j].stamp_ns)) {
            j -= 1;
        }
        out.push(&cands[j]);
        next_free = j + 1;
    }
    out
}

/// A ring of timestamped frames keeping the last `horizon_ns` (the monitor's camera buffer).
#[derive(Debug)]
pub struct FrameRing<T> {
    frames: VecDeque<TimedFrame<T>>,
    /// How far back from the newest frame frames are kept (ns).
    pub horizon_ns: u64,
}

impl<T> FrameRing<T> {
    /// An empty ring keeping the last `horizon_s` seconds.
    pub fn new(horizon_s: f64) -> Self {
        FrameRing { frames: VecDeque::new(), horizon_ns: (horizon_s * 1e9) as u64 }
    }
    /// Add a frame (stamps must not go backwards; an older one is dropped) and evict what is too old.
    pub fn push(&mut self, stamp_ns: u64, frame: T) {
        if self.frames.back().is_some_and(|b| stamp_ns < b.stamp_ns) {
            return;
        }
        self.frames.push_back(TimedFrame { stamp_ns, frame });
        let keep_from = stamp_ns.saturating_sub(self.horizon_ns);
        while self.frames.front().is_some_and(|f| f.stamp_ns < keep_from) {
            self.frames.pop_front();
        }
    }
    /// Number of frames held.
    pub fn len(&self) -> usize {
        self.frames.len()
    }
    /// Whether it holds no frames.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
    /// The newest frame.
    pub fn newest(&self) -> Option<&TimedFrame<T>> {
        self.frames.back()
    }
    /// [`sample_even`] over the frames held.
    pub fn sample_even(&mut self, window_s: f64, n: usize) -> Vec<&TimedFrame<T>> {
        sample_even(self.frames.make_contiguous(), window_s, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring(rate_hz: f64, dur_s: f64) -> Vec<TimedFrame<usize>> {
        let n = (rate_hz * dur_s) as usize;
        (0..n).map(|i| TimedFrame { stamp_ns: 1_000_000_000 + (i as f64 * 1e9 / rate_hz) as u64, frame: i }).collect()
    }

    #[test]
    fn sample_even_count_and_spacing_at_25hz() {
        let r = ring(25.0, 3.0); // 75 frames, 40 ms apart
        for n in 10..=15 {
            let s = sample_even(&r, 1.5, n);
            assert_eq!(s.len(), n, "n = {n}");
            let last = r.last().unwrap().stamp_ns;
            assert_eq!(s.last().unwrap().stamp_ns, last);
            assert!(s[0].stamp_ns >= last - 1_500_000_000);
            let span_s = (last - s[0].stamp_ns) as f64 * 1e-9;
            assert!((span_s - 1.5).abs() <= 0.04 + 1e-9, "span {span_s}");
            let ideal_s = 1.5 / (n - 1) as f64;
            for w in s.windows(2) {
                let gap_s = (w[1].stamp_ns - w[0].stamp_ns) as f64 * 1e-9;
                assert!(gap_s > 0.0 && (gap_s - ideal_s).abs() <= 0.04 + 1e-9, "n {n}: gap {gap_s} vs {ideal_s}");
            }
        }
    }

    #[test]
    fn sample_even_with_few_frames_returns_the_window() {
        let r = ring(5.0, 3.0); // 200 ms apart: 1.5 s holds 8 frames
        let s = sample_even(&r, 1.5, 12);
        assert_eq!(s.len(), 8);
        assert_eq!(s[0].frame, 7);
        assert!(sample_even::<usize>(&[], 1.5, 12).is_empty());
    }

    #[test]
    fn sample_even_irregular_stamps_are_unique_and_ordered() {
        let stamps = [0u64, 1, 2, 3, 500, 501, 502, 900, 1400, 1450, 1460, 1490, 1499, 1500].map(|ms| ms * 1_000_000);
        let r: Vec<_> = stamps.iter().enumerate().map(|(i, &s)| TimedFrame { stamp_ns: s, frame: i }).collect();
        let s = sample_even(&r, 1.5, 10);
        assert_eq!(s.len(), 10);
        assert!(s.windows(2).all(|w| w[0].frame < w[1].frame));
    }

    #[test]
    fn ring_evicts_beyond_horizon() {
        let mut fr = FrameRing::new(2.0);
        for i in 0..100u64 {
            fr.push(i * 40_000_000, i);
        }
        assert_eq!(fr.len(), 51); // 2.0 s at 25 Hz, both ends
        assert_eq!(fr.sample_even(1.5, 12).len(), 12);
    }

    #[test]
    fn even_indices_include_ends() {
        assert_eq!(even_indices(30, 15).len(), 15);
        assert_eq!(even_indices(30, 15)[0], 0);
        assert_eq!(*even_indices(30, 15).last().unwrap(), 29);
        assert_eq!(even_indices(5, 15), vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn jpeg_of_320x240() {
        let rgb: Vec<u8> = (0..320 * 240 * 3).map(|i| (i % 251) as u8).collect();
        let j = Jpeg::from_rgb8(&rgb, 320, 240, 80).unwrap();
        assert!(j.bytes.starts_with(&[0xFF, 0xD8]));
        assert!(j.data_url().starts_with("data:image/jpeg;base64,/9j/"));
        assert!(matches!(Jpeg::from_rgb8(&rgb[1..], 320, 240, 80), Err(FrameError::Size { .. })));
        let s = Jpeg::from_rgb8_scaled(&rgb, 320, 240, 160, 80).unwrap();
        assert_eq!((s.width_px, s.height_px), (160, 120));
        let d = image::load_from_memory(&s.bytes).unwrap();
        assert_eq!((d.width(), d.height()), (160, 120));
    }
}
