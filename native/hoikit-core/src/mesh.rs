//! Triangle meshes from OBJ and glTF/GLB files, and their statistics.
//!
//! Loading: OBJ through `obj::read` (polygons fan-triangulated; a missing `.mtl` does not matter);
//! glTF/GLB: the triangle primitives of every mesh node of the default scene (or the first scene,
//! or, with no scene, every root node), in world coordinates. Other primitive modes are skipped
//! with a warning. Only buffers are read, never images. PLY is not read: `ply` reads vertices only.
//!
//! Statistics (`MeshStats`) are taken on the mesh after **welding**: vertices at bitwise-identical
//! positions become one (−0 equals +0; no distance tolerance), because exporters split vertices
//! along UV and normal seams but write the same coordinates on both sides. Coordinates are metres
//! (glTF's unit; OBJ has none, and our OBJs are in metres).
//! - `watertight`: there are triangles and every edge is used by exactly two of them, once in each
//!   direction (closed and consistently oriented).
//! - `volume_cm3`: |Σ a·(b×c)| / 6 (divergence theorem), only for watertight meshes; a warning
//!   says when the triangles face inward (negative signed volume).
//! - `area_m2`: Σ |(b−a)×(c−a)| / 2.
//! - `euler`: χ = V − E + F of the welded mesh (V counts vertices used by triangles), when there
//!   are triangles; `genus`: C − χ/2 for watertight meshes, C the connected components.
//! - Degenerate triangles (a repeated corner after welding) add no area and are left out of the
//!   topology, with a warning.
use std::collections::HashMap;
use std::path::Path;

use glam::{DVec3, Mat4, Vec3};
use gltf::accessor::{DataType, Dimensions};
use serde::Serialize;

use crate::error::{ModelError, Result};
use crate::obj;

/// Positions (metres) and counter-clockwise triangles; indices are < `positions.len()`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    pub fn append(&mut self, other: &TriMesh) {
        let base = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.triangles.extend(other.triangles.iter().map(|t| t.map(|i| i + base)));
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Obj,
    /// `.gltf` and `.glb`
    Gltf,
}

/// One glTF node's own mesh (all its triangle primitives), in world coordinates.
#[derive(Debug, Clone)]
pub struct NodeMesh {
    pub name: String,
    pub mesh: TriMesh,
}

#[derive(Debug, Clone)]
pub struct MeshFile {
    pub format: Format,
    /// Everything that was loaded, as one mesh.
    pub mesh: TriMesh,
    /// glTF: the mesh nodes that make up `mesh`, in scene order; empty for OBJ.
    pub nodes: Vec<NodeMesh>,
    /// What was skipped while loading.
    pub warnings: Vec<String>,
}

/// Loads an OBJ, glTF or GLB file. `node` (glTF only) keeps the subtree of the node with that
/// name, or else of the one node whose name ends in `_<node>` (`cup_small_01` finds
/// `tea_set_01_cup_small_01`); the result stays in world coordinates.
pub fn load(path: &Path, node: Option<&str>) -> Result<MeshFile> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "obj" => load_obj(path, node),
        "gltf" | "glb" => load_gltf(path, node),
        _ => Err(ModelError::invalid(path, "unsupported mesh format (expected .obj, .gltf or .glb)")),
    }
}

/// `load` followed by the statistics of the whole and, for glTF, of each node.
pub fn inspect(path: &Path, node: Option<&str>) -> Result<Report> {
    Ok(Report::new(&load(path, node)?))
}

fn load_obj(path: &Path, node: Option<&str>) -> Result<MeshFile> {
    if let Some(n) = node {
        return Err(ModelError::invalid(path, format!("node '{n}' asked for, but OBJ files have no nodes")));
    }
    let obj = obj::read(path)?;
    let mesh = TriMesh { triangles: obj.triangles(), positions: obj.positions };
    Ok(MeshFile { format: Format::Obj, mesh, nodes: vec![], warnings: vec![] })
}

fn load_gltf(path: &Path, node: Option<&str>) -> Result<MeshFile> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    let bad = |msg: String| ModelError::invalid(path, msg);
    let gltf::Gltf { document, blob } =
        gltf::Gltf::from_slice(&bytes).map_err(|e| bad(format!("not a valid glTF file: {e}")))?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let buffers = read_buffers(&document, blob, dir).map_err(bad)?;
    let target = node.map(|n| find_node(&document, n)).transpose().map_err(bad)?;
    let mut walk = SceneWalk::new(&buffers, target, document.nodes().len());
    for root in scene_roots(&document) {
        walk.visit(root, Mat4::IDENTITY, target.is_none()).map_err(bad)?;
    }
    if let Some(t) = target.filter(|&t| !walk.visited[t]) {
        return Err(bad(format!("node {t} ('{}') is not part of the scene", node.unwrap_or(""))));
    }
    let mut mesh = TriMesh::default();
    walk.nodes.iter().for_each(|n| mesh.append(&n.mesh));
    Ok(MeshFile { format: Format::Gltf, mesh, nodes: walk.nodes, warnings: walk.warnings })
}

/// Buffer bytes from the GLB binary chunk, base64 data URIs, or files relative to the glTF.
fn read_buffers(doc: &gltf::Document, mut blob: Option<Vec<u8>>, dir: &Path) -> std::result::Result<Vec<Vec<u8>>, String> {
    doc.buffers()
        .map(|b| {
            let data = match b.source() {
                gltf::buffer::Source::Bin => blob.take().ok_or("the GLB binary chunk is missing".to_string()),
                gltf::buffer::Source::Uri(uri) => read_uri(uri, dir),
            }
            .map_err(|e| format!("buffer {}: {e}", b.index()))?;
            if data.len() < b.length() {
                return Err(format!("buffer {} has {} bytes, the file declares {} (truncated?)", b.index(), data.len(), b.length()));
            }
            Ok(data)
        })
        .collect()
}

fn read_uri(uri: &str, dir: &Path) -> std::result::Result<Vec<u8>, String> {
    if let Some(data) = uri.strip_prefix("data:") {
        let (_, encoded) = data.split_once(";base64,").ok_or("only base64 data URIs are supported")?;
        return decode_base64(encoded).ok_or_else(|| "bad base64 in its data URI".into());
    }
    if uri.split_once(':').is_some_and(|(scheme, _)| !scheme.contains('/')) {
        return Err(format!("unsupported URI '{uri}' (only relative paths and data URIs)"));
    }
    let file = dir.join(percent_decode(uri).ok_or_else(|| format!("bad percent-encoding in '{uri}'"))?);
    std::fs::read(&file).map_err(|e| format!("cannot read {}: {e}", file.display()))
}

/// Standard base64 (RFC 4648), padding optional.
fn decode_base64(text: &str) -> Option<Vec<u8>> {
    let mut out = Vec::with_capacity(text.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0u32);
    for c in text.trim_end_matches('=').bytes() {
        let v = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        };
        acc = (acc << 6 | v as u32) & 0xFFFF;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    Some(out)
}

/// URI path → file name (`%20` → space); None for a broken escape or non-UTF-8 result.
fn percent_decode(uri: &str) -> Option<String> {
    let (mut out, mut rest) = (Vec::with_capacity(uri.len()), uri.as_bytes());
    while let Some((&c, tail)) = rest.split_first() {
        if c == b'%' {
            let hex = std::str::from_utf8(tail.get(..2)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            rest = &tail[2..];
        } else {
            out.push(c);
            rest = tail;
        }
    }
    String::from_utf8(out).ok()
}

fn find_node(doc: &gltf::Document, name: &str) -> std::result::Result<usize, String> {
    let named = |pred: &dyn Fn(&str) -> bool| -> Vec<usize> {
        doc.nodes().filter(|n| n.name().is_some_and(pred)).map(|n| n.index()).collect()
    };
    let exact = named(&|s| s == name);
    let suffix = format!("_{name}");
    let hits = if exact.is_empty() { named(&|s| s.ends_with(&suffix)) } else { exact };
    match hits[..] {
        [i] => Ok(i),
        [] => {
            let names: Vec<String> = doc.nodes().filter(|n| n.mesh().is_some()).map(|n| node_name(&n)).collect();
            Err(format!("no node named '{name}' (mesh nodes: {})", names.join(", ")))
        }
        _ => Err(format!("{} nodes match the name '{name}'", hits.len())),
    }
}

fn node_name(node: &gltf::Node) -> String {
    node.name().map_or_else(|| format!("node {}", node.index()), str::to_string)
}

fn scene_roots(doc: &gltf::Document) -> Vec<gltf::Node<'_>> {
    if let Some(scene) = doc.default_scene().or_else(|| doc.scenes().next()) {
        return scene.nodes().collect();
    }
    let mut is_child = vec![false; doc.nodes().len()];
    doc.nodes().flat_map(|n| n.children()).for_each(|c| is_child[c.index()] = true);
    doc.nodes().filter(|n| !is_child[n.index()]).collect()
}

struct SceneWalk<'b> {
    buffers: &'b [Vec<u8>],
    /// The selected node, or None for all.
    target: Option<usize>,
    visited: Vec<bool>,
    nodes: Vec<NodeMesh>,
    warnings: Vec<String>,
}

impl<'b> SceneWalk<'b> {
    fn new(buffers: &'b [Vec<u8>], target: Option<usize>, node_count: usize) -> Self {
        SceneWalk { buffers, target, visited: vec![false; node_count], nodes: vec![], warnings: vec![] }
    }

    /// `selected`: whether this node lies in the selected subtree (its meshes are kept).
    fn visit(&mut self, node: gltf::Node, parent: Mat4, selected: bool) -> std::result::Result<(), String> {
        // The hierarchy must be a forest; a cycle would otherwise recurse forever.
        if std::mem::replace(&mut self.visited[node.index()], true) {
            return Err(format!("node {} is reached twice (a cycle or a shared child)", node.index()));
        }
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        let selected = selected || self.target == Some(node.index());
        if let (true, Some(mesh)) = (selected, node.mesh()) {
            let name = node_name(&node);
            let mesh = self.node_mesh(&mesh, world, &name)?;
            self.nodes.push(NodeMesh { name, mesh });
        }
        node.children().try_for_each(|c| self.visit(c, world, selected))
    }

    fn node_mesh(&mut self, mesh: &gltf::Mesh, world: Mat4, node: &str) -> std::result::Result<TriMesh, String> {
        let mut out = TriMesh::default();
        for prim in mesh.primitives() {
            let at = format!("node '{node}', primitive {}", prim.index());
            if prim.mode() != gltf::mesh::Mode::Triangles {
                self.warnings.push(format!("{at}: mode {:?} skipped (only triangles are read)", prim.mode()));
                continue;
            }
            append_primitive(&prim, world, self.buffers, &mut out).map_err(|e| format!("{at}: {e}"))?;
        }
        Ok(out)
    }
}

fn append_primitive(prim: &gltf::Primitive, world: Mat4, buffers: &[Vec<u8>], out: &mut TriMesh) -> std::result::Result<(), String> {
    let positions = prim.get(&gltf::Semantic::Positions).ok_or("no POSITION attribute")?;
    check_accessor(&positions, Dimensions::Vec3, &[DataType::F32])?;
    if let Some(ix) = prim.indices() {
        check_accessor(&ix, Dimensions::Scalar, &[DataType::U8, DataType::U16, DataType::U32])?;
    }
    let reader = prim.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
    let base = out.positions.len();
    for p in reader.read_positions().ok_or("POSITION accessor has no data in its buffer")? {
        let q = world.transform_point3(Vec3::from(p));
        if !q.is_finite() {
            return Err("non-finite vertex position".into());
        }
        out.positions.push(q.into());
    }
    let count = (out.positions.len() - base) as u32;
    let indices: Vec<u32> = match prim.indices() {
        Some(_) => reader.read_indices().ok_or("index accessor has no data in its buffer")?.into_u32().collect(),
        None => (0..count).collect(),
    };
    if !indices.len().is_multiple_of(3) {
        return Err(format!("{} indices, not a multiple of 3", indices.len()));
    }
    if let Some(i) = indices.iter().find(|&&i| i >= count) {
        return Err(format!("index {i} out of range ({count} vertices)"));
    }
    // A mirroring transform turns the winding inside out.
    let flip = world.determinant() < 0.0;
    let b = base as u32;
    out.triangles.extend(indices.chunks_exact(3).map(|t| {
        if flip { [t[0] + b, t[2] + b, t[1] + b] } else { [t[0] + b, t[1] + b, t[2] + b] }
    }));
    Ok(())
}

/// Rejects accessors the gltf readers would misread or panic on (wrong type, zero count, strides).
fn check_accessor(a: &gltf::Accessor, dims: Dimensions, types: &[DataType]) -> std::result::Result<(), String> {
    if a.dimensions() != dims || !types.contains(&a.data_type()) {
        return Err(format!("accessor {} is {:?} {:?}, expected {dims:?} of {types:?}", a.index(), a.dimensions(), a.data_type()));
    }
    let stride_ok = a.view().and_then(|v| v.stride()).is_none_or(|s| s >= a.size());
    let sparse_ok = a.sparse().is_none_or(|s| {
        s.count() > 0 && s.indices().view().stride().is_none() && s.values().view().stride().is_none()
    });
    if a.count() == 0 || !stride_ok || !sparse_ok {
        return Err(format!("accessor {} has a zero count or a bad byte stride", a.index()));
    }
    Ok(())
}

/// Statistics of one mesh; definitions in the module documentation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeshStats {
    pub vertices: usize,
    pub triangles: usize,
    /// [[min x, y, z], [max x, y, z]] over all vertices (used by a triangle or not); None without vertices.
    pub bbox: Option<[[f32; 3]; 2]>,
    pub watertight: bool,
    pub volume_cm3: Option<f64>,
    pub area_m2: f64,
    pub euler: Option<i64>,
    pub genus: Option<i64>,
    /// Connected components of the welded triangles (sharing a vertex connects).
    pub components: usize,
    pub warnings: Vec<String>,
}

impl MeshStats {
    pub fn of(mesh: &TriMesh) -> MeshStats {
        let welded = weld(mesh);
        let solid: Vec<[u32; 3]> = welded.triangles.iter().copied().filter(|t| t[0] != t[1] && t[1] != t[2] && t[2] != t[0]).collect();
        let mut warnings = Vec::new();
        let degenerate = welded.triangles.len() - solid.len();
        if degenerate > 0 {
            warnings.push(format!("{degenerate} degenerate triangles (a repeated corner after welding) left out of the topology"));
        }
        let topo = Topology::of(welded.positions.len(), &solid);
        let volume_cm3 = topo.watertight.then(|| volume_cm3(&welded, &solid, &mut warnings));
        warnings.extend(topo.problem());
        MeshStats {
            vertices: mesh.positions.len(),
            triangles: mesh.triangles.len(),
            bbox: bounding_box(&mesh.positions),
            watertight: topo.watertight,
            volume_cm3,
            area_m2: area(&welded),
            euler: topo.euler,
            genus: topo.genus,
            components: topo.components,
            warnings,
        }
    }
}

/// The mesh with vertices at bitwise-identical positions merged into one (−0 = +0).
pub fn weld(mesh: &TriMesh) -> TriMesh {
    let mut ids: HashMap<[u32; 3], u32> = HashMap::with_capacity(mesh.positions.len());
    let mut positions = Vec::new();
    let remap: Vec<u32> = mesh
        .positions
        .iter()
        .map(|p| {
            let key = p.map(|c| (c + 0.0).to_bits()); // adding +0 turns −0 into +0
            *ids.entry(key).or_insert_with(|| {
                positions.push(*p);
                positions.len() as u32 - 1
            })
        })
        .collect();
    let triangles = mesh.triangles.iter().map(|t| t.map(|i| remap[i as usize])).collect();
    TriMesh { positions, triangles }
}

fn corners(m: &TriMesh, t: [u32; 3], origin: DVec3) -> [DVec3; 3] {
    t.map(|i| Vec3::from(m.positions[i as usize]).as_dvec3() - origin)
}

fn area(m: &TriMesh) -> f64 {
    // fold, not sum: an empty f64 sum is −0
    m.triangles.iter().map(|&t| corners(m, t, DVec3::ZERO)).fold(0.0, |sum, [a, b, c]| sum + (b - a).cross(c - a).length() / 2.0)
}

/// |signed volume| in cm³, taken about the first vertex to keep round-off small far from the origin.
fn volume_cm3(m: &TriMesh, triangles: &[[u32; 3]], warnings: &mut Vec<String>) -> f64 {
    let origin = Vec3::from(m.positions[triangles[0][0] as usize]).as_dvec3();
    let signed: f64 = triangles.iter().map(|&t| corners(m, t, origin)).map(|[a, b, c]| a.dot(b.cross(c))).sum::<f64>() / 6.0;
    if signed < 0.0 {
        warnings.push("triangles face inward (negative signed volume); volume is its absolute value".into());
    }
    signed.abs() * 1e6
}

fn bounding_box(positions: &[[f32; 3]]) -> Option<[[f32; 3]; 2]> {
    let first = *positions.first()?;
    Some(positions.iter().fold([first, first], |[lo, hi], p| {
        [std::array::from_fn(|k| lo[k].min(p[k])), std::array::from_fn(|k| hi[k].max(p[k]))]
    }))
}

/// Topology of the non-degenerate welded triangles.
struct Topology {
    edges: EdgeCensus,
    watertight: bool,
    euler: Option<i64>,
    genus: Option<i64>,
    components: usize,
}

impl Topology {
    fn of(vertex_count: usize, triangles: &[[u32; 3]]) -> Self {
        let edges = EdgeCensus::of(triangles);
        let (used, components) = used_vertices_and_components(vertex_count, triangles);
        let watertight = !triangles.is_empty() && edges.is_closed();
        let euler = (!triangles.is_empty()).then(|| used as i64 - edges.edges as i64 + triangles.len() as i64);
        let c = components as i64;
        let genus = euler.filter(|&chi| watertight && (2 * c - chi) % 2 == 0).map(|chi| c - chi / 2);
        Topology { edges, watertight, euler, genus, components }
    }
    fn problem(&self) -> Option<String> {
        match (self.euler, self.watertight) {
            (None, _) => Some("no triangles".into()),
            (Some(_), false) => Some(self.edges.describe()),
            (Some(_), true) => None,
        }
    }
}

/// How the undirected edges of a triangle set are used.
#[derive(Debug, Default)]
struct EdgeCensus {
    edges: usize,
    /// Used by one triangle.
    boundary: usize,
    /// Used by more than two.
    non_manifold: usize,
    /// Used twice in the same direction.
    misoriented: usize,
}

impl EdgeCensus {
    fn of(triangles: &[[u32; 3]]) -> Self {
        // (low, high, runs low→high) per triangle side, sorted so each edge's uses are adjacent.
        let mut sides: Vec<(u32, u32, bool)> = triangles
            .iter()
            .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
            .map(|(a, b)| (a.min(b), a.max(b), a < b))
            .collect();
        sides.sort_unstable();
        let mut census = EdgeCensus::default();
        for uses in sides.chunk_by(|x, y| (x.0, x.1) == (y.0, y.1)) {
            census.edges += 1;
            let forward = uses.iter().filter(|s| s.2).count();
            match (uses.len(), forward) {
                (1, _) => census.boundary += 1,
                (2, 1) => {}
                (2, _) => census.misoriented += 1,
                _ => census.non_manifold += 1,
            }
        }
        census
    }
    fn is_closed(&self) -> bool {
        self.boundary == 0 && self.non_manifold == 0 && self.misoriented == 0
    }
    fn describe(&self) -> String {
        format!(
            "not watertight: {} boundary, {} non-manifold and {} inconsistently oriented edges",
            self.boundary, self.non_manifold, self.misoriented
        )
    }
}

/// (vertices used by the triangles, connected components), by union-find.
fn used_vertices_and_components(vertex_count: usize, triangles: &[[u32; 3]]) -> (usize, usize) {
    fn root(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            parent[i as usize] = parent[parent[i as usize] as usize]; // path halving
            i = parent[i as usize];
        }
        i
    }
    let mut parent: Vec<u32> = (0..vertex_count as u32).collect();
    let mut used = vec![false; vertex_count];
    for t in triangles {
        let r = root(&mut parent, t[0]);
        for &v in t {
            used[v as usize] = true;
            let rv = root(&mut parent, v);
            parent[rv as usize] = r;
        }
    }
    let used_count = used.iter().filter(|&&u| u).count();
    let components = (0..vertex_count as u32).filter(|&v| used[v as usize] && root(&mut parent, v) == v).count();
    (used_count, components)
}

/// Statistics of a glTF node's own mesh.
#[derive(Debug, Clone, Serialize)]
pub struct NodeStats {
    pub name: String,
    #[serde(flatten)]
    pub stats: MeshStats,
}

/// What `inspect` reports: the whole file's statistics (loader warnings first) and, for glTF,
/// each mesh node's.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub format: Format,
    #[serde(flatten)]
    pub stats: MeshStats,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nodes: Option<Vec<NodeStats>>,
}

impl Report {
    pub fn new(file: &MeshFile) -> Report {
        let mut stats = MeshStats::of(&file.mesh);
        stats.warnings.splice(0..0, file.warnings.iter().cloned());
        let nodes = (file.format == Format::Gltf)
            .then(|| file.nodes.iter().map(|n| NodeStats { name: n.name.clone(), stats: MeshStats::of(&n.mesh) }).collect());
        Report { format: file.format, stats, nodes }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("plain numbers and strings always serialise")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn test_data(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/meshes").join(rel)
    }
    fn temp(name: &str, bytes: &[u8]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hoikit-mesh-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }

    const CUBE_CORNERS: [[f32; 3]; 8] =
        [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.], [0., 0., 1.], [1., 0., 1.], [1., 1., 1.], [0., 1., 1.]];
    /// Outward-facing quads of the unit cube.
    const CUBE_QUADS: [[u32; 4]; 6] = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 4, 7, 3]];

    fn quads_mesh(positions: Vec<[f32; 3]>, quads: &[[u32; 4]]) -> TriMesh {
        let mut triangles = vec![];
        quads.iter().for_each(|q| obj::fan_triangles(q, &mut triangles));
        TriMesh { positions, triangles }
    }
    fn cube() -> TriMesh {
        quads_mesh(CUBE_CORNERS.to_vec(), &CUBE_QUADS)
    }
    /// Each face with its own four vertices, as along UV seams.
    fn seam_split_cube() -> TriMesh {
        let positions = CUBE_QUADS.iter().flatten().map(|&i| CUBE_CORNERS[i as usize]).collect();
        let quads: Vec<[u32; 4]> = (0..6).map(|f| std::array::from_fn(|k| 4 * f + k as u32)).collect();
        quads_mesh(positions, &quads)
    }
    /// A torus of n × n quads (R = 1, r = 0.25), closed and outward-facing.
    fn torus(n: u32) -> TriMesh {
        let angle = |k: u32| k as f32 * std::f32::consts::TAU / n as f32;
        let positions = (0..n * n)
            .map(|k| {
                let (u, v) = (angle(k / n), angle(k % n));
                let rho = 1.0 + 0.25 * v.cos();
                [rho * u.cos(), rho * u.sin(), 0.25 * v.sin()]
            })
            .collect();
        let at = |i: u32, j: u32| (i % n) * n + j % n;
        let quads: Vec<[u32; 4]> = (0..n * n).map(|k| (k / n, k % n)).map(|(i, j)| [at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)]).collect();
        quads_mesh(positions, &quads)
    }

    #[test]
    fn unit_cube() {
        let s = MeshStats::of(&cube());
        assert_eq!((s.vertices, s.triangles, s.components), (8, 12, 1));
        assert!(s.watertight, "{:?}", s.warnings);
        assert!((s.area_m2 - 6.0).abs() < 1e-12);
        assert!((s.volume_cm3.unwrap() - 1e6).abs() < 1e-6);
        assert_eq!((s.euler, s.genus), (Some(2), Some(0)));
        assert_eq!(s.bbox, Some([[0.0; 3], [1.0; 3]]));
        assert!(s.warnings.is_empty(), "{:?}", s.warnings);
    }

    #[test]
    fn open_box_is_not_watertight() {
        let s = MeshStats::of(&quads_mesh(CUBE_CORNERS.to_vec(), &CUBE_QUADS[1..]));
        assert!(!s.watertight);
        assert_eq!((s.volume_cm3, s.genus, s.euler), (None, None, Some(1)));
        assert!((s.area_m2 - 5.0).abs() < 1e-12);
        assert_eq!(s.warnings, ["not watertight: 4 boundary, 0 non-manifold and 0 inconsistently oriented edges"]);
    }

    #[test]
    fn seams_are_welded() {
        let s = MeshStats::of(&seam_split_cube());
        assert_eq!(s.vertices, 24);
        assert!(s.watertight);
        assert_eq!((s.euler, s.genus), (Some(2), Some(0)));
        assert!((s.volume_cm3.unwrap() - 1e6).abs() < 1e-6);
        assert_eq!(weld(&seam_split_cube()).positions.len(), 8);
    }

    #[test]
    fn torus_has_genus_one() {
        let s = MeshStats::of(&torus(24));
        assert!(s.watertight);
        assert_eq!((s.euler, s.genus, s.components), (Some(0), Some(1), 1));
        let exact = 2.0 * std::f64::consts::PI.powi(2) * 0.25f64.powi(2) * 1e6; // 2π²Rr²
        assert!((s.volume_cm3.unwrap() / exact - 1.0).abs() < 0.03);
    }

    #[test]
    fn two_cubes_and_inward_winding() {
        let mut m = cube();
        let mut far = cube();
        far.positions.iter_mut().for_each(|p| p[0] += 5.0);
        m.append(&far);
        let s = MeshStats::of(&m);
        assert_eq!((s.components, s.euler, s.genus), (2, Some(4), Some(0)));
        assert!((s.volume_cm3.unwrap() - 2e6).abs() < 1e-6);
        let mut inward = cube();
        inward.triangles.iter_mut().for_each(|t| t.swap(1, 2));
        let s = MeshStats::of(&inward);
        assert!(s.watertight && (s.volume_cm3.unwrap() - 1e6).abs() < 1e-6);
        assert!(s.warnings[0].contains("face inward"));
    }

    #[test]
    fn flipped_triangle_and_non_manifold_edge() {
        let mut m = cube();
        m.triangles[0].swap(1, 2);
        let s = MeshStats::of(&m);
        assert!(!s.watertight && s.volume_cm3.is_none());
        assert!(s.warnings[0].contains("0 boundary, 0 non-manifold and 3 inconsistently"), "{:?}", s.warnings);
        let mut m = cube();
        m.triangles.push([0, 1, 6]);
        assert!(MeshStats::of(&m).warnings[0].contains("non-manifold"));
    }

    #[test]
    fn degenerate_and_empty_meshes() {
        let mut m = cube();
        m.triangles.push([3, 3, 5]);
        m.positions.push([0.0, 1.0, 0.0]); // a duplicate of corner 3: welds onto it
        m.triangles.push([3, 8, 1]);
        let s = MeshStats::of(&m);
        assert!(s.watertight && s.volume_cm3.is_some());
        assert_eq!(s.triangles, 14);
        assert!(s.warnings[0].starts_with("2 degenerate triangles"), "{:?}", s.warnings);
        let only_degenerate = TriMesh { positions: vec![[1.0, 2.0, 3.0]; 3], triangles: vec![[0, 1, 2]] };
        let s = MeshStats::of(&only_degenerate);
        assert_eq!((s.watertight, s.volume_cm3, s.euler, s.genus, s.area_m2, s.components), (false, None, None, None, 0.0, 0));
        assert_eq!(s.warnings.last().unwrap(), "no triangles");
        let collinear = TriMesh { positions: vec![[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], triangles: vec![[0, 1, 2]] };
        let s = MeshStats::of(&collinear);
        assert_eq!((s.area_m2, s.euler), (0.0, Some(1)));
        let s = MeshStats::of(&TriMesh::default());
        assert_eq!((s.vertices, s.triangles, s.bbox, s.area_m2, s.watertight, s.euler), (0, 0, None, 0.0, false, None));
        assert_eq!(Report::new(&MeshFile { format: Format::Obj, mesh: TriMesh::default(), nodes: vec![], warnings: vec![] }).to_json(),
            r#"{"format":"obj","vertices":0,"triangles":0,"bbox":null,"watertight":false,"volume_cm3":null,"area_m2":0.0,"euler":null,"genus":null,"components":0,"warnings":["no triangles"]}"#);
    }

    #[test]
    fn uri_decoding() {
        assert_eq!(decode_base64("aGVsbG8gd29ybGQ=").unwrap(), b"hello world");
        assert_eq!(decode_base64("AAEC/w").unwrap(), [0, 1, 2, 255]);
        assert!(decode_base64("a*b").is_none());
        assert_eq!(percent_decode("my%20cube.bin").unwrap(), "my cube.bin");
        assert!(percent_decode("bad%2").is_none() && percent_decode("bad%zz").is_none());
        assert_eq!(read_uri("data:application/octet-stream;base64,AAEC/w==", Path::new("")).unwrap(), [0, 1, 2, 255]);
        assert!(read_uri("data:text/plain,hi", Path::new("")).unwrap_err().contains("only base64"));
    }

    /// `name` (a .gltf) and `name.bin` with the unit cube as mesh 0; `nodes`: the JSON node list.
    fn cube_gltf(name: &str, nodes: &str) -> PathBuf {
        let m = cube();
        let mut bin: Vec<u8> = m.positions.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
        bin.extend(m.triangles.iter().flatten().flat_map(|&i| (i as u16).to_le_bytes()));
        let uri = format!("{name}.bin");
        temp(&uri, &bin);
        let json = format!(
            r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":{nodes},
            "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}},{{"attributes":{{"POSITION":0}},"mode":1}}]}}],
            "accessors":[{{"bufferView":0,"componentType":5126,"count":8,"type":"VEC3","min":[0,0,0],"max":[1,1,1]}},
                         {{"bufferView":1,"componentType":5123,"count":36,"type":"SCALAR"}}],
            "bufferViews":[{{"buffer":0,"byteLength":96}},{{"buffer":0,"byteOffset":96,"byteLength":72}}],
            "buffers":[{{"byteLength":168,"uri":"{uri}"}}]}}"#
        );
        temp(name, json.as_bytes())
    }

    #[test]
    fn gltf_world_transforms_and_node_selection() {
        let nodes = r#"[{"name":"root","translation":[10,0,0],"children":[1,2]},
            {"name":"set_box_a","mesh":0,"scale":[-2,1,1]},{"name":"set_box_b","mesh":0,"translation":[0,5,0]}]"#;
        let path = cube_gltf("two.gltf", nodes);
        let f = load(&path, None).unwrap();
        assert_eq!(f.format, Format::Gltf);
        assert_eq!(f.nodes.iter().map(|n| n.name.as_str()).collect::<Vec<_>>(), ["set_box_a", "set_box_b"]);
        assert_eq!((f.mesh.positions.len(), f.mesh.triangles.len()), (16, 24));
        assert_eq!(f.warnings, ["node 'set_box_a', primitive 1: mode Lines skipped (only triangles are read)", "node 'set_box_b', primitive 1: mode Lines skipped (only triangles are read)"]);
        let a = MeshStats::of(&f.nodes[0].mesh);
        assert_eq!(a.bbox, Some([[8.0, 0.0, 0.0], [10.0, 1.0, 1.0]]), "parent translation after the child's mirror");
        assert!(a.watertight && a.warnings.is_empty(), "mirroring keeps the winding outward: {:?}", a.warnings);
        assert!((a.volume_cm3.unwrap() - 2e6).abs() < 1e-3);
        let b = load(&path, Some("box_b")).unwrap();
        assert_eq!(MeshStats::of(&b.mesh).bbox, Some([[10.0, 5.0, 0.0], [11.0, 6.0, 1.0]]));
        assert_eq!(load(&path, Some("root")).unwrap().nodes.len(), 2, "a node brings its subtree");
        let e = load(&path, Some("box")).unwrap_err().to_string();
        assert!(e.contains("two.gltf") && e.contains("no node named 'box' (mesh nodes: set_box_a, set_box_b)"), "{e}");
        let r = inspect(&path, None).unwrap();
        assert_eq!((r.stats.components, r.nodes.as_ref().unwrap().len()), (2, 2));
        assert!(r.to_json().contains(r#""nodes":[{"name":"set_box_a","vertices":8,"#));
    }

    #[test]
    fn gltf_buffer_problems_name_the_file() {
        let nodes = r#"[{"mesh":0}]"#;
        let json = std::fs::read_to_string(cube_gltf("base.gltf", nodes)).unwrap();
        let e = load(&temp("missing.gltf", json.replace("base.gltf.bin", "nothere.bin").as_bytes()), None).unwrap_err().to_string();
        assert!(e.contains("missing.gltf: buffer 0: cannot read") && e.contains("nothere.bin"), "{e}");
        let e = load(&temp("http.gltf", json.replace("base.gltf.bin", "https://example.com/c.bin").as_bytes()), None).unwrap_err().to_string();
        assert!(e.contains("unsupported URI"), "{e}");
        let path = cube_gltf("short.gltf", nodes);
        temp("short.gltf.bin", &[0u8; 100]);
        let e = load(&path, None).unwrap_err().to_string();
        assert!(e.contains("short.gltf: buffer 0 has 100 bytes, the file declares 168"), "{e}");
        let e = load(&temp("cut.gltf", br#"{"asset":{"version":"2.0"},"nodes":[{"#), None).unwrap_err().to_string();
        assert!(e.contains("cut.gltf: not a valid glTF file"), "{e}");
        let e = load(&temp("x.stl", b""), None).unwrap_err().to_string();
        assert!(e.contains("x.stl: unsupported mesh format"), "{e}");
    }

    #[test]
    fn bad_accessors_are_errors_not_panics() {
        let path = cube_gltf("idx.gltf", r#"[{"mesh":0}]"#);
        let json = std::fs::read_to_string(&path).unwrap();
        let e = load(&temp("idx2.gltf", json.replace(r#""count":36"#, r#""count":35"#).as_bytes()), None).unwrap_err().to_string();
        assert!(e.contains("primitive 0: 35 indices, not a multiple of 3"), "{e}");
        let e = load(&temp("idx3.gltf", json.replace(r#""count":8"#, r#""count":0"#).as_bytes()), None).unwrap_err().to_string();
        assert!(e.contains("zero count"), "{e}");
        let e = load(&temp("idx4.gltf", json.replace(r#""count":8"#, r#""count":7"#).as_bytes()), None).unwrap_err().to_string();
        assert!(e.contains("index 7 out of range (7 vertices)"), "{e}");
        let e = load(&temp("idx5.gltf", json.replace(r#""byteLength":96}"#, r#""byteLength":96,"byteStride":4}"#).as_bytes()), None).unwrap_err().to_string();
        assert!(e.contains("bad byte stride"), "{e}");
        let cycle = cube_gltf("cycle.gltf", r#"[{"mesh":0,"children":[1]},{"children":[0]}]"#);
        let e = load(&cycle, None).unwrap_err().to_string();
        assert!(e.contains("reached twice"), "{e}");
    }

    #[test]
    fn glb_with_embedded_buffer() {
        let json_path = cube_gltf("glb.gltf", r#"[{"mesh":0}]"#);
        let mut json = std::fs::read_to_string(&json_path).unwrap().replace(r#","uri":"glb.gltf.bin""#, "").into_bytes();
        json.resize(json.len().div_ceil(4) * 4, b' ');
        let mut bin = std::fs::read(json_path.with_extension("gltf.bin")).unwrap();
        bin.resize(bin.len().div_ceil(4) * 4, 0);
        let total = 12 + 8 + json.len() + 8 + bin.len();
        let mut glb = b"glTF".to_vec();
        [2, total as u32, json.len() as u32, 0x4E4F534A].iter().for_each(|w: &u32| glb.extend(w.to_le_bytes()));
        glb.extend(&json);
        [bin.len() as u32, 0x004E4942].iter().for_each(|w: &u32| glb.extend(w.to_le_bytes()));
        glb.extend(&bin);
        let s = inspect(&temp("cube.glb", &glb), None).unwrap();
        assert!(s.stats.watertight && (s.stats.volume_cm3.unwrap() - 1e6).abs() < 1e-3);
        assert!(load(&temp("cut.glb", &glb[..glb.len() - 10]), None).is_err());
    }

    #[test]
    fn ycb_meshes_match_the_readme() {
        // (file, vertices, euler, volume cm³, extents m)
        let expected = [
            ("ycb_006_mustard_bottle.obj", 7866, 2, 611.7, [0.096, 0.058, 0.192]),
            ("ycb_035_power_drill.obj", 7866, 2, 580.0, [0.163, 0.123, 0.187]),
            ("ycb_011_banana.obj", 7866, 2, 171.4, [0.196, 0.079, 0.038]),
            ("ycb_037_scissors.obj", 7860, -4, 46.6, [0.204, 0.087, 0.020]),
        ];
        for (file, v, chi, vol, ext) in expected {
            let r = inspect(&test_data(file), None).unwrap();
            let s = &r.stats;
            assert_eq!((r.format, s.vertices, s.triangles, s.euler, s.components), (Format::Obj, v, 15728, Some(chi), 1), "{file}");
            assert!(s.watertight && (s.volume_cm3.unwrap() / vol - 1.0).abs() < 0.01, "{file}: {s:?}");
            let [lo, hi] = s.bbox.unwrap();
            assert!((0..3).all(|k| ((hi[k] - lo[k]) - ext[k]).abs() < 1e-3), "{file}: {lo:?} {hi:?}");
            assert!(r.nodes.is_none());
        }
    }

    #[test]
    fn tea_set_gltf() {
        let path = test_data("tea_set_polyhaven/tea_set_01_1k.gltf");
        let f = load(&path, None).unwrap();
        assert_eq!((f.nodes.len(), f.mesh.triangles.len()), (10, 40296));
        for n in &f.nodes {
            let s = MeshStats::of(&n.mesh);
            assert!(s.watertight, "{}: {:?}", n.name, s.warnings);
        }
        let cup = MeshStats::of(&load(&path, Some("cup_small_01")).unwrap().mesh);
        assert_eq!((cup.genus, cup.components), (Some(1), 1));
        let [lo, hi] = cup.bbox.unwrap();
        let ext: Vec<f32> = (0..3).map(|k| hi[k] - lo[k]).collect();
        assert!(ext.iter().zip([0.107, 0.067, 0.133]).all(|(e, x)| (e - x).abs() < 1e-3), "{ext:?}");
    }
}
