//! The layers the thesis' networks share (official-models.md §1.2–1.3), at inference: Linear,
//! BatchNorm1d with running statistics (eps 1e-5), LeakyReLU 0.2, dropout as identity, and the
//! ResBlock (hidden width always 256; a projection `fc3` only when the widths differ).
//! A network is a table of named layers: the same table gives the checkpoint's keys and shapes
//! and builds the layers from it.
use crate::checkpoint::{Checkpoint, CheckpointError, Data};
use candle_core::{DType, Device, Tensor};
use std::collections::HashMap;

const BN_EPS: f64 = 1e-5;
const LEAKY_SLOPE: f64 = 0.2;
/// `ResBlock(Fin, Fout)` is always called without `n_neurons`, so its hidden width is 256.
const RES_HIDDEN: usize = 256;

/// One named layer of a network's table.
#[derive(Debug, Clone, Copy)]
pub enum Layer {
    Linear(usize, usize),
    BatchNorm(usize),
    Res(usize, usize),
}

/// The checkpoint keys and shapes of `table`, in registration (= state dict) order.
pub fn spec(table: &[(&str, Layer)]) -> Vec<(String, Vec<usize>)> {
    let mut out = Vec::new();
    for &(name, layer) in table {
        push_spec(&mut out, name, layer);
    }
    out
}

fn push_spec(out: &mut Vec<(String, Vec<usize>)>, name: &str, layer: Layer) {
    match layer {
        Layer::Linear(fin, fout) => {
            out.push((format!("{name}.weight"), vec![fout, fin]));
            out.push((format!("{name}.bias"), vec![fout]));
        }
        Layer::BatchNorm(n) => {
            for p in ["weight", "bias", "running_mean", "running_var"] {
                out.push((format!("{name}.{p}"), vec![n]));
            }
            out.push((format!("{name}.num_batches_tracked"), vec![]));
        }
        Layer::Res(fin, fout) => {
            push_spec(out, &format!("{name}.fc1"), Layer::Linear(fin, RES_HIDDEN));
            push_spec(out, &format!("{name}.bn1"), Layer::BatchNorm(RES_HIDDEN));
            push_spec(out, &format!("{name}.fc2"), Layer::Linear(RES_HIDDEN, fout));
            push_spec(out, &format!("{name}.bn2"), Layer::BatchNorm(fout));
            if fin != fout {
                push_spec(out, &format!("{name}.fc3"), Layer::Linear(fin, fout));
            }
        }
    }
}

pub struct Linear {
    /// (in, out): the weight transposed once, so a forward pass is one matmul.
    wt: Tensor,
    b: Tensor,
}

/// Eval-mode batch norm folded into a per-feature scale and shift.
pub struct BatchNorm {
    scale: Tensor,
    shift: Tensor,
}

pub struct ResBlock {
    fc1: Linear,
    bn1: BatchNorm,
    fc2: Linear,
    bn2: BatchNorm,
    fc3: Option<Linear>,
}

pub enum Built {
    Linear(Linear),
    BatchNorm(BatchNorm),
    Res(ResBlock),
}

type R<T> = candle_core::Result<T>;

pub fn leaky(x: &Tensor) -> R<Tensor> {
    candle_nn::ops::leaky_relu(x, LEAKY_SLOPE)
}

impl Linear {
    pub fn forward(&self, x: &Tensor) -> R<Tensor> {
        x.matmul(&self.wt)?.broadcast_add(&self.b)
    }
}

impl BatchNorm {
    pub fn forward(&self, x: &Tensor) -> R<Tensor> {
        x.broadcast_mul(&self.scale)?.broadcast_add(&self.shift)
    }
}

impl ResBlock {
    pub fn forward(&self, x: &Tensor) -> R<Tensor> {
        let skip = match &self.fc3 {
            Some(fc3) => leaky(&fc3.forward(x)?)?, // the projection has its own activation
            None => x.clone(),
        };
        let h = leaky(&self.bn1.forward(&self.fc1.forward(x)?)?)?;
        let h = self.bn2.forward(&self.fc2.forward(&h)?)?;
        leaky(&(skip + h)?)
    }
}

/// A network's layers by name, built from a checkpoint that passed [`Checkpoint::check`].
pub struct Layers {
    built: HashMap<String, Built>,
}

impl Layers {
    pub fn load(ck: &Checkpoint, table: &[(&str, Layer)], network: &str, ignored: &[&str], device: &Device) -> Result<Layers, CheckpointError> {
        ck.check(&spec(table), network, ignored)?;
        let fail = |e: candle_core::Error| CheckpointError { path: ck.path.clone(), message: format!("cannot build {network}: {e}") };
        let mut built = HashMap::new();
        for &(name, layer) in table {
            built.insert(name.to_string(), build(ck, name, layer, device).map_err(fail)?);
        }
        Ok(Layers { built })
    }

    pub fn linear(&self, name: &str) -> &Linear {
        match &self.built[name] {
            Built::Linear(l) => l,
            _ => unreachable!("{name} is not a Linear in its table"),
        }
    }
    pub fn bn(&self, name: &str) -> &BatchNorm {
        match &self.built[name] {
            Built::BatchNorm(b) => b,
            _ => unreachable!("{name} is not a BatchNorm in its table"),
        }
    }
    pub fn res(&self, name: &str) -> &ResBlock {
        match &self.built[name] {
            Built::Res(r) => r,
            _ => unreachable!("{name} is not a ResBlock in its table"),
        }
    }
}

fn values(ck: &Checkpoint, key: &str) -> Vec<f32> {
    // present and shaped as the spec says: `check` ran first
    match &ck.get(key).expect("checked").data {
        Data::F32(v) => v.clone(),
        Data::I64(v) => v.iter().map(|&x| x as f32).collect(),
    }
}

fn build(ck: &Checkpoint, name: &str, layer: Layer, device: &Device) -> R<Built> {
    Ok(match layer {
        Layer::Linear(fin, fout) => Built::Linear(linear(ck, name, fin, fout, device)?),
        Layer::BatchNorm(n) => Built::BatchNorm(batch_norm(ck, name, n, device)?),
        Layer::Res(fin, fout) => Built::Res(ResBlock {
            fc1: linear(ck, &format!("{name}.fc1"), fin, RES_HIDDEN, device)?,
            bn1: batch_norm(ck, &format!("{name}.bn1"), RES_HIDDEN, device)?,
            fc2: linear(ck, &format!("{name}.fc2"), RES_HIDDEN, fout, device)?,
            bn2: batch_norm(ck, &format!("{name}.bn2"), fout, device)?,
            fc3: if fin != fout { Some(linear(ck, &format!("{name}.fc3"), fin, fout, device)?) } else { None },
        }),
    })
}

fn linear(ck: &Checkpoint, name: &str, fin: usize, fout: usize, device: &Device) -> R<Linear> {
    let w = Tensor::from_vec(values(ck, &format!("{name}.weight")), (fout, fin), device)?;
    let b = Tensor::from_vec(values(ck, &format!("{name}.bias")), fout, device)?;
    Ok(Linear { wt: w.t()?.contiguous()?, b })
}

fn batch_norm(ck: &Checkpoint, name: &str, n: usize, device: &Device) -> R<BatchNorm> {
    let get = |p: &str| values(ck, &format!("{name}.{p}"));
    let (w, b, mean, var) = (get("weight"), get("bias"), get("running_mean"), get("running_var"));
    // in f64, as PyTorch's eval formula (x − mean)/sqrt(var + eps)·w + b, then folded
    let scale: Vec<f32> = (0..n).map(|i| (f64::from(w[i]) / (f64::from(var[i]) + BN_EPS).sqrt()) as f32).collect();
    let shift: Vec<f32> = (0..n).map(|i| (f64::from(b[i]) - f64::from(mean[i]) * f64::from(scale[i])) as f32).collect();
    Ok(BatchNorm { scale: Tensor::from_vec(scale, n, device)?, shift: Tensor::from_vec(shift, n, device)? })
}

/// `x` (rows × width, C order) as a tensor on `device`.
pub fn input(x: &[f32], width: usize, device: &Device) -> R<Tensor> {
    Tensor::from_slice(x, (x.len() / width, width), device)?.to_dtype(DType::F32)
}
