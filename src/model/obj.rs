//! Wavefront OBJ mesh input through `tobj` (all shapes merged, faces triangulated).

use std::path::Path;

use glam::Vec3;

use super::mesh::Mesh;
use crate::error::{Error, Result};

/// Reads an OBJ mesh; every object/group in the file becomes part of one mesh.
pub fn read_obj(path: &Path) -> Result<Mesh> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj(path, &opts).map_err(|e| match e {
        tobj::LoadError::OpenFileFailed => Error::io(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, "cannot open"),
        ),
        other => Error::parse(path, "geometry", other.to_string()),
    })?;
    let mut mesh = Mesh::default();
    for m in models {
        let base = mesh.vertices.len() as u32;
        mesh.vertices.extend(
            m.mesh
                .positions
                .chunks_exact(3)
                .map(|p| Vec3::new(p[0], p[1], p[2])),
        );
        mesh.triangles.extend(
            m.mesh
                .indices
                .chunks_exact(3)
                .map(|t| [base + t[0], base + t[1], base + t[2]]),
        );
    }
    mesh.validate(&path.display().to_string())?;
    Ok(mesh)
}
