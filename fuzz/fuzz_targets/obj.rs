//! `model::obj::parse_obj` (Wavefront OBJ, through tobj) on arbitrary bytes; a mesh that
//! parses is checked as `read_obj` returns it: every triangle's indices name a vertex.
#![no_main]

use std::path::Path;

use certipose::model::obj::parse_obj;
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mesh = parse_obj(Path::new(PATH), data);
    check(&mesh);
    if let Ok(mesh) = mesh {
        let n = mesh.vertices.len() as u32;
        assert!(
            mesh.triangles.iter().flatten().all(|&i| i < n),
            "index out of range"
        );
        assert!(
            mesh.vertices.iter().all(|v| v.is_finite()),
            "non-finite vertex"
        );
    }
});
