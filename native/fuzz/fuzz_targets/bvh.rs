//! The BVH reader on arbitrary bytes: it must return a value or a `ModelError`, never panic, and
//! whatever it accepts must evaluate (forward kinematics on the first frames).
#![no_main]
use hoikit_core::bvh;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(b) = bvh::parse(Path::new("fuzz.bvh"), data) {
        let n = b.num_frames.min(2);
        b.world_positions(0..n).unwrap();
        b.local_rotations(0..n).unwrap();
        b.local_translations(0..n).unwrap();
    }
});
