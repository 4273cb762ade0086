//! Plans: the paper's step fields, the structured-output schemas, parsing a reply against them, and the
//! validation a plan must pass (skills exist, fields filled, preconditions not contradicted by the
//! simulated symbolic state). Also the grounded state the oracle planner and monitor use.

use crate::skills::{Library, Literal, ANY};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::collections::{BTreeSet, HashMap, VecDeque};

/// The fields of a plan step, in schema order.
pub const STEP_FIELDS: [&str; 5] = ["skill_name", "description", "preconditions", "effects", "question"];

/// One step of a plan, the paper's fields (all text, as the VLM wrote them).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlanStep {
    /// The skill's name as in the library.
    pub skill_name: String,
    /// This specific action in a short sentence ("Pick up the bag from the box.").
    pub description: String,
    /// The state required just before the action, grounded to the objects involved.
    pub preconditions: String,
    /// The state the action leaves, grounded to the objects involved.
    pub effects: String,
    /// The yes/no verification question the monitor is asked.
    pub question: String,
}

/// OpenAI strict json_schema for `{"plan":[step…]}` (every property required, no extras).
pub fn plan_json_schema() -> Value {
    let props: serde_json::Map<String, Value> = STEP_FIELDS.iter().map(|f| (f.to_string(), json!({"type": "string"}))).collect();
    json!({
        "type": "object",
        "properties": {
            "plan": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": props,
                    "required": STEP_FIELDS,
                    "additionalProperties": false
                }
            }
        },
        "required": ["plan"],
        "additionalProperties": false
    })
}

/// Gemini responseSchema (OpenAPI 3.0 subset) for the same shape.
pub fn plan_gemini_schema() -> Value {
    let props: serde_json::Map<String, Value> = STEP_FIELDS.iter().map(|f| (f.to_string(), json!({"type": "STRING"}))).collect();
    json!({
        "type": "OBJECT",
        "properties": {
            "plan": {
                "type": "ARRAY",
                "items": {"type": "OBJECT", "properties": props, "required": STEP_FIELDS, "propertyOrdering": STEP_FIELDS}
            }
        },
        "required": ["plan"]
    })
}

/// The JSON in a model's text: the text itself, or the body of a ```json fence some local servers add.
pub fn extract_json(text: &str) -> &str {
    let t = text.trim();
    if let Some(rest) = t.strip_prefix("```") {
        let rest = rest.strip_prefix("json").unwrap_or(rest);
        if let Some(end) = rest.rfind("```") {
            return rest[..end].trim();
        }
    }
    t
}

/// Parse a reply's text against the plan schema. Errors say what was wrong, for the re-prompt. An empty
/// `plan` is valid: the planner sees the task already achieved (the selector then runs the final check).
pub fn parse_plan_reply(text: &str) -> Result<Vec<PlanStep>, String> {
    let v: Value = serde_json::from_str(extract_json(text)).map_err(|e| format!("the reply is not valid JSON ({e})"))?;
    let obj = v.as_object().ok_or("the reply's root is not a JSON object {\"plan\": [...]}")?;
    if let Some(k) = obj.keys().find(|k| *k != "plan") {
        return Err(format!("unexpected top-level field `{k}` (only `plan` is allowed)"));
    }
    let arr = obj.get("plan").ok_or("the reply has no `plan` field")?.as_array().ok_or("`plan` is not an array")?;
    let mut steps = Vec::new();
    for (i, s) in arr.iter().enumerate() {
        let n = i + 1;
        let o = s.as_object().ok_or(format!("step {n} is not an object"))?;
        if let Some(k) = o.keys().find(|k| !STEP_FIELDS.contains(&k.as_str())) {
            return Err(format!("step {n}: unexpected field `{k}`"));
        }
        let get = |f: &str| -> Result<String, String> {
            match o.get(f) {
                None | Some(Value::Null) => Err(format!("step {n}: field `{f}` is missing")),
                Some(Value::String(s)) if s.trim().is_empty() => Err(format!("step {n}: field `{f}` is empty")),
                Some(Value::String(s)) => Ok(s.trim().to_string()),
                Some(_) => Err(format!("step {n}: field `{f}` is not a string")),
            }
        };
        steps.push(PlanStep {
            skill_name: get("skill_name")?,
            description: get("description")?,
            preconditions: get("preconditions")?,
            effects: get("effects")?,
            question: get("question")?,
        });
    }
    Ok(steps)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tri {
    True,
    False,
    Unknown,
}

/// The lifted symbolic state the validator simulates: per predicate name, whether some instance is true
/// and whether every instance is true (plan steps name no arguments, so instances are not tracked).
/// A precondition is contradicted only when the state *knows* it cannot hold.
#[derive(Debug, Clone, Default)]
struct Lifted {
    some_true: HashMap<String, Tri>,
    all_true: HashMap<String, Tri>,
}

impl Lifted {
    fn get(m: &HashMap<String, Tri>, k: &str) -> Tri {
        *m.get(k).unwrap_or(&Tri::Unknown)
    }
    fn apply(&mut self, l: &Literal) {
        let nullary = l.args.is_empty();
        let wildcard = l.args.iter().any(|a| a == ANY);
        let (s, a) = (Self::get(&self.some_true, &l.name), Self::get(&self.all_true, &l.name));
        let (s2, a2) = if nullary || wildcard {
            if l.positive {
                (Tri::True, Tri::True)
            } else {
                (Tri::False, Tri::False)
            }
        } else if l.positive {
            (Tri::True, if a == Tri::True { Tri::True } else { Tri::Unknown })
        } else {
            (if s == Tri::False { Tri::False } else { Tri::Unknown }, Tri::False)
        };
        self.some_true.insert(l.name.clone(), s2);
        self.all_true.insert(l.name.clone(), a2);
    }
    /// Is `l` known to be false?
    fn contradicts(&self, l: &Literal) -> bool {
        if l.positive {
            Self::get(&self.some_true, &l.name) == Tri::False
        } else {
            Self::get(&self.all_true, &l.name) == Tri::True
        }
    }
}

/// Validate a parsed plan against the library: every skill exists, and no step's precondition is known
/// false after the earlier steps' effects (starting from the library's `[initial] assume`).
pub fn validate_plan(plan: &[PlanStep], lib: &Library) -> Result<(), String> {
    for (i, s) in plan.iter().enumerate() {
        if lib.get(&s.skill_name).is_none() {
            return Err(format!("step {}: unknown skill `{}`; the library has only: {}", i + 1, s.skill_name, lib.names().join(", ")));
        }
    }
    let mut state = Lifted::default();
    for l in &lib.assume {
        state.apply(l);
    }
    let mut history: Vec<String> = Vec::new();
    for (i, s) in plan.iter().enumerate() {
        let skill = lib.get(&s.skill_name).expect("checked above");
        for c in &skill.preconditions {
            let Some(l) = &c.pred else { continue };
            if state.contradicts(l) {
                let after = if history.is_empty() {
                    "in the initial state (before any step)".to_string()
                } else {
                    format!("after {}", history.join(", "))
                };
                let providers = lib.providers(&l.name, l.positive);
                let hint = if providers.is_empty() {
                    "; no skill makes it true".to_string()
                } else {
                    format!("; it is made true only by {}", providers.iter().map(|p| format!("`{p}`")).collect::<Vec<_>>().join(" or "))
                };
                return Err(format!(
                    "step {} (`{}`) needs `{}` (\"{}\"), which cannot hold {}{}",
                    i + 1,
                    skill.name,
                    l,
                    c.text,
                    after,
                    hint
                ));
            }
        }
        for c in &skill.effects {
            if let Some(l) = &c.pred {
                state.apply(l);
            }
        }
        history.push(format!("step {} `{}`", i + 1, skill.name));
    }
    Ok(())
}

/// A grounded, closed-world state: the set of true atoms (`on(bag, box)`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct State(pub BTreeSet<(String, Vec<String>)>);

impl State {
    /// The state that [`State::apply`]ing `lits` in order to the empty state gives.
    pub fn from_literals(lits: &[Literal]) -> State {
        let mut s = State::default();
        for l in lits {
            s.apply(l);
        }
        s
    }
    /// Whether `l` holds: a matching atom is present (positive) or none is (`not`); [`ANY`] matches every argument.
    pub fn holds(&self, l: &Literal) -> bool {
        let any_match =
            self.0.iter().any(|(n, a)| n == &l.name && a.len() == l.args.len() && a.iter().zip(&l.args).all(|(x, y)| y == ANY || x == y));
        if l.positive {
            any_match
        } else {
            !any_match
        }
    }
    /// Makes `l` true: adds the atom, or for `not` removes every matching atom.
    pub fn apply(&mut self, l: &Literal) {
        if l.positive {
            self.0.insert((l.name.clone(), l.args.clone()));
        } else {
            self.0.retain(|(n, a)| !(n == &l.name && a.len() == l.args.len() && a.iter().zip(&l.args).all(|(x, y)| y == ANY || x == y)));
        }
    }
    /// The true atoms as text (`on(bag, box)`, `hand_empty`), sorted.
    pub fn atoms(&self) -> Vec<String> {
        self.0.iter().map(|(n, a)| if a.is_empty() { n.clone() } else { format!("{n}({})", a.join(", ")) }).collect()
    }
}

/// Scene facts for the oracle planner (`--facts FILE`, TOML or JSON).
#[derive(Debug, Clone, Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Facts {
    /// Parameter name → the scene's candidates (e.g. `obj = ["bag"]`, `surface = ["box", "white table"]`).
    #[serde(default)]
    pub types: std::collections::BTreeMap<String, Vec<String>>,
    /// Atoms true in the scene, added to the library's `[initial] assume` (`not X` removes).
    #[serde(default)]
    pub init: Vec<String>,
    /// Literals the task asks for.
    #[serde(default)]
    pub goal: Vec<String>,
}

impl Facts {
    /// Reads a facts file: JSON for `.json`, TOML otherwise.
    pub fn load(path: &std::path::Path) -> Result<Facts, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("facts {}: cannot read: {e}", path.display()))?;
        let is_json = path.extension().is_some_and(|e| e == "json");
        if is_json {
            serde_json::from_str(&text).map_err(|e| format!("facts {}: {e}", path.display()))
        } else {
            toml::from_str(&text).map_err(|e| format!("facts {}: {e}", path.display()))
        }
    }
    /// The library's `[initial] assume` with the facts' `init` applied on top.
    pub fn initial_state(&self, lib: &Library) -> Result<State, String> {
        let mut s = State::from_literals(&lib.assume);
        for a in &self.init {
            s.apply(&Literal::parse(a).map_err(|e| format!("facts init: {e}"))?);
        }
        Ok(s)
    }
    /// The goal, parsed.
    pub fn goal_literals(&self) -> Result<Vec<Literal>, String> {
        self.goal.iter().map(|g| Literal::parse(g).map_err(|e| format!("facts goal: {e}"))).collect()
    }
}

/// One grounded action: a skill and its parameter values.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Grounded {
    /// The skill's name.
    pub skill: String,
    /// Its parameter values, in the skill's parameter order.
    pub values: Vec<String>,
}

/// Breadth-first search for the shortest sequence of grounded skills from the facts' initial state to
/// the goal (the oracle planner). `max_steps` bounds the depth.
pub fn solve(lib: &Library, facts: &Facts, max_steps: usize) -> Result<Vec<Grounded>, String> {
    let init = facts.initial_state(lib)?;
    let goal = facts.goal_literals()?;
    if goal.is_empty() {
        return Err("facts: no goal".into());
    }
    // All groundings of every skill over the typed candidates.
    let mut actions: Vec<Grounded> = Vec::new();
    for s in &lib.skills {
        let mut combos: Vec<Vec<String>> = vec![Vec::new()];
        for p in &s.parameters {
            let cands =
                facts.types.get(p).ok_or(format!("facts: no candidates for parameter `{p}` of `{}` ([types] {p} = [...])", s.name))?;
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    cands.iter().map(move |v| {
                        let mut c = c.clone();
                        c.push(v.clone());
                        c
                    })
                })
                .collect();
        }
        actions.extend(combos.into_iter().map(|values| Grounded { skill: s.name.clone(), values }));
    }
    let mut seen = std::collections::HashSet::new();
    let mut queue: VecDeque<(State, Vec<usize>)> = VecDeque::new();
    seen.insert(init.clone());
    queue.push_back((init, Vec::new()));
    while let Some((state, path)) = queue.pop_front() {
        if goal.iter().all(|g| state.holds(g)) {
            return Ok(path.into_iter().map(|i| actions[i].clone()).collect());
        }
        if path.len() >= max_steps {
            continue;
        }
        for (ai, a) in actions.iter().enumerate() {
            let skill = lib.get(&a.skill).expect("from the library");
            let ok =
                skill.preconditions.iter().filter_map(|c| c.pred.as_ref()).all(|l| state.holds(&l.ground(&skill.parameters, &a.values)));
            if !ok {
                continue;
            }
            let mut next = state.clone();
            for l in skill.effects.iter().filter_map(|c| c.pred.as_ref()) {
                next.apply(&l.ground(&skill.parameters, &a.values));
            }
            if seen.insert(next.clone()) {
                let mut p = path.clone();
                p.push(ai);
                queue.push_back((next, p));
            }
        }
    }
    Err(format!("no plan of at most {max_steps} steps reaches the goal {:?} from the facts", facts.goal))
}

/// The plan step the oracle writes for a grounded skill (texts from the library, parameters filled in).
pub fn step_for(lib: &Library, g: &Grounded) -> PlanStep {
    let s = lib.get(&g.skill).expect("grounded from the library");
    let sentence = |t: String| {
        let mut c = t.chars();
        match c.next() {
            Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
            None => t,
        }
    };
    let join = |cs: &[crate::skills::Condition]| {
        sentence(cs.iter().map(|c| s.render(&c.text, Some(&g.values))).collect::<Vec<_>>().join(", ") + ".")
    };
    PlanStep {
        skill_name: s.name.clone(),
        description: sentence(s.render(&s.step_template, Some(&g.values))),
        preconditions: join(&s.preconditions),
        effects: join(&s.effects),
        question: sentence(s.render(&s.question_template, Some(&g.values))),
    }
}

/// Recover the grounded skill from a question the oracle planner wrote (inverse of the template).
pub fn match_question(lib: &Library, question: &str) -> Option<Grounded> {
    for s in &lib.skills {
        if let Some(values) = match_template(&s.question_template, &s.parameters, question.trim()) {
            return Some(Grounded { skill: s.name.clone(), values });
        }
    }
    None
}

fn match_template(template: &str, params: &[String], text: &str) -> Option<Vec<String>> {
    // Split the template into literal pieces and parameter slots; match greedily left to right.
    let mut slots: Vec<Result<String, String>> = Vec::new(); // Ok(literal) | Err(param)
    let mut rest = template;
    while let Some(i) = rest.find('<') {
        let j = rest[i..].find('>')? + i;
        slots.push(Ok(rest[..i].to_string()));
        slots.push(Err(rest[i + 1..j].to_string()));
        rest = &rest[j + 1..];
    }
    slots.push(Ok(rest.to_string()));
    let mut values: HashMap<String, String> = HashMap::new();
    let mut pos = 0usize;
    let mut k = 0;
    while k < slots.len() {
        match &slots[k] {
            Ok(lit) => {
                if !text[pos..].starts_with(lit.as_str()) {
                    return None;
                }
                pos += lit.len();
            }
            Err(p) => {
                let next_lit = match slots.get(k + 1) {
                    Some(Ok(l)) => l.clone(),
                    _ => String::new(),
                };
                let end = if next_lit.is_empty() { text.len() } else { pos + text[pos..].find(next_lit.as_str())? };
                let v = text[pos..end].trim();
                let v = v.strip_prefix("the ").unwrap_or(v).to_string();
                if let Some(prev) = values.get(p) {
                    if prev != &v {
                        return None;
                    }
                }
                values.insert(p.clone(), v);
                pos = end;
            }
        }
        k += 1;
    }
    if pos != text.len() {
        return None;
    }
    params.iter().map(|p| values.get(p).cloned()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(skill: &str) -> PlanStep {
        PlanStep {
            skill_name: skill.into(),
            description: "d".into(),
            preconditions: "p".into(),
            effects: "e".into(),
            question: "q?".into(),
        }
    }

    #[test]
    fn pick_then_place_is_valid() {
        let lib = Library::builtin();
        validate_plan(&[step("pick"), step("place")], &lib).unwrap();
        validate_plan(&[step("push"), step("pick"), step("place"), step("pick"), step("place")], &lib).unwrap();
    }

    #[test]
    fn place_before_pick_is_rejected_with_reason() {
        let lib = Library::builtin();
        let e = validate_plan(&[step("place"), step("pick")], &lib).unwrap_err();
        assert!(e.starts_with("step 1 (`place`) needs `holding(obj)`"), "{e}");
        assert!(e.contains("initial state") && e.contains("made true only by `pick`"), "{e}");
    }

    #[test]
    fn double_pick_and_double_place_are_rejected() {
        let lib = Library::builtin();
        let e = validate_plan(&[step("pick"), step("pick")], &lib).unwrap_err();
        assert!(e.starts_with("step 2 (`pick`) needs `hand_empty`") && e.contains("after step 1 `pick`"), "{e}");
        let e = validate_plan(&[step("pick"), step("place"), step("place")], &lib).unwrap_err();
        assert!(e.starts_with("step 3 (`place`) needs `holding(obj)`"), "{e}");
        let e = validate_plan(&[step("pick"), step("push")], &lib).unwrap_err();
        assert!(e.starts_with("step 2 (`push`) needs `hand_empty`"), "{e}");
    }

    #[test]
    fn unknown_skill_is_rejected() {
        let lib = Library::builtin();
        let e = validate_plan(&[step("pick"), step("throw")], &lib).unwrap_err();
        assert_eq!(e, "step 2: unknown skill `throw`; the library has only: pick, place, push");
    }

    #[test]
    fn parse_rejects_missing_question_and_wrong_types() {
        let ok = r#"{"plan":[{"skill_name":"pick","description":"d","preconditions":"p","effects":"e","question":"q?"}]}"#;
        assert_eq!(parse_plan_reply(ok).unwrap().len(), 1);
        let fenced = format!("```json\n{ok}\n```");
        assert_eq!(parse_plan_reply(&fenced).unwrap()[0].skill_name, "pick");
        let missing = r#"{"plan":[{"skill_name":"pick","description":"d","preconditions":"p","effects":"e"}]}"#;
        assert_eq!(parse_plan_reply(missing).unwrap_err(), "step 1: field `question` is missing");
        let empty = r#"{"plan":[{"skill_name":"pick","description":"d","preconditions":"p","effects":"e","question":"  "}]}"#;
        assert_eq!(parse_plan_reply(empty).unwrap_err(), "step 1: field `question` is empty");
        let num = r#"{"plan":[{"skill_name":3,"description":"d","preconditions":"p","effects":"e","question":"q"}]}"#;
        assert_eq!(parse_plan_reply(num).unwrap_err(), "step 1: field `skill_name` is not a string");
        assert!(parse_plan_reply(r#"{"plan": [ {"skill_name": "pick""#).unwrap_err().starts_with("the reply is not valid JSON"));
        assert_eq!(parse_plan_reply("[]").unwrap_err(), "the reply's root is not a JSON object {\"plan\": [...]}");
        assert!(parse_plan_reply(r#"{"plan":[]}"#).unwrap().is_empty(), "an empty plan: the task already holds");
    }

    #[test]
    fn schema_is_strict() {
        let s = plan_json_schema();
        assert_eq!(s["additionalProperties"], false);
        assert_eq!(s["properties"]["plan"]["items"]["required"].as_array().unwrap().len(), 5);
        assert_eq!(s["properties"]["plan"]["items"]["additionalProperties"], false);
    }

    fn bag_facts() -> Facts {
        toml::from_str(
            r#"
            types = { obj = ["bag"], surface = ["box", "white table"] }
            init = ["on(bag, box)", "reachable(bag)", "reachable(white table)", "clear(white table)"]
            goal = ["on(bag, white table)", "hand_empty"]
            "#,
        )
        .unwrap()
    }

    #[test]
    fn oracle_solves_pick_place_and_push_first_when_out_of_reach() {
        let lib = Library::builtin();
        let plan = solve(&lib, &bag_facts(), 6).unwrap();
        assert_eq!(
            plan,
            vec![
                Grounded { skill: "pick".into(), values: vec!["bag".into(), "box".into()] },
                Grounded { skill: "place".into(), values: vec!["bag".into(), "white table".into()] },
            ]
        );
        let mut f = bag_facts();
        f.init.retain(|a| a != "reachable(bag)");
        let plan = solve(&lib, &f, 6).unwrap();
        assert_eq!(plan.iter().map(|g| g.skill.as_str()).collect::<Vec<_>>(), vec!["push", "pick", "place"]);
        let steps: Vec<PlanStep> = plan.iter().map(|g| step_for(&lib, g)).collect();
        validate_plan(&steps, &lib).unwrap();
        assert_eq!(steps[1].question, "Has the robot successfully picked up the bag from the box and is now holding it up in its hand?");
    }

    #[test]
    fn question_round_trips_to_grounded_skill() {
        let lib = Library::builtin();
        let g = Grounded { skill: "place".into(), values: vec!["bag".into(), "white table".into()] };
        let q = step_for(&lib, &g).question;
        assert_eq!(match_question(&lib, &q), Some(g));
        assert_eq!(match_question(&lib, "Is the sky blue?"), None);
    }

    #[test]
    fn grounded_state_wildcards() {
        let mut s = State::from_literals(&[Literal::parse("holding(bag)").unwrap()]);
        assert!(s.holds(&Literal::parse("holding(any)").unwrap()));
        s.apply(&Literal::parse("not holding(any)").unwrap());
        assert!(s.holds(&Literal::parse("not holding(bag)").unwrap()));
        assert!(s.0.is_empty());
    }
}
