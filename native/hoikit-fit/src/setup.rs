//! Building the solver's rig from a model, a shape and marker placements / joint targets.
use glam::DVec3;
use hoikit_core::BodyModel;

use crate::markers::Placement;
use crate::rig::{joint_blend, joint_point, vertex_point, PointNeeds, Rig, Target, NONE};
use crate::surface::Surface;

/// Per-model data shared by every rig built from it.
pub struct Body<'m> {
    pub model: &'m BodyModel,
    pub surface: Surface,
    pub parents: Vec<usize>,
    joint_template: Vec<DVec3>,
    joint_shape: Vec<DVec3>,
    joint_expr: Vec<DVec3>,
}

impl<'m> Body<'m> {
    pub fn new(model: &'m BodyModel) -> Self {
        let t = model.j_regressor.apply(&model.v_template);
        Body {
            model,
            surface: Surface::new(model.num_vertices(), &model.faces),
            parents: model.parents.iter().map(|&p| if p < 0 { NONE } else { p as usize }).collect(),
            joint_template: t.chunks_exact(3).map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect(),
            joint_shape: joint_blend(model, &model.shapedirs, model.num_betas),
            joint_expr: joint_blend(model, &model.exprdirs, model.num_expression),
        }
    }

    pub fn num_joints(&self) -> usize {
        self.parents.len()
    }

    /// Rest vertices at `betas` (missing components are zero).
    pub fn shaped(&self, betas: &[f64]) -> Vec<f32> {
        let b: Vec<f32> = betas.iter().take(self.model.num_betas).map(|&x| x as f32).collect();
        let mut v = self.model.v_template.clone();
        hoikit_core::model::add_blend(&mut v, &self.model.shapedirs, &b);
        v
    }

    /// Rest joints at `betas`: exact, the regressor is linear.
    pub fn joints(&self, betas: &[f64]) -> Vec<DVec3> {
        let nj = self.num_joints();
        let mut j = self.joint_template.clone();
        for (s, &b) in betas.iter().enumerate().take(self.model.num_betas) {
            j.iter_mut().zip(&self.joint_shape[s * nj..(s + 1) * nj]).for_each(|(x, d)| *x += *d * b);
        }
        j
    }

    /// A rig without targets at `betas`, fitting `num_shape` betas and `num_expr` expressions.
    pub fn rig(&self, betas: &[f64], num_shape: usize, num_expr: usize, correctives: bool) -> Rig {
        let nj = self.num_joints();
        let num_pf = if correctives { self.model.num_pose_correctives() } else { 0 };
        let mut rig = Rig {
            parents: self.parents.clone(),
            joints: self.joints(betas),
            joint_shape: self.joint_shape[..num_shape * nj].to_vec(),
            joint_expr: self.joint_expr[..num_expr * nj].to_vec(),
            num_shape,
            num_expr,
            num_pf,
            active: vec![],
            active_joints: vec![],
            targets: vec![],
        };
        rig.set_active(&(0..nj).collect::<Vec<_>>());
        rig
    }

    /// A marker as a target: its corners (all three with `all_corners`, as Stage I needs for the
    /// barycentric derivatives; else only those with weight).
    pub fn marker_target(&self, rig: &Rig, verts: &[f32], pl: &Placement, all_corners: bool) -> Target {
        let needs = PointNeeds { shape: rig.num_shape, expr: rig.num_expr, correctives: rig.num_pf > 0 };
        let points = (0..3)
            .filter(|&i| (all_corners && pl.face.is_some()) || pl.bary[i] != 0.0)
            .map(|i| {
                let v = pl.vertices[i];
                let n = self.surface.vertex_normal(verts, v);
                (vertex_point(self.model, verts, v, n, pl.offset_m, needs), pl.bary[i])
            })
            .collect();
        Target { points }
    }

    /// Rest position of a placement at shape `verts`.
    pub fn rest_position(&self, verts: &[f32], pl: &Placement) -> DVec3 {
        (0..3)
            .filter(|&i| pl.bary[i] != 0.0)
            .map(|i| {
                let v = pl.vertices[i];
                (crate::surface::vertex(verts, v) + self.surface.vertex_normal(verts, v) * pl.offset_m) * pl.bary[i]
            })
            .sum()
    }
}

/// Settings every rig of one fit shares.
#[derive(Clone)]
pub struct RigSpec {
    pub num_shape: usize,
    pub num_expr: usize,
    pub correctives: bool,
    pub active: Vec<usize>,
}

/// A rig whose targets are the markers at `placements`, at shape `betas`.
pub fn marker_rig(body: &Body, spec: &RigSpec, betas: &[f64], placements: &[Placement], all_corners: bool) -> Rig {
    let verts = body.shaped(betas);
    let mut rig = body.rig(betas, spec.num_shape, spec.num_expr, spec.correctives);
    rig.set_active(&spec.active);
    rig.targets = placements.iter().map(|p| body.marker_target(&rig, &verts, p, all_corners)).collect();
    rig
}

pub fn joint_target(rig: &Rig, k: usize) -> Target {
    Target { points: vec![(joint_point(rig, k), 1.0)] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::{eval_target, Chain, Kin, State, TargetLin};
    use crate::solve::apply_step;
    use crate::testmodel::{tube, Rng};

    fn random_state(rig: &Rig, rng: &mut Rng) -> State {
        let mut s = State::rest(rig.num_joints(), rig.num_expr);
        for r in s.rot.iter_mut() {
            *r = crate::geom::exp_so3(DVec3::new(rng.next(), rng.next(), rng.next()) * 0.8);
        }
        s.transl = DVec3::new(rng.next(), rng.next(), rng.next());
        s.expr.iter_mut().for_each(|e| *e = rng.next());
        s
    }

    fn targets(body: &Body, rig: &Rig, verts: &[f32]) -> Vec<Target> {
        let pl = Placement { face: Some(7), vertices: body.model.faces[7], bary: [0.2, 0.5, 0.3], offset_m: 0.0095 };
        let vtx = Placement { face: None, vertices: [30; 3], bary: [1.0, 0.0, 0.0], offset_m: 0.0 };
        vec![body.marker_target(rig, verts, &pl, true), body.marker_target(rig, verts, &vtx, false), joint_target(rig, 3), joint_target(rig, 0)]
    }

    fn position(rig: &Rig, s: &State, t: &Target) -> DVec3 {
        let (mut kin, mut chain, mut lin) = (Kin::default(), Chain::default(), TargetLin::new(rig.num_local(), rig.num_shape));
        kin.compute(rig, s, false, false);
        eval_target(rig, &kin, s, t, &mut lin, &mut chain, false, false);
        lin.p
    }

    /// Analytic Jacobians (pose, translation, expression, shape) against central differences.
    #[test]
    fn jacobians_match_finite_differences() {
        let model = tube(3);
        let body = Body::new(&model);
        let betas = [0.5, -1.0, 0.3];
        let verts = body.shaped(&betas);
        let mut rig = body.rig(&betas, 3, 2, true);
        rig.set_active(&[0, 1, 2, 4, 6]);
        let ts = targets(&body, &rig, &verts);
        let mut rng = Rng::new(11);
        let s = random_state(&rig, &mut rng);
        let n = rig.num_local();
        let (mut kin, mut chain) = (Kin::default(), Chain::default());
        kin.compute(&rig, &s, true, true);
        let h = 1e-6;
        for (ti, t) in ts.iter().enumerate() {
            let mut lin = TargetLin::new(n, 3);
            eval_target(&rig, &kin, &s, t, &mut lin, &mut chain, true, true);
            assert!((lin.p - position(&rig, &s, t)).length() < 1e-12);
            for c in 0..n {
                let mut d = vec![0.0; n];
                d[c] = h;
                let plus = position(&rig, &apply_step(&rig, &s, &d), t);
                d[c] = -h;
                let minus = position(&rig, &apply_step(&rig, &s, &d), t);
                let fd = (plus - minus) / (2.0 * h);
                let an = DVec3::new(lin.local[c], lin.local[n + c], lin.local[2 * n + c]);
                assert!((fd - an).length() < 1e-6, "target {ti} column {c}: fd {fd} analytic {an}");
            }
            // Shape: rebuild the rig's rest data at betas ± h along the fitted directions.
            for sh in 0..3 {
                let at = |db: f64| {
                    let mut b = betas;
                    b[sh] += db;
                    let mut r2 = body.rig(&b, 3, 2, true);
                    r2.set_active(&[0, 1, 2, 4, 6]);
                    let mut t2 = targets(&body, &r2, &body.shaped(&b)).swap_remove(ti);
                    // normals are held at the unperturbed shape, as the solver's Jacobian assumes
                    for ((p2, _), (p, _)) in t2.points.iter_mut().zip(&t.points) {
                        p2.rest = p.rest + p.shape[sh] * db;
                    }
                    position(&r2, &s, &t2)
                };
                let fd = (at(h) - at(-h)) / (2.0 * h);
                let an = DVec3::new(lin.shape[sh], lin.shape[3 + sh], lin.shape[6 + sh]);
                assert!((fd - an).length() < 1e-6, "target {ti} beta {sh}: fd {fd} analytic {an}");
            }
        }
    }
}
