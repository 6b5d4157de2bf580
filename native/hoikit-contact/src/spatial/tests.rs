//! MeshIndex against brute force and analytic geometry.
use super::*;

/// Unit-radius icosphere (outward, counter-clockwise) subdivided `levels` times.
pub(crate) fn icosphere(levels: usize, radius: f32, centre: [f32; 3]) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<DVec3> = [
        [-1.0, t, 0.0], [1.0, t, 0.0], [-1.0, -t, 0.0], [1.0, -t, 0.0], [0.0, -1.0, t], [0.0, 1.0, t],
        [0.0, -1.0, -t], [0.0, 1.0, -t], [t, 0.0, -1.0], [t, 0.0, 1.0], [-t, 0.0, -1.0], [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| DVec3::from_array(*p).normalize())
    .collect();
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
        [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid = std::collections::HashMap::new();
        let mut midpoint = |a: u32, b: u32, v: &mut Vec<DVec3>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                v.push(((v[a as usize] + v[b as usize]) / 2.0).normalize());
                (v.len() - 1) as u32
            })
        };
        f = f
            .iter()
            .flat_map(|&[a, b, c]| {
                let (ab, bc, ca) = (midpoint(a, b, &mut v), midpoint(b, c, &mut v), midpoint(c, a, &mut v));
                [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
            })
            .collect();
    }
    let c = dvec(centre);
    (v.iter().map(|p| (*p * radius as f64 + c).as_vec3().to_array()).collect(), f)
}

fn brute_closest(pos: &[[f32; 3]], tris: &[[u32; 3]], p: [f32; 3]) -> (f64, u32) {
    tris.iter()
        .enumerate()
        .map(|(i, t)| {
            let corners = t.map(|k| dvec(pos[k as usize]));
            (triangle::closest_point(dvec(p), &corners).0.distance(dvec(p)), i as u32)
        })
        .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a })
}

fn grid(n: usize, half: f32) -> Vec<[f32; 3]> {
    let step = 2.0 * half / (n - 1) as f32;
    let at = |i: usize| -half + step * i as f32 + 0.0123;
    (0..n * n * n).map(|k| [at(k % n), at(k / n % n), at(k / (n * n))]).collect()
}

#[test]
fn closest_points_match_brute_force_on_a_sphere() {
    let (pos, tris) = icosphere(3, 0.05, [0.3, 1.2, -0.1]);
    let index = MeshIndex::new(&pos, &tris);
    let queries: Vec<[f32; 3]> = grid(9, 0.08).iter().map(|q| [q[0] + 0.3, q[1] + 1.2, q[2] - 0.1]).collect();
    for (q, got) in queries.iter().zip(index.closest_points(&queries, f32::INFINITY)) {
        let got = got.unwrap();
        let (want, _) = brute_closest(&pos, &tris, *q);
        assert!((got.distance as f64 - want).abs() < 1e-8, "{q:?}: {} vs {want}", got.distance);
        let t = tris[got.triangle as usize].map(|k| dvec(pos[k as usize]));
        let back = t[0] * got.bary[0] as f64 + t[1] * got.bary[1] as f64 + t[2] * got.bary[2] as f64;
        assert!(back.distance(dvec(got.point)) < 1e-6, "f32 barycentrics");
    }
}

#[test]
fn max_distance_culls() {
    let (pos, tris) = icosphere(2, 1.0, [0.0; 3]);
    let index = MeshIndex::new(&pos, &tris);
    let hits = index.closest_points(&[[0.0, 0.0, 1.5], [0.0, 0.0, 1.001], [0.0; 3]], 0.01);
    assert!(hits[0].is_none() && hits[1].is_some() && hits[2].is_none());
}

#[test]
fn winding_and_sign_on_a_closed_sphere() {
    let (pos, tris) = icosphere(3, 1.0, [0.0; 3]);
    let index = MeshIndex::new(&pos, &tris);
    assert!(index.is_closed());
    let queries = grid(11, 1.5);
    let w = index.winding_numbers(&queries);
    let sd = index.signed_distances(&queries, f32::INFINITY);
    for ((q, w), sd) in queries.iter().zip(w).zip(sd) {
        let r = dvec(*q).length();
        // Triangles are inscribed: strictly inside the faces' inner radius, strictly outside 1.
        if r < 0.98 {
            assert!((w - 1.0).abs() < 1e-5 && sd < 0.0, "{q:?} w={w}");
        } else if r > 1.0 {
            assert!(w.abs() < 1e-5 && sd > 0.0, "{q:?} w={w}");
        }
        let brute = brute_closest(&pos, &tris, *q).0 as f32;
        assert!((sd.abs() - brute).abs() < 1e-6);
    }
}

#[test]
fn winding_is_graceful_on_an_open_hemisphere() {
    let (pos, tris) = icosphere(3, 1.0, [0.0; 3]);
    let upper: Vec<[u32; 3]> = tris.iter().copied().filter(|t| t.iter().all(|&k| pos[k as usize][2] >= -1e-6)).collect();
    let index = MeshIndex::new(&pos, &upper);
    assert!(!index.is_closed());
    // Brute-force solid angles over all triangles: the closed-up count plus the cap must agree.
    for q in grid(7, 1.4) {
        let brute: f64 = upper
            .iter()
            .map(|t| triangle::solid_angle(dvec(q), &t.map(|k| dvec(pos[k as usize]))))
            .sum::<f64>()
            / (4.0 * std::f64::consts::PI);
        let w = index.winding_number(q);
        assert!((w as f64 - brute).abs() < 1e-6, "{q:?}: {w} vs {brute}");
        assert!(w.is_finite() && (-1.0..=1.0).contains(&w), "{q:?}: {w}");
    }
    // On the plane of the rim, where the closing cap lies (the centre is on an edge of its fan):
    // the winding number is continuous there and still matches.
    for q in [[0.0f32, 0.0, 0.0], [0.01, 0.013, 0.0], [0.3, -0.2, 0.0]] {
        let brute: f64 = upper.iter().map(|t| triangle::solid_angle(dvec(q), &t.map(|k| dvec(pos[k as usize])))).sum::<f64>()
            / (4.0 * std::f64::consts::PI);
        assert!((index.winding_number(q) as f64 - brute).abs() < 1e-6, "{q:?}");
    }
    // At the centre the half sphere covers about half the view.
    assert!((index.winding_number([0.0; 3]) - 0.5).abs() < 0.02);
}

#[test]
fn empty_degenerate_and_bad_meshes() {
    let empty = MeshIndex::new(&[], &[]);
    assert!(empty.closest_point([0.0; 3]).is_none());
    assert_eq!(empty.signed_distance([0.0; 3]), f32::INFINITY);
    assert_eq!(empty.winding_number([0.0; 3]), 0.0);
    assert!(empty.intersecting_triangle_pairs(&empty).is_empty());

    let pos = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0]];
    let index = MeshIndex::new(&pos, &[[0, 1, 2], [0, 1, 3], [0, 1, 9]]);
    assert_eq!((index.len(), index.dropped_triangles()), (1, 2));
    let c = index.closest_point([1.5, 1.0, 0.0]).unwrap();
    assert!((c.distance - 1.0).abs() < 1e-7 && c.triangle == 0);
    assert_eq!(index.winding_number([1.5, 1.0, 0.0]), 0.0);
    assert!(index.closest_point([f32::NAN, 0.0, 0.0]).is_none());
    assert_eq!(index.signed_distance([f32::INFINITY, 0.0, 0.0]), f32::INFINITY);
}

#[test]
fn intersecting_pairs_match_all_pairs() {
    let (pa, ta) = icosphere(2, 1.0, [0.0; 3]);
    let (pb, tb) = icosphere(2, 0.7, [1.2, 0.3, 0.1]);
    let (a, b) = (MeshIndex::new(&pa, &ta), MeshIndex::new(&pb, &tb));
    let corners = |p: &[[f32; 3]], t: [u32; 3]| t.map(|k| dvec(p[k as usize]));
    let mut want = Vec::new();
    for (i, &x) in ta.iter().enumerate() {
        for (j, &y) in tb.iter().enumerate() {
            if tritri::overlap(&corners(&pa, x), &corners(&pb, y)) {
                want.push((i as u32, j as u32));
            }
        }
    }
    assert!(want.len() > 20);
    assert_eq!(a.intersecting_triangle_pairs(&b), want);
    let far = MeshIndex::new(&pb.iter().map(|p| [p[0] + 10.0, p[1], p[2]]).collect::<Vec<_>>(), &tb);
    assert!(a.intersecting_triangle_pairs(&far).is_empty());
}

/// Closed, outward box [lo, hi]³ with each face cut into n×n squares of two triangles.
pub(crate) fn grid_box(n: usize, lo: f32, hi: f32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let (mut pos, mut tris) = (Vec::new(), Vec::new());
    let at = |i: usize| lo + (hi - lo) * i as f32 / n as f32;
    // Each face: a fixed axis at lo or hi, and (u, v) axes chosen so that u × v points outward.
    for (axis, side) in [(0, lo), (0, hi), (1, lo), (1, hi), (2, lo), (2, hi)] {
        let (mut u, mut v) = ((axis + 1) % 3, (axis + 2) % 3);
        if side == lo {
            std::mem::swap(&mut u, &mut v);
        }
        let base = pos.len() as u32;
        for j in 0..=n {
            for i in 0..=n {
                let mut p = [side; 3];
                p[u] = at(i);
                p[v] = at(j);
                pos.push(p);
            }
        }
        let id = |i: usize, j: usize| base + (j * (n + 1) + i) as u32;
        for j in 0..n {
            for i in 0..n {
                tris.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                tris.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
    }
    (pos, tris)
}

#[test]
fn closed_winding_is_watertight_through_edges_and_corners() {
    let (pos, tris) = grid_box(4, -1.0, 1.0);
    let index = MeshIndex::new(&pos, &tris);
    assert!(index.is_closed(), "faces are welded through bitwise-equal corners");
    // x and y on the vertex grid (step 0.5) and half-way: lines through corners, edges, diagonals.
    let mut checked = 0;
    for i in 0..=12 {
        for j in 0..=12 {
            for z in [-1.3f32, -0.77, 0.0, 0.51, 1.2] {
                let (x, y) = (-1.5 + 0.25 * i as f32, -1.5 + 0.25 * j as f32);
                let inside = x.abs() < 1.0 && y.abs() < 1.0 && z.abs() < 1.0;
                let on_side = x.abs() == 1.0 || y.abs() == 1.0;
                if on_side {
                    continue;
                }
                assert_eq!(index.winding_number([x, y, z]), inside as i32 as f32, "({x}, {y}, {z})");
                checked += 1;
            }
        }
    }
    assert!(checked > 500);
}

#[test]
fn closed_winding_equals_the_solid_angle_sum() {
    let (pos, tris) = icosphere(2, 1.0, [0.1, 0.0, 0.0]);
    let index = MeshIndex::new(&pos, &tris);
    for q in grid(7, 1.3) {
        let solid: f64 = tris.iter().map(|t| triangle::solid_angle(dvec(q), &t.map(|k| dvec(pos[k as usize])))).sum::<f64>()
            / (4.0 * std::f64::consts::PI);
        assert!((index.winding_number(q) as f64 - solid).abs() < 1e-9, "{q:?}");
    }
}

#[test]
fn within_box_keeps_the_input_triangle_numbers() {
    let (pos, tris) = icosphere(3, 1.0, [0.0; 3]);
    let part = MeshIndex::within_box(&pos, &tris, [0.5, -2.0, -2.0], [2.0, 2.0, 2.0]);
    assert!(part.len() > 0 && part.len() < tris.len() / 2);
    let full = MeshIndex::new(&pos, &tris);
    let q = [1.2, 0.1, 0.05];
    assert_eq!(part.closest_point(q), full.closest_point(q));
    let near: Vec<u32> = (0..tris.len() as u32)
        .filter(|&t| tris[t as usize].iter().any(|&k| pos[k as usize][0] >= 0.5))
        .collect();
    let probe = MeshIndex::new(&pos, &near.iter().map(|&t| tris[t as usize]).collect::<Vec<_>>());
    assert_eq!(part.len(), probe.len());
}

