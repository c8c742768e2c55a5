//! The WGSL sources: one file per kernel in `shaders/`, shared structs and math in
//! `shaders/shared/`, pulled in by a tiny `#import name` resolver over `include_str!` (as vello's
//! `shader/` + `shader/shared/`). Each shared file is included once per kernel, in first-use
//! order, so imports may nest and repeat.

use crate::error::{Error, Result};

/// Shared modules, importable by name.
const SHARED: &[(&str, &str)] = &[
    ("structs", include_str!("../../shaders/shared/structs.wgsl")),
    ("svd3", include_str!("../../shaders/shared/svd3.wgsl")),
    ("kabsch", include_str!("../../shaders/shared/kabsch.wgsl")),
    ("pose", include_str!("../../shaders/shared/pose.wgsl")),
    ("nn", include_str!("../../shaders/shared/nn.wgsl")),
    (
        "rasterize",
        include_str!("../../shaders/shared/rasterize.wgsl"),
    ),
];

/// Kernel entry files (entry point `main` each).
pub const KERNELS: &[(&str, &str)] = &[
    ("corrector", include_str!("../../shaders/corrector.wgsl")),
    ("nn_batch", include_str!("../../shaders/nn_batch.wgsl")),
    (
        "certificate_3d",
        include_str!("../../shaders/certificate_3d.wgsl"),
    ),
    ("raster", include_str!("../../shaders/raster.wgsl")),
    (
        "depth_certificate",
        include_str!("../../shaders/depth_certificate.wgsl"),
    ),
    ("loss_terms", include_str!("../../shaders/loss_terms.wgsl")),
];

fn resolve_into(name: &str, src: &str, done: &mut Vec<String>, out: &mut String) -> Result<()> {
    for line in src.lines() {
        if let Some(import) = line.trim().strip_prefix("#import ") {
            let import = import.trim();
            if done.iter().any(|d| d == import) {
                continue;
            }
            let (_, shared) =
                SHARED
                    .iter()
                    .find(|(n, _)| *n == import)
                    .ok_or_else(|| Error::Shader {
                        name: name.to_string(),
                        message: format!("unknown #import {import}"),
                    })?;
            done.push(import.to_string());
            resolve_into(import, shared, done, out)?;
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    Ok(())
}

/// The full source of kernel `name` with its imports resolved.
pub fn kernel_source(name: &str) -> Result<String> {
    let (_, src) = KERNELS
        .iter()
        .find(|(n, _)| *n == name)
        .ok_or_else(|| Error::Shader {
            name: name.to_string(),
            message: "no such kernel".into(),
        })?;
    let mut out = String::new();
    resolve_into(name, src, &mut Vec::new(), &mut out)?;
    Ok(out)
}

/// Parses and validates `source` with naga (all validation flags), rendering errors with the
/// kernel's name and naga's message.
pub fn validate(name: &str, source: &str) -> Result<()> {
    let module = naga::front::wgsl::parse_str(source).map_err(|e| Error::Shader {
        name: name.to_string(),
        message: e.emit_to_string(source),
    })?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default(),
    )
    .validate(&module)
    .map_err(|e| Error::Shader {
        name: name.to_string(),
        message: e.emit_to_string(source),
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kernel_parses_and_validates() {
        for (name, _) in KERNELS {
            let src = kernel_source(name).unwrap();
            if let Err(e) = validate(name, &src) {
                panic!("{e}");
            }
        }
    }

    #[test]
    fn imports_are_included_once() {
        let src = kernel_source("corrector").unwrap();
        assert_eq!(src.matches("struct ModelDesc").count(), 1);
        assert!(!src.contains("#import"));
        assert!(validate("bad", "fn main( {").is_err());
    }
}
