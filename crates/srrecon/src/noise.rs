//! The noise level of low-resolution frames, for choosing the regularisation of
//! [`crate::map`] automatically.
//!
//! # Estimator
//!
//! A robust version of Immerkær's estimator (1996, "Fast noise variance
//! estimation"): every interior pixel's response to the second-difference mask
//!
//! ```text
//! N = [1 -2 1; -2 4 -2; 1 -2 1] = [1 -2 1]ᵀ [1 -2 1],      ||N||₂ = 6
//! σ̂ = median |N * y| / (6 · Φ⁻¹(3/4)),     Φ⁻¹(3/4) = 0.6745
//! ```
//!
//! For white Gaussian noise of standard deviation `σ` the response is `N(0, 36 σ²)`;
//! image content contributes only through its fourth-order mixed derivative (the mask
//! cancels constants, ramps and separable curvature; its transfer function is
//! `16 sin²(π f_x) sin²(π f_y)`), and the median (Donoho & Johnstone's MAD idea)
//! ignores the minority of pixels on edges and fine texture. Responses of all frames
//! are pooled; windows with a pixel at or beyond the clipping levels are left out
//! (clipped noise is not Gaussian). The estimate includes 8-bit quantisation noise
//! (`1/√12` grey levels), which is part of the data's noise. Fine texture and aliasing
//! near the frames' Nyquist frequency make it err high (about 20 % at σ = 1 on the
//! thesis's synthetic scenes, 3 % at σ = 6); frames from real optics are blurred, so
//! their finest detail is mostly noise.
//!
//! # JPEG frames
//!
//! JPEG compression removes the high frequencies this estimator looks at, noise
//! included, so on decoded JPEG frames it finds far less than the frames' error
//! (on photograph bursts about a quarter of it at quality 75, 0.7 at quality 90;
//! [`crate::compression`], "Measured"). Given the files' luminance
//! quantisation table ([`NoiseConfig::jpeg`]), the estimate is the compression-aware
//! error level of [`crate::compression`] instead, built on the noise before
//! compression ([`NoiseEstimate::white_sigma`]: the larger of the high-pass estimate,
//! kept as [`NoiseEstimate::high_pass_sigma`], and the noise read from how often the
//! quantiser kept each coefficient, [`crate::compression::surviving_noise_sigma`]).
//! Without a table, frames that were compressed and then stored without loss (a PNG
//! made from a JPEG) are recognised by their DCT coefficients lying on the lattices
//! of the steps ([`NoiseConfig::detect_jpeg`], on by default), also when they were
//! cropped after decoding so that the blocks no longer start at their origin
//! ([`crate::compression::find_block_grid`]), and the steps found serve instead.

use imaging::Image;
use imaging::jpeg::QuantTable;

use crate::compression::{BlockGrid, Detection, KeptFractions, detect_quantization};
use crate::error::{Error, Result};
use crate::frames::check_image;

/// The L2 norm of the mask `[1 -2 1; -2 4 -2; 1 -2 1]` (sqrt 36).
const MASK_NORM: f64 = 6.0;
/// `Φ⁻¹(3/4)`: the median of `|N(0, 1)|`.
const MAD_TO_SIGMA: f64 = 0.674_489_750_196_081_7;

/// Parameters of [`estimate_noise`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseConfig {
    /// Windows with a pixel `<= clip_low` are left out (grey levels). Default 0, the
    /// black level of 8-bit data on the 0..255 scale.
    pub clip_low: f32,
    /// Windows with a pixel `>= clip_high` are left out (grey levels). Default 255.
    pub clip_high: f32,
    /// Fewer usable 3x3 windows than this is an error. Default 16.
    pub min_windows: usize,
    /// Luminance quantisation table of the JPEG files the frames were decoded from
    /// ([`imaging::io::load_jpeg_quantization`]; the coarsest one for frames from
    /// several files): the estimate then includes the compression error (module
    /// docs). Default `None`.
    pub jpeg: Option<QuantTable>,
    /// Without [`NoiseConfig::jpeg`], look for JPEG quantisation in the frames' pixels
    /// ([`detect_quantization`]: frames compressed, then stored without loss) and
    /// include the error of the steps found. Default `Some(Detection::default())`;
    /// `None`: frames taken as free of compression.
    pub detect_jpeg: Option<Detection>,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self {
            clip_low: 0.0,
            clip_high: 255.0,
            min_windows: 16,
            jpeg: None,
            detect_jpeg: Some(Detection::default()),
        }
    }
}

/// The result of [`estimate_noise`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseEstimate {
    /// Estimated standard deviation of the per-pixel noise, grey levels: the error of
    /// the frames against the scene, JPEG compression included when its table is given
    /// or its steps are found.
    pub sigma: f64,
    /// The same error with the noise before compression at its lower bound, the
    /// high-pass estimate (`sigma` takes [`NoiseEstimate::white_sigma`], an upper
    /// bound): the frames' error lies between the two. Equal to `sigma` for frames
    /// without JPEG compression.
    pub lower_sigma: f64,
    /// The high-pass (Immerkær) estimate alone: what the frames' finest detail shows.
    /// Equal to `sigma` for frames without JPEG compression.
    pub high_pass_sigma: f64,
    /// The noise before compression: for JPEG frames the larger of the high-pass
    /// estimate and the level read from the coefficients the quantiser kept
    /// ([`crate::compression::surviving_noise_sigma`]); `high_pass_sigma` otherwise.
    pub white_sigma: f64,
    /// Where the JPEG blocks lie: the origin for a file's table
    /// ([`NoiseConfig::jpeg`]), where the steps were found otherwise
    /// ([`crate::compression::DetectedSteps::grid`]); `None` for frames taken as free
    /// of compression.
    pub jpeg_grid: Option<BlockGrid>,
    /// Number of 3x3 windows (interior pixels) the estimate is based on.
    pub windows: usize,
}

/// Estimates the standard deviation of white noise common to `frames` (see the
/// [module docs](self)). Errors on no frames, empty or non-finite frames, or too few
/// usable windows.
pub fn estimate_noise(frames: &[&Image], config: &NoiseConfig) -> Result<NoiseEstimate> {
    if frames.is_empty() {
        return Err(Error::NoFrames);
    }
    let mut coeffs: Vec<f32> = Vec::new();
    for (k, f) in frames.iter().enumerate() {
        check_image(f.view(), "frame", k)?;
        let (h, w) = f.dim();
        for y in 1..h.saturating_sub(1) {
            for x in 1..w.saturating_sub(1) {
                let p = |dy: usize, dx: usize| f[[y + dy - 1, x + dx - 1]];
                let win = [
                    p(0, 0),
                    p(0, 1),
                    p(0, 2),
                    p(1, 0),
                    p(1, 1),
                    p(1, 2),
                    p(2, 0),
                    p(2, 1),
                    p(2, 2),
                ];
                if win.iter().any(|&v| v <= config.clip_low || v >= config.clip_high) {
                    continue;
                }
                let r = win[0] - 2.0 * win[1] + win[2] - 2.0 * win[3] + 4.0 * win[4] - 2.0 * win[5] + win[6]
                    - 2.0 * win[7]
                    + win[8];
                coeffs.push(r.abs());
            }
        }
    }
    let windows = coeffs.len();
    if windows < config.min_windows.max(1) {
        return Err(Error::InvalidParameter {
            name: "noise estimation windows",
            value: windows as f64,
            reason: "too few unclipped 3x3 windows to estimate the noise level",
        });
    }
    let integral = frames.iter().all(|f| f.iter().all(|v| v.fract() == 0.0));
    let high_pass_sigma = median(&mut coeffs, integral) / (MASK_NORM * MAD_TO_SIGMA);
    let table = match (config.jpeg, &config.detect_jpeg) {
        (Some(table), _) => Some((table, BlockGrid::default())),
        (None, Some(detection)) => {
            detect_quantization(frames, detection).map(|steps| (steps.table(), steps.grid))
        }
        (None, None) => None,
    };
    let fractions = table.and_then(|(t, grid)| KeptFractions::count_on_grid(frames, &t, grid));
    let white_sigma = fractions
        .as_ref()
        .and_then(KeptFractions::surviving_noise_sigma)
        .map_or(high_pass_sigma, |s| s.max(high_pass_sigma));
    let error = |white: f64| {
        fractions
            .as_ref()
            .and_then(|f| f.error_sigma(white))
            .map_or(high_pass_sigma, |s| s.max(high_pass_sigma))
    };
    Ok(NoiseEstimate {
        sigma: error(white_sigma),
        lower_sigma: error(high_pass_sigma),
        high_pass_sigma,
        white_sigma,
        jpeg_grid: fractions.as_ref().and(table.map(|(_, g)| g)),
        windows,
    })
}

/// The median of non-negative `values` (non-empty). With `integral` the values are
/// absolute values of integers (responses of whole-number pixels), and the median is
/// interpolated within its bin as for grouped data — `|r| = k` stands for
/// `[k - ½, k + ½)` (`[0, ½)` for 0) — so that 8-bit frames do not round the estimate
/// to steps of `1 / (6 · 0.6745) = 0.25` grey levels.
fn median(values: &mut [f32], integral: bool) -> f64 {
    let n = values.len();
    let mid = n / 2;
    let (_, m, _) = values.select_nth_unstable_by(mid, f32::total_cmp);
    let m = *m;
    if !integral {
        return m as f64;
    }
    let below = values.iter().filter(|&&v| v < m).count() as f64;
    let at = values.iter().filter(|&&v| v == m).count().max(1) as f64;
    let (lo, width) = if m == 0.0 {
        (0.0, 0.5)
    } else {
        (m as f64 - 0.5, 1.0)
    };
    lo + width * ((0.5 * n as f64 - below) / at).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_input() {
        assert!(matches!(
            estimate_noise(&[], &NoiseConfig::default()),
            Err(Error::NoFrames)
        ));
        let tiny = Image::from_elem((3, 3), 100.0);
        assert!(estimate_noise(&[&tiny], &NoiseConfig::default()).is_err());
        let mut nan = Image::from_elem((16, 16), 100.0);
        nan[[2, 3]] = f32::NAN;
        assert!(matches!(
            estimate_noise(&[&nan], &NoiseConfig::default()),
            Err(Error::NonFinite { .. })
        ));
        // all clipped
        let black = Image::zeros((16, 16));
        assert!(estimate_noise(&[&black], &NoiseConfig::default()).is_err());
    }

    #[test]
    fn grouped_median_of_whole_numbers() {
        // 10 values, 3 below 3 and five 3s filling [2.5, 3.5): 2.5 + (5 - 3) / 5
        let mut v = [3.0f32, 1.0, 3.0, 2.0, 0.0, 3.0, 4.0, 3.0, 3.0, 5.0];
        assert!((median(&mut v, true) - 2.9).abs() < 1e-9);
        let mut v = [1.0f32, 2.0, 7.0];
        assert_eq!(median(&mut v, false), 2.0);
    }

    #[test]
    fn a_noise_free_ramp_has_zero_noise() {
        let ramp = Image::from_shape_fn((20, 30), |(y, x)| 20.25 + 3.0 * x as f32 + 2.0 * y as f32);
        let e = estimate_noise(&[&ramp], &NoiseConfig::default()).unwrap();
        assert!(e.sigma < 1e-5 && e.windows == 18 * 28, "{e:?}");
    }
}
