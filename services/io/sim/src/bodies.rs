//! The robot (and the task scene) as a viewer draws it: every body's world pose, published at policy
//! ticks on `<run>/sim/body_poses` (the recorder's `/tf`), and the bodies' visual geoms with the decimated
//! meshes of the render model ([`scene_geometry`]: the recorder's SceneUpdate, written once).
//!
//! Body `i` of [`BodyPoses`] is the model's body `i + 1` (the world body is left out); the recorder names
//! the frames from [`scene_geometry`]'s `bodies`, built from the same MJCF, so ids and names agree.

use crate::SimCore;
use mujoco_rs::prelude::*;
use rt_common::ipc::{IpcError, Pub, RtNode};
use rt_io_config::CamerasConfig;
use rt_pipeline::Pipeline;
use shared_types::{BodyPoses, Payload, MAX_BODIES};

/// Publishes [`BodyPoses`] without allocating (the message is preallocated).
pub struct BodyPosePub {
    publisher: Pub<BodyPoses>,
    msg: Box<BodyPoses>,
    /// Messages sent.
    pub published: u64,
}

impl BodyPosePub {
    /// Opens `<run>/sim/body_poses`.
    pub fn open(node: &RtNode, run: &str, epoch: u32) -> Result<Self, IpcError> {
        Ok(Self { publisher: rt_common::topics::BODY_POSES.publisher(node, run, epoch)?, msg: Box::new(BodyPoses::zeroed()), published: 0 })
    }

    /// Copies `xpos`/`xquat` of every body but the world (valid after `mj_step1` / `mj_kinematics`) and sends them
    /// — only while somebody subscribes (the recorder of a recorded run): the lockstep hand-offs stay lean.
    #[inline]
    pub fn publish(&mut self, d: &MjData<Box<MjModel>>, source_seq: u64, sim_time_ns: u64, wall_ns: u64) -> Result<(), IpcError> {
        if self.publisher.subscribers() == 0 {
            return Ok(());
        }
        fill(&mut self.msg, d);
        let h = &mut self.msg.header;
        h.seq = self.published;
        h.sim_time_ns = sim_time_ns;
        h.wall_time_ns = wall_ns;
        h.source_seq = source_seq;
        h.source_wall_ns = wall_ns;
        self.publisher.send(&self.msg)?;
        self.published += 1;
        Ok(())
    }
}

/// Fills `msg` with the world poses of bodies 1… of `d` (at most [`MAX_BODIES`]).
pub fn fill(msg: &mut BodyPoses, d: &MjData<Box<MjModel>>) {
    let (xpos, xquat) = (d.xpos(), d.xquat());
    let model_bodies = xpos.len().saturating_sub(1);
    let n = model_bodies.min(MAX_BODIES);
    msg.n_bodies = n as u32;
    msg.model_bodies = model_bodies as u32;
    msg.pos_in_world_m[..n].copy_from_slice(&xpos[1..n + 1]);
    msg.quat_wxyz[..n].copy_from_slice(&xquat[1..n + 1]);
}

/// A visual geom's shape, in its body's frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A box of these full sizes, m.
    Box([f64; 3]),
    /// A sphere of this radius, m.
    Sphere(f64),
    /// A cylinder (or a capsule, drawn as its cylinder) of this radius and full length, m.
    Cylinder {
        /// Radius, m.
        radius_m: f64,
        /// Full length along the geom's z, m.
        length_m: f64,
    },
    /// An infinite plane (drawn as a flat box of these full sizes), m.
    Plane([f64; 2]),
    /// A triangle mesh: vertices in the geom frame (m) and vertex indices, three per triangle.
    Mesh {
        /// Vertices in the geom frame, m.
        vertices_m: Vec<[f32; 3]>,
        /// Vertex indices, three per triangle.
        triangles: Vec<[u32; 3]>,
    },
}

/// A visual geom.
#[derive(Debug, Clone)]
pub struct Geom {
    /// Position in the body frame, m.
    pub pos_m: [f64; 3],
    /// Orientation in the body frame (w, x, y, z).
    pub quat_wxyz: [f64; 4],
    /// RGBA (the material's when it has one), 0..1.
    pub rgba: [f32; 4],
    /// Shape.
    pub shape: Shape,
}

/// One body and its visual geoms.
#[derive(Debug, Clone)]
pub struct Body {
    /// MJCF body name (`body_<id>` when unnamed).
    pub name: String,
    /// Visual geoms (groups 0–2, the ones a viewer draws).
    pub geoms: Vec<Geom>,
}

/// The scene as drawn: bodies in model order (index 0 = the world body, so index `i + 1` is
/// [`BodyPoses`] body `i`).
#[derive(Debug, Clone)]
pub struct SceneGeometry {
    /// Every body, the world first.
    pub bodies: Vec<Body>,
    /// Meshes replaced by their decimated copies.
    pub decimated_meshes: u32,
}

impl SceneGeometry {
    /// Mesh geoms in all.
    pub fn mesh_count(&self) -> usize {
        self.bodies.iter().flat_map(|b| &b.geoms).filter(|g| matches!(g.shape, Shape::Mesh { .. })).count()
    }
}

/// The pipeline's model as the head cameras draw it (decimated meshes from `render_meshes_dir`, duplicate
/// visual geoms hidden, a task scene's static bodies where its seed put them), as bodies with their visual geoms.
pub fn scene_geometry(p: &Pipeline, render_meshes_dir: &std::path::Path) -> anyhow::Result<SceneGeometry> {
    let core = SimCore::from_pipeline(p)?;
    let robot = p.robot()?;
    let mut cc: CamerasConfig = serde_json::from_str("{}").expect("every [cameras] key has a default");
    cc.names.clear();
    cc.render_meshes_dir = render_meshes_dir.to_path_buf();
    let (mut m, info) = crate::camera::render_model(&SimCore::model_mjcf(p, &robot)?, &cc)?;
    if let Some(s) = core.scene.as_ref() {
        crate::scene::apply_static(&mut m, &s.statics);
    }
    if m.ffi().nbody != core.data.model().ffi().nbody {
        anyhow::bail!("scene geometry: the render model has {} bodies, physics {}", m.ffi().nbody, core.data.model().ffi().nbody);
    }
    Ok(SceneGeometry { bodies: bodies_of(&m), decimated_meshes: info.decimated })
}

/// Every body of `m` with its visual geoms (groups 0–2).
pub fn bodies_of(m: &MjModel) -> Vec<Body> {
    let nbody = m.ffi().nbody as usize;
    let mut bodies: Vec<Body> = (0..nbody)
        .map(|b| Body {
            name: m
                .id_to_name(MjtObjBase::mjOBJ_BODY, b)
                .filter(|n| !n.is_empty())
                .map(str::to_string)
                .unwrap_or_else(|| format!("body_{b}")),
            geoms: Vec::new(),
        })
        .collect();
    let (gtype, gbody, ggroup, gdata, gmat) = (m.geom_type(), m.geom_bodyid(), m.geom_group(), m.geom_dataid(), m.geom_matid());
    let (gsize, gpos, gquat, grgba, mrgba) = (m.geom_size(), m.geom_pos(), m.geom_quat(), m.geom_rgba(), m.mat_rgba());
    for g in 0..m.ffi().ngeom as usize {
        if ggroup[g] >= 3 || grgba[g][3] == 0.0 {
            continue;
        }
        let s = gsize[g];
        let t = gtype[g] as i32;
        let shape = if t == MjtGeom::mjGEOM_BOX as i32 {
            Shape::Box([2.0 * s[0], 2.0 * s[1], 2.0 * s[2]])
        } else if t == MjtGeom::mjGEOM_SPHERE as i32 {
            Shape::Sphere(s[0])
        } else if t == MjtGeom::mjGEOM_CYLINDER as i32 || t == MjtGeom::mjGEOM_CAPSULE as i32 {
            Shape::Cylinder { radius_m: s[0], length_m: 2.0 * s[1] }
        } else if t == MjtGeom::mjGEOM_PLANE as i32 {
            let half = |x: f64| if x > 0.0 { x } else { 10.0 };
            Shape::Plane([2.0 * half(s[0]), 2.0 * half(s[1])])
        } else if t == MjtGeom::mjGEOM_MESH as i32 && gdata[g] >= 0 {
            mesh(m, gdata[g] as usize)
        } else {
            continue;
        };
        let rgba = if gmat[g] >= 0 { mrgba[gmat[g] as usize] } else { grgba[g] };
        bodies[gbody[g] as usize].geoms.push(Geom { pos_m: gpos[g], quat_wxyz: gquat[g], rgba, shape });
    }
    bodies
}

/// Mesh `k`'s vertices and triangles (in the frame MuJoCo moved the mesh to, which is its geom's frame).
fn mesh(m: &MjModel, k: usize) -> Shape {
    let (va, vn, fa, fnum) =
        (m.mesh_vertadr()[k] as usize, m.mesh_vertnum()[k] as usize, m.mesh_faceadr()[k] as usize, m.mesh_facenum()[k] as usize);
    let vertices_m = m.mesh_vert()[va..va + vn].to_vec();
    let triangles = m.mesh_face()[fa..fa + fnum].iter().map(|f| [f[0] as u32, f[1] as u32, f[2] as u32]).collect();
    Shape::Mesh { vertices_m, triangles }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bodies_and_geoms_of_a_small_model() {
        let xml = r#"<mujoco><asset><mesh name="tet" vertex="0 0 0  1 0 0  0 1 0  0 0 1"/></asset>
            <worldbody><geom type="plane" size="0 0 1"/>
            <body name="a" pos="0 0 1"><freejoint/><geom type="box" size="0.1 0.2 0.3" rgba="1 0 0 1"/>
              <body name="b"><joint type="hinge"/><geom type="mesh" mesh="tet"/><geom type="sphere" size="0.05" group="4"/></body>
            </body></worldbody></mujoco>"#;
        let m = MjModel::from_xml_string(xml).expect("model");
        let b = bodies_of(&m);
        assert_eq!(b.iter().map(|x| x.name.as_str()).collect::<Vec<_>>(), ["world", "a", "b"]);
        assert_eq!(b[0].geoms[0].shape, Shape::Plane([20.0, 20.0]));
        assert_eq!(b[1].geoms[0].shape, Shape::Box([0.2, 0.4, 0.6]));
        assert_eq!(b[1].geoms[0].rgba, [1.0, 0.0, 0.0, 1.0]);
        // The sphere in group 4 is not drawn; the mesh has its 4 vertices and 4 faces.
        assert_eq!(b[2].geoms.len(), 1);
        match &b[2].geoms[0].shape {
            Shape::Mesh { vertices_m, triangles } => assert_eq!((vertices_m.len(), triangles.len()), (4, 4)),
            s => panic!("{s:?}"),
        }
        let mut d = MjData::new(Box::new(m));
        d.forward();
        let mut msg = BodyPoses::zeroed();
        fill(&mut msg, &d);
        assert_eq!((msg.n_bodies, msg.model_bodies), (2, 2));
        assert_eq!(msg.pos_in_world_m[0], [0.0, 0.0, 1.0]);
        assert_eq!(msg.quat_wxyz[1], [1.0, 0.0, 0.0, 0.0]);
    }
}
