// Posed-mesh silhouettes for many instances per dispatch (docs/ARCHITECTURE.md §6, 2D certificate), one
// workgroup per instance, its invocations sharing the triangles. Coverage is written into a
// bitset restricted to the instance's mask region with atomicOr (OR is order-independent, so
// the result is deterministic); then the workgroup counts |M ∩ M̂|. CPU twin:
// src/certificate/raster.rs + cert2d.rs; projection, near-plane skip, pixel box and coverage
// rule are shared/rasterize.wgsl, as in the depth-certificate kernel.

#import structs
#import pose
#import rasterize

const WG: u32 = 256u;

@group(0) @binding(0) var<storage, read> models: array<ModelDesc>;
@group(0) @binding(1) var<storage, read> vertices: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> triangles: array<u32>;
@group(0) @binding(3) var<storage, read> instances: array<CertInstance>;
@group(0) @binding(4) var<storage, read> mask_bits: array<u32>;
@group(0) @binding(5) var<storage, read_write> silhouette_bits: array<atomic<u32>>;
// Per instance: |M ∩ M̂|.
@group(0) @binding(6) var<storage, read_write> intersections: array<u32>;

var<workgroup> wg_count: atomic<u32>;
var<workgroup> wg_cut: atomic<u32>;

// Written instead of |M ∩ M̂| when the instance was cut short. Keep in sync with
// RASTER_CUT (src/gpu/certificate.rs).
const RASTER_CUT: u32 = 0xffffffffu;


// ORs the pixels span.x..=span.y of row v (none when span.x > span.y) into the instance's
// silhouette bits, one atomicOr per word; 1 when the loop was cut short.
fn or_span(view: ImageRegion, v: u32, span: vec2<i32>) -> u32 {
    if span.x > span.y {
        return 0u;
    }
    let row = (v - view.v0) * view.width;
    let first = row + u32(span.x) - view.u0;
    let last = row + u32(span.y) - view.u0;
    var w = first / 32u;
    loop {
        if w > last / 32u {
            break;
        }
        let lo_bit = max(first, w * 32u) - w * 32u;
        let hi_bit = min(last, w * 32u + 31u) - w * 32u;
        let bits = (0xffffffffu << lo_bit) & (0xffffffffu >> (31u - hi_bit));
        atomicOr(&silhouette_bits[view.word_offset + w], bits);
        continuing {
            w += 1u;
        }
    }
    return select(0u, 1u, w <= last / 32u);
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
    if lid == 0u {
        atomicStore(&wg_count, 0u);
        atomicStore(&wg_cut, 0u);
    }
    workgroupBarrier();
    let has_region = inst.view.width > 0u && inst.view.height > 0u;
    let lo = vec2<f32>(f32(inst.view.u0), f32(inst.view.v0));
    let hi = vec2<f32>(f32(inst.view.u0 + inst.view.width - 1u), f32(inst.view.v0 + inst.view.height - 1u));
    let k = vec4<f32>(inst.view.fx, inst.view.fy, inst.view.cx, inst.view.cy);
    // Software rasterizers cap loop iterations per invocation (lavapipe: 65,535); a loop that
    // ends short of its bound marks the instance as cut, which the host reports as an error.
    var cut = 0u;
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
        let u0 = s.box.x;
        let v0 = s.box.y;
        let u1 = s.box.z;
        let v1 = s.box.w;
        // Wide boxes row by row as spans, a word at a time (the same pixels).
        let spans = u32(u1) - u32(u0) + 1u >= SPAN_MIN_WIDTH && spans_apply(s);
        var v = u32(v0);
        loop {
            if v > u32(v1) {
                break;
            }
            if spans {
                let sp = covered_spans(s, v, u32(u0), u32(u1));
                cut |= or_span(inst.view, v, sp.xy);
                cut |= or_span(inst.view, v, sp.zw);
            } else {
                var u = u32(u0);
                loop {
                    if u > u32(u1) {
                        break;
                    }
                    if covered(edge_weights(s, vec2<f32>(f32(u), f32(v)))) {
                        let bit = (v - inst.view.v0) * inst.view.width + (u - inst.view.u0);
                        atomicOr(&silhouette_bits[inst.view.word_offset + bit / 32u],
                                 1u << (bit % 32u));
                    }
                    continuing {
                        u += 1u;
                    }
                }
                if u <= u32(u1) {
                    cut = 1u;
                }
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
    atomicOr(&wg_cut, cut);
    // Makes every invocation's atomicOr visible to the whole workgroup.
    storageBarrier();
    workgroupBarrier();
    let words = (inst.view.width * inst.view.height + 31u) / 32u;
    var count = 0u;
    var w = lid;
    loop {
        if w >= words {
            break;
        }
        let word = inst.view.word_offset + w;
        count += countOneBits(mask_bits[word] & atomicLoad(&silhouette_bits[word]));
        continuing {
            w += WG;
        }
    }
    if w < words {
        atomicOr(&wg_cut, 1u);
    }
    atomicAdd(&wg_count, count);
    workgroupBarrier();
    if lid == 0u {
        intersections[index] = select(atomicLoad(&wg_count), RASTER_CUT, atomicLoad(&wg_cut) != 0u);
    }
}
