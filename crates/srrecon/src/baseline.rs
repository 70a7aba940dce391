//! The baseline of every SR table: bicubic interpolation of the reference frame onto
//! the HR grid (DESIGN.md's resampling convention).

use imaging::Image;
use imaging::resample::resize;
use imaging::warp::Interpolation;
use ndarray::ArrayView2;

use crate::error::Result;
use crate::frames::{check_image, hr_dim};

/// Bicubic (Keys, `a = -0.5`; [`imaging::resample::resize`]) up-scaling of `reference` by `scale`:
/// HR pixel centre `X` samples the reference at `(X + 0.5) / S - 0.5`.
pub fn bicubic(reference: ArrayView2<'_, f32>, scale: f64) -> Result<Image> {
    check_image(reference, "reference frame", 0)?;
    hr_dim(reference.dim(), scale)?;
    Ok(resize(reference, scale, Interpolation::Bicubic)?)
}
