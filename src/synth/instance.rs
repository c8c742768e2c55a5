//! Single-instance simulation for experiments, benchmarks and tests: one posed model seen by a
//! pinhole camera, its visible surface back-projected from ray-cast depth, sensor noise,
//! outliers spread around the object, and the paper's keypoint noise model (§VI-A); and the
//! benchmark's simpler instance (surface samples, outliers in a cube, Gaussian keypoint noise)
//! with its silhouette mask.

use glam::Vec3;

use crate::certificate::rasterize_silhouette;
use crate::corrector::keypoints_from_pose;
use crate::math::{Pose, Rng};
use crate::model::CadModel;
use crate::scene::{Camera, MaskRegion, Observation};

/// How to simulate an instance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimulationParams {
    /// Keypoint noise level σ: perturbed keypoints get uniform noise in [−σD/2, σD/2]³.
    pub sigma: f32,
    /// Probability that a keypoint is perturbed (paper: 0.8).
    pub perturb_probability: f32,
    /// Fraction of observed points replaced by outliers.
    pub outlier_rate: f32,
    /// Gaussian depth-sensor noise per coordinate, mm.
    pub point_noise_mm: f32,
    /// Observed points kept at most (seeded subsample of the visible surface).
    pub max_points: usize,
    /// Distance of the object from the camera, in diameters.
    pub distance_in_diameters: f32,
}

impl Default for SimulationParams {
    fn default() -> Self {
        SimulationParams {
            sigma: 0.3,
            perturb_probability: 0.8,
            outlier_rate: 0.2,
            point_noise_mm: 1.0,
            max_points: 1000,
            distance_in_diameters: 4.0,
        }
    }
}

/// A simulated instance with its ground truth.
#[derive(Clone, Debug)]
pub struct SimulatedInstance {
    pub observation: Observation,
    pub truth: Pose,
    /// Detected keypoints ỹ (camera frame, mm) after the noise model.
    pub keypoints: Vec<Vec3>,
}

/// The camera the simulations use: 640×480, f = 600 px.
pub fn default_camera() -> Camera {
    Camera {
        fx: 600.0,
        fy: 600.0,
        cx: 319.5,
        cy: 239.5,
        width: 640,
        height: 480,
    }
}

/// The paper's keypoint noise model: each keypoint, with probability `f`, gets uniform noise in
/// `[−σD/2, σD/2]` per coordinate.
pub fn perturb_keypoints(
    keypoints: &[Vec3],
    sigma: f32,
    f: f32,
    diameter: f32,
    rng: &mut Rng,
) -> Vec<Vec3> {
    let h = 0.5 * sigma * diameter;
    keypoints
        .iter()
        .map(|k| {
            if rng.f32() < f {
                *k + rng.in_cube(h)
            } else {
                *k
            }
        })
        .collect()
}

/// Ray-cast depth (mm, 0 where the model is not hit) of `model` at `pose`, full image,
/// row-major. Only the projection of the model's bounding sphere is cast.
pub fn render_depth(model: &CadModel, pose: &Pose, camera: &Camera) -> Vec<f32> {
    let mut depth = vec![0.0f32; (camera.width * camera.height) as usize];
    let r = 0.6 * model.diameter;
    let z = pose.translation.z;
    if z <= r {
        return depth;
    }
    let c = camera.project(pose.translation);
    let rad = camera.fx.max(camera.fy) * r / (z - r);
    let u0 = (c.x - rad).floor().max(0.0) as u32;
    let v0 = (c.y - rad).floor().max(0.0) as u32;
    let u1 = ((c.x + rad).ceil().max(0.0) as u32).min(camera.width - 1);
    let v1 = ((c.y + rad).ceil().max(0.0) as u32).min(camera.height - 1);
    for v in v0..=v1 {
        for u in u0..=u1 {
            if let Some(z) = model
                .bvh
                .depth_along(pose, camera.ray_direction(u as f32, v as f32))
            {
                depth[(v * camera.width + u) as usize] = z;
            }
        }
    }
    depth
}

/// A posed model's visible surface, before any noise: what a perfect depth sensor and a
/// perfect segmentation would give.
#[derive(Clone, Debug)]
pub struct View {
    pub truth: Pose,
    /// Camera, the visible mask and the (subsampled) visible points.
    pub observation: Observation,
}

/// Renders view `seed` of `model`: a random pose `distance_in_diameters` in front of the
/// camera, depth ray-cast with the model's BVH, every hit pixel back-projected, then a seeded
/// subsample to at most `max_points` (row-major order kept).
pub fn render_view(
    model: &CadModel,
    model_index: usize,
    params: &SimulationParams,
    seed: u64,
) -> View {
    let mut rng = Rng::new(seed);
    let camera = default_camera();
    let d = model.diameter;
    let z = params.distance_in_diameters * d;
    let truth = Pose::new(
        rng.rotation(),
        Vec3::new(
            rng.range(-0.3, 0.3) * d,
            rng.range(-0.3, 0.3) * d,
            z * rng.range(0.9, 1.1),
        ),
    );
    let depth = render_depth(model, &truth, &camera);
    let full: Vec<bool> = depth.iter().map(|z| *z > 0.0).collect();
    let mask = MaskRegion::from_full(&full, camera.width, camera.height);
    let mut obs = Observation::from_depth(camera, mask, model_index, |u, v| {
        depth[(v * camera.width + u) as usize]
    });
    if obs.points.len() > params.max_points {
        let keep = rng.sample_indices_ordered(obs.points.len(), params.max_points);
        obs.points = keep.iter().map(|&i| obs.points[i]).collect();
    }
    View {
        truth,
        observation: obs,
    }
}

/// Applies sensor noise, outliers and the keypoint noise model to a view. `seed` picks the
/// noise, independently of the view, so one view can be corrupted at many settings.
pub fn corrupt_view(
    view: &View,
    model: &CadModel,
    params: &SimulationParams,
    seed: u64,
) -> SimulatedInstance {
    let mut rng = Rng::derive(seed, 1);
    let mut obs = view.observation.clone();
    let d = model.diameter;
    for p in &mut obs.points {
        *p += Vec3::new(rng.normal(), rng.normal(), rng.normal()) * params.point_noise_mm;
    }
    // Outliers: replace a fraction of the points by points spread uniformly in a cube of side
    // 2D around the object.
    let n = obs.points.len();
    let n_out = ((params.outlier_rate * n as f32).round() as usize).min(n);
    let mut order: Vec<usize> = (0..n).collect();
    for k in 0..n_out {
        let j = k + rng.below(n - k);
        order.swap(k, j);
        obs.points[order[k]] = view.truth.translation + rng.in_cube(d);
    }
    let clean: Vec<Vec3> = model
        .keypoints
        .iter()
        .map(|b| view.truth.transform_point(*b))
        .collect();
    let keypoints = perturb_keypoints(
        &clean,
        params.sigma,
        params.perturb_probability,
        d,
        &mut rng,
    );
    SimulatedInstance {
        observation: obs,
        truth: view.truth,
        keypoints,
    }
}

/// Simulates instance `seed` of `model` (model index `model_index` in its library):
/// [`render_view`] then [`corrupt_view`].
pub fn simulate_instance(
    model: &CadModel,
    model_index: usize,
    params: &SimulationParams,
    seed: u64,
) -> SimulatedInstance {
    corrupt_view(
        &render_view(model, model_index, params, seed),
        model,
        params,
        seed,
    )
}

/// One synthetic S1 instance of `model`: a random pose in front of the camera, `n` points of
/// which `outliers` are uniform in a 2D cube around the object, keypoints with Gaussian noise
/// of `sigma`·D. Returns (pose, points, keypoints).
pub fn synth_instance(
    model: &CadModel,
    rng: &mut Rng,
    n: usize,
    outlier_fraction: f32,
    sigma: f32,
) -> (Pose, Vec<Vec3>, Vec<Vec3>) {
    let d = model.diameter;
    let pose = Pose::new(
        rng.rotation(),
        Vec3::new(
            rng.range(-100.0, 100.0),
            rng.range(-80.0, 80.0),
            rng.range(600.0, 1000.0),
        ),
    );
    let n_out = (n as f32 * outlier_fraction).round() as usize;
    let surface = model.mesh.sample_surface(n - n_out, rng.next_u64());
    let mut points: Vec<Vec3> = surface
        .iter()
        .map(|p| {
            pose.transform_point(*p)
                + Vec3::new(rng.normal(), rng.normal(), rng.normal()) * (0.005 * d)
        })
        .collect();
    for _ in 0..n_out {
        points.push(pose.translation + rng.in_cube(d));
    }
    let keypoints = keypoints_from_pose(model, &pose)
        .into_iter()
        .map(|k| k + Vec3::new(rng.normal(), rng.normal(), rng.normal()) * (sigma * d))
        .collect();
    (pose, points, keypoints)
}

/// The detected mask of `pose`: the CPU silhouette over the whole image, cropped.
pub fn silhouette_mask(model: &CadModel, camera: &Camera, pose: &Pose) -> MaskRegion {
    let mut full = MaskRegion::empty(0, 0, camera.width, camera.height);
    rasterize_silhouette(&model.mesh, pose, camera, &mut full);
    let flags: Vec<bool> = (0..camera.height)
        .flat_map(|v| (0..camera.width).map(move |u| (u, v)))
        .map(|(u, v)| full.get(u, v))
        .collect();
    MaskRegion::from_full(&flags, camera.width, camera.height)
}
