//! Keypoints: 3D positions of selected links (or sites), the targets an ExBody-style tracker takes, in the
//! world and in the root body's (pelvis) frame.
use crate::math::{self, Vec3};
use crate::{KinError, Model, Poses};

/// The G1's default keypoints; every name is a body of holosoma's `g1_29dof.xml` except the two palms,
/// which are its `left_palm` / `right_palm` sites (8 cm along x of the wrist_yaw_link: the rubber hand's centre).
///
/// | keypoint | link (frame origin = joint centre) |
/// |---|---|
/// | root, torso | `pelvis`, `torso_link` (waist joints) |
/// | hips | `{left,right}_hip_roll_link` (hip pitch/roll axes meet here) |
/// | knees | `{left,right}_knee_link` |
/// | ankles | `{left,right}_ankle_roll_link` (ankle pitch/roll) |
/// | shoulders | `{left,right}_shoulder_roll_link` (shoulder pitch/roll) |
/// | elbows | `{left,right}_elbow_link` |
/// | wrists | `{left,right}_wrist_roll_link` |
/// | hands | `{left,right}_palm` (sites) |
pub const G1_DEFAULT_KEYPOINTS: &[&str] = &[
    "pelvis",
    "torso_link",
    "left_hip_roll_link",
    "left_knee_link",
    "left_ankle_roll_link",
    "right_hip_roll_link",
    "right_knee_link",
    "right_ankle_roll_link",
    "left_shoulder_roll_link",
    "left_elbow_link",
    "left_wrist_roll_link",
    "left_palm",
    "right_shoulder_roll_link",
    "right_elbow_link",
    "right_wrist_roll_link",
    "right_palm",
];

/// A point fixed in a body: a body's origin, or a site.
#[derive(Debug, Clone)]
pub struct Keypoint {
    /// The body's or site's name.
    pub name: String,
    /// The body the point is fixed in.
    pub body: usize,
    /// The point in that body's frame (m): zero for a body origin, `site_pos` for a site.
    pub offset_in_body_m: Vec3,
}

/// An ordered set of keypoints and the body whose frame [`KeypointSet::in_frame`] reports in.
#[derive(Debug, Clone)]
pub struct KeypointSet {
    /// The keypoints, in output order.
    pub keypoints: Vec<Keypoint>,
    /// The body whose frame [`KeypointSet::in_frame`] reports in (default: the root body).
    pub frame_body: usize,
}

impl KeypointSet {
    /// Keypoints named by body (its frame origin) or, where no body has the name, by site; reported in the
    /// root body's frame.
    pub fn new<S: AsRef<str>>(model: &Model, names: &[S]) -> Result<Self, KinError> {
        let mut keypoints = Vec::with_capacity(names.len());
        for n in names {
            let n = n.as_ref();
            let kp = match model.body_index(n) {
                Ok(body) => Keypoint { name: n.into(), body, offset_in_body_m: [0.0; 3] },
                Err(e) => match model.site_index(n) {
                    Some(s) => {
                        let site = &model.sites()[s];
                        Keypoint { name: n.into(), body: site.body, offset_in_body_m: site.pos_in_body_m }
                    }
                    None => return Err(e),
                },
            };
            keypoints.push(kp);
        }
        let frame_body = model.root_body().unwrap_or(0);
        Ok(Self { keypoints, frame_body })
    }

    /// [`G1_DEFAULT_KEYPOINTS`] (needs the 29-DoF G1: the legs-only model has no arms).
    pub fn g1_default(model: &Model) -> Result<Self, KinError> {
        Self::new(model, G1_DEFAULT_KEYPOINTS)
    }

    /// Reports [`KeypointSet::in_frame`] in body `name`'s frame instead (e.g. `torso_link`).
    pub fn with_frame_body(mut self, model: &Model, name: &str) -> Result<Self, KinError> {
        self.frame_body = model.body_index(name)?;
        Ok(self)
    }

    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }
    /// Whether the set has no keypoints.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// World positions (m) into `out` (one per keypoint).
    pub fn world(&self, poses: &Poses, out: &mut [Vec3]) -> Result<(), KinError> {
        check_len(out.len(), self.len())?;
        for (o, k) in out.iter_mut().zip(&self.keypoints) {
            *o = poses.point_in_world(k.body, &k.offset_in_body_m);
        }
        Ok(())
    }

    /// Positions (m) in `frame_body`'s frame (the pelvis by default) into `out`.
    pub fn in_frame(&self, poses: &Poses, out: &mut [Vec3]) -> Result<(), KinError> {
        check_len(out.len(), self.len())?;
        let (x, r) = (&poses.pos_in_world_m[self.frame_body], &poses.rot_in_world[self.frame_body]);
        for (o, k) in out.iter_mut().zip(&self.keypoints) {
            let w = poses.point_in_world(k.body, &k.offset_in_body_m);
            *o = math::mul_mat_t_vec(r, &math::sub(&w, x));
        }
        Ok(())
    }
}

fn check_len(got: usize, expected: usize) -> Result<(), KinError> {
    if got != expected {
        return Err(KinError::Length { what: "keypoint output", got, expected });
    }
    Ok(())
}

/// World positions (m) of the origins of `bodies` into `out`.
pub fn keypoints_world(poses: &Poses, bodies: &[usize], out: &mut [Vec3]) -> Result<(), KinError> {
    check_len(out.len(), bodies.len())?;
    for (o, &b) in out.iter_mut().zip(bodies) {
        *o = poses.pos_in_world_m[b];
    }
    Ok(())
}

/// Positions (m) of the origins of `bodies` in body `frame_body`'s frame (e.g. the pelvis) into `out`.
pub fn keypoints_in_body_frame(poses: &Poses, frame_body: usize, bodies: &[usize], out: &mut [Vec3]) -> Result<(), KinError> {
    check_len(out.len(), bodies.len())?;
    let (x, r) = (&poses.pos_in_world_m[frame_body], &poses.rot_in_world[frame_body]);
    for (o, &b) in out.iter_mut().zip(bodies) {
        *o = math::mul_mat_t_vec(r, &math::sub(&poses.pos_in_world_m[b], x));
    }
    Ok(())
}
