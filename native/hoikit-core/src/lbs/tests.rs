//! The corrective kernels against each other and against f64 products. End-to-end accuracy
//! against an independent numpy smplx lives in tests/test_lbs*.py.
use super::*;
use crate::model::{ModelKind, SparseRegressor, SparseWeights};
use crate::rotation::aa_to_mat;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32 - 0.5
    }
    fn fill(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| self.next() * scale).collect()
    }
}

/// A chain of `j` joints over `v` vertices, each weighted to two neighbouring joints, with
/// random shape directions and correctives of a few centimetres.
fn synthetic_model(v: usize, j: usize, rng: &mut Rng) -> BodyModel {
    let v3 = v * 3;
    let mut dense = vec![0f32; v * j];
    for vi in 0..v {
        let a = vi * j / v;
        let w = rng.next() + 0.5;
        dense[vi * j + a] = w;
        dense[vi * j + (a + 1) % j] += 1.0 - w;
    }
    let reg: Vec<f32> =
        (0..j * v).map(|i| if i % v / (v / j).max(1) == i / v { 1.0 / (v / j) as f32 } else { 0.0 }).collect();
    BodyModel {
        kind: ModelKind::Generic,
        source: None,
        joint_names: (0..j).map(|i| format!("j{i}")).collect(),
        parents: (0..j as i32).map(|i| i - 1).collect(),
        v_template: rng.fill(v3, 1.0),
        faces: Vec::new(),
        shapedirs: rng.fill(4 * v3, 0.02),
        num_betas: 4,
        exprdirs: Vec::new(),
        num_expression: 0,
        posedirs: rng.fill(9 * (j - 1) * v3, 0.02),
        j_regressor: SparseRegressor::from_dense(&reg, j, v),
        weights: SparseWeights::from_dense(&dense, v, j),
        hand_left: None,
        hand_right: None,
    }
}

/// The synthetic model other modules' tests use (a 6-joint chain over 60 vertices).
pub(crate) fn test_model() -> BodyModel {
    synthetic_model(60, 6, &mut Rng(42))
}

/// One frame through the batched forward pass: N·V·3 vertices.
pub(crate) fn run_frames(model: &BodyModel, rot: &[Mat3], betas: &[f32], transl: &[f32]) -> Vec<f32> {
    run(model, &ForwardPlan::new(model), rot, betas, transl)
}

/// Posed joints (+ transl) of frames given as axis-angle: N·J·3.
pub(crate) fn run_joints(model: &BodyModel, aa: &[[f32; 3]], betas: &[f32], transl: &[[f32; 3]]) -> Vec<f32> {
    let rot: Vec<Mat3> = aa.iter().map(|a| aa_to_mat(*a)).collect();
    let n = transl.len();
    let t: Vec<f32> = transl.iter().flatten().copied().collect();
    let input = ForwardInput {
        rotmats: &rot,
        betas: Coeffs::Shared(betas),
        expression: Coeffs::None,
        transl: Coeffs::PerFrame { data: &t, width: 3 },
        correctives: true,
    };
    let (mut v, mut jo) = (vec![0f32; n * model.v_template.len()], vec![0f32; n * model.num_joints() * 3]);
    forward(model, &ForwardPlan::new(model), &input, &mut v, &mut jo).unwrap();
    jo
}

fn run(model: &BodyModel, plan: &ForwardPlan, rot: &[Mat3], betas: &[f32], transl: &[f32]) -> Vec<f32> {
    let n = rot.len() / model.num_joints();
    let input = ForwardInput {
        rotmats: rot,
        betas: Coeffs::PerFrame { data: betas, width: 4 },
        expression: Coeffs::None,
        transl: Coeffs::PerFrame { data: transl, width: 3 },
        correctives: true,
    };
    let (mut v, mut jo) = (vec![0f32; n * model.v_template.len()], vec![0f32; n * model.num_joints() * 3]);
    forward(model, plan, &input, &mut v, &mut jo).unwrap();
    v
}

fn random_frames(model: &BodyModel, n: usize, rng: &mut Rng) -> (Vec<Mat3>, Vec<f32>, Vec<f32>) {
    let rot = (0..n * model.num_joints())
        .map(|_| aa_to_mat([rng.next() * 1.6, rng.next() * 1.6, rng.next() * 1.6]))
        .collect();
    (rot, rng.fill(n * 4, 2.0), rng.fill(n * 3, 1.0))
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn batched_frames_match_frames_posed_alone() {
    let mut rng = Rng(7);
    let model = synthetic_model(500, 8, &mut rng);
    let (rot, betas, transl) = random_frames(&model, 20, &mut rng);
    let plan = ForwardPlan::with_kernel(&model, Kernel::F32);
    let batch = run(&model, &plan, &rot, &betas, &transl);
    let (v3, j) = (model.v_template.len(), model.num_joints());
    for f in [0, 7, 19] {
        let alone = run(&model, &plan, &rot[f * j..(f + 1) * j], &betas[f * 4..f * 4 + 4], &transl[f * 3..f * 3 + 3]);
        assert!(max_diff(&alone, &batch[f * v3..(f + 1) * v3]) < 2e-6, "frame {f}");
    }
}

#[test]
fn every_kernel_matches_the_portable_sgemm_across_block_and_tile_edges() {
    let mut rng = Rng(11);
    let model = synthetic_model(700, 10, &mut rng);
    let reference = ForwardPlan::with_kernel(&model, Kernel::Sgemm);
    assert_eq!(reference.kernel_name(), "f32-sgemm");
    for kernel in [Kernel::Auto, Kernel::F32] {
        let plan = ForwardPlan::with_kernel(&model, kernel);
        println!("{kernel:?}: {}", plan.kernel_name());
        for n in [1, 7, 8, 9, 17, 260] {
            let (rot, betas, transl) = random_frames(&model, n, &mut rng);
            let d = max_diff(&run(&model, &reference, &rot, &betas, &transl), &run(&model, &plan, &rot, &betas, &transl));
            assert!(d < 1e-6, "{kernel:?}, {n} frames: kernels differ by {d} m");
        }
    }
}

#[test]
fn plan_for_another_model_is_an_error() {
    let mut rng = Rng(3);
    let (a, b) = (synthetic_model(300, 4, &mut rng), synthetic_model(310, 4, &mut rng));
    let (rot, betas, transl) = random_frames(&a, 2, &mut rng);
    let input = ForwardInput {
        rotmats: &rot,
        betas: Coeffs::PerFrame { data: &betas, width: 4 },
        expression: Coeffs::None,
        transl: Coeffs::PerFrame { data: &transl, width: 3 },
        correctives: true,
    };
    let (mut v, mut jo) = (vec![0f32; 2 * 900], vec![0f32; 2 * 12]);
    let err = forward(&a, &ForwardPlan::new(&b), &input, &mut v, &mut jo).unwrap_err();
    assert!(err.to_string().contains("another model"), "{err}");
}

/// The skinning kernels give the same bits (a result must not depend on the CPU it ran on), and
/// the portable one is the published LBS sum to f32 rounding. Up to eight weights a vertex, as
/// MakeHuman's and SMPL-X's skins have.
#[test]
fn skinning_gives_the_same_bits_on_every_cpu() {
    let (v, j, mut rng) = (1001, 9, Rng(17));
    let dense: Vec<f32> = (0..v * j).map(|i| if (i * 7 + i / j) % 3 == 0 { rng.next() + 0.6 } else { 0.0 }).collect();
    let weights = SparseWeights::from_dense(&dense, v, j);
    let a: Vec<SkinMatrix> = (0..j)
        .map(|_| {
            let m: [f32; 12] = rng.fill(12, 2.0).try_into().unwrap();
            skin_matrix(&m, [rng.next(), rng.next(), rng.next()])
        })
        .collect();
    let rest = rng.fill(3 * v, 1.5);
    let mut portable = rest.clone();
    skin_vertices(&weights, &a, &mut portable, 0);
    for (i, p) in portable.chunks_exact(3).enumerate() {
        for r in 0..3 {
            let row = |c: usize| weights.of(i).map(|(ji, w)| w as f64 * a[ji][c * 4 + r] as f64).sum::<f64>();
            let want = (0..3).map(|c| row(c) * rest[3 * i + c] as f64).sum::<f64>() + row(3);
            assert!((p[r] as f64 - want).abs() < 1e-5, "vertex {i}: {} vs {want}", p[r]);
        }
    }
    let mut dispatched = rest.clone();
    skin_dispatch(&weights, &a, &mut dispatched, 0);
    assert_eq!(dispatched.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), portable.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
    #[cfg(target_arch = "x86_64")]
    {
        let same = |out: &[f32]| out.iter().zip(&portable).all(|(x, y)| x.to_bits() == y.to_bits());
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            let mut out = rest.clone();
            // SAFETY: the CPU has AVX2 and FMA.
            unsafe { skin_fma(&weights, &a, &mut out, 0) };
            assert!(same(&out), "the FMA kernel differs from the portable one");
        }
        if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512vl") {
            let mut out = rest.clone();
            // SAFETY: the CPU has AVX-512F and VL.
            unsafe { skin_avx512(&weights, &a, &mut out, 0) };
            assert!(same(&out), "the AVX-512 kernel differs from the portable one");
        } else {
            eprintln!("AVX-512 kernel not compared: this CPU has none");
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[test]
fn avx512_panels_match_f64_products() {
    if !avx512::available() {
        eprintln!("skipped: this CPU has no AVX-512 (the portable SGEMM is used)");
        return;
    }
    let mut rng = Rng(9);
    for (frames, k, n) in [(8, 486, 1000), (13, 63, 500), (3, 9, 100), (20, 33, 47)] {
        let (pf, p) = (rng.fill(frames * k, 4.0), rng.fill(k * n, 0.05));
        let mut out = rng.fill(frames * n, 1.0);
        let init = out.clone();
        let panels = avx512::PackedPanels::new(&p, k, n);
        // SAFETY: AVX-512 is available and `out` is frames × n, used by this thread only.
        let done = unsafe { avx512::add_columns(&pf, frames, &panels, out.as_mut_ptr(), n, 0, n) };
        assert_eq!(done, n / 48 * 48);
        for f in 0..frames {
            for c in 0..n {
                let sum: f64 = (0..k).map(|i| pf[f * k + i] as f64 * p[i * n + c] as f64).sum();
                let got = out[f * n + c] as f64 - init[f * n + c] as f64;
                let want = if c < done { sum } else { 0.0 }; // unpacked columns are left alone
                assert!((got - want).abs() < 2e-5, "{frames}×{k}×{n} at ({f},{c}): {got} vs {want}");
            }
        }
    }
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
#[test]
fn amx_bf16x3_products_match_f64() {
    if !amx::available() {
        eprintln!("skipped: this CPU/kernel has no AMX-BF16 (the f32 kernels are used)");
        return;
    }
    let mut rng = Rng(5);
    for (frames, k, n) in [(16, 486, 31425 / 20), (17, 63, 1500), (40, 33, 100), (128, 486, 2000), (8, 9, 64)] {
        let (pf, p) = (rng.fill(frames * k, 4.0), rng.fill(k * n, 0.05));
        let mut out = rng.fill(frames * n, 1.0);
        let init = out.clone();
        let (a, b) = (amx::PackedFeatures::new(&pf, frames, k), amx::PackedPosedirs::new(&p, k, n));
        // SAFETY: AMX is available and `out` is frames × n, used by this thread only.
        let done = unsafe { amx::add_columns(&a, &b, out.as_mut_ptr(), n, 0, n) };
        assert_eq!(done, n / 32 * 32);
        let mut relative = Vec::new();
        for f in 0..frames {
            for c in 0..done {
                let terms = (0..k).map(|i| pf[f * k + i] as f64 * p[i * n + c] as f64);
                let (sum, abs) = terms.fold((0.0, 0.0), |(s, a), t| (s + t, a + t.abs()));
                let err = (out[f * n + c] as f64 - init[f * n + c] as f64 - sum).abs();
                // Worst case per product: 3 · 2^-16 (two split remainders, one dropped lo·lo),
                // plus f32 accumulation and the rounding of `out`.
                let bound = (3.0 * 2f64.powi(-16) + k as f64 * 2f64.powi(-24)) * abs + 2e-7;
                assert!(err <= bound, "{frames}×{k}×{n} at ({f},{c}): error {err:e}, Σ|terms| {abs:e}");
                relative.push(err / abs);
            }
            assert_eq!(&out[f * n + done..(f + 1) * n], &init[f * n + done..(f + 1) * n], "unpacked columns untouched");
        }
        // Typical errors sit far below the bound; without the hi·lo terms they would be ~1e-3.
        relative.sort_by(f64::total_cmp);
        let median = relative[relative.len() / 2];
        assert!(median < 2e-6, "{frames}×{k}×{n}: median relative error {median:e}");
    }
}
