//! Quaternion helpers (`[w, x, y, z]`, unit) for composing end-effector targets from delta
//! actions the way the MuJoCo sim does (rotation applied on the left, about the EE's position).

/// The unit quaternion of an axis-angle vector (rad).
pub fn axis_angle(r: [f64; 3]) -> [f64; 4] {
    let a = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if a < 1e-12 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let s = (a / 2.0).sin() / a;
    [(a / 2.0).cos(), r[0] * s, r[1] * s, r[2] * s]
}

/// The axis-angle vector of a unit quaternion (the shorter rotation).
pub fn log(q: [f64; 4]) -> [f64; 3] {
    let q = if q[0] < 0.0 { q.map(|v| -v) } else { q };
    let s = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if s < 1e-12 {
        return [0.0; 3];
    }
    let a = 2.0 * s.atan2(q[0]);
    [q[1] * a / s, q[2] * a / s, q[3] * a / s]
}

/// Hamilton product `a ⊗ b`.
pub fn mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// The conjugate (inverse of a unit quaternion).
pub fn conj(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// `q / |q|` (identity for a zero quaternion).
pub fn normalize(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n > 0.0 { q.map(|v| v / n) } else { [1.0, 0.0, 0.0, 0.0] }
}

/// ROS order `[x, y, z, w]` to `[w, x, y, z]`.
pub fn from_ros([x, y, z, w]: [f64; 4]) -> [f64; 4] {
    [w, x, y, z]
}

/// `[w, x, y, z]` to ROS order `[x, y, z, w]`.
pub fn to_ros([w, x, y, z]: [f64; 4]) -> [f64; 4] {
    [x, y, z, w]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_inverts_axis_angle() {
        for r in [[0.1, -0.2, 0.3], [0.0, 0.0, 0.0], [0.0, 0.0, -1.2]] {
            let back = log(axis_angle(r));
            for i in 0..3 {
                assert!((back[i] - r[i]).abs() < 1e-12, "{r:?} -> {back:?}");
            }
        }
        let q = normalize([0.9, 0.1, -0.3, 0.2]);
        let d = mul(axis_angle([0.05, 0.0, 0.1]), q);
        let r = log(mul(d, conj(q)));
        assert!((r[0] - 0.05).abs() < 1e-12 && r[1].abs() < 1e-12 && (r[2] - 0.1).abs() < 1e-12);
    }
}
