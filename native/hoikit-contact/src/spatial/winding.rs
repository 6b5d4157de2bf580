//! Generalized winding number (Jacobson, Kavan & Sorkine-Hornung, "Robust inside-outside
//! segmentation using generalized winding numbers", SIGGRAPH 2013), evaluated hierarchically and
//! exactly: for a BVH node whose box does not contain the query point, the node's triangles have
//! the same winding number as any surface with the same boundary whose corners are theirs, because
//! together they form a closed surface the point lies outside of. We use a fan over the node's
//! boundary edges (empty for a closed part, which then costs nothing) whenever it is smaller
//! than the node's triangle list. Closed meshes skip all this: their winding number is the
//! exact signed crossing count of one vertical line (`ray`).
use super::bvh::Node;
use super::ray;
use super::triangle::solid_angle;
use glam::DVec3;
use std::collections::HashMap;

pub struct Caps {
    /// No boundary edges after welding; the per-node caps are then not built.
    closed: bool,
    /// Welded vertices (bitwise-equal positions are one vertex).
    points: Vec<DVec3>,
    /// Node i's boundary edges are `edges[start[i]..start[i + 1]]`.
    start: Vec<u32>,
    edges: Vec<[u32; 2]>,
}

impl Caps {
    pub fn new(nodes: &[Node], tris: &[[DVec3; 3]]) -> Caps {
        let (points, corners) = weld(tris);
        let all = corners.iter().flat_map(|c| [[c[0], c[1]], [c[1], c[2]], [c[2], c[0]]]);
        if net_edges(all).is_empty() {
            return Caps { closed: true, points: Vec::new(), start: Vec::new(), edges: Vec::new() };
        }
        let mut per_node: Vec<Vec<[u32; 2]>> = vec![Vec::new(); nodes.len()];
        // Children come after their parent, so a reverse sweep sees them first.
        for i in (0..nodes.len()).rev() {
            let n = &nodes[i];
            per_node[i] = if n.is_leaf() {
                let edges = corners[n.start as usize..n.end as usize].iter().flat_map(|c| [[c[0], c[1]], [c[1], c[2]], [c[2], c[0]]]);
                net_edges(edges)
            } else {
                net_edges(per_node[i + 1].iter().chain(&per_node[n.right as usize]).copied())
            };
        }
        let mut start = Vec::with_capacity(nodes.len() + 1);
        let mut edges = Vec::new();
        for e in per_node {
            start.push(edges.len() as u32);
            edges.extend(e);
        }
        start.push(edges.len() as u32);
        Caps { closed: false, points, start, edges }
    }

    /// Every edge is matched by its reverse (closed and consistently oriented).
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// Winding number at `p` (0 for an empty mesh or a non-finite point).
    pub fn winding_number(&self, nodes: &[Node], tris: &[[DVec3; 3]], p: DVec3) -> f64 {
        if nodes.is_empty() || !p.is_finite() {
            return 0.0;
        }
        if self.closed {
            return ray::closed_winding(nodes, tris, p) as f64;
        }
        let mut sum = 0.0;
        let mut stack = vec![0usize];
        while let Some(i) = stack.pop() {
            let n = &nodes[i];
            let inside = n.bounds.contains(p);
            let cap = &self.edges[self.start[i] as usize..self.start[i + 1] as usize];
            if !inside && cap.len() < n.len() {
                sum += self.fan_solid_angle(cap, p);
            } else if !inside || n.is_leaf() {
                sum += tris[n.start as usize..n.end as usize].iter().map(|t| solid_angle(p, t)).sum::<f64>();
            } else {
                stack.push(n.right as usize);
                stack.push(i + 1);
            }
        }
        sum / (4.0 * std::f64::consts::PI)
    }

    fn fan_solid_angle(&self, cap: &[[u32; 2]], p: DVec3) -> f64 {
        let Some(&[root, _]) = cap.first() else { return 0.0 };
        let r = self.points[root as usize];
        cap.iter()
            .filter(|e| e[0] != root && e[1] != root)
            .map(|e| solid_angle(p, &[r, self.points[e[0] as usize], self.points[e[1] as usize]]))
            .sum()
    }
}

/// Directed edges minus their reversals, as a multiset (a→b and b→a cancel).
fn net_edges(edges: impl Iterator<Item = [u32; 2]>) -> Vec<[u32; 2]> {
    let mut count: HashMap<(u32, u32), i32> = HashMap::new();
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
    let mut ids: HashMap<[u64; 3], u32> = HashMap::new();
    let mut points = Vec::new();
    let corners = tris
        .iter()
        .map(|t| {
            t.map(|p| {
                let key = (p + DVec3::ZERO).to_array().map(f64::to_bits);
                *ids.entry(key).or_insert_with(|| {
                    points.push(p);
                    (points.len() - 1) as u32
                })
            })
        })
        .collect();
    (points, corners)
}
