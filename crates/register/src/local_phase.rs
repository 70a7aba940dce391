//! Local-phase registration: Algorithm 1 of the thesis (sections 3.5.1–3.5.3).
//!
//! 1. **Coarse initialisation** ([`Init`]): sub-pixel phase correlation (translation)
//!    or Fourier–Mellin (similarity) on the coarsest pyramid level, or the identity.
//! 2. **Repeat**, coarse to fine over an image pyramid:
//!    - warp the moving image into the reference frame with the current estimate,
//!      `w(x) = moving(H x)` (bicubic);
//!    - filter `w` and the reference with a bank of complex, zero-mean Gabor filters
//!      (`localphase`, eq 3.4);
//!    - the phase difference `Δφ_k = arg(s_w s_r*)` of a filter with frequency
//!      `(ω, 0)` gives the local shift `Δx_k = Δφ_k / ω_k(x)` (Fig 3.2, eq 3.7), and
//!      `(0, ω)` filters give `Δy_k` ([`FrequencyMode::AxisPairs`], section 3.5.1,
//!      second scenario, the default). `ω_k(x)` is the *local* frequency of the
//!      reference response, `∇φ_k ≈ (arg(s[x+1] s[x-1]*), arg(s[y+1] s[y-1]*)) / 2`,
//!      which equals the nominal frequency for a pure sinusoid on the axis. Each
//!      filter contributes the constraint `∇φ_k · (Δx, Δy) = Δφ_k`; when `∇φ_k` lies on
//!      the filter's axis this is exactly `Δx_k = Δφ_k / ω_k`, and off-axis content
//!      (diagonal structure seen by an `(ω, 0)` filter) no longer stalls the
//!      iteration;
//!    - frequencies are combined with the confidence weights `w_k = r_k |s_r| |s_w|`,
//!      where `r_k` is the confidence of eq 3.5, `min(|s_r|/|s_w|, |s_w|/|s_r|)`, and
//!      the amplitudes make it the inverse variance of `Δφ_k` under white noise: for
//!      filters of one axis this is the confidence-weighted average
//!      `Δx = Σ w_k ω_k² Δx_k / Σ w_k ω_k²`. The per-pixel 2x2 normal equations enter
//!      the global fit through their Cholesky factor, which carries exactly the same
//!      information; a pixel that constrains only one direction (an edge) keeps
//!      that one row;
//!    - within a stage the filters are taken in ascending frequency and each higher
//!      frequency's phase difference is unwrapped against the shift the lower ones
//!      measured at that pixel;
//!    - a filter is rejected at a pixel if either amplitude is below
//!      [`PhaseConfig::min_amplitude`] times that filter's RMS response, if `r_k` is
//!      below [`PhaseConfig::min_confidence`], if `|Δφ_k|` exceeds
//!      [`PhaseConfig::max_phase`] (a possible phase wrap) or if the local frequency
//!      leaves the filter's band (a phase singularity); pixels without any accepted
//!      filter, and pixels whose filter support reaches the image border or the part
//!      of `w` that came from outside the moving image, are dropped;
//!    - the local shifts, as point correspondences, are fitted by weighted least
//!      squares (`faer`) to the model increment `D(p)` ([`crate::motion`]; linear for
//!      translation/similarity/affine, the Gauss–Newton linearisation for projective),
//!      reweighted by Huber or Tukey weights of the standardised residuals (IRLS), and
//!      the estimate is updated `H ← H D(p)⁻¹`;
//!    - frequencies run low → high ([`PhaseConfig::stages`], section 3.5.2): a stage
//!      ends when its update falls below [`PhaseConfig::stage_tolerance`];
//!    - **until** the update at the last stage of the finest level moves no image
//!      corner by more than [`PhaseConfig::tolerance`] pixels.
//!
//! [`FrequencyMode::Arbitrary`] is the first scenario of 3.5.1 / section 3.7.2:
//! filters at four orientations (0°, 45°, 90°, 135°), and at each pixel `(Δx, Δy)`
//! solves `ω_k · (Δx, Δy) = Δφ_k` in the least-squares sense over all accepted filters.
//!
//! Safeguards (never a silent wrong answer): a coarse level without usable texture is
//! skipped; a level whose iterations wander beyond any capture range is discarded; a
//! result with less than [`PhaseConfig::min_overlap`] overlap or an absurd scale is an
//! error; a failed run is retried from the other initialisations, and a converged one
//! under which the images do not match (correlation below
//! [`PhaseConfig::second_opinion_correlation`]) is compared with runs from them, the
//! best-correlated fit winning; periodic texture,
//! whose registration is only defined modulo its period, is refused
//! ([`PhaseConfig::max_periodicity`]).
//!
//! Illumination: the zero-mean filters ignore a locally constant offset, and phase
//! ignores a locally constant gain (section 3.6.3). Beyond the thesis, each image is
//! first divided by its own local mean ([`PhaseConfig::illumination_sigma`]), which
//! cancels any smooth gain field to first order, so that confidence (an amplitude
//! ratio) and the noise weights are not distorted by the gain either.

use imaging::geometry::{Model, Transform};
use imaging::image::Image;
use imaging::warp::{Border, Interpolation, WarpOptions, warp_into};
use localphase::bank::{BankOptions, GaborBank};
use localphase::gabor::GaborParams;
use localphase::phase::arg_into;
use ndarray::{Array2, ArrayView2, Axis};
use num_complex::Complex32;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::lsq::{BlockAccumulator, NormalEquations};
use crate::motion::{Frame, MAX_DOF, apply_increment, jacobian, project_to_model};
use crate::pyramid::{Pyramid, from_level, level_count, to_level};

/// Step 1 of Algorithm 1: how the estimate is initialised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Init {
    /// Start from the identity (or [`crate::Config::initial`]).
    Identity,
    /// Sub-pixel phase correlation on the coarsest level (translation). Default.
    #[default]
    PhaseCorrelation,
    /// Fourier–Mellin on the coarsest level (rotation, scale and translation).
    FourierMellin,
}

/// How local shifts are obtained from the filters (section 3.5.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FrequencyMode {
    /// `(ω, 0)` filters give `Δx`, `(0, ω)` filters give `Δy` (second scenario; the
    /// thesis's recommended choice, section 3.7.3). Default.
    #[default]
    AxisPairs,
    /// Filters at 0°, 45°, 90°, 135°; `(Δx, Δy)` from the per-pixel least-squares
    /// solution of `ω_k · d = Δφ_k` (first scenario, section 3.7.2).
    Arbitrary,
}

/// Robust reweighting of the local-shift residuals (IRLS).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Robust {
    /// Plain weighted least squares.
    None,
    /// Huber weights, `k = 1.345` robust standard deviations.
    Huber,
    /// Tukey biweight, `c = 4.685` robust standard deviations. Default.
    #[default]
    Tukey,
}

/// Parameters of local-phase registration.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseConfig {
    /// Most pyramid levels (default 6; 1 = single scale).
    pub max_levels: usize,
    /// Smallest side of the coarsest level, pixels (default 64: the filters need
    /// room for their support).
    pub min_level_side: usize,
    /// Coarse initialisation (default [`Init::PhaseCorrelation`]); ignored when
    /// [`crate::Config::initial`] is given.
    pub init: Init,
    /// Frequency stages, low to high: the filter angular frequencies (radians per
    /// pixel of the level) used together in each stage (default
    /// `[[0.3, 0.45, 0.7, 1.0], [0.6, 1.1]]`). Within a stage the higher
    /// frequencies are unwrapped against the lower ones, so the capture range is about
    /// `±π / (2 ω_min)` pixels and the precision that of the highest frequency. The
    /// last stage, the only one below the coarsest level, has two frequencies: with
    /// `sigma = 3` their bands (about `ω ± 1/σ`) already cover 0.3–1.4 rad/pixel, so
    /// a third in between adds little information for 1.5x the cost (compare
    /// `docs/results/registration.md` before and after this default changed).
    pub stages: Vec<Vec<f64>>,
    /// Gabor envelope standard deviation along the filter frequency, pixels
    /// (default 3; the thesis uses 4–5).
    pub sigma: f64,
    /// Gabor envelope standard deviation across the filter frequency, pixels
    /// (default 2). A narrower envelope widens the band the filter sees across its
    /// axis, so more of the spectrum contributes.
    pub sigma_across: f64,
    /// Local-shift scenario (default [`FrequencyMode::AxisPairs`]).
    pub mode: FrequencyMode,
    /// Iteration limit per pyramid level (default 40).
    pub max_iterations: usize,
    /// Iteration limit on the levels between the coarsest and the finest (default 1).
    /// The coarsest level captures the motion and the finest iterates to convergence;
    /// in between, one update brings the estimate well inside the next level's
    /// capture range, and further iterations there would be redone below anyway.
    pub intermediate_iterations: usize,
    /// Convergence: the last update moves no image corner more than this at the
    /// finest level, pixels (default 2e-3).
    pub tolerance: f64,
    /// Convergence at the noise floor: when the last four updates at the last stage
    /// all stay below this, pixels, the estimate has stopped improving and counts as
    /// converged (default 0.02). Noise and JPEG artefacts can keep the updates
    /// fluctuating above [`PhaseConfig::tolerance`] forever.
    pub stall_tolerance: f64,
    /// Convergence on the coarser levels, pixels of the level (default 0.02).
    pub coarse_tolerance: f64,
    /// A frequency stage ends when its update is below this, pixels (default 0.1).
    pub stage_tolerance: f64,
    /// First stage on levels finer than the coarsest (default: the last stage). The
    /// estimate handed down is already within a fraction of a pixel, inside the
    /// capture range of the highest frequencies.
    pub fine_start_stage: usize,
    /// A response below this fraction of the filter's RMS response is rejected
    /// (default 0.15).
    pub min_amplitude: f64,
    /// Confidence (eq 3.5) below which a response is rejected (default 0.5).
    pub min_confidence: f64,
    /// `|Δφ|` above this is treated as a possible phase wrap and rejected, radians
    /// (default 2.4).
    pub max_phase: f64,
    /// A higher-frequency phase difference is unwrapped against the shift already
    /// measured at lower frequencies at the same pixel and rejected if it still
    /// deviates from that prediction by more than this, radians (default 1.0). This
    /// gives the capture range of the lowest frequency with the precision of the
    /// highest.
    pub unwrap_tolerance: f64,
    /// The local frequency must lie within `(1 ± band)` times the filter frequency
    /// (default 0.5).
    pub band: f64,
    /// Robust reweighting (default [`Robust::Tukey`]).
    pub robust: Robust,
    /// Robustly weighted fits per iteration (default 2): the first weighted by the
    /// residuals of the current estimate, each further one by those of the previous
    /// fit (warm-started IRLS; 0 counts as 1).
    pub irls_sweeps: usize,
    /// Fewest usable pixels at a level, as a fraction of its pixels (default 0.01).
    pub min_used_fraction: f64,
    /// A converged estimate whose weighted RMS local-shift residual at the finest
    /// level exceeds this is rejected as implausible, pixels (default 1.2). The
    /// residual is the scatter of the per-pixel shifts (noise, JPEG, blur), not the
    /// error of the fit, which averages over many pixels.
    pub max_residual: f64,
    /// A converged estimate under which the two images, divided by their local means
    /// ([`PhaseConfig::illumination_sigma`]) and aligned, correlate below this
    /// (default 0.8; measured at most one pyramid level down) gets a second opinion:
    /// [`register_phase`] also runs from the other initialisations and keeps the fit
    /// under which the images correlate best; -1 disables. Correct fits, even under
    /// strong noise, varying blur, uneven light and JPEG, correlate well above it; a
    /// false fit that the iterations settled on from a poor start (a rotation or
    /// scale beyond the translation correlation's reach) leaves the images largely
    /// unrelated. The registration tables of `cargo xtask tables` are unchanged by
    /// it; on 360 rotated and scaled views of procedural scenes
    /// (`cargo run --release -p register --example false_fits`) it turns 16 silent
    /// wrong answers into 0.
    pub second_opinion_correlation: f64,
    /// Standard deviation (pixels of each level) of the local mean each image is
    /// divided by before filtering; 0 disables (default 16).
    pub illumination_sigma: f64,
    /// The coarse initialisation runs on the finest pyramid level whose larger side
    /// is at most this, pixels (default 256): fine texture that vanishes on the
    /// coarsest level still correlates there.
    pub init_max_side: usize,
    /// A coarse initialisation whose correlation peak is below this is replaced by
    /// the identity (default 0.1).
    pub init_min_peak: f64,
    /// Sub-pixel resolution of the coarse initialisation's phase correlation (its
    /// peak to `1 / init_upsample` pixel of the initialisation level; default 10). The
    /// iterations need the start only within their capture range of several pixels,
    /// so the standalone method's 1/100 px over up to 10 passes (several times the
    /// work) buys nothing here.
    pub init_upsample: usize,
    /// Bias-removing re-estimation passes of the coarse initialisation's phase
    /// correlation (default 1; the standalone method allows up to 10).
    pub init_refinements: usize,
    /// Smallest fraction of the reference that must map inside the moving image for
    /// a result to be accepted (default 0.3).
    pub min_overlap: f64,
    /// Periodic texture (autocorrelation repeat strength at or above this, see
    /// [`crate::periodicity`]) is refused with [`Error::AmbiguousTexture`]: its
    /// registration is only determined modulo the period (default 0.8; 1.0 or more
    /// disables the check). Measured on a pyramid level of at most 512 pixels a side.
    pub max_periodicity: f64,
    /// Kernel truncation of the Gabor filters in standard deviations (default 3).
    pub truncate: f64,
    /// Local shifts are measured on every `sample_stride`-th pixel in x and y of
    /// levels larger than 128x128 (default 3). Neighbouring local shifts are
    /// correlated over the filter envelope (`sigma`, `sigma_across`), so a grid about
    /// as fine as the envelope loses little information: stride 3 costs about half of
    /// stride 2 per iteration, and `docs/results/registration.md` kept its accuracy
    /// within a few percent when the default changed from 2.
    pub sample_stride: usize,
}

impl Default for PhaseConfig {
    fn default() -> Self {
        Self {
            max_levels: 6,
            min_level_side: 64,
            init: Init::PhaseCorrelation,
            stages: vec![vec![0.3, 0.45, 0.7, 1.0], vec![0.6, 1.1]],
            sigma: 3.0,
            sigma_across: 2.0,
            mode: FrequencyMode::AxisPairs,
            max_iterations: 40,
            intermediate_iterations: 1,
            tolerance: 2e-3,
            stall_tolerance: 0.02,
            coarse_tolerance: 0.02,
            stage_tolerance: 0.1,
            fine_start_stage: usize::MAX,
            min_amplitude: 0.15,
            min_confidence: 0.5,
            max_phase: 2.4,
            unwrap_tolerance: 1.0,
            band: 0.5,
            robust: Robust::Tukey,
            irls_sweeps: 2,
            min_used_fraction: 0.01,
            max_residual: 1.2,
            second_opinion_correlation: 0.8,
            illumination_sigma: 16.0,
            truncate: 3.0,
            sample_stride: 3,
            init_max_side: 256,
            max_periodicity: 0.8,
            init_min_peak: 0.1,
            init_upsample: 10,
            init_refinements: 1,
            min_overlap: 0.3,
        }
    }
}

impl PhaseConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        crate::gd::check_iterative(
            "phase",
            self.max_levels,
            self.min_level_side,
            self.max_iterations,
            self.tolerance,
            self.min_used_fraction,
        )?;
        let bad = |name, value: f64, reason| Err(Error::InvalidParameter { name, value, reason });
        if self.stages.is_empty() || self.stages.iter().any(|s| s.is_empty()) {
            return bad("phase.stages", 0.0, "need at least one non-empty stage");
        }
        for &w in self.stages.iter().flatten() {
            if !(w.is_finite() && w > 0.0 && w < std::f64::consts::PI) {
                return bad("phase.stages", w, "frequencies must be in (0, π) rad/pixel");
            }
        }
        if !(self.sigma.is_finite() && self.sigma >= 1.0) {
            return bad("phase.sigma", self.sigma, "must be >= 1 pixel");
        }
        if !(self.sigma_across.is_finite() && self.sigma_across >= 1.0) {
            return bad("phase.sigma_across", self.sigma_across, "must be >= 1 pixel");
        }
        for (name, v) in [
            ("phase.coarse_tolerance", self.coarse_tolerance),
            ("phase.stall_tolerance", self.stall_tolerance),
            ("phase.stage_tolerance", self.stage_tolerance),
            ("phase.max_residual", self.max_residual),
            ("phase.truncate", self.truncate),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, v, "must be finite and > 0");
            }
        }
        if !(-1.0..=1.0).contains(&self.second_opinion_correlation) {
            return bad(
                "phase.second_opinion_correlation",
                self.second_opinion_correlation,
                "must be in [-1, 1] (-1 disables)",
            );
        }
        if !(self.min_amplitude.is_finite() && self.min_amplitude >= 0.0) {
            return bad("phase.min_amplitude", self.min_amplitude, "must be >= 0");
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return bad("phase.min_confidence", self.min_confidence, "must be in [0, 1]");
        }
        if !(self.max_phase > 0.0 && self.max_phase <= std::f64::consts::PI) {
            return bad("phase.max_phase", self.max_phase, "must be in (0, π]");
        }
        if !(self.unwrap_tolerance > 0.0 && self.unwrap_tolerance <= std::f64::consts::PI) {
            return bad(
                "phase.unwrap_tolerance",
                self.unwrap_tolerance,
                "must be in (0, π]",
            );
        }
        if !(self.band > 0.0 && self.band < 1.0) {
            return bad("phase.band", self.band, "must be in (0, 1)");
        }
        if !(self.init_min_peak.is_finite() && (0.0..1.0).contains(&self.init_min_peak)) {
            return bad("phase.init_min_peak", self.init_min_peak, "must be in [0, 1)");
        }
        if self.init_upsample == 0 {
            return bad("phase.init_upsample", 0.0, "must be >= 1");
        }
        if !(self.min_overlap > 0.0 && self.min_overlap <= 1.0) {
            return bad("phase.min_overlap", self.min_overlap, "must be in (0, 1]");
        }
        if !(self.max_periodicity.is_finite() && self.max_periodicity > 0.0) {
            return bad(
                "phase.max_periodicity",
                self.max_periodicity,
                "must be finite and > 0",
            );
        }
        if self.intermediate_iterations == 0 {
            return bad("phase.intermediate_iterations", 0.0, "must be >= 1");
        }
        if self.sample_stride == 0 {
            return bad("phase.sample_stride", 0.0, "must be >= 1");
        }
        if !(self.illumination_sigma.is_finite() && self.illumination_sigma >= 0.0) {
            return bad(
                "phase.illumination_sigma",
                self.illumination_sigma,
                "must be >= 0",
            );
        }
        Ok(())
    }
}

/// One local-shift constraint `a · δ(x; p) = b` with weight `w`, stored as its
/// linearised row `a · ∂δ/∂p` (normalised frame) and `b` in normalised units.
#[derive(Debug, Clone, Copy, Default)]
struct Obs {
    row: [f32; MAX_DOF],
    b: f32,
    w: f32,
}

/// The constraint `(ax, ay) · δ = b` (pixels) at a point whose model Jacobian rows
/// (normalised frame) are `(jx, jy)`; `s` is the frame's pixel scale.
#[inline]
fn make_obs(jac: &([f32; MAX_DOF], [f32; MAX_DOF]), ax: f32, ay: f32, b: f32, w: f32, s: f32) -> Obs {
    let mut row = [0.0f32; MAX_DOF];
    for ((r, &jx), &jy) in row.iter_mut().zip(&jac.0).zip(&jac.1) {
        *r = ax * jx + ay * jy;
    }
    Obs { row, b: b / s, w }
}

/// One filter of a stage: its bank index, unit direction and frequency magnitude.
#[derive(Debug, Clone, Copy)]
struct FilterInfo {
    ux: f32,
    uy: f32,
    omega: f32,
}

/// The reference side of a stage: its responses and what is derived from them once.
struct StageRef {
    bank: GaborBank,
    info: Vec<FilterInfo>,
    /// Direction group of each filter (filters of one direction, ascending ω).
    group: Vec<usize>,
    resp: Vec<Array2<Complex32>>,
    /// Local frequency vector `(∂φ/∂x, ∂φ/∂y)` of each reference response, on the
    /// measurement grid (`grid.ny x grid.nx`).
    freq: Vec<Array2<[f32; 2]>>,
    /// Amplitude threshold per filter.
    thresh: Vec<f32>,
    radius: usize,
    grid: Grid,
}

/// The pixels local shifts are measured on: `(first + i stride, first + j stride)`
/// for `i < nx`, `j < ny`, every one at least the filter radius from the border.
#[derive(Debug, Clone, Copy)]
struct Grid {
    first: usize,
    stride: usize,
    ny: usize,
    nx: usize,
}

impl Grid {
    fn new((rows, cols): (usize, usize), radius: usize, stride: usize) -> Self {
        let first = radius.max(1).div_ceil(stride) * stride;
        let count = |n: usize| {
            let end = n.saturating_sub(radius.max(1));
            if end > first {
                (end - first).div_ceil(stride)
            } else {
                0
            }
        };
        Self {
            first,
            stride,
            ny: count(rows),
            nx: count(cols),
        }
    }

    #[inline]
    fn pixel(&self, i: usize) -> usize {
        self.first + i * self.stride
    }

    fn points(&self) -> usize {
        self.ny * self.nx
    }
}

/// Levels with more pixels than this use [`PhaseConfig::sample_stride`].
const STRIDE_MIN_PIXELS: usize = 128 * 128;

/// Filter directions per frequency of each mode.
fn dirs_per_frequency(mode: FrequencyMode) -> usize {
    match mode {
        FrequencyMode::AxisPairs => 2,
        FrequencyMode::Arbitrary => 4,
    }
}

fn stage_filters(freqs: &[f64], cfg: &PhaseConfig) -> (Vec<GaborParams>, Vec<FilterInfo>) {
    let mut params = Vec::new();
    let mut info = Vec::new();
    let dirs: &[f64] = match cfg.mode {
        FrequencyMode::AxisPairs => &[0.0, std::f64::consts::FRAC_PI_2],
        FrequencyMode::Arbitrary => &[
            0.0,
            std::f64::consts::FRAC_PI_4,
            std::f64::consts::FRAC_PI_2,
            3.0 * std::f64::consts::FRAC_PI_4,
        ],
    };
    let mut sorted = freqs.to_vec();
    sorted.sort_by(f64::total_cmp);
    for &w in &sorted {
        for &d in dirs {
            let p = if d == 0.0 {
                GaborParams {
                    sigma_y: cfg.sigma_across,
                    ..GaborParams::along_x(w, cfg.sigma)
                }
            } else if d == std::f64::consts::FRAC_PI_2 {
                GaborParams {
                    sigma_x: cfg.sigma_across,
                    ..GaborParams::along_y(w, cfg.sigma)
                }
            } else {
                GaborParams::oriented(w, d, cfg.sigma, cfg.sigma_across)
            };
            params.push(p);
            info.push(FilterInfo {
                ux: d.cos() as f32,
                uy: d.sin() as f32,
                omega: w as f32,
            });
        }
    }
    (params, info)
}

/// Local frequency vector of a response on the grid: the phase advance between the
/// neighbours on either side along x and along y, halved.
fn local_frequency(s: &Array2<Complex32>, grid: &Grid) -> Array2<[f32; 2]> {
    let mut out = Array2::from_elem((grid.ny, grid.nx), [0.0f32; 2]);
    let nx = grid.nx;
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each_init(
            || (vec![0.0f32; 2 * nx], vec![0.0f32; 2 * nx], vec![0.0f32; 2 * nx]),
            |(re, im, a), (j, mut row)| {
                let y = grid.pixel(j);
                for i in 0..nx {
                    let x = grid.pixel(i);
                    // the grid keeps every neighbour inside (radius >= 1)
                    if let (Some(&l), Some(&r), Some(&u), Some(&d)) = (
                        s.get([y, x - 1]),
                        s.get([y, x + 1]),
                        s.get([y - 1, x]),
                        s.get([y + 1, x]),
                    ) {
                        let (zx, zy) = (r * l.conj(), d * u.conj());
                        (re[2 * i], im[2 * i], re[2 * i + 1], im[2 * i + 1]) = (zx.re, zx.im, zy.re, zy.im);
                    }
                }
                arg_into(re, im, a);
                for (v, p) in row.iter_mut().zip(a.chunks_exact(2)) {
                    *v = [0.5 * p[0], 0.5 * p[1]];
                }
            },
        );
    out
}

/// RMS amplitude of a response over the grid.
fn rms_amplitude(s: &Array2<Complex32>, grid: &Grid) -> f32 {
    let sum: f64 = (0..grid.ny)
        .into_par_iter()
        .map(|j| {
            let y = grid.pixel(j);
            (0..grid.nx)
                .filter_map(|i| s.get([y, grid.pixel(i)]))
                .map(|v| v.norm_sqr() as f64)
                .sum::<f64>()
        })
        .sum();
    let n = grid.points();
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt() as f32
    }
}

fn prepare_stage(reference: ArrayView2<'_, f32>, freqs: &[f64], cfg: &PhaseConfig) -> Result<StageRef> {
    let (params, info) = stage_filters(freqs, cfg);
    let bank = GaborBank::new(
        &params,
        BankOptions {
            truncate: cfg.truncate,
            ..BankOptions::default()
        },
    )?;
    let radius = bank.radii().iter().map(|&(a, b)| a.max(b)).max().unwrap_or(0);
    let resp = bank.filter(reference)?;
    let (rows, cols) = reference.dim();
    let stride = if rows * cols > STRIDE_MIN_PIXELS {
        cfg.sample_stride
    } else {
        1
    };
    let grid = Grid::new((rows, cols), radius, stride);
    let freq = resp.iter().map(|s| local_frequency(s, &grid)).collect();
    let thresh = resp
        .iter()
        .map(|s| cfg.min_amplitude as f32 * rms_amplitude(s, &grid))
        .collect();
    let group = (0..info.len())
        .map(|k| k % dirs_per_frequency(cfg.mode))
        .collect();
    Ok(StageRef {
        bank,
        info,
        group,
        resp,
        freq,
        thresh,
        radius,
        grid,
    })
}

/// Divides an image by its local mean (smooth gain cancels), keeping the global mean.
///
/// The local mean is a Gaussian of `sigma` pixels, computed on the image reduced by
/// 4 (two pyramid steps, then `sigma / 4`) and interpolated back bilinearly: it is far
/// smoother than that grid, and this is an order of magnitude cheaper.
fn normalise_illumination(img: ArrayView2<'_, f32>, sigma: f64) -> Result<Image> {
    if sigma <= 0.0 {
        return Ok(img.to_owned());
    }
    let mean = img.iter().map(|&v| v as f64).sum::<f64>() / img.len().max(1) as f64;
    // Reduction of the image the local mean is computed on.
    const REDUCE_STEPS: usize = 2;
    let mut small = img.to_owned();
    let mut factor = 1.0;
    for _ in 0..REDUCE_STEPS {
        if small.dim().0.min(small.dim().1) < 16 || sigma / (2.0 * factor) < 1.0 {
            break;
        }
        small = crate::pyramid::downsample(small.view());
        factor *= 2.0;
    }
    let local = imaging::blur::gaussian_blur(small.view(), sigma / factor)?;
    // Floor on the local mean, as a fraction of the global mean: keeps black regions
    // from exploding into noise.
    const MEAN_FLOOR: f64 = 0.05;
    let floor = (MEAN_FLOOR * mean.abs()).max(1e-3) as f32;
    let m = mean as f32;
    // Bilinear interpolation of the local mean back to the image grid (fine x sits at
    // coarse (x + 0.5) / factor - 0.5, DESIGN.md's resampling grid; replicate border),
    // separably: the taps and weights of each column once, each row's coarse row once.
    let (ch, cw) = local.dim();
    let taps = |i: usize, n: usize| -> (usize, usize, f32) {
        let c = ((i as f64 + 0.5) / factor - 0.5).clamp(0.0, (n - 1) as f64);
        let i0 = (c as usize).min(n - 1);
        (i0, (i0 + 1).min(n - 1), (c - i0 as f64) as f32)
    };
    let xtaps: Vec<(usize, usize, f32)> = (0..img.dim().1).map(|x| taps(x, cw)).collect();
    let mut out = img.to_owned();
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each_init(
            || (vec![0.0f32; cw], vec![0.0f32; xtaps.len()]),
            |(lrow, lfull), (y, mut row)| {
                let (y0, y1, wy) = taps(y, ch);
                for ((l, &a), &b) in lrow.iter_mut().zip(local.row(y0)).zip(local.row(y1)) {
                    *l = a + wy * (b - a);
                }
                for (l, &(x0, x1, wx)) in lfull.iter_mut().zip(&xtaps) {
                    let (a, b) = (
                        lrow.get(x0).copied().unwrap_or(m),
                        lrow.get(x1).copied().unwrap_or(m),
                    );
                    *l = (a + wx * (b - a)).max(floor);
                }
                // the division in a plain loop of its own, which vectorises
                for (v, &l) in row.iter_mut().zip(lfull.iter()) {
                    *v = m * *v / l;
                }
            },
        );
    Ok(out)
}

/// Per-thread buffers of the observation loop: for every filter and grid pixel of a
/// row, the squared amplitudes and the phase difference (computed from `re`, `im`,
/// the components of `s_w s_r*`).
#[derive(Default)]
struct RowScratch {
    ar2: Vec<f32>,
    aw2: Vec<f32>,
    re: Vec<f32>,
    im: Vec<f32>,
    dphi: Vec<f32>,
}

impl RowScratch {
    /// Sizes the buffers for `n` values; every value is written before it is read.
    fn resize(&mut self, n: usize) {
        for v in [
            &mut self.ar2,
            &mut self.aw2,
            &mut self.re,
            &mut self.im,
            &mut self.dphi,
        ] {
            v.resize(n, 0.0);
        }
    }
}

/// One row of one filter's data, for the observation loop.
struct FilterRow<'a> {
    /// Reference and warped responses on the image row.
    sr: &'a [Complex32],
    sw: &'a [Complex32],
    /// Local frequency on the grid row.
    freq: &'a [[f32; 2]],
    /// Squared amplitude threshold.
    th2: f32,
    info: FilterInfo,
    group: usize,
}

/// `v.round()` for the small phase-turn counts of unwrapping, without the libm call
/// `f32::round` is on x86-64 CPUs without SSE4.1 (`|v| < 2^31`).
#[inline]
fn round_small(v: f32) -> f32 {
    ((v.abs() + 0.5) as i32 as f32).copysign(v)
}

/// Builds the constraints of one iteration into `obs` (cleared first).
#[allow(clippy::too_many_arguments)]
fn observe(
    st: &StageRef,
    warped: &[Array2<Complex32>],
    h: &Transform,
    mov_dim: (usize, usize),
    frame: &Frame,
    model: Model,
    cfg: &PhaseConfig,
    obs: &mut Vec<Obs>,
) {
    let sc = frame.s as f32;
    let r = st.radius;
    let grid = st.grid;
    // keep the filter support inside the reference and the warped support inside
    // the moving image
    let margin = r as f64 + 2.0;
    let (mw, mh) = (mov_dim.1 as f64 - 1.0 - margin, mov_dim.0 as f64 - 1.0 - margin);
    let band = cfg.band as f32;
    let max_phase = cfg.max_phase as f32;
    let min_conf2 = (cfg.min_confidence * cfg.min_confidence) as f32;
    let unwrap_tol = cfg.unwrap_tolerance as f32;
    const TAU: f32 = std::f32::consts::TAU;
    let n_f = st.info.len();
    let per_row: Vec<Vec<Obs>> = (0..grid.ny)
        .into_par_iter()
        .map_init(RowScratch::default, |scr: &mut RowScratch, j| {
            let y = grid.pixel(j);
            let mut out = Vec::with_capacity(2 * grid.nx);
            // this row of every filter's data, looked up once
            let rows: Vec<FilterRow<'_>> = (0..n_f)
                .filter_map(|k| {
                    Some(FilterRow {
                        sr: st.resp.get(k)?.row(y).to_slice()?,
                        sw: warped.get(k)?.row(y / grid.stride).to_slice()?,
                        freq: st.freq.get(k)?.row(j).to_slice()?,
                        th2: st.thresh.get(k)? * st.thresh.get(k)?,
                        info: *st.info.get(k)?,
                        group: *st.group.get(k)?,
                    })
                })
                .collect();
            if rows.len() != n_f {
                return out;
            }
            // First, branch-free over the row: squared amplitudes and phase difference
            // of every filter at every grid pixel (independent evaluations the CPU can
            // overlap); then the accept/unwrap decisions per pixel.
            let nx = grid.nx;
            scr.resize(n_f * nx);
            for (k, fr) in rows.iter().enumerate() {
                for i in 0..nx {
                    let x = grid.pixel(i);
                    // a pixel outside the responses (not on a valid grid) reads zero
                    // amplitude and is rejected
                    let (sr, sw) = match (fr.sr.get(x), fr.sw.get(x)) {
                        (Some(&sr), Some(&sw)) => (sr, sw),
                        _ => (Complex32::new(0.0, 0.0), Complex32::new(0.0, 0.0)),
                    };
                    let z = sw * sr.conj();
                    let at = k * nx + i;
                    scr.ar2[at] = sr.norm_sqr();
                    scr.aw2[at] = sw.norm_sqr();
                    scr.re[at] = z.re;
                    scr.im[at] = z.im;
                }
            }
            arg_into(&scr.re, &scr.im, &mut scr.dphi);
            for i in 0..grid.nx {
                let x = grid.pixel(i);
                let Some((u, v)) = h.try_apply(x as f64, y as f64) else {
                    continue;
                };
                if !(u >= margin && v >= margin && u <= mw && v <= mh) {
                    continue;
                }
                // running shift estimate per direction, for unwrapping the higher
                // frequencies against the lower ones (filters come in ascending ω)
                let mut acc_d = [0.0f32; 4];
                let mut acc_w = [0.0f32; 4];
                let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
                // Every test is evaluated and a rejected filter gets weight zero: the
                // outcomes are data-dependent, and branches on them mispredict.
                for (k, fr) in rows.iter().enumerate() {
                    let at = k * nx + i;
                    let (Some(&[fx, fy]), Some(&ar2), Some(&aw2), Some(&dphi0), Some(g)) = (
                        fr.freq.get(i),
                        scr.ar2.get(at),
                        scr.aw2.get(at),
                        scr.dphi.get(at),
                        (fr.group < acc_w.len()).then_some(fr.group),
                    ) else {
                        continue;
                    };
                    // squared amplitudes: the tests and the weight need no roots
                    let th2 = fr.th2;
                    let (lo2, hi2) = if ar2 <= aw2 { (ar2, aw2) } else { (aw2, ar2) };
                    // local frequency along the filter direction
                    let om = fx * fr.info.ux + fy * fr.info.uy;
                    let w0 = fr.info.omega;
                    // unwrap against the lower frequencies of this direction, if any
                    let has = acc_w[g] > 0.0;
                    let pred = if has { om * acc_d[g] / acc_w[g] } else { 0.0 };
                    let dphi = dphi0 + TAU * round_small((pred - dphi0) / TAU);
                    let phase_ok = if has {
                        (dphi - pred).abs() <= unwrap_tol
                    } else {
                        dphi.abs() <= max_phase
                    };
                    // amplitudes above threshold; confidence r = min(|s_r|/|s_w|,
                    // |s_w|/|s_r|) compared squared; local frequency within the band
                    let ok = (ar2 > th2)
                        & (aw2 > th2)
                        & (lo2 >= min_conf2 * hi2)
                        & (om > (1.0 - band) * w0)
                        & (om < (1.0 + band) * w0)
                        & phase_ok;
                    // r |s_r| |s_w| = min(|s_r|², |s_w|²)
                    let wgt = if ok { lo2 } else { 0.0 };
                    // shift along the filter direction (times ω² w), for the next filter
                    acc_d[g] += wgt * om * dphi;
                    acc_w[g] += wgt * om * om;
                    // the constraint ∇φ · d = Δφ with inverse-variance weight |s|²
                    a11 += wgt * fx * fx;
                    a12 += wgt * fx * fy;
                    a22 += wgt * fy * fy;
                    b1 += wgt * fx * dphi;
                    b2 += wgt * fy * dphi;
                }
                let (xn, yn) = frame.to_norm(x as f64, y as f64);
                let (jx, jy) = jacobian(model, xn, yn);
                let jac = (jx.map(|v| v as f32), jy.map(|v| v as f32));
                // The pixel's 2x2 normal equations A d = b, entered into the global
                // fit as the two rows of its Cholesky factor (L^T d = L^-1 b), which
                // carries exactly the same information as the individual filters.
                if a11 <= 0.0 && a22 <= 0.0 {
                    continue;
                }
                let (swap, a11, a12, a22, b1, b2) = if a11 >= a22 {
                    (false, a11, a12, a22, b1, b2)
                } else {
                    (true, a22, a12, a11, b2, b1)
                };
                let l11 = a11.sqrt();
                let l21 = a12 / l11;
                let l22sq = a22 - l21 * l21;
                let z1 = b1 / l11;
                let n1 = (l11 * l11 + l21 * l21).sqrt();
                let (d1x, d1y) = if swap {
                    (l21 / n1, l11 / n1)
                } else {
                    (l11 / n1, l21 / n1)
                };
                out.push(make_obs(&jac, d1x, d1y, z1 / n1, n1 * n1, sc));
                // Relative size below which the second direction is unconstrained at
                // this pixel (aperture problem): only the first row is kept.
                const APERTURE_RTOL: f32 = 1e-3;
                if l22sq > APERTURE_RTOL * a11 {
                    let l22 = l22sq.sqrt();
                    let z2 = (b2 - l21 * z1) / l22;
                    let (d2x, d2y) = if swap { (1.0, 0.0) } else { (0.0, 1.0) };
                    out.push(make_obs(&jac, d2x, d2y, z2 / l22, l22 * l22, sc));
                }
            }
            out
        })
        .collect();
    obs.clear();
    for v in per_row {
        obs.extend_from_slice(&v);
    }
}

/// Robust multipliers from standardised residuals `u` and the robust scale.
#[inline]
fn robust_weight(kind: Robust, u: f64) -> f64 {
    // Tuning constants for 95 % efficiency under Gaussian residuals.
    const HUBER_K: f64 = 1.345;
    const TUKEY_C: f64 = 4.685;
    match kind {
        Robust::None => 1.0,
        Robust::Huber => {
            let a = u.abs();
            if a <= HUBER_K { 1.0 } else { HUBER_K / a }
        }
        Robust::Tukey => {
            let t = u / TUKEY_C;
            if t.abs() >= 1.0 {
                0.0
            } else {
                (1.0 - t * t).powi(2)
            }
        }
    }
}

/// Weighted (and robustly reweighted) fit of the increment to the constraints.
/// Returns the parameters, the weighted RMS residual (pixels) and the count used.
///
/// IRLS, warm-started: the first fit is already weighted by the robust multipliers
/// of the residuals of the current estimate (`p = 0`, i.e. the local shifts `b`
/// themselves), each further fit by those of the previous fit; there are
/// [`PhaseConfig::irls_sweeps`] fits in all ([`Robust::None`]: one plain fit).
/// Residuals are standardised, `u = e sqrt(w)`, and scaled by their MAD (so the
/// scale of the weights cancels). `std_resid` holds `u` between fits; `scratch` is
/// for the median selection.
fn fit_increment(
    obs: &[Obs],
    model: Model,
    frame: &Frame,
    cfg: &PhaseConfig,
    std_resid: &mut Vec<f32>,
    scratch: &mut Vec<f32>,
) -> Result<(Vec<f64>, f64, usize)> {
    let n = model.dof();
    let robust = cfg.robust != Robust::None;
    let fits = if robust { cfg.irls_sweeps.max(1) } else { 1 };
    let resid = |o: &Obs, p: &[f32; MAX_DOF]| -> f32 {
        let mut e = o.b;
        for (r, v) in o.row.iter().zip(p) {
            e -= r * v;
        }
        e
    };
    // Observations per parallel work unit.
    const CHUNK: usize = 4096;
    // Consistency factor of the MAD for Gaussian residuals.
    const MAD_TO_SIGMA: f64 = 1.4826;
    // The MAD is taken over at most this many residuals (evenly spaced): plenty for a
    // scale estimate, and the selection stays cheap on large images.
    const MAD_SAMPLES: usize = 16_384;
    let mad_step = obs.len().div_ceil(MAD_SAMPLES).max(1);
    // standardised residuals of `p`, and their robust scale
    let mut standardise = |p: &[f32; MAX_DOF], u: &mut Vec<f32>| -> f64 {
        u.clear();
        u.par_extend(obs.par_iter().map(|o| resid(o, p) * o.w.sqrt()));
        scratch.clear();
        scratch.extend(u.iter().step_by(mad_step).map(|v| v.abs()));
        let mid = scratch.len() / 2;
        let mad = if scratch.is_empty() {
            0.0
        } else {
            *scratch.select_nth_unstable_by(mid, f32::total_cmp).1 as f64
        };
        (MAD_TO_SIGMA * mad).max(1e-12)
    };
    let mut p32 = [0.0f32; MAX_DOF];
    let mut scale = if robust {
        Some(standardise(&p32, std_resid))
    } else {
        std_resid.clear();
        std_resid.resize(obs.len(), 0.0);
        None
    };
    let mult = |u: f32, scale: Option<f64>| -> f32 {
        match scale {
            None => 1.0,
            Some(sc) => robust_weight(cfg.robust, u as f64 / sc) as f32,
        }
    };
    let mut p = vec![0.0; n];
    let mut ne = NormalEquations::new(n);
    for fit in 0..fits {
        if fit > 0 {
            scale = Some(standardise(&p32, std_resid));
        }
        ne = obs
            .par_chunks(CHUNK)
            .zip(std_resid.par_chunks(CHUNK))
            .map(|(oc, uc)| {
                let mut acc = BlockAccumulator::new(n);
                acc.add_all(oc.iter().zip(uc).filter_map(|(o, &u)| {
                    let m = mult(u, scale);
                    (m > 0.0).then_some((&o.row, o.b, o.w * m))
                }));
                acc.finish()
            })
            .reduce(|| NormalEquations::new(n), |a, b| a.merge(&b));
        p = ne.solve()?;
        for (d, v) in p32.iter_mut().zip(&p) {
            *d = *v as f32;
        }
    }
    // weighted RMS residual in pixels with the final weights, from the sums
    let rms = (ne.residual_sum_of_squares(&p) / ne.weight.max(f64::MIN_POSITIVE)).sqrt();
    Ok((p, frame.s * rms, ne.rows))
}

/// An update larger than this fraction of the previous one halves the step.
const NON_CONTRACTION: f64 = 0.8;
/// Smallest step damping.
const MIN_DAMPING: f64 = 0.125;
/// Consecutive updates below [`PhaseConfig::stall_tolerance`] that count as
/// converged at the noise floor.
const STALL_WINDOW: usize = 4;

/// Outcome of one pyramid level.
struct LevelOutcome {
    h: Transform,
    iterations: usize,
    converged: bool,
    residual: f64,
    used: usize,
    last_update: f64,
}

#[allow(clippy::too_many_arguments)]
fn solve_level(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    h0: Transform,
    model: Model,
    first_stage: usize,
    tolerance: f64,
    max_iterations: usize,
    cfg: &PhaseConfig,
) -> Result<LevelOutcome> {
    let dim = reference.dim();
    let frame = Frame::of_dim(dim);
    let opts = WarpOptions {
        interpolation: Interpolation::Bicubic,
        border: Border::Replicate,
        mask: false,
    };
    let mut h = h0;
    let mut warped = Image::zeros(dim);
    let mut obs = Vec::new();
    let mut mult = Vec::new();
    let mut scratch = Vec::new();
    let mut out = LevelOutcome {
        h,
        iterations: 0,
        converged: false,
        residual: f64::INFINITY,
        used: 0,
        last_update: f64::INFINITY,
    };
    let n_stages = cfg.stages.len();
    let mut it = 0;
    for (si, freqs) in cfg.stages.iter().enumerate().skip(first_stage.min(n_stages - 1)) {
        let last_stage = si + 1 == n_stages;
        let st = prepare_stage(reference, freqs, cfg)?;
        // the warped responses on the grid rows only (row i = image row i * stride)
        let buf_dim = (dim.0.div_ceil(st.grid.stride), dim.1);
        let mut buf: Vec<Array2<Complex32>> = (0..st.info.len()).map(|_| Array2::zeros(buf_dim)).collect();
        let stage_tol = if last_stage {
            tolerance
        } else {
            cfg.stage_tolerance.max(tolerance)
        };
        let mut damping = 1.0;
        let mut prev_size = f64::INFINITY;
        let mut recent = [f64::INFINITY; STALL_WINDOW];
        while it < max_iterations {
            it += 1;
            warp_into(moving, &h, &mut warped, &opts)?;
            // only the grid rows are read (grid rows are multiples of the stride)
            st.bank
                .filter_rows_into(warped.view(), st.grid.stride, &mut buf)?;
            observe(&st, &buf, &h, moving.dim(), &frame, model, cfg, &mut obs);
            let points = (dim.0 * dim.1) as f64 / (st.grid.stride * st.grid.stride) as f64;
            let min_used = (cfg.min_used_fraction * points).max(model.dof() as f64 * 4.0);
            if (obs.len() as f64) < min_used {
                return Err(Error::TooLittleTexture {
                    which: "overlap",
                    detail: format!(
                        "only {} usable local-phase measurements at {}x{} (need {:.0}); \
                         the images lack texture at frequencies {:?} or do not overlap",
                        obs.len(),
                        dim.1,
                        dim.0,
                        min_used,
                        freqs
                    ),
                });
            }
            let (p, resid, used) = fit_increment(&obs, model, &frame, cfg, &mut mult, &mut scratch)?;
            let p: Vec<f64> = p.iter().map(|v| v * damping).collect();
            let (next, size) = apply_increment(&h, model, &p, &frame, dim)?;
            h = next;
            // a step that does not contract the previous one signals overshoot
            // (oscillation between alternatives): damp the following steps
            if size > NON_CONTRACTION * prev_size {
                damping = (damping * 0.5).max(MIN_DAMPING);
            }
            prev_size = size;
            recent.rotate_right(1);
            recent[0] = size;
            let stalled = last_stage && it >= STALL_WINDOW && recent.iter().all(|&u| u < cfg.stall_tolerance);
            out = LevelOutcome {
                h,
                iterations: it,
                converged: last_stage && (size < tolerance || stalled),
                residual: resid,
                used,
                last_update: size,
            };
            if size < stage_tol || stalled {
                break;
            }
        }
        if it >= max_iterations && !out.converged {
            break;
        }
    }
    Ok(out)
}

/// Step 1: the coarse initial estimate, computed on `reference`/`moving` (a pyramid
/// level). A weak correlation peak or an implausibly large shift (more than a quarter
/// of the smaller side) falls back to the identity rather than seeding the iteration
/// with noise.
fn initialise(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    model: Model,
    cfg: &crate::Config,
) -> Result<Transform> {
    let (rows, cols) = reference.dim();
    let max_shift = MAX_INIT_SHIFT * rows.min(cols) as f64;
    let min_peak = cfg.phase.init_min_peak;
    let coarse = |pc: &crate::phasecorr::PhaseCorrConfig| crate::phasecorr::PhaseCorrConfig {
        upsample: cfg.phase.init_upsample,
        refinements: cfg.phase.init_refinements,
        ..*pc
    };
    let found = match cfg.phase.init {
        Init::Identity => None,
        Init::PhaseCorrelation => {
            crate::phasecorr::register_translation(reference, moving, &coarse(&cfg.phasecorr)).ok()
        }
        Init::FourierMellin => {
            let fmt = crate::fmt::FmtConfig {
                phasecorr: coarse(&cfg.fmt.phasecorr),
                ..cfg.fmt
            };
            crate::fmt::register_similarity(reference, moving, &fmt).ok()
        }
    };
    let t = match found {
        Some((t, peak)) if peak >= min_peak => {
            let (cx, cy) = ((cols as f64 - 1.0) * 0.5, (rows as f64 - 1.0) * 0.5);
            match t.try_apply(cx, cy) {
                Some((u, v)) if (u - cx).hypot(v - cy) <= max_shift => t,
                _ => Transform::identity(),
            }
        }
        _ => Transform::identity(),
    };
    project_to_model(&t, model)
}

/// The correlation coefficient of `reference` and `moving` warped into its frame by
/// `h` (`moving(h x)`), over the pixels that map inside `moving`; 0 without overlap
/// or contrast.
fn aligned_correlation(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    h: &Transform,
) -> Result<f64> {
    let opts = WarpOptions {
        interpolation: Interpolation::Bilinear,
        border: Border::Replicate,
        mask: true,
    };
    let w = imaging::warp::warp(moving, h, reference.dim(), &opts)?;
    let Some(mask) = w.mask else {
        return Ok(0.0);
    };
    let pairs = reference
        .iter()
        .zip(w.image.iter())
        .zip(mask.iter())
        .filter(|(_, inside)| **inside)
        .map(|((&a, &b), _)| (a as f64, b as f64));
    Ok(imaging::metrics::correlation(pairs).unwrap_or(0.0))
}

/// Largest initial shift accepted from the coarse initialisation, as a fraction of
/// the smaller image side.
const MAX_INIT_SHIFT: f64 = 0.25;

/// Largest side of the image the periodicity check runs on, pixels. A repeat that
/// can mislead the registration is one the coarse pyramid levels see, where the
/// capture happens, so a reduced image suffices.
const PERIODICITY_MAX_SIDE: usize = 256;

/// Refuses periodic references (see [`PhaseConfig::max_periodicity`]).
fn check_periodicity(reference: ArrayView2<'_, f32>, max: f64) -> Result<()> {
    let mut img = reference.to_owned();
    while img.dim().0.max(img.dim().1) > PERIODICITY_MAX_SIDE {
        img = crate::pyramid::downsample(img.view());
    }
    let (strength, lag) = crate::periodicity::periodicity(img.view(), &Default::default())?;
    if strength >= max {
        return Err(Error::AmbiguousTexture {
            which: "reference",
            strength,
            lag_x: lag.0,
            lag_y: lag.1,
        });
    }
    Ok(())
}

/// Largest change a level's iterations may make, as a fraction of the level's
/// smaller side plus a constant in pixels: beyond the capture range of the filters.
const MAX_LEVEL_MOVE: f64 = 0.1;
const MAX_LEVEL_MOVE_PX: f64 = 3.0;

/// Largest image-corner displacement between two estimates, pixels.
fn level_motion(a: &Transform, b: &Transform, dim: (usize, usize)) -> f64 {
    match a.inverse() {
        Ok(ai) => crate::motion::max_corner_displacement(&ai.compose(b), dim),
        Err(_) => f64::INFINITY,
    }
}

/// Rejects estimates no registration of overlapping views can produce: area scale
/// of the linear part outside `[1/4, 4]`, or less than `min_overlap` of the reference
/// pixels mapping inside the moving image.
fn plausible(h: &Transform, (rows, cols): (usize, usize), min_overlap: f64) -> Result<()> {
    let m = h.matrix();
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    // Accepted range of the area scale |det A| of the linear part.
    const AREA_SCALE: (f64, f64) = (0.25, 4.0);
    // Grid of points the overlap is estimated on.
    const GRID: usize = 32;
    let (w, hh) = ((cols - 1) as f64, (rows - 1) as f64);
    let mut inside = 0usize;
    for j in 0..GRID {
        for i in 0..GRID {
            let (x, y) = (
                w * (i as f64 + 0.5) / GRID as f64,
                hh * (j as f64 + 0.5) / GRID as f64,
            );
            if let Some((u, v)) = h.try_apply(x, y)
                && (0.0..=w).contains(&u)
                && (0.0..=hh).contains(&v)
            {
                inside += 1;
            }
        }
    }
    let overlap = inside as f64 / (GRID * GRID) as f64;
    if !(det.abs() > AREA_SCALE.0 && det.abs() < AREA_SCALE.1) || overlap < min_overlap {
        return Err(Error::NotConverged {
            method: "phase",
            detail: format!(
                "implausible estimate (area scale {:.3}, overlap {:.0} %): the images do not \
                 overlap enough or their texture is ambiguous (periodic)",
                det.abs(),
                100.0 * overlap
            ),
        });
    }
    Ok(())
}

/// Local-phase registration of `moving` to `reference` (validated, same size).
///
/// If the configured initialisation leads to a failure (non-convergence, an
/// implausible estimate or too little texture on the way), the registration is
/// retried from the other initialisations (Fourier–Mellin, then the identity) before
/// the first error is returned. Fine periodic texture, for example, can defeat phase
/// correlation on a coarse level while the log-polar spectrum still fixes rotation
/// and scale.
pub fn register_phase(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    cfg: &crate::Config,
) -> Result<crate::Registration> {
    let first = register_phase_once(reference, moving, cfg);
    let retryable = |e: &Error| {
        matches!(
            e,
            Error::NotConverged { .. } | Error::TooLittleTexture { .. } | Error::Singular(_)
        )
    };
    // the initialisations a retry or a second opinion runs from, in order
    let others = || {
        [Init::FourierMellin, Init::PhaseCorrelation, Init::Identity]
            .into_iter()
            .filter(|&init| init != cfg.phase.init)
            .map(|init| {
                let mut c = cfg.clone();
                c.phase.init = init;
                c
            })
    };
    match first {
        // A fit under which the images do not match can be a false one that the
        // iterations settled on from a poor start (a rotation or scale beyond the
        // translation correlation's reach, say), with a plausible residual: runs from
        // the other initialisations give a second opinion, and the fit under which the
        // images correlate best is kept.
        Ok((r, corr)) if cfg.initial.is_none() && corr < cfg.phase.second_opinion_correlation => Ok(others()
            .filter_map(|c| register_phase_once(reference, moving, &c).ok())
            .fold((r, corr), |best, cand| if cand.1 > best.1 { cand } else { best })
            .0),
        Ok((r, _)) => Ok(r),
        Err(e) if cfg.initial.is_none() && retryable(&e) => others()
            .find_map(|c| register_phase_once(reference, moving, &c).ok())
            .map(|(r, _)| r)
            .ok_or(e),
        Err(e) => Err(e),
    }
}

/// One run of Algorithm 1 from `cfg`'s initialisation, with the correlation of the
/// reference and the moving image aligned by it ([`aligned_correlation`]).
fn register_phase_once(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    cfg: &crate::Config,
) -> Result<(crate::Registration, f64)> {
    let pc = &cfg.phase;
    pc.validate()?;
    let model = cfg.model;
    let dim = reference.dim();
    let min_side = (2 * (pc.truncate * pc.sigma).ceil() as usize + 8).max(crate::MIN_SIDE);
    if dim.0.min(dim.1) < min_side {
        return Err(Error::TooSmall {
            rows: dim.0,
            cols: dim.1,
            min: min_side,
            method: "phase",
        });
    }
    let levels = level_count(dim, pc.max_levels, pc.min_level_side.max(min_side));
    // the periodicity check and the two images' preparation are independent
    let prepare = |img: ArrayView2<'_, f32>| -> Result<Pyramid> {
        let normalised = normalise_illumination(img, pc.illumination_sigma)?;
        Ok(Pyramid::build(normalised.view(), levels, 1))
    };
    let (periodic, (pr, pm)) = rayon::join(
        || {
            if pc.max_periodicity < 1.0 {
                check_periodicity(reference, pc.max_periodicity)
            } else {
                Ok(())
            }
        },
        || rayon::join(|| prepare(reference), || prepare(moving)),
    );
    periodic?;
    let (pr, pm) = (pr?, pm?);
    let top = pr.len().min(pm.len()) - 1;
    let init_level = (0..=top)
        .find(|&l| pr.levels[l].dim().0.max(pr.levels[l].dim().1) <= pc.init_max_side)
        .unwrap_or(top);
    let mut h = match cfg.initial {
        Some(t) => project_to_model(&t, model)?,
        None => from_level(
            &initialise(
                pr.levels[init_level].view(),
                pm.levels[init_level].view(),
                model,
                cfg,
            )?,
            init_level,
        )?,
    };
    let mut iterations = 0;
    let mut last = None;
    for level in (0..=top).rev() {
        let hl = to_level(&h, level)?.generalised_to(model);
        let first_stage = if level == top { 0 } else { pc.fine_start_stage };
        let tol = if level == 0 {
            pc.tolerance
        } else {
            pc.coarse_tolerance
        };
        let ldim = pr.levels[level].dim();
        let max_iterations = if level == 0 || level == top {
            pc.max_iterations
        } else {
            pc.intermediate_iterations.min(pc.max_iterations)
        };
        let solved = solve_level(
            pr.levels[level].view(),
            pm.levels[level].view(),
            hl,
            model,
            first_stage,
            tol,
            max_iterations,
            pc,
        );
        let o = match solved {
            Ok(o) => o,
            // a coarse level may lack texture (fine periodic patterns vanish there):
            // keep the estimate and let the finer levels work
            Err(Error::TooLittleTexture { .. } | Error::Singular(_)) if level > 0 => continue,
            Err(e) => return Err(e),
        };
        iterations += o.iterations;
        // a coarse level whose iterations wandered far (beyond any capture range)
        // is not trusted; its start is handed down instead
        let moved = level_motion(&hl, &o.h, ldim);
        let max_move = MAX_LEVEL_MOVE * ldim.0.min(ldim.1) as f64 + MAX_LEVEL_MOVE_PX;
        if level > 0 && (!moved.is_finite() || moved > max_move) {
            continue;
        }
        h = from_level(&o.h, level)?.generalised_to(model);
        h = Transform::with_model(*h.matrix(), model).unwrap_or(h);
        if level == 0 {
            last = Some(o);
        }
    }
    plausible(&h, dim, pc.min_overlap)?;
    let Some(o) = last else {
        return Err(Error::Singular("empty pyramid"));
    };
    if !o.converged && !cfg.allow_unconverged {
        return Err(Error::NotConverged {
            method: "phase",
            detail: format!(
                "{} iterations at full resolution, last update {:.2e} px > tolerance {:.1e}",
                o.iterations, o.last_update, pc.tolerance
            ),
        });
    }
    if o.residual > pc.max_residual && !cfg.allow_unconverged {
        return Err(Error::NotConverged {
            method: "phase",
            detail: format!(
                "weighted RMS local-shift residual {:.3} px exceeds {:.3} px: the model does not \
                 explain the local shifts",
                o.residual, pc.max_residual
            ),
        });
    }
    // on the illumination-normalised images, at most one level down: a false fit is
    // off by far more than a pixel there
    let check_level = top.min(1);
    let correlation = aligned_correlation(
        pr.levels[check_level].view(),
        pm.levels[check_level].view(),
        &to_level(&h, check_level)?,
    )?;
    Ok((
        crate::Registration {
            transform: h,
            iterations,
            converged: o.converged,
            residual: o.residual,
            pixels_used: o.used,
        },
        correlation,
    ))
}
