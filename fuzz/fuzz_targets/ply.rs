//! `model::ply::parse_ply` (ASCII and binary PLY through ply-rs-bw, then the mesh checks) on
//! arbitrary bytes. `ply_cad_model` takes what parses one step further, at a tenth the speed.
#![no_main]

use std::path::Path;

use certipose::model::ply::parse_ply;
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    check(&parse_ply(Path::new(PATH), data));
});
