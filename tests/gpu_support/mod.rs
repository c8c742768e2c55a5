//! Shared helpers of the GPU tests: the device (or a skip), seeded instances including
//! adversarial ones, and a `#[must_use]` comparison that prints the first mismatch.

#![allow(dead_code)]

use std::fmt::Debug;
use std::path::Path;

use certipose::backend::GpuBackend;
use certipose::gpu::GpuContext;
use certipose::math::{Pose, Rng};
use certipose::model::{load_models_dir, CadModelOptions, ModelLibrary};
use certipose::scene::MaskRegion;
use certipose::synth::instance::{default_camera, silhouette_mask, synth_instance};
use certipose::Error;
use glam::{Mat3, Vec3};

/// Whether a GPU adapter exists (checked once per test binary).
pub fn adapter_available() -> Result<(), String> {
    certipose::gpu::device::ensure_runtime_dir();
    match GpuContext::new() {
        Ok(_) => Ok(()),
        Err(Error::NoAdapter(m)) => Err(m),
        Err(e) => panic!("GPU setup failed: {e}"),
    }
}

/// The `main` of a test binary with GPU tests (`harness = false` in Cargo.toml): each test runs
/// as a libtest trial, and without a GPU adapter the GPU ones are reported `ignored`, listed
/// as `[no GPU adapter]`, instead of passing without running. Under `CERTIPOSE_REQUIRE_GPU=1`
/// they run (and fail in [`gpu`]) as before.
pub fn run_tests(
    gpu_tests: &[(&'static str, fn())],
    cpu_tests: &[(&'static str, fn())],
) -> std::process::ExitCode {
    let args = libtest_mimic::Arguments::from_args();
    let require = std::env::var("CERTIPOSE_REQUIRE_GPU").is_ok_and(|v| v == "1");
    let missing = if require {
        None
    } else {
        adapter_available().err()
    };
    if let Some(m) = &missing {
        eprintln!("no GPU adapter ({m}): the GPU tests of this binary are ignored");
    }
    let mut trials = Vec::new();
    for &(name, f) in cpu_tests {
        trials.push(libtest_mimic::Trial::test(name, move || {
            f();
            Ok(())
        }));
    }
    for &(name, f) in gpu_tests {
        let mut t = libtest_mimic::Trial::test(name, move || {
            f();
            Ok(())
        });
        if missing.is_some() {
            t = t.with_ignored_flag(true).with_kind("no GPU adapter");
        }
        trials.push(t);
    }
    libtest_mimic::run(&args, trials).exit_code()
}

/// `fn main` listing the GPU tests and the CPU tests of a `harness = false` test binary.
#[macro_export]
macro_rules! gpu_test_main {
    (gpu: [$($g:ident),* $(,)?] $(, cpu: [$($c:ident),* $(,)?])? $(,)?) => {
        fn main() -> std::process::ExitCode {
            gpu_support::run_tests(
                &[$((stringify!($g), $g as fn())),*],
                &[$($((stringify!($c), $c as fn())),*)?],
            )
        }
    };
}

/// The GPU from the environment, or `None` after printing "skipping: no GPU adapter" —
/// unless `CERTIPOSE_REQUIRE_GPU=1`, where a missing adapter fails the test.
pub fn gpu() -> Option<GpuContext> {
    certipose::gpu::device::ensure_runtime_dir();
    match GpuContext::new() {
        Ok(c) => Some(c),
        Err(Error::NoAdapter(m)) => {
            if std::env::var("CERTIPOSE_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("CERTIPOSE_REQUIRE_GPU=1 but no GPU adapter: {m}");
            }
            eprintln!("skipping: no GPU adapter ({m})");
            None
        }
        Err(e) => panic!("GPU setup failed: {e}"),
    }
}

pub fn gpu_backend() -> Option<GpuBackend> {
    gpu().map(GpuBackend::from_context)
}

pub fn library() -> ModelLibrary {
    load_models_dir(Path::new("assets/models"), &CadModelOptions::default())
        .expect("bundled models")
}

/// Which adversarial twist an instance gets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Twist {
    None,
    /// All detected keypoints on one line.
    CollinearKeypoints,
    /// All detected keypoints at one point.
    CoincidentKeypoints,
    /// Every observed point far from the object.
    AllOutliers,
    /// The pose is behind the camera.
    BehindCamera,
    /// The detected mask is empty.
    EmptyMask,
}

pub const TWISTS: [Twist; 6] = [
    Twist::None,
    Twist::CollinearKeypoints,
    Twist::CoincidentKeypoints,
    Twist::AllOutliers,
    Twist::BehindCamera,
    Twist::EmptyMask,
];

/// One seeded instance: model index, true pose, points, detected keypoints, camera mask.
pub struct Instance {
    pub model: usize,
    pub pose: Pose,
    pub points: Vec<Vec3>,
    pub keypoints: Vec<Vec3>,
    pub mask: MaskRegion,
    pub twist: Twist,
}

/// `count` instances over all bundled models, every 3rd one adversarial (cycling [`TWISTS`]).
pub fn instances(
    library: &ModelLibrary,
    count: usize,
    n_points: usize,
    outliers: f32,
    seed: u64,
) -> Vec<Instance> {
    let mut rng = Rng::new(seed);
    let camera = default_camera();
    (0..count)
        .map(|i| {
            let model = i % library.models.len();
            let m = &library.models[model];
            let (mut pose, mut points, mut keypoints) = synth_instance(
                m,
                &mut rng,
                n_points,
                if i % 2 == 0 { outliers } else { 0.0 },
                0.05,
            );
            let twist = if i % 3 == 2 {
                TWISTS[1 + (i / 3) % (TWISTS.len() - 1)]
            } else {
                Twist::None
            };
            let mut mask = silhouette_mask(m, &camera, &pose);
            match twist {
                Twist::None => {}
                Twist::CollinearKeypoints => {
                    let dir = rng.unit_vector();
                    for (k, y) in keypoints.iter_mut().enumerate() {
                        *y = pose.translation + dir * (k as f32 * 0.1 * m.diameter);
                    }
                }
                Twist::CoincidentKeypoints => {
                    keypoints.iter_mut().for_each(|y| *y = pose.translation)
                }
                Twist::AllOutliers => {
                    for p in points.iter_mut() {
                        *p = pose.translation
                            + Vec3::new(3.0, 0.0, 0.0) * m.diameter
                            + rng.in_cube(m.diameter);
                    }
                }
                Twist::BehindCamera => {
                    // Half a turn about the camera's y axis: the whole scene goes behind the
                    // camera; the mask stays the one seen from the front.
                    let turn = Pose::new(Mat3::from_rotation_y(std::f32::consts::PI), Vec3::ZERO);
                    pose = turn.compose(&pose);
                    points
                        .iter_mut()
                        .for_each(|p| *p = turn.transform_point(*p));
                    keypoints
                        .iter_mut()
                        .for_each(|y| *y = turn.transform_point(*y));
                }
                Twist::EmptyMask => mask = MaskRegion::empty(0, 0, 0, 0),
            }
            Instance {
                model,
                pose,
                points,
                keypoints,
                mask,
                twist,
            }
        })
        .collect()
}

/// The result of comparing two sequences element by element.
#[must_use = "call assert_all or assert_fraction"]
pub struct Comparison {
    name: String,
    total: usize,
    bad: usize,
    first: Option<String>,
}

/// Compares `a` (GPU) and `b` (CPU) with `ok`.
pub fn compare<T: Debug>(name: &str, a: &[T], b: &[T], ok: impl Fn(&T, &T) -> bool) -> Comparison {
    assert_eq!(a.len(), b.len(), "{name}: lengths differ");
    let mut bad = 0;
    let mut first = None;
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        if !ok(x, y) {
            bad += 1;
            if first.is_none() {
                first = Some(format!("index {i}: gpu {x:?} vs cpu {y:?}"));
            }
        }
    }
    Comparison {
        name: name.into(),
        total: a.len(),
        bad,
        first,
    }
}

impl Comparison {
    pub fn assert_all(self) {
        assert!(
            self.bad == 0,
            "{}: {} of {} differ; first at {}",
            self.name,
            self.bad,
            self.total,
            self.first.unwrap_or_default()
        );
    }

    /// At least `min` of the elements agree.
    pub fn assert_fraction(self, min: f64) {
        let frac = 1.0 - self.bad as f64 / self.total.max(1) as f64;
        assert!(
            frac >= min,
            "{}: only {:.5} agree (need {min}); {} of {} differ; first at {}",
            self.name,
            frac,
            self.bad,
            self.total,
            self.first.unwrap_or_default()
        );
    }
}

/// Relative-epsilon equality that treats NaN = NaN and ∞ = ∞.
pub fn close(a: f32, b: f32, eps: f32) -> bool {
    if a.is_nan() || b.is_nan() {
        return a.is_nan() && b.is_nan();
    }
    if a.is_infinite() || b.is_infinite() {
        return a == b;
    }
    (a - b).abs() <= eps * a.abs().max(b.abs()).max(1.0)
}
