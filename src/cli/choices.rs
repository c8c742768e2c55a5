//! The command line's values of the library's enums: clap parses them through their `FromStr`
//! and `--help` lists their names with a line each, so no library type derives clap's traits.

use std::str::FromStr;

use certipose::backend::BackendKind;
use certipose::certificate::CertificateKind;
use certipose::corrector::Method;
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};

/// A parser accepting exactly the names of `values` (with their help lines) as `T`.
fn choice<T>(values: &[(&'static str, &'static str)]) -> impl TypedValueParser<Value = T>
where
    T: FromStr + Clone + Send + Sync + 'static,
{
    let names: Vec<PossibleValue> = values
        .iter()
        .map(|(name, help)| PossibleValue::new(*name).help(*help))
        .collect();
    // The parser admits only these names, and each parses (`names_parse` in the tests).
    PossibleValuesParser::new(names).map(|s| match s.parse::<T>() {
        Ok(v) => v,
        Err(_) => unreachable!("{s:?} is one of the listed names"),
    })
}

pub fn backend() -> impl TypedValueParser<Value = BackendKind> {
    choice(&BACKENDS)
}

pub fn certificate() -> impl TypedValueParser<Value = CertificateKind> {
    choice(&CERTIFICATES)
}

pub fn method() -> impl TypedValueParser<Value = Method> {
    choice(&METHODS)
}

const BACKENDS: [(&str, &str); 2] = [
    ("gpu", "the GPU (wgpu: Vulkan, Metal, DX12)"),
    ("cpu", "the CPU twins of the kernels"),
];

const CERTIFICATES: [(&str, &str); 2] = [
    ("paper", "the paper's 3D certificate and 2D certificate"),
    (
        "depth",
        "beyond the paper: rendered against observed depth, robust to mask errors",
    ),
];

const METHODS: [(&str, &str); 5] = [
    ("robust", "Robust (TLS) corrector"),
    ("nonrobust", "Non-robust corrector (ρ = z², C3PO)"),
    ("naive", "Kabsch of the detected keypoints, no correction"),
    ("icp", "Naive followed by point-to-point ICP"),
    (
        "multistart",
        "beyond the paper: the robust corrector from 13 starts, the best refined; depth-checked with a depth image",
    ),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_cover_every_variant() {
        for (name, _) in BACKENDS {
            assert_eq!(name.parse::<BackendKind>().unwrap().name(), name);
        }
        for (name, _) in CERTIFICATES {
            assert_eq!(name.parse::<CertificateKind>().unwrap().name(), name);
        }
        for (name, _) in METHODS {
            assert_eq!(name.parse::<Method>().unwrap().name(), name);
        }
        assert_eq!(METHODS.len(), Method::ALL.len());
        assert_eq!(BACKENDS.len(), BackendKind::ALL.len());
        assert_eq!(CERTIFICATES.len(), CertificateKind::ALL.len());
    }
}
