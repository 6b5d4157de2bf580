//! glTF 2.0 (GLB) of a posed body and its objects, without Blender.
//!
//! The body is a skinned mesh: its shaped rest vertices (v_template + betas·shapedirs), one node
//! per joint named as the model names it, translated from its parent by the rest joint offset, and
//! inverse bind matrices that undo the rest joint (T(−Jⱼ)), so glTF's skinning
//! `Rgⱼ·(v − Jⱼ) + gⱼ` is the model's LBS. The root node's translation is J₀ + transl: SMPL-X turns
//! about the rest pelvis and adds transl after skinning. Weights keep each vertex's 8 largest
//! (JOINTS_0/1, WEIGHTS_0/1), renormalised. With correctives the pose correctives are morph
//! targets (one per pose feature) whose weights are animated. Each object is a node with its mesh,
//! animated in rotation and translation. glTF is Y up and in metres, as the model; times are k/fps.
use std::collections::BTreeMap;

use gltf::json::{self, validation::Checked::Valid, validation::USize64};

use crate::error::{ModelError, Result};
use crate::model::BodyModel;
use crate::rotation::{aa_to_mat, aa_to_quat};

const MAX_INFLUENCES: usize = 8;

pub struct ExportObject {
    pub name: String,
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// Per frame, row-major 3×3 (v' = R v + t), and t.
    pub rotations: Vec<[f32; 9]>,
    pub translations: Vec<[f32; 3]>,
}

pub struct ExportInput<'a> {
    pub model: &'a BodyModel,
    pub name: String,
    pub betas: Vec<f32>,
    /// F × J axis-angle, F translations.
    pub poses: &'a [[f32; 3]],
    pub trans: &'a [[f32; 3]],
    pub framerate: f64,
    pub objects: Vec<ExportObject>,
    pub correctives: bool,
}

/// The buffer the accessors point into, 4-byte aligned per view.
#[derive(Default)]
struct Bin {
    bytes: Vec<u8>,
}

impl Bin {
    fn view(&mut self, root: &mut json::Root, data: &[u8], target: Option<json::buffer::Target>) -> json::Index<json::buffer::View> {
        while !self.bytes.len().is_multiple_of(4) {
            self.bytes.push(0);
        }
        let offset = self.bytes.len();
        self.bytes.extend_from_slice(data);
        root.push(json::buffer::View {
            buffer: json::Index::new(0),
            byte_length: USize64::from(data.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            extensions: None,
            extras: Default::default(),
            name: None,
            target: target.map(Valid),
        })
    }
}

fn f32_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

#[allow(clippy::too_many_arguments)]
fn accessor(
    root: &mut json::Root,
    bin: &mut Bin,
    data: Vec<u8>,
    count: usize,
    component: json::accessor::ComponentType,
    type_: json::accessor::Type,
    bounds: Option<(Vec<f32>, Vec<f32>)>,
    target: Option<json::buffer::Target>,
) -> json::Index<json::Accessor> {
    let view = bin.view(root, &data, target);
    let (min, max) = match bounds {
        Some((lo, hi)) => (Some(json::Value::from(lo)), Some(json::Value::from(hi))),
        None => (None, None),
    };
    root.push(json::Accessor {
        buffer_view: Some(view),
        byte_offset: None,
        count: USize64::from(count),
        component_type: Valid(json::accessor::GenericComponentType(component)),
        extensions: None,
        extras: Default::default(),
        type_: Valid(type_),
        min,
        max,
        name: None,
        normalized: false,
        sparse: None,
    })
}

fn floats(root: &mut json::Root, bin: &mut Bin, values: &[f32], type_: json::accessor::Type, width: usize, bounds: bool,
          target: Option<json::buffer::Target>) -> json::Index<json::Accessor> {
    let bounds = bounds.then(|| {
        let mut lo = vec![f32::INFINITY; width];
        let mut hi = vec![f32::NEG_INFINITY; width];
        for row in values.chunks_exact(width) {
            for (k, &v) in row.iter().enumerate() {
                lo[k] = lo[k].min(v);
                hi[k] = hi[k].max(v);
            }
        }
        (lo, hi)
    });
    accessor(root, bin, f32_bytes(values), values.len() / width, json::accessor::ComponentType::F32, type_, bounds, target)
}

/// Each vertex's 8 largest weights (joint, weight), renormalised, as two JOINTS/WEIGHTS sets.
fn influences(model: &BodyModel) -> (Vec<u16>, Vec<f32>) {
    let nv = model.num_vertices();
    let (mut joints, mut weights) = (vec![0u16; nv * MAX_INFLUENCES], vec![0f32; nv * MAX_INFLUENCES]);
    for v in 0..nv {
        let mut w: Vec<(usize, f32)> = model.weights.of(v).filter(|(_, w)| *w > 0.0).collect();
        w.sort_by(|a, b| b.1.total_cmp(&a.1));
        w.truncate(MAX_INFLUENCES);
        let sum: f32 = w.iter().map(|x| x.1).sum();
        for (k, (j, x)) in w.into_iter().enumerate() {
            joints[v * MAX_INFLUENCES + k] = j as u16;
            weights[v * MAX_INFLUENCES + k] = if sum > 0.0 { x / sum } else { 0.0 };
        }
    }
    (joints, weights)
}

fn split_sets<T: Copy>(values: &[T], set: usize) -> Vec<T> {
    values.chunks_exact(MAX_INFLUENCES).flat_map(|c| c[set * 4..set * 4 + 4].iter().copied()).collect()
}

fn node(name: &str) -> json::Node {
    json::Node {
        camera: None,
        children: None,
        extensions: None,
        extras: Default::default(),
        matrix: None,
        mesh: None,
        name: Some(name.to_string()),
        rotation: None,
        scale: None,
        translation: None,
        skin: None,
        weights: None,
    }
}

fn primitive(attributes: BTreeMap<json::validation::Checked<json::mesh::Semantic>, json::Index<json::Accessor>>,
             indices: json::Index<json::Accessor>, targets: Option<Vec<json::mesh::MorphTarget>>) -> json::mesh::Primitive {
    json::mesh::Primitive {
        attributes,
        extensions: None,
        extras: Default::default(),
        indices: Some(indices),
        material: None,
        mode: Valid(json::mesh::Mode::Triangles),
        targets,
    }
}

fn mesh(root: &mut json::Root, name: &str, primitive: json::mesh::Primitive, weights: Option<Vec<f32>>) -> json::Index<json::Mesh> {
    root.push(json::Mesh { extensions: None, extras: Default::default(), name: Some(name.to_string()), primitives: vec![primitive], weights })
}

fn indices(root: &mut json::Root, bin: &mut Bin, triangles: &[[u32; 3]]) -> json::Index<json::Accessor> {
    let flat: Vec<u8> = triangles.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
    accessor(root, bin, flat, triangles.len() * 3, json::accessor::ComponentType::U32, json::accessor::Type::Scalar, None,
             Some(json::buffer::Target::ElementArrayBuffer))
}

struct Channels {
    samplers: Vec<json::animation::Sampler>,
    channels: Vec<json::animation::Channel>,
    times: json::Index<json::Accessor>,
}

impl Channels {
    #[allow(clippy::too_many_arguments)]
    fn add(&mut self, root: &mut json::Root, bin: &mut Bin, node: json::Index<json::Node>, path: json::animation::Property,
           values: &[f32], type_: json::accessor::Type, width: usize) {
        let output = floats(root, bin, values, type_, width, false, None);
        let sampler = json::Index::new(self.samplers.len() as u32);
        self.samplers.push(json::animation::Sampler {
            extensions: None,
            extras: Default::default(),
            input: self.times,
            interpolation: Valid(json::animation::Interpolation::Linear),
            output,
        });
        self.channels.push(json::animation::Channel {
            sampler,
            target: json::animation::Target { extensions: None, extras: Default::default(), node, path: Valid(path) },
            extensions: None,
            extras: Default::default(),
        });
    }
}

fn check(input: &ExportInput) -> Result<usize> {
    let (m, j) = (input.model, input.model.num_joints());
    let bad = |msg: String| Err(ModelError::invalid(&input.name, msg));
    if input.poses.is_empty() || !input.poses.len().is_multiple_of(j) {
        return bad(format!("{} joint rotations are not whole frames of {j} joints", input.poses.len()));
    }
    let f = input.poses.len() / j;
    if input.trans.len() != f {
        return bad(format!("{} translations for {f} frames", input.trans.len()));
    }
    if !(input.framerate.is_finite() && input.framerate > 0.0) {
        return bad(format!("frame rate {} is not a positive number", input.framerate));
    }
    if input.poses.iter().chain(input.trans).flatten().any(|x| !x.is_finite()) {
        return bad("the motion holds NaN or infinite values".into());
    }
    if j > u16::MAX as usize || m.faces.is_empty() {
        return bad("the model has no faces or too many joints for glTF".into());
    }
    for o in &input.objects {
        if o.rotations.len() != f || o.translations.len() != f {
            return bad(format!("object {}: {} rotations and {} translations for {f} frames", o.name, o.rotations.len(),
                               o.translations.len()));
        }
        if let Some(t) = o.triangles.iter().flatten().find(|&&i| i as usize >= o.positions.len()) {
            return bad(format!("object {}: triangle vertex {t} of {} vertices", o.name, o.positions.len()));
        }
    }
    Ok(f)
}

/// The joint nodes (rest offsets from the parent; the root's: J₀) and their skin. Returns the
/// first joint node's index, the skin and the root joints.
fn skeleton(root: &mut json::Root, bin: &mut Bin, model: &BodyModel, rest: &[f32], name: &str)
            -> (u32, json::Index<json::Skin>, Vec<json::Index<json::Node>>) {
    let nj = model.num_joints();
    let joint = |k: usize| [rest[3 * k], rest[3 * k + 1], rest[3 * k + 2]];
    let first = root.nodes.len() as u32;
    for (k, joint_name) in model.joint_names.iter().enumerate() {
        let mut n = node(joint_name);
        let p = model.parents[k];
        let (jk, jp) = (joint(k), if p < 0 { [0.0; 3] } else { joint(p as usize) });
        n.translation = Some([jk[0] - jp[0], jk[1] - jp[1], jk[2] - jp[2]]);
        let children: Vec<_> = (0..nj).filter(|&c| model.parents[c] == k as i32).map(|c| json::Index::new(first + c as u32)).collect();
        n.children = (!children.is_empty()).then_some(children);
        root.push(n);
    }
    let ibm: Vec<f32> = (0..nj).flat_map(|k| {
        let j = joint(k);
        [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -j[0], -j[1], -j[2], 1.0]
    }).collect();
    let ibm = floats(root, bin, &ibm, json::accessor::Type::Mat4, 16, false, None);
    let roots: Vec<_> = (0..nj).filter(|&k| model.parents[k] < 0).map(|k| json::Index::new(first + k as u32)).collect();
    let skin = root.push(json::Skin {
        extensions: None,
        extras: Default::default(),
        inverse_bind_matrices: Some(ibm),
        joints: (0..nj).map(|k| json::Index::new(first + k as u32)).collect(),
        name: Some(format!("{name} skeleton")),
        skeleton: roots.first().copied(),
    });
    (first, skin, roots)
}

/// The skinned body mesh (with `correctives` pose-corrective morph targets) on its node.
fn body_node(root: &mut json::Root, bin: &mut Bin, model: &BodyModel, shaped: &[f32], skin: json::Index<json::Skin>,
             name: &str, correctives: usize) -> json::Index<json::Node> {
    let array = Some(json::buffer::Target::ArrayBuffer);
    let positions = floats(root, bin, shaped, json::accessor::Type::Vec3, 3, true, array);
    let (joints, weights) = influences(model);
    let mut attributes = BTreeMap::new();
    attributes.insert(Valid(json::mesh::Semantic::Positions), positions);
    for set in 0..2 {
        let js: Vec<u8> = split_sets(&joints, set).iter().flat_map(|j| j.to_le_bytes()).collect();
        let js = accessor(root, bin, js, model.num_vertices(), json::accessor::ComponentType::U16, json::accessor::Type::Vec4,
                          None, array);
        let ws = floats(root, bin, &split_sets(&weights, set), json::accessor::Type::Vec4, 4, false, array);
        attributes.insert(Valid(json::mesh::Semantic::Joints(set as u32)), js);
        attributes.insert(Valid(json::mesh::Semantic::Weights(set as u32)), ws);
    }
    let v3 = model.v_template.len();
    let targets = (correctives > 0).then(|| {
        (0..correctives).map(|k| json::mesh::MorphTarget {
            positions: Some(floats(root, bin, &model.posedirs[k * v3..(k + 1) * v3], json::accessor::Type::Vec3, 3, true, array)),
            normals: None,
            tangents: None,
        }).collect()
    });
    let idx = indices(root, bin, &model.faces);
    let m = mesh(root, name, primitive(attributes, idx, targets), (correctives > 0).then(|| vec![0.0; correctives]));
    let mut body = node(name);
    body.mesh = Some(m);
    body.skin = Some(skin);
    root.push(body)
}

/// An object's mesh node, its rotation and translation keyed.
fn object_node(root: &mut json::Root, bin: &mut Bin, ch: &mut Channels, o: &ExportObject) -> json::Index<json::Node> {
    let flat: Vec<f32> = o.positions.iter().flatten().copied().collect();
    let pos = floats(root, bin, &flat, json::accessor::Type::Vec3, 3, true, Some(json::buffer::Target::ArrayBuffer));
    let idx = indices(root, bin, &o.triangles);
    let mut attributes = BTreeMap::new();
    attributes.insert(Valid(json::mesh::Semantic::Positions), pos);
    let m = mesh(root, &o.name, primitive(attributes, idx, None), None);
    let mut n = node(&o.name);
    n.mesh = Some(m);
    let n = root.push(n);
    let q: Vec<f32> = o.rotations.iter().flat_map(|r| {
        let [w, x, y, z] = crate::rotation::mat_to_quat(r);
        [x, y, z, w]
    }).collect();
    ch.add(root, bin, n, json::animation::Property::Rotation, &q, json::accessor::Type::Vec4, 4);
    let t: Vec<f32> = o.translations.iter().flatten().copied().collect();
    ch.add(root, bin, n, json::animation::Property::Translation, &t, json::accessor::Type::Vec3, 3);
    n
}

/// Every joint's rotation keys, the root's translation keys (J₀ + transl) and the correctives' weights.
#[allow(clippy::too_many_arguments)]
fn body_keys(root: &mut json::Root, bin: &mut Bin, ch: &mut Channels, input: &ExportInput, rest: &[f32], first: u32,
             body: json::Index<json::Node>, correctives: usize) {
    let (model, nj, frames) = (input.model, input.model.num_joints(), input.trans.len());
    for k in 0..nj {
        let q: Vec<f32> = (0..frames).flat_map(|f| {
            let [w, x, y, z] = aa_to_quat(input.poses[f * nj + k]);
            [x, y, z, w]
        }).collect();
        let joint = json::Index::new(first + k as u32);
        ch.add(root, bin, joint, json::animation::Property::Rotation, &q, json::accessor::Type::Vec4, 4);
        if model.parents[k] < 0 {
            let j = &rest[3 * k..3 * k + 3];
            let t: Vec<f32> = input.trans.iter().flat_map(|t| [j[0] + t[0], j[1] + t[1], j[2] + t[2]]).collect();
            ch.add(root, bin, joint, json::animation::Property::Translation, &t, json::accessor::Type::Vec3, 3);
        }
    }
    if correctives > 0 {
        let w: Vec<f32> = (0..frames).flat_map(|f| pose_features(&input.poses[f * nj..(f + 1) * nj])).collect();
        ch.add(root, bin, body, json::animation::Property::MorphTargetWeights, &w, json::accessor::Type::Scalar, 1);
    }
}

/// The scene as GLB bytes.
pub fn glb(input: &ExportInput) -> Result<Vec<u8>> {
    let frames = check(input)?;
    let model = input.model;
    let (mut root, mut bin) = (json::Root::default(), Bin::default());
    root.asset.generator = Some(format!("hoikit {}", env!("CARGO_PKG_VERSION")));
    let shaped = model.shaped_vertices(&input.betas, &[])?;
    let rest = model.joints_rest(&input.betas)?;
    let (first, skin, roots) = skeleton(&mut root, &mut bin, model, &rest, &input.name);
    let correctives = if input.correctives { model.num_pose_correctives() } else { 0 };
    let body = body_node(&mut root, &mut bin, model, &shaped, skin, &input.name, correctives);
    let times: Vec<f32> = (0..frames).map(|k| (k as f64 / input.framerate) as f32).collect();
    let times = floats(&mut root, &mut bin, &times, json::accessor::Type::Scalar, 1, true, None);
    let mut ch = Channels { samplers: Vec::new(), channels: Vec::new(), times };
    body_keys(&mut root, &mut bin, &mut ch, input, &rest, first, body, correctives);
    let mut scene_nodes = vec![body];
    scene_nodes.extend(roots);
    for o in &input.objects {
        scene_nodes.push(object_node(&mut root, &mut bin, &mut ch, o));
    }
    root.push(json::Animation {
        extensions: None,
        extras: Default::default(),
        channels: ch.channels,
        name: Some(input.name.clone()),
        samplers: ch.samplers,
    });
    let scene = root.push(json::Scene { extensions: None, extras: Default::default(), name: Some(input.name.clone()), nodes: scene_nodes });
    root.scene = Some(scene);
    finish(root, bin, &input.name)
}

fn finish(mut root: json::Root, mut bin: Bin, name: &str) -> Result<Vec<u8>> {
    while !bin.bytes.len().is_multiple_of(4) {
        bin.bytes.push(0);
    }
    root.push(json::Buffer { byte_length: USize64::from(bin.bytes.len()), extensions: None, extras: Default::default(), name: None, uri: None });
    let text = json::serialize::to_vec(&root).map_err(|e| ModelError::invalid(name, format!("glTF JSON: {e}")))?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header { magic: *b"glTF", version: 2, length: 0 },
        json: std::borrow::Cow::Owned(text),
        bin: Some(std::borrow::Cow::Owned(bin.bytes)),
    };
    glb.to_vec().map_err(|e| ModelError::invalid(name, format!("GLB: {e}")))
}

/// R − I of joints 1…, row-major: the morph target weights of the pose correctives.
fn pose_features(aa: &[[f32; 3]]) -> Vec<f32> {
    aa[1..].iter().flat_map(|a| {
        let m = aa_to_mat(*a);
        (0..9).map(move |i| m[i] - if i % 4 == 0 { 1.0 } else { 0.0 })
    }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lbs::tests::{run_joints, test_model};

    fn rotate(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
        // q = (x, y, z, w)
        let (u, w) = ([q[0], q[1], q[2]], q[3]);
        let cross = |a: [f32; 3], b: [f32; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
        let t = cross(u, v).map(|x| 2.0 * x);
        let c = cross(u, t);
        [v[0] + w * t[0] + c[0], v[1] + w * t[1] + c[1], v[2] + w * t[2] + c[2]]
    }

    fn mul(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
        let (ax, ay, az, aw) = (a[0], a[1], a[2], a[3]);
        let (bx, by, bz, bw) = (b[0], b[1], b[2], b[3]);
        [aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
         aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz]
    }

    #[test]
    fn glb_validates_and_its_joints_follow_the_lbs() {
        let mut model = test_model();
        let nv = model.num_vertices() as u32;
        model.faces = (0..nv - 2).map(|i| [i, i + 1, i + 2]).collect();
        let nj = model.num_joints();
        let frames = 4;
        let poses: Vec<[f32; 3]> = (0..frames * nj).map(|i| [0.1 * (i % 5) as f32, -0.2, 0.05 * i as f32]).collect();
        let trans: Vec<[f32; 3]> = (0..frames).map(|f| [0.1 * f as f32, 0.0, -0.05]).collect();
        let betas = vec![0.3, -0.2];
        let object = ExportObject {
            name: "box".into(),
            positions: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            triangles: vec![[0, 1, 2]],
            rotations: vec![crate::rotation::IDENTITY; frames],
            translations: vec![[0.0, 1.0, 0.0]; frames],
        };
        let input = ExportInput { model: &model, name: "body".into(), betas: betas.clone(), poses: &poses, trans: &trans,
                                  framerate: 30.0, objects: vec![object], correctives: true };
        let bytes = glb(&input).unwrap();
        let g = gltf::Gltf::from_slice(&bytes).expect("the GLB validates");
        let blob = g.blob.as_deref().unwrap();
        let nodes: Vec<_> = g.document.nodes().collect();
        let joint_nodes: Vec<usize> = g.document.skins().next().unwrap().joints().map(|n| n.index()).collect();
        assert_eq!(joint_nodes.len(), nj);
        // per node and frame: rotation and translation (animated, else the node's own)
        let mut rot = vec![vec![[0.0, 0.0, 0.0, 1.0f32]; frames]; nodes.len()];
        let mut tra: Vec<Vec<[f32; 3]>> = nodes.iter().map(|n| vec![n.transform().decomposed().0; frames]).collect();
        let anim = g.document.animations().next().unwrap();
        for c in anim.channels() {
            let r = c.reader(|_| Some(blob));
            let i = c.target().node().index();
            match r.read_outputs().unwrap() {
                gltf::animation::util::ReadOutputs::Rotations(q) => rot[i] = q.into_f32().collect(),
                gltf::animation::util::ReadOutputs::Translations(t) => tra[i] = t.collect(),
                _ => {}
            }
            let times: Vec<f32> = r.read_inputs().unwrap().collect();
            assert!((times[frames - 1] - (frames - 1) as f32 / 30.0).abs() < 1e-7);
        }
        let want = run_joints(&model, &poses, &betas, &trans);
        for f in 0..frames {
            let mut world: Vec<([f32; 4], [f32; 3])> = Vec::new();
            for (k, &n) in joint_nodes.iter().enumerate() {
                let p = model.parents[k];
                let (q, t) = (rot[n][f], tra[n][f]);
                let w = if p < 0 {
                    (q, t)
                } else {
                    let (pq, pt) = world[p as usize];
                    let r = rotate(pq, t);
                    (mul(pq, q), [pt[0] + r[0], pt[1] + r[1], pt[2] + r[2]])
                };
                world.push(w);
                for c in 0..3 {
                    assert!((w.1[c] - want[(f * nj + k) * 3 + c]).abs() < 1e-5, "frame {f} joint {k}");
                }
            }
        }
    }

    #[test]
    fn bad_motion_is_refused() {
        let mut model = test_model();
        model.faces = vec![[0, 1, 2]];
        let poses = vec![[f32::NAN, 0.0, 0.0]; model.num_joints()];
        let input = ExportInput { model: &model, name: "t".into(), betas: vec![], poses: &poses, trans: &[[0.0; 3]],
                                  framerate: 30.0, objects: vec![], correctives: false };
        assert!(glb(&input).unwrap_err().to_string().contains("NaN"));
    }
}
