//! `rt-recorder --pipeline P --run-id R [--epoch E] [--run-dir D] --out FILE.mcap` (started by the supervisor).

fn main() {
    rt_common::die_with_parent();
    rt_common::signals::install();
    let args = match rt_recorder::service::RecorderArgs::from_env() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("rt-recorder: {e}");
            std::process::exit(2);
        }
    };
    let result = rt_recorder::service::run(&args);
    // The last process of a run to exit removes what is left of its iceoryx2 namespace.
    rt_common::ipc::remove_namespace_if_unused(&args.service.run_id);
    match result {
        Ok(r) => {
            eprintln!(
                "rt-recorder: {} messages, {} bytes in {} ({:?})",
                r.writer.messages,
                r.writer.bytes,
                r.writer.path.display(),
                r.stop_reason
            );
        }
        Err(e) => {
            eprintln!("rt-recorder: {e:#}");
            std::process::exit(1);
        }
    }
}
