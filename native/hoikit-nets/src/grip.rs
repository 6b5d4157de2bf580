//! GRIP's networks (official-models.md §4.1–4.3, thesis §5.4 and Appendix A): CNet
//! (`hand_net_emb`, with latent temporal consistency), RNet (`hand_net`) and ANet
//! (`arm_net_emb`, a cumulative latent over its six frames), in eval mode. Each takes the batch
//! of input vectors the official `forward` takes and returns its outputs under their names.
use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::layers::{input, leaky, spec, Layer, Layer::*, Layers};
use candle_core::{Device, Tensor, D};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Cnet,
    Rnet,
    Anet,
}

const CNET: &[(&str, Layer)] = &[
    ("dec_bn1", BatchNorm(4830)),
    ("dec_rb1", Res(4830, 2048)),
    ("dec_rb2", Res(4830 + 2048, 1024)),
    ("enc", Linear(1024, 2 * 256)),
    ("enc_bn", BatchNorm(2 * 256)),
    ("dec", Linear(256, 1024)),
    ("dec_bn", BatchNorm(1024)),
    ("dec_rb3", Res(1024, 1024)),
    ("dec_rb4", Res(1024, 2048)),
    ("dec_pose", Linear(2048, 180)),
    ("dec_dist", Linear(2048, 198)),
];

const RNET: &[(&str, Layer)] = &[
    ("dec_bn1", BatchNorm(1890)),
    ("dec_rb1", Res(1890, 1024)),
    ("dec_rb2", Res(1890 + 1024, 512)),
    ("dec_rb3", Res(512, 512)),
    ("dec_rb4", Res(512, 1024)),
    ("dec_pose", Linear(1024, 180)),
    ("dec_dist", Linear(1024, 198)),
];

const ANET: &[(&str, Layer)] = &[
    ("dec_bn1", BatchNorm(1162)),
    ("dec_rb1", Res(1162, 2048)),
    ("dec_rb2", Res(1162 + 2048, 1024)),
    ("enc", Linear(1024, 6 * 64)),
    ("enc_bn", BatchNorm(6 * 64)),
    ("dec", Linear(64, 1024)),
    ("dec_bn", BatchNorm(1024)),
    ("dec_rb3", Res(1024, 1024)),
    ("dec_rb4", Res(1024, 2048)),
    ("dec_pose", Linear(2048, 24)),
    ("dec_xyz", Linear(2048, 594)),
    ("dec_dist", Linear(2048, 198)),
];

impl Kind {
    pub fn parse(name: &str) -> Option<Kind> {
        match name {
            "grip_cnet" => Some(Kind::Cnet),
            "grip_rnet" => Some(Kind::Rnet),
            "grip_anet" => Some(Kind::Anet),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Kind::Cnet => "grip_cnet",
            Kind::Rnet => "grip_rnet",
            Kind::Anet => "grip_anet",
        }
    }
    /// What the thesis calls it, for messages.
    pub fn title(self) -> &'static str {
        match self {
            Kind::Cnet => "GRIP CNet",
            Kind::Rnet => "GRIP RNet",
            Kind::Anet => "GRIP ANet",
        }
    }
    fn table(self) -> &'static [(&'static str, Layer)] {
        match self {
            Kind::Cnet => CNET,
            Kind::Rnet => RNET,
            Kind::Anet => ANET,
        }
    }
    pub fn input_size(self) -> usize {
        match self.table()[0].1 {
            BatchNorm(n) => n,
            _ => unreachable!("every GRIP network starts with its input batch norm"),
        }
    }
    /// Output frames per input row: CNet 2, RNet 1, ANet 6.
    pub fn frames(self) -> usize {
        match self {
            Kind::Cnet => 2,
            Kind::Rnet => 1,
            Kind::Anet => 6,
        }
    }
    pub fn spec(self) -> Vec<(String, Vec<usize>)> {
        spec(self.table())
    }
}

pub struct Net {
    pub kind: Kind,
    layers: Layers,
    device: Device,
}

/// One output: its official name, shape and values (C order).
pub type Output = (&'static str, Vec<usize>, Vec<f32>);

impl Net {
    /// Fails with the keys that do not match, and which GRIP network the file holds if it is another.
    pub fn load(kind: Kind, ck: &Checkpoint, device: &Device) -> Result<Net, CheckpointError> {
        let layers = Layers::load(ck, kind.table(), kind.title(), device).map_err(|mut e| {
            if let Some(other) = [Kind::Cnet, Kind::Rnet, Kind::Anet].into_iter().find(|k| ck.check(&k.spec(), k.title()).is_ok()) {
                e.message = format!("it holds a {} (load it as {}), not a {}", other.title(), other.name(), kind.title());
            }
            e
        })?;
        Ok(Net { kind, layers, device: device.clone() })
    }

    /// The official outputs of this network.
    pub fn outputs(&self) -> &'static [&'static str] {
        match self.kind {
            Kind::Anet => &["pose", "int_field", "xyz"],
            Kind::Cnet | Kind::Rnet => &["pose", "int_field"],
        }
    }

    /// `x`: rows of `input_size` values. Returns the outputs named in `only` (all when None):
    /// `pose`, `int_field` (and ANet's `xyz`), with `frames()` output rows per input row.
    pub fn forward(&self, x: &[f32], only: Option<&[String]>) -> candle_core::Result<Vec<Output>> {
        let x = input(x, self.kind.input_size(), &self.device)?;
        let h = self.trunk(&x)?;
        let l = &self.layers;
        let wanted = |name: &str| only.is_none_or(|o| o.iter().any(|x| x == name));
        let mut out = Vec::new();
        for &name in self.outputs().iter().filter(|n| wanted(n)) {
            let t = match name {
                "pose" => l.linear("dec_pose").forward(&h)?,
                "int_field" => candle_nn::ops::sigmoid(&l.linear("dec_dist").forward(&h)?)?,
                _ => l.linear("dec_xyz").forward(&h)?,
            };
            out.push((name, t.dims().to_vec(), t.flatten_all()?.to_vec1::<f32>()?));
        }
        Ok(out)
    }

    /// Everything before the heads: (rows · frames, width of the last ResBlock).
    fn trunk(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let l = &self.layers;
        let x0 = l.bn("dec_bn1").forward(x)?;
        let h = l.res("dec_rb1").forward(&x0)?; // dropout: identity at inference
        let h = l.res("dec_rb2").forward(&Tensor::cat(&[&x0, &h], 1)?)?;
        let h = match self.kind {
            Kind::Rnet => l.res("dec_rb3").forward(&h)?,
            Kind::Cnet | Kind::Anet => {
                let e = leaky(&l.bn("enc_bn").forward(&l.linear("enc").forward(&h)?)?)?;
                let frames = self.kind.frames();
                let e = e.reshape((e.dim(0)?, frames, ()))?;
                let e = temporal(&e, self.kind)?;
                let e = e.reshape((e.dim(0)? * frames, ()))?;
                let d = leaky(&l.bn("dec_bn").forward(&l.linear("dec").forward(&e)?)?)?;
                l.res("dec_rb3").forward(&d)?
            }
        };
        l.res("dec_rb4").forward(&h)
    }
}

/// The latent's consistency over frames (batch, frames, dim): CNet adds the first frame's code
/// to the later ones (`e_t += e_0`), ANet accumulates (`e_t += Σ_{k<t} e_k`).
fn temporal(e: &Tensor, kind: Kind) -> candle_core::Result<Tensor> {
    match kind {
        Kind::Cnet => {
            let first = e.narrow(1, 0, 1)?;
            let rest = e.narrow(1, 1, e.dim(1)? - 1)?.broadcast_add(&first)?;
            Tensor::cat(&[&first, &rest], 1)
        }
        Kind::Anet => e.cumsum(D::Minus2),
        Kind::Rnet => Ok(e.clone()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(kind: Kind) -> (usize, usize) {
        let s = kind.spec();
        let params = s.iter().filter(|(k, _)| !k.ends_with("running_mean") && !k.ends_with("running_var") && !k.ends_with("num_batches_tracked"));
        (s.len(), params.map(|(_, sh)| sh.iter().product::<usize>()).sum())
    }

    #[test]
    fn specs_match_the_reference_counts() {
        // official-models.md Appendix A: tensors and trainable parameters
        assert_eq!(count(Kind::Cnet), (85, 25_728_310));
        assert_eq!(count(Kind::Rnet), (71, 6_636_094));
        assert_eq!(count(Kind::Anet), (87, 13_144_260));
        assert_eq!((Kind::Cnet.input_size(), Kind::Rnet.input_size(), Kind::Anet.input_size()), (4830, 1890, 1162));
    }
}
