//! Frame data: each frame is 4 values per point (x, y, z, residual word), then the analog samples
//! (samples × channels, sample-major), all int16 or all float.
use super::format::Storage;
use super::C3d;
use crate::error::{ModelError, Result};
use std::ops::Range;

/// Frames are decoded from buffers of about this size, whatever the range asked for.
const CHUNK_BYTES: usize = 1 << 20;

/// Points of a frame range, frame-major; missing markers are NaN in `xyz` and `residuals`.
#[derive(Clone, Debug, Default)]
pub struct Points {
    pub frames: usize,
    pub points: usize,
    /// frames × points × 3, file units and axes.
    pub xyz: Vec<f32>,
    /// frames × points, in file units.
    pub residuals: Vec<f32>,
    /// frames × points: bit i set when camera i+1 saw the marker.
    pub cameras: Vec<u8>,
}

/// One decoded point, or `None` when missing.
struct Marker {
    xyz: [f32; 3],
    residual: f32,
    cameras: u8,
}

impl C3d {
    /// Points of the frames in `frames` (0-based indices, not file frame numbers).
    pub fn read_points(&self, frames: Range<usize>) -> Result<Points> {
        let n = self.check_range(&frames)?;
        let p = self.num_points;
        let mut out = Points { frames: n, points: p, ..Default::default() };
        out.xyz.reserve_exact(n * p * 3);
        out.residuals.reserve_exact(n * p);
        out.cameras.reserve_exact(n * p);
        let width = 4 * self.storage.bytes();
        self.for_each_frame(frames, |frame| {
            for raw in frame.chunks_exact(width).take(p) {
                let m = self.marker(raw);
                out.xyz.extend(m.as_ref().map_or([f32::NAN; 3], |m| m.xyz));
                out.residuals.push(m.as_ref().map_or(f32::NAN, |m| m.residual));
                out.cameras.push(m.map_or(0, |m| m.cameras));
            }
        })?;
        Ok(out)
    }

    /// Analog values of the frames in `frames`: (frames · samples_per_frame) × channels, row-major.
    pub fn read_analog(&self, frames: Range<usize>) -> Result<Vec<f32>> {
        let n = self.check_range(&frames)?;
        let a = &self.analog;
        let (bytes, channels) = (self.storage.bytes(), a.channels);
        let mut out = Vec::with_capacity(n * a.samples_per_frame * channels);
        if channels == 0 {
            return Ok(out);
        }
        let skip = 4 * self.num_points * bytes;
        self.for_each_frame(frames, |frame| {
            let samples = frame[skip..].chunks_exact(bytes).take(a.samples_per_frame * channels);
            out.extend(samples.enumerate().map(|(i, raw)| self.analog_value(raw, i % channels)));
        })?;
        Ok(out)
    }

    fn check_range(&self, frames: &Range<usize>) -> Result<usize> {
        if frames.start > frames.end || frames.end > self.num_frames {
            let msg = format!("frames {}..{} are out of range: the file has {} frames", frames.start, frames.end, self.num_frames);
            return Err(ModelError::invalid(&self.name, msg));
        }
        Ok(frames.len())
    }

    /// Calls `f` with the bytes of each frame in turn, reading a chunk of frames at a time.
    fn for_each_frame(&self, frames: Range<usize>, mut f: impl FnMut(&[u8])) -> Result<()> {
        let fb = self.layout.frame_bytes;
        if fb == 0 || frames.is_empty() {
            return Ok(());
        }
        let (mut reader, _) = self.source.open(&self.name)?;
        let per_chunk = (CHUNK_BYTES / fb).clamp(1, frames.len());
        let mut buf = vec![0u8; per_chunk * fb];
        let mut start = frames.start;
        while start < frames.end {
            let n = per_chunk.min(frames.end - start);
            let chunk = &mut buf[..n * fb];
            let offset = self.layout.data_offset + (start * fb) as u64;
            reader.read_at(offset, chunk).map_err(|e| ModelError::io(&self.name, e))?;
            chunk.chunks_exact(fb).for_each(&mut f);
            start += n;
        }
        Ok(())
    }

    /// A negative residual word, or a non-finite value, marks the point missing. The word's high
    /// byte is the camera mask, its low byte the residual in units of |POINT:SCALE|.
    fn marker(&self, raw: &[u8]) -> Option<Marker> {
        let p = self.processor;
        let (xyz, word) = match self.storage {
            Storage::Int16 => {
                let v = |i: usize| p.i16(&raw[2 * i..]) as f32;
                ([v(0) * self.scale, v(1) * self.scale, v(2) * self.scale], v(3))
            }
            Storage::Float => {
                let v = |i: usize| p.f32(&raw[4 * i..]);
                ([v(0), v(1), v(2)], v(3))
            }
        };
        let visible = word >= 0.0; // false for NaN too
        if !visible || !xyz.iter().all(|c| c.is_finite()) {
            return None;
        }
        let word = word.min(u16::MAX as f32) as u32;
        Some(Marker { xyz, residual: (word & 0xff) as f32 * self.scale.abs(), cameras: (word >> 8) as u8 })
    }

    fn analog_value(&self, raw: &[u8], channel: usize) -> f32 {
        let (a, p) = (&self.analog, self.processor);
        let value = match self.storage {
            Storage::Int16 if a.unsigned => p.u16(raw) as f32,
            Storage::Int16 => p.i16(raw) as f32,
            Storage::Float => p.f32(raw),
        };
        (value - a.offset[channel]) * a.scale[channel] * a.gen_scale
    }
}
