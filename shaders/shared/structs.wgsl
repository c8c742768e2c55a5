// GPU-facing structs. Keep in sync with src/gpu/types.rs (same field order, sizes asserted
// there). vec3 fields are followed by a scalar that fills their 16-byte slot.

// One CAD model in the shared model buffers: offsets into `samples`/`keypoints` (units of D),
// its candidate grid (cells relative to `cell_offset`, candidates relative to
// `candidate_offset`) and its mesh (mm, model frame).
struct ModelDesc {
    sample_offset: u32,
    sample_count: u32,
    keypoint_offset: u32,
    keypoint_count: u32,
    grid_origin: vec3<f32>,
    grid_cell_size: f32,
    grid_dims: vec3<u32>,
    grid_radius: f32,
    cell_offset: u32,
    candidate_offset: u32,
    has_grid: u32,
    diameter: f32,
    vertex_offset: u32,
    triangle_offset: u32,
    triangle_count: u32,
    _pad: u32,
}

// Corrector flags.
const FLAG_ROBUST: u32 = 1u;
const FLAG_GRID: u32 = 2u;
const FLAG_RELATIVE_STOP: u32 = 4u;

// One (observation, estimate) to correct. Points and keypoints are already divided by D.
struct CorrectorInstance {
    model: u32,
    point_offset: u32,
    point_count: u32,
    keypoint_offset: u32,
    kappa: f32,
    theta: f32,
    c_bar: f32,
    lr: f32,
    momentum: f32,
    tolerance: f32,
    max_iterations: u32,
    flags: u32,
    // Gradient steps per dispatch before the state is saved to `carry` and the dispatch
    // ends (0xffffffff: the whole loop in one dispatch). See src/gpu/corrector.rs.
    segment_steps: u32,
}

// Result of the corrector; the corrected keypoints go to a separate CSR array.
struct CorrectorOutput {
    rotation: mat3x3<f32>,
    translation: vec3<f32>,
    objective: f32,
    iterations: u32,
    converged: u32,
    inliers: u32,
    pairs_lo: u32,
    pairs_hi: u32,
    // Points visited over all evaluations: (iterations + 1) · n when the kernel ran to the
    // end. The host checks it, so a kernel cut short (software rasterizers cap loop
    // iterations) is an error, not a wrong pose.
    visited: u32,
    // 1 once the instance has stopped; until then the fields above are the saved state of
    // a segment (objective = F_prev).
    done: u32,
    // F at Δ = 0 (the first evaluation), for the host's divergence rule.
    initial_objective: f32,
}

// The image region an instance is rasterised over and its camera: `word_offset` indexes the
// region's mask and silhouette bitsets, [u0, u0+width) × [v0, v0+height) in pixels. Shared by
// CertInstance and DepthInstance (src/gpu/types.rs `ImageRegion`).
struct ImageRegion {
    word_offset: u32,
    u0: u32,
    v0: u32,
    width: u32,
    height: u32,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
}

// One pose to certify (mm) against one observation.
struct CertInstance {
    rotation: mat3x3<f32>,
    translation: vec3<f32>,
    inv_diameter: f32,
    model: u32,
    view: ImageRegion,
    point_offset: u32,
    point_count: u32,
    eps_3d: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// One batch of batched NN queries: points (mm, camera frame) moved into the model frame by
// the pose, answered exactly within `max_dist` (units of D); FLAG_GRID allows the grid.
struct NnInstance {
    rotation: mat3x3<f32>,
    translation: vec3<f32>,
    inv_diameter: f32,
    model: u32,
    point_offset: u32,
    point_count: u32,
    flags: u32,
    max_dist: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// Loss-term flags.
const TERM_QUERY_SAMPLES: u32 = 1u;
const TERM_WRT_SOURCE: u32 = 2u;
const TERM_TRUNCATED: u32 = 4u;

// One self-training loss term (src/ensemble/terms.rs): queries (the observation's points, or
// the model's samples moved by the source pose) searched at the search pose. Translations are
// already divided by D.
struct TermInstance {
    source_rotation: mat3x3<f32>,
    source_translation: vec3<f32>,
    inv_diameter: f32,
    search_rotation: mat3x3<f32>,
    search_translation: vec3<f32>,
    truncation: f32,
    model: u32,
    point_offset: u32,
    point_count: u32,
    flags: u32,
}

// A term's value and pose derivative (translation in units of D).
struct TermOutput {
    g_r: mat3x3<f32>,
    g_t: vec3<f32>,
    value: f32,
    pairs: u32,
    // Queries visited: the host checks it equals the query count, so a kernel cut short by a
    // software rasterizer's loop cap is an error, not a wrong gradient.
    visited: u32,
    _pad0: u32,
    _pad1: u32,
}
