//! Quaternion helpers (w, x, y, z), written to match holosoma_inference's `utils/math/quat.py` and
//! unitree_rl_gym's `get_gravity_orientation`.

/// Hamilton product a·b.
#[inline]
pub fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [w1, x1, y1, z1] = a;
    let [w2, x2, y2, z2] = b;
    [
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ]
}

/// Conjugate (the inverse of a unit quaternion).
#[inline]
pub fn quat_conj(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// v rotated by q⁻¹ (world vector → body frame), as holosoma's `quat_rotate_inverse`.
#[inline]
pub fn rotate_inverse(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let w = q[0];
    let u = [q[1], q[2], q[3]];
    let a = 2.0 * w * w - 1.0;
    let c = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
    let d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    [0, 1, 2].map(|i| v[i] * a - c[i] * w * 2.0 + u[i] * d * 2.0)
}

/// Gravity direction (0, 0, −1) in the body frame.
#[inline]
pub fn projected_gravity(q: [f64; 4]) -> [f64; 3] {
    rotate_inverse(q, [0.0, 0.0, -1.0])
}

/// Rotation matrix (row-major) of a quaternion (normalised on the fly, as holosoma's `matrix_from_quat`).
#[inline]
pub fn matrix(q: [f64; 4]) -> [[f64; 3]; 3] {
    let [r, i, j, k] = q;
    let s = 2.0 / (r * r + i * i + j * j + k * k);
    [
        [1.0 - s * (j * j + k * k), s * (i * j - k * r), s * (i * k + j * r)],
        [s * (i * j + k * r), 1.0 - s * (i * i + k * k), s * (j * k - i * r)],
        [s * (i * k - j * r), s * (j * k + i * r), 1.0 - s * (i * i + j * j)],
    ]
}

/// Yaw (ZYX) of a quaternion.
#[inline]
pub fn yaw(q: [f64; 4]) -> f64 {
    let [w, x, y, z] = q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// Quaternion of a rotation about z.
#[inline]
pub fn yaw_quat(yaw: f64) -> [f64; 4] {
    [(yaw * 0.5).cos(), 0.0, 0.0, (yaw * 0.5).sin()]
}

/// Removes a yaw offset: rot_z(−yaw)·q (identity below 1e-6 rad, as holosoma).
#[inline]
pub fn remove_yaw(q: [f64; 4], yaw: f64) -> [f64; 4] {
    if yaw.abs() < 1e-6 {
        q
    } else {
        quat_mul(yaw_quat(-yaw), q)
    }
}

/// The 6-D orientation observation: first two columns of rot(body⁻¹·reference), row-major.
#[inline]
pub fn ori_6d(body: [f64; 4], reference: [f64; 4]) -> [f64; 6] {
    let m = matrix(quat_mul(quat_conj(body), reference));
    [m[0][0], m[0][1], m[1][0], m[1][1], m[2][0], m[2][1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gravity_matches_rl_gym_formula() {
        let q = [0.9, 0.1, -0.3, 0.2];
        let n = (q.iter().map(|v| v * v).sum::<f64>()).sqrt();
        let q = q.map(|v| v / n);
        let [w, x, y, z] = q;
        let rlgym = [2.0 * (-z * x + w * y), -2.0 * (z * y + w * x), 1.0 - 2.0 * (w * w + z * z)];
        let g = projected_gravity(q);
        for i in 0..3 {
            assert!((g[i] - rlgym[i]).abs() < 1e-12, "{g:?} vs {rlgym:?}");
        }
    }

    #[test]
    fn identity_orientation_is_first_two_columns_of_identity() {
        let o = ori_6d([1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(o, [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn remove_yaw_zeroes_yaw() {
        let q = quat_mul(yaw_quat(0.7), [0.99, 0.05, 0.1, 0.0].map(|v| v / (0.99f64 * 0.99 + 0.0025 + 0.01).sqrt()));
        let r = remove_yaw(q, yaw(q));
        assert!(yaw(r).abs() < 1e-9);
    }
}
