//! `certipose render`: overlay pictures of chosen estimates of a `correct` run, for people to
//! inspect certificates by eye — the depth image, the detected mask, the posed CAD silhouette
//! before (red) and after (cyan) correction, and the observed points coloured inlier (yellow)
//! or outlier (magenta) of the corrected pose.

use std::collections::HashSet;
use std::path::PathBuf;

use clap::Args;

use certipose::bop::points::observed_points;
use certipose::bop::results::read_results;
use certipose::bop::SceneReader;
use certipose::experiment::overlay::{write_overlay, Overlay};
use certipose::math::Pose;
use certipose::pipeline::records::read_records;
use certipose::{Error, Result};

use super::common::{load_library, DatasetArgs, MaskArgs};

#[derive(Debug, Args)]
pub struct RenderArgs {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// The masks the `correct` run used.
    #[command(flatten)]
    pub masks: MaskArgs,
    /// The estimator's input predictions (the poses before correction).
    #[arg(long, value_name = "CSV")]
    pub predictions: PathBuf,
    /// certificates.jsonl of the `correct` run (the corrected poses and certificates).
    #[arg(long, value_name = "JSONL")]
    pub certificates: PathBuf,
    /// Which estimator of the run (its position in `--predictions` there).
    #[arg(long, default_value_t = 0)]
    pub estimator: usize,
    /// Rows (0-based, in the predictions CSV) to render; default: the first `--first`.
    #[arg(long, value_delimiter = ',')]
    pub rows: Vec<usize>,
    /// Without --rows: render the first N processed rows.
    #[arg(long, default_value_t = 8)]
    pub first: usize,
    /// Points within this fraction of D of the corrected model are drawn as inliers.
    #[arg(long, default_value_t = 0.04)]
    pub inlier_radius: f32,
    /// Output folder for the PNGs.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(a: RenderArgs) -> Result<()> {
    let library = load_library(&a.dataset.models_dir())?;
    let source = a.masks.source()?;
    let predictions = read_results(&a.predictions)?;
    let records: Vec<_> = read_records(&a.certificates)?
        .into_iter()
        .filter(|r| r.estimator == a.estimator && r.skipped.is_none())
        .collect();
    let chosen: Vec<_> = if a.rows.is_empty() {
        records.iter().take(a.first).collect()
    } else {
        let want: HashSet<usize> = a.rows.iter().copied().collect();
        records.iter().filter(|r| want.contains(&r.row)).collect()
    };
    if chosen.is_empty() {
        return Err(Error::invalid(
            a.certificates.display().to_string(),
            "rows",
            "no processed estimate matches",
        ));
    }
    let mut reader = SceneReader::new(&a.dataset.dataset, &a.dataset.split, &source);
    for rec in chosen {
        let what = format!("{} row {}", a.certificates.display(), rec.row);
        let before = predictions
            .get(rec.row)
            .ok_or_else(|| {
                Error::invalid(
                    &what,
                    "row",
                    format!("{} has {} rows", a.predictions.display(), predictions.len()),
                )
            })?
            .pose();
        let (Some(r), Some(t), Some(g)) = (rec.r, rec.t, rec.gt_index) else {
            return Err(Error::invalid(
                &what,
                "R/t/gt_index",
                "missing in the record",
            ));
        };
        let after = Pose::from_row_major(r, t);
        let model = library.get(rec.obj_id).ok_or_else(|| {
            Error::invalid(
                &what,
                "obj_id",
                format!("{} is not in the models folder", rec.obj_id),
            )
        })?;
        let image = reader.image(rec.scene_id, rec.im_id, &HashSet::from([rec.obj_id]))?;
        let mask = image
            .masks
            .get(g)
            .cloned()
            .flatten()
            .ok_or_else(|| Error::invalid(&what, "gt_index", "no such mask"))?;
        let points = observed_points(
            &image.camera,
            &mask,
            &image.depth,
            image.depth_scale,
            None,
            0,
        );
        let depth: Vec<f32> = image.depth_mm().mm;
        let path = a.out.join(format!(
            "overlay_s{:06}_im{:06}_obj{:06}_row{}_est{}_{}.png",
            rec.scene_id,
            rec.im_id,
            rec.obj_id,
            rec.row,
            rec.estimator,
            if rec.oc { "certified" } else { "not-certified" }
        ));
        write_overlay(
            &path,
            &Overlay {
                camera: &image.camera,
                depth: Some(&depth),
                mask: &mask,
                points: &points,
                model,
                before: &before,
                after: &after,
                inlier_radius_mm: a.inlier_radius * model.diameter,
            },
        )?;
        say!("{}", path.display());
    }
    Ok(())
}
