//! MJCF → [`Model`]: the body tree, joints and sites, with `<include>`, `<default>` classes
//! (`class`/`childclass`), `<frame>` and `<compiler angle eulerseq autolimits>`.
//!
//! Only what determines body, joint and site frames is read; geoms, inertials, actuators and the rest are
//! skipped. Constructs that would move body frames in ways this crate does not reproduce (`fusestatic`,
//! `alignfree`/free-joint `align`, `<replicate>`, `<attach>`, `<composite>`, `<flexcomp>`, site `fromto`)
//! are rejected with [`KinError::Unsupported`] rather than silently giving a different FK than MuJoCo.
use crate::error::{KinError, Location};
use crate::math::{self, Quat, Vec3, QUAT_IDENTITY};
use crate::{Body, Joint, JointKind, Model, Site};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// Nested `<include>` deeper than this is taken for a cycle.
const MAX_INCLUDE_DEPTH: usize = 32;

/// An element of the MJCF with its includes spliced in, remembering the file and line it came from.
#[derive(Debug)]
struct Elem {
    tag: String,
    attrs: Vec<(String, String)>,
    children: Vec<Elem>,
    file: Rc<PathBuf>,
    line: u32,
}

impl Elem {
    fn attr(&self, name: &str) -> Option<&str> {
        self.attrs.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
    }
    fn at(&self) -> Location {
        Location { file: (*self.file).clone(), line: self.line }
    }
    /// `tag name="..."` (or the bare tag of an unnamed element), for error messages.
    fn describe(&self) -> String {
        match self.attr("name") {
            Some(n) => format!("{} name=\"{n}\"", self.tag),
            None => self.tag.clone(),
        }
    }
    fn unsupported(&self, what: impl Into<String>) -> KinError {
        KinError::Unsupported { at: self.at(), element: self.describe(), what: what.into() }
    }
    fn bad_attr(&self, attribute: &'static str, value: &str, reason: impl Into<String>) -> KinError {
        KinError::Attribute { at: self.at(), element: self.describe(), attribute, value: value.into(), reason: reason.into() }
    }
    fn invalid(&self, what: impl Into<String>) -> KinError {
        KinError::Invalid { at: self.at(), what: what.into() }
    }
}

fn read_file(path: &Path, depth: usize) -> Result<Elem, KinError> {
    if depth > MAX_INCLUDE_DEPTH {
        return Err(KinError::Xml { path: path.into(), detail: format!("<include> nested deeper than {MAX_INCLUDE_DEPTH} (a cycle?)") });
    }
    let text = std::fs::read_to_string(path).map_err(|source| KinError::Io { path: path.into(), source })?;
    let doc = roxmltree::Document::parse(&text).map_err(|e| KinError::Xml { path: path.into(), detail: e.to_string() })?;
    let file = Rc::new(path.to_path_buf());
    let mut out = convert(&doc, doc.root_element(), &file, depth)?;
    match out.len() {
        1 => Ok(out.remove(0)),
        _ => Err(KinError::Xml { path: path.into(), detail: "the root element may not be an <include>".into() }),
    }
}

/// Converts `node` to owned elements; an `<include file>` becomes the children of the included file's root.
fn convert(doc: &roxmltree::Document, node: roxmltree::Node, file: &Rc<PathBuf>, depth: usize) -> Result<Vec<Elem>, KinError> {
    let tag = node.tag_name().name().to_string();
    let line = doc.text_pos_at(node.range().start).row;
    let attrs: Vec<(String, String)> = node.attributes().map(|a| (a.name().to_string(), a.value().to_string())).collect();
    if tag == "include" {
        let Some((_, rel)) = attrs.iter().find(|(k, _)| k == "file") else {
            return Err(KinError::Invalid {
                at: Location { file: (**file).clone(), line },
                what: "<include> without a file attribute".into(),
            });
        };
        // Relative to the including file's folder (for one level of include, the main file's: MuJoCo's rule).
        let dir = file.parent().unwrap_or(Path::new("."));
        let path = dir.join(rel);
        if !path.exists() {
            return Err(KinError::Io {
                path: path.clone(),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!("included from {}:{line} (<include file=\"{rel}\">)", file.display()),
                ),
            });
        }
        let root = read_file(&path, depth + 1)?;
        return Ok(root.children);
    }
    let mut children = Vec::new();
    for c in node.children().filter(|c| c.is_element()) {
        children.extend(convert(doc, c, file, depth)?);
    }
    Ok(vec![Elem { tag, attrs, children, file: file.clone(), line }])
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum AngleUnit {
    Degree,
    Radian,
}

#[derive(Debug, Clone)]
struct Compiler {
    angle: AngleUnit,
    /// Three of `xyzXYZ`: lowercase = rotating (intrinsic) axes, uppercase = fixed (extrinsic).
    eulerseq: [u8; 3],
    autolimits: bool,
}

impl Compiler {
    fn to_rad(&self, v: f64) -> f64 {
        match self.angle {
            AngleUnit::Degree => v.to_radians(),
            AngleUnit::Radian => v,
        }
    }
}

/// `<default>` classes: per class its parent and, per element tag, the attributes it sets.
struct Defaults {
    classes: HashMap<String, (Option<String>, TagAttrs)>,
}

/// Per element tag, the attributes a default class sets.
type TagAttrs = HashMap<String, Vec<(String, String)>>;

impl Defaults {
    fn lookup(&self, class: &str, tag: &str, attr: &str) -> Option<&str> {
        let mut c = Some(class);
        while let Some(name) = c {
            let (parent, tags) = self.classes.get(name)?;
            if let Some(v) = tags.get(tag).and_then(|a| a.iter().find(|(k, _)| k == attr)) {
                return Some(v.1.as_str());
            }
            c = parent.as_deref();
        }
        None
    }
}

/// An element's attribute: its own value, else its default class's (inherited up the class tree).
struct Resolved<'a> {
    elem: &'a Elem,
    /// `None` for elements that take no defaults (`<body>`, `<freejoint>`).
    class: Option<&'a str>,
    defaults: &'a Defaults,
}

impl<'a> Resolved<'a> {
    fn get(&self, attr: &str) -> Option<&'a str> {
        self.elem.attr(attr).or_else(|| self.defaults.lookup(self.class?, &self.elem.tag, attr))
    }
    fn floats<const N: usize>(&self, attr: &'static str) -> Result<Option<[f64; N]>, KinError> {
        match self.get(attr) {
            None => Ok(None),
            Some(v) => parse_floats::<N>(self.elem, attr, v).map(Some),
        }
    }
}

fn parse_floats<const N: usize>(e: &Elem, attr: &'static str, v: &str) -> Result<[f64; N], KinError> {
    let mut out = [0.0; N];
    let mut n = 0;
    for tok in v.split_whitespace() {
        if n == N {
            return Err(e.bad_attr(attr, v, format!("expected {N} numbers, found more")));
        }
        out[n] = tok.parse::<f64>().map_err(|_| e.bad_attr(attr, v, format!("'{tok}' is not a number")))?;
        if !out[n].is_finite() {
            return Err(e.bad_attr(attr, v, format!("'{tok}' is not finite")));
        }
        n += 1;
    }
    if n != N {
        return Err(e.bad_attr(attr, v, format!("expected {N} numbers, found {n}")));
    }
    Ok(out)
}

fn parse_bool(e: &Elem, attr: &'static str, v: &str) -> Result<bool, KinError> {
    match v {
        "true" => Ok(true),
        "false" => Ok(false),
        _ => Err(e.bad_attr(attr, v, "expected true or false")),
    }
}

/// A frame's orientation from whichever of `quat`, `axisangle`, `euler`, `xyaxes`, `zaxis` is given
/// (at most one, as MuJoCo requires), converted the way MuJoCo's compiler does.
fn orientation(r: &Resolved, comp: &Compiler) -> Result<Quat, KinError> {
    const KEYS: [&str; 5] = ["quat", "axisangle", "euler", "xyaxes", "zaxis"];
    let given: Vec<&str> = KEYS.iter().copied().filter(|k| r.get(k).is_some()).collect();
    if given.len() > 1 {
        return Err(r.elem.invalid(format!("<{}> gives more than one orientation ({})", r.elem.tag, given.join(", "))));
    }
    let e = r.elem;
    let Some(&key) = given.first() else { return Ok(QUAT_IDENTITY) };
    let raw = r.get(key).unwrap_or_default();
    let mut q = match key {
        "quat" => {
            let q = r.floats::<4>("quat")?.unwrap_or(QUAT_IDENTITY);
            if math::norm(&[q[1], q[2], q[3]]) == 0.0 && q[0] == 0.0 {
                return Err(e.bad_attr("quat", raw, "zero quaternion"));
            }
            q
        }
        "axisangle" => {
            let a = r.floats::<4>("axisangle")?.unwrap_or_default();
            let mut axis = [a[0], a[1], a[2]];
            let n = math::norm(&axis);
            if n < 1e-15 {
                return Err(e.bad_attr("axisangle", raw, "zero-length axis"));
            }
            axis.iter_mut().for_each(|v| *v /= n);
            math::axis_angle_quat(&axis, comp.to_rad(a[3]))
        }
        "euler" => {
            let a = r.floats::<3>("euler")?.unwrap_or_default();
            let mut q = QUAT_IDENTITY;
            for (i, &c) in comp.eulerseq.iter().enumerate() {
                let axis = match c.to_ascii_lowercase() {
                    b'x' => [1.0, 0.0, 0.0],
                    b'y' => [0.0, 1.0, 0.0],
                    _ => [0.0, 0.0, 1.0],
                };
                let (s, co) = (comp.to_rad(a[i]) * 0.5).sin_cos();
                let t = [co, axis[0] * s, axis[1] * s, axis[2] * s];
                q = if c.is_ascii_lowercase() { math::mul_quat(&q, &t) } else { math::mul_quat(&t, &q) };
            }
            q
        }
        "xyaxes" => {
            let a = r.floats::<6>("xyaxes")?.unwrap_or_default();
            let mut x = [a[0], a[1], a[2]];
            let nx = math::norm(&x);
            if nx < 1e-15 {
                return Err(e.bad_attr("xyaxes", raw, "zero-length x axis"));
            }
            x.iter_mut().for_each(|v| *v /= nx);
            let mut y = [a[3], a[4], a[5]];
            let d = x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
            for i in 0..3 {
                y[i] -= d * x[i];
            }
            let ny = math::norm(&y);
            if ny < 1e-15 {
                return Err(e.bad_attr("xyaxes", raw, "y axis parallel to x axis"));
            }
            y.iter_mut().for_each(|v| *v /= ny);
            let z = math::cross(&x, &y);
            // Columns x, y, z.
            math::mat_to_quat(&[x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]])
        }
        _ => {
            let mut z = r.floats::<3>("zaxis")?.unwrap_or_default();
            let n = math::norm(&z);
            if n < 1e-15 {
                return Err(e.bad_attr("zaxis", raw, "zero-length axis"));
            }
            z.iter_mut().for_each(|v| *v /= n);
            // Minimal rotation taking (0,0,1) to z (mjuu_z2quat).
            let mut axis = math::cross(&[0.0, 0.0, 1.0], &z);
            let s = math::norm(&axis);
            if s < 1e-10 {
                axis = [1.0, 0.0, 0.0];
            } else {
                axis.iter_mut().for_each(|v| *v /= s);
            }
            let ang = s.atan2(z[2]);
            math::axis_angle_quat(&axis, ang)
        }
    };
    math::normalize_quat(&mut q);
    Ok(q)
}

/// A pose relative to the enclosing body, accumulated through `<frame>` elements.
#[derive(Clone, Copy)]
struct Frame {
    pos: Vec3,
    quat: Quat,
}

impl Frame {
    const IDENTITY: Frame = Frame { pos: [0.0; 3], quat: QUAT_IDENTITY };
    /// `self ∘ (pos, quat)`: a pose given in this frame, expressed in the enclosing body's frame.
    fn apply(&self, pos: &Vec3, quat: &Quat) -> (Vec3, Quat) {
        let p = math::add(&self.pos, &math::rot_vec_quat(pos, &self.quat));
        let mut q = math::mul_quat(&self.quat, quat);
        math::normalize_quat(&mut q);
        (p, q)
    }
}

struct Builder<'a> {
    comp: Compiler,
    defaults: &'a Defaults,
    bodies: Vec<Body>,
    joints: Vec<Joint>,
    sites: Vec<Site>,
    qpos0: Vec<f64>,
    names: HashMap<(&'static str, String), Location>,
}

impl<'a> Builder<'a> {
    fn check_name(&mut self, kind: &'static str, e: &Elem) -> Result<String, KinError> {
        let name = e.attr("name").unwrap_or("").to_string();
        if !name.is_empty() {
            if let Some(first) = self.names.insert((kind, name.clone()), e.at()) {
                return Err(e.invalid(format!("repeated {kind} name '{name}' (first at {first})")));
            }
        }
        Ok(name)
    }

    fn class_of<'e>(&self, e: &'e Elem, inherited: &'e str) -> Result<&'e str, KinError> {
        match e.attr("class") {
            Some(c) if !self.defaults.classes.contains_key(c) => Err(e.bad_attr("class", c, "no <default> class of that name")),
            Some(c) => Ok(c),
            None => Ok(inherited),
        }
    }

    fn childclass<'e>(&self, e: &'e Elem, inherited: &'e str) -> Result<&'e str, KinError> {
        match e.attr("childclass") {
            Some(c) if !self.defaults.classes.contains_key(c) => Err(e.bad_attr("childclass", c, "no <default> class of that name")),
            Some(c) => Ok(c),
            None => Ok(inherited),
        }
    }

    /// The children of a body (or of the world, or of a `<frame>` inside one) with index `body`.
    fn children(&mut self, parent: &Elem, body: usize, frame: Frame, childclass: &str) -> Result<(), KinError> {
        // MuJoCo numbers joints body by body (bodies depth-first in document order): a body's own joints
        // first, wherever they stand among its child bodies.
        for c in parent.children.iter().filter(|c| c.tag == "joint" || c.tag == "freejoint") {
            if parent.tag == "frame" {
                return Err(c.unsupported("a joint inside <frame>"));
            }
            if body == 0 {
                return Err(c.invalid("a joint in <worldbody> (the world cannot move)"));
            }
            self.joint(c, body, childclass)?;
        }
        for c in &parent.children {
            match c.tag.as_str() {
                "body" => self.body(c, body, frame, childclass)?,
                "frame" => {
                    let class = self.class_of(c, childclass)?;
                    let r = Resolved { elem: c, class: Some(class), defaults: self.defaults };
                    let pos = r.floats::<3>("pos")?.unwrap_or_default();
                    let quat = orientation(&r, &self.comp)?;
                    let (p, q) = frame.apply(&pos, &quat);
                    let cc = self.childclass(c, childclass)?;
                    self.children(c, body, Frame { pos: p, quat: q }, cc)?;
                }
                "site" => self.site(c, body, frame, childclass)?,
                "replicate" | "attach" | "composite" | "flexcomp" => {
                    return Err(c.unsupported(format!("<{}> (it generates bodies)", c.tag)));
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn body(&mut self, e: &Elem, parent: usize, frame: Frame, childclass: &str) -> Result<(), KinError> {
        let name = self.check_name("body", e)?;
        // A body takes no `class`; its `childclass` applies to itself and everything inside it.
        let cc = self.childclass(e, childclass)?;
        // Bodies take no defaults: their own attributes only.
        let own = Resolved { elem: e, class: None, defaults: self.defaults };
        let pos = own.floats::<3>("pos")?.unwrap_or_default();
        let quat = orientation(&own, &self.comp)?;
        let (pos, quat) = frame.apply(&pos, &quat);
        let index = self.bodies.len();
        let first_joint = self.joints.len();
        self.bodies.push(Body {
            name,
            parent: Some(parent),
            pos_in_parent_m: pos,
            quat_in_parent_wxyz: quat,
            joints: first_joint..first_joint,
        });
        self.children(e, index, Frame::IDENTITY, cc)?;
        Ok(())
    }

    fn site(&mut self, e: &Elem, body: usize, frame: Frame, childclass: &str) -> Result<(), KinError> {
        let name = self.check_name("site", e)?;
        let class = self.class_of(e, childclass)?;
        let r = Resolved { elem: e, class: Some(class), defaults: self.defaults };
        if r.get("fromto").is_some() {
            return Err(e.unsupported("site attribute fromto"));
        }
        let pos = r.floats::<3>("pos")?.unwrap_or_default();
        let quat = orientation(&r, &self.comp)?;
        let (pos, quat) = frame.apply(&pos, &quat);
        self.sites.push(Site { name, body, pos_in_body_m: pos, quat_in_body_wxyz: quat });
        Ok(())
    }

    fn joint(&mut self, e: &Elem, body: usize, childclass: &str) -> Result<(), KinError> {
        let name = self.check_name("joint", e)?;
        let (kind, class) = if e.tag == "freejoint" {
            (JointKind::Free, None)
        } else {
            let class = Some(self.class_of(e, childclass)?);
            let r = Resolved { elem: e, class, defaults: self.defaults };
            let kind = match r.get("type").unwrap_or("hinge") {
                "hinge" => JointKind::Hinge,
                "slide" => JointKind::Slide,
                "ball" => JointKind::Ball,
                "free" => JointKind::Free,
                other => return Err(e.bad_attr("type", other, "expected hinge, slide, ball or free")),
            };
            (kind, class)
        };
        let r = Resolved { elem: e, class, defaults: self.defaults };
        if let Some(v) = r.get("align") {
            if v == "true" {
                return Err(e.unsupported("align=\"true\" (MuJoCo moves the body frame to the inertial frame)"));
            }
        }
        if kind == JointKind::Free && self.bodies[body].parent != Some(0) {
            return Err(e.unsupported("a free joint in a body that is not a child of <worldbody>"));
        }
        let mut own = self.joints[self.bodies[body].joints.start..].iter();
        if (kind == JointKind::Free && own.len() > 0) || own.any(|j| j.kind == JointKind::Free) {
            return Err(e.invalid("a free joint must be its body's only joint"));
        }
        let pos = if kind == JointKind::Free { [0.0; 3] } else { r.floats::<3>("pos")?.unwrap_or_default() };
        let mut axis = match kind {
            JointKind::Hinge | JointKind::Slide => r.floats::<3>("axis")?.unwrap_or([0.0, 0.0, 1.0]),
            _ => [0.0, 0.0, 1.0],
        };
        let n = math::norm(&axis);
        if n < 1e-15 {
            return Err(e.bad_attr("axis", r.get("axis").unwrap_or(""), "zero-length axis"));
        }
        axis.iter_mut().for_each(|v| *v /= n);
        let angular = matches!(kind, JointKind::Hinge | JointKind::Ball);
        let range_attr = r.floats::<2>("range")?;
        let limited = match r.get("limited").unwrap_or("auto") {
            "auto" => self.comp.autolimits && range_attr.is_some(),
            v => parse_bool(e, "limited", v)?,
        };
        let range = if limited && kind != JointKind::Free {
            let [lo, hi] = range_attr.unwrap_or([0.0, 0.0]);
            let (lo, hi) = if angular { (self.comp.to_rad(lo), self.comp.to_rad(hi)) } else { (lo, hi) };
            if lo > hi {
                return Err(e.bad_attr("range", r.get("range").unwrap_or(""), "lower limit above upper limit"));
            }
            Some([lo, hi])
        } else {
            None
        };
        let ref_ = match kind {
            JointKind::Hinge => self.comp.to_rad(r.floats::<1>("ref")?.map_or(0.0, |v| v[0])),
            JointKind::Slide => r.floats::<1>("ref")?.map_or(0.0, |v| v[0]),
            _ => 0.0,
        };
        let qpos_adr = self.qpos0.len();
        let dof_adr = self.joints.iter().map(|j| j.kind.nv()).sum();
        match kind {
            JointKind::Free => {
                let b = &self.bodies[body];
                self.qpos0.extend_from_slice(&b.pos_in_parent_m);
                self.qpos0.extend_from_slice(&b.quat_in_parent_wxyz);
            }
            JointKind::Ball => self.qpos0.extend_from_slice(&QUAT_IDENTITY),
            _ => self.qpos0.push(ref_),
        }
        self.joints.push(Joint { name, kind, body, qpos_adr, dof_adr, axis_in_body: axis, pos_in_body_m: pos, range, ref_pos: ref_ });
        self.bodies[body].joints.end = self.joints.len();
        Ok(())
    }
}

fn parse_compiler(root: &Elem) -> Result<Compiler, KinError> {
    let mut c = Compiler { angle: AngleUnit::Degree, eulerseq: *b"xyz", autolimits: true };
    for e in root.children.iter().filter(|e| e.tag == "compiler") {
        for (k, v) in &e.attrs {
            match k.as_str() {
                "angle" => {
                    c.angle = match v.as_str() {
                        "degree" => AngleUnit::Degree,
                        "radian" => AngleUnit::Radian,
                        _ => return Err(e.bad_attr("angle", v, "expected degree or radian")),
                    }
                }
                "eulerseq" => {
                    let b = v.as_bytes();
                    if b.len() != 3 || !b.iter().all(|c| b"xyzXYZ".contains(c)) {
                        return Err(e.bad_attr("eulerseq", v, "expected three of x, y, z, X, Y, Z"));
                    }
                    c.eulerseq = [b[0], b[1], b[2]];
                }
                "autolimits" => c.autolimits = parse_bool(e, "autolimits", v)?,
                "fusestatic" if parse_bool(e, "fusestatic", v)? => {
                    return Err(e.unsupported("fusestatic=\"true\" (it merges jointless bodies into their parents)"));
                }
                "alignfree" if parse_bool(e, "alignfree", v)? => {
                    return Err(e.unsupported("alignfree=\"true\" (it moves free bodies' frames to their inertial frames)"));
                }
                _ => {}
            }
        }
    }
    Ok(c)
}

fn parse_defaults(root: &Elem) -> Result<Defaults, KinError> {
    let mut d = Defaults { classes: HashMap::new() };
    d.classes.insert("main".into(), (None, HashMap::new()));
    fn walk(e: &Elem, class: &str, d: &mut Defaults) -> Result<(), KinError> {
        for c in &e.children {
            if c.tag == "default" {
                let Some(name) = c.attr("class") else {
                    return Err(c.invalid("a nested <default> needs a class attribute"));
                };
                if d.classes.contains_key(name) {
                    return Err(c.invalid(format!("repeated default class '{name}'")));
                }
                d.classes.insert(name.to_string(), (Some(class.to_string()), HashMap::new()));
                walk(c, name, d)?;
            } else {
                let tags = &mut d.classes.get_mut(class).expect("class inserted before its children").1;
                tags.entry(c.tag.clone()).or_default().extend(c.attrs.iter().cloned());
            }
        }
        Ok(())
    }
    for e in root.children.iter().filter(|e| e.tag == "default") {
        // The top-level <default> is class "main" whatever its class attribute says.
        walk(e, "main", &mut d)?;
    }
    Ok(d)
}

pub(crate) fn load(path: &Path) -> Result<Model, KinError> {
    let root = read_file(path, 0)?;
    if root.tag != "mujoco" {
        return Err(root.invalid(format!("root element is <{}>, expected <mujoco>", root.tag)));
    }
    let comp = parse_compiler(&root)?;
    let defaults = parse_defaults(&root)?;
    let mut b = Builder {
        comp,
        defaults: &defaults,
        bodies: Vec::new(),
        joints: Vec::new(),
        sites: Vec::new(),
        qpos0: Vec::new(),
        names: HashMap::new(),
    };
    b.bodies.push(Body { name: "world".into(), parent: None, pos_in_parent_m: [0.0; 3], quat_in_parent_wxyz: QUAT_IDENTITY, joints: 0..0 });
    let worldbodies: Vec<&Elem> = root.children.iter().filter(|e| e.tag == "worldbody").collect();
    if worldbodies.is_empty() {
        return Err(root.invalid("no <worldbody>"));
    }
    for wb in worldbodies {
        b.children(wb, 0, Frame::IDENTITY, "main")?;
    }
    // Bodies were pushed depth-first in document order and each body's joints before its children's (MuJoCo's
    // numbering). Sites are numbered body by body: sort stably.
    b.sites.sort_by_key(|s| s.body);
    Ok(Model::assemble(path.to_path_buf(), b.bodies, b.joints, b.sites, b.qpos0))
}
