//! The skill library (`config/skills/library.toml`): the paper's PDDL-like skill descriptions, validated on
//! load, plus the predicate literals the plan validator and the oracle backend reason with.

use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// The wildcard argument: `not holding(any)` = no instance of `holding` is true.
pub const ANY: &str = "any";

/// A skill library that cannot be used; the message names the file (and the skill).
#[derive(Debug, thiserror::Error)]
pub enum LibraryError {
    /// The file could not be read.
    #[error("skill library {path}: cannot read: {source}")]
    Read {
        /// The library file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not valid TOML, or a key the schema does not have.
    #[error("skill library {path}: {message}")]
    Parse {
        /// The library file.
        path: PathBuf,
        /// The TOML parser's message.
        message: String,
    },
    /// One skill's entry is invalid (name, description, effects, questions, predicates, `<param>`s).
    #[error("skill library {path}: skill `{skill}`: {message}")]
    Skill {
        /// The library file.
        path: PathBuf,
        /// The skill's name.
        skill: String,
        /// What is wrong with it.
        message: String,
    },
    /// The library as a whole is invalid (no skills, a bad `[initial] assume`).
    #[error("skill library {path}: {message}")]
    Invalid {
        /// The library file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// `name(arg, …)` or `not name(arg, …)`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Literal {
    /// False for `not name(…)`.
    pub positive: bool,
    /// The predicate's name (`holding`, `on`, ...).
    pub name: String,
    /// Its arguments: parameter names, constants or [`ANY`]; empty for a 0-ary predicate.
    pub args: Vec<String>,
}

impl Literal {
    /// Parses `name`, `name(a, b)` or `not name(a, b)`; the error text names the predicate.
    pub fn parse(s: &str) -> Result<Literal, String> {
        let s = s.trim();
        let (positive, rest) = match s.strip_prefix("not ") {
            Some(r) => (false, r.trim()),
            None => (true, s),
        };
        let (name, args) = match rest.find('(') {
            None => (rest, Vec::new()),
            Some(i) => {
                let inner = rest[i + 1..].strip_suffix(')').ok_or_else(|| format!("predicate `{s}`: missing closing `)`"))?;
                let args: Vec<String> = inner.split(',').map(|a| a.trim().to_string()).collect();
                if args.iter().any(|a| a.is_empty()) {
                    return Err(format!("predicate `{s}`: empty argument"));
                }
                (rest[..i].trim(), args)
            }
        };
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(format!("predicate `{s}`: name must be [A-Za-z0-9_]+"));
        }
        Ok(Literal { positive, name: name.to_string(), args })
    }

    /// Replace parameter names by their values (others, e.g. constants and `any`, stay).
    pub fn ground(&self, params: &[String], values: &[String]) -> Literal {
        let args = self
            .args
            .iter()
            .map(|a| match params.iter().position(|p| p == a) {
                Some(i) => values[i].clone(),
                None => a.clone(),
            })
            .collect();
        Literal { positive: self.positive, name: self.name.clone(), args }
    }

    /// The same literal with the opposite sign.
    pub fn negated(&self) -> Literal {
        Literal { positive: !self.positive, ..self.clone() }
    }
}

impl fmt::Display for Literal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if !self.positive {
            write!(f, "not ")?;
        }
        write!(f, "{}", self.name)?;
        if !self.args.is_empty() {
            write!(f, "({})", self.args.join(", "))?;
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCondition {
    text: String,
    #[serde(default)]
    pred: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSkill {
    name: String,
    description: String,
    #[serde(default)]
    parameters: Vec<String>,
    preconditions: Vec<RawCondition>,
    effects: Vec<RawCondition>,
    example_questions: Vec<String>,
    step_template: String,
    question_template: String,
    #[serde(default)]
    failure: Vec<RawCondition>,
}

#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawInitial {
    #[serde(default)]
    assume: Vec<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLibrary {
    #[serde(default)]
    initial: RawInitial,
    skill: Vec<RawSkill>,
}

/// A precondition, effect or failure state: the sentence the VLM reads and, optionally, its predicate.
#[derive(Debug, Clone)]
pub struct Condition {
    /// The sentence shown to the VLM (`<param>` names a parameter).
    pub text: String,
    /// The predicate the plan validator and the oracle use; `None` for text-only conditions.
    pub pred: Option<Literal>,
}

/// One skill of the library, as the planner and monitor are told about it.
#[derive(Debug, Clone)]
pub struct Skill {
    /// One word (`pick`, `place`, `push`): the plan's `skill` field.
    pub name: String,
    /// One sentence on what it does.
    pub description: String,
    /// Parameter names (`obj`, `surface`), in argument order.
    pub parameters: Vec<String>,
    /// What must hold before it runs.
    pub preconditions: Vec<Condition>,
    /// What holds after it succeeded.
    pub effects: Vec<Condition>,
    /// Example verification questions (at least one).
    pub example_questions: Vec<String>,
    /// The step description the oracle planner writes (`<param>`s filled in).
    pub step_template: String,
    /// The verification question the oracle planner writes (`<param>`s filled in).
    pub question_template: String,
    /// States in which the skill has failed (the oracle monitor answers `failed`).
    pub failure: Vec<Condition>,
}

impl Skill {
    /// `text` with `<param>` replaced by `the <value>` (or `<param>` kept when no values are given).
    pub fn render(&self, text: &str, values: Option<&[String]>) -> String {
        let mut out = text.to_string();
        if let Some(values) = values {
            for (p, v) in self.parameters.iter().zip(values) {
                out = out.replace(&format!("<{p}>"), &format!("the {v}"));
            }
        }
        out
    }
}

/// The skill library: every skill the planner may use and what holds before the first step.
#[derive(Debug, Clone)]
pub struct Library {
    /// The file it was loaded from.
    pub path: PathBuf,
    /// The skills, in file order.
    pub skills: Vec<Skill>,
    /// What holds before the first step unless the scene facts say otherwise.
    pub assume: Vec<Literal>,
}

impl Library {
    /// Reads and validates the library at `path`.
    pub fn load(path: &Path) -> Result<Library, LibraryError> {
        let text = std::fs::read_to_string(path).map_err(|source| LibraryError::Read { path: path.to_path_buf(), source })?;
        Library::parse(&text, path)
    }

    /// The library shipped in the repository (compiled in, for tests and benches).
    pub fn builtin() -> Library {
        Library::parse(include_str!("../../../../config/skills/library.toml"), Path::new("config/skills/library.toml"))
            .expect("config/skills/library.toml is valid (unit-tested)")
    }

    /// Parses and validates library TOML; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Library, LibraryError> {
        let p = || path.to_path_buf();
        let raw: RawLibrary = toml::from_str(text).map_err(|e| LibraryError::Parse { path: p(), message: e.to_string() })?;
        if raw.skill.is_empty() {
            return Err(LibraryError::Invalid { path: p(), message: "no [[skill]] entries".into() });
        }
        let assume = raw
            .initial
            .assume
            .iter()
            .map(|s| Literal::parse(s))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|m| LibraryError::Invalid { path: p(), message: format!("[initial] assume: {m}") })?;
        let mut skills: Vec<Skill> = Vec::new();
        for rs in raw.skill {
            let err = |message: String| LibraryError::Skill { path: p(), skill: rs.name.clone(), message };
            if rs.name.trim().is_empty() || rs.name.contains(char::is_whitespace) {
                return Err(err("name must be one non-empty word".into()));
            }
            if skills.iter().any(|s| s.name == rs.name) {
                return Err(err("defined twice".into()));
            }
            if rs.description.trim().is_empty() {
                return Err(err("empty description".into()));
            }
            if rs.effects.is_empty() {
                return Err(err("no effects".into()));
            }
            if rs.example_questions.is_empty() || rs.example_questions.iter().any(|q| q.trim().is_empty()) {
                return Err(err("needs at least one non-empty example question".into()));
            }
            let conv = |field: &str, list: &[RawCondition]| -> Result<Vec<Condition>, LibraryError> {
                list.iter()
                    .enumerate()
                    .map(|(i, c)| {
                        if c.text.trim().is_empty() {
                            return Err(err(format!("{field}[{i}]: empty text")));
                        }
                        let pred = match &c.pred {
                            None => None,
                            Some(s) => {
                                let l = Literal::parse(s).map_err(|m| err(format!("{field}[{i}]: {m}")))?;
                                Some(l)
                            }
                        };
                        Ok(Condition { text: c.text.clone(), pred })
                    })
                    .collect()
            };
            let skill = Skill {
                preconditions: conv("preconditions", &rs.preconditions)?,
                effects: conv("effects", &rs.effects)?,
                failure: conv("failure", &rs.failure)?,
                name: rs.name.clone(),
                description: rs.description.clone(),
                parameters: rs.parameters.clone(),
                example_questions: rs.example_questions.clone(),
                step_template: rs.step_template.clone(),
                question_template: rs.question_template.clone(),
            };
            // Every `<param>` in a text must be a declared parameter.
            let texts = skill
                .preconditions
                .iter()
                .chain(&skill.effects)
                .chain(&skill.failure)
                .map(|c| c.text.as_str())
                .chain([skill.question_template.as_str(), skill.step_template.as_str()]);
            for t in texts {
                for piece in t.split('<').skip(1) {
                    let name = piece.split('>').next().unwrap_or("");
                    if !skill.parameters.iter().any(|p| p == name) {
                        return Err(err(format!("text `{t}` names `<{name}>`, not a parameter")));
                    }
                }
            }
            skills.push(skill);
        }
        Ok(Library { path: path.to_path_buf(), skills, assume })
    }

    /// The skill named `name`.
    pub fn get(&self, name: &str) -> Option<&Skill> {
        self.skills.iter().find(|s| s.name == name)
    }

    /// The skill names, in file order.
    pub fn names(&self) -> Vec<&str> {
        self.skills.iter().map(|s| s.name.as_str()).collect()
    }

    /// Skills whose effects make a literal with this name and sign true.
    pub fn providers(&self, name: &str, positive: bool) -> Vec<&str> {
        self.skills
            .iter()
            .filter(|s| s.effects.iter().any(|e| e.pred.as_ref().is_some_and(|l| l.name == name && l.positive == positive)))
            .map(|s| s.name.as_str())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_library_loads_with_three_skills() {
        let lib = Library::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/skills/library.toml")).unwrap();
        assert_eq!(lib.names(), vec!["pick", "place", "push"]);
        let pick = lib.get("pick").unwrap();
        assert_eq!(pick.parameters, vec!["obj", "surface"]);
        assert_eq!(pick.preconditions.len(), 4);
        assert_eq!(pick.effects[0].pred.as_ref().unwrap().to_string(), "holding(obj)");
        assert_eq!(lib.providers("holding", true), vec!["pick"]);
        assert_eq!(lib.assume.len(), 2);
    }

    #[test]
    fn literal_parse_and_display() {
        let l = Literal::parse("not on(obj, white table)").unwrap();
        assert!(!l.positive);
        assert_eq!(l.args, vec!["obj", "white table"]);
        assert_eq!(l.to_string(), "not on(obj, white table)");
        assert!(Literal::parse("on(obj").is_err());
        assert!(Literal::parse("on(obj,)").is_err());
        assert!(Literal::parse("bad name").is_err());
    }

    #[test]
    fn unknown_field_names_file() {
        let t = "[[skill]]\nname='pick'\ndescription='d'\npreconditions=[]\neffects=[{text='x'}]\nexample_questions=['q?']\nstep_template='s'\nquestion_template='q'\ncolour='red'\n";
        let e = Library::parse(t, Path::new("lib.toml")).unwrap_err().to_string();
        assert!(e.contains("lib.toml") && e.contains("colour"), "{e}");
    }

    #[test]
    fn errors_name_the_skill() {
        let t = "[[skill]]\nname='pick'\ndescription='d'\npreconditions=[]\neffects=[{text='x', pred='on(a'}]\nexample_questions=['q?']\nstep_template='s'\nquestion_template='q'\n";
        let e = Library::parse(t, Path::new("lib.toml")).unwrap_err().to_string();
        assert!(e.contains("lib.toml") && e.contains("skill `pick`") && e.contains("effects[0]"), "{e}");
        let t = "[[skill]]\nname='pick'\ndescription='d'\nparameters=['obj']\npreconditions=[{text='<thing> is here'}]\neffects=[{text='x'}]\nexample_questions=['q?']\nstep_template='s'\nquestion_template='q'\n";
        let e = Library::parse(t, Path::new("lib.toml")).unwrap_err().to_string();
        assert!(e.contains("`<thing>`"), "{e}");
        let t = "[[skill]]\nname='pick'\ndescription='d'\npreconditions=[]\neffects=[{text='x'}]\nexample_questions=[]\nstep_template='s'\nquestion_template='q'\n";
        let e = Library::parse(t, Path::new("lib.toml")).unwrap_err().to_string();
        assert!(e.contains("example question"), "{e}");
    }
}
