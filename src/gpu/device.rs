//! The one place that creates the wgpu instance, adapter and device. Vulkan by default;
//! `WGPU_BACKEND` (comma list, e.g. `vulkan,gl`) and `WGPU_ADAPTER_NAME` (case-insensitive
//! substring of the adapter name, matched here so a bad name is an error, not a panic) choose
//! another. The device gets the adapter's own limits; the scheduler packs chunks within them.

use super::kernel::Kernels;
use super::scheduler::ChunkLimits;
use crate::error::{Error, Result};

/// How to fix a missing adapter, appended to every [`Error::NoAdapter`].
pub const NO_ADAPTER_HINT: &str = "install a Vulkan driver (e.g. `apt-get install -y \
     mesa-vulkan-drivers` for the lavapipe CPU rasterizer) or use `--backend cpu`";

/// A device with its queue, the adapter's description, the kernels' pipelines and the chunk
/// limits the scheduler packs within.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    /// Limits for packing chunks; tests shrink them to force many chunks.
    pub chunk_limits: ChunkLimits,
    pub kernels: Kernels,
    /// Per-kernel GPU time for the bench, where the device has timestamp queries.
    pub profiler: Option<super::profiler::Profiler>,
}

fn preference(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

/// Picks an adapter: the backends of `WGPU_BACKEND` (default Vulkan), filtered by
/// `WGPU_ADAPTER_NAME`, preferring discrete over integrated over software.
pub fn select_adapter(
    instance: &wgpu::Instance,
    backends: wgpu::Backends,
) -> Result<wgpu::Adapter> {
    let adapters = pollster::block_on(instance.enumerate_adapters(backends));
    let wanted = std::env::var("WGPU_ADAPTER_NAME")
        .ok()
        .filter(|s| !s.trim().is_empty());
    let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
    let mut matching: Vec<wgpu::Adapter> = adapters
        .into_iter()
        .filter(|a| match &wanted {
            Some(w) => a
                .get_info()
                .name
                .to_lowercase()
                .contains(&w.trim().to_lowercase()),
            None => true,
        })
        .collect();
    matching.sort_by_key(|a| preference(a.get_info().device_type));
    match (matching.into_iter().next(), wanted) {
        (Some(a), _) => Ok(a),
        (None, Some(w)) => Err(Error::NoAdapter(format!(
            "WGPU_ADAPTER_NAME={w:?} matches none of the adapters found ({}); unset it or {NO_ADAPTER_HINT}",
            if names.is_empty() { "none".to_string() } else { names.join(", ") }
        ))),
        (None, None) => Err(Error::NoAdapter(format!(
            "no adapter for backends {backends:?}; {NO_ADAPTER_HINT}"
        ))),
    }
}

impl GpuContext {
    /// Creates the device from the environment (see the module docs).
    pub fn new() -> Result<Self> {
        let backends = match std::env::var("WGPU_BACKEND") {
            Ok(s) if !s.trim().is_empty() => {
                let b = wgpu::Backends::from_comma_list(&s);
                if b.is_empty() {
                    return Err(Error::NoAdapter(format!(
                        "WGPU_BACKEND={s:?} names no known backend (vulkan, gl, metal, dx12)"
                    )));
                }
                b
            }
            _ => wgpu::Backends::VULKAN,
        };
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = backends;
        let instance = wgpu::Instance::new(desc);
        let adapter = select_adapter(&instance, backends)?;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("certipose"),
            // Timestamp queries where the adapter has them (bench's per-kernel GPU time).
            required_features: adapter.features() & wgpu::Features::TIMESTAMP_QUERY,
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .map_err(|e| Error::Gpu(format!("request_device: {e}")))?;
        Self::from_device(device, queue, adapter.get_info())
    }

    /// Wraps a device created elsewhere (tests, benches, an embedding application).
    pub fn from_device(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: wgpu::AdapterInfo,
    ) -> Result<Self> {
        let kernels = Kernels::new(&device)?;
        let chunk_limits = ChunkLimits::from_device(&device);
        let profiler = super::profiler::Profiler::new(&device);
        Ok(GpuContext {
            profiler,
            device,
            queue,
            info,
            chunk_limits,
            kernels,
        })
    }

    /// Adapter name and backend, e.g. "llvmpipe (LLVM 15.0.7, 256 bits) (Vulkan)".
    pub fn name(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }
}

/// Mesa prints "XDG_RUNTIME_DIR is invalid" on every device creation when the variable is
/// unset; point it at a private 0700 directory first. Call early, before threads start
/// (it sets a process environment variable).
pub fn ensure_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("certipose-xdg-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_ok() {
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
        }
        std::env::set_var("XDG_RUNTIME_DIR", &dir);
    }
}
