//! PLY mesh input (ASCII, binary little- and big-endian) through `ply-rs-bw`, as BOP ships its
//! models. Polygons are fan-triangulated; extra vertex properties (normals, colours) are ignored.

use std::io::Cursor;
use std::path::Path;

use glam::Vec3;
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    DefaultElement, ElementDef, Encoding, Header, Payload, Property, PropertyType, ScalarType,
};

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
    parse_ply(path, &crate::io::read(path)?)
}

/// Parses the PLY file content `bytes`; `path` only names the file in errors. The header's
/// element counts are checked against the bytes that follow it before any element is read,
/// so a header claiming 10¹² vertices is a one-line error, not an allocation.
pub fn parse_ply(path: &Path, bytes: &[u8]) -> Result<Mesh> {
    let parser = Parser::<DefaultElement>::new();
    let unreadable = |e: ply_rs_bw::parser::ParseError| {
        Error::parse(
            path,
            "payload",
            format!("not a readable PLY file ({})", one_line(&e.to_string())),
        )
    };
    let mut reader = Reader::new(Cursor::new(bytes));
    let header = parser.read_header(&mut reader).map_err(unreadable)?;
    let body = bytes.len() - reader.get_ref().position() as usize;
    check_counts(path, &header, body)?;
    let payload = parser
        .read_payload(&mut reader, &header)
        .map_err(unreadable)?;
    mesh_from_payload(path, &payload)
}

/// The fewest bytes one element of `element` takes: binary, its scalars' and list counts'
/// sizes (a list may be empty); ASCII, one digit and one separator per property, or one line
/// break for an element without properties.
fn min_element_bytes(element: &ElementDef, encoding: Encoding) -> u64 {
    let size = |t: &ScalarType| match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    };
    let properties = element.properties.values();
    match encoding {
        Encoding::Ascii => (2 * properties.len() as u64).max(1),
        Encoding::BinaryLittleEndian | Encoding::BinaryBigEndian => properties
            .map(|p| match &p.data_type {
                PropertyType::Scalar(t) | PropertyType::List(t, _) => size(t),
            })
            .sum(),
    }
}

/// Rejects a header whose element counts cannot fit in the `body` bytes after it.
fn check_counts(path: &Path, header: &Header, body: usize) -> Result<()> {
    // An ASCII file's last line may lack its line break.
    let available = body as u128 + u128::from(header.encoding == Encoding::Ascii);
    let mut needed: u128 = 0;
    for (name, element) in &header.elements {
        let field = format!("element {name}");
        let min = min_element_bytes(element, header.encoding);
        if min == 0 && element.count > 0 {
            return Err(Error::parse(
                path,
                field,
                format!(
                    "count {} with no properties (binary elements must have some)",
                    element.count
                ),
            ));
        }
        needed = needed.saturating_add(element.count as u128 * min as u128);
        if needed > available {
            return Err(Error::parse(
                path,
                field,
                format!(
                    "count {} is more than the file can hold ({needed} bytes needed after the header, {body} present)",
                    element.count
                ),
            ));
        }
    }
    Ok(())
}

/// `message` on one line and at most 200 characters: ply-rs-bw's messages quote the offending
/// line (any bytes) over several lines.
fn one_line(message: &str) -> String {
    let flat: Vec<&str> = message
        .split(|c: char| c.is_whitespace() || c.is_control())
        .filter(|w| !w.is_empty())
        .collect();
    let flat = flat.join(" ");
    match flat.char_indices().nth(200) {
        Some((cut, _)) => format!("{}…", &flat[..cut]),
        None => flat,
    }
}

/// The mesh in a parsed payload: vertex x, y, z and fan-triangulated faces.
fn mesh_from_payload(path: &Path, payload: &Payload<DefaultElement>) -> Result<Mesh> {
    let vertices = payload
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
    let faces = payload.get("face").map(|f| f.as_slice()).unwrap_or(&[]);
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
