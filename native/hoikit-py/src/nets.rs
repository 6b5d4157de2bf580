//! The thesis' networks (`hoikit_nets`): loading and one forward pass, argument conversion only.
use super::array;
use hoikit_nets::grip::{Kind, Net};
use hoikit_nets::Checkpoint;
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

pyo3::create_exception!(_native, CheckpointError, PyValueError, "A checkpoint is missing, malformed, or not the network's.");

#[pyclass(name = "Net", module = "hoikit._native", frozen)]
pub struct PyNet {
    inner: Net,
}

#[pymethods]
impl PyNet {
    #[getter]
    fn kind(&self) -> &'static str {
        self.inner.kind.name()
    }
    #[getter]
    fn input_size(&self) -> usize {
        self.inner.kind.input_size()
    }
    /// x: (B, input_size) float32 → {name: (rows, width) float32}.
    fn forward<'py>(&self, py: Python<'py>, x: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyDict>> {
        let width = self.inner.kind.input_size();
        let sh = x.shape().to_vec();
        if sh.len() != 2 || sh[1] != width {
            return Err(PyValueError::new_err(format!("{}: the input must have shape (B, {width}), got {sh:?}", self.inner.kind.title())));
        }
        let x = x.as_slice().map_err(|_| PyValueError::new_err("the input must be C-contiguous"))?.to_vec();
        let out = py.detach(|| self.inner.forward(&x)).map_err(|e| PyValueError::new_err(format!("{}: {e}", self.inner.kind.title())))?;
        let d = PyDict::new(py);
        for (name, shape, values) in out {
            d.set_item(name, array(py, values, shape)?)?;
        }
        Ok(d)
    }
}

/// Loads `kind` (grip_cnet, grip_rnet, grip_anet) from a checkpoint (.pt or .safetensors).
#[pyfunction]
fn nets_load(py: Python<'_>, kind: &str, path: PathBuf) -> PyResult<PyNet> {
    let k = Kind::parse(kind).ok_or_else(|| PyValueError::new_err(format!("unknown network '{kind}' (grip_cnet, grip_rnet, grip_anet)")))?;
    let net = py
        .detach(|| Checkpoint::open(&path).and_then(|ck| Net::load(k, &ck, &candle_core_device())))
        .map_err(|e| CheckpointError::new_err(e.to_string()))?;
    Ok(PyNet { inner: net })
}

fn candle_core_device() -> hoikit_nets::Device {
    hoikit_nets::Device::Cpu
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("CheckpointError", m.py().get_type::<CheckpointError>())?;
    m.add_class::<PyNet>()?;
    m.add_function(wrap_pyfunction!(nets_load, m)?)
}
