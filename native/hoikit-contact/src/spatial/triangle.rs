//! Point–triangle primitives in f64: closest point with barycentrics, and solid angle.
use glam::DVec3;

/// Closest point of triangle `t` to `p` and its barycentric coordinates (weights of t[0], t[1], t[2]).
/// Voronoi-region walk of Ericson, *Real-Time Collision Detection* §5.1.5. Degenerate triangles
/// (zero area) fall back to the closest of their three edges, so the result is never NaN.
pub fn closest_point(p: DVec3, t: &[DVec3; 3]) -> (DVec3, [f64; 3]) {
    let [a, b, c] = *t;
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, [1.0, 0.0, 0.0]);
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return (b, [0.0, 1.0, 0.0]);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = ratio(d1, d1 - d3);
        return (a + ab * v, [1.0 - v, v, 0.0]);
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return (c, [0.0, 0.0, 1.0]);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = ratio(d2, d2 - d6);
        return (a + ac * w, [1.0 - w, 0.0, w]);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        let w = ratio(d4 - d3, (d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, [0.0, 1.0 - w, w]);
    }
    let sum = va + vb + vc;
    if sum.is_nan() || sum <= 0.0 {
        return closest_on_edges(p, t);
    }
    let (v, w) = (vb / sum, vc / sum);
    (a + ab * v + ac * w, [1.0 - v - w, v, w])
}

/// n / d, or 0 where d is 0 (a zero-length edge: both ends are the same point).
fn ratio(n: f64, d: f64) -> f64 {
    if d != 0.0 { (n / d).clamp(0.0, 1.0) } else { 0.0 }
}

fn closest_on_edges(p: DVec3, t: &[DVec3; 3]) -> (DVec3, [f64; 3]) {
    let mut best = (DVec3::ZERO, [0.0; 3], f64::INFINITY);
    for (i, j) in [(0, 1), (1, 2), (2, 0)] {
        let e = t[j] - t[i];
        let s = ratio(e.dot(p - t[i]), e.length_squared());
        let q = t[i] + e * s;
        let d2 = q.distance_squared(p);
        if d2 < best.2 {
            let mut bary = [0.0; 3];
            bary[i] = 1.0 - s;
            bary[j] = s;
            best = (q, bary, d2);
        }
    }
    (best.0, best.1)
}

/// Signed solid angle of triangle `t` seen from `p` (Van Oosterom & Strackee 1983), positive when
/// `p` is behind the counter-clockwise front face. Zero when `p` is in the triangle's plane
/// (including degenerate triangles, where the formula's 0/negative case would read as ±2π).
pub fn solid_angle(p: DVec3, t: &[DVec3; 3]) -> f64 {
    let (a, b, c) = (t[0] - p, t[1] - p, t[2] - p);
    let det = a.dot(b.cross(c));
    if det == 0.0 {
        return 0.0;
    }
    let (la, lb, lc) = (a.length(), b.length(), c.length());
    let den = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
    2.0 * det.atan2(den)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tri() -> [DVec3; 3] {
        [DVec3::ZERO, DVec3::X, DVec3::Y]
    }

    #[test]
    fn closest_point_regions() {
        let cases = [
            (DVec3::new(0.2, 0.3, 1.0), DVec3::new(0.2, 0.3, 0.0)),
            (DVec3::new(-1.0, -1.0, 0.5), DVec3::ZERO),
            (DVec3::new(2.0, -0.1, 0.0), DVec3::X),
            (DVec3::new(0.5, -2.0, 0.0), DVec3::new(0.5, 0.0, 0.0)),
            (DVec3::new(1.0, 1.0, 0.0), DVec3::new(0.5, 0.5, 0.0)),
        ];
        for (p, want) in cases {
            let (q, bary) = closest_point(p, &tri());
            assert!(q.distance(want) < 1e-12, "{p} -> {q}, want {want}");
            let back = tri()[0] * bary[0] + tri()[1] * bary[1] + tri()[2] * bary[2];
            assert!(back.distance(q) < 1e-12);
        }
    }

    #[test]
    fn degenerate_triangles_give_finite_points() {
        let line = [DVec3::ZERO, DVec3::X, DVec3::X * 2.0];
        let (q, _) = closest_point(DVec3::new(1.5, 1.0, 0.0), &line);
        assert!(q.distance(DVec3::new(1.5, 0.0, 0.0)) < 1e-12);
        let dot = [DVec3::ONE; 3];
        assert_eq!(closest_point(DVec3::ZERO, &dot).0, DVec3::ONE);
    }

    #[test]
    fn solid_angle_of_an_octant() {
        let t = [DVec3::X, DVec3::Y, DVec3::Z];
        let omega = solid_angle(DVec3::ZERO, &t);
        assert!((omega - std::f64::consts::PI / 2.0).abs() < 1e-12, "{omega}");
        assert_eq!(solid_angle(DVec3::X, &t), 0.0);
    }
}
