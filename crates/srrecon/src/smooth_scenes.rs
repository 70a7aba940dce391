//! When the smoothness prior of [`crate::map`] gains weight: scenes without edges.
//!
//! BTV's Laplacian-tailed prior describes scenes made of edges: most differences
//! small, a few large. Smooth fractal texture and shading (clouds, haze, the
//! `texture` and `sinusoids` scenes) have differences close to Gaussian, and there the
//! Gaussian smoothness term is the better model: with `c_μ` =
//! [`crate::map::AUTO_SMOOTHNESS`] such bursts came out near or worse than bicubic, and
//! no `c_λ` fixed it. The scene's tails are
//! measured by the excess kurtosis `κ = k₄ / k₂²` of the nearest differences of the
//! pilot with the pilot's noise removed: second and fourth cumulants of independent
//! sums add, and the noise's are measured on the bicubic interpolation of a white-noise
//! field of `σ̂` (at non-integer scales its variance varies with the sampling phase, so
//! its `k₄` is not zero). Gaussian differences have `κ = 0`, Laplacian ones 3; scenes of
//! edges more (the bicubic pilot lowers it: about 2.5–8 on the `mixed`, `text`,
//! `foliage` scenes; 0.4–0.9 on `texture`; on photographs 55 for a whole 1600 x 1200
//! one, 2.2–23 on 128-pixel crops, and 1.0 on a crop of the mandrill's fur). With
//! [`crate::map::MapConfig::smooth_scenes`] set, the smoothness constant becomes
//!
//! ```text
//! c_μ' = c_μ + c_G w,      w = w_κ w_ρ,
//! w_κ = clamp(1 - κ / κ₀, 0, 1) for κ >= 0,  clamp(1 + κ / κ₋, 0, 1) below,
//! w_ρ = clamp((ρ₁ - ρ_lo) / (ρ_hi - ρ_lo), 0, 1)
//! ```
//!
//! (`κ₀` = [`SmoothScenes::kurtosis`], `κ₋` = [`SmoothScenes::light_tails`]: bounded
//! differences, `κ < 0`, are periodic or binary structure such as a blurred
//! checkerboard, which BTV suits; `c_G` = [`SmoothScenes::smoothness`]; `w` = 0
//! when noise is nine tenths of the pilot's difference variance, where `κ` is not
//! measurable), with `ρ₁` the correlation of neighbouring first differences of the LR
//! frames (noise removed; [`SmoothScenes::correlation`]): near-Gaussian differences
//! with smooth shading (ρ₁ near 1) suit the smoothness term, near-Gaussian differences
//! of detail at every scale (fur, grass; ρ₁ near 0) do not.
//!
//! Measured by `examples/smooth_scenes.rs` on 42 bursts (the `cross_validation`
//! example's 24, six of `mixed` and `foliage` at x1.5, 12 of
//! `sinusoids` and `checkerboard`; true transforms and PSFs), geometric-mean ratio to
//! bicubic: `texture` 0.732 -> 0.568, `sinusoids` (`κ` 0.13–0.22) 0.750 -> 0.357, the
//! 30 others unchanged at 0.548 (`w` = 0 on each, the checkerboard's `κ` -0.5 to -0.9
//! included); `κ₀` 1 / 2 / 3 gave 0.582 / 0.566 / 0.566 on `texture` but 3 moved the
//! others from 0.548 to 0.557 (`smooth_scenes KAPPA0`). `ρ₁` is 0.66–0.79 on
//! `texture` and `sinusoids` (`w_ρ` = 1), 0.3–0.6 on the others. The ch 3.7.3 sets
//! (`buildings`, `κ` 4–5) and the 120 photograph bursts of
//! `xtask/studies/psf_photos.py` are unchanged (`w` = 0 on each); of 100 bursts of
//! 128-pixel crops of those photographs (`xtask/studies/smooth_scenes_photos.py`),
//! `w_κ` > 0 on two (the mandrill's fur, `κ` 1.0, where the share made the result
//! worse: 0.762 -> 0.851x bicubic) and `w` = 0 on all once `w_ρ` is applied (the
//! fur's `ρ₁` is 0.14–0.16).

use imaging::Image;
use imaging::noise::add_gaussian_noise;
use ndarray::{Array2, ArrayView2};

use crate::baseline::bicubic;
use crate::error::Result;
use crate::regularize::{difference_moments, second_difference_variance};

/// How the smoothness constant `c_μ` of [`crate::map::Weights::Auto`] grows on smooth
/// scenes whose differences are near Gaussian (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothScenes {
    /// `κ₀` (> 0): excess kurtosis of the scene's nearest differences at and above
    /// which nothing is added (Gaussian differences have 0, Laplacian ones 3). Default
    /// 1.5, half way.
    pub kurtosis: f64,
    /// `κ₋` (> 0): excess kurtosis below zero at and beyond which nothing is added
    /// either. Bounded differences (`κ < 0`: the ramps of a blurred checkerboard or
    /// grid, `κ` -0.5 to -0.9) are structure, not Gaussian texture, and BTV suits them;
    /// with the Gaussian share there the checkerboard bursts came out 0.33–0.52x
    /// bicubic -> 0.57–0.70x. Default 0.25 (about the spread of `κ` estimated on
    /// Gaussian texture).
    pub light_tails: f64,
    /// `(ρ_lo, ρ_hi)`, -1 < lo < hi < 1: the correlation of neighbouring LR differences
    /// (noise removed) over which the share ramps from nothing to full. Near-Gaussian
    /// differences come with smooth shading (fractal texture, waves: ρ 0.66–0.79) or
    /// with detail at every scale (fur, grass: a crop of the mandrill's fur, ρ
    /// 0.14–0.16, κ 1.0), which the smoothness term would blur away (that crop came out
    /// 0.851x bicubic with the share against 0.762x without). Default (0.4, 0.6).
    pub correlation: (f64, f64),
    /// `c_G` (>= 0): added to `c_μ` at the full share (`w` = 1: Gaussian differences
    /// of a smooth scene), in proportion to `w` below it. Default 0.2: on the `texture`
    /// bursts 0.1 and 0.3 gave 0.586 and 0.569 against 0.568 (module docs).
    pub smoothness: f64,
}

impl Default for SmoothScenes {
    fn default() -> Self {
        Self {
            kurtosis: 1.5,
            light_tails: 0.25,
            correlation: (0.4, 0.6),
            smoothness: 0.2,
        }
    }
}

/// Seed of the white-noise field whose interpolation stands for the pilot's noise in
/// [`gaussian_share`] (any fixed value: its statistics are means over the whole grid).
const PILOT_NOISE_SEED: u64 = 0x5eed;

/// Smallest share of the pilot's difference variance that must be the scene's for
/// [`gaussian_share`] to measure its kurtosis.
const MIN_SCENE_VARIANCE_SHARE: f64 = 0.1;

/// The share `w = w_κ w_ρ` of [`SmoothScenes::smoothness`] (module docs): `κ` is the
/// excess kurtosis of the nearest differences of `pilot` (the bicubic interpolation of
/// one frame at `scale`) less those of its noise, white of `sigma` before the
/// interpolation; `ρ₁` is measured on `frames`, the LR frames.
pub(crate) fn gaussian_share(
    pilot: ArrayView2<'_, f32>,
    frames: &[&Image],
    scale: f64,
    sigma: f64,
    config: &SmoothScenes,
) -> Result<f64> {
    let (h, w) = pilot.dim();
    let lr = (
        ((h as f64 / scale).round() as usize).max(2),
        ((w as f64 / scale).round() as usize).max(2),
    );
    let white = add_gaussian_noise(Array2::<f32>::zeros(lr).view(), sigma, PILOT_NOISE_SEED)?;
    let noise = bicubic(white.view(), scale)?;
    let (q, f) = difference_moments(pilot);
    let (q_noise, f_noise) = difference_moments(noise.view());
    let q_scene = q - q_noise;
    if q_scene.is_nan() || q_scene <= MIN_SCENE_VARIANCE_SHARE * q {
        return Ok(0.0);
    }
    // fourth cumulants of zero-mean differences, k4 = m4 - 3 m2²
    let k4 = (f - 3.0 * q * q) - (f_noise - 3.0 * q_noise * q_noise);
    let kurtosis = k4 / (q_scene * q_scene);
    let share = if kurtosis >= 0.0 {
        1.0 - kurtosis / config.kurtosis
    } else {
        1.0 + kurtosis / config.light_tails
    };
    // smooth at the sampling scale: neighbouring LR differences correlated
    let Some(rho) = difference_correlation(frames, sigma) else {
        return Ok(0.0);
    };
    let (lo, hi) = config.correlation;
    let smooth = ((rho - lo) / (hi - lo)).clamp(0.0, 1.0);
    Ok(share.clamp(0.0, 1.0) * smooth)
}

/// The correlation `ρ₁ = 1 - E[(Δ²y)²] / (2 E[(Δy)²])` of neighbouring first
/// differences along both axes, pooled over `frames`, with white noise of `sigma`
/// removed (it adds `2σ²` to `E[(Δy)²]` and `6σ²` to `E[(Δ²y)²]`); `None` when the
/// noise leaves no scene variance.
fn difference_correlation(frames: &[&Image], sigma: f64) -> Option<f64> {
    if frames.is_empty() {
        return None;
    }
    let (mut first, mut second) = (0.0, 0.0);
    for f in frames {
        first += difference_moments(f.view()).0;
        second += second_difference_variance(f.view());
    }
    let k = frames.len() as f64;
    let noise = sigma * sigma;
    let (first, second) = (first / k - 2.0 * noise, second / k - 6.0 * noise);
    (first > 0.0).then(|| 1.0 - second.max(0.0) / (2.0 * first))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A horizontal sinusoid of angular frequency `omega` (rad/px; 0: a constant) plus
    /// white noise.
    fn wave(dim: (usize, usize), omega: f32, sigma: f64, seed: u64) -> Image {
        let clean = Array2::from_shape_fn(dim, |(_, x)| 100.0 + 50.0 * (omega * x as f32).sin());
        add_gaussian_noise(clean.view(), sigma, seed).unwrap()
    }

    #[test]
    fn difference_correlation_of_a_sinusoid_is_cos_omega_with_the_noise_removed() {
        // Δ of sin(ωx) is a sinusoid of the same frequency: neighbouring ones
        // correlate by cos ω, whatever the noise once it is removed
        for (omega, sigma) in [(0.3f32, 0.0), (0.3, 3.0), (1.2, 2.0)] {
            let frames: Vec<Image> = (0..4).map(|k| wave((64, 96), omega, sigma, k)).collect();
            let refs: Vec<&Image> = frames.iter().collect();
            let rho = difference_correlation(&refs, sigma).unwrap();
            let want = (omega as f64).cos();
            assert!(
                (rho - want).abs() < 0.03,
                "omega {omega} sigma {sigma}: {rho} vs {want}"
            );
        }
    }

    #[test]
    fn difference_correlation_of_white_noise_is_minus_one_half() {
        // E[(Δ²n)²] = 6σ², E[(Δn)²] = 2σ²: ρ = 1 - 6 / 4
        let frames: Vec<Image> = (0..3).map(|k| wave((80, 80), 0.0, 5.0, k)).collect();
        let refs: Vec<&Image> = frames.iter().collect();
        let rho = difference_correlation(&refs, 0.0).unwrap();
        assert!((rho + 0.5).abs() < 0.03, "{rho}");
        // told the noise, nothing of the scene is left to measure
        assert!(difference_correlation(&refs, 5.5).is_none());
        assert!(difference_correlation(&[], 1.0).is_none());
    }

    #[test]
    fn noise_alone_gets_no_share_and_a_smooth_wave_the_full_one() {
        let frames: Vec<Image> = (0..4).map(|k| wave((48, 48), 0.0, 4.0, k)).collect();
        let refs: Vec<&Image> = frames.iter().collect();
        let pilot = bicubic(frames[0].view(), 2.0).unwrap();
        let share = gaussian_share(pilot.view(), &refs, 2.0, 4.0, &SmoothScenes::default()).unwrap();
        assert_eq!(share, 0.0);
        // a wave along x: the x differences are arcsine-distributed (m4 / m2² = 1.5),
        // the y differences zero, which pools to κ = 2 · 1.5 - 3 = 0; smooth, ρ = cos 0.3:
        // the full share
        let frames: Vec<Image> = (0..4).map(|k| wave((48, 48), 0.3, 1.0, k)).collect();
        let refs: Vec<&Image> = frames.iter().collect();
        let pilot = bicubic(frames[0].view(), 2.0).unwrap();
        let share = gaussian_share(pilot.view(), &refs, 2.0, 1.0, &SmoothScenes::default()).unwrap();
        assert!(share > 0.9, "{share}");
    }
}
