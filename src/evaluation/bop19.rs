//! The BOP19 average recall, AR = (AR_VSD + AR_MSSD + AR_MSPD) / 3, as bop_toolkit's
//! `eval_bop19_pose.py` computes it for the 6D localisation task:
//!
//! - **Targets**: `test_targets_bop19.json` of the dataset folder when it exists (or the file
//!   `--targets` names); otherwise one target per image and object with the number of its
//!   instances whose `visib_fract` (`scene_gt_info.json`) is at least `visib_gt_min`, every
//!   image of the split. Of an image's instances of an object, the `inst_count` most visible
//!   are the valid ground truths (bop_toolkit with `visib_gt_min = -1`).
//! - **Estimates**: per target, the `inst_count` best-scoring rows of its image and object
//!   (n_top = −1; ties keep file order); each is compared with every ground-truth instance of
//!   its object in the image.
//! - **Errors** ([`super::pose_error`]): VSD with δ = 15 mm and τ = 0.05, 0.10, …, 0.50 (fractions
//!   of the diameter, step cost), 1 when the two poses' bounding-sphere projections do not
//!   overlap; MSSD over the model vertices / diameter, ∞ when the centres are a diameter or
//!   more apart; MSPD in pixels × 640 / image width; both over the symmetries of
//!   `models_info.json` (continuous ones discretised at 0.01·D).
//! - **Matching**, per image and object and per threshold: estimates by decreasing score
//!   each take the valid, still unmatched ground truth with the smallest error below the
//!   threshold. Recall = matched / valid ground truths, for thresholds 0.05…0.5 (VSD, MSSD)
//!   and 5…50 px (MSPD); AR of a metric is the mean recall over its thresholds (and τ).
//!
//! Renders for VSD are the depth certificate's z-buffer on the run's backend
//! ([`Backend::render_depth`]: `depth_certificate.wgsl` on the GPU, its CPU twin
//! [`crate::certificate::depth::render_depth`]), each over the image rectangle its model can
//! cover (nothing is drawn outside it, so this is the whole-image render).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use super::pose_error::{
    mspd, mssd, sphere_projections_overlap, vsd, DistanceFactors, Intrinsics, PoseD,
};
use crate::backend::Backend;
use crate::batch::DepthRender;
use crate::bop::layout::list_scenes;
use crate::bop::{
    read_depth, read_targets, read_visib_fract, ResultRow, SceneFiles, Target, TARGETS_FILE,
};
use crate::certificate::depth::render_region;
use crate::error::{Error, Result};
use crate::math::Pose;
use crate::model::library::parse_models_info;
use crate::model::symmetry::{transformations, validate, Symmetry};
use crate::model::ModelLibrary;
use crate::scene::Camera;

/// BOP19 settings (bop_toolkit's defaults).
#[derive(Clone, Debug)]
pub struct Bop19Options {
    /// Targets file; `None`: `DATASET/test_targets_bop19.json` when it exists, else targets
    /// from the ground truth.
    pub targets: Option<PathBuf>,
    /// VSD's visibility tolerance δ, mm.
    pub vsd_delta: f64,
    /// Largest step of a discretised continuous symmetry, fraction of D.
    pub max_sym_disc_step: f64,
    /// Without a targets file: the visible fraction an instance needs to be a target.
    pub visib_gt_min: f64,
}

impl Default for Bop19Options {
    fn default() -> Self {
        Bop19Options {
            targets: None,
            vsd_delta: 15.0,
            max_sym_disc_step: 0.01,
            visib_gt_min: 0.1,
        }
    }
}

/// `start + i·step` for i < 10, as `np.arange` computes the BOP19 thresholds.
fn ten(start: f64, step: f64) -> Vec<f64> {
    (0..10).map(|i| start + i as f64 * step).collect()
}

/// VSD's misalignment tolerances τ and the VSD and MSSD thresholds: 0.05, 0.10, …, 0.50.
pub fn fraction_thresholds() -> Vec<f64> {
    ten(0.05, 0.05)
}

/// MSPD thresholds: 5, 10, …, 50 px (at a 640-pixel-wide image).
pub fn pixel_thresholds() -> Vec<f64> {
    ten(5.0, 5.0)
}

/// The errors of one evaluated estimate against one ground-truth instance.
#[derive(Clone, Debug, Serialize)]
pub struct EstimateError {
    pub scene_id: u32,
    pub im_id: u32,
    pub obj_id: u32,
    /// Row of the results file (0-based, header excluded).
    pub row: usize,
    pub score: f32,
    /// Position of the instance in `scene_gt.json[im_id]`.
    pub gt_id: usize,
    /// VSD per τ of [`fraction_thresholds`].
    pub vsd: Vec<f64>,
    /// MSSD, mm.
    pub mssd: f64,
    /// MSPD, px (not scaled by the image width).
    pub mspd: f64,
}

/// AR of one object or of the whole set.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Recalls {
    pub ar: f64,
    pub ar_vsd: f64,
    pub ar_mssd: f64,
    pub ar_mspd: f64,
    /// Valid ground-truth instances (the recall's denominator).
    pub targets: usize,
}

/// The BOP19 scores of a results file.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Bop19Report {
    pub overall: Recalls,
    pub per_object: BTreeMap<String, Recalls>,
    /// Estimates evaluated (at most `inst_count` per target).
    pub estimates: usize,
    /// Where the targets came from.
    pub targets_source: String,
    #[serde(skip)]
    pub errors: Vec<EstimateError>,
}

struct GroundTruth {
    obj_id: u32,
    valid: bool,
}

/// One evaluated estimate: its errors against each ground truth of its object (a range of
/// [`ImageResult::errors`]) and the scales the thresholds see them at: MSSD / D, MSPD × 640 /
/// width.
struct Evaluated {
    obj_id: u32,
    errors: std::ops::Range<usize>,
    diameter: f64,
    width_scale: f64,
}

/// Per image, the visible fraction of each instance (`scene_gt_info.json`).
type VisibFract = BTreeMap<u32, Vec<f64>>;

struct ImageResult {
    gts: Vec<GroundTruth>,
    /// Grouped by object, by decreasing score within an object.
    ests: Vec<Evaluated>,
    errors: Vec<EstimateError>,
}

struct ModelExtras {
    diameter: f64,
    symmetries: Vec<Symmetry>,
}

/// The diameters (models_info.json, else the model's) and symmetry sets of `library`.
fn model_extras(
    models_dir: &Path,
    library: &ModelLibrary,
    step: f64,
) -> Result<HashMap<u32, ModelExtras>> {
    let info_path = models_dir.join("models_info.json");
    let info = if info_path.exists() {
        parse_models_info(&info_path, &crate::io::read(&info_path)?)?
    } else {
        BTreeMap::new()
    };
    let mut out = HashMap::new();
    for m in &library.models {
        let entry = info.get(&m.id.to_string());
        let (disc, cont) = entry
            .map(|e| {
                (
                    e.symmetries_discrete.as_slice(),
                    e.symmetries_continuous.as_slice(),
                )
            })
            .unwrap_or_default();
        validate(disc, cont)
            .map_err(|e| Error::parse(&info_path, format!("{}.{e}", m.id), "invalid symmetry"))?;
        out.insert(
            m.id,
            ModelExtras {
                diameter: entry.and_then(|e| e.diameter).unwrap_or(m.diameter as f64),
                symmetries: transformations(disc, cont, step),
            },
        );
    }
    Ok(out)
}

/// The scene's `scene_gt_info.json` visible fractions, when the file exists.
fn visib_fract(files: &SceneFiles) -> Result<Option<VisibFract>> {
    let path = files.dir.scene_gt_info();
    path.exists().then(|| read_visib_fract(&path)).transpose()
}

/// A scene's annotations with poses and visible fractions.
type Scenes = BTreeMap<u32, (SceneFiles, Option<VisibFract>)>;

/// Loads scene `scene_id` into `scenes` unless it is there.
fn load_scene(scenes: &mut Scenes, dataset: &Path, split: &str, scene_id: u32) -> Result<()> {
    if let std::collections::btree_map::Entry::Vacant(e) = scenes.entry(scene_id) {
        let files = SceneFiles::load(dataset, split, scene_id, true)?;
        let visib = visib_fract(&files)?;
        e.insert((files, visib));
    }
    Ok(())
}

/// The targets, where they came from, and the scenes they need (each read once).
fn load_targets(
    dataset: &Path,
    split: &str,
    opts: &Bop19Options,
) -> Result<(Vec<Target>, String, Scenes)> {
    let mut scenes = Scenes::new();
    let file = opts.targets.clone().or_else(|| {
        let p = dataset.join(TARGETS_FILE);
        p.exists().then_some(p)
    });
    if let Some(path) = file {
        let targets = read_targets(&path)?;
        for t in &targets {
            load_scene(&mut scenes, dataset, split, t.scene_id)?;
        }
        return Ok((targets, path.display().to_string(), scenes));
    }
    let mut targets = Vec::new();
    for scene_id in list_scenes(dataset, split)? {
        load_scene(&mut scenes, dataset, split, scene_id)?;
        let (files, visib) = &scenes[&scene_id];
        for (&im_id, insts) in &files.gt {
            let mut count: BTreeMap<u32, u32> = BTreeMap::new();
            for (g, inst) in insts.iter().enumerate() {
                let fract = visib
                    .as_ref()
                    .and_then(|v| v.get(&im_id))
                    .and_then(|v| v.get(g))
                    .copied();
                if fract.is_none_or(|f| f >= opts.visib_gt_min) {
                    *count.entry(inst.obj_id).or_default() += 1;
                }
            }
            targets.extend(count.into_iter().map(|(obj_id, inst_count)| Target {
                scene_id,
                im_id,
                obj_id,
                inst_count,
            }));
        }
    }
    let source = format!(
        "scene_gt.json (instances with visib_fract >= {})",
        opts.visib_gt_min
    );
    Ok((targets, source, scenes))
}

/// Scores `rows` (a BOP results file read from `results`) against `dataset/split`.
pub fn evaluate_bop19(
    dataset: &Path,
    split: &str,
    models_dir: &Path,
    results: &Path,
    rows: &[ResultRow],
    library: &ModelLibrary,
    backend: &dyn Backend,
    opts: &Bop19Options,
) -> Result<Bop19Report> {
    let extras = model_extras(models_dir, library, opts.max_sym_disc_step)?;
    let (targets, targets_source, scenes) = load_targets(dataset, split, opts)?;
    let mut by_image: BTreeMap<(u32, u32), Vec<&Target>> = BTreeMap::new();
    for t in &targets {
        by_image.entry((t.scene_id, t.im_id)).or_default().push(t);
    }
    let mut ests: HashMap<(u32, u32, u32), Vec<usize>> = HashMap::new();
    for (i, r) in rows.iter().enumerate() {
        if library.get(r.obj_id).is_none() {
            return Err(Error::parse(
                results,
                format!("row {i}: obj_id"),
                format!("unknown obj_id {}", r.obj_id),
            ));
        }
        ests.entry((r.scene_id, r.im_id, r.obj_id))
            .or_default()
            .push(i);
    }
    let ctx = Context {
        backend,
        rows,
        library,
        extras: &extras,
        opts,
        ests: &ests,
    };
    let images: Vec<_> = by_image.iter().collect();
    let done: Vec<ImageResult> = images
        .par_iter()
        .map(|((scene_id, im_id), t)| {
            let (files, visib) = &scenes[scene_id];
            ctx.image(files, visib.as_ref().and_then(|v| v.get(im_id)), *im_id, t)
        })
        .collect::<Result<_>>()?;
    Ok(score(done, targets_source))
}

struct Context<'a> {
    backend: &'a dyn Backend,
    rows: &'a [ResultRow],
    library: &'a ModelLibrary,
    extras: &'a HashMap<u32, ModelExtras>,
    opts: &'a Bop19Options,
    ests: &'a HashMap<(u32, u32, u32), Vec<usize>>,
}

impl Context<'_> {
    fn image(
        &self,
        files: &SceneFiles,
        visib: Option<&Vec<f64>>,
        im_id: u32,
        targets: &[&Target],
    ) -> Result<ImageResult> {
        let scene_id = files.dir.scene_id;
        let insts = files.instances(im_id)?;
        // Valid ground truths: per target object, its inst_count most visible instances.
        let mut order: Vec<usize> = (0..insts.len()).collect();
        let fract = |g: usize| visib.and_then(|v| v.get(g)).copied().unwrap_or(1.0);
        order.sort_by(|&a, &b| fract(b).total_cmp(&fract(a)));
        let mut to_add: HashMap<u32, u32> =
            targets.iter().map(|t| (t.obj_id, t.inst_count)).collect();
        let mut gts: Vec<GroundTruth> = insts
            .iter()
            .map(|i| GroundTruth {
                obj_id: i.obj_id,
                valid: false,
            })
            .collect();
        for g in order {
            if let Some(n) = to_add.get_mut(&insts[g].obj_id) {
                if *n > 0 {
                    gts[g].valid = true;
                    *n -= 1;
                }
            }
        }
        // The estimates of each target: its inst_count best scores.
        let mut chosen: Vec<(u32, Vec<usize>)> = Vec::new();
        for t in targets {
            let Some(list) = self.ests.get(&(scene_id, im_id, t.obj_id)) else {
                continue;
            };
            let mut list = list.clone();
            list.sort_by(|&a, &b| self.rows[b].score.total_cmp(&self.rows[a].score));
            list.truncate(t.inst_count as usize);
            chosen.push((t.obj_id, list));
        }
        let mut out = ImageResult {
            gts,
            ests: Vec::new(),
            errors: Vec::new(),
        };
        if chosen.is_empty() {
            return Ok(out);
        }
        let cam = files.cameras.get(&im_id).ok_or_else(|| {
            Error::parse(files.dir.scene_camera(), im_id.to_string(), "image missing")
        })?;
        let depth = read_depth(&files.dir.depth(im_id))?;
        let camera = Camera::from_k(cam.k, depth.width, depth.height);
        let k = Intrinsics::from(&camera);
        let factors = DistanceFactors::new(&k, depth.width, depth.height);
        let dist_test = factors.distance(&depth.to_mm(cam.depth_scale).mm);
        let width_scale = 640.0 / depth.width as f64;
        let taus = fraction_thresholds();
        // Every render this image needs, in one backend call: each finite estimate, and each
        // ground truth some estimate's bounding-sphere projection overlaps.
        let mut renders = Vec::new();
        let mut est_render: HashMap<usize, usize> = HashMap::new();
        let mut gt_render: HashMap<usize, usize> = HashMap::new();
        let render = |model: usize, pose: Pose, renders: &mut Vec<DepthRender>| {
            let region = render_region(&self.library.models[model], &pose, &camera);
            renders.push(DepthRender {
                model,
                pose,
                camera,
                region,
            });
            renders.len() - 1
        };
        for (obj_id, list) in &chosen {
            let m = self
                .library
                .index_of(*obj_id)
                .expect("checked with the rows");
            let radius = 0.5 * self.extras[obj_id].diameter;
            for &row in list {
                let r = &self.rows[row];
                if !r.r.iter().chain(&r.t).all(|x| x.is_finite()) {
                    continue;
                }
                est_render.insert(row, render(m, r.pose(), &mut renders));
                let t = PoseD::from_rows(&r.r, &r.t).t;
                for (g, inst) in insts.iter().enumerate() {
                    let gt_pose = inst.pose.expect("read with poses");
                    if inst.obj_id == *obj_id
                        && !gt_render.contains_key(&g)
                        && sphere_projections_overlap(radius, t, gt_pose.translation.as_dvec3())
                    {
                        gt_render.insert(g, render(m, gt_pose, &mut renders));
                    }
                }
            }
        }
        let zs = self.backend.render_depth(self.library, &renders)?;
        let view = |k: usize| (renders[k].region, zs[k].as_slice());
        for (obj_id, list) in chosen {
            let model = self.library.get(obj_id).expect("checked with the rows");
            let ex = &self.extras[&obj_id];
            let pts = &model.mesh.vertices;
            for row in list {
                let r = &self.rows[row];
                let est = PoseD::from_rows(&r.r, &r.t);
                let first = out.errors.len();
                for (g, inst) in insts.iter().enumerate() {
                    if inst.obj_id != obj_id {
                        continue;
                    }
                    let gt = PoseD::from(&inst.pose.expect("read with poses"));
                    let (v, s, p) = match est_render.get(&row) {
                        None => (vec![1.0; taus.len()], f64::INFINITY, f64::INFINITY),
                        Some(&e) => {
                            let v = if sphere_projections_overlap(0.5 * ex.diameter, est.t, gt.t) {
                                let (test, dg, de) = union_distances(
                                    &factors,
                                    &dist_test,
                                    view(gt_render[&g]),
                                    view(e),
                                );
                                vsd(&test, &dg, &de, self.opts.vsd_delta, &taus, ex.diameter)
                            } else {
                                vec![1.0; taus.len()]
                            };
                            let s = if (est.t - gt.t).length() < ex.diameter {
                                mssd(&est, &gt, pts, &ex.symmetries)
                            } else {
                                f64::INFINITY
                            };
                            (v, s, mspd(&est, &gt, &k, pts, &ex.symmetries))
                        }
                    };
                    out.errors.push(EstimateError {
                        scene_id,
                        im_id,
                        obj_id,
                        row,
                        score: r.score,
                        gt_id: g,
                        vsd: v,
                        mssd: s,
                        mspd: p,
                    });
                }
                out.ests.push(Evaluated {
                    obj_id,
                    errors: first..out.errors.len(),
                    diameter: ex.diameter,
                    width_scale,
                });
            }
        }
        Ok(out)
    }
}

/// The distance images of the test depth and of two renders over the union of the renders'
/// regions (outside its region a render draws nothing, so the union is the whole image as far
/// as VSD goes).
fn union_distances(
    factors: &DistanceFactors,
    dist_test: &[f64],
    a: ((u32, u32, u32, u32), &[f32]),
    b: ((u32, u32, u32, u32), &[f32]),
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let ((au, av, aw, ah), az) = a;
    let ((bu, bv, bw, bh), bz) = b;
    let (u0, v0) = (au.min(bu), av.min(bv));
    let (u1, v1) = ((au + aw).max(bu + bw), (av + ah).max(bv + bh));
    let n = ((u1 - u0) * (v1 - v0)) as usize;
    let (mut t, mut da, mut db) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    let at = |(ru, rv, rw, rh): (u32, u32, u32, u32), z: &[f32], u: u32, v: u32| {
        if u >= ru && v >= rv && u < ru + rw && v < rv + rh {
            z[((v - rv) * rw + (u - ru)) as usize]
        } else {
            0.0
        }
    };
    for v in v0..v1 {
        for u in u0..u1 {
            t.push(dist_test[(v * factors.width + u) as usize]);
            da.push(factors.distance_at(u, v, at(a.0, az, u, v)));
            db.push(factors.distance_at(u, v, at(b.0, bz, u, v)));
        }
    }
    (t, da, db)
}

/// Matched counts per object of one threshold on one error.
fn matched(
    images: &[ImageResult],
    error: &dyn Fn(&Evaluated, &EstimateError) -> f64,
    th: f64,
) -> BTreeMap<u32, usize> {
    let mut tp = BTreeMap::new();
    for img in images {
        let mut taken = vec![false; img.gts.len()];
        for e in &img.ests {
            let mut best: Option<usize> = None;
            let mut best_err = th;
            for err in &img.errors[e.errors.clone()] {
                let g = err.gt_id;
                let x = error(e, err);
                if img.gts[g].valid && !taken[g] && x < best_err {
                    best = Some(g);
                    best_err = x;
                }
            }
            if let Some(g) = best {
                taken[g] = true;
                *tp.entry(e.obj_id).or_insert(0) += 1;
            }
        }
    }
    tp
}

fn score(images: Vec<ImageResult>, targets_source: String) -> Bop19Report {
    let mut targets: BTreeMap<u32, usize> = BTreeMap::new();
    for img in &images {
        for g in img.gts.iter().filter(|g| g.valid) {
            *targets.entry(g.obj_id).or_default() += 1;
        }
    }
    // Per object: summed recall of each metric over its thresholds, and the count.
    let mut sums: BTreeMap<u32, [f64; 3]> = targets.keys().map(|&o| (o, [0.0; 3])).collect();
    let mut overall = [0.0; 3];
    let total: usize = targets.values().sum();
    let mut add = |metric: usize, tp: BTreeMap<u32, usize>, weight: f64| {
        let all: usize = tp.values().sum();
        overall[metric] += weight * recall(all, total);
        for (o, s) in sums.iter_mut() {
            s[metric] += weight * recall(tp.get(o).copied().unwrap_or(0), targets[o]);
        }
    };
    let fractions = fraction_thresholds();
    for (t, _) in fractions.iter().enumerate() {
        for &th in &fractions {
            add(0, matched(&images, &|_, e| e.vsd[t], th), 0.01);
        }
    }
    for &th in &fractions {
        add(1, matched(&images, &|ev, e| e.mssd / ev.diameter, th), 0.1);
    }
    for &th in &pixel_thresholds() {
        add(
            2,
            matched(&images, &|ev, e| e.mspd * ev.width_scale, th),
            0.1,
        );
    }
    let recalls = |s: [f64; 3], n: usize| Recalls {
        ar: (s[0] + s[1] + s[2]) / 3.0,
        ar_vsd: s[0],
        ar_mssd: s[1],
        ar_mspd: s[2],
        targets: n,
    };
    let estimates = images.iter().map(|i| i.ests.len()).sum();
    Bop19Report {
        overall: recalls(overall, total),
        per_object: sums
            .iter()
            .map(|(o, s)| (o.to_string(), recalls(*s, targets[o])))
            .collect(),
        estimates,
        targets_source,
        errors: images.into_iter().flat_map(|i| i.errors).collect(),
    }
}

fn recall(tp: usize, targets: usize) -> f64 {
    if targets == 0 {
        0.0
    } else {
        tp as f64 / targets as f64
    }
}
