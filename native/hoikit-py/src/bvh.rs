//! `NativeBvh`: a parsed BVH file and its forward kinematics (hoikit-core `bvh`).
use super::{array, array_i32, guarded, value_err};
use hoikit_core::bvh::{self, Bvh, PositionMode};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods};
use pyo3::prelude::*;
use std::path::Path;
use std::sync::Arc;

fn array_f64<'py>(py: Python<'py>, data: Vec<f64>, shape: Vec<usize>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    PyArray1::from_vec(py, data).reshape(shape)
}

fn position_mode(name: &str) -> PyResult<Option<PositionMode>> {
    match name {
        "auto" => Ok(None),
        "replace" => Ok(Some(PositionMode::Replace)),
        "add" => Ok(Some(PositionMode::Add)),
        m => Err(value_err(format!("unknown positions mode '{m}' (auto, replace, add)"))),
    }
}

#[pyclass(frozen, name = "NativeBvh", module = "hoikit._native")]
struct PyBvh {
    inner: Arc<Bvh>,
}

#[pymethods]
impl PyBvh {
    /// positions: "auto" (detect per file), "replace" or "add" (see hoikit-core `bvh`).
    #[staticmethod]
    #[pyo3(signature = (path, positions = "auto"))]
    fn read(py: Python<'_>, path: &str, positions: &str) -> PyResult<Self> {
        let mode = position_mode(positions)?;
        let p = path.to_string();
        let mut b = py.detach(|| guarded(path, move || bvh::read(Path::new(&p))))?;
        if let Some(m) = mode {
            b.position_mode = m;
        }
        Ok(PyBvh { inner: Arc::new(b) })
    }

    #[getter]
    fn source(&self) -> String {
        self.inner.source.clone()
    }
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.inner.joint_names.clone()
    }
    #[getter]
    fn parents<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<i32>>> {
        let p: Vec<i32> = self.inner.parents.iter().map(|p| p.map_or(-1, |p| p as i32)).collect();
        array_i32(py, p, vec![self.inner.num_joints()])
    }
    #[getter]
    fn offsets<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        array_f64(py, self.inner.offsets.concat(), vec![self.inner.num_joints(), 3])
    }
    #[getter]
    fn channels(&self) -> Vec<Vec<&'static str>> {
        self.inner.channels.iter().map(|c| c.iter().map(|ch| ch.name()).collect()).collect()
    }
    #[getter]
    fn end_sites(&self) -> Vec<(usize, [f64; 3])> {
        self.inner.end_sites.iter().map(|e| (e.parent, e.offset)).collect()
    }
    #[getter]
    fn frame_time(&self) -> f64 {
        self.inner.frame_time
    }
    #[getter]
    fn rate(&self) -> f64 {
        self.inner.rate()
    }
    #[getter]
    fn num_frames(&self) -> usize {
        self.inner.num_frames
    }
    #[getter]
    fn positions(&self) -> &'static str {
        match self.inner.position_mode {
            PositionMode::Replace => "replace",
            PositionMode::Add => "add",
        }
    }
    #[getter]
    fn motion<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        array_f64(py, self.inner.motion.clone(), vec![self.inner.num_frames, self.inner.num_channels()])
    }

    /// (n, J, 3, 3) float32 for frames start..stop.
    fn local_rotations<'py>(&self, py: Python<'py>, start: usize, stop: usize) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (b, frames) = (&self.inner, start..stop);
        let n = frames.len();
        let m = py.detach(|| guarded(&b.source, || b.local_rotations(frames)))?;
        array(py, m.concat(), vec![n, b.num_joints(), 3, 3])
    }

    /// (n, J, 3) float64.
    fn local_translations<'py>(&self, py: Python<'py>, start: usize, stop: usize) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (b, frames) = (&self.inner, start..stop);
        let n = frames.len();
        let t = py.detach(|| guarded(&b.source, || b.local_translations(frames)))?;
        array_f64(py, t.concat(), vec![n, b.num_joints(), 3])
    }

    /// (n, J, 3) float64, file units.
    fn world_positions<'py>(&self, py: Python<'py>, start: usize, stop: usize) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (b, frames) = (&self.inner, start..stop);
        let n = frames.len();
        let p = py.detach(|| guarded(&b.source, || b.world_positions(frames)))?;
        array_f64(py, p.concat(), vec![n, b.num_joints(), 3])
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBvh>()
}
