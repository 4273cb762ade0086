//! `rt-pd`: wires the PD controller to iceoryx2 (started by the supervisor).
fn main() {
    rt_common::die_with_parent();
    rt_common::signals::install();
    let args = match rt_common::ServiceArgs::from_env() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("rt-pd: {e}");
            std::process::exit(2);
        }
    };
    if args.check {
        if let Err(e) = rt_common::config::Pipeline::load(&args.pipeline) {
            eprintln!("rt-pd: {e}");
            std::process::exit(1);
        }
        return;
    }
    let result = rt_pd::run::run(&args);
    // The last process of a run to exit (e.g. after the supervisor was killed) removes what is
    // left of the run's iceoryx2 namespace.
    rt_common::ipc::remove_namespace_if_unused(&args.run_id);
    match result {
        Ok(report) => {
            if let Err(e) = rt_common::report::write_report(&args.run_dir, "pd", args.epoch, &report) {
                eprintln!("rt-pd: cannot write report: {e}");
            }
        }
        Err(e) => {
            eprintln!("rt-pd: error: {e:#}");
            std::process::exit(1);
        }
    }
}
