//! Rigid-object fits and marker layouts (`hoikit_fit::rigid`, `hoikit_fit::layout`): argument
//! conversion only.
use super::{array, array_i32, value_err};
use hoikit_fit::layout::{self, Layout, MarkerSpec};
use hoikit_fit::rigid::{self, Markers, RigidOptions};
use numpy::{PyArray1, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

type Array<'py, T> = Bound<'py, PyArrayDyn<T>>;
/// vertex (M,), offset (M,), face or −1 (M,), barycentric (M, 3).
type SpecArrays<'py> = (Array<'py, i32>, Array<'py, f32>, Array<'py, i32>, Array<'py, f32>, Array<'py, i32>, Array<'py, i32>);

/// Runs `f`, turning a panic (a bug) into a ValueError instead of taking the process down.
fn no_panic<T>(what: &str, f: impl FnOnce() -> Result<T, String> + std::panic::UnwindSafe) -> PyResult<T> {
    match std::panic::catch_unwind(f) {
        Ok(r) => r.map_err(value_err),
        Err(_) => Err(value_err(format!("{what}: internal error"))),
    }
}

fn flat<'a>(a: &'a PyReadonlyArrayDyn<'_, f32>, what: &str, width: usize) -> PyResult<&'a [f32]> {
    let shape = a.shape();
    if shape.last() != Some(&width) {
        return Err(value_err(format!("{what} must have shape (..., {width}), got {shape:?}")));
    }
    a.as_slice().map_err(|_| value_err(format!("{what} must be a C-contiguous float32 array")))
}

fn points(a: &PyReadonlyArrayDyn<'_, f32>, what: &str) -> PyResult<Vec<[f32; 3]>> {
    Ok(flat(a, what, 3)?.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

fn triangles(a: &PyReadonlyArrayDyn<'_, i32>) -> PyResult<Vec<[u32; 3]>> {
    let s = a.as_slice().map_err(|_| value_err("faces must be a C-contiguous int32 array"))?;
    if a.shape().last() != Some(&3) || s.iter().any(|&i| i < 0) {
        return Err(value_err(format!("faces must have shape (F, 3) with indices ≥ 0, got {:?}", a.shape())));
    }
    Ok(s.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect())
}

/// markers (F, M, 3) float32 (NaN = missing) → dict of the fit's arrays (see hoikit.rigid).
#[pyfunction]
#[pyo3(signature = (markers, reference = None, weights = None, outlier_distance = None, axes = None))]
fn fit_rigid<'py>(
    py: Python<'py>,
    markers: PyReadonlyArrayDyn<'py, f32>,
    reference: Option<PyReadonlyArrayDyn<'py, f32>>,
    weights: Option<PyReadonlyArrayDyn<'py, f32>>,
    outlier_distance: Option<f32>,
    axes: Option<[usize; 3]>,
) -> PyResult<Bound<'py, PyDict>> {
    let shape = markers.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 {
        return Err(value_err(format!("markers must have shape (F, M, 3), got {shape:?}")));
    }
    let xyz = flat(&markers, "markers", 3)?;
    let options = RigidOptions {
        weights: weights.as_ref().map(|w| w.as_slice().map(<[f32]>::to_vec)).transpose().map_err(|_| value_err("weights must be C-contiguous float32"))?,
        reference: reference.as_ref().map(|r| points(r, "reference")).transpose()?,
        outlier_distance,
        axes,
    };
    let m = shape[1];
    let fit = py.detach(|| {
        no_panic("rigid fit", || rigid::fit(Markers::new(xyz, m).map_err(|e| e.0)?, &options).map_err(|e| e.0))
    })?;
    let f = fit.rotations.len();
    let d = PyDict::new(py);
    d.set_item("reference", array(py, fit.reference.into_iter().flatten().collect(), vec![m, 3])?)?;
    d.set_item("rotations", array(py, fit.rotations.into_iter().flatten().collect(), vec![f, 3, 3])?)?;
    d.set_item("translations", array(py, fit.translations.into_iter().flatten().collect(), vec![f, 3])?)?;
    d.set_item("rms", array(py, fit.rms, vec![f])?)?;
    d.set_item("residuals", array(py, fit.residuals, vec![f, m])?)?;
    d.set_item("used", PyArray1::from_vec(py, fit.used))?;
    d.set_item("flags", PyArray1::from_vec(py, fit.flags))?;
    Ok(d)
}

/// A parsed, validated marker layout.
#[pyclass(frozen, name = "NativeLayout", module = "hoikit._native")]
pub(crate) struct PyLayout {
    pub(crate) inner: Layout,
    source: String,
}

/// One marker for Python: (label, vertex or −1, face or −1, barycentric, offset (default
/// applied), part or '', aliases, segment or '', free).
type Entry = (String, i64, i64, [f32; 3], f32, String, Vec<String>, String, bool);

#[pymethods]
impl PyLayout {
    /// Parses JSON text; `source` (a file name) prefixes every error.
    #[staticmethod]
    fn from_json(text: &str, source: &str) -> PyResult<Self> {
        let inner = Layout::from_json(text, source).map_err(|e| value_err(e.to_string()))?;
        Ok(PyLayout { inner, source: source.to_string() })
    }
    fn to_json(&self) -> String {
        self.inner.to_json()
    }
    #[getter]
    fn source(&self) -> &str {
        &self.source
    }
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }
    #[getter]
    fn description(&self) -> &str {
        &self.inner.description
    }
    #[getter]
    fn model_kind(&self) -> &str {
        &self.inner.model.kind
    }
    #[getter]
    fn model_vertices(&self) -> usize {
        self.inner.model.vertices
    }
    #[getter]
    fn default_offset_m(&self) -> f32 {
        self.inner.default_offset_m
    }
    fn entries(&self) -> Vec<Entry> {
        let l = &self.inner;
        l.markers
            .iter()
            .map(|m| {
                (
                    m.label.clone(),
                    m.vertex.map_or(-1, i64::from),
                    m.face.map_or(-1, i64::from),
                    m.barycentric.unwrap_or([0.0; 3]),
                    m.offset_m.unwrap_or(l.default_offset_m),
                    m.part.clone().unwrap_or_default(),
                    m.aliases.clone(),
                    m.segment.clone().unwrap_or_default(),
                    m.free,
                )
            })
            .collect()
    }

    /// (layout marker per label or −1, unknown, duplicate, missing) — indices.
    fn match_labels(&self, labels: Vec<String>) -> (Vec<i64>, Vec<usize>, Vec<usize>, Vec<usize>) {
        let m = self.inner.match_labels(&labels);
        let of = m.marker_of_label.iter().map(|i| i.map_or(-1, |i| i as i64)).collect();
        (of, m.unknown, m.duplicate, m.missing)
    }

    fn check_model(&self, vertices: usize, faces: usize) -> PyResult<()> {
        self.inner.check_model(&self.source, vertices, faces).map_err(|e| value_err(e.to_string()))
    }

    /// Specs of layout markers `which`: (vertex (M,), offset (M,), face or −1 (M,), barycentric
    /// (M, 3), segment index or −1 (M,), free 0/1 (M,)).
    fn specs<'py>(
        &self,
        py: Python<'py>,
        which: Vec<usize>,
        faces: PyReadonlyArrayDyn<'py, i32>,
    ) -> PyResult<SpecArrays<'py>> {
        let specs = self.checked_specs(&which, &triangles(&faces)?)?;
        let n = specs.len();
        let vertex = specs.iter().map(|s| s.vertex as i32).collect();
        let offset = specs.iter().map(|s| s.offset_m).collect();
        let face = specs.iter().map(|s| s.face.map_or(-1, |(f, _)| f as i32)).collect();
        let bary = specs.iter().flat_map(|s| s.face.map_or([0.0; 3], |(_, b)| b)).collect();
        let segment = specs.iter().map(|s| s.segment.map_or(-1, i32::from)).collect();
        let free = specs.iter().map(|s| i32::from(s.free)).collect();
        Ok((
            array_i32(py, vertex, vec![n])?,
            array(py, offset, vec![n])?,
            array_i32(py, face, vec![n])?,
            array(py, bary, vec![n, 3])?,
            array_i32(py, segment, vec![n])?,
            array_i32(py, free, vec![n])?,
        ))
    }

    /// Marker positions (M, 3) of layout markers `which` on a mesh with these vertices and faces.
    fn surface_points<'py>(
        &self,
        py: Python<'py>,
        which: Vec<usize>,
        vertices: PyReadonlyArrayDyn<'py, f32>,
        faces: PyReadonlyArrayDyn<'py, i32>,
    ) -> PyResult<Array<'py, f32>> {
        let verts = flat(&vertices, "vertices", 3)?;
        let faces = triangles(&faces)?;
        self.inner.check_model(&self.source, verts.len() / 3, faces.len()).map_err(|e| value_err(e.to_string()))?;
        if faces.iter().flatten().any(|&i| i as usize >= verts.len() / 3) {
            return Err(value_err("faces index vertices the mesh does not have"));
        }
        let specs = self.checked_specs(&which, &faces)?;
        let pts = layout::surface_points(verts, &faces, &specs);
        array(py, pts.into_iter().flatten().collect(), vec![which.len(), 3])
    }
}

impl PyLayout {
    fn checked_specs(&self, which: &[usize], faces: &[[u32; 3]]) -> PyResult<Vec<MarkerSpec>> {
        let n = self.inner.markers.len();
        if let Some(bad) = which.iter().find(|&&i| i >= n) {
            return Err(value_err(format!("{}: marker index {bad} out of range ({n} markers)", self.source)));
        }
        if let Some(m) = which.iter().map(|&i| &self.inner.markers[i]).find(|m| m.face.is_some_and(|f| f as usize >= faces.len())) {
            return Err(value_err(format!("{}: marker '{}' names a face the model does not have", self.source, m.label)));
        }
        Ok(self.inner.specs(which, faces))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyLayout>()?;
    m.add("RIGID_BRIDGED", rigid::flags::BRIDGED)?;
    m.add("RIGID_HELD", rigid::flags::HELD)?;
    m.add("RIGID_OUTLIERS", rigid::flags::OUTLIERS)?;
    m.add("RIGID_DEGENERATE", rigid::flags::DEGENERATE)?;
    m.add_function(wrap_pyfunction!(fit_rigid, m)?)
}
