//! Blind estimate of the PSF width from the frames' power spectrum, for bursts whose
//! blur is not known.
//!
//! The imaging model needs the PSF, and the frames alone cannot pin it down: a burst
//! of a scene `x` blurred by `B` is explained equally well by a sharper `B` and a
//! softer scene (blur and motion commute), so cross-validation over the frames cannot
//! see a PSF that is too wide — the over-sharpened estimate it implies lives where
//! every frame's blur is nearly zero. What separates blur from scene is the scene's
//! statistics: natural images have power spectra close to a power law `A |f|^-β`
//! (β ≈ 2), while a Gaussian PSF multiplies the spectrum by `exp(-4π² σ² |f|²)`. The
//! estimator fits the frames' mean periodogram with
//!
//! ```text
//! P(ν) = Σ_{m,n ∈ {-1,0,1}} A |f_mn|^-β exp(-4π² σ² |f_mn|²) + σ_n²,
//!     f_mn = |ν + (m, n)| / S                      (cycles per HR pixel)
//! ```
//!
//! over LR frequencies `ν` (cycles per LR pixel) in a radial band, where the sum folds
//! in the aliases of decimation by `S` and `σ_n` is the frames' noise level
//! ([`crate::noise`]). The fit minimises the squared log-ratio of the radially binned
//! periodogram (Hann-windowed, averaged over frames) and the model, on a grid of `σ`
//! (HR pixels) and `β`, with `A` fitted per grid point.
//!
//! The fitted `σ` is the *total* blur between an ideally sharp scene and the frames:
//! the lens and sensor, but also any softness of the scene itself, which the data
//! cannot tell from the lens. Assuming too wide a PSF is far costlier than too narrow
//! a one — the reconstruction then sharpens the scene beyond what was imaged and
//! rings (on photographs blurred by σ = 0–0.5 HR px at ×2, a reconstruction with
//! σ = 1 came out 1.0–3.2x the error of bicubic interpolation, while one with σ = 0.2
//! on bursts blurred by σ = 2 stayed within 0.99–1.06x of it) — so the PSF used is a
//! fraction ([`BlindPsfConfig::deblur_fraction`], default 0.7) of the fitted width.
//! The fraction was chosen on three families of bursts, geometric-mean `eps_re` /
//! bicubic with true transforms:
//!
//! | fraction | photographs, OpenCV simulator (120) | ch 3.7.3 sets, σ 1 and 6 (6) | procedural scenes (48) |
//! |---:|---:|---:|---:|
//! | 0.5 | 0.702 (worst 1.35, 3 above bicubic) | 0.914 | 0.827 (6 above) |
//! | 0.6 | 0.696 (worst 1.92, 4 above) | 0.851 | 0.791 (8 above) |
//! | **0.7** | 0.700 (worst 2.50, 6 above) | 0.784 | 0.787 (10 above) |
//! | 0.8 | 0.711 (worst 2.92, 10 above) | 0.722 | 0.854 (12 above) |
//! | fixed σ 1 (no estimate) | 0.882 (worst 3.22, 26 above) | 0.856 | 1.001 (15 above) |
//! | true PSF | — | 0.678 | 0.662 (4 above) |
//!
//! (photographs: five crops of four photographs at ×2 and ×3, blur from none to σ 2
//! HR px or area averaging, noise σ 1 and 4, `xtask/studies/psf_photos.py --policies
//! auto:0.5,auto:0.6,auto,auto:0.8`; the sets: `xtask/studies/psf_thesis_sets.py
//! --policies ...`; procedural: `cargo run --release -p srrecon --example blind_psf
//! FRACTION`, ×2.) 0.7 has the lowest geometric mean over the three families. The
//! worst photograph case is one that is soft itself, imaged with no further blur: the
//! fit reads its softness as lens blur. When the blur is known, give it. (The table
//! predates the smooth-scene prior of [`crate::map::SmoothScenes`], which changes
//! only the procedural column, through its `texture` bursts: the `blind_psf` example
//! now gives 0.733 at 0.7 (4 above bicubic), 0.936 with σ 1, 0.621 with the true PSF;
//! the photographs and the ch 3.7.3 sets are unchanged.)
//!
//! # The sharpest tile
//!
//! The table's worst cases are scenes that are soft themselves: the whole-frame
//! spectrum cannot tell their softness from lens blur. But blur adds in quadrature —
//! the total blur a part of the frame shows is the lens's plus that part's own
//! softness — so the sharpest part of the frames bounds the lens's blur from above.
//! With [`BlindPsfConfig::tiles`] (on by default) the frames (the same centred crop)
//! are cut into a grid of about 4 x 4 tiles ([`TileBound`]: side the crop's over 4, at
//! least 32 LR pixels), each tile's periodogram averaged over the frames and fitted
//! with the burst's noise floor; tiles whose Laplacian is not well above the noise's
//! (flat sky fits any width) or whose spectrum the model does not fit (periodic
//! structure) are left out, and the fitted width is capped at [`TileBound::slack`]
//! (1.3) times the smallest tile width, since single-tile fits scatter and their
//! minimum is biased low. Where the tiles agree the cap lies above the whole-frame
//! fit and changes nothing (the ch 3.7.3 sets below); random-phase texture, whose
//! Laplacian the single-frame noise estimate reads as noise, has no qualifying tile.
//! Same families, same commands:
//!
//! | fraction, with the tile bound | photographs (120) | ch 3.7.3 sets (6) | procedural scenes (48) |
//! |---:|---:|---:|---:|
//! | 0.6 | 0.676 (worst 1.16, 2 above) | 0.851 | 0.727 (worst 0.98, 0 above) |
//! | **0.7** | 0.668 (worst 1.23, 3 above) | 0.784 | 0.711 (worst 1.26, 1 above) |
//! | 0.8 | 0.669 (worst 1.46, 4 above) | 0.722 | 0.763 (worst 1.73, 6 above) |
//! | 0.7 without the bound | 0.700 (worst 2.50, 6 above) | 0.784 | 0.733 (worst 1.50, 4 above) |
//!
//! With the CLI's registration instead of the true transforms
//! (`xtask/studies/psf_photos.py --register --policies auto`) the photographs go from
//! 0.768 (worst 2.51, 6 above bicubic) to 0.738 (worst 1.24, 2 above). The bound's
//! parameters are not sharp: minimum texture 2 or 4 instead of 3, tiles of at least
//! 48 pixels, fit RMS up to 0.8 or a slack of 1.15 each gave the photographs
//! 0.665–0.684, the procedural scenes 0.680–0.720 and the ch 3.7.3 sets 0.784–0.800
//! (scratch runs of an earlier draft, tiles from the corner). The cost is a spectrum
//! fit per tile: 33 instead of 25 ms for 8 frames of 128 x 96, about 108 ms either way
//! for 8 of 512 x 512 (`cargo bench -p srrecon -- blind_psf`).
//!
//! # JPEG frames
//!
//! The quantiser zeroes most of the finest coefficients, noise included, so the
//! high-pass noise estimate of decoded JPEG frames is far below the noise their
//! periodogram still shows where the quantiser kept coefficients; a floor capped by
//! it reads that noise as scene detail, and the fit comes out narrow (photograph
//! bursts at ×2, quality 90, noise σ 4, blur σ 2 HR px: total widths of 0–0.8 fitted
//! on the five crops, 1.0–1.95 now). For such
//! frames ([`NoiseConfig::jpeg`], or steps found in the pixels) the floor is searched
//! up to the noise of the kept coefficients
//! ([`crate::compression::surviving_noise_sigma`]), on a finer grid near it. On the
//! photographs study with JPEG frames (`psf_photos.py --jpeg 90 --policies auto`)
//! this, with the noise level of [`crate::compression`], took `eps_re` / bicubic from
//! 0.777 (17 bursts above bicubic) to 0.744 (4 above); table in [`crate::compression`].
//!
//! How far the estimate is from the best width: choosing per burst the best of the
//! study's policies (`--psf` 0.2, 0.5, 0.7, 1.0, 1.5 and auto; `xtask/studies/psf_photos.py`
//! without arguments, line "best policy per burst") would give the photographs 0.602
//! (worst 0.99) against the estimate's 0.668 (worst 1.23): the width is the largest
//! single lever on such bursts. The frames cannot supply that choice by their spectrum
//! alone (module docs above).

use imaging::Image;
use ndarray::ArrayView2;
use rayon::prelude::*;
use register::phasecorr::hann;
use rustfft::num_complex::Complex64;
use rustfft::{FftDirection, FftPlanner};

use crate::error::{Error, Result};
use crate::frames::check_image;
use crate::noise::{NoiseConfig, estimate_noise};
use crate::psf::Psf;

/// Variance of 8-bit quantisation, grey levels²: the periodogram cannot fall below it.
const QUANTISATION_VARIANCE: f64 = 1.0 / 12.0;
/// Noise floors tried when the noise level is estimated: fractions of the way from
/// the quantisation floor to the single-frame estimate's variance.
const FLOOR_FRACTIONS: [f64; 7] = [0.0, 1.0 / 32.0, 1.0 / 16.0, 1.0 / 8.0, 0.25, 0.5, 1.0];
/// [`FLOOR_FRACTIONS`] for JPEG frames, whose top is the noise read from the
/// coefficients the quantiser kept ([`crate::compression::surviving_noise_sigma`]):
/// finer steps near it, since the periodogram of such frames lies above that noise
/// where kept coefficients add their rounding error and below it where the quantiser
/// zeroed the finest ones, so the floor that fits lies between half of it and all.
const COMPRESSED_FLOOR_FRACTIONS: [f64; 11] = [
    0.0,
    1.0 / 32.0,
    1.0 / 16.0,
    1.0 / 8.0,
    0.25,
    0.375,
    0.5,
    0.625,
    0.75,
    0.875,
    1.0,
];
/// Smallest frame side the periodogram is taken of, LR pixels.
const MIN_SIDE: usize = 16;
/// Trial amplitudes of the coarse search per grid point, either side of the start.
const AMPLITUDE_STEPS: usize = 16;
/// Spacing of the coarse amplitude search, natural-log units.
const AMPLITUDE_SPACING: f64 = 0.25;
/// Ratio of the coarse grid's steps to the fine grid's in [`fit_spectrum`].
const COARSE_FACTOR: usize = 4;
/// Golden-section refinements of the amplitude.
const AMPLITUDE_REFINEMENTS: usize = 30;

/// Parameters of [`estimate_blur`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlindPsfConfig {
    /// Radial band of LR frequencies fitted, cycles per LR pixel (`0 < lo < hi <= 0.5`):
    /// below it the scene's large-scale layout, not its statistics, shapes the
    /// spectrum. Default (0.06, 0.5).
    pub band: (f64, f64),
    /// Radial bins of the band (>= 4). Default 24.
    pub bins: usize,
    /// Frequencies per bin at which the model is evaluated (>= 1). Default 64.
    pub samples_per_bin: usize,
    /// Each frame's periodogram is taken of a centred crop of at most this side, LR
    /// pixels (>= 16), so that the cost stays bounded on large frames. Default 512.
    pub max_side: usize,
    /// Largest PSF standard deviation tried, HR pixels (> 0). Default 3.
    pub sigma_max: f64,
    /// Grid step of the PSF standard deviation, HR pixels (> 0). Default 0.05.
    pub sigma_step: f64,
    /// Range of the spectral exponent `β` tried (0 <= lo < hi). Default (0.5, 4).
    pub exponent_range: (f64, f64),
    /// Grid step of `β` (> 0). Default 0.1.
    pub exponent_step: f64,
    /// Fraction of the fitted width the reconstruction's PSF gets, in [0, 1] (module
    /// docs). Default 0.7.
    pub deblur_fraction: f64,
    /// Bound of the fitted width by the sharpest textured tile (module docs); `None`
    /// leaves the whole-frame fit alone. Default `Some(TileBound::default())`.
    pub tiles: Option<TileBound>,
    /// How the noise level is estimated when [`estimate_blur`] is not given one. The
    /// spectrum fit's noise floor is searched below
    /// [`crate::noise::NoiseEstimate::white_sigma`]: the high-pass estimate, or for
    /// JPEG frames the noise of the coefficients the quantiser kept, which is what
    /// their periodogram shows (with a finer grid of floors near it). The tiles'
    /// texture test compares with the compression error at the high-pass noise level
    /// ([`crate::noise::NoiseEstimate::lower_sigma`]; [`NoiseConfig::jpeg`],
    /// [`NoiseConfig::detect_jpeg`]), so that block edges do not pass for sharp
    /// texture while the sharp tiles of soft scenes still count.
    /// Default [`NoiseConfig::default()`].
    pub noise: NoiseConfig,
}

/// Parameters of the sharpest-tile bound of [`estimate_blur`] (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TileBound {
    /// Tiles per side of the grid (>= 2): the tile side is the frame's crop side over
    /// this, so that the bound is a minimum over about `grid²` tiles whatever the
    /// frame size. Default 4.
    pub grid: usize,
    /// Smallest tile side, LR pixels (>= 16); fewer tiles a side on small frames, and
    /// no bound below two. Default 32.
    pub min_side: usize,
    /// A tile counts as textured when the RMS of its 4-neighbour Laplacian is at
    /// least this multiple of the noise's own (`sqrt(20) σ`; the given noise level or
    /// the single-frame estimate). Flat tiles (sky, walls) fit any width. Default 3.
    pub min_texture: f64,
    /// Tiles whose fit leaves an RMS log-ratio above this are left out (periodic
    /// structure, spectra far from a power law). Default 0.6.
    pub max_fit_rms: f64,
    /// The fitted width is at most this multiple of the sharpest tile's (>= 1): tile
    /// fits scatter, and their minimum is biased low. Default 1.3.
    pub slack: f64,
}

impl Default for TileBound {
    fn default() -> Self {
        Self {
            grid: 4,
            min_side: 32,
            min_texture: 3.0,
            max_fit_rms: 0.6,
            slack: 1.3,
        }
    }
}

impl Default for BlindPsfConfig {
    fn default() -> Self {
        Self {
            band: (0.06, 0.5),
            bins: 24,
            samples_per_bin: 64,
            max_side: 512,
            sigma_max: 3.0,
            sigma_step: 0.05,
            exponent_range: (0.5, 4.0),
            exponent_step: 0.1,
            deblur_fraction: 0.7,
            tiles: Some(TileBound::default()),
            noise: NoiseConfig::default(),
        }
    }
}

impl BlindPsfConfig {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value, reason| Err(Error::InvalidParameter { name, value, reason });
        let (lo, hi) = self.band;
        if !(lo.is_finite() && lo > 0.0) {
            return bad("band.0", lo, "must be finite and > 0");
        }
        if !(hi.is_finite() && hi > lo && hi <= 0.5) {
            return bad("band.1", hi, "must be above band.0 and <= 0.5");
        }
        if self.bins < 4 {
            return bad("bins", self.bins as f64, "must be >= 4");
        }
        if self.samples_per_bin == 0 {
            return bad("samples_per_bin", 0.0, "must be >= 1");
        }
        if self.max_side < MIN_SIDE {
            return bad("max_side", self.max_side as f64, "must be >= 16");
        }
        if !(self.sigma_max.is_finite() && self.sigma_max > 0.0) {
            return bad("sigma_max", self.sigma_max, "must be finite and > 0");
        }
        if !(self.sigma_step.is_finite() && self.sigma_step > 0.0 && self.sigma_step <= self.sigma_max) {
            return bad(
                "sigma_step",
                self.sigma_step,
                "must be finite, > 0 and <= sigma_max",
            );
        }
        let (b0, b1) = self.exponent_range;
        if !(b0.is_finite() && b0 >= 0.0) {
            return bad("exponent_range.0", b0, "must be finite and >= 0");
        }
        if !(b1.is_finite() && b1 > b0) {
            return bad(
                "exponent_range.1",
                b1,
                "must be finite and above exponent_range.0",
            );
        }
        if !(self.exponent_step.is_finite() && self.exponent_step > 0.0) {
            return bad("exponent_step", self.exponent_step, "must be finite and > 0");
        }
        if !(0.0..=1.0).contains(&self.deblur_fraction) {
            return bad("deblur_fraction", self.deblur_fraction, "must be in [0, 1]");
        }
        if let Some(t) = &self.tiles {
            if t.grid < 2 {
                return bad("tiles.grid", t.grid as f64, "must be >= 2");
            }
            if t.min_side < MIN_SIDE {
                return bad("tiles.min_side", t.min_side as f64, "must be >= 16");
            }
            if !(t.min_texture.is_finite() && t.min_texture >= 0.0) {
                return bad("tiles.min_texture", t.min_texture, "must be finite and >= 0");
            }
            if !(t.max_fit_rms.is_finite() && t.max_fit_rms > 0.0) {
                return bad("tiles.max_fit_rms", t.max_fit_rms, "must be finite and > 0");
            }
            if !(t.slack.is_finite() && t.slack >= 1.0) {
                return bad("tiles.slack", t.slack, "must be finite and >= 1");
            }
        }
        Ok(())
    }
}

/// What [`estimate_blur`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlurEstimate {
    /// Fitted total blur: standard deviation of the Gaussian PSF, HR pixels.
    pub total_sigma: f64,
    /// Fitted spectral exponent `β` of the scene.
    pub spectral_exponent: f64,
    /// Noise level of the spectrum's floor, grey levels: the given one, or the fitted
    /// floor (at most the single-frame estimate of [`crate::noise`]).
    pub noise_sigma: f64,
    /// RMS log-ratio of the binned periodogram and the fitted model (0: perfect fit;
    /// above about 0.5 the spectrum is far from the model and the width less certain).
    pub fit_rms: f64,
    /// Total blur fitted on the sharpest textured tile ([`BlindPsfConfig::tiles`]),
    /// HR pixels; `None` without the bound, on frames too small for it, or with no
    /// textured tile.
    pub sharpest_tile_sigma: Option<f64>,
    /// Standard deviation of the PSF for the reconstruction, HR pixels:
    /// `deblur_fraction x min(total_sigma, slack x sharpest_tile_sigma)`.
    pub psf_sigma: f64,
}

impl BlurEstimate {
    /// The PSF for the reconstruction, a Gaussian of [`BlurEstimate::psf_sigma`].
    pub fn psf(&self) -> Psf {
        Psf::Gaussian {
            sigma: self.psf_sigma,
        }
    }
}

/// Estimates the blur of a burst decimated by `scale` from the frames' power spectrum
/// (module docs). `noise_sigma` is the frames' noise level in grey levels, estimated
/// from them when `None`. Frames smaller than 16 x 16 pixels are left out; errors on no
/// frames, non-finite pixels, `scale <= 1`, no frame large enough, or a bad config.
///
/// ```
/// use imaging::forward::ForwardModel;
/// use imaging::resample::Psf;
/// use imaging::scenes::{Scene, render};
/// use srrecon::blind_psf::{BlindPsfConfig, estimate_blur};
///
/// // a burst of 4 frames at x2 through a Gaussian PSF of sigma 1.5 HR pixels
/// let scene = render(Scene::Foliage, (192, 192), 4).unwrap();
/// let model = ForwardModel { frames: 4, scale: 2.0, psf: Psf::Gaussian { sigma: 1.5 }, ..Default::default() };
/// let frames = model.simulate(scene.view()).unwrap().frames;
/// let refs: Vec<_> = frames.iter().collect();
/// let est = estimate_blur(&refs, 2.0, None, &BlindPsfConfig::default()).unwrap();
/// assert!((est.total_sigma - 1.5).abs() <= 0.3, "{est:?}");
/// // the reconstruction gets `deblur_fraction` (0.7) of it (the sharpest tile
/// // agrees with the whole frame here, so the bound leaves it)
/// assert!((est.psf_sigma - 0.7 * est.total_sigma).abs() < 1e-12);
/// ```
pub fn estimate_blur(
    frames: &[&Image],
    scale: f64,
    noise_sigma: Option<f64>,
    config: &BlindPsfConfig,
) -> Result<BlurEstimate> {
    config.validate()?;
    if frames.is_empty() {
        return Err(Error::NoFrames);
    }
    if !(scale.is_finite() && scale > 1.0) {
        return Err(Error::InvalidScale(scale));
    }
    // empty frames are left out below with the other too-small ones
    for (index, f) in frames.iter().enumerate().filter(|(_, f)| !f.is_empty()) {
        check_image(f.view(), "frame", index)?;
    }
    let usable: Vec<&Image> = frames
        .iter()
        .copied()
        .filter(|f| f.nrows() >= MIN_SIDE && f.ncols() >= MIN_SIDE)
        .collect();
    let Some(first) = usable.first() else {
        let side = frames.iter().map(|f| f.nrows().min(f.ncols())).max().unwrap_or(0);
        return Err(Error::InvalidParameter {
            name: "frame side",
            value: side as f64,
            reason: "blind PSF estimation needs frames of at least 16 x 16 pixels",
        });
    };
    let given = noise_sigma.is_some();
    let (noise_sigma, floors) = match noise_sigma {
        Some(s) if s.is_finite() && s >= 0.0 => (s, vec![noise_floor(s)]),
        Some(s) => {
            return Err(Error::InvalidParameter {
                name: "noise_sigma",
                value: s,
                reason: "must be finite and >= 0",
            });
        }
        None => {
            // the single-frame estimate reads fine aliased texture as noise, so it is
            // an upper bound: the floor is fitted below it (for JPEG frames below the
            // noise of the kept coefficients: the high-pass figure misses the noise
            // the quantiser zeroed at the finest frequencies, the periodogram not)
            let est = estimate_noise(&usable, &config.noise)?;
            let (q, top) = (noise_floor(0.0), noise_floor(est.white_sigma));
            let fractions: &[f64] = if est.white_sigma > est.high_pass_sigma {
                &COMPRESSED_FLOOR_FRACTIONS
            } else {
                &FLOOR_FRACTIONS
            };
            let floors = fractions.iter().map(|t| q + (top - q) * t).collect();
            (est.lower_sigma, floors)
        }
    };

    let crops: Vec<ArrayView2<'_, f32>> = usable.iter().map(|f| crop(f.view(), config.max_side)).collect();
    let (fit, fit_rms) =
        fit_views(&crops, scale, &floors, config).ok_or_else(|| Error::InvalidParameter {
            name: "frame side",
            value: first.nrows().min(first.ncols()) as f64,
            reason: "too few frequencies in the band for a blind PSF estimate",
        })?;
    // the texture test needs the noise level itself: the given one, or the
    // single-frame estimate (an upper bound, so the test errs towards fewer tiles;
    // for JPEG frames the compression error with the high-pass noise level, whose
    // block edges the tiles' Laplacian sees — the upper bound of the noise before
    // compression would leave out the sharp tiles of soft scenes)
    let texture_noise = noise_floor(noise_sigma).sqrt();
    let (sharpest_tile_sigma, bounded) = match &config.tiles {
        Some(t) => {
            let s = sharpest_tile(&crops, scale, fit.floor, texture_noise, t, config);
            (s, s.map_or(fit.sigma, |s| fit.sigma.min(t.slack * s)))
        }
        None => (None, fit.sigma),
    };
    Ok(BlurEstimate {
        total_sigma: fit.sigma,
        spectral_exponent: fit.exponent,
        noise_sigma: if given { noise_sigma } else { fit.floor.sqrt() },
        fit_rms,
        sharpest_tile_sigma,
        psf_sigma: config.deblur_fraction * bounded,
    })
}

/// Fits the spectrum model to the mean periodogram of `views` (all of the same size):
/// the fit and its RMS log-ratio per bin; `None` when fewer than four bins of the band
/// hold frequencies.
fn fit_views(
    views: &[ArrayView2<'_, f32>],
    scale: f64,
    floors: &[f64],
    config: &BlindPsfConfig,
) -> Option<(Fit, f64)> {
    let first = views.first()?;
    let spectra: Vec<(Vec<f64>, Vec<usize>)> = views
        .par_iter()
        .map(|f| binned_periodogram(f.view(), config))
        .collect();
    let mut power = vec![0.0; config.bins];
    let mut counts = vec![0usize; config.bins];
    for (sums, n) in &spectra {
        for b in 0..config.bins {
            power[b] += sums[b];
            counts[b] += n[b];
        }
    }
    let mut observed = Vec::with_capacity(config.bins);
    let model = AliasModel::new(first.dim(), scale, config);
    let mut samples = Vec::with_capacity(config.bins);
    for (b, s) in model.bins.into_iter().enumerate() {
        if counts[b] > 0 && !s.is_empty() {
            let p = power[b] / counts[b] as f64;
            if p > 0.0 {
                observed.push(p.ln());
                samples.push(s);
            }
        }
    }
    if observed.len() < 4 {
        return None;
    }
    let fit = fit_spectrum(&observed, &samples, floors, config);
    Some((fit, (fit.error / observed.len() as f64).sqrt()))
}

/// The smallest total blur fitted on a textured tile of the burst ([`TileBound`]):
/// the frames (same-size crops) cut into a centred grid of tiles, each tile's
/// periodogram averaged over the frames and fitted with the burst's noise floor.
/// `None` when the crops are too small for two tiles a side or no tile qualifies.
fn sharpest_tile(
    crops: &[ArrayView2<'_, f32>],
    scale: f64,
    floor: f64,
    noise: f64,
    tiles: &TileBound,
    config: &BlindPsfConfig,
) -> Option<f64> {
    let dim = crops.first()?.dim();
    let same: Vec<&ArrayView2<'_, f32>> = crops.iter().filter(|c| c.dim() == dim).collect();
    let layout = |n: usize| -> Option<(usize, usize, usize)> {
        let side = (n / tiles.grid).max(tiles.min_side);
        let count = (n / side).min(tiles.grid);
        (count >= 2).then_some((side, count, (n - count * side) / 2))
    };
    let ((sy, ny, oy), (sx, nx, ox)) = (layout(dim.0)?, layout(dim.1)?);
    let positions: Vec<(usize, usize)> = (0..ny)
        .flat_map(|i| (0..nx).map(move |j| (oy + i * sy, ox + j * sx)))
        .collect();
    // the noise alone gives a 4-neighbour Laplacian of RMS sqrt(20) noise
    let noise_laplacian = 20.0 * noise * noise;
    positions
        .par_iter()
        .filter_map(|&(y, x)| {
            let views: Vec<ArrayView2<'_, f32>> = same
                .iter()
                .map(|c| c.slice(ndarray::s![y..y + sy, x..x + sx]))
                .collect();
            let energy = views.iter().map(|v| laplacian_energy(*v)).sum::<f64>() / views.len() as f64;
            if energy < tiles.min_texture * tiles.min_texture * noise_laplacian {
                return None;
            }
            let (fit, rms) = fit_views(&views, scale, &[floor], config)?;
            (rms <= tiles.max_fit_rms).then_some(fit.sigma)
        })
        .reduce_with(f64::min)
}

/// Mean square of the 4-neighbour Laplacian over the interior of `v` (0 if it has
/// none).
fn laplacian_energy(v: ArrayView2<'_, f32>) -> f64 {
    let (h, w) = v.dim();
    if h < 3 || w < 3 {
        return 0.0;
    }
    let mut sum = 0.0;
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let l = 4.0 * v[[y, x]] - v[[y - 1, x]] - v[[y + 1, x]] - v[[y, x - 1]] - v[[y, x + 1]];
            sum += (l as f64) * (l as f64);
        }
    }
    sum / ((h - 2) * (w - 2)) as f64
}

/// A centred crop of at most `side` x `side`.
fn crop(f: ArrayView2<'_, f32>, side: usize) -> ArrayView2<'_, f32> {
    let (h, w) = f.dim();
    let (ch, cw) = (h.min(side), w.min(side));
    let (y0, x0) = ((h - ch) / 2, (w - cw) / 2);
    f.slice_move(ndarray::s![y0..y0 + ch, x0..x0 + cw])
}

/// Spectral floor of noise of standard deviation `sigma` in 8-bit frames.
fn noise_floor(sigma: f64) -> f64 {
    (sigma * sigma).max(QUANTISATION_VARIANCE)
}

/// Signed frequency of DFT index `k` of `n`, cycles per sample (numpy's `fftfreq`).
fn frequency(k: usize, n: usize) -> f64 {
    if k <= (n - 1) / 2 {
        k as f64 / n as f64
    } else {
        k as f64 / n as f64 - 1.0
    }
}

/// Radial bin of frequency `(fy, fx)`, if inside the band.
fn bin_of(fy: f64, fx: f64, config: &BlindPsfConfig) -> Option<usize> {
    let (lo, hi) = config.band;
    let r = fy.hypot(fx);
    (r >= lo && r < hi).then(|| (((r - lo) / (hi - lo) * config.bins as f64) as usize).min(config.bins - 1))
}

/// Sums of the Hann-windowed periodogram (normalised so that white noise of variance
/// `v` has expectation `v`) over each radial bin, and the bins' counts.
fn binned_periodogram(f: ArrayView2<'_, f32>, config: &BlindPsfConfig) -> (Vec<f64>, Vec<usize>) {
    let (h, w) = f.dim();
    let (wy, wx) = (hann(h), hann(w));
    let mean = f.iter().map(|&v| v as f64).sum::<f64>() / (h * w) as f64;
    let energy: f64 = wy.iter().map(|a| a * a).sum::<f64>() * wx.iter().map(|a| a * a).sum::<f64>();
    let mut buf: Vec<Complex64> = f
        .indexed_iter()
        .map(|((y, x), &v)| Complex64::new((v as f64 - mean) * wy[y] * wx[x], 0.0))
        .collect();
    fft2(&mut buf, (h, w), FftDirection::Forward);
    let mut sums = vec![0.0; config.bins];
    let mut counts = vec![0usize; config.bins];
    for (i, c) in buf.iter().enumerate() {
        if let Some(b) = bin_of(frequency(i / w, h), frequency(i % w, w), config) {
            sums[b] += c.norm_sqr() / energy;
            counts[b] += 1;
        }
    }
    (sums, counts)
}

/// In-place 2-D FFT of a row-major `h x w` buffer (rows, then columns).
fn fft2(buf: &mut [Complex64], (h, w): (usize, usize), direction: FftDirection) {
    let mut planner = FftPlanner::<f64>::new();
    let row_fft = planner.plan_fft(w, direction);
    for row in buf.chunks_exact_mut(w) {
        row_fft.process(row);
    }
    let col_fft = planner.plan_fft(h, direction);
    let mut col = vec![Complex64::new(0.0, 0.0); h];
    for x in 0..w {
        for (y, c) in col.iter_mut().enumerate() {
            *c = buf[y * w + x];
        }
        col_fft.process(&mut col);
        for (y, c) in col.iter().enumerate() {
            buf[y * w + x] = *c;
        }
    }
}

/// One alias of a model frequency: `ln f` and `4π² f²`, `f` in cycles per HR pixel.
#[derive(Debug, Clone, Copy)]
struct Alias {
    ln_f: f64,
    blur_rate: f64,
}

/// The frequencies at which the model spectrum is evaluated, per radial bin, each
/// with its nine aliases (`9 * samples` entries per bin).
struct AliasModel {
    bins: Vec<Vec<Alias>>,
}

impl AliasModel {
    fn new((h, w): (usize, usize), scale: f64, config: &BlindPsfConfig) -> Self {
        let mut members: Vec<Vec<(f64, f64)>> = vec![Vec::new(); config.bins];
        for y in 0..h {
            let fy = frequency(y, h);
            for x in 0..w {
                let fx = frequency(x, w);
                if let Some(b) = bin_of(fy, fx, config) {
                    members[b].push((fy, fx));
                }
            }
        }
        let four_pi2 = 4.0 * std::f64::consts::PI * std::f64::consts::PI;
        let bins = members
            .into_iter()
            .map(|m| {
                let stride = m.len().div_ceil(config.samples_per_bin).max(1);
                m.iter()
                    .step_by(stride)
                    .flat_map(|&(fy, fx)| {
                        (-1i32..=1).flat_map(move |dy| {
                            (-1i32..=1).map(move |dx| {
                                let f = (fy + dy as f64).hypot(fx + dx as f64) / scale;
                                Alias {
                                    ln_f: f.ln(),
                                    blur_rate: four_pi2 * f * f,
                                }
                            })
                        })
                    })
                    .collect()
            })
            .collect();
        Self { bins }
    }
}

/// The best grid point of the spectrum fit.
#[derive(Debug, Clone, Copy)]
struct Fit {
    sigma: f64,
    exponent: f64,
    floor: f64,
    error: f64,
}

/// Grid search over `(σ, β, floor)`, the amplitude fitted per point: first on a grid
/// [`COARSE_FACTOR`] times coarser, then on the full grid within one coarse step of
/// the coarse optimum (the error surface is smooth at the coarse scale, and the two
/// stages cost a twentieth of the full grid).
fn fit_spectrum(observed: &[f64], samples: &[Vec<Alias>], floors: &[f64], config: &BlindPsfConfig) -> Fit {
    let (b0, b1) = config.exponent_range;
    let sigmas = grid(0.0, config.sigma_max, config.sigma_step);
    let exponents = grid(b0, b1, config.exponent_step);
    let coarse = |v: &[f64]| -> Vec<f64> { v.iter().copied().step_by(COARSE_FACTOR).collect() };
    let first = search(observed, samples, floors, &coarse(&sigmas), &coarse(&exponents));
    let near = |v: &[f64], centre: f64, step: f64| -> Vec<f64> {
        let reach = step * COARSE_FACTOR as f64 * (1.0 + 1e-9);
        v.iter()
            .copied()
            .filter(|x| (x - centre).abs() <= reach)
            .collect()
    };
    let second = search(
        observed,
        samples,
        floors,
        &near(&sigmas, first.sigma, config.sigma_step),
        &near(&exponents, first.exponent, config.exponent_step),
    );
    if second.error <= first.error {
        second
    } else {
        first
    }
}

/// `lo, lo + step, ...` up to `hi`.
fn grid(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let n = ((hi - lo) / step + 1e-9).floor() as usize;
    (0..=n).map(|i| lo + i as f64 * step).collect()
}

/// The best point of the grid `sigmas x exponents x floors` (in parallel over `σ`).
fn search(
    observed: &[f64],
    samples: &[Vec<Alias>],
    floors: &[f64],
    sigmas: &[f64],
    exponents: &[f64],
) -> Fit {
    let worst = Fit {
        sigma: 0.0,
        exponent: exponents.first().copied().unwrap_or(0.0),
        floor: floors.first().copied().unwrap_or(QUANTISATION_VARIANCE),
        error: f64::INFINITY,
    };
    sigmas
        .par_iter()
        .map(|&sigma| {
            let s2 = sigma * sigma;
            let mut base = vec![0.0; samples.len()];
            let mut ratios = Vec::with_capacity(samples.len());
            let mut best = worst;
            for &exponent in exponents {
                for (b, s) in base.iter_mut().zip(samples) {
                    let sum: f64 = s
                        .iter()
                        .map(|a| (-exponent * a.ln_f - s2 * a.blur_rate).exp())
                        .sum();
                    *b = sum * 9.0 / s.len() as f64;
                }
                for &floor in floors {
                    let error = amplitude_fit_error(observed, &base, floor, &mut ratios);
                    if error < best.error {
                        best = Fit {
                            sigma,
                            exponent,
                            floor,
                            error,
                        };
                    }
                }
            }
            best
        })
        .reduce(|| worst, |a, b| if b.error < a.error { b } else { a })
}

/// Least squared log-ratio `Σ (ln P_i - ln(A b_i + floor))²` over the amplitude `A`:
/// a coarse search in `ln A` around the median ratio, refined by golden section.
/// `ratios` is scratch space (no allocation per call).
fn amplitude_fit_error(observed: &[f64], base: &[f64], floor: f64, ratios: &mut Vec<f64>) -> f64 {
    let error = |ln_a: f64| -> f64 {
        let a = ln_a.exp();
        observed
            .iter()
            .zip(base)
            .map(|(p, b)| {
                let d = p - (a * b + floor).ln();
                d * d
            })
            .sum()
    };
    ratios.clear();
    ratios.extend(
        observed
            .iter()
            .zip(base)
            .filter(|(_, b)| **b > 0.0)
            .map(|(p, b)| ((p.exp() - floor).max(1e-12 * p.exp()) / b).ln()),
    );
    if ratios.is_empty() {
        return error(0.0);
    }
    ratios.sort_by(f64::total_cmp);
    let start = ratios[ratios.len() / 2];
    let (mut best_t, mut best_e) = (start, error(start));
    for k in 1..=AMPLITUDE_STEPS {
        for t in [
            start - k as f64 * AMPLITUDE_SPACING,
            start + k as f64 * AMPLITUDE_SPACING,
        ] {
            let e = error(t);
            if e < best_e {
                (best_t, best_e) = (t, e);
            }
        }
    }
    let golden = 0.5 * (5f64.sqrt() - 1.0);
    let (mut lo, mut hi) = (best_t - AMPLITUDE_SPACING, best_t + AMPLITUDE_SPACING);
    for _ in 0..AMPLITUDE_REFINEMENTS {
        let (m1, m2) = (hi - golden * (hi - lo), lo + golden * (hi - lo));
        if error(m1) < error(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    best_e.min(error(0.5 * (lo + hi)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use imaging::forward::ForwardModel;
    use ndarray::Array2;

    /// A uniform number in [0, 1) from `state` (splitmix64; no dependency for tests).
    fn uniform(state: &mut u64) -> f64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / (u64::MAX as f64 + 1.0)
    }

    /// A random-phase image with power spectrum `|f|^-2` (natural-image statistics),
    /// mean 128 and standard deviation 30 grey levels.
    fn power_law_scene(n: usize, seed: u64) -> Image {
        let mut state = seed;
        let mut buf: Vec<Complex64> = (0..n * n)
            .map(|i| {
                let f = frequency(i / n, n).hypot(frequency(i % n, n));
                let amp = if f > 0.0 { 1.0 / f } else { 0.0 };
                let phase = uniform(&mut state) * std::f64::consts::TAU;
                Complex64::from_polar(amp, phase)
            })
            .collect();
        fft2(&mut buf, (n, n), FftDirection::Inverse);
        let re: Vec<f64> = buf.iter().map(|c| c.re).collect();
        let mean = re.iter().sum::<f64>() / re.len() as f64;
        let sd = (re.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / re.len() as f64).sqrt();
        Array2::from_shape_fn((n, n), |(y, x)| {
            (128.0 + 30.0 * (re[y * n + x] - mean) / sd) as f32
        })
    }

    fn burst(sigma: f64, scale: f64, noise_sigma: f64) -> Vec<Image> {
        let model = ForwardModel {
            frames: 6,
            scale,
            psf: if sigma > 0.0 {
                Psf::Gaussian { sigma }
            } else {
                Psf::None
            },
            noise_sigma,
            seed: 3,
            ..Default::default()
        };
        model.simulate(power_law_scene(384, 11).view()).unwrap().frames
    }

    #[test]
    fn the_blur_of_a_power_law_scene_is_recovered() {
        for (scale, noise) in [(2.0, 2.0), (1.8, 5.0)] {
            for sigma in [0.5, 1.0, 1.5] {
                let frames = burst(sigma, scale, noise);
                let refs: Vec<&Image> = frames.iter().collect();
                let est = estimate_blur(&refs, scale, None, &BlindPsfConfig::default()).unwrap();
                println!(
                    "x{scale} noise {noise} sigma {sigma}: fitted {:.2} (beta {:.1}, rms {:.3}, noise {:.2}, sharpest tile {:?})",
                    est.total_sigma,
                    est.spectral_exponent,
                    est.fit_rms,
                    est.noise_sigma,
                    est.sharpest_tile_sigma
                );
                assert!(
                    (est.total_sigma - sigma).abs() <= 0.2,
                    "x{scale} sigma {sigma}: {est:?}"
                );
                assert!((est.spectral_exponent - 2.0).abs() <= 0.5, "{est:?}");
                // a scene of the same statistics everywhere: the sharpest tile is
                // no sharper than the tiles' scatter, and the bound leaves the fit
                let bounded = est
                    .sharpest_tile_sigma
                    .map_or(est.total_sigma, |t| est.total_sigma.min(1.3 * t));
                assert!((est.psf_sigma - 0.7 * bounded).abs() < 1e-12, "{est:?}");
                assert!(est.psf_sigma >= 0.8 * 0.7 * est.total_sigma, "{est:?}");
            }
        }
    }

    /// JPEG frames: the quantiser zeroed the finest frequencies, noise included, so
    /// the high-pass noise level is far below what the periodogram shows of the
    /// noise, and a floor capped by it reads the noise that survived as scene detail
    /// (too narrow a blur). With the steps found in the pixels (the default) the floor
    /// is searched up to the noise of the kept coefficients. Measured (σ 1 at quality
    /// 95, 1.5 and 2 at 90 and 75, noise 4): aware 0.95, 1.30, 1.40, 1.70, 1.45; taken
    /// as uncompressed 0.95, 0.80, 1.10, 0.00, 0.85.
    #[test]
    fn the_blur_of_jpeg_frames_is_not_read_as_sharp_detail() {
        for (sigma, quality) in [(1.0, 95u8), (1.5, 90), (1.5, 75), (2.0, 90), (2.0, 75)] {
            let model = ForwardModel {
                frames: 6,
                scale: 2.0,
                psf: Psf::Gaussian { sigma },
                noise_sigma: 4.0,
                jpeg_quality: Some(quality),
                seed: 5,
                ..Default::default()
            };
            let frames = model.simulate(power_law_scene(384, 13).view()).unwrap().frames;
            let refs: Vec<&Image> = frames.iter().collect();
            let aware = estimate_blur(&refs, 2.0, None, &BlindPsfConfig::default()).unwrap();
            let unaware = BlindPsfConfig {
                noise: NoiseConfig {
                    detect_jpeg: None,
                    ..Default::default()
                },
                ..Default::default()
            };
            let plain = estimate_blur(&refs, 2.0, None, &unaware).unwrap();
            println!(
                "sigma {sigma} q{quality}: aware {:.2} (floor {:.2}), as uncompressed {:.2} (floor {:.2})",
                aware.total_sigma, aware.noise_sigma, plain.total_sigma, plain.noise_sigma
            );
            let error = aware.total_sigma - sigma;
            assert!((-0.6..=0.3).contains(&error), "σ {sigma} q{quality}: {aware:?}");
            // at quality 95 little is lost, and the two agree
            if quality < 95 {
                assert!(
                    plain.total_sigma < aware.total_sigma - 0.25,
                    "σ {sigma} q{quality}: {plain:?} vs {aware:?}"
                );
            }
        }
    }

    #[test]
    fn a_soft_scene_with_sharp_detail_is_not_deblurred_beyond_the_detail() {
        const DETAIL_CONTRAST: f32 = 0.25;
        // a scene of edges and texture softened by sigma 2 HR px except a low-contrast
        // sharp quarter, imaged without blur: the whole-frame fit reads the softness as lens blur, the
        // sharp quarter's tiles show that the lens has little
        let n = 384;
        let sharp = imaging::scenes::render(imaging::scenes::Scene::Mixed, (n, n), 5).unwrap();
        let soft = imaging::blur::gaussian_blur(sharp.view(), 2.0).unwrap();
        let scene = Array2::from_shape_fn((n, n), |(y, x)| {
            if y < n / 2 && x < n / 2 {
                128.0 + DETAIL_CONTRAST * (sharp[[y, x]] - 128.0)
            } else {
                soft[[y, x]]
            }
        });
        let model = ForwardModel {
            frames: 6,
            scale: 2.0,
            psf: Psf::None,
            noise_sigma: 1.0,
            seed: 3,
            ..Default::default()
        };
        let frames = model.simulate(scene.view()).unwrap().frames;
        let refs: Vec<&Image> = frames.iter().collect();
        let bounded = estimate_blur(&refs, 2.0, None, &BlindPsfConfig::default()).unwrap();
        let unbounded = BlindPsfConfig {
            tiles: None,
            ..BlindPsfConfig::default()
        };
        let whole = estimate_blur(&refs, 2.0, None, &unbounded).unwrap();
        println!("bounded {bounded:?}\nwhole frame {whole:?}");
        assert_eq!(whole.sharpest_tile_sigma, None);
        assert!((whole.psf_sigma - 0.7 * whole.total_sigma).abs() < 1e-12);
        assert_eq!(bounded.total_sigma, whole.total_sigma);
        let tile = bounded.sharpest_tile_sigma.unwrap();
        // the simulator's resampling adds about 0.35 HR px of blur of its own
        assert!(tile <= 0.6, "{bounded:?}");
        assert!(whole.total_sigma >= 1.5 * tile, "{whole:?}");
        assert!(bounded.psf_sigma <= 0.7 * 1.3 * tile + 1e-12, "{bounded:?}");
    }

    #[test]
    fn point_sampled_frames_get_a_narrow_psf() {
        let frames = burst(0.0, 2.0, 1.0);
        let refs: Vec<&Image> = frames.iter().collect();
        let est = estimate_blur(&refs, 2.0, Some(1.0), &BlindPsfConfig::default()).unwrap();
        println!("{est:?}");
        // the simulator's resampling adds about 0.35 HR px of blur of its own
        assert!(est.total_sigma <= 0.45, "{est:?}");
        assert_eq!(est.noise_sigma, 1.0);
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let cfg = BlindPsfConfig::default();
        let f = Image::from_elem((32, 32), 10.0);
        assert!(matches!(
            estimate_blur(&[], 2.0, None, &cfg),
            Err(Error::NoFrames)
        ));
        assert!(matches!(
            estimate_blur(&[&f], 1.0, None, &cfg),
            Err(Error::InvalidScale(_))
        ));
        let mut nan = f.clone();
        nan[[3, 5]] = f32::NAN;
        assert!(matches!(
            estimate_blur(&[&f, &nan], 2.0, None, &cfg),
            Err(Error::NonFinite {
                index: 1,
                x: 5,
                y: 3,
                ..
            })
        ));
        let tiny = Image::from_elem((8, 40), 10.0);
        assert!(matches!(
            estimate_blur(&[&tiny], 2.0, None, &cfg),
            Err(Error::InvalidParameter {
                name: "frame side",
                ..
            })
        ));
        assert!(matches!(
            estimate_blur(&[&f], 2.0, Some(-1.0), &cfg),
            Err(Error::InvalidParameter {
                name: "noise_sigma",
                ..
            })
        ));
        for bad in [
            BlindPsfConfig {
                band: (0.0, 0.5),
                ..cfg
            },
            BlindPsfConfig {
                band: (0.2, 0.6),
                ..cfg
            },
            BlindPsfConfig { bins: 3, ..cfg },
            BlindPsfConfig {
                samples_per_bin: 0,
                ..cfg
            },
            BlindPsfConfig { max_side: 8, ..cfg },
            BlindPsfConfig {
                sigma_max: f64::NAN,
                ..cfg
            },
            BlindPsfConfig {
                sigma_step: 0.0,
                ..cfg
            },
            BlindPsfConfig {
                exponent_range: (2.0, 1.0),
                ..cfg
            },
            BlindPsfConfig {
                exponent_step: -0.1,
                ..cfg
            },
            BlindPsfConfig {
                deblur_fraction: 1.5,
                ..cfg
            },
            BlindPsfConfig {
                tiles: Some(TileBound {
                    grid: 1,
                    ..TileBound::default()
                }),
                ..cfg
            },
            BlindPsfConfig {
                tiles: Some(TileBound {
                    min_side: 8,
                    ..TileBound::default()
                }),
                ..cfg
            },
            BlindPsfConfig {
                tiles: Some(TileBound {
                    min_texture: f64::NAN,
                    ..TileBound::default()
                }),
                ..cfg
            },
            BlindPsfConfig {
                tiles: Some(TileBound {
                    max_fit_rms: 0.0,
                    ..TileBound::default()
                }),
                ..cfg
            },
            BlindPsfConfig {
                tiles: Some(TileBound {
                    slack: 0.9,
                    ..TileBound::default()
                }),
                ..cfg
            },
        ] {
            assert!(
                matches!(bad.validate(), Err(Error::InvalidParameter { .. })),
                "{bad:?}"
            );
            assert!(estimate_blur(&[&f], 2.0, None, &bad).is_err());
        }
    }
}
