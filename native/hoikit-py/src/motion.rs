//! GRAB and AMASS sequence readers, GRAB's rigid transforms and frame-rate resampling
//! (argument conversion only; see hoikit-core `grab`, `amass`, `resample`).
use super::{array, array_i32, guarded, slice, value_err};
use hoikit_core::grab::{self, GrabSequence, Params, Rigid, Subject};
use hoikit_core::{amass, resample};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};

type F32Array<'py> = Bound<'py, PyArrayDyn<f32>>;

fn path_str(p: &Option<PathBuf>) -> Option<String> {
    p.as_ref().map(|p| p.display().to_string())
}

fn params_dict<'py>(py: Python<'py>, params: Params, n: usize) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, f) in params.0 {
        d.set_item(name, array(py, f.data, vec![n, f.width])?)?;
    }
    Ok(d)
}

/// V×3 vertices, or `None` when the mesh was not loaded.
fn vertices<'py>(py: Python<'py>, v: Vec<f32>, loaded: bool) -> PyResult<Option<F32Array<'py>>> {
    let rows = v.len() / 3;
    loaded.then(|| array(py, v, vec![rows, 3])).transpose()
}

fn subject_dict<'py>(py: Python<'py>, s: Subject, n: usize) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("vtemp", &s.vtemp)?;
    d.set_item("vtemp_path", path_str(&s.vtemp_path))?;
    d.set_item("template", vertices(py, s.template, s.vtemp_path.is_some())?)?;
    d.set_item("params", params_dict(py, s.params, n)?)?;
    Ok(d)
}

fn rigid_dict<'py>(py: Python<'py>, r: Rigid, mesh_key: &str, n: usize) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let loaded = r.mesh_path.is_some();
    d.set_item(mesh_key, &r.mesh)?;
    d.set_item("mesh_path", path_str(&r.mesh_path))?;
    let faces: Vec<i32> = r.geometry.faces.iter().flatten().map(|&i| i as i32).collect();
    let nf = r.geometry.faces.len();
    d.set_item("faces", loaded.then(|| array_i32(py, faces, vec![nf, 3])).transpose()?)?;
    d.set_item("vertices", vertices(py, r.geometry.vertices, loaded)?)?;
    d.set_item("params", params_dict(py, r.params, n)?)?;
    Ok(d)
}

fn grab_dict<'py>(py: Python<'py>, s: GrabSequence) -> PyResult<Bound<'py, PyDict>> {
    let n = s.n_frames;
    let d = PyDict::new(py);
    d.set_item("path", s.path.display().to_string())?;
    for (k, v) in [("gender", &s.gender), ("sbj_id", &s.sbj_id), ("obj_name", &s.obj_name), ("motion_intent", &s.motion_intent)] {
        d.set_item(k, v)?;
    }
    d.set_item("framerate", s.framerate)?;
    d.set_item("n_frames", n)?;
    d.set_item("n_comps", s.n_comps)?;
    for (k, sub) in [("body", s.body), ("lhand", s.lhand), ("rhand", s.rhand)] {
        d.set_item(k, subject_dict(py, sub, n)?)?;
    }
    d.set_item("object", rigid_dict(py, s.object, "object_mesh", n)?)?;
    d.set_item("table", rigid_dict(py, s.table, "table_mesh", n)?)?;
    let contact = PyDict::new(py);
    for (k, l) in [("body", s.contact_body), ("object", s.contact_object)] {
        contact.set_item(k, array_i32(py, l.data, vec![n, l.width])?)?;
    }
    d.set_item("contact", contact)?;
    Ok(d)
}

/// A GRAB sequence as nested dicts of numpy arrays (the `.npz` layout, plus resolved mesh paths
/// and mesh data when `meshes`).
#[pyfunction]
#[pyo3(signature = (path, meshes = true))]
fn grab_read<'py>(py: Python<'py>, path: &str, meshes: bool) -> PyResult<Bound<'py, PyDict>> {
    let p = path.to_string();
    let seq = py.detach(|| guarded(path, move || grab::read(Path::new(&p), meshes)))?;
    grab_dict(py, seq)
}

#[pyfunction]
fn amass_read<'py>(py: Python<'py>, path: &str) -> PyResult<Bound<'py, PyDict>> {
    let p = path.to_string();
    let s = py.detach(|| guarded(path, move || amass::read(Path::new(&p))))?;
    let d = PyDict::new(py);
    let n = s.num_frames;
    d.set_item("full_pose", array(py, s.full_pose, vec![n, 55, 3])?)?;
    d.set_item("trans", array(py, s.trans, vec![n, 3])?)?;
    let nb = s.betas.len();
    d.set_item("betas", array(py, s.betas, vec![nb])?)?;
    d.set_item("rate", s.rate)?;
    d.set_item("gender", s.gender)?;
    d.set_item("model_type", s.model_type)?;
    d.set_item("num_frames", n)?;
    Ok(d)
}

/// `(rows, width)` of a float32 array whose trailing dimensions multiply to `width`.
fn rows_of(a: &PyReadonlyArrayDyn<'_, f32>, tail: &[usize], what: &str) -> PyResult<usize> {
    let sh = a.shape();
    if sh.len() != 1 + tail.len() || sh[1..] != *tail {
        return Err(value_err(format!("{what} must have shape (N, {}), got {sh:?}", tail.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", "))));
    }
    Ok(sh[0])
}

/// GRAB's row-vector rigid transform: vertices (V,3), global_orient and transl (F,3) → (F,V,3).
#[pyfunction]
fn grab_rigid_vertices<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArrayDyn<'py, f32>,
    global_orient: PyReadonlyArrayDyn<'py, f32>,
    transl: PyReadonlyArrayDyn<'py, f32>,
) -> PyResult<F32Array<'py>> {
    let v = rows_of(&vertices, &[3], "vertices")?;
    let f = rows_of(&global_orient, &[3], "global_orient")?;
    if rows_of(&transl, &[3], "transl")? != f {
        return Err(value_err("global_orient and transl must have the same number of frames"));
    }
    let (m, o, t) = (slice(&vertices, "vertices")?, slice(&global_orient, "global_orient")?, slice(&transl, "transl")?);
    let out = py.detach(|| grab::rigid_vertices(m, o, t));
    array(py, out, vec![f, v, 3])
}

/// Column-convention rotations (F,3,3) of GRAB rigid `global_orient` (F,3): `R = Rodrigues(aa)ᵀ`.
#[pyfunction]
fn grab_rigid_rotations<'py>(py: Python<'py>, global_orient: PyReadonlyArrayDyn<'py, f32>) -> PyResult<F32Array<'py>> {
    let f = rows_of(&global_orient, &[3], "global_orient")?;
    let r: Vec<f32> = grab::rigid_rotations(slice(&global_orient, "global_orient")?).into_iter().flatten().collect();
    array(py, r, vec![f, 3, 3])
}

fn resampled<'py>(
    py: Python<'py>,
    a: &PyReadonlyArrayDyn<'py, f32>,
    what: &str,
    run: impl FnOnce(&[f32], usize) -> Result<Vec<f32>, String>,
) -> PyResult<F32Array<'py>> {
    let sh = a.shape().to_vec();
    let width: usize = sh.iter().skip(1).product();
    if sh.is_empty() || width == 0 {
        return Err(value_err(format!("{what} must have shape (N, ...) with non-empty frames, got {sh:?}")));
    }
    let out = run(slice(a, what)?, width).map_err(value_err)?;
    let mut shape = sh;
    shape[0] = out.len() / width;
    array(py, out, shape)
}

/// (N,J,3) axis-angle at `src_rate` → (M,J,3) at `dst_rate` by quaternion slerp.
#[pyfunction]
fn resample_aa<'py>(py: Python<'py>, poses: PyReadonlyArrayDyn<'py, f32>, src_rate: f64, dst_rate: f64) -> PyResult<F32Array<'py>> {
    let j = poses.shape().get(1).copied().filter(|_| poses.ndim() == 3 && poses.shape()[2] == 3);
    let j = j.ok_or_else(|| value_err(format!("poses must have shape (N, J, 3), got {:?}", poses.shape())))?;
    resampled(py, &poses, "poses", |d, _| resample::resample_aa(d, j, src_rate, dst_rate))
}

/// (N,J,4) quaternions (w,x,y,z) → (M,J,4) by shortest-path slerp.
#[pyfunction]
fn resample_quat<'py>(py: Python<'py>, quats: PyReadonlyArrayDyn<'py, f32>, src_rate: f64, dst_rate: f64) -> PyResult<F32Array<'py>> {
    let j = quats.shape().get(1).copied().filter(|_| quats.ndim() == 3 && quats.shape()[2] == 4);
    let j = j.ok_or_else(|| value_err(format!("quaternions must have shape (N, J, 4), got {:?}", quats.shape())))?;
    resampled(py, &quats, "quaternions", |d, _| resample::resample_quat(d, j, src_rate, dst_rate))
}

/// (N, ...) values → (M, ...) by linear interpolation.
#[pyfunction]
fn resample_linear<'py>(py: Python<'py>, values: PyReadonlyArrayDyn<'py, f32>, src_rate: f64, dst_rate: f64) -> PyResult<F32Array<'py>> {
    resampled(py, &values, "values", |d, w| resample::resample_linear(d, w, src_rate, dst_rate))
}

#[pyfunction]
fn resample_frame_count(n: usize, src_rate: f64, dst_rate: f64) -> PyResult<usize> {
    resample::frame_count(n, src_rate, dst_rate).map_err(value_err)
}

/// The 55 SMPL-X joint names, the joint order of every pose read here.
#[pyfunction]
fn smplx_joint_names() -> Vec<&'static str> {
    hoikit_core::model::SMPLX_JOINT_NAMES.to_vec()
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    for f in [
        wrap_pyfunction!(smplx_joint_names, m)?,
        wrap_pyfunction!(grab_read, m)?,
        wrap_pyfunction!(amass_read, m)?,
        wrap_pyfunction!(grab_rigid_vertices, m)?,
        wrap_pyfunction!(grab_rigid_rotations, m)?,
        wrap_pyfunction!(resample_aa, m)?,
        wrap_pyfunction!(resample_quat, m)?,
        wrap_pyfunction!(resample_linear, m)?,
        wrap_pyfunction!(resample_frame_count, m)?,
    ] {
        m.add_function(f)?;
    }
    Ok(())
}
