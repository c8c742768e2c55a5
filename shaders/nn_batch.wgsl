// Batched nearest neighbours (docs/ARCHITECTURE.md §4): many instances of different models in one dispatch,
// one workgroup per instance, its points (mm, camera frame, CSR) moved into the model frame
// and answered by brute force or by the candidate grid. CPU twin: src/nn/{brute,grid}.rs via
// `SampleIndex::nearest_one_with_max_dist`.

#import structs
#import pose
#import nn

@group(0) @binding(4) var<storage, read> instances: array<NnInstance>;
@group(0) @binding(5) var<storage, read> points: array<vec4<f32>>;
// Per point: (distance², item, pairs, 1). The host checks the 1: a point a software
// rasterizer's loop cap skipped keeps the buffer's zero.
@group(0) @binding(6) var<storage, read_write> nearest: array<vec4<u32>>;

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
    let allow_grid = (inst.flags & FLAG_GRID) != 0u;
    for (var i = lid; i < inst.point_count; i += 64u) {
        let x = points[inst.point_offset + i].xyz * inst.inv_diameter;
        let q = inverse_transform_point(inst.rotation, t, x);
        let nn = nearest_with_max_dist(model, q, inst.max_dist, allow_grid);
        nearest[inst.point_offset + i] = vec4<u32>(bitcast<u32>(nn.distance_sq), nn.item, nn.pairs, 1u);
    }
}
