//! The parameters of local-phase registration and their defaults.

use crate::error::{Error, Result};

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
    /// Corner features matched by RANSAC ([`crate::ransac`], the model's own class) on
    /// the initialisation level: the last retry, for motions that defeat both
    /// spectra — a rotation with a shift large enough that the overlap changes the
    /// magnitude spectrum Fourier–Mellin reads the rotation from.
    Features,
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
    /// Initialisation tried when [`PhaseConfig::init`] finds no estimate (a weak peak
    /// or an implausible shift), before the identity (default
    /// [`Init::FourierMellin`]; `None`: straight to the identity). A translation
    /// correlation loses its peak when the views are turned or scaled by more than a
    /// few degrees or percent, where Fourier–Mellin still finds them; a start from
    /// the identity then failed or settled on a false fit, and the retries from the
    /// other initialisations took several times as long: on the `large` and `crop`
    /// sets of `cargo xtask tables` the fallback took the median phase registration
    /// from 636-657 to 83-88 ms and from 609 to 90 ms, every accuracy cell the same.
    pub init_fallback: Option<Init>,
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
    /// (default 0.15; the warped response is compared after dividing out the
    /// overlap's contrast ratio).
    pub min_amplitude: f64,
    /// Confidence (eq 3.5) below which a response is rejected (default 0.5), with the
    /// warped amplitude divided by the overlap's contrast ratio of the filter (module
    /// docs, *Illumination*).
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
    /// (default 0.9; measured at most one pyramid level down) gets a second opinion:
    /// [`register_phase`](super::register_phase) also runs from the other initialisations and keeps the fit
    /// under which the images correlate best; -1 disables. Correct fits, even under
    /// strong noise, varying blur, uneven light and JPEG, correlate above it (the
    /// registration tables of `cargo xtask tables` and the peer comparison of `cargo
    /// xtask peers` are unchanged by it); a false fit that the iterations settled on
    /// from a poor start (a rotation or scale beyond the translation correlation's
    /// reach) leaves the images largely unrelated. Rotated and scaled views of
    /// procedural scenes (`cargo run --release -p register --example false_fits`;
    /// similarity / affine model) give 15 / 12 silent wrong answers without it on
    /// 256 x 256 views, 25 / 45 on 96 x 96 views (one pyramid level, rotated by
    /// 8–17°) and 29 / 46 on those views imaged at a third of the resolution with blur
    /// and noise; with it, none. A threshold of 0.8, as before, did as well there but
    /// not on photographs' small frames, whose false fits align part of the frame and
    /// correlate better: an affine shear that halves a frame's rotation. On the x3
    /// bursts of `xtask/studies/psf_photos.py --register --rotation 20 --policies
    /// auto` (85 x 85 frames rotated by up to 20°), 0.8 left the bursts of one
    /// photograph with mean registration errors of 0.57–0.90 LR px; 0.9 brings them to
    /// 0.005–0.034, the frames the pipeline dropped over the 120 bursts from 28 to 8
    /// and the geometric-mean `eps_re` over bicubic's from 0.722 to 0.720.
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
    /// peak to `1 / init_upsample` pixel of the initialisation level; default 4). The
    /// iterations need the start only within their capture range of several pixels,
    /// so the standalone method's 1/100 px over up to 10 passes (several times the
    /// work) buys nothing here. With 1/4 px and no refinement pass instead of 1/10 px
    /// and one pass, every accuracy cell of `cargo xtask peers` (988 pairs) and of
    /// `cargo xtask tables --only registration` stayed the same, failures and wrong
    /// answers included, for about half the initialisation's work (one correlation
    /// instead of two, its peak's ±1.5 px neighbourhood sampled 13 x 13 instead of
    /// 31 x 31).
    pub init_upsample: usize,
    /// Bias-removing re-estimation passes of the coarse initialisation's phase
    /// correlation (default 0: the window's bias towards zero shift, a small fraction
    /// of a pixel, is far inside the iterations' capture range; the standalone method
    /// allows up to 10).
    pub init_refinements: usize,
    /// Smallest fraction of the reference that must map inside the moving image for
    /// a result to be accepted (default 0.3).
    pub min_overlap: f64,
    /// Periodic texture (autocorrelation repeat strength at or above this, see
    /// [`crate::periodicity`], in the reference or the moving image) is refused with
    /// [`Error::AmbiguousTexture`]: its registration is only determined modulo the
    /// period (default 0.8; 1.0 or more disables the check). Measured on a pyramid
    /// level of at most 256 pixels a side.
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
            init_fallback: Some(Init::FourierMellin),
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
            second_opinion_correlation: 0.9,
            illumination_sigma: 16.0,
            truncate: 3.0,
            sample_stride: 3,
            init_max_side: 256,
            max_periodicity: 0.8,
            init_min_peak: 0.1,
            init_upsample: 4,
            init_refinements: 0,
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
