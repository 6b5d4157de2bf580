//! Interprets the header and parameters: point layout, labels, units, frames, analog, events.
use super::format::{Processor, Storage};
use super::header::{Header, BLOCK};
use super::params::{Param, Params};
use super::{Analog, C3d, Event, Layout, Source};

pub(crate) struct FileInfo {
    pub processor: Processor,
    pub header: Header,
    pub len: u64,
}

type Warnings = Vec<String>;

pub(crate) fn build(name: String, source: Source, file: FileInfo, params: Params, mut w: Warnings) -> Result<C3d, String> {
    let h = &file.header;
    let scale = point_scale(h, &params, &mut w);
    let storage = if scale < 0.0 { Storage::Float } else { Storage::Int16 };
    let num_points = point_count(h, &params, &mut w);
    let rate = point_rate(h, &params, &mut w);
    let layout = layout(h, &params, storage, num_points)?;
    let (first_frame, num_frames) = frames(h, &params, frames_in_file(&layout, file.len), &mut w)?;
    let raw_labels = point_labels(&params, num_points, &mut w);
    let (labels, subjects) = split_subjects(&raw_labels, &params);
    let (units, metres_per_unit) = units(&params, &mut w);
    Ok(C3d {
        name,
        processor: file.processor,
        storage,
        scale,
        num_points,
        labels,
        subjects,
        raw_labels,
        descriptions: padded(params.strings_series("POINT", "DESCRIPTIONS"), num_points, |_| String::new()),
        units,
        metres_per_unit,
        rate,
        first_frame,
        num_frames,
        analog: analog(h, &params, rate, &mut w),
        events: events(h, &params),
        params,
        warnings: w,
        source,
        layout,
    })
}

fn valid(x: f32) -> bool {
    x.is_finite() && x != 0.0
}

/// POINT:SCALE, else the header's; its sign selects int16 (> 0) or float (< 0) storage.
fn point_scale(h: &Header, params: &Params, w: &mut Warnings) -> f32 {
    match params.get("POINT", "SCALE").and_then(Param::first_f32) {
        Some(s) if valid(s) => s,
        _ if valid(h.scale) => h.scale,
        _ => {
            w.push("no usable POINT:SCALE; assumed float storage".into());
            -1.0
        }
    }
}

/// The header's count lays out the frames; POINT:USED should agree.
fn point_count(h: &Header, params: &Params, w: &mut Warnings) -> usize {
    let used = params.get("POINT", "USED").and_then(Param::count);
    if used.is_some_and(|u| u != h.points as u32) {
        w.push(format!("POINT:USED is {} but the header has {} points per frame; used the header", used.unwrap_or(0), h.points));
    }
    h.points as usize
}

fn point_rate(h: &Header, params: &Params, w: &mut Warnings) -> f64 {
    let positive = |r: f32| r.is_finite() && r > 0.0;
    match params.get("POINT", "RATE").and_then(Param::first_f32) {
        Some(r) if positive(r) => r as f64,
        _ if positive(h.rate) => h.rate as f64,
        _ => {
            w.push("no usable frame rate in POINT:RATE or the header; rate set to 0".into());
            0.0
        }
    }
}

fn layout(h: &Header, params: &Params, storage: Storage, points: usize) -> Result<Layout, String> {
    let frame_bytes = (4 * points + h.analog_values as usize) * storage.bytes();
    let block = match h.data_start {
        0 => params.get("POINT", "DATA_START").and_then(Param::count).unwrap_or(0) as u64,
        b => b as u64,
    };
    if block == 0 && frame_bytes > 0 {
        return Err("no data section: the header and POINT:DATA_START give block 0".into());
    }
    Ok(Layout { data_offset: block.saturating_sub(1) * BLOCK as u64, frame_bytes })
}

/// How many whole frames the file holds after the data start (unbounded without per-frame data).
fn frames_in_file(l: &Layout, len: u64) -> u64 {
    match l.frame_bytes {
        0 => u64::MAX,
        b => len.saturating_sub(l.data_offset) / b as u64,
    }
}

/// (first frame number, frame count). The candidates, most trusted first: TRIAL:ACTUAL_START/END_FIELD
/// (two unsigned words lo + hi·65536, for more than 65535 frames), POINT:LONG_FRAMES / POINT:FRAMES,
/// the header's u16 first/last. The first one the data section can hold is used.
fn frames(h: &Header, params: &Params, in_file: u64, w: &mut Warnings) -> Result<(u32, usize), String> {
    let first = h.first_frame as u32;
    let counted = ["LONG_FRAMES", "FRAMES"].iter().filter_map(|n| params.get("POINT", n)?.count()).find(|&c| c > 0);
    let header = (h.last_frame >= h.first_frame).then(|| (first, (h.last_frame - h.first_frame) as u64 + 1));
    let candidates: Vec<(u32, u64, &str)> = [
        trial_range(params).map(|(a, n)| (a, n, "TRIAL:ACTUAL_START/END_FIELD")),
        counted.map(|n| (first, n as u64, "POINT:FRAMES")),
        header.map(|(a, n)| (a, n, "the header")),
    ]
    .into_iter()
    .flatten()
    .collect();
    let Some(&(_, wanted, source)) = candidates.first() else { return Ok((first, 0)) };
    let (start, count, used) = candidates
        .iter()
        .find(|c| c.1 <= in_file)
        .copied()
        .ok_or_else(|| format!("the data section holds {in_file} frames but {source} declares {wanted} (truncated file?)"))?;
    if used != source {
        w.push(format!("{source} declares {wanted} frames, more than the data section holds; used {count} from {used}"));
    }
    Ok((start, count as usize))
}

fn trial_range(params: &Params) -> Option<(u32, u64)> {
    let field = |n: &str| {
        let v = params.get("TRIAL", n)?.numbers();
        (v.len() >= 2).then(|| (v[0] as i16 as u16 as u32) | ((v[1] as i16 as u16 as u32) << 16))
    };
    let (start, end) = (field("ACTUAL_START_FIELD")?, field("ACTUAL_END_FIELD")?);
    (end >= start).then(|| (start, (end - start) as u64 + 1))
}

/// `v` cut or extended to `n` entries, new ones from `fill(index)`.
fn padded<T>(mut v: Vec<T>, n: usize, fill: impl Fn(usize) -> T) -> Vec<T> {
    v.truncate(n);
    let have = v.len();
    v.extend((have..n).map(fill));
    v
}

/// POINT:LABELS, LABELS2, …; missing or blank labels are named `M` + 0-based index (`M012`).
fn point_labels(params: &Params, n: usize, w: &mut Warnings) -> Vec<String> {
    let given: Vec<String> = params.strings_series("POINT", "LABELS").into_iter().map(|l| l.trim().to_string()).collect();
    let mut labels = padded(given, n, |_| String::new());
    let mut named = 0;
    for (i, l) in labels.iter_mut().enumerate().filter(|(_, l)| l.is_empty()) {
        *l = format!("M{i:03}");
        named += 1;
    }
    if named > 0 {
        w.push(format!("{named} of {n} points have no label in POINT:LABELS; named M<index> (M000 is the first point)"));
    }
    labels
}

/// Splits `Subject:LABEL` into label and subject: the SUBJECTS:LABEL_PREFIXES first (longest wins),
/// else at the first colon.
fn split_subjects(raw: &[String], params: &Params) -> (Vec<String>, Vec<String>) {
    let mut prefixes: Vec<String> = params.get("SUBJECTS", "LABEL_PREFIXES").map(Param::strings).unwrap_or_default();
    prefixes.retain(|p| !p.trim().is_empty());
    prefixes.sort_by_key(|p| std::cmp::Reverse(p.len()));
    raw.iter()
        .map(|l| {
            if let Some(p) = prefixes.iter().find(|p| l.len() > p.len() && l.starts_with(p.as_str())) {
                return (l[p.len()..].to_string(), p.trim_end_matches(':').to_string());
            }
            match l.split_once(':') {
                Some((s, rest)) if !s.is_empty() && !rest.is_empty() => (rest.to_string(), s.to_string()),
                _ => (l.clone(), String::new()),
            }
        })
        .unzip()
}

fn units(params: &Params, w: &mut Warnings) -> (String, Option<f64>) {
    let stored = params.get("POINT", "UNITS").and_then(|p| p.strings().into_iter().next()).map(|u| u.trim().to_string());
    let units = match stored {
        Some(u) if !u.is_empty() => u,
        _ => {
            w.push("POINT:UNITS is missing; assumed mm".into());
            "mm".into()
        }
    };
    let metres = match units.to_ascii_lowercase().as_str() {
        "mm" => Some(0.001),
        "cm" => Some(0.01),
        "dm" => Some(0.1),
        "m" => Some(1.0),
        _ => None,
    };
    if metres.is_none() {
        w.push(format!("unknown POINT:UNITS '{units}'; coordinates are left as stored"));
    }
    (units, metres)
}

fn analog(h: &Header, params: &Params, point_rate: f64, w: &mut Warnings) -> Analog {
    let used = params.get("ANALOG", "USED").and_then(Param::count).unwrap_or(0) as usize;
    let (channels, samples) = analog_shape(h.analog_values as usize, used, h.analog_samples as usize, w);
    let rate = match params.get("ANALOG", "RATE").and_then(Param::first_f32) {
        Some(r) if r.is_finite() && r > 0.0 => r as f64,
        _ => samples as f64 * point_rate,
    };
    if channels > 0 && point_rate > 0.0 && (rate / point_rate).round() as usize != samples {
        w.push(format!("ANALOG:RATE {rate} is not {samples} samples per frame at {point_rate} Hz; the data layout gives {samples}"));
    }
    let per_channel = |name: &str, default: f32, w: &mut Warnings| {
        let v: Vec<f32> = params.numbers_series("ANALOG", name).into_iter().map(|x| x as f32).collect();
        if v.len() < channels {
            w.push(format!("ANALOG:{name} has {} of {channels} entries; the rest are {default}", v.len()));
        }
        padded(v, channels, |_| default)
    };
    let format = params.get("ANALOG", "FORMAT").and_then(|p| p.strings().into_iter().next());
    Analog {
        channels,
        samples_per_frame: samples,
        rate,
        labels: padded(params.strings_series("ANALOG", "LABELS"), channels, |i| format!("A{i:03}")),
        units: padded(params.strings_series("ANALOG", "UNITS"), channels, |_| String::new()),
        scale: per_channel("SCALE", 1.0, w),
        offset: per_channel("OFFSET", 0.0, w),
        gen_scale: params.get("ANALOG", "GEN_SCALE").and_then(Param::first_f32).filter(|&g| valid(g)).unwrap_or(1.0),
        unsigned: format.is_some_and(|f| f.trim().eq_ignore_ascii_case("UNSIGNED")),
    }
}

/// (channels, samples per frame) from the header's analog values per frame. Values that do not
/// split into channels are still skipped when reading points, but cannot be read as analog.
fn analog_shape(values: usize, used: usize, header_samples: usize, w: &mut Warnings) -> (usize, usize) {
    if values == 0 {
        if used > 0 {
            w.push(format!("ANALOG:USED is {used} but the header stores no analog data; no analog channels"));
        }
        return (0, 0);
    }
    if used > 0 && values.is_multiple_of(used) {
        return (used, values / used);
    }
    if header_samples > 0 && values.is_multiple_of(header_samples) {
        w.push(format!(
            "ANALOG:USED ({used}) does not divide the header's {values} analog values per frame; used {} channels",
            values / header_samples
        ));
        return (values / header_samples, header_samples);
    }
    w.push(format!("the header's {values} analog values per frame do not split into channels; analog data is skipped"));
    (0, 0)
}

/// The EVENT group (times as minutes, seconds) when it has events, else the header's event table.
fn events(h: &Header, params: &Params) -> Vec<Event> {
    let times = params.get("EVENT", "TIMES").map(Param::numbers).unwrap_or_default();
    let strings = |n: &str| params.get("EVENT", n).map(Param::strings).unwrap_or_default();
    let (labels, contexts) = (strings("LABELS"), strings("CONTEXTS"));
    let used = params.get("EVENT", "USED").and_then(Param::count).map_or(times.len() / 2, |u| u as usize);
    let n = used.min(times.len() / 2);
    if n == 0 {
        return h.events.clone();
    }
    (0..n)
        .map(|i| Event {
            label: labels.get(i).cloned().unwrap_or_default(),
            context: contexts.get(i).cloned().unwrap_or_default(),
            time: times[2 * i] * 60.0 + times[2 * i + 1],
        })
        .collect()
}
