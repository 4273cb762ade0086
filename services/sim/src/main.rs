//! `rt-sim`: wires the MuJoCo simulator to iceoryx2 (started by the supervisor).
fn main() {
    rt_common::die_with_parent();
    rt_common::signals::install();
    let args = match rt_common::ServiceArgs::from_env() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("rt-sim: {e}");
            std::process::exit(2);
        }
    };
    if args.check {
        let r = rt_common::config::Pipeline::load(&args.pipeline).map_err(anyhow::Error::from).and_then(|p| rt_sim::SimCore::from_pipeline(&p).map_err(anyhow::Error::from));
        match r {
            Ok(core) => {
                eprintln!("sim: {} joints, torque limits {:?}", core.n_joints(), core.joints.tau_max_nm);
                return;
            }
            Err(e) => {
                eprintln!("rt-sim: {e:#}");
                std::process::exit(1);
            }
        }
    }
    let result = rt_sim::run::run(&args);
    // The last process of a run to exit (e.g. after the supervisor was killed) removes what is
    // left of the run's iceoryx2 namespace.
    rt_common::ipc::remove_namespace_if_unused(&args.run_id);
    match result {
        Ok(report) => {
            if let Err(e) = rt_common::report::write_report(&args.run_dir, "sim", args.epoch, &report) {
                eprintln!("rt-sim: cannot write report: {e}");
            }
        }
        Err(e) => {
            eprintln!("rt-sim: error: {e:#}");
            std::process::exit(1);
        }
    }
}
