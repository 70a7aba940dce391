//! Sub-pixel image registration from local phase (thesis chapter 3), with the
//! baselines the thesis compares against.
//!
//! [`register`] estimates the planar transform `H` with `x_mov = H x_ref` (DESIGN.md:
//! the content at `x` in the reference is found at `H x` in the moving image) for a
//! [`Model`] (translation, similarity, affine, projective) by one of five
//! [`Method`]s. The two images may differ in size (a crop against the whole view):
//! `H` is in each image's own pixel coordinates, and the Fourier-based steps window
//! each image over its own extent on a common zero-padded canvas.
//!
//! - [`Method::Phase`] — Algorithm 1 (sections 3.5.1–3.5.3): the moving image is
//!   warped by the current estimate, both images are filtered with a bank of complex,
//!   zero-mean Gabor filters (`localphase`), local shifts are read from the phase
//!   differences of `(ωx, 0)` and `(0, ωy)` filters, averaged over frequencies with
//!   the confidence of eq 3.5, and the model is fitted to them by iteratively
//!   reweighted least squares; frequencies rise from low to high (3.5.2) and a
//!   coarse-to-fine pyramid widens the capture range.
//! - [`Method::Gd`] — intensity minimisation (inverse-compositional Gauss–Newton on SSD).
//! - [`Method::Ransac`] — Harris corners on a pyramid, oriented patch descriptors
//!   (invariant to rotation, to scale within 0.5–2 and to local gain), ratio-test
//!   matching, RANSAC with a normalised DLT or a linear fit, the inliers refined to
//!   sub-pixel correspondence by patch alignment, least-squares refit.
//! - [`Method::Fmt`] — Fourier–Mellin (log-polar magnitude spectra) for similarity.
//! - [`Method::PhaseCorr`] — sub-pixel phase correlation for translation.
//!
//! [`crb::translation_crb`] gives the Cramér–Rao lower bound on the translation error
//! under additive white Gaussian noise, and the accuracy measure of the thesis is
//! `imaging::metrics::mean_shift_error` (eq 3.19).
//!
//! ```
//! use imaging::geometry::{Model, Transform};
//! use imaging::warp::{warp, WarpOptions};
//! use register::{register, Config, Method};
//!
//! // a textured, non-periodic reference (Gaussian blobs at pseudo-random places),
//! // and the moving image that sees it through x_mov = H x_ref, H = shift (1.25, -0.5)
//! let blobs: Vec<(f32, f32)> = (0..60u32)
//!     .map(|k| ((k * 37 % 101) as f32 - 2.0, (k * 53 % 97) as f32 - 1.0))
//!     .collect();
//! let reference = ndarray::Array2::from_shape_fn((96, 96), |(y, x)| {
//!     let (x, y) = (x as f32, y as f32);
//!     let v: f32 = blobs.iter().map(|&(bx, by)| (-((x - bx).powi(2) + (y - by).powi(2)) / 12.0).exp()).sum();
//!     40.0 + 120.0 * v
//! });
//! let truth = Transform::translation(1.25, -0.5);
//! let moving = warp(reference.view(), &truth.inverse().unwrap(), (96, 96),
//!                   &WarpOptions::default()).unwrap().image;
//! for method in [Method::Phase, Method::PhaseCorr] {
//!     let cfg = Config::new(method, Model::Translation);
//!     let r = register(reference.view(), moving.view(), &cfg).unwrap();
//!     let m = r.transform.matrix();
//!     assert!((m[0][2] - 1.25).abs() < 0.05 && (m[1][2] + 0.5).abs() < 0.05, "{method}");
//! }
//! ```
#![warn(missing_docs)]

pub mod config;
pub mod crb;
pub mod error;
pub mod fft2;
pub mod fmt;
pub mod gd;
pub mod gradient;
pub mod local_phase;
pub mod lsq;
pub mod motion;
pub mod periodicity;
pub mod phasecorr;
pub mod pyramid;
pub mod ransac;

pub use config::{Config, Method, Registration};
pub use crb::{CrbBound, translation_crb};
pub use error::{Error, Result};
pub use imaging::geometry::{Model, Transform};

use ndarray::ArrayView2;

/// Smallest image side any method accepts, in pixels.
pub const MIN_SIDE: usize = 16;

/// Standard deviation (0..255 scale) below which an image counts as constant.
const MIN_STD: f64 = 0.1;

/// Validates a pair for registration: both non-empty, finite, at least `min_side`
/// pixels a side and not constant. The two may differ in size ([`register`] accepts
/// that); [`validate_pair`] also requires the same size.
pub fn validate_images(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    min_side: usize,
    method: &'static str,
) -> Result<()> {
    imaging::image::validate(reference, "reference image")?;
    imaging::image::validate(moving, "moving image")?;
    for img in [reference, moving] {
        let (rows, cols) = img.dim();
        if rows.min(cols) < min_side {
            return Err(Error::TooSmall {
                rows,
                cols,
                min: min_side,
                method,
            });
        }
    }
    for (img, which) in [(reference, "reference"), (moving, "moving")] {
        let n = img.len() as f64;
        let mean = img.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = img.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        if var.sqrt() < MIN_STD {
            return Err(Error::TooLittleTexture {
                which,
                detail: format!(
                    "intensity standard deviation {:.3} < {MIN_STD} (constant image)",
                    var.sqrt()
                ),
            });
        }
    }
    Ok(())
}

/// Validates a pair of the same size: [`validate_images`] and equal dimensions
/// ([`Error::SizeMismatch`] otherwise), for callers that compare the images pixel by
/// pixel.
pub fn validate_pair(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    min_side: usize,
    method: &'static str,
) -> Result<()> {
    validate_images(reference, moving, min_side, method)?;
    if reference.dim() != moving.dim() {
        return Err(Error::SizeMismatch {
            reference: reference.dim(),
            moving: moving.dim(),
        });
    }
    Ok(())
}

/// Registers `moving` to `reference` (grey images on the 0..255 scale, of the same or
/// different sizes, for example a crop against the whole view): returns `H` with
/// `x_mov = H x_ref` in each image's own pixel coordinates, of model `cfg.model`,
/// found by `cfg.method`.
///
/// Errors: invalid or mismatched input, too small or textureless images, an
/// unsupported method/model pair, or non-convergence (unless
/// `cfg.allow_unconverged`) — never a silent garbage matrix.
pub fn register(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    cfg: &Config,
) -> Result<Registration> {
    cfg.validate()?;
    let name = cfg.method.name();
    validate_images(reference, moving, MIN_SIDE, name)?;
    let n_pixels = reference.len();
    match cfg.method {
        Method::PhaseCorr => {
            let (t, peak, passes) =
                phasecorr::register_translation_counted(reference, moving, &cfg.phasecorr)?;
            Ok(Registration {
                transform: t,
                iterations: passes,
                converged: true,
                residual: 1.0 - peak,
                pixels_used: n_pixels,
            })
        }
        Method::Fmt => {
            let (t, peak) = fmt::register_similarity(reference, moving, &cfg.fmt)?;
            let t = motion::project_to_model(&t, cfg.model)?;
            Ok(Registration {
                transform: t,
                iterations: 2,
                converged: true,
                residual: 1.0 - peak,
                pixels_used: n_pixels,
            })
        }
        Method::Gd => gd::register_gd(
            reference,
            moving,
            cfg.model,
            cfg.initial,
            &cfg.gd,
            cfg.allow_unconverged,
        ),
        Method::Ransac => ransac::register_ransac(reference, moving, cfg.model, &cfg.ransac),
        Method::Phase => local_phase::register_phase(reference, moving, cfg),
    }
}
