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
    match rt_pd::run::run(&args) {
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
