// Nearest neighbours among a model's normalized dense samples, brute force and candidate
// grid. Keep in sync with src/nn/{brute,grid,mod}.rs. Declares the shared model buffers at
// @group(0) @binding(0..=3); kernels that import this use bindings from 4 on.

#import structs

@group(0) @binding(0) var<storage, read> models: array<ModelDesc>;
@group(0) @binding(1) var<storage, read> samples: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> grid_cells: array<u32>;
@group(0) @binding(3) var<storage, read> grid_candidates: array<u32>;

const NO_ITEM: u32 = 0xffffffffu;

struct Nearest {
    distance_sq: f32,
    item: u32,
    pairs: u32,
}

fn infinity() -> f32 {
    return bitcast<f32>(0x7f800000u);
}

fn distance_sq(a: vec3<f32>, b: vec3<f32>) -> f32 {
    let d = a - b;
    return dot(d, d);
}

// All samples; ties go to the lowest index.
fn nearest_brute(m: ModelDesc, q: vec3<f32>) -> Nearest {
    var best = Nearest(infinity(), NO_ITEM, m.sample_count);
    for (var j = 0u; j < m.sample_count; j++) {
        let d = distance_sq(samples[m.sample_offset + j].xyz, q);
        if d < best.distance_sq {
            best.distance_sq = d;
            best.item = j;
        }
    }
    return best;
}

// The candidate list of q's cell; exact whenever the nearest sample lies within the radius.
fn nearest_grid(m: ModelDesc, q: vec3<f32>) -> Nearest {
    var best = Nearest(infinity(), NO_ITEM, 0u);
    let f = floor((q - m.grid_origin) / m.grid_cell_size);
    if any(f < vec3<f32>(0.0)) || any(f >= vec3<f32>(m.grid_dims)) {
        return best;
    }
    let c = vec3<u32>(f);
    let cell = m.cell_offset + c.x + m.grid_dims.x * (c.y + m.grid_dims.y * c.z);
    let start = grid_cells[cell];
    let end = grid_cells[cell + 1u];
    for (var k = start; k < end; k++) {
        let j = grid_candidates[m.candidate_offset + k];
        let d = distance_sq(samples[m.sample_offset + j].xyz, q);
        if d < best.distance_sq || (d == best.distance_sq && j < best.item) {
            best.distance_sq = d;
            best.item = j;
        }
    }
    best.pairs = end - start;
    return best;
}

// `SampleIndex::nearest_one_with_max_dist`: the grid when allowed and it covers `max_dist`.
fn nearest_with_max_dist(m: ModelDesc, q: vec3<f32>, max_dist: f32, allow_grid: bool) -> Nearest {
    if allow_grid && m.has_grid != 0u && max_dist <= m.grid_radius {
        return nearest_grid(m, q);
    }
    return nearest_brute(m, q);
}

// `SampleIndex::nearest_one_exact`: exact at any distance. The grid's answer is exact when it
// lies within the grid's radius; otherwise (or without a grid) all samples are searched. The
// pairs of both searches are counted.
fn nearest_exact(m: ModelDesc, q: vec3<f32>) -> Nearest {
    var grid_pairs = 0u;
    if m.has_grid != 0u {
        let g = nearest_grid(m, q);
        if g.distance_sq <= m.grid_radius * m.grid_radius {
            return g;
        }
        grid_pairs = g.pairs;
    }
    var b = nearest_brute(m, q);
    b.pairs += grid_pairs;
    return b;
}
