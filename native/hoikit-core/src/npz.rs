//! Loaders for body models: official SMPL-X `.npz` (v1.0 and v1.1 layouts, every dtype variant
//! of official-models.md §7.1), MANO converted to `.npz`, files written by hoikit, and the legacy
//! `.pkl` form of the official MANO/SMPL downloads (Python 2 pickles of chumpy arrays and a scipy
//! sparse `J_regressor`, read by the safe pickle VM without chumpy or scipy).
//! Every failure names the file and the key.
use crate::error::{ModelError, Result};
use crate::model::*;
use crate::pickle::{ArrayData, NdArray, Value};
use npyz::npz::NpzArchive;
use npyz::{DType, NpyFile, Order, TypeChar};
use std::io::{BufReader, Read};
use std::path::Path;

/// An array read from the archive, converted to f64 in C order.
struct Array {
    shape: Vec<usize>,
    data: Vec<f64>,
}

struct Archive<'p> {
    path: &'p Path,
    source: Source,
}

enum Source {
    Npz(NpzArchive<BufReader<std::fs::File>>),
    /// A legacy `.pkl` model: its top-level dict.
    Pickle(Vec<(String, Value)>),
}

impl<'p> Archive<'p> {
    fn open(path: &'p Path) -> Result<Self> {
        let mut head = [0u8; 2];
        let mut file = std::fs::File::open(path).map_err(|e| ModelError::io(path, e))?;
        let n = file.read(&mut head).map_err(|e| ModelError::io(path, e))?;
        let source = match &head[..n] {
            [] => return Err(ModelError::invalid(path, "the file is empty")),
            [0x80, _] => Source::Pickle(read_pickle(path)?),
            _ => Source::Npz(
                NpzArchive::open(path)
                    .map_err(|e| ModelError::invalid(path, format!("not a valid .npz (zip) archive or model pickle: {e}")))?,
            ),
        };
        Ok(Archive { path, source })
    }

    fn has(&self, key: &str) -> bool {
        match &self.source {
            Source::Npz(zip) => zip.array_names().any(|n| n == key),
            Source::Pickle(items) => items.iter().any(|(k, _)| k == key),
        }
    }

    fn get(&mut self, key: &str) -> Result<Option<Array>> {
        let path = self.path;
        let err = |e: String| ModelError::invalid(path, format!("key '{key}': {e}"));
        match &mut self.source {
            Source::Npz(zip) => {
                let Some(npy) = zip.by_name(key).map_err(|e| err(e.to_string()))? else { return Ok(None) };
                read_array(npy).map(Some).map_err(err)
            }
            Source::Pickle(items) => match items.iter().find(|(k, _)| k == key) {
                None => Ok(None),
                Some((_, v)) => pickle_array(v).map(Some).map_err(err),
            },
        }
    }

    fn require(&mut self, key: &str) -> Result<Array> {
        self.get(key)?.ok_or_else(|| ModelError::invalid(self.path, format!("missing key '{key}'")))
    }

    fn string(&mut self, key: &str) -> Option<Vec<String>> {
        let zip = match &mut self.source {
            Source::Npz(zip) => zip,
            Source::Pickle(items) => return items.iter().find(|(k, _)| k == key).and_then(|(_, v)| pickle_strings(v)),
        };
        let npy = zip.by_name(key).ok()??;
        match npy.dtype() {
            DType::Plain(t) if t.type_char() == TypeChar::UnicodeStr || t.type_char() == TypeChar::ByteStr => {
                if t.type_char() == TypeChar::UnicodeStr {
                    npy.into_vec::<String>().ok()
                } else {
                    npy.into_vec::<Vec<u8>>().ok().map(|v| v.into_iter().map(|b| String::from_utf8_lossy(&b).trim_end_matches('\0').to_string()).collect())
                }
            }
            _ => None,
        }
    }
}

/// The top-level dict of a model pickle, with its string keys (Python 2 `str` keys read as latin-1).
fn read_pickle(path: &Path) -> Result<Vec<(String, Value)>> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    let value = crate::pickle::load(&bytes).map_err(|e| ModelError::invalid(path, e))?;
    let Value::Dict(items) = value else {
        return Err(ModelError::invalid(path, format!("the pickle holds a {}, not a model dict", value.type_name())));
    };
    Ok(items.into_iter().filter_map(|(k, v)| k.as_str().map(|k| (k.to_string(), v))).collect())
}

fn pickle_array(v: &Value) -> std::result::Result<Array, String> {
    let a = v.as_array().ok_or_else(|| format!("is a {}, not an array", v.type_name()))?;
    let data = a.to_f64().ok_or("is not numeric data")?;
    Ok(Array { shape: a.shape.clone(), data })
}

fn pickle_strings(v: &Value) -> Option<Vec<String>> {
    match v {
        Value::Str(s) => Some(vec![s.clone()]),
        Value::List(items) | Value::Tuple(items) => items.iter().map(|i| i.as_str().map(str::to_string)).collect(),
        Value::Array(NdArray { data: ArrayData::Str(s), .. }) => Some(s.clone()),
        _ => None,
    }
}

fn read_array<R: Read>(npy: NpyFile<R>) -> std::result::Result<Array, String> {
    let shape: Vec<usize> = npy.shape().iter().map(|&s| s as usize).collect();
    let order = npy.order();
    let DType::Plain(t) = npy.dtype() else { return Err("structured arrays are not supported".into()) };
    let e = |e: std::io::Error| e.to_string();
    let data: Vec<f64> = match (t.type_char(), t.size_field()) {
        (TypeChar::Float, 4) => npy.into_vec::<f32>().map_err(e)?.into_iter().map(f64::from).collect(),
        (TypeChar::Float, 8) => npy.into_vec::<f64>().map_err(e)?,
        (TypeChar::Int, 1) => npy.into_vec::<i8>().map_err(e)?.into_iter().map(f64::from).collect(),
        (TypeChar::Int, 2) => npy.into_vec::<i16>().map_err(e)?.into_iter().map(f64::from).collect(),
        (TypeChar::Int, 4) => npy.into_vec::<i32>().map_err(e)?.into_iter().map(f64::from).collect(),
        (TypeChar::Int, 8) => npy.into_vec::<i64>().map_err(e)?.into_iter().map(|x| x as f64).collect(),
        (TypeChar::Uint, 1) => npy.into_vec::<u8>().map_err(e)?.into_iter().map(f64::from).collect(),
        (TypeChar::Uint, 2) => npy.into_vec::<u16>().map_err(e)?.into_iter().map(f64::from).collect(),
        (TypeChar::Uint, 4) => npy.into_vec::<u32>().map_err(e)?.into_iter().map(f64::from).collect(),
        (TypeChar::Uint, 8) => npy.into_vec::<u64>().map_err(e)?.into_iter().map(|x| x as f64).collect(),
        (TypeChar::Object, _) => return Err("is a Python object array, not numeric data".into()),
        _ => return Err(format!("unsupported dtype '{t}'")),
    };
    let data = if order == Order::Fortran { fortran_to_c(&data, &shape) } else { data };
    Ok(Array { shape, data })
}

fn fortran_to_c(data: &[f64], shape: &[usize]) -> Vec<f64> {
    let n = data.len();
    let mut out = vec![0.0; n];
    let mut idx = vec![0usize; shape.len()];
    for (fi, &x) in data.iter().enumerate() {
        // fi enumerates the Fortran order: the first index varies fastest.
        let mut rem = fi;
        for (d, &s) in shape.iter().enumerate() {
            idx[d] = rem % s.max(1);
            rem /= s.max(1);
        }
        let ci = idx.iter().zip(shape).fold(0, |acc, (&i, &s)| acc * s + i);
        out[ci] = x;
    }
    out
}

/// What the caller expects the file to hold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Expect {
    Any,
    SmplX,
    Mano,
}

pub fn load(path: &Path, expect: Expect) -> Result<BodyModel> {
    let mut ar = Archive::open(path)?;
    let v_template = ar.require("v_template")?;
    let v = shape_check(path, "v_template", &v_template, &[None, Some(3)], "(V, 3)")?[0];
    // The skeleton (kintree_table) defines J; every other array is checked against it.
    let parents = read_parents(&mut ar, path)?;
    let j = parents.len();
    let kind = detect_kind(&mut ar, j, path)?;
    check_expected(path, kind, expect, j)?;
    let weights = ar.require("weights")?;
    let wj = shape_check(path, "weights", &weights, &[Some(v), None], &format!("(V, J) = ({v}, {j})"))?[1];
    if wj != j {
        let msg = format!("key 'weights' has shape {:?} (J = {wj}) but key 'kintree_table' lists {j} joints", weights.shape);
        return Err(ModelError::invalid(path, msg));
    }
    let faces = read_faces(&mut ar, path, v)?;
    let j_reg = ar.require("J_regressor")?;
    shape_check(path, "J_regressor", &j_reg, &[Some(j), Some(v)], &format!("(J, V) = ({j}, {v})"))?;
    let (shapedirs, num_betas, exprdirs, num_expression) = read_shape_space(&mut ar, path, kind, v)?;
    let posedirs = read_posedirs(&mut ar, path, kind, v, j)?;
    let (hand_left, hand_right) = read_hands(&mut ar, path, kind)?;
    let joint_names = ar.string("joint_names").unwrap_or_else(|| default_joint_names(kind, j));
    let model = BodyModel {
        kind,
        source: Some(path.display().to_string()),
        joint_names,
        parents,
        v_template: to_f32(&v_template.data),
        faces,
        shapedirs,
        num_betas,
        exprdirs,
        num_expression,
        posedirs,
        j_regressor: SparseRegressor::from_dense(&to_f32(&j_reg.data), j, v),
        weights: SparseWeights::from_dense(&to_f32(&weights.data), v, j),
        hand_left,
        hand_right,
    };
    model.validate()?;
    Ok(model)
}

fn to_f32(d: &[f64]) -> Vec<f32> {
    d.iter().map(|&x| x as f32).collect()
}

fn shape_check(path: &Path, key: &str, a: &Array, want: &[Option<usize>], desc: &str) -> Result<Vec<usize>> {
    let ok = a.shape.len() == want.len() && a.shape.iter().zip(want).all(|(&s, w)| w.is_none_or(|w| w == s));
    if !ok {
        return Err(ModelError::invalid(path, format!("key '{key}' has shape {:?}, expected {desc}", a.shape)));
    }
    if let Some(i) = a.data.iter().position(|x| !x.is_finite()) {
        return Err(ModelError::invalid(path, format!("key '{key}' contains a non-finite value at flat index {i}")));
    }
    Ok(a.shape.clone())
}

fn detect_kind(ar: &mut Archive, j: usize, path: &Path) -> Result<ModelKind> {
    if let Some(k) = ar.string("hoikit_kind").and_then(|s| s.first().cloned()) {
        return ModelKind::parse(&k).ok_or_else(|| ModelError::invalid(path, format!("unknown hoikit_kind '{k}'")));
    }
    Ok(match j {
        55 => ModelKind::SmplX,
        16 => ModelKind::Mano,
        _ => ModelKind::Generic,
    })
}

fn check_expected(path: &Path, kind: ModelKind, expect: Expect, j: usize) -> Result<()> {
    let msg = match (expect, kind) {
        (Expect::SmplX, ModelKind::SmplX) | (Expect::Mano, ModelKind::Mano) | (Expect::Any, _) => return Ok(()),
        (Expect::SmplX, ModelKind::Mano) => "this is a MANO hand model (16 joints), an SMPL-X body model (55 joints) was expected".to_string(),
        (Expect::Mano, ModelKind::SmplX) => "this is an SMPL-X body model (55 joints), a MANO hand model (16 joints) was expected".to_string(),
        (e, _) => format!("model with {j} joints is not a {e:?} model"),
    };
    Err(ModelError::invalid(path, msg))
}

fn read_faces(ar: &mut Archive, path: &Path, v: usize) -> Result<Vec<[u32; 3]>> {
    let f = ar.require("f")?;
    shape_check(path, "f", &f, &[None, Some(3)], "(F, 3)")?;
    if let Some(bad) = f.data.iter().find(|&&x| x < 0.0 || x >= v as f64 || x.fract() != 0.0) {
        return Err(ModelError::invalid(path, format!("key 'f' holds vertex index {bad}, outside 0..{v}")));
    }
    Ok(f.data.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect())
}

/// Row 0 of `kintree_table`; the root's entry is −1 or the uint32 maximum.
fn read_parents(ar: &mut Archive, path: &Path) -> Result<Vec<i32>> {
    let k = ar.require("kintree_table")?;
    let j = shape_check(path, "kintree_table", &k, &[Some(2), None], "(2, J)")?[1];
    if j == 0 {
        return Err(ModelError::invalid(path, "key 'kintree_table' lists no joints"));
    }
    let parents: Vec<i32> = k.data[..j].iter().enumerate().map(|(i, &p)| if i == 0 { -1 } else { p as i32 }).collect();
    if let Some((i, p)) = parents.iter().enumerate().skip(1).find(|(i, &p)| p < 0 || p as usize >= *i) {
        return Err(ModelError::invalid(path, format!("key 'kintree_table': joint {i} has parent {p}, parents must precede children")));
    }
    Ok(parents)
}

/// smplx's rule: with ≥ 400 directions, shape is 0..300 and expression 300..400; with fewer,
/// shape is 0..10 and expression 10..20 (v1.0). MANO and others: all shape.
fn read_shape_space(ar: &mut Archive, path: &Path, kind: ModelKind, v: usize) -> Result<(Vec<f32>, usize, Vec<f32>, usize)> {
    let Some(sd) = ar.get("shapedirs")? else {
        if matches!(kind, ModelKind::SmplX | ModelKind::Mano) {
            return Err(ModelError::invalid(path, "missing key 'shapedirs'"));
        }
        return Ok((vec![], 0, vec![], 0));
    };
    let s = shape_check(path, "shapedirs", &sd, &[Some(v), Some(3), None], &format!("(V, 3, S) with V = {v}"))?[2];
    let (ns, ne) = match kind {
        ModelKind::SmplX if s >= 400 => (300, 100),
        ModelKind::SmplX if s > 10 => (10, (s - 10).min(10)),
        ModelKind::Open | ModelKind::Generic if ar.has("hoikit_num_betas") => {
            let nb = ar.require("hoikit_num_betas")?.data.first().copied().unwrap_or(s as f64) as usize;
            (nb.min(s), s - nb.min(s))
        }
        _ => (s, 0),
    };
    let start_e = if kind == ModelKind::SmplX && s >= 400 { 300 } else { ns };
    Ok((component_major(&sd.data, v * 3, s, 0, ns), ns, component_major(&sd.data, v * 3, s, start_e, ne), ne))
}

/// (V·3, S) row-major → rows `start..start+count` of the transposed (S, V·3) matrix.
fn component_major(data: &[f64], rows: usize, s: usize, start: usize, count: usize) -> Vec<f32> {
    let mut out = vec![0f32; count * rows];
    for r in 0..rows {
        for c in 0..count {
            out[c * rows + r] = data[r * s + start + c] as f32;
        }
    }
    out
}

fn read_posedirs(ar: &mut Archive, path: &Path, kind: ModelKind, v: usize, j: usize) -> Result<Vec<f32>> {
    let p = 9 * (j - 1);
    let Some(pd) = ar.get("posedirs")? else {
        if matches!(kind, ModelKind::SmplX | ModelKind::Mano) {
            return Err(ModelError::invalid(path, "missing key 'posedirs'"));
        }
        return Ok(vec![]);
    };
    shape_check(path, "posedirs", &pd, &[Some(v), Some(3), Some(p)], &format!("(V, 3, 9*(J-1)) = ({v}, 3, {p})"))?;
    Ok(component_major(&pd.data, v * 3, p, 0, p))
}

fn read_hand(ar: &mut Archive, path: &Path, comp: &str, mean: &str) -> Result<Option<HandPca>> {
    let (Some(c), Some(m)) = (ar.get(comp)?, ar.get(mean)?) else { return Ok(None) };
    shape_check(path, comp, &c, &[Some(45), Some(45)], "(45, 45)")?;
    shape_check(path, mean, &m, &[Some(45)], "(45,)")?;
    Ok(Some(HandPca { components: to_f32(&c.data), mean: to_f32(&m.data) }))
}

fn read_hands(ar: &mut Archive, path: &Path, kind: ModelKind) -> Result<(Option<HandPca>, Option<HandPca>)> {
    match kind {
        ModelKind::Mano => {
            let h = read_hand(ar, path, "hands_components", "hands_mean")?;
            let side = ar.string("hoikit_side").and_then(|s| s.first().cloned());
            let left = match side.as_deref() {
                Some(s) => s == "left",
                None => path.file_name().is_some_and(|n| n.to_string_lossy().to_lowercase().contains("left")),
            };
            Ok(if left { (h, None) } else { (None, h) })
        }
        _ => Ok((read_hand(ar, path, "hands_componentsl", "hands_meanl")?, read_hand(ar, path, "hands_componentsr", "hands_meanr")?)),
    }
}

fn default_joint_names(kind: ModelKind, j: usize) -> Vec<String> {
    match kind {
        ModelKind::SmplX | ModelKind::Open if j == 55 => SMPLX_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        ModelKind::Mano if j == 16 => MANO_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        _ => (0..j).map(|i| format!("joint{i:02}")).collect(),
    }
}
