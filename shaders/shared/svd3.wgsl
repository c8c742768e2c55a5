// 3×3 signed SVD by 6 one-sided (Hestenes) Jacobi sweeps on the columns of M. Keep in sync
// with src/math/svd3.rs: same sweep count, rotation formula, sorting network, sign fix of V,
// rank ≤ 1 completion and completion of U. Matrices are indexed [column][row].

const JACOBI_SWEEPS: u32 = 6u;
// Keep in sync with RANK_EPS (src/math/svd3.rs).
const RANK_EPS: f32 = 1e-4;

struct Svd3 {
    u: mat3x3<f32>,
    s: vec3<f32>,
    v: mat3x3<f32>,
}

fn length_squared(x: vec3<f32>) -> f32 {
    return dot(x, x);
}

fn vec_length(x: vec3<f32>) -> f32 {
    return sqrt(dot(x, x));
}

// One Jacobi rotation orthogonalising columns p and q of b, accumulated into v.
fn jacobi_rotate(b: ptr<function, mat3x3<f32>>, v: ptr<function, mat3x3<f32>>, p: u32, q: u32) {
    let alpha = length_squared((*b)[p]);
    let beta = length_squared((*b)[q]);
    let gamma = dot((*b)[p], (*b)[q]);
    if gamma == 0.0 {
        return;
    }
    let zeta = (beta - alpha) / (2.0 * gamma);
    let sgn = select(-1.0, 1.0, zeta >= 0.0);
    var t: f32;
    if abs(zeta) > 1.0e15 {
        t = 0.5 / zeta;
    } else {
        t = sgn / (abs(zeta) + sqrt(zeta * zeta + 1.0));
    }
    let c = 1.0 / sqrt(t * t + 1.0);
    let s = t * c;
    let bp = (*b)[p];
    let bq = (*b)[q];
    (*b)[p] = bp * c - bq * s;
    (*b)[q] = bp * s + bq * c;
    let vp = (*v)[p];
    let vq = (*v)[q];
    (*v)[p] = vp * c - vq * s;
    (*v)[q] = vp * s + vq * c;
}

// A unit vector orthogonal to the unit vector `u` (glam's normalize: x · (1/|x|)).
fn any_orthogonal(u: vec3<f32>) -> vec3<f32> {
    let a = abs(u);
    var axis = vec3<f32>(0.0, 0.0, 1.0);
    if a.x <= a.y && a.x <= a.z {
        axis = vec3<f32>(1.0, 0.0, 0.0);
    } else if a.y <= a.z {
        axis = vec3<f32>(0.0, 1.0, 0.0);
    }
    let w = cross(u, axis);
    return w * (1.0 / vec_length(w));
}

// Orders columns i, j of b (and v) by decreasing norm.
fn sort_pair(b: ptr<function, mat3x3<f32>>, v: ptr<function, mat3x3<f32>>, i: u32, j: u32) {
    if length_squared((*b)[i]) < length_squared((*b)[j]) {
        let bi = (*b)[i];
        (*b)[i] = (*b)[j];
        (*b)[j] = bi;
        let vi = (*v)[i];
        (*v)[i] = (*v)[j];
        (*v)[j] = vi;
    }
}

fn svd3(m: mat3x3<f32>) -> Svd3 {
    var scale = 0.0;
    for (var c = 0u; c < 3u; c++) {
        for (var r = 0u; r < 3u; r++) {
            scale = max(scale, abs(m[c][r]));
        }
    }
    let identity = mat3x3<f32>(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    if !(scale > 0.0) || scale > 3.4028235e38 {
        return Svd3(identity, vec3<f32>(0.0), identity);
    }
    let mn = m * (1.0 / scale);
    var b = mn;
    var v = identity;
    for (var sweep = 0u; sweep < JACOBI_SWEEPS; sweep++) {
        jacobi_rotate(&b, &v, 0u, 1u);
        jacobi_rotate(&b, &v, 0u, 2u);
        jacobi_rotate(&b, &v, 1u, 2u);
    }
    sort_pair(&b, &v, 0u, 1u);
    sort_pair(&b, &v, 0u, 2u);
    sort_pair(&b, &v, 1u, 2u);
    // A proper rotation V: the sign of a singular vector pair is free.
    if dot(cross(v[0], v[1]), v[2]) < 0.0 {
        v[2] = -v[2];
        b[2] = -b[2];
    }
    let l1 = vec_length(b[0]);
    var u1 = vec3<f32>(1.0, 0.0, 0.0);
    if l1 > 1e-30 {
        u1 = b[0] / l1;
    }
    let w2 = b[1] - u1 * dot(u1, b[1]);
    let l2 = vec_length(w2);
    var u2: vec3<f32>;
    if l2 > RANK_EPS * l1 && l2 > 1e-30 {
        u2 = w2 / l2;
    } else {
        // Rank ≤ 1: complete V from v1 as U from u1 (see the CPU twin).
        v[1] = any_orthogonal(v[0]);
        v[2] = cross(v[0], v[1]);
        b[1] = mn * v[1];
        b[2] = mn * v[2];
        u2 = any_orthogonal(u1);
    }
    let u3 = cross(u1, u2);
    let s = vec3<f32>(dot(u1, b[0]), dot(u2, b[1]), dot(u3, b[2])) * scale;
    return Svd3(mat3x3<f32>(u1, u2, u3), s, v);
}
