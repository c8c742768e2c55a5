//! `pipeline::config::ParamsConfig::parse` (`--config`) on arbitrary bytes; a config that
//! parses goes on as `certipose correct` takes it: resolved against the bundled models, the
//! multistart settings, the keys each method and certificate kind ignores.
#![no_main]

use std::path::Path;
use std::sync::OnceLock;

use certipose::certificate::CertificateKind;
use certipose::corrector::Method;
use certipose::model::{load_models_dir, CadModelOptions, ModelLibrary};
use certipose::pipeline::config::ParamsConfig;
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fn library() -> &'static ModelLibrary {
    static LIBRARY: OnceLock<ModelLibrary> = OnceLock::new();
    LIBRARY.get_or_init(|| {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/models");
        load_models_dir(&dir, &CadModelOptions::default()).expect("the bundled models load")
    })
}

fuzz_target!(init: { library(); }, |data: &[u8]| {
    let config = ParamsConfig::parse(Path::new(PATH), data);
    check(&config);
    let Ok(config) = config else {
        return;
    };
    let resolved = config.resolve(library());
    check(&resolved);
    if let Ok((corrector, certificate)) = resolved {
        assert_eq!(corrector.len(), library().models.len());
        assert_eq!(certificate.len(), library().models.len());
    }
    check(&config.multistart());
    for method in Method::ALL {
        let _ = config.unused_by(method);
    }
    for kind in [CertificateKind::Paper, CertificateKind::Depth] {
        let _ = config.unused_by_certificate(kind, true);
        let _ = config.unused_by_certificate(kind, false);
    }
    let _ = config.default_kind();
});
