//! Exact triangle–triangle overlap of closed triangles (touching counts), after Guigue & Devillers,
//! "Fast and robust triangle-triangle overlap test using orientation predicates" (JGT 2003).
//! Every decision is the sign of an orientation determinant, evaluated exactly by Shewchuk's
//! adaptive predicates (the `robust` crate), so coplanar and touching cases are decided exactly
//! for the f64 (here: f32-exact) input coordinates.
use glam::DVec3;
use robust::{orient2d, orient3d, Coord, Coord3D};

type Tri = [DVec3; 3];

fn c3(p: DVec3) -> Coord3D<f64> {
    Coord3D { x: p.x, y: p.y, z: p.z }
}

/// Sign of ((b−a)×(c−a))·(d−a): positive on the side the counter-clockwise normal points to.
fn orient(a: DVec3, b: DVec3, c: DVec3, d: DVec3) -> f64 {
    -orient3d(c3(a), c3(b), c3(c), c3(d))
}

fn sign(x: f64) -> i8 {
    (x > 0.0) as i8 - (x < 0.0) as i8
}

/// True when the triangle has exactly zero area (its corners are collinear).
pub fn is_degenerate(t: &Tri) -> bool {
    (0..3).all(|axis| orient_2d(drop_axis(t[0], axis), drop_axis(t[1], axis), drop_axis(t[2], axis)) == 0)
}

/// Sides of the points `ps` of the plane of `t`: a plain f64 evaluation where its error bound
/// settles the sign, the exact predicate only where it does not (Shewchuk's filter idea, with the
/// plane's normal shared by the three points).
fn sides(t: &Tri, ps: &Tri) -> [i8; 3] {
    let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
    let n = e1.cross(e2);
    let scale = 64.0 * f64::EPSILON * e1.abs().element_sum() * e2.abs().element_sum();
    let mut out = [0i8; 3];
    // A plain loop: `[T; 3]::map` with a closure compiled to a slow drain loop here.
    for k in 0..3 {
        let x = ps[k] - t[0];
        let d = n.dot(x);
        // 64 ulps of the products' magnitude bounds the rounding of the differences and products.
        out[k] = if d.abs() > scale * x.abs().element_sum() { sign(d) } else { sign(orient(t[0], t[1], t[2], ps[k])) };
    }
    out
}

/// Whether two closed triangles share a point. Degenerate triangles overlap nothing.
pub fn overlap(t1: &Tri, t2: &Tri) -> bool {
    let s1 = sides(t2, t1);
    if same_side(s1) {
        return false;
    }
    let s2 = sides(t1, t2);
    if same_side(s2) || is_degenerate(t1) || is_degenerate(t2) {
        return false;
    }
    if s1 == [0, 0, 0] {
        return coplanar_overlap(t1, t2);
    }
    // Rotate T1 so that its first corner is alone on its side of T2's plane, and orient T2 so that
    // this side is the positive one; then the same for T2 against T1's plane.
    // (Neither call can fail after the checks above; `None` only guards against a panic.)
    let Some((mut a, side1)) = alone_first(*t1, s1) else { return false };
    let mut b = *t2;
    let mut s2 = s2;
    if side1 < 0 {
        b.swap(1, 2);
        s2.swap(1, 2);
    }
    let Some((b, side2)) = alone_first(b, s2) else { return false };
    if side2 < 0 {
        a.swap(1, 2);
    }
    // Both triangles now cross the line of the two planes; their segments on it overlap iff:
    orient(a[0], a[1], b[0], b[1]) <= 0.0 && orient(a[0], a[2], b[2], b[0]) <= 0.0
}

/// All three corners strictly on one side of the other plane.
fn same_side(s: [i8; 3]) -> bool {
    s[0] != 0 && s[0] == s[1] && s[1] == s[2]
}

/// Rotates `t` (keeping its orientation) so that `t[0]` is the corner alone on its side of the
/// plane, and returns the side it is on. A corner on the plane whose two others are on one side
/// counts as alone on the opposite side. `None` if all corners are on the plane or on one side.
fn alone_first(t: Tri, s: [i8; 3]) -> Option<(Tri, i8)> {
    (0..3).find_map(|k| {
        let (me, o1, o2) = (s[k], s[(k + 1) % 3], s[(k + 2) % 3]);
        let alone = if me != 0 { o1 != me && o2 != me } else { o1 != 0 && o1 == o2 };
        alone.then(|| ([t[k], t[(k + 1) % 3], t[(k + 2) % 3]], if me != 0 { me } else { -o1 }))
    })
}

fn drop_axis(p: DVec3, axis: usize) -> [f64; 2] {
    match axis {
        0 => [p.y, p.z],
        1 => [p.z, p.x],
        _ => [p.x, p.y],
    }
}

fn orient_2d(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> i8 {
    let c2 = |p: [f64; 2]| Coord { x: p[0], y: p[1] };
    sign(orient2d(c2(a), c2(b), c2(c)))
}

/// Both triangles in one plane: project along the normal's largest axis (exact: a coordinate is
/// dropped) and test the closed 2D triangles.
fn coplanar_overlap(t1: &Tri, t2: &Tri) -> bool {
    let n = (t1[1] - t1[0]).cross(t1[2] - t1[0]).abs();
    let axis = if n.x >= n.y && n.x >= n.z { 0 } else if n.y >= n.z { 1 } else { 2 };
    let p = t1.map(|v| drop_axis(v, axis));
    let q = t2.map(|v| drop_axis(v, axis));
    let edges = [(0, 1), (1, 2), (2, 0)];
    edges.iter().any(|&(i, j)| edges.iter().any(|&(k, l)| segments_meet(p[i], p[j], q[k], q[l])))
        || inside_2d(p[0], &q)
        || inside_2d(q[0], &p)
}

fn inside_2d(x: [f64; 2], t: &[[f64; 2]; 3]) -> bool {
    let o = [orient_2d(t[0], t[1], x), orient_2d(t[1], t[2], x), orient_2d(t[2], t[0], x)];
    o.iter().all(|&s| s >= 0) || o.iter().all(|&s| s <= 0)
}

/// Closed segments ab and cd share a point.
fn segments_meet(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let (o1, o2) = (orient_2d(a, b, c), orient_2d(a, b, d));
    let (o3, o4) = (orient_2d(c, d, a), orient_2d(c, d, b));
    if o1 * o2 < 0 && o3 * o4 < 0 {
        return true;
    }
    (o1 == 0 && within(a, b, c)) || (o2 == 0 && within(a, b, d)) || (o3 == 0 && within(c, d, a)) || (o4 == 0 && within(c, d, b))
}

/// For x collinear with ab: x lies within the segment's bounding box.
fn within(a: [f64; 2], b: [f64; 2], x: [f64; 2]) -> bool {
    (0..2).all(|k| a[k].min(b[k]) <= x[k] && x[k] <= a[k].max(b[k]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z)
    }
    const UNIT: Tri = [DVec3::ZERO, DVec3::X, DVec3::Y];

    #[test]
    fn crossing_and_separate() {
        let crossing = [v(0.2, 0.2, -1.0), v(0.2, 0.2, 1.0), v(0.3, -1.0, 0.0)];
        assert!(overlap(&UNIT, &crossing) && overlap(&crossing, &UNIT));
        let above = [v(0.2, 0.2, 0.1), v(0.2, 0.2, 1.0), v(0.3, -1.0, 0.5)];
        assert!(!overlap(&UNIT, &above));
        // Crosses the plane but outside the triangle (beyond the hypotenuse).
        let beside = [v(0.8, 0.8, -1.0), v(0.8, 0.8, 1.0), v(2.0, 2.0, 0.0)];
        assert!(!overlap(&UNIT, &beside) && !overlap(&beside, &UNIT));
    }

    #[test]
    fn touching_counts() {
        let on_edge = [v(0.5, 0.0, 0.0), v(0.5, -1.0, 1.0), v(0.5, -1.0, -1.0)];
        assert!(overlap(&UNIT, &on_edge));
        let corner_down = [v(0.25, 0.25, 0.0), v(0.0, 0.0, 1.0), v(1.0, 0.0, 1.0)];
        assert!(overlap(&UNIT, &corner_down) && overlap(&corner_down, &UNIT));
        let shared_edge = [DVec3::ZERO, DVec3::X, v(0.0, 0.0, 1.0)];
        assert!(overlap(&UNIT, &shared_edge));
        let near_miss = [v(0.25, 0.25, 1e-9), v(0.0, 0.0, 1.0), v(1.0, 0.0, 1.0)];
        assert!(!overlap(&UNIT, &near_miss));
    }

    #[test]
    fn coplanar() {
        let shifted = UNIT.map(|p| p + v(0.4, 0.4, 0.0));
        assert!(overlap(&UNIT, &shifted));
        let apart = UNIT.map(|p| p + v(0.6, 0.6, 0.0));
        assert!(!overlap(&UNIT, &apart));
        let inner = UNIT.map(|p| p * 0.1 + v(0.1, 0.1, 0.0));
        assert!(overlap(&UNIT, &inner) && overlap(&inner, &UNIT));
        let touching_corner = UNIT.map(|p| p + DVec3::X);
        assert!(overlap(&UNIT, &touching_corner));
    }

    #[test]
    fn degenerate_overlaps_nothing() {
        let line = [DVec3::ZERO, v(0.5, 0.5, 0.5), DVec3::ONE];
        assert!(is_degenerate(&line));
        assert!(!overlap(&UNIT, &line) && !overlap(&line, &UNIT) && !overlap(&line, &line));
    }

    /// Independent reference for triangles in general position: they meet iff an edge of one
    /// pierces the other (Möller–Trumbore segment test, no shared code with the predicates).
    fn edge_pierces(t: &Tri, a: DVec3, b: DVec3) -> bool {
        let (e1, e2, d) = (t[1] - t[0], t[2] - t[0], b - a);
        let h = d.cross(e2);
        let det = e1.dot(h);
        let s = a - t[0];
        let u = s.dot(h) / det;
        let q = s.cross(e1);
        let w = d.dot(q) / det;
        let s_along = e2.dot(q) / det;
        u >= 0.0 && w >= 0.0 && u + w <= 1.0 && (0.0..=1.0).contains(&s_along)
    }
    fn reference(t1: &Tri, t2: &Tri) -> bool {
        let edges = [(0, 1), (1, 2), (2, 0)];
        edges.iter().any(|&(i, j)| edge_pierces(t2, t1[i], t1[j]) || edge_pierces(t1, t2[i], t2[j]))
    }

    #[test]
    fn random_pairs_match_the_edge_reference() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut rand = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut tri = || [(); 3].map(|_| v(rand(), rand(), rand()));
        let (mut hits, n) = (0, 20000);
        for _ in 0..n {
            let (a, b) = (tri(), tri());
            let want = reference(&a, &b);
            assert_eq!(overlap(&a, &b), want, "{a:?} {b:?}");
            assert_eq!(overlap(&b, &a), want);
            hits += want as usize;
        }
        assert!(hits > n / 20 && hits < n * 19 / 20, "{hits} of {n} intersect: the sample tests little");
    }
}
