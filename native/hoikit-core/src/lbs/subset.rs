//! A few skinned vertices and their reverse-mode gradient: what GOAL's post-optimisations
//! (Adam over axis-angle pose and translation, fixed shape) need every step.
//!
//! The forward pass is the model's LBS (§7.2 of the model notes: shaped rest positions, pose
//! correctives from R − I, the kinematic chain, translation last) restricted to the chosen
//! vertices, in f64. The backward pass takes ∂L/∂vᵢ and returns ∂L/∂(axis-angle) per joint and
//! ∂L/∂transl. Rotations enter through R = exp([a]×), whose change is R·[J_r(a)·da]×, so
//! ∂L/∂a = J_r(a)ᵀ·ω̄ with ω̄ the axial part of Rᵀ·∂L/∂R.
use glam::{DMat3, DVec3};
use rayon::prelude::*;

use crate::error::{ModelError, Result};
use crate::model::BodyModel;

pub struct Subset {
    parents: Vec<Option<usize>>,
    joints: Vec<DVec3>,
    rest: Vec<DVec3>,
    infl: Vec<Vec<(usize, f64)>>,
    /// Per vertex and coordinate, the P pose-corrective coefficients (n × 3 × P), or empty.
    posedirs: Vec<f64>,
    num_pf: usize,
}

/// Per-joint state of one forward pass.
struct Chain {
    local: Vec<DMat3>,
    world: Vec<DMat3>,
    origin: Vec<DVec3>,
    /// The rest position with correctives of each vertex.
    q: Vec<DVec3>,
}

fn skew(v: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, v.z, -v.y),
        DVec3::new(-v.z, 0.0, v.x),
        DVec3::new(v.y, -v.x, 0.0),
    )
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// exp([a]×) (Rodrigues).
pub fn exp_so3(a: DVec3) -> DMat3 {
    let t2 = a.length_squared();
    let k = skew(a);
    let (s, c) = if t2 < 1e-12 {
        (1.0 - t2 / 6.0, 0.5 - t2 / 24.0)
    } else {
        let t = t2.sqrt();
        (t.sin() / t, (1.0 - t.cos()) / t2)
    };
    DMat3::IDENTITY + k * s + k * k * c
}

/// The right Jacobian J_r(a): exp([a + da]×) ≈ exp([a]×)·exp([J_r(a)·da]×).
pub fn right_jacobian(a: DVec3) -> DMat3 {
    let t2 = a.length_squared();
    let k = skew(a);
    let (b, c) = if t2 < 1e-8 {
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t = t2.sqrt();
        ((1.0 - t.cos()) / t2, (t - t.sin()) / (t2 * t))
    };
    DMat3::IDENTITY - k * b + k * k * c
}

impl Subset {
    /// The vertices `ids` of `model` shaped by `betas` (missing betas are zero).
    pub fn new(model: &BodyModel, betas: &[f32], ids: &[u32], correctives: bool) -> Result<Subset> {
        let nv = model.num_vertices();
        if let Some(&bad) = ids.iter().find(|&&i| i as usize >= nv) {
            return Err(ModelError::invalid(
                model.name(),
                format!("vertex {bad} asked for; the model has {nv}"),
            ));
        }
        let shaped = model.shaped_vertices(betas, &[])?;
        let joints = model.joints_rest(betas)?;
        let v3 = nv * 3;
        let p = if correctives {
            model.num_pose_correctives()
        } else {
            0
        };
        let mut posedirs = Vec::with_capacity(ids.len() * 3 * p);
        for &i in ids {
            for c in 0..3 {
                posedirs.extend((0..p).map(|k| model.posedirs[k * v3 + i as usize * 3 + c] as f64));
            }
        }
        let point = |x: &[f32]| DVec3::new(x[0] as f64, x[1] as f64, x[2] as f64);
        Ok(Subset {
            parents: model
                .parents
                .iter()
                .map(|&q| usize::try_from(q).ok())
                .collect(),
            joints: joints.chunks_exact(3).map(point).collect(),
            rest: ids
                .iter()
                .map(|&i| point(&shaped[i as usize * 3..i as usize * 3 + 3]))
                .collect(),
            infl: ids
                .iter()
                .map(|&i| {
                    model
                        .weights
                        .of(i as usize)
                        .map(|(j, w)| (j, w as f64))
                        .collect()
                })
                .collect(),
            posedirs,
            num_pf: p,
        })
    }

    pub fn num_joints(&self) -> usize {
        self.parents.len()
    }

    pub fn num_vertices(&self) -> usize {
        self.rest.len()
    }

    fn chain(&self, aa: &[DVec3]) -> Chain {
        let nj = self.num_joints();
        let local: Vec<DMat3> = aa.iter().map(|&a| exp_so3(a)).collect();
        let (mut world, mut origin) = (vec![DMat3::IDENTITY; nj], vec![DVec3::ZERO; nj]);
        for j in 0..nj {
            match self.parents[j] {
                None => {
                    world[j] = local[j];
                    origin[j] = self.joints[j];
                }
                Some(p) => {
                    world[j] = world[p] * local[j];
                    origin[j] = origin[p] + world[p] * (self.joints[j] - self.joints[p]);
                }
            }
        }
        let mut q = self.rest.clone();
        if self.num_pf > 0 {
            let pf = pose_features(&local);
            for (i, qi) in q.iter_mut().enumerate() {
                let row = |c: usize| {
                    &self.posedirs[(i * 3 + c) * self.num_pf..(i * 3 + c + 1) * self.num_pf]
                };
                let dot = |d: &[f64]| d.iter().zip(&pf).map(|(a, b)| a * b).sum::<f64>();
                *qi += DVec3::new(dot(row(0)), dot(row(1)), dot(row(2)));
            }
        }
        Chain {
            local,
            world,
            origin,
            q,
        }
    }

    fn skin(&self, ch: &Chain, i: usize) -> DVec3 {
        self.infl[i]
            .iter()
            .map(|&(k, w)| (ch.world[k] * (ch.q[i] - self.joints[k]) + ch.origin[k]) * w)
            .sum()
    }

    /// The posed vertices for one frame: `aa` one axis-angle per joint.
    pub fn forward(&self, aa: &[DVec3], transl: DVec3) -> Vec<DVec3> {
        let ch = self.chain(aa);
        (0..self.num_vertices())
            .map(|i| self.skin(&ch, i) + transl)
            .collect()
    }

    /// ∂L/∂aa (one per joint) and ∂L/∂transl, given ∂L/∂v for each vertex.
    pub fn gradient(&self, aa: &[DVec3], grad_v: &[DVec3]) -> (Vec<DVec3>, DVec3) {
        let nj = self.num_joints();
        let ch = self.chain(aa);
        let mut d_world = vec![DMat3::ZERO; nj];
        let mut d_origin = vec![DVec3::ZERO; nj];
        let mut d_local = vec![DMat3::ZERO; nj];
        let mut d_pf = vec![0.0; self.num_pf];
        for (i, &gv) in grad_v.iter().enumerate() {
            let mut dq = DVec3::ZERO;
            for &(k, w) in &self.infl[i] {
                d_world[k] += outer(gv * w, ch.q[i] - self.joints[k]);
                d_origin[k] += gv * w;
                dq += ch.world[k].transpose() * (gv * w);
            }
            if self.num_pf > 0 {
                for (c, dqc) in [dq.x, dq.y, dq.z].into_iter().enumerate() {
                    let row =
                        &self.posedirs[(i * 3 + c) * self.num_pf..(i * 3 + c + 1) * self.num_pf];
                    d_pf.iter_mut().zip(row).for_each(|(d, r)| *d += r * dqc);
                }
            }
        }
        // pf[(j−1)·9 + 3r + c] = R_j[r][c] − δ
        for j in 1..nj.min(self.num_pf / 9 + 1) {
            let b = &d_pf[(j - 1) * 9..j * 9];
            d_local[j] += DMat3::from_cols(
                DVec3::new(b[0], b[3], b[6]),
                DVec3::new(b[1], b[4], b[7]),
                DVec3::new(b[2], b[5], b[8]),
            );
        }
        for j in (0..nj).rev() {
            match self.parents[j] {
                None => d_local[j] += d_world[j],
                Some(p) => {
                    let (dw, dg) = (d_world[j], d_origin[j]);
                    d_origin[p] += dg;
                    d_world[p] +=
                        outer(dg, self.joints[j] - self.joints[p]) + dw * ch.local[j].transpose();
                    d_local[j] += ch.world[p].transpose() * dw;
                }
            }
        }
        let d_aa = (0..nj)
            .map(|j| {
                let a = ch.local[j].transpose() * d_local[j];
                // A[r][c] is a.col(c)[r]
                let w = DVec3::new(
                    a.col(1).z - a.col(2).y,
                    a.col(2).x - a.col(0).z,
                    a.col(0).y - a.col(1).x,
                );
                right_jacobian(aa[j]).transpose() * w
            })
            .collect();
        (d_aa, grad_v.iter().copied().sum())
    }
}

impl Subset {
    /// `forward` of F frames (aa F·J, transl F), in parallel: F·n vertices.
    pub fn forward_frames(&self, aa: &[DVec3], transl: &[DVec3]) -> Vec<DVec3> {
        let nj = self.num_joints();
        aa.par_chunks(nj)
            .zip(transl.par_iter())
            .flat_map_iter(|(a, &t)| self.forward(a, t))
            .collect()
    }

    /// `gradient` of F frames (grad_v F·n): F·J axis-angle gradients and F translation ones.
    pub fn gradient_frames(&self, aa: &[DVec3], grad_v: &[DVec3]) -> (Vec<DVec3>, Vec<DVec3>) {
        let (nj, nv) = (self.num_joints(), self.num_vertices());
        let per: Vec<(Vec<DVec3>, DVec3)> = aa
            .par_chunks(nj)
            .zip(grad_v.par_chunks(nv))
            .map(|(a, g)| self.gradient(a, g))
            .collect();
        let transl = per.iter().map(|p| p.1).collect();
        (per.into_iter().flat_map(|p| p.0).collect(), transl)
    }
}

/// R − I of joints 1…, row-major (the LBS pose features).
fn pose_features(local: &[DMat3]) -> Vec<f64> {
    let mut pf = Vec::with_capacity(9 * local.len().saturating_sub(1));
    for r in &local[1..] {
        for row in 0..3 {
            for col in 0..3 {
                pf.push(r.col(col)[row] - if row == col { 1.0 } else { 0.0 });
            }
        }
    }
    pf
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lbs::tests::{run_frames, test_model};
    use crate::rotation::aa_to_mat;

    fn pose(nj: usize, seed: u64) -> Vec<DVec3> {
        let mut s = seed;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 33) as f64 / (1u64 << 31) as f64) - 0.5
        };
        (0..nj)
            .map(|_| DVec3::new(next(), next(), next()))
            .collect()
    }

    #[test]
    fn forward_equals_the_batched_lbs() {
        let model = test_model();
        let ids: Vec<u32> = vec![0, 7, 13, 59];
        let betas = [0.5f32, -0.2, 0.1, 0.3];
        let sub = Subset::new(&model, &betas, &ids, true).unwrap();
        let aa = pose(sub.num_joints(), 3);
        let t = [0.1f32, 0.2, -0.3];
        let rot: Vec<_> = aa
            .iter()
            .map(|a| aa_to_mat([a.x as f32, a.y as f32, a.z as f32]))
            .collect();
        let all = run_frames(&model, &rot, &betas, &t);
        let got = sub.forward(&aa, DVec3::new(0.1, 0.2, -0.3));
        for (k, &i) in ids.iter().enumerate() {
            let want = DVec3::new(
                all[3 * i as usize] as f64,
                all[3 * i as usize + 1] as f64,
                all[3 * i as usize + 2] as f64,
            );
            assert!(
                (got[k] - want).length() < 1e-5,
                "vertex {i}: {:?} vs {want:?}",
                got[k]
            );
        }
        assert!(Subset::new(&model, &betas, &[60], true).is_err());
    }

    #[test]
    fn right_jacobian_matches_exp() {
        let a = DVec3::new(0.3, -0.7, 0.4);
        let d = DVec3::new(1e-6, -2e-6, 0.5e-6);
        let lhs = exp_so3(a + d);
        let rhs = exp_so3(a) * exp_so3(right_jacobian(a) * d);
        assert!((lhs - rhs).abs().to_cols_array().iter().all(|x| *x < 1e-11));
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let model = test_model();
        let ids: Vec<u32> = (0..model.num_vertices() as u32).step_by(3).collect();
        let sub = Subset::new(&model, &[0.5, -0.2], &ids, true).unwrap();
        let nj = sub.num_joints();
        let aa = pose(nj, 7);
        let t = DVec3::new(0.1, -0.2, 0.3);
        let weights: Vec<DVec3> = pose(ids.len(), 11);
        let loss = |aa: &[DVec3], t: DVec3| -> f64 {
            sub.forward(aa, t)
                .iter()
                .zip(&weights)
                .map(|(v, w)| v.dot(*w) + 0.5 * v.length_squared())
                .sum()
        };
        let v = sub.forward(&aa, t);
        let gv: Vec<DVec3> = v.iter().zip(&weights).map(|(v, w)| *w + *v).collect();
        let (ga, gt) = sub.gradient(&aa, &gv);
        let h = 1e-6;
        for j in 0..nj {
            for c in 0..3 {
                let (mut up, mut dn) = (aa.clone(), aa.clone());
                up[j][c] += h;
                dn[j][c] -= h;
                let fd = (loss(&up, t) - loss(&dn, t)) / (2.0 * h);
                assert!(
                    (fd - ga[j][c]).abs() < 1e-6 * (1.0 + fd.abs()),
                    "joint {j} axis {c}: {fd} vs {}",
                    ga[j][c]
                );
            }
        }
        for c in 0..3 {
            let mut e = DVec3::ZERO;
            e[c] = h;
            let fd = (loss(&aa, t + e) - loss(&aa, t - e)) / (2.0 * h);
            assert!((fd - gt[c]).abs() < 1e-6 * (1.0 + fd.abs()));
        }
    }
}
