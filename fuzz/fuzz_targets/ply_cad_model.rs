//! The `ply` target one step further: a mesh that `model::ply::parse_ply` accepts is assembled
//! into a `CadModel` as `load_models_dir` does (diameter, keypoints, surface samples, grid,
//! BVH, k-d tree), with 64 samples to keep runs fast. Same seeds as `ply`.
#![no_main]

use std::path::Path;

use certipose::model::ply::parse_ply;
use certipose::model::{CadModel, CadModelOptions};
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mesh = parse_ply(Path::new(PATH), data);
    check(&mesh);
    if let Ok(mesh) = mesh {
        let options = CadModelOptions {
            dense_samples: 64,
            certificate_samples: 64,
            ..CadModelOptions::default()
        };
        check(&CadModel::new(1, mesh, options, PATH));
    }
});
