//! The thesis' networks in eval mode (official-models.md §2–4 and Appendix A): GRIP's CNet
//! (`hand_net_emb`, latent temporal consistency), RNet (`hand_net`) and ANet (`arm_net_emb`, a
//! cumulative latent over six frames); GrabNet's CoarseNet (its decoder) and RefineNet (one
//! refinement step); GOAL's GNet (its decoder) and MNet. Each runs one of the official module's
//! methods on batches of its inputs and returns the outputs under their names.
use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::layers::{input, leaky, spec, Layer, Layer::*, Layers};
use candle_core::{Device, Tensor, D};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Cnet,
    Rnet,
    Anet,
    CoarseNet,
    RefineNet,
    Gnet,
    Mnet,
}

pub const KINDS: [Kind; 7] = [Kind::Cnet, Kind::Rnet, Kind::Anet, Kind::CoarseNet, Kind::RefineNet, Kind::Gnet, Kind::Mnet];

/// GrabNet's hand pose: 16 joints (global orientation, then 15 finger joints) in column 6D.
const GRABNET_POSE: usize = 96;
const GRABNET_LATENT: usize = 16;
const BPS: usize = 4096;
const MANO_VERTICES: usize = 778;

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

const COARSENET: &[(&str, Layer)] = &[
    ("enc_bn0", BatchNorm(BPS)), // declared, never used: its keys are in the checkpoints
    ("enc_bn1", BatchNorm(BPS + 12)),
    ("enc_rb1", Res(BPS + 12, 512)),
    ("enc_rb2", Res(BPS + 12 + 512, 512)),
    ("enc_mu", Linear(512, GRABNET_LATENT)),
    ("enc_var", Linear(512, GRABNET_LATENT)),
    ("dec_bn1", BatchNorm(BPS)),
    ("dec_rb1", Res(GRABNET_LATENT + BPS, 512)),
    ("dec_rb2", Res(GRABNET_LATENT + BPS + 512, 512)),
    ("dec_pose", Linear(512, GRABNET_POSE)),
    ("dec_trans", Linear(512, 3)),
];

const REFINENET: &[(&str, Layer)] = &[
    ("bn1", BatchNorm(MANO_VERTICES)),
    ("rb1", Res(MANO_VERTICES + GRABNET_POSE + 3, 512)),
    ("rb2", Res(512 + MANO_VERTICES + GRABNET_POSE + 3, 512)),
    ("rb3", Res(512 + MANO_VERTICES + GRABNET_POSE + 3, 512)),
    ("out_p", Linear(512, GRABNET_POSE)),
    ("out_t", Linear(512, 3)),
];

const GNET: &[(&str, Layer)] = &[
    ("enc_bn1", BatchNorm(3770)),
    ("enc_rb1", Res(3770, 256)),
    ("enc_rb2", Res(3770 + 256, 256)),
    ("enc_rb3", Res(256, 256)),
    ("enc_mu", Linear(256, 16)),
    ("enc_var", Linear(256, 16)),
    ("dec_bn1", BatchNorm(1053)),
    ("dec_rb1", Res(1053, 256)),
    ("dec_rb2", Res(1053 + 256, 256)),
    ("dec_rb3", Res(256, 256)),
    ("dec_pose", Linear(256, 330)),
    ("dec_trans", Linear(256, 3)),
    ("dec_dist", Linear(256, 297)),
    ("dec_gaze", Linear(256, 3)),
];

const MNET: &[(&str, Layer)] = &[
    ("dec_bn1", BatchNorm(7543)),
    ("dec_rb1", Res(7543, 2048)),
    ("dec_rb2", Res(7543 + 2048, 1024)),
    ("dec_rb3", Res(1024, 1024)),
    ("dec_rb4", Res(1024, 2048)),
    ("dec_pose", Linear(2048, 3300)),
    ("dec_trans", Linear(2048, 30)),
    ("dec_xyz", Linear(2048, 12000)),
    ("dec_dist", Linear(2048, 2970)),
];

impl Kind {
    pub fn parse(name: &str) -> Option<Kind> {
        KINDS.into_iter().find(|k| k.name() == name)
    }
    pub fn name(self) -> &'static str {
        match self {
            Kind::Cnet => "grip_cnet",
            Kind::Rnet => "grip_rnet",
            Kind::Anet => "grip_anet",
            Kind::CoarseNet => "grabnet_coarsenet",
            Kind::RefineNet => "grabnet_refinenet",
            Kind::Gnet => "goal_gnet",
            Kind::Mnet => "goal_mnet",
        }
    }
    /// What the thesis calls it, for messages.
    pub fn title(self) -> &'static str {
        match self {
            Kind::Cnet => "GRIP CNet",
            Kind::Rnet => "GRIP RNet",
            Kind::Anet => "GRIP ANet",
            Kind::CoarseNet => "GrabNet CoarseNet",
            Kind::RefineNet => "GrabNet RefineNet",
            Kind::Gnet => "GOAL GNet",
            Kind::Mnet => "GOAL MNet",
        }
    }
    fn table(self) -> &'static [(&'static str, Layer)] {
        match self {
            Kind::Cnet => CNET,
            Kind::Rnet => RNET,
            Kind::Anet => ANET,
            Kind::CoarseNet => COARSENET,
            Kind::RefineNet => REFINENET,
            Kind::Gnet => GNET,
            Kind::Mnet => MNET,
        }
    }
    /// Keys a checkpoint may carry besides the network's: RefineNet's trainer saved its MANO
    /// layer along (official-models.md §2.2).
    fn ignored(self) -> &'static [&'static str] {
        if self == Kind::RefineNet { &["rhm_train."] } else { &[] }
    }
    /// The method the network runs and the widths of its inputs.
    pub fn method(self) -> (&'static str, &'static [usize]) {
        match self {
            Kind::Cnet => ("forward", &[4830]),
            Kind::Rnet => ("forward", &[1890]),
            Kind::Anet => ("forward", &[1162]),
            Kind::CoarseNet => ("decode", &[GRABNET_LATENT, BPS]),
            Kind::RefineNet => ("refine_step", &[MANO_VERTICES, 15 * 9, 9, 3]),
            Kind::Gnet => ("decode", &[1053]),
            Kind::Mnet => ("forward", &[7543]),
        }
    }
    /// The width of the first input.
    pub fn input_size(self) -> usize {
        self.method().1[0]
    }
    /// Output frames per input row: CNet 2, ANet 6, the others 1.
    pub fn frames(self) -> usize {
        match self {
            Kind::Cnet => 2,
            Kind::Anet => 6,
            _ => 1,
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
        let layers = Layers::load(ck, kind.table(), kind.title(), kind.ignored(), device).map_err(|mut e| {
            if let Some(other) = KINDS.into_iter().find(|k| ck.check(&k.spec(), k.title(), k.ignored()).is_ok()) {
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
            Kind::CoarseNet | Kind::RefineNet => &["pose_6d", "trans"],
            Kind::Gnet => &["pose", "trans", "dist", "gaze"],
            Kind::Mnet => &["pose", "trans", "xyz", "rh2last"],
        }
    }

    /// The network's method (`Kind::method`) on `inputs` (rows of each input's width, C order).
    pub fn call(&self, inputs: &[&[f32]], only: Option<&[String]>) -> candle_core::Result<Vec<Output>> {
        let l = &self.layers;
        let widths = self.kind.method().1;
        let t: Vec<Tensor> = inputs.iter().zip(widths).map(|(x, &w)| input(x, w, &self.device)).collect::<candle_core::Result<_>>()?;
        let named = |heads: &[(&'static str, &str)], h: &Tensor| -> candle_core::Result<Vec<(&'static str, Tensor)>> {
            heads.iter().map(|&(name, layer)| Ok((name, l.linear(layer).forward(h)?))).collect()
        };
        let out = match self.kind {
            Kind::Cnet | Kind::Rnet | Kind::Anet => return self.forward(inputs[0], only),
            Kind::CoarseNet => {
                let x0 = Tensor::cat(&[&t[0], &l.bn("dec_bn1").forward(&t[1])?], 1)?; // z first
                let h = l.res("dec_rb1").forward(&x0)?;
                let h = l.res("dec_rb2").forward(&Tensor::cat(&[&x0, &h], 1)?)?;
                named(&[("pose_6d", "dec_pose"), ("trans", "dec_trans")], &h)?
            }
            Kind::RefineNet => {
                let pose = input(&refine_pose(inputs[2], inputs[1]), GRABNET_POSE, &self.device)?;
                let x0 = Tensor::cat(&[&l.bn("bn1").forward(&t[0])?, &pose, &t[3]], 1)?;
                let h = l.res("rb1").forward(&x0)?;
                let h = l.res("rb2").forward(&Tensor::cat(&[&h, &x0], 1)?)?; // hidden first, then the input
                let h = l.res("rb3").forward(&Tensor::cat(&[&h, &x0], 1)?)?;
                vec![("pose_6d", (pose + l.linear("out_p").forward(&h)?)?), ("trans", (&t[3] + l.linear("out_t").forward(&h)?)?)]
            }
            Kind::Gnet => {
                let x0 = l.bn("dec_bn1").forward(&t[0])?;
                let h = l.res("dec_rb1").forward(&x0)?;
                let h = l.res("dec_rb2").forward(&Tensor::cat(&[&x0, &h], 1)?)?;
                let h = l.res("dec_rb3").forward(&h)?;
                named(&[("pose", "dec_pose"), ("trans", "dec_trans"), ("dist", "dec_dist"), ("gaze", "dec_gaze")], &h)?
            }
            Kind::Mnet => {
                let x0 = l.bn("dec_bn1").forward(&t[0])?;
                let h = l.res("dec_rb1").forward(&x0)?;
                let h = l.res("dec_rb2").forward(&Tensor::cat(&[&x0, &h], 1)?)?;
                let h = l.res("dec_rb4").forward(&l.res("dec_rb3").forward(&h)?)?;
                named(&[("pose", "dec_pose"), ("trans", "dec_trans"), ("xyz", "dec_xyz"), ("rh2last", "dec_dist")], &h)?
            }
        };
        let wanted = |name: &str| only.is_none_or(|o| o.iter().any(|x| x == name));
        out.into_iter().filter(|(n, _)| wanted(n)).map(|(n, t)| Ok((n, t.dims().to_vec(), t.flatten_all()?.to_vec1::<f32>()?))).collect()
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
            Kind::Cnet | Kind::Anet => {
                let e = leaky(&l.bn("enc_bn").forward(&l.linear("enc").forward(&h)?)?)?;
                let frames = self.kind.frames();
                let e = e.reshape((e.dim(0)?, frames, ()))?;
                let e = temporal(&e, self.kind)?;
                let e = e.reshape((e.dim(0)? * frames, ()))?;
                let d = leaky(&l.bn("dec_bn").forward(&l.linear("dec").forward(&e)?)?)?;
                l.res("dec_rb3").forward(&d)?
            }
            _ => l.res("dec_rb3").forward(&h)?,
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
        _ => Ok(e.clone()),
    }
}

/// RefineNet's pose input: the global orientation, then the 15 finger joints, each as its first
/// two columns flattened row-major (GrabNet's column 6D), per row.
fn refine_pose(global_orient: &[f32], fingers: &[f32]) -> Vec<f32> {
    let columns = |m: &[f32]| [m[0], m[1], m[3], m[4], m[6], m[7]];
    global_orient
        .chunks_exact(9)
        .zip(fingers.chunks_exact(15 * 9))
        .flat_map(|(g, f)| std::iter::once(g).chain(f.chunks_exact(9)).flat_map(columns).collect::<Vec<f32>>())
        .collect()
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
        assert_eq!(count(Kind::CoarseNet), (87, 14_039_707));
        assert_eq!(count(Kind::RefineNet), (57, 3_261_047));
        assert_eq!(count(Kind::Gnet), (114, 5_915_975));
        assert_eq!(count(Kind::Mnet), (75, 71_388_266));
    }
}
