//! Stage I (per subject): betas, each marker's placement on the surface and the poses of a few
//! well-spread frames, solved jointly. Levenberg–Marquardt on the normal equations; the frames'
//! pose blocks are eliminated (Schur complement), leaving a small dense system in the shared
//! unknowns. A marker slides within its face by two barycentric coordinates (exact derivatives:
//! the differences of the posed corners); a step that leaves the face continues on the
//! neighbouring faces, unfolded across their edges, so markers stay on the surface. Weak priors keep betas near zero and markers near their initial guess.
use glam::{DMat3, DVec3};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::geom::kabsch;
use crate::limits::Limits;
use crate::markers::{segment_groups, Placement};
use crate::rig::{eval_target, Chain, Kin, Rig, State, TargetLin, NONE};
use crate::setup::{joint_rig, marker_rig, Body, RigSpec};
use crate::solve::{add_regularisers, apply_step, at_b, geman_mcclure, gram, Normal, Problem, Weights, Work};
use crate::track::{cold_start, core_targets, Observations};
use crate::{FitError, Progress};

#[derive(Clone, Debug)]
pub struct SubjectOptions {
    pub frames: usize,
    pub iterations: usize,
    pub fit_shape: bool,
    pub fit_placement: bool,
    /// Residual-equivalent (m) of one unit of beta; None: the model's own (`shape_prior_of`).
    pub shape_prior: Option<f64>,
    /// Residual-equivalent per metre a free marker slides from its initial guess.
    pub placement_prior: f64,
    /// The same for landmarks (markers not marked free).
    pub landmark_prior: f64,
    /// Residual-equivalent per radian that a segment's landmarks (markers with the same
    /// `segment`) turn together from their initial guesses: sliding them all one way would
    /// re-define the segment's orientation (a head band slid forward is a head tilted back).
    pub segment_prior: f64,
    pub weights: Weights,
    /// Stage I's pose prior (m/rad): stiffer than Stage II's, so that twists and collar/spine
    /// splits cannot trade against sliding markers and shape.
    pub pose_prior: f64,
    pub cold_iters: usize,
}

impl Default for SubjectOptions {
    fn default() -> Self {
        SubjectOptions {
            frames: 12,
            iterations: 60,
            fit_shape: true,
            fit_placement: true,
            shape_prior: None,
            placement_prior: 0.03,
            landmark_prior: 0.1,
            segment_prior: 3.0,
            weights: Weights::default(),
            pose_prior: 0.0005,
            cold_iters: 25,
        }
    }
}

#[derive(Clone, Debug, Default)]
pub struct SubjectReport {
    pub frames: Vec<usize>,
    pub iterations: usize,
    /// RMS marker distance over the Stage-I frames before the joint solve and after.
    pub rms_start_m: f64,
    pub rms_m: f64,
}

pub struct Subject {
    pub betas: Vec<f64>,
    pub placements: Vec<Placement>,
    /// Solved poses of the Stage-I frames (seeds for Stage II cold starts).
    pub poses: Vec<State>,
    pub report: SubjectReport,
}

struct Unknowns {
    betas: Vec<f64>,
    placements: Vec<Placement>,
    states: Vec<State>,
}

struct FrameLin {
    cost: f64,
    hll: Vec<f64>,
    bl: Vec<f64>,
    hlg: Vec<f64>,
    hgg: Vec<f64>,
    bg: Vec<f64>,
    dist: Vec<f64>,
}

struct Ctx<'a> {
    body: &'a Body<'a>,
    obs: Observations<'a>,
    frames: Vec<usize>,
    spec: RigSpec,
    limits: &'a Limits,
    opts: &'a SubjectOptions,
    /// Template-space rest position of each marker, for the placement prior.
    init: Vec<DVec3>,
    /// The layout segments with 3 or more landmarks (marker indices) and their turn at `init`.
    turns: Vec<(Vec<usize>, Turn)>,
    /// Joint targets instead of markers (then nothing slides).
    joints: Option<&'a [usize]>,
    /// Multiplier of the shape and placement priors, and the frame weights (both annealed).
    prior_scale: f64,
    weights: Weights,
    /// Whether the current stage solves the shape and lets markers slide.
    shape: bool,
    shape_prior: f64,
    slide: bool,
}

impl Ctx<'_> {
    fn num_global(&self) -> usize {
        self.spec.num_shape + if self.slide { 2 * self.obs.targets } else { 0 }
    }

    fn rig(&self, u: &Unknowns) -> Rig {
        match self.joints {
            Some(ids) => joint_rig(self.body, &self.spec, &u.betas, ids),
            None => marker_rig(self.body, &self.spec, &u.betas, &u.placements, true),
        }
    }

    fn template_corners(&self, pl: &Placement) -> [DVec3; 3] {
        pl.vertices.map(|v| self.body.position(v, &[]) + self.body.normal(v, &[], 0).0 * pl.offset_m)
    }

    fn frame_lin(&self, rig: &Rig, fi: usize, s: &State, jac: bool) -> FrameLin {
        let (n, ng, ns) = (rig.num_local(), self.num_global(), rig.num_shape);
        let p = Problem {
            rig,
            limits: self.limits,
            obs: self.obs.frame(self.frames[fi]),
            target_weight: None,
            anchor: None,
            w: self.weights,
        };
        let (mut kin, mut chain, mut lin) = (Kin::default(), Chain::default(), TargetLin::new(n, ns));
        kin.compute(rig, s, jac, jac);
        let (mut jl, mut jg, mut r) = (Vec::new(), Vec::new(), Vec::new());
        let mut nm = Normal { dist: vec![f64::NAN; rig.targets.len()], ..Default::default() };
        for (m, t) in rig.targets.iter().enumerate() {
            let Some(x) = p.observed(m) else { continue };
            eval_target(rig, &kin, s, t, &mut lin, &mut chain, jac, jac);
            let e = lin.p - x;
            let (rho, wt) = geman_mcclure(e.length_squared(), p.w.sigma);
            nm.cost += rho;
            nm.dist[m] = e.length();
            if !jac {
                continue;
            }
            let sw = wt.sqrt();
            let slide = [lin.corners[1] - lin.corners[0], lin.corners[2] - lin.corners[0]];
            for c in 0..3 {
                jl.extend(lin.local[c * n..(c + 1) * n].iter().map(|v| v * sw));
                let row = jg.len();
                jg.resize(row + ng, 0.0);
                if self.shape {
                    jg[row..row + ns].iter_mut().zip(&lin.shape[c * ns..(c + 1) * ns]).for_each(|(o, v)| *o = v * sw);
                }
                if self.slide {
                    jg[row + ns + 2 * m] = slide[0][c] * sw;
                    jg[row + ns + 2 * m + 1] = slide[1][c] * sw;
                }
                r.push(e[c] * sw);
            }
        }
        let rows = r.len();
        let mut out =
            FrameLin { cost: 0.0, hll: vec![], bl: vec![], hlg: vec![], hgg: vec![], bg: vec![], dist: vec![] };
        if jac {
            nm.h = vec![0.0; n * n];
            gram(&jl, rows, n, &mut nm.h);
            nm.g = vec![0.0; n];
            at_b(&jl, &r, rows, n, 1, &mut nm.g);
            out.hlg = vec![0.0; n * ng];
            at_b(&jl, &jg, rows, n, ng, &mut out.hlg);
            out.hgg = vec![0.0; ng * ng];
            gram(&jg, rows, ng, &mut out.hgg);
            out.bg = vec![0.0; ng];
            at_b(&jg, &r, rows, ng, 1, &mut out.bg);
        }
        add_regularisers(&p, s, &mut nm, jac);
        out.cost = nm.cost;
        out.hll = nm.h;
        out.bl = nm.g;
        out.dist = nm.dist;
        out
    }

    /// Shape and placement priors: cost, and (H, g) over the global unknowns.
    fn global_prior(&self, u: &Unknowns) -> (f64, DMatrix<f64>, DVector<f64>) {
        let (ng, ns) = (self.num_global(), self.spec.num_shape);
        let (mut h, mut g, mut cost) = (DMatrix::zeros(ng, ng), DVector::zeros(ng), 0.0);
        if self.shape {
            let k2 = (self.shape_prior * self.prior_scale.min(SHAPE_ANNEAL_CAP)).powi(2);
            for s in 0..ns {
                cost += k2 * u.betas[s] * u.betas[s];
                h[(s, s)] += k2;
                g[s] += k2 * u.betas[s];
            }
        }
        if self.slide {
            for (m, pl) in u.placements.iter().enumerate() {
                let k = if pl.free { self.opts.placement_prior } else { self.opts.landmark_prior } * self.prior_scale;
                let x = self.template_corners(pl);
                let e = (pl.on_corners(&x) - self.init[m]) * k;
                let d = [(x[1] - x[0]) * k, (x[2] - x[0]) * k];
                cost += e.length_squared();
                let c = ns + 2 * m;
                for a in 0..2 {
                    g[c + a] += d[a].dot(e);
                    for b in 0..2 {
                        h[(c + a, c + b)] += d[a].dot(d[b]);
                    }
                }
            }
        }
        if self.slide && self.opts.segment_prior > 0.0 {
            cost += self.segment_turns(u, self.opts.segment_prior * self.prior_scale, &mut h, &mut g);
        }
        (cost, h, g)
    }

    /// The segment prior: per segment with 3 or more landmarks, k times the net turn of their
    /// slides (`Turn`), with its derivatives along each slide coordinate.
    fn segment_turns(&self, u: &Unknowns, k: f64, h: &mut DMatrix<f64>, g: &mut DVector<f64>) -> f64 {
        let ns = self.spec.num_shape;
        let mut cost = 0.0;
        for (seg, turn) in &self.turns {
            let mut omega = DVec3::ZERO;
            let mut cols = Vec::with_capacity(2 * seg.len());
            for (i, &m) in seg.iter().enumerate() {
                let pl = &u.placements[m];
                let x = self.template_corners(pl);
                let e = pl.on_corners(&x) - self.init[m];
                omega += turn.of(i, e) * k;
                cols.push((ns + 2 * m, turn.of(i, x[1] - x[0]) * k));
                cols.push((ns + 2 * m + 1, turn.of(i, x[2] - x[0]) * k));
            }
            cost += omega.length_squared();
            for &(a, da) in &cols {
                g[a] += da.dot(omega);
                for &(b, db) in &cols {
                    h[(a, b)] += da.dot(db);
                }
            }
        }
        cost
    }

    fn cost(&self, u: &Unknowns) -> (f64, Vec<Vec<f64>>) {
        let rig = self.rig(u);
        let lins: Vec<FrameLin> =
            (0..self.frames.len()).into_par_iter().map(|fi| self.frame_lin(&rig, fi, &u.states[fi], false)).collect();
        let c = lins.iter().map(|l| l.cost).sum::<f64>() + self.global_prior(u).0;
        (c, lins.into_iter().map(|l| l.dist).collect())
    }

    /// The damped Gauss–Newton step: (global, per-frame local) increments.
    fn step(&self, u: &Unknowns, lins: &[FrameLin], n: usize, mu: f64) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
        let ng = self.num_global();
        let (_, mut s, mut rhs) = self.global_prior(u);
        for l in lins {
            s += DMatrix::from_row_slice(ng, ng, &l.hgg);
            rhs += DVector::from_column_slice(&l.bg);
        }
        damp(&mut s, mu);
        let mut factors = Vec::with_capacity(lins.len());
        for l in lins {
            let mut hll = DMatrix::from_row_slice(n, n, &l.hll);
            damp(&mut hll, mu);
            let chol = hll.cholesky()?;
            let hlg = DMatrix::from_row_slice(n, ng, &l.hlg);
            let bl = DVector::from_column_slice(&l.bl);
            s -= hlg.transpose() * chol.solve(&hlg);
            rhs -= hlg.transpose() * chol.solve(&bl);
            factors.push((chol, hlg, bl));
        }
        let dg = if ng > 0 { -s.cholesky()?.solve(&rhs) } else { DVector::zeros(0) };
        let mut dl: Vec<Vec<f64>> =
            factors.iter().map(|(chol, hlg, bl)| (-chol.solve(&(bl + hlg * &dg))).as_slice().to_vec()).collect();
        let mut dg = dg.as_slice().to_vec();
        // A trust region: nearly free directions (twists, shape trading against sliding) must not
        // take huge steps from a quadratic model.
        let rot = dl
            .iter()
            .flat_map(|d| {
                d[..3 * self.spec.active.len()]
                    .chunks_exact(3)
                    .map(|c| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt())
            })
            .fold(0.0, f64::max);
        let shape = dg[..if self.shape { self.spec.num_shape } else { 0 }].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let k = (MAX_ROTATION / rot.max(1e-300)).min(MAX_SHAPE_STEP / shape.max(1e-300)).min(1.0);
        if k < 1.0 {
            dg.iter_mut().chain(dl.iter_mut().flatten()).for_each(|v| *v *= k);
        }
        dg.iter().chain(dl.iter().flatten()).all(|v| v.is_finite()).then_some((dg, dl))
    }

    fn apply(&self, rig: &Rig, u: &Unknowns, dg: &[f64], dl: &[Vec<f64>]) -> Unknowns {
        let ns = self.spec.num_shape;
        let mut betas = u.betas.clone();
        if self.shape {
            betas.iter_mut().zip(dg).for_each(|(b, d)| *b += d);
        }
        let mut placements = u.placements.clone();
        if self.slide {
            for (m, pl) in placements.iter_mut().enumerate() {
                let (d1, d2) = (dg[ns + 2 * m], dg[ns + 2 * m + 1]);
                // a trust region on sliding: the face-plane step stays near the surface
                let x = self.template_corners(pl);
                let slide = ((x[1] - x[0]) * d1 + (x[2] - x[0]) * d2).length();
                let k = if slide > MAX_SLIDE_M { MAX_SLIDE_M / slide } else { 1.0 };
                let step = [-(d1 + d2) * k, d1 * k, d2 * k];
                let (f, b) = self.body.surface.walk(&self.body.model.v_template, pl.face.unwrap_or(0), pl.bary, step);
                *pl = Placement { face: Some(f), vertices: self.body.model.faces[f as usize], bary: b, ..pl.clone() };
            }
        }
        let states = u.states.iter().zip(dl).map(|(s, d)| apply_step(rig, s, d)).collect();
        Unknowns { betas, placements, states }
    }
}

/// The shape prior for a model's betas (residual-equivalent per unit). SMPL-X's betas are whitened
/// statistics of real bodies, so a weak prior lets the data speak. The open body's 13 directions
/// are geometric (scale, bone lengths, widths), and real captures pull them far past plausible
/// bodies to absorb what they cannot express (CMU 01_01 at 0.002: upper arms +34 %, hips −47 %
/// wide); 2.5 times the prior keeps the shapes plausible and still lets a reshaped open body come
/// back within 15 mm per bone (tests/test_fit_body.py).
pub fn shape_prior_of(model: &hoikit_core::BodyModel) -> f64 {
    match model.kind {
        hoikit_core::model::ModelKind::Open => 0.005,
        _ => 0.002,
    }
}

/// The net turn of a set of points' displacements e_i about their centroid: the least-squares ω
/// of e_i ≈ ω × r_i + t (r_i from the centroid), ω = M⁻¹ Σ r_i × e_i with M = Σ |r_i|² I − r_i r_iᵀ.
/// It is linear in the displacements: `of(i, e)` is point i's share.
struct Turn {
    arms: Vec<DVec3>,
    inv: DMat3,
}

impl Turn {
    /// None for collinear points (the turn about their line is unobserved).
    fn new(points: &[DVec3]) -> Option<Turn> {
        let c = points.iter().sum::<DVec3>() / points.len() as f64;
        let arms: Vec<DVec3> = points.iter().map(|p| *p - c).collect();
        let m = arms.iter().fold(DMat3::ZERO, |a, r| a + DMat3::from_diagonal(DVec3::splat(r.length_squared())) - outer(*r, *r));
        let scale = arms.iter().map(|r| r.length_squared()).sum::<f64>();
        (m.determinant().abs() > 1e-6 * scale.powi(3)).then(|| Turn { arms, inv: m.inverse() })
    }

    fn of(&self, i: usize, e: DVec3) -> DVec3 {
        self.inv * self.arms[i].cross(e)
    }
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// The shape prior anneals less than the placement prior: held near zero too long, the shape
/// settles in a valley of nearly equivalent shapes with slid markers.
const SHAPE_ANNEAL_CAP: f64 = 3.0;

/// Largest joint rotation (rad) and beta change in one step.
const MAX_ROTATION: f64 = 0.2;
const MAX_SHAPE_STEP: f64 = 0.3;

/// The most a marker slides in one step (m): a trust region for the face-plane linearisation.
const MAX_SLIDE_M: f64 = 0.015;

/// Annealing stages: (markers slide, shape/placement prior multiplier, robust scale in m, pose
/// prior multiplier). The first stage holds the markers at their guesses: sliding while the
/// shape is still far off settles markers in the wrong places. The pose prior starts stiff
/// (robustness) and ends weak: real poses are far from the rest pose, and a stiff prior would
/// bend shape and placements to move them towards it.
const ANNEAL: &[(bool, f64, f64, f64)] =
    &[(false, 1.0, 0.1, 8.0), (true, 10.0, 0.06, 8.0), (true, 3.0, 0.04, 3.0), (true, 1.0, 0.0, 1.0)];

/// Levenberg–Marquardt on all unknowns at the current prior scale; returns the iterations.
fn lm(ctx: &Ctx, u: &mut Unknowns, max_iters: usize, progress: &Progress) -> Result<usize, FitError> {
    let (mut cost, _) = ctx.cost(u);
    let (mut mu, mut stalls) = (1e-3, 0);
    for it in 1..=max_iters {
        if progress.cancelled() {
            return Err(FitError::Cancelled);
        }
        progress.advance(1);
        let rig = ctx.rig(u);
        let lins: Vec<FrameLin> =
            (0..ctx.frames.len()).into_par_iter().map(|fi| ctx.frame_lin(&rig, fi, &u.states[fi], true)).collect();
        let Some((dg, dl)) = ctx.step(u, &lins, rig.num_local(), mu) else {
            mu *= 10.0;
            continue;
        };
        let trial = ctx.apply(&rig, u, &dg, &dl);
        let (tc, _) = ctx.cost(&trial);
        if tc < cost {
            let gain = cost - tc;
            (*u, cost) = (trial, tc);
            mu = (mu * 0.3).max(1e-9);
            stalls = if gain < 1e-7 * cost { stalls + 1 } else { 0 };
            if stalls >= 2 {
                return Ok(it);
            }
        } else {
            mu *= 8.0;
            if mu > 1e6 {
                return Ok(it);
            }
        }
    }
    Ok(max_iters)
}

fn damp(a: &mut DMatrix<f64>, mu: f64) {
    for i in 0..a.nrows() {
        a[(i, i)] += mu * a[(i, i)] + 1e-12;
    }
}

fn rms(dists: &[Vec<f64>]) -> f64 {
    let d: Vec<f64> = dists.iter().flatten().copied().filter(|x| x.is_finite()).collect();
    (d.iter().map(|x| x * x).sum::<f64>() / d.len().max(1) as f64).sqrt()
}

/// `count` frames with most markers visible, spread out in pose: farthest-point sampling on
/// the RMS distance between rigidly aligned marker sets.
pub fn select_frames(obs: Observations, count: usize) -> Vec<usize> {
    let vis: Vec<usize> = (0..obs.frames).map(|f| (0..obs.targets).filter(|&m| obs.visible(f, m)).count()).collect();
    let best = vis.iter().copied().max().unwrap_or(0);
    if best < 3 {
        return vec![];
    }
    let mut cand: Vec<usize> = (0..obs.frames).filter(|&f| 10 * vis[f] >= 9 * best).collect();
    let stride = cand.len().div_ceil(1500).max(1);
    cand = cand.into_iter().step_by(stride).collect();
    let point = |f: usize, m: usize| {
        let o = &obs.frame(f)[m * 3..m * 3 + 3];
        DVec3::new(o[0] as f64, o[1] as f64, o[2] as f64)
    };
    let dist = |a: usize, b: usize| -> f64 {
        let common: Vec<usize> = (0..obs.targets).filter(|&m| obs.visible(a, m) && obs.visible(b, m)).collect();
        let (src, dst): (Vec<DVec3>, Vec<DVec3>) = common.iter().map(|&m| (point(a, m), point(b, m))).unzip();
        match kabsch(&src, &dst, &vec![1.0; src.len()]) {
            Some((r, t)) => (src.iter().zip(&dst).map(|(s, d)| (r * *s + t - *d).length_squared()).sum::<f64>()
                / src.len() as f64)
                .sqrt(),
            None => 0.0,
        }
    };
    let mut chosen = vec![cand[0]];
    let mut near: Vec<f64> = cand.par_iter().map(|&f| dist(f, cand[0])).collect();
    while chosen.len() < count.min(cand.len()) {
        let (k, &d) = near.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap();
        if d <= 0.0 {
            break;
        }
        chosen.push(cand[k]);
        let new: Vec<f64> = cand.par_iter().map(|&f| dist(f, cand[k])).collect();
        near.iter_mut().zip(new).for_each(|(a, b)| *a = a.min(b));
    }
    chosen.sort_unstable();
    chosen
}

/// What Stage I fits to: markers (initial placement guesses; a vertex placement is moved onto
/// one of its faces) or joints (model joint per target).
pub enum Targets<'a> {
    Markers(&'a [Placement]),
    Joints(&'a [usize]),
}

/// Markers on the fingers (below a wrist) and the jaw or eyes: fitted after the shape, so their
/// many extra unknowns cannot pull the body shape astray.
fn detail_markers(body: &Body, placements: &[Placement]) -> Vec<bool> {
    let m = body.model;
    let names = &m.joint_names;
    let mut detail_joint: Vec<bool> = names.iter().map(|n| n == "jaw" || n.contains("eye")).collect();
    for k in 0..names.len() {
        let p = body.parents[k];
        if p != NONE && (names[p].ends_with("wrist") || detail_joint[p]) {
            detail_joint[k] = true;
        }
    }
    placements
        .iter()
        .map(|pl| {
            let mut w = vec![0.0; names.len()];
            for (v, b) in pl.vertices.iter().zip(pl.bary) {
                m.weights.of(*v as usize).for_each(|(j, x)| w[j] += x as f64 * b);
            }
            let dom = (0..w.len()).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap_or(0);
            detail_joint[dom]
        })
        .collect()
}

/// Body markers needed before the shape is fitted from them alone.
const MIN_BODY_MARKERS: usize = 8;

/// Stage I.
#[allow(clippy::too_many_arguments)]
pub fn fit_subject(
    body: &Body,
    obs: Observations,
    targets: Targets,
    betas: &[f64],
    spec: &RigSpec,
    limits: &Limits,
    opts: &SubjectOptions,
    progress: &Progress,
) -> Result<Subject, FitError> {
    let frames = select_frames(obs, opts.frames);
    if frames.is_empty() {
        return crate::invalid("no frame has 3 or more visible markers: the subject cannot be fitted");
    }
    let mut betas = betas.to_vec();
    betas.resize(spec.num_shape.max(betas.len()), 0.0);
    let (placements, joints): (Vec<Placement>, _) = match targets {
        Targets::Markers(p) => (p.iter().map(|p| p.on_face(&body.surface)).collect(), None),
        Targets::Joints(ids) => (vec![], Some(ids)),
    };
    let opts = &SubjectOptions { fit_placement: opts.fit_placement && joints.is_none(), ..opts.clone() };
    let detail = if joints.is_none() { detail_markers(body, &placements) } else { vec![] };
    let core: Vec<usize> = (0..detail.len()).filter(|&m| !detail[m]).collect();
    let two_phase = opts.fit_shape && detail.iter().any(|&d| d) && core.len() >= MIN_BODY_MARKERS;
    progress.add_total(opts.iterations * if two_phase { 2 } else { 1 } + frames.len());
    let pick = |cols: &[usize]| -> Vec<f32> {
        frames
            .iter()
            .flat_map(|&f| cols.iter().flat_map(move |&m| obs.frame(f)[m * 3..m * 3 + 3].iter().copied()))
            .collect()
    };
    let all: Vec<usize> = (0..obs.targets).collect();
    let data = pick(&all);
    let sub = Observations { data: &data, frames: frames.len(), targets: obs.targets };
    let phase = Phase { body, spec, limits, opts, joints, progress };
    let mut result = if two_phase {
        let core_data = pick(&core);
        let core_obs = Observations { data: &core_data, frames: frames.len(), targets: core.len() };
        let core_pl: Vec<Placement> = core.iter().map(|&m| placements[m].clone()).collect();
        let a = phase.run(core_obs, core_pl, betas, None)?;
        let mut placements = placements;
        core.iter().zip(a.placements).for_each(|(&m, p)| placements[m] = p);
        let fixed = SubjectOptions { fit_shape: false, ..opts.clone() };
        let mut b = Phase { opts: &fixed, ..phase }.run(sub, placements, a.betas, Some(a.poses))?;
        b.report.iterations += a.report.iterations;
        b.report.rms_start_m = a.report.rms_start_m;
        b
    } else {
        phase.run(sub, placements, betas, None)?
    };
    result.report.frames = frames;
    Ok(result)
}

struct Phase<'a> {
    body: &'a Body<'a>,
    spec: &'a RigSpec,
    limits: &'a Limits,
    opts: &'a SubjectOptions,
    joints: Option<&'a [usize]>,
    progress: &'a Progress,
}

impl Phase<'_> {
    /// One annealed solve over the frames of `obs` (all of them are Stage-I frames); frames start
    /// cold unless `poses` are given.
    fn run(
        &self,
        obs: Observations,
        placements: Vec<Placement>,
        betas: Vec<f64>,
        poses: Option<Vec<State>>,
    ) -> Result<Subject, FitError> {
        let (body, opts, progress) = (self.body, self.opts, self.progress);
        let weights = Weights { prior: opts.pose_prior, ..opts.weights };
        let mut ctx = Ctx {
            body,
            obs,
            frames: (0..obs.frames).collect(),
            spec: self.spec.clone(),
            limits: self.limits,
            opts,
            init: vec![],
            turns: vec![],
            joints: self.joints,
            prior_scale: 1.0,
            weights,
            shape: opts.fit_shape,
            shape_prior: opts.shape_prior.unwrap_or_else(|| shape_prior_of(body.model)),
            slide: opts.fit_placement,
        };
        ctx.init = placements.iter().map(|p| body.rest_position(&[], p)).collect();
        ctx.turns = segment_groups(&placements)
            .into_iter()
            .filter(|group| group.len() >= 3)
            .filter_map(|group| Some((group.clone(), Turn::new(&group.iter().map(|&m| ctx.init[m]).collect::<Vec<_>>())?)))
            .collect();
        let mut u = Unknowns { betas, placements, states: poses.unwrap_or_default() };
        if u.states.is_empty() {
            // Each frame starts cold; the frames solved so far join the seeds.
            let rig = ctx.rig(&u);
            let core = core_targets(&rig);
            let mut work = Work::default();
            let mut seeds = vec![State::rest(rig.num_joints(), rig.num_expr)];
            for f in 0..obs.frames {
                if progress.cancelled() {
                    return Err(FitError::Cancelled);
                }
                let p = Problem {
                    rig: &rig,
                    limits: self.limits,
                    obs: obs.frame(f),
                    target_weight: None,
                    anchor: None,
                    w: opts.weights,
                };
                let (s, _) = cold_start(&p, &seeds, &core, &mut work, opts.cold_iters);
                seeds.push(s.clone());
                u.states.push(s);
                progress.advance(1);
            }
        }
        let (_, dists) = ctx.cost(&u);
        let mut report = SubjectReport { rms_start_m: rms(&dists), ..Default::default() };
        if opts.fit_shape || opts.fit_placement {
            // Anneal the shape and placement priors and the robust scale: first fit poses and
            // shape with markers near their guesses, then let them slide (as MoSh does).
            let per_stage = (opts.iterations / ANNEAL.len()).max(4);
            let final_sigma = ctx.weights.sigma;
            for &(slide, scale, sigma, pose) in ANNEAL {
                ctx.weights.prior = opts.pose_prior * pose;
                ctx.slide = slide && opts.fit_placement;
                if !ctx.slide && !ctx.shape {
                    continue;
                }
                ctx.prior_scale = scale;
                ctx.weights.sigma = sigma.max(final_sigma);
                report.iterations += lm(&ctx, &mut u, per_stage, progress)?;
            }
        }
        progress.advance(opts.iterations.saturating_sub(report.iterations));
        let (_, dists) = ctx.cost(&u);
        report.rms_m = rms(&dists);
        Ok(Subject { betas: u.betas, placements: u.placements, poses: u.states, report })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::exp_so3;

    fn head_band() -> Vec<DVec3> {
        [(0.07, 0.76, 0.08), (-0.07, 0.76, 0.08), (0.05, 0.70, -0.03), (-0.05, 0.70, -0.03)]
            .map(|(x, y, z)| DVec3::new(x, y, z))
            .to_vec()
    }

    /// A small rigid turn of the whole set is measured as that turn; a shift is no turn.
    #[test]
    fn turn_measures_rigid_rotations_and_ignores_shifts() {
        let pts = head_band();
        let turn = Turn::new(&pts).unwrap();
        let c = pts.iter().sum::<DVec3>() / 4.0;
        let w0 = DVec3::new(0.01, -0.02, 0.005);
        let r = exp_so3(w0);
        let omega: DVec3 = pts.iter().enumerate().map(|(i, p)| turn.of(i, r * (*p - c) + c - *p)).sum();
        assert!((omega - w0).length() < 0.02 * w0.length(), "{omega} vs {w0} (to first order)");
        let shift: DVec3 = (0..4).map(|i| turn.of(i, DVec3::new(0.03, -0.01, 0.02))).sum();
        assert!(shift.length() < 1e-12);
        // one marker slid alone turns the set partly: the rest of the layout holds the rotation
        let one = turn.of(2, DVec3::new(0.0, 0.02, 0.0));
        assert!(one.length() > 0.01 && one.length() < 0.2, "{one}");
    }

    #[test]
    fn collinear_points_have_no_turn() {
        let line: Vec<DVec3> = (0..4).map(|i| DVec3::new(0.0, 0.1 * i as f64, 0.0)).collect();
        assert!(Turn::new(&line).is_none());
    }
}
