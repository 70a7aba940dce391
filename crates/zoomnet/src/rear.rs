//! The resolution rear of an image (Definition 2, section 4.3.4).
//!
//! For every patch of an image `I`, the resolution rear `r_i` is the largest
//! down-sampling `I` tolerates there: `I` is down-sampled by each factor of
//! `D_m = {d_1 < d_2 < ...}` (a sensor's area sampling), super-resolved back by the
//! single-image algorithm `A`, and compared with `I` patch by patch. `r_i` is the factor
//! just before the first one whose patch error exceeds `ε` (1 when even `d_1` fails).

use imaging::Image;
use imaging::resample::{Psf, decimate};
use ndarray::{Array2, ArrayView2};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use srrecon::single::{BackProjection, Bicubic, SingleImageSr};

use crate::error::{Error, Result};

/// The single-image super-resolution algorithm `A` of the training (Fig 4.3): "simple
/// feature enhancement" that a user applies after capturing at the right zoom.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Algorithm {
    /// Bicubic interpolation.
    Bicubic,
    /// Iterative back-projection with the down-sampling's own PSF (`srrecon`).
    BackProjection {
        /// Correction steps.
        iterations: usize,
    },
}

impl Default for Algorithm {
    fn default() -> Self {
        Algorithm::BackProjection { iterations: 10 }
    }
}

impl Algorithm {
    /// Up-scales `lr` by `factor` onto the DESIGN.md grid, for an image down-sampled by
    /// `psf`.
    pub fn upscale(&self, lr: ArrayView2<'_, f32>, factor: f64, psf: Psf) -> Result<Image> {
        Ok(match *self {
            Algorithm::Bicubic => Bicubic.super_resolve(lr, factor)?,
            Algorithm::BackProjection { iterations } => BackProjection {
                psf,
                iterations,
                ..BackProjection::default()
            }
            .super_resolve(lr, factor)?,
        })
    }
}

/// Parameters of the resolution rear. `Default`: factors 1.25 ... 8 every 0.25 (the
/// thesis down-samples "at various factors up to 8"), patch RMSE threshold 8 grey
/// levels, back-projection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RearConfig {
    /// Down-sampling factors `D_m`, increasing, each `> 1`.
    pub factors: Vec<f64>,
    /// Largest RMSE (grey levels 0..255) of a super-resolved patch against the
    /// original that still counts as recovered: `ε`.
    pub epsilon: f32,
    /// The super-resolution algorithm `A`.
    pub algorithm: Algorithm,
}

/// Spacing of the default factors and zooms (the thesis predicts zoom "at intervals of
/// 0.25").
pub const ZOOM_STEP: f64 = 0.25;

impl Default for RearConfig {
    fn default() -> Self {
        Self {
            factors: (1..=28).map(|k| 1.0 + ZOOM_STEP * k as f64).collect(),
            epsilon: 8.0,
            algorithm: Algorithm::default(),
        }
    }
}

impl RearConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.factors.is_empty() {
            return Err(Error::Empty { what: "rear factors" });
        }
        let mut last = 1.0;
        for &d in &self.factors {
            if !(d.is_finite() && d > last) {
                return Err(Error::InvalidParameter {
                    name: "rear factors",
                    value: d,
                    reason: "must increase from above 1",
                });
            }
            last = d;
        }
        crate::error::positive("epsilon", self.epsilon as f64)?;
        Ok(())
    }
}

/// The area-sampling PSF of a down-sampling by `factor` (a sensor of 100 % fill).
pub fn sensor_psf(factor: f64) -> Psf {
    Psf::Box { width: factor }
}

/// Down-samples `img` by `factor` as a camera at `1/factor` of the zoom would see it.
pub fn downsample(img: ArrayView2<'_, f32>, factor: f64) -> Result<Image> {
    Ok(decimate(img, factor, &sensor_psf(factor))?)
}

/// The resolution rear of `img` on its `patch`-pixel grid (ceil of the image over the
/// patch size), one value per patch: 1 or one of `cfg.factors`.
///
/// Errors: an invalid configuration or image, an image too small for the largest factor.
pub fn resolution_rear(img: ArrayView2<'_, f32>, patch: usize, cfg: &RearConfig) -> Result<Array2<f32>> {
    cfg.validate()?;
    imaging::image::validate(img, "image")?;
    let grid = crate::patch::PatchGrid::new(img.dim(), patch)?;
    // per factor, which patches the algorithm recovers within ε
    let recovered: Vec<Array2<bool>> = cfg
        .factors
        .par_iter()
        .map(|&d| {
            let lr = downsample(img, d)?;
            let up = cfg.algorithm.upscale(lr.view(), d, sensor_psf(d))?;
            Ok(patch_rmse(img, up.view(), grid).mapv(|e| e <= cfg.epsilon))
        })
        .collect::<Result<_>>()?;
    let mut rear = Array2::<f32>::ones((grid.rows, grid.cols));
    for ((r, c), v) in rear.indexed_iter_mut() {
        for (ok, &d) in recovered.iter().zip(&cfg.factors) {
            if !ok[[r, c]] {
                break;
            }
            *v = d as f32;
        }
    }
    Ok(rear)
}

/// RMSE of `b` against `a` per patch of `grid`, over the pixels both cover.
fn patch_rmse(a: ArrayView2<'_, f32>, b: ArrayView2<'_, f32>, grid: crate::patch::PatchGrid) -> Array2<f32> {
    let (h, w) = (a.nrows().min(b.nrows()), a.ncols().min(b.ncols()));
    let mut sum = Array2::<f64>::zeros((grid.rows, grid.cols));
    let mut n = Array2::<u32>::zeros((grid.rows, grid.cols));
    for y in 0..h {
        for x in 0..w {
            let cell = [y / grid.size, x / grid.size];
            sum[cell] += f64::from(a[[y, x]] - b[[y, x]]).powi(2);
            n[cell] += 1;
        }
    }
    Array2::from_shape_fn((grid.rows, grid.cols), |i| {
        if n[i] == 0 {
            // a patch past the common area (a one-pixel size difference): unmeasured,
            // counted as recovered so it does not cap its neighbours
            0.0
        } else {
            (sum[i] / f64::from(n[i])).sqrt() as f32
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_regions_tolerate_more_than_fine_texture() {
        // left half flat, right half a fine checkerboard
        let img = Array2::from_shape_fn((64, 64), |(y, x)| {
            if x < 32 {
                120.0
            } else if (x / 2 + y / 2) % 2 == 0 {
                40.0
            } else {
                210.0
            }
        });
        let rear = resolution_rear(img.view(), 8, &RearConfig::default()).unwrap();
        assert_eq!(rear.dim(), (8, 8));
        // away from the seam: flat survives every factor, the texture none
        assert_eq!(rear[[4, 0]], 8.0);
        assert_eq!(rear[[4, 7]], 1.0);
        assert!(
            resolution_rear(
                img.view(),
                8,
                &RearConfig {
                    factors: vec![],
                    ..RearConfig::default()
                }
            )
            .is_err()
        );
    }
}
