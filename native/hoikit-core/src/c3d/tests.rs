use super::*;
use std::path::Path;

fn test_data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/c3d").join(name)
}

fn open(name: &str) -> C3d {
    C3d::open(&test_data(name)).unwrap_or_else(|e| panic!("{e}"))
}

/// Test files are written here, in any processor format.
mod build {
    use super::super::Processor;

    pub enum Val {
        Str(Vec<&'static str>),
        I16(Vec<i16>),
        F32(Vec<f32>),
    }

    pub fn vax(x: f32) -> [u8; 4] {
        let bits = if x == 0.0 { 0 } else { x.to_bits() + (2 << 23) };
        let b = bits.to_le_bytes();
        [b[2], b[3], b[0], b[1]]
    }

    pub fn i16b(p: Processor, x: i16) -> [u8; 2] {
        if p == Processor::Mips {
            x.to_be_bytes()
        } else {
            x.to_le_bytes()
        }
    }

    pub fn f32b(p: Processor, x: f32) -> [u8; 4] {
        match p {
            Processor::Intel => x.to_le_bytes(),
            Processor::Mips => x.to_be_bytes(),
            Processor::Dec => vax(x),
        }
    }

    /// A parameter record: (group id, name, value); strings share the longest width.
    fn record(p: Processor, gid: i8, name: &str, v: &Val) -> Vec<u8> {
        let mut body = vec![];
        match v {
            Val::Str(s) => {
                let w = s.iter().map(|s| s.len()).max().unwrap_or(0);
                body.extend([0xff, 2, w as u8, s.len() as u8]);
                s.iter().for_each(|s| body.extend(format!("{s:w$}").bytes()));
            }
            Val::I16(x) => {
                body.extend([2, 1, x.len() as u8]);
                x.iter().for_each(|&x| body.extend(i16b(p, x)));
            }
            Val::F32(x) => {
                body.extend([4, 1, x.len() as u8]);
                x.iter().for_each(|&x| body.extend(f32b(p, x)));
            }
        }
        body.push(0); // no description
        let mut r = vec![name.len() as u8, gid as u8];
        r.extend(name.bytes());
        r.extend(i16b(p, body.len() as i16 + 2));
        r.extend(body);
        r
    }

    /// Parameter section (one block per 512 bytes) from groups of (name, value).
    pub fn params(p: Processor, groups: &[(&str, Vec<(&str, Val)>)]) -> Vec<u8> {
        let code = match p {
            Processor::Intel => 84,
            Processor::Dec => 85,
            Processor::Mips => 86,
        };
        let mut s = vec![1, 0x50, 0, code];
        for (i, (g, ps)) in groups.iter().enumerate() {
            let gid = i as i8 + 1;
            s.extend([g.len() as u8, (-gid) as u8]);
            s.extend(g.bytes());
            s.extend(i16b(p, 3));
            s.push(0);
            ps.iter().for_each(|(n, v)| s.extend(record(p, gid, n, v)));
        }
        s.extend([0, 0]);
        s.resize(s.len().div_ceil(512) * 512, 0);
        s[2] = (s.len() / 512) as u8;
        s
    }

    /// Header (first 1, last `frames`), parameters from block 2, data right after.
    pub fn file(p: Processor, points: u16, analog_values: u16, frames: u16, scale: f32, params: Vec<u8>, data: &[u8]) -> Vec<u8> {
        let mut h = vec![0u8; 512];
        let data_block = 2 + params.len() / 512;
        h[0] = 2;
        h[1] = 0x50;
        let words = [(2, points), (3, analog_values), (4, 1), (5, frames), (9, data_block as u16)];
        for (w, v) in words {
            h[2 * (w - 1)..][..2].copy_from_slice(&i16b(p, v as i16));
        }
        h[12..16].copy_from_slice(&f32b(p, scale));
        h[20..24].copy_from_slice(&f32b(p, 100.0));
        h.extend(params);
        h.extend(data);
        h
    }
}

use build::Val::{Str, F32, I16};

#[test]
fn vax_floats_decode_exactly() {
    assert_eq!(vax_f_to_f32([0x80, 0x40, 0, 0]), 1.0);
    assert_eq!(vax_f_to_f32([0x20, 0xc1, 0, 0]), -2.5);
    assert_eq!(vax_f_to_f32([0, 0, 0, 0]), 0.0);
    assert_eq!(vax_f_to_f32([0, 0, 0x12, 0x34]), 0.0, "exponent 0 with a mantissa is still zero");
    assert!(vax_f_to_f32([0, 0x80, 0, 0]).is_nan(), "reserved operand");
    assert_eq!(vax_f_to_f32([0x80, 0, 0, 0]), 2f32.powi(-128), "smallest exponent: subnormal in IEEE");
    assert_eq!(vax_f_to_f32([0xff, 0x7f, 0xff, 0xff]), f32::from_bits(0x7eff_ffff), "largest VAX value is finite");
    for x in [0.281182f32, -1234.5678, 1e-30, 3.0e37, 555.1, -0.04699999] {
        assert_eq!(vax_f_to_f32(build::vax(x)), x);
    }
}

#[test]
fn processors_order_bytes() {
    assert_eq!(Processor::Intel.i16(&[0x34, 0x12]), 0x1234);
    assert_eq!(Processor::Dec.i16(&[0x34, 0x12]), 0x1234);
    assert_eq!(Processor::Mips.i16(&[0x12, 0x34]), 0x1234);
    assert_eq!(Processor::Mips.u16(&[0xff, 0xfe]), 65534);
    assert_eq!(Processor::Mips.f32(&1.5f32.to_be_bytes()), 1.5);
    assert_eq!(Processor::Intel.f32(&1.5f32.to_le_bytes()), 1.5);
}

/// Point and analog values as the file stores them: int16, or float.
fn encode(p: Processor, float: bool, values: &[f32]) -> Vec<u8> {
    let one = |&v: &f32| if float { build::f32b(p, v).to_vec() } else { build::i16b(p, v as i16).to_vec() };
    values.iter().flat_map(one).collect()
}

const PROCESSORS: [Processor; 3] = [Processor::Intel, Processor::Dec, Processor::Mips];

/// Two frames of two points (x, y, z, residual word in int16 units) and 2 analog channels × 2 samples.
const FRAMES: [[f32; 12]; 2] =
    [[10., -20., 30., 772., 0., 0., 0., -1., 100., 200., 300., 400.], [12., -22., 32., 5., 1., 2., 3., 0., -1., -2., -3., -4.]];

fn two_point_file(p: Processor, float: bool) -> Vec<u8> {
    let scale = if float { -0.5 } else { 0.5 };
    let params = build::params(
        p,
        &[
            (
                "POINT",
                vec![
                    ("USED", I16(vec![2])),
                    ("SCALE", F32(vec![scale])),
                    ("RATE", F32(vec![100.])),
                    ("LABELS", Str(vec!["A:ONE", "A:TWO"])),
                    ("UNITS", Str(vec!["mm"])),
                ],
            ),
            (
                "ANALOG",
                vec![
                    ("USED", I16(vec![2])),
                    ("RATE", F32(vec![200.])),
                    ("SCALE", F32(vec![1., 2.])),
                    ("OFFSET", I16(vec![0, 100])),
                    ("GEN_SCALE", F32(vec![0.5])),
                ],
            ),
        ],
    );
    let values: Vec<f32> =
        FRAMES.iter().flat_map(|f| f.iter().enumerate().map(|(i, &v)| if float && i < 8 && i % 4 != 3 { v * 0.5 } else { v })).collect();
    build::file(p, 2, 4, 2, scale, params, &encode(p, float, &values))
}

fn from_bytes(bytes: Vec<u8>) -> Result<C3d> {
    C3d::from_bytes("test.c3d", bytes)
}

fn same(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x == y || (x.is_nan() && y.is_nan()))
}

#[test]
fn int16_and_float_storage_decode_alike_for_every_processor() {
    let nan = f32::NAN;
    for p in PROCESSORS {
        for float in [false, true] {
            let c = from_bytes(two_point_file(p, float)).unwrap();
            assert_eq!((c.processor, c.storage), (p, if float { Storage::Float } else { Storage::Int16 }));
            assert_eq!((c.num_points, c.num_frames, c.rate, c.units.as_str()), (2, 2, 100.0, "mm"));
            assert_eq!((c.labels.clone(), c.subjects.clone()), (vec!["ONE".into(), "TWO".into()], vec!["A".into(), "A".into()]));
            let pts = c.read_points(0..2).unwrap();
            let xyz = [5., -10., 15., nan, nan, nan, 6., -11., 16., 0.5, 1., 1.5];
            assert!(same(&pts.xyz, &xyz), "{p:?} float={float}: {:?}", pts.xyz);
            assert!(same(&pts.residuals, &[2.0, nan, 2.5, 0.0]), "{:?}", pts.residuals);
            assert_eq!(pts.cameras, [3, 0, 0, 0]);
            assert_eq!((c.analog.channels, c.analog.samples_per_frame, c.analog.rate), (2, 2, 200.0));
            let analog = c.read_analog(0..2).unwrap();
            assert_eq!(analog, [50., 100., 150., 300., -0.5, -102., -1.5, -104.], "{p:?} float={float}");
            assert!(c.warnings.is_empty(), "{:?}", c.warnings);
        }
    }
}

#[test]
fn frame_ranges_read_only_what_is_asked() {
    let c = from_bytes(two_point_file(Processor::Intel, false)).unwrap();
    let all = c.read_points(0..2).unwrap();
    let second = c.read_points(1..2).unwrap();
    assert!(same(&second.xyz, &all.xyz[6..]));
    assert_eq!(c.read_points(2..2).unwrap().xyz.len(), 0);
    assert_eq!(c.read_analog(1..2).unwrap(), [-0.5, -102., -1.5, -104.]);
    let err = c.read_points(1..3).unwrap_err().to_string();
    assert!(err.starts_with("test.c3d: frames 1..3 are out of range"), "{err}");
}

#[test]
fn non_finite_float_samples_are_missing_markers() {
    let mut bytes = two_point_file(Processor::Intel, true);
    let data = bytes.len() - 2 * 12 * 4;
    bytes[data..data + 4].copy_from_slice(&f32::NAN.to_le_bytes()); // frame 0, point 0, x
    bytes[data + 48 + 16 + 4..][..4].copy_from_slice(&f32::INFINITY.to_le_bytes()); // frame 1, point 1, y
    let pts = from_bytes(bytes).unwrap().read_points(0..2).unwrap();
    let visible: Vec<bool> = pts.residuals.iter().map(|r| !r.is_nan()).collect();
    assert_eq!(visible, [false, false, true, false]);
    assert!(pts.xyz[..3].iter().all(|x| x.is_nan()));
}

/// One int16 point per frame, `frames` frames stored, with extra POINT and TRIAL parameters.
fn long_file(header_last: u16, frames: usize, point: Vec<(&'static str, build::Val)>, trial: Vec<(&'static str, build::Val)>) -> Vec<u8> {
    let p = Processor::Intel;
    let mut pt = vec![("USED", I16(vec![1])), ("SCALE", F32(vec![1.])), ("UNITS", Str(vec!["m"]))];
    pt.extend(point);
    let params = build::params(p, &[("POINT", pt), ("TRIAL", trial)]);
    let data: Vec<u8> = (0..frames).flat_map(|f| encode(p, false, &[(f % 30000) as f32, 2., 3., 0.])).collect();
    build::file(p, 1, 0, header_last, 1.0, params, &data)
}

#[test]
fn frame_numbers_beyond_u16_come_from_trial_fields() {
    // start 65541 = 5 + 1·65536, end 135540 = 4468 + 2·65536 (a hi word ≥ 2 overflowed c3dio).
    let trial = vec![("ACTUAL_START_FIELD", I16(vec![5, 1])), ("ACTUAL_END_FIELD", I16(vec![4468, 2]))];
    let c = from_bytes(long_file(65535, 70_000, vec![], trial)).unwrap();
    assert_eq!((c.first_frame, c.num_frames), (65_541, 70_000));
    assert_eq!(c.read_points(69_999..70_000).unwrap().xyz, [(69_999 % 30_000) as f32, 2., 3.]);
    assert_eq!((c.units.as_str(), c.metres_per_unit), ("m", Some(1.0)));
}

#[test]
fn point_frames_are_unsigned_int16_or_float() {
    let c = from_bytes(long_file(100, 40_000, vec![("FRAMES", I16(vec![40_000u16 as i16]))], vec![])).unwrap();
    assert_eq!((c.first_frame, c.num_frames), (1, 40_000));
    let c = from_bytes(long_file(100, 40_000, vec![("LONG_FRAMES", F32(vec![40_000.]))], vec![])).unwrap();
    assert_eq!(c.num_frames, 40_000);
}

#[test]
fn a_frame_count_the_data_cannot_hold_falls_back_or_fails() {
    let frames = || vec![("FRAMES", I16(vec![40_000u16 as i16]))];
    let c = from_bytes(long_file(100, 39_999, frames(), vec![])).unwrap();
    assert_eq!(c.num_frames, 100);
    assert!(c.warnings[0].contains("POINT:FRAMES declares 40000 frames"), "{:?}", c.warnings);
    let err = from_bytes(long_file(100, 50, frames(), vec![])).err().unwrap().to_string();
    assert!(err.contains("the data section holds 50 frames but POINT:FRAMES declares 40000"), "{err}");
}

fn labelled_file(point: Vec<(&'static str, build::Val)>, subjects: Vec<(&'static str, build::Val)>) -> C3d {
    let p = Processor::Intel;
    let mut pt = vec![("USED", I16(vec![4])), ("SCALE", F32(vec![-1.]))];
    pt.extend(point);
    let params = build::params(p, &[("POINT", pt), ("SUBJECTS", subjects)]);
    from_bytes(build::file(p, 4, 0, 1, -1.0, params, &encode(p, true, &[0.; 16]))).unwrap()
}

#[test]
fn labels_continue_in_labels2_and_missing_ones_are_named() {
    let point = vec![("LABELS", Str(vec!["S1:A", "S1:B"])), ("LABELS2", Str(vec!["S2:A"]))];
    let c = labelled_file(point, vec![("LABEL_PREFIXES", Str(vec!["S1:", "S2:"]))]);
    assert_eq!(c.raw_labels, ["S1:A", "S1:B", "S2:A", "M003"]);
    assert_eq!(c.labels, ["A", "B", "A", "M003"]);
    assert_eq!(c.subjects, ["S1", "S1", "S2", ""]);
    assert!(c.warnings.iter().any(|w| w.starts_with("1 of 4 points have no label")), "{:?}", c.warnings);
    assert!(c.warnings.iter().any(|w| w == "POINT:UNITS is missing; assumed mm"), "{:?}", c.warnings);
    assert_eq!((c.units.as_str(), c.metres_per_unit), ("mm", Some(0.001)));
}

#[test]
fn prefixes_without_a_subjects_group_split_at_the_colon() {
    let c = labelled_file(vec![("LABELS", Str(vec!["Bob:LFHD", "*12", ":odd", "Tools:TOOL1Y"]))], vec![]);
    assert_eq!(c.labels, ["LFHD", "*12", ":odd", "TOOL1Y"]);
    assert_eq!(c.subjects, ["Bob", "", "", "Tools"]);
}

fn analog_file(analog: Vec<(&'static str, build::Val)>, samples: &[f32]) -> C3d {
    let p = Processor::Intel;
    let point = vec![("USED", I16(vec![0])), ("SCALE", F32(vec![1.])), ("RATE", F32(vec![10.]))];
    let params = build::params(p, &[("POINT", point), ("ANALOG", analog)]);
    from_bytes(build::file(p, 0, samples.len() as u16, 1, 1.0, params, &encode(p, false, samples))).unwrap()
}

#[test]
fn analog_offsets_may_be_float_and_samples_unsigned() {
    let analog = vec![("USED", I16(vec![1])), ("OFFSET", F32(vec![2048.])), ("SCALE", F32(vec![0.5])), ("FORMAT", Str(vec!["UNSIGNED"]))];
    let c = analog_file(analog, &[-1., 2048., 2050.]);
    assert_eq!((c.analog.channels, c.analog.samples_per_frame, c.analog.rate), (1, 3, 30.0));
    assert_eq!(c.read_analog(0..1).unwrap(), [(65535. - 2048.) * 0.5, 0., 1.]);
}

#[test]
fn analog_values_that_do_not_split_into_channels_are_skipped_with_a_warning() {
    let c = analog_file(vec![("USED", I16(vec![2]))], &[1., 2., 3.]);
    assert_eq!(c.analog.channels, 0);
    assert!(c.warnings.iter().any(|w| w.contains("do not split into channels")), "{:?}", c.warnings);
    assert!(c.read_analog(0..1).unwrap().is_empty());
}

#[test]
fn event_group_times_are_minutes_and_seconds() {
    let event = vec![
        ("USED", I16(vec![2])),
        ("TIMES", F32(vec![0., 1.5, 1., 2.])),
        ("LABELS", Str(vec!["Foot Strike", "Foot Off"])),
        ("CONTEXTS", Str(vec!["Left", "Right"])),
    ];
    let p = Processor::Intel;
    let params = build::params(p, &[("POINT", vec![("SCALE", F32(vec![1.]))]), ("EVENT", event)]);
    let c = from_bytes(build::file(p, 0, 0, 1, 1.0, params, &[])).unwrap();
    let e = |label: &str, context: &str, time| Event { label: label.into(), context: context.into(), time };
    assert_eq!(c.events, [e("Foot Strike", "Left", 1.5), e("Foot Off", "Right", 62.0)]);
}

#[test]
fn parameters_of_any_group_are_readable() {
    let c = from_bytes(two_point_file(Processor::Mips, false)).unwrap();
    let scale = c.params.get("analog", "scale").unwrap();
    assert_eq!((scale.dims.clone(), scale.data.clone()), (vec![2], ParamData::Float(vec![1., 2.])));
    assert_eq!(c.params.get("POINT", "LABELS").unwrap().strings(), ["A:ONE", "A:TWO"]);
    assert_eq!(c.params.get("POINT", "UNITS").unwrap().dims, [2, 1]);
    assert!(c.params.get("POINT", "NOPE").is_none());
}

fn err(bytes: Vec<u8>) -> String {
    from_bytes(bytes).err().expect("should fail").to_string()
}

#[test]
fn broken_headers_and_parameter_sections_are_errors() {
    let good = two_point_file(Processor::Intel, false);
    assert_eq!(err(vec![]), "test.c3d: not a C3D file: the file is empty, shorter than the 512-byte header");
    assert!(err(good[..300].to_vec()).contains("the file is 300 bytes"));
    let with = |at: usize, b: u8| {
        let mut v = good.clone();
        v[at] = b;
        v
    };
    assert!(err(with(1, 0x51)).contains("byte 2 is 0x51, expected 0x50"));
    assert!(err(with(0, 0)).contains("parameter block number is 0"));
    assert!(err(with(0, 200)).contains("the parameter section (bytes 101888..101892) runs past the end of the file"));
    assert!(err(with(512 + 3, 99)).contains("unknown processor type 99"));
    assert!(err(with(512 + 2, 40)).contains("the parameter section (40 blocks)"));
    // The first record is the POINT group: name at 518, next-record offset at 523.
    let offset = |o: i16| {
        let mut v = good.clone();
        v[523..525].copy_from_slice(&o.to_le_bytes());
        v
    };
    assert!(err(offset(-2)).contains("'POINT' at byte 516: its next-record offset points back to byte 521"));
    assert!(err(offset(1)).contains("points back to byte 524"), "into the record itself");
    let c = from_bytes(offset(0x7ffe)).unwrap();
    assert!(c.warnings[0].contains("points past the parameter section"), "{:?}", c.warnings);
    let type_at = 512 + 4 + 2 + 5 + 3 + 2 + 4 + 2; // the POINT:USED record's type byte
    assert!(err(with(type_at, 7)).contains("parameter 'USED' at byte 526 has unknown type 7"), "{}", err(with(type_at, 7)));
    assert!(
        err(with(type_at + 2, 255)).contains("record at byte 526 runs past the end of the parameter section (byte 1024)"),
        "absurd dimensions"
    );
    assert!(err(good[..good.len() - 1].to_vec()).contains("the data section holds 1 frames but the header declares 2"));
}

/// The same data in all six variants, within one int16 quantum (|POINT:SCALE| = 0.28 mm): the
/// float files and the DEC int file were not all rounded the same way.
#[test]
fn sample02_decodes_the_same_in_all_six_variants() {
    let mut reference: Option<(Points, Vec<f32>)> = None;
    for kind in ["int", "real"] {
        for proc in ["pc", "dec", "sgi"] {
            let c = open(&format!("c3dorg_sample02_{proc}_{kind}.c3d"));
            assert_eq!((c.num_points, c.num_frames, c.first_frame, c.rate), (36, 89, 1, 50.0));
            assert_eq!((c.analog.channels, c.analog.samples_per_frame, c.analog.rate), (16, 4, 200.0));
            let (pts, analog) = (c.read_points(0..89).unwrap(), c.read_analog(0..89).unwrap());
            let mid = &pts.xyz[44 * 36 * 3..45 * 36 * 3];
            let (lo, hi) = bbox(mid);
            let want = ([-59.6, 844.7, 41.6], [555.1, 1557.2, 1393.3]);
            assert!((0..3).all(|k| (lo[k] - want.0[k]).abs() < 0.05 && (hi[k] - want.1[k]).abs() < 0.05), "{proc}_{kind}: {lo:?} {hi:?}");
            if let Some((p0, a0)) = &reference {
                let tol = c.scale.abs() + 1e-3;
                let close =
                    |a: &[f32], b: &[f32], tol: f32| a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol || (x.is_nan() && y.is_nan()));
                assert!(close(&pts.xyz, &p0.xyz, tol) && close(&pts.residuals, &p0.residuals, 1e-3), "{proc}_{kind} points");
                assert!(close(&analog, a0, 1e-3), "{proc}_{kind} analog");
            } else {
                reference = Some((pts, analog));
            }
        }
    }
}

fn bbox(xyz: &[f32]) -> ([f32; 3], [f32; 3]) {
    let mut b = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in xyz.chunks(3).filter(|p| !p[0].is_nan()) {
        for (k, &x) in p.iter().enumerate() {
            b.0[k] = b.0[k].min(x);
            b.1[k] = b.1[k].max(x);
        }
    }
    b
}

#[test]
fn real_files_match_the_reference_values() {
    let cmu = open("cmu_02_05.c3d");
    assert_eq!((cmu.num_points, cmu.num_frames, cmu.rate, cmu.subjects[0].as_str()), (41, 1854, 120.0, "TakeoMonday"));
    let i = cmu.labels.iter().position(|l| l == "RBWT").unwrap();
    let f0 = cmu.read_points(0..1).unwrap();
    let rbwt = &f0.xyz[3 * i..3 * i + 3];
    assert!(rbwt.iter().zip([-158.742, 532.915, 999.431]).all(|(a, b)| (a - b).abs() < 1e-3), "{rbwt:?}");
    let pig = open("pycgm_plugingait_fullbody_movement.c3d");
    assert_eq!((pig.num_points, pig.num_frames, pig.first_frame), (239, 323, 695));
    let mid = pig.read_points(161..162).unwrap();
    assert_eq!(mid.residuals.iter().filter(|r| !r.is_nan()).count(), 231);
    let qtm = open("ezc3d_qualisys_qtm.c3d");
    assert_eq!((qtm.first_frame, qtm.num_frames, qtm.events.len(), qtm.events[0].label.as_str()), (705, 340, 7, "LHS"));
}

#[test]
fn written_files_read_back() {
    let labels: Vec<String> = ["LFHD", "RFHD", "box:m1"].iter().map(|s| s.to_string()).collect();
    let mut points: Vec<[f32; 3]> = (0..4 * 3).map(|i| [i as f32, 2.0 * i as f32 + 0.5, -(i as f32)]).collect();
    points[4] = [f32::NAN; 3]; // frame 1, marker 1: a gap
    let bytes = write::to_bytes("w.c3d", &labels, &points, 120.0, "mm").unwrap();
    let c = C3d::from_bytes("w.c3d", bytes).unwrap();
    assert_eq!(c.raw_labels, labels);
    assert_eq!((c.num_frames, c.rate, c.units.as_str(), c.warnings.len()), (4, 120.0, "mm", 0), "{:?}", c.warnings);
    let p = c.read_points(0..4).unwrap();
    for (k, want) in points.iter().enumerate() {
        for a in 0..3 {
            let got = p.xyz[3 * k + a];
            assert!(if want[a].is_nan() { got.is_nan() } else { got == want[a] }, "{k} {a}");
        }
    }
    assert!(write::to_bytes("w.c3d", &labels, &points[..5], 120.0, "mm").is_err());
    assert!(write::to_bytes("w.c3d", &[], &[], 120.0, "mm").is_err());
}
