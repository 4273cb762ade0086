//! `rt-sim`: wires the MuJoCo simulator to iceoryx2 (started by the supervisor).
fn main() {
    rt_common::service_main(
        "sim",
        |a| {
            let p = rt_common::config::Pipeline::load(&a.pipeline).map_err(|e| e.to_string())?;
            let core = rt_sim::SimCore::from_pipeline(&p).map_err(|e| e.to_string())?;
            Ok(format!("sim: {} joints, torque limits {:?}", core.n_joints(), core.joints.tau_max_nm))
        },
        |a| rt_sim::run::run(a).map_err(|e| format!("{e:#}")),
    );
}
