//! GRAB sequences (official-models.md §6): `grab/sN/<object>_<intent>_<k>.npz`, whose keys are
//! 0-d object arrays holding dicts of arrays (read by the safe pickle VM, never by running code),
//! plus the subject templates and object/table meshes they reference by relative path.
//!
//! Rigid objects: GRAB applies `global_orient` in the **row-vector** convention,
//! `v_world = v_mesh @ Rodrigues(global_orient) + transl` ([`rigid_vertices`]).
//! [`rigid_rotations`] gives the same motion as column-convention matrices (`v' = R v + t`,
//! `R = Rodrigues(global_orient)ᵀ`), so no caller has to know about the row convention.
//! GRAB's world frame is Z-up, metres; body parameters are for an SMPL-X model (Y-up model space).
use crate::error::{ModelError, Result};
use crate::pickle::{NpzValues, Value};
use crate::ply::{self, Mesh};
use crate::rotation::{aa_to_mat, Mat3};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// T rows of `width` numbers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frames {
    pub data: Vec<f32>,
    pub width: usize,
}

/// Named per-frame parameters in file order (`body.params`, `rhand.params`, ...).
#[derive(Debug, Clone, Default)]
pub struct Params(pub Vec<(String, Frames)>);

impl Params {
    pub fn get(&self, name: &str) -> Option<&Frames> {
        self.0.iter().find(|(n, _)| n == name).map(|(_, f)| f)
    }
}

/// The body or one hand: parameters and the personal template (`vtemp`).
#[derive(Debug, Clone)]
pub struct Subject {
    pub params: Params,
    /// The path as stored in the file.
    pub vtemp: String,
    /// Where it was found, and its vertices (V×3); `None`/empty when meshes were not loaded.
    pub vtemp_path: Option<PathBuf>,
    pub template: Vec<f32>,
}

/// The object or the table: rigid parameters and its mesh.
#[derive(Debug, Clone)]
pub struct Rigid {
    pub params: Params,
    pub mesh: String,
    pub mesh_path: Option<PathBuf>,
    pub geometry: Mesh,
}

/// Per-frame contact labels, T × width (official-models.md §6).
#[derive(Debug, Clone, Default)]
pub struct Labels {
    pub data: Vec<i32>,
    pub width: usize,
}

#[derive(Debug, Clone)]
pub struct GrabSequence {
    pub path: PathBuf,
    pub gender: String,
    pub sbj_id: String,
    pub obj_name: String,
    pub motion_intent: String,
    pub framerate: f64,
    pub n_frames: usize,
    pub n_comps: usize,
    pub body: Subject,
    pub lhand: Subject,
    pub rhand: Subject,
    pub object: Rigid,
    pub table: Rigid,
    pub contact_body: Labels,
    pub contact_object: Labels,
}

/// Expected columns of a parameter.
#[derive(Clone, Copy)]
enum Width {
    Fixed(usize),
    HandComponents,
    Any,
}

use Width::{Any, Fixed, HandComponents};

const BODY_PARAMS: [(&str, Width); 10] = [
    ("transl", Fixed(3)),
    ("global_orient", Fixed(3)),
    ("body_pose", Fixed(63)),
    ("jaw_pose", Fixed(3)),
    ("leye_pose", Fixed(3)),
    ("reye_pose", Fixed(3)),
    ("left_hand_pose", HandComponents),
    ("right_hand_pose", HandComponents),
    ("expression", Any),
    ("fullpose", Fixed(165)),
];
const HAND_PARAMS: [(&str, Width); 4] = [("global_orient", Fixed(3)), ("hand_pose", HandComponents), ("transl", Fixed(3)), ("fullpose", Any)];
const RIGID_PARAMS: [(&str, Width); 2] = [("transl", Fixed(3)), ("global_orient", Fixed(3))];

/// Reads a sequence; with `meshes`, also the templates and meshes it references (an error names
/// the sequence and the missing path). Without, only the `.npz` is read.
pub fn read(path: &Path, meshes: bool) -> Result<GrabSequence> {
    let mut r = Reader { ar: NpzValues::open(path)?, path, n: 0, comps: 0 };
    let n_frames = r.count("n_frames")?;
    let n_comps = r.count("n_comps")?;
    (r.n, r.comps) = (n_frames, n_comps);
    let mut contact = r.dict("contact")?;
    let mut seq = GrabSequence {
        path: path.to_path_buf(),
        gender: r.string("gender")?,
        sbj_id: r.string("sbj_id")?,
        obj_name: r.string("obj_name")?,
        motion_intent: r.string("motion_intent")?,
        framerate: r.framerate()?,
        n_frames,
        n_comps,
        body: r.subject("body", &BODY_PARAMS)?,
        lhand: r.subject("lhand", &HAND_PARAMS)?,
        rhand: r.subject("rhand", &HAND_PARAMS)?,
        object: r.rigid("object", "object_mesh")?,
        table: r.rigid("table", "table_mesh")?,
        contact_body: r.labels(&mut contact, "body")?,
        contact_object: r.labels(&mut contact, "object")?,
    };
    if meshes {
        load_meshes(&mut seq)?;
    }
    Ok(seq)
}

struct Reader<'p> {
    ar: NpzValues,
    path: &'p Path,
    n: usize,
    comps: usize,
}

impl Reader<'_> {
    fn bad(&self, key: &str, msg: impl std::fmt::Display) -> ModelError {
        ModelError::invalid(self.path, format!("key '{key}' {msg}"))
    }

    fn string(&mut self, key: &str) -> Result<String> {
        let v = self.ar.require(key)?;
        v.as_str().map(str::to_string).ok_or_else(|| self.bad(key, format!("must be a string, got a {}", v.type_name())))
    }

    fn number(&mut self, key: &str) -> Result<f64> {
        let v = self.ar.require(key)?;
        v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| self.bad(key, format!("must be a number, got a {}", v.item().type_name())))
    }

    fn count(&mut self, key: &str) -> Result<usize> {
        let x = self.number(key)?;
        if x < 0.0 || x.fract() != 0.0 || x > u32::MAX as f64 {
            return Err(self.bad(key, format!("must be a whole number, got {x}")));
        }
        Ok(x as usize)
    }

    fn framerate(&mut self) -> Result<f64> {
        let r = self.number("framerate")?;
        if r <= 0.0 {
            return Err(self.bad("framerate", format!("must be positive, got {r}")));
        }
        Ok(r)
    }

    /// The dict stored under `key`.
    fn dict(&mut self, key: &str) -> Result<Value> {
        match self.ar.require(key)?.into_item() {
            v @ Value::Dict(_) => Ok(v),
            other => Err(self.bad(key, format!("must hold a dict, got a {}", other.type_name()))),
        }
    }

    fn entry<'v>(&self, d: &'v Value, key: &str, name: &str) -> Result<&'v Value> {
        d.get(name).ok_or_else(|| ModelError::invalid(self.path, format!("key '{key}' has no '{name}'")))
    }

    fn params(&self, d: &Value, key: &str, spec: &[(&str, Width)]) -> Result<Params> {
        let params = self.entry(d, key, "params")?;
        let mut out = Params::default();
        for &(name, width) in spec {
            let full = format!("{key}.params.{name}");
            let v = params.get(name).ok_or_else(|| ModelError::invalid(self.path, format!("missing '{full}'")))?;
            out.0.push((name.to_string(), self.frames(v, &full, width)?));
        }
        Ok(out)
    }

    fn frames(&self, v: &Value, key: &str, width: Width) -> Result<Frames> {
        let a = v.as_array().ok_or_else(|| self.bad(key, format!("must be an array, got a {}", v.type_name())))?;
        let data = a.to_f32().ok_or_else(|| self.bad(key, "is not numeric"))?;
        let want = match width {
            Fixed(w) => Some(w),
            HandComponents => Some(self.comps),
            Any => None,
        };
        let ok = matches!(a.shape[..], [t, w] if t == self.n && want.is_none_or(|x| x == w));
        if !ok {
            let cols = want.map_or("K".to_string(), |w| w.to_string());
            return Err(self.bad(key, format!("has shape {:?}, expected (n_frames, {cols}) = ({}, {cols})", a.shape, self.n)));
        }
        if let Some(i) = data.iter().position(|x| !x.is_finite()) {
            return Err(self.bad(key, format!("has a non-finite value at flat index {i}")));
        }
        Ok(Frames { width: a.shape[1], data })
    }

    fn path_string(&self, d: &Value, key: &str, name: &str) -> Result<String> {
        let v = self.entry(d, key, name)?;
        v.as_str().map(str::to_string).ok_or_else(|| self.bad(&format!("{key}.{name}"), "must be a path string"))
    }

    fn subject(&mut self, key: &str, spec: &[(&str, Width)]) -> Result<Subject> {
        let d = self.dict(key)?;
        let params = self.params(&d, key, spec)?;
        Ok(Subject { params, vtemp: self.path_string(&d, key, "vtemp")?, vtemp_path: None, template: vec![] })
    }

    fn rigid(&mut self, key: &str, mesh_key: &str) -> Result<Rigid> {
        let d = self.dict(key)?;
        let params = self.params(&d, key, &RIGID_PARAMS)?;
        Ok(Rigid { params, mesh: self.path_string(&d, key, mesh_key)?, mesh_path: None, geometry: Mesh::default() })
    }

    fn labels(&self, contact: &mut Value, name: &str) -> Result<Labels> {
        let full = format!("contact.{name}");
        let v = contact.take(name).ok_or_else(|| ModelError::invalid(self.path, format!("key 'contact' has no '{name}'")))?;
        let Value::Array(a) = v.into_item() else { return Err(self.bad(&full, "must be an array")) };
        let (shape, data) = (a.shape.clone(), a.into_i32().ok_or_else(|| self.bad(&full, "must hold integer labels"))?);
        match shape[..] {
            [t, w] if t == self.n => Ok(Labels { data, width: w }),
            _ => Err(self.bad(&full, format!("has shape {shape:?}, expected ({}, vertices)", self.n))),
        }
    }
}

fn load_meshes(seq: &mut GrabSequence) -> Result<()> {
    let path = seq.path.clone();
    for (what, s) in [("body", &mut seq.body), ("lhand", &mut seq.lhand), ("rhand", &mut seq.rhand)] {
        let p = find_mesh(&path, &s.vtemp, &format!("{what}.vtemp"))?;
        s.template = ply::read_vertices(&p).map_err(|e| ModelError::invalid(&path, format!("{what}.vtemp: {e}")))?;
        s.vtemp_path = Some(p);
    }
    for (what, r) in [("object.object_mesh", &mut seq.object), ("table.table_mesh", &mut seq.table)] {
        let p = find_mesh(&path, &r.mesh, what)?;
        r.geometry = ply::read_mesh(&p).map_err(|e| ModelError::invalid(&path, format!("{what}: {e}")))?;
        r.mesh_path = Some(p);
    }
    let checks = [("object", &seq.contact_object, &seq.object.geometry.vertices), ("body", &seq.contact_body, &seq.body.template)];
    for (what, labels, verts) in checks {
        if labels.width != verts.len() / 3 {
            let msg = format!("key 'contact.{what}' has {} columns, the {what} mesh has {} vertices", labels.width, verts.len() / 3);
            return Err(ModelError::invalid(&path, msg));
        }
    }
    Ok(())
}

/// Where GRAB's relative path `rel` points: relative to the folder above `grab/`
/// (`<root>/grab/sN/<seq>.npz`), else to any folder above the sequence, else the file of that
/// name next to the sequence.
pub fn mesh_candidates(seq: &Path, rel: &str) -> Vec<PathBuf> {
    let seq = std::path::absolute(seq).unwrap_or_else(|_| seq.to_path_buf());
    let dir = seq.parent().unwrap_or(Path::new("."));
    let mut out: Vec<PathBuf> = Vec::new();
    let rel = Path::new(rel.trim_start_matches("./"));
    let grab_root = dir.parent().and_then(Path::parent);
    let next_to = rel.file_name().map(|name| dir.join(name));
    for p in grab_root.into_iter().chain(dir.ancestors()).map(|base| base.join(rel)).chain(next_to) {
        if !out.contains(&p) {
            out.push(p);
        }
    }
    out
}

fn find_mesh(seq: &Path, rel: &str, what: &str) -> Result<PathBuf> {
    let tried = mesh_candidates(seq, rel);
    if let Some(found) = tried.iter().find(|p| p.is_file()) {
        return Ok(found.clone());
    }
    let first = tried.first().map(|p| p.display().to_string()).unwrap_or_default();
    let next_to = tried.last().map(|p| p.display().to_string()).unwrap_or_default();
    Err(ModelError::invalid(
        seq,
        format!("{what} '{rel}' not found: looked for {first} (GRAB layout <root>/grab/sN/<seq>.npz), in every folder above the sequence, and {next_to}"),
    ))
}

/// GRAB's rigid transform for each frame: `v_world = v_mesh @ Rodrigues(aa) + transl` (row
/// vectors). `mesh` is V×3, `orient` and `transl` F×3; returns F×V×3.
pub fn rigid_vertices(mesh: &[f32], orient: &[f32], transl: &[f32]) -> Vec<f32> {
    let v3 = mesh.len() / 3 * 3;
    let frames = orient.len().min(transl.len()) / 3;
    let mut out = vec![0f32; frames * v3];
    out.par_chunks_mut(v3.max(1)).enumerate().take(frames).for_each(|(f, dst)| {
        let r = aa_to_mat([orient[3 * f], orient[3 * f + 1], orient[3 * f + 2]]).map(f64::from);
        let t = &transl[3 * f..3 * f + 3];
        for (o, p) in dst.chunks_exact_mut(3).zip(mesh.chunks_exact(3)) {
            let p = [p[0], p[1], p[2]].map(f64::from);
            for i in 0..3 {
                o[i] = (p[0] * r[i] + p[1] * r[3 + i] + p[2] * r[6 + i] + f64::from(t[i])) as f32;
            }
        }
    });
    out
}

/// The same motion as column-convention rotations (`v' = R v + t`): `R = Rodrigues(aa)ᵀ`.
pub fn rigid_rotations(orient: &[f32]) -> Vec<Mat3> {
    orient
        .chunks_exact(3)
        .map(|a| {
            let m = aa_to_mat([a[0], a[1], a[2]]);
            [m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_convention_equals_transposed_column_rotation() {
        let mesh = [0.1f32, 0.2, -0.3, 1.0, 0.0, 0.5];
        let (orient, transl) = ([0.3f32, -0.8, 0.4], [1.0f32, 2.0, 3.0]);
        let world = rigid_vertices(&mesh, &orient, &transl);
        let r = rigid_rotations(&orient)[0];
        for (w, p) in world.chunks_exact(3).zip(mesh.chunks_exact(3)) {
            for i in 0..3 {
                let col = r[3 * i] * p[0] + r[3 * i + 1] * p[1] + r[3 * i + 2] * p[2] + transl[i];
                assert!((w[i] - col).abs() < 1e-6);
            }
        }
        // Applying Rodrigues(aa) itself to column vectors (the known mistake) gives other points.
        let m = aa_to_mat(orient);
        let wrong = m[0] * mesh[0] + m[1] * mesh[1] + m[2] * mesh[2] + transl[0];
        assert!((wrong - world[0]).abs() > 1e-3);
    }

    #[test]
    fn mesh_paths_follow_the_grab_layout() {
        let c = mesh_candidates(Path::new("/data/GRAB/grab/s1/apple_eat_1.npz"), "tools/object_meshes/contact_meshes/apple.ply");
        assert_eq!(c[0], Path::new("/data/GRAB/tools/object_meshes/contact_meshes/apple.ply"));
        assert_eq!(c.last().unwrap(), Path::new("/data/GRAB/grab/s1/apple.ply"));
        assert!(c.contains(&PathBuf::from("/data/GRAB/grab/s1/tools/object_meshes/contact_meshes/apple.ply")));
    }
}
