//! Rigid objects from their markers (issue 4 item 5): a weighted Kabsch fit per frame, the
//! object's reference shape either given (marker ↔ mesh correspondence) or estimated from the
//! marker constellation itself (weighted Procrustes mean of the frames that see every marker),
//! and gaps (fewer than 3 usable markers) bridged by slerp / linear interpolation and flagged.
//!
//! Convention: `observed[m] ≈ R · reference[m] + t` per frame. Units are the caller's (metres
//! from Python); frames with NaN or infinite coordinates count the marker as missing.
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

pub type Point = [f32; 3];

/// Per-frame flags (a bit set; 0 = fitted from its own markers with none rejected).
pub mod flags {
    /// Too few usable markers: the pose is interpolated between the fitted neighbours.
    pub const BRIDGED: u8 = 1;
    /// Before the first or after the last fitted frame: the nearest fitted pose is held.
    pub const HELD: u8 = 2;
    /// Markers farther than the outlier distance from their fitted place were left out.
    pub const OUTLIERS: u8 = 4;
    /// Three or more markers were visible but (nearly) collinear: no rotation, treated as a gap.
    pub const DEGENERATE: u8 = 8;
}

#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct RigidError(pub String);

fn err<T>(msg: impl Into<String>) -> Result<T, RigidError> {
    Err(RigidError(msg.into()))
}

/// Markers of one object over frames: `xyz` is frame-major `frames × markers × 3`.
#[derive(Clone, Copy)]
pub struct Markers<'a> {
    pub xyz: &'a [f32],
    pub frames: usize,
    pub markers: usize,
}

impl<'a> Markers<'a> {
    pub fn new(xyz: &'a [f32], markers: usize) -> Result<Self, RigidError> {
        if markers < 3 {
            return err(format!("a rigid object needs at least 3 markers, got {markers}"));
        }
        if !xyz.len().is_multiple_of(markers * 3) {
            return err(format!("{} marker values do not make whole frames of {markers} markers × 3", xyz.len()));
        }
        Ok(Markers { xyz, frames: xyz.len() / (markers * 3), markers })
    }

    /// Marker `m` in frame `f`, or None when missing or not finite.
    fn get(&self, f: usize, m: usize) -> Option<Vector3<f64>> {
        let i = (f * self.markers + m) * 3;
        let p = &self.xyz[i..i + 3];
        p.iter().all(|v| v.is_finite()).then(|| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
    }

    fn frame_complete(&self, f: usize) -> bool {
        (0..self.markers).all(|m| self.get(f, m).is_some())
    }
}

#[derive(Debug, Clone, Default)]
pub struct RigidOptions {
    /// Per-marker weights (≥ 0, not all 0); None = all 1.
    pub weights: Option<Vec<f32>>,
    /// The reference shape (one point per marker, object coordinates); None = estimate it.
    pub reference: Option<Vec<Point>>,
    /// A marker farther than this from its fitted place is left out (worst first, while more
    /// than 3 remain) and the frame refitted. None = keep every visible marker.
    pub outlier_distance: Option<f32>,
    /// Axes of an estimated reference from three of its markers (origin, a point on +Y, a point
    /// towards +Z), as ART stores each 6-DOF body (`TOOL1`, `TOOL1Y`, `TOOL1Z`). None = the
    /// marker centroid and the orientation of the first frame that sees every marker.
    pub axes: Option<[usize; 3]>,
}

#[derive(Debug, Clone)]
pub struct RigidFit {
    /// The reference shape used (given or estimated), one point per marker.
    pub reference: Vec<Point>,
    /// Per frame, row-major 3×3.
    pub rotations: Vec<[f32; 9]>,
    pub translations: Vec<Point>,
    /// RMS distance over the markers used by the fit (all visible ones for bridged/held frames);
    /// NaN where no marker is visible.
    pub rms: Vec<f32>,
    /// `frames × markers` distances of each visible marker from its fitted place (NaN: missing).
    pub residuals: Vec<f32>,
    /// Markers used by each frame's own fit (0 for bridged/held frames).
    pub used: Vec<u8>,
    pub flags: Vec<u8>,
}

impl RigidFit {
    /// Frames fitted from their own markers (neither bridged nor held).
    pub fn fitted_frames(&self) -> usize {
        self.flags.iter().filter(|&&f| f & (flags::BRIDGED | flags::HELD) == 0).count()
    }
}

/// Relative size of the second principal axis below which points count as collinear.
const COLLINEAR: f64 = 1e-6;
const PROCRUSTES_ITERATIONS: usize = 30;
/// Frames used to estimate a reference shape (evenly spread): plenty for a mean, bounded cost.
const REFERENCE_FRAMES: usize = 2000;

/// Fits every frame; see the module doc.
pub fn fit(markers: Markers<'_>, options: &RigidOptions) -> Result<RigidFit, RigidError> {
    let weights = check_weights(options.weights.as_deref(), markers.markers)?;
    let reference = match &options.reference {
        Some(r) => check_reference(r, markers.markers)?,
        None => estimate_reference(markers, &weights, options.axes)?,
    };
    let outlier = options.outlier_distance.map(f64::from);
    let frames: Vec<FrameFit> =
        (0..markers.frames).into_par_iter().map(|f| fit_frame(markers, f, &reference, &weights, outlier)).collect();
    if frames.iter().all(|f| f.pose.is_none()) {
        return err("no frame has 3 or more visible, non-collinear markers: nothing to fit");
    }
    let (poses, flags) = bridge(&frames);
    Ok(assemble(markers, &reference, &frames, &poses, flags))
}

fn check_weights(weights: Option<&[f32]>, m: usize) -> Result<Vec<f64>, RigidError> {
    let Some(w) = weights else { return Ok(vec![1.0; m]) };
    if w.len() != m {
        return err(format!("{} weights for {m} markers", w.len()));
    }
    if w.iter().any(|x| !x.is_finite() || *x < 0.0) || w.iter().all(|&x| x == 0.0) {
        return err("weights must be finite, ≥ 0 and not all 0");
    }
    Ok(w.iter().map(|&x| x as f64).collect())
}

fn check_reference(r: &[Point], m: usize) -> Result<Vec<Vector3<f64>>, RigidError> {
    if r.len() != m {
        return err(format!("the reference has {} points for {m} markers", r.len()));
    }
    if r.iter().flatten().any(|v| !v.is_finite()) {
        return err("the reference has non-finite coordinates");
    }
    let pts: Vec<_> = r.iter().map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect();
    if collinear(&pts, &vec![1.0; m]) {
        return err("the reference points are collinear: the rotation about their line is undetermined");
    }
    Ok(pts)
}

/// Weighted centroid and scatter matrix Σ w (p − c)(p − c)ᵀ.
fn centroid(pts: &[Vector3<f64>], w: &[f64]) -> Vector3<f64> {
    let total: f64 = w.iter().sum();
    pts.iter().zip(w).map(|(p, &w)| p * w).sum::<Vector3<f64>>() / total
}

fn collinear(pts: &[Vector3<f64>], w: &[f64]) -> bool {
    let c = centroid(pts, w);
    let scatter: Matrix3<f64> = pts.iter().zip(w).map(|(p, &w)| (p - c) * (p - c).transpose() * w).sum();
    let mut s: Vec<f64> = scatter.symmetric_eigenvalues().iter().copied().collect();
    s.sort_by(|a, b| b.total_cmp(a));
    s[0] <= 0.0 || s[1] <= COLLINEAR * s[0]
}

/// Weighted Kabsch: the rotation and translation taking `from` onto `to` in least squares.
fn kabsch(from: &[Vector3<f64>], to: &[Vector3<f64>], w: &[f64]) -> Pose {
    let (cf, ct) = (centroid(from, w), centroid(to, w));
    let h: Matrix3<f64> =
        from.iter().zip(to).zip(w).map(|((a, b), &w)| (a - cf) * (b - ct).transpose() * w).sum();
    let svd = h.svd(true, true);
    let (u, v) = (svd.u.unwrap(), svd.v_t.unwrap().transpose());
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    let rotation = Rotation3::from_matrix_unchecked(r);
    Pose { rotation, translation: ct - rotation * cf }
}

#[derive(Clone, Copy, Debug)]
struct Pose {
    rotation: Rotation3<f64>,
    translation: Vector3<f64>,
}

impl Pose {
    fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }
}

struct FrameFit {
    pose: Option<Pose>,
    used: Vec<usize>,
    flags: u8,
}

fn fit_frame(mk: Markers<'_>, f: usize, reference: &[Vector3<f64>], w: &[f64], outlier: Option<f64>) -> FrameFit {
    let mut used: Vec<usize> = (0..mk.markers).filter(|&m| mk.get(f, m).is_some() && w[m] > 0.0).collect();
    let mut flags = 0;
    loop {
        if used.len() < 3 {
            return FrameFit { pose: None, used: Vec::new(), flags };
        }
        let from: Vec<_> = used.iter().map(|&m| reference[m]).collect();
        let to: Vec<_> = used.iter().map(|&m| mk.get(f, m).unwrap()).collect();
        let wu: Vec<_> = used.iter().map(|&m| w[m]).collect();
        if collinear(&from, &wu) {
            return FrameFit { pose: None, used: Vec::new(), flags: flags | flags::DEGENERATE };
        }
        let pose = kabsch(&from, &to, &wu);
        let worst = from.iter().zip(&to).map(|(a, b)| (pose.apply(a) - b).norm()).enumerate().max_by(|a, b| a.1.total_cmp(&b.1));
        match (outlier, worst) {
            (Some(limit), Some((i, d))) if d > limit && used.len() > 3 => {
                used.remove(i);
                flags |= flags::OUTLIERS;
            }
            _ => return FrameFit { pose: Some(pose), used, flags },
        }
    }
}

/// Every frame's pose: fitted, slerped across gaps, held beyond the ends; with the gap flags.
fn bridge(frames: &[FrameFit]) -> (Vec<Pose>, Vec<u8>) {
    let fitted: Vec<usize> = frames.iter().enumerate().filter(|(_, f)| f.pose.is_some()).map(|(i, _)| i).collect();
    let pose = |i: usize| frames[i].pose.unwrap();
    let mut poses = Vec::with_capacity(frames.len());
    let mut flags = Vec::with_capacity(frames.len());
    for (f, frame) in frames.iter().enumerate() {
        if let Some(p) = frame.pose {
            poses.push(p);
            flags.push(frame.flags);
            continue;
        }
        let next = fitted.partition_point(|&i| i < f);
        let (p, flag) = match (next.checked_sub(1).map(|k| fitted[k]), fitted.get(next)) {
            (Some(a), Some(&b)) => (interpolate(pose(a), pose(b), (f - a) as f64 / (b - a) as f64), flags::BRIDGED),
            (Some(a), None) => (pose(a), flags::HELD),
            (None, Some(&b)) => (pose(b), flags::HELD),
            (None, None) => unreachable!("fit() checks that some frame is fitted"),
        };
        poses.push(p);
        flags.push(frame.flags | flag);
    }
    (poses, flags)
}

fn interpolate(a: Pose, b: Pose, s: f64) -> Pose {
    let (qa, qb) = (UnitQuaternion::from_rotation_matrix(&a.rotation), UnitQuaternion::from_rotation_matrix(&b.rotation));
    // nalgebra's slerp takes the shorter arc; it returns None only for opposite quaternions
    // (180° apart), where any great circle is as good: fall back to nlerp.
    let q = qa.try_slerp(&qb, s, 1e-9).unwrap_or_else(|| qa.nlerp(&qb, s));
    Pose { rotation: q.to_rotation_matrix(), translation: a.translation.lerp(&b.translation, s) }
}

fn assemble(mk: Markers<'_>, reference: &[Vector3<f64>], frames: &[FrameFit], poses: &[Pose], flags: Vec<u8>) -> RigidFit {
    let m = mk.markers;
    let mut residuals = vec![f32::NAN; mk.frames * m];
    let mut rms = vec![f32::NAN; mk.frames];
    for (f, pose) in poses.iter().enumerate() {
        let row = &mut residuals[f * m..(f + 1) * m];
        for (k, r) in row.iter_mut().enumerate() {
            if let Some(p) = mk.get(f, k) {
                *r = (pose.apply(&reference[k]) - p).norm() as f32;
            }
        }
        let counted: Vec<f32> = if frames[f].pose.is_some() {
            frames[f].used.iter().map(|&k| row[k]).collect()
        } else {
            row.iter().copied().filter(|r| r.is_finite()).collect()
        };
        if !counted.is_empty() {
            rms[f] = (counted.iter().map(|&r| (r as f64).powi(2)).sum::<f64>() / counted.len() as f64).sqrt() as f32;
        }
    }
    RigidFit {
        reference: reference.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(),
        rotations: poses.iter().map(|p| row_major(p.rotation.matrix())).collect(),
        translations: poses.iter().map(|p| [p.translation.x as f32, p.translation.y as f32, p.translation.z as f32]).collect(),
        rms,
        residuals,
        used: frames.iter().map(|f| f.used.len().min(255) as u8).collect(),
        flags,
    }
}

fn row_major(r: &Matrix3<f64>) -> [f32; 9] {
    std::array::from_fn(|i| r[(i / 3, i % 3)] as f32)
}

/// The reference shape from the frames that see every marker: a weighted generalised
/// Procrustes mean (align every frame to the mean, average, repeat), then once more without
/// the frames that fit the mean worst (swapped or ghost markers).
fn estimate_reference(mk: Markers<'_>, w: &[f64], axes: Option<[usize; 3]>) -> Result<Vec<Vector3<f64>>, RigidError> {
    let complete: Vec<usize> = (0..mk.frames).filter(|&f| mk.frame_complete(f)).collect();
    if complete.is_empty() {
        return err(format!(
            "no frame shows all {} markers, so their rigid shape cannot be estimated: give a reference (mesh correspondence) or fewer markers",
            mk.markers
        ));
    }
    let step = complete.len().div_ceil(REFERENCE_FRAMES);
    let shapes: Vec<Vec<Vector3<f64>>> =
        complete.iter().step_by(step).map(|&f| (0..mk.markers).map(|m| mk.get(f, m).unwrap()).collect()).collect();
    if collinear(&shapes[0], w) {
        return err("the markers are collinear: the rotation about their line is undetermined");
    }
    let mean = procrustes_mean(&shapes, w);
    let spread = shapes.iter().map(|s| rms_to(s, &mean, w)).collect::<Vec<_>>();
    let limit = 3.0 * median(&spread);
    let kept: Vec<_> = shapes.iter().zip(&spread).filter(|(_, &e)| e <= limit).map(|(s, _)| s.clone()).collect();
    let mean = if kept.is_empty() || kept.len() == shapes.len() { mean } else { procrustes_mean(&kept, w) };
    match axes {
        Some(a) => to_axes(&mean, a, mk.markers),
        None => Ok(mean),
    }
}

fn procrustes_mean(shapes: &[Vec<Vector3<f64>>], w: &[f64]) -> Vec<Vector3<f64>> {
    let c = centroid(&shapes[0], w);
    let mut mean: Vec<_> = shapes[0].iter().map(|p| p - c).collect();
    for _ in 0..PROCRUSTES_ITERATIONS {
        let mut sum = vec![Vector3::zeros(); mean.len()];
        for s in shapes {
            let pose = kabsch(s, &mean, w);
            for (acc, p) in sum.iter_mut().zip(s) {
                *acc += pose.apply(p);
            }
        }
        let next: Vec<_> = sum.iter().map(|p| p / shapes.len() as f64).collect();
        let c = centroid(&next, w);
        let next: Vec<_> = next.iter().map(|p| p - c).collect();
        let change = next.iter().zip(&mean).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
        mean = next;
        if change < 1e-12 * (1.0 + mean.iter().map(|p| p.norm()).fold(0.0, f64::max)) {
            break;
        }
    }
    mean
}

fn rms_to(shape: &[Vector3<f64>], mean: &[Vector3<f64>], w: &[f64]) -> f64 {
    let pose = kabsch(mean, shape, w);
    (mean.iter().zip(shape).map(|(a, b)| (pose.apply(a) - b).norm_squared()).sum::<f64>() / mean.len() as f64).sqrt()
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

/// `shape` in the frame whose origin is marker a[0], +Y towards a[1] and +Z towards a[2]
/// (orthogonalised: a[2] only fixes the half-plane).
fn to_axes(shape: &[Vector3<f64>], a: [usize; 3], m: usize) -> Result<Vec<Vector3<f64>>, RigidError> {
    if a.iter().any(|&i| i >= m) || a[0] == a[1] || a[0] == a[2] || a[1] == a[2] {
        return err(format!("axis markers {a:?} must be three different markers of the {m}"));
    }
    let origin = shape[a[0]];
    let y = (shape[a[1]] - origin).try_normalize(1e-12);
    let z = y.and_then(|y| {
        let d = shape[a[2]] - origin;
        (d - y * y.dot(&d)).try_normalize(1e-9 * d.norm())
    });
    let (Some(y), Some(z)) = (y, z) else {
        return err("the three axis markers are collinear: they define no axes");
    };
    let frame = Matrix3::from_columns(&[y.cross(&z), y, z]);
    Ok(shape.iter().map(|p| frame.transpose() * (p - origin)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A box of 8 markers with unequal sides (so no symmetry), in metres.
    fn box_shape() -> Vec<Vector3<f64>> {
        let mut v = Vec::new();
        for &x in &[-0.15, 0.12] {
            for &y in &[-0.05, 0.07] {
                for &z in &[-0.1, 0.09] {
                    v.push(Vector3::new(x + 0.01 * y, y, z));
                }
            }
        }
        v
    }

    fn rot(axis: [f64; 3], angle: f64) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(Vector3::from(axis)), angle)
    }

    /// Frames of the shape moved by known poses, with optional missing markers.
    fn trajectory(shape: &[Vector3<f64>], n: usize) -> (Vec<f32>, Vec<Pose>) {
        let mut xyz = Vec::new();
        let mut poses = Vec::new();
        for f in 0..n {
            let t = f as f64 / n as f64;
            let pose = Pose { rotation: rot([0.3, 1.0, -0.2], 4.0 * t), translation: Vector3::new(t, 0.5 + 0.2 * t, -t) };
            for p in shape {
                let q = pose.apply(p);
                xyz.extend([q.x as f32, q.y as f32, q.z as f32]);
            }
            poses.push(pose);
        }
        (xyz, poses)
    }

    /// ‖A − B‖ (Frobenius): about √2 × the angle between them for small angles; unlike an
    /// acos of the trace it stays accurate near zero.
    fn angle_between(a: &Rotation3<f64>, b: &[f32; 9]) -> f64 {
        (a.matrix() - Matrix3::from_row_slice(&b.map(f64::from))).norm()
    }

    #[test]
    fn recovers_known_poses_with_a_given_reference() {
        let shape = box_shape();
        let (xyz, poses) = trajectory(&shape, 50);
        let reference = shape.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
        let fit = fit(Markers::new(&xyz, 8).unwrap(), &RigidOptions { reference: Some(reference), ..Default::default() }).unwrap();
        for (f, pose) in poses.iter().enumerate() {
            assert!(angle_between(&pose.rotation, &fit.rotations[f]) < 1e-5);
            let t = Vector3::from(fit.translations[f].map(f64::from));
            assert!((t - pose.translation).norm() < 1e-5);
            assert!(fit.rms[f] < 1e-5 && fit.flags[f] == 0 && fit.used[f] == 8);
        }
    }

    #[test]
    fn estimated_reference_is_the_shape_up_to_a_rigid_motion() {
        let shape = box_shape();
        let (xyz, _) = trajectory(&shape, 40);
        let fit = fit(Markers::new(&xyz, 8).unwrap(), &RigidOptions::default()).unwrap();
        let est: Vec<_> = fit.reference.iter().map(|p| Vector3::from(p.map(f64::from))).collect();
        assert!(rms_to(&shape, &est, &[1.0; 8]) < 1e-5);
        // Centred on the marker centroid.
        assert!(centroid(&est, &[1.0; 8]).norm() < 1e-6);
        assert!(fit.rms.iter().all(|&r| r < 1e-5));
    }

    #[test]
    fn gaps_are_slerped_and_flagged_and_ends_held() {
        let shape = box_shape();
        let (mut xyz, poses) = trajectory(&shape, 30);
        let hide = |xyz: &mut Vec<f32>, f: usize, keep: usize| {
            for m in keep..8 {
                xyz[(f * 8 + m) * 3] = f32::NAN;
            }
        };
        for f in [0, 1, 10, 11, 12, 29] {
            hide(&mut xyz, f, 2); // 2 markers left: not enough
        }
        xyz[(20 * 8) * 3 + 1] = f32::INFINITY; // a non-finite sample is a missing marker
        let reference = shape.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
        let fit = fit(Markers::new(&xyz, 8).unwrap(), &RigidOptions { reference: Some(reference), ..Default::default() }).unwrap();
        assert_eq!(&fit.flags[..3], &[flags::HELD, flags::HELD, 0]);
        assert_eq!(&fit.flags[10..13], &[flags::BRIDGED; 3]);
        assert_eq!(fit.flags[29], flags::HELD);
        assert_eq!((fit.used[20], fit.used[11]), (7, 0));
        assert!(fit.residuals[20 * 8].is_nan());
        // Held frames repeat the nearest fitted pose.
        assert_eq!(fit.rotations[0], fit.rotations[2]);
        // A bridged frame lies on the slerp path between frames 9 and 13 (constant angular speed
        // in the test motion, so it is the true pose there).
        assert!(angle_between(&poses[11].rotation, &fit.rotations[11]) < 1e-5);
        assert!(fit.rms[11].is_finite()); // the 2 visible markers are still measured
        assert_eq!(fit.fitted_frames(), 24);
    }

    #[test]
    fn an_outlier_marker_is_left_out_and_flagged() {
        let shape = box_shape();
        let (mut xyz, _) = trajectory(&shape, 10);
        xyz[(5 * 8 + 3) * 3] += 0.05; // a 5 cm swap/ghost
        let options = RigidOptions { outlier_distance: Some(0.01), ..Default::default() };
        let fit = fit(Markers::new(&xyz, 8).unwrap(), &options).unwrap();
        assert_eq!(fit.flags[5], flags::OUTLIERS);
        assert_eq!(fit.used[5], 7);
        assert!(fit.rms[5] < 1e-5 && (fit.residuals[5 * 8 + 3] - 0.05).abs() < 1e-4);
    }

    #[test]
    fn weights_decide_which_markers_dominate() {
        let shape = box_shape();
        let (mut xyz, _) = trajectory(&shape, 3);
        xyz[(8 + 7) * 3 + 2] += 0.02;
        let reference = shape.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect::<Vec<_>>();
        let mut w = vec![1.0; 8];
        w[7] = 0.0;
        let opts = RigidOptions { reference: Some(reference), weights: Some(w), ..Default::default() };
        let fit = fit(Markers::new(&xyz, 8).unwrap(), &opts).unwrap();
        assert!(fit.rms[1] < 1e-5 && (fit.residuals[8 + 7] - 0.02).abs() < 1e-4);
    }

    #[test]
    fn three_axis_markers_give_the_art_body_frame() {
        // ART: origin, a point 0.1 along +Y, one 0.05 along +Z of the body.
        let shape = vec![Vector3::zeros(), Vector3::new(0.0, 0.1, 0.0), Vector3::new(0.0, 0.0, 0.05)];
        let (xyz, poses) = trajectory(&shape, 20);
        let fit = fit(Markers::new(&xyz, 3).unwrap(), &RigidOptions { axes: Some([0, 1, 2]), ..Default::default() }).unwrap();
        for (a, b) in fit.reference.iter().zip(&shape) {
            assert!((Vector3::from(a.map(f64::from)) - b).norm() < 1e-6);
        }
        for (f, pose) in poses.iter().enumerate() {
            assert!(angle_between(&pose.rotation, &fit.rotations[f]) < 1e-5);
        }
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let msg = |r: Result<RigidFit, RigidError>| r.unwrap_err().to_string();
        assert!(Markers::new(&[0.0; 6], 2).is_err());
        assert!(Markers::new(&[0.0; 10], 3).is_err());
        let nan = vec![f32::NAN; 5 * 4 * 3];
        assert!(msg(fit(Markers::new(&nan, 4).unwrap(), &RigidOptions::default())).contains("no frame shows all 4"));
        let reference = Some(vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        let m = msg(fit(Markers::new(&nan, 4).unwrap(), &RigidOptions { reference, ..Default::default() }));
        assert!(m.contains("no frame has 3"), "{m}");
        let line = Some(vec![[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]);
        assert!(msg(fit(Markers::new(&[0.0; 9], 3).unwrap(), &RigidOptions { reference: line, ..Default::default() })).contains("collinear"));
        let bad_w = RigidOptions { weights: Some(vec![1.0, f32::NAN, 1.0]), ..Default::default() };
        assert!(msg(fit(Markers::new(&[0.0; 9], 3).unwrap(), &bad_w)).contains("weights"));
    }
}
