//! The classical single-image baselines: bicubic interpolation and iterative
//! back-projection.

use imaging::Image;
use imaging::resample::{Psf, decimate, resize, scaled_dim};
use imaging::warp::Interpolation;
use ndarray::ArrayView2;

use super::SingleImageSr;
use super::error::{Error, Result};

fn check_scale(scale: f64) -> Result<()> {
    if !scale.is_finite() || scale <= 1.0 {
        return Err(Error::InvalidParameter {
            name: "scale",
            value: scale,
            reason: "must be finite and > 1",
        });
    }
    Ok(())
}

/// Bicubic (Keys, `a = −0.5`) up-scaling on the DESIGN.md grid.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Bicubic;

impl SingleImageSr for Bicubic {
    fn name(&self) -> &'static str {
        "bicubic"
    }

    fn super_resolve(&self, lr: ArrayView2<'_, f32>, scale: f64) -> Result<Image> {
        check_scale(scale)?;
        imaging::image::validate(lr, "low-resolution image")?;
        Ok(resize(lr, scale, Interpolation::Bicubic)?)
    }
}

/// Iterative back-projection (Irani & Peleg): start from bicubic, then repeat
/// `x ← x + λ · U(y − D B x)` where `D B` simulates the camera (PSF, decimation) and `U` is
/// bicubic up-sampling of the residual. Eq 2.39 with a single frame and `U` for `Hᵀ`.
#[derive(Debug, Clone, PartialEq)]
pub struct BackProjection {
    /// PSF assumed for the camera, HR pixels.
    pub psf: Psf,
    /// Number of correction steps.
    pub iterations: usize,
    /// Step λ (dimensionless, 0 < λ ≤ 2).
    pub step: f32,
}

impl Default for BackProjection {
    fn default() -> Self {
        Self {
            psf: Psf::Gaussian { sigma: 1.0 },
            iterations: 20,
            step: 1.0,
        }
    }
}

impl SingleImageSr for BackProjection {
    fn name(&self) -> &'static str {
        "back-projection"
    }

    fn super_resolve(&self, lr: ArrayView2<'_, f32>, scale: f64) -> Result<Image> {
        check_scale(scale)?;
        if !self.step.is_finite() || self.step <= 0.0 || self.step > 2.0 {
            return Err(Error::InvalidParameter {
                name: "step",
                value: f64::from(self.step),
                reason: "must be in (0, 2]",
            });
        }
        imaging::image::validate(lr, "low-resolution image")?;
        let mut x = resize(lr, scale, Interpolation::Bicubic)?;
        // The simulated LR image must land on the input's grid.
        if scaled_dim(x.dim(), 1.0 / scale)? != lr.dim() {
            return Err(Error::BadImage(
                "HR grid does not decimate back to the input size",
            ));
        }
        for _ in 0..self.iterations {
            let simulated = decimate(x.view(), scale, &self.psf)?;
            let residual = &lr - &simulated;
            let correction = resize(residual.view(), scale, Interpolation::Bicubic)?;
            x.zip_mut_with(&correction, |v, &c| *v += self.step * c);
        }
        Ok(x)
    }
}
