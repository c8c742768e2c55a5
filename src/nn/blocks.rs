//! Nearest samples for many queries at once in a packed grid (docs/ARCHITECTURE.md §4): the
//! choice between the sixteen-lane scan ([`super::block16`], AVX-512) and the eight-lane one
//! ([`super::block8`], AVX2 + FMA) by [`crate::math::isa::detected`], so that
//! `CERTIPOSE_SIMD=avx2` or `baseline` compares them on one machine. Either gives every query
//! the distance, index and evaluation count of [`CandidateGrid::nearest_one`]; the points
//! after the last whole block, and every point on a CPU with neither, are the caller's, one
//! at a time.

use glam::{Mat3, Vec3};

use super::{CandidateGrid, Nearest};
use crate::math::isa::{detected, Isa};
use crate::math::Pose;

/// Where the points are: already in the model frame (the grid's units), or in the camera
/// frame with the move into it, `(Rᵀ(x − t))·scale`, as `pose.inverse_transform_point(x) *
/// scale` computes it (the same operations in the same order).
#[derive(Clone, Copy, Debug)]
pub enum Frame {
    Model,
    Camera { rt: Mat3, t: Vec3, scale: f32 },
}

impl Frame {
    /// Points in the camera frame of `pose`, moved into the model frame and scaled by `scale`.
    pub fn posed(pose: &Pose, scale: f32) -> Frame {
        Frame::Camera {
            rt: pose.rotation.transpose(),
            t: pose.translation,
            scale,
        }
    }
}

/// The nearest sample of each whole block of `points` (in `frame`) into `out` (as long as
/// `points`), the count added to `pairs` and, with `each` (as long as `points`), each answered
/// query's own count (its cell's list length); returns how many points it answered.
pub fn nearest_blocks(
    grid: &CandidateGrid,
    points: &[Vec3],
    frame: Frame,
    out: &mut [Nearest],
    pairs: &mut u64,
    each: Option<&mut [u32]>,
) -> usize {
    match detected() {
        Isa::Avx512 => super::block16::blocks_in(grid, points, frame, out, pairs, each),
        Isa::Avx2Fma => super::block8::blocks_in(grid, points, frame, out, pairs, each),
        Isa::Baseline => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;
    use crate::model::{load_models_dir, CadModelOptions, ModelLibrary};

    type BlocksIn =
        fn(&CandidateGrid, &[Vec3], Frame, &mut [Nearest], &mut u64, Option<&mut [u32]>) -> usize;

    /// The bundled models.
    fn bundled() -> ModelLibrary {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models");
        load_models_dir(&dir, &CadModelOptions::default()).unwrap()
    }

    /// Each block scan with its width and whether this CPU runs it.
    fn scans() -> [(BlocksIn, usize, bool); 2] {
        #[cfg(target_arch = "x86_64")]
        let (wide, avx2) = (
            crate::math::isa::has_avx512(),
            std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma"),
        );
        #[cfg(not(target_arch = "x86_64"))]
        let (wide, avx2) = (false, false);
        [
            (super::super::block16::blocks_in, 16, wide),
            (super::super::block8::blocks_in, 8, avx2),
        ]
    }

    /// Runs `scan` on `points` and checks every answer it gives against one query at a time
    /// (`query` moves a point into the model frame as the scan's frame says): distance bits,
    /// index, evaluation count, in total and per query (a second run with `each`, which must
    /// give the same answers). Returns how many answers were within 0.05.
    fn check(
        (scan, width, runs): (BlocksIn, usize, bool),
        grid: &CandidateGrid,
        samples: &[Vec3],
        points: &[Vec3],
        frame: Frame,
        query: impl Fn(Vec3) -> Vec3,
    ) -> usize {
        let mut out = vec![Nearest::NONE; points.len()];
        let (mut block_pairs, mut one_pairs) = (0u64, 0u64);
        let taken = scan(grid, points, frame, &mut out, &mut block_pairs, None);
        let mut counted = vec![Nearest::NONE; points.len()];
        let mut each = vec![u32::MAX; points.len()];
        let mut counted_pairs = 0u64;
        let again = scan(
            grid,
            points,
            frame,
            &mut counted,
            &mut counted_pairs,
            Some(&mut each),
        );
        assert_eq!((again, counted_pairs), (taken, block_pairs));
        assert_eq!(
            (counted.iter().map(|n| (n.distance_sq.to_bits(), n.item))).collect::<Vec<_>>(),
            (out.iter().map(|n| (n.distance_sq.to_bits(), n.item))).collect::<Vec<_>>()
        );
        assert!(
            each[taken..].iter().all(|&e| e == u32::MAX),
            "past the blocks"
        );
        assert_eq!(
            taken,
            if runs {
                points.len() / width * width
            } else {
                0
            }
        );
        let mut near = 0;
        for ((x, got), each) in points[..taken].iter().zip(&out).zip(&each) {
            let before = one_pairs;
            let want = grid.nearest_one(samples, query(*x), &mut one_pairs);
            assert_eq!(got.distance_sq.to_bits(), want.distance_sq.to_bits(), "{x}");
            assert_eq!(got.item, want.item, "{x}");
            assert_eq!(*each as u64, one_pairs - before, "{x}");
            near += usize::from(want.distance_sq < 0.05 * 0.05);
        }
        assert_eq!(block_pairs, one_pairs);
        near
    }

    /// On every bundled model's packed grids, random, near-surface, on-sample, boundary,
    /// outside and non-finite queries get from both block scans the distance bits, index and
    /// evaluation count of one query at a time. (A scan this CPU cannot run takes none, and
    /// this checks only that.)
    #[test]
    fn the_blocks_give_the_one_query_answers() {
        let lib = bundled();
        let mut rng = Rng::new(11);
        for model in &lib.models {
            let grids = [
                (model.grid().unwrap(), &model.samples_normalized),
                (
                    model.certificate_grid_fine.as_ref().unwrap(),
                    &model.certificate_samples_normalized,
                ),
            ];
            for (grid, samples) in grids {
                assert!(grid.is_packed());
                let lo = grid.origin;
                let hi = grid.origin + grid.dims.as_vec3() * grid.cell_size;
                let mut cube = || Vec3::new(rng.f32(), rng.f32(), rng.f32());
                let mut queries: Vec<Vec3> = (0..700)
                    .map(|k| match k % 5 {
                        0 => lo + (hi - lo) * cube(),
                        3 => samples[(k * 7919) % samples.len()],
                        4 => lo - Vec3::splat(0.01) + (hi - lo + Vec3::splat(0.02)) * cube(),
                        _ => samples[(k * 104_729) % samples.len()] + (cube() - 0.5) * 0.16,
                    })
                    .collect();
                queries.extend([lo, hi, Vec3::NAN, Vec3::INFINITY, Vec3::NEG_INFINITY]);
                queries.extend([Vec3::new(f32::NAN, 0.0, 0.0)]);
                queries.extend((0..10).map(|_| hi + Vec3::splat(1e30)));
                for scan in scans() {
                    check(scan, grid, samples, &queries, Frame::Model, |q| q);
                }
            }
        }
    }

    /// Points in the camera frame moved in registers get the answers of the scalar move
    /// (`pose.inverse_transform_point(x) * scale`) and one query at a time: ICP's pairing.
    #[test]
    fn posed_blocks_move_the_points_as_the_pose_does() {
        let lib = bundled();
        let mut rng = Rng::new(12);
        for model in &lib.models {
            let grid = model.certificate_grid_fine.as_ref().unwrap();
            let samples = &model.certificate_samples_normalized;
            let d = model.diameter;
            let pose = Pose::new(rng.rotation(), Vec3::new(30.0, -20.0, 800.0));
            let mut points: Vec<Vec3> = (0..500)
                .map(|_| {
                    let s = samples[rng.below(samples.len())] * d;
                    pose.transform_point(s + rng.unit_vector() * rng.range(0.0, 0.1) * d)
                })
                .collect();
            points.extend([Vec3::NAN, Vec3::splat(1e30), pose.translation]);
            let frame = Frame::posed(&pose, 1.0 / d);
            for scan in scans() {
                let near = check(scan, grid, samples, &points, frame, |x| {
                    pose.inverse_transform_point(x) * (1.0 / d)
                });
                assert!(!scan.2 || near > 200, "only {near} points paired");
            }
        }
    }
}
