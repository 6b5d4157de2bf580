//! Winding numbers, exact for closed and open meshes alike.
//!
//! A closed mesh's winding number is the signed count of its crossings with the upward vertical
//! line (`ray`). An open mesh M is closed up by a cap C: a fan from one boundary vertex over its
//! boundary edges (after welding bitwise-equal positions), whose boundary is M's boundary.
//! M − C is then a closed surface, so the generalized winding number of Jacobson, Kavan &
//! Sorkine-Hornung ("Robust inside-outside segmentation using generalized winding numbers", 2013)
//! splits exactly into w_M(p) = crossings of M and the reversed cap + Ω_C(p) / 4π: an integer
//! count plus the solid angle of the cap, which costs one term per boundary edge.
use super::bvh::Node;
use super::ray::{self, Crossing};
use super::triangle::solid_angle;
use glam::DVec3;
use rustc_hash::FxHashMap as HashMap;

pub struct Closure {
    /// −C: the cap's triangles reversed, so that they close the mesh with its own orientation.
    reversed_cap: Vec<[DVec3; 3]>,
}

impl Closure {
    pub fn new(tris: &[[DVec3; 3]]) -> Closure {
        let (points, corners) = weld(tris);
        let boundary = net_edges(corners.iter().flat_map(|c| [[c[0], c[1]], [c[1], c[2]], [c[2], c[0]]]));
        let Some(&[root, _]) = boundary.first() else { return Closure { reversed_cap: Vec::new() } };
        let r = points[root as usize];
        let reversed_cap = boundary
            .iter()
            .filter(|e| e[0] != root && e[1] != root)
            .map(|e| [r, points[e[1] as usize], points[e[0] as usize]])
            .collect();
        Closure { reversed_cap }
    }

    /// No boundary edges: every edge is matched by its reverse (closed, consistently oriented).
    pub fn is_closed(&self) -> bool {
        self.reversed_cap.is_empty()
    }

    /// Winding number at `p` (0 for an empty mesh or a non-finite point).
    pub fn winding_number(&self, nodes: &[Node], tris: &[[DVec3; 3]], p: DVec3) -> f64 {
        if nodes.is_empty() || !p.is_finite() {
            return 0.0;
        }
        if self.is_closed() {
            return self.count_above(nodes, tris, p, &[]);
        }
        let mut hits = Vec::new();
        ray::crossings_of(&self.reversed_cap, p.x, p.y, p.z, &mut hits);
        if hits.iter().any(|c| c.z == p.z) {
            // On the cap (no part of the mesh, but singular for its solid angle): the winding
            // number is continuous there, so take it a hair above.
            let lifted = DVec3::new(p.x, p.y, p.z + 1e-9 * p.z.abs().max(1.0));
            hits.clear();
            ray::crossings_of(&self.reversed_cap, lifted.x, lifted.y, lifted.z, &mut hits);
            return self.count_above(nodes, tris, lifted, &hits) + self.cap_winding(lifted);
        }
        self.count_above(nodes, tris, p, &hits) + self.cap_winding(p)
    }

    /// Signed crossings above `p` of the mesh and of the reversed cap (`cap_hits`).
    fn count_above(&self, nodes: &[Node], tris: &[[DVec3; 3]], p: DVec3, cap_hits: &[Crossing]) -> f64 {
        let mut hits = Vec::new();
        ray::crossings(nodes, tris, p.x, p.y, p.z, &mut hits);
        hits.iter().chain(cap_hits).filter(|c| c.z > p.z).map(|c| c.sign).sum::<i32>() as f64
    }

    /// Crossings (at or above `above`) of the vertical line through (x, y) with the closed
    /// surface of the mesh and the reversed cap.
    pub fn crossings(&self, nodes: &[Node], tris: &[[DVec3; 3]], x: f64, y: f64, above: f64, out: &mut Vec<Crossing>) {
        ray::crossings(nodes, tris, x, y, above, out);
        ray::crossings_of(&self.reversed_cap, x, y, above, out);
    }

    /// Ω_C(p) / 4π of the cap C (0 for a closed mesh).
    pub fn cap_winding(&self, p: DVec3) -> f64 {
        -self.reversed_cap.iter().map(|t| solid_angle(p, t)).sum::<f64>() / (4.0 * std::f64::consts::PI)
    }
}

/// Directed edges minus their reversals, as a multiset (a→b and b→a cancel), sorted.
fn net_edges(edges: impl Iterator<Item = [u32; 2]>) -> Vec<[u32; 2]> {
    let mut count: HashMap<(u32, u32), i32> = HashMap::default();
    for [a, b] in edges {
        let (key, s) = if a < b { ((a, b), 1) } else { ((b, a), -1) };
        *count.entry(key).or_default() += s;
    }
    let mut out = Vec::new();
    for ((a, b), c) in count {
        let e = if c > 0 { [a, b] } else { [b, a] };
        out.extend(std::iter::repeat_n(e, c.unsigned_abs() as usize));
    }
    out.sort_unstable();
    out
}

/// One vertex per distinct position (−0 equals +0), so edges split along seams still cancel.
fn weld(tris: &[[DVec3; 3]]) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let mut ids: HashMap<[u64; 3], u32> = HashMap::default();
    let mut points = Vec::new();
    let mut id = |p: DVec3| {
        let key = (p + DVec3::ZERO).to_array().map(f64::to_bits);
        *ids.entry(key).or_insert_with(|| {
            points.push(p);
            (points.len() - 1) as u32
        })
    };
    let corners = tris.iter().map(|t| [id(t[0]), id(t[1]), id(t[2])]).collect();
    (points, corners)
}
