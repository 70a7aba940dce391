//! Relative magnification of two captures of a planar target, from their registration.
//!
//! The thesis computes "the homography between the base image and other images of the
//! pattern" and takes "the average of the scale factor along the two axes" as the
//! effective magnification. A checkerboard is periodic, so an iterative registration
//! started at the identity locks onto a whole number of squares whenever the zoom
//! moves the image's edges by more than half a square; and the Fourier–Mellin
//! estimate (`register::fmt`) is unreliable on it: the board's spectrum is a few
//! sparse peaks, and the common envelope of blur and pixel sampling pulls the
//! log-polar correlation to scale 1 (a 1.56x pair reads 1.00). [`relative_scale`]
//! therefore first searches the scale directly: a zoom magnifies about the principal
//! point, which drifts by pixels, not squares, so `x_mov = c + s (x_ref - c)` with
//! `c` the image centre is tried for scales `s` on a grid fine enough that the
//! farthest compared pixel moves by at most [`ScaleConfig::search_step_px`], and the
//! best normalised cross-correlation wins (interpolated by a parabola). `register`
//! then refines the full transform from there.

use imaging::geometry::{Model, Transform};
use imaging::warp::{Border, Interpolation, sample};
use ndarray::ArrayView2;
use rayon::prelude::*;
use register::{Config, Method};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Parameters of [`relative_scale`].
#[derive(Debug, Clone, PartialEq)]
pub struct ScaleConfig {
    /// Registration that refines the scale search's start (default: `register`'s
    /// Gauss–Newton method, [`Method::Gd`], with the similarity model at full
    /// resolution only, accepting an unconverged result, which
    /// [`ScaleEstimate::converged`] reports). Its `initial` is overwritten.
    pub register: Config,
    /// Largest scale change between the two captures, as `|ln s|` (default 0.7, i.e.
    /// 0.50–2.0): the search range.
    pub max_log_scale: f64,
    /// Grid step of the scale search: the displacement, in pixels, of the farthest
    /// compared pixel between neighbouring scales (default 1; the refinement's basin
    /// on a checkerboard is half a square).
    pub search_step_px: f64,
    /// Stride, in pixels, of the reference pixels compared by the search (default 4).
    pub search_stride: usize,
    /// Gaussian σ (pixels of the reference) both captures are blurred by before the
    /// refinement, the moving one by `s` times it (default 1). Seen in one frame, the
    /// more magnified capture is sharper — its pixels and lens blur shrink by `s` — and
    /// the different edge profiles bias the fitted scale (by 0.1 % at 1.3x with
    /// 0.5 px of lens blur); a common blur much wider than the native one makes the
    /// two nearly alike, and removes most of the aliasing. 0 turns it off.
    pub match_blur_px: f64,
}

impl Default for ScaleConfig {
    fn default() -> Self {
        let mut register = Config::new(Method::Gd, Model::Similarity);
        register.allow_unconverged = true;
        // the search's start is within a fraction of a pixel: coarser pyramid levels
        // would only alias a fine board and lead the descent astray
        register.gd.max_levels = 1;
        Self {
            register,
            max_log_scale: 0.7,
            search_step_px: 1.0,
            search_stride: 4,
            match_blur_px: 1.0,
        }
    }
}

/// The magnification of `moving` relative to `reference`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScaleEstimate {
    /// `H` with `x_mov = H x_ref` (DESIGN.md convention).
    pub transform: Transform,
    /// Mean of the scale factors along the two axes (the lengths of `H`'s first two
    /// columns): `> 1` when `moving` is the more magnified capture.
    pub scale: f64,
    /// The searched scale the refinement started from.
    pub initial_scale: f64,
    /// The refinement's residual (`register::Registration::residual`).
    pub residual: f64,
    /// Whether the refinement met its tolerance. A periodic board can leave the
    /// Gauss–Newton steps oscillating by a few hundredths of a pixel; the estimate is
    /// then kept (see [`ScaleConfig::register`]) and flagged here.
    pub converged: bool,
}

/// Normalised cross-correlation of `reference` with `moving` seen through
/// `x_mov = c + s (x_ref - c)`, over the strided reference pixels that map inside.
fn correlation(reference: &ArrayView2<'_, f32>, moving: &ArrayView2<'_, f32>, s: f64, stride: usize) -> f64 {
    let (rows, cols) = reference.dim();
    let (cx, cy) = ((cols as f64 - 1.0) / 2.0, (rows as f64 - 1.0) / 2.0);
    let inside = |v: f64, n: usize| (0.0..=(n - 1) as f64).contains(&v);
    let pairs = (0..rows)
        .step_by(stride)
        .map(|y| (y, cy + s * (y as f64 - cy)))
        .filter(|&(_, ym)| inside(ym, rows))
        .flat_map(|(y, ym)| {
            (0..cols)
                .step_by(stride)
                .map(move |x| (x, cx + s * (x as f64 - cx)))
                .filter(move |&(_, xm)| inside(xm, cols))
                .map(move |(x, xm)| {
                    let b = sample(moving, xm, ym, Interpolation::Bilinear, Border::Replicate);
                    (reference[[y, x]] as f64, b as f64)
                })
        });
    imaging::metrics::correlation(pairs).unwrap_or(f64::NEG_INFINITY)
}

/// The scale `s` of `x_mov = c + s (x_ref - c)` with the best correlation (see the
/// module doc).
fn search_scale(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    cfg: &ScaleConfig,
) -> Result<f64> {
    let (rows, cols) = reference.dim();
    // the farthest pixel from the centre moves by r |d ln s| between grid scales; for
    // s > 1 only the central 1/s of the reference maps inside, so r shrinks with s,
    // and the finest step needed (at s <= 1) bounds the grid
    let radius = 0.5 * ((rows * rows + cols * cols) as f64).sqrt();
    let step = cfg.search_step_px / radius;
    let n = (cfg.max_log_scale / step).ceil() as i64;
    let grid: Vec<f64> = (-n..=n).map(|k| k as f64 * step).collect();
    let scores: Vec<f64> = grid
        .par_iter()
        .map(|&l| correlation(&reference, &moving, l.exp(), cfg.search_stride))
        .collect();
    let (best, &peak) = scores
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .ok_or(Error::Empty { what: "scale search" })?;
    if !peak.is_finite() {
        return Err(Error::Insufficient(
            "the captures do not overlap at any searched scale".into(),
        ));
    }
    // parabola through the peak and its neighbours
    let mut l = grid[best];
    if best > 0 && best + 1 < grid.len() {
        let (a, b, c) = (scores[best - 1], peak, scores[best + 1]);
        let denom = a - 2.0 * b + c;
        if denom < 0.0 {
            l += 0.5 * step * (a - c) / denom;
        }
    }
    Ok(l.exp())
}

/// Mean of the scale factors of `h` along the two axes (its 2 x 2 part's column
/// lengths).
pub fn axis_scale(h: &Transform) -> f64 {
    let m = h.matrix();
    let sx = (m[0][0] * m[0][0] + m[1][0] * m[1][0]).sqrt();
    let sy = (m[0][1] * m[0][1] + m[1][1] * m[1][1]).sqrt();
    0.5 * (sx + sy)
}

/// Registers `moving` to `reference` (captures of the same planar target at two zoom
/// settings, same size, grey 0..255) and returns their relative magnification.
///
/// Errors: invalid or mismatched images, a scale change beyond `cfg.max_log_scale`,
/// or a failed registration.
pub fn relative_scale(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    cfg: &ScaleConfig,
) -> Result<ScaleEstimate> {
    crate::error::positive("max_log_scale", cfg.max_log_scale)?;
    crate::error::positive("search_step_px", cfg.search_step_px)?;
    crate::error::positive("search_stride", cfg.search_stride as f64)?;
    register::validate_pair(reference, moving, register::MIN_SIDE, "zoom scale")?;
    let s0 = search_scale(reference, moving, cfg)?;
    let (rows, cols) = reference.dim();
    let cx = (cols as f64 - 1.0) / 2.0;
    let cy = (rows as f64 - 1.0) / 2.0;
    let start = Transform::similarity(s0, 0.0, (1.0 - s0) * cx, (1.0 - s0) * cy);
    let mut reg = cfg.register.clone();
    reg.initial = Some(start);
    crate::error::non_negative("match_blur_px", cfg.match_blur_px)?;
    let r = if cfg.match_blur_px > 0.0 {
        let a = imaging::blur::gaussian_blur(reference, cfg.match_blur_px)?;
        let b = imaging::blur::gaussian_blur(moving, s0 * cfg.match_blur_px)?;
        register::register(a.view(), b.view(), &reg)?
    } else {
        register::register(reference, moving, &reg)?
    };
    let scale = axis_scale(&r.transform);
    if !(scale.is_finite() && scale > 0.0) {
        return Err(Error::Singular("registration gave a degenerate transform"));
    }
    Ok(ScaleEstimate {
        transform: r.transform,
        scale,
        initial_scale: s0,
        residual: r.residual,
        converged: r.converged,
    })
}
