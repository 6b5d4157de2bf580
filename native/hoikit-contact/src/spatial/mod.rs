//! Spatial queries on triangle meshes: closest point (with triangle and barycentrics), generalized
//! winding number, signed distance and exact triangle–triangle intersection, over one BVH.
//!
//! Why our own BVH rather than parry3d (the crate the research note measured): contact needs
//! barycentrics, winding numbers that stay right on open meshes (parry's inside test needs a
//! closed, consistently oriented mesh and gives no winding number), a list of intersecting
//! triangle pairs between two meshes (parry answers yes/no per shape pair), and a BVH cheap
//! enough to rebuild for the deforming body every frame. Those share one hierarchy here; the
//! geometry kernels are the published ones (Ericson's closest point, Van Oosterom–Strackee solid
//! angles, Guigue–Devillers with Shewchuk's exact predicates from the `robust` crate).
//!
//! Arithmetic is f64 on the f32 input coordinates, so results match an f64 brute force to well
//! under 1e-7 m. Bad input has defined results: triangles with an index out of range or a
//! non-finite corner are dropped (counted by `dropped_triangles`); degenerate triangles take
//! part in closest-point queries (as segments or points) but intersect nothing and add no
//! winding; an empty mesh gives `None`, +inf distance and winding 0; a non-finite query point
//! gives `None`, +inf and 0. Nothing returns NaN.
mod bvh;
mod ray;
mod triangle;
mod tritri;
mod winding;

use bvh::{Aabb, Node};
use glam::DVec3;
use rayon::prelude::*;
use std::sync::OnceLock;
use winding::Closure;

/// The closest surface point to a query: `point = Σ bary[k] · corner k` of `triangle` (an index
/// into the triangles given to `MeshIndex::new`), at Euclidean `distance`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    pub point: [f32; 3],
    pub triangle: u32,
    pub bary: [f32; 3],
    pub distance: f32,
}

/// A bounding-volume hierarchy over a triangle mesh.
pub struct MeshIndex {
    nodes: Vec<Node>,
    /// Triangle corners in BVH order.
    tris: Vec<[DVec3; 3]>,
    /// Input index of each triangle in `tris`.
    ids: Vec<u32>,
    dropped: usize,
    closure: OnceLock<Closure>,
}

/// Query points per rayon task: small enough to balance, large enough to amortise scheduling.
const CHUNK: usize = 256;

fn dvec(p: [f32; 3]) -> DVec3 {
    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

impl MeshIndex {
    /// Indexes `triangles` (counter-clockwise seen from outside) over `positions`. Empty and
    /// degenerate meshes are allowed; invalid triangles are dropped (see the module docs).
    pub fn new(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Self {
        Self::build(positions, triangles)
    }

    /// Indexes only the triangles whose bounding box meets the box `[lo, hi]` (triangle numbers
    /// stay those of `triangles`): the cheap way to query the part of a body near an object.
    /// Queries then see only that part; winding numbers and signed distances of a part are those
    /// of an open mesh.
    pub fn within_box(positions: &[[f32; 3]], triangles: &[[u32; 3]], lo: [f32; 3], hi: [f32; 3]) -> Self {
        // Cohen–Sutherland outcodes: a triangle's box misses [lo, hi] exactly when its three
        // corners are beyond the same face. One pass over the vertices, then a few ANDs per
        // triangle: this is the per-frame cost of querying a body near an object.
        let outcode = |p: &[f32; 3]| (0..3).fold(0u8, |c, k| c | ((p[k] < lo[k]) as u8) << (2 * k) | ((p[k] > hi[k]) as u8) << (2 * k + 1));
        let codes: Vec<u8> = positions.iter().map(outcode).collect();
        // Out-of-range corners get code 0: kept here, so that `build` drops and counts them.
        let code = |k: u32| codes.get(k as usize).copied().unwrap_or(0);
        let near = |t: &[u32; 3]| code(t[0]) & code(t[1]) & code(t[2]) == 0;
        let picked: Vec<usize> = (0..triangles.len()).filter(|&i| near(&triangles[i])).collect();
        let subset: Vec<[u32; 3]> = picked.iter().map(|&i| triangles[i]).collect();
        let mut index = Self::build(positions, &subset);
        index.ids.iter_mut().for_each(|id| *id = picked[*id as usize] as u32);
        index
    }

    fn build(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Self {
        let (mut kept, mut ids, mut dropped) = (Vec::new(), Vec::new(), 0);
        let corner = |k: u32| positions.get(k as usize).copied().map(dvec);
        for (i, t) in triangles.iter().enumerate() {
            match (corner(t[0]), corner(t[1]), corner(t[2])) {
                (Some(a), Some(b), Some(c)) if a.is_finite() && b.is_finite() && c.is_finite() => {
                    kept.push([a, b, c]);
                    ids.push(i as u32);
                }
                _ => dropped += 1,
            }
        }
        let (nodes, order) = bvh::build(&kept);
        let tris = order.iter().map(|&k| kept[k as usize]).collect();
        let ids = order.iter().map(|&k| ids[k as usize]).collect();
        MeshIndex { nodes, tris, ids, dropped, closure: OnceLock::new() }
    }

    /// Number of indexed triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }
    /// Triangles left out for an out-of-range index or a non-finite corner.
    pub fn dropped_triangles(&self) -> usize {
        self.dropped
    }
    /// (min, max) corners of the bounding box, or `None` when empty.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        self.nodes.first().map(|n| (n.bounds.min.as_vec3().to_array(), n.bounds.max.as_vec3().to_array()))
    }
    /// Closed: not empty, and every edge (after welding bitwise-equal positions) is matched by its
    /// reverse.
    pub fn is_closed(&self) -> bool {
        !self.is_empty() && self.closure().is_closed()
    }

    pub fn closest_point(&self, p: [f32; 3]) -> Option<Closest> {
        self.closest_within(p, f32::INFINITY)
    }

    /// The closest point if it is at most `max_distance` away, else `None`; far points are
    /// rejected at the root box, which is what makes culling cheap.
    pub fn closest_within(&self, p: [f32; 3], max_distance: f32) -> Option<Closest> {
        let p = dvec(p);
        if self.is_empty() || !p.is_finite() || max_distance.is_nan() || max_distance < 0.0 {
            return None;
        }
        let limit = max_distance as f64;
        let mut best_d2 = limit * limit;
        let root_d2 = self.nodes[0].bounds.distance_squared(p);
        if root_d2 > best_d2 {
            return None;
        }
        let mut best: Option<(usize, DVec3, [f64; 3])> = None;
        let mut stack = Vec::with_capacity(64);
        stack.push((0usize, root_d2));
        while let Some((i, d2)) = stack.pop() {
            if d2 > best_d2 {
                continue;
            }
            let n = &self.nodes[i];
            if n.is_leaf() {
                for slot in n.start as usize..n.end as usize {
                    let (q, bary) = triangle::closest_point(p, &self.tris[slot]);
                    let d2 = q.distance_squared(p);
                    if d2 <= best_d2 {
                        best_d2 = d2;
                        best = Some((slot, q, bary));
                    }
                }
                continue;
            }
            let (l, r) = (i + 1, n.right as usize);
            let (dl, dr) = (self.nodes[l].bounds.distance_squared(p), self.nodes[r].bounds.distance_squared(p));
            let (near, far) = if dl <= dr { ((l, dl), (r, dr)) } else { ((r, dr), (l, dl)) };
            stack.push(far);
            stack.push(near);
        }
        best.map(|(slot, q, bary)| Closest {
            point: q.as_vec3().to_array(),
            triangle: self.ids[slot],
            bary: bary.map(|b| b as f32),
            distance: best_d2.sqrt() as f32,
        })
    }

    /// `closest_within` for every point, in parallel.
    pub fn closest_points(&self, ps: &[[f32; 3]], max_distance: f32) -> Vec<Option<Closest>> {
        ps.par_iter().with_min_len(CHUNK).map(|&p| self.closest_within(p, max_distance)).collect()
    }

    /// Generalized winding number: exactly 1 inside and 0 outside a closed outward-facing mesh,
    /// fractional near the holes of an open one (see `winding`).
    pub fn winding_number(&self, p: [f32; 3]) -> f32 {
        self.closure().winding_number(&self.nodes, &self.tris, dvec(p)) as f32
    }

    pub fn winding_numbers(&self, ps: &[[f32; 3]]) -> Vec<f32> {
        let closure = self.closure();
        ps.par_iter().with_min_len(CHUNK).map(|&p| closure.winding_number(&self.nodes, &self.tris, dvec(p)) as f32).collect()
    }

    /// Distance to the surface, negative inside (winding number > 0.5); +inf for an empty mesh.
    pub fn signed_distance(&self, p: [f32; 3]) -> f32 {
        self.signed_within(p, f32::INFINITY)
    }

    /// `signed_distance` for every point, in parallel; points farther than `max_distance` from
    /// the surface get ±inf (the sign still tells inside from outside).
    pub fn signed_distances(&self, ps: &[[f32; 3]], max_distance: f32) -> Vec<f32> {
        self.closure();
        ps.par_iter().with_min_len(CHUNK).map(|&p| self.signed_within(p, max_distance)).collect()
    }

    fn signed_within(&self, p: [f32; 3], max_distance: f32) -> f32 {
        let d = self.closest_within(p, max_distance).map_or(f32::INFINITY, |c| c.distance);
        if self.winding_number(p) > 0.5 { -d } else { d }
    }

    /// The parts (ascending, disjoint) of the vertical line through (x, y) inside the mesh: exact
    /// between watertight crossings for a closed mesh; for an open one, the line is cut where it
    /// crosses the mesh or its closing cap, and each piece is inside when the winding number at
    /// its middle exceeds ½ (pieces beyond all crossings count as outside).
    pub(crate) fn inside_intervals(&self, x: f64, y: f64) -> Vec<(f64, f64)> {
        self.inside_intervals_within(x, y, None)
    }

    /// `inside_intervals`, where on an open mesh only the pieces that meet one of the `wanted`
    /// intervals are evaluated (the others count as outside).
    pub(crate) fn inside_intervals_within(&self, x: f64, y: f64, wanted: Option<&[(f64, f64)]>) -> Vec<(f64, f64)> {
        let closure = self.closure();
        let mut hits = Vec::new();
        closure.crossings(&self.nodes, &self.tris, x, y, f64::NEG_INFINITY, &mut hits);
        hits.sort_unstable_by(|a, b| a.z.total_cmp(&b.z));
        // The closed-up surface's winding number below all crossings: the sum of their signs (0).
        let mut count: i32 = hits.iter().map(|c| c.sign).sum();
        let mut out: Vec<(f64, f64)> = Vec::new();
        for pair in hits.windows(2) {
            count -= pair[0].sign;
            let (z0, z1) = (pair[0].z, pair[1].z);
            let inside = z1 > z0
                && if closure.is_closed() {
                    count >= 1
                } else {
                    wanted.is_none_or(|iv| iv.iter().any(|&(s, e)| s < z1 && z0 < e))
                        && count as f64 + closure.cap_winding(DVec3::new(x, y, (z0 + z1) / 2.0)) > 0.5
                };
            match out.last_mut() {
                _ if !inside => {}
                Some(last) if last.1 == z0 => last.1 = z1,
                _ => out.push((z0, z1)),
            }
        }
        out
    }

    fn closure(&self) -> &Closure {
        self.closure.get_or_init(|| Closure::new(&self.tris))
    }

    /// Every pair (triangle of `self`, triangle of `other`) whose closed triangles share a point,
    /// by exact test, sorted. Touching counts; degenerate triangles never intersect.
    pub fn intersecting_triangle_pairs(&self, other: &MeshIndex) -> Vec<(u32, u32)> {
        if self.is_empty() || other.is_empty() {
            return Vec::new();
        }
        // Enough independent node pairs that work-stealing can even out their uneven sizes.
        let frontier = self.split_pairs(other, vec![(0, 0)], 32 * rayon::current_num_threads());
        let mut pairs: Vec<(u32, u32)> =
            frontier.par_iter().flat_map_iter(|&(a, b)| self.pairs_under(other, a, b)).collect();
        pairs.sort_unstable();
        pairs
    }

    /// Node pairs with overlapping boxes, refined breadth-first until there are `target` of them
    /// (parallel work items) or only leaf pairs are left.
    fn split_pairs(&self, other: &MeshIndex, mut pairs: Vec<(usize, usize)>, target: usize) -> Vec<(usize, usize)> {
        while pairs.len() < target {
            let mut next = Vec::with_capacity(pairs.len() * 2);
            let mut split_any = false;
            for (a, b) in pairs {
                match self.children_of_pair(other, a, b) {
                    Some(children) => {
                        split_any = true;
                        next.extend(children.into_iter().filter(|&(x, y)| self.nodes[x].bounds.overlaps(&other.nodes[y].bounds)));
                    }
                    None => next.push((a, b)),
                }
            }
            pairs = next;
            if !split_any {
                break;
            }
        }
        pairs.retain(|&(a, b)| self.nodes[a].bounds.overlaps(&other.nodes[b].bounds));
        pairs
    }

    /// The two pairs from splitting the larger internal node, or `None` for two leaves.
    fn children_of_pair(&self, other: &MeshIndex, a: usize, b: usize) -> Option<[(usize, usize); 2]> {
        let (na, nb) = (&self.nodes[a], &other.nodes[b]);
        let split_a = !na.is_leaf() && (nb.is_leaf() || na.bounds.extent().max_element() >= nb.bounds.extent().max_element());
        if split_a {
            Some([(a + 1, b), (na.right as usize, b)])
        } else if !nb.is_leaf() {
            Some([(a, b + 1), (a, nb.right as usize)])
        } else {
            None
        }
    }

    fn pairs_under(&self, other: &MeshIndex, a: usize, b: usize) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        let mut stack = vec![(a, b)];
        while let Some((a, b)) = stack.pop() {
            if !self.nodes[a].bounds.overlaps(&other.nodes[b].bounds) {
                continue;
            }
            match self.children_of_pair(other, a, b) {
                Some(children) => stack.extend(children),
                None => self.leaf_pairs(other, a, b, &mut out),
            }
        }
        out
    }

    fn leaf_pairs(&self, other: &MeshIndex, a: usize, b: usize, out: &mut Vec<(u32, u32)>) {
        let (na, nb) = (&self.nodes[a], &other.nodes[b]);
        let mut boxes_b = [Aabb::EMPTY; bvh::LEAF_SIZE];
        for (b, t) in boxes_b.iter_mut().zip(&other.tris[nb.start as usize..nb.end as usize]) {
            *b = Aabb::of(t);
        }
        for i in na.start as usize..na.end as usize {
            let ta = &self.tris[i];
            let ba = Aabb::of(ta);
            for (j, bb) in (nb.start as usize..nb.end as usize).zip(&boxes_b) {
                if ba.overlaps(bb) && tritri::overlap(ta, &other.tris[j]) {
                    out.push((self.ids[i], other.ids[j]));
                }
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests;
