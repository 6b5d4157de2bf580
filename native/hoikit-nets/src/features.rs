//! GRIP's input vectors (official-models.md §4.1, §4.2, §4.4): the proximity sensor (each
//! sampled hand vertex's distance to the object's points), the ambient sensor (a half-ball
//! basis carried by each hand: each basis point's distance to the object), the future mean
//! distance and its rate, and the body's joint rotations, assembled in the order the networks
//! were trained on. Arrays are flat, C order, f32; the caller checks their shapes.
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

/// Proximity sensor gain: `exp(−50·d)`.
const PROXIMITY_GAIN: f32 = 50.0;
/// Ambient sensor gain: `exp(−5·d)`.
const AMBIENT_GAIN: f32 = 5.0;
/// SMPL-X joints 1–24 (body, jaw, eyes) go into CNet; 1–54 (all but the root) into RNet.
const CNET_JOINTS: std::ops::Range<usize> = 1..25;
const RNET_JOINTS: std::ops::Range<usize> = 1..55;
const JOINTS: usize = 55;
/// CNet sees the current and the next frame, and 10 frames of the future distances.
const CNET_FRAMES: usize = 2;
const FUTURE: usize = 10;
pub const CNET_WIDTH: usize = 4830;
pub const RNET_WIDTH: usize = 1890;

/// A whole sequence for CNet. `t` frames; per frame `hand` sampled vertices per hand (99),
/// `points` object points, `basis` ambient points per hand (1024).
pub struct CnetSequence<'a> {
    pub frames: usize,
    /// (t, 55, 3, 3) local joint rotations.
    pub local_rotmats: &'a [f32],
    pub betas: &'a [f32],
    /// (t, hand, 3) each.
    pub rh_verts: &'a [f32],
    pub lh_verts: &'a [f32],
    /// (t, points, 3).
    pub obj_points: &'a [f32],
    /// (t, 3, 3) global wrist rotations and (t, 3) middle1 positions, per hand.
    pub rh_wrist_rot: &'a [f32],
    pub lh_wrist_rot: &'a [f32],
    pub rh_middle1: &'a [f32],
    pub lh_middle1: &'a [f32],
    /// (basis, 3) per hand.
    pub basis_rh: &'a [f32],
    pub basis_lh: &'a [f32],
    pub fps: f32,
}

fn tree(points: &[f32]) -> ImmutableKdTree<f32, 3> {
    let p: Vec<[f32; 3]> = points.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    ImmutableKdTree::new_from_slice(&p)
}

/// Each query point's distance to the nearest of the tree's points.
fn nearest(tree: &ImmutableKdTree<f32, 3>, queries: impl Iterator<Item = [f32; 3]>) -> Vec<f32> {
    queries.map(|q| tree.nearest_one::<SquaredEuclidean>(&q).distance.sqrt()).collect()
}

fn points3(flat: &[f32]) -> impl Iterator<Item = [f32; 3]> + '_ {
    flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]])
}

/// Per frame of one hand: the sampled vertices' distances and the ambient basis' distances.
struct HandSensors {
    proximity: Vec<Vec<f32>>,
    ambient: Vec<Vec<f32>>,
}

/// Per frame, the distance of each of `verts`' points (t × n × 3) to that frame's object points
/// (t × p × 3), and of the `basis` carried by (rotation, origin) when given.
fn sensors(frames: usize, obj_points: &[f32], verts: &[f32], ambient: Option<(&[f32], &[f32], &[f32])>) -> HandSensors {
    let points = obj_points.len() / (3 * frames.max(1));
    let hand = verts.len() / (3 * frames.max(1));
    let per_frame: Vec<(Vec<f32>, Vec<f32>)> = (0..frames)
        .into_par_iter()
        .map(|f| {
            let object = tree(&obj_points[3 * points * f..3 * points * (f + 1)]);
            let proximity = nearest(&object, points3(&verts[3 * hand * f..3 * hand * (f + 1)]));
            let Some((rot, origin, basis)) = ambient else { return (proximity, Vec::new()) };
            let (r, o) = (&rot[9 * f..9 * f + 9], &origin[3 * f..3 * f + 3]);
            // the basis is carried by the wrist's rotation, centred on the middle finger's base
            let placed = points3(basis).map(|b| std::array::from_fn(|i| r[3 * i] * b[0] + r[3 * i + 1] * b[1] + r[3 * i + 2] * b[2] + o[i]));
            (proximity, nearest(&object, placed))
        })
        .collect();
    let (proximity, ambient) = per_frame.into_iter().unzip();
    HandSensors { proximity, ambient }
}

/// Per frame and vertex, the distance's rate (GRIP's variant: the first frame takes the forward
/// difference, the others the backward one; 0 for a single frame).
fn rates(d: &[Vec<f32>], fps: f32) -> Vec<Vec<f32>> {
    let t = d.len();
    (0..t)
        .map(|f| {
            let (a, b) = if f == 0 { (0, 1.min(t - 1)) } else { (f - 1, f) };
            d[b].iter().zip(&d[a]).map(|(x, y)| (x - y) * fps).collect()
        })
        .collect()
}

fn mean(x: &[f32]) -> f32 {
    x.iter().sum::<f32>() / x.len().max(1) as f32
}

/// The first two rows of each joint's rotation (row 6D) for `joints` of frame `f`.
fn rot6d_rows(rotmats: &[f32], f: usize, joints: std::ops::Range<usize>, out: &mut Vec<f32>) {
    for j in joints {
        out.extend_from_slice(&rotmats[9 * (JOINTS * f + j)..9 * (JOINTS * f + j) + 6]);
    }
}

/// (t, 4830): per frame t, CNet's input for the window t−1 … t+10 (clamped to the sequence).
pub fn cnet_inputs(s: &CnetSequence) -> Vec<f32> {
    let t = s.frames;
    let rh = sensors(t, s.obj_points, s.rh_verts, Some((s.rh_wrist_rot, s.rh_middle1, s.basis_rh)));
    let lh = sensors(t, s.obj_points, s.lh_verts, Some((s.lh_wrist_rot, s.lh_middle1, s.basis_lh)));
    // per frame: mean distance and mean distance rate over the hand's vertices
    let summary = |h: &HandSensors| -> (Vec<f32>, Vec<f32>) {
        (h.proximity.iter().map(|p| mean(p)).collect(), rates(&h.proximity, s.fps).iter().map(|r| mean(r)).collect())
    };
    let ((rd, rv), (ld, lv)) = (summary(&rh), summary(&lh));
    let clamp = |i: usize| i.min(t - 1);
    let mut out = Vec::with_capacity(t * CNET_WIDTH);
    for f in 0..t {
        let now: Vec<usize> = (0..CNET_FRAMES).map(|k| clamp(f + k)).collect();
        let future: Vec<usize> = (0..FUTURE).map(|k| clamp(f + k)).collect();
        for &g in &now {
            rot6d_rows(s.local_rotmats, g, CNET_JOINTS, &mut out);
        }
        out.extend_from_slice(s.betas);
        for h in [&rh, &lh] {
            for &g in &now {
                out.extend(h.proximity[g].iter().map(|d| (-PROXIMITY_GAIN * d).exp()));
            }
        }
        for h in [&rh, &lh] {
            for &g in &now {
                out.extend(h.ambient[g].iter().map(|d| (-AMBIENT_GAIN * d).exp()));
            }
        }
        for series in [&rd, &ld, &rv, &lv] {
            out.extend(future.iter().map(|&g| series[g]));
        }
    }
    out
}

/// (n, 1890): per row, all joints but the root as row 6D, the betas, and the proximity of each
/// of the 778 hand vertices per hand (right, then left) to the row's object points.
pub fn rnet_inputs(rows: usize, fullpose_rotmats: &[f32], betas: &[f32], rh_verts: &[f32], lh_verts: &[f32], obj_points: &[f32]) -> Vec<f32> {
    let points = obj_points.len() / (3 * rows.max(1));
    let hand = rh_verts.len() / (3 * rows.max(1));
    let per_row: Vec<Vec<f32>> = (0..rows)
        .into_par_iter()
        .map(|n| {
            let object = tree(&obj_points[3 * points * n..3 * points * (n + 1)]);
            let mut out = Vec::with_capacity(RNET_WIDTH);
            rot6d_rows(fullpose_rotmats, n, RNET_JOINTS, &mut out);
            out.extend_from_slice(betas);
            for verts in [rh_verts, lh_verts] {
                let d = nearest(&object, points3(&verts[3 * hand * n..3 * hand * (n + 1)]));
                out.extend(d.iter().map(|d| (-PROXIMITY_GAIN * d).exp()));
            }
            out
        })
        .collect();
    per_row.concat()
}

pub const ANET_WIDTH: usize = 1162;
/// SMPL-X shoulders and elbows (16–19): what ANet corrects.
const ARM_JOINTS: std::ops::Range<usize> = 16..20;
/// Window frames of the noisy arms ANet sees (the current frame is window frame 1).
const ANET_NOISY: std::ops::Range<usize> = 2..7;
/// ANet's output frames per window.
pub const ANET_FRAMES: usize = 6;
/// The official code divides the object's displacement by 30 (not multiplies by the rate).
const OBJECT_VELOCITY_DIVISOR: f32 = 30.0;
/// torch's `cosine_similarity` eps.
const COSINE_EPS: f32 = 1e-8;

/// A whole sequence for ANet (official-models.md §4.3), read as a sliding window: the current
/// arms and the "_h" body at each frame, the noisy arms and their body ahead of it.
pub struct AnetSequence<'a> {
    pub frames: usize,
    /// (t, 55, 3, 3) each.
    pub current_rotmats: &'a [f32],
    pub noisy_rotmats: &'a [f32],
    pub betas: &'a [f32],
    /// (t, 99, 3): the sampled hand vertices of the current ("_h") and the noisy-arm body.
    pub rh_h: &'a [f32],
    pub lh_h: &'a [f32],
    pub rh_p: &'a [f32],
    pub lh_p: &'a [f32],
    pub obj_points: &'a [f32],
    /// (t, 3).
    pub obj_transl: &'a [f32],
    pub fps: f32,
}

/// Row-major 3×3 `a · bᵀ`.
fn mul_transposed(a: &[f32], b: &[f32]) -> [f32; 9] {
    std::array::from_fn(|i| (0..3).map(|k| a[3 * (i / 3) + k] * b[3 * (i % 3) + k]).sum())
}

fn cosine(a: [f32; 3], b: [f32; 3]) -> f32 {
    let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let norm = (a.iter().map(|x| x * x).sum::<f32>() * b.iter().map(|x| x * x).sum::<f32>()).sqrt();
    dot / norm.max(COSINE_EPS)
}

/// (t, 1162): per frame t, ANet's input for the window t−1 … t+6 (clamped).
pub fn anet_inputs(s: &AnetSequence) -> Vec<f32> {
    let t = s.frames;
    let body = |verts: &[f32]| sensors(t, s.obj_points, verts, None).proximity;
    let (rh, lh) = (body(s.rh_h), body(s.lh_h));
    // read from a captured take, the noisy arms are the current ones: measured once
    let again = |p: &[f32], h: &[f32], d: &Vec<Vec<f32>>| if p == h { d.clone() } else { body(p) };
    let (rp, lp) = (again(s.rh_p, s.rh_h, &rh), again(s.lh_p, s.lh_h, &lh));
    let (rv, lv) = (rates(&rh, s.fps), rates(&lh, s.fps));
    let hand = s.rh_h.len() / (3 * t.max(1));
    let vertex = |v: &[f32], f: usize, k: usize| -> [f32; 3] { std::array::from_fn(|i| v[3 * (hand * f + k) + i]) };
    let mut out = Vec::with_capacity(t * ANET_WIDTH);
    for f in 0..t {
        let w = |i: usize| (f + i).saturating_sub(1).min(t - 1);
        rot6d_rows(s.current_rotmats, w(1), ARM_JOINTS, &mut out);
        for i in ANET_NOISY {
            for j in ARM_JOINTS {
                let m = mul_transposed(&s.noisy_rotmats[9 * (JOINTS * w(i) + j)..][..9], &s.current_rotmats[9 * (JOINTS * w(1) + j)..][..9]);
                out.extend_from_slice(&m[..6]);
            }
        }
        out.extend_from_slice(s.betas);
        for d in [&rh, &lh] {
            out.extend(d[w(1)].iter().map(|x| (-PROXIMITY_GAIN * x).exp()));
        }
        for d in [&rp, &lp] {
            out.extend(d[w(2)].iter().map(|x| (-PROXIMITY_GAIN * x).exp()));
        }
        for v in [&rv, &lv] {
            out.extend_from_slice(&v[w(1)]);
        }
        for (p, h) in [(&rp, &rh), (&lp, &lh)] {
            out.extend(p[w(2)].iter().zip(&h[w(1)]).map(|(a, b)| (a - b) * s.fps));
        }
        for (p, h) in [(s.rh_p, s.rh_h), (s.lh_p, s.lh_h)] {
            out.extend((0..hand).map(|k| {
                let (now, ahead, before) = (vertex(h, w(1), k), vertex(p, w(2), k), vertex(h, w(0), k));
                cosine(std::array::from_fn(|i| ahead[i] - now[i]), std::array::from_fn(|i| now[i] - before[i]))
            }));
        }
        for i in 1..=ANET_FRAMES {
            out.extend((0..3).map(|c| (s.obj_transl[3 * w(i) + c] - s.obj_transl[3 * w(i - 1) + c]) / OBJECT_VELOCITY_DIVISOR));
        }
    }
    out
}

/// (t, 4, 3, 3): each frame's arms corrected by its own window's first output frame,
/// `ΔR · R_current` per joint (`pose_rows`: ANet's (6t, 24) row-6D residuals).
pub fn anet_apply(frames: usize, current_rotmats: &[f32], pose_rows: &[f32]) -> Vec<f32> {
    let mut out = Vec::with_capacity(frames * 36);
    for f in 0..frames {
        let row = &pose_rows[24 * ANET_FRAMES * f..][..24];
        for (k, j) in ARM_JOINTS.enumerate() {
            let d: [f32; 6] = row[6 * k..6 * k + 6].try_into().unwrap();
            let delta = hoikit_core::rotation::rot6d_row_to_mat(d); // row-major
            let cur = &current_rotmats[9 * (JOINTS * f + j)..][..9];
            out.extend((0..9).map(|i| (0..3).map(|m| delta[3 * (i / 3) + m] * cur[3 * m + i % 3]).sum::<f32>()));
        }
    }
    out
}

/// BPS encoding (bps_torch `encode`, feature `dists`): per row, each basis point's distance to
/// the nearest of that row's points (`points`: rows × p × 3).
pub fn bps_distances(basis: &[f32], points: &[f32], rows: usize) -> Vec<f32> {
    let p = points.len() / (3 * rows.max(1));
    (0..rows)
        .into_par_iter()
        .flat_map_iter(|r| nearest(&tree(&points[3 * p * r..3 * p * (r + 1)]), points3(basis)))
        .collect()
}

/// An object's points kept in a kd-tree, for many distance queries against the same points
/// (GrabNet's BPS encoding, then its hand vertices at every refinement step).
pub struct PointIndex {
    tree: ImmutableKdTree<f32, 3>,
}

impl PointIndex {
    pub fn new(points: &[f32]) -> PointIndex {
        PointIndex { tree: tree(points) }
    }

    /// Each query point's distance to the nearest indexed point.
    pub fn distances(&self, queries: &[f32]) -> Vec<f32> {
        queries.par_chunks(3 * 256).flat_map_iter(|c| nearest(&self.tree, points3(c))).collect()
    }

    /// Each query point's nearest indexed point (its index among the points given).
    pub fn nearest_ids(&self, queries: &[f32]) -> Vec<u32> {
        let ids = |c: &[f32]| -> Vec<u32> {
            points3(c).map(|q| self.tree.nearest_one::<SquaredEuclidean>(&q).item as u32).collect()
        };
        queries.par_chunks(3 * 256).flat_map_iter(ids).collect()
    }
}
