//! Building the solver's rig from a model, a shape and marker placements / joint targets.
use glam::DVec3;
use hoikit_core::BodyModel;

use crate::markers::Placement;
use crate::rig::{joint_blend, joint_point, vertex_point, Fan, PointNeeds, Rig, Target, NONE};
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

    /// Rest position of vertex `v` at `betas`, in f64 (f32 sums would put a noise floor under
    /// the solver's cost).
    pub fn position(&self, v: u32, betas: &[f64]) -> DVec3 {
        let m = self.model;
        let (v3, i) = (m.v_template.len(), v as usize * 3);
        let at = |d: &[f32], k: usize| DVec3::new(d[k] as f64, d[k + 1] as f64, d[k + 2] as f64);
        let mut p = at(&m.v_template, i);
        for (s, &b) in betas.iter().enumerate().take(m.num_betas) {
            p += at(&m.shapedirs, s * v3 + i) * b;
        }
        p
    }

    fn shape_dir(&self, v: u32, s: usize) -> DVec3 {
        let (d, k) = (&self.model.shapedirs, s * self.model.v_template.len() + v as usize * 3);
        DVec3::new(d[k] as f64, d[k + 1] as f64, d[k + 2] as f64)
    }

    /// Area-weighted normal of vertex `v` at `betas` and its derivatives along the first
    /// `count` shape directions.
    pub fn normal(&self, v: u32, betas: &[f64], count: usize) -> (DVec3, Vec<DVec3>) {
        let (mut n, mut dn) = (DVec3::ZERO, vec![DVec3::ZERO; count]);
        for &f in self.surface.faces_of(v) {
            let [a, b, c] = self.surface.faces[f as usize];
            let [pa, pb, pc] = [a, b, c].map(|u| self.position(u, betas));
            n += (pb - pa).cross(pc - pa);
            for (s, d) in dn.iter_mut().enumerate() {
                let [da, db, dc] = [a, b, c].map(|u| self.shape_dir(u, s));
                *d += (db - da).cross(pc - pa) + (pb - pa).cross(dc - da);
            }
        }
        let len = n.length();
        if len < 1e-300 {
            return (DVec3::ZERO, dn.iter().map(|_| DVec3::ZERO).collect());
        }
        let u = n / len;
        (u, dn.iter().map(|d| (*d - u * u.dot(*d)) / len).collect())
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

    /// A marker as a target at `betas`: its corners (all three with `all_corners`, as Stage I needs
    /// for the barycentric derivatives; else only those with weight), each the vertex pushed
    /// along its normal, the normal's change with the shape included in the derivatives.
    pub fn marker_target(&self, rig: &Rig, betas: &[f64], pl: &Placement, all_corners: bool) -> Target {
        let needs = PointNeeds { expr: rig.num_expr, correctives: rig.num_pf > 0 };
        let points = (0..3)
            .filter(|&i| (all_corners && pl.face.is_some()) || pl.bary[i] != 0.0)
            .map(|i| {
                let v = pl.vertices[i];
                let (n, dn) = self.normal(v, betas, rig.num_shape);
                let shape = dn.iter().enumerate().map(|(s, d)| self.shape_dir(v, s) + *d * pl.offset_m).collect();
                let base = self.position(v, betas);
                let mut point = vertex_point(self.model, v, base + n * pl.offset_m, shape, needs);
                if pl.offset_m != 0.0 {
                    point.fan = Some(Box::new(self.fan(v, betas, rig.num_shape, base, (n, dn), pl.offset_m)));
                }
                (point, pl.bary[i])
            })
            .collect();
        Target { points }
    }

    fn fan(
        &self,
        v: u32,
        betas: &[f64],
        num_shape: usize,
        base: DVec3,
        (normal, dnormal): (DVec3, Vec<DVec3>),
        offset: f64,
    ) -> Fan {
        let mut ids: Vec<u32> = Vec::new();
        let mut index = |u: u32| -> u16 {
            let k = ids.iter().position(|&x| x == u).unwrap_or_else(|| {
                ids.push(u);
                ids.len() - 1
            });
            k as u16
        };
        let tris = self
            .surface
            .faces_of(v)
            .iter()
            .map(|&f| {
                let t = self.surface.faces[f as usize];
                let k = t.iter().position(|&x| x == v).unwrap_or(0);
                [index(t[(k + 1) % 3]), index(t[(k + 2) % 3])]
            })
            .collect();
        let ring = ids
            .iter()
            .map(|&u| {
                (self.position(u, betas), self.model.weights.of(u as usize).map(|(j, w)| (j, w as f64)).collect())
            })
            .collect();
        let dirs = |u: u32| (0..num_shape).map(|s| self.shape_dir(u, s)).collect::<Vec<_>>();
        let ring_shape = ids.iter().map(|&u| dirs(u)).collect();
        Fan { offset, base, normal, ring, tris, base_shape: dirs(v), dnormal, ring_shape }
    }

    /// Rest position of a placement at `betas`.
    pub fn rest_position(&self, betas: &[f64], pl: &Placement) -> DVec3 {
        (0..3)
            .filter(|&i| pl.bary[i] != 0.0)
            .map(|i| {
                let v = pl.vertices[i];
                (self.position(v, betas) + self.normal(v, betas, 0).0 * pl.offset_m) * pl.bary[i]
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
    let mut rig = body.rig(betas, spec.num_shape, spec.num_expr, spec.correctives);
    rig.set_active(&spec.active);
    rig.targets = placements.iter().map(|p| body.marker_target(&rig, betas, p, all_corners)).collect();
    rig
}

/// A rig whose targets are model joints.
pub fn joint_rig(body: &Body, spec: &RigSpec, betas: &[f64], joints: &[usize]) -> Rig {
    let mut rig = body.rig(betas, spec.num_shape, spec.num_expr, spec.correctives);
    rig.set_active(&spec.active);
    rig.targets = joints.iter().map(|&k| joint_target(&rig, k)).collect();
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

    /// Skin markers, joints, and markers off the skin (riding the posed normal).
    fn targets(body: &Body, rig: &Rig, betas: &[f64]) -> Vec<Target> {
        let on = Placement { face: Some(7), vertices: body.model.faces[7], bary: [0.2, 0.5, 0.3], offset_m: 0.0, segment: None, free: false };
        let off = Placement { offset_m: 0.0095, ..on.clone() };
        let vtx = Placement { face: None, vertices: [30; 3], bary: [1.0, 0.0, 0.0], offset_m: 0.02, segment: None, free: false };
        let m = |p: &Placement, all| body.marker_target(rig, betas, p, all);
        vec![m(&on, true), joint_target(rig, 3), joint_target(rig, 0), m(&off, true), m(&vtx, false)]
    }

    #[test]
    fn offset_markers_follow_the_posed_normal() {
        use hoikit_core::lbs::{forward, Coeffs, ForwardInput, ForwardPlan};
        let model = tube(3);
        let body = Body::new(&model);
        let rig = body.rig(&[], 0, 0, false);
        let s = random_state(&rig, &mut Rng::new(5));
        let t = body.marker_target(
            &rig,
            &[],
            &Placement { face: None, vertices: [30; 3], bary: [1.0, 0.0, 0.0], offset_m: 0.02, segment: None, free: false },
            false,
        );
        let rot: Vec<_> = s.rot.iter().map(|r| r.transpose().as_mat3().to_cols_array()).collect();
        let tr = s.transl.as_vec3().to_array();
        let input = ForwardInput {
            rotmats: &rot,
            betas: Coeffs::None,
            expression: Coeffs::None,
            transl: Coeffs::Shared(&tr),
            correctives: false,
        };
        let (mut verts, mut joints) = (vec![0f32; model.v_template.len()], vec![0f32; model.num_joints() * 3]);
        forward(&model, &ForwardPlan::new(&model), &input, &mut verts, &mut joints).unwrap();
        let want = crate::surface::vertex(&verts, 30) + body.surface.vertex_normal(&verts, 30) * 0.02;
        assert!((position(&rig, &s, &t) - want).length() < 2e-6, "{} vs {want}", position(&rig, &s, &t));
    }

    fn position(rig: &Rig, s: &State, t: &Target) -> DVec3 {
        let (mut kin, mut chain, mut lin) =
            (Kin::default(), Chain::default(), TargetLin::new(rig.num_local(), rig.num_shape));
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
        let mut rig = body.rig(&betas, 3, 2, true);
        rig.set_active(&[0, 1, 2, 4, 6]);
        let ts = targets(&body, &rig, &betas);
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
            // Shape: rebuild the rig (joints, vertices, normals) at betas ± h.
            for sh in 0..3 {
                let at = |db: f64| {
                    let mut b = betas;
                    b[sh] += db;
                    let mut r2 = body.rig(&b, 3, 2, true);
                    r2.set_active(&[0, 1, 2, 4, 6]);
                    let t2 = targets(&body, &r2, &b).swap_remove(ti);
                    position(&r2, &s, &t2)
                };
                let fd = (at(h) - at(-h)) / (2.0 * h);
                let an = DVec3::new(lin.shape[sh], lin.shape[3 + sh], lin.shape[6 + sh]);
                assert!((fd - an).length() < 1e-6, "target {ti} beta {sh}: fd {fd} analytic {an}");
            }
        }
    }
}
