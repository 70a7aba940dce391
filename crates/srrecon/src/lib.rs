//! # srrecon — multi-frame super-resolution (thesis ch 2.4.1–2.4.2, 3.7.3)
//!
//! Reconstructs a high-resolution (HR) image `x` from low-resolution (LR) frames
//! under the imaging model of eq 2.32,
//!
//! ```text
//! y_k = L_k D_k B_k F_k x + n_k
//! ```
//!
//! with `F_k` the frame's motion (any planar [`imaging::geometry::Transform`], given in
//! LR pixel coordinates as `x_k = H_k x_ref`), `B_k` the PSF ([`psf::Psf`]: Gaussian or
//! box sensor averaging), `D_k` decimation by any factor > 1 (1.8 and 2.2 in the
//! thesis) and `L_k` an optional gain field, with a constant offset per frame ([`illumination`]). The HR grid follows
//! DESIGN.md: `round(S W) x round(S H)` pixels, HR centre `X` at `(X + 0.5)/S - 0.5` of
//! the reference.
//!
//! - [`operator::Operator`]: `H_k = L_k D_k B_k F_k` applied matrix-free, with the
//!   exact adjoint `H_k^T` as a scatter (`<H x, y> = <x, H^T y>` to rounding).
//! - [`least_squares`]: the ML estimate (eq 2.36–2.39) by simulate-and-correct steepest
//!   descent with exact line search, or conjugate gradients on the normal equations,
//!   optional Tikhonov term. CG converges much faster: in the
//!   `conjugate_gradients_beat_steepest_descent` test (6 frames, x2) CG reaches the
//!   objective of 30 steepest-descent iterations after 11, and after 30 it is 12x lower.
//! - [`robust`]: Farsiu et al.'s L1 data term with optional bilateral TV
//!   ([`regularize::BtvConfig`]: weight, window, decay) and Tikhonov, by steepest
//!   descent with exact line search (nonlinear CG as an option). Unregularised robust
//!   L1 is the default
//!   ([`Solver::default`]), as the thesis uses for Table 3.3.
//! - [`map`] (**recommended**, [`Solver::recommended`], the CLI's default): regularised
//!   MAP — Huber data term, BTV plus a Gaussian smoothness prior — with the weights
//!   chosen automatically by empirical Bayes from the frames' noise level
//!   ([`noise::estimate_noise`]: robust MAD of a second-difference high-pass; for
//!   frames decoded from JPEG, the compression error of [`compression`], from the
//!   files' quantisation table or the steps found in the pixels) and the
//!   initial estimate's difference statistics (the smoothness prior gains weight on
//!   smooth scenes whose differences are near Gaussian, fractal texture, measured by
//!   their kurtosis and correlation: [`map::SmoothScenes`]), solved to convergence by
//!   nonlinear CG
//!   with a closed-form majorise-minimise step and a circulant (FFT) preconditioner,
//!   typically in 10–20 iterations. On the ch 3.7.3 data sets (noise σ 1–6) it lowers
//!   `eps_re` to 0.55–0.71x bicubic on set 1, 0.64–0.74x on set 2 (0.57–0.70x given the
//!   blur fields) and 0.59–0.84x on set 3, against 0.66–0.76x, 0.74–0.78x and
//!   0.80–0.86x for the unregularised default (`docs/results/superres.md`).
//!   Optionally ([`map::MapConfig::cross_validation`], CLI `--cross-validate`) the BTV
//!   constant is chosen per burst by K-fold cross-validation over the frames, at 3–12
//!   times the time (on large bursts it cross-validates on a window). It pays where
//!   the calibrated constant is far from a burst's best (on the ch 3.7.3 sets up to
//!   5 %); on 24 bursts of other scenes, where the calibrated constant is within 0.5 %
//!   of the per-burst best, it is no better (geometric-mean ratio to bicubic 0.578
//!   against 0.576, `examples/cross_validation.rs`).
//! - Optional per-frame spatially varying blur ([`psf::VaryingBlur`],
//!   [`operator::Operator::set_blur_field`]; one blur stack shared by the burst),
//!   either known ([`FrameInputs::blur_sigma`]) or estimated blindly from the frames
//!   ([`blur_field`], [`ReconstructionConfig::blur_field`]: each frame's blur relative
//!   to the others around the given Gaussian PSF; on set 2 it takes the recommended
//!   reconstruction from 0.64x to 0.61x bicubic at σ 1).
//! - [`blind_psf`]: the PSF's width estimated from the frames' power spectrum (a
//!   power-law scene through a Gaussian PSF, aliases folded in) for bursts whose blur
//!   is not known; 0.7 of the fitted blur is used, since a PSF assumed too wide makes
//!   the result ring while one too narrow only leaves blur in, and the fit is bounded
//!   by the sharpest textured tile's, so that a soft scene does not read as lens blur
//!   ([`PipelineConfig::blind_psf`], the CLI's default `--psf auto`; on 48 bursts of
//!   other scenes at x2 with blur from none to σ 2 HR px, 0.71x bicubic against 0.94x
//!   for a fixed σ 1, `examples/blind_psf.rs`; figures for photographs in the module).
//! - [`reconstruct()`] / [`reconstruct_with`]: the whole reconstruction from known transforms, with per-frame
//!   illumination compensation and down-weighting / dropping of frames the model does
//!   not explain, reported per frame; [`Pipeline`] adds registration by a `register`
//!   method (or supplied transforms).
//! - [`refine`]: the registration refined against the reconstruction — each frame
//!   re-registered to the frame the model predicts from the HR estimate, which has the
//!   frame's aliases, then the reconstruction repeated ([`PipelineConfig::refine_registration`],
//!   the CLI's default on bursts whose PSF is at most 0.3 LR pixels; photographs
//!   registered by the CLI: 0.738x -> 0.724x bicubic, 0.668x with the true transforms),
//!   after a check of a richer registration model against translations and then
//!   similarities, which aliasing biases less ([`refine::prediction_misfit`]; the same
//!   photographs 0.724x -> 0.686x; with frames rotated by up to 20°, 0.716x -> 0.706x
//!   from the similarities).
//! - [`baseline::bicubic`]: the bicubic baseline of every SR table.
//!
//! Work is parallel over frames and rows (rayon); memory is `O(frames x LR + HR)`.
//!
//! ```
//! use imaging::geometry::Transform;
//! use srrecon::{ReconstructionConfig, Solver, reconstruct};
//! use srrecon::least_squares::LeastSquaresConfig;
//! use srrecon::operator::{Operator, OperatorConfig};
//! use srrecon::psf::Psf;
//!
//! // an HR scene, and 6 LR frames simulated from it at magnification 1.8
//! let op_cfg = OperatorConfig { scale: 1.8, psf: Psf::Gaussian { sigma: 1.0 }, ..Default::default() };
//! let lr = (40, 40);
//! let transforms: Vec<Transform> = (0..6)
//!     .map(|k| Transform::translation(0.37 * k as f64 % 1.0, 0.61 * k as f64 % 1.0))
//!     .collect();
//! let op = Operator::new(lr, &vec![lr; 6], &transforms, None, &op_cfg).unwrap();
//! let hr = ndarray::Array2::from_shape_fn(op.hr_dim(), |(y, x)| {
//!     128.0 + 60.0 * ((x as f32) * 0.45).sin() * ((y as f32) * 0.3).cos()
//! });
//! let frames = op.forward(hr.view()).unwrap();
//!
//! let cfg = ReconstructionConfig {
//!     operator: op_cfg,
//!     solver: Solver::LeastSquares(LeastSquaresConfig { iterations: 40, ..Default::default() }),
//!     ..Default::default()
//! };
//! let rec = reconstruct(&frames, &transforms, 0, &cfg).unwrap();
//! let bic = srrecon::baseline::bicubic(frames[0].view(), 1.8).unwrap();
//! // RMSE inside a 6-pixel border (border pixels are seen by fewer frames)
//! let inner = ndarray::s![6..66, 6..66];
//! let rmse = |a: &ndarray::Array2<f32>| {
//!     let (a, b) = (a.slice(inner), hr.slice(inner));
//!     (a.iter().zip(b.iter()).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
//! };
//! assert!(rmse(&rec.image) < 0.5 * rmse(&bic));
//! ```

#![warn(missing_docs)]

pub mod baseline;
pub mod blind_psf;
pub mod blur_field;
pub mod compression;
mod descent;
pub mod error;
pub mod frames;
pub mod illumination;
mod interpolation;
pub mod least_squares;
pub mod map;
pub mod noise;
pub mod operator;
pub mod pipeline;
pub mod psf;
pub mod reconstruct;
pub mod refine;
pub mod regularize;
pub mod robust;
pub mod single;
pub mod smooth_scenes;
mod spectral;
pub mod system;
mod window;

pub use error::{Error, Result};
pub use pipeline::{
    FrameDiagnostics, MODEL_CANDIDATES, Misfits, MotionComparison, Pipeline, PipelineConfig, PipelineOutput,
    Registrar,
};
pub use reconstruct::{
    FrameInputs, FrameReport, FrameWeighting, Reconstruction, ReconstructionConfig, Solver, reconstruct,
    reconstruct_weighted, reconstruct_with,
};
