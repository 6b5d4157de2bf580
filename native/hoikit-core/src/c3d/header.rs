//! The 512-byte header block. Its words use the processor format, known only from the parameter section.
use super::format::Processor;
use super::Event;

pub(crate) const BLOCK: usize = 512;
/// Key word that marks the optional header event table as present.
const EVENT_KEY: u16 = 12345;
const MAX_HEADER_EVENTS: usize = 18;

pub(crate) struct Header {
    pub points: u16,
    /// Analog values per point frame: channels × samples per frame.
    pub analog_values: u16,
    pub first_frame: u16,
    pub last_frame: u16,
    pub scale: f32,
    /// 1-based block number of the data section.
    pub data_start: u16,
    pub analog_samples: u16,
    pub rate: f32,
    pub events: Vec<Event>,
}

/// Byte offset of 1-based header word `n`, as the C3D manual numbers them.
const fn word(n: usize) -> usize {
    2 * (n - 1)
}

pub(crate) fn parse(h: &[u8], p: Processor) -> Header {
    let u = |n: usize| p.u16(&h[word(n)..]);
    let f = |n: usize| p.f32(&h[word(n)..]);
    Header {
        points: u(2),
        analog_values: u(3),
        first_frame: u(4),
        last_frame: u(5),
        scale: f(7),
        data_start: u(9),
        analog_samples: u(10),
        rate: f(11),
        events: events(h, p),
    }
}

/// Up to 18 events: times (floats) from word 153, 4-character labels from word 199. Entries with a
/// non-finite time are dropped (unused slots of some writers hold garbage).
fn events(h: &[u8], p: Processor) -> Vec<Event> {
    if p.u16(&h[word(150)..]) != EVENT_KEY {
        return vec![];
    }
    let n = (p.u16(&h[word(151)..]) as usize).min(MAX_HEADER_EVENTS);
    (0..n)
        .map(|i| Event {
            label: super::params::text(&h[word(199) + 4 * i..][..4]),
            context: String::new(),
            time: p.f32(&h[word(153) + 4 * i..]) as f64,
        })
        .filter(|e| e.time.is_finite())
        .collect()
}
