//! The head cameras in one process: the render model (decimated meshes, two cameras on the mount
//! body), a lockstep frame rendered by the camera thread straight into the iceoryx2 loan, and
//! received through `FrameSub` with the header checked and the image visibly not uniform.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]
use rt_common::config::Mode;
use rt_common::frames::FrameSub;
use rt_pipeline::Pipeline;
use rt_sim::camera::Cameras;
use rt_sim::SimCore;
use shared_types::frame::encoding;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../..")
}

fn pipeline(name: &str) -> Pipeline {
    std::env::set_current_dir(root()).unwrap();
    Pipeline::load(Path::new(&format!("config/pipelines/{name}.toml"))).unwrap()
}

#[test]
fn rendered_frames_reach_a_subscriber_with_checked_headers() {
    let mut p = pipeline("walk-g1-cameras");
    p.mode = Mode::Lockstep;
    // Look down at the robot's own hands and feet: the image must show more than the floor.
    p.cameras.as_mut().unwrap().pitch_down_deg = 60.0;
    let core = SimCore::from_pipeline(&p).unwrap();
    let run = format!("test-sim-cam-{}", std::process::id());
    let node = rt_common::ipc::node(&run, "t").unwrap();
    let c = p.cameras.clone().unwrap();
    let bytes = (c.width_px * c.height_px * 3) as usize;
    let mut subs: Vec<FrameSub> = (0..2).map(|i| rt_common::topics::CAMERA.subscriber(&node, &run, i, 4, bytes).unwrap()).collect();
    let mut cams = Cameras::start(&p, &core, &run, 3).unwrap().expect("cameras enabled");
    cams.lockstep_state(&core, 0);
    cams.drain();
    let mut sums = Vec::new();
    for (i, s) in subs.iter_mut().enumerate() {
        let (hd, n, mean, std, distinct) = s
            .recv_with(|hd, px| {
                let n = px.len() as f64;
                let mean = px.iter().map(|&b| b as f64).sum::<f64>() / n;
                let var = px.iter().map(|&b| (b as f64 - mean).powi(2)).sum::<f64>() / n;
                let mut seen = [false; 256];
                px.iter().for_each(|&b| seen[b as usize] = true);
                sums.push(px.iter().fold(0xcbf29ce484222325u64, |h, &x| (h ^ x as u64).wrapping_mul(0x100000001b3)));
                (*hd, px.len(), mean, var.sqrt(), seen.iter().filter(|x| **x).count())
            })
            .unwrap()
            .unwrap_or_else(|| panic!("no frame from camera {i}"));
        eprintln!("camera {i}: {}×{} mean {mean:.1} std {std:.1}, {distinct} distinct byte values", hd.width_px, hd.height_px);
        assert_eq!((hd.camera_id, hd.width_px, hd.height_px, hd.encoding), (i as u32, c.width_px, c.height_px, encoding::RGB8));
        assert_eq!((hd.stride_bytes, hd.data_bytes as usize, n), (c.width_px * 3, bytes, bytes));
        assert_eq!((hd.header.seq, hd.header.sim_time_ns, hd.header.source_seq, hd.header.epoch), (0, 0, 0, 3));
        assert!(std > 10.0, "camera {i}: the image is (nearly) uniform: std {std:.2}");
        assert!(distinct > 32, "camera {i}: only {distinct} distinct byte values");
        assert!(mean > 5.0 && mean < 250.0, "camera {i}: mean {mean:.1}");
    }
    assert_ne!(sums[0], sums[1], "the two cameras are 6 cm apart: their images differ");
    let rep = cams.finish();
    eprintln!(
        "render {:.2} ms p50, {} triangles drawn, {} meshes decimated",
        rep.render_ms_p50, rep.render_triangles, rep.decimated_meshes
    );
    assert_eq!(rep.frames, vec![1, 1]);
    assert!(rep.decimated_meshes > 0 && rep.full_res_meshes == 0, "{rep:?}");
    assert!(rep.error.is_none());
    drop((subs, node));
    rt_common::ipc::remove_namespace_if_unused(&run);
}

#[test]
fn render_model_adds_both_cameras_and_missing_meshes_are_named() {
    let p = pipeline("walk-g1-cameras");
    let robot = p.robot().unwrap();
    let mjcf = p.mjcf(&robot);
    let c = p.cameras.clone().unwrap();
    let (m, info) = rt_sim::camera::render_model(&mjcf, &c).unwrap();
    assert_eq!(m.ffi().ncam, 2);
    assert_ne!(info.cam_ids[0], info.cam_ids[1]);
    let full = rt_sim::SimCore::from_pipeline(&p).unwrap();
    assert_eq!(m.ffi().nq, full.data.model().ffi().nq, "render and physics models share qpos");
    let mut bad = c.clone();
    bad.render_meshes_dir = "build/no-such-render-meshes".into();
    let e = rt_sim::camera::render_model(&mjcf, &bad).unwrap_err().to_string();
    assert!(e.contains("scripts/setup") && e.contains("no-such-render-meshes"), "{e}");
    let mut bad = c;
    bad.mount_body = "no_such_body".into();
    let e = rt_sim::camera::render_model(&mjcf, &bad).unwrap_err().to_string();
    assert!(e.contains("no_such_body"), "{e}");
}
