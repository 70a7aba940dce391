//! Regularised maximum-a-posteriori (MAP) reconstruction with an automatically chosen
//! regularisation weight — the recommended multi-frame method.
//!
//! # Objective
//!
//! ```text
//! J(x) = Σ_k Σ_u W_k(u) ρ_δ((H_k x - y_k)(u)) + λ BTV_ε(x) + ½ μ ||Γ x||²
//! ```
//!
//! * `ρ_δ`: the Huber penalty with threshold `δ = k σ̂` ([`DataTerm::Huber`], `k` =
//!   1.345 by default: 95 % efficiency under Gaussian noise, linear tails for
//!   outlying pixels and model errors), or plain least squares ([`DataTerm::Quadratic`]).
//! * `BTV_ε`: bilateral total variation ([`crate::regularize`]) with the Charbonnier
//!   penalty `sqrt(t² + ε²) - ε`: an edge-preserving (Laplacian-tailed) prior on the
//!   differences, quadratic below `ε`.
//! * `||Γ x||²`: squared nearest-neighbour differences, a Gaussian (Wiener-like)
//!   smoothness prior that keeps weakly observed high frequencies (beyond what the PSF
//!   passes) from being fitted to noise and model error.
//! * `σ̂`: the noise standard deviation of the frames, estimated
//!   ([`crate::noise::estimate_noise`]: robust MAD of a second-difference high-pass)
//!   or given.
//!
//! # Automatic weights (empirical Bayes)
//!
//! Read `J / σ̂²` as a negative log posterior: Gaussian noise of variance `σ̂²` per
//! LR pixel (Huber's centre), a Laplacian prior of scale `b` on the BTV differences
//! and a Gaussian prior of variance `v` on the nearest differences. BTV is positively
//! homogeneous of degree one, so the maximum-likelihood prior scale of an image `x`
//! is its weighted mean absolute difference, `b = BTV(x) / (S_α N)` with
//! `S_α = Σ_pairs α^{|l|+|m|}` the pair weight per pixel
//! ([`crate::regularize::BtvConfig::pair_weight`]); likewise `v = ||Γ x||² / 2N`.
//! Estimated on the initial (bicubic) estimate `x_0`, they give
//!
//! ```text
//! λ = c_λ σ̂² / (S_α b̂),      μ = c_μ σ̂² / v̂,      ε = κ σ̂ / sqrt(a)
//! ```
//!
//! with `a = Σ_k Σ_u W_k(u) g_k(u)² / N` the data samples per HR pixel, each counted
//! with its frame's squared gain `g_k` (1 without illumination compensation): `σ̂ /
//! sqrt(a)` is the noise of a per-pixel average of the data in the units of `x`, the
//! size of noise-driven differences.
//! Exact MAP would have `c = 1`; MAP estimates under such priors are far smoother
//! than the images the prior describes (and `b̂`, `v̂` come from a blurred pilot), so
//! the constants are below one: `c_λ` = [`AUTO_BTV`], `c_μ` = [`AUTO_SMOOTHNESS`],
//! `κ` = [`EDGE_SCALE`]. They were calibrated once (`examples/calibrate_map.rs`), on
//! the `mixed` and `foliage` scenes at magnifications 2 and 1.5 with 6 and 8 frames
//! and noise σ 1, 3 and 6 (12 bursts) — not on the thesis's data sets, which serve as
//! the test — and are the same for every input. With the correct PSF the mean log
//! ratio to bicubic is flat near its optimum: `c_λ` 0.2–0.3 with `c_μ` 0–0.005 all lie
//! within 0.5 % of it, and `c_λ` = 0.2 is within 0.1 % of the best constant at σ 1
//! (0.15), 0.2 % at σ 3 and 0.6 % at σ 6 (0.25–0.3; the example prints the per-σ
//! means) — the `σ̂²` law holds, where a law `λ ∝ σ̂` needed a constant four times larger at σ 6
//! than at σ 1. `κ` in 1–4 changed it by under 1 %. `c_μ` = 0.005, the upper end of
//! that flat region, is for robustness: with the PSF 25 % too wide the smoothness term
//! gains 10–15 %. (Over bursts with a PSF 20 % too narrow and 25 % too wide as well,
//! the optimum moves to `c_λ` ≈ 0.3–0.4, `c_μ` ≈ 0.01, 1.2 % better there and 1 % worse
//! with the correct PSF; the defaults assume the model the caller gives is right.)
//!
//! # Scenes without edges
//!
//! The smoothness constant `c_μ` grows on scenes whose differences are near Gaussian
//! and smooth (fractal texture, sinusoid mixtures), where BTV's Laplacian-tailed prior
//! is the wrong model: [`MapConfig::smooth_scenes`], [`crate::smooth_scenes`].
//!
//! # Cross-validated weight (optional)
//!
//! The calibrated `c_λ` is a compromise over scenes: the best constant of a given
//! burst lies anywhere between about half and twice it (fine periodic texture wants
//! more smoothing, foliage and clean edges less). With
//! [`MapConfig::cross_validation`] set, `c_λ` is chosen per burst by K-fold
//! cross-validation over the frames: the frames with data are dealt into `K` groups;
//! for a trial `c_λ`, each group is predicted (`H_k x̂_{-g}`) from the reconstruction
//! of the other groups (same `σ̂`, prior scales from the same pilot, so only the data
//! change), and the score is the mean data penalty `ρ_δ` of those predictions per
//! weighted LR pixel. The search walks in steps of [`CrossValidation::step`] from the
//! given `c_λ` downhill until the score rises, then takes the vertex of the parabola
//! (in `log c_λ`) through the best trial and its neighbours; the full burst is solved
//! once more at that value. Because the prior is fixed and the likelihood grows with
//! the frames, `c_λ` in the empirical-Bayes law above does not depend on the number of
//! frames, so the value chosen on `K - 1` groups carries over to all of them. The cost
//! is about `K` solves per trial (3–6 trials). [`crate::reconstruct_with`] bounds it on
//! large bursts by cross-validating on a centred window of at most
//! [`CrossValidation::max_pixels`] HR pixels and solving the whole burst once with the
//! constant chosen there.
//!
//! What it gains depends on how far the calibrated constant is from a burst's best.
//! On the ch 3.7.3 sets it lowers `eps_re` by up to 5 % (set 3 at σ 6;
//! `docs/results/superres.md`). On 24 bursts of scenes that are not the thesis's
//! (`examples/cross_validation.rs`, about 240 x 240 HR pixels) the calibrated constant
//! is already within 0.5 % of the per-burst best (the best of `c_λ` 0.025–0.4 per
//! burst: geometric-mean ratio to bicubic 0.5733 against 0.5760), and cross-validation
//! is no better there: 0.5778 (0.5798 choosing on a 128 x 128 window). Its score, the
//! error of predicting held-out frames, sees only what the PSF passes, and it tends to
//! choose constants below the best (0.08–0.19 on the `mixed` bursts, whose best is
//! 0.2–0.4). It costs about 8 times one solve on small bursts (`cargo bench -p
//! srrecon`, with illumination compensation: 1.3 s instead of 0.16 s for 8 frames of
//! 128 x 96 at x2.2; 7.6 s instead of 3.5 s for 8 frames of 512 x 512 at x2, with the
//! window).
//! From the second trial on, each fold starts from its estimate at the previous trial
//! and stops at the same gradient as its first, cold solve, which saves time over
//! cold starts.
//!
//! # Solver
//!
//! Nonlinear conjugate gradients (Polak–Ribière+) with the closed-form step that
//! minimises the half-quadratic majorant of `J` along the search direction (Labat &
//! Idier 2008; the step never increases `J`), preconditioned by the circulant
//! approximation of the Hessian (Nguyen, Milanfar & Golub 2001: the data term as a
//! shift-invariant blur at `a` samples per pixel, the prior at its mean curvature on
//! the initial estimate), applied by FFT. It runs to convergence — until the
//! preconditioned gradient norm `sqrt(<∇J, P ∇J>)` has fallen by
//! [`MapConfig::tolerance`] — typically in 10–30 iterations, each one forward and one
//! adjoint application of the operator plus two passes over the BTV window.

//!
//! ```
//! use imaging::geometry::Transform;
//! use srrecon::operator::{Operator, OperatorConfig};
//! use srrecon::{ReconstructionConfig, reconstruct};
//!
//! let op_cfg = OperatorConfig { scale: 2.0, ..Default::default() };
//! let lr = (32, 32);
//! let t: Vec<Transform> = (0..4).map(|k| Transform::translation(0.5 * (k % 2) as f64, 0.5 * (k / 2) as f64)).collect();
//! let op = Operator::new(lr, &[lr; 4], &t, None, &op_cfg).unwrap();
//! let hr = ndarray::Array2::from_shape_fn(op.hr_dim(), |(y, x)| 100.0 + 50.0 * ((x + y) as f32 * 0.2).sin());
//! let frames = op.forward(hr.view()).unwrap();
//! let cfg = ReconstructionConfig { operator: op_cfg, ..ReconstructionConfig::recommended() };
//! let rec = reconstruct(&frames, &t, 0, &cfg).unwrap();
//! let chosen = rec.solve.map.unwrap();
//! assert!(rec.solve.converged && chosen.btv_weight > 0.0);
//! ```

use imaging::Image;
use ndarray::{ArrayView2, Zip};

use crate::descent::{Descent, Penalty, StepRule, Terms, gradient_measure, minimise};
use crate::error::{Error, Result};
use crate::least_squares::{SolveReport, check_x0};
use crate::noise::{NoiseConfig, estimate_noise};
use crate::regularize::{BtvConfig, btv_mean_abs_difference, btv_mean_curvature, tikhonov_energy};
pub use crate::smooth_scenes::SmoothScenes;
use crate::smooth_scenes::gaussian_share;
use crate::spectral::{Preconditioner, SpectralModel};
use crate::system::System;

/// The data term of [`map`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DataTerm {
    /// `½ e²`: maximum likelihood under Gaussian noise.
    Quadratic,
    /// Huber with threshold `δ = k σ̂` (grey levels): quadratic for `|e| <= δ`,
    /// linear beyond, so outlying pixels (occlusions, misregistration, model error)
    /// count like in the L1 term.
    Huber {
        /// Threshold in noise standard deviations (> 0). 1.345 gives 95 % of least
        /// squares' efficiency under Gaussian noise (Huber 1964).
        k: f64,
    },
}

impl Default for DataTerm {
    fn default() -> Self {
        DataTerm::Huber { k: HUBER_K }
    }
}

/// Huber's constant for 95 % efficiency under Gaussian noise.
pub const HUBER_K: f64 = 1.345;

/// Where the noise level `σ̂` comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NoiseLevel {
    /// Estimated from the frames that carry data weight ([`estimate_noise`]).
    Estimate(NoiseConfig),
    /// Known standard deviation, grey levels (>= 0).
    Known(f64),
}

impl Default for NoiseLevel {
    fn default() -> Self {
        NoiseLevel::Estimate(NoiseConfig::default())
    }
}

/// How the prior weights `λ` (BTV) and `μ` (Tikhonov) are chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Weights {
    /// Empirical Bayes (module docs): `λ = btv σ̂² / (S_α b̂)`, `μ = smoothness σ̂² / v̂`.
    Auto {
        /// `c_λ` (dimensionless, > 0). Default [`AUTO_BTV`].
        btv: f64,
        /// `c_μ` (dimensionless, >= 0). Default [`AUTO_SMOOTHNESS`].
        smoothness: f64,
    },
    /// Fixed weights, relative to the per-LR-pixel data term.
    Fixed {
        /// `λ` (>= 0).
        btv: f64,
        /// `μ` (>= 0).
        tikhonov: f64,
    },
}

impl Default for Weights {
    fn default() -> Self {
        Weights::Auto {
            btv: AUTO_BTV,
            smoothness: AUTO_SMOOTHNESS,
        }
    }
}

/// Default `c_λ` of [`Weights::Auto`].
pub const AUTO_BTV: f64 = 0.2;
/// Default `c_μ` of [`Weights::Auto`].
pub const AUTO_SMOOTHNESS: f64 = 0.005;
/// Default edge scale `κ` of [`MapConfig::edge`].
pub const EDGE_SCALE: f64 = 2.0;

/// How [`map`] chooses `c_λ` by K-fold cross-validation over the frames (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrossValidation {
    /// Number of folds `K` (>= 2): the frames that carry data weight are dealt into
    /// `K` groups in index order (frame `i` of them to group `i mod K`); each group is
    /// predicted from a reconstruction without it. At most one fold per usable frame.
    /// Default 4.
    pub folds: usize,
    /// Factor between successive trial values of `c_λ` (> 1). Default 2.
    pub step: f64,
    /// Most trial values (>= 3). Default 6.
    pub max_trials: usize,
    /// Smallest and largest `c_λ` tried (0 < min < max). Default 0.01 and 10.
    pub range: (f64, f64),
    /// [`crate::reconstruct_with`] (and the pipeline) cross-validate on a centred
    /// window of the burst of at most this many HR pixels (`None`: the whole burst),
    /// so that the cost stays bounded on large frames; the chosen `c_λ` then serves
    /// the whole burst. [`map`] itself always uses the system it is given. Default
    /// 65536 (256 x 256).
    pub max_pixels: Option<usize>,
}

impl Default for CrossValidation {
    fn default() -> Self {
        Self {
            folds: 4,
            step: 2.0,
            max_trials: 6,
            range: (0.01, 10.0),
            max_pixels: Some(1 << 16),
        }
    }
}

/// What the cross-validation of [`map`] found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CrossValidationReport {
    /// Trial values of `c_λ` evaluated.
    pub trials: usize,
    /// Folds used.
    pub folds: usize,
    /// Mean held-out data penalty per weighted LR pixel at the best trial (grey
    /// levels² for the quadratic data term).
    pub score: f64,
}

/// Parameters of [`map`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapConfig {
    /// Data term. Default: Huber, `k` = [`HUBER_K`].
    pub data: DataTerm,
    /// Noise level. Default: estimated from the frames.
    pub noise: NoiseLevel,
    /// Smallest noise level used, grey levels: the quantisation noise of 8-bit data,
    /// `1/√12`, so that noise-free input still gets a well-posed problem. Default
    /// 0.2887.
    pub min_sigma: f64,
    /// Prior weights. Default: automatic ([`Weights::Auto`]).
    pub weights: Weights,
    /// Choose `c_λ` of [`Weights::Auto`] by cross-validation over the frames instead
    /// of using it as given (module docs, "Cross-validated weight"); the given `c_λ`
    /// is where the search starts. Default `None` (one solve; cross-validation costs
    /// about `folds` solves per trial).
    pub cross_validation: Option<CrossValidation>,
    /// BTV window half-size `P`, HR pixels. Default 2.
    pub window: usize,
    /// BTV spatial decay `α` in (0, 1]. Default 0.7.
    pub decay: f64,
    /// Edge scale `κ` (> 0): the Charbonnier `ε` of BTV is `κ σ̂ / sqrt(a)` grey levels.
    /// Default [`EDGE_SCALE`].
    pub edge: f64,
    /// Maximum NLCG iterations. Default 40.
    pub iterations: usize,
    /// Convergence: stop when `sqrt(<∇J, P ∇J>)` has fallen to this fraction of its
    /// initial value. Default 1e-2 (the estimate then changes by well under a grey
    /// level per further iteration).
    pub tolerance: f64,
    /// Use the circulant preconditioner. Default true.
    pub precondition: bool,
    /// Floor of the preconditioner's symbol, as a fraction of the data curvature
    /// `a`. Default 1e-3.
    pub preconditioner_floor: f64,
    /// Raise `c_μ` of [`Weights::Auto`] on smooth scenes whose differences are near
    /// Gaussian ([`crate::smooth_scenes`]), measured on the frames and on `x0`, which is
    /// taken to be the bicubic interpolation of one frame (as [`crate::reconstruct()`]
    /// makes it).
    /// Default `Some(SmoothScenes::default())`; `None`: `c_μ` as given.
    pub smooth_scenes: Option<SmoothScenes>,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            data: DataTerm::default(),
            noise: NoiseLevel::default(),
            min_sigma: 1.0 / 12f64.sqrt(),
            weights: Weights::default(),
            cross_validation: None,
            window: 2,
            decay: 0.7,
            edge: EDGE_SCALE,
            iterations: 40,
            tolerance: 1e-2,
            precondition: true,
            preconditioner_floor: 1e-3,
            smooth_scenes: Some(SmoothScenes::default()),
        }
    }
}

/// The parameters [`map`] chose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MapReport {
    /// Noise standard deviation used, grey levels (estimated or given, at least
    /// `min_sigma`).
    pub noise_sigma: f64,
    /// Data samples per HR pixel, `a`.
    pub samples_per_pixel: f64,
    /// Prior scale `b̂` (weighted mean absolute difference of the initial estimate),
    /// grey levels.
    pub prior_scale: f64,
    /// Prior variance `v̂` (mean squared nearest difference of the initial estimate).
    pub prior_variance: f64,
    /// `c_λ` behind `λ` (the given one, or the cross-validated choice); 0 for
    /// [`Weights::Fixed`].
    pub btv_constant: f64,
    /// The cross-validation, when [`MapConfig::cross_validation`] is set and at least
    /// two frames carry data weight.
    pub cross_validation: Option<CrossValidationReport>,
    /// BTV weight `λ`.
    pub btv_weight: f64,
    /// Tikhonov weight `μ`.
    pub tikhonov_weight: f64,
    /// Share `w` in [0, 1] of [`SmoothScenes::smoothness`] added to `c_μ` (0 without
    /// [`MapConfig::smooth_scenes`] or with fixed weights).
    pub gaussian_share: f64,
    /// Charbonnier `ε` of BTV, grey levels.
    pub edge_epsilon: f64,
    /// Huber threshold `δ`, grey levels (`None` for the quadratic data term).
    pub huber_delta: Option<f64>,
}

/// Smallest [`CrossValidation::max_pixels`]: a window needs enough pixels for the
/// prior statistics and several held-out LR pixels per frame.
const MIN_WINDOW_PIXELS: usize = 1024;

/// Smallest prior scale / variance used (grey levels, grey levels²), so that a flat
/// initial estimate does not give an infinite weight.
const MIN_PRIOR_SCALE: f64 = 1e-3;

impl MapConfig {
    /// This configuration with `c_λ` fixed at `btv` (automatic weights, no
    /// cross-validation): how a cross-validated choice is reused for further solves.
    pub(crate) fn with_btv_constant(&self, btv: f64) -> MapConfig {
        let smoothness = match self.weights {
            Weights::Auto { smoothness, .. } => smoothness,
            Weights::Fixed { .. } => AUTO_SMOOTHNESS,
        };
        MapConfig {
            weights: Weights::Auto { btv, smoothness },
            cross_validation: None,
            ..*self
        }
    }

    /// This configuration with the smooth-scene share of the burst folded into `c_μ`
    /// and [`MapConfig::smooth_scenes`] off: how a reconstruction of part of the burst
    /// (the cross-validation window) keeps the whole burst's prior. `pilot` is the
    /// bicubic interpolation of the reference at `scale`, `frames` those with data.
    pub(crate) fn with_scene_smoothness(
        &self,
        frames: &[&Image],
        pilot: ArrayView2<'_, f32>,
        scale: f64,
    ) -> Result<MapConfig> {
        if self.smooth_scenes.is_none() || !matches!(self.weights, Weights::Auto { .. }) {
            return Ok(*self);
        }
        let sigma = noise_level(frames, &self.noise)?.max(self.min_sigma);
        let (weights, _) = scene_weights(self, pilot, frames, scale, sigma)?;
        Ok(MapConfig {
            weights,
            smooth_scenes: None,
            ..*self
        })
    }

    pub(crate) fn check(&self) -> Result<()> {
        let bad = |name, value: f64, reason| Err(Error::InvalidParameter { name, value, reason });
        if self.iterations == 0 {
            return bad("iterations", 0.0, "must be >= 1");
        }
        if self.window == 0 {
            return bad("btv window", 0.0, "must be >= 1");
        }
        let positive = [
            ("min_sigma", self.min_sigma),
            ("edge", self.edge),
            ("preconditioner_floor", self.preconditioner_floor),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, v, "must be finite and > 0");
            }
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return bad("tolerance", self.tolerance, "must be finite and >= 0");
        }
        if !(self.decay.is_finite() && self.decay > 0.0 && self.decay <= 1.0) {
            return bad("btv decay", self.decay, "must be in (0, 1]");
        }
        if let DataTerm::Huber { k } = self.data
            && !(k.is_finite() && k > 0.0)
        {
            return bad("huber k", k, "must be finite and > 0");
        }
        let (b, t, btv_reason) = match self.weights {
            Weights::Auto { btv, smoothness } => (btv, smoothness, "must be finite and > 0"),
            Weights::Fixed { btv, tikhonov } => (btv, tikhonov, "must be finite and >= 0"),
        };
        let auto = matches!(self.weights, Weights::Auto { .. });
        if !(b.is_finite() && (b > 0.0 || (!auto && b == 0.0))) {
            return bad("btv weight", b, btv_reason);
        }
        if !(t.is_finite() && t >= 0.0) {
            return bad("smoothness weight", t, "must be finite and >= 0");
        }
        if let NoiseLevel::Known(s) = self.noise
            && !(s.is_finite() && s >= 0.0)
        {
            return bad("noise sigma", s, "must be finite and >= 0");
        }
        if let Some(g) = &self.smooth_scenes {
            if !(g.kurtosis.is_finite() && g.kurtosis > 0.0) {
                return bad("smooth-scene kurtosis", g.kurtosis, "must be finite and > 0");
            }
            if !(g.light_tails.is_finite() && g.light_tails > 0.0) {
                return bad(
                    "smooth-scene light tails",
                    g.light_tails,
                    "must be finite and > 0",
                );
            }
            let (lo, hi) = g.correlation;
            if !(lo.is_finite() && hi.is_finite() && lo > -1.0 && lo < hi && hi < 1.0) {
                return bad(
                    "smooth-scene correlation range",
                    lo,
                    "must satisfy -1 < lo < hi < 1",
                );
            }
            if !(g.smoothness.is_finite() && g.smoothness >= 0.0) {
                return bad("smooth-scene smoothness", g.smoothness, "must be finite and >= 0");
            }
        }
        if let Some(cv) = &self.cross_validation {
            if !auto {
                return bad(
                    "cross-validation",
                    0.0,
                    "needs automatic weights (Weights::Auto), not fixed ones",
                );
            }
            if cv.folds < 2 {
                return bad("cross-validation folds", cv.folds as f64, "must be >= 2");
            }
            if cv.max_trials < 3 {
                return bad("cross-validation trials", cv.max_trials as f64, "must be >= 3");
            }
            if !(cv.step.is_finite() && cv.step > 1.0) {
                return bad("cross-validation step", cv.step, "must be finite and > 1");
            }
            let (lo, hi) = cv.range;
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi) {
                return bad(
                    "cross-validation range",
                    lo,
                    "must satisfy 0 < min < max (finite)",
                );
            }
            if !(lo..=hi).contains(&b) {
                return bad("btv weight", b, "must lie inside the cross-validation range");
            }
            if let Some(n) = cv.max_pixels
                && n < MIN_WINDOW_PIXELS
            {
                return bad(
                    "cross-validation max_pixels",
                    n as f64,
                    "must be at least 1024 (32 x 32 HR pixels)",
                );
            }
        }
        Ok(())
    }
}

/// The frames that carry weight in `system`.
fn used_frames<'a>(system: &'a System<'_>) -> Vec<&'a Image> {
    system
        .frames
        .iter()
        .zip(system.weights)
        .filter(|(_, w)| w.iter().any(|&v| v > 0.0))
        .map(|(f, _)| f)
        .collect()
}

/// The noise level of `frames`, given or estimated.
fn noise_level(frames: &[&Image], level: &NoiseLevel) -> Result<f64> {
    match level {
        NoiseLevel::Known(s) => Ok(*s),
        NoiseLevel::Estimate(cfg) => Ok(estimate_noise(frames, cfg)?.sigma),
    }
}

/// The weights of `config` with the smooth-scene share `w` of `pilot` and `frames`
/// folded into `c_μ`, and `w` (module docs, "Scenes without edges"); the weights as
/// given and 0 without [`MapConfig::smooth_scenes`] or with fixed weights.
fn scene_weights(
    config: &MapConfig,
    pilot: ArrayView2<'_, f32>,
    frames: &[&Image],
    scale: f64,
    sigma: f64,
) -> Result<(Weights, f64)> {
    match (config.weights, &config.smooth_scenes) {
        (Weights::Auto { btv, smoothness }, Some(g)) => {
            let share = gaussian_share(pilot, frames, scale, sigma, g)?;
            let smoothness = smoothness + g.smoothness * share;
            Ok((Weights::Auto { btv, smoothness }, share))
        }
        (weights, _) => Ok((weights, 0.0)),
    }
}

/// Minimises the MAP objective (module docs) from `x0`; the report's `map` field
/// carries the chosen parameters.
pub fn map(system: &System<'_>, x0: ArrayView2<'_, f32>, config: &MapConfig) -> Result<(Image, SolveReport)> {
    map_from(system, x0, None, config)
}

/// [`map`] with the descent started from `start` instead of `x0` (an estimate on the
/// HR grid close to the solution, e.g. the reconstruction before the transforms were
/// refined). The objective is the same — its noise level, prior scales and weights
/// come from `x0` as before — and so is the stopping rule: the tolerance stays
/// relative to the gradient at `x0`, so a start closer to the solution ends sooner
/// instead of demanding a smaller gradient. Cross-validation, when configured, runs
/// from `x0` as in [`map`]; only the final solve starts from `start`.
pub fn map_from(
    system: &System<'_>,
    x0: ArrayView2<'_, f32>,
    start: Option<ArrayView2<'_, f32>>,
    config: &MapConfig,
) -> Result<(Image, SolveReport)> {
    config.check()?;
    check_x0(system, x0)?;
    if let Some(s) = start {
        check_x0(system, s)?;
    }
    let used = used_frames(system);
    let sigma = noise_level(&used, &config.noise)?.max(config.min_sigma);
    let (weights, share) = scene_weights(config, x0, &used, system.operator.scale(), sigma)?;
    let (weights, cv) = match (weights, &config.cross_validation) {
        (Weights::Auto { btv, smoothness }, Some(cv)) => {
            let (c, report) = cross_validate(system, x0, sigma, btv, smoothness, cv, config)?;
            (Weights::Auto { btv: c, smoothness }, report)
        }
        (w, _) => (w, None),
    };
    let start = start.map_or(Start::Cold, |s| Start::Estimate(s.to_owned()));
    let (x, mut report, _) = solve(system, x0, start, sigma, weights, config)?;
    if let Some(m) = report.map.as_mut() {
        m.cross_validation = cv;
        m.gaussian_share = share;
    }
    Ok((x, report))
}

/// Where [`solve`] starts.
enum Start {
    /// From the pilot, the tolerance relative to the gradient there.
    Cold,
    /// From an estimate, the tolerance relative to a cold start's `<∇J, P ∇J>`.
    Warm(Image, f64),
    /// From an estimate, the tolerance relative to `<∇J, P ∇J>` at the pilot (what a
    /// cold start of this system would be relative to).
    Estimate(Image),
}

/// One MAP solve, with the prior scales, the preconditioner's curvature and `λ`, `μ`
/// taken from `pilot`. Returns the estimate, the report and the `<∇J, P ∇J>` the
/// tolerance was relative to.
fn solve(
    system: &System<'_>,
    pilot: ArrayView2<'_, f32>,
    start: Start,
    sigma: f64,
    weights: Weights,
    config: &MapConfig,
) -> Result<(Image, SolveReport, f64)> {
    let (h, w) = system.operator.hr_dim();
    let n = (h * w) as f64;
    // the data term's curvature per HR pixel: each sample counts with its gain squared
    // (a frame at a third of the reference's contrast carries a ninth of the
    // information about `x` per sample; a brighter one more)
    let total_weight: f64 = system
        .weights
        .iter()
        .enumerate()
        .map(
            |(k, w)| match system.operator.gain(k).filter(|g| g.dim() == w.dim()) {
                Some(g) => w
                    .iter()
                    .zip(g)
                    .map(|(&v, &g)| v as f64 * (g as f64).powi(2))
                    .sum::<f64>(),
                None => w.iter().map(|&v| v as f64).sum::<f64>(),
            },
        )
        .sum();
    let a = total_weight / n;
    if !(a.is_finite() && a > 0.0) {
        return Err(Error::NoUsableFrames("no data weight on the HR grid"));
    }
    let mut btv = BtvConfig {
        weight: 0.0,
        window: config.window,
        decay: config.decay,
        epsilon: config.edge * sigma / a.sqrt(),
    };
    let prior_scale = btv_mean_abs_difference(pilot, &btv);
    let prior_variance = tikhonov_energy(pilot) / (2.0 * n);
    let (lambda, mu, btv_constant) = match weights {
        Weights::Auto {
            btv: cl,
            smoothness: cm,
        } => (
            cl * sigma * sigma / (btv.pair_weight() * prior_scale.max(MIN_PRIOR_SCALE)),
            cm * sigma * sigma / prior_variance.max(MIN_PRIOR_SCALE),
            cl,
        ),
        Weights::Fixed { btv, tikhonov } => (btv, tikhonov, 0.0),
    };
    btv.weight = lambda;
    let (data, huber_delta) = data_penalty(config.data, sigma);
    let terms = Terms {
        data,
        btv: Some(btv),
        tikhonov: mu,
    };
    let precondition = config.precondition.then(|| {
        let model = SpectralModel {
            samples_per_pixel: a,
            prior: lambda * btv_mean_curvature(pilot, &btv),
            window: btv.window,
            decay: btv.decay,
            tikhonov: mu,
            floor: config.preconditioner_floor,
        };
        Preconditioner::new(
            (h, w),
            &system.operator.mean_kernel(),
            system.operator.interpolation(),
            &model,
        )
    });
    let how = Descent {
        conjugate: true,
        iterations: config.iterations,
        tolerance: config.tolerance,
        step: StepRule::Majorize,
        reuse_step: false,
        reference: None,
    };
    let (start, how) = match start {
        Start::Cold => (pilot.to_owned(), how),
        Start::Warm(x, reference) => (
            x,
            Descent {
                reference: Some(reference),
                ..how
            },
        ),
        Start::Estimate(x) => {
            let reference = gradient_measure(system, &pilot.to_owned(), &terms, precondition.as_ref());
            (
                x,
                Descent {
                    reference: Some(reference),
                    ..how
                },
            )
        }
    };
    let (x, _, mut report, reference) = minimise(system, start, &terms, &how, precondition.as_ref());
    report.map = Some(MapReport {
        noise_sigma: sigma,
        samples_per_pixel: a,
        prior_scale,
        prior_variance,
        btv_constant,
        cross_validation: None,
        btv_weight: lambda,
        tikhonov_weight: mu,
        gaussian_share: 0.0,
        edge_epsilon: btv.epsilon,
        huber_delta,
    });
    Ok((x, report, reference))
}

/// The data penalty and its Huber threshold (grey levels) at noise level `sigma`.
fn data_penalty(data: DataTerm, sigma: f64) -> (Penalty, Option<f64>) {
    match data {
        DataTerm::Quadratic => (Penalty::Quadratic, None),
        DataTerm::Huber { k } => (Penalty::Huber((k * sigma) as f32), Some(k * sigma)),
    }
}

/// Chooses `c_λ` by K-fold cross-validation over the frames (module docs): returns
/// the choice and the report, or `start` and `None` when fewer than two frames carry
/// data weight.
fn cross_validate(
    system: &System<'_>,
    pilot: ArrayView2<'_, f32>,
    sigma: f64,
    start: f64,
    smoothness: f64,
    cv: &CrossValidation,
    config: &MapConfig,
) -> Result<(f64, Option<CrossValidationReport>)> {
    let active: Vec<usize> = (0..system.weights.len())
        .filter(|&k| system.weights[k].iter().any(|&v| v > 0.0))
        .collect();
    let folds = cv.folds.min(active.len());
    if folds < 2 {
        return Ok((start, None));
    }
    let held_out = |f: usize| active.iter().skip(f).step_by(folds).copied();
    let (penalty, _) = data_penalty(config.data, sigma);
    // each fold restarts from its estimate at the previous trial, converged to the
    // same gradient reduction as its first (cold) solve
    let mut starts: Vec<Option<(Image, f64)>> = vec![None; folds];
    let mut score = |log_c: f64| -> Result<f64> {
        let c = log_c.exp();
        let (mut loss, mut weight) = (0.0f64, 0.0f64);
        for (f, state) in starts.iter_mut().enumerate() {
            // the fold's own operator: held-out frames cost nothing in its solve
            let keep: Vec<usize> = (0..system.weights.len())
                .filter(|k| !held_out(f).any(|h| h == *k))
                .collect();
            let operator = system.operator.subset(&keep)?;
            let frames: Vec<Image> = keep.iter().map(|&k| system.frames[k].clone()).collect();
            let weights: Vec<_> = keep.iter().map(|&k| system.weights[k].clone()).collect();
            let fold = System {
                operator: &operator,
                frames: &frames,
                weights: &weights,
            };
            let weights = Weights::Auto { btv: c, smoothness };
            let start = match state.take() {
                Some((x, reference)) => Start::Warm(x, reference),
                None => Start::Cold,
            };
            let (x, _, reference) = solve(&fold, pilot, start, sigma, weights, config)?;
            for k in held_out(f) {
                let predicted = system.operator.forward_frame(k, x.view())?;
                Zip::from(&predicted)
                    .and(&system.frames[k])
                    .and(&system.weights[k])
                    .for_each(|p, y, w| {
                        loss += (*w * penalty.value(p - y)) as f64;
                        weight += *w as f64;
                    });
            }
            *state = Some((x, reference));
        }
        Ok(if weight > 0.0 && loss.is_finite() {
            loss / weight
        } else {
            f64::INFINITY
        })
    };
    let (lo, hi) = (cv.range.0.ln(), cv.range.1.ln());
    let step = cv.step.ln();
    let search = line_search_log(start.ln(), step, (lo, hi), cv.max_trials, &mut score)?;
    Ok((
        search.best.exp(),
        Some(CrossValidationReport {
            trials: search.trials,
            folds,
            score: search.score,
        }),
    ))
}

/// The result of [`line_search_log`].
struct LogSearch {
    /// Chosen abscissa (log `c_λ`).
    best: f64,
    /// Score of the best trial.
    score: f64,
    /// Evaluations made.
    trials: usize,
}

/// Minimises `f` over `t` in `range` on the grid `t0 + i step`: walks downhill from
/// `t0` until the score rises (at most `max_trials` evaluations), then refines the
/// best grid point by the vertex of the parabola through it and its two neighbours.
fn line_search_log(
    t0: f64,
    step: f64,
    (lo, hi): (f64, f64),
    max_trials: usize,
    f: &mut dyn FnMut(f64) -> Result<f64>,
) -> Result<LogSearch> {
    let mut tried: Vec<(f64, f64)> = Vec::new();
    let mut eval = |t: f64, tried: &mut Vec<(f64, f64)>| -> Result<f64> {
        let v = f(t)?;
        tried.push((t, v));
        Ok(v)
    };
    let inside = |t: f64| t >= lo - 1e-9 && t <= hi + 1e-9;
    let f0 = eval(t0, &mut tried)?;
    let mut best = (t0, f0);
    // the first direction that improves: up, then down
    let mut direction = 0.0;
    for dir in [1.0, -1.0] {
        let t = t0 + dir * step;
        if !inside(t) || tried.len() >= max_trials {
            continue;
        }
        let v = eval(t, &mut tried)?;
        if v < best.1 {
            best = (t, v);
            direction = dir;
            break;
        }
    }
    if direction != 0.0 {
        loop {
            let t = best.0 + direction * step;
            if !inside(t) || tried.len() >= max_trials {
                break;
            }
            let v = eval(t, &mut tried)?;
            if v < best.1 {
                best = (t, v);
            } else {
                break;
            }
        }
    }
    let trials = tried.len();
    let near = |t: f64| {
        tried
            .iter()
            .find(|(u, _)| (u - t).abs() < 1e-6 * step)
            .map(|&(_, v)| v)
    };
    let mut t_best = best.0;
    if let (Some(below), Some(above)) = (near(best.0 - step), near(best.0 + step)) {
        let curvature = below - 2.0 * best.1 + above;
        if curvature > 0.0 && curvature.is_finite() {
            let offset = 0.5 * step * (below - above) / curvature;
            t_best += offset.clamp(-0.5 * step, 0.5 * step);
        }
    }
    Ok(LogSearch {
        best: t_best.clamp(lo, hi),
        score: best.1,
        trials,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(t0: f64, f: impl Fn(f64) -> f64, range: (f64, f64), max_trials: usize) -> LogSearch {
        let mut g = |t: f64| Ok(f(t));
        line_search_log(t0, 1.0, range, max_trials, &mut g).unwrap()
    }

    #[test]
    fn log_search_finds_the_vertex_of_a_parabola() {
        // the parabola through three grid points is exact for a quadratic
        for centre in [0.3, -0.4, 2.6, -3.2] {
            let s = run(0.0, |t| (t - centre) * (t - centre) + 1.0, (-10.0, 10.0), 10);
            assert!((s.best - centre).abs() < 1e-9, "{centre}: {}", s.best);
            assert!(s.trials >= 3 && s.trials <= 7, "{}", s.trials);
        }
    }

    #[test]
    fn log_search_respects_its_budget_and_range() {
        // still descending when the budget runs out: the best trial, unrefined
        let s = run(0.0, |t| -t, (-10.0, 10.0), 4);
        assert_eq!(s.trials, 4);
        assert!((s.best - 3.0).abs() < 1e-12);
        // the minimum lies beyond the range: stop at its end
        let s = run(0.0, |t| (t - 5.0).powi(2), (-1.0, 2.0), 10);
        assert!((s.best - 2.0).abs() < 1e-12, "{}", s.best);
        // a failed evaluation (infinite score) is never chosen
        let s = run(
            0.0,
            |t| if t > 0.5 { f64::INFINITY } else { (t + 1.2).powi(2) },
            (-5.0, 5.0),
            10,
        );
        assert!((s.best + 1.2).abs() < 1e-9, "{}", s.best);
    }
}
