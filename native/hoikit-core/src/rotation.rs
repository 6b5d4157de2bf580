//! Rotation conversions. Matrices are row-major `[f32; 9]`; quaternions are (w, x, y, z).
//! Axis-angle follows smplx `batch_rodrigues`; the two 6D conventions are those of
//! official-models.md §1.4 (row 6D = pytorch3d / GOAL / GRIP, column 6D = GrabNet).

pub type Mat3 = [f32; 9];

pub const IDENTITY: Mat3 = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

/// smplx `batch_rodrigues`: θ = ‖r + 1e-8‖ (the epsilon is added to every component before the
/// norm, which keeps the zero rotation finite), k = r/θ, R = I + sinθ K + (1 − cosθ) K².
pub fn aa_to_mat(r: [f32; 3]) -> Mat3 {
    let r = r.map(f64::from);
    let theta = r.iter().map(|x| (x + 1e-8) * (x + 1e-8)).sum::<f64>().sqrt();
    let k = r.map(|x| x / theta);
    let (s, c) = theta.sin_cos();
    let kk = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    let mut m = [0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            let k2: f64 = (0..3).map(|l| kk[i][l] * kk[l][j]).sum();
            let id = if i == j { 1.0 } else { 0.0 };
            m[i * 3 + j] = (id + s * kk[i][j] + (1.0 - c) * k2) as f32;
        }
    }
    m
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    let n = dot(v, v).sqrt().max(1e-12);
    v.map(|x| x / n)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Gram–Schmidt on two 3-vectors → an orthonormal frame (b1, b2, b3).
fn gram_schmidt(a1: [f64; 3], a2: [f64; 3]) -> [[f64; 3]; 3] {
    let b1 = normalize(a1);
    let d = dot(b1, a2);
    let b2 = normalize([a2[0] - d * b1[0], a2[1] - d * b1[1], a2[2] - d * b1[2]]);
    [b1, b2, cross(b1, b2)]
}

/// Row 6D (pytorch3d `rotation_6d_to_matrix`): the two vectors become the first two ROWS.
pub fn rot6d_row_to_mat(d: [f32; 6]) -> Mat3 {
    let d = d.map(f64::from);
    let rows = gram_schmidt([d[0], d[1], d[2]], [d[3], d[4], d[5]]);
    let mut m = [0f32; 9];
    for (i, row) in rows.iter().enumerate() {
        for j in 0..3 {
            m[i * 3 + j] = row[j] as f32;
        }
    }
    m
}

/// Column 6D (GrabNet `CRot2rotmat`): `[a,b,c,d,e,f]` is the 3×2 matrix `[[a,b],[c,d],[e,f]]`,
/// whose two COLUMNS are orthonormalised into the first two columns of R.
pub fn rot6d_col_to_mat(d: [f32; 6]) -> Mat3 {
    let d = d.map(f64::from);
    let cols = gram_schmidt([d[0], d[2], d[4]], [d[1], d[3], d[5]]);
    let mut m = [0f32; 9];
    for (j, col) in cols.iter().enumerate() {
        for i in 0..3 {
            m[i * 3 + j] = col[i] as f32;
        }
    }
    m
}

pub fn mat_to_rot6d_row(m: &Mat3) -> [f32; 6] {
    [m[0], m[1], m[2], m[3], m[4], m[5]]
}

pub fn mat_to_rot6d_col(m: &Mat3) -> [f32; 6] {
    [m[0], m[1], m[3], m[4], m[6], m[7]]
}

/// Rotation matrix → unit quaternion (w, x, y, z) with w ≥ 0 (Shepperd's method, stable for
/// every angle).
pub fn mat_to_quat(m: &Mat3) -> [f32; 4] {
    let m = m.map(f64::from);
    let (m00, m01, m02, m10, m11, m12, m20, m21, m22) = (m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]);
    let tr = m00 + m11 + m22;
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s]
    } else if m00 > m11 && m00 > m22 {
        let s = (1.0 + m00 - m11 - m22).sqrt() * 2.0;
        [(m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s]
    } else if m11 > m22 {
        let s = (1.0 + m11 - m00 - m22).sqrt() * 2.0;
        [(m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s]
    } else {
        let s = (1.0 + m22 - m00 - m11).sqrt() * 2.0;
        [(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s]
    };
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    q.map(|x| (sign * x / n) as f32)
}

pub fn quat_to_mat(q: [f32; 4]) -> Mat3 {
    let n = q.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt().max(1e-12);
    let [w, x, y, z] = q.map(|v| v as f64 / n);
    [
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
        2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
        2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y),
    ]
    .map(|v| v as f32)
}

/// Quaternion → axis-angle with angle in [0, π].
pub fn quat_to_aa(q: [f32; 4]) -> [f32; 3] {
    let [w, x, y, z] = q.map(f64::from);
    let (w, x, y, z) = if w < 0.0 { (-w, -x, -y, -z) } else { (w, x, y, z) };
    let s = (x * x + y * y + z * z).sqrt();
    let angle = 2.0 * s.atan2(w);
    // angle/s → 2/w as s → 0 (first-order expansion), avoiding 0/0.
    let f = if s > 1e-12 { angle / s } else { 2.0 / w.max(1e-12) };
    [x * f, y * f, z * f].map(|v| v as f32)
}

/// Axis-angle → quaternion; exact (no epsilon), used for Blender pose bones.
pub fn aa_to_quat(r: [f32; 3]) -> [f32; 4] {
    let r = r.map(f64::from);
    let theta = dot(r, r).sqrt();
    let half = 0.5 * theta;
    let f = if theta > 1e-12 { half.sin() / theta } else { 0.5 };
    [half.cos(), r[0] * f, r[1] * f, r[2] * f].map(|v| v as f32)
}

pub fn mat_to_aa(m: &Mat3) -> [f32; 3] {
    quat_to_aa(mat_to_quat(m))
}

/// Pose features of smplx: `(R_j − I)` row-major for joints 1..J, appended into `out` (9·(J−1)).
pub fn pose_features(rotmats: &[Mat3], out: &mut [f32]) {
    for (chunk, r) in out.chunks_exact_mut(9).zip(&rotmats[1..]) {
        for (k, (o, &x)) in chunk.iter_mut().zip(r).enumerate() {
            *o = x - IDENTITY[k];
        }
    }
}

pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            m[i * 3 + j] = (0..3).map(|k| a[i * 3 + k] * b[k * 3 + j]).sum();
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f32], b: &[f32], tol: f32) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn rodrigues_of_quarter_turn_about_z() {
        let m = aa_to_mat([0.0, 0.0, std::f32::consts::FRAC_PI_2]);
        assert!(close(&m, &[0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0], 1e-6));
    }

    #[test]
    fn zero_rotation_is_identity() {
        assert!(close(&aa_to_mat([0.0; 3]), &IDENTITY, 1e-7));
        assert!(close(&quat_to_aa([1.0, 0.0, 0.0, 0.0]), &[0.0; 3], 0.0));
    }

    #[test]
    fn conversions_round_trip() {
        for aa in [[0.3f32, -1.2, 0.7], [3.1, 0.01, -0.02], [1e-5, 2e-5, 0.0], [0.0, -2.9, 0.4]] {
            let m = aa_to_mat(aa);
            assert!(close(&mat_to_aa(&m), &aa, 2e-5), "{aa:?}");
            assert!(close(&quat_to_mat(aa_to_quat(aa)), &m, 1e-6));
            assert!(close(&rot6d_row_to_mat(mat_to_rot6d_row(&m)), &m, 1e-6));
            assert!(close(&rot6d_col_to_mat(mat_to_rot6d_col(&m)), &m, 1e-6));
        }
    }

    #[test]
    fn six_d_conventions_differ_on_the_same_numbers() {
        let d = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        // Row: rows (1,0,0),(0,0,1)... ; column: columns (1,0,0),(0,0,0)->... they are not equal.
        assert_ne!(rot6d_row_to_mat([1.0, 0.2, 0.0, 0.0, 1.0, 0.3]), rot6d_col_to_mat([1.0, 0.2, 0.0, 0.0, 1.0, 0.3]));
        assert!(close(&rot6d_row_to_mat(d), &IDENTITY, 1e-7));
    }
}
