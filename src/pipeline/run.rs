//! One `correct` or `certify` run over a BOP split (docs/ARCHITECTURE.md §7, §11).
//!
//! Images are processed in order of `(scene_id, im_id)`, a few at a time: each estimate is
//! matched to its mask, its observed points are back-projected, and the batch is corrected
//! (robust / non-robust through the backend; Naive and Naive + ICP on the CPU) and certified
//! through the backend. An estimate that cannot be processed (invalid pose, no mask of its
//! object, empty mask, no depth, wrong keypoint count) becomes a `skipped` record and keeps its
//! input pose in `corrected_<k>.csv`; anything wrong with a whole file stops the run with an
//! error. Each batch's records go to the journal as the batch finishes (`journal.rs`, which
//! `--resume` continues); the outputs are written from it at the end, each atomically. Output rows keep the input's
//! `score` and `time` (the estimator's own); correction time is in `summary.json`.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;
use serde::Serialize;

use super::config::ParamsConfig;
use super::inputs::{load_estimators, EstimatorInput};
use super::journal::{Fingerprint, Journal, Seconds};
use super::noise::{estimate_run_noise, NoiseReport};
use super::progress::Progress;
use super::records::{write_records, CertificateRecord, CertificateValues};
use super::shard::Shard;
use crate::backend::Backend;
use crate::batch::CertificateBatch;
use crate::bop::{
    assign_masks, observed_points, write_results, ImageData, MaskSource, ResultRow, SceneReader,
};
use crate::certificate::CertificateKind;
use crate::correction::{correct, Instance, Settings, View};
use crate::corrector::solve::check_problem;
use crate::corrector::{keypoints_from_pose, Method};
use crate::ensemble::select_output;
use crate::error::Result;
use crate::math::Pose;
use crate::model::ModelLibrary;
use crate::scene::{Camera, DepthMap, MaskRegion};

/// What a run does to the estimates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Correct with a method, then certify; writes corrected CSVs, the ensemble and certificates.
    Correct(Method),
    /// Certify the given poses as they are; writes certificates only.
    Certify,
}

impl Mode {
    pub fn name(&self) -> &'static str {
        match self {
            Mode::Correct(m) => m.name(),
            Mode::Certify => "certify",
        }
    }
}

/// Everything a run needs besides the models and the backend.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub dataset: PathBuf,
    pub split: String,
    /// Where the masks come from: a mask folder inside each scene (`mask_visib`, `mask`, a
    /// detector's folder) or a detections file.
    pub masks: MaskSource,
    pub predictions: Vec<PathBuf>,
    /// Keypoints per estimator (`None`: pose-only).
    pub keypoints: Vec<Option<PathBuf>>,
    pub mode: Mode,
    pub shard: Option<Shard>,
    pub config: ParamsConfig,
    pub out: PathBuf,
    /// Seeded subsample of the observed points (off: `None`).
    pub max_points: Option<usize>,
    pub seed: u64,
    /// Images gathered into one backend batch.
    pub images_per_batch: usize,
    /// The certificate for every object (`None`: the config's, by default the paper's).
    pub certificate: Option<CertificateKind>,
    /// Continue the interrupted run whose journal is in `out` (none there: start afresh).
    pub resume: bool,
}

/// Counts and timings of a run (also written as `summary.json`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct RunSummary {
    pub mode: String,
    pub backend: String,
    pub estimators: usize,
    pub images: usize,
    pub estimates: usize,
    pub skipped: usize,
    /// Of the skipped, the estimates the corrector diverged on.
    pub diverged: usize,
    pub certified: usize,
    /// Observations in `ensemble.csv`, and how many of them are certified.
    pub ensemble: usize,
    pub ensemble_certified: usize,
    /// Seconds in correction and certification (backend and baselines), without file I/O:
    /// `correct_s + certify_s`.
    pub compute_s: f64,
    /// The time split: reading the images (depth and mask decoding, matching, back-projection),
    /// correcting, certifying, and writing the outputs at the end.
    #[serde(flatten)]
    pub seconds: Seconds,
    pub write_s: f64,
    /// Seconds for the whole run (this process's part of it, when resumed).
    pub total_s: f64,
    /// Images an interrupted run had finished when this one resumed it (absent: not resumed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resumed_images: Option<usize>,
    pub shard: Option<String>,
    /// The depth certificate's noise model and where it came from (runs that read depth and
    /// estimate it: `auto` noise).
    pub depth_noise: Option<NoiseReport>,
    pub outputs: Vec<PathBuf>,
}

struct Pending {
    est: usize,
    row: usize,
    model: usize,
    gt_index: usize,
    points: Vec<Vec3>,
    keypoints: Vec<Vec3>,
    mask: MaskRegion,
    camera: Camera,
    /// The image's depth, when the depth certificate needs it.
    depth: Option<Arc<DepthMap>>,
    input_pose: Pose,
}

/// Matches and back-projects one estimate, or says why it cannot be processed.
fn prepare(
    input: &EstimatorInput,
    est: usize,
    row: usize,
    image: &ImageData,
    assigned: Option<usize>,
    library: &ModelLibrary,
    opts: &RunOptions,
) -> std::result::Result<Pending, (Option<usize>, String)> {
    let r = &input.rows[row];
    let model_index = library.index_of(r.obj_id).expect("obj_ids checked on load");
    let model = &library.models[model_index];
    let pose = r.pose();
    pose.validate(&format!("{}: row {row}", input.path.display()))
        .map_err(|e| (None, e.to_string()))?;
    let candidates = candidates_of(image, r.obj_id);
    let Some(c) = assigned else {
        return Err((None, opts.masks.no_instance(r.obj_id)));
    };
    let (gt_index, mask) = candidates[c];
    if mask.count() == 0 {
        return Err((
            Some(gt_index),
            format!("{} is empty", opts.masks.mask_name(r.im_id, gt_index)),
        ));
    }
    let seed = crate::bop::points::subsample_seed(opts.seed, r.scene_id, r.im_id, gt_index);
    let points = observed_points(
        &image.camera,
        mask,
        &image.depth,
        image.depth_scale,
        opts.max_points,
        seed,
    );
    let keypoints: Vec<Vec3> = match &input.keypoints {
        Some(entries) => entries[row]
            .keypoints
            .iter()
            .map(|k| Vec3::from_array(*k))
            .collect(),
        None => keypoints_from_pose(model, &pose),
    };
    check_problem(model, &points, &keypoints).map_err(|e| (Some(gt_index), e.to_string()))?;
    Ok(Pending {
        est,
        row,
        model: model_index,
        gt_index,
        points,
        keypoints,
        mask: mask.clone(),
        camera: image.camera,
        depth: None,
        input_pose: pose,
    })
}

/// The instances of `obj_id` in the image with their masks.
fn candidates_of(image: &ImageData, obj_id: u32) -> Vec<(usize, &MaskRegion)> {
    image
        .instances
        .iter()
        .enumerate()
        .filter(|(_, g)| g.obj_id == obj_id)
        .filter_map(|(g, _)| image.masks[g].as_ref().map(|m| (g, m)))
        .collect()
}

/// Mask assignment (index into [`candidates_of`]) of every estimate of one image, per
/// estimator and object ([`assign_masks`]); estimates with an invalid pose take no part.
fn assign_image(
    image: &ImageData,
    ests: &[(usize, usize)],
    estimators: &[EstimatorInput],
    library: &ModelLibrary,
) -> Vec<Option<usize>> {
    let mut out = vec![None; ests.len()];
    let mut groups: BTreeMap<(usize, u32), Vec<usize>> = BTreeMap::new();
    for (j, &(k, i)) in ests.iter().enumerate() {
        let r = &estimators[k].rows[i];
        if r.pose().validate("").is_ok() {
            groups.entry((k, r.obj_id)).or_default().push(j);
        }
    }
    for ((k, obj_id), js) in groups {
        let candidates = candidates_of(image, obj_id);
        let poses: Vec<Pose> = js
            .iter()
            .map(|&j| estimators[k].rows[ests[j].1].pose())
            .collect();
        let model = library.get(obj_id).expect("obj_ids checked on load");
        for (j, a) in js
            .into_iter()
            .zip(assign_masks(model, &image.camera, &poses, &candidates))
        {
            out[j] = a;
        }
    }
    out
}

fn skipped_record(
    r: &ResultRow,
    est: usize,
    row: usize,
    gt_index: Option<usize>,
    reason: String,
) -> CertificateRecord {
    CertificateRecord {
        scene_id: r.scene_id,
        im_id: r.im_id,
        obj_id: r.obj_id,
        estimator: est,
        row,
        gt_index,
        values: CertificateValues::NONE,
        oc: false,
        objective: None,
        iterations: 0,
        points: 0,
        mask_pixels: 0,
        r: None,
        t: None,
        skipped: Some(reason),
        diverged: false,
    }
}

/// The skip reason of an estimate the corrector diverged on.
pub const DIVERGED: &str = "corrector diverged (lr too large?)";

/// What [`compute`] gives per item: `(pose, objective, iterations, diverged)`.
type Computed = (Pose, Option<f32>, u32, bool);

/// Corrects (per `opts.mode`) a batch through [`crate::correction::correct`]: `(pose,
/// objective, iterations, diverged)` per item.
fn compute(
    pending: &[Pending],
    mode: Mode,
    library: &ModelLibrary,
    backend: &dyn Backend,
    settings: &Settings<'_>,
) -> Result<Vec<Computed>> {
    let Mode::Correct(method) = mode else {
        return Ok(pending
            .iter()
            .map(|p| (p.input_pose, None, 0, false))
            .collect());
    };
    let views: Vec<Option<View>> = pending
        .iter()
        .map(|p| {
            p.depth.as_ref().map(|d| View {
                camera: p.camera,
                mask: p.mask.clone(),
                depth: d.clone(),
            })
        })
        .collect();
    let instances: Vec<Instance> = pending
        .iter()
        .zip(&views)
        .map(|(p, v)| Instance {
            model: p.model,
            points: &p.points,
            keypoints: &p.keypoints,
            view: v.as_ref(),
        })
        .collect();
    let settings = Settings {
        method,
        ..*settings
    };
    Ok(correct(backend, library, &settings, &instances)?
        .into_iter()
        .map(|c| {
            (
                c.pose,
                method.runs_corrector().then_some(c.objective),
                c.iterations,
                c.diverged,
            )
        })
        .collect())
}

/// Runs `opts` with `library` on `backend`, reporting per image to `progress`.
pub fn run(
    opts: &RunOptions,
    library: &ModelLibrary,
    backend: &dyn Backend,
    progress: &mut dyn Progress,
) -> Result<RunSummary> {
    let start = Instant::now();
    let estimators = load_estimators(&opts.predictions, &opts.keypoints, library)?;
    let (corrector, mut certificate) = opts.config.resolve(library)?;
    if let Some(kind) = opts.certificate {
        for c in &mut certificate {
            c.kind = kind;
        }
    }
    let multistart = opts.config.multistart()?;
    // The depth certificate reads the depth image; so does the multi-start corrector's choice
    // among its hypotheses.
    let needs_depth = certificate.iter().any(|c| c.kind == CertificateKind::Depth)
        || (opts.mode == Mode::Correct(Method::Multistart)
            && (multistart.alternates > 0 || multistart.cascade));
    let mut by_image: BTreeMap<(u32, u32), Vec<(usize, usize)>> = BTreeMap::new();
    let mut every_image: BTreeMap<(u32, u32), ()> = BTreeMap::new();
    for (k, e) in estimators.iter().enumerate() {
        for (i, r) in e.rows.iter().enumerate() {
            every_image.insert((r.scene_id, r.im_id), ());
            if opts.shard.is_none_or(|s| s.contains(r.scene_id, r.im_id)) {
                by_image
                    .entry((r.scene_id, r.im_id))
                    .or_default()
                    .push((k, i));
            }
        }
    }
    // The noise is estimated over every image of the run, not the shard's: shards then certify
    // as one run does.
    let depth_noise = if needs_depth && certificate.iter().any(|c| c.noise_is_auto()) {
        let all: Vec<(u32, u32)> = every_image.into_keys().collect();
        let report = estimate_run_noise(&opts.dataset, &opts.split, &opts.masks, &all)?;
        for c in &mut certificate {
            c.estimated_noise = report.model;
        }
        Some(report)
    } else {
        None
    };
    // The corrector's grids (built on first use: ICP and certify never search them) built
    // here, every model side by side, when the method corrects, instead of inside the first
    // batch where a thread would wait on another's build.
    if matches!(
        opts.mode,
        Mode::Correct(Method::Robust | Method::Nonrobust | Method::Multistart)
    ) {
        use rayon::prelude::*;
        library.models.par_iter().for_each(|m| {
            m.grid();
        });
    }
    let icp_params = opts.config.icp()?;
    let settings = Settings {
        method: Method::Robust,
        corrector: &corrector,
        certificate: &certificate,
        multistart: &multistart,
        icp: &icp_params,
    };
    let images: Vec<_> = by_image.into_iter().collect();
    let chunks: Vec<_> = images.chunks(opts.images_per_batch.max(1)).collect();
    let fingerprint = fingerprint(opts, &estimators, backend, &settings);
    let (mut journal, resumed) = if opts.resume {
        Journal::resume(&opts.out, &fingerprint)?
    } else {
        (
            Journal::create(&opts.out, &fingerprint)?,
            Default::default(),
        )
    };
    if resumed.batches > chunks.len() {
        return Err(crate::error::Error::invalid(
            super::journal::journal_path(&opts.out)
                .display()
                .to_string(),
            "batch",
            format!(
                "{} batches finished, but the run has {}",
                resumed.batches,
                chunks.len()
            ),
        ));
    }
    let resumed_images: usize = chunks[..resumed.batches].iter().map(|c| c.len()).sum();
    progress.start(opts.mode.name(), images.len() as u64);
    progress.advance(resumed_images as u64);
    // The batches. A reader thread decodes and prepares the next batch while this one is
    // corrected and certified (one batch read ahead, in order). On an error, a journal without
    // a complete batch goes (a run that fails on its input leaves no file behind); one with
    // batches stays for --resume.
    let mut seconds = resumed.seconds;
    let todo = &chunks[journal.batches()..];
    let mut batches = || -> Result<()> {
        std::thread::scope(|scope| {
            let (tx, rx) = std::sync::mpsc::sync_channel(1);
            let estimators = &estimators;
            scope.spawn(move || {
                let mut reader = SceneReader::new(&opts.dataset, &opts.split, &opts.masks);
                for chunk in todo {
                    let read =
                        read_batch(&mut reader, chunk, estimators, library, opts, needs_depth);
                    let failed = read.is_err();
                    // A closed channel: the run stopped on an error.
                    if tx.send(read).is_err() || failed {
                        break;
                    }
                }
            });
            for chunk in todo {
                let wait = Instant::now();
                let Ok(read) = rx.recv() else {
                    break; // the reader panicked: the scope re-raises it
                };
                let wait_s = wait.elapsed().as_secs_f64();
                let ReadBatch {
                    pending,
                    mut batch_records,
                    read_s,
                } = read?;
                let t = Instant::now();
                let poses = compute(&pending, opts.mode, library, backend, &settings)?;
                let correct_s = t.elapsed().as_secs_f64();
                let t = Instant::now();
                // A diverged estimate is never certified: only the others go to the certificates.
                let mut cert_batch = CertificateBatch::new();
                for (p, (pose, _, _, diverged)) in pending.iter().zip(&poses) {
                    if *diverged {
                        continue;
                    }
                    cert_batch.push(p.model, *pose, p.camera, p.mask.clone(), &p.points);
                    if let Some(d) = &p.depth {
                        cert_batch.with_depth(d.clone());
                    }
                }
                let mut certs = backend
                    .certify(library, &certificate, &cert_batch)?
                    .into_iter();
                let batch = Seconds {
                    read_s,
                    wait_s,
                    correct_s,
                    certify_s: t.elapsed().as_secs_f64(),
                };
                seconds += batch;
                for (p, (pose, objective, iterations, diverged)) in pending.iter().zip(poses) {
                    let r = &estimators[p.est].rows[p.row];
                    if diverged {
                        let mut rec =
                            skipped_record(r, p.est, p.row, Some(p.gt_index), DIVERGED.into());
                        (rec.objective, rec.iterations, rec.diverged) =
                            (objective, iterations, true);
                        batch_records.push(rec);
                        continue;
                    }
                    let c = certs
                        .next()
                        .expect("one certificate per estimate that did not diverge");
                    batch_records.push(CertificateRecord {
                        scene_id: r.scene_id,
                        im_id: r.im_id,
                        obj_id: r.obj_id,
                        estimator: p.est,
                        row: p.row,
                        gt_index: Some(p.gt_index),
                        values: CertificateValues::of(certificate[p.model].kind, &c),
                        oc: c.oc,
                        objective,
                        iterations,
                        points: c.points,
                        mask_pixels: c.mask_pixels,
                        r: Some(pose.rotation_row_major()),
                        t: Some(pose.translation.to_array()),
                        skipped: None,
                        diverged: false,
                    });
                }
                journal.append(&batch_records, batch)?;
                progress.advance(chunk.len() as u64);
                pause_for_tests();
            }
            Ok(())
        })
    };
    if let Err(e) = batches() {
        if journal.batches() == 0 {
            let _ = journal.remove();
        }
        return Err(e);
    }
    progress.finish();
    let write = Instant::now();

    // The outputs, from the journal: records in (estimator, row) order.
    let mut records: Vec<Vec<Option<CertificateRecord>>> = estimators
        .iter()
        .map(|e| vec![None; e.rows.len()])
        .collect();
    for rec in journal.records(&fingerprint)? {
        let slot = records
            .get_mut(rec.estimator)
            .and_then(|r| r.get_mut(rec.row))
            .ok_or_else(|| {
                crate::error::Error::invalid(
                    super::journal::journal_path(&opts.out)
                        .display()
                        .to_string(),
                    "row",
                    format!(
                        "estimator {} row {}: not an estimate of this run",
                        rec.estimator, rec.row
                    ),
                )
            })?;
        *slot = Some(rec);
    }
    let all: Vec<CertificateRecord> = records.iter().flatten().flatten().cloned().collect();
    let mut summary = RunSummary {
        mode: opts.mode.name().into(),
        backend: backend.name(),
        estimators: estimators.len(),
        images: images.len(),
        estimates: all.len(),
        skipped: all.iter().filter(|r| r.skipped.is_some()).count(),
        diverged: all.iter().filter(|r| r.diverged).count(),
        certified: all.iter().filter(|r| r.oc).count(),
        compute_s: seconds.correct_s + seconds.certify_s,
        seconds,
        shard: opts.shard.map(|s| format!("{}/{}", s.index, s.count)),
        depth_noise,
        resumed_images: (resumed_images > 0).then_some(resumed_images),
        ..Default::default()
    };
    let out = &opts.out;
    if let Mode::Correct(_) = opts.mode {
        for (k, e) in estimators.iter().enumerate() {
            let rows: Vec<ResultRow> = records[k]
                .iter()
                .zip(&e.rows)
                .filter_map(|(rec, row)| rec.as_ref().map(|rec| corrected_row(row, rec)))
                .collect();
            let path = out.join(format!("corrected_{k}.csv"));
            write_results(&path, &rows)?;
            summary.outputs.push(path);
        }
        let ensemble = select_ensemble(&records, &estimators);
        summary.ensemble = ensemble.len();
        summary.ensemble_certified = ensemble.iter().filter(|(_, oc)| *oc).count();
        let rows: Vec<ResultRow> = ensemble.into_iter().map(|(r, _)| r).collect();
        let path = out.join("ensemble.csv");
        write_results(&path, &rows)?;
        summary.outputs.push(path);
        summary
            .outputs
            .extend(super::pseudo_labels::write_pseudo_labels(out, &all)?);
    }
    let path = out.join("certificates.jsonl");
    write_records(&path, &all)?;
    summary.outputs.push(path);
    summary.write_s = write.elapsed().as_secs_f64();
    summary.total_s = start.elapsed().as_secs_f64();
    write_summary(out, &summary)?;
    journal.remove()?;
    Ok(summary)
}

/// An image `(scene_id, im_id)` and its estimates `(estimator, row)`.
type ImageEstimates = ((u32, u32), Vec<(usize, usize)>);

/// One batch of images read and prepared: the estimates to correct, the records of those that
/// cannot be, and the seconds it took.
struct ReadBatch {
    pending: Vec<Pending>,
    batch_records: Vec<CertificateRecord>,
    read_s: f64,
}

/// Reads the images of `chunk` (depth, masks), matches each estimate to its mask and
/// back-projects it ([`prepare`]), or records why it cannot be processed.
fn read_batch(
    reader: &mut SceneReader,
    chunk: &[ImageEstimates],
    estimators: &[EstimatorInput],
    library: &ModelLibrary,
    opts: &RunOptions,
    needs_depth: bool,
) -> Result<ReadBatch> {
    let start = Instant::now();
    let mut batch_records = Vec::new();
    let mut pending = Vec::new();
    for ((scene_id, im_id), ests) in chunk {
        let wanted: HashSet<u32> = ests
            .iter()
            .map(|&(k, i)| estimators[k].rows[i].obj_id)
            .collect();
        let image = reader.image(*scene_id, *im_id, &wanted)?;
        let assigned = assign_image(&image, ests, estimators, library);
        let depth = needs_depth.then(|| Arc::new(image.depth_mm()));
        for (&(k, i), a) in ests.iter().zip(assigned) {
            match prepare(&estimators[k], k, i, &image, a, library, opts) {
                Ok(mut p) => {
                    p.depth = depth.clone();
                    pending.push(p)
                }
                Err((g, reason)) => {
                    batch_records.push(skipped_record(&estimators[k].rows[i], k, i, g, reason));
                }
            }
        }
    }
    Ok(ReadBatch {
        pending,
        batch_records,
        read_s: start.elapsed().as_secs_f64(),
    })
}

/// The test hook of tests/cli_resume.rs: `CERTIPOSE_TEST_BATCH_PAUSE_MS` milliseconds of sleep
/// after each journaled batch, so that a test can kill a run between batches on any machine.
fn pause_for_tests() {
    if let Some(ms) = std::env::var("CERTIPOSE_TEST_BATCH_PAUSE_MS")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
    {
        std::thread::sleep(std::time::Duration::from_millis(ms));
    }
}

/// What decides a run's outputs (docs/ARCHITECTURE.md §11): a journal continues only under the
/// same fingerprint. The estimates and keypoints are hashed as parsed (their values, not their
/// files' bytes or paths). The dataset's images are not hashed (they are many and large; the
/// noise model estimated from them is, with the parameters), nor the detections' masks (their
/// file's path, scores and classes are).
fn fingerprint(
    opts: &RunOptions,
    estimators: &[EstimatorInput],
    backend: &dyn Backend,
    settings: &Settings,
) -> Fingerprint {
    let masks = match &opts.masks {
        MaskSource::Folder(name) => format!("folder {name}"),
        MaskSource::Detections { set, score_min } => format!(
            "detections {} {score_min:?} {}",
            set.path.display(),
            set.images.len()
        ),
    };
    let mut f = Fingerprint::default();
    f.add(env!("CARGO_PKG_VERSION").as_bytes())
        .add(opts.mode.name().as_bytes())
        .add(backend.name().as_bytes())
        .add(opts.split.as_bytes())
        .add(masks.as_bytes())
        .add(format!("{:?}", opts.shard).as_bytes())
        .add(
            format!(
                "{:?} {} {}",
                opts.max_points, opts.seed, opts.images_per_batch
            )
            .as_bytes(),
        )
        .add(format!("{:?}", settings.corrector).as_bytes())
        .add(format!("{:?}", settings.certificate).as_bytes())
        .add(format!("{:?}", settings.multistart).as_bytes());
    if let MaskSource::Detections { set, .. } = &opts.masks {
        for d in set.images.values().flatten() {
            f.add(
                &[d.scene_id, d.im_id, d.obj_id, d.score.to_bits()]
                    .map(u32::to_le_bytes)
                    .concat(),
            );
        }
    }
    let mut bytes = Vec::new();
    for e in estimators {
        bytes.clear();
        for r in &e.rows {
            let ids = [r.scene_id, r.im_id, r.obj_id];
            let head = [r.score, r.time];
            let values = head.iter().chain(&r.r).chain(&r.t).map(|x| x.to_bits());
            bytes.extend(ids.into_iter().chain(values).flat_map(u32::to_le_bytes));
        }
        for k in e.keypoints.iter().flatten() {
            let ids = [k.scene_id, k.im_id, k.obj_id, k.keypoints.len() as u32];
            let values = k.keypoints.iter().flatten().map(|x| x.to_bits());
            bytes.extend(ids.into_iter().chain(values).flat_map(u32::to_le_bytes));
        }
        f.add(&bytes).add(&[u8::from(e.keypoints.is_some())]);
    }
    f
}

/// The output row of an estimate: its corrected pose, or the input row when it was skipped.
fn corrected_row(row: &ResultRow, rec: &CertificateRecord) -> ResultRow {
    match (rec.r, rec.t) {
        (Some(r), Some(t)) => ResultRow { r, t, ..*row },
        _ => *row,
    }
}

/// docs/ARCHITECTURE.md §7: per observation (image, matched instance), the first certified estimate in
/// estimator order, else the first estimator's (or, when it has none, the first available).
/// Ordered by `(scene_id, im_id, gt_index)`; within an estimator only its first estimate of
/// an observation takes part.
pub fn select_ensemble(
    records: &[Vec<Option<CertificateRecord>>],
    estimators: &[EstimatorInput],
) -> Vec<(ResultRow, bool)> {
    let mut obs: BTreeMap<(u32, u32, usize), Vec<Option<usize>>> = BTreeMap::new();
    for (k, recs) in records.iter().enumerate() {
        for (i, rec) in recs.iter().enumerate() {
            let Some(rec) = rec else { continue };
            let (Some(g), None) = (rec.gt_index, &rec.skipped) else {
                continue;
            };
            let slot = obs
                .entry((rec.scene_id, rec.im_id, g))
                .or_insert_with(|| vec![None; records.len()]);
            if slot[k].is_none() {
                slot[k] = Some(i);
            }
        }
    }
    obs.values()
        .map(|slot| {
            // The estimators that have an estimate of this observation, in preference order.
            let present: Vec<(usize, usize)> = slot
                .iter()
                .enumerate()
                .filter_map(|(k, i)| i.map(|i| (k, i)))
                .collect();
            let certified: Vec<bool> = present
                .iter()
                .map(|&(k, i)| records[k][i].as_ref().is_some_and(|r| r.oc))
                .collect();
            let chosen = select_output(&certified).expect("every observation has an estimate");
            let (k, i) = present[chosen];
            let rec = records[k][i].as_ref().expect("present");
            (corrected_row(&estimators[k].rows[i], rec), rec.oc)
        })
        .collect()
}

fn write_summary(out: &Path, summary: &RunSummary) -> Result<()> {
    let text = serde_json::to_string_pretty(summary).expect("serialisable");
    crate::io::write_atomic(&out.join("summary.json"), text.as_bytes())
}
