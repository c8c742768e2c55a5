// The robust (TLS) and non-robust corrector (docs/ARCHITECTURE.md §5): one workgroup per (observation,
// estimate), the whole accelerated gradient descent inside one dispatch. CPU twin:
// src/corrector/{objective,solve}.rs — same loop, same constants, same reduction order.
//
// Per iteration: invocation 0 registers b → y (Kabsch); every invocation finds the nearest
// sample of its share of points (i ≡ lid mod WG) and accumulates partial sums; a fixed-order
// tree reduction in workgroup memory sums them; invocation 0 forms F and ∇F, checks the
// stopping rule and updates Δ; the decision is broadcast with workgroupUniformLoad. No float
// atomics: the result is the same bit for bit on every run.
//
// The loop may be split over several dispatches (`segment_steps` gradient steps each): the
// state (Δ, y_prev in `carry`; F_prev, counters in `outputs`) is saved at the end of a segment
// and restored at the start of the next, so the arithmetic is the same as in one dispatch.

#import structs
#import kabsch
#import pose
#import nn

// Keep in sync with REDUCTION_LANES (src/corrector/objective.rs).
const WG: u32 = 128u;
// Keep in sync with MAX_KEYPOINTS (src/gpu/corrector.rs).
const MAX_KP: u32 = 32u;
// Keep in sync with SINGULAR_EPS (src/corrector/objective.rs).
const SINGULAR_EPS: f32 = 1e-6;

@group(0) @binding(4) var<storage, read> keypoints: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> instances: array<CorrectorInstance>;
@group(0) @binding(6) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read> y_tilde: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> outputs: array<CorrectorOutput>;
@group(0) @binding(9) var<storage, read_write> y_out: array<vec4<f32>>;
// Δ and y_prev of keypoint k at 2k and 2k + 1 (CSR like y_tilde, doubled).
@group(0) @binding(10) var<storage, read_write> carry: array<vec4<f32>>;

var<workgroup> wg_y: array<vec3<f32>, MAX_KP>;
// Δ and the previous plain step y_prev, owned by invocation 0 (workgroup memory rather than
// per-invocation registers, which all other invocations would carry unused).
var<workgroup> wg_delta: array<vec3<f32>, MAX_KP>;
var<workgroup> wg_y_prev: array<vec3<f32>, MAX_KP>;
var<workgroup> wg_r: mat3x3<f32>;
var<workgroup> wg_t: vec3<f32>;
// Partial sums per invocation: (g_t, point_sum), the columns of G_R, (inliers, pairs,
// points visited).
var<workgroup> red_s: array<vec4<f32>, WG>;
var<workgroup> red_r0: array<vec3<f32>, WG>;
var<workgroup> red_r1: array<vec3<f32>, WG>;
var<workgroup> red_r2: array<vec3<f32>, WG>;
var<workgroup> red_u: array<vec3<u32>, WG>;
var<workgroup> wg_done: u32;

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let index = wid.x + wid.y * nwg.x;
    if index >= arrayLength(&instances) {
        return;
    }
    let inst = instances[index];
    let model = models[inst.model];
    let big_n = model.keypoint_count;
    let robust = (inst.flags & FLAG_ROBUST) != 0u;
    let use_grid = (inst.flags & FLAG_GRID) != 0u;
    let c2 = inst.c_bar * inst.c_bar;
    var max_dist = infinity();
    if use_grid {
        max_dist = inst.c_bar;
    }

    // Invocation 0 owns the iteration state.
    var f_prev = 0.0;
    var f_initial = 0.0;
    var iterations = 0u;
    var pairs_lo = 0u;
    var pairs_hi = 0u;
    var visited = 0u;
    var converged = 0u;
    var segment = 0u;
    var reg: Kabsch;
    if lid == 0u {
        // Outputs start zeroed: visited = 0 marks the first segment.
        let saved = outputs[index];
        wg_done = saved.done;
        if saved.visited == 0u {
            for (var k = 0u; k < big_n; k++) {
                wg_y[k] = y_tilde[inst.keypoint_offset + k].xyz;
                wg_delta[k] = vec3<f32>(0.0);
                wg_y_prev[k] = vec3<f32>(0.0);
            }
        } else {
            f_prev = saved.objective;
            f_initial = saved.initial_objective;
            iterations = saved.iterations;
            pairs_lo = saved.pairs_lo;
            pairs_hi = saved.pairs_hi;
            visited = saved.visited;
            for (var k = 0u; k < big_n; k++) {
                let c = 2u * (inst.keypoint_offset + k);
                wg_delta[k] = carry[c].xyz;
                wg_y_prev[k] = carry[c + 1u].xyz;
                wg_y[k] = y_tilde[inst.keypoint_offset + k].xyz + wg_delta[k];
            }
        }
    }
    if workgroupUniformLoad(&wg_done) != 0u {
        return;
    }

    loop {
        if lid == 0u {
            let nf = f32(max(big_n, 1u));
            var b_sum = vec3<f32>(0.0);
            var y_sum = vec3<f32>(0.0);
            for (var k = 0u; k < big_n; k++) {
                b_sum += keypoints[model.keypoint_offset + k].xyz;
                y_sum += wg_y[k];
            }
            let b_mean = b_sum / nf;
            let y_mean = y_sum / nf;
            var m = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
            for (var k = 0u; k < big_n; k++) {
                m += outer(wg_y[k] - y_mean, keypoints[model.keypoint_offset + k].xyz - b_mean);
            }
            reg = kabsch_finish(m, b_mean, y_mean);
            wg_r = reg.rotation;
            wg_t = reg.translation;
        }
        workgroupBarrier();

        let r = wg_r;
        let t = wg_t;
        var s = vec4<f32>(0.0);
        var g0 = vec3<f32>(0.0);
        var g1 = vec3<f32>(0.0);
        var g2 = vec3<f32>(0.0);
        var counts = vec3<u32>(0u);
        for (var i = lid; i < inst.point_count; i += WG) {
            let q = inverse_transform_point(r, t, points[inst.point_offset + i].xyz);
            let nn = nearest_with_max_dist(model, q, max_dist, use_grid);
            counts.y += nn.pairs;
            counts.z += 1u;
            let inlier = !robust || nn.distance_sq < c2;
            if inlier {
                let c = samples[model.sample_offset + nn.item].xyz;
                let res = r * (c - q);
                s = vec4<f32>(s.xyz + res, s.w + nn.distance_sq);
                g0 += res * c.x;
                g1 += res * c.y;
                g2 += res * c.z;
            } else {
                s.w += c2;
            }
            if nn.distance_sq < c2 {
                counts.x += 1u;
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
            let point_sum = red_s[0].w;
            var g_t = red_s[0].xyz;
            var g_r = mat3x3<f32>(red_r0[0], red_r1[0], red_r2[0]);
            let inliers = red_u[0].x;
            let step_pairs = red_u[0].y;
            visited += red_u[0].z;
            let lo = pairs_lo + step_pairs;
            pairs_hi += select(0u, 1u, lo < pairs_lo);
            pairs_lo = lo;

            let n = f32(max(inst.point_count, 1u));
            let nf = f32(big_n);
            var kp_sum = 0.0;
            for (var k = 0u; k < big_n; k++) {
                let bk = keypoints[model.keypoint_offset + k].xyz;
                let e = wg_y[k] - (r * bk + t);
                kp_sum += dot(e, e);
            }
            let objective = inst.kappa / n * point_sum + inst.theta / nf * kp_sum;
            if iterations == 0u {
                f_initial = objective;
            }

            var stop = false;
            if iterations > 0u {
                let change = abs(objective - f_prev);
                if (inst.flags & FLAG_RELATIVE_STOP) != 0u {
                    stop = change <= inst.tolerance * abs(f_prev);
                } else {
                    stop = change <= inst.tolerance;
                }
            }
            if stop || iterations == inst.max_iterations {
                converged = select(0u, 1u, stop);
                var out: CorrectorOutput;
                out.rotation = r;
                out.translation = t;
                out.objective = objective;
                out.iterations = iterations;
                out.converged = converged;
                out.inliers = inliers;
                out.pairs_lo = pairs_lo;
                out.pairs_hi = pairs_hi;
                out.visited = visited;
                out.done = 1u;
                out.initial_objective = f_initial;
                outputs[index] = out;
                for (var k = 0u; k < big_n; k++) {
                    y_out[inst.keypoint_offset + k] = vec4<f32>(wg_y[k], 0.0);
                }
                wg_done = 1u;
            } else {
                let w = 2.0 * inst.kappa / n;
                g_t *= w;
                g_r *= w;
                let rt = transpose(r);
                let z = rt * (g_r - outer(g_t, reg.b_mean));
                let v = reg.v;
                let vzv = transpose(v) * z * v;
                var kmat = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
                for (var a = 0u; a < 3u; a++) {
                    for (var bb = 0u; bb < 3u; bb++) {
                        let denom = reg.s_signed[a] + reg.s_signed[bb];
                        if abs(denom) >= SINGULAR_EPS {
                            kmat[bb][a] = vzv[bb][a] / denom;
                        }
                    }
                }
                let qm = v * kmat * transpose(v);
                let skew = qm - transpose(qm);
                let wt = 2.0 * inst.theta / nf;
                for (var k = 0u; k < big_n; k++) {
                    let bk = keypoints[model.keypoint_offset + k].xyz;
                    let yk = wg_y[k];
                    let g = r * (skew * (bk - reg.b_mean)) + g_t / nf + wt * (yk - r * bk - t);
                    let y_new = wg_delta[k] - inst.lr * g;
                    let delta = y_new + inst.momentum * (y_new - wg_y_prev[k]);
                    wg_delta[k] = delta;
                    wg_y_prev[k] = y_new;
                    wg_y[k] = y_tilde[inst.keypoint_offset + k].xyz + delta;
                }
                f_prev = objective;
                iterations += 1u;
                segment += 1u;
                if segment == inst.segment_steps {
                    var saved: CorrectorOutput;
                    saved.objective = f_prev;
                    saved.iterations = iterations;
                    saved.pairs_lo = pairs_lo;
                    saved.pairs_hi = pairs_hi;
                    saved.visited = visited;
                    saved.done = 0u;
                    saved.initial_objective = f_initial;
                    outputs[index] = saved;
                    for (var k = 0u; k < big_n; k++) {
                        let c = 2u * (inst.keypoint_offset + k);
                        carry[c] = vec4<f32>(wg_delta[k], 0.0);
                        carry[c + 1u] = vec4<f32>(wg_y_prev[k], 0.0);
                    }
                    wg_done = 1u;
                }
            }
        }
        if workgroupUniformLoad(&wg_done) != 0u {
            break;
        }
    }
}
