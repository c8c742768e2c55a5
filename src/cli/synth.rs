//! `certipose synth`: a synthetic BOP dataset with two estimators' predictions.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use certipose::synth::tof::Tof;
use certipose::synth::{
    detections_file, synthesize, Detector, Sensor, StructuredLight, SynthOptions, SYNTH_INFO,
};
use certipose::{Error, Result};

use super::common::{bundled_models, load_library};

/// Depth sensor models (`--sensor`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SensorArg {
    /// σ = 0.5 mm + 0.1 % of z, 1 % random dropouts, half of the pixels at depth jumps > 15 mm
    /// dropped
    Default,
    /// Exact rendered depth, quantized to the depth unit (0.1 mm) only, no dropouts ("sim")
    Ideal,
    /// σ_z = a·z² (--depth-noise-a), edge dropouts and flying pixels, 2 % dropouts ("real")
    StructuredLight,
    /// σ = (0.5 mm + 3e-6·z²)·(1 + 0.5·tan²θ), θ the incidence angle; whole millimetres
    Tof,
}

/// Segmentation models writing mask_detected/ (`--detector`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DetectorArg {
    /// Visible mask dilated by 0/1/2 px (p = 0.4/0.4/0.2) plus 0/1/2 stray blobs
    /// (p = 0.5/0.35/0.15) of radius 2–5 px
    Default,
    /// The visible mask itself (mask_detected = mask_visib; "sim")
    Perfect,
    /// Dilation 2–6 px, bleeding into touching instances, missed chunks ("real")
    Bleeding,
    /// Bleeding, milder: dilation 1–2 px, bleed 1–3 px, 3–12% missed
    Leaky,
}

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Models folder (BOP models/ layout); default: the bundled assets/models.
    #[arg(long, value_name = "DIR")]
    pub models: Option<PathBuf>,
    /// Output dataset folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Number of scenes (object arrangements).
    #[arg(long, default_value_t = 2)]
    pub scenes: u32,
    /// Images (viewpoints) per scene.
    #[arg(long, default_value_t = 4)]
    pub images: u32,
    /// Object instances per scene (every model once, then random repeats).
    #[arg(long, default_value_t = 5)]
    pub objects: u32,
    /// Random seed; equal seeds give identical datasets.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Keypoint noise levels σ (fractions of the diameter), comma-separated; one keypoint
    /// estimator (predictions/kp_s<σ>.csv + .keypoints.json) and one biased pose-only
    /// estimator (predictions/pose_s<σ>.csv) each.
    #[arg(long, value_delimiter = ',', default_value = "0.3")]
    pub sigmas: Vec<f32>,
    /// Image width in pixels.
    #[arg(long, default_value_t = 320)]
    pub width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 240)]
    pub height: u32,
    /// Focal length in pixels.
    #[arg(long, default_value_t = 300.0)]
    pub focal: f32,
    /// Split folder name.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Depth sensor model that turns the rendered depth into depth/*.png.
    ///
    /// default: Gaussian noise σ = 0.5 mm + 0.001·z, 1 % random dropouts, and half of the
    /// pixels at a depth discontinuity (a 4-neighbour without depth or 15 mm nearer/farther)
    /// dropped.
    /// ideal: the exact rendered depth, quantized to the depth unit (0.1 mm) only, no
    /// dropouts — the "sim" sensor.
    /// structured-light: σ_z = a·z² (--depth-noise-a; 6e-6 /mm gives 1.5 mm at 0.5 m and
    /// 6 mm at 1 m, as common RGB-D cameras); 2 % random dropouts; of the discontinuity
    /// pixels 15 % become flying pixels (depth z_near + t·(z_far − z_near), t ~ U(0.15, 0.85),
    /// between the nearest and farthest surface of the 3×3 neighbourhood: points floating
    /// between object and background) and 75 % are missing; the 1-pixel band where an object
    /// meets the table or empty space is missing as well (where the object rests on the table
    /// too).
    #[arg(long, value_enum, default_value_t = SensorArg::Default, verbatim_doc_comment)]
    pub sensor: SensorArg,
    /// a in σ_z = a·z² of --sensor structured-light, in 1/mm (z in mm); ≥ 0. [default: 6e-6]
    #[arg(long, value_name = "A", allow_hyphen_values = true)]
    pub depth_noise_a: Option<f32>,
    /// Segmentation model that writes mask_detected/ (read with `--masks mask_detected`) and
    /// the same masks as COCO RLE detections in detections_<split>.json (`--detections`).
    ///
    /// default: the visible mask dilated by 0/1/2 px (p = 0.4/0.4/0.2) plus 0/1/2 stray
    /// blobs (p = 0.5/0.35/0.15) of radius 2–5 px near the object.
    /// perfect: the visible mask itself (mask_detected = mask_visib) — the "sim" detector.
    /// bleeding: dilation by r px, r uniform in 2–6; each other instance touching the visible
    /// mask is bled into with p = 0.7 by k more px (k uniform in 3–8: its pixels within r + k
    /// join the mask); then f ~ U(0.05, 0.25) of the visible mask is erased: nothing
    /// (p = 0.15), one disk (0.30), two disks (0.25) or a straight band (0.30). Mean wrong-pixel
    /// fraction |M_det Δ M_visib| / |M_visib| about 0.8 at 320×240 and 0.45 at 640×480 (f =
    /// 600), against 0.1 for default; at 320×240 the default certificates reject nearly all.
    /// leaky: the same three errors, milder: dilation 1–2 px, touching instances bled into
    /// with p = 0.5 by 1–3 more px, 3–12% of the visible mask erased.
    ///
    /// synth_info.json at the dataset root records the sensor and detector settings and each
    /// instance's wrong-pixel fraction.
    #[arg(long, value_enum, default_value_t = DetectorArg::Default, verbatim_doc_comment)]
    pub detector: DetectorArg,
    /// Objects rest upright on the table (model +z up) with a uniformly random rotation about
    /// the vertical, instead of a uniformly random orientation — tabletop scenes, where the
    /// relative rotations a pose estimator must learn span fewer degrees of freedom.
    #[arg(long)]
    pub upright: bool,
}

impl SynthArgs {
    pub fn options(&self) -> Result<SynthOptions> {
        let sensor = match self.sensor {
            SensorArg::Default | SensorArg::Ideal | SensorArg::Tof
                if self.depth_noise_a.is_some() =>
            {
                return Err(Error::invalid(
                    "synth",
                    "--depth-noise-a",
                    "applies only to --sensor structured-light",
                ))
            }
            SensorArg::Default => Sensor::Default,
            SensorArg::Ideal => Sensor::Ideal,
            SensorArg::StructuredLight => {
                let mut p = StructuredLight::default();
                if let Some(a) = self.depth_noise_a {
                    p.depth_noise_a = a;
                }
                Sensor::StructuredLight(p)
            }
            SensorArg::Tof => Sensor::Tof(Tof::default()),
        };
        let detector = match self.detector {
            DetectorArg::Default => Detector::Default,
            DetectorArg::Perfect => Detector::Perfect,
            DetectorArg::Bleeding => Detector::Bleeding,
            DetectorArg::Leaky => Detector::Leaky,
        };
        Ok(SynthOptions {
            scenes: self.scenes,
            images: self.images,
            objects: self.objects,
            seed: self.seed,
            width: self.width,
            height: self.height,
            focal: self.focal,
            sigmas: self.sigmas.clone(),
            split: self.split.clone(),
            sensor,
            detector,
            upright: self.upright,
            ..SynthOptions::default()
        })
    }
}

pub fn run(args: SynthArgs) -> Result<()> {
    let options = args.options()?;
    let models = args.models.clone().unwrap_or_else(bundled_models);
    let library = load_library(&models)?;
    let summary = synthesize(&library, &models, &args.out, &options)?;
    say!(
        "wrote {}: {} images, {} instances, {} with predictions",
        args.out.display(),
        summary.images,
        summary.instances,
        summary.predicted
    );
    for (kp, kpj, pose) in &summary.predictions {
        say!(
            "  {}\n  {}\n  {}",
            kp.display(),
            kpj.display(),
            pose.display()
        );
    }
    say!(
        "  {} (sensor {}, detector {}, mean wrong-pixel fraction of mask_detected {:.3})",
        args.out.join(SYNTH_INFO).display(),
        options.sensor.name(),
        options.detector.name(),
        summary.mean_wrong_fract.unwrap_or(0.0)
    );
    say!(
        "  {} (mask_detected as RLE detections, score = IoU with mask_visib)",
        args.out.join(detections_file(&options.split)).display()
    );
    Ok(())
}
