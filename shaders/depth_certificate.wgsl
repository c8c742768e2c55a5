// The depth certificate (beyond the paper; src/certificate/depth.rs is the CPU twin), one
// workgroup per instance over the posed model's render region (the bounding box of its
// projected vertices, computed on the host): (1) the region's z-buffer is cleared, (2) the
// invocations share the triangles and write perspective-correct depth with atomicMin on the
// float bits (positive floats order like their bits; min is order-independent, so the buffer
// is deterministic), (3) every rendered pixel is classified against the observed depth crop —
// agree, occluded, free-space violation, missing — and the mask pixels counted that agree, that
// the render puts behind something well in front (occluded beyond the occluder gap), and that
// lie off the render within the boundary band of test (ii) (a square of side 2·band + 1 of the
// finished z-buffer holds a drawn pixel), with integer workgroup atomics. The host grows the region by the band and
// decides from the counts as the CPU twin does.

#import structs
#import pose
#import rasterize

const WG: u32 = 256u;
const EMPTY: u32 = 0xffffffffu;

struct DepthInstance {
    rotation: mat3x3<f32>,
    translation: vec3<f32>,
    // Tolerance τ(z) = tol_base + (tol_lin + tol_quad·z)·z, mm (tolerance_at in
    // src/certificate/depth.rs).
    tol_base: f32,
    model: u32,
    view: ImageRegion,
    pixel_offset: u32,
    tol_quad: f32,
    tol_lin: f32,
    // Test (ii)'s boundary band, pixels (0: none).
    mask_band: u32,
    // Test (ii)'s occluder gap, mm: a mask pixel counts as occluded when z_o < z_r − τ − gap.
    occluder_gap: f32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> models: array<ModelDesc>;
@group(0) @binding(1) var<storage, read> vertices: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> triangles: array<u32>;
@group(0) @binding(3) var<storage, read> instances: array<DepthInstance>;
// Observed depth over each region, mm (0 = missing).
@group(0) @binding(4) var<storage, read> observed: array<f32>;
// The detected mask over each region, one bit per pixel.
@group(0) @binding(5) var<storage, read> mask_bits: array<u32>;
@group(0) @binding(6) var<storage, read_write> zbuf: array<atomic<u32>>;
// Per instance (COUNTS words): rendered, agree, occluded, violation, missing, mask_agree, cut,
// the sum of the agreeing pixels' residuals z_o − z_r in 1/16 mm (i32 bits; RESIDUAL_SCALE in
// src/certificate/depth.rs), mask_occluded, mask_band.
@group(0) @binding(7) var<storage, read_write> counts: array<u32>;

const RESIDUAL_SCALE: f32 = 16.0;
const COUNTS: u32 = 10u;

// rendered, agree, occluded, violation, missing, mask_agree, cut, mask_occluded, mask_band.
var<workgroup> wg_counts: array<atomic<u32>, 9>;
var<workgroup> wg_residual: atomic<i32>;


// z-buffers the pixels span.x..=span.y of row v (none when span.x > span.y) of the triangle
// `s` (vertex depths' reciprocals `inv`), each tested by the coverage rule first when `test`;
// 1 when the loop was cut short.
fn shade_span(inst: DepthInstance, s: ScreenTriangle, inv: vec3<f32>, v: u32, span: vec2<i32>,
              test: bool) -> u32 {
    var u = span.x;
    loop {
        if u > span.y {
            break;
        }
        let w = edge_weights(s, vec2<f32>(f32(u), f32(v)));
        if !test || covered(w) {
            let l0 = w.x / s.area;
            let l1 = w.y / s.area;
            let l2 = 1.0 - l0 - l1;
            let z = 1.0 / (l0 * inv.x + l1 * inv.y + l2 * inv.z);
            let cell = inst.pixel_offset + (v - inst.view.v0) * inst.view.width + (u32(u) - inst.view.u0);
            atomicMin(&zbuf[cell], bitcast<u32>(z));
        }
        continuing {
            u += 1;
        }
    }
    return select(0u, 1u, u <= span.y);
}

@compute @workgroup_size(256)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let index = wid.x + wid.y * nwg.x;
    if index >= arrayLength(&instances) {
        return;
    }
    let inst = instances[index];
    let model = models[inst.model];
    if lid < 9u {
        atomicStore(&wg_counts[lid], 0u);
    }
    if lid == 0u {
        atomicStore(&wg_residual, 0);
    }
    let pixels = inst.view.width * inst.view.height;
    var cut = 0u;
    // (1) Clear the z-buffer.
    var p = lid;
    loop {
        if p >= pixels {
            break;
        }
        atomicStore(&zbuf[inst.pixel_offset + p], EMPTY);
        continuing {
            p += WG;
        }
    }
    if p < pixels {
        cut = 1u;
    }
    storageBarrier();
    workgroupBarrier();
    // (2) Rasterize.
    let has_region = pixels > 0u;
    let lo = vec2<f32>(f32(inst.view.u0), f32(inst.view.v0));
    let hi = vec2<f32>(f32(inst.view.u0 + inst.view.width) - 1.0, f32(inst.view.v0 + inst.view.height) - 1.0);
    let k = vec4<f32>(inst.view.fx, inst.view.fy, inst.view.cx, inst.view.cy);
    var tri = lid;
    loop {
        if !(has_region && tri < model.triangle_count) {
            break;
        }
        let base = 3u * (model.triangle_offset + tri);
        let pa = transform_point(inst.rotation, inst.translation,
                                 vertices[model.vertex_offset + triangles[base]].xyz);
        let pb = transform_point(inst.rotation, inst.translation,
                                 vertices[model.vertex_offset + triangles[base + 1u]].xyz);
        let pc = transform_point(inst.rotation, inst.translation,
                                 vertices[model.vertex_offset + triangles[base + 2u]].xyz);
        let s = screen_triangle(pa, pb, pc, k, lo, hi);
        if !s.visible {
            continue;
        }
        let inv = vec3<f32>(1.0 / pa.z, 1.0 / pb.z, 1.0 / pc.z);
        let u0 = s.box.x;
        let v0 = s.box.y;
        let u1 = s.box.z;
        let v1 = s.box.w;
        // Wide boxes row by row as spans (the same pixels; a pixel in both spans is shaded
        // twice to the same depth).
        let spans = u32(u1) - u32(u0) + 1u >= SPAN_MIN_WIDTH && spans_apply(s);
        var v = u32(v0);
        loop {
            if v > u32(v1) {
                break;
            }
            if spans {
                let sp = covered_spans(s, v, u32(u0), u32(u1));
                cut |= shade_span(inst, s, inv, v, sp.xy, false);
                cut |= shade_span(inst, s, inv, v, sp.zw, false);
            } else {
                cut |= shade_span(inst, s, inv, v, vec2<i32>(i32(u0), i32(u1)), true);
            }
            continuing {
                v += 1u;
            }
        }
        if v <= u32(v1) {
            cut = 1u;
        }
        continuing {
            tri += WG;
        }
    }
    if has_region && tri < model.triangle_count {
        cut = 1u;
    }
    storageBarrier();
    workgroupBarrier();
    // (3) Classify.
    // rendered, agree, occluded, violation, missing, mask_agree, mask_occluded, mask_band.
    var c = array<u32, 8>(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
    var residual = 0;
    p = lid;
    loop {
        if p >= pixels {
            break;
        }
        let bits = atomicLoad(&zbuf[inst.pixel_offset + p]);
        if bits != EMPTY {
            let zr = bitcast<f32>(bits);
            let zo = observed[inst.pixel_offset + p];
            let tol = inst.tol_base + (inst.tol_lin + inst.tol_quad * zr) * zr;
            c[0] += 1u;
            if zo <= 0.0 {
                c[4] += 1u;
            } else if abs(zo - zr) <= tol {
                c[1] += 1u;
                residual += i32(floor((zo - zr) * RESIDUAL_SCALE + 0.5));
                if in_mask(inst.view.word_offset, p) {
                    c[5] += 1u;
                }
            } else if zo < zr {
                c[2] += 1u;
                if zo < zr - tol - inst.occluder_gap && in_mask(inst.view.word_offset, p) {
                    c[6] += 1u;
                }
            } else {
                c[3] += 1u;
            }
        } else if inst.mask_band > 0u && observed[inst.pixel_offset + p] > 0.0
                  && in_mask(inst.view.word_offset, p)
                  && near_render(inst.pixel_offset, inst.view.width, inst.view.height, p,
                                 inst.mask_band) {
            c[7] += 1u;
        }
        continuing {
            p += WG;
        }
    }
    if p < pixels {
        cut = 1u;
    }
    for (var k = 0u; k < 6u; k += 1u) {
        atomicAdd(&wg_counts[k], c[k]);
    }
    atomicOr(&wg_counts[6], cut);
    atomicAdd(&wg_counts[7], c[6]);
    atomicAdd(&wg_counts[8], c[7]);
    atomicAdd(&wg_residual, residual);
    workgroupBarrier();
    if lid < 7u {
        counts[COUNTS * index + lid] = atomicLoad(&wg_counts[lid]);
    }
    if lid == 7u {
        counts[COUNTS * index + 7u] = bitcast<u32>(atomicLoad(&wg_residual));
    }
    if lid == 8u || lid == 9u {
        counts[COUNTS * index + lid] = atomicLoad(&wg_counts[lid - 1u]);
    }
}

// Whether pixel `p` of the region whose mask words start at `word_offset` is in the mask.
fn in_mask(word_offset: u32, p: u32) -> bool {
    return (mask_bits[word_offset + p / 32u] & (1u << (p % 32u))) != 0u;
}

// Whether the finished z-buffer of the region at `offset` (width × height) holds a drawn
// pixel within `band` pixels (Chebyshev) of pixel `p` (near_render in src/certificate/depth.rs).
fn near_render(offset: u32, width: u32, height: u32, p: u32, band: u32) -> bool {
    let x = p % width;
    let y = p / width;
    let ya = select(0u, y - band, y >= band);
    let yb = min(y + band, height - 1u);
    let xa = select(0u, x - band, x >= band);
    let xb = min(x + band, width - 1u);
    for (var yy = ya; yy <= yb; yy += 1u) {
        for (var xx = xa; xx <= xb; xx += 1u) {
            if atomicLoad(&zbuf[offset + yy * width + xx]) != EMPTY {
                return true;
            }
        }
    }
    return false;
}
