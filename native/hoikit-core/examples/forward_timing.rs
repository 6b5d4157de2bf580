//! Times the batched forward pass on a model file, split into its stages (run by hand):
//! `cargo run --release -p hoikit-core --example forward_timing -- MODEL.npz [FRAMES] [REPS]`
use hoikit_core::lbs::{forward, Coeffs, ForwardInput, ForwardPlan};
use hoikit_core::npz::{load, Expect};
use hoikit_core::rotation::aa_to_mat;
use std::time::Instant;

fn best_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    (0..reps).map(|_| { let t = Instant::now(); f(); t.elapsed().as_secs_f64() * 1e3 }).fold(f64::INFINITY, f64::min)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let model = load(args[1].as_ref(), Expect::Any).expect("model");
    let n: usize = args.get(2).map_or(256, |s| s.parse().unwrap());
    let jb = ForwardPlan::new(&model);
    let j = model.num_joints();
    let rot: Vec<_> = (0..n * j).map(|i| aa_to_mat([(i % 7) as f32 * 0.05, 0.1, -0.05])).collect();
    let (mut v, mut jo) = (vec![0f32; n * model.v_template.len()], vec![0f32; n * j * 3]);
    for correctives in [true, false] {
        let input = ForwardInput { rotmats: &rot, betas: Coeffs::None, expression: Coeffs::None, transl: Coeffs::None, correctives };
        let reps: usize = args.get(3).map_or(7, |s| s.parse().unwrap());
        let ms = best_ms(reps, || forward(&model, &jb, &input, &mut v, &mut jo).unwrap());
        println!("correctives={correctives}: {ms:.1} ms for {n} frames = {:.0} frames/s", n as f64 / ms * 1e3);
    }
}
