//! The offline `oracle` backend. Planner side: solves the task from the library and the scene facts
//! (breadth-first search over grounded skills). Monitor side: answers the question from simulator
//! predicates (privileged state; every reply says so). The images are not looked at.

use crate::backend::{Purpose, VlmBackend, VlmError, VlmReply, VlmRequest};
use crate::plan::{match_question, solve, step_for, Facts, State};
use crate::skills::{Library, Literal};
use serde::Deserialize;
use serde_json::json;
use std::sync::Mutex;
use std::time::Instant;

/// What the monitor side knows: the simulator's predicates now and, optionally, what the current
/// step must achieve (otherwise recovered from the question the oracle planner wrote).
#[derive(Debug, Clone, Default)]
pub struct OracleWorld {
    /// The atoms true in the simulator now.
    pub state: State,
    /// What the step must achieve (all must hold for `completed`); `None`: the effects of the skill its question names.
    pub expect: Option<Vec<Literal>>,
    /// States in which the step has failed (any holding: `failed`); `None`: the skill's `failure` list.
    pub failure: Option<Vec<Literal>>,
}

/// The verdict CLI's predicates file (`--facts FILE`, or `predicates.toml` / `predicates.json` in the
/// frames folder).
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct PredicatesFile {
    /// Atoms true now (from the simulator).
    pub state: Vec<String>,
    /// [`OracleWorld::expect`], as literal strings.
    #[serde(default)]
    pub expect: Option<Vec<String>>,
    /// [`OracleWorld::failure`], as literal strings.
    #[serde(default)]
    pub failure: Option<Vec<String>>,
}

impl PredicatesFile {
    /// Reads a predicates file: JSON for `.json`, TOML otherwise.
    pub fn load(path: &std::path::Path) -> Result<PredicatesFile, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("predicates {}: cannot read: {e}", path.display()))?;
        if path.extension().is_some_and(|e| e == "json") {
            serde_json::from_str(&text).map_err(|e| format!("predicates {}: {e}", path.display()))
        } else {
            toml::from_str(&text).map_err(|e| format!("predicates {}: {e}", path.display()))
        }
    }
    /// The file's literals parsed into an [`OracleWorld`].
    pub fn world(&self) -> Result<OracleWorld, String> {
        let parse = |v: &Vec<String>| v.iter().map(|s| Literal::parse(s)).collect::<Result<Vec<_>, _>>();
        Ok(OracleWorld {
            state: State::from_literals(&parse(&self.state)?),
            expect: self.expect.as_ref().map(parse).transpose()?,
            failure: self.failure.as_ref().map(parse).transpose()?,
        })
    }
}

/// The offline backend: plans by search over the library and answers verdicts from predicates.
pub struct OracleBackend {
    library: Library,
    facts: Mutex<Option<Facts>>,
    max_steps: usize,
    world: Mutex<OracleWorld>,
    noise: Mutex<Noise>,
}

/// The noisy oracle: with probability `premature_rate` an `in_progress` answer becomes `completed`.
#[derive(Debug, Clone, Copy, Default)]
struct Noise {
    premature_rate: f64,
    rng: u64,
    premature: u64,
}

/// splitmix64: a seeded, dependency-free stream for the noisy oracle (same seed, same verdicts).
fn splitmix64(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl OracleBackend {
    /// An oracle over `library`; `facts` for the first plan (or later [`OracleBackend::set_facts`]), plans of at
    /// most `max_steps` steps.
    pub fn new(library: Library, facts: Option<Facts>, max_steps: usize) -> Self {
        OracleBackend {
            library,
            facts: Mutex::new(facts),
            max_steps,
            world: Mutex::new(OracleWorld::default()),
            noise: Mutex::new(Noise::default()),
        }
    }
    /// The noisy oracle monitor: each check whose true answer is `in_progress` answers `completed`
    /// with probability `premature_rate` (seeded).
    pub fn with_premature_rate(self, premature_rate: f64, seed: u64) -> Self {
        *self.noise.lock().unwrap_or_else(|p| p.into_inner()) = Noise { premature_rate, rng: seed ^ 0x6A09_E667_F3BC_C909, premature: 0 };
        self
    }
    /// Premature `completed` answers given so far.
    pub fn premature_verdicts(&self) -> u64 {
        self.noise.lock().unwrap_or_else(|p| p.into_inner()).premature
    }
    /// Scene facts for the next plan (the supervisor sets the symbolic state the sim shows now).
    pub fn set_facts(&self, facts: Facts) {
        *self.facts.lock().unwrap_or_else(|p| p.into_inner()) = Some(facts);
    }
    /// The simulator's predicates now (the supervisor calls this before each check).
    pub fn set_world(&self, world: OracleWorld) {
        *self.world.lock().unwrap_or_else(|p| p.into_inner()) = world;
    }

    fn plan_text(&self) -> Result<String, VlmError> {
        let facts = self.facts.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let facts = facts.ok_or_else(|| VlmError::Oracle("the oracle planner needs scene facts (--facts FILE)".into()))?;
        let plan = solve(&self.library, &facts, self.max_steps).map_err(VlmError::Oracle)?;
        let steps: Vec<_> = plan.iter().map(|g| step_for(&self.library, g)).collect();
        Ok(json!({"plan": steps}).to_string())
    }

    fn verdict_text(&self, question: &str) -> Result<String, VlmError> {
        let world = self.world.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let (expect, failure) = match (&world.expect, match_question(&self.library, question)) {
            (Some(e), _) => (e.clone(), world.failure.clone().unwrap_or_default()),
            (None, Some(g)) => {
                let s = self.library.get(&g.skill).expect("matched from the library");
                let ground = |cs: &[crate::skills::Condition]| {
                    cs.iter().filter_map(|c| c.pred.as_ref()).map(|l| l.ground(&s.parameters, &g.values)).collect::<Vec<_>>()
                };
                (ground(&s.effects), world.failure.clone().unwrap_or_else(|| ground(&s.failure)))
            }
            (None, None) => {
                return Err(VlmError::Oracle(format!(
                    "question `{question}` matches no skill's question_template and no expected predicates were given"
                )))
            }
        };
        let failed: Vec<String> = failure.iter().filter(|l| world.state.holds(l)).map(|l| l.to_string()).collect();
        let missing: Vec<String> = expect.iter().filter(|l| !world.state.holds(l)).map(|l| l.to_string()).collect();
        let (verdict, reason) = if !failed.is_empty() {
            ("failed", format!("privileged simulator state: failure predicates hold: {}", failed.join(", ")))
        } else if missing.is_empty() {
            (
                "completed",
                format!(
                    "privileged simulator state: all expected predicates hold: {}",
                    expect.iter().map(|l| l.to_string()).collect::<Vec<_>>().join(", ")
                ),
            )
        } else {
            let mut n = self.noise.lock().unwrap_or_else(|p| p.into_inner());
            let draw = (splitmix64(&mut n.rng) >> 11) as f64 / (1u64 << 53) as f64;
            if n.premature_rate > 0.0 && draw < n.premature_rate {
                n.premature += 1;
                ("completed", format!("noisy oracle: premature completion (true state: not yet: {})", missing.join(", ")))
            } else {
                ("in_progress", format!("privileged simulator state: not yet: {}", missing.join(", ")))
            }
        };
        Ok(json!({"verdict": verdict, "reason": reason}).to_string())
    }
}

impl VlmBackend for OracleBackend {
    fn name(&self) -> &'static str {
        "oracle"
    }
    fn model(&self) -> String {
        "oracle".into()
    }
    fn complete(&self, req: &VlmRequest) -> Result<VlmReply, VlmError> {
        let t0 = Instant::now();
        let text = match &req.purpose {
            Purpose::Plan { .. } => self.plan_text()?,
            Purpose::Verdict { question } => self.verdict_text(question)?,
        };
        Ok(VlmReply { text, latency_ms: t0.elapsed().as_secs_f64() * 1e3, http_tries: 0, privileged_state: true })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monitor::{ask_verdict, Verdict};

    fn world(done: bool) -> OracleWorld {
        let l = Literal::parse("bag_held").unwrap();
        OracleWorld {
            state: if done { State::from_literals(std::slice::from_ref(&l)) } else { State::default() },
            expect: Some(vec![l]),
            failure: Some(vec![]),
        }
    }

    #[test]
    fn noisy_oracle_gives_premature_completed_at_its_rate_and_repeats_per_seed() {
        let run = |seed: u64| {
            let o = OracleBackend::new(Library::builtin(), None, 4).with_premature_rate(0.1, seed);
            o.set_world(world(false));
            let v: Vec<Verdict> = (0..2000).map(|_| ask_verdict(&o, "Has the robot picked up the bag?", &[]).unwrap().verdict).collect();
            (v, o.premature_verdicts())
        };
        let (a, n) = run(7);
        let completed = a.iter().filter(|v| **v == Verdict::Completed).count();
        assert_eq!(completed as u64, n);
        assert!((160..=240).contains(&completed), "{completed} premature of 2000 at rate 0.1");
        assert_eq!(run(7).0, a, "same seed, same verdicts");
        assert_ne!(run(8).0, a);
        // A true completion stays completed and is not counted as premature; rate 0 never lies.
        let o = OracleBackend::new(Library::builtin(), None, 4).with_premature_rate(0.1, 1);
        o.set_world(world(true));
        assert!((0..100).all(|_| ask_verdict(&o, "q", &[]).unwrap().verdict == Verdict::Completed));
        assert_eq!(o.premature_verdicts(), 0);
        let o = OracleBackend::new(Library::builtin(), None, 4);
        o.set_world(world(false));
        assert!((0..500).all(|_| ask_verdict(&o, "q", &[]).unwrap().verdict == Verdict::InProgress));
    }
}
