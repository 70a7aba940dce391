//! Local contrast normalisation (eq 5.3): every pixel to zero mean and unit variance
//! over a `w x w` window, so that high-pixels and low-pixels stand out alike in bright
//! and dark parts of the projection.
//!
//! ```text
//! P(i, j) = (I(i, j) - mu_w(i, j)) / max(sigma_w(i, j), sigma_min)
//! ```
//!
//! The window is clipped at the image border (its statistics are those of the pixels
//! inside); `sigma_min` keeps flat, unlit regions from being blown up to unit variance.

use imaging::Image;
use ndarray::{Array2, ArrayView2};

use crate::error::{Error, Result, positive, validate_image};

/// Parameters of [`normalize_contrast`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContrastConfig {
    /// Side `w` of the square window, pixels (odd values centre it; `>= 1`). Default 11:
    /// about two projector pixels at 4–6 camera pixels per projector pixel (ch 5.5).
    pub window: usize,
    /// Smallest standard deviation divided by, grey levels (0..255 scale). Default 2:
    /// above the noise of a flat unlit patch, far below a projected pixel's contrast.
    pub min_std: f64,
}

impl Default for ContrastConfig {
    fn default() -> Self {
        Self {
            window: 11,
            min_std: 2.0,
        }
    }
}

/// Summed-area table with a zero first row and column: `t[y][x]` is the sum over
/// `[0, y) x [0, x)`.
fn summed_area(img: ArrayView2<'_, f32>, square: bool) -> Array2<f64> {
    let (h, w) = img.dim();
    let mut t = Array2::<f64>::zeros((h + 1, w + 1));
    for y in 0..h {
        let mut row = 0.0;
        for x in 0..w {
            let v = img[[y, x]] as f64;
            row += if square { v * v } else { v };
            t[[y + 1, x + 1]] = t[[y, x + 1]] + row;
        }
    }
    t
}

/// Locally contrast-normalised image (eq 5.3). Errors: empty or non-finite image,
/// `window == 0`, `min_std <= 0`.
pub fn normalize_contrast(img: ArrayView2<'_, f32>, config: &ContrastConfig) -> Result<Image> {
    validate_image(img, "image")?;
    if config.window == 0 {
        return Err(Error::InvalidParameter {
            name: "window",
            value: 0.0,
            reason: "must be >= 1",
        });
    }
    positive("min_std", config.min_std)?;
    let (h, w) = img.dim();
    let sum = summed_area(img, false);
    let sq = summed_area(img, true);
    let r = config.window / 2;
    let box_sum = |t: &Array2<f64>, y0: usize, y1: usize, x0: usize, x1: usize| {
        t[[y1, x1]] - t[[y0, x1]] - t[[y1, x0]] + t[[y0, x0]]
    };
    Ok(Array2::from_shape_fn((h, w), |(y, x)| {
        let (y0, y1) = (y.saturating_sub(r), (y + config.window - r).min(h));
        let (x0, x1) = (x.saturating_sub(r), (x + config.window - r).min(w));
        let n = ((y1 - y0) * (x1 - x0)) as f64;
        let mean = box_sum(&sum, y0, y1, x0, x1) / n;
        let var = (box_sum(&sq, y0, y1, x0, x1) / n - mean * mean).max(0.0);
        ((img[[y, x]] as f64 - mean) / var.sqrt().max(config.min_std)) as f32
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equalises_contrast_of_bright_and_dark_halves() {
        // the same grating at contrast 10 and 100: normalised, both have unit spread
        let img = Array2::from_shape_fn((40, 80), |(y, x)| {
            let a = if x < 40 { 10.0 } else { 100.0 };
            120.0 + a * ((y as f32) * 1.2).cos()
        });
        let p = normalize_contrast(img.view(), &ContrastConfig::default()).unwrap();
        let spread = |x0: usize| {
            let v: Vec<f32> = (10..30).map(|y| p[[y, x0]]).collect();
            v.iter().fold(f32::MIN, |a, &b| a.max(b)) - v.iter().fold(f32::MAX, |a, &b| a.min(b))
        };
        let (dark, bright) = (spread(15), spread(60));
        assert!((dark - bright).abs() < 0.05 * bright, "{dark} vs {bright}");
        assert!(bright > 2.0);
    }

    #[test]
    fn flat_image_stays_zero_and_bad_input_is_an_error() {
        let flat = Array2::from_elem((9, 9), 50.0f32);
        let p = normalize_contrast(flat.view(), &ContrastConfig::default()).unwrap();
        assert!(p.iter().all(|v| v.abs() < 1e-6));
        let mut bad = flat.clone();
        bad[[2, 3]] = f32::NAN;
        assert!(matches!(
            normalize_contrast(bad.view(), &ContrastConfig::default()),
            Err(Error::NonFinite { x: 3, y: 2, .. })
        ));
        let cfg = ContrastConfig {
            window: 0,
            ..Default::default()
        };
        assert!(normalize_contrast(flat.view(), &cfg).is_err());
        assert!(normalize_contrast(Array2::<f32>::zeros((0, 3)).view(), &ContrastConfig::default()).is_err());
    }
}
