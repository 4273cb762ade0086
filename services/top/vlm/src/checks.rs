//! Privileged simulator checks: conditions over the sim's object states (body poses, box extents,
//! contact forces), named in the pipeline's `[task.conditions]`, that decide per skill whether it is
//! done or has failed (`[task.skill_checks]`) and that give the oracle planner the symbolic state when
//! it replans (`[task.atoms]`). They are the oracle monitor's answers and every run's ground truth.
//!
//! A condition is a string, one of:
//! - `contact(a, b)` — the summed normal force between bodies a and b is > 0.5 N;
//!   `contact(a, b) > F` — > F newtons. The pair must be one of the sim's `scene.contact_pairs`.
//! - `above(a, b, dz)` — a's bottom is more than dz metres above b's top (box half extents).
//! - `on(a, b)` — a rests on b: a's bottom within 3 cm of b's top, a's centre inside b's top face
//!   (xy, in b's yaw), a's speed < 0.1 m/s.
//! - `near_xy(a, b, d)` / `far_xy(a, b, d)` — horizontal centre distance < d / > d metres.
//! - `z_below(a, z)` / `z_above(a, z)` — a's centre height < z / > z metres.
//! - `still(a)` — a's speed < 0.05 m/s.
//! - the name of another condition of the table (no cycles);
//! - any of these preceded by `not `.
//!
//! A named condition is a list of such strings, all of which must hold.

use std::collections::BTreeMap;

/// One body of the world snapshot.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyState {
    /// The body's MJCF name.
    pub name: String,
    /// Centre position in the world frame (m).
    pub pos_in_world_m: [f64; 3],
    /// Orientation in the world frame, unit quaternion (w, x, y, z).
    pub quat_wxyz: [f64; 4],
    /// Linear velocity of the centre in the world frame (m/s).
    pub lin_vel_in_world_m_s: [f64; 3],
    /// Half sizes of the body's box (0 if none), body frame.
    pub half_extents_m: [f64; 3],
}

/// The sim's privileged state at one instant.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct World {
    /// Sim time of the snapshot (s).
    pub sim_time_s: f64,
    /// The sim's tracked bodies.
    pub bodies: Vec<BodyState>,
    /// (a, b, summed normal force N).
    pub contacts: Vec<(String, String, f64)>,
}

impl World {
    /// The tracked body named `name`.
    pub fn body(&self, name: &str) -> Option<&BodyState> {
        self.bodies.iter().find(|b| b.name == name)
    }
    /// The summed normal force between bodies `a` and `b` (N, either order); `None` when the pair is not tracked.
    pub fn contact_n(&self, a: &str, b: &str) -> Option<f64> {
        self.contacts.iter().find(|(x, y, _)| (x == a && y == b) || (x == b && y == a)).map(|c| c.2)
    }
}

/// A condition table or skill check that cannot be used; the message names the condition.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CheckError {
    /// A condition string that does not parse, or a name that is not an identifier or not in the table.
    #[error("condition `{cond}`: {message}")]
    Syntax {
        /// The condition as written.
        cond: String,
        /// What is wrong with it.
        message: String,
    },
    /// A condition names a body the sim does not track.
    #[error("condition `{cond}`: no body `{body}` in the sim's tracked bodies ({known})")]
    UnknownBody {
        /// The condition as written.
        cond: String,
        /// The unknown body.
        body: String,
        /// The tracked bodies, comma-separated.
        known: String,
    },
    /// A `contact(a, b)` whose pair is not one of the sim's `scene.contact_pairs`.
    #[error("condition `{cond}`: the pair ({a}, {b}) is not one of the sim's contact pairs ({known})")]
    UnknownPair {
        /// The condition as written.
        cond: String,
        /// The pair's first body.
        a: String,
        /// The pair's second body.
        b: String,
        /// The sim's contact pairs, comma-separated.
        known: String,
    },
    /// Named conditions that refer to each other in a cycle.
    #[error("condition `{name}` refers to itself through {path}")]
    Cycle {
        /// The condition the cycle starts at.
        name: String,
        /// The chain of names, `a → b → a`.
        path: String,
    },
    /// A skill check or atom names a condition that `[task.conditions]` does not define.
    #[error("skill check `{skill}`: `{cond}` is not a condition of [task.conditions] ({known})")]
    UnknownName {
        /// The skill (or `atom NAME`) whose check it is.
        skill: String,
        /// The unknown condition name.
        cond: String,
        /// The defined condition names, comma-separated.
        known: String,
    },
}

#[derive(Debug, Clone, PartialEq)]
enum Prim {
    Contact { a: String, b: String, min_n: f64 },
    Above { a: String, b: String, dz_m: f64 },
    On { a: String, b: String },
    OnWhole { a: String, b: String },
    NearXy { a: String, b: String, d_m: f64 },
    FarXy { a: String, b: String, d_m: f64 },
    ZBelow { a: String, z_m: f64 },
    ZAbove { a: String, z_m: f64 },
    Still { a: String },
    Named(String),
}

#[derive(Debug, Clone, PartialEq)]
struct Cond {
    negated: bool,
    prim: Prim,
    text: String,
}

fn parse_cond(text: &str) -> Result<Cond, CheckError> {
    let syn = |m: &str| CheckError::Syntax { cond: text.to_string(), message: m.to_string() };
    let t = text.trim();
    let (negated, t) = match t.strip_prefix("not ") {
        Some(r) => (true, r.trim()),
        None => (false, t),
    };
    let Some(open) = t.find('(') else {
        if t.is_empty() || !t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(syn("expected `name(args…)` or the name of a condition"));
        }
        return Ok(Cond { negated, prim: Prim::Named(t.to_string()), text: text.trim().to_string() });
    };
    let close = t.rfind(')').ok_or_else(|| syn("missing `)`"))?;
    let name = t[..open].trim();
    let args: Vec<&str> = t[open + 1..close].split(',').map(str::trim).collect();
    let tail = t[close + 1..].trim();
    let num = |s: &str| s.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| syn(&format!("`{s}` is not a number")));
    let want = |n: usize| {
        if args.len() == n && args.iter().all(|a| !a.is_empty()) {
            Ok(())
        } else {
            Err(syn(&format!("`{name}` takes {n} arguments")))
        }
    };
    let s = |i: usize| args[i].to_string();
    if name != "contact" && !tail.is_empty() {
        return Err(syn(&format!("unexpected `{tail}` after `)`")));
    }
    let prim = match name {
        "contact" => {
            want(2)?;
            let min_n = match tail.strip_prefix('>') {
                Some(v) => num(v.trim())?,
                None if tail.is_empty() => 0.5,
                None => return Err(syn("after contact(a, b) only `> NEWTONS` may follow")),
            };
            Prim::Contact { a: s(0), b: s(1), min_n }
        }
        "above" => {
            want(3)?;
            Prim::Above { a: s(0), b: s(1), dz_m: num(args[2])? }
        }
        "on" => {
            want(2)?;
            Prim::On { a: s(0), b: s(1) }
        }
        "on_whole" => {
            want(2)?;
            Prim::OnWhole { a: s(0), b: s(1) }
        }
        "near_xy" => {
            want(3)?;
            Prim::NearXy { a: s(0), b: s(1), d_m: num(args[2])? }
        }
        "far_xy" => {
            want(3)?;
            Prim::FarXy { a: s(0), b: s(1), d_m: num(args[2])? }
        }
        "z_below" => {
            want(2)?;
            Prim::ZBelow { a: s(0), z_m: num(args[1])? }
        }
        "z_above" => {
            want(2)?;
            Prim::ZAbove { a: s(0), z_m: num(args[1])? }
        }
        "still" => {
            want(1)?;
            Prim::Still { a: s(0) }
        }
        other => {
            return Err(syn(&format!(
                "unknown check `{other}` (contact, above, on, near_xy, far_xy, z_below, z_above, still, or a condition's name)"
            )))
        }
    };
    Ok(Cond { negated, prim, text: text.trim().to_string() })
}

fn yaw_of(q: &[f64; 4]) -> f64 {
    let [w, x, y, z] = *q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

fn norm3(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// `a` rests on `b`'s top face: its bottom within 3 cm of it and moving slower than 0.1 m/s.
fn rests_on(a: &BodyState, b: &BodyState) -> bool {
    (z_extent(a).0 - z_extent(b).1).abs() < 0.03 && norm3(&a.lin_vel_in_world_m_s) < 0.1
}

/// Every corner of box `a` (rotated into the world, projected on the ground) lies over `b`'s top
/// face (`b`'s half extents about its centre, in `b`'s yaw frame): the whole footprint, not the centre.
fn footprint_inside(a: &BodyState, b: &BodyState) -> bool {
    let [w, x, y, z] = a.quat_wxyz;
    // First two rows of R(q_a): world x, y of each body axis.
    let r = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
    ];
    let yaw = yaw_of(&b.quat_wxyz);
    let h = a.half_extents_m;
    (0..8).all(|k| {
        let s = [if k & 1 == 0 { -1.0 } else { 1.0 }, if k & 2 == 0 { -1.0 } else { 1.0 }, if k & 4 == 0 { -1.0 } else { 1.0 }];
        let c = |row: &[f64; 3]| (0..3).map(|i| row[i] * s[i] * h[i]).sum::<f64>();
        let (dx, dy) = (a.pos_in_world_m[0] + c(&r[0]) - b.pos_in_world_m[0], a.pos_in_world_m[1] + c(&r[1]) - b.pos_in_world_m[1]);
        let (lx, ly) = (dx * yaw.cos() + dy * yaw.sin(), -dx * yaw.sin() + dy * yaw.cos());
        lx.abs() <= b.half_extents_m[0] && ly.abs() <= b.half_extents_m[1]
    })
}

/// Height of a box body's bottom and top faces (world z), from its centre and half extents rotated
/// into the world (the vertical extent of the tilted box).
fn z_extent(b: &BodyState) -> (f64, f64) {
    let [w, x, y, z] = b.quat_wxyz;
    // Third row of the rotation matrix: world z of each body axis.
    let r = [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)];
    let h: f64 = (0..3).map(|i| r[i].abs() * b.half_extents_m[i]).sum();
    (b.pos_in_world_m[2] - h, b.pos_in_world_m[2] + h)
}

/// Named conditions, resolved and checked against the sim's bodies and pairs.
#[derive(Debug, Clone, Default)]
pub struct Conditions {
    named: BTreeMap<String, Vec<Cond>>,
}

impl Conditions {
    /// Parse `[task.conditions]`. Names must be identifiers; references must exist and not cycle.
    pub fn parse(table: &BTreeMap<String, Vec<String>>) -> Result<Conditions, CheckError> {
        let mut named = BTreeMap::new();
        for (name, list) in table {
            if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(CheckError::Syntax { cond: name.clone(), message: "a condition's name must be [A-Za-z0-9_]+".into() });
            }
            named.insert(name.clone(), list.iter().map(|c| parse_cond(c)).collect::<Result<Vec<_>, _>>()?);
        }
        let c = Conditions { named };
        for name in c.named.keys() {
            c.check_refs(name, &mut vec![name.clone()])?;
        }
        Ok(c)
    }

    fn check_refs(&self, name: &str, path: &mut Vec<String>) -> Result<(), CheckError> {
        for cond in &self.named[name] {
            if let Prim::Named(n) = &cond.prim {
                if !self.named.contains_key(n) {
                    return Err(CheckError::Syntax {
                        cond: cond.text.clone(),
                        message: format!("no condition `{n}` in [task.conditions] ({})", self.names().join(", ")),
                    });
                }
                if path.contains(n) {
                    path.push(n.clone());
                    return Err(CheckError::Cycle { name: path[0].clone(), path: path.join(" → ") });
                }
                path.push(n.clone());
                self.check_refs(n, path)?;
                path.pop();
            }
        }
        Ok(())
    }

    /// The condition names, sorted.
    pub fn names(&self) -> Vec<String> {
        self.named.keys().cloned().collect()
    }
    /// Whether a condition is named `name`.
    pub fn contains(&self, name: &str) -> bool {
        self.named.contains_key(name)
    }

    /// Every body and contact pair the conditions use exists in `world` (call once with the first
    /// snapshot: a typo is an error naming it, not a skill that never completes).
    pub fn validate_against(&self, world: &World) -> Result<(), CheckError> {
        let known = || world.bodies.iter().map(|b| b.name.as_str()).collect::<Vec<_>>().join(", ");
        let pairs = || world.contacts.iter().map(|(a, b, _)| format!("{a}–{b}")).collect::<Vec<_>>().join(", ");
        for conds in self.named.values() {
            for c in conds {
                let bodies: Vec<&String> = match &c.prim {
                    Prim::Contact { a, b, .. } => {
                        if world.contact_n(a, b).is_none() {
                            return Err(CheckError::UnknownPair { cond: c.text.clone(), a: a.clone(), b: b.clone(), known: pairs() });
                        }
                        vec![]
                    }
                    Prim::Above { a, b, .. }
                    | Prim::On { a, b }
                    | Prim::OnWhole { a, b }
                    | Prim::NearXy { a, b, .. }
                    | Prim::FarXy { a, b, .. } => vec![a, b],
                    Prim::ZBelow { a, .. } | Prim::ZAbove { a, .. } | Prim::Still { a } => vec![a],
                    Prim::Named(_) => vec![],
                };
                for b in bodies {
                    if world.body(b).is_none() {
                        return Err(CheckError::UnknownBody { cond: c.text.clone(), body: b.clone(), known: known() });
                    }
                }
            }
        }
        Ok(())
    }

    /// Whether the named condition holds in `world` (an unknown name or body is false; validate first).
    pub fn holds(&self, name: &str, world: &World) -> bool {
        self.named.get(name).is_some_and(|cs| cs.iter().all(|c| self.eval(c, world)))
    }

    /// The names of every condition that holds now.
    pub fn holding(&self, world: &World) -> Vec<String> {
        self.named.keys().filter(|n| self.holds(n, world)).cloned().collect()
    }

    fn eval(&self, c: &Cond, w: &World) -> bool {
        let v = match &c.prim {
            Prim::Named(n) => self.holds(n, w),
            Prim::Contact { a, b, min_n } => w.contact_n(a, b).is_some_and(|f| f > *min_n),
            Prim::Above { a, b, dz_m } => match (w.body(a), w.body(b)) {
                (Some(a), Some(b)) => z_extent(a).0 > z_extent(b).1 + dz_m,
                _ => false,
            },
            Prim::OnWhole { a, b } => match (w.body(a), w.body(b)) {
                (Some(a), Some(b)) => rests_on(a, b) && footprint_inside(a, b),
                _ => false,
            },
            Prim::On { a, b } => match (w.body(a), w.body(b)) {
                (Some(a), Some(b)) => {
                    let gap = z_extent(a).0 - z_extent(b).1;
                    let (dx, dy) = (a.pos_in_world_m[0] - b.pos_in_world_m[0], a.pos_in_world_m[1] - b.pos_in_world_m[1]);
                    let yaw = yaw_of(&b.quat_wxyz);
                    let (lx, ly) = (dx * yaw.cos() + dy * yaw.sin(), -dx * yaw.sin() + dy * yaw.cos());
                    gap.abs() < 0.03
                        && lx.abs() <= b.half_extents_m[0]
                        && ly.abs() <= b.half_extents_m[1]
                        && norm3(&a.lin_vel_in_world_m_s) < 0.1
                }
                _ => false,
            },
            Prim::NearXy { a, b, d_m } | Prim::FarXy { a, b, d_m } => match (w.body(a), w.body(b)) {
                (Some(x), Some(y)) => {
                    let d =
                        ((x.pos_in_world_m[0] - y.pos_in_world_m[0]).powi(2) + (x.pos_in_world_m[1] - y.pos_in_world_m[1]).powi(2)).sqrt();
                    if matches!(c.prim, Prim::NearXy { .. }) {
                        d < *d_m
                    } else {
                        d > *d_m
                    }
                }
                _ => false,
            },
            Prim::ZBelow { a, z_m } => w.body(a).is_some_and(|b| b.pos_in_world_m[2] < *z_m),
            Prim::ZAbove { a, z_m } => w.body(a).is_some_and(|b| b.pos_in_world_m[2] > *z_m),
            Prim::Still { a } => w.body(a).is_some_and(|b| norm3(&b.lin_vel_in_world_m_s) < 0.05),
        };
        v != c.negated
    }
}

/// What ground truth says about a skill now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Truth {
    /// Every done condition holds (and no failed one).
    Done,
    /// A failed condition holds.
    Failed,
    /// Neither: the skill is still running.
    NotYet,
}

impl Truth {
    /// The monitor verdict it corresponds to: `completed` | `failed` | `in_progress`.
    pub fn as_str(self) -> &'static str {
        match self {
            Truth::Done => "completed",
            Truth::Failed => "failed",
            Truth::NotYet => "in_progress",
        }
    }
}

/// Per skill: the conditions that mean done (all) and failed (any).
#[derive(Debug, Clone, Default)]
pub struct SkillChecks {
    /// The named conditions (`[task.conditions]`).
    pub conditions: Conditions,
    /// Skill → the condition names that all hold when it is done.
    pub done: BTreeMap<String, Vec<String>>,
    /// Skill → the condition names any of which means it failed.
    pub failed: BTreeMap<String, Vec<String>>,
    /// Symbolic atom (`holding(bag)`) → condition name: the state the oracle planner replans from.
    pub atoms: BTreeMap<String, String>,
}

impl SkillChecks {
    /// Checks that every name in `done`, `failed` and `atoms` is one of `conditions`.
    pub fn new(
        conditions: Conditions,
        done: BTreeMap<String, Vec<String>>,
        failed: BTreeMap<String, Vec<String>>,
        atoms: BTreeMap<String, String>,
    ) -> Result<SkillChecks, CheckError> {
        let known = conditions.names().join(", ");
        let unknown =
            |skill: &str, n: &str| CheckError::UnknownName { skill: skill.to_string(), cond: n.to_string(), known: known.clone() };
        for (skill, names) in done.iter().chain(failed.iter()) {
            if let Some(n) = names.iter().find(|n| !conditions.contains(n)) {
                return Err(unknown(skill, n));
            }
        }
        if let Some((atom, n)) = atoms.iter().find(|(_, n)| !conditions.contains(n)) {
            return Err(unknown(&format!("atom {atom}"), n));
        }
        Ok(SkillChecks { conditions, done, failed, atoms })
    }

    /// Whether `skill` has a done check configured.
    pub fn has_skill(&self, skill: &str) -> bool {
        self.done.contains_key(skill)
    }

    /// Ground truth for `skill` now; `None` when no check is configured for it.
    pub fn truth(&self, skill: &str, world: &World) -> Option<Truth> {
        let done = self.done.get(skill)?;
        let failed = self.failed.get(skill).map(|v| v.as_slice()).unwrap_or(&[]);
        Some(if failed.iter().any(|n| self.conditions.holds(n, world)) {
            Truth::Failed
        } else if done.iter().all(|n| self.conditions.holds(n, world)) {
            Truth::Done
        } else {
            Truth::NotYet
        })
    }

    /// The symbolic atoms that hold now (for the oracle planner's facts when replanning).
    pub fn atoms_now(&self, world: &World) -> Vec<String> {
        self.atoms.iter().filter(|(_, c)| self.conditions.holds(c, world)).map(|(a, _)| a.clone()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body(name: &str, pos: [f64; 3], half: [f64; 3]) -> BodyState {
        BodyState {
            name: name.into(),
            pos_in_world_m: pos,
            quat_wxyz: [1.0, 0.0, 0.0, 0.0],
            lin_vel_in_world_m_s: [0.0; 3],
            half_extents_m: half,
        }
    }

    fn world(bag_z: f64, left_n: f64, right_n: f64) -> World {
        World {
            sim_time_s: 0.0,
            bodies: vec![
                body("table_a", [0.5, 0.0, 0.35], [0.3, 0.4, 0.35]),
                body("table_b", [0.0, 1.0, 0.35], [0.3, 0.3, 0.35]),
                body("bag", [0.45, 0.0, bag_z], [0.1, 0.12, 0.08]),
                body("obstacle", [0.3, 0.0, 0.76], [0.05, 0.05, 0.06]),
            ],
            contacts: vec![
                ("left_hand".into(), "bag".into(), left_n),
                ("right_hand".into(), "bag".into(), right_n),
                ("bag".into(), "table_a".into(), 0.0),
            ],
        }
    }

    fn table(entries: &[(&str, &[&str])]) -> BTreeMap<String, Vec<String>> {
        entries.iter().map(|(k, v)| (k.to_string(), v.iter().map(|s| s.to_string()).collect())).collect()
    }

    fn checks() -> SkillChecks {
        let c = Conditions::parse(&table(&[
            ("held", &["contact(left_hand, bag) > 2", "contact(right_hand, bag) > 2"]),
            ("lifted", &["held", "above(bag, table_a, 0.03)"]),
            ("on_a", &["on(bag, table_a)"]),
            ("dropped", &["z_below(bag, 0.3)"]),
            ("clear", &["far_xy(obstacle, bag, 0.25)"]),
        ]))
        .unwrap();
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let done = [("pick".to_string(), s(&["lifted"])), ("push".to_string(), s(&["clear"]))].into_iter().collect();
        let failed = [("pick".to_string(), s(&["dropped"]))].into_iter().collect();
        let atoms =
            [("holding(bag)".to_string(), "held".to_string()), ("on(bag, table_a)".to_string(), "on_a".to_string())].into_iter().collect();
        SkillChecks::new(c, done, failed, atoms).unwrap()
    }

    #[test]
    fn pick_truth_follows_height_and_contacts() {
        let k = checks();
        // Resting on table A (top at 0.70): bottom 0.70.
        let rest = world(0.78, 0.0, 0.0);
        assert_eq!(k.truth("pick", &rest), Some(Truth::NotYet));
        assert!(k.conditions.holds("on_a", &rest));
        assert_eq!(k.atoms_now(&rest), vec!["on(bag, table_a)".to_string()]);
        // Squeezed but not lifted (1 cm): not yet.
        assert_eq!(k.truth("pick", &world(0.79, 5.0, 5.0)), Some(Truth::NotYet));
        // Lifted 5 cm with both palms pressing: done.
        let up = world(0.83, 5.0, 5.0);
        assert_eq!(k.truth("pick", &up), Some(Truth::Done));
        assert_eq!(k.atoms_now(&up), vec!["holding(bag)".to_string()]);
        // Lifted with one hand only: not held.
        assert_eq!(k.truth("pick", &world(0.83, 5.0, 1.0)), Some(Truth::NotYet));
        // On the floor: failed, whatever else.
        assert_eq!(k.truth("pick", &world(0.08, 5.0, 5.0)), Some(Truth::Failed));
        assert_eq!(k.truth("place", &up), None);
        assert_eq!(k.truth("push", &up), Some(Truth::NotYet));
    }

    #[test]
    fn on_whole_needs_the_whole_footprint_over_the_top_face_not_only_the_centre() {
        let c = Conditions::parse(&table(&[("centre", &["on(bag, table_a)"]), ("whole", &["on_whole(bag, table_a)"])])).unwrap();
        // Table A spans x 0.2…0.8; the bag is 0.2 long. Centre at 0.75: its front 5 cm overhang.
        let mut w = world(0.78, 0.0, 0.0);
        w.bodies[2].pos_in_world_m[0] = 0.75;
        assert!(c.holds("centre", &w) && !c.holds("whole", &w));
        w.bodies[2].pos_in_world_m[0] = 0.65;
        assert!(c.holds("centre", &w) && c.holds("whole", &w));
        // Turned 90° about z: now 0.24 along x, so its corner reaches 0.77 — still over; at 0.7, not.
        let (sh, ch) = (std::f64::consts::FRAC_PI_4.sin(), std::f64::consts::FRAC_PI_4.cos());
        w.bodies[2].quat_wxyz = [ch, 0.0, 0.0, sh];
        assert!(c.holds("whole", &w));
        w.bodies[2].pos_in_world_m[0] = 0.7;
        assert!(c.holds("centre", &w) && !c.holds("whole", &w));
        // Moving: not resting.
        w.bodies[2].pos_in_world_m[0] = 0.5;
        w.bodies[2].lin_vel_in_world_m_s = [0.3, 0.0, 0.0];
        assert!(!c.holds("whole", &w));
    }

    #[test]
    fn tilted_box_extent_and_on_top_face() {
        let mut b = body("b", [0.0, 0.0, 1.0], [0.1, 0.1, 0.05]);
        assert!((z_extent(&b).0 - 0.95).abs() < 1e-12);
        // 90° about x: y half extent becomes vertical.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        b.quat_wxyz = [h, h, 0.0, 0.0];
        assert!((z_extent(&b).0 - 0.9).abs() < 1e-12);
        let mut w = world(0.78, 0.0, 0.0);
        assert!(Conditions::parse(&table(&[("x", &["on(bag, table_a)"])])).unwrap().holds("x", &w));
        w.bodies[2].pos_in_world_m[0] = 0.85; // past table A's edge (0.8)
        assert!(!Conditions::parse(&table(&[("x", &["on(bag, table_a)"])])).unwrap().holds("x", &w));
    }

    #[test]
    fn errors_name_what_is_wrong() {
        let e = Conditions::parse(&table(&[("x", &["hover(bag)"])])).unwrap_err().to_string();
        assert!(e.contains("hover") && e.contains("unknown check"), "{e}");
        let e = Conditions::parse(&table(&[("x", &["above(bag, table_a)"])])).unwrap_err().to_string();
        assert!(e.contains("takes 3 arguments"), "{e}");
        let e = Conditions::parse(&table(&[("x", &["above(bag, table_a, high)"])])).unwrap_err().to_string();
        assert!(e.contains("`high` is not a number"), "{e}");
        let e = Conditions::parse(&table(&[("x", &["y"]), ("y", &["x"])])).unwrap_err().to_string();
        assert!(e.contains("refers to itself") && e.contains("x → y → x"), "{e}");
        let e = Conditions::parse(&table(&[("x", &["nope"])])).unwrap_err().to_string();
        assert!(e.contains("no condition `nope`"), "{e}");
        let c = Conditions::parse(&table(&[("x", &["on(bag, tabel_b)"]), ("y", &["contact(left_hand, obstacle)"])])).unwrap();
        let w = world(0.78, 0.0, 0.0);
        let e = c.validate_against(&w).unwrap_err().to_string();
        assert!(e.contains("no body `tabel_b`") && e.contains("table_b"), "{e}");
        let c = Conditions::parse(&table(&[("y", &["contact(left_hand, obstacle)"])])).unwrap();
        let e = c.validate_against(&w).unwrap_err().to_string();
        assert!(e.contains("(left_hand, obstacle) is not one of the sim's contact pairs"), "{e}");
        let e = SkillChecks::new(
            Conditions::default(),
            [("pick".into(), vec!["held".into()])].into_iter().collect(),
            BTreeMap::new(),
            BTreeMap::new(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("skill check `pick`") && e.contains("`held`"), "{e}");
    }
}
