//! AMASS-style motion `.npz` files (SMPL-H with 52 joints or SMPL-X with 55), read into the
//! SMPL-X joint order. Keys: `poses` (N×156 or N×165 axis-angle), `trans` (N×3), `betas` (any
//! length), `gender` (str or bytes), the frame rate under any of [`RATE_KEYS`], and optionally
//! `surface_model_type`. Every failure names the file and the key.
use crate::error::{ModelError, Result};
use crate::pickle::{NpzValues, Value};
use std::path::Path;

/// Frame-rate key spellings: AMASS SMPL-H, AMASS SMPL-X, other exporters.
pub const RATE_KEYS: [&str; 3] = ["mocap_framerate", "mocap_frame_rate", "fps"];

const SMPLH_WIDTH: usize = 52 * 3;
const SMPLX_WIDTH: usize = 55 * 3;

#[derive(Debug, Clone)]
pub struct AmassSequence {
    /// N × 55 × 3 axis-angle in SMPL-X joint order.
    pub full_pose: Vec<f32>,
    /// N × 3 metres.
    pub trans: Vec<f32>,
    pub betas: Vec<f32>,
    /// Frames per second.
    pub rate: f64,
    pub gender: String,
    /// `"smplx"` or `"smplh"`: the body model the poses were made for.
    pub model_type: String,
    pub num_frames: usize,
}

pub fn read(path: &Path) -> Result<AmassSequence> {
    let mut ar = NpzValues::open(path)?;
    let bad = |m: String| ModelError::invalid(path, m);
    let (poses, n, width) = matrix(&mut ar, "poses", None)?;
    let model_type = match width {
        SMPLX_WIDTH => "smplx",
        SMPLH_WIDTH => "smplh",
        w => return Err(bad(format!("key 'poses' has {w} columns, expected {SMPLH_WIDTH} (SMPL-H) or {SMPLX_WIDTH} (SMPL-X)"))),
    };
    check_surface_model(&mut ar, model_type)?;
    let (trans, nt, _) = matrix(&mut ar, "trans", Some(3))?;
    if nt != n {
        return Err(bad(format!("key 'trans' has {nt} frames, 'poses' has {n}")));
    }
    let full_pose = if width == SMPLH_WIDTH { smplh_to_smplx(&poses) } else { poses };
    Ok(AmassSequence {
        full_pose,
        trans,
        betas: betas(&mut ar)?,
        rate: rate(&mut ar)?,
        gender: gender(&mut ar)?,
        model_type: model_type.to_string(),
        num_frames: n,
    })
}

/// SMPL-H joints 0–21 (body) stay, its hands 22–51 move to SMPL-X 25–54; jaw and eyes are zero.
pub fn smplh_to_smplx(poses: &[f32]) -> Vec<f32> {
    let mut out = Vec::with_capacity(poses.len() / SMPLH_WIDTH * SMPLX_WIDTH);
    for f in poses.chunks_exact(SMPLH_WIDTH) {
        out.extend_from_slice(&f[..22 * 3]);
        out.extend_from_slice(&[0.0; 9]);
        out.extend_from_slice(&f[22 * 3..]);
    }
    out
}

/// A finite 2-D float array (`width` columns when given) → (data, rows, columns).
fn matrix(ar: &mut NpzValues, key: &str, width: Option<usize>) -> Result<(Vec<f32>, usize, usize)> {
    let path = ar.path().to_path_buf();
    let bad = |m: String| ModelError::invalid(&path, format!("key '{key}' {m}"));
    let v = ar.require(key)?;
    let a = v.as_array().ok_or_else(|| bad(format!("is a {}, not an array", v.type_name())))?;
    let data = a.to_f32().ok_or_else(|| bad("is not numeric".into()))?;
    let (rows, cols) = match a.shape[..] {
        [r, c] if width.is_none_or(|w| w == c) => (r, c),
        _ => return Err(bad(format!("has shape {:?}, expected (N, {})", a.shape, width.map_or("K".into(), |w| w.to_string())))),
    };
    if let Some(i) = data.iter().position(|x| !x.is_finite()) {
        return Err(bad(format!("has a non-finite value at frame {}, column {}", i / cols, i % cols)));
    }
    Ok((data, rows, cols))
}

fn betas(ar: &mut NpzValues) -> Result<Vec<f32>> {
    let path = ar.path().to_path_buf();
    let bad = |m: &str| ModelError::invalid(&path, format!("key 'betas' {m}"));
    let v = ar.require("betas")?;
    let a = v.as_array().ok_or_else(|| bad("is not an array"))?;
    if a.shape.len() > 2 || (a.shape.len() == 2 && a.shape[0] != 1) {
        return Err(bad(&format!("has shape {:?}, expected (B,)", a.shape)));
    }
    let b = a.to_f32().ok_or_else(|| bad("is not numeric"))?;
    if b.iter().any(|x| !x.is_finite()) {
        return Err(bad("contains a non-finite value"));
    }
    Ok(b)
}

fn rate(ar: &mut NpzValues) -> Result<f64> {
    let path = ar.path().to_path_buf();
    let Some(&key) = RATE_KEYS.iter().find(|k| ar.has(k)) else {
        return Err(ModelError::invalid(&path, format!("missing the frame rate (key '{}')", RATE_KEYS.join("' or '"))));
    };
    let v = ar.require(key)?;
    match v.as_f64() {
        Some(r) if r.is_finite() && r > 0.0 => Ok(r),
        _ => Err(ModelError::invalid(&path, format!("key '{key}' must be a positive number, got {}", describe(&v)))),
    }
}

fn gender(ar: &mut NpzValues) -> Result<String> {
    let v = ar.require("gender")?;
    let s = v.as_str().ok_or_else(|| ModelError::invalid(ar.path(), format!("key 'gender' must be a string, got {}", describe(&v))))?;
    Ok(s.trim_matches(|c: char| c == '\0' || c.is_whitespace()).to_string())
}

fn check_surface_model(ar: &mut NpzValues, from_width: &str) -> Result<()> {
    let Some(v) = ar.get("surface_model_type")? else { return Ok(()) };
    let declared = v.as_str().unwrap_or("").trim().to_lowercase();
    if declared != from_width {
        return Err(ModelError::invalid(
            ar.path(),
            format!("key 'surface_model_type' says '{declared}' but 'poses' has the width of {from_width}"),
        ));
    }
    Ok(())
}

fn describe(v: &Value) -> String {
    match v.as_array() {
        Some(a) => format!("an array of shape {:?}", a.shape),
        None => format!("a {}", v.type_name()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smplh_joints_map_onto_smplx() {
        let frame: Vec<f32> = (0..SMPLH_WIDTH).map(|i| i as f32 + 1.0).collect();
        let out = smplh_to_smplx(&[frame.clone(), frame.clone()].concat());
        assert_eq!(out.len(), 2 * SMPLX_WIDTH);
        assert_eq!(&out[..66], &frame[..66]); // joints 0–21
        assert!(out[66..75].iter().all(|&x| x == 0.0)); // jaw, eyes
        assert_eq!(&out[75..SMPLX_WIDTH], &frame[66..]); // hands → 25–54
        assert_eq!(&out[SMPLX_WIDTH..], &out[..SMPLX_WIDTH]);
    }
}
