//! Checkpoint files: `torch.save(state_dict)` in the ZIP format (torch ≥ 1.6) or the legacy
//! stream (≤ 1.5), and safetensors (official-models.md §1.1). Every tensor is read into memory as
//! f32 (floats) or i64 (integers); the caller checks the keys against its network.
use hoikit_core::pickle::{self, StorageDtype, TensorRef, Value};
use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct CheckpointError {
    pub path: PathBuf,
    pub message: String,
}

/// A tensor's values in C order.
#[derive(Debug, Clone, PartialEq)]
pub enum Data {
    F32(Vec<f32>),
    I64(Vec<i64>),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    pub shape: Vec<usize>,
    pub data: Data,
}

/// The flat state dict of a checkpoint, in file order.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    pub path: PathBuf,
    pub format: &'static str,
    pub entries: Vec<(String, Entry)>,
}

/// The legacy format's first pickle: PROTO 2, the magic number 0x1950a86a20f9469cfc6c, STOP.
const LEGACY_MAGIC: [u8; 15] = [0x80, 0x02, 0x8a, 0x0a, 0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19, 0x2e];
/// A safetensors header this large is not a checkpoint of ours.
const MAX_HEADER: u64 = 100 << 20;

impl Checkpoint {
    pub fn open(path: &Path) -> Result<Checkpoint, CheckpointError> {
        let err = |m: String| CheckpointError { path: path.to_path_buf(), message: m };
        let bytes = std::fs::read(path).map_err(|e| err(format!("cannot be read ({e})")))?;
        let (format, entries) = if bytes.starts_with(b"PK\x03\x04") {
            ("pytorch zip", read_zip(&bytes).map_err(err)?)
        } else if bytes.starts_with(&LEGACY_MAGIC) {
            ("pytorch legacy", read_legacy(&bytes[LEGACY_MAGIC.len()..]).map_err(err)?)
        } else if is_safetensors(&bytes) {
            ("safetensors", read_safetensors(&bytes).map_err(err)?)
        } else {
            return Err(err("is not a PyTorch checkpoint (.pt: ZIP or legacy format) or a safetensors file".into()));
        };
        let entries = strip_prefix(entries);
        Ok(Checkpoint { path: path.to_path_buf(), format, entries })
    }

    pub fn get(&self, key: &str) -> Option<&Entry> {
        self.entries.iter().find(|(k, _)| k == key).map(|(_, e)| e)
    }

    /// Checks the keys and shapes against `spec` (in the network's order): every key present with
    /// its shape, no other key but those under an `ignored` prefix (data a trainer saved along,
    /// such as GrabNet RefineNet's MANO layer). The message lists what is missing, unexpected or
    /// mis-shaped.
    pub fn check(&self, spec: &[(String, Vec<usize>)], network: &str, ignored: &[&str]) -> Result<(), CheckpointError> {
        let have: HashMap<&str, &Entry> = self.entries.iter().map(|(k, e)| (k.as_str(), e)).collect();
        let wanted: HashMap<&str, &Vec<usize>> = spec.iter().map(|(k, s)| (k.as_str(), s)).collect();
        let missing: Vec<&str> = spec.iter().map(|(k, _)| k.as_str()).filter(|k| !have.contains_key(k)).collect();
        let unexpected: Vec<&str> = self
            .entries
            .iter()
            .map(|(k, _)| k.as_str())
            .filter(|k| !wanted.contains_key(k) && !ignored.iter().any(|p| k.starts_with(p)))
            .collect();
        let wrong: Vec<String> = spec
            .iter()
            .filter_map(|(k, s)| have.get(k.as_str()).filter(|e| &e.shape != s).map(|e| format!("{k} has shape {:?}, {network} needs {s:?}", e.shape)))
            .collect();
        let mut problems = Vec::new();
        if !missing.is_empty() {
            problems.push(format!("missing {}", listed(&missing)));
        }
        if !unexpected.is_empty() {
            problems.push(format!("unexpected {}", listed(&unexpected)));
        }
        if !wrong.is_empty() {
            problems.push(wrong.iter().take(3).cloned().collect::<Vec<_>>().join("; ") + if wrong.len() > 3 { " …" } else { "" });
        }
        if problems.is_empty() {
            return Ok(());
        }
        Err(CheckpointError { path: self.path.clone(), message: format!("not a {network} checkpoint: {}", problems.join("; ")) })
    }
}

fn listed(keys: &[&str]) -> String {
    let shown = keys.iter().take(4).copied().collect::<Vec<_>>().join(", ");
    let more = if keys.len() > 4 { format!(" and {} more", keys.len() - 4) } else { String::new() };
    format!("key{} {shown}{more}", if keys.len() == 1 { "" } else { "s" })
}

/// An optional `module.` prefix (a model saved from inside `nn.DataParallel`) is dropped.
fn strip_prefix(entries: Vec<(String, Entry)>) -> Vec<(String, Entry)> {
    if !entries.is_empty() && entries.iter().all(|(k, _)| k.starts_with("module.")) {
        return entries.into_iter().map(|(k, e)| (k["module.".len()..].to_string(), e)).collect();
    }
    entries
}

/// The state dict inside a pickled root: the root itself, or a wrapper's `state_dict` /
/// `model_state_dict` / `model` entry.
fn state_dict(root: Value) -> Result<Vec<(String, TensorRef)>, String> {
    let mut root = root;
    for key in ["state_dict", "model_state_dict", "model"] {
        if matches!(root.get(key), Some(Value::Dict(_))) {
            root = root.take(key).unwrap_or(Value::None);
            break;
        }
    }
    let Value::Dict(items) = root else {
        return Err(format!("holds a {}, not a state dict (torch.save(model.state_dict()))", root.type_name()));
    };
    items
        .into_iter()
        .map(|(k, v)| {
            let Value::Str(k) = k else { return Err(format!("a state dict key is a {}, not a string", k.type_name())) };
            match v {
                Value::Tensor(t) => Ok((k, t)),
                other => Err(format!("entry {k} is a {}, not a tensor", other.type_name())),
            }
        })
        .collect()
}

/// The elements of `t` in C order, from its storage's raw little-endian bytes.
fn gather(t: &TensorRef, raw: &[u8]) -> Result<Data, String> {
    let size = t.dtype.size();
    if raw.len() < t.storage_len * size {
        return Err(format!("storage {} holds {} bytes, its tensors need {}", t.storage, raw.len(), t.storage_len * size));
    }
    let count: usize = t.shape.iter().product();
    let mut index = Vec::with_capacity(count);
    let mut at = vec![0usize; t.shape.len()];
    for _ in 0..count {
        index.push(t.offset + at.iter().zip(&t.stride).map(|(i, s)| i * s).sum::<usize>());
        for d in (0..at.len()).rev() {
            at[d] += 1;
            if at[d] < t.shape[d] {
                break;
            }
            at[d] = 0;
        }
    }
    let el = |i: usize| &raw[i * size..(i + 1) * size];
    let f = |conv: fn(&[u8]) -> f32| Data::F32(index.iter().map(|&i| conv(el(i))).collect());
    let n = |conv: fn(&[u8]) -> i64| Data::I64(index.iter().map(|&i| conv(el(i))).collect());
    Ok(match t.dtype {
        StorageDtype::F32 => f(|b| f32::from_le_bytes(b.try_into().unwrap())),
        StorageDtype::F64 => f(|b| f64::from_le_bytes(b.try_into().unwrap()) as f32),
        StorageDtype::F16 => f(|b| half::f16::from_le_bytes(b.try_into().unwrap()).to_f32()),
        StorageDtype::BF16 => f(|b| half::bf16::from_le_bytes(b.try_into().unwrap()).to_f32()),
        StorageDtype::I64 => n(|b| i64::from_le_bytes(b.try_into().unwrap())),
        StorageDtype::I32 => n(|b| i64::from(i32::from_le_bytes(b.try_into().unwrap()))),
        StorageDtype::I16 => n(|b| i64::from(i16::from_le_bytes(b.try_into().unwrap()))),
        StorageDtype::I8 => n(|b| i64::from(b[0] as i8)),
        StorageDtype::U8 | StorageDtype::Bool => n(|b| i64::from(b[0])),
    })
}

fn read_zip(bytes: &[u8]) -> Result<Vec<(String, Entry)>, String> {
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| format!("is damaged or truncated: not a readable ZIP archive ({e})"))?;
    let pkl: Vec<String> = zip.file_names().filter(|n| n.ends_with("data.pkl")).map(str::to_string).collect();
    let [pkl] = pkl.as_slice() else {
        return Err(format!("a PyTorch ZIP checkpoint holds one data.pkl, this one {}", pkl.len()));
    };
    let prefix = &pkl[..pkl.len() - "data.pkl".len()];
    let mut member = |name: &str| -> Result<Vec<u8>, String> {
        let mut f = zip.by_name(name).map_err(|e| format!("has no member {name} ({e})"))?;
        let mut out = Vec::new();
        f.read_to_end(&mut out).map_err(|e| format!("member {name} cannot be read ({e})"))?;
        Ok(out)
    };
    let (root, _) = pickle::load_torch(&member(pkl)?)?;
    let tensors = state_dict(root)?;
    let mut storages: HashMap<String, Vec<u8>> = HashMap::new();
    let mut out = Vec::with_capacity(tensors.len());
    for (k, t) in tensors {
        if !storages.contains_key(&t.storage) {
            let raw = member(&format!("{prefix}data/{}", t.storage))?;
            storages.insert(t.storage.clone(), raw);
        }
        let data = gather(&t, &storages[&t.storage]).map_err(|e| format!("{k}: {e}"))?;
        out.push((k, Entry { shape: t.shape, data }));
    }
    Ok(out)
}

/// After the magic: the protocol version, the system info, the state dict, the list of storage
/// keys, then each storage as its element count (i64) and raw bytes.
fn read_legacy(bytes: &[u8]) -> Result<Vec<(String, Entry)>, String> {
    let mut pos = 0;
    let mut next = |what: &str| -> Result<Value, String> {
        let (v, used) = pickle::load_torch(&bytes[pos..]).map_err(|e| format!("legacy checkpoint, {what}: {e}"))?;
        pos += used;
        Ok(v)
    };
    let version = next("protocol version")?;
    if version.as_f64() != Some(1001.0) {
        return Err(format!("legacy checkpoint of protocol version {version:?}, not 1001"));
    }
    next("system info")?;
    let tensors = state_dict(next("state dict")?)?;
    let keys: Vec<String> = match next("storage keys")? {
        Value::List(k) | Value::Tuple(k) => k.iter().map(|x| x.as_str().map(str::to_string).ok_or("a storage key is not a string")).collect::<Result<_, _>>()?,
        other => return Err(format!("legacy checkpoint: the storage keys are a {}", other.type_name())),
    };
    let dtype: HashMap<&str, StorageDtype> = tensors.iter().map(|(_, t)| (t.storage.as_str(), t.dtype)).collect();
    let mut storages: HashMap<String, &[u8]> = HashMap::new();
    for k in &keys {
        let size = dtype.get(k.as_str()).ok_or_else(|| format!("legacy checkpoint: storage {k} is used by no tensor"))?.size();
        let head = bytes.get(pos..pos + 8).ok_or("legacy checkpoint is truncated (storage size)")?;
        let n = usize::try_from(i64::from_le_bytes(head.try_into().unwrap())).map_err(|_| "negative storage size")?;
        let len = n.checked_mul(size).ok_or("storage size overflows")?;
        let raw = bytes.get(pos + 8..pos + 8 + len).ok_or_else(|| format!("legacy checkpoint is truncated (storage {k})"))?;
        storages.insert(k.clone(), raw);
        pos += 8 + len;
    }
    tensors
        .into_iter()
        .map(|(k, t)| {
            let raw = storages.get(&t.storage).ok_or_else(|| format!("{k}: its storage {} is not in the file", t.storage))?;
            let data = gather(&t, raw).map_err(|e| format!("{k}: {e}"))?;
            Ok((k, Entry { shape: t.shape, data }))
        })
        .collect()
}

fn is_safetensors(bytes: &[u8]) -> bool {
    bytes.len() > 9 && u64::from_le_bytes(bytes[..8].try_into().unwrap()) < MAX_HEADER && bytes[8] == b'{'
}

fn read_safetensors(bytes: &[u8]) -> Result<Vec<(String, Entry)>, String> {
    use safetensors::{Dtype, SafeTensors};
    let st = SafeTensors::deserialize(bytes).map_err(|e| format!("is not a readable safetensors file ({e})"))?;
    let mut names: Vec<(usize, String)> = st.tensors().into_iter().map(|(n, v)| (v.data().as_ptr() as usize, n)).collect();
    names.sort(); // file order
    names
        .into_iter()
        .map(|(_, name)| {
            let v = st.tensor(&name).map_err(|e| format!("{name}: {e}"))?;
            let (dtype, size) = match v.dtype() {
                Dtype::F32 => (StorageDtype::F32, 4),
                Dtype::F64 => (StorageDtype::F64, 8),
                Dtype::F16 => (StorageDtype::F16, 2),
                Dtype::BF16 => (StorageDtype::BF16, 2),
                Dtype::I64 => (StorageDtype::I64, 8),
                Dtype::I32 => (StorageDtype::I32, 4),
                Dtype::U8 => (StorageDtype::U8, 1),
                Dtype::BOOL => (StorageDtype::Bool, 1),
                d => return Err(format!("{name}: dtype {d:?} is not read")),
            };
            let shape = v.shape().to_vec();
            let mut stride = vec![1usize; shape.len()];
            for d in (0..shape.len().saturating_sub(1)).rev() {
                stride[d] = stride[d + 1] * shape[d + 1];
            }
            let t = TensorRef { storage: name.clone(), dtype, storage_len: v.data().len() / size, offset: 0, shape: shape.clone(), stride };
            Ok((name.clone(), Entry { shape, data: gather(&t, v.data()).map_err(|e| format!("{name}: {e}"))? }))
        })
        .collect()
}
