//! A minimal Wavefront OBJ reader that keeps the file's own vertex numbering and face groups.
//!
//! Why not the `tobj` crate: it builds one index buffer per model/material and, when texture or
//! normal indices differ from position indices, re-indexes the vertices. The MakeHuman rig
//! placement rules (`VERTEX`, `MEAN`, `CUBE` groups) and the skinning weights refer to the
//! ORIGINAL vertex numbers of `makehuman_base.obj`, so they must survive loading unchanged; the
//! `g` group of every face is needed too (to drop the `joint-*`/`helper-*` geometry).
//!
//! Read: `v` (the first three coordinates), `f` (any arity; `v`, `v/vt`, `v//vn`, `v/vt/vn`;
//! negative indices are relative), `g`. Ignored: `vt`, `vn`, `mtllib`, `usemtl`, `s`, `o`,
//! comments and any other statement. A face may only use vertices defined above it (relative
//! indices require that anyway, and every exporter writes files that way).
use std::path::Path;

use crate::error::{ModelError, Result};

/// Group of the faces that come before any `g` statement (the OBJ default).
pub const DEFAULT_GROUP: &str = "default";

#[derive(Debug, Clone, Default)]
pub struct ObjMesh {
    /// Vertex positions in file order (0-based: file vertex `k` is `positions[k - 1]`).
    pub positions: Vec<[f32; 3]>,
    /// Polygon vertex indices (0-based), all faces concatenated.
    pub indices: Vec<u32>,
    /// Face `k` is `indices[face_starts[k]..face_starts[k + 1]]` (length faces + 1).
    pub face_starts: Vec<u32>,
    /// Group of each face, an index into `groups`.
    pub face_groups: Vec<u32>,
    /// Group names in order of first appearance.
    pub groups: Vec<String>,
}

impl ObjMesh {
    pub fn num_vertices(&self) -> usize {
        self.positions.len()
    }
    pub fn num_faces(&self) -> usize {
        self.face_groups.len()
    }
    pub fn face(&self, k: usize) -> &[u32] {
        &self.indices[self.face_starts[k] as usize..self.face_starts[k + 1] as usize]
    }
    pub fn faces(&self) -> impl Iterator<Item = &[u32]> + '_ {
        (0..self.num_faces()).map(|k| self.face(k))
    }
    pub fn group_index(&self, name: &str) -> Option<usize> {
        self.groups.iter().position(|g| g == name)
    }
    /// Faces of group `g` (an index into `groups`).
    pub fn group_faces(&self, g: usize) -> impl Iterator<Item = &[u32]> + '_ {
        (0..self.num_faces()).filter(move |&k| self.face_groups[k] as usize == g).map(|k| self.face(k))
    }
    /// Sorted distinct vertices used by the faces of the named group, or None if there is no such group.
    pub fn group_vertices(&self, name: &str) -> Option<Vec<u32>> {
        let g = self.group_index(name)?;
        let mut vs: Vec<u32> = self.group_faces(g).flatten().copied().collect();
        vs.sort_unstable();
        vs.dedup();
        Some(vs)
    }
    /// Sorted distinct vertices of every group, indexed like `groups` (one pass over the faces).
    pub fn vertices_by_group(&self) -> Vec<Vec<u32>> {
        let mut out = vec![Vec::new(); self.groups.len()];
        for k in 0..self.num_faces() {
            out[self.face_groups[k] as usize].extend_from_slice(self.face(k));
        }
        out.iter_mut().for_each(|vs| {
            vs.sort_unstable();
            vs.dedup();
        });
        out
    }
    /// All faces as triangles (fan triangulation, winding kept).
    pub fn triangles(&self) -> Vec<[u32; 3]> {
        let mut out = Vec::with_capacity(self.indices.len().saturating_sub(2 * self.num_faces()));
        self.faces().for_each(|f| fan_triangles(f, &mut out));
        out
    }
}

/// Fan triangulation of a convex polygon from its first corner; a quad splits along its 0–2 diagonal.
pub fn fan_triangles(poly: &[u32], out: &mut Vec<[u32; 3]>) {
    for k in 1..poly.len().saturating_sub(1) {
        out.push([poly[0], poly[k], poly[k + 1]]);
    }
}

pub fn read(path: &Path) -> Result<ObjMesh> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    // Lossy: only comments and names could hold non-ASCII bytes, and those are never numbers.
    parse(&String::from_utf8_lossy(&bytes), path)
}

/// Parse OBJ text; `source` names the file in error messages.
pub fn parse(text: &str, source: &Path) -> Result<ObjMesh> {
    let mut mesh = ObjMesh { face_starts: vec![0], ..Default::default() };
    let mut group: Option<u32> = None;
    for (n, line) in text.lines().enumerate() {
        let at = |msg: String| ModelError::invalid(source, format!("line {}: {msg}", n + 1));
        let mut tokens = line.split_ascii_whitespace();
        match tokens.next() {
            Some("v") => mesh.positions.push(parse_position(tokens).map_err(at)?),
            Some("f") => {
                let g = *group.get_or_insert_with(|| intern_group(&mut mesh.groups, DEFAULT_GROUP));
                push_face(&mut mesh, tokens, g).map_err(at)?;
            }
            Some("g") => {
                let name = line.trim_start()[1..].trim();
                group = Some(intern_group(&mut mesh.groups, if name.is_empty() { DEFAULT_GROUP } else { name }));
            }
            _ => {}
        }
    }
    if mesh.positions.is_empty() {
        return Err(ModelError::invalid(source, "no vertices (empty or not an OBJ file)"));
    }
    Ok(mesh)
}

fn intern_group(groups: &mut Vec<String>, name: &str) -> u32 {
    let k = groups.iter().position(|g| g == name).unwrap_or_else(|| {
        groups.push(name.to_string());
        groups.len() - 1
    });
    k as u32
}

fn parse_position<'a>(mut tokens: impl Iterator<Item = &'a str>) -> std::result::Result<[f32; 3], String> {
    let mut p = [0f32; 3];
    for (c, x) in p.iter_mut().enumerate() {
        let tok = tokens.next().ok_or_else(|| format!("vertex has {c} coordinates, expected 3"))?;
        *x = tok.parse::<f32>().ok().filter(|v| v.is_finite()).ok_or_else(|| format!("bad coordinate {tok:?}"))?;
    }
    Ok(p)
}

fn push_face<'a>(
    mesh: &mut ObjMesh,
    tokens: impl Iterator<Item = &'a str>,
    group: u32,
) -> std::result::Result<(), String> {
    let start = mesh.indices.len();
    for tok in tokens {
        match resolve_index(tok, mesh.positions.len()) {
            Ok(i) => mesh.indices.push(i),
            Err(e) => {
                mesh.indices.truncate(start);
                return Err(e);
            }
        }
    }
    let corners = mesh.indices.len() - start;
    if corners < 3 {
        mesh.indices.truncate(start);
        return Err(format!("face has {corners} vertices, expected at least 3"));
    }
    mesh.face_starts.push(mesh.indices.len() as u32);
    mesh.face_groups.push(group);
    Ok(())
}

/// `v`, `v/vt`, `v//vn` or `v/vt/vn` → 0-based vertex index, checked against the vertices so far.
fn resolve_index(tok: &str, defined: usize) -> std::result::Result<u32, String> {
    let v = tok.split('/').next().unwrap_or("");
    let i: i64 = v.parse().map_err(|_| format!("bad face index {tok:?}"))?;
    let zero_based = if i > 0 { i - 1 } else { defined as i64 + i };
    if i == 0 || zero_based < 0 || zero_based >= defined as i64 {
        return Err(format!("face index {i} is out of range ({defined} vertices defined so far)"));
    }
    Ok(zero_based as u32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn src() -> &'static Path {
        Path::new("test.obj")
    }
    /// A file of the repository, relative to its root.
    fn repo_file(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(rel)
    }
    fn err(text: &str) -> String {
        parse(text, src()).expect_err("should fail").to_string()
    }

    const QUADS: &str = "# comment\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\n\
        vt 0 0\nvn 0 0 1\ns off\nf 1 2 3\ng skin\nusemtl m\nf 1/1 2/1 3/1 4/1\ng cube\nf 2//1 5//1 3//1\n\
        g skin\nf -5/1/1 -4/1/1 -3/1/1\n";

    #[test]
    fn keeps_indices_and_groups() {
        let m = parse(QUADS, src()).unwrap();
        assert_eq!(m.num_vertices(), 5);
        assert_eq!(m.positions[2], [1.0, 1.0, 0.0]);
        assert_eq!(m.groups, ["default", "skin", "cube"]);
        assert_eq!(m.face_groups, [0, 1, 2, 1]);
        assert_eq!(m.face(1), [0, 1, 2, 3]);
        assert_eq!(m.face(2), [1, 4, 2]);
        assert_eq!(m.face(3), [0, 1, 2], "negative indices are relative to the last vertex");
        assert_eq!(m.group_vertices("skin").unwrap(), [0, 1, 2, 3]);
        assert_eq!(m.group_vertices("cube").unwrap(), [1, 2, 4]);
        assert!(m.group_vertices("nope").is_none());
        assert_eq!(m.vertices_by_group(), [vec![0, 1, 2], vec![0, 1, 2, 3], vec![1, 2, 4]]);
    }

    #[test]
    fn fan_triangulation() {
        let m = parse(QUADS, src()).unwrap();
        let t = m.triangles();
        assert_eq!(t.len(), 5);
        assert_eq!(t[1..3], [[0, 1, 2], [0, 2, 3]], "quad split along its 0-2 diagonal");
        let mut out = vec![];
        fan_triangles(&[7, 8, 9, 10, 11], &mut out);
        assert_eq!(out, [[7, 8, 9], [7, 9, 10], [7, 10, 11]]);
    }

    #[test]
    fn crlf_and_extra_coordinates() {
        let m = parse("v 1 2 3 1.0\r\nv 4 5 6 0.5 0.5 0.5\r\nv 7 8 9\r\nf 1 2 3\r\n", src()).unwrap();
        assert_eq!(m.positions[1], [4.0, 5.0, 6.0]);
        assert_eq!(m.num_faces(), 1);
    }

    #[test]
    fn bad_input_gives_errors_with_line_numbers() {
        let e = err("v 0 0 0\nv 1 0\n");
        assert!(e.contains("test.obj") && e.contains("line 2") && e.contains("2 coordinates"), "{e}");
        assert!(err("v 0 0 0\nv 1 x 0\n").contains("line 2: bad coordinate \"x\""));
        assert!(err("v 0 0 nan\n").contains("bad coordinate"));
        let three = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
        assert!(err(&format!("{three}f 1 2\n")).contains("line 4: face has 2 vertices"));
        let e = err(&format!("{three}f 1 2 4\n"));
        assert!(e.contains("line 4") && e.contains("out of range"), "{e}");
        assert!(err(&format!("{three}f 0 1 2\n")).contains("out of range"));
        assert!(err(&format!("{three}f -4 1 2\n")).contains("out of range"));
        assert!(err(&format!("{three}f 1 2 a/1\n")).contains("bad face index"));
        assert!(err(&format!("{three}f 1 2 3 99999999999999999999\n")).contains("bad face index"));
        assert!(err("").contains("no vertices"));
        assert!(err("# only a comment\n").contains("no vertices"));
    }

    #[test]
    fn missing_file_is_an_io_error() {
        let e = read(Path::new("/nonexistent/x.obj")).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/x.obj"), "{e}");
    }

    #[test]
    fn makehuman_base_mesh() {
        let m = read(&repo_file("python/hoikit/data/body_model/makehuman_base.obj")).unwrap();
        assert_eq!((m.num_vertices(), m.num_faces(), m.groups.len()), (19158, 18486, 139));
        assert!(m.faces().all(|f| f.len() == 4));
        let body = m.group_index("body").unwrap();
        assert_eq!(m.group_faces(body).count(), 13378);
        assert_eq!(m.groups.iter().filter(|g| g.starts_with("joint-")).count(), 125);
        assert_eq!(m.groups.iter().filter(|g| g.starts_with("helper-")).count(), 13);
        assert_eq!(m.group_vertices("joint-pelvis").unwrap().len(), 8);
    }

    #[test]
    fn ycb_mesh_without_its_material_library() {
        let m = read(&repo_file("tests/data/meshes/ycb_006_mustard_bottle.obj")).unwrap();
        assert_eq!(m.num_vertices(), 7866);
        assert_eq!(m.triangles().len(), 15728);
        assert_eq!(m.groups, [DEFAULT_GROUP]);
    }
}
