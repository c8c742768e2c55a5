//! The candidate grid against brute force on every bundled model: identical nearest
//! neighbours for every query within the truncation radius, and "farther than r" for the rest,
//! on random queries near the surface, inside the object and far outside it.

mod common;

use certipose::math::Rng;
use certipose::nn::{nearest_one_brute, CandidateGrid};

#[test]
fn grid_equals_brute_force_within_radius_on_bundled_models() {
    let lib = common::bundled_models();
    for model in &lib.models {
        let samples = &model.samples_normalized;
        let grid = model.grid().expect("grid built");
        let r2 = grid.radius * grid.radius;
        let mut rng = Rng::new(model.id as u64);
        let (mut pg, mut pb, mut within) = (0u64, 0u64, 0);
        for k in 0..12_000 {
            let q = match k % 3 {
                // Near the surface: a sample plus noise of the order of r.
                0 => samples[rng.below(samples.len())] + rng.in_cube(0.12),
                // Anywhere in and around the object.
                1 => rng.in_cube(0.8),
                // Far outside the grid.
                _ => rng.unit_vector() * rng.range(1.0, 50.0),
            };
            let g = grid.nearest_one(samples, q, &mut pg);
            let b = nearest_one_brute(samples, q, &mut pb);
            if b.distance_sq <= r2 {
                within += 1;
                assert_eq!(g, b, "model {} query {k} at {q}", model.id);
            } else {
                assert!(
                    g.distance_sq > r2,
                    "model {} query {k}: grid closer than brute force",
                    model.id
                );
            }
        }
        println!(
            "model {}: {} cells, {:.1} KiB, mean list {:.1}, {:.1} pairs/query (brute {}), {within} of 12000 within r",
            model.id,
            grid.cell_start.len() - 1,
            grid.size_bytes() as f32 / 1024.0,
            grid.mean_list_len(),
            pg as f32 / 12_000.0,
            samples.len()
        );
        assert!(within > 3000, "{within}");
        assert!(pg * 10 < pb);
    }
}

#[test]
fn grid_falls_back_or_stays_exact_on_clustered_samples() {
    // All samples in one tight cluster: lists would hold everything, so no grid is built and
    // callers use brute force.
    let mut rng = Rng::new(3);
    let samples: Vec<glam::Vec3> = (0..500).map(|_| rng.in_cube(1e-3)).collect();
    assert!(CandidateGrid::build(&samples, 0.1).is_none());
    assert!(CandidateGrid::build(&[], 0.1).is_none());
}
