//! Auto-grasp (`hoikit_fit::grasp`): argument conversion only.
use super::{array, value_err, PyModel};
use crate::spatial::PyMeshIndex;
use hoikit_fit::grasp::{auto_grasp, GraspOptions};
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Closes a posed hand onto an object: pose (J, 3) local axis-angle, betas, transl (model
/// coordinates). Returns {"pose": (J, 3), "digit_distance_m": (5,), "penetration_depth_m",
/// "rounds"}.
#[pyfunction]
#[pyo3(signature = (model, object, pose, betas, transl, side = "right", rounds = 40, contact_m = 0.002,
                    wrist_range_rad = 0.15, squeeze_m = 0.0, correctives = true))]
#[allow(clippy::too_many_arguments)]
fn grasp_auto<'py>(
    py: Python<'py>,
    model: &Bound<'_, PyModel>,
    object: &Bound<'_, PyMeshIndex>,
    pose: PyReadonlyArrayDyn<'_, f64>,
    betas: Vec<f64>,
    transl: [f64; 3],
    side: &str,
    rounds: usize,
    contact_m: f64,
    wrist_range_rad: f64,
    squeeze_m: f64,
    correctives: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let sh = pose.shape();
    if sh.len() != 2 || sh[1] != 3 {
        return Err(value_err(format!("pose must have shape (J, 3), got {sh:?}")));
    }
    let pose: Vec<[f64; 3]> = pose.as_slice().map_err(|_| value_err("pose must be C-contiguous"))?
        .chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let opts = GraspOptions { side: side.to_string(), rounds, contact_m, wrist_range_rad, squeeze_m, correctives };
    let (m, index) = (model.get().inner.clone(), object.get().inner.clone());
    let g = py.detach(|| auto_grasp(&m, &pose, &betas, transl, &index, &opts)).map_err(|e| value_err(e.to_string()))?;
    let d = PyDict::new(py);
    let j = g.pose.len();
    d.set_item("pose", array(py, g.pose.iter().flatten().map(|&x| x as f32).collect(), vec![j, 3])?)?;
    d.set_item("digit_distance_m", g.digit_distance_m.to_vec())?;
    d.set_item("penetration_depth_m", g.penetration_depth_m)?;
    d.set_item("rounds", g.rounds)?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(grasp_auto, m)?)
}
