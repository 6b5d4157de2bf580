//! Auto-grasp (`hoikit_fit::grasp`): argument conversion only.
use super::{array, value_err, PyModel};
use crate::spatial::PyMeshIndex;
use hoikit_fit::grasp::{auto_grasp, resolve_frames, GraspOptions, SwapFrame, SwapOptions, CLEAN_TOLERANCE_M, SQUEEZE_M, SWAP_CLEAN_TOLERANCE_M};
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Closes a posed hand onto an object: pose (J, 3) local axis-angle, betas, transl (model
/// coordinates). Returns {"pose": (J, 3), "digit_distance_m": (5,), "penetration_depth_m",
/// "rounds"}.
#[pyfunction]
#[pyo3(signature = (model, object, pose, betas, transl, side = "right", rounds = 40, contact_m = 0.002,
                    wrist_range_rad = 0.15, squeeze_m = hoikit_fit::grasp::SQUEEZE_M, correctives = true,
                    digits = [true; 5], held = [false; 5]))]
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
    digits: [bool; 5],
    held: [bool; 5],
) -> PyResult<Bound<'py, PyDict>> {
    let sh = pose.shape();
    if sh.len() != 2 || sh[1] != 3 {
        return Err(value_err(format!("pose must have shape (J, 3), got {sh:?}")));
    }
    let pose: Vec<[f64; 3]> = pose.as_slice().map_err(|_| value_err("pose must be C-contiguous"))?
        .chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let opts = GraspOptions { side: side.to_string(), rounds, contact_m, wrist_range_rad, squeeze_m, clean_m: CLEAN_TOLERANCE_M, correctives, digits, held };
    let (m, index) = (model.get().inner.clone(), object.get().inner.clone());
    let g = py.detach(|| auto_grasp(&m, &pose, &betas, transl, &index, &opts)).map_err(|e| value_err(e.to_string()))?;
    let d = PyDict::new(py);
    let j = g.pose.len();
    d.set_item("pose", array(py, g.pose.iter().flatten().map(|&x| x as f32).collect(), vec![j, 3])?)?;
    d.set_item("digit_distance_m", g.digit_signed_m.iter().map(|x| x.max(0.0)).collect::<Vec<_>>())?;
    d.set_item("digit_signed_m", g.digit_signed_m.to_vec())?;
    d.set_item("penetration_depth_m", g.penetration_depth_m)?;
    d.set_item("rounds", g.rounds)?;
    Ok(d)
}

fn rows_of<'a>(a: &'a PyReadonlyArrayDyn<'_, f64>, what: &str, tail: &[usize]) -> PyResult<(usize, &'a [f64])> {
    let sh = a.shape();
    if sh.len() != tail.len() + 1 || &sh[1..] != tail {
        return Err(value_err(format!("{what} must have shape (F, {tail:?}), got {sh:?}")));
    }
    Ok((sh[0], a.as_slice().map_err(|_| value_err(format!("{what} must be C-contiguous")))?))
}

/// Re-solves the hands of F frames onto a replacement (its index in its own frame): poses
/// (F, J, 3), transls (F, 3), rotations (F, 3, 3) and translations (F, 3) of the replacement,
/// targets: per frame, per side, (vertices (N,) u32, points (N, 3) in the mesh's frame).
/// Returns poses (F, J, 3) with only the hands changed.
#[pyfunction]
#[pyo3(signature = (model, object, betas, poses, transls, rotations, translations, targets, sides,
                    rounds = 4, stay = 0.01, wrist_range_rad = 0.0, contact_m = 0.002, correctives = true, init = None,
                    squeeze_m = SQUEEZE_M, clean_m = SWAP_CLEAN_TOLERANCE_M))]
#[allow(clippy::too_many_arguments)]
fn grasp_resolve_frames<'py>(
    py: Python<'py>,
    model: &Bound<'_, PyModel>,
    object: &Bound<'_, PyMeshIndex>,
    betas: Vec<f64>,
    poses: PyReadonlyArrayDyn<'_, f64>,
    transls: PyReadonlyArrayDyn<'_, f64>,
    rotations: PyReadonlyArrayDyn<'_, f64>,
    translations: PyReadonlyArrayDyn<'_, f64>,
    targets: Vec<Vec<(Vec<u32>, Vec<[f64; 3]>)>>,
    sides: Vec<String>,
    rounds: usize,
    stay: f64,
    wrist_range_rad: f64,
    contact_m: f64,
    correctives: bool,
    init: Option<PyReadonlyArrayDyn<'_, f64>>,
    squeeze_m: f64,
    clean_m: f64,
) -> PyResult<Bound<'py, numpy::PyArrayDyn<f32>>> {
    if !(squeeze_m.is_finite() && squeeze_m >= 0.0 && clean_m.is_finite() && clean_m >= 0.0) {
        return Err(value_err(format!("squeeze_m {squeeze_m} and clean_m {clean_m} must be finite and ≥ 0")));
    }
    let j = model.get().inner.num_joints();
    let (n, p) = rows_of(&poses, "poses", &[j, 3])?;
    let init = match &init {
        Some(a) => {
            let (ni, x) = rows_of(a, "init", &[j, 3])?;
            if ni != n {
                return Err(value_err(format!("init has {ni} frames, poses {n}")));
            }
            Some(x)
        }
        None => None,
    };
    let (n1, t) = rows_of(&transls, "transls", &[3])?;
    let (n2, r) = rows_of(&rotations, "rotations", &[3, 3])?;
    let (n3, o) = rows_of(&translations, "translations", &[3])?;
    if [n1, n2, n3, targets.len()].iter().any(|&k| k != n) {
        return Err(value_err(format!("frame counts differ: poses {n}, transls {n1}, rotations {n2}, translations {n3}, targets {}", targets.len())));
    }
    let mut frames = Vec::with_capacity(n);
    for (k, per_side) in targets.into_iter().enumerate() {
        let mut side_targets = Vec::new();
        for (vs, ps) in per_side {
            if vs.len() != ps.len() {
                return Err(value_err(format!("frame {k}: {} target vertices but {} points", vs.len(), ps.len())));
            }
            side_targets.push(vs.into_iter().zip(ps).collect());
        }
        let rr = &r[9 * k..9 * k + 9];
        frames.push(SwapFrame {
            pose: p[3 * j * k..3 * j * (k + 1)].chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            transl: [t[3 * k], t[3 * k + 1], t[3 * k + 2]],
            rotation: [[rr[0], rr[1], rr[2]], [rr[3], rr[4], rr[5]], [rr[6], rr[7], rr[8]]],
            translation: [o[3 * k], o[3 * k + 1], o[3 * k + 2]],
            targets: side_targets,
            init: init.map(|x| x[3 * j * k..3 * j * (k + 1)].chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()),
        });
    }
    let grasp = GraspOptions { rounds, contact_m, wrist_range_rad, squeeze_m, clean_m, correctives, ..GraspOptions::default() };
    let opts = SwapOptions { sides, grasp, stay };
    let (m, index) = (model.get().inner.clone(), object.get().inner.clone());
    let out = py.detach(|| resolve_frames(&m, &betas, &index, &frames, &opts)).map_err(|e| value_err(e.to_string()))?;
    array(py, out.iter().flatten().flatten().map(|&x| x as f32).collect(), vec![n, j, 3])
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("GRASP_SQUEEZE_M", SQUEEZE_M)?;
    m.add_function(wrap_pyfunction!(grasp_auto, m)?)?;
    m.add_function(wrap_pyfunction!(grasp_resolve_frames, m)?)
}
