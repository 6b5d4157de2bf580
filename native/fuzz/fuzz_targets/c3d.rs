//! Arbitrary bytes as a C3D file: open, read every frame's points and analog samples, and every
//! parameter. Any panic, hang or outsized allocation is a bug.
#![no_main]
use hoikit_core::c3d::C3d;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(c) = C3d::from_bytes("fuzz.c3d", data.to_vec()) else { return };
    let _ = c.read_points(0..c.num_frames);
    let _ = c.read_analog(0..c.num_frames);
    for p in c.params.iter() {
        let _ = (p.strings(), p.numbers(), p.count());
    }
});
