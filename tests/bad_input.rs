//! Loaders and bad input at the library layer: each case gives an `Error` whose message names
//! the file (or object) and the field, never a panic.

mod common;

use std::path::PathBuf;

use certipose::backend::{Backend, CpuBackend};
use certipose::batch::CorrectionBatch;
use certipose::corrector::{correct, CorrectorParams};
use certipose::model::keypoints::farthest_point_keypoints;
use certipose::model::ply::write_ply;
use certipose::model::{load_mesh, CadModel, CadModelOptions, Mesh};
use certipose::synth::instance::{simulate_instance, SimulationParams};
use glam::Vec3;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("certipose-test-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn tetrahedron() -> Mesh {
    Mesh {
        vertices: vec![
            Vec3::ZERO,
            Vec3::new(100.0, 0.0, 0.0),
            Vec3::new(0.0, 100.0, 0.0),
            Vec3::new(0.0, 0.0, 100.0),
        ],
        triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    }
}

#[test]
fn ply_ascii_binary_and_obj_load() {
    let dir = temp_dir("load");
    let ascii = dir.join("quad.ply");
    std::fs::write(
        &ascii,
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
         element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n",
    )
    .unwrap();
    let m = load_mesh(&ascii).unwrap();
    assert_eq!(m.vertices.len(), 4);
    assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);

    let bin = dir.join("tet.ply");
    write_ply(&bin, &tetrahedron()).unwrap();
    assert_eq!(load_mesh(&bin).unwrap(), tetrahedron());

    let obj = dir.join("tri.obj");
    std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3 4\n").unwrap();
    let m = load_mesh(&obj).unwrap();
    assert_eq!(m.triangles.len(), 2);
}

#[test]
fn truncated_ply_is_an_error_naming_the_file() {
    let dir = temp_dir("trunc");
    let path = dir.join("obj_000009.ply");
    write_ply(&path, &tetrahedron()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 20]).unwrap();
    let err = load_mesh(&path).unwrap_err().to_string();
    assert!(err.contains("obj_000009.ply"), "{err}");
}

#[test]
fn meshes_without_triangles_or_with_nan_vertices_are_rejected() {
    let dir = temp_dir("badmesh");
    let empty = dir.join("empty.ply");
    std::fs::write(
        &empty,
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
         element face 0\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n",
    )
    .unwrap();
    let err = load_mesh(&empty).unwrap_err().to_string();
    assert!(
        err.contains("empty.ply") && err.contains("no triangles"),
        "{err}"
    );

    let mut nan = tetrahedron();
    nan.vertices[2].y = f32::NAN;
    let path = dir.join("nan.ply");
    write_ply(&path, &nan).unwrap();
    let err = load_mesh(&path).unwrap_err().to_string();
    assert!(err.contains("nan.ply") && err.contains("vertex 2"), "{err}");

    let err = load_mesh(&dir.join("missing.ply")).unwrap_err().to_string();
    assert!(err.contains("missing.ply"), "{err}");
    let err = load_mesh(&dir).unwrap_err().to_string();
    assert!(
        err.contains("extension") || err.contains("directory"),
        "{err}"
    );
}

#[test]
fn bundled_models_load_with_their_keypoints_and_diameters() {
    let lib = common::bundled_models();
    assert_eq!(
        lib.models.iter().map(|m| m.id).collect::<Vec<_>>(),
        vec![1, 2, 3, 4]
    );
    for m in &lib.models {
        // models_info.json diameters are the max vertex distance.
        assert!(
            (m.diameter - m.mesh.vertex_diameter()).abs() < 0.01,
            "model {}",
            m.id
        );
        assert!(m.keypoints.len() >= 9);
        assert_eq!(m.dense_samples.len(), 1000);
    }
    assert!(lib.get(3).unwrap().mesh.triangles.len() >= 5000);
    // Without a keypoints file: 12 FPS keypoints, deterministic.
    let mesh = lib.get(2).unwrap().mesh.clone();
    let a = CadModel::new(2, mesh.clone(), CadModelOptions::default(), "x").unwrap();
    assert_eq!(a.keypoints.len(), 12);
    assert_eq!(a.keypoints, farthest_point_keypoints(&mesh.vertices, 12));
    let max_x = mesh.vertices.iter().map(|v| v.x).fold(f32::MIN, f32::max);
    assert_eq!(a.keypoints[0].x, max_x);
}

#[test]
fn corrector_rejects_empty_clouds_and_survives_degenerate_keypoints() {
    let lib = common::bundled_models();
    let model = &lib.models[1];
    let inst = simulate_instance(model, 1, &SimulationParams::default(), 4);
    let p = CorrectorParams::default();
    let err = correct(model, &[], &inst.keypoints, &p)
        .unwrap_err()
        .to_string();
    assert!(err.contains("obj_id 2") && err.contains("points"), "{err}");
    let err = correct(model, &inst.observation.points, &inst.keypoints[..3], &p)
        .unwrap_err()
        .to_string();
    assert!(err.contains("keypoints"), "{err}");
    let nan = vec![Vec3::NAN; model.keypoints.len()];
    assert!(correct(model, &inst.observation.points, &nan, &p).is_err());
    // Degenerate keypoints: all equal, and all on a line.
    let c = inst.truth.translation;
    let same = vec![c; model.keypoints.len()];
    let line: Vec<Vec3> = (0..model.keypoints.len())
        .map(|i| c + Vec3::X * i as f32)
        .collect();
    for kp in [same, line] {
        let r = correct(model, &inst.observation.points, &kp, &p).unwrap();
        assert!(
            r.pose.rotation.is_finite()
                && r.pose.translation.is_finite()
                && r.objective.is_finite()
        );
    }
}

#[test]
fn cpu_batch_equals_single_instance_calls() {
    let lib = common::bundled_models();
    let sim = SimulationParams::default();
    let params = vec![CorrectorParams::default(); lib.models.len()];
    let mut batch = CorrectionBatch::new();
    let mut singles = Vec::new();
    for k in 0..12u64 {
        let mi = (k % 4) as usize;
        let inst = simulate_instance(&lib.models[mi], mi, &sim, 500 + k);
        batch
            .push(&lib, mi, &inst.observation.points, &inst.keypoints)
            .unwrap();
        singles.push(
            correct(
                &lib.models[mi],
                &inst.observation.points,
                &inst.keypoints,
                &params[mi],
            )
            .unwrap(),
        );
    }
    assert!(batch.push(&lib, 0, &[], &[]).is_err());
    assert_eq!(batch.len(), 12);
    let out = CpuBackend.correct(&lib, &params, &batch).unwrap();
    assert_eq!(out, singles);
}
