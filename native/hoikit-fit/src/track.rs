//! Stage II: pose, translation and expression per frame, warm-started from the previous frame
//! (constant-velocity prediction, which is also the temporal smoothness anchor). Frames are cut
//! into chunks solved in parallel; each chunk starts cold a few frames early (`overlap`) so its
//! first output frame is already warm. A cold start aligns the best of the seed poses (Stage I's
//! frames and the rest pose) to the trunk markers with Kabsch, then anneals the robust scale.
use glam::DVec3;
use rayon::prelude::*;

use crate::geom::{kabsch, log_so3};
use crate::limits::Limits;
use crate::rig::{eval_target, Rig, State, TargetLin, NONE};
use crate::solve::{solve, Problem, SolveStats, Weights, Work};
use crate::{FitError, Progress};

/// Per-frame flags (a bit set; 0 = fitted from its own targets, nothing unusual).
pub mod flags {
    /// No target visible: the pose is held from the nearest fitted frame.
    pub const MISSING: u8 = 1;
    /// Fewer than half the targets (or fewer than 3) visible: priors and smoothness carry more.
    pub const FEW: u8 = 2;
    /// Some targets were farther than the outlier distance (swapped or stray markers): the
    /// robust loss left them out.
    pub const OUTLIERS: u8 = 4;
    /// The solver stopped at its iteration limit.
    pub const NOT_CONVERGED: u8 = 8;
    /// Tracking was lost (large residuals) and the frame was solved again from scratch.
    pub const RESTARTED: u8 = 16;
}

#[derive(Clone, Debug)]
pub struct TrackOptions {
    pub weights: Weights,
    /// LM iterations per warm frame and per annealing stage of a cold start.
    pub max_iters: usize,
    pub cold_iters: usize,
    pub chunk_frames: usize,
    pub overlap: usize,
    /// A target farther than this from its fitted place is an outlier (flagged).
    pub outlier_m: f64,
    /// A warm frame whose median residual exceeds this is solved again cold.
    pub restart_m: f64,
}

impl Default for TrackOptions {
    fn default() -> Self {
        TrackOptions {
            weights: Weights::default(),
            max_iters: 12,
            cold_iters: 25,
            chunk_frames: 1024,
            overlap: 12,
            outlier_m: 0.05,
            restart_m: 0.04,
        }
    }
}

/// Targets observed per frame: frame-major frames × targets × 3, NaN (or any non-finite value)
/// where missing.
#[derive(Clone, Copy)]
pub struct Observations<'a> {
    pub data: &'a [f32],
    pub frames: usize,
    pub targets: usize,
}

impl<'a> Observations<'a> {
    pub fn new(data: &'a [f32], targets: usize) -> Result<Self, FitError> {
        if targets == 0 || !data.len().is_multiple_of(targets * 3) {
            return crate::invalid(format!("{} values are not frames × {targets} targets × 3", data.len()));
        }
        Ok(Observations { data, frames: data.len() / (targets * 3), targets })
    }
    pub fn frame(&self, f: usize) -> &'a [f32] {
        &self.data[f * self.targets * 3..(f + 1) * self.targets * 3]
    }
    pub fn visible(&self, f: usize, m: usize) -> bool {
        self.frame(f)[m * 3..m * 3 + 3].iter().all(|x| x.is_finite())
    }
}

/// Stage II output, frame-major.
#[derive(Clone, Debug, Default)]
pub struct Motion {
    pub frames: usize,
    /// frames × J × 3 axis-angle.
    pub poses: Vec<f32>,
    pub transl: Vec<f32>,
    /// frames × E (the fitted expression coefficients; E may be 0).
    pub expression: Vec<f32>,
    pub num_expression: usize,
    /// frames × targets: distance of each target from its fitted place (m), NaN where missing.
    pub residuals: Vec<f32>,
    pub flags: Vec<u8>,
}

/// The trunk: joints whose subtree holds at least a third of the skeleton (pelvis and spine).
pub fn core_targets(rig: &Rig) -> Vec<bool> {
    let nj = rig.num_joints();
    let mut size = vec![1usize; nj];
    for k in (1..nj).rev() {
        if rig.parents[k] != NONE {
            size[rig.parents[k]] += size[k];
        }
    }
    let core: Vec<bool> = size.iter().map(|&s| 3 * s >= nj).collect();
    rig.targets
        .iter()
        .map(|t| {
            let mut w = vec![0.0; nj];
            for (p, c) in &t.points {
                p.infl.iter().for_each(|&(k, x)| w[k] += x * c);
            }
            let k = (0..nj).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap_or(0);
            core[k]
        })
        .collect()
}

/// Target positions at `s`.
pub fn positions(rig: &Rig, s: &State, work: &mut Work) -> Vec<DVec3> {
    work.kin.compute(rig, s, false, false);
    let mut lin = TargetLin::new(rig.num_local(), 0);
    let mut chain = Default::default();
    rig.targets
        .iter()
        .map(|t| {
            eval_target(rig, &work.kin, s, t, &mut lin, &mut chain, false, false);
            lin.p
        })
        .collect()
}

/// The seed that, rigidly aligned to the trunk targets, best explains the frame.
fn aligned_seed(p: &Problem, seeds: &[State], core: &[bool], work: &mut Work) -> State {
    let obs: Vec<Option<DVec3>> = (0..p.rig.targets.len()).map(|m| p.observed(m)).collect();
    let ncore = (0..obs.len()).filter(|&m| core[m] && obs[m].is_some()).count();
    let mut best: Option<(f64, State)> = None;
    for seed in seeds {
        let mut s = seed.clone();
        s.transl = DVec3::ZERO;
        let pos = positions(p.rig, &s, work);
        let root = work.kin.jr[0];
        let pick = |m: usize| obs[m].is_some() && (ncore < 3 || core[m]);
        let (src, dst): (Vec<DVec3>, Vec<DVec3>) =
            (0..obs.len()).filter(|&m| pick(m)).map(|m| (pos[m], obs[m].unwrap())).unzip();
        let (ra, ta) = kabsch(&src, &dst, &vec![1.0; src.len()]).unwrap_or_else(|| {
            let n = src.len().max(1) as f64;
            (glam::DMat3::IDENTITY, (dst.iter().sum::<DVec3>() - src.iter().sum::<DVec3>()) / n)
        });
        s.rot[0] = ra * s.rot[0];
        s.transl = ra * root + ta - root;
        let score: f64 =
            (0..obs.len()).filter_map(|m| obs[m].map(|x| (ra * pos[m] + ta - x).length_squared().min(0.01))).sum();
        if best.as_ref().is_none_or(|b| score < b.0) {
            best = Some((score, s));
        }
    }
    best.map(|b| b.1).unwrap_or_else(|| State::rest(p.rig.num_joints(), p.rig.num_expr))
}

/// Solves a frame with no usable previous state.
pub fn cold_start(p: &Problem, seeds: &[State], core: &[bool], work: &mut Work, iters: usize) -> (State, SolveStats) {
    let mut s = aligned_seed(p, seeds, core, work);
    let mut stats = SolveStats::default();
    for (sigma, prior) in [(1.0, 10.0), (0.2, 3.0), (0.06, 1.0), (p.w.sigma, 1.0)] {
        let w = Weights { sigma: f64::max(sigma, p.w.sigma), prior: p.w.prior * prior, ..p.w };
        let q = Problem { w, anchor: None, ..*p };
        let st = solve(&q, &mut s, work, iters);
        stats.iterations += st.iterations;
        stats.converged = st.converged;
        stats.cost = st.cost;
    }
    (s, stats)
}

/// Constant-velocity prediction from the last two states.
fn predict(prev: &State, prev2: Option<&State>) -> State {
    let Some(p2) = prev2 else { return prev.clone() };
    let mut s = prev.clone();
    for (r, (a, b)) in s.rot.iter_mut().zip(prev.rot.iter().zip(&p2.rot)) {
        *r = *a * crate::geom::exp_so3(log_so3(&(b.transpose() * *a)));
    }
    s.transl = prev.transl * 2.0 - p2.transl;
    s
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// A chunk's frames, already in output form (a State per frame would cost 4 kB a frame).
struct ChunkOut {
    poses: Vec<f32>,
    transl: Vec<f32>,
    expression: Vec<f32>,
    /// False for frames before the chunk's first fit: they take the nearest fitted frame's pose.
    fitted: Vec<bool>,
    residuals: Vec<f32>,
    flags: Vec<u8>,
}

impl ChunkOut {
    fn push(&mut self, state: Option<&State>, nj: usize, ne: usize) {
        self.fitted.push(state.is_some());
        match state {
            Some(s) => {
                self.poses.extend(s.rot.iter().flat_map(|r| log_so3(r).as_vec3().to_array()));
                self.transl.extend(s.transl.as_vec3().to_array());
                self.expression.extend(s.expr.iter().map(|&e| e as f32));
            }
            None => {
                self.poses.extend(std::iter::repeat_n(0.0, nj * 3));
                self.transl.extend([0.0; 3]);
                self.expression.extend(std::iter::repeat_n(0.0, ne));
            }
        }
    }
}

struct Tracker<'a> {
    rig: &'a Rig,
    limits: &'a Limits,
    obs: Observations<'a>,
    seeds: &'a [State],
    core: Vec<bool>,
    opts: &'a TrackOptions,
}

impl Tracker<'_> {
    fn problem<'b>(&'b self, f: usize, anchor: Option<&'b State>) -> Problem<'b> {
        Problem {
            rig: self.rig,
            limits: self.limits,
            obs: self.obs.frame(f),
            target_weight: None,
            anchor,
            w: self.opts.weights,
        }
    }

    fn chunk(&self, first: usize, end: usize, progress: &Progress) -> Result<ChunkOut, FitError> {
        let m = self.obs.targets;
        let n = end - first;
        let (nj, ne) = (self.rig.num_joints(), self.rig.num_expr);
        let mut out = ChunkOut {
            poses: Vec::with_capacity(n * nj * 3),
            transl: Vec::with_capacity(n * 3),
            expression: Vec::with_capacity(n * ne),
            fitted: Vec::with_capacity(n),
            residuals: vec![f32::NAN; n * m],
            flags: vec![0; n],
        };
        let mut work = Work::default();
        let (mut prev, mut prev2): (Option<State>, Option<State>) = (None, None);
        for f in first.saturating_sub(self.opts.overlap)..end {
            if progress.cancelled() {
                return Err(FitError::Cancelled);
            }
            let (state, flag, dist) = self.frame(f, prev.as_ref(), prev2.as_ref(), &mut work);
            if flag & flags::MISSING != 0 {
                prev2 = None; // hold still through a gap
            } else {
                prev2 = prev.take();
                prev = state.clone();
            }
            if f >= first {
                let k = f - first;
                out.flags[k] = flag;
                if let Some(d) = dist {
                    out.residuals[k * m..(k + 1) * m].iter_mut().zip(&d).for_each(|(o, &x)| *o = x as f32);
                }
                out.push(state.as_ref(), nj, ne);
                progress.advance(1);
            }
        }
        Ok(out)
    }

    /// One frame: (state, flags, per-target distances).
    fn frame(
        &self,
        f: usize,
        prev: Option<&State>,
        prev2: Option<&State>,
        work: &mut Work,
    ) -> (Option<State>, u8, Option<Vec<f64>>) {
        let p = self.problem(f, None);
        let visible = p.visible();
        if visible == 0 {
            return (prev.cloned(), flags::MISSING, None);
        }
        let mut flag = if 2 * visible < self.obs.targets || visible < 3 { flags::FEW } else { 0 };
        let (mut state, mut stats) = match prev {
            Some(prev) => {
                let pred = predict(prev, prev2);
                let mut s = pred.clone();
                let st = solve(&self.problem(f, Some(&pred)), &mut s, work, self.opts.max_iters);
                (s, st)
            }
            None => cold_start(&p, self.seeds, &self.core, work, self.opts.cold_iters),
        };
        let mut dist = work.cur.dist.clone();
        let med = median(dist.iter().copied().filter(|d| d.is_finite()).collect());
        if prev.is_some() && med > self.opts.restart_m {
            let (s2, st2) = cold_start(&p, self.seeds, &self.core, work, self.opts.cold_iters);
            let d2 = work.cur.dist.clone();
            if median(d2.iter().copied().filter(|d| d.is_finite()).collect()) < med {
                (state, stats, dist) = (s2, st2, d2);
                flag |= flags::RESTARTED;
            }
        }
        if dist.iter().any(|&d| d > self.opts.outlier_m) {
            flag |= flags::OUTLIERS;
        }
        if !stats.converged {
            flag |= flags::NOT_CONVERGED;
        }
        (Some(state), flag, Some(dist))
    }
}

/// Stage II over all frames. `seeds` initialise cold starts (Stage I's poses; the rest pose is
/// always tried as well). Advances `progress` by one per frame; the caller counts the frames into
/// its total up front.
pub fn track(
    rig: &Rig,
    limits: &Limits,
    obs: Observations,
    seeds: &[State],
    opts: &TrackOptions,
    progress: &Progress,
) -> Result<Motion, FitError> {
    if obs.targets != rig.targets.len() {
        return crate::invalid(format!("{} observed targets for {} fitted ones", obs.targets, rig.targets.len()));
    }
    let mut all_seeds = seeds.to_vec();
    all_seeds.push(State::rest(rig.num_joints(), rig.num_expr));
    let tracker = Tracker { rig, limits, obs, seeds: &all_seeds, core: core_targets(rig), opts };
    let threads = rayon::current_num_threads().max(1);
    let size = obs.frames.div_ceil(2 * threads).clamp(64, opts.chunk_frames.max(1));
    let chunks: Vec<usize> = (0..obs.frames).step_by(size).collect();
    let outs: Vec<ChunkOut> = chunks
        .par_iter()
        .map(|&first| tracker.chunk(first, (first + size).min(obs.frames), progress))
        .collect::<Result<_, _>>()?;
    Ok(assemble(rig, obs, outs))
}

fn assemble(rig: &Rig, obs: Observations, outs: Vec<ChunkOut>) -> Motion {
    let (nf, nj, ne) = (obs.frames, rig.num_joints(), rig.num_expr);
    let mut m = Motion { frames: nf, num_expression: ne, ..Default::default() };
    let mut fitted = Vec::with_capacity(nf);
    for o in outs {
        m.poses.extend(o.poses);
        m.transl.extend(o.transl);
        m.expression.extend(o.expression);
        m.residuals.extend(o.residuals);
        m.flags.extend(o.flags);
        fitted.extend(o.fitted);
    }
    // Frames no fit reached hold the previous fitted frame (the first one, at the start).
    let Some(first) = fitted.iter().position(|&f| f) else { return m };
    let mut source = first;
    for f in 0..nf {
        if fitted[f] {
            source = f;
            continue;
        }
        m.poses.copy_within(source * nj * 3..(source + 1) * nj * 3, f * nj * 3);
        m.transl.copy_within(source * 3..(source + 1) * 3, f * 3);
        m.expression.copy_within(source * ne..(source + 1) * ne, f * ne);
    }
    m
}
