//! The skill selector: plan → active step → monitor verdicts → next step; on `failed` or a step timeout
//! it asks for a new plan (bounded). Pure logic over sim time: the supervisor feeds it plans and
//! verdicts and carries out the actions it returns (SET_SKILL to the skill layer, a planner call, the
//! end of the task). Also the end-of-task bookkeeping: per-step records with ground truth and the
//! failure's layer (skill, monitor, planner) as the paper classifies them.

use crate::checks::Truth;
use crate::monitor::Verdict;
use crate::plan::PlanStep;
use serde::Serialize;

/// How the selector confirms steps, times them out and replans (from the VLM config's `[monitor]` and the pipeline's `[task]`).
#[derive(Debug, Clone)]
pub struct SelectorConfig {
    /// Consecutive `completed` verdicts before a step counts as done (≥ 1).
    pub confirmations: u32,
    /// A step with no confirmed `completed` within this much sim time has failed.
    pub step_timeout_s: f64,
    /// New plans after a failure (the first plan not counted).
    pub max_replans: u32,
    /// Act on `failed` verdicts and timeouts by replanning. Off: the paper's monitor — `failed` counts
    /// as `in_progress` and a timeout ends the task.
    pub use_failed: bool,
    /// After the last step: checks of the whole task's goal before it counts as done (0 = none: the last
    /// step's `completed` ends the task). The goal is confirmed by `confirmations` consecutive
    /// `completed` verdicts within this many checks; otherwise the plan has failed (replan).
    pub final_checks: u32,
}

impl Default for SelectorConfig {
    fn default() -> Self {
        SelectorConfig { confirmations: 1, step_timeout_s: 60.0, max_replans: 2, use_failed: true, final_checks: 0 }
    }
}

/// What the supervisor must do next.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Nothing new.
    Wait,
    /// Make step `index` (of the current plan) the active skill.
    Start {
        /// The step's index in the plan (0-based).
        index: usize,
        /// The step's skill name.
        skill: String,
    },
    /// Ask the planner again from the current scene.
    Replan {
        /// Why (the failed or timed-out step).
        reason: String,
    },
    /// Every step completed: hold the skill layer and check the whole task's goal.
    Verify,
    /// The task is over.
    Finish {
        /// Whether every step completed.
        success: bool,
        /// Why it ended.
        reason: String,
    },
}

/// How a step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StepEnd {
    /// The monitor confirmed `completed`.
    Completed,
    /// The monitor said `failed`.
    Failed,
    /// No confirmed `completed` within the step timeout.
    Timeout,
    /// The run ended while it was active.
    Unfinished,
}

/// One step as it ran, for the end-of-task report.
#[derive(Debug, Clone, Serialize)]
pub struct StepRecord {
    /// 1 = the first plan, 2 = the first replan, …
    pub plan: u32,
    /// The step's index in its plan (0-based).
    pub index: usize,
    /// The step's skill name.
    pub skill: String,
    /// The step's verification question.
    pub question: String,
    /// Sim time the step started (s).
    pub started_s: f64,
    /// Sim time it ended (s); `None` while active.
    pub ended_s: Option<f64>,
    /// The monitor's decision for the step (`completed` | `failed` | `timeout` | `unfinished`).
    pub verdict: StepEnd,
    /// Ground truth (privileged sim checks) when the step ended: `completed` | `in_progress` | `failed`;
    /// None when the pipeline configures no check for the skill.
    pub ground_truth: Option<&'static str>,
    /// Monitor verdicts received for the step.
    pub verdicts: u32,
    /// `ended_s − started_s` (s); `None` while active.
    pub duration_s: Option<f64>,
}

/// The skill selector's state: the current plan, its active step, the records so far.
pub struct Selector {
    /// Its settings (`confirmations` at least 1).
    pub cfg: SelectorConfig,
    plan: Vec<PlanStep>,
    plans: u32,
    index: usize,
    started_s: f64,
    consecutive: u32,
    verdicts: u32,
    /// Every step started so far, in order, over all plans.
    pub records: Vec<StepRecord>,
    /// Replans asked for so far.
    pub replans: u32,
    /// Final-check verdicts so far (all plans), and how many of those checks ended a plan as failed.
    pub final_verdicts: u32,
    /// Plans whose every step completed but whose goal the final check did not confirm.
    pub final_rejections: u32,
    /// Checks of the current final check so far (`Some` while verifying).
    verifying: Option<u32>,
    finished: Option<bool>,
}

impl Selector {
    /// A selector waiting for its first plan.
    pub fn new(cfg: SelectorConfig) -> Self {
        Selector {
            cfg: SelectorConfig { confirmations: cfg.confirmations.max(1), ..cfg },
            plan: Vec::new(),
            plans: 0,
            index: 0,
            started_s: 0.0,
            consecutive: 0,
            verdicts: 0,
            records: Vec::new(),
            replans: 0,
            final_verdicts: 0,
            final_rejections: 0,
            verifying: None,
            finished: None,
        }
    }

    /// Whether the goal is being checked (every step of the current plan completed).
    pub fn verifying(&self) -> bool {
        self.finished.is_none() && self.verifying.is_some()
    }

    /// The current plan's steps.
    pub fn plan(&self) -> &[PlanStep] {
        &self.plan
    }
    /// Plans received so far (the first plan and every replan).
    pub fn plans(&self) -> u32 {
        self.plans
    }
    /// `Some(success)` once the task is over.
    pub fn finished(&self) -> Option<bool> {
        self.finished
    }
    /// The active step, if any.
    pub fn active(&self) -> Option<(usize, &PlanStep)> {
        if self.finished.is_some() || self.index >= self.plan.len() {
            return None;
        }
        Some((self.index, &self.plan[self.index]))
    }

    /// A new (validated) plan at sim time `t_s`: its first step starts. An empty plan (the planner sees the
    /// task already achieved, e.g. a replan after a step that timed out with its goal reached) goes
    /// straight to the final check when there is one, and otherwise ends the task as done.
    pub fn set_plan(&mut self, plan: Vec<PlanStep>, t_s: f64) -> Action {
        self.plan = plan;
        self.plans += 1;
        self.index = 0;
        self.verifying = None;
        if self.plan.is_empty() {
            return self.steps_done("the plan has no steps: nothing to do".into());
        }
        self.start(t_s)
    }

    /// Every step of the plan done (or none to do): the final check when there is one, else the end.
    fn steps_done(&mut self, reason: String) -> Action {
        if self.cfg.final_checks > 0 {
            self.verifying = Some(0);
            self.consecutive = 0;
            return Action::Verify;
        }
        self.finish(true, reason)
    }

    /// The planner gave up (no valid plan).
    pub fn planning_failed(&mut self, reason: &str) -> Action {
        self.finish(false, format!("no plan: {reason}"))
    }

    fn start(&mut self, t_s: f64) -> Action {
        self.started_s = t_s;
        self.consecutive = 0;
        self.verdicts = 0;
        let s = &self.plan[self.index];
        self.records.push(StepRecord {
            plan: self.plans,
            index: self.index,
            skill: s.skill_name.clone(),
            question: s.question.clone(),
            started_s: t_s,
            ended_s: None,
            verdict: StepEnd::Unfinished,
            ground_truth: None,
            verdicts: 0,
            duration_s: None,
        });
        Action::Start { index: self.index, skill: s.skill_name.clone() }
    }

    fn end_step(&mut self, t_s: f64, how: StepEnd, truth: Option<Truth>) {
        if let Some(r) = self.records.last_mut() {
            r.ended_s = Some(t_s);
            r.duration_s = Some(t_s - r.started_s);
            r.verdict = how;
            r.ground_truth = truth.map(Truth::as_str);
            r.verdicts = self.verdicts;
        }
    }

    fn finish(&mut self, success: bool, reason: String) -> Action {
        self.finished = Some(success);
        Action::Finish { success, reason }
    }

    fn failure(&mut self, reason: String) -> Action {
        if !self.cfg.use_failed {
            return self.finish(false, reason);
        }
        if self.replans >= self.cfg.max_replans {
            return self.finish(false, format!("{reason}; no replans left ({} used)", self.replans));
        }
        self.replans += 1;
        Action::Replan { reason }
    }

    /// Before each check: the active step's timeout (counts as failed).
    pub fn on_tick(&mut self, t_s: f64, truth: Option<Truth>) -> Action {
        if self.active().is_none() {
            return Action::Wait;
        }
        if t_s - self.started_s > self.cfg.step_timeout_s {
            let skill = self.plan[self.index].skill_name.clone();
            self.end_step(t_s, StepEnd::Timeout, truth);
            return self.failure(format!("step {} ({skill}) timed out after {:.1} s", self.index + 1, self.cfg.step_timeout_s));
        }
        Action::Wait
    }

    /// A verdict on the active step at sim time `t_s`; `truth` is the ground truth at the same instant.
    pub fn on_verdict(&mut self, t_s: f64, verdict: Verdict, truth: Option<Truth>) -> Action {
        if self.verifying() {
            return self.on_final_verdict(verdict);
        }
        if self.active().is_none() {
            return Action::Wait;
        }
        self.verdicts += 1;
        let verdict = if verdict == Verdict::Failed && !self.cfg.use_failed { Verdict::InProgress } else { verdict };
        match verdict {
            Verdict::InProgress => {
                self.consecutive = 0;
                Action::Wait
            }
            Verdict::Failed => {
                let skill = self.plan[self.index].skill_name.clone();
                self.end_step(t_s, StepEnd::Failed, truth);
                self.failure(format!("the monitor says step {} ({skill}) failed", self.index + 1))
            }
            Verdict::Completed => {
                self.consecutive += 1;
                if self.consecutive < self.cfg.confirmations {
                    return Action::Wait;
                }
                self.end_step(t_s, StepEnd::Completed, truth);
                self.index += 1;
                if self.index >= self.plan.len() {
                    return self.steps_done(format!("all {} steps completed", self.plan.len()));
                }
                self.start(t_s)
            }
        }
    }

    /// A verdict of the final check on the task's goal.
    fn on_final_verdict(&mut self, verdict: Verdict) -> Action {
        self.final_verdicts += 1;
        let checks = self.verifying.map_or(1, |c| c + 1);
        self.verifying = Some(checks);
        if verdict == Verdict::Completed {
            self.consecutive += 1;
            if self.consecutive >= self.cfg.confirmations {
                let done = if self.plan.is_empty() {
                    "the plan had no steps (the goal already held)".to_string()
                } else {
                    format!("all {} steps completed", self.plan.len())
                };
                return self.finish(true, format!("{done} and the final check confirmed the goal"));
            }
        } else {
            self.consecutive = 0;
        }
        let failed_now = verdict == Verdict::Failed && self.cfg.use_failed;
        if failed_now || checks >= self.cfg.final_checks {
            self.final_rejections += 1;
            self.verifying = None;
            return self.failure(format!(
                "every step completed but the final check did not confirm the goal ({} after {checks} check(s))",
                verdict.as_str()
            ));
        }
        Action::Wait
    }

    /// The run ended (sim duration) with the task still going.
    pub fn run_ended(&mut self, t_s: f64, truth: Option<Truth>) {
        if self.finished.is_none() {
            if self.active().is_some() {
                self.end_step(t_s, StepEnd::Unfinished, truth);
            }
            self.finished = Some(false);
        }
    }
}

/// The layer a failed task is put down to, as the paper does: the first step whose monitor decision
/// disagrees with ground truth is a monitor failure; a step that ground truth says did not succeed
/// (failed, timed out, unfinished) while the monitor agreed is a skill failure; every step done by both
/// accounts but the goal not reached (or no plan at all) is a planner failure — unless the goal did hold
/// at the end of a step (`goal_held_at_a_step_end`) and was lost afterwards: the plan reached it and what
/// a skill left did not last (e.g. the bag slid after the release), a skill failure.
pub fn failure_layer(records: &[StepRecord], task_success: bool, planned: bool, goal_held_at_a_step_end: bool) -> Option<&'static str> {
    if task_success {
        return None;
    }
    if !planned {
        return Some("planner");
    }
    for r in records {
        match (r.verdict, r.ground_truth) {
            (StepEnd::Completed, Some("completed")) | (StepEnd::Completed, None) => continue,
            (StepEnd::Completed, Some(_)) => return Some("monitor"),
            (StepEnd::Failed, Some("completed")) => return Some("monitor"),
            _ => return Some("skill"),
        }
    }
    Some(if goal_held_at_a_step_end { "skill" } else { "planner" })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(skill: &str) -> PlanStep {
        PlanStep {
            skill_name: skill.into(),
            description: format!("{skill} it"),
            preconditions: "p".into(),
            effects: "e".into(),
            question: format!("Has the robot done {skill}?"),
        }
    }

    fn cfg(confirmations: u32, use_failed: bool) -> SelectorConfig {
        SelectorConfig { confirmations, step_timeout_s: 10.0, max_replans: 1, use_failed, final_checks: 0 }
    }

    #[test]
    fn the_final_check_confirms_the_goal_or_replans_after_its_checks() {
        let mut s = Selector::new(SelectorConfig { final_checks: 2, ..cfg(1, true) });
        s.set_plan(vec![step("pick")], 0.0);
        assert_eq!(s.on_verdict(1.0, Verdict::Completed, Some(Truth::NotYet)), Action::Verify, "premature: the goal is checked");
        assert!(s.verifying() && s.active().is_none());
        assert_eq!(s.on_verdict(2.0, Verdict::InProgress, None), Action::Wait);
        match s.on_verdict(3.0, Verdict::InProgress, None) {
            Action::Replan { reason } => assert!(reason.contains("final check") && reason.contains("2 check(s)"), "{reason}"),
            a => panic!("{a:?}"),
        }
        assert_eq!((s.final_verdicts, s.final_rejections, s.replans), (2, 1, 1));
        assert!(!s.verifying());
        assert_eq!(s.set_plan(vec![step("pick")], 4.0), Action::Start { index: 0, skill: "pick".into() });
        assert_eq!(s.on_verdict(5.0, Verdict::Completed, Some(Truth::Done)), Action::Verify);
        match s.on_verdict(6.0, Verdict::Completed, None) {
            Action::Finish { success: true, reason } => assert!(reason.contains("final check confirmed"), "{reason}"),
            a => panic!("{a:?}"),
        }
        assert_eq!(s.records.len(), 2, "the final check is not a step of the plan");
    }

    #[test]
    fn an_empty_plan_goes_to_the_final_check_or_without_one_ends_the_task() {
        let mut s = Selector::new(SelectorConfig { final_checks: 2, ..cfg(1, true) });
        assert_eq!(s.set_plan(vec![], 3.0), Action::Verify);
        assert!(s.verifying() && s.active().is_none());
        match s.on_verdict(4.0, Verdict::Completed, None) {
            Action::Finish { success: true, reason } => assert!(reason.contains("no steps") && reason.contains("final check"), "{reason}"),
            a => panic!("{a:?}"),
        }
        // A goal the final check does not confirm replans, as after a last step.
        let mut s = Selector::new(SelectorConfig { final_checks: 1, ..cfg(1, true) });
        assert_eq!(s.set_plan(vec![], 0.0), Action::Verify);
        assert!(matches!(s.on_verdict(1.0, Verdict::InProgress, None), Action::Replan { .. }));
        let mut s = Selector::new(cfg(1, true));
        assert!(matches!(s.set_plan(vec![], 0.0), Action::Finish { success: true, .. }));
    }

    #[test]
    fn a_failed_final_verdict_replans_at_once_and_without_checks_the_last_step_ends_the_task() {
        let mut s = Selector::new(SelectorConfig { final_checks: 3, ..cfg(1, true) });
        s.set_plan(vec![step("place")], 0.0);
        s.on_verdict(1.0, Verdict::Completed, None);
        assert!(matches!(s.on_verdict(2.0, Verdict::Failed, None), Action::Replan { .. }));
        let mut s = Selector::new(cfg(1, true));
        s.set_plan(vec![step("place")], 0.0);
        assert!(matches!(s.on_verdict(1.0, Verdict::Completed, None), Action::Finish { success: true, .. }));
    }

    #[test]
    fn walks_the_plan_with_confirmations() {
        let mut s = Selector::new(cfg(2, true));
        assert_eq!(s.set_plan(vec![step("pick"), step("place")], 1.0), Action::Start { index: 0, skill: "pick".into() });
        assert_eq!(s.on_verdict(2.0, Verdict::InProgress, Some(Truth::NotYet)), Action::Wait);
        assert_eq!(s.on_verdict(3.0, Verdict::Completed, Some(Truth::Done)), Action::Wait); // 1 of 2
        assert_eq!(s.on_verdict(4.0, Verdict::InProgress, Some(Truth::Done)), Action::Wait); // streak broken
        assert_eq!(s.on_verdict(5.0, Verdict::Completed, Some(Truth::Done)), Action::Wait);
        assert_eq!(s.on_verdict(6.0, Verdict::Completed, Some(Truth::Done)), Action::Start { index: 1, skill: "place".into() });
        assert_eq!(s.records[0].duration_s, Some(5.0));
        assert_eq!(s.records[0].verdicts, 5);
        s.on_verdict(7.0, Verdict::Completed, Some(Truth::Done));
        assert!(matches!(s.on_verdict(8.0, Verdict::Completed, Some(Truth::Done)), Action::Finish { success: true, .. }));
        assert_eq!(s.finished(), Some(true));
        assert_eq!(s.on_verdict(9.0, Verdict::Completed, None), Action::Wait);
        assert_eq!(failure_layer(&s.records, true, true, false), None);
    }

    #[test]
    fn failed_and_timeout_replan_a_bounded_number_of_times() {
        let mut s = Selector::new(cfg(1, true));
        s.set_plan(vec![step("pick"), step("place")], 0.0);
        assert!(matches!(s.on_verdict(1.0, Verdict::Failed, Some(Truth::Failed)), Action::Replan { .. }));
        assert_eq!(s.records[0].verdict, StepEnd::Failed);
        assert_eq!(s.set_plan(vec![step("pick"), step("place")], 2.0), Action::Start { index: 0, skill: "pick".into() });
        assert_eq!(s.on_tick(11.0, None), Action::Wait);
        match s.on_tick(12.5, Some(Truth::NotYet)) {
            Action::Finish { success: false, reason } => {
                assert!(reason.contains("timed out") && reason.contains("no replans left"), "{reason}")
            }
            a => panic!("{a:?}"),
        }
        assert_eq!(s.records[1].verdict, StepEnd::Timeout);
        assert_eq!(s.records[1].plan, 2);
        assert_eq!(failure_layer(&s.records, false, true, false), Some("skill"));
    }

    #[test]
    fn without_the_failed_verdict_failed_counts_as_in_progress_and_timeout_ends() {
        let mut s = Selector::new(cfg(1, false));
        s.set_plan(vec![step("pick")], 0.0);
        assert_eq!(s.on_verdict(1.0, Verdict::Failed, Some(Truth::Failed)), Action::Wait);
        assert!(matches!(s.on_tick(10.5, Some(Truth::Failed)), Action::Finish { success: false, .. }));
        assert_eq!(s.replans, 0);
    }

    #[test]
    fn premature_completion_is_a_monitor_failure() {
        let mut s = Selector::new(cfg(1, true));
        s.set_plan(vec![step("pick"), step("place")], 0.0);
        s.on_verdict(1.0, Verdict::Completed, Some(Truth::NotYet)); // premature
        s.on_verdict(2.0, Verdict::InProgress, Some(Truth::NotYet));
        s.run_ended(3.0, Some(Truth::NotYet));
        assert_eq!(s.records[0].ground_truth, Some("in_progress"));
        assert_eq!(s.records[1].verdict, StepEnd::Unfinished);
        assert_eq!(failure_layer(&s.records, false, true, false), Some("monitor"));
        // Every step done by both accounts, goal not reached: the plan was wrong.
        let mut s = Selector::new(cfg(1, true));
        s.set_plan(vec![step("pick")], 0.0);
        s.on_verdict(1.0, Verdict::Completed, Some(Truth::Done));
        assert_eq!(failure_layer(&s.records, false, true, false), Some("planner"));
        assert_eq!(failure_layer(&[], false, false, false), Some("planner"));
        // … but the goal held when a step ended and was lost later: what the skill left did not last.
        assert_eq!(failure_layer(&s.records, false, true, true), Some("skill"));
    }
}
