//! Matching an estimate to a mask (DESIGN §11): among the masks of instances with the
//! estimate's obj_id in its image, the one nearest the projection of the estimate's
//! translation — distance 0 inside a mask, else the distance to its nearest pixel; ties go to
//! the lower instance index. Empty masks are only chosen when no other candidate exists.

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
    let p = if translation.z > 0.0 {
        camera.project(translation)
    } else {
        glam::Vec2::new(camera.cx, camera.cy)
    };
    let mut best: Option<(f32, usize)> = None;
    for (i, (_, mask)) in candidates.iter().enumerate() {
        let d = distance_to_mask(mask, p);
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, i));
        }
    }
    best.map(|(_, i)| i)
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
}
