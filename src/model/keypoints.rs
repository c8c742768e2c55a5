//! Semantic keypoints `b` of a CAD model: read from `obj_XXXXXX.keypoints.json`, or chosen by
//! farthest-point sampling over the mesh vertices (docs/ARCHITECTURE.md §2).

use std::path::Path;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Number of keypoints chosen when a model has no keypoints file.
pub const DEFAULT_KEYPOINTS: usize = 12;

/// `{"keypoints": [[x, y, z], ...]}` in mm, model frame.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct KeypointsFile {
    pub keypoints: Vec<[f32; 3]>,
}

/// Reads a keypoints file; at least 3 finite keypoints are required.
pub fn read_keypoints(path: &Path) -> Result<Vec<Vec3>> {
    parse_keypoints(path, &crate::io::read(path)?)
}

/// Parses keypoints file content `bytes` (as [`read_keypoints`]); `path` names it in errors.
pub fn parse_keypoints(path: &Path, bytes: &[u8]) -> Result<Vec<Vec3>> {
    let file: KeypointsFile = crate::io::parse_json(path, bytes)?;
    if file.keypoints.len() < 3 {
        return Err(Error::parse(
            path,
            "keypoints",
            format!("need at least 3, found {}", file.keypoints.len()),
        ));
    }
    let kp: Vec<Vec3> = file
        .keypoints
        .iter()
        .map(|k| Vec3::from_array(*k))
        .collect();
    if let Some(i) = kp.iter().position(|k| !k.is_finite()) {
        return Err(Error::parse(path, format!("keypoints[{i}]"), "not finite"));
    }
    Ok(kp)
}

/// Writes a keypoints file atomically.
pub fn write_keypoints(path: &Path, keypoints: &[Vec3]) -> Result<()> {
    let file = KeypointsFile {
        keypoints: keypoints.iter().map(|k| k.to_array()).collect(),
    };
    crate::io::write_atomic(
        path,
        serde_json::to_string_pretty(&file)
            .expect("serialisable")
            .as_bytes(),
    )
}

/// Farthest-point sampling of `n` vertices: start at the vertex with the largest x (lowest
/// index on ties), then repeatedly take the vertex farthest from those chosen (lowest index on
/// ties). Deterministic; fewer than `n` vertices gives them all.
pub fn farthest_point_keypoints(vertices: &[Vec3], n: usize) -> Vec<Vec3> {
    if vertices.is_empty() {
        return Vec::new();
    }
    let mut first = 0;
    for (i, v) in vertices.iter().enumerate() {
        if v.x > vertices[first].x {
            first = i;
        }
    }
    let mut chosen = vec![vertices[first]];
    let mut dist: Vec<f32> = vertices
        .iter()
        .map(|v| v.distance_squared(vertices[first]))
        .collect();
    while chosen.len() < n.min(vertices.len()) {
        let mut far = 0;
        for (i, d) in dist.iter().enumerate() {
            if *d > dist[far] {
                far = i;
            }
        }
        let p = vertices[far];
        chosen.push(p);
        for (d, v) in dist.iter_mut().zip(vertices) {
            *d = d.min(v.distance_squared(p));
        }
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fps_starts_at_largest_x_and_spreads() {
        let v = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(2.0, 1.0, 0.0),
            Vec3::new(-3.0, 0.0, 0.0),
            Vec3::new(0.1, 0.0, 0.0),
        ];
        let k = farthest_point_keypoints(&v, 3);
        // Largest x is 2.0 at indices 1 and 2: lowest index wins; then the farthest is −3; then
        // (2,1,0) at distance 1 from the first beats 0 (at 2 from the first, 3 from −3)? No: the
        // distance to the chosen *set* is min(2, 3) = 2 for the origin versus 1 for (2,1,0).
        assert_eq!(k, vec![v[1], v[3], v[0]]);
    }
}
