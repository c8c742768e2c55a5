// Self-training loss terms with their pose derivatives (docs/ARCHITECTURE.md §12): one workgroup per term,
// each invocation a share of the queries (i ≡ lid mod WG), then a fixed-order tree reduction
// in workgroup memory. No float atomics: bit-identical run to run. CPU twin:
// src/ensemble/terms.rs (`evaluate_term`) — same NN rule, same lanes, same reduction order.
//
// Per query u: p = S u (queries are the observation's points, S = identity, or the model's
// samples moved by the source pose S), q = T⁻¹ p, c = NN(q), res = R_T (c − q). The value sums
// min(‖res‖², c̄²) (truncated) or ‖res‖²; inside the truncation the sums Σ res and
// Σ res ⊗ (c or u) form the derivative with respect to T (or S).

#import structs
#import pose
#import nn

// Keep in sync with REDUCTION_LANES (src/corrector/objective.rs).
const WG: u32 = 128u;

@group(0) @binding(4) var<storage, read> instances: array<TermInstance>;
@group(0) @binding(5) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> outputs: array<TermOutput>;

// Per invocation: (Σ res, Σ value), the columns of Σ res ⊗ u, (pairs, visited).
var<workgroup> red_s: array<vec4<f32>, WG>;
var<workgroup> red_r0: array<vec3<f32>, WG>;
var<workgroup> red_r1: array<vec3<f32>, WG>;
var<workgroup> red_r2: array<vec3<f32>, WG>;
var<workgroup> red_u: array<vec2<u32>, WG>;

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let index = wid.x + wid.y * nwg.x;
    if index >= arrayLength(&instances) {
        return;
    }
    let inst = instances[index];
    let model = models[inst.model];
    let from_samples = (inst.flags & TERM_QUERY_SAMPLES) != 0u;
    let wrt_source = (inst.flags & TERM_WRT_SOURCE) != 0u;
    let truncated = (inst.flags & TERM_TRUNCATED) != 0u;
    let c2 = inst.truncation * inst.truncation;
    let r = inst.search_rotation;
    let t = inst.search_translation;
    var n = inst.point_count;
    if from_samples {
        n = model.sample_count;
    }

    var s = vec4<f32>(0.0);
    var g0 = vec3<f32>(0.0);
    var g1 = vec3<f32>(0.0);
    var g2 = vec3<f32>(0.0);
    var counts = vec2<u32>(0u);
    for (var i = lid; i < n; i += WG) {
        var u: vec3<f32>;
        var p: vec3<f32>;
        if from_samples {
            u = samples[model.sample_offset + i].xyz;
            p = transform_point(inst.source_rotation, inst.source_translation, u);
        } else {
            u = points[inst.point_offset + i].xyz * inst.inv_diameter;
            p = u;
        }
        let q = inverse_transform_point(r, t, p);
        var nn: Nearest;
        if truncated {
            nn = nearest_with_max_dist(model, q, inst.truncation, true);
        } else {
            nn = nearest_exact(model, q);
        }
        counts.x += nn.pairs;
        counts.y += 1u;
        // Outside the truncation (the grid reports ∞ beyond its radius).
        if truncated && nn.distance_sq >= c2 {
            s.w += c2;
        } else {
            let c = samples[model.sample_offset + nn.item].xyz;
            let res = r * (c - q);
            var w = c;
            if wrt_source {
                w = u;
            }
            s = vec4<f32>(s.xyz + res, s.w + nn.distance_sq);
            g0 += res * w.x;
            g1 += res * w.y;
            g2 += res * w.z;
        }
    }
    red_s[lid] = s;
    red_r0[lid] = g0;
    red_r1[lid] = g1;
    red_r2[lid] = g2;
    red_u[lid] = counts;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride /= 2u) {
        if lid < stride {
            red_s[lid] += red_s[lid + stride];
            red_r0[lid] += red_r0[lid + stride];
            red_r1[lid] += red_r1[lid + stride];
            red_r2[lid] += red_r2[lid + stride];
            red_u[lid] += red_u[lid + stride];
        }
        workgroupBarrier();
    }
    if lid == 0u {
        var out: TermOutput;
        out.visited = red_u[0].y;
        out.pairs = red_u[0].x;
        if n > 0u {
            let inv_n = 1.0 / f32(n);
            var w = 2.0 * inv_n;
            if wrt_source {
                w = -2.0 * inv_n;
            }
            out.value = red_s[0].w * inv_n;
            out.g_t = red_s[0].xyz * w;
            out.g_r = mat3x3<f32>(red_r0[0], red_r1[0], red_r2[0]) * w;
        }
        outputs[index] = out;
    }
}
