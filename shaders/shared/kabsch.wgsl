// Kabsch registration without scale. Keep in sync with src/math/kabsch.rs. The caller sums
// the means and the covariance `M = Σ (y_k − ȳ)(b_k − b̄)ᵀ` in keypoint order (WGSL cannot
// pass its workgroup arrays by pointer); this finishes the registration.

#import svd3

struct Kabsch {
    rotation: mat3x3<f32>,
    translation: vec3<f32>,
    v: mat3x3<f32>,
    s_signed: vec3<f32>,
    b_mean: vec3<f32>,
}

// `a bᵀ`.
fn outer(a: vec3<f32>, b: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(a * b.x, a * b.y, a * b.z);
}

fn kabsch_finish(m: mat3x3<f32>, b_mean: vec3<f32>, y_mean: vec3<f32>) -> Kabsch {
    let f = svd3(m);
    let rotation = f.u * transpose(f.v);
    return Kabsch(rotation, y_mean - rotation * b_mean, f.v, f.s, b_mean);
}
