//! The thesis' networks (`hoikit_nets`): loading and one forward pass, argument conversion only.
use super::array;
use hoikit_nets::features::{anet_apply, anet_inputs, bps_distances, PointIndex, cnet_inputs, rnet_inputs, AnetSequence, CnetSequence, ANET_WIDTH, CNET_WIDTH, RNET_WIDTH};
use hoikit_nets::net::{Kind, Net};
use hoikit_nets::bps;
use hoikit_nets::Checkpoint;
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

pyo3::create_exception!(_native, CheckpointError, PyValueError, "A checkpoint is missing, malformed, or not the network's.");

#[pyclass(name = "Net", module = "hoikit._native", frozen)]
pub struct PyNet {
    inner: Net,
}

#[pymethods]
impl PyNet {
    #[getter]
    fn kind(&self) -> &'static str {
        self.inner.kind.name()
    }
    #[getter]
    fn input_size(&self) -> usize {
        self.inner.kind.input_size()
    }
    /// The network's method (`forward`, `decode` or `refine_step`) on its inputs, each
    /// (B, width) float32 C-contiguous (shapes checked by hoikit.nets) → {name: (rows, width)},
    /// only the `outputs` named (all when None).
    #[pyo3(signature = (inputs, outputs = None))]
    fn call<'py>(&self, py: Python<'py>, inputs: Vec<PyReadonlyArrayDyn<'py, f32>>, outputs: Option<Vec<String>>) -> PyResult<Bound<'py, PyDict>> {
        let kind = self.inner.kind;
        let widths = kind.method().1;
        if inputs.len() != widths.len() {
            return Err(PyValueError::new_err(format!("{}: {} inputs, expected {}", kind.title(), inputs.len(), widths.len())));
        }
        let rows = inputs[0].shape().first().copied().unwrap_or(0);
        let mut x = Vec::with_capacity(inputs.len());
        for (a, &w) in inputs.iter().zip(widths) {
            let sh = a.shape();
            if sh.len() != 2 || sh[1] != w || sh[0] != rows {
                return Err(PyValueError::new_err(format!("{}: an input must have shape ({rows}, {w}), got {sh:?}", kind.title())));
            }
            x.push(a.as_slice().map_err(|_| PyValueError::new_err("inputs must be C-contiguous"))?.to_vec());
        }
        if let Some(o) = outputs.as_ref().and_then(|o| o.iter().find(|n| !self.inner.outputs().contains(&n.as_str()))) {
            return Err(PyValueError::new_err(format!("{} has no output '{o}' ({})", kind.title(), self.inner.outputs().join(", "))));
        }
        let slices: Vec<&[f32]> = x.iter().map(Vec::as_slice).collect();
        let out = py.detach(|| self.inner.call(&slices, outputs.as_deref())).map_err(|e| PyValueError::new_err(format!("{}: {e}", kind.title())))?;
        let d = PyDict::new(py);
        for (name, shape, values) in out {
            d.set_item(name, array(py, values, shape)?)?;
        }
        Ok(d)
    }
}

/// Loads `kind` (`hoikit_nets::net::KINDS`' names) from a checkpoint (.pt or .safetensors).
#[pyfunction]
fn nets_load(py: Python<'_>, kind: &str, path: PathBuf) -> PyResult<PyNet> {
    let names: Vec<&str> = hoikit_nets::net::KINDS.iter().map(|k| k.name()).collect();
    let k = Kind::parse(kind).ok_or_else(|| PyValueError::new_err(format!("unknown network '{kind}' ({})", names.join(", "))))?;
    let net = py
        .detach(|| Checkpoint::open(&path).and_then(|ck| Net::load(k, &ck, &candle_core_device())))
        .map_err(|e| CheckpointError::new_err(e.to_string()))?;
    Ok(PyNet { inner: net })
}

/// The first CUDA GPU when the module was built with the `cuda` feature and one is there, else the CPU.
fn candle_core_device() -> hoikit_nets::Device {
    hoikit_nets::Device::cuda_if_available(0).unwrap_or(hoikit_nets::Device::Cpu)
}

fn points<'py>(py: Python<'py>, p: Vec<[f32; 3]>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let n = p.len();
    array(py, p.into_iter().flatten().collect(), vec![n, 3])
}

/// `n` points uniform in a ball (NumPy's legacy RNG, official-models.md §5.2).
#[pyfunction]
fn bps_sphere<'py>(py: Python<'py>, n: usize, radius: f64, seed: u32) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    points(py, bps::sphere(n, radius, seed))
}

/// `n` points of a half ball along `axis` (0–2), the negative half when `negative`.
#[pyfunction]
fn bps_hemisphere<'py>(py: Python<'py>, n: usize, radius: f64, axis: usize, negative: bool, seed: u32) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    if axis > 2 {
        return Err(PyValueError::new_err(format!("axis {axis} (0, 1 or 2)")));
    }
    points(py, bps::hemisphere(n, radius, axis, negative, seed))
}

/// `RandomState(seed).choice(n, k, replace=False)`.
#[pyfunction]
fn sample_ids<'py>(py: Python<'py>, n: usize, k: usize, seed: u32) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let ids = bps::sample_ids(n, k, seed).ok_or_else(|| PyValueError::new_err(format!("cannot sample {k} of {n} without replacement")))?;
    Ok(PyArray1::from_vec(py, ids.into_iter().map(|i| i as i64).collect()))
}

/// `n` area-weighted points on a mesh as NumPy's `RandomState(seed)` draws them (hoikit-nets `bps`).
#[pyfunction]
fn surface_samples<'py>(py: Python<'py>, vertices: PyReadonlyArrayDyn<'py, f64>, faces: PyReadonlyArrayDyn<'py, u32>,
                        n: usize, seed: u32) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let v: Vec<[f64; 3]> = vertices.as_slice().map_err(|_| PyValueError::new_err("vertices must be C-contiguous"))?
        .chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let faces: Vec<[u32; 3]> = faces.as_slice().map_err(|_| PyValueError::new_err("faces must be C-contiguous"))?
        .chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let points = py.detach(|| bps::surface_samples(&v, &faces, n, seed))
        .ok_or_else(|| PyValueError::new_err("the mesh has no triangle with an area (or a face names a missing vertex)"))?;
    PyArray1::from_vec(py, points.into_iter().flatten().collect()).reshape(vec![n, 3])
}

fn slice<'a>(a: &'a PyReadonlyArrayDyn<'_, f32>, name: &str) -> PyResult<&'a [f32]> {
    a.as_slice().map_err(|_| PyValueError::new_err(format!("{name} must be C-contiguous")))
}

/// CNet's inputs for every frame of a sequence (shapes checked by hoikit.nets).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn grip_cnet_inputs<'py>(
    py: Python<'py>,
    local_rotmats: PyReadonlyArrayDyn<'py, f32>,
    betas: PyReadonlyArrayDyn<'py, f32>,
    rh_verts: PyReadonlyArrayDyn<'py, f32>,
    lh_verts: PyReadonlyArrayDyn<'py, f32>,
    obj_points: PyReadonlyArrayDyn<'py, f32>,
    rh_wrist_rot: PyReadonlyArrayDyn<'py, f32>,
    lh_wrist_rot: PyReadonlyArrayDyn<'py, f32>,
    rh_middle1: PyReadonlyArrayDyn<'py, f32>,
    lh_middle1: PyReadonlyArrayDyn<'py, f32>,
    basis_rh: PyReadonlyArrayDyn<'py, f32>,
    basis_lh: PyReadonlyArrayDyn<'py, f32>,
    fps: f32,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let frames = local_rotmats.shape()[0];
    let s = CnetSequence {
        frames,
        local_rotmats: slice(&local_rotmats, "local_rotmats")?,
        betas: slice(&betas, "betas")?,
        rh_verts: slice(&rh_verts, "rh_verts")?,
        lh_verts: slice(&lh_verts, "lh_verts")?,
        obj_points: slice(&obj_points, "obj_points")?,
        rh_wrist_rot: slice(&rh_wrist_rot, "rh_wrist_rot")?,
        lh_wrist_rot: slice(&lh_wrist_rot, "lh_wrist_rot")?,
        rh_middle1: slice(&rh_middle1, "rh_middle1")?,
        lh_middle1: slice(&lh_middle1, "lh_middle1")?,
        basis_rh: slice(&basis_rh, "basis_rh")?,
        basis_lh: slice(&basis_lh, "basis_lh")?,
        fps,
    };
    let out = py.detach(|| cnet_inputs(&s));
    array(py, out, vec![frames, CNET_WIDTH])
}

/// RNet's inputs, one row per frame (shapes checked by hoikit.nets).
#[pyfunction]
fn grip_rnet_inputs<'py>(
    py: Python<'py>,
    fullpose_rotmats: PyReadonlyArrayDyn<'py, f32>,
    betas: PyReadonlyArrayDyn<'py, f32>,
    rh_verts: PyReadonlyArrayDyn<'py, f32>,
    lh_verts: PyReadonlyArrayDyn<'py, f32>,
    obj_points: PyReadonlyArrayDyn<'py, f32>,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let rows = fullpose_rotmats.shape()[0];
    let (r, b, rh, lh, o) = (slice(&fullpose_rotmats, "fullpose_rotmats")?, slice(&betas, "betas")?, slice(&rh_verts, "rh_verts")?, slice(&lh_verts, "lh_verts")?, slice(&obj_points, "obj_points")?);
    let out = py.detach(|| rnet_inputs(rows, r, b, rh, lh, o));
    array(py, out, vec![rows, RNET_WIDTH])
}

/// ANet's inputs for every frame of a sequence (shapes checked by hoikit.nets).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn grip_anet_inputs<'py>(
    py: Python<'py>,
    current_rotmats: PyReadonlyArrayDyn<'py, f32>,
    noisy_rotmats: PyReadonlyArrayDyn<'py, f32>,
    betas: PyReadonlyArrayDyn<'py, f32>,
    rh_h: PyReadonlyArrayDyn<'py, f32>,
    lh_h: PyReadonlyArrayDyn<'py, f32>,
    rh_p: PyReadonlyArrayDyn<'py, f32>,
    lh_p: PyReadonlyArrayDyn<'py, f32>,
    obj_points: PyReadonlyArrayDyn<'py, f32>,
    obj_transl: PyReadonlyArrayDyn<'py, f32>,
    fps: f32,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let frames = current_rotmats.shape()[0];
    let s = AnetSequence {
        frames,
        current_rotmats: slice(&current_rotmats, "current_rotmats")?,
        noisy_rotmats: slice(&noisy_rotmats, "noisy_rotmats")?,
        betas: slice(&betas, "betas")?,
        rh_h: slice(&rh_h, "rh_h")?,
        lh_h: slice(&lh_h, "lh_h")?,
        rh_p: slice(&rh_p, "rh_p")?,
        lh_p: slice(&lh_p, "lh_p")?,
        obj_points: slice(&obj_points, "obj_points")?,
        obj_transl: slice(&obj_transl, "obj_transl")?,
        fps,
    };
    let out = py.detach(|| anet_inputs(&s));
    array(py, out, vec![frames, ANET_WIDTH])
}

/// (T, 4, 3, 3): each frame's arms corrected by its window's first ANet output frame.
#[pyfunction]
fn grip_anet_apply<'py>(py: Python<'py>, current_rotmats: PyReadonlyArrayDyn<'py, f32>, pose_rows: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let frames = current_rotmats.shape()[0];
    let out = anet_apply(frames, slice(&current_rotmats, "current_rotmats")?, slice(&pose_rows, "pose_rows")?);
    array(py, out, vec![frames, 4, 3, 3])
}

/// (B, basis) BPS distances of each row's points (shapes checked by hoikit.nets).
#[pyfunction]
fn bps_encode<'py>(py: Python<'py>, basis: PyReadonlyArrayDyn<'py, f32>, points: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let (rows, n) = (points.shape()[0], basis.shape()[0]);
    let (b, p) = (slice(&basis, "basis")?, slice(&points, "points")?);
    let out = py.detach(|| bps_distances(b, p, rows));
    array(py, out, vec![rows, n])
}

/// Points in a kd-tree for repeated nearest-distance queries (shapes checked by hoikit.nets).
#[pyclass(name = "PointIndex", module = "hoikit._native", frozen)]
pub struct PyPointIndex {
    inner: PointIndex,
    len: usize,
}

#[pymethods]
impl PyPointIndex {
    #[new]
    fn new(py: Python<'_>, points: PyReadonlyArrayDyn<'_, f32>) -> PyResult<Self> {
        let p = slice(&points, "points")?.to_vec();
        let len = p.len() / 3;
        Ok(PyPointIndex { inner: py.detach(|| PointIndex::new(&p)), len })
    }
    #[getter]
    fn len(&self) -> usize {
        self.len
    }
    /// (N, 3) queries → (N,) distances to the nearest indexed point.
    fn distances<'py>(&self, py: Python<'py>, queries: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let q = slice(&queries, "queries")?;
        let n = q.len() / 3;
        let out = py.detach(|| self.inner.distances(q));
        array(py, out, vec![n])
    }
    /// (N, 3) queries → (N,) index of the nearest indexed point.
    fn nearest<'py>(&self, py: Python<'py>, queries: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArray1<u32>>> {
        let q = slice(&queries, "queries")?;
        Ok(PyArray1::from_vec(py, py.detach(|| self.inner.nearest_ids(q))))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("CheckpointError", m.py().get_type::<CheckpointError>())?;
    m.add_class::<PyNet>()?;
    m.add_class::<PyPointIndex>()?;
    for f in [
        wrap_pyfunction!(nets_load, m)?,
        wrap_pyfunction!(bps_sphere, m)?,
        wrap_pyfunction!(bps_hemisphere, m)?,
        wrap_pyfunction!(sample_ids, m)?,
        wrap_pyfunction!(surface_samples, m)?,
        wrap_pyfunction!(bps_encode, m)?,
        wrap_pyfunction!(grip_cnet_inputs, m)?,
        wrap_pyfunction!(grip_rnet_inputs, m)?,
        wrap_pyfunction!(grip_anet_inputs, m)?,
        wrap_pyfunction!(grip_anet_apply, m)?,
    ] {
        m.add_function(f)?;
    }
    Ok(())
}
