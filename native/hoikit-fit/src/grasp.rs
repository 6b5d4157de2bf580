//! Auto-grasp (issue 11): close a placed hand's fingers onto an object until they touch it,
//! without penetrating it, within the joint limits and near a natural hand shape.
//!
//! The hand's skin is fitted like markers (the body solver's rig, Jacobians and priors), to
//! targets that are re-chosen every round from the object's surface (an ICP loop):
//! - every hand vertex inside the object is pushed to just outside its closest surface point
//!   (weight `PUSH`), so nothing penetrates;
//! - per finger, the pad vertices of its distal segment nearest to the object are pulled to their
//!   closest surface points (weight `PULL`) until the finger touches (within `contact_m`), and
//!   are then held there;
//! - the pose prior (towards the flat hand) and the soft joint limits keep the hand natural; the
//!   wrist may turn within `wrist_range_rad` of where the user put it, the arm stays;
//! - digits left out of the grasp (`digits`) curl towards the object and stop short of it; `held`
//!   digits are not solved at all (a lateral grasp's fist stays as it starts).
//!
//! Which fingers reach depends on where the hand was placed: an object the fingers cannot reach
//! leaves them short, and the result says which fingers touch.
use glam::{DMat3, DVec3};
use hoikit_contact::spatial::MeshIndex;
use hoikit_core::BodyModel;

use crate::geom::{exp_so3, log_so3};
use crate::limits::Limits;
use crate::markers::Placement;
use crate::rig::{eval_target, Chain, Kin, Rig, State, TargetLin};
use crate::setup::{marker_rig, Body, RigSpec};
use crate::solve::{solve, Problem, Weights, Work};
use crate::{invalid, FitError};

/// The hand's digits, thumb first; each has joints `<side>_<digit>1..3`.
pub const DIGITS: [&str; 5] = ["thumb", "index", "middle", "ring", "pinky"];

#[derive(Clone, Debug)]
pub struct GraspOptions {
    /// "left" or "right".
    pub side: String,
    /// ICP rounds (each re-chooses the targets, then a few solver iterations).
    pub rounds: usize,
    /// A digit within this distance of the object touches it (m).
    pub contact_m: f64,
    /// How far the wrist may turn from its start (rad; 0 holds it).
    pub wrist_range_rad: f64,
    /// How deep the pads press into the surface (m): a grip holds by it (with the hand fixed,
    /// as in the thesis' physics check, only pressure holds an object against gravity).
    pub squeeze_m: f64,
    /// After the closing, push-only rounds bring every vertex to within this of the grip (m).
    pub clean_m: f64,
    pub correctives: bool,
    /// The digits that close onto the object (`DIGITS` order); the others curl towards it and
    /// stop short (a pinch closes the thumb, index and middle finger only).
    pub digits: [bool; 5],
    /// Digits whose joints stay as they start (a lateral grasp's fingers, curled into a fist).
    pub held: [bool; 5],
}

impl Default for GraspOptions {
    fn default() -> Self {
        GraspOptions { side: "right".into(), rounds: 40, contact_m: 0.002, wrist_range_rad: 0.15, squeeze_m: SQUEEZE_M, clean_m: CLEAN_TOLERANCE_M, correctives: true, digits: [true; 5], held: [false; 5] }
    }
}

#[derive(Clone, Debug)]
pub struct Grasp {
    /// Local axis-angle of every joint (the start pose with the hand's joints changed).
    pub pose: Vec<[f64; 3]>,
    /// Per digit (`DIGITS` order), the signed distance of its two outer segments' deepest vertex
    /// to the surface (m): negative where the digit presses into the object.
    pub digit_signed_m: [f64; 5],
    /// The deepest hand vertex inside the object (m, 0 when none is).
    pub penetration_depth_m: f64,
    pub rounds: usize,
}

impl Grasp {
    /// The digits that touch the object (within `contact_m`).
    pub fn touching(&self, contact_m: f64) -> Vec<&'static str> {
        DIGITS.iter().zip(&self.digit_signed_m).filter(|(_, &d)| d <= contact_m).map(|(&n, _)| n).collect()
    }
}

/// How far the pads press in by default (m): with the hand fixed, as in the thesis' physics
/// check, only pressure holds an object against gravity.
pub const SQUEEZE_M: f64 = 0.0003;
/// Vertices deeper than the grip by this much are pushed back to it (m).
const PUSH_TOLERANCE_M: f64 = 0.0005;
/// After the closing, push-only rounds bring every vertex to within this of the grip (m).
pub const CLEAN_TOLERANCE_M: f64 = 0.0002;
const CLEAN_ROUNDS: usize = 16;
/// A swap's targets are where the captured contacts were: by default only deep vertices are trimmed.
pub const SWAP_CLEAN_TOLERANCE_M: f64 = 0.0012;
const SWAP_CLEAN_ROUNDS: usize = 3;
/// A swap's tighter trims (below `SWAP_CLEAN_TOLERANCE_M`) take this many push-only rounds.
const SWAP_TIGHT_CLEAN_ROUNDS: usize = 8;
/// Every how many hand vertices one is held in place while others are pushed out (the joints
/// are held as well by a few hundred as by all, at a fraction of the cost).
const HOLD_STRIDE: usize = 6;
/// How far the closest points are searched: an open hand's fingertips lie up to ~6 cm from the
/// object; a swap needs only the vertices inside it or about to be.
const SURFACE_RADIUS_M: f32 = 0.15;
const POINTS_RADIUS_M: f32 = 0.012;
const PUSH: f64 = 30.0;
const PULL: f64 = 1.0;
/// How far from the object a digit that is not in the grasp comes to rest (m).
const IDLE_CLEARANCE_M: f64 = 0.015;
/// Pad vertices pulled per digit: the ones nearest the object.
const PULLED_PER_DIGIT: usize = 3;
const ITERATIONS_PER_ROUND: usize = 6;
/// A solver iteration turns no joint component more than this (rad).
const MAX_STEP_RAD: f64 = 1.0;
/// Rounds after which a grasp with the thumb and two fingers pressed stops waiting for the rest.
const SETTLE_ROUNDS: usize = 12;
/// A grasp whose digits' summed gap shrank by less than STALL_GAIN_M in STALL_ROUNDS rounds stops.
const STALL_ROUNDS: usize = 6;
const STALL_GAIN_M: f64 = 0.0005;
/// Step halvings per round when a step pushes outside vertices into the object deeper than
/// `NEW_DEPTH_M`.
const MAX_HALVINGS: usize = 4;
const NEW_DEPTH_M: f64 = 0.001; // beyond the grip
/// A hand deeper than this in the object at the start was placed wrong: it is refused.
const MAX_START_DEPTH_M: f64 = 0.01;
/// While the hand is deeper than this in the object (a start inside it), it is only pushed out.
const PULL_DEPTH_M: f64 = 0.002;
/// A vertex keeps its side of a closed surface when it moved this much less than its distance to
/// it (m): the f32 positions' and distances' rounding is far below.
const SIDE_MARGIN_M: f64 = 1e-5;

/// The hand of one side: its joints and its vertices with the digit segment each belongs to.
struct Hand {
    joints: Vec<usize>,
    wrist: usize,
    /// Hand vertices (skinning weight on the hand ≥ 0.5).
    vertices: Vec<u32>,
    /// Per hand vertex: Some((digit, segment 1..3)) by its dominant joint, None for the palm.
    part: Vec<Option<(usize, usize)>>,
}

impl Hand {
    fn of(model: &BodyModel, side: &str) -> Result<Hand, FitError> {
        let find = |n: String| model.joint_names.iter().position(|x| *x == n);
        let Some(wrist) = find(format!("{side}_wrist")) else {
            return invalid(format!("{}: no '{side}_wrist' joint (side must be left or right)", model.name()));
        };
        let mut digit_joint = Vec::new();
        for (d, digit) in DIGITS.iter().enumerate() {
            for k in 1..=3 {
                let Some(j) = find(format!("{side}_{digit}{k}")) else {
                    return invalid(format!("{}: no '{side}_{digit}{k}' joint: the model has no articulated hand", model.name()));
                };
                digit_joint.push((j, (d, k)));
            }
        }
        let joints: Vec<usize> = std::iter::once(wrist).chain(digit_joint.iter().map(|&(j, _)| j)).collect();
        let (mut vertices, mut part) = (Vec::new(), Vec::new());
        for v in 0..model.num_vertices() {
            let w: Vec<(usize, f32)> = model.weights.of(v).collect();
            let on_hand: f32 = w.iter().filter(|(j, _)| joints.contains(j)).map(|(_, x)| x).sum();
            if on_hand < 0.5 {
                continue;
            }
            let dominant = w.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map(|&(j, _)| j);
            vertices.push(v as u32);
            part.push(dominant.and_then(|j| digit_joint.iter().find(|(x, _)| *x == j).map(|&(_, p)| p)));
        }
        if vertices.is_empty() {
            return invalid(format!("{}: no vertex is skinned to the {side} hand", model.name()));
        }
        Ok(Hand { joints, wrist, vertices, part })
    }
}

/// Positions of every target of `rig` at `s` (f32, for the spatial queries).
fn positions(rig: &Rig, s: &State) -> Vec<[f32; 3]> {
    let mut kin = Kin::default();
    kin.compute(rig, s, false, false);
    let (mut lin, mut chain) = (TargetLin::new(rig.num_local(), 0), Chain::default());
    rig.targets
        .iter()
        .map(|t| {
            eval_target(rig, &kin, s, t, &mut lin, &mut chain, false, false);
            lin.p.as_vec3().to_array()
        })
        .collect()
}

/// The hand's vertices and what the object says about them: per vertex its signed distance
/// (negative inside: winding number > ½, as `MeshIndex::signed_distance`) and closest surface point,
/// searched within `radius`.
struct Contact {
    p: Vec<[f32; 3]>,
    sd: Vec<f64>,
    closest: Vec<DVec3>,
    radius: f32,
}

/// Closest points are searched within `radius` (m): farther vertices get ±∞ and themselves as
/// their closest point (the search is most of a round's time, and a swap's targets are given).
fn contact(object: &MeshIndex, p: Vec<[f32; 3]>, radius: f32) -> Contact {
    let inside = object.winding_numbers(&p);
    let (sd, closest) = object
        .closest_points(&p, radius)
        .into_iter()
        .zip(&p)
        .zip(inside)
        .map(|((c, q), w)| {
            let d = c.map_or(f64::INFINITY, |c| f64::from(c.distance));
            (if w > 0.5 { -d } else { d }, DVec3::from_array(c.map_or(*q, |c| c.point).map(f64::from)))
        })
        .unzip();
    Contact { p, sd, closest, radius }
}

/// `contact` at `p`, vertex for vertex a small move from `before`'s, with the same numbers:
/// - on a closed mesh a vertex that moved less than its distance to the surface cannot have
///   crossed it, so it keeps its side and only the others need a winding number (an open mesh's
///   winding number varies off the surface too: every vertex is counted there);
/// - a vertex's old closest point lies on the surface, so the new closest one is at most as far:
///   the search starts from that bound (a round moves most vertices far less than the radius).
///
/// A vertex marked in `bounds` that is known to stay outside gets only a lower bound on its
/// distance (and no closest point): the rounds ask of such a vertex only that it is outside
/// (`round_targets`, `depth`, `entered`), and most of the hand is.
fn contact_after(object: &MeshIndex, before: &Contact, p: Vec<[f32; 3]>, radius: f32, bounds: &[bool]) -> Contact {
    use rayon::prelude::*;
    let closed = object.is_closed();
    let (sd, closest): (Vec<f64>, Vec<DVec3>) = p
        .par_iter()
        .with_min_len(256)
        .zip(&before.p)
        .zip(&before.sd)
        .zip(&before.closest)
        .zip(bounds)
        .map(|((((&q, &q0), &sd0), &c0), &bound)| {
            let x = DVec3::from_array(q.map(f64::from));
            let moved = x.distance(DVec3::from_array(q0.map(f64::from)));
            let clear = if sd0.is_finite() { sd0.abs() } else { f64::from(before.radius) };
            let kept = closed && moved + SIDE_MARGIN_M < clear;
            if kept && bound && sd0 > 0.0 {
                return (clear - moved, x);
            }
            let inside = if kept { sd0 < 0.0 } else { object.winding_number(q) > 0.5 };
            let known = sd0.is_finite() && !(bound && sd0 > 0.0);
            let limit = if known { radius.min((x.distance(c0) + SIDE_MARGIN_M) as f32) } else { radius };
            let c = object.closest_within(q, limit);
            let d = c.map_or(f64::INFINITY, |c| f64::from(c.distance));
            (if inside { -d } else { d }, c.map_or(x, |c| DVec3::from_array(c.point.map(f64::from))))
        })
        .unzip();
    Contact { p, sd, closest, radius }
}

impl Contact {
    /// Per digit, the signed distance of its two outer segments' deepest vertex (negative inside).
    fn digit_signed(&self, hand: &Hand) -> [f64; 5] {
        let mut d = [f64::INFINITY; 5];
        for (i, p) in hand.part.iter().enumerate() {
            if let Some((digit, seg)) = *p {
                if seg >= 2 {
                    d[digit] = d[digit].min(self.sd[i]);
                }
            }
        }
        d
    }

    fn depth(&self) -> f64 {
        self.sd.iter().fold(0.0f64, |m, &x| m.max(-x))
    }

    /// How deep the vertices outside the object here are inside it in `after`.
    fn entered(&self, after: &Contact) -> f64 {
        self.sd.iter().zip(&after.sd).filter(|(b, _)| **b >= 0.0).fold(0.0f64, |m, (_, &a)| m.max(-a))
    }
}

/// What the hand closes onto: the nearest surface (auto-grasp) or given points per hand vertex
/// (the contacts a swap transfers), as (index into `Hand::vertices`, target point).
enum Goal<'a> {
    Surface,
    Points(&'a [(usize, DVec3)]),
}

/// The targets of one round: (observations, weights) per hand vertex (NaN = not a target).
fn round_targets(hand: &Hand, c: &Contact, squeeze: f64, goal: Option<&Goal>, tolerance: f64, (active, held): (&[bool; 5], &[bool; 5])) -> (Vec<f32>, Vec<f64>) {
    let n = hand.vertices.len();
    let (mut obs, mut weight) = (vec![f32::NAN; 3 * n], vec![0.0; n]);
    let mut set = |i: usize, x: DVec3, w: f64| {
        obs[3 * i..3 * i + 3].copy_from_slice(&x.as_vec3().to_array());
        weight[i] = w;
    };
    // Only the fingertips press in (`squeeze` below the surface): the pressure sits where the
    // digits oppose each other, and the rest of the hand stays out (less volume inside).
    let allowed = |i: usize| if matches!(hand.part[i], Some((_, 3))) { squeeze } else { 0.0 };
    let grip = |i: usize, depth: f64| {
        let away = DVec3::from_array(c.p[i].map(f64::from)) - c.closest[i];
        c.closest[i] - away.normalize_or_zero() * depth * c.sd[i].signum()
    };
    for i in 0..n {
        if c.sd[i] < -(allowed(i) + tolerance) {
            set(i, grip(i, allowed(i)), PUSH);
        }
    }
    // Out of the object first, then close; while only pushing, every other vertex is held where
    // it is (the pose prior alone would open the hand again).
    if goal.is_none() || c.depth() > squeeze + PULL_DEPTH_M {
        for i in (0..n).step_by(HOLD_STRIDE) {
            if c.sd[i] >= -(allowed(i) + tolerance) {
                set(i, DVec3::from_array(c.p[i].map(f64::from)), PULL);
            }
        }
        return (obs, weight);
    }
    let goal = goal.unwrap();
    if let Goal::Points(points) = goal {
        for &(i, x) in points.iter() {
            if c.sd[i] >= -(allowed(i) + PUSH_TOLERANCE_M) {
                set(i, x, PULL);
            }
        }
        return (obs, weight);
    }
    for digit in (0..DIGITS.len()).filter(|&d| !held[d]) {
        let mut pads: Vec<usize> = (0..n).filter(|&i| hand.part[i] == Some((digit, 3)) && c.sd[i] >= -squeeze).collect();
        pads.sort_by(|&a, &b| c.sd[a].total_cmp(&c.sd[b]));
        // A digit left out of the grasp curls towards the object too, but stops short of it (a
        // relaxed finger beside a pinch, not a straight one)
        let depth = if active[digit] { squeeze } else { -IDLE_CLEARANCE_M };
        for &i in pads.iter().take(PULLED_PER_DIGIT) {
            set(i, grip(i, depth), PULL);
        }
    }
    (obs, weight)
}

/// The grasp is done: every digit touches (within `contact_m`, or, with a squeeze, pressed in by
/// half of it: a pad that only comes near holds nothing in the physics check); after
/// `SETTLE_ROUNDS`, the thumb and two fingers suffice (the others may not reach).
fn seated(signed: &[f64; 5], opts: &GraspOptions, rounds: usize) -> bool {
    let limit = if opts.squeeze_m > 0.0 { -0.5 * opts.squeeze_m } else { opts.contact_m };
    let pressed = signed.iter().zip(&opts.digits).filter(|&(&d, &on)| on && d <= limit).count();
    let active = opts.digits.iter().filter(|&&on| on).count();
    pressed == active || (rounds >= SETTLE_ROUNDS && signed[0] <= limit && pressed >= 3.min(active))
}

/// The pose halfway between two states (per joint along the shortest rotation; same translation).
fn halfway(a: &State, b: &State) -> State {
    let rot = a.rot.iter().zip(&b.rot).map(|(&ra, &rb)| ra * exp_so3(log_so3(&(ra.transpose() * rb)) * 0.5)).collect();
    State { rot, ..b.clone() }
}

/// `r`, turned back towards `from` so that it is at most `range` (rad) from it.
fn within(from: DMat3, r: DMat3, range: f64) -> DMat3 {
    let rel = log_so3(&(from.transpose() * r));
    let angle = rel.length();
    if angle <= range {
        r
    } else {
        from * exp_so3(rel * (range / angle))
    }
}

/// One hand's solver: its vertices as targets of the body rig, its joints free.
struct HandSolver {
    hand: Hand,
    rig: Rig,
    limits: Limits,
}

impl HandSolver {
    fn new(model: &BodyModel, body: &Body, betas: &[f64], opts: &GraspOptions) -> Result<HandSolver, FitError> {
        let hand = Hand::of(model, &opts.side)?;
        let held: Vec<usize> = (0..DIGITS.len()).filter(|&d| opts.held[d]).flat_map(|d| hand.joints[1 + 3 * d..4 + 3 * d].to_vec()).collect();
        let active: Vec<usize> =
            hand.joints.iter().copied().filter(|&j| (opts.wrist_range_rad > 0.0 || j != hand.wrist) && !held.contains(&j)).collect();
        let spec = RigSpec { num_shape: 0, num_expr: 0, correctives: opts.correctives, active };
        let placements: Vec<Placement> = hand
            .vertices
            .iter()
            .map(|&v| Placement { face: None, vertices: [v; 3], bary: [1.0, 0.0, 0.0], offset_m: 0.0, segment: None, free: false })
            .collect();
        let rig = marker_rig(body, &spec, betas, &placements, false);
        let limits = Limits::new(&model.joint_names, &body.parents, &body.joints(betas));
        Ok(HandSolver { hand, rig, limits })
    }

    /// ICP rounds from `start` towards `goal`; `w` holds the translation (and, for a swap, the
    /// captured pose). Returns the state, its contact and the rounds taken.
    fn close(&self, object: &MeshIndex, start: &State, goal: &Goal, w: Weights, opts: &GraspOptions) -> (State, Contact, usize) {
        self.close_from(object, start, start, goal, w, opts)
    }

    /// `close` from `start`, held by the priors near `anchor` (same translation).
    fn close_from(&self, object: &MeshIndex, start: &State, anchor: &State, goal: &Goal, w: Weights, opts: &GraspOptions) -> (State, Contact, usize) {
        let (hand, rig) = (&self.hand, &self.rig);
        let (mut s, mut work) = (start.clone(), Work::default());
        if matches!(goal, Goal::Surface) {
            work.mu = Some(1e-4);
        }
        let mut radius = match goal {
            Goal::Surface => SURFACE_RADIUS_M,
            Goal::Points(_) => POINTS_RADIUS_M,
        };
        let mut c = contact(object, positions(rig, &s), radius);
        // The vertices whose distance outside matters: none in a swap (its result is the pose
        // alone); on a surface the digits' two outer segments (their pads are pulled in, and
        // their distances tell when the grasp is seated and what the result reports).
        let bounds: Vec<bool> = match goal {
            Goal::Points(_) => vec![true; hand.vertices.len()],
            Goal::Surface => hand.part.iter().map(|p| !matches!(p, Some((_, k)) if *k >= 2)).collect(),
        };
        let mut rounds = 0;
        let (mut best_gap, mut improved) = (f64::INFINITY, 0);
        while rounds < opts.rounds {
            rounds += 1;
            if matches!(goal, Goal::Surface) {
                // no vertex needs a search much beyond the farthest digit (a round moves less)
                let far = c.digit_signed(hand).iter().fold(0.0f64, |m, &d| m.max(d));
                radius = (2.0 * far + 0.01).clamp(f64::from(POINTS_RADIUS_M), f64::from(SURFACE_RADIUS_M)) as f32;
            }
            c = self.round(object, anchor, &mut s, &mut work, &c, Some(goal), (PUSH_TOLERANCE_M, radius, &bounds), w, opts);
            if !matches!(goal, Goal::Surface) {
                continue;
            }
            let signed = c.digit_signed(hand);
            if seated(&signed, opts, rounds) && c.depth() <= opts.squeeze_m + PUSH_TOLERANCE_M {
                break;
            }
            // stalled: the digits have come no closer for a while (the caller may try another placement)
            let gap: f64 = signed.iter().map(|d| d.max(0.0)).sum();
            if gap < best_gap - STALL_GAIN_M {
                (best_gap, improved) = (gap, rounds);
            } else if rounds >= SETTLE_ROUNDS && rounds - improved >= STALL_ROUNDS {
                break;
            }
        }
        // The pulls may leave a vertex up to PUSH_TOLERANCE_M + NEW_DEPTH_M deeper than the grip:
        // a few rounds that only push bring the whole hand to within CLEAN_TOLERANCE_M of it.
        // (A swap's targets are where the captured contacts were: only deep vertices are trimmed.)
        let clean_rounds = match goal {
            Goal::Surface => CLEAN_ROUNDS,
            Goal::Points(_) if opts.clean_m < SWAP_CLEAN_TOLERANCE_M => SWAP_TIGHT_CLEAN_ROUNDS,
            Goal::Points(_) => SWAP_CLEAN_ROUNDS,
        };
        let clean = opts.clean_m;
        for _ in 0..clean_rounds {
            if c.depth() <= opts.squeeze_m + clean {
                break;
            }
            rounds += 1;
            c = self.round(object, anchor, &mut s, &mut work, &c, None, (clean, radius, &bounds), w, opts);
        }
        (s, c, rounds)
    }

    /// One ICP round from `s` (whose contact is `c`): targets, a few solver iterations, the
    /// translation and wrist held, halved back while it drives outside vertices in. Returns the
    /// new contact (`bounds`: see `contact_after`).
    #[allow(clippy::too_many_arguments)]
    fn round(&self, object: &MeshIndex, anchor: &State, s: &mut State, work: &mut Work, c: &Contact, goal: Option<&Goal>,
             (tolerance, radius, bounds): (f64, f32, &[bool]), w: Weights, opts: &GraspOptions) -> Contact {
        let (hand, rig) = (&self.hand, &self.rig);
        let (obs, weight) = round_targets(hand, c, opts.squeeze_m, goal, tolerance, (&opts.digits, &opts.held));
        let problem = Problem { rig, limits: &self.limits, obs: &obs, target_weight: Some(&weight), anchor: Some(anchor), w };
        let before = s.clone();
        solve(&problem, s, work, ITERATIONS_PER_ROUND);
        s.transl = anchor.transl;
        s.rot[hand.wrist] = within(anchor.rot[hand.wrist], s.rot[hand.wrist], opts.wrist_range_rad);
        // A round's targets only see the vertices inside at its start: a step that drives
        // vertices that were outside into the object is taken back by halves.
        let mut next = contact_after(object, c, positions(rig, s), radius, bounds);
        for _ in 0..MAX_HALVINGS {
            if c.entered(&next) <= opts.squeeze_m + NEW_DEPTH_M {
                break;
            }
            *s = halfway(&before, s);
            next = contact_after(object, c, positions(rig, s), radius, bounds);
        }
        next
    }

    fn grasp(&self, s: &State, c: &Contact, rounds: usize) -> Grasp {
        Grasp {
            pose: s.rot.iter().map(|r| log_so3(r).to_array()).collect(),
            digit_signed_m: c.digit_signed(&self.hand),
            penetration_depth_m: c.depth(),
            rounds,
        }
    }
}

fn state_of(pose: &[[f64; 3]], transl: [f64; 3]) -> State {
    State { rot: pose.iter().map(|&a| exp_so3(DVec3::from_array(a))).collect(), transl: DVec3::from_array(transl), expr: vec![] }
}

fn check_pose(model: &BodyModel, pose: &[[f64; 3]], transl: &[f64; 3]) -> Result<(), FitError> {
    if pose.len() != model.num_joints() || pose.iter().flatten().chain(transl).any(|x| !x.is_finite()) {
        return invalid(format!("the pose needs {} finite joint rotations and a finite translation", model.num_joints()));
    }
    Ok(())
}

/// Closes the `opts.side` hand of `model`, posed by `pose` (local axis-angle per joint),
/// `betas` and `transl` (model coordinates, as `hoikit_core::lbs::forward` takes them), onto
/// `object` (a mesh in the same coordinates; its inside, by winding number, decides penetration,
/// so it should be closed).
pub fn auto_grasp(
    model: &BodyModel,
    pose: &[[f64; 3]],
    betas: &[f64],
    transl: [f64; 3],
    object: &MeshIndex,
    opts: &GraspOptions,
) -> Result<Grasp, FitError> {
    check_pose(model, pose, &transl)?;
    if object.is_empty() {
        return invalid("the object has no triangles");
    }
    let body = Body::new(model);
    let solver = HandSolver::new(model, &body, betas, opts)?;
    let start = state_of(pose, transl);
    let c = contact(object, positions(&solver.rig, &start), SURFACE_RADIUS_M);
    if c.depth() > MAX_START_DEPTH_M {
        return invalid(format!(
            "the {} hand starts {:.0} mm inside the object: place it outside",
            opts.side,
            c.depth() * 1e3
        ));
    }
    // The anchor holds the translation (the body stays); the joints are free but for the priors.
    let w = Weights { sigma: 1.0, temporal: 0.0, temporal_transl: 100.0, chain: 0.0, max_step: MAX_STEP_RAD, ..Weights::default() };
    let (s, c, rounds) = solver.close(object, &start, &Goal::Surface, w, opts);
    Ok(solver.grasp(&s, &c, rounds))
}

/// One frame of a prop swap (`resolve_frames`).
#[derive(Clone, Debug)]
pub struct SwapFrame {
    /// The captured body: local axis-angle per joint and translation (model coordinates).
    pub pose: Vec<[f64; 3]>,
    pub transl: [f64; 3],
    /// The replacement's rigid motion, `v_world = rotation · v_mesh + translation` (rows).
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
    /// Per side of `SwapOptions::sides`: (model vertex, where it should be, in the mesh's frame).
    /// A side without targets keeps its captured pose.
    pub targets: Vec<Vec<(u32, [f64; 3])>>,
    /// Where the solve starts (the whole pose; only the hands' joints are read), e.g. a solved
    /// neighbour: the hands still stay near `pose`. None starts from `pose`.
    pub init: Option<Vec<[f64; 3]>>,
}

#[derive(Clone, Debug)]
pub struct SwapOptions {
    pub sides: Vec<String>,
    /// Per-round solver settings (side ignored); `rounds` is per frame.
    pub grasp: GraspOptions,
    /// How strongly the hand stays at its captured pose (m per rad, as the pose prior).
    pub stay: f64,
}

impl Default for SwapOptions {
    fn default() -> Self {
        SwapOptions { sides: vec!["right".into(), "left".into()], grasp: GraspOptions { rounds: 4, clean_m: SWAP_CLEAN_TOLERANCE_M, ..GraspOptions::default() }, stay: 0.01 }
    }
}

/// The body of one frame expressed in the object's frame (so one index of the replacement serves
/// every frame): the root turned by `Rᵀ` about the world origin, which moves the pelvis joint.
fn into_object_frame(f: &SwapFrame, pelvis: DVec3) -> State {
    let r = DMat3::from_cols_array_2d(&f.rotation).transpose(); // rows given: this is R
    let mut s = state_of(&f.pose, f.transl);
    s.rot[0] = r.transpose() * s.rot[0];
    s.transl = r.transpose() * (pelvis + s.transl - DVec3::from_array(f.translation)) - pelvis;
    s
}

/// Re-solves the hands of every frame of a take onto a replacement prop (`object`, in its own
/// frame): each side's vertices reach their transferred targets, nothing penetrates, and the hand
/// stays near its captured pose. Frames are independent (parallel); the temporal ramps and
/// smoothing around the grasps are the caller's. Returns each frame's pose with only the hands'
/// joints changed.
pub fn resolve_frames(
    model: &BodyModel,
    betas: &[f64],
    object: &MeshIndex,
    frames: &[SwapFrame],
    opts: &SwapOptions,
) -> Result<Vec<Vec<[f64; 3]>>, FitError> {
    use rayon::prelude::*;
    if object.is_empty() {
        return invalid("the replacement has no triangles");
    }
    let body = Body::new(model);
    let pelvis = body.joints(betas)[0];
    let solvers: Vec<HandSolver> = opts
        .sides
        .iter()
        .map(|side| HandSolver::new(model, &body, betas, &GraspOptions { side: side.clone(), ..opts.grasp.clone() }))
        .collect::<Result<_, _>>()?;
    let slots: Vec<Vec<Option<usize>>> = solvers
        .iter()
        .map(|h| {
            let mut slot = vec![None; model.num_vertices()];
            h.hand.vertices.iter().enumerate().for_each(|(i, &v)| slot[v as usize] = Some(i));
            slot
        })
        .collect();
    for (k, f) in frames.iter().enumerate() {
        check_pose(model, &f.pose, &f.transl).map_err(|e| FitError::Invalid(format!("frame {k}: {e}")))?;
        if f.init.as_ref().is_some_and(|p| p.len() != model.num_joints() || p.iter().flatten().any(|x| !x.is_finite())) {
            return invalid(format!("frame {k}: the start pose needs {} finite joint rotations", model.num_joints()));
        }
        if f.targets.len() != solvers.len() {
            return invalid(format!("frame {k}: targets for {} sides, expected {}", f.targets.len(), solvers.len()));
        }
        for (side, t) in f.targets.iter().enumerate() {
            if let Some(&(v, _)) = t.iter().find(|(v, p)| slots[side].get(*v as usize).copied().flatten().is_none() || p.iter().any(|x| !x.is_finite())) {
                return invalid(format!("frame {k}: vertex {v} is not on the {} hand, or its target is not finite", opts.sides[side]));
            }
        }
    }
    let w = Weights { sigma: 1.0, temporal: opts.stay, temporal_transl: 100.0, chain: 0.0, ..Weights::default() };
    Ok(frames
        .par_iter()
        .map(|f| {
            let anchor = into_object_frame(f, pelvis);
            let mut start = anchor.clone();
            if let Some(init) = &f.init {
                solvers.iter().flat_map(|h| &h.hand.joints).for_each(|&j| start.rot[j] = exp_so3(DVec3::from_array(init[j])));
            }
            let mut pose = f.pose.clone();
            for (side, h) in solvers.iter().enumerate() {
                if f.targets[side].is_empty() {
                    continue;
                }
                let points: Vec<(usize, DVec3)> =
                    f.targets[side].iter().map(|&(v, p)| (slots[side][v as usize].unwrap(), DVec3::from_array(p))).collect();
                let (s, _, _) = h.close_from(object, &start, &anchor, &Goal::Points(&points), w, &opts.grasp);
                for &j in &h.hand.joints {
                    pose[j] = log_so3(&s.rot[j]).to_array();
                }
            }
            pose
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed, outward-facing latitude–longitude sphere of radius `r` (m).
    fn sphere(r: f32, rings: u32, segments: u32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let mut v = vec![[0.0, 0.0, r]];
        for i in 1..rings {
            let theta = std::f32::consts::PI * i as f32 / rings as f32;
            for j in 0..segments {
                let phi = std::f32::consts::TAU * j as f32 / segments as f32;
                v.push([r * theta.sin() * phi.cos(), r * theta.sin() * phi.sin(), r * theta.cos()]);
            }
        }
        v.push([0.0, 0.0, -r]);
        let (ring, south) = (|i: u32, j: u32| 1 + (i - 1) * segments + j % segments, v.len() as u32 - 1);
        let mut f = Vec::new();
        for j in 0..segments {
            f.push([0, ring(1, j), ring(1, j + 1)]);
            f.push([south, ring(rings - 1, j + 1), ring(rings - 1, j)]);
            for i in 1..rings - 1 {
                f.push([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)]);
                f.push([ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]);
            }
        }
        (v, f)
    }

    /// Points around the sphere's surface (up to 15 mm in or out) and the same moved up to 2 mm.
    fn points(r: f32) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let mut rng = crate::testmodel::Rng::new(7);
        let mut next = move || rng.next() as f32;
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for _ in 0..2000 {
            let d = glam::Vec3::new(next(), next(), next()).normalize();
            let p = d * (r + 0.015 * next());
            a.push(p.to_array());
            b.push((p + glam::Vec3::new(next(), next(), next()) * 0.002).to_array());
        }
        (a, b)
    }

    #[test]
    fn a_contact_after_a_move_has_the_numbers_of_a_fresh_one() {
        let (v, f) = sphere(0.04, 24, 32);
        let object = MeshIndex::new(&v, &f);
        assert!(object.is_closed());
        let (p0, p1) = points(0.04);
        let before = contact(&object, p0, POINTS_RADIUS_M);
        let fresh = contact(&object, p1.clone(), POINTS_RADIUS_M);
        let n = p1.len();
        let after = contact_after(&object, &before, p1.clone(), POINTS_RADIUS_M, &vec![false; n]);
        assert_eq!(after.sd, fresh.sd);
        assert_eq!(after.closest, fresh.closest);
        assert!(fresh.sd.iter().any(|&d| d < 0.0) && fresh.sd.iter().any(|&d| d > 0.0) && fresh.sd.iter().any(|d| d.is_infinite()));
        // bounds only for the vertices outside: their side, and a distance no larger than theirs
        let lazy = contact_after(&object, &before, p1, POINTS_RADIUS_M, &vec![true; n]);
        let mut bounded = 0;
        for (k, (&l, &x)) in lazy.sd.iter().zip(&fresh.sd).enumerate() {
            assert_eq!(l < 0.0, x < 0.0, "vertex {k}");
            if x < 0.0 || l == x {
                assert_eq!(l, x, "vertex {k}");
                assert!(x >= 0.0 || lazy.closest[k] == fresh.closest[k]);
            } else {
                assert!(l > 0.0 && l <= x, "vertex {k}: {l} > {x}");
                bounded += 1;
            }
        }
        assert!(bounded > 500, "{bounded}");
        assert_eq!(lazy.depth(), fresh.depth());
        assert_eq!(before.entered(&lazy), before.entered(&fresh));
    }

    #[test]
    fn on_an_open_mesh_every_vertex_is_counted_afresh() {
        let (v, f) = sphere(0.04, 24, 32);
        let open: Vec<[u32; 3]> = f.iter().copied().filter(|t| t.iter().all(|&i| v[i as usize][2] > -0.03)).collect();
        let object = MeshIndex::new(&v, &open);
        assert!(!object.is_closed());
        let (p0, p1) = points(0.04);
        let before = contact(&object, p0, POINTS_RADIUS_M);
        let fresh = contact(&object, p1.clone(), POINTS_RADIUS_M);
        let after = contact_after(&object, &before, p1.clone(), POINTS_RADIUS_M, &vec![true; p1.len()]);
        assert_eq!(after.sd, fresh.sd);
        assert_eq!(after.closest, fresh.closest);
    }

    #[test]
    fn held_digits_keep_their_start_pose_while_the_others_close() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../python/hoikit/data/body_model");
        let model = hoikit_core::open_body::build(&dir).unwrap();
        let at = |n: &str| model.joint_names.iter().position(|x| x == n).unwrap();
        let j = model.j_regressor.apply(&model.v_template);
        let joint = |n: &str| DVec3::new(j[3 * at(n)] as f64, j[3 * at(n) + 1] as f64, j[3 * at(n) + 2] as f64);
        // a 4 cm sphere 12 mm in front of the rest palm, as the Python tests place it
        let (wrist, index1, pinky1, middle1) = (joint("right_wrist"), joint("right_index1"), joint("right_pinky1"), joint("right_middle1"));
        let normal = (index1 - wrist).cross(pinky1 - wrist).normalize();
        let centre = (wrist + middle1) / 2.0 + normal * 0.052;
        let (v, f) = sphere(0.04, 24, 32);
        let moved: Vec<[f32; 3]> = v.iter().map(|p| (DVec3::from_array(p.map(f64::from)) + centre).as_vec3().to_array()).collect();
        let object = MeshIndex::new(&moved, &f);
        let mut pose = vec![[0.0; 3]; model.num_joints()];
        pose[at("right_middle2")] = [0.0, 0.0, -0.8]; // a curl to keep
        let opts = GraspOptions { digits: [true, true, false, false, false], held: [false, false, true, true, true], ..GraspOptions::default() };
        let g = auto_grasp(&model, &pose, &[], [0.0; 3], &object, &opts).unwrap();
        for d in ["middle", "ring", "pinky"] {
            for k in 1..=3 {
                let n = format!("right_{d}{k}");
                let (a, b) = (DVec3::from_array(g.pose[at(&n)]), DVec3::from_array(pose[at(&n)]));
                assert!(a.distance(b) < 1e-9, "{n}: {a} from {b}");
            }
        }
        let moved_by = |n: &str| DVec3::from_array(g.pose[at(n)]).length();
        assert!(moved_by("right_thumb2") > 0.05 && moved_by("right_index2") > 0.05, "the closing digits move");
        assert!(g.touching(opts.contact_m).contains(&"thumb"), "{:?}", g.digit_signed_m);
    }
}
