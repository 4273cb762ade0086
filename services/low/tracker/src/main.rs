//! rt-tracker: wiring only; the logic is in the library (`rt_tracker::service`).

fn main() {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    if argv.first().map(String::as_str) == Some("--check-spec") {
        match rt_tracker::service::check_spec(&argv) {
            Ok(v) => println!("{v}"),
            Err(e) => {
                eprintln!("rt-tracker --check-spec: {e:#}");
                std::process::exit(1);
            }
        }
        return;
    }
    let args = match rt_common::ServiceArgs::from_env() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("rt-tracker: {e}\n       or: rt-tracker --check-spec SPEC.toml [--model M.onnx] [--robot ROBOT.toml | --robot-joints NAME...]");
            std::process::exit(2);
        }
    };
    rt_common::die_with_parent();
    rt_common::signals::install();
    let result = rt_tracker::service::run(&args);
    // The last process of a run to exit removes what is left of its iceoryx2 namespace.
    rt_common::ipc::remove_namespace_if_unused(&args.run_id);
    if let Err(e) = result {
        eprintln!("rt-tracker: {e:#}");
        std::process::exit(1);
    }
}
