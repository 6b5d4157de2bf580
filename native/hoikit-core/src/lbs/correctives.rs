//! Pose correctives for a block of frames: `verts[frames, cols] += pf · posedirs[:, cols]`.
//!
//! Kernels, chosen per block: fewer than 8 frames stream posedirs once (axpy rows, bound by
//! memory bandwidth); otherwise AMX bf16x3 tiles when the CPU has them (see `amx`), else an
//! AVX-512 f32 GEMM on packed panels (`avx512`), else an f32 SGEMM (matrixmultiply, AVX2/FMA by
//! runtime dispatch).
use crate::model::BodyModel;
use std::sync::OnceLock;

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
use super::amx;
#[cfg(target_arch = "x86_64")]
use super::avx512;

/// Which corrective kernel batched calls may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// AMX bf16x3 where the CPU and OS allow it (relative error ~1e-6 of the corrective sum),
    /// else f32.
    Auto,
    /// Plain f32 everywhere (AVX-512 panels where the CPU has them).
    F32,
    /// Plain f32 through matrixmultiply only: the portable path, kept selectable for comparison.
    Sgemm,
}

impl Kernel {
    /// `HOIKIT_LBS_KERNEL=f32` selects plain f32, `=sgemm` the portable f32 path; anything else
    /// (or unset) is `Auto`.
    pub fn from_env() -> Self {
        match std::env::var("HOIKIT_LBS_KERNEL").as_deref() {
            Ok("f32") => Kernel::F32,
            Ok("sgemm") => Kernel::Sgemm,
            _ => Kernel::Auto,
        }
    }
}

pub fn kernel_name(kernel: Kernel) -> &'static str {
    if uses_amx(kernel) {
        "amx-bf16x3"
    } else if uses_avx512(kernel) {
        "f32-avx512"
    } else {
        "f32-sgemm"
    }
}

fn uses_avx512(kernel: Kernel) -> bool {
    #[cfg(target_arch = "x86_64")]
    if kernel != Kernel::Sgemm {
        return avx512::available();
    }
    let _ = kernel;
    false
}

fn uses_amx(kernel: Kernel) -> bool {
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    if kernel == Kernel::Auto {
        return amx::available();
    }
    let _ = kernel;
    false
}

/// posedirs in the layout of the kernel in use, built on first batched use (64 MB for SMPL-X,
/// ~0.05 s).
#[derive(Default)]
pub struct PackedCache {
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    amx: OnceLock<amx::PackedPosedirs>,
    #[cfg(target_arch = "x86_64")]
    avx512: OnceLock<avx512::PackedPanels>,
    #[cfg(not(target_arch = "x86_64"))]
    _none: OnceLock<()>,
}

/// Below this many frames a GEMM's packing costs more than it saves.
const SMALL_BATCH: usize = 8;
/// Columns per task: a multiple of 96 (whole vertices and whole 32-column AMX pairs). The AMX
/// chunk keeps one task's posedirs (~190 KB) and outputs in L2; the SGEMM one feeds
/// matrixmultiply wide enough panels.
const AMX_CHUNK: usize = 96;
const AVX512_CHUNK: usize = 192;
const F32_CHUNK: usize = 2016;

/// A raw pointer that may cross threads: each task writes a disjoint column range.
#[derive(Clone, Copy)]
pub struct SendPtr(pub *mut f32);
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

/// Columns c0..c1 of a frames × stride row-major buffer, owned by one task.
pub struct Columns {
    base: SendPtr,
    stride: usize,
    frames: usize,
    c0: usize,
    c1: usize,
}

impl Columns {
    /// # Safety
    /// `base` points to frames × stride floats, and no one else touches columns c0..c1 while
    /// this view lives.
    pub unsafe fn new(base: SendPtr, stride: usize, frames: usize, c0: usize, c1: usize) -> Self {
        Columns { base, stride, frames, c0, c1 }
    }

    /// # Safety
    /// At most one row slice of this view may be alive at a time.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn row(&self, b: usize) -> &mut [f32] {
        debug_assert!(b < self.frames);
        std::slice::from_raw_parts_mut(self.base.0.add(b * self.stride + self.c0), self.c1 - self.c0)
    }

    pub fn range(&self) -> std::ops::Range<usize> {
        self.c0..self.c1
    }

    /// self += coeffs · dirs[:, columns] (coeffs: frames rows from `rows_from`; dirs D × stride).
    pub fn add_product(&self, (coeffs, row_stride, width): (*const f32, usize, usize), dirs: &[f32]) {
        if width == 0 {
            return;
        }
        assert!(dirs.len() >= width * self.stride);
        // SAFETY: coeffs has `frames` rows of `width` (or one shared row, stride 0); dirs has at
        // least `width` rows of `stride`; this view owns its columns of the output.
        unsafe {
            matrixmultiply::sgemm(
                self.frames,
                width,
                self.c1 - self.c0,
                1.0,
                coeffs,
                row_stride as isize,
                1,
                dirs.as_ptr().add(self.c0),
                self.stride as isize,
                1,
                1.0,
                self.base.0.add(self.c0),
                self.stride as isize,
                1,
            );
        }
    }
}

enum Mode {
    None,
    Axpy,
    Sgemm,
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    Amx(amx::PackedFeatures),
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

pub struct Correctives<'a> {
    mode: Mode,
    pf: Vec<f32>,
    p: usize,
    posedirs: &'a [f32],
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    packed: Option<&'a amx::PackedPosedirs>,
    #[cfg(target_arch = "x86_64")]
    panels: Option<&'a avx512::PackedPanels>,
}

impl<'a> Correctives<'a> {
    pub fn prepare(model: &'a BodyModel, plan: &'a super::ForwardPlan, pf: Option<Vec<f32>>, frames: usize) -> Self {
        let p = model.num_pose_correctives();
        let mut c = Correctives {
            mode: Mode::None,
            pf: Vec::new(),
            p,
            posedirs: &model.posedirs,
            #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
            packed: None,
            #[cfg(target_arch = "x86_64")]
            panels: None,
        };
        let Some(pf) = pf else { return c };
        c.mode = if frames < SMALL_BATCH { Mode::Axpy } else { Mode::Sgemm };
        let v3 = model.v_template.len();
        #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
        if frames >= SMALL_BATCH && uses_amx(plan.kernel) {
            c.packed = Some(plan.packed.amx.get_or_init(|| amx::PackedPosedirs::new(&model.posedirs, p, v3)));
            c.mode = Mode::Amx(amx::PackedFeatures::new(&pf, frames, p));
        }
        #[cfg(target_arch = "x86_64")]
        if frames >= SMALL_BATCH && matches!(c.mode, Mode::Sgemm) && uses_avx512(plan.kernel) {
            c.panels = Some(plan.packed.avx512.get_or_init(|| avx512::PackedPanels::new(&model.posedirs, p, v3)));
            c.mode = Mode::Avx512;
        }
        let _ = (plan, v3);
        c.pf = pf;
        c
    }

    pub fn chunk_columns(&self) -> usize {
        match self.mode {
            #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
            Mode::Amx(_) => AMX_CHUNK,
            #[cfg(target_arch = "x86_64")]
            Mode::Avx512 => AVX512_CHUNK,
            _ => F32_CHUNK,
        }
    }

    pub fn add(&self, cols: &Columns) {
        let r = cols.range();
        // SAFETY (all arms): pf is frames × p, posedirs p × stride, and `cols` owns its columns.
        match &self.mode {
            Mode::None => {}
            Mode::Axpy => unsafe { self.axpy(cols, r.start, r.end) },
            Mode::Sgemm => unsafe { self.sgemm(cols) },
            #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
            Mode::Amx(features) => unsafe {
                let packed = self.packed.expect("packed posedirs");
                let done = amx::add_columns(features, packed, cols.base.0, cols.stride, r.start, r.end);
                self.axpy(cols, done, r.end);
            },
            #[cfg(target_arch = "x86_64")]
            Mode::Avx512 => unsafe {
                let panels = self.panels.expect("packed panels");
                let done = avx512::add_columns(&self.pf, cols.frames, panels, cols.base.0, cols.stride, r.start, r.end);
                self.axpy(cols, done, r.end);
            },
        }
    }

    /// Exact f32 row updates for columns c0..c1 (the small-batch kernel, and the last columns of
    /// the packed kernels).
    unsafe fn axpy(&self, cols: &Columns, c0: usize, c1: usize) {
        if c0 < c1 {
            axpy_dispatch(self, cols, c0..c1);
        }
    }

    unsafe fn sgemm(&self, cols: &Columns) {
        let (p, ld, c0) = (self.p, cols.stride, cols.c0);
        matrixmultiply::sgemm(
            cols.frames,
            p,
            cols.c1 - c0,
            1.0,
            self.pf.as_ptr(),
            p as isize,
            1,
            self.posedirs.as_ptr().add(c0),
            ld as isize,
            1,
            1.0,
            cols.base.0.add(c0),
            ld as isize,
            1,
        );
    }
}

/// cols[b, range] += Σ_p pf[b, p] · posedirs[p, range], row by row so each posedirs row segment
/// is read once from memory and reused from L1 for every frame. The sum starts from zero and is
/// added to the output once: it holds vertex positions (~1 m), and adding each of the 486 small
/// terms to them would round every one at that magnitude.
///
/// # Safety
/// `cols` owns its columns (see `Columns::new`), and `range` lies inside them.
#[inline(always)]
unsafe fn axpy_columns(c: &Correctives, cols: &Columns, range: std::ops::Range<usize>) {
    let (p, v3, width) = (c.p, cols.stride, range.len());
    let mut sum = vec![0f32; cols.frames * width];
    for pi in 0..p {
        let row = &c.posedirs[pi * v3 + range.start..][..width];
        for (b, acc) in sum.chunks_exact_mut(width).enumerate() {
            let w = c.pf[b * p + pi];
            if w != 0.0 {
                acc.iter_mut().zip(row).for_each(|(d, x)| *d += w * x);
            }
        }
    }
    for (b, acc) in sum.chunks_exact(width).enumerate() {
        let dst = std::slice::from_raw_parts_mut(cols.base.0.add(b * v3 + range.start), width);
        dst.iter_mut().zip(acc).for_each(|(d, x)| *d += x);
    }
}

/// Runs `axpy_columns` compiled for AVX2+FMA when the CPU has them (runtime check, so the
/// wheel stays portable), else the baseline build.
///
/// # Safety
/// As `axpy_columns`.
unsafe fn axpy_dispatch(c: &Correctives, cols: &Columns, range: std::ops::Range<usize>) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        return axpy_columns_avx2(c, cols, range);
    }
    axpy_columns(c, cols, range)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn axpy_columns_avx2(c: &Correctives, cols: &Columns, range: std::ops::Range<usize>) {
    axpy_columns(c, cols, range)
}
