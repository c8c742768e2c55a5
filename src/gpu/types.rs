//! GPU-facing structs. Keep in sync with `shaders/shared/structs.wgsl`: same field order;
//! `[f32; 4]` columns for `mat3x3<f32>`, and every `[f32; 3]` followed by a scalar that fills its
//! 16-byte slot. The size asserts catch a drift on either side.

use bytemuck::{Pod, Zeroable};
use glam::{Mat3, Vec3};

/// A `mat3x3<f32>`: three columns padded to 16 bytes.
pub fn mat3_cols(m: Mat3) -> [[f32; 4]; 3] {
    [
        m.x_axis.extend(0.0).to_array(),
        m.y_axis.extend(0.0).to_array(),
        m.z_axis.extend(0.0).to_array(),
    ]
}

/// Inverse of [`mat3_cols`].
pub fn cols_mat3(c: &[[f32; 4]; 3]) -> Mat3 {
    Mat3::from_cols(
        Vec3::new(c[0][0], c[0][1], c[0][2]),
        Vec3::new(c[1][0], c[1][1], c[1][2]),
        Vec3::new(c[2][0], c[2][1], c[2][2]),
    )
}

/// A point as a `vec4<f32>` (w unused).
pub fn vec4(p: Vec3) -> [f32; 4] {
    p.extend(0.0).to_array()
}

/// `ModelDesc`: one model in the shared model buffers.
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
#[repr(C)]
pub struct ModelDesc {
    pub sample_offset: u32,
    pub sample_count: u32,
    pub keypoint_offset: u32,
    pub keypoint_count: u32,
    pub grid_origin: [f32; 3],
    pub grid_cell_size: f32,
    pub grid_dims: [u32; 3],
    pub grid_radius: f32,
    pub cell_offset: u32,
    pub candidate_offset: u32,
    pub has_grid: u32,
    pub diameter: f32,
    pub vertex_offset: u32,
    pub triangle_offset: u32,
    pub triangle_count: u32,
    pub _pad: u32,
}
const _: () = assert!(std::mem::size_of::<ModelDesc>() == 80);

pub const FLAG_ROBUST: u32 = 1;
pub const FLAG_GRID: u32 = 2;
pub const FLAG_RELATIVE_STOP: u32 = 4;

/// `CorrectorInstance`: one (observation, estimate) to correct.
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
#[repr(C)]
pub struct CorrectorInstance {
    pub model: u32,
    pub point_offset: u32,
    pub point_count: u32,
    pub keypoint_offset: u32,
    pub kappa: f32,
    pub theta: f32,
    pub c_bar: f32,
    pub lr: f32,
    pub momentum: f32,
    pub tolerance: f32,
    pub max_iterations: u32,
    pub flags: u32,
    /// Gradient steps per dispatch (`u32::MAX`: one dispatch for the whole loop).
    pub segment_steps: u32,
}
const _: () = assert!(std::mem::size_of::<CorrectorInstance>() == 52);

/// `CorrectorOutput`.
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
#[repr(C)]
pub struct CorrectorOutput {
    pub rotation: [[f32; 4]; 3],
    pub translation: [f32; 3],
    pub objective: f32,
    pub iterations: u32,
    pub converged: u32,
    pub inliers: u32,
    pub pairs_lo: u32,
    pub pairs_hi: u32,
    /// Points visited over all evaluations; `(iterations + 1) · n` when the kernel completed.
    pub visited: u32,
    /// 1 once the instance stopped; before, the record is a segment's saved state.
    pub done: u32,
    /// F at Δ = 0 (the first evaluation), for the divergence rule.
    pub initial_objective: f32,
}
const _: () = assert!(std::mem::size_of::<CorrectorOutput>() == 96);

/// `ImageRegion`: the region an instance is rasterised over and its camera (`word_offset`
/// indexes the region's mask and silhouette bitsets; [u0, u0+width) × [v0, v0+height)). Shared
/// by [`CertInstance`] and [`DepthInstance`], as the WGSL struct is.
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
#[repr(C)]
pub struct ImageRegion {
    pub word_offset: u32,
    pub u0: u32,
    pub v0: u32,
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}
const _: () = assert!(std::mem::size_of::<ImageRegion>() == 36);

/// `CertInstance`: one pose to certify against one observation.
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
#[repr(C)]
pub struct CertInstance {
    pub rotation: [[f32; 4]; 3],
    pub translation: [f32; 3],
    pub inv_diameter: f32,
    pub model: u32,
    pub view: ImageRegion,
    pub point_offset: u32,
    pub point_count: u32,
    pub eps_3d: f32,
    pub _pad: [u32; 3],
}
const _: () = assert!(std::mem::size_of::<CertInstance>() == 128);

/// `DepthInstance`: one pose for the depth certificate over its render region.
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
#[repr(C)]
pub struct DepthInstance {
    pub rotation: [[f32; 4]; 3],
    pub translation: [f32; 3],
    pub tol_base: f32,
    pub model: u32,
    pub view: ImageRegion,
    pub pixel_offset: u32,
    pub tol_quad: f32,
    pub tol_lin: f32,
    /// Test (ii)'s boundary band, pixels (`mask_band_px`; 0 in plain renders).
    pub mask_band: u32,
    /// Test (ii)'s occluder gap, mm ([`crate::certificate::depth::occluder_gap`]).
    pub occluder_gap: f32,
    pub _pad: [u32; 1],
}
const _: () = assert!(std::mem::size_of::<DepthInstance>() == 128);

/// `NnInstance`: one posed point cloud of batched NN queries.
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
#[repr(C)]
pub struct NnInstance {
    pub rotation: [[f32; 4]; 3],
    pub translation: [f32; 3],
    pub inv_diameter: f32,
    pub model: u32,
    pub point_offset: u32,
    pub point_count: u32,
    pub flags: u32,
    pub max_dist: f32,
    pub _pad: [u32; 3],
}
const _: () = assert!(std::mem::size_of::<NnInstance>() == 96);

pub const TERM_QUERY_SAMPLES: u32 = 1;
pub const TERM_WRT_SOURCE: u32 = 2;
pub const TERM_TRUNCATED: u32 = 4;

/// `TermInstance`: one self-training loss term.
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
#[repr(C)]
pub struct TermInstance {
    pub source_rotation: [[f32; 4]; 3],
    /// t/D.
    pub source_translation: [f32; 3],
    pub inv_diameter: f32,
    pub search_rotation: [[f32; 4]; 3],
    /// t/D.
    pub search_translation: [f32; 3],
    pub truncation: f32,
    pub model: u32,
    pub point_offset: u32,
    pub point_count: u32,
    pub flags: u32,
}
const _: () = assert!(std::mem::size_of::<TermInstance>() == 144);

/// `TermOutput`.
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
#[repr(C)]
pub struct TermOutput {
    pub g_r: [[f32; 4]; 3],
    pub g_t: [f32; 3],
    pub value: f32,
    pub pairs: u32,
    pub visited: u32,
    pub _pad: [u32; 2],
}
const _: () = assert!(std::mem::size_of::<TermOutput>() == 80);
