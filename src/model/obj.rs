//! Wavefront OBJ mesh input through `tobj` (all shapes merged, faces triangulated).

use std::path::Path;

use glam::Vec3;

use super::mesh::Mesh;
use crate::error::{Error, Result};

/// Reads an OBJ mesh; every object/group in the file becomes part of one mesh.
pub fn read_obj(path: &Path) -> Result<Mesh> {
    parse_obj(path, &crate::io::read(path)?)
}

/// Parses the OBJ text `bytes` of the file `path` (named in errors). Materials (`mtllib`) are
/// not read: certipose uses the geometry alone.
pub fn parse_obj(path: &Path, bytes: &[u8]) -> Result<Mesh> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj_buf(&mut std::io::BufReader::new(bytes), &opts, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| Error::parse(path, "geometry", e.to_string()))?;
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
