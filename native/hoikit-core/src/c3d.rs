//! C3D motion-capture files: markers (points), analog channels, events and parameters.
//!
//! Our own reader, not the `c3dio` crate, because on the c3d.org sample suite c3dio
//! - refuses 12 of 96 samples through strict validation (missing POINT:UNITS, float ANALOG:OFFSET,
//!   scale and analog-size mismatches) where a tolerant reading is well defined;
//! - combines TRIAL:ACTUAL_END_FIELD as `lo + hi·65535` in u16 arithmetic (wrong factor, and an
//!   overflow past ~131 k frames) and keeps first/last frame as u16;
//! - ignores POINT:LABELS2… (files with more than 255 points);
//! - loads every frame at once, and its writer fails its own round trips.
//!
//! [`C3d::open`] reads the header and the parameter section only; [`C3d::read_points`] and
//! [`C3d::read_analog`] seek to a frame range and decode just that, so memory follows the request,
//! never the file. Every problem is a [`ModelError`] naming the file; tolerated oddities (missing
//! units, too few labels, …) are listed in [`C3d::warnings`]. Format notes: docs/c3d.md.
mod data;
mod format;
mod header;
mod meta;
mod params;
#[cfg(test)]
mod tests;
pub mod write;

pub use data::Points;
pub use format::{vax_f_to_f32, Processor, Storage};
pub use params::{Param, ParamData, Params};

use crate::error::{ModelError, Result};
use header::BLOCK;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Byte 2 of every C3D file.
const KEY: u8 = 0x50;

#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    pub label: String,
    /// EVENT:CONTEXTS entry ("Left", "Right", …); empty for header events.
    pub context: String,
    /// Seconds from the start of the trial.
    pub time: f64,
}

/// Analog channels and how to turn their raw samples into values.
#[derive(Clone, Debug, Default)]
pub struct Analog {
    pub channels: usize,
    /// Analog samples per point frame (ANALOG:RATE / POINT:RATE).
    pub samples_per_frame: usize,
    pub rate: f64,
    pub labels: Vec<String>,
    pub units: Vec<String>,
    /// value = (raw − offset) · scale · gen_scale, per channel.
    pub scale: Vec<f32>,
    pub offset: Vec<f32>,
    pub gen_scale: f32,
    /// ANALOG:FORMAT "UNSIGNED": int16 samples are 0..65535.
    pub unsigned: bool,
}

/// Where the frames are: values per frame are 4 per point, then the analog samples.
#[derive(Clone, Debug)]
struct Layout {
    data_offset: u64,
    frame_bytes: usize,
}

enum Source {
    File(PathBuf),
    Bytes(Arc<[u8]>),
}

/// An opened source, read at absolute offsets.
enum Reader<'a> {
    File(std::fs::File),
    Bytes(&'a [u8]),
}

impl Source {
    fn open(&self, name: &str) -> Result<(Reader<'_>, u64)> {
        match self {
            Source::File(p) => {
                let f = std::fs::File::open(p).map_err(|e| ModelError::io(name, e))?;
                let len = f.metadata().map_err(|e| ModelError::io(name, e))?.len();
                Ok((Reader::File(f), len))
            }
            Source::Bytes(b) => Ok((Reader::Bytes(b), b.len() as u64)),
        }
    }
}

impl Reader<'_> {
    fn read_at(&mut self, offset: u64, buf: &mut [u8]) -> std::io::Result<()> {
        match self {
            Reader::File(f) => {
                f.seek(SeekFrom::Start(offset))?;
                f.read_exact(buf)
            }
            Reader::Bytes(b) => {
                let src = usize::try_from(offset).ok().and_then(|o| b.get(o..o.checked_add(buf.len())?));
                buf.copy_from_slice(src.ok_or(std::io::ErrorKind::UnexpectedEof)?);
                Ok(())
            }
        }
    }

    /// `n` bytes at `offset`, or an error naming `what` when the file is too short.
    fn region(&mut self, name: &str, len: u64, offset: u64, n: usize, what: &str) -> Result<Vec<u8>> {
        if offset.saturating_add(n as u64) > len {
            return Err(ModelError::invalid(
                name,
                format!("{what} (bytes {offset}..{}) runs past the end of the file ({len} bytes)", offset + n as u64),
            ));
        }
        let mut buf = vec![0u8; n];
        self.read_at(offset, &mut buf).map_err(|e| ModelError::io(name, e))?;
        Ok(buf)
    }
}

/// An opened C3D file: everything but the frames, which are read on request.
pub struct C3d {
    /// The file (or buffer name) that errors and warnings refer to.
    pub name: String,
    pub processor: Processor,
    pub storage: Storage,
    /// POINT:SCALE (negative for float storage); int16 coordinates are multiplied by it.
    pub scale: f32,
    pub num_points: usize,
    /// Point labels without subject prefix, the subject of each ("" for none) and the labels as stored.
    pub labels: Vec<String>,
    pub subjects: Vec<String>,
    pub raw_labels: Vec<String>,
    pub descriptions: Vec<String>,
    /// POINT:UNITS as stored ("mm" when missing), and its size in metres when known.
    pub units: String,
    pub metres_per_unit: Option<f64>,
    /// Point frames per second.
    pub rate: f64,
    /// The file's number for frame 0.
    pub first_frame: u32,
    pub num_frames: usize,
    pub analog: Analog,
    pub events: Vec<Event>,
    pub params: Params,
    /// Tolerated problems, in words (each also names what was assumed).
    pub warnings: Vec<String>,
    source: Source,
    layout: Layout,
}

impl C3d {
    pub fn open(path: &Path) -> Result<C3d> {
        parse(path.display().to_string(), Source::File(path.to_path_buf()))
    }

    /// Parses an in-memory file; `name` is used in messages.
    pub fn from_bytes(name: &str, bytes: Vec<u8>) -> Result<C3d> {
        parse(name.to_string(), Source::Bytes(bytes.into()))
    }
}

fn parse(name: String, source: Source) -> Result<C3d> {
    let bad = |m: String| ModelError::invalid(&name, m);
    let (mut r, len) = source.open(&name)?;
    if len < BLOCK as u64 {
        let what = if len == 0 { "the file is empty".to_string() } else { format!("the file is {len} bytes") };
        return Err(bad(format!("not a C3D file: {what}, shorter than the 512-byte header")));
    }
    let head = r.region(&name, len, 0, BLOCK, "header")?;
    if head[1] != KEY {
        return Err(bad(format!("not a C3D file: byte 2 is 0x{:02x}, expected 0x50", head[1])));
    }
    if head[0] == 0 {
        return Err(bad("the header's parameter block number is 0".into()));
    }
    let param_at = (head[0] as u64 - 1) * BLOCK as u64;
    let intro = r.region(&name, len, param_at, 4, "the parameter section")?;
    let processor = Processor::from_code(intro[3])
        .ok_or_else(|| bad(format!("unknown processor type {} in the parameter section (84 Intel, 85 DEC, 86 MIPS)", intro[3])))?;
    let header = header::parse(&head, processor);
    let mut warnings = vec![];
    let blocks = param_blocks(intro[2], head[0], header.data_start, &mut warnings)
        .ok_or_else(|| bad("the parameter section declares 0 blocks".into()))?;
    let section = r.region(&name, len, param_at, blocks * BLOCK, &format!("the parameter section ({blocks} blocks)"))?;
    let params = params::parse(&section, param_at as usize, processor, &mut warnings).map_err(bad)?;
    let file = meta::FileInfo { processor, header, len };
    meta::build(name.clone(), source, file, params, warnings).map_err(bad)
}

/// The parameter block count; a count of 0 (some writers) is taken as "up to the data section".
fn param_blocks(declared: u8, param_block: u8, data_start: u16, warnings: &mut Vec<String>) -> Option<usize> {
    if declared > 0 {
        return Some(declared as usize);
    }
    let span = (data_start as usize).checked_sub(param_block as usize).filter(|&n| n > 0)?;
    warnings.push(format!("the parameter section declares 0 blocks; read the {span} blocks before the data section"));
    Some(span)
}
