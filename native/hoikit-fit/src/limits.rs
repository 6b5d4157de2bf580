//! Joint limits and the pose prior, in per-joint anatomical frames built from the rest skeleton.
//!
//! A joint's axis-angle θ is read in its frame F = [h, d, h × d] as θ' = Fᵀθ = (flexion, twist,
//! abduction): d is the direction of the bone the joint moves (to its child joint), h the hinge
//! axis about which a positive angle swings that bone the anatomical way (knees backwards,
//! elbows forwards, fingers and wrists towards the palm, ankles and toes down). Because the frame
//! comes from the model's own rest skeleton, the same table serves the SMPL-X T-pose and the
//! open body's A-pose. Joints not listed (the root, and models without SMPL-X names) have no
//! limits and use the model axes.
//!
//! | joints | (flexion, twist, abduction) limits, rad | prior stiffness |
//! |---|---|---|
//! | hip | [−0.7, 2.4], ±1.0, ±1.3 | ball |
//! | knee | [−0.1, 2.6], ±0.35, ±0.2 | hinge |
//! | ankle / foot (toes) | [−0.8, 1.0], ±0.6, ±0.6 / [−0.8, 0.7], ±0.3, ±0.35 | ball / toes |
//! | spine1-3 (model axes) | ±0.8, ±0.7, ±0.7 | ball |
//! | neck, head (model axes) | ±1.0, ±1.2, ±0.9 | ball |
//! | jaw (model axes) | [−0.15, 0.8], ±0.25, ±0.25 | ball |
//! | collar / shoulder | ±0.8 each / ±2.2, ±2.0, ±2.3 | ball |
//! | elbow | [−0.1, 2.7], ±1.7, ±0.25 | elbow (stiff abduction) |
//! | wrist | ±1.4, ±1.3, ±0.8 | ball |
//! | finger 1 / 2, 3 | [−0.6, 1.8], ±0.4, ±0.6 / [−0.25, 2.0], ±0.3, ±0.3 | ball / hinge |
//!
//! Prior stiffness (flexion, twist, abduction) × the base weight: ball (1, 3, 1), hinge (1, 10, 10),
//! elbow (1, 3, 10), toes (3, 10, 10).
//! | thumb 1-3 (model axes) | ±1.5 each | ball |
//!
//! Limits are soft: a quadratic penalty outside [lo, hi] per component (radians). They keep
//! knees and elbows from bending backwards and fingers from curling the wrong way, the usual
//! "flipped limb" failures of marker fits. The prior is a per-component Gaussian around the rest
//! pose, stiffer for twist (the least observable component).
use glam::{DMat3, DVec3};

/// (joint name without side prefix, bone end joint, swing direction, [lo; 3], [hi; 3]) with
/// components (flexion, twist, abduction).
#[derive(Clone, Copy)]
enum Swing {
    Back,
    Forward,
    Down,
    Palm,
    /// Model axes (x, y, z) instead of an anatomical frame.
    Axes,
}

type Row = (&'static str, &'static str, Swing, [f64; 3], [f64; 3]);

#[rustfmt::skip]
const TABLE: &[Row] = &[
    ("hip", "knee", Swing::Forward, [-0.7, -1.0, -1.3], [2.4, 1.0, 1.3]),
    ("knee", "ankle", Swing::Back, [-0.1, -0.35, -0.2], [2.6, 0.35, 0.2]),
    ("ankle", "foot", Swing::Down, [-0.8, -0.6, -0.6], [1.0, 0.6, 0.6]),
    ("foot", "", Swing::Down, [-0.8, -0.3, -0.35], [0.7, 0.3, 0.35]),
    ("spine1", "", Swing::Axes, [-0.8, -0.7, -0.7], [0.8, 0.7, 0.7]),
    ("spine2", "", Swing::Axes, [-0.8, -0.7, -0.7], [0.8, 0.7, 0.7]),
    ("spine3", "", Swing::Axes, [-0.8, -0.7, -0.7], [0.8, 0.7, 0.7]),
    ("neck", "", Swing::Axes, [-1.0, -1.2, -0.9], [1.0, 1.2, 0.9]),
    ("head", "", Swing::Axes, [-1.0, -1.2, -0.9], [1.0, 1.2, 0.9]),
    ("jaw", "", Swing::Axes, [-0.15, -0.25, -0.25], [0.8, 0.25, 0.25]),
    ("eye_smplhf", "", Swing::Axes, [-0.7, -0.7, -0.3], [0.7, 0.7, 0.3]),
    ("collar", "shoulder", Swing::Forward, [-0.8, -0.8, -0.8], [0.8, 0.8, 0.8]),
    ("shoulder", "elbow", Swing::Forward, [-2.2, -2.0, -2.3], [2.2, 2.0, 2.3]),
    ("elbow", "wrist", Swing::Forward, [-0.1, -1.7, -0.25], [2.7, 1.7, 0.25]),
    ("wrist", "middle1", Swing::Palm, [-1.4, -1.3, -0.8], [1.4, 1.3, 0.8]),
    ("index1", "index2", Swing::Palm, [-0.6, -0.4, -0.6], [1.8, 0.4, 0.6]),
    ("middle1", "middle2", Swing::Palm, [-0.6, -0.4, -0.6], [1.8, 0.4, 0.6]),
    ("ring1", "ring2", Swing::Palm, [-0.6, -0.4, -0.6], [1.8, 0.4, 0.6]),
    ("pinky1", "pinky2", Swing::Palm, [-0.6, -0.4, -0.6], [1.8, 0.4, 0.6]),
    ("index2", "index3", Swing::Palm, [-0.25, -0.3, -0.3], [2.0, 0.3, 0.3]),
    ("middle2", "middle3", Swing::Palm, [-0.25, -0.3, -0.3], [2.0, 0.3, 0.3]),
    ("ring2", "ring3", Swing::Palm, [-0.25, -0.3, -0.3], [2.0, 0.3, 0.3]),
    ("pinky2", "pinky3", Swing::Palm, [-0.25, -0.3, -0.3], [2.0, 0.3, 0.3]),
    ("index3", "", Swing::Palm, [-0.25, -0.3, -0.3], [2.0, 0.3, 0.3]),
    ("middle3", "", Swing::Palm, [-0.25, -0.3, -0.3], [2.0, 0.3, 0.3]),
    ("ring3", "", Swing::Palm, [-0.25, -0.3, -0.3], [2.0, 0.3, 0.3]),
    ("pinky3", "", Swing::Palm, [-0.25, -0.3, -0.3], [2.0, 0.3, 0.3]),
    ("thumb1", "", Swing::Axes, [-1.5, -1.5, -1.5], [1.5, 1.5, 1.5]),
    ("thumb2", "", Swing::Axes, [-1.5, -1.5, -1.5], [1.5, 1.5, 1.5]),
    ("thumb3", "", Swing::Axes, [-1.5, -1.5, -1.5], [1.5, 1.5, 1.5]),
];

/// Prior stiffness per component (flexion, twist, abduction), relative to the base weight:
/// ball joints resist twist most; hinges (knees, elbows, finger middle/end joints) also resist
/// abduction, which is what lets the child segment's swing plane fix the parent's twist.
const BALL: [f64; 3] = [1.0, 3.0, 1.0];
const HINGE: [f64; 3] = [1.0, 10.0, 10.0];
const ELBOW: [f64; 3] = [1.0, 3.0, 10.0];
/// Toes barely move in most captures and are seen by one or two markers.
const TOES: [f64; 3] = [3.0, 10.0, 10.0];

fn prior_shape(base: &str) -> [f64; 3] {
    match base {
        "knee" | "index2" | "index3" | "middle2" | "middle3" | "ring2" | "ring3" | "pinky2" | "pinky3" => HINGE,
        "elbow" => ELBOW,
        "foot" => TOES,
        _ => BALL,
    }
}

pub struct Limits {
    /// Per joint: anatomical frame F (columns h, d, h × d).
    pub frame: Vec<DMat3>,
    pub bounds: Vec<Option<(DVec3, DVec3)>>,
    /// Prior stiffness per component, relative.
    pub prior: Vec<DVec3>,
    /// Neighbouring joints the chain prior ties together: spine1–spine2, spine2–spine3 and
    /// neck–head (all in model axes, so their axis-angles compare directly).
    pub chains: Vec<(usize, usize)>,
}

/// The joint pairs of the chain prior (SMPL-X names).
const CHAINS: &[(&str, &str)] = &[("spine1", "spine2"), ("spine2", "spine3"), ("neck", "head")];

fn split_side(name: &str) -> (Option<&'static str>, &str) {
    if let Some(n) = name.strip_prefix("left_") {
        (Some("left_"), n)
    } else if let Some(n) = name.strip_prefix("right_") {
        (Some("right_"), n)
    } else {
        (None, name)
    }
}

impl Limits {
    /// From joint names (SMPL-X naming), parents and rest joints.
    pub fn new(names: &[String], parents: &[usize], rest: &[DVec3]) -> Self {
        let nj = names.len();
        let index = |n: &str| names.iter().position(|x| x == n);
        let chains = CHAINS.iter().filter_map(|&(a, b)| Some((index(a)?, index(b)?))).collect();
        let mut lim =
            Limits { frame: vec![DMat3::IDENTITY; nj], bounds: vec![None; nj], prior: vec![DVec3::ONE; nj], chains };
        for j in 0..nj {
            let (side, base) = split_side(&names[j]);
            let Some(&(_, end, swing, lo, hi)) = TABLE.iter().find(|r| r.0 == base) else { continue };
            let prefixed = |n: &str| format!("{}{n}", side.unwrap_or(""));
            let bone = if end.is_empty() {
                // a leaf: continue the bone that ends here
                (parents[j] != crate::rig::NONE).then(|| rest[j] - rest[parents[j]])
            } else {
                index(&prefixed(end)).map(|c| rest[c] - rest[j])
            };
            let sign = if side == Some("right_") { -1.0 } else { 1.0 };
            let palm = palm_direction(names, rest, side, sign);
            let frame = match (swing, bone) {
                (Swing::Axes, _) | (_, None) => Some(DMat3::IDENTITY),
                (Swing::Back, Some(d)) => hinge_frame(d, -DVec3::Z),
                (Swing::Forward, Some(d)) => hinge_frame(d, DVec3::Z),
                (Swing::Down, Some(d)) => hinge_frame(d, -DVec3::Y),
                (Swing::Palm, Some(d)) => palm.and_then(|p| hinge_frame(d, p)),
            };
            let Some(frame) = frame else { continue };
            lim.frame[j] = frame;
            lim.bounds[j] = Some((DVec3::from_array(lo), DVec3::from_array(hi)));
            lim.prior[j] = DVec3::from_array(prior_shape(base));
        }
        lim
    }

    /// Keeps the chain pairs (a, b) for which `keep(a, b)` holds.
    pub fn keep_chains(&mut self, keep: impl Fn(usize, usize) -> bool) {
        self.chains.retain(|&(a, b)| keep(a, b));
    }

    /// Of the two axis-angle vectors of the rotation near |θ| = π (θ and θ − 2π·θ̂), the one
    /// outside the limits by less. Limits are asymmetric, so judging only the principal vector
    /// would make the limit cost jump where a rotation crosses π: a joint stuck there (a cold
    /// start that turned an elbow by 180°) then rejects every step of the solver.
    pub fn nearest_representation(&self, j: usize, theta: DVec3) -> DVec3 {
        let t = theta.length();
        if t < std::f64::consts::FRAC_PI_2 || self.bounds[j].is_none() {
            return theta;
        }
        let other = theta * (1.0 - 2.0 * std::f64::consts::PI / t);
        let excess = |v: DVec3| self.violations(j, v).map(|(_, e)| e * e).sum::<f64>();
        if excess(other) < excess(theta) {
            other
        } else {
            theta
        }
    }

    /// Components outside the limits: (component, excess) with excess = θ' − bound.
    pub fn violations(&self, j: usize, theta: DVec3) -> impl Iterator<Item = (usize, f64)> + '_ {
        let t = self.frame[j].transpose() * theta;
        let b = self.bounds[j];
        (0..3).filter_map(move |c| {
            let (lo, hi) = b?;
            if t[c] > hi[c] {
                Some((c, t[c] - hi[c]))
            } else if t[c] < lo[c] {
                Some((c, t[c] - lo[c]))
            } else {
                None
            }
        })
    }
}

/// Towards the palm: the hand's knuckle plane normal, signed so it points to the palm side.
fn palm_direction(names: &[String], rest: &[DVec3], side: Option<&str>, sign: f64) -> Option<DVec3> {
    let side = side?;
    let at = |n: &str| names.iter().position(|x| *x == format!("{side}{n}")).map(|i| rest[i]);
    let (w, i, p) = (at("wrist")?, at("index1")?, at("pinky1")?);
    let n = ((i - w).cross(p - w) * -sign).normalize_or_zero();
    (n != DVec3::ZERO).then_some(n)
}

/// F = [h, d, h × d] with h = d × s: positive rotation about h swings the bone d towards s.
fn hinge_frame(bone: DVec3, swing: DVec3) -> Option<DMat3> {
    let d = bone.normalize_or_zero();
    let s = (swing - d * swing.dot(d)).normalize_or_zero();
    if d == DVec3::ZERO || s == DVec3::ZERO {
        return None;
    }
    let h = d.cross(s);
    Some(DMat3::from_cols(h, d, h.cross(d)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::exp_so3;

    fn tpose() -> (Vec<String>, Vec<usize>, Vec<DVec3>) {
        let names = [
            "pelvis",
            "left_hip",
            "left_knee",
            "left_ankle",
            "left_shoulder",
            "left_elbow",
            "left_wrist",
            "left_index1",
            "left_pinky1",
            "left_middle1",
            "right_shoulder",
            "right_elbow",
            "right_wrist",
        ];
        let parents = [usize::MAX, 0, 1, 2, 0, 4, 5, 6, 6, 6, 0, 10, 11];
        let rest = [
            (0.0, 0.9, 0.0),
            (0.1, 0.85, 0.0),
            (0.1, 0.45, 0.0),
            (0.1, 0.05, 0.0),
            (0.2, 1.4, 0.0),
            (0.45, 1.4, 0.0),
            (0.7, 1.4, 0.0),
            (0.79, 1.4, 0.02),
            (0.78, 1.4, -0.03),
            (0.8, 1.4, 0.0),
            (-0.2, 1.4, 0.0),
            (-0.45, 1.4, 0.0),
            (-0.7, 1.4, 0.0),
        ];
        (
            names.iter().map(|s| s.to_string()).collect(),
            parents.to_vec(),
            rest.iter().map(|&(x, y, z)| DVec3::new(x, y, z)).collect(),
        )
    }

    /// Where a positive flexion of joint j sends its bone.
    fn flexed_bone(l: &Limits, rest: &[DVec3], j: usize, child: usize) -> DVec3 {
        exp_so3(l.frame[j].col(0) * 1.0) * (rest[child] - rest[j])
    }

    #[test]
    fn flexion_bends_knees_back_elbows_forward_fingers_to_the_palm() {
        let (names, parents, rest) = tpose();
        let l = Limits::new(&names, &parents, &rest);
        assert!(flexed_bone(&l, &rest, 2, 3).z < -0.3, "knee flexes backwards");
        assert!(flexed_bone(&l, &rest, 5, 6).z > 0.2, "left elbow flexes forwards");
        assert!(flexed_bone(&l, &rest, 11, 12).z > 0.2, "right elbow flexes forwards");
        assert!(flexed_bone(&l, &rest, 6, 9).y < -0.05, "the T-pose palm faces down");
        // SMPL-X conventions: knee flexion is +x, left elbow flexion −y, right elbow +y.
        assert!((l.frame[2].col(0) - DVec3::X).length() < 1e-9);
        assert!((l.frame[5].col(0) + DVec3::Y).length() < 1e-9);
        assert!((l.frame[11].col(0) - DVec3::Y).length() < 1e-9);
    }

    #[test]
    fn hyperextension_is_a_violation() {
        let (names, parents, rest) = tpose();
        let l = Limits::new(&names, &parents, &rest);
        assert_eq!(l.violations(2, DVec3::new(1.0, 0.0, 0.0)).count(), 0);
        let v: Vec<_> = l.violations(2, DVec3::new(-0.5, 0.0, 0.0)).collect();
        assert_eq!(v.len(), 1);
        assert!((v[0].1 + 0.4).abs() < 1e-12);
        assert_eq!(l.violations(0, DVec3::new(3.0, 0.0, 0.0)).count(), 0, "the root is free");
    }

    /// Crossing |θ| = π flips the principal axis-angle vector; the limit cost must not jump there
    /// (it did: a cold start's 180° elbow then made the solver reject every step).
    #[test]
    fn limit_cost_is_continuous_across_pi() {
        use crate::geom::log_so3;
        let (names, parents, rest) = tpose();
        let l = Limits::new(&names, &parents, &rest);
        let axis = DVec3::new(-0.31, -0.89, 0.34).normalize();
        let cost = |angle: f64| {
            let theta = l.nearest_representation(5, log_so3(&exp_so3(axis * angle)));
            l.violations(5, theta).map(|(_, e)| e * e).sum::<f64>()
        };
        let pi = std::f64::consts::PI;
        let (below, above) = (cost(pi - 1e-6), cost(pi + 1e-6));
        assert!(below > 0.1, "a 180° elbow is well outside its limits ({below})");
        assert!((below - above).abs() < 1e-4, "limit cost jumps across π: {below} vs {above}");
        // and the principal vector alone would have jumped
        let raw = |angle: f64| l.violations(5, log_so3(&exp_so3(axis * angle))).map(|(_, e)| e * e).sum::<f64>();
        assert!((raw(pi - 1e-6) - raw(pi + 1e-6)).abs() > 0.1);
    }
}
