//! PLY mesh input (ASCII, binary little- and big-endian) through `ply-rs-bw`, as BOP ships its
//! models. Polygons are fan-triangulated; extra vertex properties (normals, colours) are ignored.

use std::path::Path;

use glam::Vec3;
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{DefaultElement, Property};

use super::mesh::Mesh;
use crate::error::{Error, Result};

fn scalar(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(x) => x as f64,
        Property::UChar(x) => x as f64,
        Property::Short(x) => x as f64,
        Property::UShort(x) => x as f64,
        Property::Int(x) => x as f64,
        Property::UInt(x) => x as f64,
        Property::Float(x) => x as f64,
        Property::Double(x) => x,
        _ => return None,
    })
}

fn index_list(p: &Property) -> Option<Vec<i64>> {
    Some(match p {
        Property::ListChar(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUChar(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListShort(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUShort(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListInt(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUInt(v) => v.iter().map(|&x| x as i64).collect(),
        _ => return None,
    })
}

/// Reads a PLY mesh. Errors name the file and the element/property at fault.
pub fn read_ply(path: &Path) -> Result<Mesh> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut reader = std::io::BufReader::new(file);
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut reader)
        .map_err(|e| Error::parse(path, "payload", format!("not a readable PLY file ({e})")))?;
    let vertices = ply
        .payload
        .get("vertex")
        .ok_or_else(|| Error::parse(path, "element vertex", "missing"))?;
    let mut mesh = Mesh::default();
    for (i, v) in vertices.iter().enumerate() {
        let mut c = [0.0f32; 3];
        for (k, name) in ["x", "y", "z"].iter().enumerate() {
            c[k] = v.get(*name).and_then(scalar).ok_or_else(|| {
                Error::parse(
                    path,
                    format!("vertex {i} property {name}"),
                    "missing or not a number",
                )
            })? as f32;
        }
        mesh.vertices.push(Vec3::from_array(c));
    }
    let faces = ply.payload.get("face").map(|f| f.as_slice()).unwrap_or(&[]);
    for (i, f) in faces.iter().enumerate() {
        let list = f
            .get("vertex_indices")
            .or_else(|| f.get("vertex_index"))
            .and_then(index_list)
            .ok_or_else(|| {
                Error::parse(
                    path,
                    format!("face {i} property vertex_indices"),
                    "missing or not a list",
                )
            })?;
        if list.len() < 3 {
            return Err(Error::parse(
                path,
                format!("face {i}"),
                "fewer than 3 vertices",
            ));
        }
        if list.iter().any(|&k| k < 0 || k >= vertices.len() as i64) {
            return Err(Error::parse(
                path,
                format!("face {i} property vertex_indices"),
                format!(
                    "index out of range (the file has {} vertices)",
                    vertices.len()
                ),
            ));
        }
        for k in 1..list.len() - 1 {
            mesh.triangles
                .push([list[0] as u32, list[k] as u32, list[k + 1] as u32]);
        }
    }
    mesh.validate(&path.display().to_string())?;
    Ok(mesh)
}

/// Writes `mesh` as a binary little-endian PLY (the layout BOP uses), via a temporary file.
pub fn write_ply(path: &Path, mesh: &Mesh) -> Result<()> {
    let mut out = Vec::new();
    out.extend_from_slice(
        format!(
            "ply\nformat binary_little_endian 1.0\ncomment certipose\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
            mesh.vertices.len(),
            mesh.triangles.len()
        )
        .as_bytes(),
    );
    for v in &mesh.vertices {
        for c in v.to_array() {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    for t in &mesh.triangles {
        out.push(3);
        for k in t {
            out.extend_from_slice(&(*k as i32).to_le_bytes());
        }
    }
    crate::io::write_atomic(path, &out)
}
