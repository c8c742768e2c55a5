// Triangle rasterisation shared by the silhouette kernel (raster.wgsl, 2D certificate) and the
// depth-certificate kernel (depth_certificate.wgsl): pinhole projection with pixel centres at
// integer coordinates, triangles with a vertex at z ≤ NEAR_PLANE_MM skipped, the pixel box of a
// triangle inside a region, edge functions and the coverage rule (inside or on an edge, either
// winding). CPU twin: src/certificate/raster.rs (`covers`, `edge`, NEAR_PLANE_MM), shared the
// same way by src/certificate/cert2d.rs and src/certificate/depth.rs.

// Keep in sync with NEAR_PLANE_MM (src/certificate/raster.rs).
const NEAR_PLANE_MM: f32 = 1.0;

fn edge(a: vec2<f32>, b: vec2<f32>, p: vec2<f32>) -> f32 {
    return (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x);
}

// The pixel of camera-frame point `p` for intrinsics `k` = (fx, fy, cx, cy).
fn project(k: vec4<f32>, p: vec3<f32>) -> vec2<f32> {
    return vec2<f32>(k.x * p.x / p.z + k.z, k.y * p.y / p.z + k.w);
}

// A posed triangle in the image: projected vertices, signed area (twice), and the integer
// pixel box `box` = (u0, v0, u1, v1) it may cover inside [lo, hi]. `visible` is false when it
// is skipped: a vertex at z ≤ NEAR_PLANE_MM, zero area, or no pixel in the box.
struct ScreenTriangle {
    t0: vec2<f32>,
    t1: vec2<f32>,
    t2: vec2<f32>,
    area: f32,
    box: vec4<f32>,
    visible: bool,
}

fn screen_triangle(pa: vec3<f32>, pb: vec3<f32>, pc: vec3<f32>, k: vec4<f32>,
                   lo: vec2<f32>, hi: vec2<f32>) -> ScreenTriangle {
    var s: ScreenTriangle;
    s.visible = false;
    if pa.z <= NEAR_PLANE_MM || pb.z <= NEAR_PLANE_MM || pc.z <= NEAR_PLANE_MM {
        return s;
    }
    s.t0 = project(k, pa);
    s.t1 = project(k, pb);
    s.t2 = project(k, pc);
    s.area = edge(s.t0, s.t1, s.t2);
    if s.area == 0.0 {
        return s;
    }
    let bmin = min(min(s.t0, s.t1), s.t2);
    let bmax = max(max(s.t0, s.t1), s.t2);
    s.box = vec4<f32>(max(ceil(bmin.x), lo.x), max(ceil(bmin.y), lo.y),
                      min(floor(bmax.x), hi.x), min(floor(bmax.y), hi.y));
    s.visible = s.box.x <= s.box.z && s.box.y <= s.box.w;
    return s;
}

// The edge functions of pixel `p`: w.x against the edge opposite t0, w.y opposite t1, w.z
// opposite t2.
fn edge_weights(s: ScreenTriangle, p: vec2<f32>) -> vec3<f32> {
    return vec3<f32>(edge(s.t1, s.t2, p), edge(s.t2, s.t0, p), edge(s.t0, s.t1, p));
}

// The coverage rule: inside or on an edge, for either winding.
fn covered(w: vec3<f32>) -> bool {
    return (w.x >= 0.0 && w.y >= 0.0 && w.z >= 0.0) || (w.x <= 0.0 && w.y <= 0.0 && w.z <= 0.0);
}
