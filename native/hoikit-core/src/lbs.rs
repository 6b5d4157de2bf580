//! Batched linear blend skinning (smplx `lbs`, official-models.md §7.2).
//!
//! Frames are processed in blocks: each block's vertex buffer is filled with the shaped
//! template, pose correctives are added with one SGEMM (`B×P · P×3V`), then skinned in place.
//! The GEMM is split over threads by columns, the skinning by frames; nothing is allocated per
//! frame.
use crate::error::{ModelError, Result};
use crate::model::BodyModel;
use crate::rotation::{pose_features, Mat3};
use rayon::prelude::*;

/// Per-frame or shared coefficients (betas, expression, translation).
#[derive(Clone, Copy, Debug)]
pub enum Coeffs<'a> {
    None,
    Shared(&'a [f32]),
    PerFrame { data: &'a [f32], width: usize },
}

impl<'a> Coeffs<'a> {
    fn frame(&self, b: usize) -> &'a [f32] {
        match *self {
            Coeffs::None => &[],
            Coeffs::Shared(c) => c,
            Coeffs::PerFrame { data, width } => &data[b * width..(b + 1) * width],
        }
    }
    fn width(&self) -> usize {
        match *self {
            Coeffs::None => 0,
            Coeffs::Shared(c) => c.len(),
            Coeffs::PerFrame { width, .. } => width,
        }
    }
    fn is_per_frame(&self) -> bool {
        matches!(self, Coeffs::PerFrame { .. })
    }
    fn check_frames(&self, what: &str, n: usize) -> std::result::Result<(), String> {
        if let Coeffs::PerFrame { data, width } = *self {
            if data.len() != n * width {
                return Err(format!("{what}: {} values for {n} frames of width {width}", data.len()));
            }
        }
        Ok(())
    }
}

pub struct ForwardInput<'a> {
    /// N × J row-major rotation matrices (local, relative to the parent).
    pub rotmats: &'a [Mat3],
    pub betas: Coeffs<'a>,
    pub expression: Coeffs<'a>,
    /// Width 3 when present.
    pub transl: Coeffs<'a>,
    pub correctives: bool,
}

/// Joint locations as a linear function of the blend-shape coefficients, precomputed once per
/// model so per-frame shapes cost J·3·S instead of a regression over all vertices.
pub struct JointBlend {
    template: Vec<f32>, // J × 3
    shape: Vec<f32>,    // S × J·3
    expr: Vec<f32>,     // E × J·3
}

impl JointBlend {
    pub fn new(model: &BodyModel) -> Self {
        let reg = |dirs: &[f32]| -> Vec<f32> {
            dirs.chunks_exact(model.v_template.len()).flat_map(|d| model.j_regressor.apply(d)).collect()
        };
        JointBlend {
            template: model.j_regressor.apply(&model.v_template),
            shape: reg(&model.shapedirs),
            expr: reg(&model.exprdirs),
        }
    }

    fn joints(&self, betas: &[f32], expr: &[f32], out: &mut [f32]) {
        out.copy_from_slice(&self.template);
        crate::model::add_blend(out, &self.shape, betas);
        crate::model::add_blend(out, &self.expr, expr);
    }
}

/// Frames per block. Larger blocks amortise the GEMM's packing of posedirs (61 MB for SMPL-X)
/// over more frames; the block's GEMM itself is split over threads by column ranges.
const BLOCK_FRAMES: usize = 128;
/// Columns (of V·3) per parallel GEMM task.
const GEMM_COLUMNS: usize = 2048;

/// Evaluates N frames. `verts_out` is N×V×3, `joints_out` N×J×3 (posed skeleton joints + transl).
pub fn forward(
    model: &BodyModel,
    jb: &JointBlend,
    input: &ForwardInput,
    verts_out: &mut [f32],
    joints_out: &mut [f32],
) -> Result<()> {
    let (v3, j) = (model.v_template.len(), model.num_joints());
    let n = check_input(model, input, verts_out.len(), joints_out.len())?;
    if n == 0 {
        return Ok(());
    }
    let shared_shape = (!input.betas.is_per_frame() && !input.expression.is_per_frame())
        .then(|| model.shaped_vertices(input.betas.frame(0), input.expression.frame(0)))
        .transpose()?;
    let blocks = verts_out.chunks_mut(BLOCK_FRAMES * v3).zip(joints_out.chunks_mut(BLOCK_FRAMES * j * 3));
    for (blk, (verts, joints)) in blocks.enumerate() {
        let block = Block { model, jb, input, first: blk * BLOCK_FRAMES, frames: verts.len() / v3 };
        block.fill_shaped(verts, shared_shape.as_deref());
        block.add_correctives(verts);
        block.skin(verts, joints);
    }
    Ok(())
}

/// Below this many frames the GEMM's packing of posedirs costs more than it saves: stream
/// posedirs once instead (the single-frame case is bound by memory bandwidth).
const SMALL_BATCH: usize = 8;

/// out[b, c0..c0+cols] += Σ_p pf[b, p] · posedirs[p, c0..c0+cols], row by row so each posedirs
/// row segment is read once from memory and reused from L1 for every frame.
///
/// # Safety
/// `out` must point to `frames × v3` floats, and no other thread may touch these columns.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn axpy_columns(pf: &[f32], p: usize, posedirs: &[f32], v3: usize, c0: usize, cols: usize, frames: usize, out: *mut f32) {
    for pi in 0..p {
        let row = &posedirs[pi * v3 + c0..pi * v3 + c0 + cols];
        for b in 0..frames {
            let w = pf[b * p + pi];
            if w != 0.0 {
                let dst = std::slice::from_raw_parts_mut(out.add(b * v3 + c0), cols);
                dst.iter_mut().zip(row).for_each(|(d, x)| *d += w * x);
            }
        }
    }
}

/// Runs `axpy_columns` compiled for AVX2+FMA when the CPU has them (runtime check, so the
/// wheel stays portable), else the baseline build.
///
/// # Safety
/// As `axpy_columns`.
#[allow(clippy::too_many_arguments)]
unsafe fn axpy_dispatch(pf: &[f32], p: usize, posedirs: &[f32], v3: usize, c0: usize, cols: usize, frames: usize, out: *mut f32) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        return axpy_columns_avx2(pf, p, posedirs, v3, c0, cols, frames, out);
    }
    axpy_columns(pf, p, posedirs, v3, c0, cols, frames, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn axpy_columns_avx2(pf: &[f32], p: usize, posedirs: &[f32], v3: usize, c0: usize, cols: usize, frames: usize, out: *mut f32) {
    axpy_columns(pf, p, posedirs, v3, c0, cols, frames, out)
}

/// A raw pointer that may cross threads: each GEMM task writes a disjoint column range.
#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

fn check_input(model: &BodyModel, input: &ForwardInput, nv: usize, nj: usize) -> Result<usize> {
    let (v3, j) = (model.v_template.len(), model.num_joints());
    let bad = |m: String| ModelError::invalid(model.name(), m);
    if input.rotmats.len() % j != 0 {
        return Err(bad(format!("{} rotations is not a multiple of {j} joints", input.rotmats.len())));
    }
    let n = input.rotmats.len() / j;
    if nv != n * v3 || nj != n * j * 3 {
        return Err(bad("output buffers do not match the frame count".into()));
    }
    model.check_coeffs(input.betas.width(), input.expression.width())?;
    if !matches!(input.transl, Coeffs::None) && input.transl.width() != 3 {
        return Err(bad("translation must have 3 components".into()));
    }
    for (what, c) in [("betas", input.betas), ("expression", input.expression), ("transl", input.transl)] {
        c.check_frames(what, n).map_err(bad)?;
    }
    Ok(n)
}

struct Block<'a> {
    model: &'a BodyModel,
    jb: &'a JointBlend,
    input: &'a ForwardInput<'a>,
    first: usize,
    frames: usize,
}

impl Block<'_> {
    fn fill_shaped(&self, verts: &mut [f32], shared: Option<&[f32]>) {
        let m = self.model;
        let v3 = m.v_template.len();
        verts.par_chunks_exact_mut(v3).enumerate().for_each(|(b, out)| {
            match shared {
                Some(s) => out.copy_from_slice(s),
                None => out.copy_from_slice(&m.v_template),
            }
            if shared.is_none() {
                let f = self.first + b;
                crate::model::add_blend(out, &m.shapedirs, self.input.betas.frame(f));
                crate::model::add_blend(out, &m.exprdirs, self.input.expression.frame(f));
            }
        });
    }

    fn rotations(&self, b: usize) -> &[Mat3] {
        let j = self.model.num_joints();
        let f = self.first + b;
        &self.input.rotmats[f * j..(f + 1) * j]
    }

    /// verts += pose_features · posedirs, one GEMM for the whole block.
    fn add_correctives(&self, verts: &mut [f32]) {
        let m = self.model;
        let p = m.num_pose_correctives();
        if !self.input.correctives || p == 0 {
            return;
        }
        let v3 = m.v_template.len();
        let mut pf = vec![0f32; self.frames * p];
        for (b, row) in pf.chunks_exact_mut(p).enumerate() {
            pose_features(self.rotations(b), row);
        }
        let (frames, out) = (self.frames, SendPtr(verts.as_mut_ptr()));
        (0..v3).step_by(GEMM_COLUMNS).collect::<Vec<_>>().into_par_iter().for_each(|c0| {
            let cols = GEMM_COLUMNS.min(v3 - c0);
            let out = out;
            if frames < SMALL_BATCH {
                // SAFETY: as below, this task touches only columns c0..c0+cols.
                unsafe { axpy_dispatch(&pf, p, &m.posedirs, v3, c0, cols, frames, out.0) };
                return;
            }
            // SAFETY: pf is frames×p, posedirs p×v3, verts frames×v3 (all row-major); this task
            // reads and writes only columns c0..c0+cols, disjoint from every other task.
            unsafe {
                matrixmultiply::sgemm(
                    frames, p, cols, 1.0,
                    pf.as_ptr(), p as isize, 1,
                    m.posedirs.as_ptr().add(c0), v3 as isize, 1,
                    1.0, out.0.add(c0), v3 as isize, 1,
                );
            }
        });
    }

    fn skin(&self, verts: &mut [f32], joints: &mut [f32]) {
        let m = self.model;
        let (v3, j) = (m.v_template.len(), m.num_joints());
        let frames = verts.par_chunks_exact_mut(v3).zip(joints.par_chunks_exact_mut(j * 3)).enumerate();
        frames.for_each_init(
            || (vec![0f32; j * 3], vec![[0f32; 12]; j]),
            |(rest, a), (b, (vb, jbuf))| {
                let f = self.first + b;
                self.jb.joints(self.input.betas.frame(f), self.input.expression.frame(f), rest);
                chain(&m.parents, self.rotations(b), rest, a, jbuf);
                let t = self.input.transl.frame(f);
                let t = if t.is_empty() { [0.0; 3] } else { [t[0], t[1], t[2]] };
                skin_frame(m, a, vb, t);
                jbuf.chunks_exact_mut(3).for_each(|p| (0..3).for_each(|c| p[c] += t[c]));
            },
        );
    }
}

/// Forward kinematics. Writes the skinning transforms A_j (3×4 row-major: the world transform G_j
/// with the rest-pose joint location removed) and the posed joint positions.
fn chain(parents: &[i32], rot: &[Mat3], rest: &[f32], a: &mut [[f32; 12]], posed: &mut [f32]) {
    let jpos = |ji: usize| [rest[ji * 3], rest[ji * 3 + 1], rest[ji * 3 + 2]];
    // First pass: a[j] = G_j (parents precede children).
    for ji in 0..parents.len() {
        let r = &rot[ji];
        let p = jpos(ji);
        a[ji] = if parents[ji] < 0 {
            [r[0], r[1], r[2], p[0], r[3], r[4], r[5], p[1], r[6], r[7], r[8], p[2]]
        } else {
            let pp = jpos(parents[ji] as usize);
            compose(&a[parents[ji] as usize], r, [p[0] - pp[0], p[1] - pp[1], p[2] - pp[2]])
        };
    }
    for ji in 0..parents.len() {
        let g = a[ji];
        posed[ji * 3..ji * 3 + 3].copy_from_slice(&[g[3], g[7], g[11]]);
        a[ji] = remove_rest(&g, jpos(ji));
    }
}

fn compose(p: &[f32; 12], r: &Mat3, t: [f32; 3]) -> [f32; 12] {
    let mut g = [0f32; 12];
    for i in 0..3 {
        for jj in 0..3 {
            g[i * 4 + jj] = (0..3).map(|k| p[i * 4 + k] * r[k * 3 + jj]).sum();
        }
        g[i * 4 + 3] = p[i * 4 + 3] + (0..3).map(|k| p[i * 4 + k] * t[k]).sum::<f32>();
    }
    g
}

fn remove_rest(g: &[f32; 12], jpos: [f32; 3]) -> [f32; 12] {
    let mut a = *g;
    for i in 0..3 {
        a[i * 4 + 3] -= (0..3).map(|k| g[i * 4 + k] * jpos[k]).sum::<f32>();
    }
    a
}

fn skin_frame(m: &BodyModel, a: &[[f32; 12]], verts: &mut [f32], t: [f32; 3]) {
    for (vi, p) in verts.chunks_exact_mut(3).enumerate() {
        let mut t_sum = [0f32; 12];
        for (ji, w) in m.weights.of(vi) {
            t_sum.iter_mut().zip(&a[ji]).for_each(|(s, x)| *s += w * x);
        }
        let v = [p[0], p[1], p[2]];
        for i in 0..3 {
            p[i] = t_sum[i * 4] * v[0] + t_sum[i * 4 + 1] * v[1] + t_sum[i * 4 + 2] * v[2] + t_sum[i * 4 + 3] + t[i];
        }
    }
}
