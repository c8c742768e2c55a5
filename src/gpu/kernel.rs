//! Compute pipelines with their bindings declared once per kernel (kind + label), used both
//! for the bind group layout and for the bind groups (vello's `add_shader!`). Shader modules
//! are created inside a validation error scope; failures report the kernel's name and the
//! compilation messages.

use std::ops::Range;

use super::readback::Staging;
use super::scheduler::InFlight;
use super::shaders::kernel_source;
use super::GpuContext;
use crate::error::{Error, Result};

/// How a kernel sees one of its buffers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    Read,
    ReadWrite,
}

/// One compute kernel: pipeline, layout and its binding table (binding `i` is `bindings[i]`).
pub struct Kernel {
    pub name: &'static str,
    pub bindings: &'static [(Access, &'static str)],
    pub layout: wgpu::BindGroupLayout,
    pub pipeline: wgpu::ComputePipeline,
}

/// Shared model buffers, bindings 0..=3 of the NN-using kernels (`shaders/shared/nn.wgsl`).
const MODEL_NN: [(Access, &str); 4] = [
    (Access::Read, "models"),
    (Access::Read, "samples"),
    (Access::Read, "grid_cells"),
    (Access::Read, "grid_candidates"),
];

const CORRECTOR: &[(Access, &str)] = &[
    MODEL_NN[0],
    MODEL_NN[1],
    MODEL_NN[2],
    MODEL_NN[3],
    (Access::Read, "keypoints"),
    (Access::Read, "instances"),
    (Access::Read, "points"),
    (Access::Read, "y_tilde"),
    (Access::ReadWrite, "outputs"),
    (Access::ReadWrite, "y_out"),
    (Access::ReadWrite, "carry"),
];

const NN_BATCH: &[(Access, &str)] = &[
    MODEL_NN[0],
    MODEL_NN[1],
    MODEL_NN[2],
    MODEL_NN[3],
    (Access::Read, "instances"),
    (Access::Read, "points"),
    (Access::ReadWrite, "nearest"),
];

const CERTIFICATE_3D: &[(Access, &str)] = &[
    MODEL_NN[0],
    MODEL_NN[1],
    MODEL_NN[2],
    MODEL_NN[3],
    (Access::Read, "instances"),
    (Access::Read, "points"),
    (Access::ReadWrite, "counts"),
];

const LOSS_TERMS: &[(Access, &str)] = &[
    MODEL_NN[0],
    MODEL_NN[1],
    MODEL_NN[2],
    MODEL_NN[3],
    (Access::Read, "instances"),
    (Access::Read, "points"),
    (Access::ReadWrite, "outputs"),
];

const RASTER: &[(Access, &str)] = &[
    (Access::Read, "models"),
    (Access::Read, "vertices"),
    (Access::Read, "triangles"),
    (Access::Read, "instances"),
    (Access::Read, "mask_bits"),
    (Access::ReadWrite, "silhouette_bits"),
    (Access::ReadWrite, "intersections"),
];

impl Kernel {
    fn new(
        device: &wgpu::Device,
        name: &'static str,
        bindings: &'static [(Access, &'static str)],
    ) -> Result<Self> {
        let source = kernel_source(name)?;
        let label = format!("certipose.{name}");
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(&label),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            let info = pollster::block_on(module.get_compilation_info());
            let messages: Vec<String> = info.messages.iter().map(|m| m.message.clone()).collect();
            return Err(Error::Shader {
                name: name.to_string(),
                message: format!("{e}\n{}", messages.join("\n")),
            });
        }
        let entries: Vec<wgpu::BindGroupLayoutEntry> = bindings
            .iter()
            .enumerate()
            .map(|(i, (access, _))| wgpu::BindGroupLayoutEntry {
                binding: i as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage {
                        read_only: *access == Access::Read,
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(&label),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(&label),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(&label),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some("main"),
            compilation_options: Default::default(),
            cache: None,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Shader {
                name: name.to_string(),
                message: e.to_string(),
            });
        }
        Ok(Kernel {
            name,
            bindings,
            layout,
            pipeline,
        })
    }

    /// A bind group over `buffers`, in binding order.
    pub fn bind_group(&self, device: &wgpu::Device, buffers: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        assert_eq!(
            buffers.len(),
            self.bindings.len(),
            "certipose.{}: wrong number of buffers",
            self.name
        );
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(&format!("certipose.{}", self.name)),
            layout: &self.layout,
            entries: &entries,
        })
    }

    /// One chunk's work: a dispatch of `workgroups` workgroups over `buffers` (binding order)
    /// followed by the copies of `reads` to staging buffers, submitted; the chunk `range` is
    /// then in flight with `payload` for its finishing step.
    pub fn submit<P>(
        &self,
        ctx: &GpuContext,
        buffers: &[&wgpu::Buffer],
        workgroups: u32,
        reads: &[(&wgpu::Buffer, u64)],
        range: Range<usize>,
        payload: P,
    ) -> InFlight<P> {
        let device = &ctx.device;
        let group = self.bind_group(device, buffers);
        let label = format!("certipose.{}", self.name);
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some(&label),
        });
        self.dispatch(ctx, &mut encoder, &group, workgroups);
        let staging = Staging::record(device, &mut encoder, &format!("{label}.readback"), reads);
        let submission = ctx.queue.submit([encoder.finish()]);
        InFlight {
            range,
            staging,
            submission,
            payload,
        }
    }

    /// Records one dispatch of `workgroups` workgroups (x only; the scheduler keeps chunks
    /// within `max_compute_workgroups_per_dimension`), in a pass of its own with timestamp
    /// writes while a profile is being taken (`profiler.rs`).
    pub fn dispatch(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        group: &wgpu::BindGroup,
        workgroups: u32,
    ) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(&format!("certipose.{}", self.name)),
            timestamp_writes: ctx.profiler.as_ref().and_then(|p| p.writes(self.name)),
        });
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, group, &[]);
        pass.dispatch_workgroups(workgroups.max(1), 1, 1);
    }
}

/// All kernels, built once per device.
pub struct Kernels {
    pub corrector: Kernel,
    pub nn_batch: Kernel,
    pub certificate_3d: Kernel,
    pub raster: Kernel,
    pub depth_certificate: Kernel,
    pub loss_terms: Kernel,
}

const DEPTH_CERTIFICATE: &[(Access, &str)] = &[
    (Access::Read, "models"),
    (Access::Read, "vertices"),
    (Access::Read, "triangles"),
    (Access::Read, "instances"),
    (Access::Read, "observed"),
    (Access::Read, "mask_bits"),
    (Access::ReadWrite, "zbuf"),
    (Access::ReadWrite, "counts"),
];

impl Kernels {
    pub fn new(device: &wgpu::Device) -> Result<Self> {
        Ok(Kernels {
            corrector: Kernel::new(device, "corrector", CORRECTOR)?,
            nn_batch: Kernel::new(device, "nn_batch", NN_BATCH)?,
            certificate_3d: Kernel::new(device, "certificate_3d", CERTIFICATE_3D)?,
            raster: Kernel::new(device, "raster", RASTER)?,
            depth_certificate: Kernel::new(device, "depth_certificate", DEPTH_CERTIFICATE)?,
            loss_terms: Kernel::new(device, "loss_terms", LOSS_TERMS)?,
        })
    }
}
