//! The top layer's settings: the pipeline's `[task]` ([`TaskConfig`]) and the VLM file
//! `config/vlm.toml` ([`VlmConfig`]: backends, HTTP limits, planner and monitor sampling). The `[task]`
//! keys override a few of the VLM file's per run; [`TopConfig::resolve`] merges the two, once, when the
//! supervisor resolves a pipeline. The pipeline (crate `rt-pipeline`) embeds [`TaskConfig`] as it is.

#![warn(missing_docs)]

pub mod task;
pub mod vlm;

pub use task::{FinalCheckSkill, TaskConfig, BACKENDS};
pub use vlm::VlmConfig;

use std::path::Path;

/// The top layer's effective settings: `[task]` with the VLM file it names, its overrides applied.
#[derive(Debug, Clone)]
pub struct TopConfig {
    /// The pipeline's `[task]`, every override set to its effective value ([`TaskConfig::effective`]).
    pub task: TaskConfig,
    /// `task.vlm_config` with `[task]`'s overrides applied.
    pub vlm: VlmConfig,
}

impl TopConfig {
    /// Loads `task.vlm_config` (relative to the repository root `root`) and applies `task`'s overrides.
    pub fn resolve(task: &TaskConfig, root: &Path) -> Result<TopConfig, vlm::ConfigError> {
        let mut vlm = VlmConfig::load(&root.join(&task.vlm_config))?;
        task.apply_to(&mut vlm);
        Ok(TopConfig { task: task.effective(&vlm), vlm })
    }

    /// Monitor checks per second: the period of the lockstep task gate and of the realtime checks.
    pub fn rate_hz(&self) -> f64 {
        self.vlm.monitor.rate_hz
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../..")
    }

    fn task(text: &str) -> TaskConfig {
        toml::from_str(text).expect("a [task] table")
    }

    #[test]
    fn the_vlm_file_gives_what_task_leaves_out() {
        let t = TopConfig::resolve(&task(""), &root()).expect("config/vlm.toml resolves");
        let file = VlmConfig::load(&root().join("config/vlm.toml")).expect("config/vlm.toml");
        assert_eq!(t.rate_hz(), file.monitor.rate_hz);
        assert_eq!(t.vlm.planner.backend, file.planner.backend);
        assert_eq!(t.task.monitor_rate_hz, Some(file.monitor.rate_hz));
        assert_eq!(t.task.planner_backend.as_deref(), Some(file.planner.backend.as_str()));
    }

    #[test]
    fn task_overrides_win_and_the_merge_is_idempotent() {
        let t = TopConfig::resolve(
            &task("monitor_rate_hz = 4.0\nplanner_backend = \"oracle\"\nopenai_base_url = \"http://127.0.0.1:9/v1\"\nconfirmations = 2"),
            &root(),
        )
        .expect("resolves");
        assert_eq!(t.rate_hz(), 4.0);
        assert_eq!(t.vlm.planner.backend, "oracle");
        assert_eq!(t.vlm.openai.base_url, "http://127.0.0.1:9/v1");
        assert_eq!(t.vlm.monitor.confirmations, 2);
        let again = TopConfig::resolve(&t.task, &root()).expect("the effective [task] resolves too");
        assert_eq!(again.task, t.task);
    }

    #[test]
    fn a_missing_vlm_file_is_named() {
        let e = TopConfig::resolve(&task("vlm_config = \"config/nope.toml\""), &root()).expect_err("no such file").to_string();
        assert!(e.contains("config/nope.toml"), "{e}");
    }

    #[test]
    fn the_final_check_holds_the_skill_layer_unless_told_to_continue() {
        assert_eq!(task("").final_check_skill, FinalCheckSkill::Hold);
        assert_eq!(task("final_check_skill = \"continue\"").final_check_skill, FinalCheckSkill::Continue);
        let e = toml::from_str::<TaskConfig>("final_check_skill = \"retract\"").expect_err("unknown").to_string();
        assert!(e.contains("final_check_skill") && e.contains("retract"), "{e}");
    }

    #[test]
    fn an_unknown_backend_and_a_missing_camera_are_named() {
        let e = task("planner_backend = \"claude\"").validate(Path::new("x.toml"), 10.0, None).expect_err("bad backend").to_string();
        assert!(e.contains("task.planner_backend") && e.contains("claude"), "{e}");
        let e = task("camera = 2").validate(Path::new("x.toml"), 10.0, Some(2)).expect_err("no camera 2").to_string();
        assert!(e.contains("task.camera"), "{e}");
    }

    #[test]
    fn a_replan_settles_only_when_asked_and_for_a_sane_time() {
        assert_eq!(task("").replan_settle_s, 0.0);
        task("replan_settle_s = 1.5").validate(Path::new("x.toml"), 10.0, None).expect("1.5 s is fine");
        for bad in ["-1.0", "60.0", "nan"] {
            let e = task(&format!("replan_settle_s = {bad}")).validate(Path::new("x.toml"), 10.0, None).expect_err(bad).to_string();
            assert!(e.contains("task.replan_settle_s"), "{bad}: {e}");
        }
    }
}
