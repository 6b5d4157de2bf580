//! Python data inside `.npy` / `.npz` files, read without running any code.
//!
//! numpy stores object arrays (GRAB's dicts of arrays, official-models.md §6) as pickles. This is
//! a pickle VM for protocols 2–5 that resolves only an allow-list of globals (numpy's array,
//! dtype and scalar reconstructors, `collections.OrderedDict`, bytes helpers); any other global is
//! an error, so a data file can never execute code. Objects live in an arena and the stack and
//! memo hold indices, which keeps shared references exact (a memoised dtype is later mutated by
//! BUILD) and allocation proportional to the input. Nothing here panics on bad input.
use crate::error::{ModelError, Result};
use npyz::npz::NpzArchive;
use npyz::{DType, NpyFile, Order};
use std::borrow::Cow;
use std::collections::HashMap;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

/// A decoded Python value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    List(Vec<Value>),
    Tuple(Vec<Value>),
    /// Insertion order is kept (dict and `OrderedDict` alike).
    Dict(Vec<(Value, Value)>),
    Array(NdArray),
    /// A PyTorch tensor of a checkpoint ([`load_torch`]): where its data lies, not the data.
    Tensor(TensorRef),
}

/// A tensor of a `torch.save` file: a view (`offset`, `shape`, `stride`, in elements) into the
/// storage `storage` (the key of its raw data: a ZIP member or a record of a legacy stream).
#[derive(Debug, Clone, PartialEq)]
pub struct TensorRef {
    pub storage: String,
    pub dtype: StorageDtype,
    /// Elements in the whole storage.
    pub storage_len: usize,
    pub offset: usize,
    pub shape: Vec<usize>,
    pub stride: Vec<usize>,
}

/// The element type of a PyTorch storage (`torch.FloatStorage`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StorageDtype {
    F64,
    F32,
    F16,
    BF16,
    I64,
    I32,
    I16,
    I8,
    U8,
    Bool,
}

impl StorageDtype {
    pub fn size(self) -> usize {
        match self {
            StorageDtype::F64 | StorageDtype::I64 => 8,
            StorageDtype::F32 | StorageDtype::I32 => 4,
            StorageDtype::F16 | StorageDtype::BF16 | StorageDtype::I16 => 2,
            StorageDtype::I8 | StorageDtype::U8 | StorageDtype::Bool => 1,
        }
    }
}

/// A numpy array in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    pub shape: Vec<usize>,
    pub data: ArrayData,
}

/// Element storage; narrower integers are widened to `I32`, `u32`/`i64`/`u64` to `I64`.
#[derive(Debug, Clone, PartialEq)]
pub enum ArrayData {
    Bool(Vec<bool>),
    I32(Vec<i32>),
    I64(Vec<i64>),
    F32(Vec<f32>),
    F64(Vec<f64>),
    Str(Vec<String>),
    Object(Vec<Value>),
}

impl Value {
    /// The entry `key` of a dict with string keys.
    pub fn get(&self, key: &str) -> Option<&Value> {
        let Value::Dict(items) = self else { return None };
        items.iter().find(|(k, _)| matches!(k, Value::Str(s) if s == key)).map(|(_, v)| v)
    }

    /// numpy's `.item()` of a one-element object array (how `np.savez` wraps a dict); otherwise self.
    pub fn item(&self) -> &Value {
        match self {
            Value::Array(NdArray { data: ArrayData::Object(v), .. }) if v.len() == 1 => v[0].item(),
            other => other,
        }
    }

    /// [`Value::item`] by value, so a large dict is not copied.
    pub fn into_item(self) -> Value {
        match self {
            Value::Array(NdArray { data: ArrayData::Object(mut v), .. }) if v.len() == 1 => v.swap_remove(0).into_item(),
            other => other,
        }
    }

    /// Removes and returns the entry `key` of a dict with string keys.
    pub fn take(&mut self, key: &str) -> Option<Value> {
        let Value::Dict(items) = self else { return None };
        let i = items.iter().position(|(k, _)| matches!(k, Value::Str(s) if s == key))?;
        Some(items.remove(i).1)
    }

    pub fn as_str(&self) -> Option<&str> {
        match self.item() {
            Value::Str(s) => Some(s),
            Value::Bytes(b) => std::str::from_utf8(b).ok(),
            Value::Array(NdArray { data: ArrayData::Str(s), .. }) if s.len() == 1 => Some(&s[0]),
            _ => None,
        }
    }

    /// A Python number, or a one-element numeric array.
    pub fn as_f64(&self) -> Option<f64> {
        match self.item() {
            Value::Bool(b) => Some(f64::from(u8::from(*b))),
            Value::Int(i) => Some(*i as f64),
            Value::Float(x) => Some(*x),
            Value::Array(a) if a.len() == 1 => a.to_f64().map(|v| v[0]),
            _ => None,
        }
    }

    pub fn as_array(&self) -> Option<&NdArray> {
        match self.item() {
            Value::Array(a) => Some(a),
            _ => None,
        }
    }

    /// Python's name for the type, for messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::None => "None",
            Value::Bool(_) => "bool",
            Value::Int(_) => "int",
            Value::Float(_) => "float",
            Value::Str(_) => "str",
            Value::Bytes(_) => "bytes",
            Value::List(_) => "list",
            Value::Tuple(_) => "tuple",
            Value::Dict(_) => "dict",
            Value::Array(_) => "ndarray",
            Value::Tensor(_) => "torch.Tensor",
        }
    }
}

impl NdArray {
    pub fn len(&self) -> usize {
        match &self.data {
            ArrayData::Bool(v) => v.len(),
            ArrayData::I32(v) => v.len(),
            ArrayData::I64(v) => v.len(),
            ArrayData::F32(v) => v.len(),
            ArrayData::F64(v) => v.len(),
            ArrayData::Str(v) => v.len(),
            ArrayData::Object(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Numeric (or bool) elements as f64; `None` for strings and objects.
    pub fn to_f64(&self) -> Option<Vec<f64>> {
        Some(match &self.data {
            ArrayData::Bool(v) => v.iter().map(|&b| f64::from(u8::from(b))).collect(),
            ArrayData::I32(v) => v.iter().map(|&x| f64::from(x)).collect(),
            ArrayData::I64(v) => v.iter().map(|&x| x as f64).collect(),
            ArrayData::F32(v) => v.iter().map(|&x| f64::from(x)).collect(),
            ArrayData::F64(v) => v.clone(),
            ArrayData::Str(_) | ArrayData::Object(_) => return None,
        })
    }

    pub fn to_f32(&self) -> Option<Vec<f32>> {
        match &self.data {
            ArrayData::F32(v) => Some(v.clone()),
            _ => self.to_f64().map(|v| v.into_iter().map(|x| x as f32).collect()),
        }
    }

    /// Integer elements (floats only when integral and in range), without copying int32 data.
    pub fn into_i32(self) -> Option<Vec<i32>> {
        match self.data {
            ArrayData::I32(v) => Some(v),
            ArrayData::Bool(v) => Some(v.iter().map(|&b| i32::from(b)).collect()),
            ArrayData::I64(v) => v.iter().map(|&x| i32::try_from(x).ok()).collect(),
            _ => self.to_f64()?.into_iter().map(|x| (x.fract() == 0.0 && x.abs() <= i32::MAX as f64).then_some(x as i32)).collect(),
        }
    }
}

// ------------------------------------------------------------------------------------- dtypes

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Bool,
    Int,
    Uint,
    Float,
    Unicode,
    Bytes,
    Object,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Dtype {
    kind: Kind,
    /// Bytes per element.
    size: usize,
    big_endian: bool,
}

impl Dtype {
    /// numpy type strings: `f8`, `<f8`, `|b1`, `U4` (4 characters), `S3`, `O8`.
    fn parse(s: &str) -> std::result::Result<Dtype, String> {
        let (big_endian, rest) = match s.as_bytes().first() {
            Some(b'>') => (true, &s[1..]),
            Some(b'<' | b'|' | b'=') => (cfg!(target_endian = "big") && s.starts_with('='), &s[1..]),
            _ => (false, s),
        };
        let bad = || format!("unsupported numpy dtype '{s}'");
        let mut chars = rest.chars();
        let code = chars.next().ok_or_else(bad)?;
        let n: usize = chars.as_str().parse().map_err(|_| bad())?;
        let (kind, size) = match (code, n) {
            ('b', 1) | ('?', 1) => (Kind::Bool, 1),
            ('i', 1 | 2 | 4 | 8) => (Kind::Int, n),
            ('u', 1 | 2 | 4 | 8) => (Kind::Uint, n),
            ('f', 4 | 8) => (Kind::Float, n),
            ('U', 1..) => (Kind::Unicode, n.checked_mul(4).ok_or_else(bad)?),
            ('S', 1..) => (Kind::Bytes, n),
            ('O', 4 | 8) => (Kind::Object, n),
            _ => return Err(bad()),
        };
        Ok(Dtype { kind, size, big_endian })
    }
}

/// Checks that `bytes` is exactly what `dtype` needs for `shape`.
fn check_size(dtype: Dtype, shape: &[usize], bytes: usize) -> std::result::Result<(), String> {
    let count = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or("array shape overflows")?;
    if dtype.kind == Kind::Object {
        return Err("object array without its element list".into());
    }
    let need = count.checked_mul(dtype.size).ok_or("array shape overflows")?;
    if bytes != need {
        return Err(format!("array data has {bytes} bytes, shape {shape:?} needs {need}"));
    }
    Ok(())
}

/// Decodes `raw` (numpy memory layout, Fortran order when `fortran`) into a C-order array.
fn decode_array(dtype: Dtype, shape: Vec<usize>, raw: &[u8], fortran: bool) -> std::result::Result<NdArray, String> {
    check_size(dtype, &shape, raw.len())?;
    let el = |c: &[u8]| -> [u8; 8] {
        let mut b = [0u8; 8];
        b[..c.len()].copy_from_slice(c);
        if dtype.big_endian {
            b[..c.len()].reverse();
        }
        b
    };
    let chunks = raw.chunks_exact(dtype.size.max(1));
    let data = match (dtype.kind, dtype.size) {
        (Kind::Bool, _) => ArrayData::Bool(raw.iter().map(|&b| b != 0).collect()),
        (Kind::Float, 4) => ArrayData::F32(chunks.map(|c| f32::from_le_bytes(el(c)[..4].try_into().unwrap_or_default())).collect()),
        (Kind::Float, _) => ArrayData::F64(chunks.map(|c| f64::from_le_bytes(el(c))).collect()),
        (Kind::Int, 8) => ArrayData::I64(chunks.map(|c| i64::from_le_bytes(el(c))).collect()),
        (Kind::Int, n) => ArrayData::I32(chunks.map(|c| sign_extend(i64::from_le_bytes(el(c)), n) as i32).collect()),
        (Kind::Uint, 8) => ArrayData::I64(chunks.map(|c| i64::try_from(u64::from_le_bytes(el(c)))).collect::<std::result::Result<_, _>>().map_err(|_| "uint64 value too large")?),
        (Kind::Uint, 4) => ArrayData::I64(chunks.map(|c| u64::from_le_bytes(el(c)) as i64).collect()),
        (Kind::Uint, _) => ArrayData::I32(chunks.map(|c| u64::from_le_bytes(el(c)) as i32).collect()),
        (Kind::Unicode, _) => ArrayData::Str(chunks.map(|c| ucs4(c, dtype.big_endian)).collect::<std::result::Result<_, _>>()?),
        (Kind::Bytes, _) => ArrayData::Str(chunks.map(|c| String::from_utf8_lossy(trim_nul(c)).into_owned()).collect()),
        (Kind::Object, _) => unreachable!("handled above"),
    };
    let data = if fortran && shape.len() > 1 { fortran_to_c(data, &shape) } else { data };
    Ok(NdArray { shape, data })
}

fn sign_extend(x: i64, bytes: usize) -> i64 {
    let shift = 64 - 8 * bytes as u32;
    (x << shift) >> shift
}

fn trim_nul(c: &[u8]) -> &[u8] {
    &c[..c.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1)]
}

fn ucs4(c: &[u8], big_endian: bool) -> std::result::Result<String, String> {
    let code = |w: &[u8]| {
        let b = [w[0], w[1], w[2], w[3]];
        if big_endian { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) }
    };
    let chars = c.chunks_exact(4).map(code).take_while(|&u| u != 0);
    chars.map(|u| char::from_u32(u).ok_or_else(|| format!("invalid unicode code point {u:#x}"))).collect()
}

fn fortran_to_c(data: ArrayData, shape: &[usize]) -> ArrayData {
    fn reorder<T: Clone>(v: Vec<T>, shape: &[usize]) -> Vec<T> {
        // Position i of the Fortran sequence has its first index varying fastest.
        let mut strides_c = vec![1usize; shape.len()];
        for d in (0..shape.len().saturating_sub(1)).rev() {
            strides_c[d] = strides_c[d + 1] * shape[d + 1];
        }
        let mut order: Vec<usize> = Vec::with_capacity(v.len());
        for i in 0..v.len() {
            let (mut rem, mut ci) = (i, 0);
            for (d, &s) in shape.iter().enumerate() {
                ci += (rem % s) * strides_c[d];
                rem /= s;
            }
            order.push(ci);
        }
        let mut out = v.clone();
        for (src, &dst) in order.iter().enumerate() {
            out[dst] = v[src].clone();
        }
        out
    }
    match data {
        ArrayData::Bool(v) => ArrayData::Bool(reorder(v, shape)),
        ArrayData::I32(v) => ArrayData::I32(reorder(v, shape)),
        ArrayData::I64(v) => ArrayData::I64(reorder(v, shape)),
        ArrayData::F32(v) => ArrayData::F32(reorder(v, shape)),
        ArrayData::F64(v) => ArrayData::F64(reorder(v, shape)),
        ArrayData::Str(v) => ArrayData::Str(reorder(v, shape)),
        ArrayData::Object(v) => ArrayData::Object(reorder(v, shape)),
    }
}

// ----------------------------------------------------------------------------------- the VM

/// The only globals a data file may name.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Callable {
    Reconstruct,
    FromBuffer,
    Scalar,
    NdArrayType,
    DtypeType,
    OrderedDict,
    CodecsEncode,
    BytesType,
    SetType,
    /// `copy_reg._reconstructor(cls, base, state)`: old-style object creation.
    Reconstructor,
    /// Classes whose instances are plain state (NEWOBJ + BUILD), read as the data they hold.
    Class(StateClass),
    /// `torch._utils._rebuild_tensor_v2(storage, offset, size, stride, requires_grad, hooks)`.
    RebuildTensor,
    /// `torch._utils._rebuild_parameter(tensor, requires_grad, hooks)`.
    RebuildParameter,
    /// A storage class named in a persistent id; never called.
    Storage(StorageDtype),
}

/// Objects of the legacy SMPL/MANO `.pkl` files (official-models.md §7.1): chumpy arrays and
/// scipy sparse matrices. Only their state is kept; no code of theirs is involved.
#[derive(Debug, Clone, Copy, PartialEq)]
enum StateClass {
    /// `chumpy.ch.Ch`: a leaf holding its value in `x`.
    ChumpyCh,
    /// `chumpy.reordering.Select`: `a.ravel()[idxs]` reshaped to `preferred_shape`.
    ChumpySelect,
    Csc,
    Csr,
}

impl std::fmt::Display for StateClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            StateClass::ChumpyCh => "chumpy Ch",
            StateClass::ChumpySelect => "chumpy Select",
            StateClass::Csc => "scipy csc_matrix",
            StateClass::Csr => "scipy csr_matrix",
        })
    }
}

const ALLOWED_GLOBALS: &[(&str, &str, Callable)] = &[
    ("numpy.core.multiarray", "_reconstruct", Callable::Reconstruct),
    ("numpy._core.multiarray", "_reconstruct", Callable::Reconstruct),
    ("numpy.core.multiarray", "scalar", Callable::Scalar),
    ("numpy._core.multiarray", "scalar", Callable::Scalar),
    ("numpy.core.numeric", "_frombuffer", Callable::FromBuffer),
    ("numpy._core.numeric", "_frombuffer", Callable::FromBuffer),
    ("numpy", "ndarray", Callable::NdArrayType),
    ("numpy", "dtype", Callable::DtypeType),
    ("collections", "OrderedDict", Callable::OrderedDict),
    ("_codecs", "encode", Callable::CodecsEncode),
    ("builtins", "bytes", Callable::BytesType),
    ("__builtin__", "bytes", Callable::BytesType),
    ("builtins", "bytearray", Callable::BytesType),
    ("__builtin__", "bytearray", Callable::BytesType),
    ("builtins", "set", Callable::SetType),
    ("__builtin__", "set", Callable::SetType),
    ("copy_reg", "_reconstructor", Callable::Reconstructor),
    ("copyreg", "_reconstructor", Callable::Reconstructor),
    ("chumpy.ch", "Ch", Callable::Class(StateClass::ChumpyCh)),
    ("chumpy.reordering", "Select", Callable::Class(StateClass::ChumpySelect)),
    ("scipy.sparse.csc", "csc_matrix", Callable::Class(StateClass::Csc)),
    ("scipy.sparse._csc", "csc_matrix", Callable::Class(StateClass::Csc)),
    ("scipy.sparse.csr", "csr_matrix", Callable::Class(StateClass::Csr)),
    ("scipy.sparse._csr", "csr_matrix", Callable::Class(StateClass::Csr)),
    ("torch._utils", "_rebuild_tensor_v2", Callable::RebuildTensor),
    ("torch._utils", "_rebuild_parameter", Callable::RebuildParameter),
    ("torch", "DoubleStorage", Callable::Storage(StorageDtype::F64)),
    ("torch", "FloatStorage", Callable::Storage(StorageDtype::F32)),
    ("torch", "HalfStorage", Callable::Storage(StorageDtype::F16)),
    ("torch", "BFloat16Storage", Callable::Storage(StorageDtype::BF16)),
    ("torch", "LongStorage", Callable::Storage(StorageDtype::I64)),
    ("torch", "IntStorage", Callable::Storage(StorageDtype::I32)),
    ("torch", "ShortStorage", Callable::Storage(StorageDtype::I16)),
    ("torch", "CharStorage", Callable::Storage(StorageDtype::I8)),
    ("torch", "ByteStorage", Callable::Storage(StorageDtype::U8)),
    ("torch", "BoolStorage", Callable::Storage(StorageDtype::Bool)),
];

type Id = usize;

/// A plain array as stored: decoded only when the value is built, so the arena never holds a
/// second copy of the data.
struct RawArray<'a> {
    dtype: Dtype,
    shape: Vec<usize>,
    raw: Cow<'a, [u8]>,
    fortran: bool,
}

impl<'a> RawArray<'a> {
    fn new(dtype: Dtype, shape: Vec<usize>, raw: Cow<'a, [u8]>, fortran: bool) -> VmResult<Self> {
        check_size(dtype, &shape, raw.len())?;
        Ok(RawArray { dtype, shape, raw, fortran })
    }
    fn decode(&self) -> VmResult<NdArray> {
        decode_array(self.dtype, self.shape.clone(), &self.raw, self.fortran)
    }
}

enum Obj<'a> {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Cow<'a, [u8]>),
    List(Vec<Id>),
    Tuple(Vec<Id>),
    Dict(Vec<(Id, Id)>),
    Global(Callable),
    Dtype(Dtype),
    /// `_reconstruct(ndarray, ...)` before BUILD gives it its state.
    EmptyArray,
    Array(RawArray<'a>),
    ObjectArray { shape: Vec<usize>, items: Vec<Id> },
    /// An instance of an allow-listed state class; `state` is set by BUILD.
    Instance { class: StateClass, state: Option<Id> },
    /// A persistent id of a torch file: a storage (data elsewhere in the file).
    Storage { key: String, dtype: StorageDtype, len: usize },
    Tensor(TensorRef),
}

/// Arena objects a pickle may create; far above any data file's needs.
const MAX_OBJECTS: usize = 1 << 22;
/// Nesting depth of the decoded value (also stops reference cycles).
const MAX_DEPTH: usize = 100;

struct Vm<'a> {
    input: &'a [u8],
    pos: usize,
    /// PyTorch persistent ids (storages) are read: only in [`load_torch`].
    torch: bool,
    arena: Vec<Obj<'a>>,
    stack: Vec<Id>,
    marks: Vec<usize>,
    memo: HashMap<u32, Id>,
}

type VmResult<T> = std::result::Result<T, String>;

/// Runs a pickle and returns the value it builds.
pub fn load(input: &[u8]) -> std::result::Result<Value, String> {
    run(input, false).map(|(v, _)| v)
}

/// Runs the pickle at the start of `input` as `torch.save` writes it: storages are persistent
/// ids and tensors [`Value::Tensor`] references to them (the caller reads their data). Returns
/// the value and the bytes the pickle took (a legacy file holds several pickles in a row).
pub fn load_torch(input: &[u8]) -> std::result::Result<(Value, usize), String> {
    run(input, true)
}

fn run(input: &[u8], torch: bool) -> std::result::Result<(Value, usize), String> {
    let mut vm = Vm { input, pos: 0, torch, arena: Vec::new(), stack: Vec::new(), marks: Vec::new(), memo: HashMap::new() };
    let root = vm.run().map_err(|e| format!("pickle, byte {}: {e}", vm.pos))?;
    let mut budget = 4 * input.len() + 1024;
    let v = vm.value(root, 0, &mut budget).map_err(|e| format!("pickle: {e}"))?;
    Ok((v, vm.pos))
}

impl<'a> Vm<'a> {
    fn take(&mut self, n: usize) -> VmResult<&'a [u8]> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.input.len()).ok_or("truncated pickle")?;
        let s = &self.input[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> VmResult<u8> {
        Ok(self.take(1)?[0])
    }
    fn fixed<const N: usize>(&mut self) -> VmResult<[u8; N]> {
        self.take(N)?.try_into().map_err(|_| "truncated pickle".to_string())
    }
    fn len32(&mut self) -> VmResult<usize> {
        Ok(u32::from_le_bytes(self.fixed()?) as usize)
    }
    fn len64(&mut self) -> VmResult<usize> {
        usize::try_from(u64::from_le_bytes(self.fixed()?)).map_err(|_| "length too large".into())
    }
    fn line(&mut self) -> VmResult<&'a str> {
        let rest = &self.input[self.pos..];
        let nl = rest.iter().take(512).position(|&b| b == b'\n').ok_or("unterminated text argument")?;
        let s = std::str::from_utf8(&rest[..nl]).map_err(|_| "text argument is not UTF-8")?;
        self.pos += nl + 1;
        Ok(s)
    }

    fn alloc(&mut self, o: Obj<'a>) -> VmResult<Id> {
        if self.arena.len() >= MAX_OBJECTS {
            return Err(format!("more than {MAX_OBJECTS} objects"));
        }
        self.arena.push(o);
        Ok(self.arena.len() - 1)
    }
    fn push(&mut self, o: Obj<'a>) -> VmResult<()> {
        let id = self.alloc(o)?;
        self.stack.push(id);
        Ok(())
    }
    fn pop(&mut self) -> VmResult<Id> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return Err("stack underflow".into());
        }
        self.stack.pop().ok_or_else(|| "stack underflow".into())
    }
    fn top(&self) -> VmResult<Id> {
        self.stack.last().copied().ok_or_else(|| "stack underflow".into())
    }
    fn pop_mark(&mut self) -> VmResult<Vec<Id>> {
        let m = self.marks.pop().ok_or("no MARK on the stack")?;
        Ok(self.stack.split_off(m.min(self.stack.len())))
    }
    fn memo_put(&mut self, key: u32) -> VmResult<()> {
        let id = self.top()?;
        self.memo.insert(key, id);
        Ok(())
    }
    fn memo_get(&mut self, key: u32) -> VmResult<()> {
        let id = *self.memo.get(&key).ok_or_else(|| format!("memo entry {key} was never stored"))?;
        self.stack.push(id);
        Ok(())
    }
    fn text(&mut self, n: usize) -> VmResult<Obj<'a>> {
        let s = std::str::from_utf8(self.take(n)?).map_err(|_| "string is not UTF-8")?;
        Ok(Obj::Str(s.to_string()))
    }
    /// Python 2 `str`: read as latin-1, as numpy's own loaders do.
    fn latin1(&mut self, n: usize) -> VmResult<Obj<'a>> {
        Ok(Obj::Str(self.take(n)?.iter().map(|&b| b as char).collect()))
    }
    fn bytes(&mut self, n: usize) -> VmResult<Obj<'a>> {
        Ok(Obj::Bytes(Cow::Borrowed(self.take(n)?)))
    }

    fn run(&mut self) -> VmResult<Id> {
        loop {
            let op = self.u8()?;
            if op == b'.' {
                return self.pop(); // STOP
            }
            match self.literal(op)? {
                Some(o) => self.push(o)?,
                None => self.structural(op)?,
            }
        }
    }

    /// Opcodes that read a constant and push it.
    fn literal(&mut self, op: u8) -> VmResult<Option<Obj<'a>>> {
        let o = match op {
            b'N' => Obj::None,
            0x88 => Obj::Bool(true),
            0x89 => Obj::Bool(false),
            b'J' => Obj::Int(i64::from(i32::from_le_bytes(self.fixed()?))),
            b'K' => Obj::Int(i64::from(self.u8()?)),
            b'M' => Obj::Int(i64::from(u16::from_le_bytes(self.fixed()?))),
            0x8a => {
                let n = usize::from(self.u8()?);
                self.long(n)?
            }
            0x8b => {
                let n = self.len32()?;
                self.long(n)?
            }
            b'G' => Obj::Float(f64::from_be_bytes(self.fixed()?)),
            b'X' => {
                let n = self.len32()?;
                self.text(n)?
            }
            0x8c => {
                let n = usize::from(self.u8()?);
                self.text(n)?
            }
            0x8d => {
                let n = self.len64()?;
                self.text(n)?
            }
            b'C' => {
                let n = usize::from(self.u8()?);
                self.bytes(n)?
            }
            b'B' => {
                let n = self.len32()?;
                self.bytes(n)?
            }
            0x8e | 0x96 => {
                let n = self.len64()?; // BINBYTES8, BYTEARRAY8
                self.bytes(n)?
            }
            b'U' => {
                let n = usize::from(self.u8()?);
                self.latin1(n)?
            }
            b'T' => {
                let n = usize::try_from(i32::from_le_bytes(self.fixed()?)).map_err(|_| "negative string length")?;
                self.latin1(n)?
            }
            b')' => Obj::Tuple(vec![]),
            b']' => Obj::List(vec![]),
            b'}' => Obj::Dict(vec![]),
            b'c' => {
                let module = self.line()?;
                let name = self.line()?;
                Obj::Global(resolve(module, name)?)
            }
            _ => return Ok(None),
        };
        Ok(Some(o))
    }

    /// Opcodes that rearrange the stack, build containers or call.
    fn structural(&mut self, op: u8) -> VmResult<()> {
        match op {
            0x80 => {
                self.take(1)?; // PROTO
            }
            0x95 => {
                self.take(8)?; // FRAME: a read-ahead hint
            }
            b'(' => self.marks.push(self.stack.len()),
            b'0' => {
                self.pop()?;
            }
            b'1' => {
                self.pop_mark()?;
            }
            b'2' => {
                let top = self.top()?;
                self.stack.push(top)
            }
            b't' | b'l' => {
                let items = self.pop_mark()?;
                self.push(if op == b't' { Obj::Tuple(items) } else { Obj::List(items) })?
            }
            0x85..=0x87 => {
                let items = self.pop_n(usize::from(op - 0x84))?;
                self.push(Obj::Tuple(items))?
            }
            b'a' => {
                let v = self.pop()?;
                self.extend_list(vec![v])?
            }
            b'e' => {
                let items = self.pop_mark()?;
                self.extend_list(items)?
            }
            b'd' => {
                let items = self.pop_mark()?;
                self.push(Obj::Dict(vec![]))?;
                self.set_items(items)?
            }
            b's' => {
                let kv = self.pop_n(2)?;
                self.set_items(kv)?
            }
            b'u' => {
                let items = self.pop_mark()?;
                self.set_items(items)?
            }
            0x93 => self.stack_global()?,
            0x94 => self.memo_put(u32::try_from(self.memo.len()).map_err(|_| "memo full")?)?,
            b'q' => {
                let k = self.u8()?;
                self.memo_put(u32::from(k))?
            }
            b'r' => {
                let k = u32::from_le_bytes(self.fixed()?);
                self.memo_put(k)?
            }
            b'h' => {
                let k = self.u8()?;
                self.memo_get(u32::from(k))?
            }
            b'j' => {
                let k = u32::from_le_bytes(self.fixed()?);
                self.memo_get(k)?
            }
            b'R' | 0x81 => {
                let args = self.pop()?; // REDUCE, NEWOBJ: both call an allow-listed callable
                let f = self.pop()?;
                let o = self.call(f, args)?;
                self.push(o)?
            }
            b'b' => {
                let state = self.pop()?;
                let target = self.top()?;
                self.build(target, state)?
            }
            b'Q' if self.torch => {
                let pid = self.pop()?; // BINPERSID
                let o = self.storage(pid)?;
                self.push(o)?
            }
            _ => return Err(format!("unsupported pickle opcode {op:#04x}")),
        }
        Ok(())
    }

    fn stack_global(&mut self) -> VmResult<()> {
        let name = self.pop()?;
        let module = self.pop()?;
        let (Obj::Str(m), Obj::Str(n)) = (&self.arena[module], &self.arena[name]) else {
            return Err("STACK_GLOBAL needs two strings".into());
        };
        let g = resolve(m, n)?;
        self.push(Obj::Global(g))
    }

    fn pop_n(&mut self, n: usize) -> VmResult<Vec<Id>> {
        let mut items = (0..n).map(|_| self.pop()).collect::<VmResult<Vec<_>>>()?;
        items.reverse();
        Ok(items)
    }

    fn long(&mut self, n: usize) -> VmResult<Obj<'a>> {
        let b = self.take(n)?;
        if n > 8 {
            return Err(format!("integer of {n} bytes is too large"));
        }
        let mut a = if b.last().is_some_and(|&x| x & 0x80 != 0) { [0xffu8; 8] } else { [0u8; 8] };
        a[..n].copy_from_slice(b);
        Ok(Obj::Int(i64::from_le_bytes(a)))
    }

    fn extend_list(&mut self, items: Vec<Id>) -> VmResult<()> {
        let top = self.top()?;
        match &mut self.arena[top] {
            Obj::List(l) => {
                l.extend(items);
                Ok(())
            }
            _ => Err("APPEND to something that is not a list".into()),
        }
    }

    fn set_items(&mut self, items: Vec<Id>) -> VmResult<()> {
        if !items.len().is_multiple_of(2) {
            return Err("odd number of dict items".into());
        }
        let top = self.top()?;
        match &mut self.arena[top] {
            Obj::Dict(d) => {
                d.extend(items.chunks_exact(2).map(|kv| (kv[0], kv[1])));
                Ok(())
            }
            _ => Err("SETITEM on something that is not a dict".into()),
        }
    }

    fn tuple(&self, id: Id, what: &str) -> VmResult<&[Id]> {
        match &self.arena[id] {
            Obj::Tuple(t) => Ok(t),
            _ => Err(format!("{what}: arguments are not a tuple")),
        }
    }

    fn int(&self, id: Id) -> Option<i64> {
        match self.arena[id] {
            Obj::Int(i) => Some(i),
            Obj::Bool(b) => Some(i64::from(b)),
            _ => None,
        }
    }

    fn shape(&self, id: Id) -> VmResult<Vec<usize>> {
        let dims = match &self.arena[id] {
            Obj::Tuple(t) | Obj::List(t) => t.clone(),
            Obj::Int(_) => vec![id],
            _ => return Err("array shape is not a tuple".into()),
        };
        dims.iter().map(|&d| self.int(d).and_then(|x| usize::try_from(x).ok()).ok_or_else(|| "bad array dimension".to_string())).collect()
    }

    /// Raw array bytes: `bytes`, or a Python 2 latin-1 `str`.
    fn raw(&self, id: Id) -> VmResult<Cow<'a, [u8]>> {
        match &self.arena[id] {
            Obj::Bytes(b) => Ok(b.clone()),
            Obj::Str(s) => s.chars().map(|c| u8::try_from(u32::from(c)).map_err(|_| "array data string is not latin-1".to_string())).collect::<VmResult<Vec<u8>>>().map(Cow::Owned),
            _ => Err("array data is not bytes".into()),
        }
    }

    fn call(&mut self, f: Id, args: Id) -> VmResult<Obj<'a>> {
        let Obj::Global(callable) = self.arena[f] else { return Err("call of something that is not an allowed global".into()) };
        let a = self.tuple(args, &format!("{callable:?}"))?.to_vec();
        let arg = |i: usize| a.get(i).copied().ok_or_else(|| format!("{callable:?}: missing argument {i}"));
        match callable {
            Callable::Reconstruct => match self.arena[arg(0)?] {
                Obj::Global(Callable::NdArrayType) => Ok(Obj::EmptyArray),
                _ => Err("_reconstruct of a class other than numpy.ndarray".into()),
            },
            Callable::DtypeType => match &self.arena[arg(0)?] {
                Obj::Str(s) => Ok(Obj::Dtype(Dtype::parse(s)?)),
                _ => Err("dtype name is not a string".into()),
            },
            Callable::Scalar => self.scalar(arg(0)?, arg(1)?),
            Callable::FromBuffer => self.frombuffer_call(arg(0)?, arg(1)?, arg(2)?, arg(3)?),
            Callable::OrderedDict => self.ordered_dict(a.first().copied()),
            Callable::CodecsEncode => match (&self.arena[arg(0)?], &self.arena[arg(1)?]) {
                (Obj::Str(_), Obj::Str(enc)) if enc == "latin1" || enc == "latin-1" => Ok(Obj::Bytes(self.raw(arg(0)?)?)),
                _ => Err("_codecs.encode is only read for latin-1 strings".into()),
            },
            Callable::BytesType => match a.first() {
                None => Ok(Obj::Bytes(Cow::Borrowed(&[]))),
                Some(&b) => Ok(Obj::Bytes(self.raw(b)?)),
            },
            Callable::NdArrayType => Err("numpy.ndarray called directly".into()),
            Callable::SetType => match a.first().map(|&i| &self.arena[i]) {
                None => Ok(Obj::List(vec![])),
                Some(Obj::List(items) | Obj::Tuple(items)) => Ok(Obj::List(items.clone())),
                Some(_) => Err("set() of something that is not a list".into()),
            },
            Callable::Reconstructor => match self.arena[arg(0)?] {
                Obj::Global(Callable::Class(class)) => Ok(Obj::Instance { class, state: None }),
                _ => Err("copy_reg._reconstructor of a class that is not allowed".into()),
            },
            Callable::Class(class) => Ok(Obj::Instance { class, state: None }),
            Callable::RebuildTensor => self.rebuild_tensor(&a),
            Callable::RebuildParameter => match &self.arena[arg(0)?] {
                Obj::Tensor(t) => Ok(Obj::Tensor(t.clone())),
                _ => Err("_rebuild_parameter of something that is not a tensor".into()),
            },
            Callable::Storage(_) => Err("a torch storage class called directly".into()),
        }
    }

    /// `('storage', StorageClass, key, location, numel[, view_metadata])`.
    fn storage(&self, pid: Id) -> VmResult<Obj<'a>> {
        let t = self.tuple(pid, "persistent id")?;
        let field = |i: usize| t.get(i).map(|&x| &self.arena[x]);
        if !matches!(field(0), Some(Obj::Str(s)) if s == "storage") {
            return Err("a persistent id that is not a torch storage".into());
        }
        let Some(&Obj::Global(Callable::Storage(dtype))) = field(1) else { return Err("a storage of an unknown type".into()) };
        let key = match field(2) {
            Some(Obj::Str(k)) => k.clone(),
            Some(Obj::Int(k)) => k.to_string(),
            _ => return Err("a storage whose key is not a string".into()),
        };
        let len = t.get(4).and_then(|&x| self.int(x)).and_then(|x| usize::try_from(x).ok()).ok_or("a storage without a size")?;
        if t.get(5).is_some_and(|&x| !matches!(self.arena[x], Obj::None)) {
            return Err(format!("storage {key} is a view into another storage (not supported)"));
        }
        Ok(Obj::Storage { key, dtype, len })
    }

    fn rebuild_tensor(&self, a: &[Id]) -> VmResult<Obj<'a>> {
        let (Some(&s), Some(&off), Some(&size), Some(&stride)) = (a.first(), a.get(1), a.get(2), a.get(3)) else {
            return Err("_rebuild_tensor_v2 needs storage, offset, size and stride".into());
        };
        let Obj::Storage { key, dtype, len } = &self.arena[s] else { return Err("_rebuild_tensor_v2 of something that is not a storage".into()) };
        let offset = self.int(off).and_then(|x| usize::try_from(x).ok()).ok_or("tensor offset is not a count")?;
        let (shape, stride) = (self.shape(size)?, self.shape(stride)?);
        if shape.len() != stride.len() {
            return Err(format!("tensor of storage {key}: size {shape:?} and stride {stride:?} differ in length"));
        }
        let last = shape.iter().zip(&stride).try_fold(offset, |m, (&n, &st)| if n == 0 { Some(m) } else { m.checked_add((n - 1).checked_mul(st)?) });
        if shape.iter().all(|&n| n > 0) && last.is_none_or(|l| l >= *len) {
            return Err(format!("tensor of storage {key} reaches beyond its {len} elements"));
        }
        Ok(Obj::Tensor(TensorRef { storage: key.clone(), dtype: *dtype, storage_len: *len, offset, shape, stride }))
    }

    fn dtype(&self, id: Id) -> VmResult<Dtype> {
        match self.arena[id] {
            Obj::Dtype(d) => Ok(d),
            _ => Err("expected a numpy dtype".into()),
        }
    }

    /// `numpy.core.multiarray.scalar(dtype, bytes)`: a numpy scalar becomes a plain number.
    fn scalar(&self, dtype: Id, data: Id) -> VmResult<Obj<'a>> {
        let a = decode_array(self.dtype(dtype)?, vec![], &self.raw(data)?, false)?;
        Ok(match a.data {
            ArrayData::Bool(v) => Obj::Bool(v[0]),
            ArrayData::I32(v) => Obj::Int(i64::from(v[0])),
            ArrayData::I64(v) => Obj::Int(v[0]),
            ArrayData::F32(v) => Obj::Float(f64::from(v[0])),
            ArrayData::F64(v) => Obj::Float(v[0]),
            ArrayData::Str(mut v) => Obj::Str(v.swap_remove(0)),
            ArrayData::Object(_) => return Err("object scalar".into()),
        })
    }

    /// Protocol 5: `_frombuffer(buffer, dtype, shape, order)`.
    fn frombuffer_call(&self, buf: Id, dtype: Id, shape: Id, order: Id) -> VmResult<Obj<'a>> {
        let fortran = matches!(&self.arena[order], Obj::Str(s) if s == "F");
        Ok(Obj::Array(RawArray::new(self.dtype(dtype)?, self.shape(shape)?, self.raw(buf)?, fortran)?))
    }

    fn ordered_dict(&self, items: Option<Id>) -> VmResult<Obj<'a>> {
        let Some(items) = items else { return Ok(Obj::Dict(vec![])) };
        let (Obj::List(pairs) | Obj::Tuple(pairs)) = &self.arena[items] else { return Err("OrderedDict of a non-list".into()) };
        let pair = |&p: &Id| match &self.arena[p] {
            Obj::Tuple(kv) if kv.len() == 2 => Ok((kv[0], kv[1])),
            _ => Err("OrderedDict item is not a pair".to_string()),
        };
        Ok(Obj::Dict(pairs.iter().map(pair).collect::<VmResult<_>>()?))
    }

    fn build(&mut self, target: Id, state: Id) -> VmResult<()> {
        let built = match &self.arena[target] {
            Obj::Dtype(d) => Obj::Dtype(self.dtype_state(*d, state)?),
            Obj::EmptyArray => self.array_state(state)?,
            // an OrderedDict's attributes (a torch state dict's `_metadata`) are not data
            Obj::Dict(_) if matches!(self.arena[state], Obj::None | Obj::Dict(_)) => return Ok(()),
            Obj::Instance { class, .. } => Obj::Instance { class: *class, state: Some(state) },
            _ => return Err("BUILD on an object that takes no state".into()),
        };
        self.arena[target] = built;
        Ok(())
    }

    /// dtype state `(version, byteorder, ...)`: only the byte order matters for plain dtypes.
    fn dtype_state(&self, mut d: Dtype, state: Id) -> VmResult<Dtype> {
        let t = self.tuple(state, "dtype state")?;
        if let Some(Obj::Str(order)) = t.get(1).map(|&i| &self.arena[i]) {
            d.big_endian = order == ">" || (order == "=" && cfg!(target_endian = "big"));
        }
        if t.len() > 3 && !matches!(self.arena[t[3]], Obj::None) {
            return Err("structured numpy dtypes are not supported".into());
        }
        Ok(d)
    }

    /// ndarray state `([version,] shape, dtype, is_fortran, data)`.
    fn array_state(&self, state: Id) -> VmResult<Obj<'a>> {
        let t = self.tuple(state, "array state")?;
        let t = match t.len() {
            5 => &t[1..],
            4 => t,
            n => return Err(format!("array state has {n} fields")),
        };
        let (shape, dtype) = (self.shape(t[0])?, self.dtype(t[1])?);
        let fortran = self.int(t[2]).ok_or("array order flag is not a bool")? != 0;
        if dtype.kind != Kind::Object {
            return Ok(Obj::Array(RawArray::new(dtype, shape, self.raw(t[3])?, fortran)?));
        }
        let Obj::List(items) = &self.arena[t[3]] else { return Err("object array data is not a list".into()) };
        let count = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or("array shape overflows")?;
        if items.len() != count {
            return Err(format!("object array of shape {shape:?} holds {} items", items.len()));
        }
        Ok(Obj::ObjectArray { shape, items: items.clone() })
    }

    /// Arena object → owned value; `budget` bounds the copies that shared references cause.
    fn value(&self, id: Id, depth: usize, budget: &mut usize) -> VmResult<Value> {
        if depth > MAX_DEPTH {
            return Err(format!("nested deeper than {MAX_DEPTH} levels"));
        }
        let cost = match &self.arena[id] {
            Obj::Bytes(b) => b.len(),
            Obj::Str(s) => s.len(),
            Obj::Array(a) => a.raw.len(),
            _ => 1,
        };
        *budget = budget.checked_sub(cost.max(1)).ok_or("shared references expand beyond the input size")?;
        let many = |ids: &[Id], budget: &mut usize| ids.iter().map(|&i| self.value(i, depth + 1, budget)).collect::<VmResult<Vec<_>>>();
        Ok(match &self.arena[id] {
            Obj::None => Value::None,
            Obj::Bool(b) => Value::Bool(*b),
            Obj::Int(i) => Value::Int(*i),
            Obj::Float(x) => Value::Float(*x),
            Obj::Str(s) => Value::Str(s.clone()),
            Obj::Bytes(b) => Value::Bytes(b.to_vec()),
            Obj::List(l) => Value::List(many(l, budget)?),
            Obj::Tuple(t) => Value::Tuple(many(t, budget)?),
            Obj::Dict(d) => {
                let mut out = Vec::with_capacity(d.len());
                for &(k, v) in d {
                    out.push((self.value(k, depth + 1, budget)?, self.value(v, depth + 1, budget)?));
                }
                Value::Dict(out)
            }
            Obj::Array(a) => Value::Array(a.decode()?),
            Obj::ObjectArray { shape, items } => Value::Array(NdArray { shape: shape.clone(), data: ArrayData::Object(many(items, budget)?) }),
            Obj::Global(g) => return Err(format!("the pickle returns the global {g:?} itself, not data")),
            Obj::Dtype(_) => return Err("a bare numpy dtype is not data".into()),
            Obj::EmptyArray => return Err("an array was never given its data (BUILD missing)".into()),
            Obj::Instance { class, state } => {
                let state = state.ok_or_else(|| format!("a {class} object was never given its state"))?;
                Value::Array(self.instance(*class, state, depth, budget)?)
            }
            Obj::Tensor(t) => Value::Tensor(t.clone()),
            Obj::Storage { key, .. } => return Err(format!("a bare storage ({key}) is not data")),
        })
    }

    /// The array a chumpy object or scipy sparse matrix holds.
    fn instance(&self, class: StateClass, state: Id, depth: usize, budget: &mut usize) -> VmResult<NdArray> {
        let field = |key: &str, budget: &mut usize| -> VmResult<Value> {
            let Obj::Dict(items) = &self.arena[state] else { return Err(format!("{class} state is not a dict")) };
            let (_, v) = items
                .iter()
                .find(|(k, _)| matches!(&self.arena[*k], Obj::Str(s) if s == key))
                .ok_or_else(|| format!("{class} state has no '{key}'"))?;
            self.value(*v, depth + 1, budget)
        };
        let numbers = |v: Value, what: &str| -> VmResult<Vec<f64>> {
            let n = match &v {
                Value::Array(a) => a.to_f64(),
                Value::Tuple(items) | Value::List(items) => items.iter().map(Value::as_f64).collect(),
                other => other.as_f64().map(|x| vec![x]),
            };
            n.ok_or_else(|| format!("{class} '{what}' is not numeric"))
        };
        let ints = |v: Value, what: &str| -> VmResult<Vec<usize>> {
            numbers(v, what)?.into_iter().map(|x| if x >= 0.0 && x.fract() == 0.0 { Ok(x as usize) } else { Err(format!("{class} '{what}' holds {x}")) }).collect()
        };
        match class {
            StateClass::ChumpyCh => match field("x", budget)? {
                Value::Array(a) => Ok(a),
                other => Ok(NdArray { shape: vec![], data: ArrayData::F64(vec![other.as_f64().ok_or("chumpy 'x' is not numeric")?]) }),
            },
            StateClass::ChumpySelect => {
                let a = numbers(field("a", budget)?, "a")?;
                let idxs = ints(field("idxs", budget)?, "idxs")?;
                let shape = ints(field("preferred_shape", budget)?, "preferred_shape")?;
                if shape.iter().product::<usize>() != idxs.len() || idxs.iter().any(|&i| i >= a.len()) {
                    return Err(format!("chumpy Select of {} indices into {} values as shape {shape:?}", idxs.len(), a.len()));
                }
                Ok(NdArray { shape, data: ArrayData::F64(idxs.iter().map(|&i| a[i]).collect()) })
            }
            StateClass::Csc | StateClass::Csr => {
                let shape = ints(field("_shape", budget)?, "_shape")?;
                let (data, indices, indptr) = (numbers(field("data", budget)?, "data")?, ints(field("indices", budget)?, "indices")?, ints(field("indptr", budget)?, "indptr")?);
                sparse_to_dense(class == StateClass::Csc, &shape, &data, &indices, &indptr)
            }
        }
    }
}

/// A scipy CSC (by columns) or CSR (by rows) matrix as a dense C-order array.
fn sparse_to_dense(by_columns: bool, shape: &[usize], data: &[f64], indices: &[usize], indptr: &[usize]) -> VmResult<NdArray> {
    let [rows, cols] = shape else { return Err(format!("sparse matrix of shape {shape:?}")) };
    let (outer, inner) = if by_columns { (*cols, *rows) } else { (*rows, *cols) };
    let n = rows.checked_mul(*cols).filter(|&n| n <= 1 << 28).ok_or("sparse matrix too large to make dense")?;
    let ok = indptr.len() == outer + 1 && indptr.windows(2).all(|w| w[0] <= w[1]) && indptr[outer] <= data.len().min(indices.len());
    if !ok || indices.iter().any(|&i| i >= inner) {
        return Err("sparse matrix with inconsistent indices".into());
    }
    let mut dense = vec![0.0; n];
    for o in 0..outer {
        for k in indptr[o]..indptr[o + 1] {
            let (r, c) = if by_columns { (indices[k], o) } else { (o, indices[k]) };
            dense[r * cols + c] += data[k];
        }
    }
    Ok(NdArray { shape: vec![*rows, *cols], data: ArrayData::F64(dense) })
}

fn resolve(module: &str, name: &str) -> VmResult<Callable> {
    ALLOWED_GLOBALS
        .iter()
        .find(|(m, n, _)| *m == module && *n == name)
        .map(|&(_, _, c)| c)
        .ok_or_else(|| format!("global '{module}.{name}' is not allowed: only numpy arrays, torch tensors, plain containers and the chumpy leaves and scipy sparse matrices of model files are read (a data file never runs code)"))
}

// ------------------------------------------------------------------------------------ .npz

/// Reads one `.npy` member: plain arrays directly, object arrays through the pickle VM.
pub fn read_npy<R: Read>(npy: NpyFile<R>) -> std::result::Result<Value, String> {
    let shape = npy.shape().iter().map(|&d| usize::try_from(d).map_err(|_| "array too large".to_string())).collect::<std::result::Result<Vec<_>, _>>()?;
    let fortran = npy.order() == Order::Fortran;
    let DType::Plain(t) = npy.dtype() else { return Err("structured arrays are not supported".into()) };
    let pickled = t.uses_pickled_array();
    let mut raw = Vec::new();
    npy.into_inner().read_to_end(&mut raw).map_err(|e| format!("cannot read the data: {e}"))?;
    if pickled {
        return load(&raw);
    }
    Ok(Value::Array(decode_array(Dtype::parse(&t.to_string())?, shape, &raw, fortran)?))
}

/// An `.npz` archive whose members are read as [`Value`]s; errors name the file and the key.
pub struct NpzValues {
    path: PathBuf,
    zip: NpzArchive<BufReader<std::fs::File>>,
}

impl NpzValues {
    pub fn open(path: &Path) -> Result<Self> {
        let meta = std::fs::metadata(path).map_err(|e| ModelError::io(path, e))?;
        if meta.len() == 0 {
            return Err(ModelError::invalid(path, "the file is empty"));
        }
        let zip = NpzArchive::open(path).map_err(|e| ModelError::invalid(path, format!("not a valid .npz (zip) archive: {e}")))?;
        Ok(NpzValues { path: path.to_path_buf(), zip })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn has(&self, key: &str) -> bool {
        self.zip.array_names().any(|n| n == key)
    }

    pub fn get(&mut self, key: &str) -> Result<Option<Value>> {
        let path = self.path.clone();
        let err = |e: String| ModelError::invalid(&path, format!("key '{key}': {e}"));
        let Some(npy) = self.zip.by_name(key).map_err(|e| err(e.to_string()))? else { return Ok(None) };
        read_npy(npy).map(Some).map_err(err)
    }

    pub fn require(&mut self, key: &str) -> Result<Value> {
        self.get(key)?.ok_or_else(|| ModelError::invalid(&self.path, format!("missing key '{key}'")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `torch.save({"a": t.T-view of a 3×2 storage, "n": int64 scalar})`'s data.pkl, as
    /// tests/torch_format.py writes it (an OrderedDict with `_metadata`, BINPERSID storages).
    const TORCH_PKL: &[u8] = &[
        0x80, 0x02, 0x63, 0x63, 0x6f, 0x6c, 0x6c, 0x65, 0x63, 0x74, 0x69, 0x6f, 0x6e, 0x73, 0x0a, 0x4f, 0x72, 0x64, 0x65, 0x72,
        0x65, 0x64, 0x44, 0x69, 0x63, 0x74, 0x0a, 0x71, 0x00, 0x29, 0x52, 0x71, 0x01, 0x28, 0x58, 0x01, 0x00, 0x00, 0x00, 0x61,
        0x71, 0x02, 0x63, 0x74, 0x6f, 0x72, 0x63, 0x68, 0x2e, 0x5f, 0x75, 0x74, 0x69, 0x6c, 0x73, 0x0a, 0x5f, 0x72, 0x65, 0x62,
        0x75, 0x69, 0x6c, 0x64, 0x5f, 0x74, 0x65, 0x6e, 0x73, 0x6f, 0x72, 0x5f, 0x76, 0x32, 0x0a, 0x71, 0x03, 0x28, 0x28, 0x58,
        0x07, 0x00, 0x00, 0x00, 0x73, 0x74, 0x6f, 0x72, 0x61, 0x67, 0x65, 0x71, 0x04, 0x63, 0x74, 0x6f, 0x72, 0x63, 0x68, 0x0a,
        0x46, 0x6c, 0x6f, 0x61, 0x74, 0x53, 0x74, 0x6f, 0x72, 0x61, 0x67, 0x65, 0x0a, 0x71, 0x05, 0x58, 0x01, 0x00, 0x00, 0x00,
        0x30, 0x71, 0x06, 0x58, 0x03, 0x00, 0x00, 0x00, 0x63, 0x70, 0x75, 0x71, 0x07, 0x4b, 0x06, 0x74, 0x71, 0x08, 0x51, 0x4b,
        0x00, 0x4b, 0x02, 0x4b, 0x03, 0x86, 0x71, 0x09, 0x4b, 0x01, 0x4b, 0x02, 0x86, 0x71, 0x0a, 0x89, 0x68, 0x00, 0x29, 0x52,
        0x71, 0x0b, 0x74, 0x71, 0x0c, 0x52, 0x71, 0x0d, 0x58, 0x01, 0x00, 0x00, 0x00, 0x6e, 0x71, 0x0e, 0x68, 0x03, 0x28, 0x28,
        0x68, 0x04, 0x63, 0x74, 0x6f, 0x72, 0x63, 0x68, 0x0a, 0x4c, 0x6f, 0x6e, 0x67, 0x53, 0x74, 0x6f, 0x72, 0x61, 0x67, 0x65,
        0x0a, 0x71, 0x0f, 0x58, 0x01, 0x00, 0x00, 0x00, 0x31, 0x71, 0x10, 0x68, 0x07, 0x4b, 0x01, 0x74, 0x71, 0x11, 0x51, 0x4b,
        0x00, 0x29, 0x29, 0x89, 0x68, 0x00, 0x29, 0x52, 0x71, 0x12, 0x74, 0x71, 0x13, 0x52, 0x71, 0x14, 0x75, 0x7d, 0x71, 0x15,
        0x58, 0x09, 0x00, 0x00, 0x00, 0x5f, 0x6d, 0x65, 0x74, 0x61, 0x64, 0x61, 0x74, 0x61, 0x71, 0x16, 0x68, 0x00, 0x29, 0x52,
        0x71, 0x17, 0x58, 0x00, 0x00, 0x00, 0x00, 0x71, 0x18, 0x7d, 0x71, 0x19, 0x58, 0x07, 0x00, 0x00, 0x00, 0x76, 0x65, 0x72,
        0x73, 0x69, 0x6f, 0x6e, 0x71, 0x1a, 0x4b, 0x01, 0x73, 0x73, 0x73, 0x62, 0x2e,
    ];

    #[test]
    fn torch_state_dicts_give_tensor_references() {
        let (v, used) = load_torch(TORCH_PKL).unwrap();
        assert_eq!(used, TORCH_PKL.len());
        let Some(Value::Tensor(a)) = v.get("a") else { panic!("{v:?}") };
        assert_eq!((a.storage.as_str(), a.dtype, a.storage_len, a.offset), ("0", StorageDtype::F32, 6, 0));
        assert_eq!((a.shape.clone(), a.stride.clone()), (vec![2, 3], vec![1, 2]));
        let Some(Value::Tensor(n)) = v.get("n") else { panic!("{v:?}") };
        assert_eq!((n.dtype, n.storage_len, n.shape.len()), (StorageDtype::I64, 1, 0));
        // outside a torch checkpoint a persistent id is not data
        assert!(load(TORCH_PKL).unwrap_err().contains("0x51"));
        // a tensor that reaches beyond its storage is refused (storage "0" said to hold 5 elements)
        let mut short = TORCH_PKL.to_vec();
        let at = short.windows(4).position(|w| w == [b'q', 0x07, b'K', 6]).unwrap();
        short[at + 3] = 5;
        assert!(load_torch(&short).unwrap_err().contains("beyond its 5 elements"));
    }

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.split_whitespace().collect();
        (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
    }

    /// The pickle of `np.save(np.array({"params": {"transl": np.arange(6, dtype=np.float32)
    /// .reshape(2, 3)}, "vtemp": "tools/x.ply"}, dtype=object))` (protocol 3), opcode by opcode.
    fn grab_like() -> Vec<u8> {
        let mut p = hex("8003");
        p.extend(b"cnumpy.core.multiarray\n_reconstruct\nq\x00cnumpy\nndarray\nq\x01K\x00\x85q\x02C\x01bq\x03\x87q\x04Rq\x05(K\x01)cnumpy\ndtype\nq\x06X\x02\x00\x00\x00O8q\x07\x89\x88\x87q\x08Rq\x09(K\x03X\x01\x00\x00\x00|q\x0aNNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x3ftq\x0bb\x89]q\x0c}q\x0d(X\x06\x00\x00\x00paramsq\x0e}q\x0fX\x06\x00\x00\x00translq\x10h\x00h\x01K\x00\x85q\x11h\x03\x87q\x12Rq\x13(K\x01K\x02K\x03\x86q\x14h\x06X\x02\x00\x00\x00f4q\x15\x89\x88\x87q\x16Rq\x17(K\x03X\x01\x00\x00\x00<q\x18NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tq\x19b\x89C\x18");
        for v in [0f32, 1.0, 2.0, 3.0, 4.0, 5.0] {
            p.extend(v.to_le_bytes());
        }
        p.extend(b"q\x1atq\x1bbsX\x05\x00\x00\x00vtempq\x1cX\x0b\x00\x00\x00tools/x.plyq\x1duatq\x1eb.");
        p
    }

    #[test]
    fn reads_a_numpy_object_array_holding_a_dict() {
        let v = load(&grab_like()).unwrap();
        let transl = v.item().get("params").unwrap().get("transl").unwrap().as_array().unwrap();
        assert_eq!(transl.shape, vec![2, 3]);
        assert_eq!(transl.data, ArrayData::F32(vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]));
        assert_eq!(v.item().get("vtemp").unwrap().as_str(), Some("tools/x.ply"));
    }

    #[test]
    fn protocol_5_frombuffer_and_scalars() {
        // pickle.dumps(np.arange(3.0), protocol=5) with MEMOIZE/FRAME/STACK_GLOBAL/BYTEARRAY8.
        let mut p = hex("8005 95 8b00000000000000");
        p.extend(b"\x8c\x12numpy.core.numeric\x94\x8c\x0b_frombuffer\x94\x93\x94(\x96\x18\x00\x00\x00\x00\x00\x00\x00");
        for v in [0f64, 1.0, 2.0] {
            p.extend(v.to_le_bytes());
        }
        p.extend(b"\x94\x8c\x05numpy\x94\x8c\x05dtype\x94\x93\x94\x8c\x02f8\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01<\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94bK\x03\x85\x94\x8c\x01C\x94t\x94R\x94.");
        let v = load(&p).unwrap();
        assert_eq!(v.as_array().unwrap().data, ArrayData::F64(vec![0.0, 1.0, 2.0]));
        // pickle.dumps(np.float64(120.0), protocol=2) style: scalar(dtype, bytes) via _codecs.
        let mut s = b"\x80\x02cnumpy.core.multiarray\nscalar\nq\x00cnumpy\ndtype\nq\x01X\x02\x00\x00\x00f8q\x02\x89\x88\x87q\x03Rq\x04(K\x03X\x01\x00\x00\x00<q\x05NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tq\x06bc_codecs\nencode\nq\x07X".to_vec();
        let latin: String = 120f64.to_le_bytes().iter().map(|&b| b as char).collect();
        let utf8 = latin.as_bytes();
        s.extend((utf8.len() as u32).to_le_bytes());
        s.extend(utf8);
        s.extend(b"X\x06\x00\x00\x00latin1\x86Rq\x08\x86Rq\x09.");
        assert_eq!(load(&s).unwrap(), Value::Float(120.0));
    }

    #[test]
    fn memoised_dtype_keeps_the_byte_order_set_by_build() {
        // Two big-endian int32 arrays sharing one memoised dtype, inside a list.
        let arr = |first: bool| {
            let mut a: Vec<u8> = b"h\x00h\x01K\x00\x85C\x01b\x87R(K\x01K\x02\x85".to_vec();
            if first {
                a.extend(b"cnumpy\ndtype\nq\x02U\x02i4\x89\x88\x87Rq\x03(K\x03U\x01>NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb");
            } else {
                a.extend(b"h\x03");
            }
            a.extend(b"\x89U\x08\x00\x00\x00\x01\x00\x00\x01\x00tb");
            a
        };
        let mut p = b"\x80\x02cnumpy.core.multiarray\n_reconstruct\nq\x00cnumpy\nndarray\nq\x01(".to_vec();
        p.extend(arr(true));
        p.extend(arr(false));
        p.extend(b"l.");
        let Value::List(items) = load(&p).unwrap() else { panic!() };
        for it in items {
            assert_eq!(it.as_array().unwrap().data, ArrayData::I32(vec![1, 256]));
        }
    }

    #[test]
    fn fortran_order_and_dtypes() {
        let raw: Vec<u8> = [1i16, 2, 3, 4, 5, 6].iter().flat_map(|x| x.to_le_bytes()).collect();
        let a = decode_array(Dtype::parse("<i2").unwrap(), vec![2, 3], &raw, true).unwrap();
        assert_eq!(a.data, ArrayData::I32(vec![1, 3, 5, 2, 4, 6]));
        let u: Vec<u8> = "male".chars().flat_map(|c| (c as u32).to_le_bytes()).chain([0u8; 8]).collect();
        let s = decode_array(Dtype::parse("<U6").unwrap(), vec![], &u, false).unwrap();
        assert_eq!(s.data, ArrayData::Str(vec!["male".into()]));
        assert!(decode_array(Dtype::parse("<f8").unwrap(), vec![2], &[0u8; 15], false).is_err());
        assert!(Dtype::parse("<c16").is_err() && Dtype::parse("f2").is_err());
    }

    #[test]
    fn sparse_matrices_become_dense_by_columns_and_by_rows() {
        // [[1 0 2], [0 3 0]]
        let csc = sparse_to_dense(true, &[2, 3], &[1.0, 3.0, 2.0], &[0, 1, 0], &[0, 1, 2, 3]).unwrap();
        let csr = sparse_to_dense(false, &[2, 3], &[1.0, 2.0, 3.0], &[0, 2, 1], &[0, 2, 3]).unwrap();
        let want = NdArray { shape: vec![2, 3], data: ArrayData::F64(vec![1.0, 0.0, 2.0, 0.0, 3.0, 0.0]) };
        assert_eq!(csc, want);
        assert_eq!(csr, want);
        assert!(sparse_to_dense(true, &[2, 3], &[1.0], &[5], &[0, 1, 1, 1]).is_err(), "row index out of range");
        assert!(sparse_to_dense(false, &[2, 3], &[1.0], &[0], &[0, 2, 1]).is_err(), "indptr past the data");
    }

    #[test]
    fn refuses_disallowed_globals() {
        let p = b"\x80\x02cos\nsystem\nX\x04\x00\x00\x00echo\x85R.";
        let e = load(p).unwrap_err();
        assert!(e.contains("'os.system' is not allowed"), "{e}");
        let p = b"\x80\x04\x8c\x08builtins\x8c\x04eval\x93.";
        assert!(load(p).unwrap_err().contains("builtins.eval"));
    }

    #[test]
    fn cycles_and_shared_blowup_are_bounded() {
        // l = []; l.append(l)
        assert!(load(b"\x80\x02]q\x00h\x00a.").unwrap_err().contains("deeper"));
        // x = [[], []] doubled 40 times through the memo.
        let mut p = b"\x80\x02]q\x00".to_vec();
        for i in 0..40u8 {
            p.extend([b'h', i, b'h', i, 0x86, b'q', i + 1]);
        }
        p.push(b'.');
        assert!(load(&p).is_err());
    }

    /// Seeded random mutations of a real pickle: every outcome is Ok or Err, never a panic or
    /// a runaway allocation.
    #[test]
    fn mutated_pickles_never_panic() {
        let base = grab_like();
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut ok = 0;
        for _ in 0..20_000 {
            let mut p = base.clone();
            for _ in 0..1 + rnd() % 4 {
                let i = (rnd() as usize) % p.len();
                match rnd() % 4 {
                    0 => p[i] = rnd() as u8,
                    1 => p.truncate(i),
                    2 => {
                        p.remove(i);
                    }
                    _ => p.insert(i, rnd() as u8),
                }
                if p.is_empty() {
                    break;
                }
            }
            ok += usize::from(load(&p).is_ok());
        }
        assert!(ok < 20_000, "some mutations must be rejected");
    }
}
