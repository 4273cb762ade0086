//! The one hook between the process manager and the top layer (pipelines with `[task]`).
//!
//! The supervisor hosts the top layer (planner, monitor, skill selector: crate `rt-top-host`) but its
//! process-management code only sees the two traits below. The implementation for `rt-top-host` is
//! compiled with the `top` feature (default on); without it, a pipeline with `[task]` is refused when it
//! is resolved, before anything starts, and this binary links no HTTP stack.

use rt_pipeline::Pipeline;
use rt_top_config::TopConfig;
use serde_json::Value;
use std::path::Path;

/// What the top layer tells the supervisor's log.
#[derive(Debug, Clone, PartialEq)]
pub enum TopMsg {
    /// A machine event (JSON object with an `"event"` field) for `/supervisor/events`.
    Event(Value),
    /// A human line.
    Info(String),
}

/// The top layer's settings, checked before any process starts.
pub trait TopSetup {
    /// Starts the top layer's threads; returns once their ports exist (before GO: the sim's first task
    /// gate must see the ack publisher).
    fn start(self: Box<Self>, run_id: &str) -> anyhow::Result<Box<dyn TopLayer>>;
}

/// The running top layer as the supervisor's loop drives it.
pub trait TopLayer {
    /// Hands every message said since the last call to `sink`.
    fn drain(&mut self, sink: &mut dyn FnMut(TopMsg));
    /// The skill layer restarted or was swapped: send it the active step's skill again.
    fn resend_skill(&self);
    /// Stops the threads; returns what they said last and the summary's `task`.
    fn finish(self: Box<Self>) -> (Vec<TopMsg>, Value);
}

/// Why a pipeline's top layer cannot run.
#[derive(Debug, thiserror::Error)]
pub enum TopError {
    /// The pipeline has `[task]` but the binary was built without the `top` feature.
    #[error(
        "pipeline '{pipeline}' has a [task] section (the top layer), but this rt-supervisor was built without the top layer: \
         rebuild it with `cargo build --release -p rt-supervisor --features top` (a default feature)"
    )]
    NotBuiltIn {
        /// The pipeline's name.
        pipeline: String,
    },
}

/// The top layer's effective settings at resolve time: the pipeline's `[task]` merged with the VLM file it
/// names (`rt_top_config::TopConfig::resolve`, the one merge); `None` without `[task]`. Without the `top`
/// feature a pipeline with `[task]` fails here.
pub fn resolve(p: &Pipeline, root: &Path) -> Result<Option<TopConfig>, String> {
    let Some(task) = &p.task else { return Ok(None) };
    if cfg!(feature = "top") {
        TopConfig::resolve(task, root).map(Some).map_err(|e| format!("task.vlm_config: {e}"))
    } else {
        Err(TopError::NotBuiltIn { pipeline: p.name.clone() }.to_string())
    }
}

/// The pipeline's top layer, checked (files, backends, skill map, conditions); `None` without `[task]`.
/// `top`: its settings as [`resolve`] gave them.
pub fn prepare(p: &Pipeline, top: Option<&TopConfig>) -> anyhow::Result<Option<Box<dyn TopSetup>>> {
    let Some(top) = top else { return Ok(None) };
    #[cfg(feature = "top")]
    {
        Ok(Some(Box::new(rt_top_host::TaskSetup::new(p, top)?)))
    }
    #[cfg(not(feature = "top"))]
    {
        Err(TopError::NotBuiltIn { pipeline: p.name.clone() }.into())
    }
}

#[cfg(feature = "top")]
mod host {
    use super::{TopLayer, TopMsg, TopSetup};
    use rt_top_host::{TaskMsg, TaskSetup, TaskThreads};

    fn msg(m: TaskMsg) -> TopMsg {
        match m {
            TaskMsg::Event(v) => TopMsg::Event(v),
            TaskMsg::Info(s) => TopMsg::Info(s),
        }
    }

    impl TopSetup for TaskSetup {
        fn start(self: Box<Self>, run_id: &str) -> anyhow::Result<Box<dyn TopLayer>> {
            Ok(Box::new(TaskThreads::spawn(*self, run_id)?))
        }
    }

    impl TopLayer for TaskThreads {
        fn drain(&mut self, sink: &mut dyn FnMut(TopMsg)) {
            while let Ok(m) = self.rx.try_recv() {
                sink(msg(m));
            }
        }
        fn resend_skill(&self) {
            TaskThreads::resend_skill(self);
        }
        fn finish(self: Box<Self>) -> (Vec<TopMsg>, serde_json::Value) {
            let (rx, summary) = self.finish_with_rx();
            (rx.try_iter().map(msg).collect(), summary)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pipeline(extra: &str) -> Pipeline {
        let text = format!("{}{extra}", rt_pipeline::MINIMAL_TOML.replace("\"minimal\"", "\"vlm-hit-g1\""));
        rt_common::config::parse_toml(Path::new("x.toml"), &text).expect("a minimal pipeline")
    }

    #[test]
    fn a_pipeline_without_task_needs_no_top_layer() {
        let top = resolve(&pipeline(""), Path::new("/nonexistent")).expect("no [task]: nothing to resolve");
        assert!(top.is_none());
    }

    #[cfg(feature = "top")]
    #[test]
    fn a_task_pipeline_resolves_its_vlm_file_once_with_the_overrides_applied() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let top = resolve(&pipeline("[task]\nsentence = \"x\"\nmonitor_rate_hz = 3.0\n"), &root).expect("resolves").expect("has [task]");
        assert_eq!(top.rate_hz(), 3.0);
        assert_eq!(top.task.monitor_rate_hz, Some(3.0));
        let e = resolve(&pipeline("[task]\nvlm_config = \"nope.toml\"\n"), &root).expect_err("missing VLM file");
        assert!(e.contains("task.vlm_config") && e.contains("nope.toml"), "{e}");
    }

    #[cfg(not(feature = "top"))]
    #[test]
    fn without_the_top_feature_a_task_pipeline_fails_at_resolve_naming_the_feature() {
        let e = resolve(&pipeline("[task]\nsentence = \"x\"\n"), Path::new("/nonexistent")).expect_err("refused");
        assert!(e.contains("vlm-hit-g1") && e.contains("built without the top layer") && e.contains("--features top"), "{e}");
    }
}
