//! Takes (docs/take-format.md): one body's motion (a body model reference, shape, per-frame pose
//! and translation) and one rigid object (mesh and per-frame transform), in one world frame.
//!
//! Two file forms are read: hoikit's own take `.npz` (plain arrays, no pickles) and GRAB
//! sequences, whose object motion is converted from GRAB's row-vector convention to column
//! rotations here ([`grab::rigid_rotations`]), so nothing downstream knows about rows.
use hoikit_core::grab::{self, Frames, GrabSequence};
use hoikit_core::mesh::{self, TriMesh};
use hoikit_core::model::BodyModel;
use hoikit_core::pickle::{NpzValues, Value};
use hoikit_core::pose::{self, HandOptions, SmplxParts};
use hoikit_core::rotation::Mat3;
use hoikit_core::lbs::Coeffs;
use hoikit_core::{ply, ModelError, Result};
use std::borrow::Cow;
use std::path::{Path, PathBuf};

/// Version written in `hoikit_take`; readers accept this and older.
pub const TAKE_VERSION: i64 = 1;
/// How far from orthonormal an object rotation may be (|RᵀR − I|, |det R − 1|).
const ROTATION_TOLERANCE: f64 = 1e-3;

#[derive(Debug, Clone, PartialEq)]
pub enum ModelRef {
    /// The open body (`model = "open"`).
    Open,
    /// A model file, resolved against the take's folder.
    File(PathBuf),
    /// GRAB names no file, only the subject's gender: the caller picks the SMPL-X file.
    Gender(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TakeFormat {
    Hoikit,
    Grab,
}

/// GRAB's SMPL-X parameters, assembled as GRAB does (PCA hands, `flat_hand_mean=False`) when the
/// model has hand PCA data ([`Take::full_pose`]).
#[derive(Debug, Clone)]
pub struct GrabPose {
    pub n_comps: usize,
    /// F × width each, in the order of `GRAB_POSE_PARTS`.
    pub parts: Vec<Frames>,
}

/// The rigid object: mesh in its own frame, `v_world = R v + t` per frame (column convention).
#[derive(Debug, Clone, Default)]
pub struct ObjectTrack {
    pub name: String,
    pub mesh: TriMesh,
    pub rotations: Vec<Mat3>,
    pub translations: Vec<[f32; 3]>,
}

#[derive(Debug, Clone)]
pub struct Take {
    pub path: PathBuf,
    pub format: TakeFormat,
    pub model: ModelRef,
    /// A personal template (GRAB `vtemp`, or `model_template`): replaces the model's v_template.
    pub template: Option<(PathBuf, Vec<f32>)>,
    pub framerate: f64,
    pub num_frames: usize,
    pub num_joints: usize,
    /// F × J × 3 axis-angle, the full pose in the model's joint order.
    pub poses: Vec<f32>,
    pub grab_pose: Option<GrabPose>,
    pub betas: Vec<f32>,
    /// F × `expression_width`, or empty.
    pub expression: Vec<f32>,
    pub expression_width: usize,
    /// F × 3, added after skinning.
    pub trans: Vec<f32>,
    pub object: ObjectTrack,
    /// Vertical axis of the take's frame: 1 (Y, model coordinates) or 2 (Z, GRAB); 0 for X.
    pub up_axis: usize,
    /// World height of the object's centroid per frame (for the lift rule).
    pub object_heights: Vec<f32>,
    /// Contact labels stored with the take (GRAB's own annotation), the reference for metrics.
    pub stored: Option<StoredContacts>,
    pub warnings: Vec<String>,
}

/// Per-frame contact labels as lists (CSR over frames): frame f's body vertices in contact are
/// `body_indices[body_offsets[f]..body_offsets[f + 1]]`; object vertices likewise, with labels.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StoredContacts {
    pub body_width: usize,
    pub object_width: usize,
    pub body_offsets: Vec<u64>,
    pub body_indices: Vec<u32>,
    pub object_offsets: Vec<u64>,
    pub object_indices: Vec<u32>,
    pub object_labels: Vec<u8>,
}

impl StoredContacts {
    /// From GRAB's dense (T × width) labels: body > 0 is contact, object k > 0 is label k.
    fn from_grab(body: &grab::Labels, object: &grab::Labels) -> Self {
        let mut s = StoredContacts { body_width: body.width, object_width: object.width, body_offsets: vec![0], object_offsets: vec![0], ..Default::default() };
        for row in body.data.chunks_exact(body.width.max(1)) {
            s.body_indices.extend(row.iter().enumerate().filter(|(_, &l)| l > 0).map(|(v, _)| v as u32));
            s.body_offsets.push(s.body_indices.len() as u64);
        }
        for row in object.data.chunks_exact(object.width.max(1)) {
            for (v, &l) in row.iter().enumerate().filter(|(_, &l)| l > 0) {
                s.object_indices.push(v as u32);
                s.object_labels.push(l.clamp(0, 255) as u8);
            }
            s.object_offsets.push(s.object_indices.len() as u64);
        }
        s
    }
}

/// Reads a hoikit take or a GRAB sequence (told apart by the `hoikit_take` key).
pub fn read(path: &Path) -> Result<Take> {
    let ar = NpzValues::open(path)?;
    if ar.has("hoikit_take") {
        return HoikitReader { ar, path }.read();
    }
    if ar.has("body") && ar.has("object") {
        drop(ar);
        return from_grab(grab::read(path, true)?);
    }
    Err(ModelError::invalid(path, "neither a hoikit take (no 'hoikit_take' key) nor a GRAB sequence (no 'body'/'object' keys)"))
}

impl Take {
    fn bad(&self, msg: impl Into<String>) -> ModelError {
        ModelError::invalid(&self.path, msg)
    }

    /// The model with this take's personal template, when it has one that fits; a template that
    /// does not fit a model of another kind (the open body for a GRAB subject) is skipped with a
    /// warning, one that does not fit an SMPL-X model is an error.
    pub fn body_model<'m>(&self, base: &'m BodyModel, warnings: &mut Vec<String>) -> Result<Cow<'m, BodyModel>> {
        let Some((tpath, verts)) = &self.template else { return Ok(Cow::Borrowed(base)) };
        if verts.len() == base.v_template.len() {
            let mut m = base.clone();
            m.v_template = verts.clone();
            m.validate()?;
            return Ok(Cow::Owned(m));
        }
        let msg = format!("template {} has {} vertices, the {} model has {}", tpath.display(), verts.len() / 3, base.kind.as_str(), base.num_vertices());
        if base.kind == hoikit_core::ModelKind::SmplX {
            return Err(self.bad(msg));
        }
        warnings.push(format!("{}: {msg}; the template is not used", self.path.display()));
        Ok(Cow::Borrowed(base))
    }

    /// F × J × 3 axis-angle for `model`: GRAB's PCA assembly when the take is GRAB and the model
    /// has hand PCA, otherwise the stored full pose.
    pub fn full_pose<'t>(&'t self, model: &BodyModel) -> Result<Cow<'t, [f32]>> {
        if model.num_joints() != self.num_joints {
            let msg = format!("the take has {} joints per frame, the {} model has {}", self.num_joints, model.kind.as_str(), model.num_joints());
            return Err(self.bad(msg));
        }
        let Some(g) = self.grab_pose.as_ref().filter(|_| model.hand_left.is_some() && model.hand_right.is_some()) else {
            return Ok(Cow::Borrowed(&self.poses));
        };
        let part = |i: usize| Coeffs::PerFrame { data: &g.parts[i].data, width: g.parts[i].width };
        let parts = SmplxParts {
            global_orient: part(0),
            body_pose: part(1),
            jaw_pose: part(2),
            leye_pose: part(3),
            reye_pose: part(4),
            left_hand_pose: part(5),
            right_hand_pose: part(6),
        };
        let opts = HandOptions { use_pca: true, num_pca_comps: g.n_comps, flat_hand_mean: false };
        pose::smplx_full_pose(model, self.num_frames, &parts, opts).map(Cow::Owned)
    }
}

// ------------------------------------------------------------------------------ world matrices

/// A take from world transforms, as a scene holds them (the Blender add-on): per frame the
/// armature's and the object's world matrices (row-major 4×4, column vectors).
pub struct WorldInput {
    /// Names the take in messages.
    pub name: String,
    pub model: ModelRef,
    pub framerate: f64,
    /// F × J × 3 axis-angle.
    pub poses: Vec<f32>,
    pub num_joints: usize,
    pub betas: Vec<f32>,
    /// F × 3, in model coordinates.
    pub trans: Vec<f32>,
    /// Model coordinates → the armature's own axes (Blender: (x, y, z) → (x, −z, y)).
    pub model_axes: Mat3,
    pub armature_world: Vec<[f32; 16]>,
    /// The object's mesh in its own (unscaled) coordinates, and its world matrices.
    pub object: TriMesh,
    pub object_name: String,
    pub object_world: Vec<[f32; 16]>,
    /// The world's up direction, for the lift rule.
    pub up: [f32; 3],
}

/// How far an object's scale may drift over the frames (relative) before it is an error.
const SCALE_TOLERANCE: f32 = 1e-4;

/// Expresses the object's motion in the body's model coordinates: `M = (A·C)⁻¹ · O` per frame
/// (A armature world, C model axes, O object world). The armature must be rigid; the object may
/// be scaled (constant per axis; the scale is applied to its mesh), never sheared.
pub fn from_world(input: WorldInput) -> Result<Take> {
    let f = input.armature_world.len();
    let bad = |m: String| ModelError::invalid(&input.name, m);
    if input.object_world.len() != f {
        return Err(bad(format!("{} object matrices for {f} armature matrices", input.object_world.len())));
    }
    let (mut rotations, mut translations, mut heights) = (Vec::with_capacity(f), Vec::with_capacity(f), Vec::with_capacity(f));
    let mut scale0: Option<[f32; 3]> = None;
    let c = centroid(&input.object.positions);
    for (i, (a, o)) in input.armature_world.iter().zip(&input.object_world).enumerate() {
        let (ra, ta) = split_affine(a);
        let rb = hoikit_core::rotation::mat_mul(&ra, &input.model_axes);
        if !is_rotation(&rb) {
            return Err(bad(format!("frame {i}: the armature's world matrix is scaled or sheared (apply its scale)")));
        }
        let (lo, to) = split_affine(o);
        let l = hoikit_core::rotation::mat_mul(&transpose(&rb), &lo);
        let t = inverse_transform(&rb, &ta, to);
        let (r, s) = split_scale(&l).ok_or_else(|| bad(format!("frame {i}: the object's world matrix is sheared or flat")))?;
        let s0 = *scale0.get_or_insert(s);
        if (0..3).any(|k| (s[k] - s0[k]).abs() > SCALE_TOLERANCE * s0[k]) {
            return Err(bad(format!("frame {i}: the object's scale changes over the frames ({s:?} vs {s0:?})")));
        }
        rotations.push(r);
        translations.push(t);
        let w = transform(&lo, &to, c);
        heights.push((0..3).map(|k| w[k] * input.up[k]).sum());
    }
    let s0 = scale0.unwrap_or([1.0; 3]);
    let up_axis = model_up_axis(&input, 0);
    let positions = input.object.positions.iter().map(|p| std::array::from_fn(|k| p[k] * s0[k])).collect();
    let take = Take {
        path: PathBuf::from(&input.name),
        format: TakeFormat::Hoikit,
        model: input.model,
        template: None,
        framerate: input.framerate,
        num_frames: f,
        num_joints: input.num_joints,
        poses: input.poses,
        grab_pose: None,
        betas: input.betas,
        expression: vec![],
        expression_width: 0,
        trans: input.trans,
        object: ObjectTrack { name: input.object_name, mesh: TriMesh { positions, triangles: input.object.triangles }, rotations, translations },
        up_axis,
        object_heights: heights,
        stored: None,
        warnings: vec![],
    };
    finish(take)
}

/// The model axis (1 or 2, as in take files; 0 allowed) closest to the world's up at `frame`.
fn model_up_axis(input: &WorldInput, frame: usize) -> usize {
    let Some(a) = input.armature_world.get(frame) else { return 1 };
    let rb = hoikit_core::rotation::mat_mul(&split_affine(a).0, &input.model_axes);
    let up_model: [f32; 3] = std::array::from_fn(|i| (0..3).map(|k| rb[3 * k + i] * input.up[k]).sum());
    (0..3).max_by(|&a, &b| up_model[a].total_cmp(&up_model[b])).unwrap_or(1)
}

fn split_affine(m: &[f32; 16]) -> (Mat3, [f32; 3]) {
    ([m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]], [m[3], m[7], m[11]])
}

fn transpose(m: &Mat3) -> Mat3 {
    [m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]]
}

/// `l = r · diag(s)` with r a rotation and s > 0 (Blender's T·R·S), or `None` (shear, flat).
fn split_scale(l: &Mat3) -> Option<(Mat3, [f32; 3])> {
    let s: [f32; 3] = std::array::from_fn(|k| (l[k] * l[k] + l[3 + k] * l[3 + k] + l[6 + k] * l[6 + k]).sqrt());
    if !s.iter().all(|&x| x > 1e-12 && x.is_finite()) {
        return None;
    }
    let r: Mat3 = std::array::from_fn(|i| l[i] / s[i % 3]);
    is_rotation(&r).then_some((r, s))
}

// ------------------------------------------------------------------------------ GRAB

const GRAB_POSE_PARTS: [&str; 7] = ["global_orient", "body_pose", "jaw_pose", "leye_pose", "reye_pose", "left_hand_pose", "right_hand_pose"];

fn from_grab(seq: GrabSequence) -> Result<Take> {
    let p = &seq.body.params;
    let get = |name: &str| p.get(name).cloned().unwrap_or_default();
    let parts = GRAB_POSE_PARTS.iter().map(|&n| get(n)).collect();
    let o = &seq.object;
    let orient = &o.params.get("global_orient").cloned().unwrap_or_default().data;
    let transl = &o.params.get("transl").cloned().unwrap_or_default().data;
    let expression = get("expression");
    let template = seq.body.vtemp_path.clone().map(|path| (path, seq.body.template.clone()));
    let object = ObjectTrack {
        name: seq.obj_name.clone(),
        mesh: TriMesh { positions: o.geometry.vertices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(), triangles: o.geometry.faces.clone() },
        rotations: grab::rigid_rotations(orient),
        translations: transl.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    };
    let take = Take {
        path: seq.path.clone(),
        format: TakeFormat::Grab,
        model: ModelRef::Gender(seq.gender.clone()),
        template,
        framerate: seq.framerate,
        num_frames: seq.n_frames,
        num_joints: 55,
        poses: get("fullpose").data,
        grab_pose: Some(GrabPose { n_comps: seq.n_comps, parts }),
        betas: vec![],
        expression: expression.data,
        expression_width: expression.width,
        trans: get("transl").data,
        object,
        up_axis: 2,
        object_heights: vec![],
        stored: Some(StoredContacts::from_grab(&seq.contact_body, &seq.contact_object)),
        warnings: vec![],
    };
    finish(take)
}

// ------------------------------------------------------------------------------ hoikit take

struct HoikitReader<'p> {
    ar: NpzValues,
    path: &'p Path,
}

impl HoikitReader<'_> {
    fn bad(&self, key: &str, msg: impl std::fmt::Display) -> ModelError {
        ModelError::invalid(self.path, format!("key '{key}' {msg}"))
    }

    fn string(&mut self, key: &str) -> Result<Option<String>> {
        let Some(v) = self.ar.get(key)? else { return Ok(None) };
        v.as_str().map(|s| Some(s.to_string())).ok_or_else(|| self.bad(key, format!("must be a string, got a {}", v.item().type_name())))
    }

    fn number(&mut self, key: &str) -> Result<f64> {
        let v = self.ar.require(key)?;
        v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| self.bad(key, "must be a finite number"))
    }

    /// A finite numeric array whose shape matches `want` (None = any extent there).
    fn array(&mut self, key: &str, want: &[Option<usize>]) -> Result<Option<(Vec<usize>, Vec<f32>)>> {
        let Some(v) = self.ar.get(key)? else { return Ok(None) };
        let Value::Array(a) = v.into_item() else { return Err(self.bad(key, "must be an array")) };
        let ok = a.shape.len() == want.len() && a.shape.iter().zip(want).all(|(s, w)| w.is_none_or(|w| w == *s));
        if !ok {
            let dims: Vec<String> = want.iter().map(|w| w.map_or("N".into(), |w| w.to_string())).collect();
            return Err(self.bad(key, format!("has shape {:?}, expected ({})", a.shape, dims.join(", "))));
        }
        let data = a.to_f32().ok_or_else(|| self.bad(key, "is not numeric"))?;
        if let Some(i) = data.iter().position(|x| !x.is_finite()) {
            return Err(self.bad(key, format!("has a non-finite value at flat index {i}")));
        }
        Ok(Some((a.shape.clone(), data)))
    }

    fn required(&mut self, key: &str, want: &[Option<usize>]) -> Result<(Vec<usize>, Vec<f32>)> {
        self.array(key, want)?.ok_or_else(|| ModelError::invalid(self.path, format!("missing key '{key}'")))
    }

    fn read(mut self) -> Result<Take> {
        let version = self.number("hoikit_take")?;
        if version.fract() != 0.0 || !(1.0..=TAKE_VERSION as f64).contains(&version) {
            return Err(self.bad("hoikit_take", format!("is version {version}; this hoikit reads versions 1..{TAKE_VERSION}")));
        }
        let framerate = self.number("framerate")?;
        if framerate <= 0.0 {
            return Err(self.bad("framerate", format!("must be positive, got {framerate}")));
        }
        let (shape, poses) = self.required("poses", &[None, None, Some(3)])?;
        let (f, j) = (shape[0], shape[1]);
        let trans = self.required("trans", &[Some(f), Some(3)])?.1;
        let betas = self.array("betas", &[None])?.map(|a| a.1).unwrap_or_default();
        let (expression_width, expression) = match self.array("expression", &[Some(f), None])? {
            Some((s, d)) => (s[1], d),
            None => (0, vec![]),
        };
        let model = self.model()?;
        let template = self.template()?;
        let up_axis = self.up_axis()?;
        let object = self.object(f)?;
        let take = Take {
            path: self.path.to_path_buf(),
            format: TakeFormat::Hoikit,
            model,
            template,
            framerate,
            num_frames: f,
            num_joints: j,
            poses,
            grab_pose: None,
            betas,
            expression,
            expression_width,
            trans,
            object,
            up_axis,
            object_heights: vec![],
            stored: None,
            warnings: vec![],
        };
        finish(take)
    }

    fn resolve(&self, rel: &str) -> PathBuf {
        let p = Path::new(rel);
        if p.is_absolute() { p.to_path_buf() } else { self.path.parent().unwrap_or(Path::new("")).join(p) }
    }

    fn model(&mut self) -> Result<ModelRef> {
        let s = self.string("model")?.ok_or_else(|| ModelError::invalid(self.path, "missing key 'model' (\"open\" or a model file)"))?;
        Ok(if s == "open" { ModelRef::Open } else { ModelRef::File(self.resolve(&s)) })
    }

    fn template(&mut self) -> Result<Option<(PathBuf, Vec<f32>)>> {
        let Some(rel) = self.string("model_template")? else { return Ok(None) };
        let p = self.resolve(&rel);
        let verts = ply::read_vertices(&p).map_err(|e| ModelError::invalid(self.path, format!("model_template: {e}")))?;
        Ok(Some((p, verts)))
    }

    fn up_axis(&mut self) -> Result<usize> {
        match self.string("up_axis")?.as_deref() {
            None | Some("y") | Some("Y") => Ok(1),
            Some("z") | Some("Z") => Ok(2),
            Some(other) => Err(self.bad("up_axis", format!("must be \"y\" or \"z\", got \"{other}\""))),
        }
    }

    fn object(&mut self, f: usize) -> Result<ObjectTrack> {
        let rotations = self.required("object_rotations", &[Some(f), Some(3), Some(3)])?.1;
        let translations = self.required("object_translations", &[Some(f), Some(3)])?.1;
        let name = self.string("object_name")?.unwrap_or_else(|| "object".into());
        Ok(ObjectTrack {
            name,
            mesh: self.object_mesh()?,
            rotations: rotations.chunks_exact(9).map(|c| c.try_into().unwrap_or_default()).collect(),
            translations: translations.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        })
    }

    /// Embedded `object_vertices`/`object_faces`, or the file named by `object_mesh`.
    fn object_mesh(&mut self) -> Result<TriMesh> {
        if let Some((_, v)) = self.array("object_vertices", &[None, Some(3)])? {
            let (_, f) = self.required("object_faces", &[None, Some(3)])?;
            let positions: Vec<[f32; 3]> = v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            let triangles: Vec<[u32; 3]> = f.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect();
            let bad_index = f.iter().any(|&x| x < 0.0 || x.fract() != 0.0 || x as usize >= positions.len());
            if bad_index {
                return Err(self.bad("object_faces", format!("holds an index that is not a vertex number 0..{}", positions.len())));
            }
            return Ok(TriMesh { positions, triangles });
        }
        let Some(rel) = self.string("object_mesh")? else {
            return Err(ModelError::invalid(self.path, "no object: needs 'object_vertices' + 'object_faces' or 'object_mesh'"));
        };
        let node = self.string("object_node")?;
        let p = self.resolve(&rel);
        let wrap = |e: ModelError| ModelError::invalid(self.path, format!("object_mesh: {e}"));
        if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("ply")) {
            let m = ply::read_mesh(&p).map_err(wrap)?;
            return Ok(TriMesh { positions: m.vertices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(), triangles: m.faces });
        }
        mesh::load(&p, node.as_deref()).map(|m| m.mesh).map_err(wrap)
    }
}

/// Checks every per-frame array against the frame count and the rotations for orthonormality,
/// and notes what the annotation will treat specially (an empty object).
fn finish(mut take: Take) -> Result<Take> {
    let f = take.num_frames;
    let counts = [
        ("poses", take.poses.len(), f * take.num_joints * 3),
        ("trans", take.trans.len(), f * 3),
        ("object rotations", take.object.rotations.len(), f),
        ("object translations", take.object.translations.len(), f),
    ];
    for (what, got, want) in counts {
        if got != want {
            return Err(take.bad(format!("{what}: {got} values, expected {want} for {f} frames")));
        }
    }
    if let Some(i) = take.object.rotations.iter().position(|r| !is_rotation(r)) {
        return Err(take.bad(format!("object rotation of frame {i} is not a rotation matrix (orthonormal, det +1)")));
    }
    if take.object_heights.is_empty() {
        let c = centroid(&take.object.mesh.positions);
        let up = take.up_axis;
        take.object_heights = take.object.rotations.iter().zip(&take.object.translations).map(|(r, t)| transform(r, t, c)[up]).collect();
    }
    if take.object.mesh.triangles.is_empty() {
        take.warnings.push(format!("{}: the object mesh has no triangles; there can be no contact", take.path.display()));
    }
    if f == 0 {
        take.warnings.push(format!("{}: the take has no frames", take.path.display()));
    }
    Ok(take)
}

/// Mean of the vertices (the origin for none).
pub fn centroid(positions: &[[f32; 3]]) -> [f32; 3] {
    let mut s = [0f64; 3];
    positions.iter().for_each(|p| (0..3).for_each(|k| s[k] += p[k] as f64));
    s.map(|x| (x / positions.len().max(1) as f64) as f32)
}

/// `r p + t` for a row-major rotation (column convention).
pub fn transform(r: &Mat3, t: &[f32; 3], p: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|i| r[3 * i] * p[0] + r[3 * i + 1] * p[1] + r[3 * i + 2] * p[2] + t[i])
}

/// `rᵀ (p − t)`: a world point in the object's own frame.
pub fn inverse_transform(r: &Mat3, t: &[f32; 3], p: [f32; 3]) -> [f32; 3] {
    let d = [p[0] - t[0], p[1] - t[1], p[2] - t[2]];
    std::array::from_fn(|i| r[i] * d[0] + r[3 + i] * d[1] + r[6 + i] * d[2])
}

pub fn is_rotation(r: &Mat3) -> bool {
    let m = r.map(f64::from);
    let mut err: f64 = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| m[3 * k + i] * m[3 * k + j]).sum();
            err = err.max((dot - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    let det = m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) + m[2] * (m[3] * m[7] - m[4] * m[6]);
    err <= ROTATION_TOLERANCE && (det - 1.0).abs() <= ROTATION_TOLERANCE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_check_rejects_scale_and_reflection() {
        assert!(is_rotation(&hoikit_core::rotation::aa_to_mat([0.3, -1.2, 0.5])));
        assert!(!is_rotation(&[2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]));
        assert!(!is_rotation(&[-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]));
        assert!(!is_rotation(&[f32::NAN, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]));
    }

    fn affine(r: Mat3, t: [f32; 3]) -> [f32; 16] {
        [r[0], r[1], r[2], t[0], r[3], r[4], r[5], t[1], r[6], r[7], r[8], t[2], 0.0, 0.0, 0.0, 1.0]
    }

    #[test]
    fn world_matrices_become_object_motion_in_model_coordinates() {
        let axes: Mat3 = [1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0]; // (x, y, z) -> (x, -z, y)
        let arm = hoikit_core::rotation::aa_to_mat([-std::f32::consts::FRAC_PI_2, 0.0, 0.0]);
        let obj = hoikit_core::rotation::aa_to_mat([0.2, 0.4, -0.1]);
        let scale = [2.0f32, 0.5, 1.5];
        let scaled: Mat3 = std::array::from_fn(|i| obj[i] * scale[i % 3]);
        let mesh = TriMesh { positions: vec![[0.1, 0.2, 0.3], [-0.2, 0.0, 0.1], [0.0, 0.3, -0.1]], triangles: vec![[0, 1, 2]] };
        let input = WorldInput {
            name: "scene".into(), model: ModelRef::Open, framerate: 24.0, poses: vec![0.0; 6], num_joints: 1, betas: vec![],
            trans: vec![0.0; 6], model_axes: axes, armature_world: vec![affine(arm, [1.0, 2.0, 3.0]); 2],
            object: mesh.clone(), object_name: "cup".into(), object_world: vec![affine(scaled, [0.5, -1.0, 0.25]); 2], up: [0.0, 0.0, 1.0],
        };
        let take = from_world(input).unwrap();
        let body_world = hoikit_core::rotation::mat_mul(&arm, &axes);
        for (p, local) in mesh.positions.iter().zip(&take.object.mesh.positions) {
            let world = transform(&scaled, &[0.5, -1.0, 0.25], *p);
            let in_model = inverse_transform(&body_world, &[1.0, 2.0, 3.0], world);
            let ours = transform(&take.object.rotations[1], &take.object.translations[1], *local);
            (0..3).for_each(|k| assert!((ours[k] - in_model[k]).abs() < 1e-5, "{ours:?} vs {in_model:?}"));
        }
        let c = transform(&scaled, &[0.5, -1.0, 0.25], centroid(&mesh.positions));
        assert!((take.object_heights[0] - c[2]).abs() < 1e-6);
    }
}
