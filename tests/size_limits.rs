//! A file whose header claims a huge size is a one-line error naming the file and the field,
//! raised before anything of that size is allocated (issue 10): PLY element counts are checked
//! against the bytes after the header, PNG sizes are read from the header before decoding.

use std::path::{Path, PathBuf};

use certipose::bop::depth::{parse_depth, MAX_IMAGE_PIXELS};
use certipose::bop::mask::parse_mask;
use certipose::bop::{read_depth, read_mask};
use certipose::model::load_mesh;
use certipose::model::ply::parse_ply;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("certipose-size-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Asserts `err` is one line containing every needle.
fn assert_one_line(err: &certipose::Error, needles: &[&str]) {
    let msg = err.to_string();
    assert!(!msg.contains('\n'), "not one line: {msg:?}");
    for n in needles {
        assert!(msg.contains(n), "{n:?} missing from: {msg}");
    }
}

/// A PLY header declaring `vertices` vertices and `faces` faces in `format`, then `body`.
fn ply(format: &str, vertices: u64, faces: u64, body: &[u8]) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat {format} 1.0\nelement vertex {vertices}\nproperty float x\nproperty float y\n\
         property float z\nelement face {faces}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    .into_bytes();
    out.extend_from_slice(body);
    out
}

/// A PNG that is only a signature, an IHDR chunk (16-bit grayscale) and IEND: a valid header
/// for any size, with no pixel data.
fn png_header(width: u32, height: u32) -> Vec<u8> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Sixteen);
    drop(encoder.write_header().unwrap());
    out
}

#[test]
fn ply_claiming_a_trillion_vertices() {
    let dir = temp_dir("ply-vertices");
    for format in ["binary_little_endian", "binary_big_endian", "ascii"] {
        let path = dir.join(format!("huge_{format}.ply"));
        std::fs::write(&path, ply(format, 1_000_000_000_000, 1, b"0 0 0\n")).unwrap();
        let err = load_mesh(&path).unwrap_err();
        assert_one_line(
            &err,
            &[
                &format!("huge_{format}.ply"),
                "element vertex",
                "count 1000000000000 is more than the file can hold",
            ],
        );
    }
}

#[test]
fn ply_claiming_a_trillion_faces() {
    let vertices = [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    let body: Vec<u8> = vertices.iter().flat_map(|v| v.to_le_bytes()).collect();
    let bytes = ply("binary_little_endian", 3, 1_000_000_000_000, &body);
    let err = parse_ply(Path::new("faces.ply"), &bytes).unwrap_err();
    // 36 bytes of vertices, then at least one byte (the list count) per face.
    assert_one_line(
        &err,
        &[
            "faces.ply: element face: count 1000000000000",
            "1000000000036 bytes needed after the header, 36 present",
        ],
    );
}

#[test]
fn ply_counts_that_just_fit_pass_the_check() {
    // The smallest ASCII body for 3 vertices: one digit and one separator per number, minus
    // the last line break (18 - 1 bytes). It gets past the count check to the mesh check.
    let bytes = ply("ascii", 3, 0, b"0 0 0\n1 0 0\n0 1 0");
    let err = parse_ply(Path::new("tight.ply"), &bytes).unwrap_err();
    assert_one_line(&err, &["tight.ply: face: the mesh has no triangles"]);
    let bytes = ply("ascii", 3, 1, b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2");
    let mesh = parse_ply(Path::new("small.ply"), &bytes).unwrap();
    assert_eq!(mesh.triangles, vec![[0, 1, 2]]);
}

#[test]
fn binary_ply_element_without_properties() {
    // Zero bytes per element: nothing bounds the count, so ply-rs-bw would loop 10¹² times.
    let bytes = b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nend_header\n";
    let err = parse_ply(Path::new("empty_element.ply"), bytes).unwrap_err();
    assert_one_line(
        &err,
        &["empty_element.ply: element vertex: count 1000000000000 with no properties"],
    );
}

#[test]
fn ply_parse_errors_are_one_line() {
    // ply-rs-bw reports a bad ASCII line over several lines, quoting it.
    let bytes = ply("ascii", 3, 1, b"0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n");
    let err = parse_ply(Path::new("bad_number.ply"), &bytes).unwrap_err();
    assert_one_line(&err, &["bad_number.ply: payload: not a readable PLY file"]);
}

#[test]
fn depth_png_claiming_100000_by_100000_pixels() {
    let dir = temp_dir("depth");
    let path = dir.join("000000.png");
    std::fs::write(&path, png_header(100_000, 100_000)).unwrap();
    let err = read_depth(&path).unwrap_err();
    assert_one_line(
        &err,
        &[
            "000000.png: size: 100000×100000 is more than the",
            &format!("{MAX_IMAGE_PIXELS} pixels"),
        ],
    );
    // Just over the limit in one dimension only.
    let err = parse_depth(Path::new("wide.png"), &png_header(1 << 25, 2)).unwrap_err();
    assert_one_line(&err, &["wide.png: size: 33554432×2"]);
}

#[test]
fn mask_png_claiming_100000_by_100000_pixels() {
    let dir = temp_dir("mask");
    let path = dir.join("000000_000000.png");
    std::fs::write(&path, png_header(100_000, 100_000)).unwrap();
    let err = read_mask(&path, 640, 480).unwrap_err();
    assert_one_line(
        &err,
        &["000000_000000.png: size: mask is 100000×100000 but the depth image is 640×480"],
    );
    // Even when a caller expects that size, the limit holds.
    let err = parse_mask(
        Path::new("m.png"),
        &png_header(100_000, 100_000),
        100_000,
        100_000,
    )
    .unwrap_err();
    assert_one_line(&err, &["m.png: size: 100000×100000 is more than the"]);
}
