//! Frequency bands and patch geometry of example-based SR (thesis 2.4.3, after Freeman).
//!
//! A low-resolution image `y` is interpolated to the high-resolution grid (`ỹ`); its
//! *mid-frequency* band `ỹ − G_σ * ỹ` (the low band removed, as it barely predicts the high
//! band) is what patches are matched on, and the *high-frequency* band `x − ỹ` is what is
//! predicted. Both are divided by the local contrast (RMS of the mid band over the feature
//! window, plus a small ε) so that one example serves all contrasts.

use imaging::Image;
use imaging::blur::gaussian_blur;
use ndarray::ArrayView2;

use super::error::Result;

/// `ỹ − G_σ * ỹ`: the interpolated image without its low frequencies.
pub(crate) fn mid_band(interpolated: ArrayView2<'_, f32>, low_cut_sigma: f64) -> Result<Image> {
    let low = gaussian_blur(interpolated, low_cut_sigma)?;
    Ok(&interpolated - &low)
}

/// Top-left corners of patches of `size` along an axis of `len` pixels, `step` apart; the
/// last one is moved to end exactly at the border so every pixel is covered.
pub(crate) fn positions(len: usize, size: usize, step: usize) -> Vec<usize> {
    if len < size || step == 0 {
        return Vec::new();
    }
    let last = len - size;
    let mut p: Vec<usize> = (0..=last).step_by(step).collect();
    if p.last() != Some(&last) {
        p.push(last);
    }
    p
}

/// Writes the contrast-normalised mid-band feature window of the patch at `(y0, x0)` into
/// `out` (`window²` values, row-major) and returns the contrast norm. The window of side
/// `window` is centred on the `patch`-sized patch; pixels beyond the border are clamped.
pub(crate) fn feature(
    mid: ArrayView2<'_, f32>,
    y0: usize,
    x0: usize,
    patch: usize,
    window: usize,
    epsilon: f32,
    out: &mut [f32],
) -> f32 {
    let (h, w) = mid.dim();
    let margin = (window - patch) / 2;
    let mut energy = 0.0f32;
    for dy in 0..window {
        let y = (y0 + dy).saturating_sub(margin).min(h - 1);
        for dx in 0..window {
            let x = (x0 + dx).saturating_sub(margin).min(w - 1);
            let v = mid[[y, x]];
            out[dy * window + dx] = v;
            energy += v * v;
        }
    }
    let norm = (energy / (window * window) as f32).sqrt() + epsilon;
    for v in out.iter_mut() {
        *v /= norm;
    }
    norm
}
