//! Stage I (per subject): betas, each marker's placement on the surface and the poses of a few
//! well-spread frames, solved jointly. Levenberg–Marquardt on the normal equations; the frames'
//! pose blocks are eliminated (Schur complement), leaving a small dense system in the shared
//! unknowns. A marker slides within its face by two barycentric coordinates (exact derivatives:
//! the differences of the posed corners) and is re-projected onto the neighbouring faces when it
//! leaves its face. Weak priors keep betas near zero and markers near their initial guess.
use glam::DVec3;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::geom::kabsch;
use crate::limits::Limits;
use crate::markers::Placement;
use crate::rig::{eval_target, Chain, Kin, Rig, State, TargetLin};
use crate::setup::{marker_rig, Body, RigSpec};
use crate::solve::{add_regularisers, apply_step, at_b, geman_mcclure, gram, Normal, Problem, Weights, Work};
use crate::track::{cold_start, core_targets, Observations};
use crate::{FitError, Progress};

#[derive(Clone, Debug)]
pub struct SubjectOptions {
    pub frames: usize,
    pub iterations: usize,
    pub fit_shape: bool,
    pub fit_placement: bool,
    /// Residual-equivalent (m) of one unit of beta.
    pub shape_prior: f64,
    /// Residual-equivalent per metre a marker slides from its initial guess.
    pub placement_prior: f64,
    pub weights: Weights,
    pub cold_iters: usize,
}

impl Default for SubjectOptions {
    fn default() -> Self {
        SubjectOptions {
            frames: 12,
            iterations: 60,
            fit_shape: true,
            fit_placement: true,
            shape_prior: 0.002,
            placement_prior: 0.01,
            weights: Weights::default(),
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
    /// Template-space rest position of each corner of each marker's face, for the prior.
    init: Vec<DVec3>,
}

impl Ctx<'_> {
    fn num_global(&self) -> usize {
        self.spec.num_shape + if self.opts.fit_placement { 2 * self.obs.targets } else { 0 }
    }

    fn rig(&self, u: &Unknowns) -> Rig {
        marker_rig(self.body, &self.spec, &u.betas, &u.placements, true)
    }

    fn template_corners(&self, pl: &Placement) -> [DVec3; 3] {
        let v0 = &self.body.model.v_template;
        pl.vertices.map(|v| crate::surface::vertex(v0, v) + self.body.surface.vertex_normal(v0, v) * pl.offset_m)
    }

    fn frame_lin(&self, rig: &Rig, fi: usize, s: &State, jac: bool) -> FrameLin {
        let (n, ng, ns) = (rig.num_local(), self.num_global(), rig.num_shape);
        let p = Problem { rig, limits: self.limits, obs: self.obs.frame(self.frames[fi]), target_weight: None, anchor: None, w: self.opts.weights };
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
                if self.opts.fit_shape {
                    jg[row..row + ns].iter_mut().zip(&lin.shape[c * ns..(c + 1) * ns]).for_each(|(o, v)| *o = v * sw);
                }
                if self.opts.fit_placement {
                    jg[row + ns + 2 * m] = slide[0][c] * sw;
                    jg[row + ns + 2 * m + 1] = slide[1][c] * sw;
                }
                r.push(e[c] * sw);
            }
        }
        let rows = r.len();
        let mut out = FrameLin { cost: 0.0, hll: vec![], bl: vec![], hlg: vec![], hgg: vec![], bg: vec![], dist: vec![] };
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
        if self.opts.fit_shape {
            let k2 = self.opts.shape_prior * self.opts.shape_prior;
            for s in 0..ns {
                cost += k2 * u.betas[s] * u.betas[s];
                h[(s, s)] += k2;
                g[s] += k2 * u.betas[s];
            }
        }
        if self.opts.fit_placement {
            let k = self.opts.placement_prior;
            for (m, pl) in u.placements.iter().enumerate() {
                let x = self.template_corners(pl);
                let e = (x[0] * pl.bary[0] + x[1] * pl.bary[1] + x[2] * pl.bary[2] - self.init[m]) * k;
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
        (cost, h, g)
    }

    fn cost(&self, u: &Unknowns) -> (f64, Vec<Vec<f64>>) {
        let rig = self.rig(u);
        let lins: Vec<FrameLin> = (0..self.frames.len()).into_par_iter().map(|fi| self.frame_lin(&rig, fi, &u.states[fi], false)).collect();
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
        let dl = factors.iter().map(|(chol, hlg, bl)| (-chol.solve(&(bl + hlg * &dg))).as_slice().to_vec()).collect();
        let ok = dg.iter().all(|v| v.is_finite());
        ok.then(|| (dg.as_slice().to_vec(), dl))
    }

    fn apply(&self, rig: &Rig, u: &Unknowns, dg: &[f64], dl: &[Vec<f64>]) -> Unknowns {
        let ns = self.spec.num_shape;
        let mut betas = u.betas.clone();
        if self.opts.fit_shape {
            betas.iter_mut().zip(dg).for_each(|(b, d)| *b += d);
        }
        let mut placements = u.placements.clone();
        if self.opts.fit_placement {
            for (m, pl) in placements.iter_mut().enumerate() {
                pl.bary[1] += dg[ns + 2 * m];
                pl.bary[2] += dg[ns + 2 * m + 1];
                pl.bary[0] = 1.0 - pl.bary[1] - pl.bary[2];
            }
        }
        let states = u.states.iter().zip(dl).map(|(s, d)| apply_step(rig, s, d)).collect();
        Unknowns { betas, placements, states }
    }

    /// Markers that slid off their face move to the closest point of the nearby faces.
    fn reproject(&self, u: &mut Unknowns) {
        let v0 = &self.body.model.v_template;
        for pl in u.placements.iter_mut() {
            if pl.bary.iter().all(|&b| b >= 0.0) {
                continue;
            }
            let y: DVec3 = (0..3).map(|i| crate::surface::vertex(v0, pl.vertices[i]) * pl.bary[i]).sum();
            let (f, w) = self.body.surface.project(v0, y, pl.face.unwrap_or(0), 2);
            *pl = Placement { face: Some(f), vertices: self.body.model.faces[f as usize], bary: w, offset_m: pl.offset_m };
        }
    }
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
            Some((r, t)) => (src.iter().zip(&dst).map(|(s, d)| (r * *s + t - *d).length_squared()).sum::<f64>() / src.len() as f64).sqrt(),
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

/// Stage I. `placements` are the initial guesses (any vertex placement is moved onto a face).
#[allow(clippy::too_many_arguments)]
pub fn fit_subject(
    body: &Body,
    obs: Observations,
    placements: &[Placement],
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
    progress.add_total(opts.iterations + frames.len());
    let mut betas = betas.to_vec();
    betas.resize(spec.num_shape.max(betas.len()), 0.0);
    let placements: Vec<Placement> = placements.iter().map(|p| p.on_face(&body.surface)).collect();
    let mut ctx = Ctx { body, obs, frames: frames.clone(), spec: spec.clone(), limits, opts, init: vec![] };
    ctx.init = placements.iter().map(|p| body.rest_position(&body.model.v_template, p)).collect();
    let mut u = Unknowns { betas, placements, states: vec![] };
    // Each frame starts cold; the frames solved so far join the seeds.
    let rig = ctx.rig(&u);
    let core = core_targets(&rig);
    let mut work = Work::default();
    let mut seeds = vec![State::rest(rig.num_joints(), rig.num_expr)];
    for &f in &frames {
        if progress.cancelled() {
            return Err(FitError::Cancelled);
        }
        let p = Problem { rig: &rig, limits, obs: obs.frame(f), target_weight: None, anchor: None, w: opts.weights };
        let (s, _) = cold_start(&p, &seeds, &core, &mut work, opts.cold_iters);
        seeds.push(s.clone());
        u.states.push(s);
        progress.advance(1);
    }
    let (mut cost, dists) = ctx.cost(&u);
    let mut report = SubjectReport { frames, rms_start_m: rms(&dists), ..Default::default() };
    let mut mu = 1e-3;
    let mut stalls = 0;
    while report.iterations < opts.iterations && (opts.fit_shape || opts.fit_placement) {
        if progress.cancelled() {
            return Err(FitError::Cancelled);
        }
        report.iterations += 1;
        progress.advance(1);
        let rig = ctx.rig(&u);
        let lins: Vec<FrameLin> = (0..ctx.frames.len()).into_par_iter().map(|fi| ctx.frame_lin(&rig, fi, &u.states[fi], true)).collect();
        let Some((dg, dl)) = ctx.step(&u, &lins, rig.num_local(), mu) else {
            mu *= 10.0;
            continue;
        };
        let mut trial = ctx.apply(&rig, &u, &dg, &dl);
        let (tc, _) = ctx.cost(&trial);
        if tc < cost {
            ctx.reproject(&mut trial);
            let (after, _) = ctx.cost(&trial);
            let gain = cost - after;
            u = trial;
            cost = after;
            mu = (mu * 0.3).max(1e-9);
            stalls = if gain < 1e-7 * cost { stalls + 1 } else { 0 };
            if stalls >= 2 {
                break;
            }
        } else {
            mu *= 8.0;
            if mu > 1e6 {
                break;
            }
        }
    }
    progress.advance(opts.iterations.saturating_sub(report.iterations));
    report.rms_m = rms(&ctx.cost(&u).1);
    Ok(Subject { betas: u.betas, placements: u.placements, poses: u.states, report })
}
