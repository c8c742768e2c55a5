//! `bop::camera::parse_scene_camera` (BOP `scene_camera.json`) on arbitrary bytes.
#![no_main]

use std::path::Path;

use certipose::bop::camera::parse_scene_camera;
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    check(&parse_scene_camera(Path::new(PATH), data));
});
