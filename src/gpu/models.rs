//! A [`ModelLibrary`] uploaded once into shared GPU buffers: per-model [`ModelDesc`] offsets
//! into the concatenated normalized samples, keypoints, candidate grids and meshes, so one
//! dispatch serves instances of different models.

use super::readback::upload;
use super::types::{vec4, ModelDesc};
use crate::error::{Error, Result};
use crate::model::ModelLibrary;

/// The shared model buffers (labels `certipose.models.*`).
pub struct GpuModels {
    pub descs: Vec<ModelDesc>,
    pub models: wgpu::Buffer,
    pub samples: wgpu::Buffer,
    pub keypoints: wgpu::Buffer,
    pub grid_cells: wgpu::Buffer,
    pub grid_candidates: wgpu::Buffer,
    pub vertices: wgpu::Buffer,
    pub triangles: wgpu::Buffer,
}

fn storage<T: bytemuck::Pod>(
    device: &wgpu::Device,
    label: &str,
    data: &[T],
    max: u64,
) -> Result<wgpu::Buffer> {
    let bytes = std::mem::size_of_val(data) as u64;
    if bytes > max {
        return Err(Error::Limit {
            what: "model buffer size (bytes)",
            requested: bytes,
            max,
        });
    }
    Ok(upload(device, label, data))
}

impl GpuModels {
    /// Uploads every model of `library`.
    pub fn new(device: &wgpu::Device, library: &ModelLibrary) -> Result<Self> {
        let max = device.limits().max_storage_buffer_binding_size;
        let mut descs = Vec::new();
        let (mut samples, mut keypoints, mut cells, mut candidates, mut vertices, mut triangles) = (
            Vec::new(),
            Vec::new(),
            Vec::<u32>::new(),
            Vec::<u32>::new(),
            Vec::new(),
            Vec::<u32>::new(),
        );
        for m in &library.models {
            let mut d = ModelDesc {
                sample_offset: samples.len() as u32,
                sample_count: m.samples_normalized.len() as u32,
                keypoint_offset: keypoints.len() as u32,
                keypoint_count: m.keypoints_normalized.len() as u32,
                diameter: m.diameter,
                vertex_offset: vertices.len() as u32,
                triangle_offset: (triangles.len() / 3) as u32,
                triangle_count: m.mesh.triangles.len() as u32,
                ..Default::default()
            };
            samples.extend(m.samples_normalized.iter().map(|p| vec4(*p)));
            keypoints.extend(m.keypoints_normalized.iter().map(|p| vec4(*p)));
            vertices.extend(m.mesh.vertices.iter().map(|p| vec4(*p)));
            triangles.extend(m.mesh.triangles.iter().flatten());
            if let Some(g) = &m.grid {
                d.has_grid = 1;
                d.grid_origin = g.origin.to_array();
                d.grid_cell_size = g.cell_size;
                d.grid_dims = g.dims.to_array();
                d.grid_radius = g.radius;
                d.cell_offset = cells.len() as u32;
                d.candidate_offset = candidates.len() as u32;
                cells.extend_from_slice(&g.cell_start);
                candidates.extend_from_slice(&g.candidates);
            }
            descs.push(d);
        }
        Ok(GpuModels {
            models: storage(device, "certipose.models.descs", &descs, max)?,
            samples: storage(device, "certipose.models.samples", &samples, max)?,
            keypoints: storage(device, "certipose.models.keypoints", &keypoints, max)?,
            grid_cells: storage(device, "certipose.models.grid_cells", &cells, max)?,
            grid_candidates: storage(device, "certipose.models.grid_candidates", &candidates, max)?,
            vertices: storage(device, "certipose.models.vertices", &vertices, max)?,
            triangles: storage(device, "certipose.models.triangles", &triangles, max)?,
            descs,
        })
    }
}
