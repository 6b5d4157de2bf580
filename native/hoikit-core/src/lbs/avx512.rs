//! Pose correctives as an f32 GEMM on AVX-512 (CPUs without AMX, or when f32 is asked for).
//!
//! posedirs is packed once into 48-column panels (K rows × 3 vectors each, 64-byte aligned); a
//! tile of up to 8 frames × 48 columns keeps its 24 accumulators in registers through all of K:
//! per K step 3 panel loads and 8 broadcasts feed 24 FMAs. Same products as the plain f32 path,
//! summed in another order.
use rayon::prelude::*;
use std::arch::x86_64::*;

/// Columns per panel: three 16-lane vectors.
pub const PANEL: usize = 48;
const ROWS: usize = 8;

pub fn available() -> bool {
    std::is_x86_feature_detected!("avx512f")
}

#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Line([f32; 16]);

/// posedirs (K × N) as panels: panel p holds columns 48p..48p+48, K rows of 48 floats. Columns
/// past the last full panel are not packed; the caller adds them.
pub struct PackedPanels {
    data: Vec<Line>,
    k: usize,
    panels: usize,
}

impl PackedPanels {
    pub fn new(posedirs: &[f32], k: usize, n: usize) -> Self {
        let panels = n / PANEL;
        let mut data = vec![Line([0.0; 16]); panels * k * 3];
        data.par_chunks_exact_mut(k * 3).enumerate().for_each(|(p, panel)| {
            for (kk, row) in panel.chunks_exact_mut(3).enumerate() {
                for (v, line) in row.iter_mut().enumerate() {
                    line.0.copy_from_slice(&posedirs[kk * n + p * PANEL + v * 16..][..16]);
                }
            }
        });
        PackedPanels { data, k, panels }
    }

    fn panel(&self, p: usize) -> *const f32 {
        self.data[p * self.k * 3..].as_ptr().cast()
    }
}

/// out[frames, c0..c1] += pf · posedirs for the whole panels in c0..c1 (c0 a multiple of 48);
/// returns the first column it did not handle.
///
/// # Safety
/// `available()` must be true; `pf` is frames × k; `out` points to frames × `ldc` floats and no
/// other thread touches columns c0..c1 meanwhile.
pub unsafe fn add_columns(pf: &[f32], frames: usize, b: &PackedPanels, out: *mut f32, ldc: usize, c0: usize, c1: usize) -> usize {
    debug_assert!(c0.is_multiple_of(PANEL) && pf.len() == frames * b.k);
    let panels = c0 / PANEL..(c1 / PANEL).min(b.panels);
    for row in (0..frames).step_by(ROWS) {
        let a = pf[row * b.k..].as_ptr();
        for p in panels.clone() {
            let c = out.add(row * ldc + p * PANEL);
            match frames - row {
                1 => tile::<1>(a, b.panel(p), b.k, c, ldc),
                2 => tile::<2>(a, b.panel(p), b.k, c, ldc),
                3 => tile::<3>(a, b.panel(p), b.k, c, ldc),
                4 => tile::<4>(a, b.panel(p), b.k, c, ldc),
                5 => tile::<5>(a, b.panel(p), b.k, c, ldc),
                6 => tile::<6>(a, b.panel(p), b.k, c, ldc),
                7 => tile::<7>(a, b.panel(p), b.k, c, ldc),
                _ => tile::<ROWS>(a, b.panel(p), b.k, c, ldc),
            }
        }
    }
    panels.end.max(panels.start) * PANEL
}

/// C (R rows × 48, row stride `ldc`) += A (R rows of `k`, contiguous) · panel (k × 48). The
/// products are summed from zero and added to C once: C holds vertex positions (~1 m), and
/// summing 486 millimetre terms onto them would round each at C's magnitude (3.5e-6 m measured).
#[target_feature(enable = "avx512f")]
unsafe fn tile<const R: usize>(a: *const f32, panel: *const f32, k: usize, c: *mut f32, ldc: usize) {
    let mut acc = [[_mm512_setzero_ps(); 3]; R];
    for kk in 0..k {
        let p = panel.add(kk * PANEL);
        let bv = [_mm512_load_ps(p), _mm512_load_ps(p.add(16)), _mm512_load_ps(p.add(32))];
        for (r, row) in acc.iter_mut().enumerate() {
            let w = _mm512_set1_ps(*a.add(r * k + kk));
            for (x, b) in row.iter_mut().zip(bv) {
                *x = _mm512_fmadd_ps(w, b, *x);
            }
        }
    }
    for (r, row) in acc.iter().enumerate() {
        for (v, x) in row.iter().enumerate() {
            let at = c.add(r * ldc + 16 * v);
            _mm512_storeu_ps(at, _mm512_add_ps(_mm512_loadu_ps(at), *x));
        }
    }
}
