//! Resampling motion to another frame rate, for any pair of rates (100 Hz → 30 Hz is not an
//! integer step). Target frame k lies at time t = k/dst, i.e. at source position s = t·src;
//! values are interpolated between frames ⌊s⌋ and ⌈s⌉ (rotations by shortest-path quaternion
//! slerp, everything else linearly), and s is clamped to the source range. The output has as
//! many frames as fit in the source duration (n−1)/src.
use crate::rotation::{aa_to_quat, quat_to_aa};

/// One target frame: source frames `i0`, `i1` and the weight of `i1`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Sample {
    i0: usize,
    i1: usize,
    w: f64,
}

/// Frames at `dst` Hz that cover `n` frames at `src` Hz (0 for an empty source).
pub fn frame_count(n: usize, src: f64, dst: f64) -> Result<usize, String> {
    check_rates(src, dst)?;
    if n == 0 {
        return Ok(0);
    }
    // The tolerance keeps an exact fit (e.g. 121 frames at 120 Hz → 31 at 30 Hz) from being lost
    // to rounding.
    let last = ((n - 1) as f64 * dst / src + 1e-9).floor();
    Ok(last as usize + 1)
}

fn check_rates(src: f64, dst: f64) -> Result<(), String> {
    if !(src.is_finite() && src > 0.0 && dst.is_finite() && dst > 0.0) {
        return Err(format!("frame rates must be positive and finite, got {src} Hz → {dst} Hz"));
    }
    Ok(())
}

fn samples(n: usize, src: f64, dst: f64) -> Result<Vec<Sample>, String> {
    let m = frame_count(n, src, dst)?;
    let last = (n.max(1) - 1) as f64;
    Ok((0..m)
        .map(|k| {
            let s = (k as f64 * src / dst).clamp(0.0, last);
            let i0 = s.floor() as usize;
            let i1 = (i0 + 1).min(n - 1);
            Sample { i0, i1, w: if i1 == i0 { 0.0 } else { s - i0 as f64 } }
        })
        .collect())
}

/// `values` holds `n` frames of `width` numbers each; `what` names them in messages.
fn frames_of(values: &[f32], width: usize, what: &str) -> Result<usize, String> {
    if width == 0 || !values.len().is_multiple_of(width) {
        return Err(format!("{what}: {} values do not make whole frames of {width}", values.len()));
    }
    Ok(values.len() / width)
}

/// Linear interpolation of `n × width` values (translations, any per-frame numbers).
pub fn resample_linear(values: &[f32], width: usize, src: f64, dst: f64) -> Result<Vec<f32>, String> {
    let n = frames_of(values, width, "values")?;
    let frame = |i: usize| &values[i * width..(i + 1) * width];
    let mut out = Vec::new();
    for s in samples(n, src, dst)? {
        let (a, b) = (frame(s.i0), frame(s.i1));
        out.extend(a.iter().zip(b).map(|(&x, &y)| (f64::from(x) + s.w * (f64::from(y) - f64::from(x))) as f32));
    }
    Ok(out)
}

/// Shortest-path slerp of unit quaternions (w, x, y, z), in f64.
fn slerp(a: [f64; 4], b: [f64; 4], t: f64) -> [f64; 4] {
    let d: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    let (b, d) = if d < 0.0 { (b.map(|x| -x), -d) } else { (b, d) };
    let (wa, wb) = if d > 1.0 - 1e-12 {
        (1.0 - t, t) // (nearly) equal rotations: the linear limit of slerp
    } else {
        let theta = d.min(1.0).acos();
        let s = theta.sin();
        (((1.0 - t) * theta).sin() / s, (t * theta).sin() / s)
    };
    let q: [f64; 4] = std::array::from_fn(|i| wa * a[i] + wb * b[i]);
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-300);
    q.map(|x| x / n)
}

fn unit(q: &[f32]) -> [f64; 4] {
    let q = [q[0], q[1], q[2], q[3]].map(f64::from);
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-300);
    q.map(|x| x / n)
}

/// `(n, joints, 4)` quaternions (w, x, y, z) → `(m, joints, 4)` by slerp.
pub fn resample_quat(quats: &[f32], joints: usize, src: f64, dst: f64) -> Result<Vec<f32>, String> {
    let n = frames_of(quats, joints * 4, "quaternions")?;
    let q = |f: usize, j: usize| unit(&quats[(f * joints + j) * 4..(f * joints + j) * 4 + 4]);
    let mut out = Vec::new();
    for s in samples(n, src, dst)? {
        for j in 0..joints {
            out.extend(slerp(q(s.i0, j), q(s.i1, j), s.w).map(|x| x as f32));
        }
    }
    Ok(out)
}

/// `(n, joints, 3)` axis-angle → `(m, joints, 3)` by slerp. Frames that land exactly on a source
/// frame are copied unchanged (so 120 Hz → 30 Hz is an exact decimation).
pub fn resample_aa(poses: &[f32], joints: usize, src: f64, dst: f64) -> Result<Vec<f32>, String> {
    let n = frames_of(poses, joints * 3, "axis-angle poses")?;
    let aa = |f: usize, j: usize| -> [f32; 3] {
        let i = (f * joints + j) * 3;
        [poses[i], poses[i + 1], poses[i + 2]]
    };
    let mut out = Vec::new();
    for s in samples(n, src, dst)? {
        for j in 0..joints {
            if s.w == 0.0 {
                out.extend(aa(s.i0, j));
                continue;
            }
            let (a, b) = (unit(&aa_to_quat(aa(s.i0, j))), unit(&aa_to_quat(aa(s.i1, j))));
            out.extend(quat_to_aa(slerp(a, b, s.w).map(|x| x as f32)));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_counts_follow_the_duration() {
        assert_eq!(frame_count(120, 120.0, 30.0).unwrap(), 30); // 0.9917 s → 0..29/30
        assert_eq!(frame_count(121, 120.0, 30.0).unwrap(), 31);
        assert_eq!(frame_count(101, 100.0, 30.0).unwrap(), 31);
        assert_eq!(frame_count(100, 100.0, 30.0).unwrap(), 30);
        assert_eq!(frame_count(1, 50.0, 30.0).unwrap(), 1);
        assert_eq!(frame_count(0, 50.0, 30.0).unwrap(), 0);
        assert!(frame_count(10, 0.0, 30.0).is_err() && frame_count(10, 30.0, f64::NAN).is_err());
    }

    #[test]
    fn linear_at_non_integer_steps() {
        let v: Vec<f32> = (0..11).map(|i| i as f32 * 2.0).collect(); // 100 Hz, x = 200 t
        let out = resample_linear(&v, 1, 100.0, 30.0).unwrap();
        assert_eq!(out.len(), 4); // t = 0, 1/30, 2/30, 3/30 ≤ 0.1 s
        for (k, x) in out.iter().enumerate() {
            assert!((x - 200.0 * k as f32 / 30.0).abs() < 1e-5, "{k}: {x}");
        }
    }

    #[test]
    fn constant_velocity_rotation_is_reproduced() {
        // Rotation about a fixed axis at 2 rad/s sampled at 50 Hz for 1 s.
        let axis = [0.6f32, 0.0, 0.8];
        let aa: Vec<f32> = (0..51).flat_map(|f| axis.map(|a| a * 2.0 * f as f32 / 50.0)).collect();
        let out = resample_aa(&aa, 1, 50.0, 30.0).unwrap();
        assert_eq!(out.len(), 31 * 3);
        for (k, r) in out.chunks_exact(3).enumerate() {
            let want = axis.map(|a| a * 2.0 * k as f32 / 30.0);
            assert!(r.iter().zip(want).all(|(x, y)| (x - y).abs() < 1e-6), "{k}: {r:?} vs {want:?}");
        }
    }

    #[test]
    fn slerp_takes_the_short_way_and_quats_keep_unit_length() {
        // q and −q are the same rotation: halfway must stay there, not pass through identity.
        let q = [0.0f32, 1.0, 0.0, 0.0];
        let out = resample_quat(&[q, q.map(|x| -x)].concat(), 1, 2.0, 4.0).unwrap();
        assert_eq!(out.len(), 3 * 4);
        assert!((out[4].abs() - 0.0).abs() < 1e-7 && (out[5].abs() - 1.0).abs() < 1e-7);
        assert!(resample_quat(&[1.0, 0.0, 0.0], 1, 1.0, 1.0).is_err());
    }
}
