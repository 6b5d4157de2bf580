//! The skinned points the solvers fit, their forward kinematics and analytic Jacobians.
//!
//! A *point* rides on the skin: its rest position is affine in the blend coefficients (a model
//! vertex pushed along its normal, or a rest joint), it gets the vertex's pose correctives and is
//! skinned with fixed weights. A *target* (a marker or a joint) is a fixed combination Σ cᵢ·pointᵢ
//! (the corners of a face with barycentric weights), plus the translation.
//!
//! Rotations are updated on the right, Rⱼ ← Rⱼ·exp([δⱼ]×), so the derivative of a skinned point
//! with respect to δⱼ is −[aⱼ]×·Rgⱼ with aⱼ = Σ_{k below j} w_k (T_k(q) − gⱼ) (Rgⱼ, gⱼ: world
//! rotation and position of joint j), plus the pose-corrective term Bᵢ·Pᵢ,ⱼ·∂vec(Rⱼ)/∂δⱼ. Only
//! the targets' vertices are evaluated.
use glam::{DMat3, DVec3};
use hoikit_core::BodyModel;

use crate::geom::skew;

pub const NONE: usize = usize::MAX;
/// Pose-corrective blocks whose entries are all below this (m per unit of R − I) move a point by
/// less than 0.1 µm: their Jacobian is skipped (the residual still includes them).
const BLOCK_EPS: f32 = 1e-8;

/// Per-frame unknowns: local joint rotations, translation, expression coefficients.
#[derive(Clone, Debug)]
pub struct State {
    pub rot: Vec<DMat3>,
    pub transl: DVec3,
    pub expr: Vec<f64>,
}

impl State {
    pub fn rest(num_joints: usize, num_expr: usize) -> Self {
        State { rot: vec![DMat3::IDENTITY; num_joints], transl: DVec3::ZERO, expr: vec![0.0; num_expr] }
    }
}

pub struct Point {
    pub rest: DVec3,
    pub infl: Vec<(usize, f64)>,
    /// ∂rest/∂β (Stage I) and ∂rest/∂ε (expression), one vector per coefficient.
    pub shape: Vec<DVec3>,
    pub expr: Vec<DVec3>,
    /// Pose-corrective rows of the vertex, one array of P per coordinate (empty if none).
    pub posedirs: [Vec<f64>; 3],
    pub blocks: Vec<usize>,
    /// For a vertex pushed off the skin: how to recompute its normal on the posed mesh.
    pub fan: Option<Box<Fan>>,
}

/// A vertex's 1-ring, to push it along the normal of the posed (skinned) mesh rather than a
/// rigidly carried rest normal, which drifts where the skin bends (as the synthetic markers and
/// MoSh's marker model do). The ring is skinned without pose correctives (their effect on the
/// normal is negligible).
pub struct Fan {
    pub offset: f64,
    /// The vertex without the offset, and the rest normal the point's `rest` was pushed along.
    pub base: DVec3,
    pub normal: DVec3,
    pub ring: Vec<(DVec3, Vec<(usize, f64)>)>,
    /// Incident faces as (ring index, ring index), counter-clockwise around the vertex.
    pub tris: Vec<[u16; 2]>,
    /// Per fitted beta: the vertex's shape direction, the rest normal's derivative, and each
    /// ring vertex's shape direction ([u][s]).
    pub base_shape: Vec<DVec3>,
    pub dnormal: Vec<DVec3>,
    pub ring_shape: Vec<Vec<DVec3>>,
}

/// Scratch for a fan's Jacobian: per (joint, ring slot) sums, slot 0 the vertex itself.
#[derive(Default)]
pub struct FanScratch {
    acc: Vec<DVec3>,
    wsum: Vec<f64>,
    rigid: Vec<DVec3>,
    touched: Vec<usize>,
}

fn skin(kin: &Kin, x: DVec3, infl: &[(usize, f64)]) -> DVec3 {
    infl.iter().map(|&(k, w)| (kin.rg[k] * (x - kin.jr[k]) + kin.g[k]) * w).sum()
}

impl Fan {
    /// The posed vertex (slot 0) and ring, skinned.
    fn posed(&self, kin: &Kin, infl: &[(usize, f64)]) -> (DVec3, Vec<DVec3>) {
        (skin(kin, self.base, infl), self.ring.iter().map(|(x, w)| skin(kin, *x, w)).collect())
    }

    fn area_normal(&self, e: &[DVec3]) -> DVec3 {
        self.tris.iter().map(|&[a, b]| e[a as usize].cross(e[b as usize])).sum()
    }

    /// Change of the posed point when the rigid normal `b·normal` is replaced by the posed one.
    fn correction(&self, kin: &Kin, infl: &[(usize, f64)], b: &DMat3) -> DVec3 {
        let (c, p) = self.posed(kin, infl);
        let e: Vec<DVec3> = p.iter().map(|x| *x - c).collect();
        let rigid = *b * self.normal;
        (self.area_normal(&e).normalize_or(rigid) - rigid) * self.offset
    }

    /// Adds the derivatives of that correction, d·(∂n_posed − ∂(b·normal)), scaled by `coeff`.
    #[allow(clippy::too_many_arguments)]
    fn jacobian(
        &self,
        rig: &Rig,
        kin: &Kin,
        infl: &[(usize, f64)],
        b: &DMat3,
        coeff: f64,
        out: &mut TargetLin,
        sc: &mut FanScratch,
        shape: bool,
    ) {
        let (c, p) = self.posed(kin, infl);
        let e: Vec<DVec3> = p.iter().map(|x| *x - c).collect();
        let nv = self.area_normal(&e);
        let len = nv.length();
        if len < 1e-300 {
            return;
        }
        let n = nv / len;
        let proj = (DMat3::IDENTITY - outer(n, n)) * (1.0 / len);
        let (nj, slots) = (rig.num_joints(), self.ring.len() + 1);
        if sc.acc.len() != nj * slots {
            sc.acc = vec![DVec3::ZERO; nj * slots];
            sc.wsum = vec![0.0; nj * slots];
        }
        sc.rigid.resize(nj, DVec3::ZERO);
        let vertices = std::iter::once((self.base, infl)).chain(self.ring.iter().map(|(x, w)| (*x, w.as_slice())));
        for (slot, (x, inf)) in vertices.enumerate() {
            for &(k, w) in inf {
                let y = kin.rg[k] * (x - kin.jr[k]) + kin.g[k];
                let mut j = k;
                while j != NONE {
                    if rig.active[j] != NONE {
                        if !sc.touched.contains(&j) {
                            sc.touched.push(j);
                        }
                        sc.acc[j * slots + slot] += y * w;
                        sc.wsum[j * slots + slot] += w;
                        if slot == 0 {
                            sc.rigid[j] += kin.rg[k] * self.normal * w;
                        }
                    }
                    j = rig.parents[j];
                }
            }
        }
        let nl = rig.num_local();
        for &j in &sc.touched {
            let row = j * slots;
            // Above every joint the fan is skinned to, the ring turns rigidly: ∂n = −[n]×.
            let upstream = sc.wsum[row..row + slots].iter().all(|&w| (w - 1.0).abs() < 1e-6);
            let turn = if upstream {
                -skew(n)
            } else {
                let a = |u: usize| sc.acc[row + u] - kin.g[j] * sc.wsum[row + u];
                let a0 = a(0);
                let mut l = DMat3::ZERO;
                for &[ta, tb] in &self.tris {
                    let (ua, ub) = (a(ta as usize + 1) - a0, a(tb as usize + 1) - a0);
                    l += skew(e[tb as usize]) * skew(ua) - skew(e[ta as usize]) * skew(ub);
                }
                proj * l
            };
            let m = (turn + skew(sc.rigid[j])) * kin.rg[j] * (self.offset * coeff);
            add_block(&mut out.local, nl, rig.joint_col(j), &m);
            sc.acc[row..row + slots].iter_mut().for_each(|x| *x = DVec3::ZERO);
            sc.wsum[row..row + slots].iter_mut().for_each(|x| *x = 0.0);
            sc.rigid[j] = DVec3::ZERO;
        }
        sc.touched.clear();
        // Blend coefficients move the ring through the joints (and, for betas, the rest shape).
        let moved = |m: &[DVec3], cidx: usize, x: DVec3, inf: &[(usize, f64)]| -> DVec3 {
            inf.iter().map(|&(k, w)| (kin.rg[k] * x + m[cidx * nj + k]) * w).sum()
        };
        let normal_change = |de: &[DVec3]| -> DVec3 {
            let dn: DVec3 = self
                .tris
                .iter()
                .map(|&[ta, tb]| de[ta as usize].cross(e[tb as usize]) + e[ta as usize].cross(de[tb as usize]))
                .sum();
            proj * dn
        };
        for x in 0..rig.num_expr {
            let dc = moved(&kin.m_expr, x, DVec3::ZERO, infl);
            let de: Vec<DVec3> = self.ring.iter().map(|(_, w)| moved(&kin.m_expr, x, DVec3::ZERO, w) - dc).collect();
            add_col(&mut out.local, nl, rig.expr_col() + x, normal_change(&de) * (self.offset * coeff));
        }
        if !shape {
            return;
        }
        for s in 0..rig.num_shape.min(self.base_shape.len()) {
            let dc = moved(&kin.m_shape, s, self.base_shape[s], infl);
            let de: Vec<DVec3> = self
                .ring
                .iter()
                .zip(&self.ring_shape)
                .map(|((_, w), d)| moved(&kin.m_shape, s, d[s], w) - dc)
                .collect();
            add_col(
                &mut out.shape,
                rig.num_shape,
                s,
                (normal_change(&de) - *b * self.dnormal[s]) * (self.offset * coeff),
            );
        }
    }
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

pub struct Target {
    pub points: Vec<(Point, f64)>,
}

/// Everything that stays fixed while frames are solved.
pub struct Rig {
    pub parents: Vec<usize>,
    /// Rest joints at the current betas (expression 0).
    pub joints: Vec<DVec3>,
    pub joint_shape: Vec<DVec3>, // [s·J + k]
    pub joint_expr: Vec<DVec3>,  // [e·J + k]
    pub num_shape: usize,
    pub num_expr: usize,
    pub num_pf: usize,
    /// Column block (index among active joints) of each joint, NONE if held fixed.
    pub active: Vec<usize>,
    pub active_joints: Vec<usize>,
    pub targets: Vec<Target>,
}

impl Rig {
    pub fn num_joints(&self) -> usize {
        self.parents.len()
    }
    pub fn transl_col(&self) -> usize {
        3 * self.active_joints.len()
    }
    pub fn expr_col(&self) -> usize {
        self.transl_col() + 3
    }
    pub fn num_local(&self) -> usize {
        self.expr_col() + self.num_expr
    }
    pub fn joint_col(&self, j: usize) -> usize {
        3 * self.active[j]
    }
    pub fn is_active(&self, j: usize) -> bool {
        self.active[j] != NONE
    }

    /// Sets which joints are solved (the rest keep their state's rotation).
    pub fn set_active(&mut self, joints: &[usize]) {
        self.active = vec![NONE; self.num_joints()];
        self.active_joints = Vec::new();
        for j in 0..self.num_joints() {
            if joints.contains(&j) {
                self.active[j] = self.active_joints.len();
                self.active_joints.push(j);
            }
        }
    }
}

/// How much of the model a point needs.
#[derive(Clone, Copy)]
pub struct PointNeeds {
    pub expr: usize,
    pub correctives: bool,
}

/// A model vertex as a point: `rest` position and its `shape` derivatives (one per fitted beta)
/// come from the caller (they include the normal offset); weights, expression and pose
/// correctives from the model.
pub fn vertex_point(model: &BodyModel, v: u32, rest: DVec3, shape: Vec<DVec3>, needs: PointNeeds) -> Point {
    let v3 = model.v_template.len();
    let vi = v as usize * 3;
    let dir = |dirs: &[f32], c: usize| {
        DVec3::new(dirs[c * v3 + vi] as f64, dirs[c * v3 + vi + 1] as f64, dirs[c * v3 + vi + 2] as f64)
    };
    let p = model.num_pose_correctives();
    let p = if needs.correctives { p } else { 0 };
    let posedirs = [0, 1, 2].map(|c| (0..p).map(|k| model.posedirs[k * v3 + vi + c] as f64).collect::<Vec<f64>>());
    let blocks = (1..model.num_joints())
        .filter(|&j| {
            posedirs
                .iter()
                .any(|d| d.get((j - 1) * 9..j * 9).is_some_and(|b| b.iter().any(|x| x.abs() > BLOCK_EPS as f64)))
        })
        .collect();
    Point {
        rest,
        infl: model.weights.of(v as usize).map(|(j, w)| (j, w as f64)).collect(),
        shape,
        expr: (0..needs.expr).map(|e| dir(&model.exprdirs, e)).collect(),
        posedirs,
        blocks,
        fan: None,
    }
}

/// A joint as a point: its rest location skinned rigidly by its parent (the root by itself).
pub fn joint_point(rig: &Rig, k: usize) -> Point {
    let j = rig.num_joints();
    let parent = if rig.parents[k] == NONE { k } else { rig.parents[k] };
    Point {
        rest: rig.joints[k],
        infl: vec![(parent, 1.0)],
        shape: (0..rig.num_shape).map(|s| rig.joint_shape[s * j + k]).collect(),
        expr: (0..rig.num_expr).map(|e| rig.joint_expr[e * j + k]).collect(),
        posedirs: Default::default(),
        blocks: Vec::new(),
        fan: None,
    }
}

/// Joint locations as linear functions of the blend coefficients: (template, per-coefficient
/// directions [c·J + k]).
pub fn joint_blend(model: &BodyModel, dirs: &[f32], count: usize) -> Vec<DVec3> {
    let v3 = model.v_template.len();
    let mut out = Vec::with_capacity(count * model.num_joints());
    for c in 0..count {
        let j = model.j_regressor.apply(&dirs[c * v3..(c + 1) * v3]);
        out.extend(j.chunks_exact(3).map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)));
    }
    out
}

/// Per-frame kinematics: world rotations/positions, pose features and what the Jacobians need.
#[derive(Default)]
pub struct Kin {
    pub rg: Vec<DMat3>,
    pub g: Vec<DVec3>,
    pub jr: Vec<DVec3>,
    pub pf: Vec<f64>,
    /// ∂vec(Rⱼ)/∂δⱼ,ₐ (row-major 9) per joint and axis.
    pub dpf: Vec<[[f64; 9]; 3]>,
    /// ∂gₖ/∂c − Rgₖ·∂Jₖ/∂c for expression and shape coefficients, [c·J + k].
    pub m_expr: Vec<DVec3>,
    pub m_shape: Vec<DVec3>,
}

impl Kin {
    pub fn compute(&mut self, rig: &Rig, s: &State, jacobian: bool, shape: bool) {
        let nj = rig.num_joints();
        self.jr.clear();
        self.jr.extend_from_slice(&rig.joints);
        for (e, &x) in s.expr.iter().enumerate().take(rig.num_expr) {
            if x != 0.0 {
                self.jr.iter_mut().zip(&rig.joint_expr[e * nj..(e + 1) * nj]).for_each(|(j, d)| *j += *d * x);
            }
        }
        self.rg.resize(nj, DMat3::IDENTITY);
        self.g.resize(nj, DVec3::ZERO);
        for k in 0..nj {
            let p = rig.parents[k];
            if p == NONE {
                self.rg[k] = s.rot[k];
                self.g[k] = self.jr[k];
            } else {
                self.rg[k] = self.rg[p] * s.rot[k];
                self.g[k] = self.g[p] + self.rg[p] * (self.jr[k] - self.jr[p]);
            }
        }
        self.pf.clear();
        if rig.num_pf > 0 {
            for r in &s.rot[1..] {
                let a = r.to_cols_array();
                // row-major R − I: entry (row, col) is column col's component row.
                for row in 0..3 {
                    for col in 0..3 {
                        self.pf.push(a[col * 3 + row] - if row == col { 1.0 } else { 0.0 });
                    }
                }
            }
        }
        if !jacobian {
            return;
        }
        if rig.num_pf > 0 {
            self.dpf.resize(nj, [[0.0; 9]; 3]);
            for &j in &rig.active_joints {
                for a in 0..3 {
                    let d = (s.rot[j] * skew(DVec3::AXES[a])).to_cols_array();
                    for row in 0..3 {
                        for col in 0..3 {
                            self.dpf[j][a][row * 3 + col] = d[col * 3 + row];
                        }
                    }
                }
            }
        }
        self.m_expr = self.blend_terms(rig, &rig.joint_expr, rig.num_expr);
        if shape {
            self.m_shape = self.blend_terms(rig, &rig.joint_shape, rig.num_shape);
        }
    }

    fn blend_terms(&self, rig: &Rig, dirs: &[DVec3], count: usize) -> Vec<DVec3> {
        let nj = rig.num_joints();
        let mut dg = vec![DVec3::ZERO; nj];
        let mut out = Vec::with_capacity(count * nj);
        for c in 0..count {
            let dj = &dirs[c * nj..(c + 1) * nj];
            for k in 0..nj {
                let p = rig.parents[k];
                dg[k] = if p == NONE { dj[k] } else { dg[p] + self.rg[p] * (dj[k] - dj[p]) };
                out.push(dg[k] - self.rg[k] * dj[k]);
            }
        }
        out
    }
}

/// Scratch for the ancestor walk of one point.
#[derive(Default)]
pub struct Chain {
    acc: Vec<DVec3>,
    wsum: Vec<f64>,
    touched: Vec<usize>,
    fan: FanScratch,
}

/// One target's position and derivatives (rows x, y, z).
pub struct TargetLin {
    pub p: DVec3,
    /// 3 × num_local, row-major.
    pub local: Vec<f64>,
    /// 3 × num_shape, row-major (Stage I).
    pub shape: Vec<f64>,
    /// Posed (untranslated) corner positions, for barycentric derivatives.
    pub corners: [DVec3; 3],
}

impl TargetLin {
    pub fn new(n_local: usize, n_shape: usize) -> Self {
        TargetLin {
            p: DVec3::ZERO,
            local: vec![0.0; 3 * n_local],
            shape: vec![0.0; 3 * n_shape],
            corners: [DVec3::ZERO; 3],
        }
    }
}

fn add_block(rows: &mut [f64], n: usize, col: usize, m: &DMat3) {
    for r in 0..3 {
        let row = m.row(r);
        rows[r * n + col] += row.x;
        rows[r * n + col + 1] += row.y;
        rows[r * n + col + 2] += row.z;
    }
}

fn add_col(rows: &mut [f64], n: usize, col: usize, v: DVec3) {
    rows[col] += v.x;
    rows[n + col] += v.y;
    rows[2 * n + col] += v.z;
}

/// Position of target `t` (translation included); with `jac`, its derivatives too (and with
/// `shape`, those along the fitted betas).
#[allow(clippy::too_many_arguments)]
pub fn eval_target(
    rig: &Rig,
    kin: &Kin,
    s: &State,
    t: &Target,
    out: &mut TargetLin,
    chain: &mut Chain,
    jac: bool,
    shape: bool,
) {
    out.p = s.transl;
    if jac {
        out.local.iter_mut().for_each(|x| *x = 0.0);
        out.shape.iter_mut().for_each(|x| *x = 0.0);
        let n = rig.num_local();
        let tc = rig.transl_col();
        for r in 0..3 {
            out.local[r * n + tc + r] = 1.0;
        }
    }
    for (i, (pt, c)) in t.points.iter().enumerate() {
        let pos = eval_point(rig, kin, s, pt, *c, out, chain, jac, shape);
        if i < 3 {
            out.corners[i] = pos;
        }
        out.p += pos * *c;
    }
}

#[allow(clippy::too_many_arguments)]
fn eval_point(
    rig: &Rig,
    kin: &Kin,
    s: &State,
    pt: &Point,
    c: f64,
    out: &mut TargetLin,
    chain: &mut Chain,
    jac: bool,
    shape: bool,
) -> DVec3 {
    let mut q = pt.rest;
    for (d, &x) in pt.expr.iter().zip(&s.expr) {
        q += *d * x;
    }
    if !kin.pf.is_empty() && !pt.posedirs[0].is_empty() {
        let dot = |d: &[f64]| d.iter().zip(&kin.pf).map(|(a, b)| a * b).sum::<f64>();
        q += DVec3::new(dot(&pt.posedirs[0]), dot(&pt.posedirs[1]), dot(&pt.posedirs[2]));
    }
    let nj = rig.num_joints();
    if jac && chain.acc.len() != nj {
        chain.acc = vec![DVec3::ZERO; nj];
        chain.wsum = vec![0.0; nj];
    }
    let (mut pos, mut b) = (DVec3::ZERO, DMat3::ZERO);
    for &(k, w) in &pt.infl {
        let y = kin.rg[k] * (q - kin.jr[k]) + kin.g[k];
        pos += y * w;
        b += kin.rg[k] * w;
        if jac {
            let mut j = k;
            loop {
                if rig.active[j] != NONE {
                    if chain.wsum[j] == 0.0 {
                        chain.touched.push(j);
                    }
                    chain.acc[j] += y * w;
                    chain.wsum[j] += w;
                }
                j = rig.parents[j];
                if j == NONE {
                    break;
                }
            }
        }
    }
    if let Some(fan) = &pt.fan {
        pos += fan.correction(kin, &pt.infl, &b);
    }
    if !jac {
        return pos;
    }
    let n = rig.num_local();
    for &j in &chain.touched {
        let a = chain.acc[j] - kin.g[j] * chain.wsum[j];
        add_block(&mut out.local, n, rig.joint_col(j), &(-skew(a) * kin.rg[j] * c));
        chain.acc[j] = DVec3::ZERO;
        chain.wsum[j] = 0.0;
    }
    chain.touched.clear();
    if let Some(fan) = &pt.fan {
        fan.jacobian(rig, kin, &pt.infl, &b, c, out, &mut chain.fan, shape);
    }
    if !kin.pf.is_empty() {
        let bc = b * c;
        for &j in &pt.blocks {
            if rig.active[j] == NONE {
                continue;
            }
            let d = &kin.dpf[j];
            let col = |a: usize| {
                let comp =
                    |c: usize| pt.posedirs[c][(j - 1) * 9..j * 9].iter().zip(&d[a]).map(|(&p, &f)| p * f).sum::<f64>();
                DVec3::new(comp(0), comp(1), comp(2))
            };
            let cm = DMat3::from_cols(col(0), col(1), col(2));
            add_block(&mut out.local, n, rig.joint_col(j), &(bc * cm));
        }
    }
    let blend = |m: &[DVec3], dir: DVec3, cidx: usize| -> DVec3 {
        let mut d = b * dir;
        for &(k, w) in &pt.infl {
            d += m[cidx * nj + k] * w;
        }
        d * c
    };
    for e in 0..rig.num_expr {
        let dir = pt.expr.get(e).copied().unwrap_or(DVec3::ZERO);
        add_col(&mut out.local, n, rig.expr_col() + e, blend(&kin.m_expr, dir, e));
    }
    if shape {
        for sh in 0..rig.num_shape {
            let dir = pt.shape.get(sh).copied().unwrap_or(DVec3::ZERO);
            add_col(&mut out.shape, rig.num_shape, sh, blend(&kin.m_shape, dir, sh));
        }
    }
    pos
}
