//! Triangle meshes in the model frame (mm): validation, area-weighted surface sampling and the
//! BOP diameter.

use glam::Vec3;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::math::Rng;

/// An indexed triangle mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// Checks the mesh is usable: at least one triangle, finite vertices, indices in range.
    /// `what` names the source (usually the file).
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.vertices.is_empty() {
            return Err(Error::invalid(what, "vertex", "the mesh has no vertices"));
        }
        if self.triangles.is_empty() {
            return Err(Error::invalid(what, "face", "the mesh has no triangles"));
        }
        if let Some(i) = self.vertices.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                what,
                format!("vertex {i}"),
                "coordinate is NaN or infinite",
            ));
        }
        let n = self.vertices.len() as u32;
        if let Some(i) = self
            .triangles
            .iter()
            .position(|t| t.iter().any(|&k| k >= n))
        {
            return Err(Error::invalid(
                what,
                format!("face {i}"),
                format!("vertex index out of range (mesh has {n} vertices)"),
            ));
        }
        Ok(())
    }

    /// The corners of triangle `i`.
    #[inline]
    pub fn triangle(&self, i: usize) -> [Vec3; 3] {
        let [a, b, c] = self.triangles[i];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Total surface area (mm²).
    pub fn area(&self) -> f32 {
        (0..self.triangles.len())
            .map(|i| triangle_area(self.triangle(i)))
            .sum()
    }

    /// The maximum distance between two vertices (the BOP definition of the diameter).
    pub fn vertex_diameter(&self) -> f32 {
        let v = &self.vertices;
        (0..v.len())
            .into_par_iter()
            .map(|i| {
                let mut best = 0.0f32;
                for j in i + 1..v.len() {
                    best = best.max(v[i].distance_squared(v[j]));
                }
                best
            })
            .reduce(|| 0.0, f32::max)
            .sqrt()
    }

    /// `m` points on the surface, area-weighted, from `seed`: the dense samples C.
    pub fn sample_surface(&self, m: usize, seed: u64) -> Vec<Vec3> {
        self.sample_surface_faces(m, seed)
            .into_iter()
            .map(|(p, _)| p)
            .collect()
    }

    /// [`Mesh::sample_surface`]'s points with the index of the triangle each lies on.
    pub fn sample_surface_faces(&self, m: usize, seed: u64) -> Vec<(Vec3, usize)> {
        let mut cdf = Vec::with_capacity(self.triangles.len());
        let mut total = 0.0f64;
        for i in 0..self.triangles.len() {
            total += triangle_area(self.triangle(i)) as f64;
            cdf.push(total);
        }
        let mut rng = Rng::new(seed);
        (0..m)
            .map(|_| {
                let target = rng.f64() * total;
                let i = cdf.partition_point(|&c| c <= target).min(cdf.len() - 1);
                let [a, b, c] = self.triangle(i);
                let (mut r1, mut r2) = (rng.f32(), rng.f32());
                if r1 + r2 > 1.0 {
                    r1 = 1.0 - r1;
                    r2 = 1.0 - r2;
                }
                (a + (b - a) * r1 + (c - a) * r2, i)
            })
            .collect()
    }

    /// The unit normal of triangle `i` (zero for a degenerate one).
    pub fn triangle_normal(&self, i: usize) -> Vec3 {
        let [a, b, c] = self.triangle(i);
        (b - a).cross(c - a).normalize_or_zero()
    }

    /// Axis-aligned bounds `(min, max)` of the vertices.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.vertices.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), v| (lo.min(*v), hi.max(*v)),
        )
    }
}

/// Area of a triangle.
#[inline]
pub fn triangle_area([a, b, c]: [Vec3; 3]) -> f32 {
    0.5 * (b - a).cross(c - a).length()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_square() -> Mesh {
        Mesh {
            vertices: vec![Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        }
    }

    #[test]
    fn samples_lie_on_the_surface_and_are_seeded() {
        let m = unit_square();
        let s = m.sample_surface(500, 3);
        assert_eq!(s, m.sample_surface(500, 3));
        assert!(s
            .iter()
            .all(|p| p.z == 0.0 && (0.0..=1.0).contains(&p.x) && (0.0..=1.0).contains(&p.y)));
        // Area weighting: both halves of the square get about half the samples.
        let below = s.iter().filter(|p| p.y < p.x).count();
        assert!((200..300).contains(&below), "{below}");
        assert!((m.vertex_diameter() - 2f32.sqrt()).abs() < 1e-6);
        assert!((m.area() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn rejects_bad_meshes() {
        let mut m = unit_square();
        m.triangles.clear();
        assert!(m
            .validate("a.ply")
            .unwrap_err()
            .to_string()
            .contains("no triangles"));
        let mut m = unit_square();
        m.vertices[1].y = f32::NAN;
        assert!(m
            .validate("a.ply")
            .unwrap_err()
            .to_string()
            .contains("vertex 1"));
        let mut m = unit_square();
        m.triangles[1][2] = 9;
        assert!(m
            .validate("a.ply")
            .unwrap_err()
            .to_string()
            .contains("face 1"));
    }
}
