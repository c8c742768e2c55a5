//! `bop::gt::parse_scene_gt` (BOP `scene_gt.json`) on arbitrary bytes, with and without the
//! poses (inference reads only obj_id; evaluation parses and validates the poses).
#![no_main]

use std::path::Path;

use certipose::bop::gt::parse_scene_gt;
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    check(&parse_scene_gt(Path::new(PATH), data, false));
    check(&parse_scene_gt(Path::new(PATH), data, true));
});
