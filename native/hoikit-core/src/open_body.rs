//! The open default body: the CC0 MakeHuman/MPFB2 assets (as shipped in anny 0.6.2) converted
//! into a `BodyModel` with the 55 SMPL-X joints. See docs/open-body.md for the bone mapping.
//!
//! Steps: keep the `body` group of the base mesh (drop the `joint-*` cubes and `helper-*`
//! geometry), decimetres → metres; place the 163 MakeHuman bones with the rig's rules on the
//! ORIGINAL mesh; map bones to SMPL-X joints; sum bone weights per joint; and build a sparse
//! affine joint regressor that reproduces the joints exactly at the template.
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use glam::{DMat3, DVec3};
use serde::Deserialize;

use crate::error::{ModelError, Result};
use crate::model::{BodyModel, ModelKind, SparseRegressor, SparseWeights, SMPLX_JOINT_NAMES, SMPLX_PARENTS};
use crate::obj::{self, ObjMesh};

pub const MESH_FILE: &str = "makehuman_base.obj";
pub const RIG_FILE: &str = "rig.default.json";
pub const WEIGHTS_FILE: &str = "weights.default.json";
const BODY_GROUP: &str = "body";
/// The MakeHuman base mesh is in decimetres.
const METRES_PER_UNIT: f64 = 0.1;
const NUM_JOINTS: usize = SMPLX_JOINT_NAMES.len();

/// Build the open body from the directory holding `makehuman_base.obj`, `rig.default.json` and
/// `weights.default.json` (the package's `python/hoikit/data/body_model`).
pub fn build(assets_dir: &Path) -> Result<BodyModel> {
    let mesh_path = assets_dir.join(MESH_FILE);
    let mesh = obj::read(&mesh_path)?;
    let body = BodyMesh::extract(&mesh, &mesh_path)?;
    let rig = Rig::read(&assets_dir.join(RIG_FILE), &mesh)?;
    let joints = joint_positions(&rig, &mesh).map_err(|m| ModelError::invalid(&mesh_path, m))?;
    let weights_path = assets_dir.join(WEIGHTS_FILE);
    let mut rows = joint_weight_rows(&weights_path, &rig, &body, mesh.num_vertices())?;
    fill_unweighted(&mut rows, &body.v_template);
    let mut model = BodyModel {
        kind: ModelKind::Open,
        source: Some(assets_dir.display().to_string()),
        joint_names: SMPLX_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        parents: SMPLX_PARENTS.to_vec(),
        j_regressor: joint_regressor(&body.v_template, &joints, &mesh_path)?,
        weights: normalised_weights(&rows),
        v_template: body.v_template,
        faces: body.faces,
        shapedirs: vec![],
        num_betas: 0,
        exprdirs: vec![],
        num_expression: 0,
        posedirs: vec![],
        hand_left: None,
        hand_right: None,
    };
    (model.shapedirs, model.num_betas) = crate::open_shape::directions(&model);
    model.validate()?;
    Ok(model)
}

// ---------------------------------------------------------------------------------------------
// Mesh

/// The `body` group alone, re-indexed and triangulated, in metres.
struct BodyMesh {
    /// Original (file) index of each kept vertex.
    kept: Vec<u32>,
    /// Original index → kept index, `DROPPED` for helper/joint-cube vertices.
    new_index: Vec<u32>,
    faces: Vec<[u32; 3]>,
    v_template: Vec<f32>,
}

const DROPPED: u32 = u32::MAX;

impl BodyMesh {
    fn extract(mesh: &ObjMesh, path: &Path) -> Result<Self> {
        let g = mesh.group_index(BODY_GROUP).ok_or_else(|| ModelError::invalid(path, "no 'body' group"))?;
        let kept = mesh.group_vertices(BODY_GROUP).unwrap_or_default();
        let mut new_index = vec![DROPPED; mesh.num_vertices()];
        kept.iter().enumerate().for_each(|(k, &i)| new_index[i as usize] = k as u32);
        let mut faces = Vec::new();
        for poly in mesh.group_faces(g) {
            let poly: Vec<u32> = poly.iter().map(|&i| new_index[i as usize]).collect();
            obj::fan_triangles(&poly, &mut faces);
        }
        let v_template = kept.iter().flat_map(|&i| mesh.positions[i as usize].map(to_metres)).collect();
        Ok(BodyMesh { kept, new_index, faces, v_template })
    }
}

fn to_metres(x: f32) -> f32 {
    (x as f64 * METRES_PER_UNIT) as f32
}

fn vertex_metres(mesh: &ObjMesh, i: usize) -> DVec3 {
    DVec3::from_array(mesh.positions[i].map(|x| x as f64)) * METRES_PER_UNIT
}

// ---------------------------------------------------------------------------------------------
// Rig

#[derive(Deserialize)]
struct BoneJson {
    parent: String,
    head: Placement,
}

/// MakeHuman/MPFB2 rig placement rules (the `strategy` field).
#[derive(Deserialize)]
#[serde(tag = "strategy")]
enum Placement {
    #[serde(rename = "CUBE")]
    Cube { cube_name: String },
    #[serde(rename = "VERTEX")]
    Vertex { vertex_index: usize },
    #[serde(rename = "MEAN")]
    Mean { vertex_indices: Vec<usize> },
}

/// The MakeHuman bones (sorted by name), their head positions (metres, placed on the original
/// mesh) and the SMPL-X joint each one belongs to.
struct Rig {
    names: Vec<String>,
    heads: Vec<DVec3>,
    joint_of: Vec<usize>,
}

impl Rig {
    fn read(path: &Path, mesh: &ObjMesh) -> Result<Self> {
        let bad = |m: String| ModelError::invalid(path, m);
        let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
        let bones: BTreeMap<String, BoneJson> = serde_json::from_slice(&bytes).map_err(|e| bad(e.to_string()))?;
        let names: Vec<String> = bones.keys().cloned().collect();
        let index: HashMap<&str, usize> = names.iter().enumerate().map(|(k, n)| (n.as_str(), k)).collect();
        let cubes = cube_vertices(mesh);
        let mut parents = Vec::with_capacity(names.len());
        let mut heads = Vec::with_capacity(names.len());
        for (name, bone) in &bones {
            let parent = match bone.parent.as_str() {
                "" => None,
                p => Some(*index.get(p).ok_or_else(|| bad(format!("bone '{name}' has unknown parent '{p}'")))?),
            };
            parents.push(parent);
            heads.push(place(&bone.head, mesh, &cubes).map_err(|m| bad(format!("bone '{name}': {m}")))?);
        }
        let joint_of = map_to_smplx(&names, &parents).map_err(bad)?;
        Ok(Rig { names, heads, joint_of })
    }

    /// Each SMPL-X joint at the mean head of its `At` bones (see `KEY_BONES`).
    fn smplx_joint_positions(&self) -> Vec<DVec3> {
        let mut sum = vec![(DVec3::ZERO, 0usize); NUM_JOINTS];
        for (k, name) in self.names.iter().enumerate() {
            if matches!(key_bone(name), Some((_, _, Role::At))) {
                let s = &mut sum[self.joint_of[k]];
                *s = (s.0 + self.heads[k], s.1 + 1);
            }
        }
        sum.iter().map(|&(p, n)| p / n as f64).collect()
    }
}

/// Skin vertices over the pelvis landmarks (original mesh numbering): left and right ASIS, left
/// and right PSIS: the skin under the `cmu41` waist markers as first placed from MakeHuman's own
/// hip joints. Fixed vertices, so the layouts (placed from the hips) cannot feed back into them.
const ASIS: [usize; 2] = [10991, 4368];
const PSIS: [usize; 2] = [11010, 4392];

/// The 55 joints at rest: the rig's bone heads, but the hips at their anatomical centres.
fn joint_positions(rig: &Rig, mesh: &ObjMesh) -> std::result::Result<Vec<DVec3>, String> {
    let mut joints = rig.smplx_joint_positions();
    place_hip_joint_centres(&mut joints, mesh)?;
    Ok(joints)
}

/// The hip joint centres from the pelvis landmarks by Harrington et al. (2007, J. Biomech. 40,
/// 595–602), in mm from the ASIS midpoint: 0.24·PD + 9.9 back, 0.30·PW + 10.9 down and
/// 0.33·PW + 7.3 out, with PW the ASIS distance and PD the ASIS-to-PSIS midpoint depth.
/// MakeHuman's `upperleg01` heads sit 5 cm further back (56 % of the pelvis depth behind the
/// ASIS; Harrington and CMU's own solve of 01_01 both give 29 %), see docs/open-body.md.
fn place_hip_joint_centres(joints: &mut [DVec3], mesh: &ObjMesh) -> std::result::Result<(), String> {
    let at = |i: usize| mean_position(mesh, [i]);
    let (asis_l, asis_r, psis_l, psis_r) = (at(ASIS[0])?, at(ASIS[1])?, at(PSIS[0])?, at(PSIS[1])?);
    for (side, hjc) in [("left", 1.0), ("right", -1.0)].map(|(n, s)| (n, harrington(asis_l, asis_r, psis_l, psis_r, s))) {
        let j = SMPLX_JOINT_NAMES.iter().position(|&n| n == format!("{side}_hip")).expect("SMPL-X has both hips");
        joints[j] = hjc;
    }
    Ok(())
}

/// One hip joint centre (`side` +1 left, −1 right) from the four landmarks, in metres.
fn harrington(asis_l: DVec3, asis_r: DVec3, psis_l: DVec3, psis_r: DVec3, side: f64) -> DVec3 {
    let (front, back) = ((asis_l + asis_r) / 2.0, (psis_l + psis_r) / 2.0);
    let (pw, pd) = ((asis_l - asis_r).length() * 1e3, (front - back).length() * 1e3);
    let lateral = (asis_l - asis_r).normalize();
    let forward = (front - back).reject_from_normalized(lateral).normalize();
    let up = forward.cross(lateral); // +Z × +X = +Y
    let mm = -(0.24 * pd + 9.9) * forward - (0.30 * pw + 10.9) * up + side * (0.33 * pw + 7.3) * lateral;
    front + mm * 1e-3
}

fn cube_vertices(mesh: &ObjMesh) -> HashMap<&str, Vec<u32>> {
    mesh.groups.iter().map(String::as_str).zip(mesh.vertices_by_group()).collect()
}

fn place(rule: &Placement, mesh: &ObjMesh, cubes: &HashMap<&str, Vec<u32>>) -> std::result::Result<DVec3, String> {
    match rule {
        Placement::Vertex { vertex_index } => mean_position(mesh, [*vertex_index]),
        Placement::Mean { vertex_indices } => mean_position(mesh, vertex_indices.iter().copied()),
        Placement::Cube { cube_name } => {
            let cube = cubes.get(cube_name.as_str()).ok_or_else(|| format!("no group '{cube_name}' in {MESH_FILE}"))?;
            mean_position(mesh, cube.iter().map(|&i| i as usize))
        }
    }
}

fn mean_position(mesh: &ObjMesh, ids: impl IntoIterator<Item = usize>) -> std::result::Result<DVec3, String> {
    let (mut sum, mut n) = (DVec3::ZERO, 0);
    for i in ids {
        if i >= mesh.num_vertices() {
            return Err(format!("vertex {i} is past the {} vertices of {MESH_FILE}", mesh.num_vertices()));
        }
        sum += vertex_metres(mesh, i);
        n += 1;
    }
    if n == 0 {
        Err("placement lists no vertices".into())
    } else {
        Ok(sum / n as f64)
    }
}

// ---------------------------------------------------------------------------------------------
// Bone → SMPL-X joint mapping

/// `At`: the bone's head gives the joint's location (the mean, if several bones); `In`: the bone
/// only adds its skinning weights to the joint.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Role {
    At,
    In,
}
use Role::{At, In};

/// The key MakeHuman bones (side suffix `.L`/`.R` stripped) and their SMPL-X joint (without the
/// `left_`/`right_` prefix). Every other bone joins the joint of its nearest ancestor listed here.
#[rustfmt::skip]
const KEY_BONES: &[(&str, &str, Role)] = &[
    // `root`'s head is a vertex on the buttocks; the pelvis cube (spine05, pelvis.L/R) is central.
    ("root", "pelvis", In), ("spine05", "pelvis", At), ("pelvis", "pelvis", In),
    ("upperleg01", "hip", At), ("upperleg02", "hip", In),
    ("lowerleg01", "knee", At), ("lowerleg02", "knee", In),
    ("foot", "ankle", At),
    ("toe1-1", "foot", At), ("toe2-1", "foot", At), ("toe3-1", "foot", At), ("toe4-1", "foot", At), ("toe5-1", "foot", At),
    // spine04 (the waist from the iliac crest up) belongs to the pelvis: as spine1 it carried the
    // waist markers half-way, and fits kinked there (docs/open-body.md, issue 10).
    ("spine04", "pelvis", In), ("spine03", "spine1", At), ("spine02", "spine2", At), ("spine01", "spine3", At),
    ("neck01", "neck", At), ("neck02", "neck", In), ("neck03", "neck", In),
    ("head", "head", At), ("jaw", "jaw", At), ("eye", "eye_smplhf", At),
    ("clavicle", "collar", At), ("shoulder01", "collar", In),
    ("upperarm01", "shoulder", At), ("upperarm02", "shoulder", In),
    ("lowerarm01", "elbow", At), ("lowerarm02", "elbow", In),
    ("wrist", "wrist", At),
    ("finger1-1", "thumb1", At), ("finger1-2", "thumb2", At), ("finger1-3", "thumb3", At),
    ("finger2-1", "index1", At), ("finger2-2", "index2", At), ("finger2-3", "index3", At),
    ("finger3-1", "middle1", At), ("finger3-2", "middle2", At), ("finger3-3", "middle3", At),
    ("finger4-1", "ring1", At), ("finger4-2", "ring2", At), ("finger4-3", "ring3", At),
    ("finger5-1", "pinky1", At), ("finger5-2", "pinky2", At), ("finger5-3", "pinky3", At),
];

/// `upperleg01.L` → ("upperleg01", Some("left")).
fn split_side(bone: &str) -> (&str, Option<&'static str>) {
    if let Some(b) = bone.strip_suffix(".L") {
        (b, Some("left"))
    } else if let Some(b) = bone.strip_suffix(".R") {
        (b, Some("right"))
    } else {
        (bone, None)
    }
}

/// The SMPL-X joint index and role of a key bone, None for the other bones.
fn key_bone(bone: &str) -> Option<(usize, &'static str, Role)> {
    let (base, side) = split_side(bone);
    let &(_, joint, role) = KEY_BONES.iter().find(|(b, _, _)| *b == base)?;
    smplx_index(joint, side).map(|j| (j, joint, role))
}

/// Central joints (pelvis, spine, neck, head, jaw) have no side prefix.
fn smplx_index(joint: &str, side: Option<&str>) -> Option<usize> {
    let find = |n: &str| SMPLX_JOINT_NAMES.iter().position(|&x| x == n);
    match (find(joint), side) {
        (Some(j), _) => Some(j),
        (None, Some(s)) => find(&format!("{s}_{joint}")),
        (None, None) => None,
    }
}

/// SMPL-X joint of every bone: its own if it is a key bone, else its nearest key ancestor's.
fn map_to_smplx(names: &[String], parents: &[Option<usize>]) -> std::result::Result<Vec<usize>, String> {
    let joint_of =
        (0..names.len()).map(|k| nearest_key_joint(k, names, parents)).collect::<std::result::Result<Vec<_>, _>>()?;
    let mut located = [false; NUM_JOINTS];
    names.iter().filter_map(|n| key_bone(n)).filter(|k| k.2 == At).for_each(|k| located[k.0] = true);
    if let Some(j) = located.iter().position(|&l| !l) {
        return Err(format!("no bone gives the location of SMPL-X joint '{}'", SMPLX_JOINT_NAMES[j]));
    }
    Ok(joint_of)
}

fn nearest_key_joint(bone: usize, names: &[String], parents: &[Option<usize>]) -> std::result::Result<usize, String> {
    let mut b = bone;
    for _ in 0..=names.len() {
        if let Some((j, _, _)) = key_bone(&names[b]) {
            return Ok(j);
        }
        b = parents[b].ok_or_else(|| format!("bone '{}' has no ancestor that maps to an SMPL-X joint", names[bone]))?;
    }
    Err(format!("bone '{}' is in a parent cycle", names[bone]))
}

// ---------------------------------------------------------------------------------------------
// Skinning weights

#[derive(Deserialize)]
struct WeightsJson {
    weights: HashMap<String, Vec<(usize, f64)>>,
}

/// Dense V×55 rows (kept vertices): each bone's weights summed into its SMPL-X joint, not yet
/// normalised.
fn joint_weight_rows(path: &Path, rig: &Rig, body: &BodyMesh, num_original: usize) -> Result<Vec<f64>> {
    let bad = |m: String| ModelError::invalid(path, m);
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    let file: WeightsJson = serde_json::from_slice(&bytes).map_err(|e| bad(e.to_string()))?;
    let mut rows = vec![0f64; body.kept.len() * NUM_JOINTS];
    for (bone, pairs) in &file.weights {
        let k = rig.names.binary_search(bone).map_err(|_| bad(format!("weights for unknown bone '{bone}'")))?;
        let j = rig.joint_of[k];
        for &(vi, w) in pairs {
            if vi >= num_original || !w.is_finite() || w < 0.0 {
                return Err(bad(format!("bone '{bone}': bad entry [{vi}, {w}] ({num_original} vertices)")));
            }
            match body.new_index[vi] {
                DROPPED => {}
                v => rows[v as usize * NUM_JOINTS + j] += w,
            }
        }
    }
    Ok(rows)
}

/// A vertex no bone weights would not move at all: give it the weights of the nearest weighted
/// vertex, which is what a painter would do. Returns how many vertices were filled.
fn fill_unweighted(rows: &mut [f64], verts: &[f32]) -> usize {
    let sums: Vec<f64> = rows.chunks_exact(NUM_JOINTS).map(|r| r.iter().sum()).collect();
    let weighted: Vec<usize> = (0..sums.len()).filter(|&v| sums[v] > 0.0).collect();
    let mut filled = 0;
    for v in (0..sums.len()).filter(|&v| sums[v] <= 0.0) {
        let p = point(verts, v);
        let Some(&near) = weighted
            .iter()
            .min_by(|&&a, &&b| p.distance_squared(point(verts, a)).total_cmp(&p.distance_squared(point(verts, b))))
        else {
            break;
        };
        rows.copy_within(near * NUM_JOINTS..(near + 1) * NUM_JOINTS, v * NUM_JOINTS);
        filled += 1;
    }
    filled
}

fn normalised_weights(rows: &[f64]) -> SparseWeights {
    let dense: Vec<f32> = rows
        .chunks_exact(NUM_JOINTS)
        .flat_map(|r| {
            let s: f64 = r.iter().sum();
            r.iter().map(move |&w| if s > 0.0 { (w / s) as f32 } else { 0.0 })
        })
        .collect();
    SparseWeights::from_dense(&dense, rows.len() / NUM_JOINTS, NUM_JOINTS)
}

// ---------------------------------------------------------------------------------------------
// Joint regressor

/// Nearest vertices taken in each of the 8 octants around a joint: the joint ends up enclosed by
/// its vertices, so the affine weights interpolate (small, mostly positive) instead of extrapolating.
const PER_OCTANT: usize = 2;
/// Fallback when the octant choice is degenerate: this many nearest vertices.
const FALLBACK_NEAREST: usize = 16;

/// Per joint, minimum-norm affine weights over nearby vertices: exact at the template, and since
/// Σw = 1 it commutes with translation and uniform scale, so shape changes move the joints.
fn joint_regressor(verts: &[f32], joints: &[DVec3], path: &Path) -> Result<SparseRegressor> {
    let rows = joints.iter().enumerate().map(|(j, &joint)| {
        let ids = octant_neighbours(verts, joint);
        let row = affine_weights(verts, &ids, joint)
            .or_else(|| affine_weights(verts, &nearest(verts, joint, FALLBACK_NEAREST), joint))
            .ok_or_else(|| ModelError::invalid(path, format!("no vertices around joint '{}'", SMPLX_JOINT_NAMES[j])))?;
        Ok(row)
    });
    Ok(SparseRegressor { rows: rows.collect::<Result<_>>()? })
}

fn point(verts: &[f32], v: usize) -> DVec3 {
    DVec3::new(verts[3 * v] as f64, verts[3 * v + 1] as f64, verts[3 * v + 2] as f64)
}

fn octant_neighbours(verts: &[f32], joint: DVec3) -> Vec<u32> {
    let mut best = [[(f64::INFINITY, u32::MAX); PER_OCTANT]; 8];
    for v in 0..verts.len() / 3 {
        let d = point(verts, v) - joint;
        let slots = &mut best[(d.x >= 0.0) as usize | ((d.y >= 0.0) as usize) << 1 | ((d.z >= 0.0) as usize) << 2];
        insert_sorted(slots, (d.length_squared(), v as u32));
    }
    best.iter().flatten().filter(|s| s.1 != u32::MAX).map(|s| s.1).collect()
}

fn nearest(verts: &[f32], joint: DVec3, k: usize) -> Vec<u32> {
    let mut by_distance: Vec<(f64, u32)> =
        (0..verts.len() / 3).map(|v| (point(verts, v).distance_squared(joint), v as u32)).collect();
    let k = k.min(by_distance.len());
    if k > 0 {
        by_distance.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
    }
    by_distance[..k].iter().map(|s| s.1).collect()
}

/// Keep the smallest entries of `slots` (ascending) after offering `item`.
fn insert_sorted(slots: &mut [(f64, u32)], item: (f64, u32)) {
    if item.0 < slots[slots.len() - 1].0 {
        let at = slots.iter().position(|s| item.0 < s.0).unwrap_or(slots.len() - 1);
        slots[at..].rotate_right(1);
        slots[at] = item;
    }
}

/// Minimum-norm w with Σw = 1 and Σ w_i v_i = target. With d_i = v_i − centroid and
/// M = Σ d_i d_iᵀ the solution is w_i = 1/n + d_i · M⁻¹ (target − centroid). None if the
/// vertices do not span 3-D.
fn affine_weights(verts: &[f32], ids: &[u32], target: DVec3) -> Option<Vec<(u32, f32)>> {
    let pts: Vec<DVec3> = ids.iter().map(|&v| point(verts, v as usize)).collect();
    let n = pts.len() as f64;
    let centroid = pts.iter().copied().sum::<DVec3>() / n;
    let m = pts.iter().fold(DMat3::ZERO, |m, &p| {
        let d = p - centroid;
        m + DMat3::from_cols(d * d.x, d * d.y, d * d.z)
    });
    let scale = (m.x_axis.x + m.y_axis.y + m.z_axis.z) / 3.0;
    let spans_3d = m.determinant() > 1e-9 * scale.powi(3); // false for NaN too
    if pts.len() < 4 || !spans_3d {
        return None;
    }
    let g = m.inverse() * (target - centroid);
    Some(ids.iter().zip(&pts).map(|(&v, &p)| (v, (1.0 / n + (p - centroid).dot(g)) as f32)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;
    use std::sync::OnceLock;

    fn assets() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../python/hoikit/data/body_model")
    }
    fn model() -> &'static BodyModel {
        static M: OnceLock<BodyModel> = OnceLock::new();
        M.get_or_init(|| build(&assets()).unwrap())
    }
    fn joint(name: &str) -> usize {
        SMPLX_JOINT_NAMES.iter().position(|&n| n == name).unwrap()
    }
    fn rest_joints() -> Vec<DVec3> {
        let j = model().j_regressor.apply(&model().v_template);
        j.chunks_exact(3).map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect()
    }
    struct Parts {
        mesh: ObjMesh,
        body: BodyMesh,
        rig: Rig,
    }
    fn parts() -> Parts {
        let mesh = obj::read(&assets().join(MESH_FILE)).unwrap();
        let body = BodyMesh::extract(&mesh, Path::new(MESH_FILE)).unwrap();
        let rig = Rig::read(&assets().join(RIG_FILE), &mesh).unwrap();
        Parts { mesh, body, rig }
    }

    #[test]
    fn only_the_body_group_is_kept() {
        let m = model();
        assert_eq!(m.kind, ModelKind::Open);
        // The `body` group: 13378 quads over 13380 vertices (the file has 19158 vertices, 18486 faces).
        assert_eq!((m.num_vertices(), m.faces.len()), (13380, 2 * 13378));
        let mut used = vec![false; m.num_vertices()];
        m.faces.iter().flatten().for_each(|&v| used[v as usize] = true);
        assert!(used.iter().all(|&u| u), "every kept vertex is used by a face");
        assert!(m.faces.iter().all(|f| f[0] != f[1] && f[1] != f[2] && f[0] != f[2]));
        assert!(m.v_template.iter().all(|x| x.is_finite()));
        assert_eq!((m.num_betas, m.num_expression, m.num_pose_correctives()), (crate::open_shape::names().len(), 0, 0));
        assert!(m.hand_left.is_none() && m.hand_right.is_none());
    }

    #[test]
    fn faces_wind_outwards() {
        let m = model();
        let p = |v: u32| point(&m.v_template, v as usize);
        let volume: f64 = m.faces.iter().map(|f| p(f[0]).dot(p(f[1]).cross(p(f[2]))) / 6.0).sum();
        assert!((0.04..0.08).contains(&volume), "signed volume {volume} m³");
    }

    #[test]
    fn quads_split_along_one_diagonal_keeping_winding() {
        let p = parts();
        let g = p.mesh.group_index(BODY_GROUP).unwrap();
        let quad = p.mesh.group_faces(g).next().unwrap();
        let q: Vec<u32> = quad.iter().map(|&i| p.body.new_index[i as usize]).collect();
        assert_eq!(p.body.faces[..2], [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]);
    }

    #[test]
    fn height_in_metres() {
        let h = model().height(&[]).unwrap();
        assert!((1.5..2.0).contains(&h), "height {h}");
        assert!((h - 1.6659).abs() < 1e-3, "height {h}");
    }

    #[test]
    fn left_is_plus_x_and_front_is_plus_z() {
        // `.L` bones lie at x > 0, except a few whose head is a midline rule shared with the `.R`
        // twin (pelvis, breast, oris04, oris06, special06, tongue05-07): those sit at x ≈ 0.
        let p = parts();
        let head = |b: &str| p.rig.heads[p.rig.names.binary_search(&b.to_string()).unwrap()];
        let (mut lateral, mut midline) = (0, 0);
        for left in p.rig.names.iter().filter(|n| n.ends_with(".L")) {
            let (l, r) = (head(left), head(&left.replace(".L", ".R")));
            if (l - r).length() < 1e-9 {
                assert!(l.x.abs() < 1e-3, "{left} shares a head with its twin off the midline");
                midline += 1;
            } else {
                assert!(l.x > 0.0 && r.x < 0.0, "{left}: x = {}, its .R twin x = {}", l.x, r.x);
                lateral += 1;
            }
        }
        assert_eq!((lateral, midline), (62, 8));
        let j = rest_joints();
        for name in SMPLX_JOINT_NAMES.iter().filter(|n| n.starts_with("left_")) {
            let right = name.replace("left_", "right_");
            assert!(j[joint(name)].x > 0.01, "{name}");
            assert!(
                (j[joint(name)] - j[joint(&right)] * DVec3::new(-1.0, 1.0, 1.0)).length() < 1e-4,
                "{name} mirrors {right}"
            );
        }
        assert!(j[joint("left_foot")].z > j[joint("left_ankle")].z + 0.08, "toes point to +Z");
        assert!(j[joint("left_eye_smplhf")].z > j[joint("head")].z + 0.08, "eyes look to +Z");
    }

    #[test]
    fn skeleton_is_smplx() {
        let m = model();
        assert_eq!(m.num_joints(), 55);
        assert_eq!(m.joint_names, SMPLX_JOINT_NAMES);
        assert_eq!(m.parents, SMPLX_PARENTS);
    }

    #[test]
    fn joint_chain_is_plausible() {
        let j = rest_joints();
        let y = |n: &str| j[joint(n)].y;
        assert!(y("head") > y("neck") && y("neck") > y("spine3") && y("spine3") > y("spine2"));
        assert!(y("spine2") > y("spine1") && y("spine1") > y("pelvis"));
        for s in ["left", "right"] {
            let jn = |n: &str| j[joint(&format!("{s}_{n}"))];
            assert!(
                jn("hip").y < y("pelvis") && jn("knee").y < jn("hip").y - 0.3 && jn("ankle").y < jn("knee").y - 0.3
            );
            assert!(jn("foot").y < jn("ankle").y);
            let out = |n: &str| jn(n).x.abs();
            assert!(out("collar") < out("shoulder") && out("shoulder") < out("elbow") && out("elbow") < out("wrist"));
            assert!(
                out("wrist") < out("middle1") && out("middle1") < out("middle2") && out("middle2") < out("middle3")
            );
            let thigh = (jn("hip") - jn("knee")).length();
            let shank = (jn("knee") - jn("ankle")).length();
            assert!((1.0..1.25).contains(&(thigh / shank)), "thigh {thigh} / shank {shank}");
        }
        assert!(y("jaw") < y("left_eye_smplhf") && y("neck") < y("jaw"));
    }

    #[test]
    fn generic_bones_join_their_nearest_key_ancestor() {
        let p = parts();
        let of = |bone: &str| SMPLX_JOINT_NAMES[p.rig.joint_of[p.rig.names.binary_search(&bone.to_string()).unwrap()]];
        assert_eq!(p.rig.names.len(), 163);
        for (bone, joint) in [
            ("metacarpal1.L", "left_wrist"),
            ("metacarpal4.R", "right_wrist"),
            ("breast.L", "spine2"),
            ("spine04", "pelvis"),
            ("tongue03", "jaw"),
            ("special04", "jaw"),
            ("oris01", "jaw"),
            ("oris05", "head"),
            ("levator03.L", "head"),
            ("orbicularis03.R", "head"),
            ("toe2-3.L", "left_foot"),
            ("toe1-2.R", "right_foot"),
            ("upperarm02.L", "left_shoulder"),
            ("spine01", "spine3"),
        ] {
            assert_eq!(of(bone), joint, "{bone}");
        }
        for (b, _, _) in KEY_BONES {
            for bone in [b.to_string(), format!("{b}.L"), format!("{b}.R")] {
                if p.rig.names.binary_search(&bone).is_ok() {
                    assert!(key_bone(&bone).is_some(), "{bone}");
                }
            }
        }
    }

    #[test]
    fn hip_is_the_harrington_centre_of_the_pelvis_landmarks() {
        // Recomputed by hand in the model axes (left +X, up +Y, front +Z): the four landmarks
        // are symmetric, so the pelvis frame is the sagittal plane tilted by the PSIS drop.
        let p = parts();
        let v = |i: usize| vertex_metres(&p.mesh, i);
        let (al, ar, pl, pr) = (v(ASIS[0]), v(ASIS[1]), v(PSIS[0]), v(PSIS[1]));
        assert!(al.x > 0.1 && ar.x < -0.1 && al.z > pl.z + 0.15, "ASIS in front, left at +X");
        let (front, back) = ((al + ar) / 2.0, (pl + pr) / 2.0);
        let (pw, pd) = ((al.x - ar.x) * 1e3, (front - back).length() * 1e3);
        let tilt = ((front.y - back.y) / (front.z - back.z)).atan();
        let (back_mm, down_mm, out_mm) = (0.24 * pd + 9.9, 0.30 * pw + 10.9, 0.33 * pw + 7.3);
        let expect = DVec3::new(out_mm, -back_mm * tilt.sin() - down_mm * tilt.cos(), -back_mm * tilt.cos() + down_mm * tilt.sin()) * 1e-3 + front;
        let hip = rest_joints()[joint("left_hip")];
        assert!((hip - expect).length() < 1e-6, "{hip} vs {expect}");
        let right = rest_joints()[joint("right_hip")];
        assert!((right - DVec3::new(-hip.x, hip.y, hip.z)).length() < 1e-6, "mirrored");
        // Deeper than the skin in front of it and about 5 cm in front of MakeHuman's own head.
        let head = p.rig.heads[p.rig.names.binary_search(&"upperleg01.L".to_string()).unwrap()];
        assert!(hip.z < al.z - 0.03 && (hip.z - head.z - 0.05).abs() < 0.01, "{hip} vs upperleg01 {head}");
    }

    #[test]
    fn every_kept_vertex_is_weighted_before_renormalising() {
        let p = parts();
        let rows = joint_weight_rows(&assets().join(WEIGHTS_FILE), &p.rig, &p.body, p.mesh.num_vertices()).unwrap();
        let sums: Vec<f64> = rows.chunks_exact(NUM_JOINTS).map(|r| r.iter().sum()).collect();
        assert!(sums.iter().all(|&s| (s - 1.0).abs() < 1e-4), "the file's weights already sum to 1 on the body");
        assert_eq!(fill_unweighted(&mut rows.clone(), &p.body.v_template), 0, "no kept vertex lacks weights");
        let m = model();
        for v in 0..m.num_vertices() {
            let s: f32 = m.weights.of(v).map(|(_, w)| w).sum();
            assert!((s - 1.0).abs() < 1e-5, "vertex {v} sums to {s}");
            assert!(m.weights.of(v).all(|(_, w)| w > 0.0 && w.is_finite()));
        }
    }

    #[test]
    fn unweighted_vertices_copy_their_nearest_weighted_neighbour() {
        let verts = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.9, 0.0, 0.0f32];
        let mut rows = vec![0.0; 3 * NUM_JOINTS];
        rows[0] = 1.0;
        rows[NUM_JOINTS + 5] = 0.5;
        rows[NUM_JOINTS + 6] = 0.5;
        assert_eq!(fill_unweighted(&mut rows, &verts), 1);
        assert_eq!(rows[2 * NUM_JOINTS + 5..2 * NUM_JOINTS + 7], [0.5, 0.5]);
    }

    #[test]
    fn regressor_is_exact_at_the_template() {
        let p = parts();
        let expected = joint_positions(&p.rig, &p.mesh).unwrap();
        let got = rest_joints();
        let worst = expected.iter().zip(&got).map(|(e, g)| (*e - *g).length()).fold(0.0, f64::max);
        assert!(worst < 1e-6, "worst joint error {worst} m");
        let rows = &model().j_regressor.rows;
        assert!(rows.iter().all(|r| (4..=16).contains(&r.len())));
        for (j, r) in rows.iter().enumerate() {
            let sum: f64 = r.iter().map(|&(_, w)| w as f64).sum();
            assert!((sum - 1.0).abs() < 1e-6, "{}: Σw = {sum}", SMPLX_JOINT_NAMES[j]);
        }
    }

    #[test]
    fn regressor_follows_translation_and_scale() {
        let m = model();
        let (s, t) = (1.3f64, DVec3::new(0.5, -2.0, 1.0));
        let moved: Vec<f32> = m
            .v_template
            .chunks_exact(3)
            .flat_map(|p| (DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) * s + t).as_vec3().to_array())
            .collect();
        let j = m.j_regressor.apply(&moved);
        for (k, rest) in rest_joints().iter().enumerate() {
            let want = *rest * s + t;
            let got = DVec3::new(j[3 * k] as f64, j[3 * k + 1] as f64, j[3 * k + 2] as f64);
            assert!((got - want).length() < 1e-5, "{}: {got} vs {want}", SMPLX_JOINT_NAMES[k]);
        }
    }

    #[test]
    fn missing_or_corrupt_assets_are_errors_naming_the_file() {
        let e = build(Path::new("/nonexistent/body_model")).unwrap_err().to_string();
        assert!(e.contains(MESH_FILE), "{e}");
        let dir = std::env::temp_dir().join(format!("hoikit-open-body-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(assets().join(MESH_FILE), dir.join(MESH_FILE)).unwrap();
        let e = build(&dir).unwrap_err().to_string();
        assert!(e.contains(RIG_FILE), "{e}");
        std::fs::write(dir.join(RIG_FILE), "{\"root\": {\"parent\": \"\", \"head\": {\"strategy\": \"VERTEX\"}}}")
            .unwrap();
        let e = build(&dir).unwrap_err().to_string();
        assert!(e.contains(RIG_FILE) && e.contains("vertex_index"), "{e}");
        std::fs::write(
            dir.join(RIG_FILE),
            "{\"root\": {\"parent\": \"\", \"head\": {\"strategy\": \"VERTEX\", \"vertex_index\": 99999}}}",
        )
        .unwrap();
        let e = build(&dir).unwrap_err().to_string();
        assert!(e.contains(RIG_FILE) && e.contains("past the 19158 vertices"), "{e}");
        std::fs::write(
            dir.join(RIG_FILE),
            "{\"root\": {\"parent\": \"\", \"head\": {\"strategy\": \"VERTEX\", \"vertex_index\": 1}}}",
        )
        .unwrap();
        let e = build(&dir).unwrap_err().to_string();
        assert!(e.contains(RIG_FILE) && e.contains("no bone gives the location"), "{e}");
        std::fs::copy(assets().join(RIG_FILE), dir.join(RIG_FILE)).unwrap();
        std::fs::write(dir.join(WEIGHTS_FILE), "{\"weights\": {\"root\": [[19158, 1.0]]}}").unwrap();
        let e = build(&dir).unwrap_err().to_string();
        assert!(e.contains(WEIGHTS_FILE) && e.contains("bad entry"), "{e}");
        std::fs::write(dir.join(WEIGHTS_FILE), "{\"weights\": ").unwrap();
        let e = build(&dir).unwrap_err().to_string();
        assert!(e.contains(WEIGHTS_FILE), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
