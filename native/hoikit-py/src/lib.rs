//! Thin pyo3 layer over hoikit-core: argument conversion only, no algorithms here.
use hoikit_core::lbs::{self, Coeffs, ForwardInput, ForwardPlan};
use hoikit_core::model::BodyModel;
use hoikit_core::npz::{self, Expect};
use hoikit_core::pose::{self, HandOptions, SmplxParts};
use hoikit_core::rotation::{self as rot, Mat3};
use hoikit_core::{open_body, ModelError};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::Path;

mod bvh;
mod c3d;
mod contact;
mod export;
mod fit;
mod fit_rigid;
mod grasp;
mod motion;
mod mesh;
mod nets;
mod spatial;
mod subset;
use std::sync::{Arc, OnceLock};

pyo3::create_exception!(_native, NativeModelError, PyValueError, "A model or data file is missing, malformed or of the wrong kind.");

fn model_err(e: ModelError) -> PyErr {
    NativeModelError::new_err(e.to_string())
}

fn value_err(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// Runs a loader, turning a panic (a bug, or input nobody anticipated) into a Python error
/// that names the file, so a bad file can never take Blender down.
fn guarded<T>(path: &str, f: impl FnOnce() -> hoikit_core::Result<T> + std::panic::UnwindSafe) -> PyResult<T> {
    match std::panic::catch_unwind(f) {
        Ok(r) => r.map_err(model_err),
        Err(_) => Err(NativeModelError::new_err(format!("{path}: could not be read (internal error while parsing)"))),
    }
}

fn array<'py>(py: Python<'py>, data: Vec<f32>, shape: Vec<usize>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    PyArray1::from_vec(py, data).reshape(shape)
}

fn array_i32<'py>(py: Python<'py>, data: Vec<i32>, shape: Vec<usize>) -> PyResult<Bound<'py, PyArrayDyn<i32>>> {
    PyArray1::from_vec(py, data).reshape(shape)
}

/// (S × V·3) component-major → (V, 3, S) as in the official files.
fn dirs_to_raw(dirs: &[f32], v3: usize) -> Vec<f32> {
    let s = if v3 == 0 { 0 } else { dirs.len() / v3 };
    let mut out = vec![0f32; dirs.len()];
    for c in 0..s {
        for r in 0..v3 {
            out[r * s + c] = dirs[c * v3 + r];
        }
    }
    out
}

fn slice<'a>(a: &'a PyReadonlyArrayDyn<'_, f32>, what: &str) -> PyResult<&'a [f32]> {
    a.as_slice().map_err(|_| value_err(format!("{what} must be a C-contiguous float32 array")))
}

fn coeffs<'a>(a: &'a Option<PyReadonlyArrayDyn<'_, f32>>, what: &str) -> PyResult<Coeffs<'a>> {
    let Some(a) = a else { return Ok(Coeffs::None) };
    let s = slice(a, what)?;
    Ok(match a.shape() {
        [_] => Coeffs::Shared(s),
        [_, w] => Coeffs::PerFrame { data: s, width: *w },
        sh => return Err(value_err(format!("{what} must be 1-D or 2-D, got shape {sh:?}"))),
    })
}

fn to_rotmats(pose: &[f32], kind: &str) -> PyResult<Vec<Mat3>> {
    let bad = |w: usize| value_err(format!("pose with rot='{kind}' must have {w} values per joint"));
    Ok(match kind {
        "aa" => pose.chunks_exact(3).map(|c| rot::aa_to_mat([c[0], c[1], c[2]])).collect(),
        "matrix" => pose.chunks_exact(9).map(|c| c.try_into().map_err(|_| bad(9))).collect::<PyResult<_>>()?,
        "6d_row" => pose.chunks_exact(6).map(|c| rot::rot6d_row_to_mat(c.try_into().unwrap())).collect(),
        "6d_col" => pose.chunks_exact(6).map(|c| rot::rot6d_col_to_mat(c.try_into().unwrap())).collect(),
        other => return Err(value_err(format!("unknown rotation form '{other}' (aa, matrix, 6d_row, 6d_col)"))),
    })
}

#[pyclass(frozen, name = "NativeModel", module = "hoikit._native")]
struct PyModel {
    inner: Arc<BodyModel>,
    /// Read from HOIKIT_LBS_KERNEL when the model loads; the plan itself is built on first use.
    kernel: lbs::Kernel,
    plan: OnceLock<ForwardPlan>,
}

impl PyModel {
    fn wrap(m: BodyModel) -> Self {
        PyModel { inner: Arc::new(m), kernel: lbs::Kernel::from_env(), plan: OnceLock::new() }
    }
    fn plan(&self) -> &ForwardPlan {
        self.plan.get_or_init(|| ForwardPlan::with_kernel(&self.inner, self.kernel))
    }
    fn hand(&self, side: &str) -> PyResult<&hoikit_core::model::HandPca> {
        let h = match side {
            "left" => &self.inner.hand_left,
            "right" => &self.inner.hand_right,
            _ => return Err(value_err("side must be 'left' or 'right'")),
        };
        h.as_ref().ok_or_else(|| value_err(format!("{}: no {side}-hand PCA data", self.inner.name())))
    }
}

#[pymethods]
impl PyModel {
    #[staticmethod]
    #[pyo3(signature = (path, expect = "any"))]
    fn load(py: Python<'_>, path: &str, expect: &str) -> PyResult<Self> {
        let expect = match expect {
            "any" => Expect::Any,
            "smplx" => Expect::SmplX,
            "mano" => Expect::Mano,
            e => return Err(value_err(format!("unknown model kind '{e}' (smplx, mano)"))),
        };
        let p = path.to_string();
        py.detach(|| guarded(path, move || npz::load(Path::new(&p), expect))).map(Self::wrap)
    }

    #[staticmethod]
    fn open_body(py: Python<'_>, assets_dir: &str) -> PyResult<Self> {
        let p = assets_dir.to_string();
        py.detach(|| guarded(assets_dir, move || open_body::build(Path::new(&p)))).map(Self::wrap)
    }

    fn with_template(&self, py: Python<'_>, mesh_path: &str) -> PyResult<Self> {
        let p = mesh_path.to_string();
        let verts = py.detach(|| guarded(mesh_path, move || hoikit_core::ply::read_vertices(Path::new(&p))))?;
        if verts.len() != self.inner.v_template.len() {
            return Err(model_err(ModelError::invalid(
                mesh_path,
                format!("template has {} vertices, the model has {}", verts.len() / 3, self.inner.num_vertices()),
            )));
        }
        let mut m = (*self.inner).clone();
        m.v_template = verts;
        m.validate().map_err(model_err)?;
        Ok(Self::wrap(m))
    }

    #[getter]
    fn kind(&self) -> &'static str {
        self.inner.kind.as_str()
    }
    #[getter]
    fn source(&self) -> Option<String> {
        self.inner.source.clone()
    }
    #[getter]
    fn num_vertices(&self) -> usize {
        self.inner.num_vertices()
    }
    #[getter]
    fn num_joints(&self) -> usize {
        self.inner.num_joints()
    }
    #[getter]
    fn num_faces(&self) -> usize {
        self.inner.faces.len()
    }
    #[getter]
    fn num_betas(&self) -> usize {
        self.inner.num_betas
    }
    #[getter]
    fn num_expression(&self) -> usize {
        self.inner.num_expression
    }
    #[getter]
    fn num_pose_correctives(&self) -> usize {
        self.inner.num_pose_correctives()
    }
    /// The pose-corrective kernel batched forward calls use ("amx-bf16x3", "f32-avx512", "f32-sgemm").
    #[getter]
    fn lbs_kernel(&self) -> &'static str {
        self.plan().kernel_name()
    }
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.inner.joint_names.clone()
    }
    #[getter]
    fn parents<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<i32>>> {
        array_i32(py, self.inner.parents.clone(), vec![self.inner.num_joints()])
    }
    #[getter]
    fn faces<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<i32>>> {
        let f: Vec<i32> = self.inner.faces.iter().flatten().map(|&x| x as i32).collect();
        array_i32(py, f, vec![self.inner.faces.len(), 3])
    }
    #[getter]
    fn v_template<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        array(py, self.inner.v_template.clone(), vec![self.inner.num_vertices(), 3])
    }
    #[getter]
    fn shapedirs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let m = &self.inner;
        array(py, dirs_to_raw(&m.shapedirs, m.v_template.len()), vec![m.num_vertices(), 3, m.num_betas])
    }
    #[getter]
    fn exprdirs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let m = &self.inner;
        array(py, dirs_to_raw(&m.exprdirs, m.v_template.len()), vec![m.num_vertices(), 3, m.num_expression])
    }
    #[getter]
    fn posedirs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let m = &self.inner;
        array(py, dirs_to_raw(&m.posedirs, m.v_template.len()), vec![m.num_vertices(), 3, m.num_pose_correctives()])
    }
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (v, j) = (self.inner.num_vertices(), self.inner.num_joints());
        array(py, self.inner.weights.to_dense(j), vec![v, j])
    }
    #[getter]
    fn j_regressor<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (v, j) = (self.inner.num_vertices(), self.inner.num_joints());
        array(py, self.inner.j_regressor.to_dense(v), vec![j, v])
    }
    fn has_hand_pca(&self, side: &str) -> bool {
        self.hand(side).is_ok()
    }
    fn hand_components<'py>(&self, py: Python<'py>, side: &str) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        array(py, self.hand(side)?.components.clone(), vec![45, 45])
    }
    fn hand_mean<'py>(&self, py: Python<'py>, side: &str) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        array(py, self.hand(side)?.mean.clone(), vec![45])
    }

    #[pyo3(signature = (betas = None, expression = None))]
    fn shaped_vertices<'py>(
        &self,
        py: Python<'py>,
        betas: Option<PyReadonlyArrayDyn<'py, f32>>,
        expression: Option<PyReadonlyArrayDyn<'py, f32>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let b = betas.as_ref().map(|a| slice(a, "betas")).transpose()?.unwrap_or(&[]);
        let e = expression.as_ref().map(|a| slice(a, "expression")).transpose()?.unwrap_or(&[]);
        let v = self.inner.shaped_vertices(b, e).map_err(model_err)?;
        array(py, v, vec![self.inner.num_vertices(), 3])
    }

    #[pyo3(signature = (betas = None))]
    fn joints_rest<'py>(&self, py: Python<'py>, betas: Option<PyReadonlyArrayDyn<'py, f32>>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let b = betas.as_ref().map(|a| slice(a, "betas")).transpose()?.unwrap_or(&[]);
        let j = self.inner.joints_rest(b).map_err(model_err)?;
        array(py, j, vec![self.inner.num_joints(), 3])
    }

    #[pyo3(signature = (betas = None))]
    fn height(&self, betas: Option<PyReadonlyArrayDyn<'_, f32>>) -> PyResult<f32> {
        let b = betas.as_ref().map(|a| slice(a, "betas")).transpose()?.unwrap_or(&[]);
        self.inner.height(b).map_err(model_err)
    }

    /// pose: (N, J, k) flattened per `rot`; returns (verts (N,V,3), joints (N,J,3)).
    #[pyo3(signature = (pose, rot, betas = None, expression = None, transl = None, correctives = true))]
    #[allow(clippy::too_many_arguments)]
    fn forward<'py>(
        &self,
        py: Python<'py>,
        pose: PyReadonlyArrayDyn<'py, f32>,
        rot: &str,
        betas: Option<PyReadonlyArrayDyn<'py, f32>>,
        expression: Option<PyReadonlyArrayDyn<'py, f32>>,
        transl: Option<PyReadonlyArrayDyn<'py, f32>>,
        correctives: bool,
    ) -> PyResult<(Bound<'py, PyArrayDyn<f32>>, Bound<'py, PyArrayDyn<f32>>)> {
        let m = &*self.inner;
        let (v, j) = (m.num_vertices(), m.num_joints());
        let n = *pose.shape().first().unwrap_or(&0);
        let per_joint = pose.len() / (n * j).max(1);
        if pose.shape().len() < 2 || pose.shape()[1] != j || pose.len() != n * j * per_joint {
            return Err(value_err(format!("pose must have shape (N, {j}, ...), got {:?}", pose.shape())));
        }
        let rotmats = to_rotmats(slice(&pose, "pose")?, rot)?;
        let input = ForwardInput {
            rotmats: &rotmats,
            betas: coeffs(&betas, "betas")?,
            expression: coeffs(&expression, "expression")?,
            transl: coeffs(&transl, "transl")?,
            correctives,
        };
        let plan = self.plan();
        let (mut verts, mut joints) = (vec![0f32; n * v * 3], vec![0f32; n * j * 3]);
        py.detach(|| lbs::forward(m, plan, &input, &mut verts, &mut joints)).map_err(model_err)?;
        Ok((array(py, verts, vec![n, v, 3])?, array(py, joints, vec![n, j, 3])?))
    }

    #[pyo3(signature = (n, global_orient=None, body_pose=None, jaw_pose=None, leye_pose=None, reye_pose=None,
        left_hand_pose=None, right_hand_pose=None, use_pca=true, num_pca_comps=6, flat_hand_mean=false))]
    #[allow(clippy::too_many_arguments)]
    fn smplx_full_pose<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        global_orient: Option<PyReadonlyArrayDyn<'py, f32>>,
        body_pose: Option<PyReadonlyArrayDyn<'py, f32>>,
        jaw_pose: Option<PyReadonlyArrayDyn<'py, f32>>,
        leye_pose: Option<PyReadonlyArrayDyn<'py, f32>>,
        reye_pose: Option<PyReadonlyArrayDyn<'py, f32>>,
        left_hand_pose: Option<PyReadonlyArrayDyn<'py, f32>>,
        right_hand_pose: Option<PyReadonlyArrayDyn<'py, f32>>,
        use_pca: bool,
        num_pca_comps: usize,
        flat_hand_mean: bool,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let parts = SmplxParts {
            global_orient: coeffs(&global_orient, "global_orient")?,
            body_pose: coeffs(&body_pose, "body_pose")?,
            jaw_pose: coeffs(&jaw_pose, "jaw_pose")?,
            leye_pose: coeffs(&leye_pose, "leye_pose")?,
            reye_pose: coeffs(&reye_pose, "reye_pose")?,
            left_hand_pose: coeffs(&left_hand_pose, "left_hand_pose")?,
            right_hand_pose: coeffs(&right_hand_pose, "right_hand_pose")?,
        };
        let opts = HandOptions { use_pca, num_pca_comps, flat_hand_mean };
        let full = pose::smplx_full_pose(&self.inner, n, &parts, opts).map_err(model_err)?;
        array(py, full, vec![n, 55, 3])
    }

    #[pyo3(signature = (n, global_orient=None, hand_pose=None, use_pca=true, num_pca_comps=6, flat_hand_mean=false))]
    #[allow(clippy::too_many_arguments)]
    fn mano_full_pose<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        global_orient: Option<PyReadonlyArrayDyn<'py, f32>>,
        hand_pose: Option<PyReadonlyArrayDyn<'py, f32>>,
        use_pca: bool,
        num_pca_comps: usize,
        flat_hand_mean: bool,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let opts = HandOptions { use_pca, num_pca_comps, flat_hand_mean };
        let g = coeffs(&global_orient, "global_orient")?;
        let h = coeffs(&hand_pose, "hand_pose")?;
        let full = pose::mano_full_pose(&self.inner, n, g, h, opts).map_err(model_err)?;
        array(py, full, vec![n, 16, 3])
    }
}

/// Applies `f` to each `k_in`-wide row of a flat array, producing `k_out`-wide rows.
fn map_rows<'py, const I: usize, const O: usize>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f32>,
    f: impl Fn([f32; I]) -> [f32; O],
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let s = slice(&a, "input")?;
    if s.len() % I != 0 {
        return Err(value_err(format!("input must be a multiple of {I} values")));
    }
    let out: Vec<f32> = s.chunks_exact(I).flat_map(|c| f(c.try_into().unwrap())).collect();
    array(py, out, vec![s.len() / I, O])
}

#[pyfunction]
fn aa_to_matrix<'py>(py: Python<'py>, aa: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    map_rows::<3, 9>(py, aa, rot::aa_to_mat)
}
#[pyfunction]
fn matrix_to_aa<'py>(py: Python<'py>, m: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    map_rows::<9, 3>(py, m, |m| rot::mat_to_aa(&m))
}
#[pyfunction]
fn rot6d_to_matrix<'py>(py: Python<'py>, d6: PyReadonlyArrayDyn<'py, f32>, convention: &str) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    match convention {
        "row" => map_rows::<6, 9>(py, d6, rot::rot6d_row_to_mat),
        "col" => map_rows::<6, 9>(py, d6, rot::rot6d_col_to_mat),
        c => Err(value_err(format!("unknown 6D convention '{c}' (row, col)"))),
    }
}
#[pyfunction]
fn matrix_to_rot6d<'py>(py: Python<'py>, m: PyReadonlyArrayDyn<'py, f32>, convention: &str) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    match convention {
        "row" => map_rows::<9, 6>(py, m, |m| rot::mat_to_rot6d_row(&m)),
        "col" => map_rows::<9, 6>(py, m, |m| rot::mat_to_rot6d_col(&m)),
        c => Err(value_err(format!("unknown 6D convention '{c}' (row, col)"))),
    }
}
#[pyfunction]
fn aa_to_quat<'py>(py: Python<'py>, aa: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    map_rows::<3, 4>(py, aa, rot::aa_to_quat)
}
#[pyfunction]
fn quat_to_aa<'py>(py: Python<'py>, q: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    map_rows::<4, 3>(py, q, rot::quat_to_aa)
}
#[pyfunction]
fn quat_to_matrix<'py>(py: Python<'py>, q: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    map_rows::<4, 9>(py, q, rot::quat_to_mat)
}

/// (N, J, 3, 3) → (N, 9·(J−1)).
#[pyfunction]
fn pose_features<'py>(py: Python<'py>, rotmats: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let sh = rotmats.shape().to_vec();
    if sh.len() != 4 || sh[2] != 3 || sh[3] != 3 || sh[1] == 0 {
        return Err(value_err(format!("rotations must have shape (N, J, 3, 3), got {sh:?}")));
    }
    let mats: Vec<Mat3> = slice(&rotmats, "rotations")?.chunks_exact(9).map(|c| c.try_into().unwrap()).collect();
    let (n, j) = (sh[0], sh[1]);
    let mut out = vec![0f32; n * 9 * (j - 1)];
    for (f, row) in out.chunks_exact_mut(9 * (j - 1)).enumerate() {
        rot::pose_features(&mats[f * j..(f + 1) * j], row);
    }
    array(py, out, vec![n, 9 * (j - 1)])
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("NativeModelError", m.py().get_type::<NativeModelError>())?;
    m.add_class::<PyModel>()?;
    c3d::register(m)?;
    bvh::register(m)?;
    fit::register(m)?;
    fit_rigid::register(m)?;
    contact::register(m)?;
    motion::register(m)?;
    mesh::register(m)?;
    spatial::register(m)?;
    grasp::register(m)?;
    nets::register(m)?;
    subset::register(m)?;
    export::register(m)?;
    for f in [
        wrap_pyfunction!(aa_to_matrix, m)?,
        wrap_pyfunction!(matrix_to_aa, m)?,
        wrap_pyfunction!(rot6d_to_matrix, m)?,
        wrap_pyfunction!(matrix_to_rot6d, m)?,
        wrap_pyfunction!(aa_to_quat, m)?,
        wrap_pyfunction!(quat_to_aa, m)?,
        wrap_pyfunction!(quat_to_matrix, m)?,
        wrap_pyfunction!(pose_features, m)?,
    ] {
        m.add_function(f)?;
    }
    Ok(())
}
