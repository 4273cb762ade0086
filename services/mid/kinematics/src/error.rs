//! One error type for model loading, FK, joint maps, keypoints and IK; every variant names the file,
//! element, body, joint or attribute that is wrong.
use std::path::PathBuf;

/// Where in an MJCF file something was found: file and 1-based line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    pub file: PathBuf,
    pub line: u32,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.file.display(), self.line)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum KinError {
    #[error("{}: cannot read MJCF: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not well-formed XML: {detail}", path.display())]
    Xml { path: PathBuf, detail: String },
    /// An attribute whose value cannot be used (not a number, wrong count, unknown keyword, ...).
    /// `element` is the tag with its name, as written: `joint name="left_knee_joint"`.
    #[error("{at}: <{element}> attribute {attribute}=\"{value}\": {reason}")]
    Attribute { at: Location, element: String, attribute: &'static str, value: String, reason: String },
    /// A construct MuJoCo accepts but this crate does not implement (its FK would differ from MuJoCo's).
    #[error("{at}: <{element}>: {what} is not supported by rt-kinematics")]
    Unsupported { at: Location, element: String, what: String },
    /// A structurally invalid model (no worldbody, duplicate names, unknown default class, ...).
    #[error("{at}: {what}")]
    Invalid { at: Location, what: String },
    #[error("unknown joint '{name}' in model {}; its joints are: {known}", model.display())]
    UnknownJoint { name: String, model: PathBuf, known: String },
    #[error("unknown body or site '{name}' in model {}; its bodies are: {known}", model.display())]
    UnknownBody { name: String, model: PathBuf, known: String },
    #[error("joint '{name}' is listed twice")]
    DuplicateJoint { name: String },
    #[error("joint '{name}' is a {kind} joint; {need}")]
    JointKind { name: String, kind: &'static str, need: &'static str },
    #[error("{what} has {got} values, expected {expected}")]
    Length { what: &'static str, got: usize, expected: usize },
    #[error("{what} is not finite")]
    NonFinite { what: String },
    #[error("kinematic chain: {what}")]
    Chain { what: String },
}
