//! The end-to-end pipeline: frames in, registration of every frame to the reference
//! (a `register` method, supplied transforms, or any [`Registrar`]), reconstruction,
//! HR image out, with per-frame diagnostics.
//!
//! Burst frames move little between each other, which the pipeline uses where a
//! single registration must refuse: periodic texture, whose registration is defined
//! only modulo the repeat, is registered locally from the start and kept when the
//! motion is well inside a period ([`Registrar::register_burst_frame`],
//! [`PERIODIC_MAX_MOTION`]).

use imaging::Image;
use imaging::geometry::{Model, Transform};
use imaging::jpeg::QuantTable;
use ndarray::ArrayView2;
use rayon::prelude::*;

use crate::blind_psf::{BlindPsfConfig, BlurEstimate, estimate_blur};
use crate::error::{Error, Result};
use crate::frames::validate_frames;
use crate::map::NoiseLevel;
use crate::reconstruct::{
    FrameInputs, FrameReport, FrameWeighting, Reconstruction, ReconstructionConfig, Solver,
    reconstruct_weighted, reconstruct_with,
};
use crate::refine::{FrameRefinement, RefineConfig, prediction_misfit, refine_transforms};

/// Anything that registers a moving frame to the reference: returns `H` with
/// `x_mov = H x_ref` and its quality. Implemented for [`register::Config`]; implement it
/// to plug in another registration.
pub trait Registrar: Sync {
    /// Registers `moving` to `reference`; `Err` carries a one-line reason.
    fn register(
        &self,
        reference: ArrayView2<'_, f32>,
        moving: ArrayView2<'_, f32>,
    ) -> std::result::Result<register::Registration, String>;

    /// Registers one frame of a burst (small motion between the frames), with a note
    /// on how when it differs from [`Registrar::register`]. Default: `register`, no
    /// note.
    fn register_burst_frame(
        &self,
        reference: ArrayView2<'_, f32>,
        moving: ArrayView2<'_, f32>,
    ) -> std::result::Result<(register::Registration, Option<String>), String> {
        self.register(reference, moving).map(|r| (r, None))
    }

    /// The same registration restricted to the simpler `model`, when this one fits a
    /// richer model: the candidates [`RefineConfig::compare_simpler_models`] weighs
    /// against it on aliased bursts ([`MODEL_CANDIDATES`]). Default `None` (no
    /// comparison).
    fn restricted(&self, model: Model) -> Option<Box<dyn Registrar>> {
        let _ = model;
        None
    }
}

/// Largest motion, as a fraction of the texture's repeat length, that a burst frame
/// registered locally on a periodic reference may have (see
/// [`register::Config`]'s [`Registrar::register_burst_frame`]): within a quarter
/// period the nearest alias is at least half a period closer to the start than any
/// other, so small-motion bursts are registered unambiguously.
pub const PERIODIC_MAX_MOTION: f64 = 0.25;

/// The simpler motion models [`RefineConfig::compare_simpler_models`] weighs a
/// richer registration against, in order. Translations first: a shift-only burst
/// ends the comparison there. Then similarities: a hand-held burst turns, and on
/// aliased frames an affine fit's stretch and shear are biased where a rotation and
/// scale are not.
pub const MODEL_CANDIDATES: [Model; 2] = [Model::Translation, Model::Similarity];

impl Registrar for register::Config {
    fn restricted(&self, model: Model) -> Option<Box<dyn Registrar>> {
        (model < self.model && self.method.supports(model)).then(|| {
            let mut t = self.clone();
            t.model = model;
            // a start of a richer model is no such motion: keep its nearest (projecting
            // onto a simpler model fails only on a degenerate start)
            t.initial = t
                .initial
                .and_then(|h| register::motion::project_to_model(&h, model).ok());
            Box::new(t) as Box<dyn Registrar>
        })
    }

    fn register(
        &self,
        reference: ArrayView2<'_, f32>,
        moving: ArrayView2<'_, f32>,
    ) -> std::result::Result<register::Registration, String> {
        register::register(reference, moving, self).map_err(|e| e.to_string())
    }

    /// As [`register::register`], except for periodic texture (a facade, a fabric),
    /// which the local-phase method refuses ([`register::Error::AmbiguousTexture`]):
    /// its registration is defined only modulo the repeat. The frames of a burst
    /// move little, so such a frame is registered again from the identity (or from
    /// [`register::Config::initial`]) with the periodicity check off, and the result
    /// is kept only if it moves no corner (nor the centre) of the frame by more than
    /// [`PERIODIC_MAX_MOTION`] of the repeat length — the alias nearest the start,
    /// which is the right one for a burst; a larger motion keeps the refusal.
    fn register_burst_frame(
        &self,
        reference: ArrayView2<'_, f32>,
        moving: ArrayView2<'_, f32>,
    ) -> std::result::Result<(register::Registration, Option<String>), String> {
        match register::register(reference, moving, self) {
            Ok(r) => Ok((r, None)),
            Err(refused @ register::Error::AmbiguousTexture { lag_x, lag_y, .. }) => {
                let start = self.initial.unwrap_or_else(Transform::identity);
                let mut local = self.clone();
                local.initial = Some(start);
                // 1 or more disables the check (`PhaseConfig::max_periodicity`)
                local.phase.max_periodicity = 1.0;
                let reg = register::register(reference, moving, &local).map_err(|e| e.to_string())?;
                let period = lag_x.hypot(lag_y);
                let relative = start
                    .inverse()
                    .map(|s| reg.transform.compose(&s))
                    .map_err(|e| e.to_string())?;
                let motion = register::motion::max_corner_displacement(&relative, reference.dim());
                if motion <= PERIODIC_MAX_MOTION * period {
                    Ok((
                        reg,
                        Some(format!(
                            "periodic reference (repeat {period:.1} px): registered locally from \
                             the start, motion {motion:.2} px"
                        )),
                    ))
                } else {
                    Err(format!(
                        "{refused}; registered locally, the frame moves {motion:.1} px, more than \
                         {PERIODIC_MAX_MOTION} of the repeat"
                    ))
                }
            }
            Err(e) => Err(e.to_string()),
        }
    }
}

/// Parameters of [`Pipeline`].
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineConfig {
    /// Index of the reference frame (the HR grid is aligned with it). Default 0.
    pub reference: usize,
    /// Registration used by [`Pipeline::run`]. Default: local phase, affine.
    pub registration: register::Config,
    /// Reconstruction parameters (scale, PSF, solver, illumination, frame weighting).
    pub reconstruction: ReconstructionConfig,
    /// Drop frames whose registration reports `converged = false`. Default true.
    pub drop_unconverged: bool,
    /// Drop frames whose registration residual exceeds this multiple of the median
    /// residual of the burst (needs >= 3 registered frames). Default 4.
    pub registration_residual_drop: f64,
    /// Estimate the PSF from the frames ([`crate::blind_psf`]) and use it instead of
    /// `reconstruction.operator.psf`, for bursts whose blur is not known (the CLI's
    /// default). Default `None`: the configured PSF.
    pub blind_psf: Option<BlindPsfConfig>,
    /// Refine the registration against the reconstruction ([`crate::refine`]: each
    /// frame re-registered to the frame the model predicts from the HR estimate, then
    /// the reconstruction repeated) in [`Pipeline::run`] and
    /// [`Pipeline::run_with_registrar`], on bursts sharp enough to alias
    /// ([`RefineConfig::max_psf_sigma`]); supplied transforms are kept as given.
    /// Default `None` (the CLI's default: `Some(RefineConfig::default())`).
    pub refine_registration: Option<RefineConfig>,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            reference: 0,
            registration: register::Config::default(),
            reconstruction: ReconstructionConfig::default(),
            drop_unconverged: true,
            registration_residual_drop: 4.0,
            blind_psf: None,
            refine_registration: None,
        }
    }
}

impl PipelineConfig {
    /// This configuration for frames decoded from JPEG files whose luminance
    /// quantisation table is `table` ([`imaging::io::load_jpeg_quantization`]; the
    /// coarsest one for frames from several files): the noise level that the map
    /// solver's automatic weights use then includes the compression error, and the
    /// blind PSF estimate fits its spectrum floor up to the noise before compression
    /// and tests its tiles' texture against the compression error
    /// ([`crate::compression`]). It sets [`crate::noise::NoiseConfig::jpeg`] of a map
    /// solver that estimates its noise level and of [`PipelineConfig::blind_psf`], so
    /// call it after choosing them; a known noise level and the other solvers are
    /// left as they are.
    pub fn with_jpeg_quantization(mut self, table: QuantTable) -> Self {
        if let Solver::Map(m) = &mut self.reconstruction.solver
            && let NoiseLevel::Estimate(cfg) = &mut m.noise
        {
            cfg.jpeg = Some(table);
        }
        if let Some(b) = &mut self.blind_psf {
            b.noise.jpeg = Some(table);
        }
        self
    }
}

/// Diagnostics of one frame.
#[derive(Debug, Clone)]
pub struct FrameDiagnostics {
    /// The transform used (`x_k = H_k x_ref`; identity for a frame whose registration failed).
    pub transform: Transform,
    /// The registration result, when the frame was registered.
    pub registration: Option<register::Registration>,
    /// Why registration failed, if it did.
    pub registration_error: Option<String>,
    /// How the frame was registered when it differs from the method's usual run (for
    /// example a periodic reference registered locally, [`Registrar::register_burst_frame`]).
    pub registration_note: Option<String>,
    /// What the reconstruction did with the frame (weight, dropped, residual).
    pub report: FrameReport,
    /// The last round of registration refinement, with
    /// [`PipelineConfig::refine_registration`] (`None` for the reference, dropped
    /// frames and supplied transforms).
    pub refinement: Option<FrameRefinement>,
}

/// The pipeline's result.
#[derive(Debug, Clone)]
pub struct PipelineOutput {
    /// The HR image.
    pub image: Image,
    /// Per-frame diagnostics, in input order.
    pub frames: Vec<FrameDiagnostics>,
    /// The full reconstruction result (solver report, passes).
    pub reconstruction: Reconstruction,
    /// The blind PSF estimate, when [`PipelineConfig::blind_psf`] is set.
    pub psf_estimate: Option<BlurEstimate>,
    /// The comparisons of the registration with simpler models' in the order made
    /// ([`RefineConfig::compare_simpler_models`], [`MODEL_CANDIDATES`]): empty when the
    /// pipeline made none; after one that kept the simpler model, no other is made.
    pub motion_comparisons: Vec<MotionComparison>,
}

/// How the registration's transforms and those of a simpler model explained an
/// aliased burst ([`RefineConfig::compare_simpler_models`]). The registration's are
/// the set kept so far: the model as asked, unless an earlier comparison kept a
/// simpler one (which ends the comparisons).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionComparison {
    /// The simpler model weighed.
    pub model: Model,
    /// Median over the frames both registrations kept of the simpler registration's
    /// residual over the registration's own ([`register::Registration::residual`]),
    /// each frame the registration kept and the simpler one lost (failed or dropped)
    /// counted as infinity; NaN when there is no frame of either kind.
    pub residual_ratio: f64,
    /// The reconstructions' verdict; `None` when `residual_ratio` exceeded
    /// [`RefineConfig::max_residual_ratio`], which rules the simpler model out without
    /// one.
    pub misfits: Option<Misfits>,
    /// Whether the simpler model's transforms were kept (the lower misfit).
    pub kept_simpler: bool,
}

/// How well each set of transforms' reconstruction predicts the frames
/// ([`MotionComparison::misfits`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Misfits {
    /// RMS over the frames of [`prediction_misfit`] (grey levels) with the
    /// registration's transforms and their reconstruction.
    pub misfit: f64,
    /// The same with the simpler model's transforms and their reconstruction.
    pub simpler_misfit: f64,
    /// Solver iterations of the registration's reconstruction.
    pub iterations: usize,
    /// Solver iterations of the simpler set's reconstruction (at most
    /// [`RefineConfig::comparison_budget`] times `iterations`, for the MAP solver).
    pub simpler_iterations: usize,
}

/// Multi-frame super-resolution from a burst.
///
/// ```
/// use imaging::geometry::Transform;
/// use srrecon::operator::{Operator, OperatorConfig};
/// use srrecon::{Pipeline, PipelineConfig, ReconstructionConfig};
///
/// let op_cfg = OperatorConfig { scale: 2.0, ..Default::default() };
/// let lr = (32, 32);
/// let t: Vec<Transform> = (0..4).map(|k| Transform::translation(0.5 * (k % 2) as f64, 0.5 * (k / 2) as f64)).collect();
/// let op = Operator::new(lr, &[lr; 4], &t, None, &op_cfg).unwrap();
/// let hr = ndarray::Array2::from_shape_fn(op.hr_dim(), |(y, x)| 100.0 + 50.0 * ((x + y) as f32 * 0.2).sin());
/// let frames = op.forward(hr.view()).unwrap();
/// let cfg = PipelineConfig { reconstruction: ReconstructionConfig { operator: op_cfg, ..Default::default() }, ..Default::default() };
/// let out = Pipeline::new(cfg).run_with_transforms(&frames, &t).unwrap();
/// assert_eq!(out.image.dim(), (64, 64));
/// assert!(out.frames.iter().all(|f| !f.report.dropped));
/// ```
#[derive(Debug, Clone, Default)]
pub struct Pipeline {
    config: PipelineConfig,
}

impl Pipeline {
    /// A pipeline with `config`.
    pub fn new(config: PipelineConfig) -> Self {
        Self { config }
    }

    /// The configuration.
    pub fn config(&self) -> &PipelineConfig {
        &self.config
    }

    /// Registers every frame to the reference with `config.registration`, then
    /// reconstructs.
    pub fn run(&self, frames: &[Image]) -> Result<PipelineOutput> {
        self.run_with_registrar(frames, &self.config.registration)
    }

    /// The reconstruction parameters for `frames`: the configured ones, with the PSF
    /// estimated from the frames when [`PipelineConfig::blind_psf`] is set (with the
    /// map solver's known noise level, if given).
    fn reconstruction_config(
        &self,
        frames: &[Image],
    ) -> Result<(ReconstructionConfig, Option<BlurEstimate>)> {
        let mut rc = self.config.reconstruction;
        let Some(blind) = &self.config.blind_psf else {
            return Ok((rc, None));
        };
        let known_noise = match rc.solver {
            Solver::Map(m) => match m.noise {
                NoiseLevel::Known(s) => Some(s),
                NoiseLevel::Estimate(_) => None,
            },
            _ => None,
        };
        let refs: Vec<&Image> = frames.iter().collect();
        let estimate = estimate_blur(&refs, rc.operator.scale, known_noise, blind)?;
        rc.operator.psf = estimate.psf();
        Ok((rc, Some(estimate)))
    }

    /// Reconstructs with supplied transforms (reference LR -> frame LR), no registration.
    pub fn run_with_transforms(&self, frames: &[Image], transforms: &[Transform]) -> Result<PipelineOutput> {
        validate_frames(frames, self.config.reference)?;
        let (rc, psf_estimate) = self.reconstruction_config(frames)?;
        let rec = reconstruct_weighted(frames, transforms, self.config.reference, None, &rc)?;
        let diag = transforms
            .iter()
            .zip(&rec.frames)
            .map(|(t, r)| FrameDiagnostics {
                transform: *t,
                registration: None,
                registration_error: None,
                registration_note: None,
                report: r.clone(),
                refinement: None,
            })
            .collect();
        Ok(PipelineOutput {
            image: rec.image.clone(),
            frames: diag,
            reconstruction: rec,
            psf_estimate,
            motion_comparisons: Vec::new(),
        })
    }

    /// Registers every frame to the reference with `registrar` (in parallel over
    /// frames), then reconstructs. Frames whose registration fails, does not converge
    /// (with `drop_unconverged`) or has an outlying residual are dropped and reported.
    pub fn run_with_registrar(&self, frames: &[Image], registrar: &dyn Registrar) -> Result<PipelineOutput> {
        let cfg = &self.config;
        validate_frames(frames, cfg.reference)?;
        if !(cfg.registration_residual_drop.is_finite() && cfg.registration_residual_drop >= 1.0) {
            return Err(Error::InvalidParameter {
                name: "registration_residual_drop",
                value: cfg.registration_residual_drop,
                reason: "must be finite and >= 1",
            });
        }
        let mut burst = self.register_burst(frames, registrar);
        let (rc, psf_estimate) = self.reconstruction_config(frames)?;
        let mut rec =
            reconstruct_weighted(frames, &burst.transforms, cfg.reference, Some(&burst.prior), &rc)?;
        let mut refinements: Vec<Option<FrameRefinement>> = vec![None; frames.len()];
        if let Some(refine) = &cfg.refine_registration {
            refine.validate()?;
        }
        let refine = match &cfg.refine_registration {
            Some(r) if r.applies_to(&rc.operator.psf, rc.operator.scale)? => Some(r),
            _ => None,
        };
        let mut motion_comparisons = Vec::new();
        if let Some(refine) = refine {
            if refine.compare_simpler_models {
                for model in MODEL_CANDIDATES {
                    let Some(simpler) = registrar.restricted(model) else {
                        continue;
                    };
                    let comparison;
                    (burst, rec, comparison) =
                        self.weigh_simpler(frames, burst, rec, (model, simpler.as_ref()), &rc, refine)?;
                    let kept = comparison.kept_simpler;
                    motion_comparisons.push(comparison);
                    // the simplest model that explains the burst ends it
                    if kept {
                        break;
                    }
                }
            }
            for _ in 0..refine.rounds {
                let on: Vec<bool> = rec
                    .frames
                    .iter()
                    .enumerate()
                    .map(|(k, f)| k != cfg.reference && !f.dropped)
                    .collect();
                let refined = refine_transforms(
                    frames,
                    &burst.transforms,
                    cfg.reference,
                    &on,
                    rec.image.view(),
                    &rc.operator,
                    refine,
                )?;
                let moved = refined.iter().any(|r| r.accepted);
                for (k, r) in refined.into_iter().enumerate() {
                    if on[k] {
                        burst.transforms[k] = r.transform;
                        refinements[k] = Some(r);
                    }
                }
                if !moved {
                    break;
                }
                // the frames moved a fraction of a pixel: start from where they were
                let inputs = FrameInputs {
                    prior: Some(&burst.prior),
                    start: Some(rec.image.view()),
                    ..Default::default()
                };
                rec = reconstruct_with(frames, &burst.transforms, cfg.reference, &inputs, &rc)?;
            }
        }
        let diag = burst
            .results
            .into_iter()
            .zip(burst.notes)
            .zip(&burst.transforms)
            .zip(&rec.frames)
            .zip(refinements)
            .map(|((((r, registration_note), t), rep), refinement)| {
                let (registration, registration_error) = match r {
                    None => (None, None),
                    Some(Ok(reg)) => (Some(reg), None),
                    Some(Err(e)) => (None, Some(e)),
                };
                FrameDiagnostics {
                    transform: *t,
                    registration,
                    registration_error,
                    registration_note,
                    report: rep.clone(),
                    refinement,
                }
            })
            .collect();
        Ok(PipelineOutput {
            image: rec.image.clone(),
            frames: diag,
            reconstruction: rec,
            psf_estimate,
            motion_comparisons,
        })
    }

    /// [`RefineConfig::compare_simpler_models`]: registers the burst again with the
    /// candidate `(model, simpler)` (the registration restricted to `model`); unless
    /// its residuals rule it out ([`RefineConfig::max_residual_ratio`]), judges both sets of transforms by
    /// one solve each (the simpler set's within [`RefineConfig::comparison_budget`]),
    /// and returns the set kept with its full reconstruction (`rec` when the given set
    /// is kept).
    fn weigh_simpler(
        &self,
        frames: &[Image],
        burst: RegisteredBurst,
        rec: Reconstruction,
        (model, simpler): (Model, &dyn Registrar),
        rc: &ReconstructionConfig,
        refine: &RefineConfig,
    ) -> Result<(RegisteredBurst, Reconstruction, MotionComparison)> {
        let reference = self.config.reference;
        let alt = self.register_burst(frames, simpler);
        // the frames both registrations kept, each against its own reconstruction
        let both: Vec<bool> = (0..frames.len())
            .map(|k| k != reference && burst.prior[k].0 > 0.0 && alt.prior[k].0 > 0.0)
            .collect();
        let residual_ratio = median_residual_ratio(&alt, &burst, &both);
        // the local shifts themselves say the motion is no such motion (NaN: no
        // evidence)
        if residual_ratio > refine.max_residual_ratio {
            let comparison = MotionComparison {
                model,
                residual_ratio,
                misfits: None,
                kept_simpler: false,
            };
            return Ok((burst, rec, comparison));
        }
        // both sets judged alike, by one solve each without the outlier passes: a
        // wrong set makes every pixel an outlier, and those passes would cost many
        // solves to say what the first one shows
        let quick = ReconstructionConfig {
            weighting: FrameWeighting {
                enabled: false,
                ..rc.weighting
            },
            blur_field: None,
            ..*rc
        };
        // both sets judged on the same frames: a set that reconstructs from fewer
        // frames fits those more closely
        let on_both = |b: &RegisteredBurst| -> Vec<(f64, Option<String>)> {
            b.prior
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    if k == reference || both[k] {
                        p.clone()
                    } else {
                        (0.0, p.1.clone())
                    }
                })
                .collect()
        };
        let solve = |b: &RegisteredBurst, cfg: &ReconstructionConfig| {
            reconstruct_weighted(frames, &b.transforms, reference, Some(&on_both(b)), cfg)
        };
        let misfit = |b: &RegisteredBurst, r: &Reconstruction| {
            burst_misfit(frames, &b.transforms, reference, &both, r, rc, refine.margin)
        };
        // the registration's own frames are all in `both` when the simpler set lost
        // none of them
        let same_frames = (0..frames.len()).all(|k| k == reference || both[k] || burst.prior[k].0 <= 0.0);
        // a reconstruction that needed a single solve on the same frames is the quick
        // one already
        let (given, iterations) = if rec.passes == 1 && same_frames {
            (misfit(&burst, &rec)?, rec.solve.iterations)
        } else {
            let r = solve(&burst, &quick)?;
            (misfit(&burst, &r)?, r.solve.iterations)
        };
        // the simpler set gets the work the registration's own set needed: a wrong set
        // converges slowly, and its misfit is far above by then
        let budget = ReconstructionConfig {
            solver: quick
                .solver
                .with_iteration_cap(refine.comparison_budget * iterations as f64),
            ..quick
        };
        let alt_rec = solve(&alt, &budget)?;
        let simpler_misfit = misfit(&alt, &alt_rec)?;
        let comparison = MotionComparison {
            model,
            residual_ratio,
            misfits: Some(Misfits {
                misfit: given,
                simpler_misfit,
                iterations,
                simpler_iterations: alt_rec.solve.iterations,
            }),
            kept_simpler: simpler_misfit < given,
        };
        if comparison.kept_simpler {
            // the full reconstruction of these transforms, from their quick one
            let inputs = FrameInputs {
                prior: Some(&alt.prior),
                start: Some(alt_rec.image.view()),
                ..Default::default()
            };
            let full = reconstruct_with(frames, &alt.transforms, reference, &inputs, rc)?;
            Ok((alt, full, comparison))
        } else {
            Ok((burst, rec, comparison))
        }
    }

    /// Registers every non-reference frame with `registrar` (in parallel) and decides
    /// each frame's prior weight: 0 for a failed, unconverged (with
    /// `drop_unconverged`) or outlying registration.
    fn register_burst(&self, frames: &[Image], registrar: &dyn Registrar) -> RegisteredBurst {
        let cfg = &self.config;
        let reference = frames[cfg.reference].view();
        // (registration or why it failed, note); `None` for the reference
        let (results, notes): (
            Vec<Option<std::result::Result<register::Registration, String>>>,
            Vec<_>,
        ) = frames
            .par_iter()
            .enumerate()
            .map(|(k, f)| {
                if k == cfg.reference {
                    return (None, None);
                }
                match registrar.register_burst_frame(reference, f.view()) {
                    Ok((reg, note)) => (Some(Ok(reg)), note),
                    Err(e) => (Some(Err(e)), None),
                }
            })
            .unzip();
        let mut residuals: Vec<f64> = results
            .iter()
            .flatten()
            .filter_map(|r| r.as_ref().ok())
            .map(|r| r.residual)
            .filter(|v| v.is_finite())
            .collect();
        residuals.sort_by(f64::total_cmp);
        let median = (residuals.len() >= 3).then(|| residuals[residuals.len() / 2]);
        let mut transforms = Vec::with_capacity(frames.len());
        let mut prior = Vec::with_capacity(frames.len());
        for r in &results {
            match r {
                None => {
                    transforms.push(Transform::identity());
                    prior.push((1.0, None));
                }
                Some(Err(msg)) => {
                    transforms.push(Transform::identity());
                    prior.push((0.0, Some(format!("registration failed: {msg}"))));
                }
                Some(Ok(reg)) => {
                    transforms.push(reg.transform);
                    let outlying =
                        median.is_some_and(|m| m > 0.0 && reg.residual > cfg.registration_residual_drop * m);
                    if cfg.drop_unconverged && !reg.converged {
                        prior.push((0.0, Some("registration did not converge".to_string())));
                    } else if outlying || !reg.residual.is_finite() {
                        prior.push((
                            0.0,
                            Some(format!("registration residual {:.3} is an outlier", reg.residual)),
                        ));
                    } else {
                        prior.push((1.0, None));
                    }
                }
            }
        }
        RegisteredBurst {
            results,
            notes,
            transforms,
            prior,
        }
    }
}

/// RMS over the frames flagged in `on` of [`prediction_misfit`] against `rec`'s image.
fn burst_misfit(
    frames: &[Image],
    transforms: &[Transform],
    reference: usize,
    on: &[bool],
    rec: &Reconstruction,
    rc: &ReconstructionConfig,
    margin: usize,
) -> Result<f64> {
    let per_frame = prediction_misfit(
        frames,
        transforms,
        reference,
        on,
        rec.image.view(),
        &rc.operator,
        margin,
    )?;
    let used: Vec<f64> = per_frame.into_iter().filter(|m| m.is_finite()).collect();
    Ok((used.iter().map(|m| m * m).sum::<f64>() / used.len().max(1) as f64).sqrt())
}

/// Median of `alt`'s registration residual over `given`'s, over the frames flagged in
/// `on` (both residuals finite and positive) and the frames `given` kept but `alt`
/// did not (failed, or dropped as outlying), which count as infinitely worse: a
/// model that cannot register a frame the other registers does not explain it. NaN
/// when there is no frame of either kind.
fn median_residual_ratio(alt: &RegisteredBurst, given: &RegisteredBurst, on: &[bool]) -> f64 {
    let lost = given
        .prior
        .iter()
        .zip(&alt.prior)
        .zip(&given.results)
        .filter(|((g, a), r)| r.is_some() && g.0 > 0.0 && a.0 <= 0.0)
        .count();
    let mut ratios: Vec<f64> = alt
        .results
        .iter()
        .zip(&given.results)
        .zip(on)
        .filter_map(|((a, g), &on)| match (a, g) {
            (Some(Ok(a)), Some(Ok(g))) if on => Some(a.residual / g.residual),
            _ => None,
        })
        .filter(|r| r.is_finite() && *r > 0.0)
        .chain(std::iter::repeat_n(f64::INFINITY, lost))
        .collect();
    ratios.sort_by(f64::total_cmp);
    match ratios.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => ratios[n / 2],
        n => 0.5 * (ratios[n / 2 - 1] + ratios[n / 2]),
    }
}

/// One registration of a burst: per frame the registration (or why it failed; `None`
/// for the reference), its note, the transform used and the prior weight with the
/// reason for a zero.
struct RegisteredBurst {
    results: Vec<Option<std::result::Result<register::Registration, String>>>,
    notes: Vec<Option<String>>,
    transforms: Vec<Transform>,
    prior: Vec<(f64, Option<String>)>,
}
