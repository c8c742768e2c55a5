//! `bop::depth::parse_depth` (uint16 depth PNG) on arbitrary bytes.
#![no_main]

use std::path::Path;

use certipose::bop::depth::parse_depth;
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let depth = parse_depth(Path::new(PATH), data);
    check(&depth);
    if let Ok(d) = depth {
        assert_eq!(
            d.values.len() as u64,
            u64::from(d.width) * u64::from(d.height)
        );
    }
});
