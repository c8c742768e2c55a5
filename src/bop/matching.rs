//! Matching an estimate to a mask (DESIGN §11): among the masks of instances with the
//! estimate's obj_id in its image, the one nearest the projection of the estimate's
//! translation — distance 0 inside a mask, else the distance to its nearest pixel; ties go to
//! the lower instance index. Empty masks are only chosen when no other candidate exists.
//!
//! [`assign_masks`] does this for all estimates of one estimator and one object in an image
//! at once, one-to-one while masks last: pairs are taken in order of distance, so two
//! estimates of a duplicated object do not both land on the same instance when the
//! projection of one falls nearer the other's mask (e.g. under occlusion).

use glam::Vec3;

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

/// For each translation, the index into `candidates` of its mask: greedy one-to-one by
/// distance (ties: lower estimate, then lower candidate), then — for estimates left over when
/// there are more estimates than masks — the nearest mask. `None` only without candidates.
pub fn assign_masks(
    camera: &Camera,
    translations: &[Vec3],
    candidates: &[(usize, &MaskRegion)],
) -> Vec<Option<usize>> {
    if candidates.len() <= 1 {
        return vec![(!candidates.is_empty()).then_some(0); translations.len()];
    }
    let dist: Vec<Vec<f32>> = translations
        .iter()
        .map(|t| {
            let p = projection(camera, *t);
            candidates
                .iter()
                .map(|(_, m)| distance_to_mask(m, p))
                .collect()
        })
        .collect();
    let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
    for (e, row) in dist.iter().enumerate() {
        for (c, d) in row.iter().enumerate() {
            pairs.push((*d, e, c));
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut out = vec![None; translations.len()];
    let mut taken = vec![false; candidates.len()];
    for (d, e, c) in pairs {
        if out[e].is_none() && !taken[c] && d.is_finite() {
            out[e] = Some(c);
            taken[c] = true;
        }
    }
    for (e, o) in out.iter_mut().enumerate() {
        if o.is_none() {
            *o = match_mask(camera, translations[e], candidates);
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
        // Both translations are nearest b; the nearer one gets it, the other gets a.
        let t2 = Vec3::new(0.09 * 100.0, 0.09 * 100.0, 100.0);
        let c = [(0, &a), (1, &b)];
        assert_eq!(assign_masks(&cam, &[t2, t], &c), vec![Some(0), Some(1)]);
        // More estimates than masks: the extra one takes its nearest.
        assert_eq!(
            assign_masks(&cam, &[t2, t, t], &c),
            vec![Some(0), Some(1), Some(1)]
        );
    }
}
