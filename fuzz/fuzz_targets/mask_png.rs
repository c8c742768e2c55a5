//! `bop::mask::parse_mask` on arbitrary bytes. The first four bytes are the expected size
//! (width, height: little-endian u16, the depth image's size in a real run), the rest is the
//! PNG; the seeds carry their own size, so mutations explore both matching and mismatching
//! sizes.
#![no_main]

use std::path::Path;

use certipose::bop::mask::parse_mask;
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 4 {
        return;
    }
    let width = u16::from_le_bytes([data[0], data[1]]) as u32;
    let height = u16::from_le_bytes([data[2], data[3]]) as u32;
    check(&parse_mask(Path::new(PATH), &data[4..], width, height));
});
