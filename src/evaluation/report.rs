//! Scoring a BOP results file. Each result row is matched to the ground-truth instance of its
//! obj_id in its image with the nearest translation; a row whose object is not annotated in
//! its image, or whose pose is invalid (NaN, not a rotation), counts as a miss (infinite
//! error). `n` counts result rows. With certificates, a row is certified when a record with
//! its (scene, image, object) and the same pose has `oc`.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::PathBuf;

use serde::Serialize;

use super::bop19::{evaluate_bop19, Bop19Options, Bop19Report};
use crate::bop::read_results;
use crate::bop::SceneFiles;
use crate::error::Result;
use crate::metrics::{accuracy, auc_vocap};
use crate::model::ModelLibrary;
use crate::pipeline::records::read_records;

/// A certified record's pose: R row-major, t, oc.
type CertifiedPose = ([f32; 9], [f32; 3], bool);
/// Per object: ADD-S (mm), diameter, certified — one entry per result row.
type Scored = (Vec<f32>, Vec<f32>, Vec<bool>);

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    pub dataset: PathBuf,
    pub split: String,
    pub results: PathBuf,
    pub certificates: Option<PathBuf>,
    /// The BOP19 average recalls too ([`super::bop19`]), with the models folder they read
    /// `models_info.json` from.
    pub bop19: Option<(PathBuf, Bop19Options)>,
}

/// Scores of a set of estimates.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Metrics {
    pub n: usize,
    /// Fraction with ADD-S < 0.05·D.
    pub adds_acc_005d: f32,
    /// VOCap AUC of ADD-S up to 0.1·D.
    pub auc_01d: f32,
    /// VOCap AUC of ADD-S up to 100 mm (YCB-V).
    pub auc_100mm: f32,
    /// Median ADD-S / D (∞ when more than half are misses).
    pub median_adds_d: f32,
    /// Rows counted as misses (object not in the image, or invalid pose).
    pub misses: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub certified_fraction: Option<f32>,
    /// Accuracy among certified rows (null when none is certified).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adds_acc_005d_certified: Option<Option<f32>>,
    /// Accuracy among the others (null when all are certified).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adds_acc_005d_uncertified: Option<Option<f32>>,
}

/// Overall and per-object scores (JSON shape of docs/ARCHITECTURE.md §11).
#[derive(Clone, Debug, Default, Serialize)]
pub struct EvalReport {
    pub overall: Metrics,
    pub per_object: BTreeMap<String, Metrics>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bop19: Option<Bop19Report>,
}

fn metrics(err_mm: &[f32], diam: &[f32], certified: Option<&[bool]>) -> Metrics {
    let norm: Vec<f32> = err_mm.iter().zip(diam).map(|(e, d)| e / d).collect();
    let mut sorted = norm.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let acc_of = |keep: &dyn Fn(usize) -> bool| {
        let sel: Vec<f32> = norm
            .iter()
            .enumerate()
            .filter(|(i, _)| keep(*i))
            .map(|(_, e)| *e)
            .collect();
        (!sel.is_empty()).then(|| accuracy(&sel, 0.05))
    };
    Metrics {
        n: err_mm.len(),
        adds_acc_005d: accuracy(&norm, 0.05),
        auc_01d: auc_vocap(&norm, 0.1),
        auc_100mm: auc_vocap(err_mm, 100.0),
        median_adds_d: sorted
            .get(sorted.len() / 2)
            .copied()
            .unwrap_or(f32::INFINITY),
        misses: err_mm.iter().filter(|e| !e.is_finite()).count(),
        certified_fraction: certified
            .map(|c| c.iter().filter(|x| **x).count() as f32 / c.len().max(1) as f32),
        adds_acc_005d_certified: certified.map(|c| acc_of(&|i| c[i])),
        adds_acc_005d_uncertified: certified.map(|c| acc_of(&|i| !c[i])),
    }
}

/// Evaluates `opts.results` with the models of `library` (BOP19's renders on the CPU).
pub fn evaluate(opts: &EvalOptions, library: &ModelLibrary) -> Result<EvalReport> {
    evaluate_with(opts, library, &crate::backend::CpuBackend)
}

/// [`evaluate`], the BOP19 renders on `backend`.
pub fn evaluate_with(
    opts: &EvalOptions,
    library: &ModelLibrary,
    backend: &dyn crate::backend::Backend,
) -> Result<EvalReport> {
    crate::pipeline::journal::refuse_interrupted(crate::pipeline::records::parent_dir(
        &opts.results,
    ))?;
    let rows = read_results(&opts.results)?;
    let certs = match &opts.certificates {
        Some(p) => {
            let mut map: HashMap<(u32, u32, u32), Vec<CertifiedPose>> = HashMap::new();
            for r in read_records(p)? {
                if let (Some(rr), Some(t)) = (r.r, r.t) {
                    map.entry((r.scene_id, r.im_id, r.obj_id))
                        .or_default()
                        .push((rr, t, r.oc));
                }
            }
            Some(map)
        }
        None => None,
    };
    let mut scenes: HashMap<u32, SceneFiles> = HashMap::new();
    let mut per_obj: BTreeMap<u32, Scored> = BTreeMap::new();
    for (i, row) in rows.iter().enumerate() {
        let model_index = library.index_of(row.obj_id).ok_or_else(|| {
            crate::Error::parse(
                &opts.results,
                format!("row {i}: obj_id"),
                format!("unknown obj_id {}", row.obj_id),
            )
        })?;
        let model = &library.models[model_index];
        let scene = match scenes.entry(row.scene_id) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => e.insert(SceneFiles::load(
                &opts.dataset,
                &opts.split,
                row.scene_id,
                true,
            )?),
        };
        let pose = row.pose();
        let valid = pose.validate("").is_ok();
        let truth = scene
            .instances(row.im_id)?
            .iter()
            .filter(|g| g.obj_id == row.obj_id)
            .filter_map(|g| g.pose)
            .min_by(|a, b| {
                a.translation
                    .distance(pose.translation)
                    .total_cmp(&b.translation.distance(pose.translation))
            });
        let err = match (valid, truth) {
            (true, Some(t)) => model.add_s(&pose, &t),
            _ => f32::INFINITY,
        };
        let certified = certs.as_ref().is_some_and(|m| {
            m.get(&(row.scene_id, row.im_id, row.obj_id))
                .is_some_and(|list| {
                    list.iter().any(|(r, t, oc)| {
                        *oc && r.iter().zip(&row.r).all(|(a, b)| (a - b).abs() <= 1e-5)
                            && t.iter().zip(&row.t).all(|(a, b)| (a - b).abs() <= 1e-3)
                    })
                })
        });
        let e = per_obj.entry(row.obj_id).or_default();
        e.0.push(err);
        e.1.push(model.diameter);
        e.2.push(certified);
    }
    let with_certs = certs.is_some();
    let mut all = (Vec::new(), Vec::new(), Vec::new());
    let mut report = EvalReport::default();
    for (obj, (err, diam, cert)) in &per_obj {
        report.per_object.insert(
            obj.to_string(),
            metrics(err, diam, with_certs.then_some(cert.as_slice())),
        );
        all.0.extend_from_slice(err);
        all.1.extend_from_slice(diam);
        all.2.extend_from_slice(cert);
    }
    report.overall = metrics(&all.0, &all.1, with_certs.then_some(all.2.as_slice()));
    if let Some((models, bop)) = &opts.bop19 {
        report.bop19 = Some(evaluate_bop19(
            &opts.dataset,
            &opts.split,
            models,
            &opts.results,
            &rows,
            library,
            backend,
            bop,
        )?);
    }
    Ok(report)
}

fn pct(x: f32) -> String {
    format!("{:.1}", 100.0 * x)
}

/// The report as a text table (percentages).
pub fn format_table(report: &EvalReport) -> String {
    let mut s = String::new();
    let certs = report.overall.certified_fraction.is_some();
    let _ = write!(
        s,
        "{:<8} {:>6} {:>12} {:>9} {:>10}",
        "obj_id", "n", "ADD-S<.05D", "AUC@.1D", "AUC@100mm"
    );
    if certs {
        let _ = write!(s, " {:>10} {:>12}", "certified", "acc|cert");
    }
    s.push('\n');
    let mut line = |name: &str, m: &Metrics| {
        let _ = write!(
            s,
            "{:<8} {:>6} {:>12} {:>9} {:>10}",
            name,
            m.n,
            pct(m.adds_acc_005d),
            pct(m.auc_01d),
            pct(m.auc_100mm)
        );
        if let Some(c) = m.certified_fraction {
            let acc = m
                .adds_acc_005d_certified
                .flatten()
                .map(pct)
                .unwrap_or_else(|| "-".into());
            let _ = write!(s, " {:>10} {:>12}", pct(c), acc);
        }
        s.push('\n');
    };
    for (obj, m) in &report.per_object {
        line(obj, m);
    }
    line("all", &report.overall);
    if let Some(b) = &report.bop19 {
        let _ = writeln!(
            s,
            "\nBOP19 average recall ({} estimates; targets: {})",
            b.estimates, b.targets_source
        );
        let _ = writeln!(
            s,
            "{:<8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "obj_id", "targets", "AR_VSD", "AR_MSSD", "AR_MSPD", "AR"
        );
        let mut row = |name: &str, r: &super::bop19::Recalls| {
            let _ = writeln!(
                s,
                "{:<8} {:>8} {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
                name, r.targets, r.ar_vsd, r.ar_mssd, r.ar_mspd, r.ar
            );
        };
        for (obj, r) in &b.per_object {
            row(obj, r);
        }
        row("all", &b.overall);
    }
    s
}
