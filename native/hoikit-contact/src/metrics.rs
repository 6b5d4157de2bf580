//! Interaction metrics of the thesis, per frame or per sequence, on `spatial::MeshIndex`.
//!
//! Each definition quotes the thesis (Taheri, PhD thesis: GRAB ch. 2, GOAL ch. 4, GRIP ch. 5) and
//! says where the thesis leaves a detail open and which choice is made here. Coordinates are
//! metres; body vertices must be in the object's frame (use `RigidPose::to_local`).
use crate::spatial::MeshIndex;
use rayon::prelude::*;
use serde::Serialize;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct MetricsError(pub String);

fn fail<T>(msg: impl Into<String>) -> Result<T, MetricsError> {
    Err(MetricsError(msg.into()))
}

/// A rigid placement `x_world = rotation · x_local + translation` (rotation row-major).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidPose {
    pub rotation: [[f32; 3]; 3],
    pub translation: [f32; 3],
}

impl RigidPose {
    /// The local coordinates of a world point: rotationᵀ · (x − translation).
    pub fn to_local(&self, x: [f32; 3]) -> [f32; 3] {
        let d = [0, 1, 2].map(|k| x[k] - self.translation[k]);
        [0, 1, 2].map(|c| (0..3).map(|r| self.rotation[r][c] * d[r]).sum())
    }
}

/// Penetration of one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Penetration {
    /// Body vertices inside the object.
    pub vertices: usize,
    /// Their depths (distance to the object surface), metres; all 0 when none is inside.
    pub max: f32,
    pub mean: f32,
    pub median: f32,
}

/// Thesis §2.5.6 (GRAB penetration analysis): "For each frame we store the max, mean, and median
/// vertex penetration", the penetration of a body vertex being its depth inside the object mesh.
/// A vertex is inside when the object's winding number there exceeds ½ and its depth is its
/// distance to the object surface (the magnitude of the signed distance of §3.3.3, Eq. 3.5).
/// The median of an even count is the mean of the two middle depths.
pub fn penetration(object: &MeshIndex, body_vertices: &[[f32; 3]]) -> Penetration {
    let mut depths: Vec<f32> = body_vertices
        .par_iter()
        .with_min_len(256)
        .filter(|&&v| object.winding_number(v) > 0.5)
        .map(|&v| object.closest_point(v).map_or(0.0, |c| c.distance))
        .collect();
    if depths.is_empty() {
        return Penetration::default();
    }
    depths.sort_unstable_by(f32::total_cmp);
    let n = depths.len();
    let median = if n % 2 == 1 { depths[n / 2] } else { (depths[n / 2 - 1] + depths[n / 2]) / 2.0 };
    let mean = (depths.iter().map(|&d| d as f64).sum::<f64>() / n as f64) as f32;
    Penetration { vertices: n, max: depths[n - 1], mean, median }
}

/// Most columns `penetration_volume` will sample (a 1 m² overlap at 0.25 mm).
pub const MAX_COLUMNS: usize = 16_000_000;

/// Thesis §4.5.2 (GOAL) and Tab. 5.5 (GRIP): "the penetration volume is calculated by determining
/// the intersection between two meshes and subsequently measuring its volume in cubic centimeters".
///
/// Computed on vertical columns of a square grid of spacing `voxel` (metres) over the overlap
/// of the two bounding boxes: along each column the inside intervals of both meshes are exact
/// (between watertight surface crossings), their common length times `voxel²` is the column's
/// volume. For closed meshes the only error is the midpoint rule across columns, which grows
/// with the spacing relative to the overlap's size: against the closed-form lens of two 5 cm
/// spheres (1.9 cm³ overlap) the result is within 0.75 % at 0.5–2 mm, nearly all of it the
/// spheres' faceting; a 0.6 cm³ lens is off by 0.4 % at 1 mm and 5 % at 5 mm (docs/metrics.md).
/// A column through an edge or corner is counted once. For an open mesh, inside-ness (winding
/// number > ½) is evaluated at the middle of each piece of the column between its crossings with
/// the mesh and the mesh's closing cap (see `spatial::winding`). Returns cm³.
pub fn penetration_volume(a: &MeshIndex, b: &MeshIndex, voxel: f32) -> Result<f64, MetricsError> {
    if voxel.is_nan() || voxel <= 0.0 || voxel.is_infinite() {
        return fail(format!("voxel size must be a positive number of metres, got {voxel}"));
    }
    let (Some(ba), Some(bb)) = (a.bounds(), b.bounds()) else { return Ok(0.0) };
    let lo = [0, 1, 2].map(|k| ba.0[k].max(bb.0[k]) as f64);
    let hi = [0, 1, 2].map(|k| ba.1[k].min(bb.1[k]) as f64);
    if (0..3).any(|k| lo[k] >= hi[k]) {
        return Ok(0.0);
    }
    let h = voxel as f64;
    let (nx, ny) = (((hi[0] - lo[0]) / h).ceil() as usize, ((hi[1] - lo[1]) / h).ceil() as usize);
    if nx.saturating_mul(ny) > MAX_COLUMNS {
        return fail(format!("{nx} × {ny} columns at {voxel} m is more than {MAX_COLUMNS}; use a larger voxel size"));
    }
    // Rows in parallel, each summed in order, then the rows in order: the same sum every run.
    let rows: Vec<f64> = (0..ny)
        .into_par_iter()
        .map(|j| {
            let y = lo[1] + j as f64 * h + h / 2.0;
            (0..nx).map(|i| common_length(a, b, lo[0] + i as f64 * h + h / 2.0, y, lo[2], hi[2])).sum()
        })
        .collect();
    let length: f64 = rows.iter().sum();
    Ok(length * h * h * 1e6)
}

/// Length of the part of the vertical line at (x, y), within [z0, z1], inside both meshes.
/// The closed mesh goes first: its intervals are cheap and bound where the open one is evaluated.
fn common_length(a: &MeshIndex, b: &MeshIndex, x: f64, y: f64, z0: f64, z1: f64) -> f64 {
    let (a, b) = if b.is_closed() && !a.is_closed() { (b, a) } else { (a, b) };
    let ia = a.inside_intervals(x, y);
    if ia.is_empty() {
        return 0.0;
    }
    let ib = b.inside_intervals_within(x, y, Some(&ia));
    let (mut i, mut j, mut total) = (0, 0, 0.0);
    while i < ia.len() && j < ib.len() {
        let (s, e) = (ia[i].0.max(ib[j].0).max(z0), ia[i].1.min(ib[j].1).min(z1));
        total += (e - s).max(0.0);
        if ia[i].1 < ib[j].1 { i += 1 } else { j += 1 }
    }
    total
}

/// Thesis §4.5.2 (GOAL), after Zhang et al. [81]: "the contact ratio ... is derived by identifying
/// the number of ground truth contact frames, establishing the number of contact frames present
/// in the generated grasps, and computing the ensuing percentage". Read here as: of the frames in
/// contact in the ground truth, the fraction (0–1, as in Tab. 4.1) in which the generated motion
/// is in contact too. `None` when the ground truth has no contact frame.
pub fn contact_ratio(ground_truth: &[bool], generated: &[bool]) -> Result<Option<f64>, MetricsError> {
    if ground_truth.len() != generated.len() {
        return fail(format!("ground truth has {} frames, the generated motion {}", ground_truth.len(), generated.len()));
    }
    let gt = ground_truth.iter().filter(|&&c| c).count();
    let both = ground_truth.iter().zip(generated).filter(|&(&g, &m)| g && m).count();
    Ok((gt > 0).then(|| both as f64 / gt as f64))
}

/// Thesis §4.5.2 (GOAL), foot sliding: "For each frame, we find the closest body vertex to the
/// ground and compute its velocity. For contact vertices velocity should ideally be zero; if it
/// is higher than 1 cm per frame, we consider the foot to be 'sliding'." The ground is the plane
/// `up = 0` of the vertical axis (Y in model coordinates; GNet's ground term, §4.4.3, takes "the
/// lowest vertex of the body along the y vertical axis"). The velocity of frame t's lowest vertex
/// is its 3D displacement from frame t to t+1, so N frames give N − 1 judged frames. The thesis
/// gives no frame rate for the threshold: it applies per frame of the sequence as given. Frames
/// are fed one at a time, so memory stays O(1) for long takes.
#[derive(Debug, Clone)]
pub struct FootSliding {
    threshold: f32,
    up: usize,
    lowest: Option<(usize, [f32; 3])>,
    judged: usize,
    sliding: usize,
}

impl FootSliding {
    /// `threshold` in metres per frame (the thesis: 0.01); `up` the vertical axis (1 = Y).
    pub fn new(threshold: f32, up: usize) -> Result<Self, MetricsError> {
        if threshold.is_nan() || threshold < 0.0 || up > 2 {
            return fail(format!("foot sliding needs a threshold ≥ 0 and an axis 0–2, got {threshold} and {up}"));
        }
        Ok(FootSliding { threshold, up, lowest: None, judged: 0, sliding: 0 })
    }

    pub fn push(&mut self, vertices: &[[f32; 3]]) -> Result<(), MetricsError> {
        if let Some((i, p)) = self.lowest {
            let q = *vertices.get(i).ok_or_else(|| MetricsError(format!("frame has {} vertices, the previous one more", vertices.len())))?;
            let moved = ((0..3).map(|k| ((q[k] - p[k]) as f64).powi(2)).sum::<f64>()).sqrt();
            self.judged += 1;
            self.sliding += (moved > self.threshold as f64) as usize;
        }
        let up = self.up;
        self.lowest = vertices
            .iter()
            .enumerate()
            .filter(|(_, v)| v[up].is_finite())
            .min_by(|a, b| a.1[up].total_cmp(&b.1[up]))
            .map(|(i, v)| (i, *v));
        Ok(())
    }

    /// (sliding frames, judged frames).
    pub fn counts(&self) -> (usize, usize) {
        (self.sliding, self.judged)
    }

    /// Share of judged frames that slide; `None` before two frames.
    pub fn share(&self) -> Option<f64> {
        (self.judged > 0).then(|| self.sliding as f64 / self.judged as f64)
    }
}

/// Contact consistency over a sequence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ContactConsistency {
    /// Mean deviation distance (metres) over the grasp frames where both motions have contact.
    pub cc: Option<f64>,
    /// Grasp frames: frames with ground-truth contact.
    pub grasp_frames: usize,
    /// Grasp frames where the generated motion has no object contact (no distance exists).
    pub frames_without_contact: usize,
}

/// Thesis §5.5.1 (GRIP), contact consistency: "Let F denote the set of grasp frames selected from
/// the ground truth motions. For each grasp frame f ∈ F, let C_g(f) denote the contact area on the
/// object for the generated grasp motion and C_t(f) the contact area on the object from the
/// ground truth. D(f) = distance(C_g(f), C_t(f)), CC = 1/|F| Σ_{f∈F} D(f)."
/// The thesis does not define `distance`; here it is the symmetric mean closest-point distance
/// (chamfer) between the two sets of contact vertices, in the object's own frame (so the metric
/// measures fingers sliding on the surface, not the object moving). Grasp frames are the frames
/// with ground-truth object contact; a grasp frame without generated contact has no D(f) and is
/// counted in `frames_without_contact` instead of the mean.
///
/// `ground_truth` and `generated` are per-frame masks over the object vertices (frames × V).
pub fn contact_consistency(object_vertices: &[[f32; 3]], ground_truth: &[bool], generated: &[bool]) -> Result<ContactConsistency, MetricsError> {
    let v = object_vertices.len();
    if v == 0 || ground_truth.len() != generated.len() || !ground_truth.len().is_multiple_of(v) {
        return fail(format!(
            "contact masks must both be frames × {v} object vertices, got {} and {} values",
            ground_truth.len(),
            generated.len()
        ));
    }
    if let Some(i) = object_vertices.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return fail(format!("object vertex {i} is not finite"));
    }
    let frames: Vec<(Option<f64>, bool)> = ground_truth
        .par_chunks(v)
        .zip(generated.par_chunks(v))
        .map(|(gt, gen)| {
            let pick = |m: &[bool]| m.iter().zip(object_vertices).filter(|(&c, _)| c).map(|(_, &p)| p).collect::<Vec<_>>();
            let (t, g) = (pick(gt), pick(gen));
            (chamfer(&g, &t), !t.is_empty())
        })
        .collect();
    let grasp_frames = frames.iter().filter(|f| f.1).count();
    let distances: Vec<f64> = frames.iter().filter(|f| f.1).filter_map(|f| f.0).collect();
    let cc = (!distances.is_empty()).then(|| distances.iter().sum::<f64>() / distances.len() as f64);
    Ok(ContactConsistency { cc, grasp_frames, frames_without_contact: grasp_frames - distances.len() })
}

/// Symmetric mean closest-point distance between two point sets; `None` if either is empty.
fn chamfer(a: &[[f32; 3]], b: &[[f32; 3]]) -> Option<f64> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let one_way = |from: &[[f32; 3]], to: &[[f32; 3]]| {
        from.iter().map(|p| to.iter().map(|q| dist2(p, q)).fold(f64::INFINITY, f64::min).sqrt()).sum::<f64>() / from.len() as f64
    };
    Some((one_way(a, b) + one_way(b, a)) / 2.0)
}

fn dist2(p: &[f32; 3], q: &[f32; 3]) -> f64 {
    (0..3).map(|k| ((p[k] - q[k]) as f64).powi(2)).sum()
}

/// Thesis §5.5.1: "Mean Per-Joint Position Error (MPJPE) and Mean Per-Vertex Position Error
/// (MPVPE), which represent the Euclidean distance between the ground-truth and estimated hand
/// joints and vertices": the mean Euclidean distance over all corresponding points (of all
/// frames). Metres; `None` for no points.
pub fn mean_position_error(estimated: &[[f32; 3]], ground_truth: &[[f32; 3]]) -> Result<Option<f64>, MetricsError> {
    if estimated.len() != ground_truth.len() {
        return fail(format!("{} estimated points but {} ground-truth points", estimated.len(), ground_truth.len()));
    }
    if let Some(i) = estimated.iter().chain(ground_truth).position(|p| !p.iter().all(|x| x.is_finite())) {
        let (which, at) = if i < estimated.len() { ("estimated", i) } else { ("ground-truth", i - estimated.len()) };
        return fail(format!("{which} point {at} is not finite"));
    }
    let sum: f64 = estimated.par_iter().zip(ground_truth).map(|(p, q)| dist2(p, q).sqrt()).sum();
    Ok((!estimated.is_empty()).then(|| sum / estimated.len() as f64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::tests::{grid_box, icosphere};
    use std::f64::consts::PI;

    /// Closed-form volume of the intersection of two balls (radii r, s, centres d apart), m³.
    fn lens(r: f64, s: f64, d: f64) -> f64 {
        PI * (r + s - d).powi(2) * (d * d + 2.0 * d * s - 3.0 * s * s + 2.0 * d * r + 6.0 * s * r - 3.0 * r * r) / (12.0 * d)
    }

    fn sphere(r: f32, c: [f32; 3]) -> MeshIndex {
        let (p, t) = icosphere(5, r, c);
        MeshIndex::new(&p, &t)
    }

    #[test]
    fn lens_volume_of_two_spheres() {
        for (r, s, d) in [(0.05, 0.05, 0.06), (0.05, 0.04, 0.08), (0.03, 0.05, 0.075)] {
            let (a, b) = (sphere(r, [0.0; 3]), sphere(s, [d * 0.6, d * 0.0, d * 0.8]));
            let want = lens(r as f64, s as f64, d as f64) * 1e6;
            let got = penetration_volume(&a, &b, 0.001).unwrap();
            assert!((got / want - 1.0).abs() < 0.02, "r={r} s={s} d={d}: {got} cm³ vs {want}");
            assert_eq!(got, penetration_volume(&a, &b, 0.001).unwrap());
        }
    }

    #[test]
    fn lens_volume_with_an_open_mesh() {
        // Every 50th triangle of one sphere removed: inside-ness comes from winding numbers.
        let (p, t) = icosphere(5, 0.05, [0.0; 3]);
        let holed: Vec<[u32; 3]> = t.iter().enumerate().filter(|(i, _)| i % 50 != 0).map(|(_, t)| *t).collect();
        let open = MeshIndex::new(&p, &holed);
        assert!(!open.is_closed());
        let other = sphere(0.05, [0.0, 0.0, 0.06]);
        let want = lens(0.05, 0.05, 0.06) * 1e6;
        for (a, b) in [(&open, &other), (&other, &open)] {
            let got = penetration_volume(a, b, 0.001).unwrap();
            assert!((got / want - 1.0).abs() < 0.02, "{got} vs {want}");
        }
    }

    #[test]
    fn volume_edge_cases() {
        let a = sphere(0.05, [0.0; 3]);
        assert_eq!(penetration_volume(&a, &sphere(0.05, [0.2, 0.0, 0.0]), 0.001).unwrap(), 0.0);
        assert_eq!(penetration_volume(&a, &MeshIndex::new(&[], &[]), 0.001).unwrap(), 0.0);
        assert!(penetration_volume(&a, &a, 0.0).is_err() && penetration_volume(&a, &a, f32::NAN).is_err());
        assert!(penetration_volume(&a, &a, 1e-6).is_err(), "too many columns");
        // A box through columns on its vertex grid: exact, and the box's own volume with itself.
        let (p, t) = grid_box(4, -0.05, 0.05);
        let cube = MeshIndex::new(&p, &t);
        let v = penetration_volume(&cube, &cube, 0.0125).unwrap();
        assert!((v - 1000.0).abs() < 1e-3, "{v}");
        let inner = sphere(0.02, [0.0; 3]);
        let small = penetration_volume(&cube, &inner, 0.0005).unwrap();
        assert!((small / (4.0 / 3.0 * PI * 0.02f64.powi(3) * 1e6) - 1.0).abs() < 0.01, "{small}");
    }

    #[test]
    fn penetration_depths_of_points_in_a_ball() {
        let ball = sphere(0.1, [0.0; 3]);
        // Inside at depths 0.1 − r; outside points do not count.
        let pts = [[0.0, 0.0, 0.09], [0.07, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, 0.0, 0.2], [0.11, 0.0, 0.0]];
        let p = penetration(&ball, &pts);
        assert_eq!(p.vertices, 3);
        assert!((p.max - 0.06).abs() < 2e-4 && (p.median - 0.03).abs() < 2e-4 && (p.mean - 0.1 / 3.0).abs() < 2e-4, "{p:?}");
        assert_eq!(penetration(&ball, &pts[3..]), Penetration::default());
        assert_eq!(penetration(&MeshIndex::new(&[], &[]), &pts), Penetration::default());
    }

    #[test]
    fn foot_sliding_counts_frames_over_threshold() {
        let mut fs = FootSliding::new(0.01, 1).unwrap();
        // The lowest vertex (index 0 then 1) moves 5 mm, 20 mm, 0 mm: one of three slides.
        let frames = [
            [[0.0, 0.0, 0.0], [1.0, 0.5, 0.0]],
            [[0.005, 0.0, 0.0], [1.0, 0.5, 0.0]],
            [[0.025, 0.001, 0.0], [1.0, -0.1, 0.0]],
            [[0.025, 0.001, 0.0], [1.0, -0.1, 0.0]],
        ];
        assert_eq!(fs.share(), None);
        for f in &frames {
            fs.push(f).unwrap();
        }
        assert_eq!(fs.counts(), (1, 3));
        assert!(fs.push(&[]).is_err());
        assert!(FootSliding::new(f32::NAN, 1).is_err() && FootSliding::new(0.01, 3).is_err());
    }

    #[test]
    fn contact_ratio_and_errors() {
        let gt = [true, true, false, true, false];
        let gen = [true, false, true, true, false];
        assert_eq!(contact_ratio(&gt, &gen).unwrap(), Some(2.0 / 3.0));
        assert_eq!(contact_ratio(&[false; 3], &[true; 3]).unwrap(), None);
        assert!(contact_ratio(&gt, &gen[..4]).is_err());
        let (a, b) = ([[0.0, 0.0, 0.0], [1.0, 2.0, 2.0]], [[0.0, 0.0, 1.0], [1.0, 2.0, 2.0]]);
        assert_eq!(mean_position_error(&a, &b).unwrap(), Some(0.5));
        assert!(mean_position_error(&a, &b[..1]).is_err());
        assert_eq!(mean_position_error(&[], &[]).unwrap(), None);
        assert!(mean_position_error(&a, &[[0.0, f32::NAN, 0.0], [0.0; 3]]).is_err());
    }

    #[test]
    fn contact_consistency_is_the_mean_chamfer_over_grasp_frames() {
        let obj = [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.03, 0.0, 0.0], [0.0, 0.02, 0.0]];
        let f = false;
        #[rustfmt::skip]
        let gt = [true, true, f, f,   true, f, f, f,   f, f, f, f,   f, f, f, true];
        #[rustfmt::skip]
        let gen = [true, true, f, f,  f, f, true, f,   true, f, f, f, f, f, f, f];
        let cc = contact_consistency(&obj, &gt, &gen).unwrap();
        // Frame 0: identical sets (0). Frame 1: {0} vs {2}: 0.03. Frame 2: no ground truth (not a
        // grasp frame). Frame 3: nothing generated.
        assert_eq!((cc.grasp_frames, cc.frames_without_contact), (3, 1));
        assert!((cc.cc.unwrap() - 0.015).abs() < 1e-9, "{cc:?}");
        assert!(contact_consistency(&obj, &gt[..15], &gen[..15]).is_err());
    }

    #[test]
    fn rigid_pose_to_local_inverts() {
        let pose = RigidPose { rotation: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], translation: [1.0, 2.0, 3.0] };
        // x_local = (1, 0, 0) → world R·x + t = (0, 1, 0) + t.
        assert_eq!(pose.to_local([1.0, 3.0, 3.0]), [1.0, 0.0, 0.0]);
    }
}
