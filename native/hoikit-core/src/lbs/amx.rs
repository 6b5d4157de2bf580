//! Pose correctives on Intel AMX (Sapphire Rapids and later) as a "bf16x3" product.
//!
//! Each f32 operand is split into two bf16 halves, x = hi + lo (hi rounded to nearest, lo the
//! rounded remainder), and the product is hi·hi + hi·lo + lo·hi with f32 accumulation: about 16
//! mantissa bits per operand instead of f32's 24, a relative error near 1e-6 of Σ|terms| (measured
//! in the tests), at roughly 2–3× the speed of an AVX-512 f32 GEMM. Tiles are 16 frames × 32
//! columns; K (the 486 correctives) is padded with zeros to whole 32-wide steps.
//!
//! Linux only: a process must ask the kernel for the AMX tile state (`arch_prctl`) first.
use rayon::prelude::*;
use std::arch::asm;
use std::sync::OnceLock;

/// K per tile step (32 bf16 = one 64-byte tile row).
const K_STEP: usize = 32;
/// u16 elements in one 16 × 64-byte tile.
const TILE: usize = 512;
pub const ROWS: usize = 16;
/// Columns per kernel call: two 16-column accumulator tiles.
pub const PAIR: usize = 32;

/// Whether the CPU has AMX-TILE + AMX-BF16 and the kernel granted this process the tile state.
pub fn available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| cpu_has_amx_bf16() && request_tile_permission())
}

fn cpu_has_amx_bf16() -> bool {
    use std::arch::x86_64::{__cpuid, __cpuid_count};
    // Leaf 7 is read only when the CPU reports it.
    if __cpuid(0).eax < 7 {
        return false;
    }
    let edx = __cpuid_count(7, 0).edx;
    edx & (1 << 22) != 0 && edx & (1 << 24) != 0
}

fn request_tile_permission() -> bool {
    const ARCH_GET_XCOMP_PERM: libc::c_long = 0x1022;
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    let mut granted: u64 = 0;
    // SAFETY: arch_prctl with these codes only changes this process's xsave permissions (kernels
    // before 5.16 answer EINVAL, and we fall back to f32).
    unsafe {
        libc::syscall(libc::SYS_arch_prctl, ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA) == 0
            && libc::syscall(libc::SYS_arch_prctl, ARCH_GET_XCOMP_PERM, &mut granted as *mut u64) == 0
            && granted & (1 << XFEATURE_XTILEDATA) != 0
    }
}

fn bf16_round(x: f32) -> u16 {
    if x.is_nan() {
        return 0x7fc0;
    }
    let b = x.to_bits();
    (b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16) as u16
}

fn bf16_value(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// x = hi + lo as two bf16 values.
fn split(x: f32) -> (u16, u16) {
    let hi = bf16_round(x);
    (hi, bf16_round(x - bf16_value(hi)))
}

/// One 64-byte line. Tile rows must be 64-byte aligned: unaligned tile loads measured 5× slower.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Line([u16; 32]);

/// A zeroed, 64-byte aligned u16 buffer.
struct Aligned(Vec<Line>);

impl Aligned {
    fn zeroed(len: usize) -> Self {
        Aligned(vec![Line([0; 32]); len.div_ceil(32)])
    }
    fn as_mut_slice(&mut self) -> &mut [u16] {
        // SAFETY: Line is 32 plain u16 with no padding.
        unsafe { std::slice::from_raw_parts_mut(self.0.as_mut_ptr().cast(), self.0.len() * 32) }
    }
    fn as_ptr(&self) -> *const u16 {
        self.0.as_ptr().cast()
    }
}

/// posedirs (K × N, row-major) split and laid out for the tile loads: per 32-column pair and
/// K step, four tiles [hi cols 0–15, hi cols 16–31, lo 0–15, lo 16–31], each 16 rows of
/// (k even, k odd) pairs per column (AMX's VNNI layout). Columns past the last full pair are not
/// packed; the caller adds them in f32.
pub struct PackedPosedirs {
    data: Aligned,
    k_steps: usize,
    pairs: usize,
}

impl PackedPosedirs {
    pub fn new(posedirs: &[f32], k: usize, n: usize) -> Self {
        let (k_steps, pairs) = (k.div_ceil(K_STEP), n / PAIR);
        let mut data = Aligned::zeroed(pairs * k_steps * 4 * TILE);
        data.as_mut_slice().par_chunks_exact_mut(k_steps * 4 * TILE).enumerate().for_each(|(pair, out)| {
            for (step, tiles) in out.chunks_exact_mut(4 * TILE).enumerate() {
                pack_b_step(posedirs, k, n, pair * PAIR, step * K_STEP, tiles);
            }
        });
        PackedPosedirs { data, k_steps, pairs }
    }
}

fn pack_b_step(p: &[f32], k: usize, n: usize, c0: usize, k0: usize, tiles: &mut [u16]) {
    for r in 0..ROWS {
        for c in 0..PAIR {
            for e in 0..2 {
                let kk = k0 + 2 * r + e;
                let (hi, lo) = if kk < k { split(p[kk * n + c0 + c]) } else { (0, 0) };
                let at = (c / 16) * TILE + r * 32 + (c % 16) * 2 + e;
                tiles[at] = hi;
                tiles[2 * TILE + at] = lo;
            }
        }
    }
}

/// Pose features (frames × K) split the same way: per 16-frame row tile and K step, a hi tile
/// and a lo tile. Frames past the last full tile are zero rows.
pub struct PackedFeatures {
    data: Aligned,
    k_steps: usize,
    frames: usize,
}

impl PackedFeatures {
    pub fn new(pf: &[f32], frames: usize, k: usize) -> Self {
        let k_steps = k.div_ceil(K_STEP);
        let mut data = Aligned::zeroed(frames.div_ceil(ROWS) * k_steps * 2 * TILE);
        for (i, tiles) in data.as_mut_slice().chunks_exact_mut(2 * TILE).enumerate() {
            let (row_tile, step) = (i / k_steps, i % k_steps);
            for r in 0..ROWS.min(frames.saturating_sub(row_tile * ROWS)) {
                let row = &pf[(row_tile * ROWS + r) * k..][..k];
                for c in 0..K_STEP.min(k.saturating_sub(step * K_STEP)) {
                    let (hi, lo) = split(row[step * K_STEP + c]);
                    tiles[r * 32 + c] = hi;
                    tiles[TILE + r * 32 + c] = lo;
                }
            }
        }
        PackedFeatures { data, k_steps, frames }
    }
}

#[repr(C, align(64))]
struct TileConfig([u8; 64]);

/// Every tile 16 rows × 64 bytes (palette 1).
unsafe fn load_tile_config() {
    let mut cfg = TileConfig([0; 64]);
    cfg.0[0] = 1;
    for t in 0..8 {
        cfg.0[16 + 2 * t] = 64;
        cfg.0[48 + t] = ROWS as u8;
    }
    asm!("ldtilecfg [{}]", in(reg) cfg.0.as_ptr(), options(nostack, readonly));
}

/// out[frames, c0..c1] += features · posedirs for the whole pairs in c0..c1 (c0 a multiple of
/// 32); returns the first column it did not handle.
///
/// # Safety
/// `available()` must be true; `out` points to frames × `ldc` floats, and no other thread touches
/// columns c0..c1 meanwhile.
pub unsafe fn add_columns(
    a: &PackedFeatures,
    b: &PackedPosedirs,
    out: *mut f32,
    ldc: usize,
    c0: usize,
    c1: usize,
) -> usize {
    debug_assert!(c0.is_multiple_of(PAIR) && a.k_steps == b.k_steps);
    let pairs = c0 / PAIR..(c1 / PAIR).min(b.pairs);
    load_tile_config();
    let full_tiles = a.frames / ROWS;
    let a_tiles = |row_tile: usize| a.data.as_ptr().add(row_tile * a.k_steps * 2 * TILE);
    let mut sum = Sums([0.0; 2 * ROWS * PAIR]);
    let mut row_tile = 0;
    while row_tile < a.frames.div_ceil(ROWS) {
        let rows = ROWS.min(a.frames - row_tile * ROWS);
        let two = row_tile + 1 < full_tiles;
        for pair in pairs.clone() {
            let b_tiles = b.data.as_ptr().add(pair * b.k_steps * 4 * TILE);
            let c = out.add(row_tile * ROWS * ldc + pair * PAIR);
            if two {
                // The first pass over a pair streams its posedirs from memory: fetch the next
                // pair's meanwhile.
                let next = if row_tile == 0 && pair + 1 < b.pairs {
                    b_tiles.add(b.k_steps * 4 * TILE)
                } else {
                    std::ptr::null()
                };
                tile_quad(a_tiles(row_tile), a_tiles(row_tile + 1), b_tiles, a.k_steps, &mut sum, next);
                add_rows(&sum, 2 * ROWS, c, ldc);
            } else {
                tile_pair(a_tiles(row_tile), b_tiles, a.k_steps, &mut sum);
                add_rows(&sum, rows, c, ldc); // a last tile of fewer frames adds only its rows
            }
        }
        row_tile += if two { 2 } else { 1 };
    }
    asm!("tilerelease", options(nostack, nomem));
    pairs.end.max(pairs.start) * PAIR
}

/// Prefetches one K step of a pair (4 tiles, 64 lines) into L2.
#[inline(always)]
unsafe fn prefetch_tiles(p: *const u16) {
    use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T1};
    for line in 0..4 * TILE / 32 {
        _mm_prefetch::<_MM_HINT_T1>(p.add(line * 32).cast());
    }
}

/// Products of up to 2 × 2 tiles (32 frames × 32 columns), summed from zero in aligned memory
/// and then added to the output: the output rows are rarely 64-byte aligned (slow tile stores),
/// and accumulating onto vertex positions (~1 m) would round every product at that magnitude.
#[repr(C, align(64))]
struct Sums([f32; 2 * ROWS * PAIR]);

unsafe fn add_rows(sum: &Sums, rows: usize, c: *mut f32, ldc: usize) {
    for (r, row) in sum.0.chunks_exact(PAIR).take(rows).enumerate() {
        std::slice::from_raw_parts_mut(c.add(r * ldc), PAIR).iter_mut().zip(row).for_each(|(o, x)| *o += x);
    }
}


/// sum (32 × 32) = A·B over all K steps, bf16x3: two row tiles
/// (`a0`, `a1`) × two column tiles. Tile loads, not the products, bound AMX here (~3 times a
/// product's time each), so this 2 × 2 blocking loads 10 tiles per 12 products instead of 6 per
/// 6. tmm0–3: C; tmm4/5: A of the two row tiles (hi, then lo); tmm6/7: B of the two column
/// tiles (hi, lo, then hi again).
#[inline(always)]
unsafe fn tile_quad(a0: *const u16, a1: *const u16, b: *const u16, k_steps: usize, sum: &mut Sums, next_b: *const u16) {
    let tile_stride = 64usize;
    asm!("tilezero tmm0", "tilezero tmm1", "tilezero tmm2", "tilezero tmm3", options(nostack, nomem));
    for step in 0..k_steps {
        let (p0, p1, bp) = (a0.add(step * 2 * TILE), a1.add(step * 2 * TILE), b.add(step * 4 * TILE));
        if !next_b.is_null() {
            prefetch_tiles(next_b.add(step * 4 * TILE));
        }
        asm!(
            "tileloadd tmm4, [{ah0} + {s}*1]",
            "tileloadd tmm6, [{bh0} + {s}*1]",
            "tileloadd tmm7, [{bh1} + {s}*1]",
            "tileloadd tmm5, [{ah1} + {s}*1]",
            "tdpbf16ps tmm0, tmm4, tmm6",
            "tdpbf16ps tmm1, tmm4, tmm7",
            "tdpbf16ps tmm2, tmm5, tmm6",
            "tdpbf16ps tmm3, tmm5, tmm7",
            "tileloadd tmm6, [{bl0} + {s}*1]",
            "tileloadd tmm7, [{bl1} + {s}*1]",
            "tdpbf16ps tmm0, tmm4, tmm6",
            "tdpbf16ps tmm1, tmm4, tmm7",
            "tdpbf16ps tmm2, tmm5, tmm6",
            "tdpbf16ps tmm3, tmm5, tmm7",
            "tileloadd tmm4, [{al0} + {s}*1]",
            "tileloadd tmm6, [{bh0} + {s}*1]",
            "tileloadd tmm7, [{bh1} + {s}*1]",
            "tileloadd tmm5, [{al1} + {s}*1]",
            "tdpbf16ps tmm0, tmm4, tmm6",
            "tdpbf16ps tmm1, tmm4, tmm7",
            "tdpbf16ps tmm2, tmm5, tmm6",
            "tdpbf16ps tmm3, tmm5, tmm7",
            ah0 = in(reg) p0, al0 = in(reg) p0.add(TILE), ah1 = in(reg) p1, al1 = in(reg) p1.add(TILE),
            bh0 = in(reg) bp, bh1 = in(reg) bp.add(TILE), bl0 = in(reg) bp.add(2 * TILE), bl1 = in(reg) bp.add(3 * TILE),
            s = in(reg) tile_stride,
            options(nostack, readonly),
        );
    }
    let t = sum.0.as_mut_ptr();
    asm!("tilestored [{c} + {s}*1], tmm0", "tilestored [{c1} + {s}*1], tmm1",
        "tilestored [{c2} + {s}*1], tmm2", "tilestored [{c3} + {s}*1], tmm3",
        c = in(reg) t, c1 = in(reg) t.add(16), c2 = in(reg) t.add(ROWS * PAIR), c3 = in(reg) t.add(ROWS * PAIR + 16),
        s = in(reg) PAIR * 4, options(nostack));
}

/// sum (first 16 × 32) = A·B over all K steps, bf16x3.
/// tmm0/1: C halves; tmm2/3: A hi/lo; tmm4/5: B hi halves; tmm6/7: B lo halves.
#[inline(always)]
unsafe fn tile_pair(a: *const u16, b: *const u16, k_steps: usize, sum: &mut Sums) {
    let tile_stride = 64usize;
    asm!("tilezero tmm0", "tilezero tmm1", options(nostack, nomem));
    for step in 0..k_steps {
        let (ap, bp) = (a.add(step * 2 * TILE), b.add(step * 4 * TILE));
        asm!(
            "tileloadd tmm2, [{ah} + {s}*1]",
            "tileloadd tmm4, [{bh0} + {s}*1]",
            "tdpbf16ps tmm0, tmm2, tmm4",
            "tileloadd tmm5, [{bh1} + {s}*1]",
            "tdpbf16ps tmm1, tmm2, tmm5",
            "tileloadd tmm3, [{al} + {s}*1]",
            "tdpbf16ps tmm0, tmm3, tmm4",
            "tdpbf16ps tmm1, tmm3, tmm5",
            "tileloadd tmm6, [{bl0} + {s}*1]",
            "tdpbf16ps tmm0, tmm2, tmm6",
            "tileloadd tmm7, [{bl1} + {s}*1]",
            "tdpbf16ps tmm1, tmm2, tmm7",
            ah = in(reg) ap, al = in(reg) ap.add(TILE),
            bh0 = in(reg) bp, bh1 = in(reg) bp.add(TILE),
            bl0 = in(reg) bp.add(2 * TILE), bl1 = in(reg) bp.add(3 * TILE),
            s = in(reg) tile_stride,
            options(nostack, readonly),
        );
    }
    let t = sum.0.as_mut_ptr();
    asm!("tilestored [{c} + {s}*1], tmm0", "tilestored [{c1} + {s}*1], tmm1",
        c = in(reg) t, c1 = in(reg) t.add(16), s = in(reg) PAIR * 4, options(nostack));
}
