//! GRAB's contact annotation (thesis §2.4.5 and Appendix A.2), per frame and over whole takes.
//!
//! Per frame, with the body posed and brought into the object's own frame:
//! 1. **Over-shooting.** Intersecting (body, object) triangle pairs are found exactly. The object
//!    triangles among them are clustered into connected "intersection rings" R_o (sharing a
//!    vertex after welding); the body triangles crossing ring k form its body ring R_b. Removing
//!    R_b's vertices cuts the body: the *penetrating sub-mesh* S_k is R_b plus every piece it cuts
//!    off except the largest (a piece that reaches the body away from the object counts as the
//!    largest). A ring whose S is contained in another ring's S is dropped: a finger through both
//!    walls of a cup cuts the same finger twice, and the inner-wall crossing's S lies within the
//!    outer one's (App. A.2). Per body part (the ring's majority part) only the ring with the
//!    largest S is kept. Object vertices *enclosed* by a kept ring (R_o plus what it cuts off the
//!    object, except the largest piece) are contact; so are body vertices whose nearest object
//!    point, within ε, lies on the enclosed surface (not, say, on the inner wall beside it).
//! 2. **Under-shooting.** Body vertices that are in no penetrating sub-mesh and whose part got no
//!    contact from step 1 are contact within ε of the object; object vertices within ε of those
//!    body triangles are contact.
//! 3. Each object contact vertex gets the part of the closest body point (the part of the
//!    triangle corner with the largest barycentric weight), as GRAB's label 1–55 = joint + 1.
//!
//! Distances are point-to-surface (the thesis measures "d_{o→b}" without saying to what; surfaces
//! make the result independent of mesh resolution). Body parts are the joint of largest skinning
//! weight per vertex. Bad input has defined results: an empty object or body gives no contact,
//! degenerate triangles never intersect, open or non-manifold meshes are cut where they connect.
use crate::metrics::{self, ContactConsistency, FootSliding, Penetration};
use crate::spatial::{Closest, MeshIndex};
use crate::take::{inverse_transform, StoredContacts, Take};
use hoikit_core::lbs::{self, Coeffs, ForwardInput, ForwardPlan};
use hoikit_core::mesh::TriMesh;
use hoikit_core::model::BodyModel;
use hoikit_core::rotation::{aa_to_mat, Mat3};
use hoikit_core::Result;
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// GRAB's proximity threshold ε_contact (thesis §2.4.5), metres.
pub const CONTACT_DISTANCE: f32 = 0.0045;

const NONE: u32 = u32::MAX;

/// The body's fixed data: triangles, the part of each vertex, and how many triangles use it.
pub struct BodyTopology {
    pub faces: Vec<[u32; 3]>,
    /// Joint index (0..J) per vertex.
    pub parts: Vec<u8>,
    valence: Vec<u32>,
}

impl BodyTopology {
    pub fn new(num_vertices: usize, faces: Vec<[u32; 3]>, parts: Vec<u8>) -> Self {
        let faces: Vec<[u32; 3]> = faces.into_iter().filter(|t| t.iter().all(|&i| (i as usize) < num_vertices)).collect();
        let mut parts = parts;
        parts.resize(num_vertices, 0);
        BodyTopology { valence: valence(num_vertices, &faces), faces, parts }
    }

    pub fn from_model(model: &BodyModel) -> Self {
        Self::new(model.num_vertices(), model.faces.clone(), vertex_parts(model))
    }

    pub fn num_vertices(&self) -> usize {
        self.parts.len()
    }
}

/// The joint of largest skinning weight for each vertex (0 for a vertex without weights).
pub fn vertex_parts(model: &BodyModel) -> Vec<u8> {
    (0..model.num_vertices())
        .map(|v| model.weights.of(v).fold((0usize, f32::MIN), |best, (j, w)| if w > best.1 { (j, w) } else { best }).0.min(254) as u8)
        .collect()
}

/// Triangles using each vertex; degenerate triangles count once per distinct corner.
fn valence(n: usize, faces: &[[u32; 3]]) -> Vec<u32> {
    let mut v = vec![0u32; n];
    for t in faces {
        for (k, &i) in t.iter().enumerate() {
            if !t[..k].contains(&i) {
                v[i as usize] += 1;
            }
        }
    }
    v
}

/// The object's fixed data in its own frame: the index for queries, and the welded topology
/// (exporters split vertices along UV seams; rings must not stop at a seam).
pub struct ObjectGeometry {
    pub mesh: TriMesh,
    pub index: MeshIndex,
    /// Welded vertex of each input vertex.
    weld: Vec<u32>,
    welded_faces: Vec<[u32; 3]>,
    welded_valence: Vec<u32>,
    /// Per triangle: (min, max) corners.
    boxes: Vec<([f32; 3], [f32; 3])>,
}

impl ObjectGeometry {
    pub fn new(mesh: TriMesh) -> Self {
        let n = mesh.positions.len();
        let triangles: Vec<[u32; 3]> = mesh.triangles.iter().copied().filter(|t| t.iter().all(|&i| (i as usize) < n)).collect();
        let mesh = TriMesh { positions: mesh.positions, triangles };
        let (weld, welded_count) = weld_ids(&mesh.positions);
        let welded_faces: Vec<[u32; 3]> = mesh.triangles.iter().map(|t| t.map(|i| weld[i as usize])).collect();
        let boxes = mesh.triangles.iter().map(|t| triangle_box(&mesh.positions, t)).collect();
        ObjectGeometry {
            index: MeshIndex::new(&mesh.positions, &mesh.triangles),
            welded_valence: valence(welded_count, &welded_faces),
            weld,
            welded_faces,
            boxes,
            mesh,
        }
    }
}

/// Welded id per vertex: vertices at bitwise-equal positions share one (−0 = +0), as `mesh::weld`.
fn weld_ids(positions: &[[f32; 3]]) -> (Vec<u32>, usize) {
    let mut ids: HashMap<[u32; 3], u32> = HashMap::with_capacity(positions.len());
    let weld = positions
        .iter()
        .map(|p| {
            let next = ids.len() as u32;
            *ids.entry(p.map(|c| (c + 0.0).to_bits())).or_insert(next)
        })
        .collect();
    (weld, ids.len())
}

fn triangle_box(positions: &[[f32; 3]], t: &[u32; 3]) -> ([f32; 3], [f32; 3]) {
    let c = t.map(|i| positions[i as usize]);
    (std::array::from_fn(|k| c[0][k].min(c[1][k]).min(c[2][k])), std::array::from_fn(|k| c[0][k].max(c[1][k]).max(c[2][k])))
}

fn boxes_overlap(a: &([f32; 3], [f32; 3]), b: &([f32; 3], [f32; 3])) -> bool {
    (0..3).all(|k| a.0[k] <= b.1[k] && b.0[k] <= a.1[k])
}

fn grow(b: ([f32; 3], [f32; 3]), by: f32) -> ([f32; 3], [f32; 3]) {
    (b.0.map(|x| x - by), b.1.map(|x| x + by))
}

fn bounds_of(points: impl Iterator<Item = [f32; 3]>) -> Option<([f32; 3], [f32; 3])> {
    points.fold(None, |acc, p| {
        let (lo, hi) = acc.unwrap_or((p, p));
        Some((std::array::from_fn(|k| lo[k].min(p[k])), std::array::from_fn(|k| hi[k].max(p[k]))))
    })
}

/// One frame's annotation: sorted vertex numbers in contact, and per object contact vertex its
/// GRAB label (joint + 1).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FrameContact {
    pub body: Vec<u32>,
    pub object: Vec<u32>,
    pub object_labels: Vec<u8>,
    /// Intersection rings found, and kept after the nesting and per-part rules.
    pub rings_found: u32,
    pub rings_kept: u32,
    /// Bounding box (min, max) of the intersecting triangles of both meshes, if any.
    pub intersection_box: Option<([f32; 3], [f32; 3])>,
}

/// A set of triangles of a mesh with its vertices renumbered locally; a vertex is on the
/// region's boundary when a triangle outside the region uses it too.
struct Region {
    tris: Vec<u32>,
    verts: Vec<u32>,
    local: Vec<u32>,
    boundary: Vec<bool>,
}

impl Region {
    fn new(faces: &[[u32; 3]], valence: &[u32], tris: Vec<u32>) -> Region {
        let mut local = vec![NONE; valence.len()];
        let (mut verts, mut used) = (Vec::new(), Vec::new());
        for &t in &tris {
            let f = faces[t as usize];
            for (k, &i) in f.iter().enumerate() {
                if f[..k].contains(&i) {
                    continue;
                }
                if local[i as usize] == NONE {
                    local[i as usize] = verts.len() as u32;
                    verts.push(i);
                    used.push(0u32);
                }
                used[local[i as usize] as usize] += 1;
            }
        }
        let boundary = verts.iter().zip(&used).map(|(&v, &u)| u < valence[v as usize]).collect();
        Region { tris, verts, local, boundary }
    }

    fn edges<'a>(&'a self, faces: &'a [[u32; 3]]) -> impl Iterator<Item = (usize, usize)> + 'a {
        self.tris.iter().flat_map(move |&t| {
            let f = faces[t as usize].map(|i| self.local[i as usize] as usize);
            [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])]
        })
    }

    /// What removing the `ring` vertices (local flags) cuts off: the ring plus every piece next to
    /// it except the largest, as local flags; and the ring vertices next to that largest piece
    /// (the "neck"). A piece touching the region boundary is the largest.
    fn cut_off(&self, faces: &[[u32; 3]], ring: &[bool]) -> (Vec<bool>, Vec<usize>) {
        let n = self.verts.len();
        let outside = n;
        let mut uf = UnionFind::new(n + 1);
        for (a, b) in self.edges(faces) {
            if !ring[a] && !ring[b] {
                uf.union(a, b);
            }
        }
        for v in (0..n).filter(|&v| self.boundary[v] && !ring[v]) {
            uf.union(v, outside);
        }
        let mut size = vec![0usize; n + 1];
        (0..n).filter(|&v| !ring[v]).for_each(|v| size[uf.find(v)] += 1);
        let mut adjacent: Vec<usize> = self.edges(faces).filter(|&(a, b)| ring[a] != ring[b]).map(|(a, b)| uf.find(if ring[a] { b } else { a })).collect();
        adjacent.sort_unstable();
        adjacent.dedup();
        let outside_root = uf.find(outside);
        let largest = adjacent.iter().copied().max_by_key(|&r| (r == outside_root, size[r], std::cmp::Reverse(r)));
        let mut members: Vec<bool> = ring.to_vec();
        for v in (0..n).filter(|&v| !ring[v]) {
            let r = uf.find(v);
            members[v] = Some(r) != largest && adjacent.binary_search(&r).is_ok();
        }
        let mut neck: Vec<usize> = match largest {
            Some(l) => self.edges(faces).filter(|&(a, b)| ring[a] != ring[b]).filter_map(|(a, b)| {
                let (r, other) = if ring[a] { (a, b) } else { (b, a) };
                (uf.find(other) == l).then_some(r)
            }).collect(),
            None => vec![],
        };
        neck.sort_unstable();
        neck.dedup();
        (members, neck)
    }
}

struct UnionFind(Vec<u32>);

impl UnionFind {
    fn new(n: usize) -> Self {
        UnionFind((0..n as u32).collect())
    }
    fn find(&mut self, mut x: usize) -> usize {
        while self.0[x] as usize != x {
            let up = self.0[self.0[x] as usize];
            self.0[x] = up;
            x = up as usize;
        }
        x
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            let (lo, hi) = (ra.min(rb), ra.max(rb));
            self.0[lo] = hi as u32; // the larger id as root keeps `outside` (the last id) a root
        }
    }
}

/// One intersection ring: its object and body triangles and the body sub-mesh it cuts off.
struct Ring {
    object_tris: Vec<u32>,
    part: u8,
    /// Penetrating sub-mesh, as flags over the body region's local vertices.
    submesh: Vec<bool>,
    size: usize,
    /// Mean of the neck vertices (where the sub-mesh joins the rest of the body), if any.
    neck: Option<[f64; 3]>,
    centroid: [f64; 3],
}

fn mean(points: impl Iterator<Item = [f32; 3]>) -> Option<[f64; 3]> {
    let (mut s, mut n) = ([0f64; 3], 0usize);
    for p in points {
        (0..3).for_each(|k| s[k] += p[k] as f64);
        n += 1;
    }
    (n > 0).then(|| s.map(|x| x / n as f64))
}

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum()
}

/// The frame's geometry: body vertices already in the object's frame.
struct Frame<'a> {
    body: &'a BodyTopology,
    verts: &'a [[f32; 3]],
    object: &'a ObjectGeometry,
    eps: f32,
    region: Region,
}

/// Annotates one frame; `verts` are the posed body vertices in the object's own frame.
pub fn annotate_frame(body: &BodyTopology, verts: &[[f32; 3]], object: &ObjectGeometry, eps: f32) -> FrameContact {
    let Some(obj_box) = object.index.bounds() else { return FrameContact::default() };
    if verts.len() != body.num_vertices() {
        return FrameContact::default();
    }
    let near = grow(obj_box, eps);
    let tris: Vec<u32> = (0..body.faces.len() as u32).filter(|&t| boxes_overlap(&triangle_box(verts, &body.faces[t as usize]), &near)).collect();
    if tris.is_empty() {
        return FrameContact::default();
    }
    let region = Region::new(&body.faces, &body.valence, tris);
    Frame { body, verts, object, eps, region }.annotate()
}

impl Frame<'_> {
    fn region_triangles(&self, keep: impl Fn(&[u32; 3]) -> bool) -> Vec<[u32; 3]> {
        self.region.tris.iter().map(|&t| self.body.faces[t as usize]).filter(|f| keep(f)).collect()
    }

    fn annotate(self) -> FrameContact {
        let body_all = Surface::new(self.verts, self.region_triangles(|_| true));
        let region_pts: Vec<[f32; 3]> = self.region.verts.iter().map(|&v| self.verts[v as usize]).collect();
        let to_object = self.object.index.closest_points(&region_pts, self.eps);
        let pairs = body_all.index.intersecting_triangle_pairs(&self.object.index);
        let rings = self.rings(&body_all.faces, &pairs);
        let kept = keep_rings(&rings);
        let n = self.region.verts.len();
        let mut excluded = vec![false; n];
        for r in &rings {
            excluded.iter_mut().zip(&r.submesh).for_each(|(e, &m)| *e |= m);
        }
        let touched: Vec<u8> = kept.iter().map(|&k| rings[k].part).collect();
        let enclosed = self.enclosed(&rings, &kept);
        let free_vertex = |v: usize| !excluded[v] && !touched.contains(&self.body.parts[self.region.verts[v] as usize]);

        let mut body: Vec<u32> = Vec::new();
        for (v, c) in to_object.iter().enumerate() {
            let Some(c) = c else { continue };
            let by_ring = self.object.welded_faces[c.triangle as usize].iter().any(|w| enclosed.contains_key(w));
            if by_ring || free_vertex(v) {
                body.push(self.region.verts[v]);
            }
        }
        body.sort_unstable();
        let free_faces = |f: &[u32; 3]| f.iter().all(|&i| free_vertex(self.region.local[i as usize] as usize));
        let free = (!rings.is_empty()).then(|| Surface::new(self.verts, self.region_triangles(free_faces)));
        let (object, object_labels) = self.object_contact(&body_all, free.as_ref().unwrap_or(&body_all), &enclosed);
        let intersection_box = self.intersection_box(&body_all.faces, &pairs);
        FrameContact { body, object, object_labels, rings_found: rings.len() as u32, rings_kept: kept.len() as u32, intersection_box }
    }

    fn intersection_box(&self, region_faces: &[[u32; 3]], pairs: &[(u32, u32)]) -> Option<([f32; 3], [f32; 3])> {
        let body = pairs.iter().flat_map(|&(b, _)| region_faces[b as usize].map(|i| self.verts[i as usize]));
        let pos = &self.object.mesh.positions;
        let object = pairs.iter().flat_map(|&(_, o)| self.object.mesh.triangles[o as usize].map(|i| pos[i as usize]));
        bounds_of(body.chain(object))
    }

    /// Intersection rings from the intersecting (region triangle, object triangle) pairs.
    fn rings(&self, region_faces: &[[u32; 3]], pairs: &[(u32, u32)]) -> Vec<Ring> {
        if pairs.is_empty() {
            return vec![];
        }
        let groups = object_ring_groups(&self.object.welded_faces, pairs);
        groups.into_iter().map(|(object_tris, body_tris)| self.ring(region_faces, object_tris, &body_tris)).collect()
    }

    fn ring(&self, region_faces: &[[u32; 3]], object_tris: Vec<u32>, body_tris: &[u32]) -> Ring {
        let n = self.region.verts.len();
        let mut flags = vec![false; n];
        let mut votes: HashMap<u8, usize> = HashMap::new();
        for &t in body_tris {
            for &v in &region_faces[t as usize] {
                let l = self.region.local[v as usize] as usize;
                if !flags[l] {
                    flags[l] = true;
                    *votes.entry(self.body.parts[v as usize]).or_default() += 1;
                }
            }
        }
        let part = votes.into_iter().max_by_key(|&(p, c)| (c, std::cmp::Reverse(p))).map_or(0, |(p, _)| p);
        let (submesh, neck) = self.region.cut_off(&self.body.faces, &flags);
        let size = submesh.iter().filter(|&&m| m).count();
        let neck = mean(neck.iter().map(|&l| self.verts[self.region.verts[l] as usize]));
        let pos = &self.object.mesh.positions;
        let centroid = mean(object_tris.iter().flat_map(|&t| self.object.mesh.triangles[t as usize].map(|i| pos[i as usize]))).unwrap_or_default();
        Ring { object_tris, part, submesh, size, neck, centroid }
    }

    /// Welded object vertices enclosed by the kept rings, with the ring's part.
    fn enclosed(&self, rings: &[Ring], kept: &[usize]) -> HashMap<u32, u8> {
        let mut out = HashMap::new();
        if kept.is_empty() {
            return out;
        }
        let body_box = bounds_of(self.region.verts.iter().map(|&v| self.verts[v as usize])).map(|b| grow(b, self.eps));
        let Some(body_box) = body_box else { return out };
        let tris: Vec<u32> = (0..self.object.boxes.len() as u32).filter(|&t| boxes_overlap(&self.object.boxes[t as usize], &body_box)).collect();
        let region = Region::new(&self.object.welded_faces, &self.object.welded_valence, tris);
        for &k in kept {
            let mut ring = vec![false; region.verts.len()];
            for &t in &rings[k].object_tris {
                for w in self.object.welded_faces[t as usize] {
                    let l = region.local[w as usize];
                    if l != NONE {
                        ring[l as usize] = true;
                    }
                }
            }
            let (members, _) = region.cut_off(&self.object.welded_faces, &ring);
            for (l, _) in members.iter().enumerate().filter(|(_, &m)| m) {
                out.entry(region.verts[l]).or_insert(rings[k].part);
            }
        }
        out
    }

    /// Object contact vertices (sorted) and their labels: those enclosed by a kept ring, and those
    /// within ε of the `proximity` surface (the body triangles free for the under-shooting step).
    fn object_contact(&self, body: &Surface, proximity: &Surface, enclosed: &HashMap<u32, u8>) -> (Vec<u32>, Vec<u8>) {
        let Some(body_box) = body.index.bounds() else { return (vec![], vec![]) };
        let near = grow(body_box, self.eps);
        let pos = &self.object.mesh.positions;
        let inside = |p: &[f32; 3]| (0..3).all(|k| near.0[k] <= p[k] && p[k] <= near.1[k]);
        let candidates: Vec<u32> = (0..pos.len() as u32).filter(|&o| inside(&pos[o as usize])).collect();
        let pts: Vec<[f32; 3]> = candidates.iter().map(|&o| pos[o as usize]).collect();
        let near_body = proximity.index.closest_points(&pts, self.eps);
        let (mut object, mut labels) = (Vec::new(), Vec::new());
        for (i, &o) in candidates.iter().enumerate() {
            let part = match enclosed.get(&self.object.weld[o as usize]) {
                Some(&ring_part) => body.index.closest_point(pts[i]).map_or(ring_part, |c| body.part_at(&c, &self.body.parts)),
                None => match near_body[i] {
                    Some(c) => proximity.part_at(&c, &self.body.parts),
                    None => continue,
                },
            };
            object.push(o);
            labels.push(part.saturating_add(1));
        }
        (object, labels)
    }
}

/// Body triangles (vertex numbers of the whole body) and their index.
struct Surface {
    faces: Vec<[u32; 3]>,
    index: MeshIndex,
}

impl Surface {
    fn new(verts: &[[f32; 3]], faces: Vec<[u32; 3]>) -> Self {
        Surface { index: MeshIndex::new(verts, &faces), faces }
    }

    /// The part at a closest point: that of the corner with the largest barycentric weight.
    fn part_at(&self, c: &Closest, parts: &[u8]) -> u8 {
        let f = self.faces[c.triangle as usize];
        let k = (0..3).max_by(|&a, &b| c.bary[a].total_cmp(&c.bary[b])).unwrap_or(0);
        parts[f[k] as usize]
    }
}

/// Clusters the object triangles of the pairs into rings (sharing a welded vertex) and gives
/// each ring the body triangles that cross it: [(object triangles, body triangles)].
fn object_ring_groups(welded_faces: &[[u32; 3]], pairs: &[(u32, u32)]) -> Vec<(Vec<u32>, Vec<u32>)> {
    let mut object_tris: Vec<u32> = pairs.iter().map(|p| p.1).collect();
    object_tris.sort_unstable();
    object_tris.dedup();
    let mut uf = UnionFind::new(object_tris.len());
    let mut first_at: HashMap<u32, usize> = HashMap::new();
    for (slot, &t) in object_tris.iter().enumerate() {
        for w in welded_faces[t as usize] {
            match first_at.get(&w) {
                Some(&other) => uf.union(slot, other),
                None => {
                    first_at.insert(w, slot);
                }
            }
        }
    }
    let mut group_of: HashMap<usize, usize> = HashMap::new();
    let mut groups: Vec<(Vec<u32>, Vec<u32>)> = Vec::new();
    for (slot, &t) in object_tris.iter().enumerate() {
        let root = uf.find(slot);
        let g = *group_of.entry(root).or_insert_with(|| {
            groups.push((vec![], vec![]));
            groups.len() - 1
        });
        groups[g].0.push(t);
    }
    for &(b, o) in pairs {
        let slot = object_tris.binary_search(&o).unwrap_or(0);
        let g = group_of[&uf.find(slot)];
        groups[g].1.push(b);
    }
    for g in &mut groups {
        g.1.sort_unstable();
        g.1.dedup();
    }
    groups
}

fn is_subset(a: &[bool], b: &[bool]) -> bool {
    a.iter().zip(b).all(|(&x, &y)| !x || y)
}

/// The rings that stay: not nested in another ring's sub-mesh (for equal sub-meshes, the one
/// nearer the neck, i.e. the first wall the body crosses), then per part the largest.
fn keep_rings(rings: &[Ring]) -> Vec<usize> {
    let nested = |j: usize| {
        rings.iter().enumerate().any(|(k, rk)| {
            let rj = &rings[j];
            if k == j || !is_subset(&rj.submesh, &rk.submesh) {
                return false;
            }
            if rk.size > rj.size {
                return true;
            }
            // Equal sub-meshes: the same body triangles cross both walls.
            match (rk.neck, rj.neck) {
                (Some(nk), Some(nj)) => {
                    let (dk, dj) = (dist2(rk.centroid, nk), dist2(rj.centroid, nj));
                    dk < dj || (dk == dj && k < j)
                }
                _ => false,
            }
        })
    };
    let survivors: Vec<usize> = (0..rings.len()).filter(|&j| !nested(j)).collect();
    let mut best: HashMap<u8, usize> = HashMap::new();
    for &j in &survivors {
        let e = best.entry(rings[j].part).or_insert(j);
        if rings[j].size > rings[*e].size {
            *e = j;
        }
    }
    let mut kept: Vec<usize> = best.into_values().collect();
    kept.sort_unstable();
    kept
}

// ------------------------------------------------------------------------------ whole takes

/// GRAB's contact-frame rule (thesis §3, GrabNet data): the object lifted at least this far
/// from its start (metres) ...
pub const LIFT_DISTANCE: f32 = 0.005;
/// ... and at least this many body vertices in contact.
pub const MIN_CONTACT_VERTICES: usize = 50;
/// Column spacing of the penetration volume (metres): 1.4 % error on a 6.5 cm³ lens (metrics.rs).
pub const VOLUME_VOXEL: f32 = 0.002;
/// Foot sliding threshold of the thesis (§4.5.2), metres per frame.
pub const FOOT_SLIDING: f32 = 0.01;

#[derive(Debug, Clone)]
pub struct Options {
    pub epsilon: f32,
    pub lift_distance: f32,
    pub min_contact_vertices: usize,
    /// Frames posed at once: bounds memory (one chunk of SMPL-X vertices is chunk × 126 kB).
    pub chunk_frames: usize,
    pub correctives: bool,
    pub voxel: f32,
    pub foot_sliding: f32,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            epsilon: CONTACT_DISTANCE,
            lift_distance: LIFT_DISTANCE,
            min_contact_vertices: MIN_CONTACT_VERTICES,
            chunk_frames: 256,
            correctives: true,
            voxel: VOLUME_VOXEL,
            foot_sliding: FOOT_SLIDING,
        }
    }
}

/// Shared with a caller on another thread: frames done out of the total, and a cancel request.
#[derive(Debug, Default)]
pub struct Progress {
    pub done: AtomicUsize,
    pub total: AtomicUsize,
    pub cancel: AtomicBool,
}

/// A take's annotation. Per-frame vertex lists are stored compressed (CSR: frame f's body
/// contact vertices are `body_indices[body_offsets[f]..body_offsets[f + 1]]`), so a long take
/// costs memory in proportion to its contacts, not its frames × vertices.
#[derive(Debug, Clone, Default)]
pub struct TakeContacts {
    pub num_frames: usize,
    pub body_vertices: usize,
    pub object_vertices: usize,
    pub body_offsets: Vec<u64>,
    pub body_indices: Vec<u32>,
    pub object_offsets: Vec<u64>,
    pub object_indices: Vec<u32>,
    /// GRAB label (joint + 1) of each entry of `object_indices`.
    pub object_labels: Vec<u8>,
    /// Frames in contact, per vertex.
    pub body_heatmap: Vec<u32>,
    pub object_heatmap: Vec<u32>,
    pub rings_found: Vec<u32>,
    pub rings_kept: Vec<u32>,
    /// Object centroid height above its first frame's, per frame (metres).
    pub lift: Vec<f32>,
    pub lifted: Vec<bool>,
    pub contact_frames: Vec<bool>,
    /// Runs of contact frames: (first, last), inclusive.
    pub grasps: Vec<(usize, usize)>,
    /// Per frame: body vertices inside the object and their depths (`metrics::penetration`).
    pub penetration: Vec<Penetration>,
    /// Per frame: volume inside both body and object, cm³ (`metrics::penetration_volume`).
    pub penetration_volume: Vec<f32>,
    /// Frames whose lowest body vertex moves more than `Options::foot_sliding` to the next:
    /// (sliding, judged).
    pub foot_sliding: (usize, usize),
    /// Against the labels stored with the take (GRAB's own), when it has them.
    pub reference: Option<Comparison>,
    pub warnings: Vec<String>,
}

/// Contact ratio and contact consistency of one annotation against a reference one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Comparison {
    pub contact_ratio: Option<f64>,
    pub consistency: ContactConsistency,
}

impl TakeContacts {
    fn new(frames: usize, body_vertices: usize, object_vertices: usize) -> Self {
        TakeContacts {
            num_frames: frames,
            body_vertices,
            object_vertices,
            body_offsets: vec![0],
            object_offsets: vec![0],
            body_heatmap: vec![0; body_vertices],
            object_heatmap: vec![0; object_vertices],
            ..Default::default()
        }
    }

    /// Stored per-frame labels as an annotation, for comparisons.
    pub fn from_stored(s: &StoredContacts, frames: usize) -> Self {
        let mut t = TakeContacts::new(frames, s.body_width, s.object_width);
        (t.body_offsets, t.body_indices) = (s.body_offsets.clone(), s.body_indices.clone());
        (t.object_offsets, t.object_indices, t.object_labels) = (s.object_offsets.clone(), s.object_indices.clone(), s.object_labels.clone());
        t.body_indices.iter().for_each(|&v| t.body_heatmap[v as usize] += 1);
        t.object_indices.iter().for_each(|&v| t.object_heatmap[v as usize] += 1);
        t
    }

    fn push(&mut self, c: FrameContact) {
        c.body.iter().for_each(|&v| self.body_heatmap[v as usize] += 1);
        c.object.iter().for_each(|&v| self.object_heatmap[v as usize] += 1);
        self.body_indices.extend_from_slice(&c.body);
        self.body_offsets.push(self.body_indices.len() as u64);
        self.object_indices.extend_from_slice(&c.object);
        self.object_labels.extend_from_slice(&c.object_labels);
        self.object_offsets.push(self.object_indices.len() as u64);
        self.rings_found.push(c.rings_found);
        self.rings_kept.push(c.rings_kept);
    }

    pub fn body_count(&self, f: usize) -> usize {
        (self.body_offsets[f + 1] - self.body_offsets[f]) as usize
    }
    pub fn object_count(&self, f: usize) -> usize {
        (self.object_offsets[f + 1] - self.object_offsets[f]) as usize
    }

    /// The lift and count rule, and the grasps (runs of contact frames).
    fn finish(&mut self, heights: &[f32], opts: &Options) {
        let h0 = heights.first().copied().unwrap_or(0.0);
        self.lift = heights.iter().map(|h| h - h0).collect();
        self.lifted = self.lift.iter().map(|d| d.abs() >= opts.lift_distance).collect();
        self.contact_frames = (0..self.num_frames).map(|f| self.lifted[f] && self.body_count(f) >= opts.min_contact_vertices).collect();
        self.grasps = runs(&self.contact_frames);
    }
}

/// Contact ratio (of the reference's contact frames, the share where `ours` has contact too)
/// and contact consistency (per reference grasp frame, the chamfer distance between the two
/// object contact sets in the object's frame), both as defined in `metrics`.
pub fn compare(reference: &TakeContacts, ours: &TakeContacts, object_vertices: &[[f32; 3]]) -> std::result::Result<Comparison, String> {
    if reference.num_frames != ours.num_frames || reference.object_vertices != ours.object_vertices || ours.object_vertices != object_vertices.len() {
        return Err(format!(
            "the reference has {} frames × {} object vertices, the annotation {} × {}",
            reference.num_frames, reference.object_vertices, ours.num_frames, ours.object_vertices
        ));
    }
    let contact_ratio = metrics::contact_ratio(&reference.contact_frames, &ours.contact_frames).map_err(|e| e.0)?;
    let (mut grasp_frames, mut without, mut sum) = (0usize, 0usize, 0f64);
    for f in (0..ours.num_frames).filter(|&f| reference.object_count(f) > 0) {
        let mask = |c: &TakeContacts| {
            let mut m = vec![false; c.object_vertices];
            c.object_indices[c.object_offsets[f] as usize..c.object_offsets[f + 1] as usize].iter().for_each(|&v| m[v as usize] = true);
            m
        };
        let one = metrics::contact_consistency(object_vertices, &mask(reference), &mask(ours)).map_err(|e| e.0)?;
        grasp_frames += 1;
        match one.cc {
            Some(d) => sum += d,
            None => without += 1,
        }
    }
    let measured = grasp_frames - without;
    let cc = (measured > 0).then(|| sum / measured as f64);
    Ok(Comparison { contact_ratio, consistency: ContactConsistency { cc, grasp_frames, frames_without_contact: without } })
}

/// Maximal runs of `true`, as inclusive (first, last).
pub fn runs(flags: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &f) in flags.iter().chain(std::iter::once(&false)).enumerate() {
        match (f, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push((s, i - 1));
                start = None;
            }
            _ => {}
        }
    }
    out
}

/// Warnings about an object that the annotation handles in a defined but special way.
pub fn object_warnings(object: &ObjectGeometry, name: &str) -> Vec<String> {
    let mut w = Vec::new();
    if object.index.is_empty() {
        w.push(format!("{name}: the object mesh has no usable triangles; there is no contact"));
        return w;
    }
    if object.index.dropped_triangles() > 0 {
        w.push(format!("{name}: {} object triangles with a bad index or non-finite corner were left out", object.index.dropped_triangles()));
    }
    if !object.index.is_closed() {
        w.push(format!("{name}: the object mesh is open or non-manifold; intersection rings are cut where it connects"));
    }
    w
}

/// Annotates every frame of a take in chunks of `opts.chunk_frames` (posing, then the frames of
/// the chunk in parallel), with the per-frame metrics. Returns `None` when `progress.cancel` was set.
pub fn annotate_take(base: &BodyModel, take: &Take, opts: &Options, progress: &Progress) -> Result<Option<TakeContacts>> {
    let mut warnings = take.warnings.clone();
    let model = take.body_model(base, &mut warnings)?;
    let poses = take.full_pose(&model)?;
    let body = BodyTopology::from_model(&model);
    let object = ObjectGeometry::new(take.object.mesh.clone());
    warnings.extend(object_warnings(&object, &take.path.display().to_string()));
    let (f, v) = (take.num_frames, model.num_vertices());
    let bad = |m: String| hoikit_core::ModelError::invalid(&take.path, m);
    let mut foot = FootSliding::new(opts.foot_sliding, take.up_axis).map_err(|e| bad(e.0))?;
    progress.total.store(f, Ordering::Relaxed);
    progress.done.store(0, Ordering::Relaxed);
    let jb = ForwardPlan::new(&model);
    let mut out = TakeContacts::new(f, v, object.mesh.positions.len());
    for start in (0..f).step_by(opts.chunk_frames.max(1)) {
        if progress.cancel.load(Ordering::Relaxed) {
            return Ok(None);
        }
        let end = (start + opts.chunk_frames.max(1)).min(f);
        let verts = pose_chunk(&model, &jb, take, &poses, start..end, opts.correctives)?;
        let frames: Vec<std::result::Result<(FrameContact, Penetration, f32), String>> = verts
            .par_chunks_exact(v.max(1))
            .enumerate()
            .map(|(i, world)| {
                let fi = start + i;
                let (r, t) = (&take.object.rotations[fi], &take.object.translations[fi]);
                let local: Vec<[f32; 3]> = world.iter().map(|&p| inverse_transform(r, t, p)).collect();
                let c = annotate_frame(&body, &local, &object, opts.epsilon);
                let (pen, volume) = frame_metrics(&body, &local, &object, &c, opts.voxel)?;
                progress.done.fetch_add(1, Ordering::Relaxed);
                Ok((c, pen, volume))
            })
            .collect();
        for (frame, world) in frames.into_iter().zip(verts.chunks_exact(v.max(1))) {
            let (c, pen, volume) = frame.map_err(bad)?;
            out.push(c);
            out.penetration.push(pen);
            out.penetration_volume.push(volume);
            foot.push(world).map_err(|e| bad(e.0))?;
        }
    }
    out.foot_sliding = foot.counts();
    out.finish(&take.object_heights, opts);
    if let Some(stored) = &take.stored {
        out.reference = stored_comparison(stored, &out, take, &object, opts, &mut warnings);
    }
    out.warnings = warnings;
    Ok(Some(out))
}

/// The comparison with the take's stored labels, or a warning why there is none.
fn stored_comparison(stored: &StoredContacts, ours: &TakeContacts, take: &Take, object: &ObjectGeometry, opts: &Options, warnings: &mut Vec<String>) -> Option<Comparison> {
    if stored.body_width != ours.body_vertices {
        let msg = format!("{}: the stored contact labels are for {} body vertices, the body has {}; no comparison", take.path.display(), stored.body_width, ours.body_vertices);
        warnings.push(msg);
        return None;
    }
    let mut reference = TakeContacts::from_stored(stored, ours.num_frames);
    reference.finish(&take.object_heights, opts);
    compare(&reference, ours, &object.mesh.positions).map_err(|e| warnings.push(format!("{}: {e}", take.path.display()))).ok()
}

/// Penetration depths of the body vertices inside the object, and the volume inside both.
/// The intersection lies within the box of the intersecting triangles and the body vertices
/// inside the object, so the volume's columns are taken over that box only (without either,
/// the volume is 0: an object wholly inside the body without touching its surface is missed).
fn frame_metrics(body: &BodyTopology, local: &[[f32; 3]], object: &ObjectGeometry, c: &FrameContact, voxel: f32) -> std::result::Result<(Penetration, f32), String> {
    let Some((lo, hi)) = object.index.bounds() else { return Ok((Penetration::default(), 0.0)) };
    let in_box: Vec<[f32; 3]> = local.iter().filter(|p| (0..3).all(|k| lo[k] <= p[k] && p[k] <= hi[k])).copied().collect();
    let winding = object.index.winding_numbers(&in_box);
    let inside: Vec<[f32; 3]> = in_box.iter().zip(&winding).filter(|(_, &w)| w > 0.5).map(|(p, _)| *p).collect();
    let pen = metrics::penetration(&object.index, &inside);
    let boxes = bounds_of(inside.iter().copied()).into_iter().chain(c.intersection_box);
    let Some(region) = boxes.reduce(|a, b| (std::array::from_fn(|k| a.0[k].min(b.0[k])), std::array::from_fn(|k| a.1[k].max(b.1[k])))) else {
        return Ok((pen, 0.0));
    };
    Ok((pen, intersection_volume(&body.faces, local, &object.index, voxel, region)? as f32))
}

/// `metrics::penetration_volume` (same midpoint rule over vertical columns `voxel` apart) with
/// two changes that make it affordable every frame: the columns cover only `region`, a box that
/// holds the whole intersection (a finger in a cup: ~50 columns instead of ~2,000), and the
/// body's inside intervals come from the signed crossings of each column with the body
/// triangles over `region` (exact for a closed body), so the deforming body needs no index of its
/// own (building one, with its topology pass, costs more than the rest of the frame). cm³.
fn intersection_volume(faces: &[[u32; 3]], verts: &[[f32; 3]], object: &MeshIndex, voxel: f32, region: ([f32; 3], [f32; 3])) -> std::result::Result<f64, String> {
    let h = voxel as f64;
    let (lo, hi) = (region.0.map(f64::from), region.1.map(f64::from));
    let (nx, ny) = (((hi[0] - lo[0]) / h).ceil().max(1.0) as usize, ((hi[1] - lo[1]) / h).ceil().max(1.0) as usize);
    if nx.saturating_mul(ny) > metrics::MAX_COLUMNS {
        return Err(format!("{nx} × {ny} columns at {voxel} m is more than {}; use a larger voxel size", metrics::MAX_COLUMNS));
    }
    let (cx, cy) = ((lo[0] + hi[0] - nx as f64 * h) / 2.0, (lo[1] + hi[1] - ny as f64 * h) / 2.0);
    let over = |t: &[[f64; 3]; 3]| {
        let (x0, x1) = (t[0][0].min(t[1][0]).min(t[2][0]), t[0][0].max(t[1][0]).max(t[2][0]));
        let (y0, y1) = (t[0][1].min(t[1][1]).min(t[2][1]), t[0][1].max(t[1][1]).max(t[2][1]));
        x1 >= cx && x0 <= cx + nx as f64 * h && y1 >= cy && y0 <= cy + ny as f64 * h
    };
    let prism: Vec<[[f64; 3]; 3]> = faces.iter().map(|f| f.map(|i| verts[i as usize].map(f64::from))).filter(over).collect();
    let columns = (0..ny).flat_map(|j| (0..nx).map(move |i| (i, j)));
    let length: f64 = columns
        .map(|(i, j)| {
            let (x, y) = (cx + (i as f64 + 0.5) * h, cy + (j as f64 + 0.5) * h);
            common_length(&body_intervals(&prism, x, y), &object.inside_intervals(x, y))
        })
        .sum();
    Ok(length * h * h * 1e6)
}

/// Total length of the overlap of two sorted lists of disjoint intervals.
fn common_length(a: &[(f64, f64)], b: &[(f64, f64)]) -> f64 {
    let (mut i, mut j, mut total) = (0, 0, 0.0);
    while i < a.len() && j < b.len() {
        total += (a[i].1.min(b[j].1) - a[i].0.max(b[j].0)).max(0.0);
        if a[i].1 < b[j].1 { i += 1 } else { j += 1 }
    }
    total
}

/// Where the vertical line through (x, y) is inside a closed mesh (winding ≥ 1 counted up from
/// below): each triangle over the point is a crossing, entering where it faces down.
fn body_intervals(tris: &[[[f64; 3]; 3]], x: f64, y: f64) -> Vec<(f64, f64)> {
    let mut hits: Vec<(f64, i32)> = tris.iter().filter_map(|t| crossing(t, x, y)).collect();
    hits.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    let (mut w, mut out): (i32, Vec<(f64, f64)>) = (0, Vec::new());
    for pair in hits.windows(2) {
        w += pair[0].1;
        if w >= 1 && pair[1].0 > pair[0].0 {
            match out.last_mut() {
                Some(last) if last.1 == pair[0].0 => last.1 = pair[1].0,
                _ => out.push((pair[0].0, pair[1].0)),
            }
        }
    }
    out
}

/// The height and sign (+1 entering, facing down; −1 leaving) at which the vertical line
/// through (x, y) crosses triangle `t`. A point on a shared edge belongs to exactly one of the
/// two triangles (the top-left rule of rasterisers); triangles seen edge-on are never crossed.
fn crossing(t: &[[f64; 3]; 3], x: f64, y: f64) -> Option<(f64, i32)> {
    let edge = |u: &[f64; 3], v: &[f64; 3]| (v[0] - u[0]) * (y - u[1]) - (v[1] - u[1]) * (x - u[0]);
    let area = (t[1][0] - t[0][0]) * (t[2][1] - t[0][1]) - (t[1][1] - t[0][1]) * (t[2][0] - t[0][0]);
    if area == 0.0 || !area.is_finite() {
        return None;
    }
    let s = area.signum();
    let mut w = [0.0; 3];
    for (k, (u, v)) in [(1, 2), (2, 0), (0, 1)].into_iter().enumerate() {
        let e = s * edge(&t[u], &t[v]);
        let (dx, dy) = (s * (t[v][0] - t[u][0]), s * (t[v][1] - t[u][1]));
        let top_left = dy < 0.0 || (dy == 0.0 && dx > 0.0);
        if e < 0.0 || (e == 0.0 && !top_left) {
            return None;
        }
        w[k] = e;
    }
    let sum = w[0] + w[1] + w[2];
    let z = (w[0] * t[0][2] + w[1] * t[1][2] + w[2] * t[2][2]) / sum;
    Some((z, if area > 0.0 { -1 } else { 1 }))
}

/// Posed world vertices (frames × V) of `frames`.
fn pose_chunk(model: &BodyModel, jb: &ForwardPlan, take: &Take, poses: &[f32], frames: std::ops::Range<usize>, correctives: bool) -> Result<Vec<[f32; 3]>> {
    let (v, j, n) = (model.num_vertices(), model.num_joints(), frames.len());
    let rotmats: Vec<Mat3> = poses[frames.start * j * 3..frames.end * j * 3].chunks_exact(3).map(|a| aa_to_mat([a[0], a[1], a[2]])).collect();
    let betas = if take.betas.is_empty() { Coeffs::None } else { Coeffs::Shared(&take.betas) };
    let w = take.expression_width;
    let expression = if w == 0 { Coeffs::None } else { Coeffs::PerFrame { data: &take.expression[frames.start * w..frames.end * w], width: w } };
    let transl = Coeffs::PerFrame { data: &take.trans[frames.start * 3..frames.end * 3], width: 3 };
    let input = ForwardInput { rotmats: &rotmats, betas, expression, transl, correctives };
    let (mut verts, mut joints) = (vec![0f32; n * v * 3], vec![0f32; n * j * 3]);
    lbs::forward(model, jb, &input, &mut verts, &mut joints)?;
    Ok(verts.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}
#[cfg(test)]
mod tests {
    use super::*;

    /// A UV sphere (outward, counter-clockwise), or inward-facing when `inward`.
    fn sphere(centre: [f32; 3], r: f32, rings: u32, segs: u32, inward: bool) -> TriMesh {
        let mut positions = vec![[centre[0], centre[1], centre[2] + r]];
        for i in 1..rings {
            let th = std::f32::consts::PI * i as f32 / rings as f32;
            for j in 0..segs {
                let ph = 2.0 * std::f32::consts::PI * j as f32 / segs as f32;
                positions.push([centre[0] + r * th.sin() * ph.cos(), centre[1] + r * th.sin() * ph.sin(), centre[2] + r * th.cos()]);
            }
        }
        positions.push([centre[0], centre[1], centre[2] - r]);
        let last = positions.len() as u32 - 1;
        let at = |i: u32, j: u32| 1 + (i - 1) * segs + j % segs;
        let mut triangles = Vec::new();
        for j in 0..segs {
            triangles.push([0, at(1, j), at(1, j + 1)]);
            triangles.push([last, at(rings - 1, j + 1), at(rings - 1, j)]);
            for i in 1..rings - 1 {
                let (a, b, c, d) = (at(i, j), at(i, j + 1), at(i + 1, j), at(i + 1, j + 1));
                triangles.push([a, c, b]);
                triangles.push([b, c, d]);
            }
        }
        if inward {
            triangles.iter_mut().for_each(|t| t.swap(1, 2));
        }
        TriMesh { positions, triangles }
    }

    /// A closed tube of radius `r` along +X from `x0` to `x1` (at y = z = 0), `rings` cross
    /// sections, capped; the vertex part is 1 before `split_x` and 2 after it.
    fn finger(x0: f32, x1: f32, r: f32, rings: u32, segs: u32, split_x: f32) -> (Vec<[f32; 3]>, BodyTopology) {
        let mut p = vec![[x0, 0.0, 0.0]];
        for i in 0..rings {
            let x = x0 + (x1 - x0) * i as f32 / (rings - 1) as f32;
            for j in 0..segs {
                let a = 2.0 * std::f32::consts::PI * j as f32 / segs as f32;
                p.push([x, r * a.cos(), r * a.sin()]);
            }
        }
        p.push([x1, 0.0, 0.0]);
        let last = p.len() as u32 - 1;
        let at = |i: u32, j: u32| 1 + i * segs + j % segs;
        let mut f = Vec::new();
        for j in 0..segs {
            f.push([0, at(0, j + 1), at(0, j)]);
            f.push([last, at(rings - 1, j), at(rings - 1, j + 1)]);
            for i in 0..rings - 1 {
                let (a, b, c, d) = (at(i, j), at(i, j + 1), at(i + 1, j), at(i + 1, j + 1));
                f.push([a, b, c]);
                f.push([b, d, c]);
            }
        }
        let parts = p.iter().map(|q| if q[0] < split_x { 1 } else { 2 }).collect();
        let body = BodyTopology::new(p.len(), f, parts);
        (p, body)
    }

    fn norm(p: [f32; 3]) -> f32 {
        (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
    }

    /// A hollow ball: outer radius `r`, wall `w` (the inner surface faces the cavity).
    fn shell(r: f32, w: f32) -> TriMesh {
        let mut m = sphere([0.0; 3], r, 64, 128, false);
        m.append(&sphere([0.0; 3], r - w, 64, 128, true));
        m
    }

    #[test]
    fn proximity_contact_matches_the_analytic_distance() {
        let object = ObjectGeometry::new(sphere([0.0; 3], 0.05, 96, 192, false));
        // A ball 3 mm above the object ball, so caps of both come within ε.
        let ball = sphere([0.0, 0.0, 0.05 + 0.003 + 0.02], 0.02, 48, 96, false);
        let body = BodyTopology::new(ball.positions.len(), ball.triangles.clone(), vec![7; ball.positions.len()]);
        let c = annotate_frame(&body, &ball.positions, &object, CONTACT_DISTANCE);
        assert_eq!(c.rings_found, 0);
        for (v, p) in ball.positions.iter().enumerate() {
            let d = norm(*p) - 0.05; // distance to the true sphere; the mesh is within 0.03 mm
            let labelled = c.body.binary_search(&(v as u32)).is_ok();
            if (d - CONTACT_DISTANCE).abs() > 5e-5 {
                assert_eq!(labelled, d <= CONTACT_DISTANCE, "body vertex {v} at {d}");
            }
        }
        assert!(c.body.len() > 10 && c.object.len() > 10);
        let centre = [0.0, 0.0, 0.073];
        for (&o, &label) in c.object.iter().zip(&c.object_labels) {
            let d = norm(std::array::from_fn(|k| object.mesh.positions[o as usize][k] - centre[k])) - 0.02;
            assert!(d <= CONTACT_DISTANCE + 5e-5, "object vertex {o} at {d}");
            assert_eq!(label, 8);
        }
    }

    #[test]
    fn a_finger_through_both_walls_touches_only_the_outer_surface() {
        let (r, w) = (0.05, 0.005);
        let object = ObjectGeometry::new(shell(r, w));
        // From outside (x = 0.09) inwards through both walls, tip 1.5 cm into the cavity; the
        // part changes between the walls, so the per-part rule alone would keep both rings.
        let (mut verts, body) = finger(-0.09, 0.0, 0.008, 90, 24, -0.0775);
        verts.iter_mut().for_each(|p| p[0] = -p[0] - 0.03); // tip at x = -0.03 (|x| < r − w)
        let body = BodyTopology::new(verts.len(), body.faces.iter().map(|t| [t[0], t[2], t[1]]).collect(), body.parts.clone());
        let c = annotate_frame(&body, &verts, &object, CONTACT_DISTANCE);
        assert_eq!((c.rings_found, c.rings_kept), (2, 1));
        let radius = |o: &u32| norm(object.mesh.positions[*o as usize]);
        assert!(c.object.iter().all(|o| (radius(o) - r).abs() < 1e-4), "inner-wall vertices labelled");
        let near_crossing = c.object.iter().filter(|&&o| object.mesh.positions[o as usize][0] > 0.048).count();
        assert!(near_crossing >= 8, "{near_crossing} outer-wall vertices at the crossing");
        // The finger where it leaves the inner wall lies within ε of it but is not in contact.
        assert!(c.body.iter().all(|&v| verts[v as usize][0] > r - w - 0.001));
    }

    #[test]
    fn intersection_volume_matches_the_metric_and_the_lens() {
        let (r, d) = (0.04f32, 0.05f32);
        let body = sphere([0.0; 3], r, 64, 128, false);
        let object = sphere([0.0, 0.0, d], r, 64, 128, false);
        let (bi, oi) = (MeshIndex::new(&body.positions, &body.triangles), MeshIndex::new(&object.positions, &object.triangles));
        let whole = metrics::penetration_volume(&bi, &oi, 0.001).unwrap();
        let region = ([-r, -r, d - r], [r, r, r]);
        let ours = intersection_volume(&body.triangles, &body.positions, &oi, 0.001, region).unwrap();
        let (r, d) = (r as f64, d as f64);
        let lens = std::f64::consts::PI * (2.0 * r - d).powi(2) * (d * d + 4.0 * d * r) / (12.0 * d) * 1e6;
        assert!((ours / whole - 1.0).abs() < 0.005, "{ours} vs metrics {whole}");
        assert!((ours / lens - 1.0).abs() < 0.02, "{ours} vs lens {lens}");
        // A box on its own vertex grid: every column hits edges and corners, each counted once.
        let cube = TriMesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0], [0.0, 1.0, 1.0]],
            triangles: vec![[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]],
        };
        let ci = MeshIndex::new(&cube.positions, &cube.triangles);
        let v = intersection_volume(&cube.triangles, &cube.positions, &ci, 0.25, ([0.0; 3], [1.0; 3])).unwrap();
        assert!((v - 1e6).abs() < 1e-6, "{v}");
    }
}
