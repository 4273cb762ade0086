//! Analytic Jacobians of a point fixed in a body with respect to a chain of hinge/slide joints.
use crate::math::{self, Vec3};
use crate::{JointKind, KinError, Model, Poses};

/// Fills column `k` of the position Jacobian (`jac_pos[k]`, m/rad or m/m) and, if given, of the rotation
/// Jacobian (`jac_rot[k]`, rad/rad) of the world point `point_in_world_m` moving with `body`, for
/// `joints[k]` (indices into [`Model::joints`]), at the poses `poses` (from [`Model::fk`]):
/// hinge: `axis × (p − anchor)` and `axis`; slide: `axis` and 0. A joint that does not move `body`
/// gets zero columns. All vectors in the world frame. Allocation-free.
pub fn point_jacobian(
    model: &Model,
    poses: &Poses,
    body: usize,
    point_in_world_m: &Vec3,
    joints: &[usize],
    jac_pos: &mut [Vec3],
    mut jac_rot: Option<&mut [Vec3]>,
) -> Result<(), KinError> {
    if jac_pos.len() != joints.len() {
        return Err(KinError::Length { what: "position Jacobian columns", got: jac_pos.len(), expected: joints.len() });
    }
    if let Some(r) = jac_rot.as_deref() {
        if r.len() != joints.len() {
            return Err(KinError::Length { what: "rotation Jacobian columns", got: r.len(), expected: joints.len() });
        }
    }
    for (k, &j) in joints.iter().enumerate() {
        let jnt = model.joints().get(j).ok_or(KinError::Length { what: "joint index", got: j, expected: model.joints().len() })?;
        let axis = poses.joint_axis_in_world[j];
        let moves = model.is_ancestor(jnt.body, body);
        let (p, r) = match (jnt.kind, moves) {
            (_, false) => ([0.0; 3], [0.0; 3]),
            (JointKind::Hinge, true) => (math::cross(&axis, &math::sub(point_in_world_m, &poses.joint_anchor_in_world_m[j])), axis),
            (JointKind::Slide, true) => (axis, [0.0; 3]),
            (kind, true) => {
                return Err(KinError::JointKind {
                    name: jnt.name.clone(),
                    kind: kind.as_str(),
                    need: "Jacobian chains take hinge and slide joints only",
                })
            }
        };
        jac_pos[k] = p;
        if let Some(rj) = jac_rot.as_deref_mut() {
            rj[k] = r;
        }
    }
    Ok(())
}
