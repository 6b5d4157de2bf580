//! The open body's shape space (docs/open-body.md, "Shape space"): linear blend shapes built from
//! its own skeleton and skinning weights, so that a fit can solve a subject's size and
//! proportions. One unit of each direction is a plausible one-standard-deviation change.
//!
//! - *Scale* about the point on the floor below the pelvis.
//! - *Lengths*: a bone a→b (both sides together for limbs) lengthens along itself: everything
//!   skinned to b's subtree moves by the stretch, the skin of the joints between a and b by the
//!   stretch times its fraction t ∈ [0, 1] along the bone, each weighted by the skinning weights
//!   so the mesh stays smooth.
//! - *Sizes* of the hands, feet and head: a scale about the joint, weighted by the subtree's
//!   skinning weights.
//! - *Girth*: every vertex moves away from the bone axes of its joints, weight by weight.
//!
//! The joint regressor is affine-exact over each joint's neighbourhood, so joints follow.
use glam::DVec3;

use crate::model::BodyModel;

/// (name, amount per unit, kind).
enum Dir {
    Scale,
    /// Bone from joint a to joint b (names without side prefix for `bilateral`).
    Length {
        a: &'static str,
        b: &'static str,
        bilateral: bool,
    },
    /// Scale about joint `at` of its subtree's skin.
    Size {
        at: &'static str,
        bilateral: bool,
    },
    Girth,
}

#[rustfmt::skip]
const DIRECTIONS: &[(&str, f64, Dir)] = &[
    ("scale", 0.04, Dir::Scale),
    ("thigh_length", 0.06, Dir::Length { a: "hip", b: "knee", bilateral: true }),
    ("shank_length", 0.06, Dir::Length { a: "knee", b: "ankle", bilateral: true }),
    ("upper_arm_length", 0.06, Dir::Length { a: "shoulder", b: "elbow", bilateral: true }),
    ("forearm_length", 0.06, Dir::Length { a: "elbow", b: "wrist", bilateral: true }),
    ("torso_length", 0.06, Dir::Length { a: "spine1", b: "spine3", bilateral: false }),
    ("neck_length", 0.1, Dir::Length { a: "neck", b: "head", bilateral: false }),
    ("shoulder_width", 0.08, Dir::Length { a: "collar", b: "shoulder", bilateral: true }),
    ("hip_width", 0.08, Dir::Length { a: "pelvis", b: "hip", bilateral: true }),
    ("girth", 0.08, Dir::Girth),
    ("hand_size", 0.06, Dir::Size { at: "wrist", bilateral: true }),
    ("foot_length", 0.06, Dir::Length { a: "ankle", b: "foot", bilateral: true }),
    ("head_size", 0.05, Dir::Size { at: "head", bilateral: false }),
];

/// The names of the shape directions, in order.
pub fn names() -> Vec<&'static str> {
    DIRECTIONS.iter().map(|d| d.0).collect()
}

struct Skeleton<'a> {
    model: &'a BodyModel,
    joints: Vec<DVec3>,
    subtree: Vec<Vec<bool>>,
}

impl Skeleton<'_> {
    fn index(&self, name: &str) -> Option<usize> {
        self.model.joint_names.iter().position(|n| n == name)
    }

    /// The joint, or its left and right twins (a central joint like the pelvis has none).
    fn sides(&self, name: &str, bilateral: bool) -> Vec<usize> {
        let twins: Vec<usize> = ["left_", "right_"].iter().filter_map(|s| self.index(&format!("{s}{name}"))).collect();
        if bilateral && !twins.is_empty() {
            twins
        } else {
            self.index(name).into_iter().collect()
        }
    }

    /// Σ of vertex v's weights on the joints flagged in `set`.
    fn weight_in(&self, v: usize, set: &[bool]) -> f64 {
        self.model.weights.of(v).filter(|&(j, _)| set[j]).map(|(_, w)| w as f64).sum()
    }

    fn vertex(&self, v: usize) -> DVec3 {
        let p = &self.model.v_template[3 * v..3 * v + 3];
        DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }

    /// The child that continues joint k's bone (or points up, at the root).
    fn main_child(&self, k: usize) -> Option<usize> {
        let parents = &self.model.parents;
        let up = if parents[k] < 0 {
            DVec3::Y
        } else {
            (self.joints[k] - self.joints[parents[k] as usize]).normalize_or_zero()
        };
        (0..parents.len()).filter(|&c| parents[c] == k as i32).max_by(|&a, &b| {
            let d = |c: usize| (self.joints[c] - self.joints[k]).normalize_or_zero().dot(up);
            d(a).total_cmp(&d(b))
        })
    }

    fn length(&self, a: usize, b: usize, amount: f64, out: &mut [f64]) {
        let e = self.joints[b] - self.joints[a];
        let len = e.length();
        if len < 1e-9 {
            return;
        }
        let dir = e / len;
        // joints from b's parent up to a stretch; b's subtree moves rigidly
        let mut path = vec![false; self.joints.len()];
        let mut j = self.model.parents[b];
        while j >= 0 {
            path[j as usize] = true;
            if j as usize == a {
                break;
            }
            j = self.model.parents[j as usize];
        }
        for v in 0..self.model.num_vertices() {
            let t = ((self.vertex(v) - self.joints[a]).dot(dir) / len).clamp(0.0, 1.0);
            let f = self.weight_in(v, &self.subtree[b]) + t * self.weight_in(v, &path);
            let d = dir * (f * amount * len);
            (0..3).for_each(|c| out[3 * v + c] += d[c]);
        }
    }

    fn size(&self, at: usize, amount: f64, out: &mut [f64]) {
        for v in 0..self.model.num_vertices() {
            let d = (self.vertex(v) - self.joints[at]) * (amount * self.weight_in(v, &self.subtree[at]));
            (0..3).for_each(|c| out[3 * v + c] += d[c]);
        }
    }

    fn girth(&self, amount: f64, out: &mut [f64]) {
        let axes: Vec<(DVec3, DVec3, bool)> = (0..self.joints.len())
            .map(|k| match self.main_child(k) {
                Some(c) => (self.joints[k], self.joints[c], true),
                None if self.model.parents[k] >= 0 => {
                    (self.joints[self.model.parents[k] as usize], self.joints[k], false)
                }
                None => (self.joints[k], self.joints[k] + DVec3::Y, false),
            })
            .collect();
        for v in 0..self.model.num_vertices() {
            let p = self.vertex(v);
            let mut d = DVec3::ZERO;
            for (k, w) in self.model.weights.of(v) {
                let (a, b, segment) = axes[k];
                let e = b - a;
                let mut t = (p - a).dot(e) / e.length_squared().max(1e-12);
                if segment {
                    t = t.clamp(0.0, 1.0);
                }
                d += (p - (a + e * t)) * (w as f64);
            }
            let d = d * amount;
            (0..3).for_each(|c| out[3 * v + c] += d[c]);
        }
    }
}

/// Shape directions component-major (S × V·3) for a model with SMPL-X joint names; directions
/// whose joints the model lacks come out zero.
pub fn directions(model: &BodyModel) -> (Vec<f32>, usize) {
    let nj = model.num_joints();
    let joints: Vec<DVec3> = model
        .j_regressor
        .apply(&model.v_template)
        .chunks_exact(3)
        .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .collect();
    let below = |k: usize, a: usize| {
        let mut j = k as i32;
        while j >= 0 && j as usize != a {
            j = model.parents[j as usize];
        }
        j >= 0
    };
    // subtree[a][k]: joint k is a or below it
    let subtree = (0..nj).map(|a| (0..nj).map(|k| below(k, a)).collect()).collect();
    let sk = Skeleton { model, joints, subtree };
    let v3 = model.v_template.len();
    let floor = model.v_template.chunks_exact(3).map(|p| p[1] as f64).fold(f64::INFINITY, f64::min);
    let mut out = Vec::with_capacity(DIRECTIONS.len() * v3);
    for (_, amount, dir) in DIRECTIONS {
        let mut d = vec![0f64; v3];
        match dir {
            Dir::Scale => {
                let anchor = DVec3::new(sk.joints[0].x, floor, sk.joints[0].z);
                for v in 0..model.num_vertices() {
                    let x = (sk.vertex(v) - anchor) * *amount;
                    (0..3).for_each(|c| d[3 * v + c] = x[c]);
                }
            }
            Dir::Length { a, b, bilateral } => {
                for (ia, ib) in sk.sides(a, *bilateral).into_iter().cycle().zip(sk.sides(b, *bilateral)) {
                    sk.length(ia, ib, *amount, &mut d);
                }
            }
            Dir::Size { at, bilateral } => {
                sk.sides(at, *bilateral).into_iter().for_each(|j| sk.size(j, *amount, &mut d))
            }
            Dir::Girth => sk.girth(*amount, &mut d),
        }
        out.extend(d.iter().map(|&x| x as f32));
    }
    (out, DIRECTIONS.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn open() -> BodyModel {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../python/hoikit/data/body_model");
        crate::open_body::build(&dir).unwrap()
    }

    fn joints(m: &BodyModel, betas: &[f32]) -> Vec<DVec3> {
        m.joints_rest(betas)
            .unwrap()
            .chunks_exact(3)
            .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect()
    }

    fn beta(name: &str, x: f32) -> Vec<f32> {
        let mut b = vec![0.0; names().len()];
        b[names().iter().position(|n| *n == name).unwrap()] = x;
        b
    }

    #[test]
    fn directions_do_what_their_names_say() {
        let m = open();
        assert_eq!(m.num_betas, names().len());
        let j0 = joints(&m, &[]);
        let at = |n: &str| m.joint_names.iter().position(|x| x == n).unwrap();
        let bone = |j: &[DVec3], a: &str, b: &str| (j[at(b)] - j[at(a)]).length();
        // scale: every distance grows 4 %, the feet stay on the floor
        let s = joints(&m, &beta("scale", 1.0));
        assert!((bone(&s, "pelvis", "head") / bone(&j0, "pelvis", "head") - 1.04).abs() < 1e-4);
        assert!((m.height(&beta("scale", 1.0)).unwrap() / m.height(&[]).unwrap() - 1.04).abs() < 1e-4);
        // a thigh unit lengthens both thighs by 6 %, leaves the shanks and arms alone
        let t = joints(&m, &beta("thigh_length", 1.0));
        for side in ["left", "right"] {
            let (hip, knee, ankle) = (format!("{side}_hip"), format!("{side}_knee"), format!("{side}_ankle"));
            assert!((bone(&t, &hip, &knee) / bone(&j0, &hip, &knee) - 1.06).abs() < 0.01, "{side} thigh");
            assert!((bone(&t, &knee, &ankle) / bone(&j0, &knee, &ankle) - 1.0).abs() < 0.01, "{side} shank");
        }
        assert!((bone(&t, "left_shoulder", "left_wrist") - bone(&j0, "left_shoulder", "left_wrist")).abs() < 1e-4);
        // torso length raises the shoulders, not the hips
        let tl = joints(&m, &beta("torso_length", 1.0));
        assert!(tl[at("left_shoulder")].y - j0[at("left_shoulder")].y > 0.005);
        assert!((tl[at("left_hip")] - j0[at("left_hip")]).length() < 1e-4);
        // hip width moves the hips apart, symmetrically
        let hw = joints(&m, &beta("hip_width", 1.0));
        assert!(hw[at("left_hip")].x - j0[at("left_hip")].x > 0.005);
        assert!(
            (hw[at("left_hip")].x - j0[at("left_hip")].x + hw[at("right_hip")].x - j0[at("right_hip")].x).abs() < 1e-3
        );
    }

    #[test]
    fn the_mesh_stays_smooth_and_girth_moves_outwards() {
        let m = open();
        // no edge stretches more than the bone it lies on: lengths blend smoothly through the joints
        let v0 = m.shaped_vertices(&[], &[]).unwrap();
        let v1 = m.shaped_vertices(&beta("thigh_length", 2.0), &[]).unwrap();
        let edge = |v: &[f32], a: u32, b: u32| {
            (0..3).map(|c| (v[3 * a as usize + c] - v[3 * b as usize + c]).powi(2)).sum::<f32>().sqrt()
        };
        let worst = m
            .faces
            .iter()
            .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
            .map(|(a, b)| edge(&v1, a, b) / edge(&v0, a, b).max(1e-6))
            .fold(0f32, f32::max);
        assert!(worst < 1.5, "an edge stretched {worst}×");
        let g = m.shaped_vertices(&beta("girth", 1.0), &[]).unwrap();
        let vol = |v: &[f32]| -> f64 {
            m.faces
                .iter()
                .map(|f| {
                    let p = f.map(|i| {
                        DVec3::new(v[3 * i as usize] as f64, v[3 * i as usize + 1] as f64, v[3 * i as usize + 2] as f64)
                    });
                    p[0].dot(p[1].cross(p[2])) / 6.0
                })
                .sum()
        };
        assert!(vol(&g) > vol(&v0) * 1.1, "girth adds volume");
    }
}
