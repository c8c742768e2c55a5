//! The depth certificate (beyond the paper): its z-buffer against obvhs ray casting of the same
//! posed mesh; the true pose of a rendered view is certified however wrong the mask is (a
//! third of it replaced by background) and under depth noise that grows with distance when the
//! tolerance follows it; poses moved by 0.1·D along or across the view, or turned by 20°, are
//! rejected; a detector's mask that bleeds past the outline and onto an occluder in front
//! still certifies the true pose (and not the moved ones), where the first version's mask test
//! rejected it; an empty mask, a fully occluded object and a missing depth image are not
//! certified (or are an error); the GPU kernel gives the CPU twin's counts and decisions.

mod common;
mod gpu_support;

use std::sync::Arc;

use certipose::backend::{Backend, CpuBackend};
use certipose::batch::CertificateBatch;
use certipose::certificate::depth::{certificate_depth, render_depth, render_region};
use certipose::certificate::{CertificateKind, CertificateParams};
use certipose::math::{Pose, Rng};
use certipose::scene::{DepthMap, MaskRegion};
use certipose::synth::instance::default_camera;
use glam::{Mat3, Vec3};

fn pose_for(rng: &mut Rng, d: f32) -> Pose {
    Pose::new(
        rng.rotation(),
        Vec3::new(rng.range(-0.3, 0.3) * d, rng.range(-0.3, 0.3) * d, 3.0 * d),
    )
}

fn z_buffer_matches_ray_casting() {
    let lib = common::bundled_models();
    let camera = default_camera();
    let mut rng = Rng::new(4);
    for model in &lib.models {
        for _ in 0..3 {
            let pose = pose_for(&mut rng, model.diameter);
            let region = render_region(model, &pose, &camera);
            let z = render_depth(model, &pose, &camera, region);
            let (u0, v0, w, _) = region;
            let (mut both, mut close, mut differ) = (0, 0, 0);
            for (j, &zr) in z.iter().enumerate() {
                let (u, v) = (u0 + j as u32 % w, v0 + j as u32 / w);
                let hit = model
                    .bvh
                    .depth_along(&pose, camera.ray_direction(u as f32, v as f32));
                match (zr > 0.0, hit) {
                    (true, Some(zc)) => {
                        both += 1;
                        close += ((zr - zc).abs() < 1e-3 * model.diameter) as u32;
                    }
                    (false, None) => {}
                    _ => differ += 1,
                }
            }
            assert!(both > 500, "obj {}: {both} pixels", model.id);
            assert!(
                close as f32 >= 0.999 * both as f32,
                "obj {}: {close}/{both}",
                model.id
            );
            assert!(
                differ as f32 <= 0.005 * both as f32,
                "obj {}: {differ}",
                model.id
            );
        }
    }
}

/// A rendered view of `pose`: its depth (with `noise(z)` mm of Gaussian noise) over a
/// background plane 1.5 D behind the object, and its silhouette as the mask.
fn view(
    model: &certipose::model::CadModel,
    pose: &Pose,
    rng: &mut Rng,
    noise: impl Fn(f32) -> f32,
) -> (DepthMap, MaskRegion) {
    let camera = default_camera();
    let (w, h) = (camera.width, camera.height);
    let z = render_depth(model, pose, &camera, (0, 0, w, h));
    let back = pose.translation.z + 1.5 * model.diameter;
    let mut mask = MaskRegion::empty(0, 0, w, h);
    let mm = z
        .iter()
        .enumerate()
        .map(|(j, &zr)| {
            let base = if zr > 0.0 {
                mask.set(j as u32 % w, j as u32 / w);
                zr
            } else {
                back
            };
            base + noise(base) * rng.normal()
        })
        .collect();
    (
        DepthMap {
            width: w,
            height: h,
            mm,
        },
        mask,
    )
}

/// `view` with an occluder in front of the left half of the object's columns (a plane 0.5·D
/// nearer the camera), and a detector's mask of it: the visible part dilated by 2 px, and
/// bled 14 px onto the occluder. Returns the depth, the visible mask and the detector's.
fn occluded_view(
    model: &certipose::model::CadModel,
    pose: &Pose,
    rng: &mut Rng,
) -> (DepthMap, MaskRegion, MaskRegion) {
    let (mut depth, silhouette) = view(model, pose, rng, |_| 1.0);
    let (w, h) = (depth.width, depth.height);
    let cols: Vec<u32> = silhouette.pixels().map(|(u, _)| u).collect();
    let (lo, hi) = (*cols.iter().min().unwrap(), *cols.iter().max().unwrap());
    let cut = lo + (hi - lo) / 2;
    let near = pose.translation.z - 0.5 * model.diameter;
    let (vs, ve) = silhouette
        .pixels()
        .fold((u32::MAX, 0), |(a, b), (_, v)| (a.min(v), b.max(v)));
    let occluder = |u: u32, v: u32| u <= cut && (vs.saturating_sub(16)..=ve + 16).contains(&v);
    let mut visible = MaskRegion::empty(0, 0, w, h);
    for v in 0..h {
        for u in 0..w {
            if occluder(u, v) {
                depth.mm[(v * w + u) as usize] = near + rng.normal();
            } else if silhouette.get(u, v) {
                visible.set(u, v);
            }
        }
    }
    let near_visible = |u: u32, v: u32, r: i64| {
        (-r..=r).any(|dv| {
            (-r..=r).any(|du| {
                let (x, y) = (u as i64 + du, v as i64 + dv);
                x >= 0 && y >= 0 && x < w as i64 && y < h as i64 && visible.get(x as u32, y as u32)
            })
        })
    };
    let mut detected = MaskRegion::empty(0, 0, w, h);
    for v in 0..h {
        for u in 0..w {
            let r = if occluder(u, v) { 14 } else { 2 };
            if near_visible(u, v, r) {
                detected.set(u, v);
            }
        }
    }
    (depth, visible, detected)
}

/// Wrong poses near `truth`: 0.1·D across the view, moved along it by each of `along` (× D;
/// positive: away from the camera), and turned by 20°.
fn moved_poses(truth: &Pose, d: f32, along: &[f32]) -> Vec<(String, Pose)> {
    let mut out = vec![(
        "0.1·D across".to_string(),
        Pose::new(truth.rotation, truth.translation + Vec3::X * 0.1 * d),
    )];
    for &k in along {
        out.push((
            format!("{k}·D along the view"),
            Pose::new(truth.rotation, truth.translation + Vec3::Z * k * d),
        ));
    }
    out.push((
        "20° turn".to_string(),
        Pose::new(
            Mat3::from_rotation_y(20f32.to_radians()) * truth.rotation,
            truth.translation,
        ),
    ));
    out
}

fn params(a: f32) -> CertificateParams {
    CertificateParams {
        kind: CertificateKind::Depth,
        depth_noise_a: Some(a),
        ..Default::default()
    }
}

fn true_poses_pass_with_bad_masks_and_moved_poses_fail() {
    let lib = common::bundled_models();
    let camera = default_camera();
    let mut rng = Rng::new(12);
    let p = params(0.0);
    for model in &lib.models {
        let d = model.diameter;
        for _ in 0..3 {
            let truth = pose_for(&mut rng, d);
            let (depth, mask) = view(model, &truth, &mut rng, |_| 1.0);
            // A third of the mask replaced by background beside the object.
            let n = mask.count();
            let mut bad = MaskRegion::empty(0, 0, camera.width, camera.height);
            let pixels: Vec<(u32, u32)> = mask.pixels().collect();
            for &(u, v) in pixels.iter().skip(n as usize / 3) {
                bad.set(u, v);
            }
            let (umax, vmin) = pixels
                .iter()
                .fold((0, u32::MAX), |(a, b), &(u, v)| (a.max(u), b.min(v)));
            let mut added = 0;
            'fill: for v in vmin..camera.height {
                for u in umax + 2..camera.width {
                    if added >= n / 3 {
                        break 'fill;
                    }
                    bad.set(u, v);
                    added += 1;
                }
            }
            let c = certificate_depth(model, &camera, &depth, &bad, 0, &truth, &p);
            assert!(
                c.oc,
                "obj {}: truth rejected with a bad mask: {c:?}",
                model.id
            );
            let paper = certipose::certificate::certify(
                model,
                &camera,
                &bad,
                &[Vec3::ZERO; 0],
                &truth,
                &CertificateParams::default(),
            );
            assert!(!paper.oc2d, "the paper's 2D test rejects such a mask");
            for (name, wrong) in moved_poses(&truth, d, &[-0.1, 0.1]) {
                let c = certificate_depth(model, &camera, &depth, &mask, 0, &wrong, &p);
                assert!(!c.oc, "obj {}: {name} certified: {c:?}", model.id);
            }
        }
    }
}

fn a_mask_bled_onto_an_occluder_certifies_the_truth_and_not_moved_poses() {
    let lib = common::bundled_models();
    let camera = default_camera();
    let mut rng = Rng::new(31);
    let p = params(0.0);
    // The first version's test (ii): every mask pixel with depth counted.
    let every_pixel = CertificateParams {
        mask_band_px: 0,
        mask_skip_occluded: false,
        mask_floor: 0.0,
        ..p
    };
    let mut old_rejected = 0;
    for model in &lib.models {
        let d = model.diameter;
        for _ in 0..2 {
            // Far away, as the small masks a few pixels of bleeding swamp.
            let mut truth = pose_for(&mut rng, d);
            truth.translation *= 3.0;
            let (depth, visible, detected) = occluded_view(model, &truth, &mut rng);
            assert!(detected.count() > visible.count() * 2, "the mask bleeds");
            let c = certificate_depth(model, &camera, &depth, &detected, 0, &truth, &p);
            assert!(c.oc, "obj {}: truth rejected: {c:?}", model.id);
            let old = certificate_depth(model, &camera, &depth, &detected, 0, &truth, &every_pixel);
            old_rejected += !old.oc2d as u32;
            for (name, wrong) in moved_poses(&truth, d, &[0.1, 0.3]) {
                let c = certificate_depth(model, &camera, &depth, &detected, 0, &wrong, &p);
                assert!(!c.oc, "obj {}: {name} certified: {c:?}", model.id);
            }
        }
    }
    assert!(
        old_rejected >= 2 * lib.models.len() as u32,
        "the masks should be past the first version's test (ii): {old_rejected} rejected"
    );
}

fn a_shift_within_the_tolerance_is_caught_by_the_mean_residual() {
    let lib = common::bundled_models();
    let camera = default_camera();
    let mut rng = Rng::new(17);
    let p = params(0.0);
    for model in &lib.models {
        let d = model.diameter;
        let truth = pose_for(&mut rng, d);
        let (depth, mask) = view(model, &truth, &mut rng, |_| 0.5);
        // 0.015·D along the view: every pixel within ε = 0.02·D, the mean off by 0.015·D.
        let ray = truth.translation.normalize();
        let shifted = Pose::new(truth.rotation, truth.translation + ray * 0.015 * d);
        let c = certificate_depth(model, &camera, &depth, &mask, 0, &shifted, &p);
        assert!(c.frac3d > 0.9, "obj {}: the pixels agree: {c:?}", model.id);
        assert!(
            !c.oc3d,
            "obj {}: the mean residual must reject it: {c:?}",
            model.id
        );
        let loose = CertificateParams {
            depth_bias: 0.05,
            ..p
        };
        assert!(certificate_depth(model, &camera, &depth, &mask, 0, &shifted, &loose).oc3d);
        assert!(certificate_depth(model, &camera, &depth, &mask, 0, &truth, &p).oc);
    }
}

fn tolerance_follows_depth_noise_that_grows_with_distance() {
    let lib = common::bundled_models();
    let camera = default_camera();
    let mut rng = Rng::new(5);
    let a = 6e-6; // σ_z = a·z²: 1.5 mm at 0.5 m, 6 mm at 1 m
    let (mut flat, mut noise_aware, mut total) = (0, 0, 0);
    for model in &lib.models {
        for k in 0..4 {
            let d = model.diameter;
            let mut truth = pose_for(&mut rng, d);
            truth.translation.z = 700.0 + 150.0 * k as f32;
            let (depth, mask) = view(model, &truth, &mut rng, |z| a * z * z);
            flat +=
                certificate_depth(model, &camera, &depth, &mask, 0, &truth, &params(0.0)).oc as u32;
            noise_aware +=
                certificate_depth(model, &camera, &depth, &mask, 0, &truth, &params(a)).oc as u32;
            total += 1;
        }
    }
    assert_eq!(
        noise_aware, total,
        "noise-aware tolerance must pass every true pose"
    );
    assert!(
        flat < total,
        "a flat 0.02·D tolerance should lose some far views ({flat}/{total})"
    );
}

fn degenerate_cases_are_not_certified() {
    let lib = common::bundled_models();
    let model = &lib.models[0];
    let camera = default_camera();
    let mut rng = Rng::new(3);
    let truth = pose_for(&mut rng, model.diameter);
    let (depth, mask) = view(model, &truth, &mut rng, |_| 0.5);
    let p = params(0.0);
    let empty = MaskRegion::empty(0, 0, 0, 0);
    assert!(!certificate_depth(model, &camera, &depth, &empty, 0, &truth, &p).oc);
    // Everything in front of the object (an occluder): no visible pixel agrees.
    let occluded = DepthMap {
        mm: vec![10.0; depth.mm.len()],
        ..depth.clone()
    };
    assert!(!certificate_depth(model, &camera, &occluded, &mask, 0, &truth, &p).oc);
    // No depth at all.
    let none = DepthMap {
        mm: vec![0.0; depth.mm.len()],
        ..depth.clone()
    };
    assert!(!certificate_depth(model, &camera, &none, &mask, 0, &truth, &p).oc);
    // Behind the camera: nothing rendered.
    let behind = Pose::new(truth.rotation, -truth.translation);
    assert!(!certificate_depth(model, &camera, &depth, &mask, 0, &behind, &p).oc);
    // Through a backend: without the depth image it is an error naming the field.
    let mut batch = CertificateBatch::new();
    batch.push(0, truth, camera, mask.clone(), &[]);
    let e = CpuBackend
        .certify(&lib, &vec![p; lib.models.len()], &batch)
        .unwrap_err();
    assert!(e.to_string().contains("depth"), "{e}");
    batch.with_depth(Arc::new(depth));
    let c = CpuBackend
        .certify(&lib, &vec![p; lib.models.len()], &batch)
        .unwrap();
    assert!(c[0].oc, "{:?}", c[0]);
}

fn gpu_kernel_matches_cpu_twin() {
    let Some(gpu) = gpu_support::gpu_backend() else {
        return;
    };
    let lib = common::bundled_models();
    let camera = default_camera();
    let mut rng = Rng::new(21);
    // Every term of σ_z(z) = c + b·z + a·z² in use: the kernel evaluates the same polynomial.
    let noise = CertificateParams {
        depth_noise_c: Some(0.3),
        depth_noise_b: Some(4e-4),
        ..params(2e-6)
    };
    let p = vec![noise; lib.models.len()];
    let mut batch = CertificateBatch::new();
    for (mi, model) in lib.models.iter().enumerate() {
        let d = model.diameter;
        for k in 0..4 {
            let truth = pose_for(&mut rng, d);
            let (depth, mask) = view(model, &truth, &mut rng, |_| 1.0);
            let depth = Arc::new(depth);
            let poses = [
                truth,
                Pose::new(truth.rotation, truth.translation + Vec3::X * 0.05 * d),
                Pose::new(truth.rotation, truth.translation + Vec3::Z * 0.1 * d),
                Pose::new(
                    Mat3::from_rotation_x(0.2 * k as f32) * truth.rotation,
                    truth.translation,
                ),
                Pose::new(truth.rotation, -truth.translation),
            ];
            for (j, pose) in poses.iter().enumerate() {
                let m = if j == 4 {
                    MaskRegion::empty(0, 0, 0, 0)
                } else {
                    mask.clone()
                };
                batch.push(mi, *pose, camera, m, &[]);
                batch.with_depth(depth.clone());
            }
            // A mask bled past the outline and onto an occluder: the boundary band and the
            // occluded mask pixels (test (ii)) counted by both, at the image border too.
            let (depth, _, detected) = occluded_view(model, &truth, &mut rng);
            let depth = Arc::new(depth);
            let edge = Pose::new(
                truth.rotation,
                Vec3::new(
                    truth.translation.z * (camera.width as f32 / 2.0 - 3.0) / camera.fx,
                    0.0,
                    truth.translation.z,
                ),
            );
            for pose in [truth, poses[1], poses[2], poses[3], edge] {
                batch.push(mi, pose, camera, detected.clone(), &[]);
                batch.with_depth(depth.clone());
            }
        }
    }
    let g = gpu.certify(&lib, &p, &batch).unwrap();
    let c = CpuBackend.certify(&lib, &p, &batch).unwrap();
    let again = gpu.certify(&lib, &p, &batch).unwrap();
    assert_eq!(g, again, "the GPU depth certificate is not deterministic");
    let mut same = 0;
    for (i, (a, b)) in g.iter().zip(&c).enumerate() {
        assert!((a.frac3d - b.frac3d).abs() < 5e-3, "{i}: {a:?} vs {b:?}");
        assert!((a.ratio2d - b.ratio2d).abs() < 5e-3, "{i}: {a:?} vs {b:?}");
        same += (a.oc == b.oc) as usize;
    }
    assert!(same as f32 >= 0.97 * g.len() as f32, "{same}/{}", g.len());
    assert!(g.iter().any(|x| x.oc) && g.iter().any(|x| !x.oc));
}

/// The z-buffers `Backend::render_depth` returns (what BOP19's VSD compares): the GPU kernel's
/// equal the CPU twin's at every pixel but those a triangle edge passes through (the two
/// evaluate the same edge functions in different orders), to 1e-5 relative where both draw; a pose
/// behind the camera and an empty region draw nothing on either.
fn gpu_depth_renders_match_cpu_twin() {
    use certipose::batch::DepthRender;
    let Some(gpu) = gpu_support::gpu_backend() else {
        return;
    };
    let lib = common::bundled_models();
    let camera = default_camera();
    let mut rng = Rng::new(23);
    let mut renders = Vec::new();
    for (mi, model) in lib.models.iter().enumerate() {
        for _ in 0..3 {
            let pose = pose_for(&mut rng, model.diameter);
            let region = render_region(model, &pose, &camera);
            renders.push(DepthRender {
                model: mi,
                pose,
                camera,
                region,
            });
        }
        let behind = Pose::new(Mat3::IDENTITY, Vec3::new(0.0, 0.0, -3.0 * model.diameter));
        renders.push(DepthRender {
            model: mi,
            pose: behind,
            camera,
            region: (0, 0, 64, 48),
        });
        renders.push(DepthRender {
            model: mi,
            pose: renders[0].pose,
            camera,
            region: (0, 0, 0, 0),
        });
    }
    let g = gpu.render_depth(&lib, &renders).unwrap();
    let c = CpuBackend.render_depth(&lib, &renders).unwrap();
    assert_eq!(
        g,
        gpu.render_depth(&lib, &renders).unwrap(),
        "GPU renders not deterministic"
    );
    let (mut drawn, mut differ) = (0usize, 0usize);
    for (k, (a, b)) in g.iter().zip(&c).enumerate() {
        let (_, _, w, h) = renders[k].region;
        assert_eq!(a.len(), (w * h) as usize);
        assert_eq!(b.len(), a.len());
        for (za, zb) in a.iter().zip(b) {
            if *za > 0.0 && *zb > 0.0 {
                drawn += 1;
                assert!((za - zb).abs() < 1e-5 * zb, "render {k}: {za} vs {zb}");
            } else if (*za > 0.0) != (*zb > 0.0) {
                differ += 1;
            }
        }
    }
    assert!(
        g.iter()
            .skip(3)
            .step_by(5)
            .all(|z| z.iter().all(|&v| v == 0.0)),
        "a pose behind the camera drew"
    );
    assert!(drawn > 10_000, "{drawn}");
    assert!(
        (differ as f64) < 1e-3 * drawn as f64,
        "{differ} of {drawn} pixels drawn by one side only"
    );
}

gpu_test_main!(
    gpu: [gpu_kernel_matches_cpu_twin, gpu_depth_renders_match_cpu_twin],
    cpu: [
        z_buffer_matches_ray_casting,
        true_poses_pass_with_bad_masks_and_moved_poses_fail,
        a_mask_bled_onto_an_occluder_certifies_the_truth_and_not_moved_poses,
        a_shift_within_the_tolerance_is_caught_by_the_mean_residual,
        tolerance_follows_depth_noise_that_grows_with_distance,
        degenerate_cases_are_not_certified,
    ]
);
