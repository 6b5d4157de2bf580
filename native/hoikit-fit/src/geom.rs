//! Small f64 geometry for the solvers: SO(3) exp/log and the inverse right Jacobian, skew
//! matrices, weighted Kabsch. (hoikit-core's `rotation` is f32 with smplx's epsilon semantics;
//! the solvers need f64 and exact derivatives.)
use glam::{DMat3, DQuat, DVec3};

/// [v]×, so that skew(v) * x = v × x.
pub fn skew(v: DVec3) -> DMat3 {
    DMat3::from_cols(DVec3::new(0.0, v.z, -v.y), DVec3::new(-v.z, 0.0, v.x), DVec3::new(v.y, -v.x, 0.0))
}

pub fn exp_so3(w: DVec3) -> DMat3 {
    DMat3::from_quat(DQuat::from_scaled_axis(w))
}

/// Axis-angle with angle in [0, π] (quaternion with w ≥ 0, atan2 for precision at small angles).
pub fn log_so3(r: &DMat3) -> DVec3 {
    let q = DQuat::from_mat3(r).normalize();
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-12 {
        return v * 2.0;
    }
    v * (2.0 * s.atan2(q.w) / s)
}

/// J_r⁻¹(θ): maps a right increment exp(θ)·exp(δ) to the change of the axis-angle θ.
pub fn right_jacobian_inv(theta: DVec3) -> DMat3 {
    let t = theta.length();
    let k = skew(theta);
    // 1/t² − cot(t/2)/(2t), finite up to t = π; Taylor series near 0.
    let c = if t < 1e-4 { 1.0 / 12.0 + t * t / 720.0 } else { 1.0 / (t * t) - 1.0 / (2.0 * t * (0.5 * t).tan()) };
    DMat3::IDENTITY + k * 0.5 + (k * k) * c
}

/// Rotation R and translation t minimising Σ wᵢ ‖R·srcᵢ + t − dstᵢ‖² (None if the points do not
/// determine a rotation: fewer than 3 with weight, or all collinear).
pub fn kabsch(src: &[DVec3], dst: &[DVec3], w: &[f64]) -> Option<(DMat3, DVec3)> {
    let wsum: f64 = w.iter().sum();
    if w.iter().filter(|&&x| x > 0.0).count() < 3 || wsum <= 0.0 {
        return None;
    }
    let cs = src.iter().zip(w).map(|(p, &x)| *p * x).sum::<DVec3>() / wsum;
    let cd = dst.iter().zip(w).map(|(p, &x)| *p * x).sum::<DVec3>() / wsum;
    let mut h = nalgebra::Matrix3::<f64>::zeros();
    for ((s, d), &x) in src.iter().zip(dst).zip(w) {
        let (a, b) = (*s - cs, *d - cd);
        h += nalgebra::Vector3::new(a.x, a.y, a.z) * nalgebra::RowVector3::new(b.x, b.y, b.z) * x;
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    if svd.singular_values[1] < 1e-12 * svd.singular_values[0].max(1e-300) {
        return None;
    }
    let v = vt.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d)) * u.transpose();
    let rot = DMat3::from_cols_array(&[
        r[(0, 0)],
        r[(1, 0)],
        r[(2, 0)],
        r[(0, 1)],
        r[(1, 1)],
        r[(2, 1)],
        r[(0, 2)],
        r[(1, 2)],
        r[(2, 2)],
    ]);
    Some((rot, cd - rot * cs))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_log_round_trip_and_skew() {
        for w in [DVec3::new(0.3, -1.2, 0.7), DVec3::new(1e-9, 0.0, 2e-9), DVec3::new(0.0, 3.1, 0.0)] {
            assert!((log_so3(&exp_so3(w)) - w).length() < 1e-9, "{w}");
        }
        let (a, b) = (DVec3::new(1.0, 2.0, 3.0), DVec3::new(-0.5, 0.25, 2.0));
        assert!((skew(a) * b - a.cross(b)).length() < 1e-15);
    }

    #[test]
    fn right_jacobian_inverse_matches_finite_differences() {
        for theta in [DVec3::new(0.4, -0.9, 0.2), DVec3::new(1e-6, 0.0, 0.0), DVec3::new(0.0, 0.0, 3.0)] {
            let jinv = right_jacobian_inv(theta);
            let r = exp_so3(theta);
            for a in 0..3 {
                let mut d = DVec3::ZERO;
                d[a] = 1e-6;
                let fd = (log_so3(&(r * exp_so3(d))) - log_so3(&(r * exp_so3(-d)))) / 2e-6;
                assert!((fd - jinv.col(a)).length() < 1e-5, "{theta} axis {a}: {fd} vs {}", jinv.col(a));
            }
        }
    }

    #[test]
    fn kabsch_recovers_a_rigid_motion() {
        let src: Vec<DVec3> = (0..6).map(|i| DVec3::new(i as f64, (i * i) as f64 * 0.1, (i % 3) as f64)).collect();
        let (r, t) = (exp_so3(DVec3::new(0.2, 2.5, -0.4)), DVec3::new(0.1, -2.0, 3.0));
        let dst: Vec<DVec3> = src.iter().map(|p| r * *p + t).collect();
        let (r2, t2) = kabsch(&src, &dst, &[1.0; 6]).unwrap();
        assert!((r2 - r).to_cols_array().iter().all(|x| x.abs() < 1e-9));
        assert!((t2 - t).length() < 1e-9);
        assert!(kabsch(&src[..2], &dst[..2], &[1.0; 2]).is_none());
    }
}
