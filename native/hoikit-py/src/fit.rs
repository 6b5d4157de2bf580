//! Body fits (`hoikit_fit::body`): argument conversion and a job object running the fit on a
//! Rust thread (progress, cancel), no algorithms here.
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use hoikit_core::BodyModel;
use hoikit_fit::{BodyFit, BodyFitOptions, FitError, JointSet, MarkerSpec, Observations, Progress};
use numpy::{PyArray1, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::{array, array_i32, value_err, PyModel};

pyo3::create_exception!(_native, FitCancelled, PyRuntimeError, "The fit was cancelled; nothing was produced.");

enum Task {
    Markers(Vec<MarkerSpec>),
    Joints(Vec<usize>),
}

/// Everything a fit needs, owned, so it can run on its own thread.
struct Input {
    model: Arc<BodyModel>,
    data: Vec<f32>,
    targets: usize,
    task: Task,
    opts: BodyFitOptions,
}

type Outcome = Result<BodyFit, FitError>;

fn run(input: &Input, progress: &Progress) -> Outcome {
    let obs = Observations::new(&input.data, input.targets)?;
    match &input.task {
        Task::Markers(specs) => hoikit_fit::fit_body(&input.model, obs, specs, &input.opts, progress),
        Task::Joints(ids) => hoikit_fit::fit_joints(&input.model, obs, ids, &input.opts, progress),
    }
}

fn run_guarded(input: &Input, progress: &Progress) -> Outcome {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(input, progress)))
        .unwrap_or_else(|_| Err(FitError::Invalid(format!("{}: internal error while fitting", input.model.name()))))
}

/// A fit running on a Rust thread: poll `progress()`, `cancel()`, then `result()`.
#[pyclass(frozen, name = "NativeFitJob", module = "hoikit._native")]
struct PyFitJob {
    progress: Arc<Progress>,
    thread: Mutex<Option<JoinHandle<Outcome>>>,
    outcome: Mutex<Option<Outcome>>,
}

impl PyFitJob {
    fn start(input: Input) -> PyResult<Self> {
        let progress = Arc::new(Progress::new());
        let p = progress.clone();
        let thread = std::thread::Builder::new()
            .name("hoikit-fit".into())
            .spawn(move || run_guarded(&input, &p))
            .map_err(|e| value_err(format!("could not start the fit thread: {e}")))?;
        Ok(PyFitJob { progress, thread: Mutex::new(Some(thread)), outcome: Mutex::new(None) })
    }

    fn wait(&self, py: Python<'_>) {
        let handle = self.thread.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(h) = handle {
            let r = py
                .detach(|| h.join())
                .unwrap_or_else(|_| Err(FitError::Invalid("internal error while fitting".into())));
            *self.outcome.lock().unwrap_or_else(|e| e.into_inner()) = Some(r);
        }
    }
}

#[pymethods]
impl PyFitJob {
    /// (done, total) units of work.
    fn progress(&self) -> (usize, usize) {
        self.progress.get()
    }
    fn cancel(&self) {
        self.progress.cancel();
    }
    fn done(&self) -> bool {
        let t = self.thread.lock().unwrap_or_else(|e| e.into_inner());
        t.as_ref().is_none_or(|h| h.is_finished())
    }
    /// Blocks until the fit ends; the result dict, or raises (ValueError, FitCancelled).
    fn result<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.wait(py);
        let guard = self.outcome.lock().unwrap_or_else(|e| e.into_inner());
        match guard.as_ref() {
            Some(Ok(fit)) => to_dict(py, fit),
            Some(Err(FitError::Cancelled)) => Err(FitCancelled::new_err("the fit was cancelled")),
            Some(Err(e)) => Err(value_err(e.to_string())),
            None => Err(value_err("the fit produced no result")),
        }
    }
}

fn to_dict<'py>(py: Python<'py>, fit: &BodyFit) -> PyResult<Bound<'py, PyDict>> {
    let (m, f) = (&fit.motion, fit.motion.frames);
    let (nj, nt) = (m.poses.len() / f.max(1) / 3, m.residuals.len() / f.max(1));
    let d = PyDict::new(py);
    d.set_item("betas", array(py, fit.betas.iter().map(|&b| b as f32).collect(), vec![fit.betas.len()])?)?;
    d.set_item("poses", array(py, m.poses.clone(), vec![f, nj, 3])?)?;
    d.set_item("transl", array(py, m.transl.clone(), vec![f, 3])?)?;
    d.set_item("expression", array(py, m.expression.clone(), vec![f, m.num_expression])?)?;
    d.set_item("residuals", array(py, m.residuals.clone(), vec![f, nt])?)?;
    d.set_item("flags", PyArray1::from_vec(py, m.flags.clone()))?;
    let pl = &fit.placements;
    let np = pl.len();
    d.set_item(
        "placement_face",
        array_i32(py, pl.iter().map(|p| p.face.map_or(-1, |x| x as i32)).collect(), vec![np])?,
    )?;
    d.set_item(
        "placement_vertices",
        array_i32(py, pl.iter().flat_map(|p| p.vertices.map(|v| v as i32)).collect(), vec![np, 3])?,
    )?;
    d.set_item("placement_bary", array(py, pl.iter().flat_map(|p| p.bary.map(|b| b as f32)).collect(), vec![np, 3])?)?;
    d.set_item("placement_vertex", array_i32(py, pl.iter().map(|p| p.vertex() as i32).collect(), vec![np])?)?;
    d.set_item("placement_offset", array(py, pl.iter().map(|p| p.offset_m as f32).collect(), vec![np])?)?;
    d.set_item("active_joints", fit.active_joints.clone())?;
    if let Some(r) = &fit.stage1 {
        let s = PyDict::new(py);
        s.set_item("frames", r.frames.clone())?;
        s.set_item("iterations", r.iterations)?;
        s.set_item("rms_start_m", r.rms_start_m)?;
        s.set_item("rms_m", r.rms_m)?;
        d.set_item("stage1", s)?;
    }
    d.set_item("stage1_seconds", fit.stage1_seconds)?;
    d.set_item("stage2_seconds", fit.stage2_seconds)?;
    Ok(d)
}

fn get<'py, T: FromPyObjectOwned<'py>>(opts: &Bound<'py, PyDict>, key: &str) -> PyResult<Option<T>> {
    match opts.get_item(key)? {
        Some(v) if !v.is_none() => {
            v.extract().map(Some).map_err(|_| value_err(format!("option '{key}' has the wrong type")))
        }
        _ => Ok(None),
    }
}

const OPTION_KEYS: &[&str] = &[
    "betas",
    "num_betas",
    "joints",
    "expression",
    "correctives",
    "stage1",
    "stage1_frames",
    "stage1_iterations",
    "fit_shape",
    "fit_placement",
    "shape_prior",
    "placement_prior",
    "segment_prior",
    "landmark_prior",
    "stage1_prior",
    "sigma",
    "prior",
    "limit",
    "temporal",
    "temporal_transl",
    "expr_prior",
    "expr_temporal",
    "chain",
    "max_iterations",
    "cold_iterations",
    "chunk_frames",
    "overlap",
    "outlier_m",
    "restart_m",
];

/// Options from a dict of the keys above (None values keep the defaults).
fn parse_options(opts: Option<&Bound<'_, PyDict>>) -> PyResult<BodyFitOptions> {
    let mut o = BodyFitOptions::default();
    let Some(d) = opts else { return Ok(o) };
    for k in d.keys() {
        let k: String = k.extract().map_err(|_| value_err("option names must be strings"))?;
        if !OPTION_KEYS.contains(&k.as_str()) {
            return Err(value_err(format!("unknown fit option '{k}'")));
        }
    }
    macro_rules! set {
        ($key:literal, $field:expr) => {
            if let Some(v) = get(d, $key)? {
                $field = v;
            }
        };
    }
    set!("betas", o.betas);
    set!("num_betas", o.num_betas);
    if let Some(js) = get::<Vec<usize>>(d, "joints")? {
        o.joints = JointSet::Only(js);
    }
    o.expression = get(d, "expression")?;
    set!("correctives", o.correctives);
    set!("stage1", o.stage1);
    set!("stage1_frames", o.subject.frames);
    set!("stage1_iterations", o.subject.iterations);
    set!("fit_shape", o.subject.fit_shape);
    set!("fit_placement", o.subject.fit_placement);
    o.subject.shape_prior = get(d, "shape_prior")?.or(o.subject.shape_prior);
    set!("placement_prior", o.subject.placement_prior);
    set!("segment_prior", o.subject.segment_prior);
    set!("landmark_prior", o.subject.landmark_prior);
    set!("stage1_prior", o.subject.pose_prior);
    let w = &mut o.track.weights;
    set!("sigma", w.sigma);
    set!("prior", w.prior);
    set!("limit", w.limit);
    set!("temporal", w.temporal);
    set!("temporal_transl", w.temporal_transl);
    set!("expr_prior", w.expr_prior);
    set!("expr_temporal", w.expr_temporal);
    set!("chain", w.chain);
    o.subject.weights = o.track.weights;
    set!("max_iterations", o.track.max_iters);
    set!("cold_iterations", o.track.cold_iters);
    o.subject.cold_iters = o.track.cold_iters;
    set!("chunk_frames", o.track.chunk_frames);
    set!("overlap", o.track.overlap);
    set!("outlier_m", o.track.outlier_m);
    set!("restart_m", o.track.restart_m);
    Ok(o)
}

fn frames_of(a: &PyReadonlyArrayDyn<'_, f32>, what: &str) -> PyResult<(Vec<f32>, usize)> {
    let sh = a.shape();
    if sh.len() != 3 || sh[2] != 3 || sh[1] == 0 {
        return Err(value_err(format!("{what} must have shape (F, M, 3) with M > 0, got {sh:?}")));
    }
    let s = a.as_slice().map_err(|_| value_err(format!("{what} must be a C-contiguous float32 array")))?;
    Ok((s.to_vec(), sh[1]))
}

/// Marker specs from parallel arrays: vertex (M,), offset (M,), face (M,) with −1 for none,
/// barycentric weights (M, 3) and segment (M,) with −1 for none.
fn specs(
    labels: Vec<String>,
    vertex: Vec<i64>,
    offset: Vec<f32>,
    face: Option<Vec<i64>>,
    bary: Option<Vec<[f32; 3]>>,
    segment: Option<Vec<i64>>,
    free: Option<Vec<bool>>,
) -> PyResult<Vec<MarkerSpec>> {
    let m = labels.len();
    let lens_ok = vertex.len() == m
        && offset.len() == m
        && face.as_ref().is_none_or(|f| f.len() == m)
        && bary.as_ref().is_none_or(|b| b.len() == m)
        && segment.as_ref().is_none_or(|s| s.len() == m)
        && free.as_ref().is_none_or(|s| s.len() == m);
    if !lens_ok {
        return Err(value_err(format!("layout arrays must all have {m} entries (one per label)")));
    }
    (0..m)
        .map(|i| {
            let v = u32::try_from(vertex[i]).map_err(|_| {
                value_err(format!("marker '{}': vertex {} is not a vertex index", labels[i], vertex[i]))
            })?;
            let f = face.as_ref().map(|f| f[i]).filter(|&f| f >= 0);
            let face = match f {
                Some(f) => Some((
                    u32::try_from(f).map_err(|_| value_err(format!("marker '{}': bad face {f}", labels[i])))?,
                    bary.as_ref().map_or([1.0, 0.0, 0.0], |b| b[i]),
                )),
                None => None,
            };
            let segment = segment.as_ref().and_then(|s| u16::try_from(s[i]).ok());
            let free = free.as_ref().is_some_and(|f| f[i]);
            Ok(MarkerSpec { label: labels[i].clone(), vertex: v, offset_m: offset[i], face, segment, free })
        })
        .collect()
}

/// Starts a body fit to markers (F, M, 3) metres in model coordinates (NaN = missing).
#[pyfunction]
#[pyo3(signature = (model, markers, labels, vertex, offset, face = None, bary = None, options = None, segment = None, free = None))]
#[allow(clippy::too_many_arguments)]
fn start_fit_body(
    model: &Bound<'_, PyModel>,
    markers: PyReadonlyArrayDyn<'_, f32>,
    labels: Vec<String>,
    vertex: Vec<i64>,
    offset: Vec<f32>,
    face: Option<Vec<i64>>,
    bary: Option<Vec<[f32; 3]>>,
    options: Option<&Bound<'_, PyDict>>,
    segment: Option<Vec<i64>>,
    free: Option<Vec<bool>>,
) -> PyResult<PyFitJob> {
    let (data, targets) = frames_of(&markers, "markers")?;
    let task = Task::Markers(specs(labels, vertex, offset, face, bary, segment, free)?);
    PyFitJob::start(Input { model: model.get().inner.clone(), data, targets, task, opts: parse_options(options)? })
}

/// Starts a fit to joint positions (F, N, 3); target i is model joint `joints[i]`.
#[pyfunction]
#[pyo3(signature = (model, targets, joints, options = None))]
fn start_fit_joints(
    model: &Bound<'_, PyModel>,
    targets: PyReadonlyArrayDyn<'_, f32>,
    joints: Vec<usize>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyFitJob> {
    let (data, n) = frames_of(&targets, "targets")?;
    PyFitJob::start(Input {
        model: model.get().inner.clone(),
        data,
        targets: n,
        task: Task::Joints(joints),
        opts: parse_options(options)?,
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("FitCancelled", m.py().get_type::<FitCancelled>())?;
    m.add_class::<PyFitJob>()?;
    m.add_function(wrap_pyfunction!(start_fit_body, m)?)?;
    m.add_function(wrap_pyfunction!(start_fit_joints, m)?)?;
    Ok(())
}
