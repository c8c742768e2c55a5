//! A [`ModelLibrary`] uploaded once into shared GPU buffers: per-model [`ModelDesc`] offsets
//! into the concatenated normalized samples, keypoints, candidate grids and meshes, so one
//! dispatch serves instances of different models.
//!
//! Two sample sets are uploaded, each with its own `ModelDesc` table: the corrector's dense
//! samples ([`CadModel::sample_index`]) and the 3D certificate's denser samples. The
//! certificate's table has two descriptors per model: model `m` with the 0.1·D grid
//! ([`CadModel::certificate_index`]) and model `m + n` (n models) with the grid exact within
//! [`FINE_GRID_RADIUS`] ([`CadModel::certificate_index_within`]), so that an instance whose
//! queries are truncated within that radius searches the shorter lists, as its CPU twin does:
//! [`GpuModels::certificate_desc`] picks it per instance. Every descriptor carries its model's
//! keypoint and mesh offsets, so any serves the kernels that only read those.

use super::readback::upload;
use super::types::{vec4, ModelDesc};
use crate::error::{Error, Result};
use crate::model::cad::FINE_GRID_RADIUS;
use crate::model::{CadModel, ModelLibrary};
use crate::nn::SampleIndex;

/// The four buffers of `shaders/shared/nn.wgsl` (bindings 0..=3) for one sample set.
pub struct SampleSet {
    pub descs: Vec<ModelDesc>,
    pub models: wgpu::Buffer,
    pub samples: wgpu::Buffer,
    pub grid_cells: wgpu::Buffer,
    pub grid_candidates: wgpu::Buffer,
}

impl SampleSet {
    /// A kernel's bindings: these four buffers (0..=3), then `rest` (4, 5, …).
    pub fn bindings<'a>(&'a self, rest: &[&'a wgpu::Buffer]) -> Vec<&'a wgpu::Buffer> {
        let mut b = vec![
            &self.models,
            &self.samples,
            &self.grid_cells,
            &self.grid_candidates,
        ];
        b.extend_from_slice(rest);
        b
    }
}

/// The shared model buffers (labels `certipose.models.*`).
pub struct GpuModels {
    /// The corrector's dense samples.
    pub corrector: SampleSet,
    /// The 3D certificate's samples: descriptors `0..n` with the 0.1·D grid, `n..2n` (when
    /// they fit the device's buffer limit) with the fine grid.
    pub certificate: SampleSet,
    /// Models in the library (`n`).
    pub model_count: usize,
    /// Whether the certificate set holds the fine descriptors.
    pub certificate_fine: bool,
    pub keypoints: wgpu::Buffer,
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

/// Keypoint and mesh offsets of every model (the sample fields are filled per set).
fn base_descs(library: &ModelLibrary) -> Vec<ModelDesc> {
    let (mut k, mut v, mut t) = (0u32, 0u32, 0u32);
    library
        .models
        .iter()
        .map(|m| {
            let d = ModelDesc {
                keypoint_offset: k,
                keypoint_count: m.keypoints_normalized.len() as u32,
                diameter: m.diameter,
                vertex_offset: v,
                triangle_offset: t,
                triangle_count: m.mesh.triangles.len() as u32,
                ..Default::default()
            };
            k += m.keypoints_normalized.len() as u32;
            v += m.mesh.vertices.len() as u32;
            t += m.mesh.triangles.len() as u32;
            d
        })
        .collect()
}

/// One descriptor table of `tables.len()` × n entries: table `k` indexes every model with
/// `tables[k]` (its samples and grid appended to the shared buffers).
fn sample_set(
    device: &wgpu::Device,
    library: &ModelLibrary,
    name: &str,
    tables: &[&dyn Fn(&CadModel) -> SampleIndex<'_>],
    max: u64,
) -> Result<SampleSet> {
    let mut descs: Vec<ModelDesc> = tables.iter().flat_map(|_| base_descs(library)).collect();
    let (mut samples, mut cells, mut candidates) = (Vec::new(), Vec::<u32>::new(), Vec::new());
    let n = library.models.len();
    for (k, d) in descs.iter_mut().enumerate() {
        let ix = tables[k / n](&library.models[k % n]);
        d.sample_offset = samples.len() as u32;
        d.sample_count = ix.samples.len() as u32;
        samples.extend(ix.samples.iter().map(|p| vec4(*p)));
        if let Some(g) = ix.grid {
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
    }
    let label = |b: &str| format!("certipose.models.{name}.{b}");
    Ok(SampleSet {
        models: storage(device, &label("descs"), &descs, max)?,
        samples: storage(device, &label("samples"), &samples, max)?,
        grid_cells: storage(device, &label("grid_cells"), &cells, max)?,
        grid_candidates: storage(device, &label("grid_candidates"), &candidates, max)?,
        descs,
    })
}

impl GpuModels {
    /// Uploads every model of `library`.
    pub fn new(device: &wgpu::Device, library: &ModelLibrary) -> Result<Self> {
        let max = device.limits().max_storage_buffer_binding_size;
        let (mut keypoints, mut vertices, mut triangles) = (Vec::new(), Vec::new(), Vec::new());
        for m in &library.models {
            keypoints.extend(m.keypoints_normalized.iter().map(|p| vec4(*p)));
            vertices.extend(m.mesh.vertices.iter().map(|p| vec4(*p)));
            triangles.extend(m.mesh.triangles.iter().flatten().copied());
        }
        fn fine(m: &CadModel) -> SampleIndex<'_> {
            m.certificate_index_within(FINE_GRID_RADIUS)
        }
        let coarse = CadModel::certificate_index;
        // Both grids where they fit the binding limit, else the 0.1·D grid alone (the same
        // answers, longer lists).
        let (certificate, certificate_fine) =
            match sample_set(device, library, "certificate", &[&coarse, &fine], max) {
                Ok(s) => (s, true),
                Err(Error::Limit { .. }) => (
                    sample_set(device, library, "certificate", &[&coarse], max)?,
                    false,
                ),
                Err(e) => return Err(e),
            };
        Ok(GpuModels {
            corrector: sample_set(
                device,
                library,
                "corrector",
                &[&CadModel::sample_index],
                max,
            )?,
            certificate,
            model_count: library.models.len(),
            certificate_fine,
            keypoints: storage(device, "certipose.models.keypoints", &keypoints, max)?,
            vertices: storage(device, "certipose.models.vertices", &vertices, max)?,
            triangles: storage(device, "certipose.models.triangles", &triangles, max)?,
        })
    }
}

impl GpuModels {
    /// The certificate descriptor of model `m` for queries truncated at `r` (units of D): the
    /// fine grid's where `r` is within it, as [`CadModel::certificate_index_within`] picks on
    /// the CPU. Either gives the same answers within `r` (a model whose grid is not exact
    /// within `r` is searched brute force by the kernels); the fine one scans shorter lists.
    pub fn certificate_desc(&self, m: usize, r: f32) -> u32 {
        if self.certificate_fine && r <= FINE_GRID_RADIUS {
            (m + self.model_count) as u32
        } else {
            m as u32
        }
    }
}
