//! Takes and GRAB contact annotation (`hoikit_contact::take`, `::annotate`): argument conversion
//! only. Long annotations run on a Rust thread (`NativeContactJob`) that a Blender modal operator
//! polls for progress and may cancel.
use super::{array, model_err, slice, value_err, NativeModelError, PyModel};
use hoikit_contact::annotate::{self, BodyTopology, ObjectGeometry, Options, Progress, TakeContacts};
use hoikit_contact::take::{self, ModelRef, Take, TakeFormat, WorldInput};
use hoikit_core::mesh::TriMesh;
use hoikit_core::model::BodyModel;
use numpy::{Element, PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

fn vec_array<'py, T: Element>(py: Python<'py>, data: Vec<T>, shape: Vec<usize>) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    PyArray1::from_vec(py, data).reshape(shape)
}

fn rows<const N: usize>(a: &PyReadonlyArrayDyn<'_, f32>, tail: &[usize], what: &str) -> PyResult<Vec<[f32; N]>> {
    let sh = a.shape();
    if sh.len() != 1 + tail.len() || sh[1..] != *tail {
        return Err(value_err(format!("{what} must have shape (N, {}), got {sh:?}", tail.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", "))));
    }
    Ok(slice(a, what)?.chunks_exact(N).map(|c| std::array::from_fn(|k| c[k])).collect())
}

fn triangles(a: &PyReadonlyArrayDyn<'_, u32>, what: &str) -> PyResult<Vec<[u32; 3]>> {
    let s = a.as_slice().map_err(|_| value_err(format!("{what} must be a C-contiguous uint32 array")))?;
    if a.shape().len() != 2 || a.shape()[1] != 3 {
        return Err(value_err(format!("{what} must have shape (F, 3), got {:?}", a.shape())));
    }
    Ok(s.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// Runs `f`, turning a panic into an error that names `what` (a bug must not take Blender down).
fn no_panic<T>(what: &str, f: impl FnOnce() -> hoikit_core::Result<T> + std::panic::UnwindSafe) -> PyResult<T> {
    match std::panic::catch_unwind(f) {
        Ok(r) => r.map_err(model_err),
        Err(_) => Err(NativeModelError::new_err(format!("{what}: internal error during contact annotation"))),
    }
}

#[pyclass(frozen, name = "NativeTake", module = "hoikit._native")]
struct PyTake {
    inner: Arc<Take>,
}

#[pymethods]
impl PyTake {
    #[staticmethod]
    fn read(py: Python<'_>, path: &str) -> PyResult<Self> {
        let p = path.to_string();
        let t = py.detach(|| no_panic(path, move || take::read(Path::new(&p))))?;
        Ok(PyTake { inner: Arc::new(t) })
    }

    /// From per-frame world matrices (F,4,4) of the armature and the object; see `take::from_world`.
    #[staticmethod]
    #[pyo3(signature = (name, model, framerate, poses, betas, trans, model_axes, armature_world, object_vertices, object_faces, object_name, object_world, up))]
    #[allow(clippy::too_many_arguments)]
    fn from_world(
        py: Python<'_>,
        name: String,
        model: String,
        framerate: f64,
        poses: PyReadonlyArrayDyn<'_, f32>,
        betas: PyReadonlyArrayDyn<'_, f32>,
        trans: PyReadonlyArrayDyn<'_, f32>,
        model_axes: PyReadonlyArrayDyn<'_, f32>,
        armature_world: PyReadonlyArrayDyn<'_, f32>,
        object_vertices: PyReadonlyArrayDyn<'_, f32>,
        object_faces: PyReadonlyArrayDyn<'_, u32>,
        object_name: String,
        object_world: PyReadonlyArrayDyn<'_, f32>,
        up: [f32; 3],
    ) -> PyResult<Self> {
        let sh = poses.shape().to_vec();
        if sh.len() != 3 || sh[2] != 3 {
            return Err(value_err(format!("poses must have shape (F, J, 3), got {sh:?}")));
        }
        let axes: [f32; 9] = slice(&model_axes, "model_axes")?.try_into().map_err(|_| value_err("model_axes must be 3×3"))?;
        let input = WorldInput {
            name: name.clone(),
            model: if model == "open" { ModelRef::Open } else { ModelRef::File(model.into()) },
            framerate,
            poses: slice(&poses, "poses")?.to_vec(),
            num_joints: sh[1],
            betas: slice(&betas, "betas")?.to_vec(),
            trans: slice(&trans, "trans")?.to_vec(),
            model_axes: axes,
            armature_world: rows::<16>(&armature_world, &[4, 4], "armature_world")?,
            object: TriMesh { positions: rows::<3>(&object_vertices, &[3], "object_vertices")?, triangles: triangles(&object_faces, "object_faces")? },
            object_name,
            object_world: rows::<16>(&object_world, &[4, 4], "object_world")?,
            up,
        };
        let t = py.detach(|| no_panic(&name, move || take::from_world(input)))?;
        Ok(PyTake { inner: Arc::new(t) })
    }

    #[getter]
    fn path(&self) -> String {
        self.inner.path.display().to_string()
    }
    #[getter]
    fn format(&self) -> &'static str {
        match self.inner.format {
            TakeFormat::Hoikit => "hoikit",
            TakeFormat::Grab => "grab",
        }
    }
    /// ("open", None), ("file", path) or ("gender", gender).
    #[getter]
    fn model(&self) -> (&'static str, Option<String>) {
        match &self.inner.model {
            ModelRef::Open => ("open", None),
            ModelRef::File(p) => ("file", Some(p.display().to_string())),
            ModelRef::Gender(g) => ("gender", Some(g.clone())),
        }
    }
    #[getter]
    fn template_path(&self) -> Option<String> {
        self.inner.template.as_ref().map(|(p, _)| p.display().to_string())
    }
    #[getter]
    fn framerate(&self) -> f64 {
        self.inner.framerate
    }
    #[getter]
    fn num_frames(&self) -> usize {
        self.inner.num_frames
    }
    #[getter]
    fn num_joints(&self) -> usize {
        self.inner.num_joints
    }
    #[getter]
    fn up_axis(&self) -> usize {
        self.inner.up_axis
    }
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.inner.warnings.clone()
    }
    #[getter]
    fn object_name(&self) -> String {
        self.inner.object.name.clone()
    }
    #[getter]
    fn poses<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let t = &self.inner;
        array(py, t.poses.clone(), vec![t.num_frames, t.num_joints, 3])
    }
    #[getter]
    fn trans<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        array(py, self.inner.trans.clone(), vec![self.inner.num_frames, 3])
    }
    #[getter]
    fn betas<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        array(py, self.inner.betas.clone(), vec![self.inner.betas.len()])
    }
    #[getter]
    fn expression<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        array(py, self.inner.expression.clone(), vec![self.inner.num_frames, self.inner.expression_width])
    }
    #[getter]
    fn object_vertices<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let p = &self.inner.object.mesh.positions;
        array(py, p.iter().flatten().copied().collect(), vec![p.len(), 3])
    }
    #[getter]
    fn object_faces<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<u32>>> {
        let t = &self.inner.object.mesh.triangles;
        vec_array(py, t.iter().flatten().copied().collect(), vec![t.len(), 3])
    }
    #[getter]
    fn object_rotations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let r = &self.inner.object.rotations;
        array(py, r.iter().flatten().copied().collect(), vec![r.len(), 3, 3])
    }
    #[getter]
    fn object_translations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let t = &self.inner.object.translations;
        array(py, t.iter().flatten().copied().collect(), vec![t.len(), 3])
    }
    #[getter]
    fn object_heights<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        array(py, self.inner.object_heights.clone(), vec![self.inner.object_heights.len()])
    }
}

#[allow(clippy::too_many_arguments)]
fn options(epsilon: f32, lift_distance: f32, min_contact_vertices: usize, chunk_frames: usize, correctives: bool, voxel: f32, foot_sliding: f32) -> PyResult<Options> {
    let ok = |x: f32| x >= 0.0 && x.is_finite();
    if !(ok(epsilon) && ok(lift_distance) && ok(foot_sliding) && voxel > 0.0 && voxel.is_finite()) {
        return Err(value_err("epsilon, lift_distance and foot_sliding must be finite and not negative, voxel positive"));
    }
    Ok(Options { epsilon, lift_distance, min_contact_vertices, chunk_frames: chunk_frames.max(1), correctives, voxel, foot_sliding })
}

fn comparison_dict<'py>(py: Python<'py>, c: &annotate::Comparison) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("contact_ratio", c.contact_ratio)?;
    d.set_item("contact_consistency_m", c.consistency.cc)?;
    d.set_item("grasp_frames", c.consistency.grasp_frames)?;
    d.set_item("grasp_frames_without_contact", c.consistency.frames_without_contact)?;
    Ok(d)
}

/// A take's annotation (`TakeContacts`); `arrays()` hands every field to Python at once.
#[pyclass(frozen, name = "NativeContacts", module = "hoikit._native")]
struct PyContacts {
    inner: Arc<TakeContacts>,
}

#[pymethods]
impl PyContacts {
    fn arrays<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = &*self.inner;
        let d = PyDict::new(py);
        let f = c.num_frames;
        let n = |v: usize| vec![v];
        d.set_item("num_frames", f)?;
        d.set_item("body_vertices", c.body_vertices)?;
        d.set_item("object_vertices", c.object_vertices)?;
        d.set_item("body_offsets", vec_array(py, c.body_offsets.clone(), n(f + 1))?)?;
        d.set_item("body_indices", vec_array(py, c.body_indices.clone(), n(c.body_indices.len()))?)?;
        d.set_item("object_offsets", vec_array(py, c.object_offsets.clone(), n(f + 1))?)?;
        d.set_item("object_indices", vec_array(py, c.object_indices.clone(), n(c.object_indices.len()))?)?;
        d.set_item("object_labels", vec_array(py, c.object_labels.clone(), n(c.object_labels.len()))?)?;
        d.set_item("body_heatmap", vec_array(py, c.body_heatmap.clone(), n(c.body_heatmap.len()))?)?;
        d.set_item("object_heatmap", vec_array(py, c.object_heatmap.clone(), n(c.object_heatmap.len()))?)?;
        d.set_item("rings_found", vec_array(py, c.rings_found.clone(), n(f))?)?;
        d.set_item("rings_kept", vec_array(py, c.rings_kept.clone(), n(f))?)?;
        d.set_item("lift", vec_array(py, c.lift.clone(), n(f))?)?;
        d.set_item("lifted", vec_array(py, c.lifted.clone(), n(f))?)?;
        d.set_item("contact_frames", vec_array(py, c.contact_frames.clone(), n(f))?)?;
        d.set_item("grasps", c.grasps.clone())?;
        let pen = &c.penetration;
        d.set_item("penetration_vertices", vec_array(py, pen.iter().map(|p| p.vertices as u32).collect(), n(pen.len()))?)?;
        d.set_item("penetration_max", vec_array(py, pen.iter().map(|p| p.max).collect(), n(pen.len()))?)?;
        d.set_item("penetration_mean", vec_array(py, pen.iter().map(|p| p.mean).collect(), n(pen.len()))?)?;
        d.set_item("penetration_median", vec_array(py, pen.iter().map(|p| p.median).collect(), n(pen.len()))?)?;
        d.set_item("penetration_volume", vec_array(py, c.penetration_volume.clone(), n(c.penetration_volume.len()))?)?;
        d.set_item("foot_sliding", c.foot_sliding)?;
        d.set_item("reference", c.reference.as_ref().map(|r| comparison_dict(py, r)).transpose()?)?;
        d.set_item("warnings", c.warnings.clone())?;
        Ok(d)
    }

    /// Contact ratio and consistency of this annotation against `reference` (same take length
    /// and object), the object's vertices in its own frame.
    fn compare<'py>(&self, py: Python<'py>, reference: &PyContacts, object_vertices: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyDict>> {
        let pts = rows::<3>(&object_vertices, &[3], "object_vertices")?;
        let c = annotate::compare(&reference.inner, &self.inner, &pts).map_err(value_err)?;
        comparison_dict(py, &c)
    }
}

fn wrap(c: TakeContacts) -> PyContacts {
    PyContacts { inner: Arc::new(c) }
}

/// Blocking annotation of a whole take; returns the dict of `TakeContacts` fields.
#[pyfunction]
#[pyo3(signature = (take, model, epsilon = annotate::CONTACT_DISTANCE, lift_distance = annotate::LIFT_DISTANCE,
    min_contact_vertices = annotate::MIN_CONTACT_VERTICES, chunk_frames = 256, correctives = true,
    voxel = annotate::VOLUME_VOXEL, foot_sliding = annotate::FOOT_SLIDING))]
#[allow(clippy::too_many_arguments)]
fn contact_annotate_take(
    py: Python<'_>,
    take: &PyTake,
    model: &PyModel,
    epsilon: f32,
    lift_distance: f32,
    min_contact_vertices: usize,
    chunk_frames: usize,
    correctives: bool,
    voxel: f32,
    foot_sliding: f32,
) -> PyResult<PyContacts> {
    let opts = options(epsilon, lift_distance, min_contact_vertices, chunk_frames, correctives, voxel, foot_sliding)?;
    let (t, m) = (take.inner.clone(), model.inner.clone());
    let name = t.path.display().to_string();
    let out = py.detach(|| no_panic(&name, move || annotate::annotate_take(&m, &t, &opts, &Progress::default())))?;
    out.map(wrap).ok_or_else(|| value_err("cancelled"))
}

type JobOutput = PyResult<Option<TakeContacts>>;

/// An annotation on its own thread: poll `progress()`, `cancel()` it, take its `result()`.
#[pyclass(frozen, name = "NativeContactJob", module = "hoikit._native")]
struct PyContactJob {
    progress: Arc<Progress>,
    handle: Mutex<Option<JoinHandle<JobOutput>>>,
}

#[pymethods]
impl PyContactJob {
    #[new]
    #[pyo3(signature = (take, model, epsilon = annotate::CONTACT_DISTANCE, lift_distance = annotate::LIFT_DISTANCE,
        min_contact_vertices = annotate::MIN_CONTACT_VERTICES, chunk_frames = 32, correctives = true,
        voxel = annotate::VOLUME_VOXEL, foot_sliding = annotate::FOOT_SLIDING))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        take: &PyTake,
        model: &PyModel,
        epsilon: f32,
        lift_distance: f32,
        min_contact_vertices: usize,
        chunk_frames: usize,
        correctives: bool,
        voxel: f32,
        foot_sliding: f32,
    ) -> PyResult<Self> {
        let opts = options(epsilon, lift_distance, min_contact_vertices, chunk_frames, correctives, voxel, foot_sliding)?;
        let (t, m): (Arc<Take>, Arc<BodyModel>) = (take.inner.clone(), model.inner.clone());
        let progress = Arc::new(Progress::default());
        progress.total.store(t.num_frames, Ordering::Relaxed);
        let p = progress.clone();
        let name = t.path.display().to_string();
        let handle = std::thread::spawn(move || no_panic(&name, move || annotate::annotate_take(&m, &t, &opts, &p)));
        Ok(PyContactJob { progress, handle: Mutex::new(Some(handle)) })
    }

    /// (frames done, frames in all).
    fn progress(&self) -> (usize, usize) {
        (self.progress.done.load(Ordering::Relaxed), self.progress.total.load(Ordering::Relaxed))
    }

    fn cancel(&self) {
        self.progress.cancel.store(true, Ordering::Relaxed);
    }

    fn finished(&self) -> bool {
        self.handle.lock().map(|h| h.as_ref().is_none_or(|h| h.is_finished())).unwrap_or(true)
    }

    /// Waits for the thread; the annotation, or `None` when cancelled. A second call is an error.
    fn result(&self, py: Python<'_>) -> PyResult<Option<PyContacts>> {
        let handle = self.handle.lock().map_err(|_| value_err("job state poisoned"))?.take();
        let handle = handle.ok_or_else(|| value_err("the result was already taken"))?;
        let out = py.detach(|| handle.join()).map_err(|_| value_err("the annotation thread failed"))??;
        Ok(out.map(wrap))
    }
}

/// One frame: body and object meshes in one frame of reference. Returns body / object contact
/// vertex numbers, object labels (joint + 1) and the ring counts.
#[pyfunction]
#[pyo3(signature = (body_vertices, body_faces, body_parts, object_vertices, object_faces, epsilon = annotate::CONTACT_DISTANCE))]
fn contact_annotate_frame<'py>(
    py: Python<'py>,
    body_vertices: PyReadonlyArrayDyn<'py, f32>,
    body_faces: PyReadonlyArrayDyn<'py, u32>,
    body_parts: PyReadonlyArrayDyn<'py, u8>,
    object_vertices: PyReadonlyArrayDyn<'py, f32>,
    object_faces: PyReadonlyArrayDyn<'py, u32>,
    epsilon: f32,
) -> PyResult<Bound<'py, PyDict>> {
    let verts = rows::<3>(&body_vertices, &[3], "body_vertices")?;
    let faces = triangles(&body_faces, "body_faces")?;
    let parts = body_parts.as_slice().map_err(|_| value_err("body_parts must be a C-contiguous uint8 array"))?.to_vec();
    if parts.len() != verts.len() {
        return Err(value_err(format!("body_parts has {} entries for {} vertices", parts.len(), verts.len())));
    }
    let object = TriMesh { positions: rows::<3>(&object_vertices, &[3], "object_vertices")?, triangles: triangles(&object_faces, "object_faces")? };
    if !(epsilon >= 0.0 && epsilon.is_finite()) {
        return Err(value_err("epsilon must be finite and not negative"));
    }
    let (c, warnings) = py.detach(|| {
        no_panic("frame", move || {
            let body = BodyTopology::new(verts.len(), faces, parts);
            let object = ObjectGeometry::new(object);
            let warnings = annotate::object_warnings(&object, "object");
            Ok((annotate::annotate_frame(&body, &verts, &object, epsilon), warnings))
        })
    })?;
    let d = PyDict::new(py);
    let (nb, no) = (c.body.len(), c.object.len());
    d.set_item("body", vec_array(py, c.body, vec![nb])?)?;
    d.set_item("object", vec_array(py, c.object, vec![no])?)?;
    d.set_item("object_labels", vec_array(py, c.object_labels, vec![no])?)?;
    d.set_item("rings_found", c.rings_found)?;
    d.set_item("rings_kept", c.rings_kept)?;
    d.set_item("warnings", warnings)?;
    Ok(d)
}

/// The joint of largest skinning weight per vertex (uint8), the body part of GRAB's labels.
#[pyfunction]
fn contact_vertex_parts<'py>(py: Python<'py>, model: &PyModel) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
    let parts = annotate::vertex_parts(&model.inner);
    let n = parts.len();
    vec_array(py, parts, vec![n])
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTake>()?;
    m.add_class::<PyContactJob>()?;
    m.add_class::<PyContacts>()?;
    m.add("VOLUME_VOXEL", annotate::VOLUME_VOXEL)?;
    m.add("FOOT_SLIDING", annotate::FOOT_SLIDING)?;
    m.add("CONTACT_DISTANCE", annotate::CONTACT_DISTANCE)?;
    m.add("LIFT_DISTANCE", annotate::LIFT_DISTANCE)?;
    m.add("MIN_CONTACT_VERTICES", annotate::MIN_CONTACT_VERTICES)?;
    for f in [wrap_pyfunction!(contact_annotate_take, m)?, wrap_pyfunction!(contact_annotate_frame, m)?, wrap_pyfunction!(contact_vertex_parts, m)?] {
        m.add_function(f)?;
    }
    Ok(())
}
