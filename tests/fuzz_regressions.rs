//! What the fuzz targets (fuzz/, docs/FUZZING.md) found, one test per finding, named after
//! what broke: each input now gives a one-line error naming the file and the field.

use std::path::Path;

use certipose::bop::camera::parse_scene_camera;
use certipose::bop::gt::parse_scene_gt;
use certipose::model::obj::parse_obj;
use certipose::pipeline::config::ParamsConfig;
use certipose::pipeline::records::{format_records, parse_records};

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

#[test]
fn obj_relative_index_past_the_start() {
    // obj: a relative texture index before the first texture coordinate made tobj multiply a
    // wrapped index (a panic with overflow checks on, a wrapped index without them).
    let text = b"v 0 0 0\nv 0 1 0\nv 1 0 0\nvt 0 0\nf 1/1/ 2/-22222222222223 3/1\n";
    assert_one_line_error(
        parse_obj(Path::new("obj_000001.obj"), text),
        &[
            "obj_000001.obj: line 5: index -22222222222223 refers to no texture coordinate (1 before this line, 1 in the file)",
        ],
    );
    let text = b"v 0 0 0\nv 0 1 0\nv 1 0 0\nvn 0 0 1\nf 1//1 2//1 3//-2\n";
    assert_one_line_error(
        parse_obj(Path::new("m.obj"), text),
        &["m.obj: line 5: index -2 refers to no normal"],
    );
    // Also where a later line is not UTF-8 (tobj exports the groups before it first).
    let text = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//-21\ng b\n\xff\n";
    assert_one_line_error(
        parse_obj(Path::new("m.obj"), text),
        &["m.obj: line 5: index -21 refers to no normal"],
    );
    let text = b"v 0 0 0\nv 0 1 0\nf 1 2 4\n";
    assert_one_line_error(
        parse_obj(Path::new("m.obj"), text),
        &["m.obj: line 3: index 4 refers to no vertex"],
    );
    // What tobj reads stays readable: forward references, relative indices, and texture
    // indices in a file without texture coordinates (tobj ignores them).
    let fine = b"f 1 2 3\nv 0 0 0\nv 0 1 0\nv 1 0 0\nf -3/7 -2/7 -1/7\n";
    let mesh = parse_obj(Path::new("m.obj"), fine).unwrap();
    assert_eq!(mesh.triangles.len(), 2);
}

#[test]
fn certificates_jsonl_number_beyond_f32() {
    // certificates_jsonl: 2.7e53 read as an infinite objective, which writing turned into null.
    let line = r#"{"scene_id":1,"im_id":0,"obj_id":1,"estimator":0,"row":0,"gt_index":null,"frac3d":null,"oc3d":false,"ratio2d":null,"oc2d":false,"oc":false,"objective":2.7e53,"iterations":100,"points":50,"mask_pixels":60,"R":[0,-1,0,1,0,0,0,0,1],"t":[0,0,500],"skipped":null}"#;
    let path = Path::new("certificates.jsonl");
    assert_one_line_error(
        parse_records(path, format!("\n{line}\n").as_bytes()),
        &["certificates.jsonl: line 2: objective: a number beyond the range of a 32-bit float"],
    );
    let far = line
        .replace(r#""t":[0,0,500]"#, r#""t":[0,0,5e40]"#)
        .replace("2.7e53", "2.7e13");
    assert_one_line_error(
        parse_records(path, far.as_bytes()),
        &["line 1: t: a number beyond"],
    );
    let fine = line.replace("2.7e53", "2.7e13");
    let records = parse_records(path, fine.as_bytes()).unwrap();
    assert_eq!(
        parse_records(path, format_records(&records).as_bytes()).unwrap(),
        records
    );
}

#[test]
fn config_unknown_key_with_a_line_break() {
    // config_json: serde's "unknown field" message quotes the key, line break and all.
    let text = br#"{ "d:f\n1": {} }"#;
    assert_one_line_error(
        ParamsConfig::parse(Path::new("config.json"), text),
        &[r"config.json: line 1 column 10: unknown field `d:f\n1`, expected one of"],
    );
}
