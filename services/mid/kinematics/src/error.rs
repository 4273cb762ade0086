//! One error type for model loading, FK, joint maps, keypoints and IK; every variant names the file,
//! element, body, joint or attribute that is wrong.
use std::path::PathBuf;

/// Where in an MJCF file something was found: file and 1-based line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// The MJCF file (the top-level file or an `<include>`d one).
    pub file: PathBuf,
    /// 1-based line number in `file`.
    pub line: u32,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.file.display(), self.line)
    }
}

/// What went wrong in rt-kinematics; the message names the file, element, joint or value at fault.
#[derive(Debug, thiserror::Error)]
pub enum KinError {
    /// An MJCF file could not be read.
    #[error("{}: cannot read MJCF: {source}", path.display())]
    Io {
        /// The file that could not be read.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// An MJCF file is not well-formed XML.
    #[error("{}: not well-formed XML: {detail}", path.display())]
    Xml {
        /// The file.
        path: PathBuf,
        /// The XML parser's message (with line and column), or what is wrong with the `<include>` structure.
        detail: String,
    },
    /// An attribute whose value cannot be used (not a number, wrong count, unknown keyword, ...).
    /// `element` is the tag with its name, as written: `joint name="left_knee_joint"`.
    #[error("{at}: <{element}> attribute {attribute}=\"{value}\": {reason}")]
    Attribute {
        /// Where the element is.
        at: Location,
        /// The element's tag with its name, as written.
        element: String,
        /// The attribute's name.
        attribute: &'static str,
        /// The attribute's value, as written.
        value: String,
        /// Why the value cannot be used.
        reason: String,
    },
    /// A construct MuJoCo accepts but this crate does not implement (its FK would differ from MuJoCo's).
    #[error("{at}: <{element}>: {what} is not supported by rt-kinematics")]
    Unsupported {
        /// Where the element is.
        at: Location,
        /// The element's tag with its name, as written.
        element: String,
        /// The construct that is not supported.
        what: String,
    },
    /// A structurally invalid model (no worldbody, duplicate names, unknown default class, ...).
    #[error("{at}: {what}")]
    Invalid {
        /// Where the problem is.
        at: Location,
        /// What is invalid.
        what: String,
    },
    /// A joint name the model does not have.
    #[error("unknown joint '{name}' in model {}; its joints are: {known}", model.display())]
    UnknownJoint {
        /// The name asked for.
        name: String,
        /// The model's MJCF file.
        model: PathBuf,
        /// The model's named joints, comma-separated.
        known: String,
    },
    /// A body or site name the model does not have.
    #[error("unknown body or site '{name}' in model {}; its bodies are: {known}", model.display())]
    UnknownBody {
        /// The name asked for.
        name: String,
        /// The model's MJCF file.
        model: PathBuf,
        /// The model's named bodies, comma-separated.
        known: String,
    },
    /// A joint list (joint map, IK chain) names the same joint twice.
    #[error("joint '{name}' is listed twice")]
    DuplicateJoint {
        /// The joint listed twice.
        name: String,
    },
    /// A joint of a kind the operation cannot use (e.g. a free joint in a robot-order joint map).
    #[error("joint '{name}' is a {kind} joint; {need}")]
    JointKind {
        /// The joint.
        name: String,
        /// Its kind: `free`, `ball`, `slide` or `hinge`.
        kind: &'static str,
        /// What the operation needs instead.
        need: &'static str,
    },
    /// A slice of the wrong length.
    #[error("{what} has {got} values, expected {expected}")]
    Length {
        /// What the slice is (`seed qpos`, `robot-order q`, ...).
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length needed.
        expected: usize,
    },
    /// An input or result with a NaN or infinite value (also: IK diverged).
    #[error("{what} is not finite")]
    NonFinite {
        /// The value.
        what: String,
    },
    /// An IK chain that does not connect its joints, end-effector and target frame.
    #[error("kinematic chain: {what}")]
    Chain {
        /// What is wrong with the chain.
        what: String,
    },
}
