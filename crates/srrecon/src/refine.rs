//! Registration refined against the reconstruction: each frame re-registered to the
//! frame the imaging model predicts from the HR estimate.
//!
//! Registering two low-resolution frames to each other is biased where they alias:
//! the frames see the fine detail at different sub-pixel phases, so their aliases
//! differ and pull the fit (phase correlation, ECC and our local phase alike; a few
//! hundredths of an LR pixel on sharp bursts). Super-resolution is most sensitive to
//! exactly that error — on sharp, strongly aliased bursts it can cost more than half
//! of what the reconstruction gains with the true motion. The HR estimate `x̂` has no
//! aliasing, and the model predicts each frame *with* its aliases:
//! `s_k(u) = (B x̂)(A H_k⁻¹ u)` (the operator of [`crate::operator`] without the gain).
//! Refinement fits a small motion `D` and a photometric gain and offset of each frame
//! to it (joint registration and reconstruction, after Hardie, Barnard & Armstrong
//! 1997):
//!
//! ```text
//! min_{p, α, β} Σ_u ρ( y_k(u) - α s_k(D(p)⁻¹ u) - β ),     H_k <- D(p) H_k,
//! ```
//!
//! by Gauss–Newton with Huber weights (`ρ`, scale from the residuals' MAD), `D` in the
//! motion model of the registration (projective refined as affine) in the normalised
//! frame of [`register::motion`]. The linearisation is
//! `s_k(D⁻¹ u) ≈ s_k(u) - ∇_u s_k · (D u - u)`, with `∇_u s_k` the HR gradient of
//! `B x̂` (central differences) sampled like `s_k` and carried to frame coordinates
//! through the Jacobian of `A H_k⁻¹`. A frame keeps its transform when the fit does
//! not lower its residual or moves it further than [`RefineConfig::max_motion`].
//! The reference frame defines the coordinates and is not refined.
//!
//! The reconstruction absorbs part of each frame's misregistration (it was fitted to
//! the frames with their registered transforms), so a round recovers only part of
//! the error; [`crate::Pipeline`] runs [`RefineConfig::rounds`] rounds of refinement
//! and reconstruction. Blurred bursts alias little and their registration is not
//! biased, so the pipeline refines only bursts whose PSF is at most
//! [`RefineConfig::max_psf_sigma`] LR pixels.
//!
//! # Measured
//!
//! Photographs through an independent simulator (OpenCV; 120 bursts at x2 and x3,
//! blur from none to σ 2 HR px or area averaging, noise σ 1 and 4, registered by the
//! CLI: `xtask/studies/psf_photos.py --register --policies auto`, with and without
//! `--cli-args --no-refine`): geometric-mean `eps_re` / bicubic 0.738 without and
//! 0.724 with the refinement (0.668 with the true transforms); 29 bursts more than
//! 1 % better (up to 24 %, the sharpest: x2 `tower` unblurred 0.728 -> 0.551), 1 more
//! than 1 % worse (1.1 %), the rest within 1 %. The bursts that gained were
//! those whose PSF came out below about 0.3 LR pixels; above, the change stayed
//! within ±0.5 %. Mean registration error of the unblurred bursts 0.101 -> 0.094 LR
//! px (σ 0.5: 0.060 -> 0.054). Cost: a refinement (a few Gauss–Newton passes over
//! each frame) and a reconstruction per round, started from the one before
//! ([`crate::FrameInputs::start`]: the frames moved a fraction of a pixel, so the
//! solve ends after a few iterations instead of converging again from the bicubic
//! pilot); `cargo bench -p srrecon --
//! pipeline_phase_registration_recommended_blind_psf_refined` times the pipeline
//! with it forced on.
//!
//! # Which motion model
//!
//! Aliasing biases a richer model's extra terms far more than a shift: the local bias
//! varies over the frame (it follows the moiré), and a fitted stretch or shear turns
//! that variation into corner errors, worst on strongly aliased, mostly flat frames (a
//! lattice tower against the sky at x3), where a translation averages the bias out. The
//! refinement cannot undo that: it is held to [`RefineConfig::max_motion`], and its
//! reconstruction has partly absorbed the error. So with
//! [`RefineConfig::compare_simpler_models`], before refining, [`crate::Pipeline`] also
//! registers the burst with translations only ([`crate::Registrar::restricted`]),
//! reconstructs with each set (one solve, without the outlier passes, which a wrong set
//! would make long) and keeps whichever its reconstruction predicts the frames better
//! with ([`prediction_misfit`], RMS over the frames both registrations kept): the true
//! motion makes the frames consistent with one scene; a biased one does not. A real
//! rotation leaves translations the worse fit and keeps the richer model. Measured with
//! the photographs above (`psf_photos.py --register --policies auto`, and `--cli-args
//! --keep-model` for the model as asked): geometric mean 0.724 -> 0.686 (true
//! transforms 0.668), mean registration error of the unblurred bursts 0.094 -> 0.050 LR
//! px (worst 0.491 -> 0.176; σ 0.5: 0.054 -> 0.034), 32 bursts more than 1 % better (up
//! to 40 %: x2 `tower` unblurred 0.551 -> 0.329), none more than 1 % worse. With every
//! frame also rotated by up to 1° (`--rotation 1`), where the affine model is right,
//! every burst keeps its result (0.715 either way; true transforms 0.674).
//!
//! When translations lose and the model is richer than a similarity, the burst is
//! weighed against similarities the same way ([`crate::MODEL_CANDIDATES`]): a
//! hand-held burst turns, and aliasing biases a rotation and an isotropic scale less
//! than an affine fit's stretch and shear (two terms fewer to absorb the moiré).
//! Measured with the photographs' frames rotated by up to 20° (`--rotation 20`):
//! geometric mean 0.716 -> 0.706, 14 bursts more than 1 % better (x2 `tower`
//! unblurred 0.620 -> 0.393, x3 `phone_b` unblurred 0.487 -> 0.402), 1 more than 1 %
//! worse (1.2 %); similarities kept on 58 bursts, the affine model on 13; mean
//! registration error of the unblurred bursts 0.058 -> 0.054 LR px (σ 0.5: 0.036 ->
//! 0.027). With a real stretch as well (`--rotation 5 --stretch 0.02`: each frame
//! also stretched by up to 2 % along a random axis and shrunk as much across, an
//! affine motion) the affine model is kept: the residuals rule similarities out on 37
//! bursts, the reconstructions on 31, similarities won on 2 (both better by more than
//! 1 %, none worse; 0.718 -> 0.717). Shifts only: every burst within 1 % (0.686
//! either way).
//!
//! Each comparison costs a registration with the simpler model and, on aliased bursts
//! only, up to two solves. Two things keep that down without changing a verdict. The
//! registrations' own residuals ([`register::Registration::residual`]) show a real
//! rotation (or stretch) already: when the simpler model's is more than
//! [`RefineConfig::max_residual_ratio`] (1.5) times the richer model's (median over
//! the frames), the local shifts are not of that model and nothing is reconstructed.
//! A frame the richer model registers and the simpler one does not (failed or
//! dropped) counts as an infinite ratio, and the two sets are solved and judged on
//! the frames both kept only: over fewer frames a reconstruction fits them more
//! closely. Before, a burst
//! rotated by up to 20° (x3 `phone_a`, σ 0.5, in `psf_photos.py --register
//! --rotation 20 --policies auto`), whose translation-only registration failed on 8
//! of its 9 frames, kept the translations on the one frame left, and its
//! reconstruction from two frames. And the
//! translations' solve gets at most the iterations the registration's own needed
//! ([`RefineConfig::comparison_budget`]): a wrong set converges slowly, a right one
//! about as fast. On the photographs (the study prints the verdicts and ratios) the 59
//! shift-only bursts where translations won had ratios of 1.000–1.163; with rotations
//! up to 1°, 44 of 71 compared bursts were ruled out by the residuals (1.508–6.399)
//! and the other 27 kept the model after reconstructing (1.062–1.492); the two
//! shortcuts changed no burst's result in either study. (Starting the refinement's
//! re-solves from the previous estimate, added after, left both geometric means as
//! they were at three decimals and moved single bursts by up to ±2.5 %: 13 better and
//! 8 worse by more than 0.2 % with shifts only, 3 and 15 with rotations; the figures
//! above are with it.) The forced-refinement
//! bench (`cargo bench -p srrecon --
//! pipeline_phase_registration_recommended_blind_psf_refined`: blurred bursts with
//! affine motion, rotations of up to 2°, refinement forced on; medians on 2 cores)
//! took 0.68 s for 8 frames of 128 x 96 and 9.8 s for 8 of 512 x 512 (with the
//! refinement's warm starts, commit b35d741), against 1.73 and 27.3 s with the full
//! comparison and cold starts (commit 9541ef0) and 0.58 and 8.1 s before there was a
//! comparison. Measured again at commit 2799fc5 it took 1.06 and 11.6 s; the
//! unrefined `pipeline_phase_registration` bench (173 ms at 128 x 96 in
//! `docs/results/bench.md`) took 259–260 ms the same day. That is the machine, not a
//! change: `reconstruct_true_transforms` at eight commits from b35d741 on measured
//! 140–208 ms in one session, the same code 166–208 ms minutes apart, against 105 ms
//! in bench.md (and the registration's second opinions do not apply: no frame of
//! this burst gets one). The similarity comparison (this burst's affine motion
//! has a stretch and shear, so similarities are registered and then ruled out) makes
//! it 1.23 and 14.4 s in back-to-back runs.

use imaging::Image;
use imaging::geometry::{Model, Transform};
use ndarray::ArrayView2;
use rayon::prelude::*;
use register::gradient::central_gradient;
use register::lsq::NormalEquations;
use register::motion::{Frame, MAX_DOF, increment_matrix, jacobian, max_corner_displacement};

use crate::error::{Error, Result};
use crate::frames::check_image;
use crate::interpolation::{Taps, gather};
use crate::operator::OperatorConfig;
use crate::psf::{Kernel, blur};

/// Standard deviation of a Gaussian per median absolute deviation.
const MAD_TO_SIGMA: f64 = 1.4826;

/// A residual scale below this (grey levels) is taken as this: noise-free synthetic
/// frames would otherwise weight every pixel by its own rounding error.
const MIN_RESIDUAL_SCALE: f64 = 1e-3;

/// Photometric unknowns of the fit: gain `α` and offset `β`.
const PHOTOMETRIC: usize = 2;

/// Parameters of [`refine_transforms`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineConfig {
    /// Refinement rounds in [`crate::Pipeline`]: refine every frame, then reconstruct
    /// again (>= 1). Default 2: the reconstruction absorbs part of each frame's
    /// misregistration, so one round recovers only part of it (module docs).
    pub rounds: usize,
    /// [`crate::Pipeline`] refines only bursts whose PSF (given or estimated) has a
    /// standard deviation of at most this many LR pixels (>= 0; infinity: always): the
    /// registration bias comes from aliasing, which a wider PSF removes before the
    /// sensor samples. Default 0.3 (module docs).
    pub max_psf_sigma: f64,
    /// Gauss–Newton iterations per frame and round (>= 1). Default 8.
    pub iterations: usize,
    /// Iterations stop once an update moves no frame corner by more than this, LR
    /// pixels (> 0). Default 1e-3.
    pub tolerance: f64,
    /// Frame pixels this close to the border are left out (the prediction there leans
    /// on the HR grid's replicated edge), LR pixels. Default 2.
    pub margin: usize,
    /// Huber threshold in robust standard deviations of the residual (> 0): pixels
    /// the estimate cannot explain (moving objects, occlusions) are down-weighted.
    /// Default 1.345.
    pub huber: f64,
    /// A refined transform moving a frame corner by more than this from the start,
    /// LR pixels, is refused (the start came from a registration that converged, so a
    /// large change means the fit went astray). Default 0.5.
    pub max_motion: f64,
    /// Before refining, [`crate::Pipeline::run`] also registers the burst with the
    /// simpler models of [`crate::MODEL_CANDIDATES`] (translations, then
    /// similarities; each when the registration's model is richer) and keeps the
    /// transforms whose reconstruction predicts the frames better
    /// ([`prediction_misfit`]; module docs, "Which motion model"). Default true.
    pub compare_simpler_models: bool,
    /// In that comparison the simpler model's MAP solve runs at most this many times the
    /// iterations the registration's own solve needed (> 0). A wrong set converges
    /// slowly and is already far behind by then; the right one needs about as many as
    /// the registration's (module docs, "Which motion model"). Infinity: no cap.
    /// Default 1.
    pub comparison_budget: f64,
    /// A simpler model whose registration residual is more than this multiple of the
    /// registration's own (median over the frames) is ruled out without
    /// reconstructing (>= 1; infinity: always reconstruct): the local motion itself is
    /// then not of that model. Aliasing raised the ratio to at most 1.16 on the photographs
    /// where translations won (module docs, "Which motion model"; measured with the
    /// local-phase registration, the CLI's default). Default 1.5.
    pub max_residual_ratio: f64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            rounds: 2,
            max_psf_sigma: 0.3,
            iterations: 8,
            tolerance: 1e-3,
            margin: 2,
            huber: 1.345,
            max_motion: 0.5,
            compare_simpler_models: true,
            comparison_budget: 1.0,
            max_residual_ratio: 1.5,
        }
    }
}

/// The checks [`refine_transforms`] and [`prediction_misfit`] share: lengths, the
/// reference, finite pixels and the HR grid of the estimate.
fn check_inputs(
    frames: &[Image],
    transforms: &[Transform],
    reference: usize,
    flags: &[bool],
    x: ArrayView2<'_, f32>,
    operator: &OperatorConfig,
) -> Result<()> {
    if frames.is_empty() {
        return Err(Error::NoFrames);
    }
    if transforms.len() != frames.len() || flags.len() != frames.len() {
        return Err(Error::SizeMismatch {
            what: "transforms or frame flags vs frames",
            expected: (frames.len(), 1),
            got: (transforms.len().min(flags.len()), 1),
        });
    }
    let reference_frame = frames.get(reference).ok_or(Error::InvalidParameter {
        name: "reference index",
        value: reference as f64,
        reason: "must be less than the number of frames",
    })?;
    let expected = crate::frames::hr_dim(reference_frame.dim(), operator.scale)?;
    if x.dim() != expected {
        return Err(Error::SizeMismatch {
            what: "HR estimate vs the reference's HR grid",
            expected,
            got: x.dim(),
        });
    }
    check_image(x, "HR estimate", 0)?;
    for (k, f) in frames.iter().enumerate() {
        check_image(f.view(), "frame", k)?;
    }
    Ok(())
}

/// Misfit of each frame against the frame the imaging model predicts from the HR
/// estimate `x` under `transforms` (as [`refine_transforms`] predicts it, without
/// gain fields): the RMS of `y_k - α s_k - β` over the frame pixels at least `margin`
/// from the border whose sample falls on the HR grid, with `α`, `β` fitted by least
/// squares per frame (global exposure differences are not misregistration). Plain,
/// not robust, RMS: misregistration shows at the scene's edges, which a robust
/// scale would ignore on a mostly flat scene. `NaN` where `on[k]` is false or no
/// pixel qualifies. Errors as [`refine_transforms`].
pub fn prediction_misfit(
    frames: &[Image],
    transforms: &[Transform],
    reference: usize,
    on: &[bool],
    x: ArrayView2<'_, f32>,
    operator: &OperatorConfig,
    margin: usize,
) -> Result<Vec<f64>> {
    check_inputs(frames, transforms, reference, on, x, operator)?;
    let pred = Prediction::new(x, operator)?;
    frames
        .par_iter()
        .zip(transforms)
        .zip(on)
        .enumerate()
        .map(|(k, ((f, t), &on))| {
            if !on {
                return Ok(f64::NAN);
            }
            let mut rows = Vec::with_capacity(f.len());
            residuals(k, f.view(), &pred, t, (1.0, 0.0), margin, &mut rows)?;
            Ok(affine_fit_rms(&rows))
        })
        .collect()
}

/// RMS of `y - α s - β` with `α`, `β` the least-squares fit of the rows' frame
/// values `y = r + s` to their predictions `s` (`NaN` for no rows).
fn affine_fit_rms(rows: &[Row]) -> f64 {
    let n = rows.len() as f64;
    if rows.is_empty() {
        return f64::NAN;
    }
    let (mut ss, mut sy) = (0.0, 0.0);
    for r in rows {
        ss += r.3;
        sy += r.2 + r.3;
    }
    let (ms, my) = (ss / n, sy / n);
    let (mut vss, mut vsy, mut vyy) = (0.0, 0.0, 0.0);
    for r in rows {
        let (ds, dy) = (r.3 - ms, r.2 + r.3 - my);
        vss += ds * ds;
        vsy += ds * dy;
        vyy += dy * dy;
    }
    // residual variance of the regression of y on s
    let explained = if vss > 0.0 { vsy * vsy / vss } else { 0.0 };
    ((vyy - explained).max(0.0) / n).sqrt()
}

impl RefineConfig {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value, reason| Err(Error::InvalidParameter { name, value, reason });
        if self.rounds == 0 {
            return bad("refine.rounds", 0.0, "must be >= 1");
        }
        if self.max_psf_sigma.is_nan() || self.max_psf_sigma < 0.0 {
            return bad("refine.max_psf_sigma", self.max_psf_sigma, "must be >= 0");
        }
        if self.iterations == 0 {
            return bad("refine.iterations", 0.0, "must be >= 1");
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return bad("refine.tolerance", self.tolerance, "must be finite and > 0");
        }
        if !(self.huber.is_finite() && self.huber > 0.0) {
            return bad("refine.huber", self.huber, "must be finite and > 0");
        }
        if !(self.max_motion.is_finite() && self.max_motion > 0.0) {
            return bad("refine.max_motion", self.max_motion, "must be finite and > 0");
        }
        // infinity is allowed: no cap
        if self.comparison_budget.is_nan() || self.comparison_budget <= 0.0 {
            return bad("refine.comparison_budget", self.comparison_budget, "must be > 0");
        }
        if self.max_residual_ratio.is_nan() || self.max_residual_ratio < 1.0 {
            return bad(
                "refine.max_residual_ratio",
                self.max_residual_ratio,
                "must be >= 1",
            );
        }
        Ok(())
    }

    /// Whether [`crate::Pipeline`] refines a burst imaged through `psf` at
    /// magnification `scale`: the PSF's standard deviation in LR pixels is at most
    /// [`RefineConfig::max_psf_sigma`].
    pub fn applies_to(&self, psf: &crate::psf::Psf, scale: f64) -> Result<bool> {
        let sigma_hr = Kernel::new(psf)?.variance().sqrt();
        Ok(sigma_hr / scale <= self.max_psf_sigma)
    }
}

/// What refinement did to one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameRefinement {
    /// The transform after refinement (the given one when not accepted).
    pub transform: Transform,
    /// Whether the refined transform was kept.
    pub accepted: bool,
    /// Largest displacement of a frame corner between the given and the refined
    /// transform, LR pixels.
    pub motion: f64,
    /// Robust RMS residual (grey levels) against the prediction with the given
    /// transform and the fitted gain and offset, and with the refined one.
    pub residual: (f64, f64),
    /// Gauss–Newton iterations run.
    pub iterations: usize,
}

/// The HR estimate's blurred image and its gradients, row-major, sampled like the
/// operator samples `B x`.
struct Prediction {
    dim: (usize, usize),
    scale: f64,
    interpolation: imaging::warp::Interpolation,
    value: Vec<f32>,
    grad_x: Vec<f32>,
    grad_y: Vec<f32>,
}

impl Prediction {
    fn new(x: ArrayView2<'_, f32>, op: &OperatorConfig) -> Result<Prediction> {
        let kernel = Kernel::new(&op.psf)?;
        let b = blur(x, &kernel);
        // row-major buffers for `gather`, as the operator samples `B x`
        let (gx, gy) = central_gradient(b.view());
        let row_major = |img: Image| -> Vec<f32> { img.iter().copied().collect() };
        let (h, w) = b.dim();
        let (value, grad_x, grad_y) = (row_major(b), row_major(gx), row_major(gy));
        Ok(Prediction {
            dim: (h, w),
            scale: op.scale,
            interpolation: op.interpolation,
            value,
            grad_x,
            grad_y,
        })
    }

    /// Value and frame-coordinate gradient of the prediction at frame pixel `(x, y)`
    /// under `inverse` (frame LR -> reference LR), `None` outside the HR grid.
    #[inline]
    fn sample(&self, inverse: &Transform, x: f64, y: f64) -> Option<(f64, f64, f64)> {
        let m = inverse.matrix();
        let wz = m[2][0] * x + m[2][1] * y + m[2][2];
        if wz.abs() < f64::EPSILON {
            return None;
        }
        let px = (m[0][0] * x + m[0][1] * y + m[0][2]) / wz;
        let py = (m[1][0] * x + m[1][1] * y + m[1][2]) / wz;
        let s = self.scale;
        let (hx, hy) = (s * (px + 0.5) - 0.5, s * (py + 0.5) - 0.5);
        let (hh, hw) = (self.dim.0 as f64, self.dim.1 as f64);
        if !(0.0..=hw - 1.0).contains(&hx) || !(0.0..=hh - 1.0).contains(&hy) {
            return None;
        }
        let tx = Taps::new(hx, self.dim.1, self.interpolation);
        let ty = Taps::new(hy, self.dim.0, self.interpolation);
        let v = gather(&self.value, self.dim.1, &tx, &ty) as f64;
        let gx = gather(&self.grad_x, self.dim.1, &tx, &ty) as f64;
        let gy = gather(&self.grad_y, self.dim.1, &tx, &ty) as f64;
        // d(hx, hy)/d(x, y) = s * Jacobian of the homography at (x, y)
        let j00 = s * (m[0][0] - px * m[2][0]) / wz;
        let j01 = s * (m[0][1] - px * m[2][1]) / wz;
        let j10 = s * (m[1][0] - py * m[2][0]) / wz;
        let j11 = s * (m[1][1] - py * m[2][1]) / wz;
        Some((v, gx * j00 + gy * j10, gx * j01 + gy * j11))
    }
}

/// The motion model refinement solves in: the registration's, projective as affine
/// (with the two photometric unknowns the projective model would not fit
/// [`MAX_DOF`]).
fn refinement_model(model: Model) -> Model {
    match model {
        Model::Projective => Model::Affine,
        m => m,
    }
}

/// Median of `v` (reordered); 0 for an empty slice.
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, f64::total_cmp);
    v[mid]
}

/// One usable frame pixel: position, residual `y - α s - β`, the prediction `s` and
/// its frame-coordinate gradient.
type Row = (usize, usize, f64, f64, f64, f64);

/// Fills `out` with one frame's [`Row`]s over the pixels at least `margin` from the
/// border whose sample falls on the HR grid.
fn residuals(
    index: usize,
    frame: ArrayView2<'_, f32>,
    pred: &Prediction,
    transform: &Transform,
    (alpha, beta): (f64, f64),
    margin: usize,
    out: &mut Vec<Row>,
) -> Result<()> {
    let inverse = transform.inverse().map_err(|_| Error::DegenerateTransform {
        frame: index,
        reason: "singular transform",
    })?;
    let (h, w) = frame.dim();
    out.clear();
    for y in margin..h.saturating_sub(margin) {
        for x in margin..w.saturating_sub(margin) {
            if let Some((v, gx, gy)) = pred.sample(&inverse, x as f64, y as f64) {
                let r = frame[[y, x]] as f64 - alpha * v - beta;
                out.push((x, y, r, v, gx, gy));
            }
        }
    }
    Ok(())
}

/// Robust scale (grey levels) of residuals.
fn robust_scale(rows: &[Row]) -> f64 {
    let mut a: Vec<f64> = rows.iter().map(|r| r.2.abs()).collect();
    (MAD_TO_SIGMA * median(&mut a)).max(MIN_RESIDUAL_SCALE)
}

/// Huber-weighted RMS of residuals with threshold `c` (grey levels).
fn huber_rms(rows: &[Row], c: f64) -> f64 {
    if rows.is_empty() {
        return f64::INFINITY;
    }
    let sum: f64 = rows
        .iter()
        .map(|r| {
            let a = r.2.abs();
            if a <= c { a * a } else { c * (2.0 * a - c) }
        })
        .sum();
    (sum / rows.len() as f64).sqrt()
}

/// Refines one frame's transform against the prediction (module docs).
fn refine_frame(
    index: usize,
    frame: ArrayView2<'_, f32>,
    start: &Transform,
    pred: &Prediction,
    cfg: &RefineConfig,
) -> Result<FrameRefinement> {
    let model = refinement_model(start.model());
    let dof = model.dof();
    let nf = Frame::of_dim(frame.dim());
    let mut h = *start;
    let (mut alpha, mut beta) = (1.0, 0.0);
    let mut scale = None;
    let mut iterations = 0;
    let mut rows = Vec::with_capacity(frame.len());
    for it in 0..cfg.iterations {
        match residuals(index, frame, pred, &h, (alpha, beta), cfg.margin, &mut rows) {
            Ok(()) => {}
            // the given transform is the caller's; a degenerate update is only refused
            Err(e) if it == 0 => return Err(e),
            Err(_) => {
                h = *start;
                break;
            }
        }
        if rows.len() < 4 * (dof + PHOTOMETRIC) {
            break;
        }
        // the Huber scale is fixed on the first iteration, so the residuals of
        // successive iterations are measured alike
        let c = *scale.get_or_insert_with(|| cfg.huber * robust_scale(&rows));
        let mut eq = NormalEquations::new(dof + PHOTOMETRIC);
        for &(x, y, r, v, gx, gy) in &rows {
            let (xn, yn) = nf.to_norm(x as f64, y as f64);
            let (jx, jy) = jacobian(model, xn, yn);
            let mut a = [0.0; MAX_DOF];
            // r(p) ≈ r + α ∇s · (d(p) in pixels) - Δα s - Δβ
            for i in 0..dof {
                a[i] = -alpha * nf.s * (gx * jx[i] + gy * jy[i]);
            }
            a[dof] = v;
            a[dof + 1] = 1.0;
            let w = if r.abs() <= c { 1.0 } else { c / r.abs() };
            eq.add(&a, r, w);
        }
        let p = match eq.solve() {
            Ok(p) => p,
            Err(_) => break,
        };
        // a non-finite or singular update ends the fit; the acceptance test decides
        let Some(d) = increment_matrix(model, &p[..dof])
            .ok()
            .and_then(|m| nf.to_pixels(&m).ok())
        else {
            break;
        };
        h = d.compose(&h);
        alpha += p[dof];
        beta += p[dof + 1];
        iterations += 1;
        if max_corner_displacement(&d, frame.dim()) < cfg.tolerance {
            break;
        }
    }
    let Some(c) = scale else {
        return Ok(FrameRefinement {
            transform: *start,
            accepted: false,
            motion: 0.0,
            residual: (f64::INFINITY, f64::INFINITY),
            iterations,
        });
    };
    // the given transform's residual with the fitted photometry, against the refined one's
    residuals(index, frame, pred, start, (alpha, beta), cfg.margin, &mut rows)?;
    let before = huber_rms(&rows, c);
    let after = match residuals(index, frame, pred, &h, (alpha, beta), cfg.margin, &mut rows) {
        Ok(()) => huber_rms(&rows, c),
        Err(_) => f64::INFINITY,
    };
    let motion = start
        .inverse()
        .map(|s| max_corner_displacement(&h.compose(&s), frame.dim()))
        .unwrap_or(f64::INFINITY);
    let accepted =
        after < before && motion <= cfg.max_motion && h.matrix().iter().flatten().all(|v| v.is_finite());
    Ok(FrameRefinement {
        transform: if accepted { h } else { *start },
        accepted,
        motion,
        residual: (before, after),
        iterations,
    })
}

/// Refines every frame's transform (reference LR -> frame LR, `x_k = H_k x_ref`)
/// against the frames predicted from the HR estimate `x` (on the HR grid of frame
/// `reference`) through the PSF and sampling of `operator` (module docs), in
/// parallel over frames. `refine[k] = false` keeps frame `k` as it is (the reference,
/// dropped frames). Errors on mismatched lengths, a reference out of range,
/// non-finite pixels, an HR estimate not of the reference's grid at
/// `operator.scale`, or a bad config.
pub fn refine_transforms(
    frames: &[Image],
    transforms: &[Transform],
    reference: usize,
    refine: &[bool],
    x: ArrayView2<'_, f32>,
    operator: &OperatorConfig,
    config: &RefineConfig,
) -> Result<Vec<FrameRefinement>> {
    config.validate()?;
    check_inputs(frames, transforms, reference, refine, x, operator)?;
    let pred = Prediction::new(x, operator)?;
    frames
        .par_iter()
        .zip(transforms)
        .zip(refine)
        .enumerate()
        .map(|(k, ((f, t), &on))| {
            if on {
                refine_frame(k, f.view(), t, &pred, config)
            } else {
                Ok(FrameRefinement {
                    transform: *t,
                    accepted: false,
                    motion: 0.0,
                    residual: (f64::NAN, f64::NAN),
                    iterations: 0,
                })
            }
        })
        .collect()
}
