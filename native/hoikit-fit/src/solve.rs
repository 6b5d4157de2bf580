//! One frame's Levenberg–Marquardt solve: robust (Geman–McClure) target residuals, pose prior,
//! soft joint limits, temporal smoothness, through the analytic Jacobians of `rig`.
use glam::{DMat3, DVec3};
use nalgebra::{DMatrix, DVector};

use crate::geom::{exp_so3, log_so3, right_jacobian_inv};
use crate::limits::Limits;
use crate::rig::{eval_target, Chain, Kin, Rig, State, TargetLin, NONE};

/// Term weights. Residual-equivalents: a weight of `w` m/rad makes one radian cost as much as
/// a target `w` metres off.
#[derive(Clone, Copy, Debug)]
pub struct Weights {
    /// Geman–McClure scale (m): targets much farther off than this stop pulling.
    pub sigma: f64,
    pub prior: f64,
    pub limit: f64,
    pub temporal: f64,
    /// Translation smoothness (m per m).
    pub temporal_transl: f64,
    pub expr_prior: f64,
    pub expr_temporal: f64,
    /// Chain prior (m/rad) on the difference of neighbouring spine rotations (and neck/head):
    /// a back bends and twists along its length, not at one joint.
    pub chain: f64,
    /// The largest step of one iteration (rad, m): a longer one is scaled down to it. A few
    /// targets on many joints (a grasp's pads) leave directions almost undamped, where an
    /// unbounded step overshoots by radians and every step of a short solve is rejected.
    pub max_step: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Weights {
            sigma: 0.03,
            prior: 0.004,
            limit: 0.3,
            temporal: 0.004,
            temporal_transl: 0.02,
            expr_prior: 0.001,
            expr_temporal: 0.001,
            chain: 0.1,
            max_step: f64::INFINITY,
        }
    }
}

pub struct Problem<'a> {
    pub rig: &'a Rig,
    pub limits: &'a Limits,
    /// Targets × 3 observations, NaN where missing.
    pub obs: &'a [f32],
    /// Per-target confidence multiplier (1 when None).
    pub target_weight: Option<&'a [f64]>,
    /// Temporal anchor: the predicted state of this frame.
    pub anchor: Option<&'a State>,
    pub w: Weights,
}

impl Problem<'_> {
    pub fn observed(&self, m: usize) -> Option<DVec3> {
        let o = &self.obs[m * 3..m * 3 + 3];
        o.iter().all(|x| x.is_finite()).then(|| DVec3::new(o[0] as f64, o[1] as f64, o[2] as f64))
    }
    pub fn visible(&self) -> usize {
        (0..self.rig.targets.len()).filter(|&m| self.observed(m).is_some()).count()
    }
}

/// A linearisation: cost, normal equations (n × n row-major) and per-target distances.
#[derive(Default, Clone)]
pub struct Normal {
    pub cost: f64,
    pub h: Vec<f64>,
    pub g: Vec<f64>,
    /// Distance per target (NaN where missing).
    pub dist: Vec<f64>,
}

#[derive(Default)]
pub struct Work {
    pub kin: Kin,
    chain: Chain,
    lin: Option<TargetLin>,
    jac: Vec<f64>,
    res: Vec<f64>,
    pub cur: Normal,
    trial: Normal,
    /// When set, the damping a solve starts from, and where it leaves its last one: a loop of
    /// short solves on one problem (a grasp's rounds) keeps what it learned of the scale.
    pub mu: Option<f64>,
}

#[derive(Clone, Copy, Debug, Default)]
pub struct SolveStats {
    pub iterations: usize,
    pub converged: bool,
    pub cost: f64,
}

/// Geman–McClure: ρ(s) = σ²s/(σ² + s) for s = ‖e‖², and its IRLS weight ρ'(s).
pub fn geman_mcclure(s: f64, sigma: f64) -> (f64, f64) {
    let s2 = sigma * sigma;
    let d = s2 + s;
    (s2 * s / d, (s2 / d) * (s2 / d))
}

/// H (n × n, row-major) = JᵀJ for J rows × n row-major.
pub fn gram(j: &[f64], rows: usize, n: usize, h: &mut [f64]) {
    at_b(j, j, rows, n, n, h)
}

/// C (n × m, row-major) = AᵀB for A rows × n and B rows × m, both row-major.
pub fn at_b(a: &[f64], b: &[f64], rows: usize, n: usize, m: usize, c: &mut [f64]) {
    if rows == 0 || n == 0 || m == 0 {
        c.iter_mut().for_each(|x| *x = 0.0);
        return;
    }
    // SAFETY: a holds rows·n values, b rows·m, c n·m; the strides describe those layouts.
    unsafe {
        matrixmultiply::dgemm(
            n,
            rows,
            m,
            1.0,
            a.as_ptr(),
            1,
            n as isize,
            b.as_ptr(),
            m as isize,
            1,
            0.0,
            c.as_mut_ptr(),
            m as isize,
            1,
        );
    }
}

/// Adds the rows `a` (k × 3, acting on columns col..col+3) with residuals `r` to H and g.
fn add_small(nm: &mut Normal, n: usize, col: usize, a: &[[f64; 3]], r: &[f64]) {
    for (row, &ri) in a.iter().zip(r) {
        nm.cost += ri * ri;
        for i in 0..3 {
            nm.g[col + i] += row[i] * ri;
            for k in 0..3 {
                nm.h[(col + i) * n + col + k] += row[i] * row[k];
            }
        }
    }
}

/// Adds residuals r = A·δa + B·δb (A acting on columns ca..ca+3, B on cb..cb+3) to H and g.
fn add_pair(nm: &mut Normal, n: usize, (ca, a): (usize, &DMat3), (cb, b): (usize, &DMat3), r: DVec3) {
    nm.cost += r.length_squared();
    // Jᵀr and JᵀJ by blocks: Aᵀr, Bᵀr; AᵀA, AᵀB, BᵀA, BᵀB.
    let blocks = [(ca, *a), (cb, *b)];
    for &(c1, m1) in &blocks {
        let g = m1.transpose() * r;
        for (i, gi) in g.to_array().into_iter().enumerate() {
            nm.g[c1 + i] += gi;
        }
        for &(c2, m2) in &blocks {
            let h = m1.transpose() * m2;
            for (i, k) in (0..3).flat_map(|i| (0..3).map(move |k| (i, k))) {
                nm.h[(c1 + i) * n + c2 + k] += h.col(k)[i];
            }
        }
    }
}

fn rows_of(m: &DMat3) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|r| m.row(r).to_array())
}

/// Cost at `s` and (with `jac`) its normal equations, into `work.trial`.
pub fn linearize(p: &Problem, s: &State, work: &mut Work, jac: bool) -> f64 {
    let rig = p.rig;
    let n = rig.num_local();
    work.kin.compute(rig, s, jac, false);
    let lin = work.lin.get_or_insert_with(|| TargetLin::new(n, 0));
    if lin.local.len() != 3 * n {
        *lin = TargetLin::new(n, 0);
    }
    let nm = &mut work.trial;
    nm.cost = 0.0;
    nm.dist.clear();
    nm.dist.resize(rig.targets.len(), f64::NAN);
    work.jac.clear();
    work.res.clear();
    for (m, t) in rig.targets.iter().enumerate() {
        let Some(x) = p.observed(m) else { continue };
        eval_target(rig, &work.kin, s, t, lin, &mut work.chain, jac, false);
        let e = lin.p - x;
        let tw = p.target_weight.map_or(1.0, |w| w[m]);
        let (rho, wt) = geman_mcclure(e.length_squared(), p.w.sigma);
        nm.cost += tw * rho;
        nm.dist[m] = e.length();
        if jac {
            let sw = (tw * wt).sqrt();
            work.jac.extend(lin.local.iter().map(|v| v * sw));
            work.res.extend(e.to_array().iter().map(|v| v * sw));
        }
    }
    if jac {
        let rows = work.res.len();
        nm.h.resize(n * n, 0.0);
        gram(&work.jac, rows, n, &mut nm.h);
        nm.g.clear();
        nm.g.resize(n, 0.0);
        for (row, &r) in work.jac.chunks_exact(n).zip(&work.res) {
            nm.g.iter_mut().zip(row).for_each(|(g, &j)| *g += j * r);
        }
    }
    add_regularisers(p, s, nm, jac);
    nm.cost
}

/// Pose prior, joint limits, temporal terms and the expression prior.
pub fn add_regularisers(p: &Problem, s: &State, nm: &mut Normal, jac: bool) {
    let (rig, w) = (p.rig, &p.w);
    let n = rig.num_local();
    let add = |nm: &mut Normal, col: usize, a: &[[f64; 3]], r: &[f64]| {
        if jac {
            add_small(nm, n, col, a, r);
        } else {
            nm.cost += r.iter().map(|x| x * x).sum::<f64>();
        }
    };
    for &j in &rig.active_joints {
        let col = rig.joint_col(j);
        let theta = log_so3(&s.rot[j]);
        if rig.parents[j] == NONE {
            if let Some(a) = p.anchor {
                let phi = log_so3(&(a.rot[j].transpose() * s.rot[j]));
                add(nm, col, &rows_of(&(right_jacobian_inv(phi) * w.temporal)), &(phi * w.temporal).to_array());
            }
            continue;
        }
        let jinv = right_jacobian_inv(theta);
        let ft = p.limits.frame[j].transpose();
        let local = ft * theta;
        let stiff = p.limits.prior[j] * w.prior;
        let a = DMat3::from_diagonal(stiff) * ft * jinv;
        add(nm, col, &rows_of(&a), &(stiff * local).to_array());
        let limited = p.limits.nearest_representation(j, theta);
        let fj = if limited == theta { rows_of(&(ft * jinv)) } else { rows_of(&(ft * right_jacobian_inv(limited))) };
        for (c, excess) in p.limits.violations(j, limited) {
            let row = fj[c].map(|x| x * w.limit);
            add(nm, col, &[row], &[excess * w.limit]);
        }
        if let Some(a) = p.anchor {
            let d = theta - log_so3(&a.rot[j]);
            add(nm, col, &rows_of(&(jinv * w.temporal)), &(d * w.temporal).to_array());
        }
    }
    if w.chain > 0.0 {
        for &(a, b) in &p.limits.chains {
            if !(rig.is_active(a) && rig.is_active(b)) {
                continue;
            }
            let (ta, tb) = (log_so3(&s.rot[a]), log_so3(&s.rot[b]));
            let r = (ta - tb) * w.chain;
            if jac {
                let (ja, jb) = (right_jacobian_inv(ta) * w.chain, right_jacobian_inv(tb) * -w.chain);
                add_pair(nm, n, (rig.joint_col(a), &ja), (rig.joint_col(b), &jb), r);
            } else {
                nm.cost += r.length_squared();
            }
        }
    }
    let tc = rig.transl_col();
    if let Some(a) = p.anchor {
        let r = (s.transl - a.transl) * w.temporal_transl;
        add(nm, tc, &rows_of(&(DMat3::IDENTITY * w.temporal_transl)), &r.to_array());
    }
    for e in 0..rig.num_expr {
        let col = rig.expr_col() + e;
        let mut terms = vec![(w.expr_prior, s.expr[e])];
        if let Some(a) = p.anchor {
            terms.push((w.expr_temporal, s.expr[e] - a.expr[e]));
        }
        for (k, r) in terms {
            nm.cost += (k * r) * (k * r);
            if jac {
                nm.h[col * n + col] += k * k;
                nm.g[col] += k * k * r;
            }
        }
    }
}

/// x ← x ⊕ δ (right increments on rotations).
pub fn apply_step(rig: &Rig, s: &State, delta: &[f64]) -> State {
    let mut out = s.clone();
    for (i, &j) in rig.active_joints.iter().enumerate() {
        let d = DVec3::new(delta[3 * i], delta[3 * i + 1], delta[3 * i + 2]);
        out.rot[j] = orthonormalise(s.rot[j] * exp_so3(d));
    }
    let tc = rig.transl_col();
    out.transl += DVec3::new(delta[tc], delta[tc + 1], delta[tc + 2]);
    for e in 0..rig.num_expr {
        out.expr[e] += delta[rig.expr_col() + e];
    }
    out
}

/// Keeps long chains of products on SO(3).
fn orthonormalise(r: DMat3) -> DMat3 {
    exp_so3(log_so3(&r))
}

/// Solves (H + μ·diag(H)) δ = −g; None when not positive definite.
pub fn damped_step(h: &[f64], g: &[f64], n: usize, mu: f64) -> Option<Vec<f64>> {
    let mut a = DMatrix::from_row_slice(n, n, h);
    for i in 0..n {
        a[(i, i)] += mu * a[(i, i)] + 1e-12;
    }
    let chol = a.cholesky()?;
    let x = chol.solve(&DVector::from_iterator(n, g.iter().map(|v| -v)));
    x.iter().all(|v| v.is_finite()).then(|| x.as_slice().to_vec())
}

/// A step smaller than this (rad, m) ends the solve: 0.1 mm at a metre's lever, far below the
/// markers' noise.
const STEP_TOL: f64 = 1e-4;

/// Levenberg–Marquardt from `s` (updated in place). `work.cur` holds the final linearisation
/// (its distances at least: a last small step is only evaluated, not linearised).
pub fn solve(p: &Problem, s: &mut State, work: &mut Work, max_iters: usize) -> SolveStats {
    let n = p.rig.num_local();
    linearize(p, s, work, true);
    std::mem::swap(&mut work.cur, &mut work.trial);
    let mut stats = SolveStats { cost: work.cur.cost, ..Default::default() };
    let mut mu = work.mu.unwrap_or(1e-4);
    while stats.iterations < max_iters {
        stats.iterations += 1;
        let Some(mut delta) = damped_step(&work.cur.h, &work.cur.g, n, mu) else {
            mu *= 10.0;
            continue;
        };
        let longest = delta.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if longest > p.w.max_step {
            delta.iter_mut().for_each(|v| *v *= p.w.max_step / longest);
        }
        let last = delta.iter().fold(0.0f64, |m, v| m.max(v.abs())) < STEP_TOL;
        let trial = apply_step(p.rig, s, &delta);
        let cost = linearize(p, &trial, work, !last);
        if cost <= work.cur.cost {
            let gain = work.cur.cost - cost;
            *s = trial;
            std::mem::swap(&mut work.cur, &mut work.trial);
            stats.cost = cost;
            mu = (mu * 0.3).max(1e-9);
            if last || gain <= 1e-12 + 1e-6 * cost {
                stats.converged = true;
                break;
            }
        } else if last {
            stats.converged = true; // the minimum is within the step tolerance
            break;
        } else {
            mu *= 8.0;
            if mu > 1e6 {
                stats.converged = true; // no descent left at any step length: a minimum
                break;
            }
        }
    }
    if work.mu.is_some() {
        work.mu = Some(mu);
    }
    stats
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::exp_so3;
    use crate::setup::Body;
    use crate::testmodel::{tube, Rng};

    /// The tube with SMPL-X names on its chain (j1–j3: spine1–3), so the chain prior has pairs.
    fn spine_tube() -> hoikit_core::BodyModel {
        let mut m = tube(4);
        for (j, n) in [(0, "pelvis"), (1, "spine1"), (2, "spine2"), (3, "spine3")] {
            m.joint_names[j] = n.to_string();
        }
        m
    }

    /// The regularisers' gradient (chain prior included) against central differences of their cost.
    #[test]
    fn chain_prior_gradient_matches_finite_differences() {
        let model = spine_tube();
        let body = Body::new(&model);
        let rig = body.rig(&[], 0, 0, false);
        let limits = Limits::new(&model.joint_names, &body.parents, &body.joints(&[]));
        assert_eq!(limits.chains, vec![(1, 2), (2, 3)]);
        let mut rng = Rng::new(3);
        let mut s = State::rest(rig.num_joints(), 0);
        s.rot.iter_mut().for_each(|r| *r = exp_so3(DVec3::new(rng.next(), rng.next(), rng.next()) * 0.5));
        let w = Weights { chain: 0.7, ..Weights::default() };
        let p = Problem { rig: &rig, limits: &limits, obs: &[], target_weight: None, anchor: None, w };
        let n = rig.num_local();
        let normal = |s: &State, jac: bool| {
            let mut nm = Normal { h: vec![0.0; n * n], g: vec![0.0; n], ..Default::default() };
            add_regularisers(&p, s, &mut nm, jac);
            nm
        };
        let lin = normal(&s, true);
        let without = Problem { w: Weights { chain: 0.0, ..w }, ..p };
        let mut plain = Normal { h: vec![0.0; n * n], g: vec![0.0; n], ..Default::default() };
        add_regularisers(&without, &s, &mut plain, false);
        assert!(lin.cost > plain.cost + 1e-3, "the chain term costs something");
        let h = 1e-6;
        for c in 0..3 * rig.active_joints.len() {
            let mut d = vec![0.0; n];
            d[c] = h;
            let plus = normal(&apply_step(&rig, &s, &d), false).cost;
            d[c] = -h;
            let minus = normal(&apply_step(&rig, &s, &d), false).cost;
            let fd = (plus - minus) / (2.0 * h);
            assert!((fd - 2.0 * lin.g[c]).abs() < 1e-5 * (1.0 + fd.abs()), "column {c}: fd {fd} vs {}", 2.0 * lin.g[c]);
        }
    }
}
