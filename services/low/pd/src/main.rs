//! `rt-pd`: wires the PD controller to iceoryx2 (started by the supervisor).
fn main() {
    rt_common::service_main(
        "pd",
        |a| rt_pipeline::Pipeline::load(&a.pipeline).map(|_| String::new()).map_err(|e| e.to_string()),
        |a| rt_pd::run::run(a).map_err(|e| format!("{e:#}")),
    );
}
