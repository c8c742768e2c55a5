//! Device selection from the environment: a bad `WGPU_ADAPTER_NAME` or `WGPU_BACKEND` is a
//! clear error (never a panic), and the GPU backend names its adapter. One test per binary
//! because it sets process-wide environment variables.

mod gpu_support;

use certipose::backend::{Backend, BackendKind};
use certipose::gpu::GpuContext;
use certipose::Error;

fn environment_selects_or_refuses_the_adapter() {
    let Some(ctx) = gpu_support::gpu() else {
        return;
    };
    let backend = certipose::backend::GpuBackend::from_context(ctx);
    assert_eq!(backend.kind(), BackendKind::Gpu);
    assert!(backend.name().contains("Vulkan"), "{}", backend.name());

    std::env::set_var("WGPU_ADAPTER_NAME", "no such adapter 1234");
    let err = GpuContext::new()
        .err()
        .expect("a bad adapter name must fail");
    assert!(matches!(err, Error::NoAdapter(_)), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("no such adapter 1234") && msg.contains("mesa-vulkan-drivers"),
        "{msg}"
    );
    assert!(msg.contains("--backend cpu"), "{msg}");
    std::env::remove_var("WGPU_ADAPTER_NAME");

    std::env::set_var("WGPU_BACKEND", "nonsense");
    let err = GpuContext::new().err().expect("a bad backend must fail");
    assert!(matches!(err, Error::NoAdapter(_)), "{err}");
    std::env::remove_var("WGPU_BACKEND");
}

gpu_test_main!(gpu: [environment_selects_or_refuses_the_adapter]);
