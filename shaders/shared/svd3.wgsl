// 3×3 signed SVD by 6 cyclic Jacobi sweeps on MᵀM. Keep in sync with src/math/svd3.rs: same
// sweep count, rotation formula, sorting network and completion of U. Matrices are indexed
// [column][row], as in the CPU twin.

const JACOBI_SWEEPS: u32 = 6u;

struct Svd3 {
    u: mat3x3<f32>,
    s: vec3<f32>,
    v: mat3x3<f32>,
}

fn jacobi_rotate(a: ptr<function, mat3x3<f32>>, v: ptr<function, mat3x3<f32>>, p: u32, q: u32) {
    let apq = (*a)[q][p];
    if apq == 0.0 {
        return;
    }
    let theta = ((*a)[q][q] - (*a)[p][p]) / (2.0 * apq);
    let sgn = select(-1.0, 1.0, theta >= 0.0);
    var t: f32;
    if abs(theta) > 1.0e15 {
        t = 0.5 / theta;
    } else {
        t = sgn / (abs(theta) + sqrt(theta * theta + 1.0));
    }
    let c = 1.0 / sqrt(t * t + 1.0);
    let s = t * c;
    let r = 3u - p - q;
    let arp = (*a)[p][r];
    let arq = (*a)[q][r];
    (*a)[p][p] -= t * apq;
    (*a)[q][q] += t * apq;
    (*a)[q][p] = 0.0;
    (*a)[p][q] = 0.0;
    let nrp = c * arp - s * arq;
    let nrq = s * arp + c * arq;
    (*a)[p][r] = nrp;
    (*a)[r][p] = nrp;
    (*a)[q][r] = nrq;
    (*a)[r][q] = nrq;
    for (var k = 0u; k < 3u; k++) {
        let vkp = (*v)[p][k];
        let vkq = (*v)[q][k];
        (*v)[p][k] = c * vkp - s * vkq;
        (*v)[q][k] = s * vkp + c * vkq;
    }
}

fn vec_length(x: vec3<f32>) -> f32 {
    return sqrt(dot(x, x));
}

fn vec_normalize(x: vec3<f32>) -> vec3<f32> {
    return x * (1.0 / vec_length(x));
}

// A unit vector orthogonal to the unit vector `u`.
fn any_orthogonal(u: vec3<f32>) -> vec3<f32> {
    let a = abs(u);
    var axis = vec3<f32>(0.0, 0.0, 1.0);
    if a.x <= a.y && a.x <= a.z {
        axis = vec3<f32>(1.0, 0.0, 0.0);
    } else if a.y <= a.z {
        axis = vec3<f32>(0.0, 1.0, 0.0);
    }
    return vec_normalize(cross(u, axis));
}

fn swap_cols(lam: ptr<function, vec3<f32>>, v: ptr<function, mat3x3<f32>>, i: u32, j: u32) {
    if (*lam)[i] < (*lam)[j] {
        let l = (*lam)[i];
        (*lam)[i] = (*lam)[j];
        (*lam)[j] = l;
        let c = (*v)[i];
        (*v)[i] = (*v)[j];
        (*v)[j] = c;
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
    var a = transpose(mn) * mn;
    var v = identity;
    for (var sweep = 0u; sweep < JACOBI_SWEEPS; sweep++) {
        jacobi_rotate(&a, &v, 0u, 1u);
        jacobi_rotate(&a, &v, 0u, 2u);
        jacobi_rotate(&a, &v, 1u, 2u);
    }
    var lam = vec3<f32>(a[0][0], a[1][1], a[2][2]);
    swap_cols(&lam, &v, 0u, 1u);
    swap_cols(&lam, &v, 0u, 2u);
    swap_cols(&lam, &v, 1u, 2u);

    let v1 = v[0];
    let v2 = v[1];
    // A proper rotation V: the sign of an eigenvector is free.
    let v3 = cross(v1, v2);

    let mv1 = mn * v1;
    let mv2 = mn * v2;
    let mv3 = mn * v3;
    let l1 = vec_length(mv1);
    var u1 = vec3<f32>(1.0, 0.0, 0.0);
    if l1 > 1e-12 {
        u1 = mv1 / l1;
    }
    let w2 = mv2 - u1 * dot(u1, mv2);
    let l2 = vec_length(w2);
    var u2: vec3<f32>;
    if l2 > 1e-12 {
        u2 = w2 / l2;
    } else {
        u2 = any_orthogonal(u1);
    }
    let u3 = cross(u1, u2);
    let s = vec3<f32>(dot(u1, mv1), dot(u2, mv2), dot(u3, mv3)) * scale;
    return Svd3(mat3x3<f32>(u1, u2, u3), s, mat3x3<f32>(v1, v2, v3));
}
