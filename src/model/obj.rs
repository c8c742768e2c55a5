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
    check_face_indices(path, bytes)?;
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

/// What each part of a face index (`v/vt/vn`) refers to.
const INDEXED: [&str; 3] = ["vertex", "texture coordinate", "normal"];

/// Rejects face and line indices that refer to no element, before tobj sees them: tobj turns
/// a relative index past the start (`-5` after 3 normals) into a huge unsigned one and then
/// overflows multiplying it (a panic where overflow checks are on, a wrapped index where they
/// are not). Texture and normal indices are checked only when the file has any, as tobj
/// ignores them otherwise; index 0 is left to tobj (it means "missing" there). Only the lines
/// before the first one that is not UTF-8 are read, as tobj stops there (after exporting the
/// groups before it).
fn check_face_indices(path: &Path, bytes: &[u8]) -> Result<()> {
    let lines = || {
        bytes
            .split(|&b| b == b'\n')
            .map_while(|l| std::str::from_utf8(l).ok())
    };
    let kind = |w: Option<&str>| match w {
        Some("v") => Some(0),
        Some("vt") => Some(1),
        Some("vn") => Some(2),
        _ => None,
    };
    let mut total = [0usize; 3];
    for line in lines() {
        if let Some(k) = kind(line.split_whitespace().next()) {
            total[k] += 1;
        }
    }
    let mut seen = [0usize; 3];
    for (n, line) in lines().enumerate() {
        let mut words = line.split_whitespace();
        let first = words.next();
        if let Some(k) = kind(first) {
            seen[k] += 1;
            continue;
        }
        if !matches!(first, Some("f" | "l")) {
            continue;
        }
        for word in words {
            for (k, part) in word.split('/').enumerate().take(3) {
                let Ok(x) = part.parse::<i64>() else {
                    continue; // empty or not a number: tobj's own error
                };
                let fits = if x < 0 {
                    x.unsigned_abs() <= seen[k] as u64
                } else {
                    x as u64 <= total[k] as u64
                };
                if total[k] > 0 && !fits {
                    return Err(Error::parse(
                        path,
                        format!("line {}", n + 1),
                        format!(
                            "index {x} refers to no {} ({} before this line, {} in the file)",
                            INDEXED[k], seen[k], total[k]
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}
