//! glTF export (hoikit-core `export`): argument conversion only.
use super::{model_err, slice, value_err, PyModel};
use hoikit_core::export::{glb, ExportInput, ExportObject};
use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyBytes;

fn rows<const N: usize>(a: &PyReadonlyArrayDyn<'_, f32>, what: &str) -> PyResult<Vec<[f32; N]>> {
    let s = slice(a, what)?;
    if s.len() % N != 0 {
        return Err(value_err(format!("{what}: {} values are not rows of {N}", s.len())));
    }
    Ok(s.chunks_exact(N).map(|c| std::array::from_fn(|i| c[i])).collect())
}

type PyObjectParts<'py> =
    (String, PyReadonlyArrayDyn<'py, f32>, Vec<[u32; 3]>, PyReadonlyArrayDyn<'py, f32>, PyReadonlyArrayDyn<'py, f32>);

/// GLB bytes of a body (poses (F, J, 3) axis-angle, trans (F, 3), model coordinates) and objects
/// [(name, positions (N, 3), triangles, rotations (F, 3, 3), translations (F, 3))].
#[pyfunction]
#[pyo3(signature = (model, name, betas, poses, trans, framerate, objects, correctives = false))]
#[allow(clippy::too_many_arguments)]
fn export_glb<'py>(
    py: Python<'py>,
    model: &Bound<'_, PyModel>,
    name: String,
    betas: Vec<f32>,
    poses: PyReadonlyArrayDyn<'py, f32>,
    trans: PyReadonlyArrayDyn<'py, f32>,
    framerate: f64,
    objects: Vec<PyObjectParts<'py>>,
    correctives: bool,
) -> PyResult<Bound<'py, PyBytes>> {
    let (poses, trans) = (rows::<3>(&poses, "poses")?, rows::<3>(&trans, "trans")?);
    let mut parts = Vec::with_capacity(objects.len());
    for (name, positions, triangles, rotations, translations) in &objects {
        parts.push(ExportObject {
            name: name.clone(),
            positions: rows::<3>(positions, "object positions")?,
            triangles: triangles.clone(),
            rotations: rows::<9>(rotations, "object rotations")?,
            translations: rows::<3>(translations, "object translations")?,
        });
    }
    let m = model.get().inner.clone();
    let input = ExportInput { model: &m, name, betas, poses: &poses, trans: &trans, framerate, objects: parts, correctives };
    let bytes = py.detach(|| glb(&input)).map_err(model_err)?;
    Ok(PyBytes::new(py, &bytes))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(export_glb, m)?)
}
