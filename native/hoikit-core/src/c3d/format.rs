//! Byte-level decoding for the three C3D processor formats and the two storage kinds.

/// The machine a file was written for (byte 4 of the parameter section: 84, 85 or 86).
/// It fixes the byte order of every 16-bit word and the float format of the whole file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Processor {
    /// Little-endian integers, IEEE floats.
    Intel,
    /// Little-endian integers, VAX F-floats.
    Dec,
    /// SGI/MIPS: big-endian integers and IEEE floats.
    Mips,
}

impl Processor {
    pub(crate) fn from_code(code: u8) -> Option<Self> {
        match code {
            84 => Some(Processor::Intel),
            85 => Some(Processor::Dec),
            86 => Some(Processor::Mips),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Processor::Intel => "intel",
            Processor::Dec => "dec",
            Processor::Mips => "mips",
        }
    }

    /// The first two bytes of `b` as a signed word.
    pub(crate) fn i16(self, b: &[u8]) -> i16 {
        let w = [b[0], b[1]];
        match self {
            Processor::Mips => i16::from_be_bytes(w),
            _ => i16::from_le_bytes(w),
        }
    }

    /// Counts and block numbers are stored as int16 but mean unsigned 0..65535.
    pub(crate) fn u16(self, b: &[u8]) -> u16 {
        self.i16(b) as u16
    }

    /// The first four bytes of `b` as a float.
    pub(crate) fn f32(self, b: &[u8]) -> f32 {
        let w = [b[0], b[1], b[2], b[3]];
        match self {
            Processor::Intel => f32::from_le_bytes(w),
            Processor::Mips => f32::from_be_bytes(w),
            Processor::Dec => vax_f_to_f32(w),
        }
    }
}

/// How point and analog samples are stored, chosen by the sign of POINT:SCALE.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Storage {
    /// Integers, multiplied by POINT:SCALE (points) or the analog scales.
    Int16,
    /// Floats, already in file units (points).
    Float,
}

impl Storage {
    pub fn name(self) -> &'static str {
        match self {
            Storage::Int16 => "int16",
            Storage::Float => "float",
        }
    }

    pub(crate) fn bytes(self) -> usize {
        match self {
            Storage::Int16 => 2,
            Storage::Float => 4,
        }
    }
}

/// VAX F-float (as a DEC file stores it) to IEEE single precision.
///
/// The VAX word order is the reverse of little-endian IEEE, so the two 16-bit halves are swapped
/// first. VAX then has the same field widths as IEEE, but an exponent bias of 128 and a mantissa of
/// 0.1f instead of 1.f: read as IEEE, the bits are 4× the value. An exponent of 0 means zero (sign 0)
/// or a reserved operand (sign 1, returned as NaN so it counts as missing data).
pub fn vax_f_to_f32(b: [u8; 4]) -> f32 {
    let bits = u32::from_le_bytes([b[2], b[3], b[0], b[1]]);
    let sign = bits >> 31;
    match (bits >> 23) & 0xff {
        0 if sign == 0 => 0.0,
        0 => f32::NAN,
        // Lowering the exponent by 2 would leave the normal range: divide (exact to the subnormal grid).
        1 | 2 => f32::from_bits(bits) / 4.0,
        _ => f32::from_bits(bits - (2 << 23)),
    }
}
