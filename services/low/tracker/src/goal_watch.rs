//! The skill layer's q_ref on this host's own clock (realtime): the watchdog of the external motion goal.
//!
//! Each q_ref carries `wall_time_ns` on this host's clock (its publication here, or on a two-host run the
//! gateway's receive time: the gateway restamps it), so the goal's age never depends on another host's clock.
//! Stages: `waiting` (no q_ref yet) → `following` → `holding` (the last q_ref held, extrapolated at most one
//! 25 Hz step, once it is older than [`HOLD_AFTER_NS`]) → `released` (older than `tracker.goal_timeout_ms`:
//! the external joints blend over `tracker.goal_blend_ms` to the policy's own targets, a skill-sourced velocity
//! command is zero, the skill's arm gains are dropped: the locomotion policy alone stands or walks) → back to
//! `following` at the next q_ref, blending in from the policy's targets. Every change is an event for the
//! report; the gaps between q_refs are a histogram.

use crate::stats::LatencyHist;
use serde::Serialize;

/// A q_ref older than two 25 Hz steps is being held.
pub const HOLD_AFTER_NS: u64 = 80_000_000;
/// Events kept for the report (the first ones: a run that flaps keeps its beginning and its count).
const MAX_EVENTS: usize = 64;

/// Where the goal stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalStage {
    /// No q_ref yet: the policy drives every joint.
    Waiting,
    /// Fresh q_refs.
    Following,
    /// The last q_ref is held.
    Holding,
    /// The goal is released to the policy.
    Released,
}

/// A stage change.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GoalEvent {
    /// Sim time, s.
    pub at_sim_s: f64,
    /// This host's monotonic clock, ns.
    pub at_ns: u64,
    /// The stage entered.
    pub stage: GoalStage,
    /// Age of the newest q_ref at the change (this host's clock), ms.
    pub goal_age_ms: f64,
}

/// The watchdog.
pub struct GoalWatch {
    timeout_ns: u64,
    blend_ns: u64,
    stage: GoalStage,
    newest_wall_ns: Option<u64>,
    /// Wall time the current blend started (to the goal when following, away from it when released).
    blend_from_ns: u64,
    /// The goal's weight when the current blend started.
    weight_from: f64,
    weight: f64,
    gaps: LatencyHist,
    events: Vec<GoalEvent>,
    event_count: u64,
}

impl GoalWatch {
    /// A watchdog releasing the goal after `timeout_ms` and blending over `blend_ms`.
    pub fn new(timeout_ms: f64, blend_ms: f64) -> Self {
        Self {
            timeout_ns: (timeout_ms.max(0.0) * 1e6) as u64,
            blend_ns: (blend_ms.max(0.0) * 1e6) as u64,
            stage: GoalStage::Waiting,
            newest_wall_ns: None,
            blend_from_ns: 0,
            weight_from: 0.0,
            weight: 0.0,
            gaps: LatencyHist::new(),
            events: Vec::with_capacity(MAX_EVENTS),
            event_count: 0,
        }
    }

    /// A new q_ref stamped `wall_ns` (this host's clock) seen at `now_ns`.
    pub fn on_goal(&mut self, wall_ns: u64, now_ns: u64, sim_s: f64) {
        if let Some(prev) = self.newest_wall_ns {
            if wall_ns <= prev {
                return;
            }
            self.gaps.record_ns(wall_ns - prev);
        }
        self.newest_wall_ns = Some(wall_ns);
        if self.stage != GoalStage::Following {
            if self.stage != GoalStage::Holding {
                // From the policy's targets (released, or the first q_ref) to the goal.
                self.start_blend(now_ns);
            }
            self.enter(GoalStage::Following, now_ns, sim_s);
        }
    }

    /// The policy tick at `now_ns`: stage changes by the newest q_ref's age; returns the goal's weight for the
    /// external joints (1: the q_ref, 0: the policy's own targets).
    pub fn tick(&mut self, now_ns: u64, sim_s: f64) -> f64 {
        let age = self.newest_wall_ns.map(|w| now_ns.saturating_sub(w));
        match (self.stage, age) {
            (GoalStage::Following, Some(a)) if a > HOLD_AFTER_NS => self.enter(GoalStage::Holding, now_ns, sim_s),
            (GoalStage::Holding, Some(a)) if a > self.timeout_ns => {
                self.start_blend(now_ns);
                self.enter(GoalStage::Released, now_ns, sim_s);
            }
            _ => {}
        }
        let target = if matches!(self.stage, GoalStage::Following | GoalStage::Holding) { 1.0 } else { 0.0 };
        let t = if self.blend_ns == 0 { 1.0 } else { (now_ns.saturating_sub(self.blend_from_ns) as f64 / self.blend_ns as f64).min(1.0) };
        self.weight = self.weight_from + (target - self.weight_from) * t;
        self.weight
    }

    /// The goal is in force (following or holding): a skill-sourced command and the skill's gains apply.
    pub fn goal_in_force(&self) -> bool {
        matches!(self.stage, GoalStage::Following | GoalStage::Holding)
    }

    /// The stage.
    pub fn stage(&self) -> GoalStage {
        self.stage
    }

    fn start_blend(&mut self, now_ns: u64) {
        self.weight_from = self.weight;
        self.blend_from_ns = now_ns;
    }

    fn enter(&mut self, stage: GoalStage, now_ns: u64, sim_s: f64) {
        self.stage = stage;
        self.event_count += 1;
        if self.events.len() < MAX_EVENTS {
            let goal_age_ms = self.newest_wall_ns.map_or(0.0, |w| now_ns.saturating_sub(w) as f64 * 1e-6);
            self.events.push(GoalEvent { at_sim_s: sim_s, at_ns: now_ns, stage, goal_age_ms });
        }
    }

    /// The report: gaps between q_refs (p50, p99, max, ms; null without two q_refs), the events.
    pub fn report(&self) -> serde_json::Value {
        let ms = |us: Option<u64>| us.map(|u| u as f64 * 1e-3);
        let empty = self.gaps.is_empty();
        serde_json::json!({
            "q_ref_gap_samples": self.gaps.len(),
            "q_ref_gap_p50_ms": ms(self.gaps.quantile_us(0.5)),
            "q_ref_gap_p99_ms": ms(self.gaps.quantile_us(0.99)),
            "q_ref_gap_max_ms": if empty { None } else { Some(self.gaps.max_us() as f64 * 1e-3) },
            "goal_timeout_ms": self.timeout_ns as f64 * 1e-6,
            "goal_stage": self.stage,
            "goal_events": self.events,
            "goal_event_count": self.event_count,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn fresh_goals_are_followed_and_their_gaps_counted() {
        let mut w = GoalWatch::new(500.0, 100.0);
        assert_eq!(w.tick(0, 0.0), 0.0, "no q_ref yet: the policy's own targets");
        for k in 0..10u64 {
            w.on_goal(k * 40 * MS, k * 40 * MS + MS, k as f64 * 0.04);
            w.tick(k * 40 * MS + 2 * MS, 0.0);
        }
        assert_eq!(w.stage(), GoalStage::Following);
        // Blended in over 100 ms from the first q_ref at 1 ms.
        assert!((w.tick(362 * MS, 0.0) - 1.0).abs() < 1e-12);
        let r = w.report();
        assert_eq!(r["q_ref_gap_samples"], 9);
        assert_eq!(r["q_ref_gap_p99_ms"], 40.0);
        assert_eq!(r["q_ref_gap_max_ms"], 40.0);
    }

    #[test]
    fn a_silent_skill_layer_is_held_then_released_then_taken_back() {
        let mut w = GoalWatch::new(500.0, 100.0);
        w.on_goal(0, 0, 0.0);
        assert_eq!(w.tick(200 * MS, 0.2), 1.0);
        // 80 ms: holding, the weight stays 1.
        assert_eq!(w.stage(), GoalStage::Holding);
        assert_eq!(w.tick(499 * MS, 0.5), 1.0);
        // Past 500 ms: released, blending to the policy over 100 ms.
        assert_eq!(w.tick(501 * MS, 0.501), 1.0);
        assert_eq!(w.stage(), GoalStage::Released);
        assert!(!w.goal_in_force());
        assert!((w.tick(551 * MS, 0.55) - 0.5).abs() < 1e-9);
        assert_eq!(w.tick(700 * MS, 0.7), 0.0);
        // The next q_ref: following again, blending in from the policy's targets.
        w.on_goal(2000 * MS, 2001 * MS, 2.0);
        assert_eq!(w.stage(), GoalStage::Following);
        assert!((w.tick(2051 * MS, 2.05) - 0.5).abs() < 1e-9);
        // 200 ms without the next one: held again (fully blended in by then).
        assert_eq!(w.tick(2200 * MS, 2.2), 1.0);
        let r = w.report();
        let stages: Vec<&str> = r["goal_events"].as_array().unwrap().iter().map(|e| e["stage"].as_str().unwrap()).collect();
        assert_eq!(stages, ["following", "holding", "released", "following", "holding"]);
        assert_eq!(r["q_ref_gap_max_ms"], 2000.0);
    }

    #[test]
    fn a_goal_back_while_holding_needs_no_blend_and_old_stamps_are_ignored() {
        let mut w = GoalWatch::new(500.0, 100.0);
        w.on_goal(0, 0, 0.0);
        w.tick(200 * MS, 0.2);
        assert_eq!(w.stage(), GoalStage::Holding);
        w.on_goal(210 * MS, 210 * MS, 0.21);
        assert_eq!(w.tick(211 * MS, 0.211), 1.0);
        w.on_goal(100 * MS, 212 * MS, 0.212);
        assert_eq!(w.report()["q_ref_gap_samples"], 1, "an older stamp is no new q_ref");
    }
}
