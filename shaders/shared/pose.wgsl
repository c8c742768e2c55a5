// Pose helpers (docs/ARCHITECTURE.md §1): `x_cam = R x_model + t`; queries move into the model frame.

fn transform_point(r: mat3x3<f32>, t: vec3<f32>, p: vec3<f32>) -> vec3<f32> {
    return r * p + t;
}

// `Rᵀ (x − t)`.
fn inverse_transform_point(r: mat3x3<f32>, t: vec3<f32>, x: vec3<f32>) -> vec3<f32> {
    return transpose(r) * (x - t);
}
