//! Crossings of vertical lines (parallel to +z) with the mesh, counted watertight: every
//! triangle's edge functions are formed from corners translated to the line (Woop, Benthin &
//! Wald, "Watertight ray/triangle intersection", JCGT 2013), so two triangles sharing an edge see
//! exactly opposite values, and a line through an edge or a corner is given to exactly one side
//! by the rasterisation "top-left" rule. On a closed surface the signed crossings above a point
//! then sum exactly to its winding number.
use super::bvh::Node;
use glam::{DVec2, DVec3};

/// One crossing: height, and +1 where the surface faces +z (the line leaves an outward-facing
/// closed mesh there), −1 where it faces −z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    pub z: f64,
    pub sign: i32,
}

/// Crossings of the vertical line through (x, y) with triangles `tris` under `nodes`, unsorted.
pub fn crossings(nodes: &[Node], tris: &[[DVec3; 3]], x: f64, y: f64, above: f64, out: &mut Vec<Crossing>) {
    let misses = |b: &super::bvh::Aabb| x < b.min.x || x > b.max.x || y < b.min.y || y > b.max.y || b.max.z < above;
    // Most lines miss the whole mesh: decide that before allocating a stack.
    if nodes.first().is_none_or(|root| misses(&root.bounds)) {
        return;
    }
    let q = DVec2::new(x, y);
    let mut stack = Vec::with_capacity(64);
    stack.push(0usize);
    while let Some(i) = stack.pop() {
        if misses(&nodes[i].bounds) {
            continue;
        }
        let n = &nodes[i];
        if n.is_leaf() {
            out.extend(tris[n.start as usize..n.end as usize].iter().filter_map(|t| crossing(t, q)).filter(|c| c.z >= above));
        } else {
            stack.push(n.right as usize);
            stack.push(i + 1);
        }
    }
}

/// Crossings of the vertical line through (x, y) with a plain list of triangles.
pub fn crossings_of(tris: &[[DVec3; 3]], x: f64, y: f64, above: f64, out: &mut Vec<Crossing>) {
    let q = DVec2::new(x, y);
    out.extend(tris.iter().filter_map(|t| crossing(t, q)).filter(|c| c.z >= above));
}

fn crossing(t: &[DVec3; 3], q: DVec2) -> Option<Crossing> {
    let (a, b, c) = (t[0].truncate() - q, t[1].truncate() - q, t[2].truncate() - q);
    // w_k: twice the signed area of (line, the edge opposite corner k).
    let w = [perp(b, c), perp(c, a), perp(a, b)];
    let edges = [(b, c), (c, a), (a, b)];
    let sign = if w.iter().all(|&v| v >= 0.0) {
        1
    } else if w.iter().all(|&v| v <= 0.0) {
        -1
    } else {
        return None;
    };
    let covered = w.iter().zip(edges).all(|(&wk, (from, to))| wk != 0.0 || owns_edge((to - from) * sign as f64));
    let area = w[0] + w[1] + w[2];
    if !covered || area == 0.0 {
        return None;
    }
    let z = (w[0] * t[0].z + w[1] * t[1].z + w[2] * t[2].z) / area;
    Some(Crossing { z, sign })
}

/// Written out (no fused multiply-add) so that perp(u, v) == −perp(v, u) exactly.
fn perp(u: DVec2, v: DVec2) -> f64 {
    u.x * v.y - u.y * v.x
}

/// Tie-break for a line exactly on an edge, given the edge's direction in counter-clockwise
/// order: antisymmetric (exactly one of d and −d owns), so neighbours never both count.
fn owns_edge(d: DVec2) -> bool {
    d.y > 0.0 || (d.y == 0.0 && d.x < 0.0)
}
