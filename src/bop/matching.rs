//! Matching an estimate to a mask (docs/ARCHITECTURE.md §11): among the masks of instances with the
//! estimate's obj_id in its image, the one nearest the projection of the estimate's
//! translation — distance 0 inside a mask, else the distance to its nearest pixel; ties go to
//! the lower instance index. Empty masks are only chosen when no other candidate exists.
//!
//! [`assign_masks`], which the pipeline uses, refines this for duplicated objects: see there.

use glam::Vec3;

use crate::certificate::rasterize_silhouette;
use crate::math::Pose;
use crate::model::CadModel;
use crate::scene::{Camera, MaskRegion};

fn distance_to_mask(mask: &MaskRegion, p: glam::Vec2) -> f32 {
    let mut best = f32::INFINITY;
    for (u, v) in mask.pixels() {
        let d = (glam::Vec2::new(u as f32, v as f32) - p).length_squared();
        if d < best {
            best = d;
            if d == 0.0 {
                break;
            }
        }
    }
    best.sqrt()
}

/// Index into `candidates` (pairs of instance index and mask) of the matched mask, `None`
/// when there are no candidates.
pub fn match_mask(
    camera: &Camera,
    translation: Vec3,
    candidates: &[(usize, &MaskRegion)],
) -> Option<usize> {
    match candidates.len() {
        0 => return None,
        1 => return Some(0),
        _ => {}
    }
    let p = projection(camera, translation);
    let mut best: Option<(f32, usize)> = None;
    for (i, (_, mask)) in candidates.iter().enumerate() {
        let d = distance_to_mask(mask, p);
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, i));
        }
    }
    best.map(|(_, i)| i)
}

fn projection(camera: &Camera, translation: Vec3) -> glam::Vec2 {
    if translation.z > 0.0 && translation.is_finite() {
        camera.project(translation)
    } else {
        glam::Vec2::new(camera.cx, camera.cy)
    }
}

/// Fraction of `mask` covered by the silhouette of `model` at `pose` (the 2D certificate's
/// ratio; 1 for the right instance at a good pose, since a visible mask lies inside the full
/// silhouette).
pub fn mask_coverage(model: &CadModel, pose: &Pose, camera: &Camera, mask: &MaskRegion) -> f32 {
    let m = mask.count();
    if m == 0 {
        return 0.0;
    }
    let mut rendered = MaskRegion::empty(mask.u0, mask.v0, mask.width, mask.height);
    rasterize_silhouette(&model.mesh, pose, camera, &mut rendered);
    mask.intersection_count(&rendered) as f32 / m as f32
}

/// An empty region over the box of every candidate mask: one render there gives each mask its
/// coverage ([`coverages`]).
fn candidates_box(candidates: &[(usize, &MaskRegion)]) -> MaskRegion {
    let (mut lo, mut hi) = ((u32::MAX, u32::MAX), (0, 0));
    for (_, m) in candidates
        .iter()
        .filter(|(_, m)| m.width > 0 && m.height > 0)
    {
        lo = (lo.0.min(m.u0), lo.1.min(m.v0));
        hi = (hi.0.max(m.u0 + m.width), hi.1.max(m.v0 + m.height));
    }
    let (w, h) = (hi.0.saturating_sub(lo.0), hi.1.saturating_sub(lo.1));
    MaskRegion::empty(lo.0.min(hi.0), lo.1.min(hi.1), w, h)
}

/// [`mask_coverage`] of each candidate mask by `model` at `pose`, from one render over their
/// [`candidates_box`] `all` (the pixels of each mask's box are those a render into that box
/// sets) instead of one per candidate.
fn coverages(
    model: &CadModel,
    pose: &Pose,
    camera: &Camera,
    candidates: &[(usize, &MaskRegion)],
    all: &MaskRegion,
) -> Vec<f32> {
    let mut rendered = all.clone();
    rasterize_silhouette(&model.mesh, pose, camera, &mut rendered);
    candidates
        .iter()
        .map(|(_, m)| match m.count() {
            0 => 0.0,
            n => m.overlap_count(&rendered) as f32 / n as f32,
        })
        .collect()
}

/// For each estimate (`poses` of one object, one estimator, one image), the index into
/// `candidates` of its mask. One candidate: that one. Several: every (estimate, mask) pair is
/// scored by the mask's coverage by the estimate's silhouette (higher first), then by the
/// distance of the projected translation to the mask (nearer first), then by index, and
/// pairs are taken greedily one-to-one; estimates left over when there are more estimates
/// than masks take their best-scored mask. `None` only without candidates.
///
/// Why not the translation alone: under occlusion by another instance of the same object,
/// an instance's projected centre falls inside the occluder's mask, and two estimates swap
/// (measured: 4 of 80 ground-truth poses in the demo dataset). Coverage tells them apart.
pub fn assign_masks(
    model: &CadModel,
    camera: &Camera,
    poses: &[Pose],
    candidates: &[(usize, &MaskRegion)],
) -> Vec<Option<usize>> {
    if candidates.len() <= 1 {
        return vec![(!candidates.is_empty()).then_some(0); poses.len()];
    }
    let all = candidates_box(candidates);
    let mut pairs: Vec<(f32, f32, usize, usize)> = Vec::new();
    for (e, pose) in poses.iter().enumerate() {
        let p = projection(camera, pose.translation);
        let coverage = coverages(model, pose, camera, candidates, &all);
        for (c, ((_, m), coverage)) in candidates.iter().zip(coverage).enumerate() {
            pairs.push((-coverage, distance_to_mask(m, p), e, c));
        }
    }
    pairs.sort_by(|a, b| {
        a.0.total_cmp(&b.0)
            .then(a.1.total_cmp(&b.1))
            .then(a.2.cmp(&b.2))
            .then(a.3.cmp(&b.3))
    });
    let mut out = vec![None; poses.len()];
    let mut taken = vec![false; candidates.len()];
    for &(_, _, e, c) in &pairs {
        if out[e].is_none() && !taken[c] {
            out[e] = Some(c);
            taken[c] = true;
        }
    }
    for &(_, _, e, c) in &pairs {
        if out[e].is_none() {
            out[e] = Some(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_mask_wins_and_empty_masks_lose() {
        let cam = Camera::from_k(
            [100.0, 0.0, 50.0, 0.0, 100.0, 50.0, 0.0, 0.0, 1.0],
            100,
            100,
        );
        let mut a = MaskRegion::empty(10, 10, 5, 5);
        a.set(12, 12);
        let mut b = MaskRegion::empty(60, 60, 5, 5);
        b.set(61, 61);
        let empty = MaskRegion::empty(0, 0, 0, 0);
        // Translation projecting to (60, 60).
        let t = Vec3::new(0.1 * 100.0, 0.1 * 100.0, 100.0);
        let c = [(0, &empty), (1, &a), (2, &b)];
        assert_eq!(match_mask(&cam, t, &c), Some(2));
        assert_eq!(match_mask(&cam, t, &[(0, &empty), (1, &a)]), Some(1));
        assert_eq!(match_mask(&cam, t, &[]), None);
    }

    /// One render over every candidate's box gives each mask the coverage of its own render:
    /// bundled models at random poses against masks of other poses (overlapping, apart, at
    /// the image border, empty).
    #[test]
    fn one_render_gives_every_candidate_its_own_coverage() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models");
        let lib = crate::model::load_models_dir(&dir, &Default::default()).unwrap();
        let cam = Camera::from_k(
            [600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0],
            640,
            480,
        );
        let mut rng = crate::math::Rng::new(5);
        let pose = |rng: &mut crate::math::Rng| {
            let t = Vec3::new(
                rng.f32() * 500.0 - 250.0,
                rng.f32() * 400.0 - 200.0,
                500.0 + rng.f32() * 500.0,
            );
            Pose::new(rng.rotation(), t)
        };
        let (mut compared, mut partial) = (0, 0);
        for model in &lib.models {
            for _ in 0..12 {
                let masks: Vec<MaskRegion> = (0..3)
                    .map(|_| {
                        let mut full = MaskRegion::empty(0, 0, 640, 480);
                        rasterize_silhouette(&model.mesh, &pose(&mut rng), &cam, &mut full);
                        let on: Vec<bool> = (0..480)
                            .flat_map(|v| (0..640).map(move |u| (u, v)))
                            .map(|(u, v)| full.get(u, v))
                            .collect();
                        MaskRegion::from_full(&on, 640, 480)
                    })
                    .chain([MaskRegion::empty(0, 0, 0, 0)])
                    .collect();
                let candidates: Vec<(usize, &MaskRegion)> = masks.iter().enumerate().collect();
                let p = pose(&mut rng);
                let got = coverages(model, &p, &cam, &candidates, &candidates_box(&candidates));
                for ((_, m), got) in candidates.iter().zip(got) {
                    let want = mask_coverage(model, &p, &cam, m);
                    assert_eq!(got.to_bits(), want.to_bits(), "model {}", model.id);
                    compared += 1;
                    partial += (got > 0.0 && got < 1.0) as u32;
                }
            }
        }
        assert!(compared >= 150 && partial > 0, "{compared} {partial}");
    }
}
