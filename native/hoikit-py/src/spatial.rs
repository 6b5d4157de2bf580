//! Spatial queries and interaction metrics (`hoikit_contact::spatial`, `::metrics`): argument
//! conversion only.
use super::{array, array_i32, value_err};
use hoikit_contact::metrics::{self, FootSliding, MetricsError, RigidPose};
use hoikit_contact::spatial::MeshIndex;
use numpy::{PyArray1, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::{Arc, Mutex};

type Array<'py, T> = Bound<'py, PyArrayDyn<T>>;
/// (points, triangles, barycentrics, distances) of `closest_points`.
type ClosestArrays<'py> = (Array<'py, f32>, Array<'py, i32>, Array<'py, f32>, Array<'py, f32>);

/// A C-contiguous (N, 3) array viewed as rows, without copying.
pub(crate) fn rows3<'a, T: numpy::Element>(a: &'a PyReadonlyArrayDyn<'_, T>, what: &str) -> PyResult<&'a [[T; 3]]> {
    let shape = a.shape();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(value_err(format!("{what} must have shape (N, 3), got {shape:?}")));
    }
    let s = a.as_slice().map_err(|_| value_err(format!("{what} must be a C-contiguous array")))?;
    Ok(s.as_chunks::<3>().0)
}

#[pyclass(frozen, name = "NativeMeshIndex", module = "hoikit._native")]
pub(crate) struct PyMeshIndex {
    pub(crate) inner: Arc<MeshIndex>,
}

#[pymethods]
impl PyMeshIndex {
    #[new]
    fn new(py: Python<'_>, positions: PyReadonlyArrayDyn<'_, f32>, triangles_: PyReadonlyArrayDyn<'_, u32>) -> PyResult<Self> {
        let (p, t) = (rows3(&positions, "positions")?, rows3(&triangles_, "triangles")?);
        Ok(PyMeshIndex { inner: Arc::new(py.detach(|| MeshIndex::new(p, t))) })
    }
    #[staticmethod]
    fn within_box(
        py: Python<'_>,
        positions: PyReadonlyArrayDyn<'_, f32>,
        triangles_: PyReadonlyArrayDyn<'_, u32>,
        lo: [f32; 3],
        hi: [f32; 3],
    ) -> PyResult<Self> {
        let (p, t) = (rows3(&positions, "positions")?, rows3(&triangles_, "triangles")?);
        Ok(PyMeshIndex { inner: Arc::new(py.detach(|| MeshIndex::within_box(p, t, lo, hi))) })
    }
    #[getter]
    fn num_triangles(&self) -> usize {
        self.inner.len()
    }
    #[getter]
    fn dropped_triangles(&self) -> usize {
        self.inner.dropped_triangles()
    }
    #[getter]
    fn is_closed(&self, py: Python<'_>) -> bool {
        py.detach(|| self.inner.is_closed())
    }
    #[getter]
    fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        self.inner.bounds()
    }

    /// (points (N,3), triangles (N,) −1 = none, barycentrics (N,3), distances (N,) inf = none).
    fn closest_points<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArrayDyn<'py, f32>,
        max_distance: f32,
    ) -> PyResult<ClosestArrays<'py>> {
        let q = rows3(&points, "points")?;
        let hits = py.detach(|| self.inner.closest_points(q, max_distance));
        let n = hits.len();
        let (mut pts, mut tri, mut bary, mut dist) = (Vec::with_capacity(3 * n), Vec::with_capacity(n), Vec::with_capacity(3 * n), Vec::with_capacity(n));
        for h in hits {
            match h {
                Some(c) => {
                    pts.extend(c.point);
                    tri.push(c.triangle as i32);
                    bary.extend(c.bary);
                    dist.push(c.distance);
                }
                None => {
                    pts.extend([f32::NAN; 3]);
                    tri.push(-1);
                    bary.extend([0.0; 3]);
                    dist.push(f32::INFINITY);
                }
            }
        }
        Ok((array(py, pts, vec![n, 3])?, array_i32(py, tri, vec![n])?, array(py, bary, vec![n, 3])?, array(py, dist, vec![n])?))
    }

    fn winding_numbers<'py>(&self, py: Python<'py>, points: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Array<'py, f32>> {
        let q = rows3(&points, "points")?;
        let w = py.detach(|| self.inner.winding_numbers(q));
        array(py, w, vec![q.len()])
    }

    fn signed_distances<'py>(&self, py: Python<'py>, points: PyReadonlyArrayDyn<'py, f32>, max_distance: f32) -> PyResult<Array<'py, f32>> {
        let q = rows3(&points, "points")?;
        let d = py.detach(|| self.inner.signed_distances(q, max_distance));
        array(py, d, vec![q.len()])
    }

    /// (K, 2) int32 pairs (triangle of self, triangle of other), sorted.
    fn intersecting_triangle_pairs<'py>(&self, py: Python<'py>, other: &PyMeshIndex) -> PyResult<Array<'py, i32>> {
        let pairs = py.detach(|| self.inner.intersecting_triangle_pairs(&other.inner));
        let k = pairs.len();
        array_i32(py, pairs.into_iter().flat_map(|(a, b)| [a as i32, b as i32]).collect(), vec![k, 2])
    }
}

fn metrics_err(e: MetricsError) -> PyErr {
    value_err(e.0)
}

/// (N, V, 3) frames (or one (V, 3) frame) as rows, with N and V.
fn frames3<'a>(a: &'a PyReadonlyArrayDyn<'_, f32>, what: &str) -> PyResult<(&'a [[f32; 3]], usize, usize)> {
    let (n, v) = match a.shape() {
        [n, v, 3] => (*n, *v),
        [v, 3] => (1, *v),
        shape => return Err(value_err(format!("{what} must have shape (N, V, 3) or (V, 3), got {shape:?}"))),
    };
    let s = a.as_slice().map_err(|_| value_err(format!("{what} must be a C-contiguous float32 array")))?;
    Ok((s.as_chunks::<3>().0, n, v))
}

fn poses(rotations: &Option<PyReadonlyArrayDyn<'_, f32>>, translations: &Option<PyReadonlyArrayDyn<'_, f32>>, n: usize) -> PyResult<Option<Vec<RigidPose>>> {
    let (Some(r), Some(t)) = (rotations, translations) else {
        return match rotations.is_some() || translations.is_some() {
            true => Err(value_err("give both object rotations and translations, or neither")),
            false => Ok(None),
        };
    };
    let (rs, ts) = (r.as_slice().map_err(|_| value_err("rotations must be C-contiguous float32"))?, rows3(t, "translations")?);
    if r.shape() != [n, 3, 3] || ts.len() != n {
        return Err(value_err(format!("object rotations must be ({n}, 3, 3) and translations ({n}, 3), got {:?} and {:?}", r.shape(), t.shape())));
    }
    let rows = rs.as_chunks::<3>().0;
    Ok(Some((0..n).map(|f| RigidPose { rotation: [rows[3 * f], rows[3 * f + 1], rows[3 * f + 2]], translation: ts[f] }).collect()))
}

/// Per-frame penetration of body vertices into `object`; with object poses, the vertices are
/// taken to the object's frame first. Dict of (N,) arrays: vertices, max, mean, median.
#[pyfunction]
#[pyo3(signature = (object, vertices, rotations = None, translations = None))]
fn penetration<'py>(
    py: Python<'py>,
    object: &PyMeshIndex,
    vertices: PyReadonlyArrayDyn<'py, f32>,
    rotations: Option<PyReadonlyArrayDyn<'py, f32>>,
    translations: Option<PyReadonlyArrayDyn<'py, f32>>,
) -> PyResult<Bound<'py, PyDict>> {
    let (rows, n, v) = frames3(&vertices, "vertices")?;
    let poses = poses(&rotations, &translations, n)?;
    let frames = py.detach(|| {
        (0..n)
            .map(|f| {
                let verts = &rows[f * v..(f + 1) * v];
                match &poses {
                    Some(p) => metrics::penetration(&object.inner, &verts.iter().map(|&x| p[f].to_local(x)).collect::<Vec<_>>()),
                    None => metrics::penetration(&object.inner, verts),
                }
            })
            .collect::<Vec<_>>()
    });
    let d = PyDict::new(py);
    d.set_item("vertices", PyArray1::from_vec(py, frames.iter().map(|p| p.vertices as i64).collect()))?;
    d.set_item("max", PyArray1::from_vec(py, frames.iter().map(|p| p.max).collect()))?;
    d.set_item("mean", PyArray1::from_vec(py, frames.iter().map(|p| p.mean).collect()))?;
    d.set_item("median", PyArray1::from_vec(py, frames.iter().map(|p| p.median).collect()))?;
    Ok(d)
}

#[pyfunction]
fn penetration_volume(py: Python<'_>, a: &PyMeshIndex, b: &PyMeshIndex, voxel: f32) -> PyResult<f64> {
    py.detach(|| metrics::penetration_volume(&a.inner, &b.inner, voxel)).map_err(metrics_err)
}

fn bools<'a>(a: &'a PyReadonlyArrayDyn<'_, bool>, what: &str) -> PyResult<&'a [bool]> {
    a.as_slice().map_err(|_| value_err(format!("{what} must be a C-contiguous bool array")))
}

#[pyfunction]
fn contact_ratio(ground_truth: PyReadonlyArrayDyn<'_, bool>, generated: PyReadonlyArrayDyn<'_, bool>) -> PyResult<Option<f64>> {
    metrics::contact_ratio(bools(&ground_truth, "ground_truth")?, bools(&generated, "generated")?).map_err(metrics_err)
}

/// (cc or None, grasp frames, frames without generated contact).
#[pyfunction]
fn contact_consistency(
    py: Python<'_>,
    object_vertices: PyReadonlyArrayDyn<'_, f32>,
    ground_truth: PyReadonlyArrayDyn<'_, bool>,
    generated: PyReadonlyArrayDyn<'_, bool>,
) -> PyResult<(Option<f64>, usize, usize)> {
    let (obj, gt, gen) = (rows3(&object_vertices, "object_vertices")?, bools(&ground_truth, "ground_truth")?, bools(&generated, "generated")?);
    let c = py.detach(|| metrics::contact_consistency(obj, gt, gen)).map_err(metrics_err)?;
    Ok((c.cc, c.grasp_frames, c.frames_without_contact))
}

#[pyfunction]
fn mean_position_error(py: Python<'_>, estimated: PyReadonlyArrayDyn<'_, f32>, ground_truth: PyReadonlyArrayDyn<'_, f32>) -> PyResult<Option<f64>> {
    let (e, g) = (frames3(&estimated, "estimated")?.0, frames3(&ground_truth, "ground_truth")?.0);
    if estimated.shape() != ground_truth.shape() {
        return Err(value_err(format!("estimated has shape {:?}, ground truth {:?}", estimated.shape(), ground_truth.shape())));
    }
    py.detach(|| metrics::mean_position_error(e, g)).map_err(metrics_err)
}

/// Foot-sliding accumulator; frames are pushed in chunks of (n, V, 3).
#[pyclass(frozen, name = "NativeFootSliding", module = "hoikit._native")]
struct PyFootSliding {
    inner: Mutex<FootSliding>,
}

#[pymethods]
impl PyFootSliding {
    #[new]
    fn new(threshold: f32, up_axis: usize) -> PyResult<Self> {
        Ok(PyFootSliding { inner: Mutex::new(FootSliding::new(threshold, up_axis).map_err(metrics_err)?) })
    }
    fn push(&self, py: Python<'_>, vertices: PyReadonlyArrayDyn<'_, f32>) -> PyResult<()> {
        let (rows, n, v) = frames3(&vertices, "vertices")?;
        let mut guard = self.inner.lock().map_err(|_| value_err("foot sliding state is poisoned"))?;
        let acc: &mut FootSliding = &mut guard;
        py.detach(|| (0..n).try_for_each(|f| acc.push(&rows[f * v..(f + 1) * v]))).map_err(metrics_err)
    }
    /// (sliding frames, judged frames).
    fn counts(&self) -> PyResult<(usize, usize)> {
        Ok(self.inner.lock().map_err(|_| value_err("foot sliding state is poisoned"))?.counts())
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMeshIndex>()?;
    m.add_class::<PyFootSliding>()?;
    for f in [
        wrap_pyfunction!(penetration, m)?,
        wrap_pyfunction!(penetration_volume, m)?,
        wrap_pyfunction!(contact_ratio, m)?,
        wrap_pyfunction!(contact_consistency, m)?,
        wrap_pyfunction!(mean_position_error, m)?,
    ] {
        m.add_function(f)?;
    }
    Ok(())
}
