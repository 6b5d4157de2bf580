//! `Subset`: a few skinned vertices and their gradient (hoikit-core `lbs::subset`).
use super::{model_err, value_err, PyModel};
use glam::DVec3;
use hoikit_core::lbs::subset::Subset;
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

fn vectors(a: &PyReadonlyArrayDyn<'_, f64>, what: &str, lead: &[usize]) -> PyResult<Vec<DVec3>> {
    let sh = a.shape();
    if sh.len() != lead.len() + 1
        || sh[lead.len()] != 3
        || sh[..lead.len()]
            .iter()
            .zip(lead)
            .any(|(s, l)| *l != 0 && s != l)
    {
        return Err(value_err(format!(
            "{what} must have shape ({}, 3), got {sh:?}",
            lead.iter()
                .map(|l| if *l == 0 {
                    "F".to_string()
                } else {
                    l.to_string()
                })
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let s = a
        .as_slice()
        .map_err(|_| value_err(format!("{what} must be C-contiguous")))?;
    if s.iter().any(|x| !x.is_finite()) {
        return Err(value_err(format!("{what} holds NaN or infinite values")));
    }
    Ok(s.chunks_exact(3)
        .map(|c| DVec3::new(c[0], c[1], c[2]))
        .collect())
}

fn out<'py>(
    py: Python<'py>,
    v: Vec<DVec3>,
    shape: Vec<usize>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    PyArray1::from_vec(py, v.iter().flat_map(|x| x.to_array()).collect()).reshape(shape)
}

type Array<'py> = Bound<'py, PyArrayDyn<f64>>;

#[pyclass(name = "Subset", module = "hoikit._native", frozen)]
pub struct PySubset {
    inner: Subset,
}

#[pymethods]
impl PySubset {
    #[new]
    #[pyo3(signature = (model, betas, ids, correctives = true))]
    fn new(
        model: &Bound<'_, PyModel>,
        betas: Vec<f32>,
        ids: Vec<u32>,
        correctives: bool,
    ) -> PyResult<Self> {
        let m = &model.get().inner;
        Ok(PySubset {
            inner: Subset::new(m, &betas, &ids, correctives).map_err(model_err)?,
        })
    }
    #[getter]
    fn num_vertices(&self) -> usize {
        self.inner.num_vertices()
    }
    /// poses (F, J, 3) axis-angle, transl (F, 3) → vertices (F, n, 3).
    fn forward<'py>(
        &self,
        py: Python<'py>,
        poses: PyReadonlyArrayDyn<'py, f64>,
        transl: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let nj = self.inner.num_joints();
        let aa = vectors(&poses, "poses", &[0, nj])?;
        let t = vectors(&transl, "transl", &[aa.len() / nj])?;
        let f = t.len();
        let v = py.detach(|| self.inner.forward_frames(&aa, &t));
        out(py, v, vec![f, self.inner.num_vertices(), 3])
    }
    /// poses (F, J, 3), ∂L/∂v (F, n, 3) → (∂L/∂poses (F, J, 3), ∂L/∂transl (F, 3)).
    fn gradient<'py>(
        &self,
        py: Python<'py>,
        poses: PyReadonlyArrayDyn<'py, f64>,
        grad: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<(Array<'py>, Array<'py>)> {
        let (nj, nv) = (self.inner.num_joints(), self.inner.num_vertices());
        let aa = vectors(&poses, "poses", &[0, nj])?;
        let f = aa.len() / nj;
        let g = vectors(&grad, "grad", &[f, nv])?;
        let (ga, gt) = py.detach(|| self.inner.gradient_frames(&aa, &g));
        Ok((out(py, ga, vec![f, nj, 3])?, out(py, gt, vec![f, 3])?))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySubset>()
}
