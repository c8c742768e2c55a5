//! Per-object corrector and certificate parameters from a JSON config file:
//!
//! ```json
//! { "default": { "corrector": { "max_iterations": 200 }, "certificate": { "eps_3d": 0.03 } },
//!   "objects": { "3": { "certificate": { "tau_2d": 0.8 } } },
//!   "multistart": { "angles_deg": [40] },
//!   "icp": { "max_correspondence": 0.3, "estimation": "point_to_plane" } }
//! ```
//!
//! `multistart` sets the stages of `--method multistart` (one set for all objects; the
//! objects' corrector κ and θ still apply); `icp` sets `--method icp` (max_correspondence as a
//! fraction of D, iterations, estimation `point_to_point` | `point_to_plane`).
//!
//! Every key is optional. An object's values override `default`, which overrides the built-in
//! defaults (the authors' code, docs/ARCHITECTURE.md §5–6). Unknown keys and unknown obj_ids are errors, so
//! a typo never silently falls back to a default. The corrector's `robust` flag is set by
//! `--method` (robust / nonrobust), whatever the file says.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde_json::{Map, Value};

use crate::certificate::CertificateParams;
use crate::corrector::{CorrectorParams, IcpParams};
use crate::error::{Error, Result};
use crate::model::ModelLibrary;
use crate::multistart::MultistartParams;

#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Section {
    #[serde(default)]
    corrector: Map<String, Value>,
    #[serde(default)]
    certificate: Map<String, Value>,
}

#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    default: Section,
    #[serde(default)]
    objects: BTreeMap<String, Section>,
    #[serde(default)]
    multistart: Map<String, Value>,
    #[serde(default)]
    icp: Map<String, Value>,
}

/// A parsed config (empty: built-in defaults for every object).
#[derive(Clone, Debug, Default)]
pub struct ParamsConfig {
    path: Option<PathBuf>,
    file: File,
}

fn overlay<T: serde::Serialize + serde::de::DeserializeOwned>(
    path: &Path,
    field: &str,
    base: T,
    layers: &[&Map<String, Value>],
) -> Result<T> {
    let Value::Object(mut obj) = serde_json::to_value(base).expect("serialisable") else {
        unreachable!("parameters serialize to objects")
    };
    let base = obj.clone();
    for layer in layers {
        for (k, v) in *layer {
            if !obj.contains_key(k) {
                let known: Vec<&String> = obj.keys().collect();
                return Err(Error::parse(
                    path,
                    format!("{field}.{k}"),
                    format!("unknown parameter (known: {known:?})"),
                ));
            }
            obj.insert(k.clone(), v.clone());
        }
    }
    serde_json::from_value(Value::Object(obj)).map_err(|e| {
        // serde names the type, not the field: find the key that fails alone.
        let culprit = layers.iter().flat_map(|l| l.iter()).find(|(k, v)| {
            let mut one = base.clone();
            one.insert((*k).clone(), (*v).clone());
            serde_json::from_value::<T>(Value::Object(one)).is_err()
        });
        match culprit {
            Some((k, v)) => Error::parse(path, format!("{field}.{k}"), format!("{v}: {e}")),
            None => Error::parse(path, field, e.to_string()),
        }
    })
}

/// The `keys` that `why` gives a reason to ignore, and the first reason (`None`: none).
fn ignored(
    keys: Vec<String>,
    why: impl Fn(&str) -> Option<&'static str>,
) -> Option<(Vec<String>, &'static str)> {
    let reason = keys.iter().find_map(|k| why(k))?;
    Some((
        keys.into_iter().filter(|k| why(k).is_some()).collect(),
        reason,
    ))
}

impl ParamsConfig {
    /// Reads a config file.
    pub fn load(path: &Path) -> Result<Self> {
        Self::parse(path, &crate::io::read(path)?)
    }

    /// Parses the JSON text `bytes` of the config file `path` (named in errors).
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<Self> {
        Ok(ParamsConfig {
            path: Some(path.to_path_buf()),
            file: crate::io::parse_json(path, bytes)?,
        })
    }

    /// The keys of `part` (the corrector or certificate map of a section) the file sets
    /// anywhere (`default` and every object), sorted.
    fn keys_of(&self, part: impl Fn(&Section) -> &Map<String, Value>) -> Vec<String> {
        let sections = std::iter::once(&self.file.default).chain(self.file.objects.values());
        let mut keys: Vec<String> = sections.flat_map(|s| part(s).keys().cloned()).collect();
        keys.sort();
        keys.dedup();
        keys
    }

    /// The corrector keys the file sets anywhere (`default` and every object), sorted.
    pub fn corrector_keys(&self) -> Vec<String> {
        self.keys_of(|s| &s.corrector)
    }

    /// The certificate keys of the file that certificate `kind` ignores
    /// ([`crate::certificate::CertificateKind::ignores`]), with the reason.
    pub fn unused_by_certificate(
        &self,
        kind: crate::certificate::CertificateKind,
        depth_check: bool,
    ) -> Option<(Vec<String>, &'static str)> {
        ignored(self.keys_of(|s| &s.certificate), |k| {
            kind.ignores(k, depth_check)
        })
    }

    /// The certificate kind the file's `default` section sets (the paper's when unset or
    /// unreadable; `resolve` reports a bad value).
    pub fn default_kind(&self) -> crate::certificate::CertificateKind {
        self.file
            .default
            .certificate
            .get("kind")
            .and_then(|v| serde_json::from_value(v.clone()).ok())
            .unwrap_or_default()
    }

    /// The corrector keys of the file that `method` ignores
    /// ([`crate::corrector::Method::ignores`]), with the reason: a config shared by runs of
    /// several methods stays valid, and the run says what it ignored.
    pub fn unused_by(
        &self,
        method: crate::corrector::Method,
    ) -> Option<(Vec<String>, &'static str)> {
        ignored(self.corrector_keys(), |k| method.ignores(k))
    }

    /// The multi-start corrector's settings (built-in defaults overlaid with `multistart`).
    pub fn multistart(&self) -> Result<MultistartParams> {
        let path = self
            .path
            .clone()
            .unwrap_or_else(|| PathBuf::from("<config>"));
        let p: MultistartParams = overlay(
            &path,
            "multistart",
            MultistartParams::default(),
            &[&self.file.multistart],
        )?;
        p.validate(&format!("{}: multistart", path.display()))?;
        Ok(p)
    }

    /// The ICP baseline's settings (built-in defaults overlaid with `icp`).
    pub fn icp(&self) -> Result<IcpParams> {
        let path = self
            .path
            .clone()
            .unwrap_or_else(|| PathBuf::from("<config>"));
        let p: IcpParams = overlay(&path, "icp", IcpParams::default(), &[&self.file.icp])?;
        p.validate(&format!("{}: icp", path.display()))?;
        Ok(p)
    }

    /// Parameters per model of `library` (same indices).
    pub fn resolve(
        &self,
        library: &ModelLibrary,
    ) -> Result<(Vec<CorrectorParams>, Vec<CertificateParams>)> {
        let path = self
            .path
            .clone()
            .unwrap_or_else(|| PathBuf::from("<config>"));
        for key in self.file.objects.keys() {
            let known = key.parse::<u32>().ok().and_then(|id| library.index_of(id));
            if known.is_none() {
                return Err(Error::parse(
                    &path,
                    format!("objects.{key}"),
                    "unknown obj_id (not in the models folder)",
                ));
            }
        }
        let empty = Section::default();
        let mut corr = Vec::new();
        let mut cert = Vec::new();
        for m in &library.models {
            let obj = self.file.objects.get(&m.id.to_string()).unwrap_or(&empty);
            let d = &self.file.default;
            let what = format!("{}: objects.{}", path.display(), m.id);
            let c: CorrectorParams = overlay(
                &path,
                &format!("objects.{}.corrector", m.id),
                CorrectorParams::default(),
                &[&d.corrector, &obj.corrector],
            )?;
            c.validate(&format!("{what}.corrector"))?;
            corr.push(c);
            let e: CertificateParams = overlay(
                &path,
                &format!("objects.{}.certificate", m.id),
                CertificateParams::default(),
                &[&d.certificate, &obj.certificate],
            )?;
            e.validate(&format!("{what}.certificate"))?;
            cert.push(e);
        }
        Ok((corr, cert))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn library() -> ModelLibrary {
        crate::model::load_models_dir(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models"),
            &crate::model::CadModelOptions::default(),
        )
        .unwrap()
    }

    #[test]
    fn out_of_range_parameters_are_errors_naming_the_field() {
        let lib = library();
        let c = config(r#"{"objects": {"3": {"corrector": {"lr": -0.1}}}}"#);
        let err = c.resolve(&lib).unwrap_err().to_string();
        assert!(
            err.contains("params.json")
                && err.contains("objects.3.corrector")
                && err.contains("lr"),
            "{err}"
        );
        let c = config(r#"{"default": {"certificate": {"p_3d": 1.5}}}"#);
        let err = c.resolve(&lib).unwrap_err().to_string();
        assert!(err.contains("certificate") && err.contains("p_3d"), "{err}");
    }

    fn config(text: &str) -> ParamsConfig {
        ParamsConfig {
            path: Some(PathBuf::from("params.json")),
            file: serde_json::from_str(text).unwrap(),
        }
    }

    #[test]
    fn objects_override_default_which_overrides_built_ins() {
        let lib = library();
        let c = config(
            r#"{"default": {"corrector": {"max_iterations": 7}, "certificate": {"eps_3d": 0.05}},
                "objects": {"3": {"corrector": {"max_iterations": 9, "stop": "relative"}}}}"#,
        );
        let (corr, cert) = c.resolve(&lib).unwrap();
        let mug = lib.index_of(3).unwrap();
        let can = lib.index_of(1).unwrap();
        assert_eq!(corr[can].max_iterations, 7);
        assert_eq!(corr[mug].max_iterations, 9);
        assert_eq!(corr[mug].stop, crate::corrector::StopRule::Relative);
        assert_eq!(corr[can].kappa, CorrectorParams::default().kappa);
        assert!(cert.iter().all(|c| c.eps_3d == 0.05 && c.p_3d == 0.9));
    }

    #[test]
    fn unknown_keys_and_objects_are_errors() {
        let lib = library();
        let e = config(r#"{"default": {"corrector": {"kapa": 1}}}"#)
            .resolve(&lib)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("params.json") && e.contains("corrector.kapa"),
            "{e}"
        );
        let e = config(r#"{"objects": {"42": {}}}"#)
            .resolve(&lib)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("objects.42") && e.contains("unknown obj_id"),
            "{e}"
        );
        let e = config(r#"{"objects": {"1": {"certificate": {"tau_2d": "high"}}}}"#)
            .resolve(&lib)
            .unwrap_err()
            .to_string();
        assert!(e.contains("objects.1.certificate"), "{e}");
        assert!(serde_json::from_str::<File>(r#"{"defaults": {}}"#).is_err());
    }

    #[test]
    fn icp_section_sets_the_baseline_and_names_bad_keys() {
        use crate::corrector::{IcpEstimation, IcpParams};
        assert_eq!(config("{}").icp().unwrap(), IcpParams::default());
        let p = config(r#"{"icp": {"max_correspondence": 0.3, "estimation": "point_to_plane"}}"#)
            .icp()
            .unwrap();
        assert_eq!(p.max_correspondence, 0.3);
        assert_eq!(p.estimation, IcpEstimation::PointToPlane);
        assert_eq!(p.iterations, 30);
        for (text, field) in [
            (r#"{"icp": {"max_corr": 0.3}}"#, "icp.max_corr"),
            (r#"{"icp": {"estimation": "plane"}}"#, "icp.estimation"),
            (
                r#"{"icp": {"max_correspondence": 0}}"#,
                "max_correspondence",
            ),
        ] {
            let e = config(text).icp().unwrap_err().to_string();
            assert!(
                e.contains("params.json") && e.contains(field),
                "{text}: {e}"
            );
        }
    }
}
