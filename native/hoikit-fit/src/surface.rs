//! The body surface for marker placement: vertex→face adjacency, area-weighted vertex normals,
//! closest points on triangles and re-projection of a slid marker onto nearby faces.
use glam::DVec3;

pub struct Surface {
    pub faces: Vec<[u32; 3]>,
    offsets: Vec<u32>,
    incident: Vec<u32>,
}

pub fn vertex(verts: &[f32], v: u32) -> DVec3 {
    let i = v as usize * 3;
    DVec3::new(verts[i] as f64, verts[i + 1] as f64, verts[i + 2] as f64)
}

impl Surface {
    pub fn new(num_vertices: usize, faces: &[[u32; 3]]) -> Self {
        let mut count = vec![0u32; num_vertices + 1];
        faces.iter().flatten().for_each(|&v| count[v as usize + 1] += 1);
        for i in 0..num_vertices {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut incident = vec![0u32; count[num_vertices] as usize];
        for (f, tri) in faces.iter().enumerate() {
            for &v in tri {
                incident[fill[v as usize] as usize] = f as u32;
                fill[v as usize] += 1;
            }
        }
        Surface { faces: faces.to_vec(), offsets: count, incident }
    }

    pub fn faces_of(&self, v: u32) -> &[u32] {
        &self.incident[self.offsets[v as usize] as usize..self.offsets[v as usize + 1] as usize]
    }

    /// Area-weighted normal of vertex `v` (unit; zero for an isolated vertex).
    pub fn vertex_normal(&self, verts: &[f32], v: u32) -> DVec3 {
        let n: DVec3 = self.faces_of(v).iter().map(|&f| self.face_normal_area(verts, f)).sum();
        n.normalize_or_zero()
    }

    /// Face normal scaled by twice the face's area.
    pub fn face_normal_area(&self, verts: &[f32], f: u32) -> DVec3 {
        let [a, b, c] = self.faces[f as usize].map(|i| vertex(verts, i));
        (b - a).cross(c - a)
    }

    /// The vertices sharing a face with `v` (its 1-ring), sorted, without `v`.
    pub fn ring(&self, v: u32) -> Vec<u32> {
        let mut r: Vec<u32> =
            self.faces_of(v).iter().flat_map(|&f| self.faces[f as usize]).filter(|&x| x != v).collect();
        r.sort_unstable();
        r.dedup();
        r
    }

    /// Faces within `rings` vertex-rings of face `f` (including `f`).
    pub fn faces_near(&self, f: u32, rings: usize) -> Vec<u32> {
        let mut verts: Vec<u32> = self.faces[f as usize].to_vec();
        let mut faces = vec![f];
        for _ in 0..rings {
            faces = verts.iter().flat_map(|&v| self.faces_of(v).iter().copied()).collect();
            faces.sort_unstable();
            faces.dedup();
            verts = faces.iter().flat_map(|&g| self.faces[g as usize]).collect();
            verts.sort_unstable();
            verts.dedup();
        }
        faces
    }

    /// The closest point to `p` on the faces near `start`: (face, barycentric weights).
    pub fn project(&self, verts: &[f32], p: DVec3, start: u32, rings: usize) -> (u32, [f64; 3]) {
        let mut best = (start, [1.0, 0.0, 0.0], f64::INFINITY);
        for f in self.faces_near(start, rings) {
            let [a, b, c] = self.faces[f as usize].map(|i| vertex(verts, i));
            let w = closest_on_triangle(p, a, b, c);
            let d = (a * w[0] + b * w[1] + c * w[2] - p).length_squared();
            if d < best.2 {
                best = (f, w, d);
            }
        }
        (best.0, best.1)
    }
}

impl Surface {
    /// The face across the edge (a, b) of face `f`, if any.
    pub fn across(&self, f: u32, a: u32, b: u32) -> Option<u32> {
        self.faces_of(a).iter().copied().find(|&g| g != f && self.faces[g as usize].contains(&b))
    }

    /// Slides a surface point (face, barycentrics) by the barycentric step `db` (Σ = 0) of its
    /// face, along the surface: straight within a face, unfolded across each edge it meets (the
    /// direction keeps its angle to the edge). Stops at a boundary edge.
    pub fn walk(&self, verts: &[f32], mut f: u32, mut b: [f64; 3], mut db: [f64; 3]) -> (u32, [f64; 3]) {
        for _ in 0..MAX_CROSSINGS {
            let exit = (0..3).filter(|&i| db[i] < 0.0).map(|i| (b[i] / -db[i], i)).min_by(|x, y| x.0.total_cmp(&y.0));
            let Some((t, i)) = exit.filter(|&(t, _)| t < 1.0) else {
                return (f, [0, 1, 2].map(|k| b[k] + db[k]));
            };
            let tri = self.faces[f as usize];
            (0..3).for_each(|k| b[k] = (b[k] + t * db[k]).max(0.0));
            b[i] = 0.0;
            let (j, k) = ((i + 1) % 3, (i + 2) % 3);
            let Some(g) = self.across(f, tri[j], tri[k]) else { return (f, normalised(b)) };
            let p = tri.map(|v| vertex(verts, v));
            let rest: DVec3 = (0..3).map(|k| p[k] * (db[k] * (1.0 - t))).sum();
            let axis = (p[k] - p[j]).normalize_or_zero();
            let (nf, ng) = (
                self.face_normal_area(verts, f).normalize_or_zero(),
                self.face_normal_area(verts, g).normalize_or_zero(),
            );
            let turned = glam::DQuat::from_axis_angle(axis, axis.dot(nf.cross(ng)).atan2(nf.dot(ng))) * rest;
            let gt = self.faces[g as usize];
            let q = gt.map(|v| vertex(verts, v));
            let bg = gt.map(|v| {
                if v == tri[j] {
                    b[j]
                } else if v == tri[k] {
                    b[k]
                } else {
                    0.0
                }
            });
            let (e1, e2) = (q[1] - q[0], q[2] - q[0]);
            let (a11, a12, a22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
            let det = a11 * a22 - a12 * a12;
            if det.abs() < 1e-300 {
                return (f, normalised(b));
            }
            let (r1, r2) = (e1.dot(turned), e2.dot(turned));
            let (d1, d2) = ((a22 * r1 - a12 * r2) / det, (a11 * r2 - a12 * r1) / det);
            (f, b, db) = (g, bg, [-d1 - d2, d1, d2]);
        }
        (f, normalised(b.map(|x| x.max(0.0))))
    }
}

/// A walk crossing more faces than this in one step is cut short there.
const MAX_CROSSINGS: usize = 64;

fn normalised(b: [f64; 3]) -> [f64; 3] {
    let s: f64 = b.iter().sum();
    if s > 0.0 {
        b.map(|x| x / s)
    } else {
        [1.0, 0.0, 0.0]
    }
}

/// Barycentric weights of the point of triangle (a, b, c) closest to p (Ericson, Real-Time
/// Collision Detection §5.1.5); degenerate triangles fall back to the nearest corner.
pub fn closest_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> [f64; 3] {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return [0.0, 1.0, 0.0];
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return [1.0 - v, v, 0.0];
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return [0.0, 0.0, 1.0];
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return [1.0 - w, 0.0, w];
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return [0.0, 1.0 - w, w];
    }
    let denom = va + vb + vc;
    if denom.abs() < 1e-300 || !denom.is_finite() {
        let d = [a, b, c].map(|q| (q - p).length_squared());
        let k = (0..3).min_by(|&i, &j| d[i].total_cmp(&d[j])).unwrap_or(0);
        let mut w = [0.0; 3];
        w[k] = 1.0;
        return w;
    }
    let (v, w) = (vb / denom, vc / denom);
    [1.0 - v - w, v, w]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit square in the z = 0 plane split into two triangles, plus a tent vertex.
    fn square() -> (Vec<f32>, Vec<[u32; 3]>) {
        let v = vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0f32];
        (v, vec![[0, 1, 2], [0, 2, 3]])
    }

    /// A roof: two unit right triangles folded 90° along the x axis (one in z = 0, one in y = 0).
    #[test]
    fn walking_unfolds_across_edges() {
        let v = vec![0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, -1.0f32];
        let s = Surface::new(4, &[[0, 1, 2], [1, 0, 3]]);
        let start = [0.25, 0.25, 0.5]; // (1, 0.5, 0)
                                       // 0.9 straight towards −y: 0.5 to the ridge, then 0.4 down the other face (z = −0.4)
        let dir = [0.45, 0.45, -0.9]; // barycentric step of (0, −0.9, 0) in face 0
        let (f, w) = s.walk(&v, 0, start, dir);
        assert_eq!(f, 1);
        let q = s.faces[1].map(|i| vertex(&v, i));
        let p = q[0] * w[0] + q[1] * w[1] + q[2] * w[2];
        assert!((p - DVec3::new(1.0, 0.0, -0.4)).length() < 1e-12, "{p}");
        let (f, w) = s.walk(&v, 0, start, [-0.1, 0.0, 0.1]);
        assert!(f == 0 && (w[0] - 0.15).abs() + (w[2] - 0.6).abs() < 1e-12, "a step inside the face stays in it");
    }

    #[test]
    fn closest_point_regions() {
        let (a, b, c) = (DVec3::ZERO, DVec3::X, DVec3::Y);
        assert_eq!(closest_on_triangle(DVec3::new(0.25, 0.25, 3.0), a, b, c), [0.5, 0.25, 0.25]);
        assert_eq!(closest_on_triangle(DVec3::new(-1.0, -1.0, 0.0), a, b, c), [1.0, 0.0, 0.0]);
        let w = closest_on_triangle(DVec3::new(1.0, 1.0, 0.0), a, b, c);
        assert!((w[1] - 0.5).abs() < 1e-12 && (w[2] - 0.5).abs() < 1e-12 && w[0].abs() < 1e-12);
        let w = closest_on_triangle(DVec3::new(0.5, -2.0, 1.0), a, b, c);
        assert!((w[0] - 0.5).abs() < 1e-12 && (w[1] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn adjacency_normals_and_projection() {
        let (v, f) = square();
        let s = Surface::new(4, &f);
        assert_eq!(s.faces_of(0), &[0, 1]);
        assert_eq!(s.ring(1), vec![0, 2]);
        assert!((s.vertex_normal(&v, 0) - DVec3::Z).length() < 1e-12);
        let (face, w) = s.project(&v, DVec3::new(0.2, 0.7, 0.5), 0, 1);
        assert_eq!(face, 1);
        let p = vertex(&v, 0) * w[0] + vertex(&v, 2) * w[1] + vertex(&v, 3) * w[2];
        assert!((p - DVec3::new(0.2, 0.7, 0.0)).length() < 1e-12);
    }
}
