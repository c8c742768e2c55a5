// 3D certificate counts (docs/ARCHITECTURE.md §6): per instance, the number of observed points within
// ε3D·D of the posed certificate samples (bound as the shared sample set, see
// src/gpu/models.rs), one workgroup per instance. CPU twin:
// src/certificate/cert3d.rs (`explained_points`). Integer counts only, so the workgroup
// atomics are order-independent and the result is deterministic.

#import structs
#import pose
#import nn

@group(0) @binding(4) var<storage, read> instances: array<CertInstance>;
@group(0) @binding(5) var<storage, read> points: array<vec4<f32>>;
// Per instance: (explained, pairs), or (u32 max, u32 max) when cut short.
@group(0) @binding(6) var<storage, read_write> counts: array<vec2<u32>>;

var<workgroup> wg_explained: atomic<u32>;
var<workgroup> wg_pairs: atomic<u32>;
var<workgroup> wg_cut: atomic<u32>;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let index = wid.x + wid.y * nwg.x;
    if index >= arrayLength(&instances) {
        return;
    }
    let inst = instances[index];
    let model = models[inst.model];
    let t = inst.translation * inst.inv_diameter;
    let e2 = inst.eps_3d * inst.eps_3d;
    if lid == 0u {
        atomicStore(&wg_explained, 0u);
        atomicStore(&wg_pairs, 0u);
        atomicStore(&wg_cut, 0u);
    }
    workgroupBarrier();
    var explained = 0u;
    var pairs = 0u;
    var i = lid;
    loop {
        if i >= inst.point_count {
            break;
        }
        let x = points[inst.point_offset + i].xyz * inst.inv_diameter;
        let q = inverse_transform_point(inst.rotation, t, x);
        let nn = nearest_with_max_dist(model, q, inst.eps_3d, true);
        pairs += nn.pairs;
        if nn.distance_sq <= e2 {
            explained += 1u;
        }
        continuing {
            i += 64u;
        }
    }
    if i < inst.point_count {
        // Cut short by a software rasterizer's loop cap: the host reports it.
        atomicStore(&wg_cut, 1u);
    }
    atomicAdd(&wg_explained, explained);
    atomicAdd(&wg_pairs, pairs);
    workgroupBarrier();
    if lid == 0u {
        if atomicLoad(&wg_cut) != 0u {
            counts[index] = vec2<u32>(0xffffffffu);
        } else {
            counts[index] = vec2<u32>(atomicLoad(&wg_explained), atomicLoad(&wg_pairs));
        }
    }
}
