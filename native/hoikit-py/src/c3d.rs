//! `NativeC3d`: the C3D reader of hoikit-core (argument conversion only).
use super::guarded;
use hoikit_core::c3d::{C3d, ParamData};
use numpy::{Element, PyArray1, PyArrayDyn, PyArrayMethods};
use pyo3::prelude::*;
use std::path::Path;

fn nd<'py, T: Element>(py: Python<'py>, data: Vec<T>, shape: Vec<usize>) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    PyArray1::from_vec(py, data).reshape(shape)
}

type F32Array<'py> = Bound<'py, PyArrayDyn<f32>>;

#[pyclass(frozen, name = "NativeC3d", module = "hoikit._native")]
struct PyC3d {
    inner: C3d,
}

#[pymethods]
impl PyC3d {
    #[staticmethod]
    fn open(py: Python<'_>, path: &str) -> PyResult<Self> {
        let p = path.to_string();
        py.detach(|| guarded(path, move || C3d::open(Path::new(&p)))).map(|inner| PyC3d { inner })
    }

    #[getter]
    fn path(&self) -> &str {
        &self.inner.name
    }
    #[getter]
    fn labels(&self) -> Vec<String> {
        self.inner.labels.clone()
    }
    #[getter]
    fn subjects(&self) -> Vec<String> {
        self.inner.subjects.clone()
    }
    #[getter]
    fn raw_labels(&self) -> Vec<String> {
        self.inner.raw_labels.clone()
    }
    #[getter]
    fn descriptions(&self) -> Vec<String> {
        self.inner.descriptions.clone()
    }
    #[getter]
    fn units(&self) -> &str {
        &self.inner.units
    }
    #[getter]
    fn metres_per_unit(&self) -> Option<f64> {
        self.inner.metres_per_unit
    }
    #[getter]
    fn rate(&self) -> f64 {
        self.inner.rate
    }
    #[getter]
    fn first_frame(&self) -> u32 {
        self.inner.first_frame
    }
    #[getter]
    fn num_frames(&self) -> usize {
        self.inner.num_frames
    }
    #[getter]
    fn num_points(&self) -> usize {
        self.inner.num_points
    }
    #[getter]
    fn processor(&self) -> &'static str {
        self.inner.processor.name()
    }
    #[getter]
    fn storage(&self) -> &'static str {
        self.inner.storage.name()
    }
    #[getter]
    fn scale(&self) -> f32 {
        self.inner.scale
    }
    #[getter]
    fn analog_labels(&self) -> Vec<String> {
        self.inner.analog.labels.clone()
    }
    #[getter]
    fn analog_units(&self) -> Vec<String> {
        self.inner.analog.units.clone()
    }
    #[getter]
    fn analog_rate(&self) -> f64 {
        self.inner.analog.rate
    }
    #[getter]
    fn analog_samples_per_frame(&self) -> usize {
        self.inner.analog.samples_per_frame
    }
    /// (label, context, time in seconds) per event.
    #[getter]
    fn events(&self) -> Vec<(String, String, f64)> {
        self.inner.events.iter().map(|e| (e.label.clone(), e.context.clone(), e.time)).collect()
    }
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.inner.warnings.clone()
    }
    /// (group, name) of every parameter, in file order.
    fn parameter_names(&self) -> Vec<(String, String)> {
        self.inner.params.iter().map(|p| (p.group.clone(), p.name.clone())).collect()
    }

    /// Frames [start, stop): xyz (F, P, 3), residuals (F, P) float32, cameras (F, P) uint8.
    #[allow(clippy::type_complexity)]
    fn points<'py>(
        &self,
        py: Python<'py>,
        start: usize,
        stop: usize,
    ) -> PyResult<(F32Array<'py>, F32Array<'py>, Bound<'py, PyArrayDyn<u8>>)> {
        let c = &self.inner;
        let p = py.detach(|| guarded(&c.name, || c.read_points(start..stop)))?;
        let (f, n) = (p.frames, p.points);
        Ok((nd(py, p.xyz, vec![f, n, 3])?, nd(py, p.residuals, vec![f, n])?, nd(py, p.cameras, vec![f, n])?))
    }

    /// Frames [start, stop): (F · samples per frame, channels) float32.
    fn analog<'py>(&self, py: Python<'py>, start: usize, stop: usize) -> PyResult<F32Array<'py>> {
        let c = &self.inner;
        let a = py.detach(|| guarded(&c.name, || c.read_analog(start..stop)))?;
        let rows = (stop - start) * c.analog.samples_per_frame;
        nd(py, a, vec![rows, c.analog.channels])
    }

    /// Numbers as an array shaped like the C3D dims reversed (numpy C order), chars as a str (up to
    /// one dimension) or a list of str; None when absent.
    fn parameter<'py>(&self, py: Python<'py>, group: &str, name: &str) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Some(p) = self.inner.params.get(group, name) else { return Ok(None) };
        let shape: Vec<usize> = p.dims.iter().rev().copied().collect();
        let value = match &p.data {
            ParamData::Char(_) if p.dims.len() <= 1 => p.strings().concat().into_pyobject(py)?.into_any(),
            ParamData::Char(_) => p.strings().into_pyobject(py)?.into_any(),
            ParamData::Byte(v) => nd(py, v.clone(), shape)?.into_any(),
            ParamData::Int16(v) => nd(py, v.clone(), shape)?.into_any(),
            ParamData::Float(v) => nd(py, v.clone(), shape)?.into_any(),
        };
        Ok(Some(value))
    }
}

/// Writes markers (frames × labels × 3 float32, NaN for gaps) as an Intel float C3D file.
#[pyfunction]
#[pyo3(signature = (path, labels, points, rate, units = "mm"))]
fn c3d_write(py: Python<'_>, path: &str, labels: Vec<String>, points: numpy::PyReadonlyArrayDyn<'_, f32>, rate: f32,
             units: &str) -> PyResult<()> {
    let flat = points.as_slice().map_err(|_| super::value_err("points must be a C-contiguous float32 array"))?;
    let rows: Vec<[f32; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    py.detach(|| hoikit_core::c3d::write::write(Path::new(path), &labels, &rows, rate, units)).map_err(super::model_err)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(c3d_write, m)?)?;
    m.add_class::<PyC3d>()
}
