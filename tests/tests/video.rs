//! End-to-end: `scripts/start walk-g1 --video FILE.mp4` in lockstep. Two runs with `--video` render
//! identical frames (per-frame FNV-1a hashes in the run folder's video_frames.csv) and end in identical
//! poses, which are also those of a run without `--video` (the video does not change the trajectory);
//! the MP4 is H.264 with one frame per 1/30 s of sim time, and video_frame.png is in the run folder.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use rt_tests::*;
use serde_json::Value;
use std::path::Path;

fn run_dir(s: &Value) -> std::path::PathBuf {
    root().join(s["run_dir"].as_str().unwrap())
}

/// `ffprobe`: (codec, width, height, frames) of the first video stream.
fn probe(mp4: &Path) -> (String, u64, u64, u64) {
    let out = std::process::Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-count_frames", "-show_entries", "stream=codec_name,width,height,nb_read_frames"])
        .args(["-of", "json"])
        .arg(mp4)
        .output()
        .expect("ffprobe (scripts/setup installs ffmpeg)");
    assert!(out.status.success(), "ffprobe: {}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let s = &v["streams"][0];
    let n = |k: &str| s[k].as_u64().or_else(|| s[k].as_str().and_then(|x| x.parse().ok())).unwrap();
    (s["codec_name"].as_str().unwrap().to_string(), n("width"), n("height"), n("nb_read_frames"))
}

#[test]
fn lockstep_video_repeats_frame_for_frame_and_leaves_the_trajectory_alone() {
    assert_setup_done();
    let args = ["walk-g1", "--duration", "2", "--lockstep"];
    let mut runs = Vec::new();
    for k in 0..2 {
        let mp4 = tmp(&format!("video-{k}.mp4"));
        let s = start(&[&args[..], &["--video", mp4.to_str().unwrap()]].concat());
        assert_eq!(s["fell"], false, "{s}");
        runs.push((s, mp4));
    }
    let plain = start(&args);
    let v0 = &runs[0].0["video"];
    eprintln!("video: {v0}");
    assert_eq!(v0["error"], Value::Null);
    // 2 s at 30 fps of sim time: frames at k/30 s, k = 0 … 59.
    assert_eq!(v0["frames"], 60);
    assert_eq!((v0["width_px"].as_u64(), v0["height_px"].as_u64()), (Some(640), Some(360)));
    assert!((v0["last_frame_s"].as_f64().unwrap() - 59.0 / 30.0).abs() < 0.006, "{v0}");
    let csv = |s: &Value| std::fs::read_to_string(run_dir(s).join("video_frames.csv")).unwrap();
    let (a, b) = (csv(&runs[0].0), csv(&runs[1].0));
    assert_eq!(a.lines().count(), 61, "header + 60 frames");
    assert_eq!(a, b, "frame hashes differ between two lockstep runs");
    assert_eq!(v0["frames_fnv1a64"], runs[1].0["video"]["frames_fnv1a64"]);
    // The frames are not all alike (the robot moves, the camera follows).
    let hashes: std::collections::BTreeSet<&str> = a.lines().skip(1).map(|l| l.rsplit(',').next().unwrap()).collect();
    assert!(hashes.len() > 30, "only {} distinct frames", hashes.len());
    // Same poses with and without --video, to the bit.
    for k in ["base_end", "min_base_z"] {
        assert_eq!(runs[0].0[k], runs[1].0[k], "{k}");
        assert_eq!(runs[0].0[k], plain[k], "{k} with --video vs without");
    }
    assert_eq!(plain["video"], Value::Null);
    let (codec, w, h, n) = probe(&runs[0].1);
    eprintln!("{}: {codec} {w}×{h}, {n} frames", runs[0].1.display());
    assert_eq!((codec.as_str(), w, h, n), ("h264", 640, 360, 60));
    let png = run_dir(&runs[0].0).join("video_frame.png");
    assert!(std::fs::metadata(&png).map(|m| m.len()).unwrap_or(0) > 1000, "{} missing", png.display());
    eprintln!(
        "wall time: {:.2} s and {:.2} s with --video, {:.2} s without",
        runs[0].0["wall_time_s"].as_f64().unwrap(),
        runs[1].0["wall_time_s"].as_f64().unwrap(),
        plain["wall_time_s"].as_f64().unwrap()
    );
}
