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

// Boxes narrower than this are tested pixel by pixel; wider ones row by row as spans. Keep in
// sync with SPAN_MIN_WIDTH (src/certificate/raster.rs).
const SPAN_MIN_WIDTH: u32 = 8u;

// Whether the spans of `covered_spans` are exact for `s` (every coordinate below 2^24 px, as
// `spans_apply` in src/certificate/raster.rs).
fn spans_apply(s: ScreenTriangle) -> bool {
    let m = max(max(abs(s.t0), abs(s.t1)), abs(s.t2));
    return max(m.x, m.y) < 16777216.0;
}

// Whether the edge function of (a, b) at pixel (u, v) is ≥ 0 (`sign` > 0) or ≤ 0.
fn edge_has_sign(a: vec2<f32>, b: vec2<f32>, u: i32, v: f32, sign: f32) -> bool {
    let f = edge(a, b, vec2<f32>(f32(u), v));
    return select(f <= 0.0, f >= 0.0, sign > 0.0);
}

// For `edge_has_sign` holding on a prefix of [lo, hi] (`dir` = 1), the last u where it holds
// (lo − 1 if none); holding on a suffix (`dir` = −1), the first (hi + 1 if none). Galloping
// outward from `guess`, then bisecting, in x = dir·u (where it is a prefix): `last_true` and
// `first_true` of src/certificate/raster.rs. Every loop ends within 2·32 steps.
fn span_end(a: vec2<f32>, b: vec2<f32>, v: f32, sign: f32, lo: i32, hi: i32, guess: i32,
            dir: i32) -> i32 {
    let x_lo = select(-hi, lo, dir > 0);
    let x_hi = select(-lo, hi, dir > 0);
    let g = dir * guess;
    var good: i32;
    var bad: i32;
    var step = 1;
    if edge_has_sign(a, b, dir * g, v, sign) {
        good = g;
        loop {
            let probe = good + step;
            if probe > x_hi {
                bad = x_hi + 1;
                break;
            }
            if !edge_has_sign(a, b, dir * probe, v, sign) {
                bad = probe;
                break;
            }
            good = probe;
            step *= 2;
        }
    } else {
        bad = g;
        loop {
            let probe = bad - step;
            if probe < x_lo {
                good = x_lo - 1;
                break;
            }
            if edge_has_sign(a, b, dir * probe, v, sign) {
                good = probe;
                break;
            }
            bad = probe;
            step *= 2;
        }
    }
    loop {
        if bad - good <= 1 {
            break;
        }
        let mid = good + (bad - good) / 2;
        if edge_has_sign(a, b, dir * mid, v, sign) {
            good = mid;
        } else {
            bad = mid;
        }
    }
    return dir * good;
}

// The pixels u0..=u1 of row v that `covered` accepts, as two spans (x, y) and (z, w), each
// empty when its start is past its end: where all three edge functions are ≥ 0, and where all
// three are ≤ 0. Along a row each edge function is monotone in u (every rounded operation
// is), so each sign holds on a prefix or a suffix of the row, whose end `span_end` finds by
// evaluating the same `edge` at the same pixel centres: the pixels of the per-pixel test
// (`covered_spans` in src/certificate/raster.rs).
fn covered_spans(s: ScreenTriangle, v: u32, u0: u32, u1: u32) -> vec4<i32> {
    let lo = i32(u0);
    let hi = i32(u1);
    let vf = f32(v);
    var pos = vec2<i32>(lo, hi);
    var neg = vec2<i32>(lo, hi);
    for (var e = 0u; e < 3u; e++) {
        var a = s.t1;
        var b = s.t2;
        if e == 1u {
            a = s.t2;
            b = s.t0;
        } else if e == 2u {
            a = s.t0;
            b = s.t1;
        }
        let slope = b.y - a.y;
        var p: vec2<i32>;
        var n: vec2<i32>;
        if slope == 0.0 {
            // Constant along the row.
            let c = edge(a, b, vec2<f32>(f32(lo), vf));
            p = select(vec2<i32>(lo, lo - 1), vec2<i32>(lo, hi), c >= 0.0);
            n = select(vec2<i32>(lo, lo - 1), vec2<i32>(lo, hi), c <= 0.0);
        } else {
            let cross = a.x + (b.x - a.x) * (vf - a.y) / slope;
            let fl = floor(select(f32(lo), cross, cross == cross));
            let guess = i32(clamp(fl, f32(lo), f32(hi)));
            if slope > 0.0 {
                // Non-increasing: ≥ 0 on a prefix, ≤ 0 on a suffix.
                p = vec2<i32>(lo, span_end(a, b, vf, 1.0, lo, hi, guess, 1));
                n = vec2<i32>(span_end(a, b, vf, -1.0, lo, hi, guess, -1), hi);
            } else {
                p = vec2<i32>(span_end(a, b, vf, 1.0, lo, hi, guess, -1), hi);
                n = vec2<i32>(lo, span_end(a, b, vf, -1.0, lo, hi, guess, 1));
            }
        }
        pos = vec2<i32>(max(pos.x, p.x), min(pos.y, p.y));
        neg = vec2<i32>(max(neg.x, n.x), min(neg.y, n.y));
    }
    return vec4<i32>(pos, neg);
}
