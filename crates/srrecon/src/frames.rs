//! Input validation for bursts of low-resolution frames and the HR grid size.

use imaging::Image;
use ndarray::ArrayView2;

use crate::error::{Error, Result};

/// Size (rows, cols) of the HR grid for a reference of `dim` pixels magnified by
/// `scale` (DESIGN.md: `round(S H) x round(S W)`). Errors unless `scale` is finite
/// and > 1.
pub fn hr_dim(dim: (usize, usize), scale: f64) -> Result<(usize, usize)> {
    if !(scale.is_finite() && scale > 1.0) {
        return Err(Error::InvalidScale(scale));
    }
    if dim.0 == 0 || dim.1 == 0 {
        return Err(Error::Empty {
            what: "reference frame",
        });
    }
    Ok(imaging::resample::scaled_dim(dim, scale)?)
}

/// Checks that an image is non-empty and finite; `index` names it in the error.
pub(crate) fn check_image(img: ArrayView2<'_, f32>, what: &'static str, index: usize) -> Result<()> {
    if img.is_empty() {
        return Err(Error::Empty { what });
    }
    for ((y, x), v) in img.indexed_iter() {
        if !v.is_finite() {
            return Err(Error::NonFinite { what, index, x, y });
        }
    }
    Ok(())
}

/// Checks a burst: at least one frame, the reference index in range, every frame
/// non-empty and finite. Frames may differ in size from the reference.
pub fn validate_frames(frames: &[Image], reference: usize) -> Result<()> {
    if frames.is_empty() {
        return Err(Error::NoFrames);
    }
    if reference >= frames.len() {
        return Err(Error::InvalidParameter {
            name: "reference index",
            value: reference as f64,
            reason: "must be less than the number of frames",
        });
    }
    for (k, f) in frames.iter().enumerate() {
        check_image(f.view(), "frame", k)?;
    }
    Ok(())
}
