//! Resampling between resolutions: sensor decimation (the operator `D_k B_k` of eq
//! 2.32 / 3.1) and interpolating resize.
//!
//! # Grid (DESIGN.md)
//!
//! An image of `W x H` pixels scaled by `S` has `round(S W) x round(S H)` pixels
//! ([`scaled_dim`]), and pixel centre `X` of the scaled image sits at
//!
//! ```text
//! x = (X + 0.5) / S - 0.5
//! ```
//!
//! of the original (pixel-centre coordinates, origin at the centre of the top-left
//! pixel), so the outer pixel edges `x = -0.5` coincide. Decimation by a factor `f`
//! is scaling by `S = 1/f`: low-resolution pixel centre `X` samples the
//! high-resolution position `(X + 0.5) f - 0.5`. For `f = 2`, LR pixel 0 covers HR
//! pixels 0 and 1 and its centre is at HR `x = 0.5`; for `f = 1.8`, LR centres sit at
//! HR `0.4, 2.2, 4.0, ...`. This is the map [`crate::geometry::Transform::resampling`]
//! (with `scale = 1/f`), and a transform in LR coordinates becomes one in HR
//! coordinates by [`crate::geometry::Transform::rescaled`] with `scale = f`.

use ndarray::ArrayView2;
use serde::{Deserialize, Serialize};

use crate::blur::{box_blur, gaussian_blur};
use crate::error::{Error, Result};
use crate::geometry::Transform;
use crate::image::{Image, validate};
use crate::warp::{Border, Interpolation, WarpOptions, warp};

/// Largest side accepted for a resampled image (pixels): far beyond any image this
/// project handles, and it keeps a bad scale from requesting an impossible allocation.
pub const MAX_SCALED_SIDE: usize = 1 << 20;

/// Border used when sampling: grid positions reach at most half a pixel past the last
/// pixel centre; replicating the edge pixel there matches the half-sample symmetric
/// border of the blur ([`crate::blur`]) to first order.
const SAMPLING_BORDER: Border = Border::Replicate;

/// The size `(rows, cols)` of an image of size `dim = (rows, cols)` scaled by `scale`:
/// `(round(scale H), round(scale W))`.
///
/// Errors: a zero dimension; `scale` not finite or `<= 0`; a scaled side that rounds
/// to 0 or exceeds [`MAX_SCALED_SIDE`].
///
/// ```
/// use imaging::resample::scaled_dim;
/// assert_eq!(scaled_dim((100, 50), 1.0 / 1.8).unwrap(), (56, 28));
/// assert_eq!(scaled_dim((96, 128), 2.2).unwrap(), (211, 282));
/// ```
pub fn scaled_dim(dim: (usize, usize), scale: f64) -> Result<(usize, usize)> {
    if dim.0 == 0 || dim.1 == 0 {
        return Err(Error::Empty { what: "image size" });
    }
    if !scale.is_finite() || scale <= 0.0 {
        return Err(Error::InvalidParameter {
            name: "scale",
            value: scale,
            reason: "must be finite and > 0",
        });
    }
    let side = |n: usize| -> Result<usize> {
        let s = (scale * n as f64).round();
        if s < 1.0 {
            return Err(Error::InvalidParameter {
                name: "scale",
                value: scale,
                reason: "the scaled image would have no pixels",
            });
        }
        if s > MAX_SCALED_SIDE as f64 {
            return Err(Error::InvalidParameter {
                name: "scale",
                value: scale,
                reason: "the scaled image would exceed imaging::resample::MAX_SCALED_SIDE",
            });
        }
        Ok(s as usize)
    };
    Ok((side(dim.0)?, side(dim.1)?))
}

/// The point spread function applied before sampling, in **high-resolution pixels**.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "kind")]
pub enum Psf {
    /// No blur: ideal point sampling (aliases unless the image is already smooth).
    #[default]
    None,
    /// A Gaussian of standard deviation `sigma` HR pixels ([`crate::blur::gaussian_blur`]).
    Gaussian {
        /// Standard deviation, HR pixels, `>= 0`.
        sigma: f64,
    },
    /// Area averaging over a square of `width` HR pixels ([`crate::blur::box_blur`]);
    /// `width` = the decimation factor models an ideal sensor with 100 % fill factor.
    Box {
        /// Side of the averaging square, HR pixels, `> 0`.
        width: f64,
    },
}

impl Psf {
    /// Checks the parameter without touching an image.
    pub fn validate(&self) -> Result<()> {
        match *self {
            Psf::None => Ok(()),
            Psf::Gaussian { sigma } => crate::blur::gaussian_kernel(sigma).map(|_| ()),
            Psf::Box { width } => crate::blur::box_kernel(width).map(|_| ()),
        }
    }

    /// Blurs `img` by this PSF (a copy for [`Psf::None`]).
    pub fn apply(&self, img: ArrayView2<'_, f32>) -> Result<Image> {
        match *self {
            Psf::None => {
                validate(img, "image")?;
                Ok(img.to_owned())
            }
            Psf::Gaussian { sigma } => gaussian_blur(img, sigma),
            Psf::Box { width } => box_blur(img, width),
        }
    }
}

/// Samples `img` on the grid of the image resampled by `scale` (see the
/// [module docs](self)), with no prefilter.
fn sample_grid(img: ArrayView2<'_, f32>, scale: f64, interp: Interpolation) -> Result<Image> {
    let out_dim = scaled_dim(img.dim(), scale)?;
    // out(X) = img(A^-1 X), A = the map original -> scaled coordinates
    let to_src = Transform::resampling(scale)?.inverse()?;
    let opts = WarpOptions {
        interpolation: interp,
        border: SAMPLING_BORDER,
        mask: false,
    };
    Ok(warp(img, &to_src, out_dim, &opts)?.image)
}

/// Decimation by `factor` (`> 0`, non-integer allowed) as a sensor does it: blur by
/// `psf` (HR pixels), then sample the blurred image with Keys bicubic interpolation at
/// the LR grid, LR pixel centre `X` at HR position `(X + 0.5) * factor - 0.5` (per
/// axis). Output size [`scaled_dim`]`(dim, 1 / factor)`.
///
/// The effective LR kernel is the PSF convolved with the interpolation kernel (the
/// blurred image is only known at HR pixel centres): e.g. factor 2 with [`Psf::None`]
/// and bilinear sampling ([`decimate_with`]) is exact 2x2 block averaging.
///
/// Errors: empty or non-finite image; `factor` not finite or `<= 0`; a bad PSF
/// parameter; an output with no pixels.
///
/// ```
/// use imaging::resample::{decimate, Psf};
/// let img = ndarray::Array2::from_shape_fn((90, 90), |(y, x)| (x + 2 * y) as f32);
/// let lr = decimate(img.view(), 1.8, &Psf::Box { width: 1.8 }).unwrap();
/// assert_eq!(lr.dim(), (50, 50));
/// // a linear ramp is kept exactly in the interior: LR (10, 10) sits at HR (18.4, 18.4)
/// assert!((lr[[10, 10]] - 3.0 * 18.4).abs() < 1e-3);
/// ```
pub fn decimate(img: ArrayView2<'_, f32>, factor: f64, psf: &Psf) -> Result<Image> {
    decimate_with(img, factor, psf, Interpolation::Bicubic)
}

/// [`decimate`] with a chosen interpolation for the sampling step.
pub fn decimate_with(
    img: ArrayView2<'_, f32>,
    factor: f64,
    psf: &Psf,
    interp: Interpolation,
) -> Result<Image> {
    if !factor.is_finite() || factor <= 0.0 {
        return Err(Error::InvalidParameter {
            name: "factor",
            value: factor,
            reason: "must be finite and > 0",
        });
    }
    psf.validate()?;
    validate(img, "image")?;
    // size first, so an impossible output fails before the blur is paid for
    scaled_dim(img.dim(), 1.0 / factor)?;
    let blurred = psf.apply(img)?;
    sample_grid(blurred.view(), 1.0 / factor, interp)
}

/// Resizes `img` by `scale` on the DESIGN.md grid: output `scaled_dim(dim, scale)`,
/// output pixel centre `X` reads the input at `(X + 0.5) / scale - 0.5` with `interp`
/// (e.g. bicubic: the up-scaling baseline of super-resolution). No anti-alias
/// prefilter: to shrink an image, [`decimate`] with a PSF.
///
/// Errors: empty or non-finite image; `scale` not finite or `<= 0`; an output with no
/// pixels or too many.
///
/// ```
/// use imaging::{resample::resize, warp::Interpolation};
/// let img = ndarray::Array2::from_shape_fn((10, 10), |(_, x)| 10.0 * x as f32);
/// let up = resize(img.view(), 2.0, Interpolation::Bilinear).unwrap();
/// assert_eq!(up.dim(), (20, 20));
/// // output x = 5 reads input x = 5.5 / 2 - 0.5 = 2.25
/// assert!((up[[3, 5]] - 22.5).abs() < 1e-4);
/// ```
pub fn resize(img: ArrayView2<'_, f32>, scale: f64, interp: Interpolation) -> Result<Image> {
    validate(img, "image")?;
    sample_grid(img, scale, interp)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texture(h: usize, w: usize) -> Image {
        Image::from_shape_fn((h, w), |(y, x)| {
            let mut v = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
            v ^= v >> 29;
            v = v.wrapping_mul(0xBF58_476D_1CE4_E5B9);
            v ^= v >> 32;
            (v % 256) as f32
        })
    }

    #[test]
    fn scaled_dim_rounds_and_rejects_bad_scales() {
        assert_eq!(scaled_dim((100, 50), 1.0 / 1.8).unwrap(), (56, 28));
        assert_eq!(scaled_dim((7, 9), 1.0).unwrap(), (7, 9));
        assert_eq!(scaled_dim((64, 64), 2.2).unwrap(), (141, 141));
        assert!(matches!(
            scaled_dim((10, 10), 0.0),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            scaled_dim((10, 10), -2.0),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            scaled_dim((10, 10), f64::NAN),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            scaled_dim((10, 10), 0.01),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            scaled_dim((10, 10), 1e12),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(scaled_dim((0, 10), 2.0), Err(Error::Empty { .. })));
    }

    #[test]
    fn decimation_preserves_mean_intensity() {
        // constant: exact for every PSF and factor
        let flat = Image::from_elem((61, 47), 77.0);
        for psf in [Psf::None, Psf::Gaussian { sigma: 1.1 }, Psf::Box { width: 2.2 }] {
            let lr = decimate(flat.view(), 2.2, &psf).unwrap();
            assert!(lr.iter().all(|v| (v - 77.0).abs() < 1e-3), "{psf:?}");
        }
        // white texture (mean 127.5, std 74), sensor box = factor: the LR mean is a
        // sample mean of ~20 000 correlated pixels of std ~40 (box 1.8), so its
        // expected deviation is ~0.3; 1.0 is more than three of those
        let t = texture(256, 256);
        let m_hr = t.mean().unwrap();
        for (factor, psf) in [
            (1.8, Psf::Box { width: 1.8 }),
            (2.2, Psf::Box { width: 2.2 }),
            (2.0, Psf::Gaussian { sigma: 1.0 }),
        ] {
            let lr = decimate(t.view(), factor, &psf).unwrap();
            let m_lr = lr.mean().unwrap();
            assert!((m_hr - m_lr).abs() < 1.0, "factor {factor}: {m_hr} vs {m_lr}");
        }
        // a smooth scene: the mean is kept far more tightly
        let s = Image::from_shape_fn((180, 200), |(y, x)| {
            120.0 + 50.0 * (0.11 * x as f32 + 0.07 * y as f32).sin() + 30.0 * (0.05 * y as f32).cos()
        });
        let lr = decimate(s.view(), 1.8, &Psf::Gaussian { sigma: 0.9 }).unwrap();
        assert!((s.mean().unwrap() - lr.mean().unwrap()).abs() < 0.3);
    }

    #[test]
    fn decimation_samples_the_documented_grid() {
        // a linear ramp survives Gaussian/box blur (symmetric kernels) and bicubic
        // sampling exactly, so LR pixel (X, Y) must read a x + b y + c at
        // x = (X + 0.5) f - 0.5
        let (a, b, c) = (0.7f32, -0.3f32, 100.0f32);
        let hr = Image::from_shape_fn((120, 140), |(y, x)| a * x as f32 + b * y as f32 + c);
        for &f in &[1.8, 2.0, 2.2, 3.0] {
            for psf in [Psf::None, Psf::Gaussian { sigma: 1.2 }, Psf::Box { width: f }] {
                let lr = decimate(hr.view(), f, &psf).unwrap();
                assert_eq!(lr.dim(), scaled_dim((120, 140), 1.0 / f).unwrap());
                let (h, w) = lr.dim();
                // interior: away from the reflected border by the blur radius
                for yy in 4..h - 4 {
                    for xx in 4..w - 4 {
                        let x = (xx as f64 + 0.5) * f - 0.5;
                        let y = (yy as f64 + 0.5) * f - 0.5;
                        let expect = f64::from(a) * x + f64::from(b) * y + f64::from(c);
                        let got = f64::from(lr[[yy, xx]]);
                        assert!(
                            (got - expect).abs() < 2e-3,
                            "f {f} {psf:?} at ({xx},{yy}): {got} vs {expect}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn bilinear_halving_is_block_averaging() {
        // factor 2, no PSF, bilinear: LR centre X sits at HR 2X + 0.5, midway between
        // four HR centres, so each LR pixel is the exact mean of its 2x2 block
        let t = texture(16, 18);
        let lr = decimate_with(t.view(), 2.0, &Psf::None, Interpolation::Bilinear).unwrap();
        assert_eq!(lr.dim(), (8, 9));
        for yy in 0..8 {
            for xx in 0..9 {
                let (y, x) = (2 * yy, 2 * xx);
                let block = 0.25 * (t[[y, x]] + t[[y, x + 1]] + t[[y + 1, x]] + t[[y + 1, x + 1]]);
                assert!((lr[[yy, xx]] - block).abs() < 1e-3);
            }
        }
    }

    #[test]
    fn resize_follows_convention_and_round_trips() {
        let ramp = Image::from_shape_fn((20, 30), |(y, x)| 2.0 * x as f32 + y as f32);
        let up = resize(ramp.view(), 2.2, Interpolation::Bicubic).unwrap();
        assert_eq!(up.dim(), (44, 66));
        for yy in 4..40 {
            for xx in 4..60 {
                let x = (xx as f64 + 0.5) / 2.2 - 0.5;
                let y = (yy as f64 + 0.5) / 2.2 - 0.5;
                assert!((f64::from(up[[yy, xx]]) - (2.0 * x + y)).abs() < 1e-3);
            }
        }
        // up then down by the same factor on a smooth image: near identity
        let s = Image::from_shape_fn((64, 64), |(y, x)| {
            128.0 + 60.0 * (0.2 * x as f32).sin() * (0.15 * y as f32).cos()
        });
        let back = decimate(
            resize(s.view(), 2.0, Interpolation::Bicubic).unwrap().view(),
            2.0,
            &Psf::None,
        )
        .unwrap();
        assert_eq!(back.dim(), s.dim());
        let mut worst = 0.0f32;
        for y in 4..60 {
            for x in 4..60 {
                worst = worst.max((back[[y, x]] - s[[y, x]]).abs());
            }
        }
        assert!(worst < 1.0, "round trip max error {worst}");
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let t = texture(20, 20);
        assert!(matches!(
            decimate(t.view(), 0.0, &Psf::None),
            Err(Error::InvalidParameter { name: "factor", .. })
        ));
        assert!(matches!(
            decimate(t.view(), -1.5, &Psf::None),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            decimate(t.view(), f64::NAN, &Psf::None),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            decimate(t.view(), 2.0, &Psf::Gaussian { sigma: -1.0 }),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            decimate(t.view(), 2.0, &Psf::Box { width: 0.0 }),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            decimate(t.view(), 100.0, &Psf::None),
            Err(Error::InvalidParameter { .. })
        ));
        let e = Image::zeros((0, 5));
        assert!(matches!(
            decimate(e.view(), 2.0, &Psf::None),
            Err(Error::Empty { .. })
        ));
        assert!(matches!(
            resize(e.view(), 2.0, Interpolation::Bicubic),
            Err(Error::Empty { .. })
        ));
        let mut n = t.clone();
        n[[1, 1]] = f32::INFINITY;
        assert!(matches!(
            resize(n.view(), 2.0, Interpolation::Bicubic),
            Err(Error::NonFinite { .. })
        ));
        assert!(matches!(
            resize(t.view(), 0.0, Interpolation::Bicubic),
            Err(Error::InvalidParameter { .. })
        ));
    }
}
