//! What the fuzz targets (fuzz/, docs/FUZZING.md) found, one test per finding, named after
//! what broke: each input now gives a one-line error naming the file and the field.

use std::path::Path;

use certipose::bop::camera::parse_scene_camera;
use certipose::bop::gt::parse_scene_gt;

/// Asserts `result` is an error on one line containing every needle.
fn assert_one_line_error<T: std::fmt::Debug>(result: certipose::Result<T>, needles: &[&str]) {
    let msg = result.unwrap_err().to_string();
    assert!(!msg.contains(['\n', '\r']), "not one line: {msg:?}");
    for n in needles {
        assert!(msg.contains(n), "{n:?} missing from: {msg}");
    }
}

#[test]
fn image_key_with_a_line_break() {
    // scene_camera_json: a key that is not an image id was the error's field, verbatim.
    let text = br#"{"a\nb": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, 1]}}"#;
    assert_one_line_error(
        parse_scene_camera(Path::new("scene_camera.json"), text),
        &[r"scene_camera.json: a\nb: key is not an image id"],
    );
    let text = br#"{"\r\n": []}"#;
    assert_one_line_error(
        parse_scene_gt(Path::new("scene_gt.json"), text, false),
        &[r"scene_gt.json: \r\n: key is not an image id"],
    );
}
