//! Full-pose assembly with the semantics of smplx `SMPLX.forward` and `MANO.forward`
//! (official-models.md §7.2, §7.4): parts are concatenated in joint order, PCA hand coefficients
//! are expanded with the first k components, and the hand mean is added unless `flat_hand_mean`.
use crate::error::{ModelError, Result};
use crate::lbs::Coeffs;
use crate::model::{BodyModel, HandPca, ModelKind};

#[derive(Clone, Copy, Debug)]
pub struct HandOptions {
    pub use_pca: bool,
    pub num_pca_comps: usize,
    pub flat_hand_mean: bool,
}

impl Default for HandOptions {
    fn default() -> Self {
        HandOptions { use_pca: true, num_pca_comps: 6, flat_hand_mean: false }
    }
}

/// SMPL-X parts; absent parts are zero. Widths: 3, 63, 3, 3, 3, k or 45, k or 45.
pub struct SmplxParts<'a> {
    pub global_orient: Coeffs<'a>,
    pub body_pose: Coeffs<'a>,
    pub jaw_pose: Coeffs<'a>,
    pub leye_pose: Coeffs<'a>,
    pub reye_pose: Coeffs<'a>,
    pub left_hand_pose: Coeffs<'a>,
    pub right_hand_pose: Coeffs<'a>,
}

/// Returns N × 55 × 3 axis-angle values.
pub fn smplx_full_pose(model: &BodyModel, n: usize, p: &SmplxParts, opts: HandOptions) -> Result<Vec<f32>> {
    if model.kind != ModelKind::SmplX && model.num_joints() != 55 {
        return Err(ModelError::invalid(model.name(), "SMPL-X pose parts given for a model without the 55 SMPL-X joints"));
    }
    let hands = [("left_hand_pose", p.left_hand_pose, &model.hand_left), ("right_hand_pose", p.right_hand_pose, &model.hand_right)];
    let body = [("global_orient", p.global_orient, 3), ("body_pose", p.body_pose, 63), ("jaw_pose", p.jaw_pose, 3), ("leye_pose", p.leye_pose, 3), ("reye_pose", p.reye_pose, 3)];
    assemble(model, n, &body, &hands, opts, 165)
}

/// MANO: returns N × 16 × 3. `num_pca_comps == 45` turns PCA off, as the MANO layer does.
pub fn mano_full_pose(model: &BodyModel, n: usize, global: Coeffs, hand: Coeffs, mut opts: HandOptions) -> Result<Vec<f32>> {
    if model.kind != ModelKind::Mano {
        return Err(ModelError::invalid(model.name(), "MANO pose given for a model that is not MANO"));
    }
    if opts.num_pca_comps == 45 {
        opts.use_pca = false;
    }
    let pca = if model.hand_right.is_some() { &model.hand_right } else { &model.hand_left };
    assemble(model, n, &[("global_orient", global, 3)], &[("hand_pose", hand, pca)], opts, 48)
}

fn assemble(
    model: &BodyModel,
    n: usize,
    body: &[(&str, Coeffs, usize)],
    hands: &[(&str, Coeffs, &Option<HandPca>)],
    opts: HandOptions,
    total: usize,
) -> Result<Vec<f32>> {
    let bad = |m: String| ModelError::invalid(model.name(), m);
    let mut out = vec![0f32; n * total];
    let mut col = 0;
    for &(name, c, w) in body {
        check_width(name, c, w, n).map_err(bad)?;
        copy_part(&mut out, total, col, c, n, w);
        col += w;
    }
    for &(name, c, pca) in hands {
        let pca = pca.as_ref().ok_or_else(|| bad(format!("{name}: the model has no hand PCA data (hands_components/hands_mean)")))?;
        let k = if opts.use_pca { opts.num_pca_comps } else { 45 };
        if opts.use_pca && !(1..=45).contains(&k) {
            return Err(bad(format!("num_pca_comps must be 1..45, got {k}")));
        }
        check_width(name, c, k, n).map_err(bad)?;
        for f in 0..n {
            let dst = &mut out[f * total + col..f * total + col + 45];
            expand_hand(dst, frame_of(c, f), pca, opts, k);
        }
        col += 45;
    }
    Ok(out)
}

fn check_width(name: &str, c: Coeffs, w: usize, n: usize) -> std::result::Result<(), String> {
    let (len, per) = match c {
        Coeffs::None => return Ok(()),
        Coeffs::Shared(d) => (d.len(), w),
        Coeffs::PerFrame { data, width } => (width, data.len() / width.max(1)),
    };
    if len != w || (matches!(c, Coeffs::PerFrame { .. }) && per != n) {
        return Err(format!("{name} must have {w} values per frame for {n} frames"));
    }
    Ok(())
}

fn frame_of<'a>(c: Coeffs<'a>, f: usize) -> &'a [f32] {
    match c {
        Coeffs::None => &[],
        Coeffs::Shared(d) => d,
        Coeffs::PerFrame { data, width } => &data[f * width..(f + 1) * width],
    }
}

fn copy_part(out: &mut [f32], total: usize, col: usize, c: Coeffs, n: usize, w: usize) {
    for f in 0..n {
        let src = frame_of(c, f);
        if !src.is_empty() {
            out[f * total + col..f * total + col + w].copy_from_slice(src);
        }
    }
}

fn expand_hand(dst: &mut [f32], coeffs: &[f32], pca: &HandPca, opts: HandOptions, k: usize) {
    if opts.use_pca {
        for (ci, &c) in coeffs.iter().enumerate().take(k) {
            let comp = &pca.components[ci * 45..(ci + 1) * 45];
            dst.iter_mut().zip(comp).for_each(|(d, x)| *d += c * x);
        }
    } else if !coeffs.is_empty() {
        dst.copy_from_slice(coeffs);
    }
    if !opts.flat_hand_mean {
        dst.iter_mut().zip(&pca.mean).for_each(|(d, m)| *d += m);
    }
}
