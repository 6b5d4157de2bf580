//! Writing markers as a C3D file (Intel, float data): what a synthetic capture needs to go
//! through the same reader as a real one. Header, a parameter section with the POINT group
//! (USED, SCALE −1, RATE, DATA_START, FRAMES, LABELS, DESCRIPTIONS, UNITS) and an empty ANALOG
//! group, then per frame and marker x, y, z and a residual word (−1 for a gap, NaN input).
use super::header::BLOCK;
use super::KEY;
use crate::error::{ModelError, Result};
use std::path::Path;

const INTEL: u8 = 84;
const MAX_LABELS: usize = 255; // one LABELS parameter's second dimension is a byte
const MAX_FRAMES: usize = i16::MAX as usize; // POINT:FRAMES is a signed 16-bit integer

enum Value<'a> {
    Strings(&'a [String]),
    I16(i16),
    F32(f32),
}

/// One parameter record: name, group id, offset to the next record, type, dimensions, data.
fn record(group: i8, name: &str, value: &Value) -> Vec<u8> {
    let mut body = Vec::new();
    match value {
        Value::Strings(s) => {
            let width = s.iter().map(|s| s.len()).max().unwrap_or(1).max(1);
            body.extend([0xff, 2, width as u8, s.len() as u8]);
            s.iter().for_each(|s| body.extend(format!("{s:width$}").bytes()));
        }
        Value::I16(x) => {
            body.extend([2, 0]);
            body.extend(x.to_le_bytes());
        }
        Value::F32(x) => {
            body.extend([4, 0]);
            body.extend(x.to_le_bytes());
        }
    }
    body.push(0); // no description
    let mut r = vec![name.len() as u8, group as u8];
    r.extend(name.bytes());
    r.extend((body.len() as i16 + 2).to_le_bytes());
    r.extend(body);
    r
}

fn group(id: i8, name: &str) -> Vec<u8> {
    let mut g = vec![name.len() as u8, (-id) as u8];
    g.extend(name.bytes());
    g.extend(3i16.to_le_bytes());
    g.push(0);
    g
}

fn parameters(labels: &[String], frames: usize, rate: f32, units: &str, data_start: u16) -> Vec<u8> {
    let mut s = vec![1, KEY, 0, INTEL];
    let descriptions: Vec<String> = labels.iter().map(|_| String::new()).collect();
    s.extend(group(1, "POINT"));
    for (name, value) in [
        ("USED", Value::I16(labels.len() as i16)),
        ("SCALE", Value::F32(-1.0)),
        ("RATE", Value::F32(rate)),
        ("DATA_START", Value::I16(data_start as i16)),
        ("FRAMES", Value::I16(frames as i16)),
        ("LABELS", Value::Strings(labels)),
        ("DESCRIPTIONS", Value::Strings(&descriptions)),
        ("UNITS", Value::Strings(&[units.to_string()])),
    ] {
        s.extend(record(1, name, &value));
    }
    s.extend(group(2, "ANALOG"));
    s.extend(record(2, "USED", &Value::I16(0)));
    s.extend(record(2, "RATE", &Value::F32(rate)));
    s.extend([0, 0]);
    s.resize(s.len().div_ceil(BLOCK) * BLOCK, 0);
    s[2] = (s.len() / BLOCK) as u8;
    s
}

/// The file's bytes: `points` is frames × labels × 3 in `units` ("mm" or "m"), NaN for a gap.
pub fn to_bytes(name: &str, labels: &[String], points: &[[f32; 3]], rate: f32, units: &str) -> Result<Vec<u8>> {
    let bad = |m: String| Err(ModelError::invalid(name, m));
    let n = labels.len();
    if n == 0 || n > MAX_LABELS {
        return bad(format!("{n} markers: a C3D file written here holds 1 to {MAX_LABELS}"));
    }
    if labels.iter().any(|l| l.is_empty() || l.len() > 255 || !l.is_ascii()) {
        return bad("marker labels must be 1 to 255 ASCII characters".into());
    }
    if !points.len().is_multiple_of(n) || points.is_empty() {
        return bad(format!("{} points are not whole frames of {n} markers", points.len()));
    }
    let frames = points.len() / n;
    if frames > MAX_FRAMES {
        return bad(format!("{frames} frames: at most {MAX_FRAMES} in one file"));
    }
    if !(rate.is_finite() && rate > 0.0) {
        return bad(format!("frame rate {rate} is not a positive number"));
    }
    // the parameter section's size does not depend on DATA_START's value: write it twice
    let blocks = parameters(labels, frames, rate, units, 0).len() / BLOCK;
    let data_start = 2 + blocks as u16;
    let params = parameters(labels, frames, rate, units, data_start);
    let mut out = vec![0u8; BLOCK];
    out[0] = 2;
    out[1] = KEY;
    for (word, value) in [(2, n as u16), (3, 0), (4, 1), (5, frames as u16), (6, 10), (9, data_start), (10, 0)] {
        out[2 * (word - 1)..2 * word].copy_from_slice(&value.to_le_bytes());
    }
    out[12..16].copy_from_slice(&(-1.0f32).to_le_bytes());
    out[20..24].copy_from_slice(&rate.to_le_bytes());
    out.extend(params);
    out.reserve(points.len() * 16);
    for p in points {
        let gap = p.iter().any(|x| !x.is_finite());
        let (xyz, residual) = if gap { ([0.0; 3], -1.0f32) } else { (*p, 0.0) };
        xyz.iter().chain(std::iter::once(&residual)).for_each(|v| out.extend(v.to_le_bytes()));
    }
    out.resize(out.len().div_ceil(BLOCK) * BLOCK, 0);
    Ok(out)
}

/// Writes [`to_bytes`] to `path` through a temporary file, renamed when complete.
pub fn write(path: &Path, labels: &[String], points: &[[f32; 3]], rate: f32, units: &str) -> Result<()> {
    let name = path.display().to_string();
    let bytes = to_bytes(&name, labels, points, rate, units)?;
    let tmp = path.with_extension("c3d.partial");
    std::fs::write(&tmp, bytes).and_then(|_| std::fs::rename(&tmp, path)).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        ModelError::invalid(&name, format!("cannot be written ({e})"))
    })
}
