//! The scheduler under tiny limits: one batch spans many chunks (a few instances, a few KiB
//! per binding) and still gives exactly the single-chunk result, in input order.

mod gpu_support;

use certipose::batch::{CertificateBatch, CorrectionBatch};
use certipose::certificate::CertificateParams;
use certipose::corrector::CorrectorParams;
use certipose::gpu::certificate::certify;
use certipose::gpu::corrector::correct;
use certipose::gpu::models::GpuModels;
use certipose::gpu::readback::Staging;
use certipose::gpu::scheduler::{plan_chunks, run_chunks, ChunkLimits, InFlight};
use certipose::synth::instance::default_camera;
use gpu_support::{compare, gpu, instances, library};

/// The correction and certificate batches of `inst`.
fn batches(
    lib: &certipose::model::ModelLibrary,
    inst: &[gpu_support::Instance],
) -> (CorrectionBatch, CertificateBatch) {
    let mut corr = CorrectionBatch::new();
    let mut cert = CertificateBatch::new();
    for i in inst {
        corr.push(lib, i.model, &i.points, &i.keypoints).unwrap();
        cert.push(i.model, i.pose, default_camera(), i.mask.clone(), &i.points);
    }
    (corr, cert)
}

fn many_small_chunks_equal_one_chunk() {
    let Some(mut ctx) = gpu() else { return };
    let lib = library();
    let inst = instances(&lib, 40, 150, 0.1, 5);
    let (corr, cert) = batches(&lib, &inst);
    let models = GpuModels::new(&ctx.device, &lib).unwrap();
    let cp = vec![
        CorrectorParams {
            max_iterations: 30,
            ..Default::default()
        };
        lib.models.len()
    ];
    let kp = vec![CertificateParams::default(); lib.models.len()];

    let one_c = correct(&ctx, &models, &lib, &cp, &corr).unwrap();
    let one_k = certify(&ctx, &models, &lib, &kp, &cert, true).unwrap();

    let tiny = ChunkLimits {
        max_binding_bytes: 8 << 10,
        max_workgroups: 3,
        memory_budget: 24 << 10,
    };
    let n_chunks = plan_chunks(corr.len(), 1, &tiny, |i, b| {
        b[0] = 16 * corr.points_of(i).len() as u64
    })
    .unwrap()
    .len();
    assert!(n_chunks >= 14, "only {n_chunks} chunks");
    ctx.chunk_limits = tiny;
    let many_c = correct(&ctx, &models, &lib, &cp, &corr).unwrap();
    let many_k = certify(&ctx, &models, &lib, &kp, &cert, true).unwrap();

    compare("corrections", &many_c, &one_c, |a, b| a == b).assert_all();
    compare(
        "certificates",
        &many_k.certificates,
        &one_k.certificates,
        |a, b| a == b,
    )
    .assert_all();
    compare(
        "silhouettes",
        &many_k.silhouettes,
        &one_k.silhouettes,
        |a, b| a == b,
    )
    .assert_all();

    // An instance larger than a binding is a structured error, not a panic.
    ctx.chunk_limits.max_binding_bytes = 256;
    let err = correct(&ctx, &models, &lib, &cp, &corr).unwrap_err();
    assert!(matches!(err, certipose::Error::Limit { .. }), "{err}");
}

fn more_keypoints_than_the_kernel_holds_is_a_limit_error() {
    use certipose::backend::{Backend, CpuBackend};
    use certipose::gpu::corrector::MAX_KEYPOINTS;
    let Some(ctx) = gpu() else { return };
    let path = std::path::Path::new("assets/models/obj_000003.ply");
    let mesh = certipose::model::load_mesh(path).unwrap();
    // MAX_KEYPOINTS is what the kernel holds: exactly that many run (as on the CPU), one more
    // is a limit error.
    for n in [MAX_KEYPOINTS, MAX_KEYPOINTS + 1] {
        let keypoints = certipose::model::keypoints::farthest_point_keypoints(&mesh.vertices, n);
        let model = certipose::model::CadModel::new(
            3,
            mesh.clone(),
            certipose::model::CadModelOptions {
                keypoints: Some(keypoints.clone()),
                ..Default::default()
            },
            "mug",
        )
        .unwrap();
        let lib = certipose::model::ModelLibrary::new(vec![model]);
        let mut batch = CorrectionBatch::new();
        batch.push(&lib, 0, &keypoints, &keypoints).unwrap();
        let models = GpuModels::new(&ctx.device, &lib).unwrap();
        let params = [CorrectorParams::default()];
        let result = correct(&ctx, &models, &lib, &params, &batch);
        if n == MAX_KEYPOINTS {
            let g = result.unwrap();
            let c = CpuBackend.correct(&lib, &params, &batch).unwrap();
            assert_eq!(g[0].keypoints.len(), n);
            assert!(g[0].pose.rotation_angle_to(&c[0].pose) < 1e-3);
            assert!((g[0].pose.translation - c[0].pose.translation).length() < 1e-3 * 100.0);
        } else {
            let err = result.unwrap_err();
            assert!(
                matches!(err, certipose::Error::Limit { requested, max, .. } if requested == n as u64 && max == n as u64 - 1),
                "{err}"
            );
        }
    }
}

/// A brute-force run long enough to hit a software rasterizer's loop cap (lavapipe stops
/// shader loops after 65,535 iterations per invocation) is either right or an error — never a
/// silently wrong pose.
fn a_kernel_cut_short_is_an_error_not_a_wrong_pose() {
    use certipose::backend::{Backend, CpuBackend, GpuBackend};
    let Some(ctx) = gpu() else { return };
    let gpu = GpuBackend::from_context(ctx);
    let lib = certipose::bench::bench_library(std::path::Path::new("assets/models")).unwrap();
    let (corr, _) = certipose::bench::s1_batches(&lib, 1, 0).unwrap();
    let params = [CorrectorParams {
        nn: certipose::nn::NnMethod::Brute,
        max_iterations: 10,
        ..certipose::bench::s1_params()
    }];
    let cpu = CpuBackend.correct(&lib, &params, &corr).unwrap();
    match gpu.correct(&lib, &params, &corr) {
        Ok(g) => {
            assert_eq!(g[0].pairs, cpu[0].pairs);
            assert!(g[0].pose.rotation_angle_to(&cpu[0].pose) < 1e-3);
        }
        Err(certipose::Error::Gpu(m)) => assert!(m.contains("stopped early"), "{m}"),
        Err(e) => panic!("{e}"),
    }
}

/// A low-poly model filling the image gives one invocation more than 65,535 pixel tests: on
/// lavapipe that is an error, on a GPU without a loop cap the CPU's silhouette.
fn a_raster_cut_short_is_an_error_not_a_wrong_mask() {
    let Some(ctx) = gpu() else { return };
    let lib = library();
    let (index, model) = lib
        .models
        .iter()
        .enumerate()
        .min_by_key(|(_, m)| m.mesh.triangles.len())
        .unwrap();
    let camera = default_camera();
    let pose = certipose::math::Pose::new(
        glam::Mat3::IDENTITY,
        glam::Vec3::new(0.0, 0.0, 0.8 * model.diameter),
    );
    let full = vec![true; (camera.width * camera.height) as usize];
    let mask = certipose::scene::MaskRegion::from_full(&full, camera.width, camera.height);
    let mut cert = CertificateBatch::new();
    cert.push(index, pose, camera, mask.clone(), &[]);
    let models = GpuModels::new(&ctx.device, &lib).unwrap();
    let kp = vec![CertificateParams::default(); lib.models.len()];
    let cpu = certipose::certificate::certify(model, &camera, &mask, &[], &pose, &kp[index]);
    match certify(&ctx, &models, &lib, &kp, &cert, true) {
        Ok(out) => {
            eprintln!("raster ran to completion");
            assert!((out.certificates[0].ratio2d - cpu.ratio2d).abs() < 1e-3)
        }
        Err(certipose::Error::Gpu(m)) => assert!(m.contains("stopped early"), "{m}"),
        Err(e) => panic!("{e}"),
    }
    assert!(
        cpu.ratio2d > 0.2,
        "the model should fill much of the image: {}",
        cpu.ratio2d
    );
}

/// Timestamp queries (`certipose bench`'s per-kernel GPU time): while a profile is taken,
/// every pass of every kernel is timed (one corrector pass per chunk); outside one nothing is
/// recorded, and profiling changes no result.
fn timestamps_time_every_pass_only_while_profiling() {
    let Some(mut ctx) = gpu() else { return };
    let lib = library();
    let inst = instances(&lib, 12, 150, 0.1, 9);
    let (corr, cert) = batches(&lib, &inst);
    let models = GpuModels::new(&ctx.device, &lib).unwrap();
    let cp = vec![
        CorrectorParams {
            max_iterations: 10,
            ..Default::default()
        };
        lib.models.len()
    ];
    let kp = vec![CertificateParams::default(); lib.models.len()];
    ctx.chunk_limits = ChunkLimits {
        max_binding_bytes: 8 << 10,
        max_workgroups: 3,
        memory_budget: 24 << 10,
    };
    let chunks = plan_chunks(corr.len(), 1, &ctx.chunk_limits, |i, b| {
        b[0] = 16 * corr.points_of(i).len() as u64
    })
    .unwrap()
    .len();
    assert!(chunks >= 4, "only {chunks} chunks");
    if !ctx.start_profile() {
        eprintln!("the adapter has no timestamp queries: nothing to time");
        assert!(ctx.finish_profile().unwrap().is_empty());
        return;
    }
    let profiled = correct(&ctx, &models, &lib, &cp, &corr).unwrap();
    let profiled_certs = certify(&ctx, &models, &lib, &kp, &cert, true).unwrap();
    let times = ctx.finish_profile().unwrap();
    let of = |k: &str| times.iter().find(|t| t.kernel == k);
    let corrector = of("corrector").expect("corrector timed");
    assert_eq!(corrector.passes, chunks, "{times:?}");
    assert!(
        of("certificate_3d").is_some() && of("raster").is_some(),
        "{times:?}"
    );
    assert!(
        times.iter().all(|t| t.ms.is_finite() && t.ms >= 0.0),
        "{times:?}"
    );
    assert!(corrector.ms > 0.0, "{times:?}");

    let plain = correct(&ctx, &models, &lib, &cp, &corr).unwrap();
    let plain_certs = certify(&ctx, &models, &lib, &kp, &cert, true).unwrap();
    assert!(
        ctx.finish_profile().unwrap().is_empty(),
        "recorded outside a profile"
    );
    assert_eq!(plain, profiled);
    assert_eq!(plain_certs.certificates, profiled_certs.certificates);
    assert_eq!(plain_certs.pairs, profiled_certs.pairs);
}

/// `run_chunks` keeps exactly two chunks in flight (submits the next before reading the
/// previous, never more) and returns the chunks' outputs in input order: each chunk's buffer
/// holds its own indices, read back through a staging buffer.
fn run_chunks_keeps_two_chunks_in_flight_and_input_order() {
    use std::cell::Cell;
    use wgpu::util::DeviceExt;
    let Some(ctx) = gpu() else { return };
    let chunks: Vec<std::ops::Range<usize>> = (0..6).map(|c| 2 * c..2 * c + 2).collect();
    let (in_flight, most) = (Cell::new(0), Cell::new(0));
    let submit = |range: std::ops::Range<usize>| {
        in_flight.set(in_flight.get() + 1);
        most.set(most.get().max(in_flight.get()));
        let values: Vec<u32> = range.clone().map(|i| i as u32).collect();
        let buffer = ctx
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("run_chunks test"),
                contents: bytemuck::cast_slice(&values),
                usage: wgpu::BufferUsages::COPY_SRC,
            });
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        let staging = Staging::record(
            &ctx.device,
            &mut encoder,
            "run_chunks test",
            &[(&buffer, 8)],
        );
        let submission = ctx.queue.submit([encoder.finish()]);
        Ok(InFlight {
            range,
            staging,
            submission,
            payload: (),
        })
    };
    let finish = |_: std::ops::Range<usize>, _: (), bytes: Vec<Vec<u8>>| {
        in_flight.set(in_flight.get() - 1);
        Ok(bytemuck::cast_slice::<u8, u32>(&bytes[0]).to_vec())
    };
    let out = run_chunks(&ctx.device, &chunks, submit, finish).unwrap();
    assert_eq!(out, (0..12).collect::<Vec<u32>>());
    assert_eq!(most.get(), 2, "chunks in flight at most");
}

gpu_test_main!(
    gpu: [
        run_chunks_keeps_two_chunks_in_flight_and_input_order,
        timestamps_time_every_pass_only_while_profiling,
        many_small_chunks_equal_one_chunk,
        more_keypoints_than_the_kernel_holds_is_a_limit_error,
        a_kernel_cut_short_is_an_error_not_a_wrong_pose,
        a_raster_cut_short_is_an_error_not_a_wrong_mask,
    ]
);
