//! Estimates a depth sensor's noise σ_z(z) from its depth images alone: no labels, no models,
//! no calibration target.
//!
//! Method:
//! 1. **Patches.** Each image is tiled with small square patches ([`NoiseOptions::patch`]
//!    pixels on a side, every [`NoiseOptions::stride`] pixels). A patch with a missing (0),
//!    negative or non-finite pixel is skipped.
//! 2. **Local surface.** A quadratic surface `z = α + β·du + γ·dv + δ·du² + ε·dv² + ζ·du·dv`
//!    (du, dv: pixels from the patch centre) is fitted to each patch by least squares, and the
//!    residual standard deviation `s = sqrt(RSS / (n − p))` (n pixels, p = 6 parameters) is that
//!    patch's noise sample. The quadratic absorbs both the curvature of curved objects and the
//!    non-linearity of z across a slanted plane (for a plane 1/z, not z, is linear in (u, v)),
//!    so on smooth surfaces `s` measures noise, not shape. (A plane, p = 3, is an option.) On a
//!    full square grid the monomials `1, du, dv, du² − m, dv² − m, du·dv` are orthogonal, so the
//!    fit is six dot products per patch.
//! 3. **Rejection.** Patches across a depth discontinuity fit badly and usually fit steeply: a
//!    patch whose fitted surface is seen at more than [`NoiseOptions::max_incidence_deg`] from
//!    its view ray (computed from the fitted gradient and the intrinsics) is dropped. What
//!    remains that is not smooth (edges the gradient test missed, flying pixels, strongly
//!    curved rims) only inflates `s`, so each depth bin is summarised by a quantile of `s`
//!    ([`NoiseOptions::quantile`], the median by default) rather than by its mean: a fraction
//!    `ε` of inflated patches moves the median only to the `0.5/(1 − ε)` quantile of the clean
//!    ones. The quantile is made unbiased for Gaussian noise by dividing by the same quantile of
//!    `s/σ`, whose distribution is known: `s²(n − p)/σ² ~ χ²(n − p)` (the χ² quantile is
//!    computed exactly from the regularised incomplete gamma function). For heterogeneous
//!    noise (e.g. noise growing with the incidence angle) the bin's value is the noise of the
//!    median patch at that depth.
//! 4. **Quantisation.** Depth stored as integers of `depth_unit_mm` carries a rounding error
//!    of about `unit/√12` when the noise or the surface slope dithers it. It is part of the
//!    noise seen in the data and is reported as such (the fitted `c` absorbs it); for the fit's
//!    relative weights a bin's σ is floored at `unit/√12`, so bins below the quantisation level
//!    (a noise-free fronto-parallel surface rounds to exactly zero residual) cannot dominate
//!    the fit.
//! 5. **Bins and fit.** Patches are sorted by mean depth and cut into bins of equal width in
//!    log-depth ([`NoiseOptions::bin_ratio`]), adjacent bins merged until each holds at least
//!    [`NoiseOptions::min_patches_per_bin`] patches; every bin then weighs the same, whatever
//!    its patch count, because the requirement is relative accuracy at every depth present.
//!    `σ(z) = c + b·z + a·z²` is fitted to the bins' robust σ by least squares on the relative
//!    error, with `c, b, a ≥ 0`: the exact non-negative solution is the best of the
//!    unconstrained fits over the seven non-empty subsets of `{c, b, a}` whose coefficients are
//!    all non-negative (f64 throughout).
//!
//! Everything runs in a fixed order on one thread, so equal inputs give bit-identical results.
//! Too few smooth patches or depth bins is an `Err` with a one-line reason.
//!
//! Limitation: σ(z) is a function of depth alone. Where the typical incidence angle changes
//! abruptly with depth (a grazing floor at 1.4 m in front of a fronto-parallel wall at 1.5 m)
//! the per-bin values follow it but a quadratic cannot; [`NoiseEstimate::bins`] shows them.

use serde::{Deserialize, Serialize};

use super::camera::Camera;
use super::depth_map::DepthMap;

/// Depth noise σ_z(z) = c + b·z + a·z² (σ and z in mm), all coefficients ≥ 0.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseModel {
    /// Constant term, mm.
    pub c: f32,
    /// Linear term, mm per mm of depth.
    pub b: f32,
    /// Quadratic term, mm per mm² of depth.
    pub a: f32,
}

impl NoiseModel {
    /// No noise at all.
    pub const ZERO: NoiseModel = NoiseModel {
        c: 0.0,
        b: 0.0,
        a: 0.0,
    };

    /// σ_z at depth `z` (mm), in mm.
    #[inline]
    pub fn sigma(&self, z: f32) -> f32 {
        self.c + self.b * z + self.a * z * z
    }
}

/// One depth bin of an estimate: where it lies, what it rests on, what it measured.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct NoiseBin {
    /// Median mean-depth of the bin's patches, mm.
    pub z_mm: f32,
    /// Smooth patches in the bin.
    pub patches: usize,
    /// The bin's robust, bias-corrected σ (quantisation included), mm.
    pub sigma_mm: f32,
}

/// A noise estimate and what it rests on (for printing and `summary.json`).
#[derive(Clone, Debug, Serialize)]
pub struct NoiseEstimate {
    /// The fitted model.
    pub model: NoiseModel,
    /// Smooth patches used, over all bins.
    pub patches: usize,
    /// Per depth bin, in increasing depth: the values the model was fitted to.
    pub bins: Vec<NoiseBin>,
    /// Smallest and largest patch mean depth used, mm.
    pub z_range: (f32, f32),
    /// The quantisation step of the stored depth that was passed in, mm.
    pub depth_unit_mm: f32,
}

/// How [`estimate_noise`] samples and summarises the images.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseOptions {
    /// Side of a square patch, pixels (≥ 3; the residual needs `patch² − p ≥ 2`).
    pub patch: u32,
    /// Distance between patch origins, pixels (≥ 1; `patch` tiles without overlap).
    pub stride: u32,
    /// Fit a quadratic surface (6 parameters) rather than a plane (3).
    pub quadratic: bool,
    /// Quantile of the per-patch residual deviations summarising a bin, in (0, 1).
    pub quantile: f32,
    /// Patches whose fitted surface makes a larger angle with the view ray are dropped, degrees.
    pub max_incidence_deg: f32,
    /// Width of the finest depth bins as a ratio of depths (> 1).
    pub bin_ratio: f32,
    /// Smooth patches needed over all images.
    pub min_patches: usize,
    /// Smooth patches needed per bin (thinner bins are merged with their neighbours).
    pub min_patches_per_bin: usize,
    /// Bins needed for a fit.
    pub min_bins: usize,
}

impl Default for NoiseOptions {
    fn default() -> Self {
        NoiseOptions {
            patch: 7,
            stride: 7,
            quadratic: true,
            quantile: 0.5,
            max_incidence_deg: 85.0,
            bin_ratio: 1.05,
            min_patches: 200,
            min_patches_per_bin: 40,
            min_bins: 3,
        }
    }
}

/// Estimates the depth noise from `depths`, each with its camera intrinsics; `depth_unit_mm`
/// is the quantisation step of the stored integers (1 for depth stored in whole mm).
///
/// `Err` carries a one-line reason: unusable options or inputs (an image whose size disagrees
/// with its pixel count or its camera), or too little of the images allowing an estimate
/// (too few smooth patches, or too narrow a depth range for `min_bins` bins).
pub fn estimate_noise(
    depths: &[(&DepthMap, &Camera)],
    depth_unit_mm: f32,
    opts: &NoiseOptions,
) -> std::result::Result<NoiseEstimate, String> {
    check_options(opts)?;
    if !(depth_unit_mm.is_finite() && depth_unit_mm > 0.0) {
        return Err(format!(
            "depth unit {depth_unit_mm} mm: must be a positive number"
        ));
    }
    if depths.is_empty() {
        return Err("no depth images".to_string());
    }
    let basis = Basis::new(opts.patch as usize, opts.quadratic);
    let min_cos = f64::from(opts.max_incidence_deg).to_radians().cos();
    let mut patches: Vec<Patch> = Vec::new();
    for (i, (depth, camera)) in depths.iter().enumerate() {
        check_image(i, depth, camera)?;
        collect_patches(
            depth,
            camera,
            &basis,
            opts.stride as usize,
            min_cos,
            &mut patches,
        );
    }
    let size = opts.patch;
    if patches.len() < opts.min_patches.max(1) {
        return Err(format!(
            "only {} smooth {size}×{size} patches in {} depth image(s) (need {})",
            patches.len(),
            depths.len(),
            opts.min_patches
        ));
    }
    patches.sort_by(|p, q| p.z.total_cmp(&q.z).then(p.s.total_cmp(&q.s)));
    let groups = bin_ranges(
        &patches,
        f64::from(opts.bin_ratio),
        opts.min_patches_per_bin,
    );
    let (z_lo, z_hi) = (patches[0].z, patches[patches.len() - 1].z);
    if groups.len() < opts.min_bins {
        return Err(format!(
            "{} smooth patches span only {:.0}–{:.0} mm: {} depth bin(s) of ≥{} patches (need {})",
            patches.len(),
            z_lo,
            z_hi,
            groups.len(),
            opts.min_patches_per_bin,
            opts.min_bins
        ));
    }
    let dof = (basis.n - basis.p) as f64;
    let q = f64::from(opts.quantile);
    let correction = chi2_quantile(dof, q) / dof;
    let correction = correction.sqrt();
    let mut bins = Vec::with_capacity(groups.len());
    let mut s_sorted: Vec<f64> = Vec::new();
    for range in &groups {
        let members = &patches[range.clone()];
        s_sorted.clear();
        s_sorted.extend(members.iter().map(|p| p.s));
        s_sorted.sort_by(f64::total_cmp);
        let zs: Vec<f64> = members.iter().map(|p| p.z).collect();
        bins.push(NoiseBin {
            z_mm: quantile_sorted(&zs, 0.5) as f32,
            patches: members.len(),
            sigma_mm: (quantile_sorted(&s_sorted, q) / correction) as f32,
        });
    }
    let floor = f64::from(depth_unit_mm) / 12f64.sqrt();
    let model = fit_model(&bins, floor);
    Ok(NoiseEstimate {
        model,
        patches: groups.iter().map(|r| r.len()).sum(),
        bins,
        z_range: (z_lo as f32, z_hi as f32),
        depth_unit_mm,
    })
}

fn check_options(o: &NoiseOptions) -> std::result::Result<(), String> {
    let p = if o.quadratic { 6 } else { 3 };
    let n = u64::from(o.patch) * u64::from(o.patch);
    if o.patch < 3 || o.patch > 64 || n < p + 2 {
        return Err(format!(
            "noise options: patch {} px: must be 3 to 64",
            o.patch
        ));
    }
    if o.stride == 0 {
        return Err("noise options: stride 0 px: must be at least 1".to_string());
    }
    if !(o.quantile > 0.0 && o.quantile < 1.0) {
        return Err(format!(
            "noise options: quantile {}: must lie strictly between 0 and 1",
            o.quantile
        ));
    }
    if !(o.max_incidence_deg > 0.0 && o.max_incidence_deg <= 90.0) {
        return Err(format!(
            "noise options: max incidence {}°: must lie in (0, 90]",
            o.max_incidence_deg
        ));
    }
    if !(o.bin_ratio > 1.0 && o.bin_ratio.is_finite()) {
        return Err(format!(
            "noise options: bin ratio {}: must be a number above 1",
            o.bin_ratio
        ));
    }
    if o.min_patches_per_bin == 0 || o.min_bins == 0 {
        return Err("noise options: min patches per bin and min bins must be at least 1".into());
    }
    Ok(())
}

fn check_image(i: usize, depth: &DepthMap, camera: &Camera) -> std::result::Result<(), String> {
    let (w, h) = (depth.width, depth.height);
    let pixels = (w as usize).checked_mul(h as usize);
    if pixels != Some(depth.mm.len()) {
        return Err(format!(
            "depth image {i}: {w}×{h} but {} values",
            depth.mm.len()
        ));
    }
    if (camera.width, camera.height) != (w, h) {
        return Err(format!(
            "depth image {i}: {w}×{h} but its camera is {}×{}",
            camera.width, camera.height
        ));
    }
    let ok = |x: f32| x.is_finite();
    let usable = ok(camera.fx)
        && ok(camera.fy)
        && camera.fx > 0.0
        && camera.fy > 0.0
        && ok(camera.cx)
        && ok(camera.cy);
    if !usable {
        return Err(format!(
            "depth image {i}: camera intrinsics fx {} fy {} cx {} cy {} are unusable",
            camera.fx, camera.fy, camera.cx, camera.cy
        ));
    }
    Ok(())
}

/// One smooth patch: mean depth and residual standard deviation, mm.
#[derive(Clone, Copy, Debug)]
struct Patch {
    z: f64,
    s: f64,
}

/// The orthogonal least-squares basis of a full `size × size` patch: `phi[k][i]` for basis
/// function k (after the constant) at pixel i (row-major), with `1 / |phi_k|²`.
struct Basis {
    size: usize,
    n: usize,
    p: usize,
    phi: Vec<Vec<f64>>,
    inv_norm2: Vec<f64>,
}

impl Basis {
    fn new(size: usize, quadratic: bool) -> Self {
        let half = (size as f64 - 1.0) / 2.0;
        let d: Vec<f64> = (0..size).map(|i| i as f64 - half).collect();
        let m2 = d.iter().map(|x| x * x).sum::<f64>() / size as f64;
        let count = if quadratic { 5 } else { 2 };
        let mut phi = vec![Vec::with_capacity(size * size); count];
        for dv in &d {
            for du in &d {
                let f = [*du, *dv, du * du - m2, dv * dv - m2, du * dv];
                for (k, column) in phi.iter_mut().enumerate() {
                    column.push(f[k]);
                }
            }
        }
        let inv_norm2 = phi
            .iter()
            .map(|c| 1.0 / c.iter().map(|x| x * x).sum::<f64>())
            .collect();
        Basis {
            size,
            n: size * size,
            p: count + 1,
            phi,
            inv_norm2,
        }
    }
}

/// Appends the smooth patches of one image (checked by [`check_image`]) to `out`.
fn collect_patches(
    depth: &DepthMap,
    camera: &Camera,
    basis: &Basis,
    stride: usize,
    min_cos: f64,
    out: &mut Vec<Patch>,
) {
    let (w, h) = (depth.width as usize, depth.height as usize);
    let size = basis.size;
    if w < size || h < size {
        return;
    }
    let dof = (basis.n - basis.p) as f64;
    let half = (size as f64 - 1.0) / 2.0;
    let (fx, fy) = (f64::from(camera.fx), f64::from(camera.fy));
    let (cx, cy) = (f64::from(camera.cx), f64::from(camera.cy));
    let mut y = vec![0.0f64; basis.n];
    for v0 in (0..=h - size).step_by(stride) {
        'patch: for u0 in (0..=w - size).step_by(stride) {
            for r in 0..size {
                let row = &depth.mm[(v0 + r) * w + u0..(v0 + r) * w + u0 + size];
                for (c, &z) in row.iter().enumerate() {
                    if !(z.is_finite() && z > 0.0) {
                        continue 'patch;
                    }
                    y[r * size + c] = f64::from(z);
                }
            }
            let mean = y.iter().sum::<f64>() / basis.n as f64;
            let mut rss = y.iter().map(|z| (z - mean) * (z - mean)).sum::<f64>();
            let mut coef = [0.0f64; 2];
            for (k, column) in basis.phi.iter().enumerate() {
                let dot: f64 = column.iter().zip(&y).map(|(f, z)| f * (z - mean)).sum();
                rss -= dot * dot * basis.inv_norm2[k];
                if k < 2 {
                    coef[k] = dot * basis.inv_norm2[k];
                }
            }
            let s = (rss.max(0.0) / dof).sqrt();
            if !(s.is_finite() && mean.is_finite()) {
                continue;
            }
            // The fitted surface at the patch centre: X(u, v) = z(u, v)·ray(u, v), with
            // tangents dX/du = z_u·ray + z·(1/fx, 0, 0) and dX/dv = z_v·ray + z·(0, 1/fy, 0).
            let ray = [
                (u0 as f64 + half - cx) / fx,
                (v0 as f64 + half - cy) / fy,
                1.0,
            ];
            let tu = [coef[0] * ray[0] + mean / fx, coef[0] * ray[1], coef[0]];
            let tv = [coef[1] * ray[0], coef[1] * ray[1] + mean / fy, coef[1]];
            let normal = [
                tu[1] * tv[2] - tu[2] * tv[1],
                tu[2] * tv[0] - tu[0] * tv[2],
                tu[0] * tv[1] - tu[1] * tv[0],
            ];
            let dot = normal[0] * ray[0] + normal[1] * ray[1] + normal[2] * ray[2];
            let norms = (normal.iter().map(|x| x * x).sum::<f64>()
                * ray.iter().map(|x| x * x).sum::<f64>())
            .sqrt();
            // NaN (a degenerate normal) fails the test and drops the patch.
            if !(dot.abs() >= min_cos * norms && norms > 0.0) {
                continue;
            }
            out.push(Patch { z: mean, s });
        }
    }
}

/// Index ranges of `patches` (sorted by depth) forming the bins: fine bins `ratio` wide in
/// depth, each closed at a fine-bin boundary once it holds `min` patches; a short tail joins
/// the last bin.
fn bin_ranges(patches: &[Patch], ratio: f64, min: usize) -> Vec<std::ops::Range<usize>> {
    let mut ranges: Vec<std::ops::Range<usize>> = Vec::new();
    let Some(first) = patches.first() else {
        return ranges;
    };
    let z0 = first.z;
    let step = ratio.ln();
    let fine = |z: f64| ((z / z0).ln() / step).floor();
    let mut start = 0;
    for i in 1..patches.len() {
        if i - start >= min && fine(patches[i].z) != fine(patches[i - 1].z) {
            ranges.push(start..i);
            start = i;
        }
    }
    let tail = start..patches.len();
    if tail.len() >= min {
        ranges.push(tail);
    } else if let Some(last) = ranges.last_mut() {
        last.end = patches.len();
    }
    ranges
}

/// The `q` quantile of sorted, non-empty `x`, linearly interpolated between order statistics.
fn quantile_sorted(x: &[f64], q: f64) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let h = q * (x.len() - 1) as f64;
    let i = (h.floor() as usize).min(x.len() - 1);
    let j = (i + 1).min(x.len() - 1);
    x[i] + (h - i as f64) * (x[j] - x[i])
}

/// `σ(z) = c + b·z + a·z²`, `c, b, a ≥ 0`, minimising `Σ ((σ(z_i) − σ_i) / max(σ_i, floor))²`
/// over the bins: the best feasible unconstrained fit over the non-empty subsets of terms.
fn fit_model(bins: &[NoiseBin], floor: f64) -> NoiseModel {
    const Z_REF: f64 = 1000.0; // depth in metres keeps the normal equations well scaled
    let rows: Vec<([f64; 3], f64, f64)> = bins
        .iter()
        .map(|b| {
            let z = f64::from(b.z_mm) / Z_REF;
            let sigma = f64::from(b.sigma_mm);
            let w = 1.0 / sigma.max(floor).max(1e-12);
            ([1.0, z, z * z], sigma, w)
        })
        .collect();
    let mut best: Option<(f64, [f64; 3])> = None;
    for subset in 1u32..8 {
        let terms: Vec<usize> = (0..3).filter(|k| subset & (1 << k) != 0).collect();
        let m = terms.len();
        let mut ata = [[0.0f64; 3]; 3];
        let mut atb = [0.0f64; 3];
        for (f, sigma, w) in &rows {
            for (i, &ti) in terms.iter().enumerate() {
                for (j, &tj) in terms.iter().enumerate() {
                    ata[i][j] += w * w * f[ti] * f[tj];
                }
                atb[i] += w * w * f[ti] * sigma;
            }
        }
        let Some(x) = solve(&mut ata, &mut atb, m) else {
            continue;
        };
        if x[..m].iter().any(|&v| v.is_nan() || v < 0.0) {
            continue;
        }
        let mut coef = [0.0f64; 3];
        for (i, &t) in terms.iter().enumerate() {
            coef[t] = x[i];
        }
        let cost: f64 = rows
            .iter()
            .map(|(f, sigma, w)| {
                let r = (coef[0] * f[0] + coef[1] * f[1] + coef[2] * f[2] - sigma) * w;
                r * r
            })
            .sum();
        if best.is_none_or(|(c, _)| cost < c) {
            best = Some((cost, coef));
        }
    }
    match best {
        Some((_, k)) => NoiseModel {
            c: k[0] as f32,
            b: (k[1] / Z_REF) as f32,
            a: (k[2] / (Z_REF * Z_REF)) as f32,
        },
        None => NoiseModel::ZERO,
    }
}

/// Solves the leading `m × m` system by Gaussian elimination with partial pivoting; `None`
/// when it is singular or not finite.
fn solve(a: &mut [[f64; 3]; 3], b: &mut [f64; 3], m: usize) -> Option<[f64; 3]> {
    let scale = (0..m).map(|i| a[i][i].abs()).fold(0.0, f64::max);
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    for col in 0..m {
        let pivot = (col..m).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        let pv = a[pivot][col].abs();
        if pv.is_nan() || pv <= 1e-12 * scale {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..m {
            let f = a[row][col] / a[col][col];
            for k in col..m {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0f64; 3];
    for row in (0..m).rev() {
        let tail: f64 = (row + 1..m).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - tail) / a[row][row];
    }
    x[..m].iter().all(|v| v.is_finite()).then_some(x)
}

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms; relative error ~1e-15).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x)Γ(1 − x) = π / sin(πx).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + 7.5;
    let mut sum = G[0];
    for (i, g) in G.iter().enumerate().skip(1) {
        sum += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + sum.ln()
}

/// The regularised lower incomplete gamma function P(a, x), a > 0 (series below a + 1, Lentz's
/// continued fraction above).
fn gamma_p(a: f64, x: f64) -> f64 {
    if x.is_nan() || x <= 0.0 {
        return 0.0;
    }
    let log_prefix = -x + a * x.ln() - ln_gamma(a);
    if x < a + 1.0 {
        let (mut term, mut sum) = (1.0 / a, 1.0 / a);
        for n in 1..1000 {
            term *= x / (a + n as f64);
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        (sum * log_prefix.exp()).min(1.0)
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..1000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-15 {
                break;
            }
        }
        (1.0 - log_prefix.exp() * h).max(0.0)
    }
}

/// The `q` quantile of χ²(ν), by bisection on its CDF (q in (0, 1), ν > 0).
fn chi2_quantile(nu: f64, q: f64) -> f64 {
    let cdf = |x: f64| gamma_p(nu / 2.0, x / 2.0);
    let mut hi = nu + 10.0 * (2.0 * nu).sqrt() + 10.0;
    while cdf(hi) < q && hi < 1e12 {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < q {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-14 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;
    use std::sync::OnceLock;

    const W: u32 = 640;
    const H: u32 = 480;
    const Z_CHECK: [f64; 4] = [500.0, 800.0, 1100.0, 1400.0];
    const IMAGES: usize = 4;

    fn camera() -> Camera {
        Camera {
            fx: 570.0,
            fy: 570.0,
            cx: 320.0,
            cy: 240.0,
            width: W,
            height: H,
        }
    }

    fn ray(u: u32, v: u32) -> [f64; 3] {
        [(u as f64 - 320.0) / 570.0, (v as f64 - 240.0) / 570.0, 1.0]
    }

    fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    /// A noise-free render: depth (0 = nothing), cosine of the incidence angle, and for a pixel
    /// on a depth discontinuity the depth halfway to the other side (0 elsewhere).
    struct Render {
        z: Vec<f64>,
        cos: Vec<f64>,
        halfway: Vec<f64>,
    }

    enum Surface {
        /// The plane m·X = 1 (so 1/z = m·ray), where its depth is at most `z_max` and, if
        /// given, inside the pixel rectangle [u0, v0, u1, v1).
        Plane {
            m: [f64; 3],
            z_max: f64,
            rect: Option<[u32; 4]>,
        },
        Sphere {
            c: [f64; 3],
            r: f64,
        },
        /// A cylinder whose axis is parallel to the camera's y axis through (x, ·, z), between
        /// heights y0 < y1.
        Cylinder {
            x: f64,
            z: f64,
            r: f64,
            y0: f64,
            y1: f64,
        },
    }

    /// Depth and cosine of the incidence angle where the ray through pixel (u, v) meets `s`.
    fn hit(s: &Surface, u: u32, v: u32) -> Option<(f64, f64)> {
        let d = ray(u, v);
        let len = dot(d, d).sqrt();
        match *s {
            Surface::Plane { m, z_max, rect } => {
                if let Some([u0, v0, u1, v1]) = rect {
                    if u < u0 || u >= u1 || v < v0 || v >= v1 {
                        return None;
                    }
                }
                let md = dot(m, d);
                (md > 0.0 && 1.0 / md <= z_max).then(|| (1.0 / md, md / (dot(m, m).sqrt() * len)))
            }
            Surface::Sphere { c, r } => {
                let (a, b, cc) = (dot(d, d), dot(d, c), dot(c, c) - r * r);
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let t = (b - disc.sqrt()) / a;
                let n = [(t * d[0] - c[0]) / r, (t * d[1] - c[1]) / r, (t - c[2]) / r];
                (t > 0.0).then(|| (t, dot(n, d).abs() / len))
            }
            Surface::Cylinder { x, z, r, y0, y1 } => {
                let a = d[0] * d[0] + 1.0;
                let b = d[0] * x + z;
                let cc = x * x + z * z - r * r;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let t = (b - disc.sqrt()) / a;
                let y = t * d[1];
                let n = [(t * d[0] - x) / r, 0.0, (t - z) / r];
                (t > 0.0 && y >= y0 && y <= y1).then(|| (t, dot(n, d).abs() / len))
            }
        }
    }

    fn render(scene: &[Surface]) -> Render {
        let n = (W * H) as usize;
        let (mut z, mut cos) = (vec![0.0; n], vec![1.0; n]);
        for v in 0..H {
            for u in 0..W {
                let i = (v * W + u) as usize;
                for s in scene {
                    if let Some((t, c)) = hit(s, u, v) {
                        if z[i] == 0.0 || t < z[i] {
                            (z[i], cos[i]) = (t, c);
                        }
                    }
                }
            }
        }
        let mut halfway = vec![0.0; n];
        for v in 0..H as i64 {
            for u in 0..W as i64 {
                let i = (v * W as i64 + u) as usize;
                if z[i] == 0.0 {
                    continue;
                }
                let mut best = 0.0f64;
                for (du, dv) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    let (uu, vv) = (u + du, v + dv);
                    if uu < 0 || vv < 0 || uu >= W as i64 || vv >= H as i64 {
                        continue;
                    }
                    let zq = z[(vv * W as i64 + uu) as usize];
                    let diff = zq - z[i];
                    let jump = diff.abs() > (0.03 * z[i].max(zq)).max(15.0);
                    if zq > 0.0 && jump && diff.abs() > best.abs() {
                        best = diff;
                    }
                }
                if best != 0.0 {
                    halfway[i] = z[i] + 0.5 * best;
                }
            }
        }
        Render { z, cos, halfway }
    }

    /// Spheres (radius 30–60 mm) and a cylinder in front of the planes, shifted per variant.
    fn objects(k: usize) -> Vec<Surface> {
        let (dx, dy) = (40.0 * k as f64 - 60.0, 10.0 * k as f64);
        let mut s: Vec<Surface> = [
            (-120.0, 120.0, 700.0, 50.0),
            (150.0, 60.0, 1000.0, 60.0),
            (0.0, -100.0, 1200.0, 40.0),
            (-250.0, 190.0, 520.0, 30.0),
        ]
        .iter()
        .map(|&(x, y, z, r)| Surface::Sphere {
            c: [x + dx, y + dy, z],
            r,
        })
        .collect();
        s.push(Surface::Cylinder {
            x: 200.0 - 30.0 * k as f64,
            z: 650.0,
            r: 35.0,
            y0: -20.0,
            y1: 160.0,
        });
        s
    }

    /// The tabletop scene: a table plane over the bottom half, 500 mm at the bottom row to
    /// 1400 mm at its far edge (the image centre row), seen at 54–78° incidence; a back wall
    /// at 1480–1630 mm; the objects of [`objects`].
    fn table_scene(k: usize) -> Vec<Surface> {
        let a = 1.0 / 1400.0;
        let b = (1.0 / 500.0 - a) * 570.0 / 240.0;
        let mut s = vec![
            Surface::Plane {
                m: [[0.0, 1e-4, -1e-4, 5e-5][k], b, a],
                z_max: 1400.0,
                rect: None,
            },
            Surface::Plane {
                m: [[5e-5, -5e-5, 3e-5, -2e-5][k], 0.0, 1.0 / 1550.0],
                z_max: f64::INFINITY,
                rect: None,
            },
        ];
        s.extend(objects(k));
        s
    }

    /// A folded screen: 8 × 4 rectangular facets of 80 × 120 px, each a plane turned ±45°
    /// (plus 2° per variant) about the vertical axis, centred at depths spread over
    /// 450–1450 mm; the objects of [`objects`]; nothing (out of range) behind.
    fn facet_scene(k: usize) -> Vec<Surface> {
        let mut s = Vec::new();
        for j in 0..4u32 {
            for i in 0..8u32 {
                let idx = (i + 8 * j) as usize;
                let zc = 450.0 + 1000.0 * ((idx * 13 + k * 5) % 32) as f64 / 31.0;
                let sign = if (i + j) % 2 == 0 { 1.0 } else { -1.0 };
                let phi = (45.0 + k as f64).to_radians();
                let c = ray(80 * i + 40, 120 * j + 60);
                let len = dot(c, c).sqrt();
                let c_hat = [c[0] / len, c[1] / len, c[2] / len];
                // e: unit, horizontal, perpendicular to the central ray (y × c).
                let h = (c_hat[0] * c_hat[0] + c_hat[2] * c_hat[2]).sqrt();
                let e = [c_hat[2] / h, 0.0, -c_hat[0] / h];
                let n = [
                    -phi.cos() * c_hat[0] + sign * phi.sin() * e[0],
                    -phi.cos() * c_hat[1] + sign * phi.sin() * e[1],
                    -phi.cos() * c_hat[2] + sign * phi.sin() * e[2],
                ];
                let p0 = [zc * c[0], zc * c[1], zc];
                let np = dot(n, p0);
                s.push(Surface::Plane {
                    m: [n[0] / np, n[1] / np, n[2] / np],
                    z_max: f64::INFINITY,
                    rect: Some([80 * i, 120 * j, 80 * i + 80, 120 * j + 120]),
                });
            }
        }
        s.extend(objects(k));
        s
    }

    fn table_renders() -> &'static [Render] {
        static R: OnceLock<Vec<Render>> = OnceLock::new();
        R.get_or_init(|| (0..IMAGES).map(|k| render(&table_scene(k))).collect())
    }

    fn facet_renders() -> &'static [Render] {
        static R: OnceLock<Vec<Render>> = OnceLock::new();
        R.get_or_init(|| (0..IMAGES).map(|k| render(&facet_scene(k))).collect())
    }

    /// A sensor's view of `r`: 10% of the discontinuity pixels fly halfway to the other side,
    /// Gaussian noise σ(z, cos θ), rounding to whole mm, 1% dropouts.
    fn sense(r: &Render, sigma: &dyn Fn(f64, f64) -> f64, seed: u64) -> DepthMap {
        let mut rng = Rng::new(seed);
        let mm = (0..r.z.len())
            .map(|i| {
                let (fly, noise, drop) = (rng.f64(), f64::from(rng.normal()), rng.f64());
                if r.z[i] == 0.0 || drop < 0.01 {
                    return 0.0;
                }
                let z = if r.halfway[i] > 0.0 && fly < 0.1 {
                    r.halfway[i]
                } else {
                    r.z[i]
                };
                (z + sigma(z, r.cos[i]) * noise).round().max(0.0) as f32
            })
            .collect();
        DepthMap {
            width: W,
            height: H,
            mm,
        }
    }

    fn estimate(
        renders: &[Render],
        sigma: &dyn Fn(f64, f64) -> f64,
        seed: u64,
        opts: &NoiseOptions,
    ) -> NoiseEstimate {
        let cam = camera();
        let maps: Vec<DepthMap> = renders
            .iter()
            .enumerate()
            .map(|(k, r)| sense(r, sigma, seed * 100 + k as u64))
            .collect();
        let input: Vec<(&DepthMap, &Camera)> = maps.iter().map(|m| (m, &cam)).collect();
        let start = std::time::Instant::now();
        let est = estimate_noise(&input, 1.0, opts).expect("estimate");
        eprintln!(
            "estimate_noise on {} images: {:.1} ms, {} patches, {} bins, z {:.0}–{:.0} mm, \
             model c {:.4} b {:.3e} a {:.3e}",
            maps.len(),
            start.elapsed().as_secs_f64() * 1e3,
            est.patches,
            est.bins.len(),
            est.z_range.0,
            est.z_range.1,
            est.model.c,
            est.model.b,
            est.model.a
        );
        est
    }

    /// Prints true and estimated σ at [`Z_CHECK`] and returns the depths where the estimate is
    /// off by more than `tolerance` (relative).
    fn compare(
        label: &str,
        est: &NoiseEstimate,
        truth: &dyn Fn(f64) -> f64,
        tolerance: f64,
    ) -> Vec<String> {
        let mut bad = Vec::new();
        for z in Z_CHECK {
            let (t, e) = (truth(z), f64::from(est.model.sigma(z as f32)));
            let rel = e / t - 1.0;
            eprintln!(
                "{label:<28} z {z:>5.0}  true {t:>7.3}  est {e:>7.3}  {:+6.1}%",
                100.0 * rel
            );
            if rel.abs() > tolerance || !e.is_finite() {
                bad.push(format!("{label} at {z} mm: true {t:.3}, estimated {e:.3}"));
            }
        }
        bad
    }

    /// The models σ(z) = c + b·z + a·z² of the brief, σ in mm.
    const MODELS: [(&str, [f64; 3]); 4] = [
        ("0.5 + 0.001 z", [0.5, 1e-3, 0.0]),
        ("3e-6 z^2", [0.0, 0.0, 3e-6]),
        ("6e-6 z^2", [0.0, 0.0, 6e-6]),
        ("1.2e-5 z^2", [0.0, 0.0, 1.2e-5]),
    ];

    /// On the tabletop scene (grazing table, back wall, spheres, a cylinder, discontinuities
    /// with flying pixels, 1% dropouts, whole-mm rounding), four images per model: the fitted
    /// σ(z) is within 25% of the true σ(z) at 500, 800, 1100 and 1400 mm, and every bin's robust
    /// σ within 15% of the noise the data carries, `sqrt(σ(z)² + 1/12)` (1 mm rounding).
    #[test]
    fn linear_and_quadratic_models_are_recovered_within_25_percent() {
        let opts = NoiseOptions::default();
        let mut bad = Vec::new();
        for (m, (label, [c, b, a])) in MODELS.iter().enumerate() {
            let sigma = move |z: f64| c + b * z + a * z * z;
            let est = estimate(table_renders(), &|z, _| sigma(z), m as u64 + 1, &opts);
            assert!(
                est.z_range.0 <= 520.0 && est.z_range.1 >= 1400.0,
                "{:?}",
                est.z_range
            );
            assert!(est.bins.len() >= 10, "{} bins", est.bins.len());
            assert_eq!(
                est.patches,
                est.bins.iter().map(|b| b.patches).sum::<usize>()
            );
            assert!(est.bins.windows(2).all(|w| w[0].z_mm < w[1].z_mm));
            for bin in &est.bins {
                assert!(bin.patches >= opts.min_patches_per_bin, "{bin:?}");
                let seen = (sigma(f64::from(bin.z_mm)).powi(2) + 1.0 / 12.0).sqrt();
                let rel = f64::from(bin.sigma_mm) / seen - 1.0;
                if rel.abs() > 0.15 {
                    bad.push(format!("{label}: {bin:?} vs {seen:.3}"));
                }
            }
            bad.extend(compare(label, &est, &sigma, 0.25));
        }
        assert!(bad.is_empty(), "{bad:#?}");
    }

    /// The brief's incidence-angle model: σ = (0.5 + 2e-6·z²)·(1 + 0.5·tan²θ), θ clipped at 75°.
    fn incidence(z: f64, cos: f64) -> f64 {
        let c = cos.max(75f64.to_radians().cos());
        (0.5 + 2e-6 * z * z) * (1.0 + 0.5 * (1.0 - c * c) / (c * c))
    }

    /// Median of the true σ over the pixels within ±3% of depth `z` that are not on a
    /// discontinuity: at (nearly) one depth σ grows with θ, so this is the noise at the
    /// scene's median incidence angle at that depth.
    fn median_truth(renders: &[Render], z: f64, sigma: &dyn Fn(f64, f64) -> f64) -> f64 {
        let mut v: Vec<f64> = renders
            .iter()
            .flat_map(|r| {
                (0..r.z.len())
                    .filter(move |&i| {
                        r.z[i] > 0.0 && r.halfway[i] == 0.0 && (r.z[i] / z - 1.0).abs() <= 0.03
                    })
                    .map(move |i| sigma(r.z[i], r.cos[i]))
            })
            .collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    }

    /// The incidence-angle model on the folded screen (facets at 45–48° to their view rays at
    /// every depth from 450 to 1450 mm, plus the spheres and the cylinder): the truth compared
    /// with is the noise at the scene's median incidence angle at that depth
    /// ([`median_truth`]), because a bin's median patch is what the estimator reports for
    /// heterogeneous noise. Here that is σ(z, θ = 0) times 1.55–1.58 at every checked depth
    /// (asserted, so that the comparison stays meaningful): a depth-only model can represent
    /// it, and the fit must land within 25%.
    #[test]
    fn incidence_model_is_recovered_at_the_median_angle() {
        let renders = facet_renders();
        for z in Z_CHECK {
            let factor = median_truth(renders, z, &incidence) / incidence(z, 1.0);
            assert!((1.45..1.7).contains(&factor), "factor {factor} at {z} mm");
        }
        let est = estimate(renders, &incidence, 9, &NoiseOptions::default());
        let bad = compare(
            "incidence, facets",
            &est,
            &|z| median_truth(renders, z, &incidence),
            0.25,
        );
        assert!(bad.is_empty(), "{bad:#?}");
    }

    /// The incidence-angle model on the tabletop scene, where the typical angle jumps with
    /// depth: the table is seen at 54° (500 mm) to 78° (1400 mm), σ up to 8× its θ = 0 value,
    /// and the wall behind it at 1480–1630 mm nearly head-on. No σ(z) = c + b·z + a·z² follows
    /// that (the fit is not checked), but each bin must: every bin's robust σ is within 25% of
    /// the noise at the median incidence angle at its depth. A low quantile instead of the
    /// median fails here (bins where the spheres' lower-angle patches mix with the table's).
    #[test]
    fn bins_follow_the_median_angle_on_a_grazing_table() {
        let renders = table_renders();
        let est = estimate(renders, &incidence, 10, &NoiseOptions::default());
        let mut bad = Vec::new();
        for bin in &est.bins {
            let truth = median_truth(renders, f64::from(bin.z_mm), &incidence);
            let rel = f64::from(bin.sigma_mm) / truth - 1.0;
            eprintln!(
                "incidence, table bin z {:>5.0}  n {:>5}  true {truth:>7.3}  est {:>7.3}  {:+6.1}%",
                bin.z_mm,
                bin.patches,
                bin.sigma_mm,
                100.0 * rel
            );
            if rel.is_nan() || rel.abs() > 0.25 {
                bad.push(format!("{bin:?} vs {truth:.3}"));
            }
        }
        assert!(bad.is_empty(), "{bad:#?}");
    }

    /// A plane 1/z = m·ray slanted in u and v: depth 740–1540 mm over the image.
    fn slanted_plane() -> Render {
        render(&[Surface::Plane {
            m: [4e-4, 3e-4, 1e-3],
            z_max: f64::INFINITY,
            rect: None,
        }])
    }

    /// Noise-free depth, rounded to whole mm: the rounding error on a slanted plane is what the
    /// data carries, about 1/√12 = 0.289 mm; the estimate is that within 40% and the fit does
    /// not blow up. Fronto-parallel walls at whole-mm depths round to exactly zero residual:
    /// σ = 0, no NaN.
    #[test]
    fn noise_free_depth_reports_the_quantisation_noise() {
        let plane = slanted_plane();
        let est = estimate(
            std::slice::from_ref(&plane),
            &|_, _| 0.0,
            11,
            &NoiseOptions::default(),
        );
        let q = 1.0 / 12f64.sqrt();
        let bad = compare("noise-free, 1 mm rounding", &est, &|_| q, 0.4);
        assert!(bad.is_empty(), "{bad:#?}");
        for bin in &est.bins {
            assert!((f64::from(bin.sigma_mm) / q - 1.0).abs() < 0.4, "{bin:?}");
        }

        // Three vertical bands at 700, 1000 and 1300 mm.
        let n = (W * H) as usize;
        let walls = Render {
            z: (0..n)
                .map(|i| [700.0, 1000.0, 1300.0][(i % W as usize) * 3 / W as usize])
                .collect(),
            cos: vec![1.0; n],
            halfway: vec![0.0; n],
        };
        let maps = [sense(&walls, &|_, _| 0.0, 12)];
        let cam = camera();
        let input: Vec<(&DepthMap, &Camera)> = maps.iter().map(|m| (m, &cam)).collect();
        let est = estimate_noise(&input, 1.0, &NoiseOptions::default()).expect("walls");
        assert_eq!(est.model, NoiseModel::ZERO);
        assert!(est.bins.iter().all(|b| b.sigma_mm == 0.0));
    }

    /// Unbiasedness on pure Gaussian noise (no rounding, no outliers): σ = 2 mm on the slanted
    /// plane is recovered within 2% by the default quadratic fit, a plane fit, 5×5 patches and
    /// the 0.25 quantile, each of which has its own χ² correction (without it the 0.25
    /// quantile would read 8% low; dividing RSS by n instead of n − p, 6% to 13% low).
    #[test]
    fn gaussian_noise_is_estimated_without_bias() {
        let plane = slanted_plane();
        let cam = camera();
        let maps: Vec<DepthMap> = (0..IMAGES as u64)
            .map(|k| {
                let mut rng = Rng::new(500 + k);
                DepthMap {
                    width: W,
                    height: H,
                    mm: plane
                        .z
                        .iter()
                        .map(|&z| (z + 2.0 * f64::from(rng.normal())) as f32)
                        .collect(),
                }
            })
            .collect();
        let input: Vec<(&DepthMap, &Camera)> = maps.iter().map(|m| (m, &cam)).collect();
        let base = NoiseOptions::default();
        for opts in [
            base,
            NoiseOptions {
                quadratic: false,
                ..base
            },
            NoiseOptions {
                patch: 5,
                stride: 5,
                ..base
            },
            NoiseOptions {
                quantile: 0.25,
                ..base
            },
        ] {
            let est = estimate_noise(&input, 1e-3, &opts).expect("plane");
            for z in [800.0, 1000.0, 1200.0, 1400.0] {
                let s = est.model.sigma(z);
                eprintln!("gaussian σ = 2, {opts:?}: σ({z}) = {s:.4}");
                assert!((s / 2.0 - 1.0).abs() < 0.02, "{opts:?}: σ({z}) = {s}");
            }
        }
    }

    /// The χ² quantile against closed forms and tables, and the correction factor
    /// sqrt(χ²_q(ν)/ν) against simulated residual deviations.
    #[test]
    fn chi2_quantile_matches_closed_forms_and_simulation() {
        for q in [0.05f64, 0.25, 0.5, 0.9, 0.99] {
            let exact = -2.0 * (1.0 - q).ln();
            assert!((chi2_quantile(2.0, q) / exact - 1.0).abs() < 1e-9, "{q}");
        }
        assert!((chi2_quantile(1.0, 0.5) - 0.454_936_4).abs() < 1e-6);
        assert!((chi2_quantile(10.0, 0.5) - 9.341_818).abs() < 1e-5);
        assert!((chi2_quantile(43.0, 0.95) - 59.303_51).abs() < 1e-3);
        let mut rng = Rng::new(77);
        for (nu, tolerance) in [(43usize, 0.005), (3, 0.02)] {
            let mut s: Vec<f64> = (0..20_000)
                .map(|_| {
                    let sum: f64 = (0..nu).map(|_| f64::from(rng.normal()).powi(2)).sum();
                    (sum / nu as f64).sqrt()
                })
                .collect();
            s.sort_by(f64::total_cmp);
            for q in [0.25, 0.5, 0.75] {
                let want = (chi2_quantile(nu as f64, q) / nu as f64).sqrt();
                let got = quantile_sorted(&s, q);
                assert!(
                    (got / want - 1.0).abs() < tolerance,
                    "ν {nu} q {q}: {got} vs {want}"
                );
            }
        }
    }

    /// The non-negative fit is exact on exact data and never returns a negative coefficient.
    #[test]
    fn fit_is_exact_and_non_negative() {
        let bins = |f: &dyn Fn(f64) -> f64| -> Vec<NoiseBin> {
            (0..12)
                .map(|i| {
                    let z = 400.0 + 100.0 * i as f64;
                    NoiseBin {
                        z_mm: z as f32,
                        patches: 100,
                        sigma_mm: f(z) as f32,
                    }
                })
                .collect()
        };
        let m = fit_model(&bins(&|z| 0.5 + 2e-6 * z * z), 0.29);
        assert!((m.c - 0.5).abs() < 1e-4 && m.b.abs() < 1e-7 && (m.a / 2e-6 - 1.0).abs() < 1e-4);
        // Decreasing data: the best non-negative fit is a constant.
        let m = fit_model(&bins(&|z| 3.0 - 1e-3 * z), 0.29);
        assert!(m.c > 0.0 && m.b == 0.0 && m.a == 0.0, "{m:?}");
        // Concave data needs c, b > 0, a = 0.
        let m = fit_model(&bins(&|z| 1.0 + 3e-3 * z - 1e-6 * z * z), 0.29);
        assert!(m.c >= 0.0 && m.b > 0.0 && m.a == 0.0, "{m:?}");
        assert_eq!(fit_model(&[], 0.29), NoiseModel::ZERO);
    }

    /// Two runs on the same input, and on inputs regenerated from the same seed, agree bit for
    /// bit.
    #[test]
    fn estimates_are_deterministic() {
        let sigma = |z: f64, _: f64| 0.5 + 1e-3 * z;
        let opts = NoiseOptions::default();
        let a = estimate(table_renders(), &sigma, 21, &opts);
        let b = estimate(table_renders(), &sigma, 21, &opts);
        assert_eq!(a.model, b.model);
        assert_eq!(
            serde_json::to_string(&a).unwrap(),
            serde_json::to_string(&b).unwrap()
        );
        let maps: Vec<DepthMap> = table_renders()
            .iter()
            .map(|r| sense(r, &sigma, 2100))
            .collect();
        let cam = camera();
        let input: Vec<(&DepthMap, &Camera)> = maps.iter().map(|m| (m, &cam)).collect();
        let c = estimate_noise(&input, 1.0, &opts).unwrap();
        let d = estimate_noise(&input, 1.0, &opts).unwrap();
        assert_eq!(
            serde_json::to_string(&c).unwrap(),
            serde_json::to_string(&d).unwrap()
        );
    }

    /// Nothing usable is an `Err` with a one-line reason; malformed values never panic.
    #[test]
    fn unusable_inputs_are_err_and_never_panic() {
        let cam = camera();
        let opts = NoiseOptions::default();
        let map = |mm: Vec<f32>| DepthMap {
            width: W,
            height: H,
            mm,
        };
        let n = (W * H) as usize;
        let err = |input: &[(&DepthMap, &Camera)], unit: f32, opts: &NoiseOptions| {
            let e = estimate_noise(input, unit, opts).expect_err("should fail");
            assert!(!e.is_empty() && !e.contains('\n'), "{e:?}");
            eprintln!("Err: {e}");
            e
        };
        let zeros = map(vec![0.0; n]);
        let e = err(&[(&zeros, &cam), (&zeros, &cam)], 1.0, &opts);
        assert!(e.contains("only 0 smooth"), "{e}");
        err(&[], 1.0, &opts);
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -5.0] {
            err(&[(&map(vec![bad; n]), &cam)], 1.0, &opts);
        }
        let empty = DepthMap {
            width: 0,
            height: 0,
            mm: vec![],
        };
        let empty_cam = Camera {
            width: 0,
            height: 0,
            ..cam
        };
        err(&[(&empty, &empty_cam)], 1.0, &opts);
        let tiny = DepthMap {
            width: 5,
            height: 5,
            mm: vec![1000.0; 25],
        };
        err(
            &[(
                &tiny,
                &Camera {
                    width: 5,
                    height: 5,
                    ..cam
                },
            )],
            1.0,
            &opts,
        );
        // Inconsistent sizes and unusable numbers.
        let short = DepthMap {
            width: W,
            height: H,
            mm: vec![1000.0; 10],
        };
        err(&[(&short, &cam)], 1.0, &opts);
        let ok = sense(&slanted_plane(), &|_, _| 1.0, 31);
        err(&[(&ok, &empty_cam)], 1.0, &opts);
        err(
            &[(
                &ok,
                &Camera {
                    fx: f32::NAN,
                    ..cam
                },
            )],
            1.0,
            &opts,
        );
        for unit in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            err(&[(&ok, &cam)], unit, &opts);
        }
        for o in [
            NoiseOptions { patch: 2, ..opts },
            NoiseOptions { stride: 0, ..opts },
            NoiseOptions {
                quantile: f32::NAN,
                ..opts
            },
            NoiseOptions {
                quantile: 1.0,
                ..opts
            },
            NoiseOptions {
                bin_ratio: 1.0,
                ..opts
            },
            NoiseOptions {
                max_incidence_deg: 0.0,
                ..opts
            },
            NoiseOptions {
                min_bins: 0,
                ..opts
            },
        ] {
            err(&[(&ok, &cam)], 1.0, &o);
        }
        // No minimum at all still needs one patch.
        let no_minimum = NoiseOptions {
            min_patches: 0,
            min_patches_per_bin: 1,
            min_bins: 1,
            ..opts
        };
        err(&[(&zeros, &cam)], 1.0, &no_minimum);
        let single = estimate_noise(&[(&ok, &cam)], 1.0, &no_minimum).expect("one bin is enough");
        assert!(single.model.sigma(1000.0).is_finite());
        // One depth only: one bin.
        let flat = map(vec![1000.0; n]);
        let e = err(&[(&flat, &cam)], 1.0, &opts);
        assert!(e.contains("1 depth bin"), "{e}");
        // Garbage sprinkled into usable depth: still an estimate, and a finite one.
        let mut dirty = ok.clone();
        for (i, z) in dirty.mm.iter_mut().enumerate() {
            match i % 211 {
                0 => *z = f32::NAN,
                1 => *z = f32::INFINITY,
                2 => *z = -3.0,
                3 => *z = 1e30,
                _ => {}
            }
        }
        let est = estimate_noise(&[(&dirty, &cam)], 1.0, &opts).expect("dirty");
        let s = est.model.sigma(1000.0);
        assert!(s.is_finite() && (0.7..1.4).contains(&s), "{s}");
        assert!(est.z_range.1 < 2000.0, "{:?}", est.z_range);
    }
}
