//! Basis point sets and point sampling as the official pipelines make them (official-models.md
//! §5.2): NumPy's legacy `RandomState` (MT19937 seeded by `init_genrand`, legacy doubles, the
//! polar Box–Muller normal, the bounded-integer shuffle) reproduced exactly, so the bases the
//! networks were trained with come out bit for bit without shipping any file.

/// NumPy's legacy `RandomState(seed)` (the parts the bases and samplings use).
pub struct LegacyRng {
    mt: [u32; 624],
    index: usize,
    gauss: Option<f64>,
}

impl LegacyRng {
    pub fn new(seed: u32) -> LegacyRng {
        let mut mt = [0u32; 624];
        mt[0] = seed;
        for i in 1..624 {
            mt[i] = 1_812_433_253u32.wrapping_mul(mt[i - 1] ^ (mt[i - 1] >> 30)).wrapping_add(i as u32);
        }
        LegacyRng { mt, index: 624, gauss: None }
    }

    fn twist(&mut self) {
        const UPPER: u32 = 0x8000_0000;
        const LOWER: u32 = 0x7fff_ffff;
        for i in 0..624 {
            let y = (self.mt[i] & UPPER) | (self.mt[(i + 1) % 624] & LOWER);
            let mut v = self.mt[(i + 397) % 624] ^ (y >> 1);
            if y & 1 != 0 {
                v ^= 0x9908_b0df;
            }
            self.mt[i] = v;
        }
        self.index = 0;
    }

    pub fn next_u32(&mut self) -> u32 {
        if self.index >= 624 {
            self.twist();
        }
        let mut y = self.mt[self.index];
        self.index += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }

    fn next_u64(&mut self) -> u64 {
        (u64::from(self.next_u32()) << 32) | u64::from(self.next_u32())
    }

    /// `random_sample()`: 53 random bits in [0, 1).
    pub fn double(&mut self) -> f64 {
        let a = f64::from(self.next_u32() >> 5);
        let b = f64::from(self.next_u32() >> 6);
        (a * 67_108_864.0 + b) / 9_007_199_254_740_992.0
    }

    /// `normal()`: the legacy polar method, which makes two values per draw and keeps one.
    pub fn gauss(&mut self) -> f64 {
        if let Some(g) = self.gauss.take() {
            return g;
        }
        loop {
            let x1 = 2.0 * self.double() - 1.0;
            let x2 = 2.0 * self.double() - 1.0;
            let r2 = x1 * x1 + x2 * x2;
            if r2 < 1.0 && r2 != 0.0 {
                let f = (-2.0 * r2.ln() / r2).sqrt();
                self.gauss = Some(f * x1);
                return f * x2;
            }
        }
    }

    /// A uniform integer in [0, max] by masked rejection (`random_interval`).
    pub fn interval(&mut self, max: u64) -> u64 {
        if max == 0 {
            return 0;
        }
        let mut mask = max;
        for s in [1, 2, 4, 8, 16, 32] {
            mask |= mask >> s;
        }
        loop {
            let v = if max <= u64::from(u32::MAX) { u64::from(self.next_u32()) & mask } else { self.next_u64() & mask };
            if v <= max {
                return v;
            }
        }
    }

    /// `permutation(n)`: `arange(n)` shuffled from the end (Fisher–Yates).
    pub fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut x: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = self.interval(i as u64) as usize;
            x.swap(i, j);
        }
        x
    }
}

/// `n` points uniform in a ball of `radius` (bps `generate_random_basis`), float32 as stored.
pub fn sphere(n: usize, radius: f64, seed: u32) -> Vec<[f32; 3]> {
    sphere_f64(n, radius, seed).into_iter().map(|p| p.map(|x| x as f32)).collect()
}

/// `n` points of a half ball: `2n` ball points sorted along `axis` (0, 1, 2), the lower half
/// when `negative` (GRIP's hand bases: '−y'), else the upper.
pub fn hemisphere(n: usize, radius: f64, axis: usize, negative: bool, seed: u32) -> Vec<[f32; 3]> {
    let ball = sphere_f64(2 * n, radius, seed);
    let mut order: Vec<usize> = (0..2 * n).collect();
    // numpy's argsort is a quicksort; the keys are distinct reals, so any sort gives its order
    order.sort_by(|&a, &b| ball[a][axis].total_cmp(&ball[b][axis]));
    let keep = if negative { &order[..n] } else { &order[n..] };
    keep.iter().map(|&i| ball[i].map(|x| x as f32)).collect()
}

/// All normal draws (n × 3, row-major) come before the uniform radii.
fn sphere_f64(n: usize, radius: f64, seed: u32) -> Vec<[f64; 3]> {
    let mut rng = LegacyRng::new(seed);
    let dirs: Vec<[f64; 3]> = (0..n).map(|_| [rng.gauss(), rng.gauss(), rng.gauss()]).collect();
    // numpy's operations in numpy's order (x / ‖x‖, then radius · unit · r^(1/3)), so that the
    // float32 values come out bit for bit
    dirs.iter()
        .map(|d| {
            let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let u = rng.double().powf(1.0 / 3.0);
            d.map(|x| radius * (x / norm) * u)
        })
        .collect()
}

/// `RandomState(seed).choice(n, k, replace=False)`: how the official code samples an
/// object's points (seed 100, k = 2048).
pub fn sample_ids(n: usize, k: usize, seed: u32) -> Option<Vec<usize>> {
    if k > n {
        return None;
    }
    let mut p = LegacyRng::new(seed).permutation(n);
    p.truncate(k);
    Some(p)
}

/// `n` points on a triangle mesh, area-weighted, as NumPy draws them with
/// `rng = RandomState(seed)`: `rng.choice(F, n, p=area/area.sum())` (the cumulative areas searched
/// with `n` uniform draws), then `a, b = rng.random_sample((2, n, 1))`, folded into the triangle
/// where `a + b > 1`, point `v0 + a (v1 − v0) + b (v2 − v0)`. None without any area.
pub fn surface_samples(vertices: &[[f64; 3]], faces: &[[u32; 3]], n: usize, seed: u32) -> Option<Vec<[f64; 3]>> {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let corner = |f: &[u32; 3], k: usize| vertices[f[k] as usize];
    let areas: Vec<f64> = faces
        .iter()
        .map(|f| {
            let (e1, e2) = (sub(corner(f, 1), corner(f, 0)), sub(corner(f, 2), corner(f, 0)));
            let c = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
            0.5 * (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()
        })
        .collect();
    let total: f64 = areas.iter().sum();
    if !(total > 0.0) || faces.iter().flatten().any(|&i| i as usize >= vertices.len()) {
        return None;
    }
    let mut cdf: Vec<f64> = areas.iter().scan(0.0, |acc, a| { *acc += a / total; Some(*acc) }).collect();
    let last = *cdf.last()?;
    cdf.iter_mut().for_each(|c| *c /= last);
    let mut rng = LegacyRng::new(seed);
    let tri: Vec<usize> = (0..n).map(|_| { let u = rng.double(); cdf.partition_point(|&c| c <= u).min(faces.len() - 1) }).collect();
    let a: Vec<f64> = (0..n).map(|_| rng.double()).collect();
    let b: Vec<f64> = (0..n).map(|_| rng.double()).collect();
    Some((0..n).map(|k| {
        let (mut x, mut y) = (a[k], b[k]);
        if x + y > 1.0 {
            (x, y) = (1.0 - x, 1.0 - y);
        }
        let f = &faces[tri[k]];
        let (v0, e1, e2) = (corner(f, 0), sub(corner(f, 1), corner(f, 0)), sub(corner(f, 2), corner(f, 0)));
        std::array::from_fn(|c| v0[c] + x * e1[c] + y * e2[c])
    }).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bases_match_the_printed_test_vectors() {
        // official-models.md §5.2 (float64 before the cast)
        let close = |p: [f32; 3], q: [f64; 3]| p.iter().zip(q).all(|(&a, b)| (f64::from(a) - b).abs() < 1e-7);
        let obj = sphere(1024, 0.15, 13);
        assert!(close(obj[0], [-0.06837413, 0.0723453, -0.00427133]) && close(obj[1], [0.04002497, 0.11915933, 0.04715853]));
        let sum: f64 = obj.iter().flatten().map(|&x| f64::from(x)).sum();
        assert!((sum - 1.024200017).abs() < 1e-6, "{sum}");
        let rh = hemisphere(1024, 0.2, 1, true, 13);
        assert!(close(rh[0], [0.0115316, -0.19397129, 0.02079309]) && close(rh[1], [0.03758469, -0.19395452, 0.00132642]));
    }
}
