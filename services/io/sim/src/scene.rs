//! Task scenes (`[scene]`): the environment MJCF composed with the robot's, the seeded
//! randomization of initial poses, and the object states the sim publishes on `<run>/sim/objects`.
//!
//! * **Composition.** [`compose`] writes a wrapper MJCF under `build/scenes/` that `<include>`s the
//!   robot MJCF the pipeline's robot file names (holosoma's G1 in its plane scene: floor, light,
//!   robot), sets the compiler's `meshdir`/`texturedir` to the robot MJCF's as absolute paths (MuJoCo
//!   resolves asset paths against the main file, which is now the wrapper), then `<include>`s the
//!   scene file. So the robot's joints, actuators and qpos come first, unchanged, and the scene's
//!   free bodies follow; the sim's joint mapping (by name) and the render model (same file through
//!   `MjSpec`) see one model. The wrapper's text names both files, so the MJB cache key changes
//!   whenever either (or anything they include) does.
//! * **Randomization.** A SplitMix64 stream seeded with `scene.seed` draws, for each body of
//!   `scene.randomize` in name order, x, y and yaw uniformly in its ranges. A free body's offsets go
//!   into the initial qpos (position + yaw about world z), so [`crate::SimCore::reset`] re-applies
//!   them and a checkpoint carries the current object poses like any other qpos; a static body
//!   (child of the world without joints, e.g. a table) is moved in the model itself — at every load,
//!   from the same seed, so a restarted sim has the same tables — and the same offsets are applied
//!   to the render model ([`StaticPose`]).
//! * **Object states.** At each policy (or task) tick the tracked bodies' poses and velocities and
//!   the contact pairs' summed normal forces go into a preallocated [`ObjectStates`] and are sent;
//!   nothing allocates. Contact forces are read right after each `mj_step2` ([`Scene::capture`]),
//!   when `efc_force` belongs to the contacts in `mjData` (after `mj_step1` it does not yet): the
//!   published force of state `n` is that of the solve of the step that produced it.

use crate::SimError;
use mujoco_rs::prelude::*;
use rt_common::config::ConfigError;
use rt_common::ipc::{IpcError, Pub, RtNode};
use rt_io_config::SceneConfig;
use serde::Serialize;
use shared_types::{object_name_to_bytes, ObjectStates, Payload, MAX_CONTACT_PAIRS, MAX_OBJECTS};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where composed scene models are written.
pub const SCENE_DIR: &str = "build/scenes";

/// Absolute path of an existing file, symlinks kept (build/assets links into the Python venv).
fn abs(p: &Path) -> Result<PathBuf, SimError> {
    let a = std::path::absolute(p).map_err(|e| SimError::Load { path: p.into(), detail: format!("{e}") })?;
    if !a.exists() {
        return Err(SimError::Load { path: p.into(), detail: "file not found".into() });
    }
    Ok(a)
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('"', "&quot;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Writes (if it changed) the wrapper MJCF of robot + scene and returns its path.
pub fn compose(robot_mjcf: &Path, scene_file: &Path) -> Result<PathBuf, SimError> {
    let robot = abs(robot_mjcf).map_err(|_| SimError::Load {
        path: robot_mjcf.into(),
        detail: "file not found (holosoma's models are linked under build/assets by scripts/setup; run it)".into(),
    })?;
    let scene = abs(scene_file).map_err(|e| {
        SimError::Config(ConfigError::Invalid { path: scene_file.into(), key: "scene.file".into(), message: format!("{e}") })
    })?;
    // The robot MJCF's asset directories, made absolute (relative ones are relative to its folder).
    let spec = mujoco_rs::wrappers::mj_editing::MjSpec::from_xml(&robot)
        .map_err(|e| SimError::Load { path: robot.clone(), detail: format!("{e}") })?;
    let dir = robot.parent().unwrap_or(Path::new("/")).to_path_buf();
    let resolve = |d: &str| -> Option<String> {
        if d.is_empty() {
            return None;
        }
        let p = Path::new(d);
        let full = if p.is_absolute() { p.to_path_buf() } else { dir.join(p) };
        let s = full.to_string_lossy().into_owned();
        Some(if s.ends_with('/') { s } else { s + "/" })
    };
    let compiler = spec.compiler();
    let mut attrs = String::new();
    if let Some(m) = resolve(compiler.meshdir()) {
        attrs += &format!(" meshdir=\"{}\"", xml_escape(&m));
    }
    if let Some(t) = resolve(compiler.texturedir()) {
        attrs += &format!(" texturedir=\"{}\"", xml_escape(&t));
    }
    let stem = |p: &Path| p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let scene_name = scene.parent().and_then(|d| d.file_name()).map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| stem(&scene));
    let text = format!(
        "<!-- Written by rt-sim (services/io/sim/src/scene.rs): the robot MJCF, then the scene. Do not edit. -->\n\
         <mujoco model=\"{} + {}\">\n  <include file=\"{}\"/>\n  <compiler{attrs}/>\n  <include file=\"{}\"/>\n</mujoco>\n",
        xml_escape(&stem(&robot)),
        xml_escape(&scene_name),
        xml_escape(&robot.to_string_lossy()),
        xml_escape(&scene.to_string_lossy()),
    );
    let mut h = 0xcbf29ce484222325u64;
    for b in text.as_bytes() {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    let out = Path::new(SCENE_DIR).join(format!("{scene_name}-{h:016x}.xml"));
    if std::fs::read_to_string(&out).ok().as_deref() != Some(text.as_str()) {
        std::fs::create_dir_all(SCENE_DIR).map_err(|e| SimError::Load { path: SCENE_DIR.into(), detail: format!("cannot create: {e}") })?;
        let tmp = out.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, &text)
            .and_then(|_| std::fs::rename(&tmp, &out))
            .map_err(|e| SimError::Load { path: out.clone(), detail: format!("cannot write: {e}") })?;
    }
    Ok(out)
}

/// SplitMix64: a tiny, fully specified generator (the same stream on every machine).
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// Seeded stream.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Next 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e3779b97f4a7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi].
    pub fn uniform(&mut self, r: [f64; 2]) -> f64 {
        let u = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        r[0] + (r[1] - r[0]) * u
    }
}

/// The offsets drawn for one body.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Offset {
    /// m.
    pub dx_m: f64,
    /// m.
    pub dy_m: f64,
    /// rad, about world z.
    pub yaw_rad: f64,
}

/// Draws the offsets of `sc.randomize` from `sc.seed` (body name order; x, y, yaw per body).
pub fn draw(sc: &SceneConfig) -> BTreeMap<String, Offset> {
    let mut rng = SplitMix64::new(sc.seed);
    sc.randomize
        .iter()
        .map(|(name, r)| {
            let dx_m = rng.uniform(r.x_m);
            let dy_m = rng.uniform(r.y_m);
            let yaw_rad = rng.uniform(r.yaw_deg).to_radians();
            (name.clone(), Offset { dx_m, dy_m, yaw_rad })
        })
        .collect()
}

fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

fn yaw_quat(yaw: f64) -> [f64; 4] {
    [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]
}

/// Yaw (rotation about world z) of a (w, x, y, z) quaternion, rad.
pub fn yaw_of(q: [f64; 4]) -> f64 {
    (2.0 * (q[0] * q[3] + q[1] * q[2])).atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
}

/// The pose a static body was given (applied to the physics and the render model alike).
#[derive(Debug, Clone)]
pub struct StaticPose {
    /// Body name.
    pub body: String,
    /// Position relative to the world, m.
    pub pos: [f64; 3],
    /// Orientation (w, x, y, z).
    pub quat: [f64; 4],
}

/// Moves static bodies of `m` to `poses` (by name; unknown names are skipped).
pub fn apply_static(m: &mut MjModel, poses: &[StaticPose]) {
    for s in poses {
        if let Some(b) = m.name_to_id(MjtObjBase::mjOBJ_BODY, &s.body) {
            // SAFETY: b < nbody; body_pos / body_quat are nbody × 3 / × 4 arrays of the model.
            unsafe {
                let f = m.ffi_mut();
                for j in 0..3 {
                    *f.body_pos.add(b * 3 + j) = s.pos[j];
                }
                for j in 0..4 {
                    *f.body_quat.add(b * 4 + j) = s.quat[j];
                }
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Side {
    Body(usize),
    Geom(usize),
}

impl Side {
    #[inline]
    fn has(self, geom: usize, body: usize) -> bool {
        match self {
            Side::Body(b) => b == body,
            Side::Geom(g) => g == geom,
        }
    }
}

/// What the sim reports about the scene (`sim.<epoch>.json` → `scene`, the summary's `scene`).
#[derive(Debug, Default, Clone, Serialize)]
pub struct SceneReport {
    /// Scene MJCF.
    pub file: String,
    /// The composed model (robot + scene).
    pub composed_mjcf: String,
    /// Randomization seed.
    pub seed: u64,
    /// Offsets drawn per randomized body.
    pub offsets: BTreeMap<String, Offset>,
    /// Tracked bodies at the initial state: [x, y, z, yaw_rad].
    pub initial: BTreeMap<String, [f64; 4]>,
    /// Tracked bodies at the end: [x, y, z, yaw_rad].
    #[serde(rename = "final")]
    pub final_: BTreeMap<String, [f64; 4]>,
    /// Contact pairs' normal force at the end ("a|b" → N).
    pub final_contact_force_n: BTreeMap<String, f64>,
    /// Mass of each tracked body, kg.
    pub mass_kg: BTreeMap<String, f64>,
    /// ObjectStates messages published.
    pub published: u64,
}

/// A loaded scene: the tracked bodies and pairs resolved to model ids, the drawn offsets, the
/// preallocated message and (in the sim process) its publisher.
pub struct Scene {
    /// Config.
    pub cfg: SceneConfig,
    /// The composed MJCF the model was loaded from.
    pub composed: PathBuf,
    /// Offsets drawn from the seed.
    pub offsets: BTreeMap<String, Offset>,
    /// Static bodies moved by the randomization (to apply to the render model too).
    pub statics: Vec<StaticPose>,
    bodies: Vec<usize>,
    /// Free joint dof address per tracked body (None: not a free body).
    free_dof: Vec<Option<usize>>,
    pairs: Vec<[Side; 2]>,
    /// Summed normal force per pair of the last capture, N.
    pub forces: [f64; MAX_CONTACT_PAIRS],
    counts: [u32; MAX_CONTACT_PAIRS],
    msg: Box<ObjectStates>,
    publisher: Option<Pub<ObjectStates>>,
    /// Tracked bodies' poses at the initial state [x, y, z, yaw].
    pub initial: BTreeMap<String, [f64; 4]>,
    published: u64,
}

fn scene_err(sc_path: &Path, key: &str, message: String) -> SimError {
    SimError::Config(ConfigError::Invalid { path: sc_path.into(), key: key.into(), message })
}

impl Scene {
    /// Resolves names against `m`, draws the offsets and applies them: free bodies into `init_qpos`,
    /// static bodies into `m`. Unknown names are an error naming every one of them.
    pub fn prepare(m: &mut MjModel, init_qpos: &mut [f64], sc: &SceneConfig, composed: &Path) -> Result<Self, SimError> {
        let cfg_path = sc.file.clone();
        let body_id = |m: &MjModel, n: &str| m.name_to_id(MjtObjBase::mjOBJ_BODY, n);
        // Every unknown name, with the key it is under.
        let mut unknown: Vec<(&str, String)> = Vec::new();
        let mut note = |key: &'static str, n: &String| {
            if !unknown.iter().any(|(k, u)| *k == key && u == n) {
                unknown.push((key, n.clone()));
            }
        };
        for n in &sc.tracked_bodies {
            if body_id(m, n).is_none() {
                note("scene.tracked_bodies", n);
            }
        }
        for n in sc.randomize.keys() {
            if body_id(m, n).is_none() {
                note("scene.randomize", n);
            }
        }
        let side = |m: &MjModel, n: &str| -> Option<Side> {
            if let Some(b) = body_id(m, n) {
                return Some(Side::Body(b));
            }
            let g = m.name_to_id(MjtObjBase::mjOBJ_GEOM, n)?;
            (m.geom_bodyid()[g] == 0).then_some(Side::Geom(g))
        };
        for n in sc.contact_pairs.iter().flatten() {
            if side(m, n).is_none() {
                note("scene.contact_pairs", n);
            }
        }
        if !unknown.is_empty() {
            return Err(scene_err(
                &cfg_path,
                unknown[0].0,
                format!(
                    "no such body in the composed model {}: {} (a contact pair may also name a geom of the world body, e.g. 'floor')",
                    composed.display(),
                    unknown.iter().map(|(k, n)| format!("{k}: '{n}'")).collect::<Vec<_>>().join(", "),
                ),
            ));
        }
        let offsets = draw(sc);
        let mut statics = Vec::new();
        for (name, o) in &offsets {
            let b = body_id(m, name).ok_or_else(|| scene_err(&cfg_path, "scene.randomize", format!("no body '{name}'")))?;
            let jnum = m.body_jntnum()[b] as usize;
            let jadr = m.body_jntadr()[b];
            let is_free = jnum == 1 && m.jnt_type()[jadr as usize] as i32 == MjtJoint::mjJNT_FREE as i32;
            if is_free {
                let a = m.jnt_qposadr()[jadr as usize] as usize;
                init_qpos[a] += o.dx_m;
                init_qpos[a + 1] += o.dy_m;
                let q = [init_qpos[a + 3], init_qpos[a + 4], init_qpos[a + 5], init_qpos[a + 6]];
                let r = quat_mul(yaw_quat(o.yaw_rad), q);
                init_qpos[a + 3..a + 7].copy_from_slice(&r);
            } else if jnum == 0 && m.body_parentid()[b] == 0 {
                let p = m.body_pos()[b];
                let s = StaticPose {
                    body: name.clone(),
                    pos: [p[0] + o.dx_m, p[1] + o.dy_m, p[2]],
                    quat: quat_mul(yaw_quat(o.yaw_rad), m.body_quat()[b]),
                };
                apply_static(m, std::slice::from_ref(&s));
                statics.push(s);
            } else {
                return Err(scene_err(
                    &cfg_path,
                    &format!("scene.randomize.{name}"),
                    format!("body '{name}' is neither a free body nor a static child of the world: it cannot be placed"),
                ));
            }
        }
        let mut msg = Box::new(ObjectStates::zeroed());
        let mut bodies = Vec::new();
        let mut free_dof = Vec::new();
        let (gtype, gsize, gpos) = (m.geom_type(), m.geom_size(), m.geom_pos());
        for (i, n) in sc.tracked_bodies.iter().enumerate() {
            let b = body_id(m, n).ok_or_else(|| scene_err(&cfg_path, "scene.tracked_bodies", format!("no body '{n}'")))?;
            bodies.push(b);
            let jadr = m.body_jntadr()[b];
            free_dof.push(
                (m.body_jntnum()[b] == 1 && m.jnt_type()[jadr as usize] as i32 == MjtJoint::mjJNT_FREE as i32)
                    .then(|| m.jnt_dofadr()[jadr as usize] as usize),
            );
            msg.names[i] = object_name_to_bytes(n).map_err(|e| scene_err(&cfg_path, "scene.tracked_bodies", e))?;
            let (g0, gn) = (m.body_geomadr()[b], m.body_geomnum()[b] as usize);
            if g0 >= 0 {
                if let Some(g) = (g0 as usize..g0 as usize + gn).find(|&g| gtype[g] as i32 == MjtGeom::mjGEOM_BOX as i32) {
                    msg.half_extents_m[i] = gsize[g];
                    msg.geom_offset_m[i] = gpos[g];
                }
            }
        }
        msg.n_objects = bodies.len() as u32;
        let mut pairs = Vec::new();
        for (k, [a, b]) in sc.contact_pairs.iter().enumerate() {
            let side_of =
                |n: &str| side(m, n).ok_or_else(|| scene_err(&cfg_path, "scene.contact_pairs", format!("no body or world geom '{n}'")));
            pairs.push([side_of(a)?, side_of(b)?]);
            msg.pair_names[k] = [
                object_name_to_bytes(a).map_err(|e| scene_err(&cfg_path, "scene.contact_pairs", e))?,
                object_name_to_bytes(b).map_err(|e| scene_err(&cfg_path, "scene.contact_pairs", e))?,
            ];
        }
        msg.n_pairs = pairs.len() as u32;
        debug_assert!(bodies.len() <= MAX_OBJECTS && pairs.len() <= MAX_CONTACT_PAIRS);
        Ok(Self {
            cfg: sc.clone(),
            composed: composed.into(),
            offsets,
            statics,
            bodies,
            free_dof,
            pairs,
            forces: [0.0; MAX_CONTACT_PAIRS],
            counts: [0; MAX_CONTACT_PAIRS],
            msg,
            publisher: None,
            initial: BTreeMap::new(),
            published: 0,
        })
    }

    /// Sums the normal force of every contact of each pair. Valid right after the constraint
    /// solve (`mj_step2` or `mj_forward`). Does not allocate.
    #[inline]
    pub fn capture(&mut self, d: &MjData<Box<MjModel>>) {
        self.forces = [0.0; MAX_CONTACT_PAIRS];
        self.counts = [0; MAX_CONTACT_PAIRS];
        if self.pairs.is_empty() {
            return;
        }
        let m = d.model();
        let gbody = m.geom_bodyid();
        for (i, c) in d.contact().iter().enumerate() {
            if c.efc_address < 0 {
                continue;
            }
            let (g1, g2) = (c.geom[0], c.geom[1]);
            if g1 < 0 || g2 < 0 {
                continue;
            }
            let (g1, g2) = (g1 as usize, g2 as usize);
            let (b1, b2) = (gbody[g1] as usize, gbody[g2] as usize);
            let mut f = None;
            for (k, [a, b]) in self.pairs.iter().enumerate() {
                if (a.has(g1, b1) && b.has(g2, b2)) || (a.has(g2, b2) && b.has(g1, b1)) {
                    let n = *f.get_or_insert_with(|| d.contact_force(i)[0]);
                    self.forces[k] += n;
                    self.counts[k] += 1;
                }
            }
        }
    }

    /// Pose of tracked body `i` as [x, y, z, yaw].
    fn pose4(&self, d: &MjData<Box<MjModel>>, i: usize) -> [f64; 4] {
        let b = self.bodies[i];
        let p = d.xpos()[b];
        [p[0], p[1], p[2], yaw_of(d.xquat()[b])]
    }

    /// Tracked bodies' poses now, by name.
    pub fn poses(&self, d: &MjData<Box<MjModel>>) -> BTreeMap<String, [f64; 4]> {
        self.cfg.tracked_bodies.iter().enumerate().map(|(i, n)| (n.clone(), self.pose4(d, i))).collect()
    }

    /// Fills the preallocated message from the current state (kinematics and velocities of
    /// `mj_step1`; forces of the last capture). Does not allocate.
    #[inline]
    pub fn fill(&mut self, d: &MjData<Box<MjModel>>, source_seq: u64, sim_time_ns: u64) -> &ObjectStates {
        let (xpos, xquat, qvel) = (d.xpos(), d.xquat(), d.qvel());
        let msg = &mut *self.msg;
        msg.header.seq = self.published;
        msg.header.sim_time_ns = sim_time_ns;
        msg.header.source_seq = source_seq;
        for (i, &b) in self.bodies.iter().enumerate() {
            msg.pos_in_world_m[i] = xpos[b];
            msg.quat_wxyz[i] = xquat[b];
            msg.lin_vel_in_world_m_s[i] = match self.free_dof[i] {
                // A free joint's translational dofs are the body origin's world velocity.
                Some(v) => [qvel[v], qvel[v + 1], qvel[v + 2]],
                None => {
                    let v = d.object_velocity(MjtObjBase::mjOBJ_BODY, b, false);
                    [v[3], v[4], v[5]]
                }
            };
        }
        msg.contact_force_n = self.forces;
        msg.contact_count = self.counts;
        &self.msg
    }

    /// Opens `<run>/sim/objects` ([`rt_common::topics::SIM_OBJECTS`]).
    pub fn open_publisher(&mut self, node: &RtNode, run: &str, epoch: u32) -> Result<(), IpcError> {
        self.publisher = Some(rt_common::topics::SIM_OBJECTS.publisher(node, run, epoch)?);
        Ok(())
    }

    /// Fills and sends the message when a publisher is open. Does not allocate.
    #[inline]
    pub fn publish(&mut self, d: &MjData<Box<MjModel>>, source_seq: u64, sim_time_ns: u64, wall_ns: u64) -> Result<(), IpcError> {
        if self.publisher.is_none() {
            return Ok(());
        }
        self.fill(d, source_seq, sim_time_ns);
        self.msg.header.wall_time_ns = wall_ns;
        self.msg.header.source_wall_ns = wall_ns;
        if let Some(p) = self.publisher.as_mut() {
            p.send(&self.msg)?;
            self.published += 1;
        }
        Ok(())
    }

    /// The report at the end.
    pub fn report(&self, d: &MjData<Box<MjModel>>) -> SceneReport {
        let m = d.model();
        SceneReport {
            file: self.cfg.file.display().to_string(),
            composed_mjcf: self.composed.display().to_string(),
            seed: self.cfg.seed,
            offsets: self.offsets.clone(),
            initial: self.initial.clone(),
            final_: self.poses(d),
            final_contact_force_n: self
                .cfg
                .contact_pairs
                .iter()
                .enumerate()
                .map(|(k, [a, b])| (format!("{a}|{b}"), self.forces[k]))
                .collect(),
            mass_kg: self.cfg.tracked_bodies.iter().zip(&self.bodies).map(|(n, &b)| (n.clone(), m.body_mass()[b])).collect(),
            published: self.published,
        }
    }
}
