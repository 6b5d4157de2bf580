//! A small random skinned tube for unit tests: 7 joints (a chain with two side branches), shape,
//! expression and pose-corrective directions, a convex joint regressor.
use hoikit_core::model::{SparseRegressor, SparseWeights};
use hoikit_core::{BodyModel, ModelKind};

/// Deterministic pseudo-random numbers in [-1, 1) (xorshift).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

pub const RINGS: usize = 13;
pub const SEGS: usize = 8;

pub fn tube(seed: u64) -> BodyModel {
    let mut rng = Rng::new(seed);
    let parents = vec![-1, 0, 1, 2, 0, 4, 1];
    let joints = [
        [0.0, 0.0, 0.0],
        [0.0, 0.3, 0.0],
        [0.0, 0.6, 0.0],
        [0.0, 0.9, 0.0],
        [0.1, 0.1, 0.0],
        [0.15, 0.2, 0.0],
        [0.0, 0.45, 0.1],
    ];
    let nj = joints.len();
    let mut verts = Vec::new();
    let mut dense_w = Vec::new();
    for r in 0..RINGS {
        let y = r as f64 * 0.1;
        for s in 0..SEGS {
            let a = std::f64::consts::TAU * s as f64 / SEGS as f64;
            verts.extend([0.1 * a.cos(), y, 0.1 * a.sin()].map(|x| x as f32));
            let mut w: Vec<f64> = (0..nj)
                .map(|j| {
                    let d = y - joints[j][1] - 0.15;
                    let main = if j < 4 { (-d * d / 0.02).exp() } else { 0.0 };
                    main + 0.05 * (rng.next() + 1.0)
                })
                .collect();
            let sum: f64 = w.iter().sum();
            w.iter_mut().for_each(|x| *x /= sum);
            dense_w.extend(w.iter().map(|&x| x as f32));
        }
    }
    let v = RINGS * SEGS;
    let mut faces = Vec::new();
    for r in 0..RINGS - 1 {
        for s in 0..SEGS {
            let (a, b) = ((r * SEGS + s) as u32, (r * SEGS + (s + 1) % SEGS) as u32);
            let (c, d) = (a + SEGS as u32, b + SEGS as u32);
            faces.push([a, c, b]);
            faces.push([b, c, d]);
        }
    }
    let mut dirs =
        |count: usize, scale: f64| -> Vec<f32> { (0..count * v * 3).map(|_| (rng.next() * scale) as f32).collect() };
    let shapedirs = dirs(3, 0.01);
    let exprdirs = dirs(2, 0.005);
    let posedirs = dirs(9 * (nj - 1), 0.002);
    let mut reg = vec![0f32; nj * v];
    for (j, p) in joints.iter().enumerate() {
        let mut near: Vec<usize> = (0..v).collect();
        let d = |i: usize| (0..3).map(|c| (verts[3 * i + c] as f64 - p[c]).powi(2)).sum::<f64>();
        near.sort_by(|&a, &b| d(a).total_cmp(&d(b)));
        for &i in &near[..4] {
            reg[j * v + i] = 0.25;
        }
    }
    let model = BodyModel {
        kind: ModelKind::Generic,
        source: Some("tube".into()),
        joint_names: (0..nj).map(|j| format!("j{j}")).collect(),
        parents,
        v_template: verts,
        faces,
        shapedirs,
        num_betas: 3,
        exprdirs,
        num_expression: 2,
        posedirs,
        j_regressor: SparseRegressor::from_dense(&reg, nj, v),
        weights: SparseWeights::from_dense(&dense_w, v, nj),
        hand_left: None,
        hand_right: None,
    };
    model.validate().unwrap();
    model
}
