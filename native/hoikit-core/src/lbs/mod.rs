//! Batched linear blend skinning (smplx `lbs`, official-models.md §7.2).
//!
//! Frames are processed in blocks of up to 128. Per block the skeleton is posed frame by frame;
//! then the vertex columns are split over threads, and each thread takes its columns through all
//! three stages while they are in cache: shaped template, pose correctives (one GEMM
//! `B×P · P×3V` per block, see `correctives`), skinning. Nothing is allocated per frame.
use crate::error::{ModelError, Result};
use crate::model::{BodyModel, SparseWeights};
use crate::rotation::{pose_features, Mat3};
use rayon::prelude::*;

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
mod amx;
#[cfg(target_arch = "x86_64")]
mod avx512;
mod correctives;
pub mod subset;

pub use correctives::Kernel;
use correctives::{Columns, Correctives, SendPtr};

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
    /// (row pointer, row stride, width) from frame `first` on: a stride of 0 repeats shared values.
    fn rows_from(&self, first: usize) -> (*const f32, usize, usize) {
        match *self {
            Coeffs::None => (std::ptr::null(), 0, 0),
            Coeffs::Shared(c) => (c.as_ptr(), 0, c.len()),
            Coeffs::PerFrame { data, width } => (data[first * width..].as_ptr(), width, width),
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

/// What the forward pass precomputes once per model: joint locations as a linear function of
/// the shape coefficients, and (lazily) posedirs laid out for the fastest corrective kernel.
/// A plan belongs to the model it was made from.
pub struct ForwardPlan {
    joints: JointBlend,
    kernel: Kernel,
    packed: correctives::PackedCache,
    shape: (usize, usize),
}

impl ForwardPlan {
    /// The fastest kernel this CPU has, unless `HOIKIT_LBS_KERNEL=f32` asks for plain f32.
    pub fn new(model: &BodyModel) -> Self {
        Self::with_kernel(model, Kernel::from_env())
    }

    pub fn with_kernel(model: &BodyModel, kernel: Kernel) -> Self {
        ForwardPlan {
            joints: JointBlend::new(model),
            kernel,
            packed: Default::default(),
            shape: (model.v_template.len(), model.num_pose_correctives()),
        }
    }

    /// The corrective kernel batched calls use ("amx-bf16x3", "f32-avx512" or "f32-sgemm").
    pub fn kernel_name(&self) -> &'static str {
        correctives::kernel_name(self.kernel)
    }
}

/// Joint locations as a linear function of the blend-shape coefficients, so per-frame shapes
/// cost J·3·S instead of a regression over all vertices.
struct JointBlend {
    template: Vec<f32>, // J × 3
    shape: Vec<f32>,    // S × J·3
    expr: Vec<f32>,     // E × J·3
}

impl JointBlend {
    fn new(model: &BodyModel) -> Self {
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

/// Frames per block: enough to amortise streaming posedirs (61 MB for SMPL-X) once per block.
const BLOCK_FRAMES: usize = 256;

/// Evaluates N frames. `verts_out` is N×V×3, `joints_out` N×J×3 (posed skeleton joints + transl).
pub fn forward(
    model: &BodyModel,
    plan: &ForwardPlan,
    input: &ForwardInput,
    verts_out: &mut [f32],
    joints_out: &mut [f32],
) -> Result<()> {
    let (v3, j) = (model.v_template.len(), model.num_joints());
    let n = check_input(model, input, verts_out.len(), joints_out.len())?;
    if plan.shape != (v3, model.num_pose_correctives()) {
        return Err(ModelError::invalid(model.name(), "forward plan was made for another model"));
    }
    if n == 0 {
        return Ok(());
    }
    let shared_shape = (!input.betas.is_per_frame() && !input.expression.is_per_frame())
        .then(|| model.shaped_vertices(input.betas.frame(0), input.expression.frame(0)))
        .transpose()?;
    let blocks = verts_out.chunks_mut(BLOCK_FRAMES * v3).zip(joints_out.chunks_mut(BLOCK_FRAMES * j * 3));
    for (blk, (verts, joints)) in blocks.enumerate() {
        let frames = verts.len() / v3;
        let block = Block { model, plan, input, first: blk * BLOCK_FRAMES, frames, shared: shared_shape.as_deref() };
        block.run(verts, joints);
    }
    Ok(())
}

fn check_input(model: &BodyModel, input: &ForwardInput, nv: usize, nj: usize) -> Result<usize> {
    let (v3, j) = (model.v_template.len(), model.num_joints());
    let bad = |m: String| ModelError::invalid(model.name(), m);
    if !input.rotmats.len().is_multiple_of(j) {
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
    plan: &'a ForwardPlan,
    input: &'a ForwardInput<'a>,
    first: usize,
    frames: usize,
    shared: Option<&'a [f32]>,
}

impl Block<'_> {
    fn run(&self, verts: &mut [f32], joints: &mut [f32]) {
        let transforms = self.pose_skeleton(joints);
        let correctives = Correctives::prepare(self.model, self.plan, self.pose_features(), self.frames);
        let v3 = self.model.v_template.len();
        let width = correctives.chunk_columns();
        let out = SendPtr(verts.as_mut_ptr());
        (0..v3.div_ceil(width)).into_par_iter().for_each(|chunk| {
            let c0 = chunk * width;
            // SAFETY: verts is frames × v3; each task owns the disjoint columns c0..c1.
            let cols = unsafe { Columns::new(out, v3, self.frames, c0, (c0 + width).min(v3)) };
            self.fill_shaped(&cols);
            correctives.add(&cols);
            self.skin(&cols, &transforms);
        });
    }

    fn rotations(&self, b: usize) -> &[Mat3] {
        let j = self.model.num_joints();
        let f = self.first + b;
        &self.input.rotmats[f * j..(f + 1) * j]
    }

    /// Skinning matrices (frames × J, translation included) and the posed joints (+ translation).
    fn pose_skeleton(&self, joints: &mut [f32]) -> Vec<SkinMatrix> {
        let (m, j) = (self.model, self.model.num_joints());
        let mut transforms = vec![[0f32; 16]; self.frames * j];
        let frames = transforms.par_chunks_exact_mut(j).zip(joints.par_chunks_exact_mut(j * 3)).enumerate();
        frames.for_each_init(
            || (vec![0f32; j * 3], vec![[0f32; 12]; j]),
            |(rest, a), (b, (out, jbuf))| {
                let f = self.first + b;
                self.plan.joints.joints(self.input.betas.frame(f), self.input.expression.frame(f), rest);
                chain(&m.parents, self.rotations(b), rest, a, jbuf);
                let t = self.translation(b);
                jbuf.chunks_exact_mut(3).for_each(|p| (0..3).for_each(|c| p[c] += t[c]));
                out.iter_mut().zip(a.iter()).for_each(|(o, a)| *o = skin_matrix(a, t));
            },
        );
        transforms
    }

    fn translation(&self, b: usize) -> [f32; 3] {
        let t = self.input.transl.frame(self.first + b);
        if t.is_empty() {
            [0.0; 3]
        } else {
            [t[0], t[1], t[2]]
        }
    }

    /// frames × P pose features, or None when correctives are off or the model has none.
    fn pose_features(&self) -> Option<Vec<f32>> {
        let p = self.model.num_pose_correctives();
        if !self.input.correctives || p == 0 {
            return None;
        }
        let mut pf = vec![0f32; self.frames * p];
        pf.chunks_exact_mut(p).enumerate().for_each(|(b, row)| pose_features(self.rotations(b), row));
        Some(pf)
    }

    /// The shaped template (shared or per frame) into this task's columns of every frame.
    fn fill_shaped(&self, cols: &Columns) {
        let m = self.model;
        let start = self.shared.unwrap_or(&m.v_template);
        for b in 0..self.frames {
            // SAFETY: this task owns these columns (see run).
            unsafe { cols.row(b) }.copy_from_slice(&start[cols.range()]);
        }
        if self.shared.is_none() {
            cols.add_product(self.input.betas.rows_from(self.first), &m.shapedirs);
            cols.add_product(self.input.expression.rows_from(self.first), &m.exprdirs);
        }
    }

    fn skin(&self, cols: &Columns, transforms: &[SkinMatrix]) {
        let j = self.model.num_joints();
        for b in 0..self.frames {
            // SAFETY: this task owns these columns (see run).
            let row = unsafe { cols.row(b) };
            skin_dispatch(&self.model.weights, &transforms[b * j..(b + 1) * j], row, cols.range().start / 3);
        }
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

/// A skinning transform in column-major 4×4 layout without the last row, padded to 16 lanes
/// ([col0 xyz _, col1 xyz _, col2 xyz _, translation xyz _]) so the weighted blend of transforms
/// is one 16-wide FMA per weight.
type SkinMatrix = [f32; 16];

/// From a 3×4 row-major A_j, with the frame's translation folded in.
fn skin_matrix(a: &[f32; 12], t: [f32; 3]) -> SkinMatrix {
    let mut m = [0f32; 16];
    for r in 0..3 {
        for c in 0..4 {
            m[c * 4 + r] = a[r * 4 + c];
        }
        m[12 + r] += t[r];
    }
    m
}

/// Skins `verts` (whole vertices, the first being vertex `first`) with the frame's matrices `a`.
/// The arithmetic of `skin_avx512`, lane for lane: a fused multiply-add per weight, then
/// (x·T₀ + y·T₁) + (z·T₂ + T₃). Every CPU gives the same bits, so a swap's physics verdicts (which
/// flip on sub-micron changes of a marginal grasp) do not depend on the farm node that ran it.
#[inline(always)]
fn skin_vertices(weights: &SparseWeights, a: &[SkinMatrix], verts: &mut [f32], first: usize) {
    for (i, p) in verts.chunks_exact_mut(3).enumerate() {
        let mut t = [0f32; 16];
        for (ji, w) in weights.of(first + i) {
            t.iter_mut().zip(&a[ji]).for_each(|(s, x)| *s = w.mul_add(*x, *s));
        }
        let (x, y, z) = (p[0], p[1], p[2]);
        for r in 0..3 {
            p[r] = (t[r] * x + t[4 + r] * y) + (t[8 + r] * z + t[12 + r]);
        }
    }
}

/// `skin_vertices` with AVX-512 or FMA when the CPU has them (runtime check; the same bits on each:
/// without FMA, `mul_add` is a correctly rounded software call).
fn skin_dispatch(weights: &SparseWeights, a: &[SkinMatrix], verts: &mut [f32], first: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512vl") {
            // SAFETY: the CPU has AVX-512F and VL.
            return unsafe { skin_avx512(weights, a, verts, first) };
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA.
            return unsafe { skin_fma(weights, a, verts, first) };
        }
    }
    skin_vertices(weights, a, verts, first)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn skin_fma(weights: &SparseWeights, a: &[SkinMatrix], verts: &mut [f32], first: usize) {
    skin_vertices(weights, a, verts, first)
}

/// Per vertex: T = Σ w·A_j as one 16-lane FMA per weight, then T·[x y z 1] as a lane-wise
/// product of T with [x x x x y y y y z z z z 1 1 1 1] summed over the four column groups.
/// Vertex i+1 is loaded before vertex i is stored with a 16-byte store (its 4th lane lands on
/// x of i+1, rewritten next): masked 12-byte stores followed by overlapping loads would stall
/// store forwarding on every vertex.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl")]
unsafe fn skin_avx512(weights: &SparseWeights, a: &[SkinMatrix], verts: &mut [f32], first: usize) {
    use std::arch::x86_64::*;
    let count = verts.len() / 3;
    if count == 0 {
        return;
    }
    let spread = _mm512_setr_epi32(0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3);
    let (xyz, one) = (0b0111 as __mmask8, _mm_set1_ps(1.0));
    let base = verts.as_mut_ptr();
    let load = |i: usize| {
        if i + 1 < count {
            _mm_blend_ps::<0b1000>(_mm_loadu_ps(base.add(3 * i)), one)
        } else {
            _mm_mask_loadu_ps(one, xyz, base.add(3 * i)) // the last vertex: stay inside the slice
        }
    };
    let offsets = &weights.offsets[first..=first + count];
    let mut v = load(0);
    for i in 0..count {
        let (lo, hi) = (offsets[i] as usize, offsets[i + 1] as usize);
        let mut t = _mm512_setzero_ps();
        for (&ji, &w) in weights.joints[lo..hi].iter().zip(&weights.weights[lo..hi]) {
            t = _mm512_fmadd_ps(_mm512_set1_ps(w), _mm512_loadu_ps(a[ji as usize].as_ptr()), t);
        }
        let prod = _mm512_mul_ps(t, _mm512_permutexvar_ps(spread, _mm512_castps128_ps512(v)));
        let s01 = _mm_add_ps(_mm512_extractf32x4_ps::<0>(prod), _mm512_extractf32x4_ps::<1>(prod));
        let s23 = _mm_add_ps(_mm512_extractf32x4_ps::<2>(prod), _mm512_extractf32x4_ps::<3>(prod));
        let out = _mm_add_ps(s01, s23);
        if i + 1 < count {
            v = load(i + 1);
            _mm_storeu_ps(base.add(3 * i), out);
        } else {
            _mm_mask_storeu_ps(base.add(3 * i), xyz, out);
        }
    }
}

#[cfg(test)]
pub(crate) mod tests;
