//! The robot in Foxglove's 3D panel: `/tf` (foxglove.FrameTransforms, `world` → every body, from the sim's
//! `<run>/sim/body_poses` at policy ticks) and `/scene/meshes` (foxglove.SceneUpdate, written once at the
//! start: one entity per body, `frame_id` = the body's name, its visual geoms as primitives in the body
//! frame — meshes as TriangleListPrimitive with the decimated vertices embedded, boxes as cubes, spheres,
//! cylinders; the floor plane as a flat cube). The 3D panel places each entity by its frame from `/tf`.

use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, Point3, Pose, Quaternion, SceneEntity, SceneUpdate,
    SpherePrimitive, Timestamp, TriangleListPrimitive, Vector3,
};
use rt_sim::bodies::{Body, SceneGeometry, Shape};
use shared_types::{BodyPoses, MAX_BODIES};

/// The frame every body's transform hangs from.
pub const WORLD_FRAME: &str = "world";

fn pose(p: [f64; 3], q_wxyz: [f64; 4]) -> Option<Pose> {
    Some(Pose {
        position: Some(Vector3 { x: p[0], y: p[1], z: p[2] }),
        orientation: Some(Quaternion { x: q_wxyz[1], y: q_wxyz[2], z: q_wxyz[3], w: q_wxyz[0] }),
    })
}

fn color(c: [f32; 4]) -> Option<Color> {
    Some(Color { r: c[0] as f64, g: c[1] as f64, b: c[2] as f64, a: c[3] as f64 })
}

/// One body as a scene entity in its own frame (None for a body without visual geoms).
fn entity(b: &Body) -> Option<SceneEntity> {
    if b.geoms.is_empty() {
        return None;
    }
    let mut e = SceneEntity {
        timestamp: Some(Timestamp::new(0, 0)),
        frame_id: b.name.clone(),
        id: b.name.clone(),
        frame_locked: true,
        ..Default::default()
    };
    for g in &b.geoms {
        let (p, c) = (pose(g.pos_m, g.quat_wxyz), color(g.rgba));
        match &g.shape {
            Shape::Box(s) => e.cubes.push(CubePrimitive { pose: p, size: Some(Vector3 { x: s[0], y: s[1], z: s[2] }), color: c }),
            Shape::Plane(s) => e.cubes.push(CubePrimitive { pose: p, size: Some(Vector3 { x: s[0], y: s[1], z: 0.001 }), color: c }),
            Shape::Sphere(r) => {
                e.spheres.push(SpherePrimitive { pose: p, size: Some(Vector3 { x: 2.0 * r, y: 2.0 * r, z: 2.0 * r }), color: c })
            }
            Shape::Cylinder { radius_m, length_m } => e.cylinders.push(CylinderPrimitive {
                pose: p,
                size: Some(Vector3 { x: 2.0 * radius_m, y: 2.0 * radius_m, z: *length_m }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: c,
            }),
            Shape::Mesh { vertices_m, triangles } => e.triangles.push(TriangleListPrimitive {
                pose: p,
                points: vertices_m.iter().map(|v| Point3 { x: v[0] as f64, y: v[1] as f64, z: v[2] as f64 }).collect(),
                color: c,
                colors: Vec::new(),
                indices: triangles.iter().flatten().copied().collect(),
            }),
        }
    }
    Some(e)
}

/// The whole scene as one SceneUpdate (entities of the bodies that have visual geoms).
pub fn scene_update(g: &SceneGeometry) -> SceneUpdate {
    SceneUpdate { deletions: Vec::new(), entities: g.bodies.iter().filter_map(entity).collect() }
}

/// Body names in [`BodyPoses`] order (the model's bodies without the world).
pub fn frame_names(g: &SceneGeometry) -> Vec<String> {
    g.bodies.iter().skip(1).take(MAX_BODIES).map(|b| b.name.clone()).collect()
}

/// `world` → every named body of `poses` (`names[i]` is body `i`), stamped with the sim time.
pub fn frame_transforms(names: &[String], poses: &BodyPoses) -> FrameTransforms {
    let ts = Some(crate::writer::ts(poses.header.sim_time_ns));
    let n = (poses.n_bodies as usize).min(MAX_BODIES).min(names.len());
    FrameTransforms {
        transforms: (0..n)
            .map(|i| {
                let (p, q) = (poses.pos_in_world_m[i], poses.quat_wxyz[i]);
                FrameTransform {
                    timestamp: ts,
                    parent_frame_id: WORLD_FRAME.into(),
                    child_frame_id: names[i].clone(),
                    translation: Some(Vector3 { x: p[0], y: p[1], z: p[2] }),
                    rotation: Some(Quaternion { x: q[1], y: q[2], z: q[3], w: q[0] }),
                }
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rt_sim::bodies::Geom;
    use shared_types::Payload;

    fn geometry() -> SceneGeometry {
        let g = |shape| Geom { pos_m: [0.0, 0.0, 0.1], quat_wxyz: [1.0, 0.0, 0.0, 0.0], rgba: [0.5, 0.5, 0.5, 1.0], shape };
        let tri = Shape::Mesh { vertices_m: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], triangles: vec![[0, 1, 2]] };
        SceneGeometry {
            bodies: vec![
                Body { name: "world".into(), geoms: vec![g(Shape::Plane([20.0, 20.0]))] },
                Body { name: "pelvis".into(), geoms: vec![g(tri.clone()), g(Shape::Sphere(0.05))] },
                Body { name: "empty".into(), geoms: vec![] },
                Body { name: "foot".into(), geoms: vec![g(tri)] },
            ],
            decimated_meshes: 2,
        }
    }

    #[test]
    fn one_entity_per_body_with_geoms_in_its_own_frame() {
        let u = scene_update(&geometry());
        assert_eq!(u.entities.iter().map(|e| e.frame_id.as_str()).collect::<Vec<_>>(), ["world", "pelvis", "foot"]);
        let pelvis = &u.entities[1];
        assert_eq!((pelvis.triangles.len(), pelvis.spheres.len()), (1, 1));
        assert_eq!(pelvis.triangles[0].points.len(), 3);
        assert_eq!(pelvis.triangles[0].indices, vec![0, 1, 2]);
        assert_eq!(pelvis.triangles[0].pose.as_ref().unwrap().position.as_ref().unwrap().z, 0.1);
        assert_eq!(u.entities[0].cubes[0].size.as_ref().unwrap().z, 0.001);
    }

    #[test]
    fn transforms_name_each_body_and_keep_the_quaternion() {
        let names = frame_names(&geometry());
        assert_eq!(names, ["pelvis", "empty", "foot"]);
        let mut p = BodyPoses::zeroed();
        p.n_bodies = 3;
        p.header.sim_time_ns = 1_500_000_000;
        p.pos_in_world_m[2] = [1.0, 2.0, 3.0];
        p.quat_wxyz[2] = [0.5, 0.5, -0.5, 0.5];
        let t = frame_transforms(&names, &p);
        assert_eq!(t.transforms.len(), 3);
        let f = &t.transforms[2];
        assert_eq!((f.parent_frame_id.as_str(), f.child_frame_id.as_str()), ("world", "foot"));
        let (tr, r) = (f.translation.as_ref().unwrap(), f.rotation.as_ref().unwrap());
        assert_eq!([tr.x, tr.y, tr.z, r.w, r.x, r.y, r.z], [1.0, 2.0, 3.0, 0.5, 0.5, -0.5, 0.5]);
        assert_eq!(f.timestamp, Some(Timestamp::new(1, 500_000_000)));
    }
}
