//! `rt-sim`: wires the MuJoCo simulator to iceoryx2 (started by the supervisor).
fn main() {
    rt_common::service_main(
        "sim",
        |a| {
            let p = rt_pipeline::Pipeline::load(&a.pipeline).map_err(|e| e.to_string())?;
            let core = rt_sim::SimCore::from_pipeline(&p).map_err(|e| e.to_string())?;
            let mut msg = format!("sim: {} joints, torque limits {:?}", core.n_joints(), core.joints.tau_max_nm);
            if let Some(c) = p.cameras.as_ref().filter(|c| c.enabled) {
                // The render model: decimated meshes present, mount body found (EGL is only opened at run time).
                let robot = p.robot().map_err(|e| e.to_string())?;
                let (m, info) = rt_sim::camera::render_model(&rt_sim::SimCore::model_mjcf(&p, &robot).map_err(|e| e.to_string())?, c)
                    .map_err(|e| format!("{e:#}"))?;
                msg += &format!(
                    "; cameras {}×{} px at {} Hz on '{}': {} meshes decimated, {} triangles drawn",
                    c.width_px,
                    c.height_px,
                    c.rate_hz,
                    c.mount_body,
                    info.decimated,
                    rt_sim::camera::drawn_triangles(&m)
                );
            }
            if let Some(s) = &core.scene {
                msg += &format!(
                    "; scene {} (seed {}): {} tracked bodies, {} contact pairs",
                    s.composed.display(),
                    s.cfg.seed,
                    s.cfg.tracked_bodies.len(),
                    s.cfg.contact_pairs.len()
                );
            }
            Ok(msg)
        },
        |a| rt_sim::run::run(a).map_err(|e| format!("{e:#}")),
    );
}
