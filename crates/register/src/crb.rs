//! Cramér–Rao lower bound on the translation error under additive white Gaussian noise.
//!
//! For `moving(x) = reference(x - t) + n₂`, `reference = I + n₁`, with independent
//! Gaussian noise of standard deviation `σ` in both images, the Fisher information of
//! the translation `t` is `F = (1 / (2σ²)) Σₓ ∇I(x) ∇I(x)ᵀ` (the factor 2 because both
//! images are noisy; 1 if the reference is noise free). Any unbiased estimator has
//! `Cov(t̂) ⪰ F⁻¹`; [`CrbBound::rms`] = `sqrt(trace F⁻¹)` bounds the RMS translation
//! error in pixels, comparable with `eps_ms` of a translation.
//!
//! Pass the noise-free image if available; on a noisy image the squared gradients are
//! inflated by the noise, and [`translation_crb`] subtracts that expected inflation
//! (`σ²/2` per component for central differences) when `debias` is set.

use ndarray::ArrayView2;

use crate::error::{Error, Result};
use crate::gradient::central_gradient;

/// The bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrbBound {
    /// `F⁻¹`, the smallest achievable covariance of `(tx, ty)`, pixels².
    pub covariance: [[f64; 2]; 2],
    /// `sqrt(trace F⁻¹)`: the smallest achievable RMS translation error, pixels.
    pub rms: f64,
}

/// The Cramér–Rao bound for the translation between `image` and a copy of it shifted
/// by a pure translation, both (if `both_noisy`) corrupted by white Gaussian noise of
/// standard deviation `sigma` (0..255 scale). `debias` removes the noise's expected
/// contribution to the squared gradients of a noisy `image`.
pub fn translation_crb(
    image: ArrayView2<'_, f32>,
    sigma: f64,
    both_noisy: bool,
    debias: bool,
) -> Result<CrbBound> {
    imaging::image::validate(image, "CRB image")?;
    if !(sigma.is_finite() && sigma > 0.0) {
        return Err(Error::InvalidParameter {
            name: "sigma",
            value: sigma,
            reason: "must be finite and > 0",
        });
    }
    let (rows, cols) = image.dim();
    if rows < 3 || cols < 3 {
        return Err(Error::TooSmall {
            rows,
            cols,
            min: 3,
            method: "crb",
        });
    }
    let (gx, gy) = central_gradient(image);
    let (mut sxx, mut sxy, mut syy) = (0.0f64, 0.0f64, 0.0f64);
    let mut n = 0usize;
    for y in 1..rows - 1 {
        for x in 1..cols - 1 {
            let (a, b) = (gx[[y, x]] as f64, gy[[y, x]] as f64);
            sxx += a * a;
            sxy += a * b;
            syy += b * b;
            n += 1;
        }
    }
    if debias {
        // var of (I[x+1] - I[x-1]) / 2 for white noise of variance σ²
        let inflation = 0.5 * sigma * sigma * n as f64;
        sxx = (sxx - inflation).max(0.0);
        syy = (syy - inflation).max(0.0);
    }
    let k = if both_noisy { 2.0 } else { 1.0 };
    let s2 = k * sigma * sigma;
    let (fxx, fxy, fyy) = (sxx / s2, sxy / s2, syy / s2);
    let det = fxx * fyy - fxy * fxy;
    if !(det.is_finite() && det > 0.0) {
        return Err(Error::TooLittleTexture {
            which: "reference",
            detail: "gradients do not constrain both translation components".into(),
        });
    }
    let cov = [[fyy / det, -fxy / det], [-fxy / det, fxx / det]];
    Ok(CrbBound {
        covariance: cov,
        rms: (cov[0][0] + cov[1][1]).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use imaging::image::Image;

    #[test]
    fn bound_of_a_ramp_in_both_directions() {
        // I = 2x + 3y: every interior gradient is (2, 3) -> F = n/(2σ²) [[4,6],[6,9]] is
        // singular (aperture problem) -> error; a cross-hatched pattern is not.
        let ramp = Image::from_shape_fn((20, 20), |(y, x)| 2.0 * x as f32 + 3.0 * y as f32);
        assert!(translation_crb(ramp.view(), 1.0, true, false).is_err());
        // I = 10 sin(x) + 10 sin(y): F diagonal with Σ (10 cos x · sin 1)² terms
        let img = Image::from_shape_fn((64, 64), |(y, x)| {
            10.0 * (x as f32).sin() + 10.0 * (y as f32).sin()
        });
        let b = translation_crb(img.view(), 2.0, true, false).unwrap();
        let (gx, _) = central_gradient(img.view());
        let sxx: f64 = (1..63)
            .flat_map(|y| (1..63).map(move |x| (y, x)))
            .map(|(y, x)| (gx[[y, x]] as f64).powi(2))
            .sum();
        let expect = 2.0 * 4.0 / sxx;
        assert!((b.covariance[0][0] - expect).abs() / expect < 0.05);
        assert!(b.rms > 0.0 && b.rms < 0.1);
    }

    #[test]
    fn bad_sigma_is_an_error() {
        let img = Image::zeros((8, 8));
        assert!(translation_crb(img.view(), 0.0, true, false).is_err());
        assert!(translation_crb(img.view(), 1.0, true, false).is_err());
    }
}
