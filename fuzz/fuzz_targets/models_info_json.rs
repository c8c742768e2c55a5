//! `model::library::parse_models_info` (BOP `models_info.json`) on arbitrary bytes.
#![no_main]

use std::path::Path;

use certipose::model::library::parse_models_info;
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    check(&parse_models_info(Path::new(PATH), data));
});
