//! Mesh loading and statistics (`hoikit_core::mesh`): argument conversion only.
use super::{array, array_i32, guarded, model_err};
use hoikit_core::mesh;
use hoikit_core::ModelError;
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use std::path::Path;

type Array<'py, T> = Bound<'py, PyArrayDyn<T>>;

/// (vertices (V, 3) float32, triangles (F, 3) int32) of the whole file or of one glTF node.
#[pyfunction]
#[pyo3(signature = (path, node = None))]
fn load_mesh<'py>(py: Python<'py>, path: &str, node: Option<&str>) -> PyResult<(Array<'py, f32>, Array<'py, i32>)> {
    let (p, n) = (path.to_string(), node.map(str::to_string));
    let m = py.detach(|| guarded(path, move || mesh::load(Path::new(&p), n.as_deref())))?.mesh;
    if i32::try_from(m.positions.len()).is_err() {
        return Err(model_err(ModelError::invalid(path, "more vertices than int32 indices can address")));
    }
    let (v, f) = (m.positions.len(), m.triangles.len());
    let tris = m.triangles.into_iter().flatten().map(|i| i as i32).collect();
    Ok((array(py, m.positions.into_iter().flatten().collect(), vec![v, 3])?, array_i32(py, tris, vec![f, 3])?))
}

/// `hoikit_core::mesh::Report` as JSON.
#[pyfunction]
#[pyo3(signature = (path, node = None))]
fn inspect_mesh(py: Python<'_>, path: &str, node: Option<&str>) -> PyResult<String> {
    let (p, n) = (path.to_string(), node.map(str::to_string));
    py.detach(|| guarded(path, move || mesh::inspect(Path::new(&p), n.as_deref()).map(|r| r.to_json())))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(load_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(inspect_mesh, m)?)
}
