//! `[video]`: the chase-camera video of a run (`scripts/start … --video FILE.mp4` sets `video.out`).

use rt_common::config::{yes, ConfigError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[video]`: an offscreen chase camera following a body (the pelvis), encoded to H.264 MP4 by ffmpeg.
/// Rendering happens only when `out` is set (`--video FILE.mp4`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VideoConfig {
    /// The MP4 to write (`--video FILE.mp4`); none: no video.
    #[serde(default)]
    pub out: Option<PathBuf>,
    /// Frame width, px (even: H.264 4:2:0).
    #[serde(default = "default_width")]
    pub width_px: u32,
    /// Frame height, px (even).
    #[serde(default = "default_height")]
    pub height_px: u32,
    /// Frames per second of sim time (lockstep: frame k shows the state at k / fps; realtime: wall time).
    #[serde(default = "default_fps")]
    pub fps: f64,
    /// Body the camera follows (its origin is the look-at point).
    #[serde(default = "default_follow")]
    pub follow_body: String,
    /// Distance from the look-at point, m.
    #[serde(default = "default_distance")]
    pub distance_m: f64,
    /// Azimuth of the view direction in the world frame, deg (0 = looking along +x, from behind a robot
    /// walking along +x; 90 = looking along +y).
    #[serde(default = "default_azimuth")]
    pub azimuth_deg: f64,
    /// Elevation of the view direction, deg (negative = looking down).
    #[serde(default = "default_elevation")]
    pub elevation_deg: f64,
    /// Vertical field of view, deg.
    #[serde(default = "default_fovy")]
    pub fovy_deg: f64,
    /// libx264 constant rate factor (0 = lossless … 51; 23 = its default).
    #[serde(default = "default_crf")]
    pub crf: u32,
    /// Render the decimated meshes in `render_meshes_dir` (as the head cameras do).
    #[serde(default = "yes")]
    pub decimated_meshes: bool,
    /// Where `scripts/setup` wrote the decimated render meshes.
    #[serde(default = "default_render_meshes_dir")]
    pub render_meshes_dir: PathBuf,
    /// Shadows (tens of ms per frame on a CPU rasteriser).
    #[serde(default)]
    pub shadows: bool,
    /// The ffmpeg executable.
    #[serde(default = "default_ffmpeg")]
    pub ffmpeg: PathBuf,
}

fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    360
}
fn default_fps() -> f64 {
    30.0
}
fn default_follow() -> String {
    "pelvis".into()
}
fn default_distance() -> f64 {
    3.0
}
fn default_azimuth() -> f64 {
    -150.0
}
fn default_elevation() -> f64 {
    -20.0
}
fn default_fovy() -> f64 {
    45.0
}
fn default_crf() -> u32 {
    23
}
fn default_render_meshes_dir() -> PathBuf {
    "build/render-meshes/holosoma_g1".into()
}
fn default_ffmpeg() -> PathBuf {
    "ffmpeg".into()
}

impl Default for VideoConfig {
    fn default() -> Self {
        Self {
            out: None,
            width_px: default_width(),
            height_px: default_height(),
            fps: default_fps(),
            follow_body: default_follow(),
            distance_m: default_distance(),
            azimuth_deg: default_azimuth(),
            elevation_deg: default_elevation(),
            fovy_deg: default_fovy(),
            crf: default_crf(),
            decimated_meshes: true,
            render_meshes_dir: default_render_meshes_dir(),
            shadows: false,
            ffmpeg: default_ffmpeg(),
        }
    }
}

impl VideoConfig {
    /// Value checks of `[video]`; frames cannot come faster than the physics steps (`physics_rate_hz`).
    pub fn validate(&self, path: &Path, physics_rate_hz: f64) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid { path: path.into(), key: key.into(), message };
        if self.width_px < 16 || self.height_px < 16 || self.width_px > 4096 || self.height_px > 4096 {
            return Err(bad(
                "video.width_px",
                format!("frame size must be 16..=4096 px per side, found {}×{}", self.width_px, self.height_px),
            ));
        }
        if self.width_px % 2 == 1 || self.height_px % 2 == 1 {
            return Err(bad(
                "video.width_px",
                format!("H.264 (4:2:0) needs an even frame size, found {}×{}", self.width_px, self.height_px),
            ));
        }
        if !(self.fps > 0.0 && self.fps <= physics_rate_hz + 1e-9) {
            return Err(bad("video.fps", format!("must be in (0, physics rate {physics_rate_hz} Hz], found {}", self.fps)));
        }
        if !(self.distance_m > 0.0 && self.distance_m.is_finite()) {
            return Err(bad("video.distance_m", format!("must be a positive distance, found {}", self.distance_m)));
        }
        if !(self.fovy_deg > 1.0 && self.fovy_deg < 179.0) {
            return Err(bad("video.fovy_deg", format!("must be in (1, 179) deg, found {}", self.fovy_deg)));
        }
        if self.crf > 51 {
            return Err(bad("video.crf", format!("must be 0..=51, found {}", self.crf)));
        }
        if let Some(o) = &self.out {
            if o.extension().and_then(|e| e.to_str()) != Some("mp4") {
                return Err(bad("video.out", format!("must name an .mp4 file, found {}", o.display())));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_640x360_at_30_fps_without_output() {
        let v = VideoConfig::default();
        let parsed: VideoConfig = toml::from_str("").unwrap();
        assert_eq!(format!("{parsed:?}"), format!("{v:?}"));
        assert_eq!((v.width_px, v.height_px, v.fps, v.out.is_none()), (640, 360, 30.0, true));
        v.validate(Path::new("x.toml"), 200.0).expect("defaults are valid");
    }

    #[test]
    fn odd_sizes_fast_rates_and_other_containers_are_refused_by_key() {
        let p = Path::new("x.toml");
        let v: VideoConfig = toml::from_str("width_px = 641").unwrap();
        assert!(v.validate(p, 200.0).unwrap_err().to_string().contains("video.width_px"));
        let v: VideoConfig = toml::from_str("fps = 201.0").unwrap();
        let e = v.validate(p, 200.0).unwrap_err().to_string();
        assert!(e.contains("video.fps") && e.contains("200 Hz"), "{e}");
        let v: VideoConfig = toml::from_str("out = \"a.avi\"").unwrap();
        assert!(v.validate(p, 200.0).unwrap_err().to_string().contains("video.out"));
    }
}
