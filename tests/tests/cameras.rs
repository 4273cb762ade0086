//! End-to-end: the head cameras of `walk-g1-cameras` (sim renders, recorder records RawImage),
//! judged by numbers: lossless and bitwise-identical frames across two lockstep runs, the
//! decimated render meshes, and realtime physics that the renderer does not delay.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use rt_tests::*;
use serde_json::Value;

/// `rt-mcap topic FILE TOPIC` as JSON lines.
fn topic(mcap: &std::path::Path, t: &str) -> Vec<Value> {
    let out = std::process::Command::new(root().join("target/release/rt-mcap")).arg("topic").arg(mcap).arg(t).output().expect("rt-mcap");
    assert!(out.status.success(), "rt-mcap topic {t}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn two_lockstep_runs_record_identical_frames_losslessly() {
    let files = [tmp("cam-a.mcap"), tmp("cam-b.mcap")];
    let mut frames = Vec::new();
    for f in &files {
        // Every frame recorded (dataset setting); 1.2 s of sim time = 30 frames per camera at 25 Hz.
        let s = start(&[
            "walk-g1-cameras",
            "--lockstep",
            "--duration",
            "1.2",
            "--set",
            "cameras.record_rate_hz=0.0",
            "--record",
            f.to_str().unwrap(),
        ]);
        let c = &s["cameras"];
        eprintln!("lockstep cameras: {c}");
        assert_eq!(c["frames"], serde_json::json!([30, 30]), "{c}");
        assert_eq!(c["recorded"], 60, "lockstep recording is lossless: {c}");
        assert_eq!(c["recorder_frame_gaps"], 0, "{c}");
        assert_eq!(c["recorder_frames_rejected"], 0, "{c}");
        let mut both = Vec::new();
        for t in ["/camera/left", "/camera/right"] {
            let v = topic(f, t);
            assert_eq!(v.len(), 30, "{t}: {} frames", v.len());
            for (k, m) in v.iter().enumerate() {
                assert_eq!(m["timestamp_ns"].as_u64().unwrap(), k as u64 * 40_000_000, "{t} frame {k}: sim time");
                assert_eq!(
                    (m["width"].as_u64(), m["height"].as_u64(), m["step"].as_u64(), m["data_bytes"].as_u64()),
                    (Some(320), Some(240), Some(960), Some(230_400))
                );
                assert_eq!(m["encoding"], "rgb8");
                assert!(m["pixel_std"].as_f64().unwrap() > 10.0, "{t} frame {k} is (nearly) uniform: {m}");
            }
            both.push(
                v.iter().map(|m| (m["timestamp_ns"].as_u64().unwrap(), m["fnv1a64"].as_str().unwrap().to_string())).collect::<Vec<_>>(),
            );
        }
        assert_ne!(both[0], both[1], "left and right differ");
        let distinct: std::collections::BTreeSet<_> = both[0].iter().map(|x| x.1.clone()).collect();
        assert!(distinct.len() > 20, "frames change as the robot moves: {} distinct of 30", distinct.len());
        frames.push(both);
    }
    assert!(frames[0] == frames[1], "two lockstep runs recorded different frames");
}

fn stl_triangles(p: &std::path::Path) -> u64 {
    let b = std::fs::read(p).unwrap();
    let n = u32::from_le_bytes(b[80..84].try_into().unwrap()) as u64;
    if b.len() as u64 == 84 + 50 * n {
        n
    } else {
        // ASCII STL
        String::from_utf8_lossy(&b).matches("facet normal").count() as u64
    }
}

#[test]
fn decimated_render_meshes_exist_with_fewer_triangles() {
    let src = root().join("build/assets/holosoma_g1/meshes");
    let dst = root().join("build/render-meshes/holosoma_g1");
    assert!(dst.is_dir(), "{} missing: run scripts/setup", dst.display());
    let (mut before, mut after, mut files) = (0u64, 0u64, 0);
    for e in std::fs::read_dir(&src).unwrap().flatten() {
        let p = e.path();
        if !p.extension().is_some_and(|x| x.eq_ignore_ascii_case("stl")) {
            continue;
        }
        let d = dst.join(p.file_name().unwrap());
        assert!(d.exists(), "{} has no decimated copy", p.display());
        let (b, a) = (stl_triangles(&p), stl_triangles(&d));
        assert!(a > 0 && a <= b, "{}: {b} → {a} triangles", p.display());
        before += b;
        after += a;
        files += 1;
    }
    let ratio = after as f64 / before as f64;
    eprintln!("render meshes: {files} files, {before} → {after} triangles (ratio {ratio:.3})");
    assert!(files > 30);
    assert!(ratio < 0.2, "ratio {ratio:.3}");
}

/// The mechanism that keeps rendering off the physics' back, not the rate this VM reaches (a clean run
/// gave 19.1 Hz under hypervisor steal): `scripts/bench --only camera` reports the rate, render times and
/// deadline misses.
#[test]
fn realtime_physics_never_waits_for_the_renderer() {
    let steal = Steal::start();
    let s = start(&["walk-g1-cameras", "--realtime", "--duration", "6"]);
    let steal = steal.stop();
    let c = &s["cameras"];
    let sim = &s["sim"];
    eprintln!(
        "realtime: cameras {c}; sim step misses {}, sched {}; PD misses {}, period err p99 {} us; {steal}",
        sim["step_deadline_misses"], sim["sched"], s["pd_deadline_misses"], s["pd_period_err_p99_us"]
    );
    assert_eq!(s["fell"], false);
    // Physics runs SCHED_FIFO, the renderer at normal priority on its own thread.
    assert!(sim["sched"].as_str().unwrap().starts_with("fifo"), "{}", sim["sched"]);
    assert_eq!(sim["cameras"]["sched"], "other");
    assert_eq!(sim["cameras"]["physics_wait_s"].as_f64().unwrap(), 0.0, "realtime physics never waits for the renderer");
    assert!(c["error"].is_null(), "rendering stopped: {c}");
    // Both cameras rendered every slot they took (a pair per slot), from the decimated render model.
    let frames: Vec<u64> = c["frames"].as_array().unwrap().iter().map(|f| f.as_u64().unwrap()).collect();
    assert_eq!(frames.len(), 2, "{c}");
    assert!(frames[0] > 0 && frames[0].abs_diff(frames[1]) <= 1, "left and right render the same slots: {frames:?}");
    assert!(sim["cameras"]["decimated_meshes"].as_u64().unwrap() > 0, "{}", sim["cameras"]);
    assert!(c["render_ms_p50"].as_f64().unwrap() > 0.0);
    assert!(c["state_age_ms_mean"].as_f64().unwrap() > 0.0, "frames render states handed over by the physics thread: {c}");
    // Deadline misses are counted (figures), not bounded here: the bench reports them beside the rate.
    assert!(sim["step_deadline_misses"].is_u64() && s["pd_deadline_misses"].is_u64(), "{s}");
}
