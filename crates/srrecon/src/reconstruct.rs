//! Multi-frame reconstruction from frames with known transforms: builds the operator,
//! optionally compensates illumination, solves, and down-weights or drops frames that
//! the model does not explain (bad registration, outliers), reporting every frame.
//!
//! Between those, regions of a frame that the estimate does not explain — a moving
//! object, a local misregistration — are left out pixel by pixel
//! ([`FrameWeighting::pixel_outlier_above`]): a pixel whose local residual RMS is
//! far above the burst's median is given data weight 0, and the masks are made
//! again from the estimate solved without them until they settle (at most four
//! rounds), since the first estimate is pulled towards the outliers. A frame with an
//! object in it then still contributes everywhere else, and a burst in which every
//! frame has some local motion (where no frame is an outlier as a whole) does not
//! leave ghosts. Measured on the examples' 24 evaluation bursts
//! (`examples/moving_objects.rs`, geometric mean of `eps_re / bicubic`): 0.5761 with
//! and without masks on clean bursts; with a 24 x 24 LR-pixel object in two frames
//! 0.5773 against 0.5973 weighting whole frames only; with one in every frame but the
//! reference 0.6222 against 0.9186. The threshold (6 x the median) is high because
//! a systematic model error looks alike: on the thesis's set 2 (every frame blurred
//! differently) reconstructed with one PSF, the ratio at σ 1 moves from 0.644 to
//! 0.645 (`cargo xtask tables`; there the blur fields of [`crate::blur_field`] are
//! the remedy, and with them nothing changes).

use imaging::Image;
use imaging::geometry::Transform;
use ndarray::{Array2, ArrayView2};
use rayon::prelude::*;

use crate::baseline::bicubic;
use crate::blur_field::{BlurFieldConfig, estimate_blur_fields, gaussian_sigma};
use crate::error::{Error, Result};
use crate::frames::hr_dim;
use crate::frames::validate_frames;
use crate::illumination::{Illumination, IlluminationConfig, estimate_illumination};
use crate::least_squares::{LeastSquaresConfig, SolveReport, least_squares};
use crate::map::{CrossValidation, CrossValidationReport, MapConfig, NoiseLevel, map_from};
use crate::noise::estimate_noise;
use crate::operator::{Operator, OperatorConfig};
use crate::robust::{RobustConfig, robust};
use crate::system::System;
use crate::window::{crop_hr, window};

/// The reconstruction algorithm.
// a plain parameter value, copied once per reconstruction: the map variant's size
// (it carries the noise estimate's JPEG table) costs nothing worth boxing it for
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solver {
    /// Least squares / maximum likelihood (eq 2.36), by CG or steepest descent.
    LeastSquares(LeastSquaresConfig),
    /// Robust L1 (+ optional BTV / Tikhonov) after Farsiu et al., by steepest descent.
    Robust(RobustConfig),
    /// Regularised MAP (Huber data, BTV + smoothness prior) with automatic weights
    /// from the noise level, by preconditioned NLCG to convergence ([`crate::map`]).
    Map(MapConfig),
}

impl Default for Solver {
    /// The thesis's Table 3.3 setting: Farsiu's robust L1 reconstruction without
    /// regularisation. For best results use [`Solver::recommended`].
    fn default() -> Self {
        Solver::Robust(RobustConfig::default())
    }
}

impl Solver {
    /// The recommended method: [`Solver::Map`] with its defaults (automatic
    /// regularisation from the estimated noise level). It beats the unregularised
    /// default on every data set and noise level of ch 3.7.3, by 3–27 %
    /// (`docs/results/superres.md`).
    pub fn recommended() -> Self {
        Solver::Map(MapConfig::default())
    }

    /// This solver with [`MapConfig::iterations`] lowered to `cap` (rounded up, at
    /// least 1) if it is larger. Only the MAP solver stops on convergence; the others
    /// run their fixed count, so they are returned unchanged.
    pub fn with_iteration_cap(self, cap: f64) -> Self {
        match self {
            Solver::Map(m) => {
                // `as` saturates: a NaN or negative cap gives 0, raised to 1
                let cap = (cap.ceil() as usize).max(1);
                Solver::Map(MapConfig {
                    iterations: m.iterations.min(cap),
                    ..m
                })
            }
            other => other,
        }
    }
}

/// How frames the model does not explain are treated. Frame residuals are the RMS of
/// `H_k x - y_k` over the frame's support after a first solve; `m` is their median.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameWeighting {
    /// Whether to re-weight at all (needs >= 3 usable frames). Default true.
    pub enabled: bool,
    /// Frames with residual above `downweight_above · m` get weight
    /// `(downweight_above · m / residual)²`. Default 1.5.
    pub downweight_above: f64,
    /// Frames with residual above `drop_above · m` are dropped. Default 3.
    pub drop_above: f64,
    /// Frames whose support covers less than this fraction of their pixels are
    /// dropped before solving. Default 0.25.
    pub min_overlap: f64,
    /// Pixels of a frame (other than the reference) whose local residual RMS exceeds
    /// this multiple of the burst's median local residual are left out (data weight
    /// 0), so that a moving object or a local misregistration costs that region
    /// of the frame instead of the whole frame; `None`: whole frames only. The local
    /// residual is `sqrt(G * e² / G * 1)` over the support, `G` a Gaussian of
    /// [`FrameWeighting::outlier_smoothing`] LR pixels; a frame is masked only when
    /// at least 0.5 % of it is outlying (scattered pixels are left to the robust data
    /// term). Default 6.
    pub pixel_outlier_above: Option<f64>,
    /// Standard deviation (LR pixels) of the Gaussian over which a pixel's local
    /// residual is measured; the left-out region extends that far beyond the pixels
    /// above the threshold. Default 1.5.
    pub outlier_smoothing: f64,
}

impl Default for FrameWeighting {
    fn default() -> Self {
        Self {
            enabled: true,
            downweight_above: 1.5,
            drop_above: 3.0,
            min_overlap: 0.25,
            pixel_outlier_above: Some(6.0),
            outlier_smoothing: 1.5,
        }
    }
}

/// Parameters of [`reconstruct`]. `Default` is the thesis's Table 3.3 setting
/// (unregularised robust L1); [`ReconstructionConfig::recommended`] is the
/// recommended regularised reconstruction.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReconstructionConfig {
    /// Magnification, PSF and interpolation of the imaging model.
    pub operator: OperatorConfig,
    /// Reconstruction algorithm. Default: unregularised robust L1.
    pub solver: Solver,
    /// Per-frame illumination compensation (a gain field and an offset per frame);
    /// `None` (default) = unit gains. A frame whose gain field cannot be fitted keeps
    /// unit gain and no offset (its [`FrameReport::gain_range`] is `None`).
    /// [`ReconstructionConfig::recommended`] turns it on: on evenly lit bursts it
    /// changes the error by under 0.3 %, with exposure flicker, uneven lighting or a
    /// contrast change it is what makes the frames agree (`examples/illumination.rs`).
    pub illumination: Option<IlluminationConfig>,
    /// Outlier-frame handling.
    pub weighting: FrameWeighting,
    /// Blind estimation of a spatially varying blur per frame
    /// ([`crate::blur_field`]; needs a Gaussian PSF, whose sigma sets the mean level; a
    /// Gaussian of sigma 0, as the blind PSF estimate gives for a sharp burst, leaves no
    /// level to vary around and is kept without fields); `None` (default) = the
    /// configured PSF for every frame. Ignored when [`FrameInputs::blur_sigma`]
    /// gives the fields. With blur varying between frames the fields lower the error
    /// by 1–13 %; with one blur for all frames they change it by −5 % to +6 %
    /// ([`crate::blur_field`], module docs), so the recommended configuration leaves
    /// them out.
    pub blur_field: Option<BlurFieldConfig>,
}

impl ReconstructionConfig {
    /// The defaults with the recommended solver ([`Solver::recommended`]) and
    /// per-frame illumination compensation ([`ReconstructionConfig::illumination`]).
    pub fn recommended() -> Self {
        Self {
            solver: Solver::recommended(),
            illumination: Some(IlluminationConfig::default()),
            ..Default::default()
        }
    }
}

/// What happened to one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameReport {
    /// Index in the input.
    pub index: usize,
    /// Final data weight in [0, 1] (0 when dropped).
    pub weight: f64,
    /// Whether the frame was left out.
    pub dropped: bool,
    /// Why it was dropped or down-weighted, if it was.
    pub reason: Option<String>,
    /// Fraction of the frame's pixels that see the reference's field of view.
    pub overlap: f64,
    /// RMS of `H_k x - y_k` over the support (grey levels), final estimate.
    pub residual_rms: f64,
    /// Range `(min, max)` of the estimated gain field, with illumination compensation
    /// (`None` for the reference and for a frame whose gain could not be fitted).
    pub gain_range: Option<(f32, f32)>,
    /// Estimated offset (grey levels, [`IlluminationConfig::offset`]) removed from the
    /// frame before the reconstruction: `None` where [`FrameReport::gain_range`] is.
    pub offset: Option<f32>,
    /// Range `(min, max)` of the estimated blur field (sigma, HR pixels), with
    /// blur-field estimation ([`ReconstructionConfig::blur_field`]).
    pub blur_sigma_range: Option<(f32, f32)>,
    /// Fraction of the frame's supported pixels found to be local outliers
    /// ([`FrameWeighting::pixel_outlier_above`]) and left out; above one half the
    /// frame is not masked but dropped whole by the frame weighting.
    pub outlier_fraction: f64,
}

/// The result of a reconstruction.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// The HR estimate (0..255 scale, not clamped).
    pub image: Image,
    /// Per-frame diagnostics, in input order.
    pub frames: Vec<FrameReport>,
    /// The solver's report of the final solve.
    pub solve: SolveReport,
    /// Solves run: 1, plus one per blur-field round, plus one when frame weights
    /// changed.
    pub passes: usize,
    /// With blur-field estimation ([`ReconstructionConfig::blur_field`]): the fraction
    /// of the frames' misfit under a single blur that the last round's fields explain
    /// ([`crate::blur_field::BlurFields::explained`]). `None` when no fields were
    /// estimated.
    pub blur_field_explained: Option<f64>,
}

/// Reconstructs the HR image from `frames` with known `transforms` (reference LR ->
/// frame LR coordinates, `x_k = H_k x_ref`; normally the identity for `reference`).
pub fn reconstruct(
    frames: &[Image],
    transforms: &[Transform],
    reference: usize,
    config: &ReconstructionConfig,
) -> Result<Reconstruction> {
    reconstruct_weighted(frames, transforms, reference, None, config)
}

/// [`reconstruct`] with prior frame weights in [0, 1] (e.g. from registration
/// quality; 0 drops a frame), reasons included in the report.
pub fn reconstruct_weighted(
    frames: &[Image],
    transforms: &[Transform],
    reference: usize,
    prior: Option<&[(f64, Option<String>)]>,
    config: &ReconstructionConfig,
) -> Result<Reconstruction> {
    let inputs = FrameInputs {
        prior,
        ..Default::default()
    };
    reconstruct_with(frames, transforms, reference, &inputs, config)
}

/// Optional per-frame inputs of [`reconstruct_with`].
#[derive(Debug, Clone, Copy, Default)]
pub struct FrameInputs<'a> {
    /// Prior frame weights in [0, 1] with reasons (e.g. from registration quality; 0
    /// drops a frame), one per frame.
    pub prior: Option<&'a [(f64, Option<String>)]>,
    /// Per-frame spatially varying Gaussian blur applied before the PSF
    /// ([`Operator::set_blur_field`]): standard deviation in HR pixels per pixel of the
    /// reference's HR grid, one optional field per frame. A known blur field removes
    /// the model error of a single PSF.
    pub blur_sigma: Option<&'a [Option<Image>]>,
    /// An estimate on the HR grid to start the MAP solver's first pass from (e.g. the
    /// reconstruction before the transforms were refined): the objective and the
    /// stopping rule stay those of a cold start ([`crate::map::map_from`]), so a start
    /// close to the solution ends sooner. The other solvers start from the bicubic
    /// pilot regardless (their iteration count is part of their regularisation).
    pub start: Option<ArrayView2<'a, f32>>,
}

/// [`reconstruct`] with optional per-frame inputs ([`FrameInputs`]).
pub fn reconstruct_with(
    frames: &[Image],
    transforms: &[Transform],
    reference: usize,
    inputs: &FrameInputs<'_>,
    config: &ReconstructionConfig,
) -> Result<Reconstruction> {
    let prior = inputs.prior;
    validate_frames(frames, reference)?;
    if let Some(b) = inputs.blur_sigma
        && b.len() != frames.len()
    {
        return Err(Error::SizeMismatch {
            what: "number of blur fields vs frames",
            expected: (frames.len(), 0),
            got: (b.len(), 0),
        });
    }
    if transforms.len() != frames.len() {
        return Err(Error::SizeMismatch {
            what: "number of transforms vs frames",
            expected: (frames.len(), 0),
            got: (transforms.len(), 0),
        });
    }
    if let Some(p) = prior {
        if p.len() != frames.len() {
            return Err(Error::SizeMismatch {
                what: "number of prior weights vs frames",
                expected: (frames.len(), 0),
                got: (p.len(), 0),
            });
        }
        if let Some((k, (w, _))) = p
            .iter()
            .enumerate()
            .find(|(_, (w, _))| !(w.is_finite() && (0.0..=1.0).contains(w)))
        {
            return Err(Error::InvalidParameter {
                name: "prior frame weight",
                value: *w,
                reason: if k == reference {
                    "reference weight must be in [0, 1]"
                } else {
                    "must be in [0, 1]"
                },
            });
        }
    }
    let wcfg = &config.weighting;
    let pixel = wcfg.pixel_outlier_above.map(|t| ("pixel_outlier_above", t));
    for (name, v) in [
        ("downweight_above", wcfg.downweight_above),
        ("drop_above", wcfg.drop_above),
    ]
    .into_iter()
    .chain(pixel)
    {
        if !(v.is_finite() && v >= 1.0) {
            return Err(Error::InvalidParameter {
                name,
                value: v,
                reason: "must be finite and >= 1",
            });
        }
    }
    if !(wcfg.min_overlap.is_finite() && (0.0..=1.0).contains(&wcfg.min_overlap)) {
        return Err(Error::InvalidParameter {
            name: "min_overlap",
            value: wcfg.min_overlap,
            reason: "must be in [0, 1]",
        });
    }
    if wcfg.pixel_outlier_above.is_some() {
        imaging::blur::gaussian_kernel(wcfg.outlier_smoothing).map_err(|_| Error::InvalidParameter {
            name: "outlier_smoothing",
            value: wcfg.outlier_smoothing,
            reason: "must be a valid Gaussian sigma (finite, >= 0)",
        })?;
    }
    if let Some(b) = &config.blur_field {
        b.validate()?;
    }
    // a Gaussian of sigma 0 leaves the fields no level to vary around
    let sharp = matches!(config.operator.psf, crate::psf::Psf::Gaussian { sigma } if sigma == 0.0);
    let blur_field = config
        .blur_field
        .filter(|_| inputs.blur_sigma.is_none() && !sharp);
    if blur_field.is_some() {
        gaussian_sigma(&config.operator.psf)?;
    }
    let scale = config.operator.scale;
    let x0 = bicubic(frames[reference].view(), scale)?;

    // illumination relative to the reference frame
    let reference_inv = transforms[reference]
        .inverse()
        .map_err(|_| Error::DegenerateTransform {
            frame: reference,
            reason: "singular matrix",
        })?;
    // a frame whose gain cannot be fitted (too little overlap or texture) keeps unit
    // gain: one such frame must not stop the burst, and its residual still tells
    // the frame weighting whether it fits
    let illumination: Vec<Option<Illumination>> = match &config.illumination {
        None => vec![None; frames.len()],
        Some(icfg) => {
            icfg.validate()?;
            frames
                .par_iter()
                .enumerate()
                .map(|(k, f)| {
                    if k == reference {
                        return None;
                    }
                    let rel = transforms[k].compose(&reference_inv);
                    estimate_illumination(frames[reference].view(), f.view(), &rel, icfg).ok()
                })
                .collect()
        }
    };
    let offsets: Vec<Option<f32>> = illumination
        .iter()
        .map(|il| il.as_ref().map(|il| il.offset))
        .collect();
    let gains: Vec<Option<Image>> = illumination.into_iter().map(|il| il.map(|il| il.gain)).collect();
    // the model is y_k - b_k = g_k ⊙ H_k x: frames with an offset enter with it removed
    // (the frames as given stay `raw`: the noise estimate's clipping levels and the
    // cross-validation window, which fits its own offsets, need them)
    let raw = frames;
    let shifted: Vec<Image>;
    let frames: &[Image] = if offsets.iter().flatten().any(|&b| b != 0.0) {
        shifted = frames
            .iter()
            .zip(&offsets)
            .map(|(f, b)| match b {
                Some(b) if *b != 0.0 => f.mapv(|v| v - b),
                _ => f.clone(),
            })
            .collect();
        &shifted
    } else {
        frames
    };
    let dims: Vec<_> = frames.iter().map(|f| f.dim()).collect();
    let mut op = Operator::new(
        frames[reference].dim(),
        &dims,
        transforms,
        Some(&gains),
        &config.operator,
    )?;
    if let Some(fields) = inputs.blur_sigma {
        let views: Vec<_> = fields.iter().map(|f| f.as_ref().map(|f| f.view())).collect();
        op.set_blur_fields(&views)?;
    }
    if let Some(start) = inputs.start {
        if start.dim() != op.hr_dim() {
            return Err(Error::SizeMismatch {
                what: "start estimate vs HR grid",
                expected: op.hr_dim(),
                got: start.dim(),
            });
        }
        crate::frames::check_image(start, "start estimate", 0)?;
    }

    let mut supports: Vec<Array2<f32>> = (0..frames.len())
        .map(|k| op.support(k).unwrap_or_else(|| Array2::zeros(dims[k])))
        .collect();
    let mut reports: Vec<FrameReport> = supports
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let overlap = s.mean().unwrap_or(0.0) as f64;
            let (mut weight, mut reason) = prior.map_or((1.0, None), |p| (p[k].0, p[k].1.clone()));
            if overlap < wcfg.min_overlap {
                weight = 0.0;
                reason = Some(format!("overlap {overlap:.2} below {:.2}", wcfg.min_overlap));
            }
            FrameReport {
                index: k,
                weight,
                dropped: weight == 0.0,
                reason,
                overlap,
                residual_rms: f64::NAN,
                gain_range: gains[k].as_ref().map(value_range),
                offset: offsets[k],
                blur_sigma_range: None,
                outlier_fraction: 0.0,
            }
        })
        .collect();

    // per-pixel data weights: the support scaled by each frame's weight
    let data_weights = |supports: &[Array2<f32>], reports: &[FrameReport]| -> Vec<Array2<f32>> {
        supports
            .iter()
            .zip(reports)
            .map(|(s, r)| s.mapv(|v| v * r.weight as f32))
            .collect()
    };
    let solve = |op: &Operator,
                 supports: &[Array2<f32>],
                 reports: &[FrameReport],
                 solver: &Solver,
                 start: Option<ArrayView2<'_, f32>>|
     -> Result<(Image, SolveReport)> {
        if reports.iter().all(|r| r.weight == 0.0) {
            return Err(Error::NoUsableFrames(
                "every frame was dropped (overlap or registration)",
            ));
        }
        let weights = data_weights(supports, reports);
        let system = System::new(op, frames, &weights)?;
        match solver {
            Solver::LeastSquares(c) => least_squares(&system, x0.view(), c),
            Solver::Robust(c) => robust(&system, x0.view(), c),
            Solver::Map(c) => map_from(
                &system,
                x0.view(),
                start,
                &noise_of_raw_frames(c, raw, frames, &weights)?,
            ),
        }
    };
    let windowed =
        windowed_cross_validation(raw, transforms, reference, x0.view(), inputs, config, &reports)?;
    let first = windowed.as_ref().map_or(config.solver, |(s, _)| *s);
    let (mut x, mut report) = solve(&op, &supports, &reports, &first, inputs.start)?;
    let mut passes = 1;
    // Later passes keep a cross-validated c_λ: blur fields are fitted to every frame
    // and re-weighting follows the residuals of all of them, so a held-out frame would
    // no longer be independent of the model it is predicted with.
    let cross_validation = windowed
        .map(|(_, r)| r)
        .or(report.map.and_then(|m| m.cross_validation));
    if let Some(m) = report.map.as_mut() {
        m.cross_validation = cross_validation;
    }
    let later = match (&first, report.map) {
        (Solver::Map(c), Some(m)) if c.cross_validation.is_some() => {
            Solver::Map(c.with_btv_constant(m.btv_constant))
        }
        (solver, _) => *solver,
    };
    let solve_again =
        |op: &Operator, supports: &[Array2<f32>], reports: &[FrameReport]| -> Result<(Image, SolveReport)> {
            let (x, mut report) = solve(op, supports, reports, &later, None)?;
            if let Some(m) = report.map.as_mut() {
                m.cross_validation = cross_validation;
            }
            Ok((x, report))
        };
    let mut blur_field_explained = None;
    if let Some(bcfg) = &blur_field {
        let blur_free = OperatorConfig {
            psf: crate::psf::Psf::None,
            ..config.operator
        };
        for _ in 0..bcfg.rounds {
            let estimate = estimate_blur_fields(
                frames,
                transforms,
                reference,
                Some(&gains),
                &data_weights(&supports, &reports),
                &x,
                &config.operator,
                bcfg,
            )?;
            blur_field_explained = Some(estimate.explained);
            let fields = estimate.fields;
            op = Operator::new(
                frames[reference].dim(),
                &dims,
                transforms,
                Some(&gains),
                &blur_free,
            )?;
            let views: Vec<_> = fields.iter().map(|f| Some(f.view())).collect();
            op.set_blur_fields(&views)?;
            for (rep, f) in reports.iter_mut().zip(&fields) {
                rep.blur_sigma_range = Some(value_range(f));
            }
            (x, report) = solve_again(&op, &supports, &reports)?;
            passes += 1;
        }
    }
    let rms = |x: &Image, supports: &[Array2<f32>]| -> Vec<f64> {
        let sim = op.forward_unchecked(x.view());
        sim.iter()
            .zip(frames)
            .zip(supports)
            .map(|((s, y), w)| {
                let (mut sse, mut n) = (0.0f64, 0.0f64);
                ndarray::Zip::from(s).and(y).and(w).for_each(|s, y, w| {
                    sse += (*w as f64) * ((s - y) as f64).powi(2);
                    n += *w as f64;
                });
                if n > 0.0 { (sse / n).sqrt() } else { f64::NAN }
            })
            .collect()
    };
    let mut residuals = rms(&x, &supports);
    let active: Vec<usize> = reports
        .iter()
        .filter(|r| r.weight > 0.0)
        .map(|r| r.index)
        .collect();
    if wcfg.enabled
        && active.len() >= 3
        && let Some(t) = wcfg.pixel_outlier_above
    {
        // the first estimate is pulled towards the outliers, which raises the
        // residuals around them too: mask, solve, and mask again from the original
        // supports with the cleaner estimate, until the masks settle
        let base = supports.clone();
        let mut solved = false;
        for _ in 0..OUTLIER_ROUNDS {
            let sim = op.forward_unchecked(x.view());
            let local = local_residuals(&sim, frames, &base, wcfg.outlier_smoothing)?;
            let Some(level) = median_local_residual(&local, &base, &active) else {
                break;
            };
            let mut changed = false;
            for &k in active.iter().filter(|&&k| k != reference) {
                let mut support = base[k].clone();
                ndarray::Zip::from(&mut support).and(&local[k]).for_each(|w, &r| {
                    if (r as f64) > t * level {
                        *w = 0.0;
                    }
                });
                let (before, after) = (sum(&base[k]), sum(&support));
                let fraction = if before > 0.0 { 1.0 - after / before } else { 0.0 };
                // a few scattered pixels are left to the robust data term: masking
                // them would cost solves and change nothing
                let fraction = if fraction < MIN_OUTLIER_FRACTION {
                    support.assign(&base[k]);
                    0.0
                } else {
                    fraction
                };
                reports[k].outlier_fraction = fraction;
                if fraction > MAX_OUTLIER_FRACTION {
                    // mostly unexplained: a foreign or misregistered frame, dropped
                    // whole (by the frame weighting below, on its full support)
                    support.assign(&base[k]);
                }
                changed |= support != supports[k];
                supports[k] = support;
            }
            if !changed {
                break;
            }
            (x, report) = solve_again(&op, &supports, &reports)?;
            passes += 1;
            solved = true;
        }
        if solved {
            residuals = rms(&x, &supports);
        }
    }
    if wcfg.enabled && active.len() >= 3 {
        let mut vals: Vec<f64> = active
            .iter()
            .map(|&k| residuals[k])
            .filter(|v| v.is_finite())
            .collect();
        vals.sort_by(f64::total_cmp);
        let median = vals.get(vals.len() / 2).copied().unwrap_or(0.0);
        let mut changed = false;
        for &k in &active {
            let r = residuals[k];
            if median.is_nan() || median <= 0.0 || !r.is_finite() {
                continue;
            }
            let ratio = r / median;
            let rep = &mut reports[k];
            if ratio > wcfg.drop_above && k != reference {
                rep.weight = 0.0;
                rep.dropped = true;
                rep.reason = Some(format!(
                    "residual {r:.2} = {ratio:.1} x median, above {:.1}",
                    wcfg.drop_above
                ));
                changed = true;
            } else if ratio > wcfg.downweight_above {
                rep.weight *= (wcfg.downweight_above / ratio).powi(2);
                rep.reason = Some(format!("residual {r:.2} = {ratio:.1} x median: down-weighted"));
                changed = true;
            }
        }
        if changed {
            (x, report) = solve_again(&op, &supports, &reports)?;
            passes += 1;
            residuals = rms(&x, &supports);
        }
    }
    for (rep, r) in reports.iter_mut().zip(residuals) {
        rep.residual_rms = r;
    }
    Ok(Reconstruction {
        image: x,
        frames: reports,
        solve: report,
        passes,
        blur_field_explained,
    })
}

/// Most rounds of [`FrameWeighting::pixel_outlier_above`] (masks from the current
/// estimate, then a solve with them), stopping early once the masks settle.
const OUTLIER_ROUNDS: usize = 4;

/// Smallest fraction of a frame's support that [`FrameWeighting::pixel_outlier_above`]
/// masks; fewer outlying pixels are left to the robust data term.
const MIN_OUTLIER_FRACTION: f64 = 0.005;

/// A frame with more than this fraction outlying is not masked but left to the frame
/// weighting, whose residual over its whole support then drops it.
const MAX_OUTLIER_FRACTION: f64 = 0.5;

/// Sum of an image's values.
fn sum(a: &Array2<f32>) -> f64 {
    a.iter().map(|&v| v as f64).sum()
}

/// Per frame, the local residual RMS `sqrt(G * (w e²) / G * w)` of `e = sim - y`
/// over the support `w` (`G` a Gaussian of `sigma` pixels); 0 where `G * w` is 0.
fn local_residuals(
    sim: &[Image],
    frames: &[Image],
    supports: &[Array2<f32>],
    sigma: f64,
) -> Result<Vec<Image>> {
    sim.par_iter()
        .zip(frames)
        .zip(supports)
        .map(|((s, y), w)| {
            let e2 = ndarray::Zip::from(s)
                .and(y)
                .and(w)
                .map_collect(|s, y, w| w * (s - y) * (s - y));
            let num = imaging::blur::gaussian_blur(e2.view(), sigma)?;
            let den = imaging::blur::gaussian_blur(w.view(), sigma)?;
            Ok(ndarray::Zip::from(&num)
                .and(&den)
                .map_collect(|n, d| if *d > 1e-3 { (n / d).max(0.0).sqrt() } else { 0.0 }))
        })
        .collect()
}

/// The median of the local residuals over the supported pixels of the `active`
/// frames (`None` if there are none, or it is 0).
fn median_local_residual(local: &[Image], supports: &[Array2<f32>], active: &[usize]) -> Option<f64> {
    let mut v: Vec<f32> = active
        .iter()
        .flat_map(|&k| {
            local[k]
                .iter()
                .zip(supports[k].iter())
                .filter(|(_, w)| **w > 0.5)
                .map(|(r, _)| *r)
        })
        .filter(|r| r.is_finite())
        .collect();
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f32::total_cmp);
    (*m > 0.0).then_some(*m as f64)
}

/// Frames of a cross-validation window are cropped to the window's image plus this
/// many LR pixels (interpolation and PSF support; partly covered pixels get partial
/// weight anyway).
const WINDOW_MARGIN: usize = 2;

/// With [`CrossValidation::max_pixels`] below the HR grid's size: chooses `c_λ` by
/// cross-validation on a centred window of the burst ([`crate::window`]) and returns
/// the MAP solver with that constant and the window's report. `None` when the whole
/// burst is to be cross-validated (or the solver does not cross-validate). `pilot` is
/// the whole burst's initial estimate, the bicubic interpolation of the reference.
#[allow(clippy::too_many_arguments)]
fn windowed_cross_validation(
    frames: &[Image],
    transforms: &[Transform],
    reference: usize,
    pilot: ArrayView2<'_, f32>,
    inputs: &FrameInputs<'_>,
    config: &ReconstructionConfig,
    reports: &[FrameReport],
) -> Result<Option<(Solver, CrossValidationReport)>> {
    let Solver::Map(m) = &config.solver else {
        return Ok(None);
    };
    let Some(cv) = m.cross_validation else {
        return Ok(None);
    };
    let Some(max_pixels) = cv.max_pixels else {
        return Ok(None);
    };
    m.check()?;
    let scale = config.operator.scale;
    let (hh, hw) = hr_dim(frames[reference].dim(), scale)?;
    if hh * hw <= max_pixels {
        return Ok(None);
    }
    // a square window of about max_pixels HR pixels (narrower frames: a strip)
    let (rh, rw) = frames[reference].dim();
    let rows = (((max_pixels as f64).sqrt() / scale).floor() as usize).clamp(1, rh);
    let cols = ((max_pixels as f64 / (scale * scale * rows as f64)).floor() as usize).clamp(1, rw);
    let win = window(frames, transforms, reference, (rows, cols), scale, WINDOW_MARGIN)?;
    let Some(win_reference) = win.frames.get(win.reference) else {
        return Ok(None);
    };
    let win_hr = hr_dim(win_reference.dim(), scale)?;
    let prior: Vec<(f64, Option<String>)> = win.kept.iter().map(|&k| (reports[k].weight, None)).collect();
    let fields: Option<Vec<Option<Image>>> = inputs.blur_sigma.map(|b| {
        win.kept
            .iter()
            .map(|&k| b[k].as_ref().map(|f| crop_hr(f, win.hr_offset, win_hr)))
            .collect()
    });
    let window_inputs = FrameInputs {
        prior: Some(&prior),
        blur_sigma: fields.as_deref(),
        start: None,
    };
    // the window keeps the whole burst's smoothness prior, so that c_λ is chosen for it
    let used: Vec<&Image> = (0..frames.len())
        .filter(|&k| reports[k].weight > 0.0)
        .map(|k| &frames[k])
        .collect();
    let window_map = m.with_scene_smoothness(&used, pilot, scale)?;
    let window_config = ReconstructionConfig {
        blur_field: None,
        solver: Solver::Map(MapConfig {
            cross_validation: Some(CrossValidation {
                max_pixels: None,
                ..cv
            }),
            ..window_map
        }),
        ..*config
    };
    // the window is only a cheaper place to choose: if it cannot be reconstructed
    // (too few frames see it, say), cross-validate the whole burst instead
    let Ok(r) = reconstruct_with(
        &win.frames,
        &win.transforms,
        win.reference,
        &window_inputs,
        &window_config,
    ) else {
        return Ok(None);
    };
    let Some((chosen, Some(report))) = r.solve.map.map(|mr| (mr.btv_constant, mr.cross_validation)) else {
        // fewer than two frames with data in the window: cross-validate the whole burst
        return Ok(None);
    };
    Ok(Some((Solver::Map(m.with_btv_constant(chosen)), report)))
}

/// `config` with the noise level estimated from the frames as given (`raw`) when the
/// solver would estimate it from frames with their offsets removed (`frames`): the
/// estimator leaves out windows at the clipping levels of the frames as captured,
/// which a shifted frame no longer shows where they are. The same frames as the
/// solver's own estimate: those with data weight.
fn noise_of_raw_frames(
    config: &MapConfig,
    raw: &[Image],
    frames: &[Image],
    weights: &[Array2<f32>],
) -> Result<MapConfig> {
    let NoiseLevel::Estimate(noise) = config.noise else {
        return Ok(*config);
    };
    if std::ptr::eq(raw, frames) {
        return Ok(*config);
    }
    let used: Vec<&Image> = raw
        .iter()
        .zip(weights)
        .filter(|(_, w)| w.iter().any(|&v| v > 0.0))
        .map(|(f, _)| f)
        .collect();
    Ok(MapConfig {
        noise: NoiseLevel::Known(estimate_noise(&used, &noise)?.sigma),
        ..*config
    })
}

/// `(min, max)` of an image's values.
fn value_range(img: &Image) -> (f32, f32) {
    img.iter()
        .fold((f32::MAX, f32::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)))
}
