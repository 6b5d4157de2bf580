//! The parameter section: a chain of group and parameter records linked by relative offsets.
use super::format::Processor;
use std::collections::HashMap;

/// A parameter's values, in file order (the first dimension varies fastest).
#[derive(Clone, Debug, PartialEq)]
pub enum ParamData {
    Char(Vec<u8>),
    Byte(Vec<u8>),
    Int16(Vec<i16>),
    Float(Vec<f32>),
}

#[derive(Clone, Debug)]
pub struct Param {
    pub group: String,
    pub name: String,
    /// C3D dimensions, first one fastest; for char data the first is the string length.
    pub dims: Vec<usize>,
    pub data: ParamData,
    pub description: String,
}

impl Param {
    /// Char data as strings of `dims[0]` characters, trailing blanks removed; empty for numbers.
    pub fn strings(&self) -> Vec<String> {
        let ParamData::Char(c) = &self.data else { return vec![] };
        match self.dims.first() {
            None => vec![text(c)],
            Some(0) => vec![],
            Some(&len) => c.chunks(len).map(text).collect(),
        }
    }

    /// Numbers as f64 (int16 signed); empty for char data.
    pub fn numbers(&self) -> Vec<f64> {
        match &self.data {
            ParamData::Char(_) => vec![],
            ParamData::Byte(v) => v.iter().map(|&x| x as f64).collect(),
            ParamData::Int16(v) => v.iter().map(|&x| x as f64).collect(),
            ParamData::Float(v) => v.iter().map(|&x| x as f64).collect(),
        }
    }

    /// The first value as a count. Writers store counts up to 65535 in int16 words, so those are
    /// read unsigned; floats (used for counts that do not fit) must be finite and non-negative.
    pub fn count(&self) -> Option<u32> {
        match &self.data {
            ParamData::Char(_) => None,
            ParamData::Byte(v) => v.first().map(|&x| x as u32),
            ParamData::Int16(v) => v.first().map(|&x| x as u16 as u32),
            ParamData::Float(v) => v.first().filter(|x| x.is_finite() && **x >= 0.0).map(|&x| x.min(u32::MAX as f32) as u32),
        }
    }

    /// The first value as a float (int16 signed).
    pub fn first_f32(&self) -> Option<f32> {
        self.numbers().first().map(|&x| x as f32)
    }
}

/// Every parameter of the file, looked up by group and name (ASCII case-insensitive).
#[derive(Clone, Debug, Default)]
pub struct Params {
    list: Vec<Param>,
}

impl Params {
    pub fn get(&self, group: &str, name: &str) -> Option<&Param> {
        self.list.iter().find(|p| p.group.eq_ignore_ascii_case(group) && p.name.eq_ignore_ascii_case(name))
    }

    pub fn iter(&self) -> impl Iterator<Item = &Param> {
        self.list.iter()
    }

    /// Strings of NAME, NAME2, NAME3, …: the C3D way of storing more than 255 entries.
    pub fn strings_series(&self, group: &str, name: &str) -> Vec<String> {
        self.series(group, name).flat_map(Param::strings).collect()
    }

    /// Numbers of NAME, NAME2, NAME3, …
    pub fn numbers_series(&self, group: &str, name: &str) -> Vec<f64> {
        self.series(group, name).flat_map(Param::numbers).collect()
    }

    fn series<'a>(&'a self, group: &'a str, name: &'a str) -> impl Iterator<Item = &'a Param> + 'a {
        let first = self.get(group, name);
        let rest = (2..).map_while(move |i| self.get(group, &format!("{name}{i}")));
        first.into_iter().chain(rest)
    }
}

/// Bytes as text: UTF-8 when valid, else Latin-1; trailing blanks and NULs removed.
pub(crate) fn text(b: &[u8]) -> String {
    let s = match std::str::from_utf8(b) {
        Ok(s) => s.to_string(),
        Err(_) => b.iter().map(|&c| c as char).collect(),
    };
    s.trim_end_matches([' ', '\0']).to_string()
}

/// A cursor over the parameter section that refuses to read past its end. Messages give file
/// offsets: `base` is where the section starts.
struct Section<'a> {
    bytes: &'a [u8],
    base: usize,
    p: Processor,
}

impl<'a> Section<'a> {
    fn take(&self, at: usize, n: usize, record: usize) -> Result<&'a [u8], String> {
        self.bytes.get(at..at.saturating_add(n)).ok_or_else(|| {
            let (start, end) = (self.base + record, self.base + self.bytes.len());
            format!("the parameter record at byte {start} runs past the end of the parameter section (byte {end})")
        })
    }
    fn byte(&self, at: usize, record: usize) -> Result<u8, String> {
        Ok(self.take(at, 1, record)?[0])
    }
}

/// One parsed record: its group id (negative for a group definition), where its next-record
/// offset field sits, where the record ends, and for a parameter its dimensions and values.
struct Record {
    id: i8,
    name: String,
    offset_at: usize,
    end: usize,
    param: Option<(Vec<usize>, ParamData)>,
    description: String,
}

/// Parses the records after the 4-byte section header. Offsets must move forward (so a corrupt
/// chain cannot loop); an offset pointing past the section ends the chain with a warning, since
/// some writers (the c3d.org SGI samples) store the last record's offset byte-swapped.
pub(crate) fn parse(bytes: &[u8], base: usize, p: Processor, warnings: &mut Vec<String>) -> Result<Params, String> {
    let s = Section { bytes, base, p };
    let (mut groups, mut records) = (HashMap::new(), vec![]);
    let mut pos = 4;
    // A zero name length or group id ends the chain, as does the end of the section.
    while pos + 2 <= bytes.len() && bytes[pos] != 0 && bytes[pos + 1] != 0 {
        let r = record(&s, pos)?;
        let offset = p.i16(s.take(r.offset_at, 2, pos)?) as i64;
        let next = r.offset_at as i64 + offset;
        if offset != 0 && next < r.end as i64 {
            let (at, to) = (base + pos, base as i64 + next);
            return Err(format!("parameter record '{}' at byte {at}: its next-record offset points back to byte {to}", r.name));
        }
        let name = r.name.clone();
        match r.id {
            id if id < 0 => {
                groups.entry(-(id as i16)).or_insert(r.name);
            }
            _ => records.push(r),
        }
        if offset == 0 {
            break;
        }
        if next as usize >= bytes.len() {
            warnings.push(format!("parameter record '{name}' points past the parameter section; taken as the last record"));
            break;
        }
        pos = next as usize;
    }
    Ok(Params { list: attach_groups(records, &groups, warnings) })
}

fn record(s: &Section, pos: usize) -> Result<Record, String> {
    let id = s.bytes[pos + 1] as i8;
    let name_len = (s.bytes[pos] as i8).unsigned_abs() as usize; // negative: locked
    let name = text(s.take(pos + 2, name_len, pos)?);
    let offset_at = pos + 2 + name_len;
    let mut at = offset_at + 2;
    let param = if id > 0 { Some(param_body(s, &mut at, pos, &name)?) } else { None };
    let desc_len = s.byte(at, pos)? as usize;
    let description = text(s.take(at + 1, desc_len, pos)?);
    Ok(Record { id, name, offset_at, end: at + 1 + desc_len, param, description })
}

fn param_body(s: &Section, at: &mut usize, pos: usize, name: &str) -> Result<(Vec<usize>, ParamData), String> {
    let ty = s.byte(*at, pos)? as i8;
    let ndims = s.byte(*at + 1, pos)? as usize;
    let dims: Vec<usize> = s.take(*at + 2, ndims, pos)?.iter().map(|&d| d as usize).collect();
    *at += 2 + ndims;
    let count = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).unwrap_or(usize::MAX);
    let width = match ty {
        -1 | 1 => 1,
        2 => 2,
        4 => 4,
        _ => return Err(format!("parameter '{name}' at byte {} has unknown type {ty} (expected -1, 1, 2 or 4)", s.base + pos)),
    };
    let raw = s.take(*at, count.saturating_mul(width), pos)?;
    *at += raw.len();
    let data = match ty {
        -1 => ParamData::Char(raw.to_vec()),
        1 => ParamData::Byte(raw.to_vec()),
        2 => ParamData::Int16(raw.chunks_exact(2).map(|c| s.p.i16(c)).collect()),
        _ => ParamData::Float(raw.chunks_exact(4).map(|c| s.p.f32(c)).collect()),
    };
    Ok((dims, data))
}

fn attach_groups(records: Vec<Record>, groups: &HashMap<i16, String>, warnings: &mut Vec<String>) -> Vec<Param> {
    let mut orphans = 0;
    let list = records
        .into_iter()
        .filter_map(|r| {
            let Some(group) = groups.get(&(r.id as i16)) else {
                orphans += 1;
                return None;
            };
            let (dims, data) = r.param?;
            Some(Param { group: group.clone(), name: r.name, dims, data, description: r.description })
        })
        .collect();
    if orphans > 0 {
        warnings.push(format!("{orphans} parameter(s) belong to no defined group; ignored"));
    }
    list
}
