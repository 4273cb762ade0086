//! The quaternion and frame operations of MuJoCo's `engine_util_spatial.c`, in the same arithmetic order,
//! so that FK reproduces `mj_kinematics` to rounding (~1e-15), not merely to tolerance.
//! Quaternions are `[w, x, y, z]`; matrices are row-major `[f64; 9]`.

/// A quaternion `[w, x, y, z]` (unit where it is an orientation).
pub type Quat = [f64; 4];
/// A 3-vector (a position in m, an axis, an angular velocity...).
pub type Vec3 = [f64; 3];
/// A 3×3 matrix, row-major.
pub type Mat3 = [f64; 9];

/// The identity rotation.
pub const QUAT_IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

/// `mju_mulQuat`: `q1 * q2`.
#[inline]
pub fn mul_quat(q1: &Quat, q2: &Quat) -> Quat {
    [
        q1[0] * q2[0] - q1[1] * q2[1] - q1[2] * q2[2] - q1[3] * q2[3],
        q1[0] * q2[1] + q1[1] * q2[0] + q1[2] * q2[3] - q1[3] * q2[2],
        q1[0] * q2[2] - q1[1] * q2[3] + q1[2] * q2[0] + q1[3] * q2[1],
        q1[0] * q2[3] + q1[1] * q2[2] - q1[2] * q2[1] + q1[3] * q2[0],
    ]
}

/// `mju_rotVecQuat`: rotate `v` by unit quaternion `q`.
#[inline]
pub fn rot_vec_quat(v: &Vec3, q: &Quat) -> Vec3 {
    if v[0] == 0.0 && v[1] == 0.0 && v[2] == 0.0 {
        return [0.0; 3];
    }
    if q[0] == 1.0 && q[1] == 0.0 && q[2] == 0.0 && q[3] == 0.0 {
        return *v;
    }
    let tmp = [q[0] * v[0] + q[2] * v[2] - q[3] * v[1], q[0] * v[1] + q[3] * v[0] - q[1] * v[2], q[0] * v[2] + q[1] * v[1] - q[2] * v[0]];
    [
        v[0] + 2.0 * (q[2] * tmp[2] - q[3] * tmp[1]),
        v[1] + 2.0 * (q[3] * tmp[0] - q[1] * tmp[2]),
        v[2] + 2.0 * (q[1] * tmp[1] - q[2] * tmp[0]),
    ]
}

/// `mju_axisAngle2Quat`: `axis` must be unit length.
#[inline]
pub fn axis_angle_quat(axis: &Vec3, angle_rad: f64) -> Quat {
    if angle_rad == 0.0 {
        return QUAT_IDENTITY;
    }
    let (s, c) = (angle_rad * 0.5).sin_cos();
    [c, axis[0] * s, axis[1] * s, axis[2] * s]
}

/// `mju_normalize4`: a (near) zero-length quaternion becomes the identity, as in MuJoCo (`mjMINVAL` = 1e-15).
#[inline]
pub fn normalize_quat(q: &mut Quat) {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n < 1e-15 {
        *q = QUAT_IDENTITY;
    } else if (n - 1.0).abs() > 1e-15 {
        let inv = 1.0 / n;
        for v in q.iter_mut() {
            *v *= inv;
        }
    }
}

/// `mju_quat2Mat`.
#[inline]
pub fn quat_to_mat(q: &Quat) -> Mat3 {
    if q[0] == 1.0 && q[1] == 0.0 && q[2] == 0.0 && q[3] == 0.0 {
        return [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    }
    let q00 = q[0] * q[0];
    let q01 = q[0] * q[1];
    let q02 = q[0] * q[2];
    let q03 = q[0] * q[3];
    let q11 = q[1] * q[1];
    let q12 = q[1] * q[2];
    let q13 = q[1] * q[3];
    let q22 = q[2] * q[2];
    let q23 = q[2] * q[3];
    let q33 = q[3] * q[3];
    [
        q00 + q11 - q22 - q33,
        2.0 * (q12 - q03),
        2.0 * (q13 + q02),
        2.0 * (q12 + q03),
        q00 - q11 + q22 - q33,
        2.0 * (q23 - q01),
        2.0 * (q13 - q02),
        2.0 * (q23 + q01),
        q00 - q11 - q22 + q33,
    ]
}

/// `mju_mulMatVec3`.
#[inline]
pub fn mul_mat_vec(m: &Mat3, v: &Vec3) -> Vec3 {
    [m[0] * v[0] + m[1] * v[1] + m[2] * v[2], m[3] * v[0] + m[4] * v[1] + m[5] * v[2], m[6] * v[0] + m[7] * v[1] + m[8] * v[2]]
}

/// `Mᵀ v`.
#[inline]
pub fn mul_mat_t_vec(m: &Mat3, v: &Vec3) -> Vec3 {
    [m[0] * v[0] + m[3] * v[1] + m[6] * v[2], m[1] * v[0] + m[4] * v[1] + m[7] * v[2], m[2] * v[0] + m[5] * v[1] + m[8] * v[2]]
}

/// `a + b`.
#[inline]
pub fn add(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// `a − b`.
#[inline]
pub fn sub(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The cross product `a × b`.
#[inline]
pub fn cross(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// The Euclidean length of `a`.
#[inline]
pub fn norm(a: &Vec3) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Rotation matrix (row-major, orthonormal) to unit quaternion with `w ≥ 0` (Shepperd's method).
pub fn mat_to_quat(m: &Mat3) -> Quat {
    let tr = m[0] + m[4] + m[8];
    let mut q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [0.25 * s, (m[7] - m[5]) / s, (m[2] - m[6]) / s, (m[3] - m[1]) / s]
    } else if m[0] > m[4] && m[0] > m[8] {
        let s = (1.0 + m[0] - m[4] - m[8]).sqrt() * 2.0;
        [(m[7] - m[5]) / s, 0.25 * s, (m[1] + m[3]) / s, (m[2] + m[6]) / s]
    } else if m[4] > m[8] {
        let s = (1.0 + m[4] - m[0] - m[8]).sqrt() * 2.0;
        [(m[2] - m[6]) / s, (m[1] + m[3]) / s, 0.25 * s, (m[5] + m[7]) / s]
    } else {
        let s = (1.0 + m[8] - m[0] - m[4]).sqrt() * 2.0;
        [(m[3] - m[1]) / s, (m[2] + m[6]) / s, (m[5] + m[7]) / s, 0.25 * s]
    };
    if q[0] < 0.0 {
        for v in q.iter_mut() {
            *v = -*v;
        }
    }
    normalize_quat(&mut q);
    q
}

/// Rotation vector (axis · angle, angle in [0, π]) of a unit quaternion.
pub fn quat_to_rotvec(q: &Quat) -> Vec3 {
    let (w, v) = if q[0] < 0.0 { (-q[0], [-q[1], -q[2], -q[3]]) } else { (q[0], [q[1], q[2], q[3]]) };
    let s = norm(&v);
    if s < 1e-12 {
        return [2.0 * v[0], 2.0 * v[1], 2.0 * v[2]];
    }
    let angle = 2.0 * s.atan2(w);
    [v[0] / s * angle, v[1] / s * angle, v[2] / s * angle]
}

/// The conjugate of `q` (the inverse rotation of a unit quaternion).
#[inline]
pub fn conj(q: &Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}
