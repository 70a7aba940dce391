//! Image quality and registration accuracy metrics.
//!
//! * [`rmse`]: `sqrt(mean((a - b)²))` on the 0..255 scale; the super-resolution
//!   reconstruction error `eps_re` of DESIGN.md.
//! * [`psnr`]: `20 log10(peak / rmse)` dB.
//! * [`ssim`]: the structural similarity index of Wang, Bovik, Sheikh and Simoncelli
//!   (IEEE TIP 2004) with their parameters ([`SsimParams::default`]): an 11x11 Gaussian
//!   window of σ = 1.5, `K1 = 0.01`, `K2 = 0.03`, `L = 255`, evaluated wherever the window
//!   fits inside the image ("valid" region) and averaged (mean SSIM). Per window
//!
//!   ```text
//!   SSIM = (2 μa μb + C1)(2 σab + C2) / ((μa² + μb² + C1)(σa² + σb² + C2)),
//!   C1 = (K1 L)², C2 = (K2 L)²
//!   ```
//!
//!   with Gaussian-weighted means, variances and covariance.
//! * [`mean_shift_error`]: the mean shift error `eps_ms` of thesis eq 3.19,
//!
//!   ```text
//!   eps_ms = (1/N) Σ_x || H_est x − H_true x ||
//!   ```
//!
//!   over the `N = W H` pixel centres `x = (col, row)` of the reference grid, after
//!   homogeneous division.
//! * [`correlation`]: the (Pearson) correlation coefficient of paired samples, for
//!   callers that choose the pairs themselves (an overlap, a strided grid).
//!
//! Sums are accumulated in `f64` in a fixed order, so every metric is bit-for-bit
//! reproducible whatever the thread count.
//!
//! ```
//! use imaging::metrics::{psnr, rmse};
//! # fn main() -> imaging::Result<()> {
//! let a = ndarray::Array2::<f32>::from_elem((4, 4), 10.0);
//! let b = a.mapv(|v| v + 2.0);
//! assert!((rmse(a.view(), b.view())? - 2.0).abs() < 1e-12);
//! let expected = 20.0 * (255.0f64 / 2.0).log10();
//! assert!((psnr(a.view(), b.view(), 255.0)? - expected).abs() < 1e-9);
//! # Ok(())
//! # }
//! ```

use ndarray::{Array2, ArrayView2, Axis, Zip};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::geometry::Transform;
use crate::image::{same_size, validate};

fn check_pair(a: ArrayView2<'_, f32>, b: ArrayView2<'_, f32>) -> Result<()> {
    validate(a, "first image")?;
    validate(b, "second image")?;
    same_size(a, b, "images compared by a metric")
}

/// Root-mean-square difference of two equally sized images (same units as the pixels,
/// the 0..255 scale for project images).
///
/// Errors: empty, non-finite or differently sized images.
pub fn rmse(a: ArrayView2<'_, f32>, b: ArrayView2<'_, f32>) -> Result<f64> {
    check_pair(a, b)?;
    let sum: f64 = a
        .outer_iter()
        .zip(b.outer_iter())
        .map(|(ra, rb)| {
            ra.iter()
                .zip(rb.iter())
                .map(|(&p, &q)| {
                    let d = f64::from(p) - f64::from(q);
                    d * d
                })
                .sum::<f64>()
        })
        .sum();
    Ok((sum / a.len() as f64).sqrt())
}

/// Peak signal-to-noise ratio `20 log10(peak / rmse)` in dB; `peak` is the largest
/// possible pixel value (255 for project images). Identical images give `+∞`.
///
/// Errors: as [`rmse`], and `peak` not finite and positive.
pub fn psnr(a: ArrayView2<'_, f32>, b: ArrayView2<'_, f32>, peak: f64) -> Result<f64> {
    if !(peak.is_finite() && peak > 0.0) {
        return Err(Error::InvalidParameter {
            name: "peak",
            value: peak,
            reason: "must be finite and > 0",
        });
    }
    let e = rmse(a, b)?;
    if e == 0.0 {
        return Ok(f64::INFINITY);
    }
    Ok(20.0 * (peak / e).log10())
}

/// Parameters of [`ssim_with`]. The default is the setting of Wang et al. (2004).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SsimParams {
    /// Standard deviation of the Gaussian window, pixels (default 1.5). The window has
    /// radius `ceil(3 σ)` (11x11 for the default).
    pub sigma: f64,
    /// Luminance stabiliser `K1` (default 0.01): `C1 = (K1 L)²`.
    pub k1: f64,
    /// Contrast stabiliser `K2` (default 0.03): `C2 = (K2 L)²`.
    pub k2: f64,
    /// Dynamic range `L` of the pixel values (default 255 for the 0..255 scale).
    pub dynamic_range: f64,
}

impl Default for SsimParams {
    fn default() -> Self {
        Self {
            sigma: 1.5,
            k1: 0.01,
            k2: 0.03,
            dynamic_range: 255.0,
        }
    }
}

impl SsimParams {
    fn check(&self) -> Result<()> {
        let positive = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidParameter {
                    name,
                    value: v,
                    reason: "must be finite and > 0",
                })
            }
        };
        positive("sigma", self.sigma)?;
        positive("k1", self.k1)?;
        positive("k2", self.k2)?;
        positive("dynamic_range", self.dynamic_range)?;
        // a window wider than any image is useless and its size would overflow
        if self.sigma > MAX_SSIM_SIGMA {
            return Err(Error::InvalidParameter {
                name: "sigma",
                value: self.sigma,
                reason: "SSIM window sigma must be at most 100 pixels",
            });
        }
        Ok(())
    }

    /// Window radius `ceil(3 σ)` in pixels.
    pub fn radius(&self) -> usize {
        (3.0 * self.sigma).ceil() as usize
    }

    /// The normalised 1-D Gaussian window (length `2 radius + 1`); the 2-D window is its
    /// outer product.
    fn window(&self) -> Vec<f64> {
        let r = self.radius() as f64;
        let two_var = 2.0 * self.sigma * self.sigma;
        let w: Vec<f64> = (0..=2 * self.radius())
            .map(|k| (-((k as f64 - r).powi(2)) / two_var).exp())
            .collect();
        let total: f64 = w.iter().sum();
        w.into_iter().map(|v| v / total).collect()
    }
}

/// Largest accepted SSIM window sigma (pixels).
const MAX_SSIM_SIGMA: f64 = 100.0;

/// Number of windowed moments SSIM needs: E[a], E[b], E[a²], E[b²], E[ab].
const MOMENTS: usize = 5;

/// Mean SSIM of two equally sized images with the parameters of Wang et al. (2004)
/// ([`SsimParams::default`]). 1 for identical images, lower as they differ.
///
/// Errors: empty, non-finite or differently sized images, or images smaller than the
/// 11x11 window.
pub fn ssim(a: ArrayView2<'_, f32>, b: ArrayView2<'_, f32>) -> Result<f64> {
    ssim_with(a, b, &SsimParams::default())
}

/// Mean SSIM with explicit parameters: the mean of [`ssim_map`].
pub fn ssim_with(a: ArrayView2<'_, f32>, b: ArrayView2<'_, f32>, params: &SsimParams) -> Result<f64> {
    let map = ssim_map(a, b, params)?;
    let total: f64 = map.outer_iter().map(|row| row.sum()).sum();
    Ok(total / map.len() as f64)
}

/// The local SSIM map over the valid region: element `[y, x]` is the SSIM of the windows
/// centred on pixel `(x + r, y + r)`, `r` = [`SsimParams::radius`], so the map has
/// `(rows − 2r, cols − 2r)` elements.
///
/// Errors: as [`ssim`], plus invalid parameters.
pub fn ssim_map(a: ArrayView2<'_, f32>, b: ArrayView2<'_, f32>, params: &SsimParams) -> Result<Array2<f64>> {
    check_pair(a, b)?;
    params.check()?;
    let r = params.radius();
    let (rows, cols) = a.dim();
    let side = 2 * r + 1;
    if rows < side || cols < side {
        return Err(Error::InvalidParameter {
            name: "image size",
            value: rows.min(cols) as f64,
            reason: "SSIM needs images at least as large as its window (2 ceil(3 sigma) + 1)",
        });
    }
    let w = params.window();
    let (out_r, out_c) = (rows - 2 * r, cols - 2 * r);

    // Horizontal pass: for every row, the windowed sums of a, b, a², b², ab.
    let mut horiz = Array2::<[f64; MOMENTS]>::from_elem((rows, out_c), [0.0; MOMENTS]);
    Zip::from(horiz.rows_mut())
        .and(a.rows())
        .and(b.rows())
        .par_for_each(|mut out, ia, ib| {
            for (x, o) in out.iter_mut().enumerate() {
                let mut m = [0.0f64; MOMENTS];
                for (k, &wk) in w.iter().enumerate() {
                    let p = f64::from(ia[x + k]);
                    let q = f64::from(ib[x + k]);
                    m[0] += wk * p;
                    m[1] += wk * q;
                    m[2] += wk * p * p;
                    m[3] += wk * q * q;
                    m[4] += wk * p * q;
                }
                *o = m;
            }
        });

    let c1 = (params.k1 * params.dynamic_range).powi(2);
    let c2 = (params.k2 * params.dynamic_range).powi(2);
    let mut map = Array2::<f64>::zeros((out_r, out_c));
    map.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut out)| {
            for x in 0..out_c {
                let mut m = [0.0f64; MOMENTS];
                for (k, &wk) in w.iter().enumerate() {
                    let h = &horiz[[y + k, x]];
                    for (mj, hj) in m.iter_mut().zip(h) {
                        *mj += wk * hj;
                    }
                }
                let [mu_a, mu_b, e_aa, e_bb, e_ab] = m;
                let var_a = e_aa - mu_a * mu_a;
                let var_b = e_bb - mu_b * mu_b;
                let cov = e_ab - mu_a * mu_b;
                out[x] = ((2.0 * mu_a * mu_b + c1) * (2.0 * cov + c2))
                    / ((mu_a * mu_a + mu_b * mu_b + c1) * (var_a + var_b + c2));
            }
        });
    Ok(map)
}

/// The correlation coefficient `cov(a, b) / (σa σb)` of the paired samples, summed in
/// `f64` in the order given; `None` for fewer than two pairs or when either side has no
/// variance.
///
/// ```
/// let c = imaging::metrics::correlation([(1.0, 2.0), (2.0, 4.1), (3.0, 6.0)]).unwrap();
/// assert!(c > 0.99);
/// assert_eq!(imaging::metrics::correlation([(1.0, 5.0), (2.0, 5.0)]), None);
/// ```
pub fn correlation(pairs: impl IntoIterator<Item = (f64, f64)>) -> Option<f64> {
    let (mut n, mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (a, b) in pairs {
        n += 1.0;
        sa += a;
        sb += b;
        saa += a * a;
        sbb += b * b;
        sab += a * b;
    }
    let (va, vb) = (saa - sa * sa / n, sbb - sb * sb / n);
    (n >= 2.0 && va > 0.0 && vb > 0.0).then(|| (sab - sa * sb / n) / (va * vb).sqrt())
}

/// The mean shift error `eps_ms` of thesis eq 3.19 between an estimated and a true
/// transform: the mean over all `width x height` pixel centres `x = (col, row)` of the
/// reference grid of `|| H_est x − H_true x ||` (pixels), each point divided by its
/// homogeneous coordinate.
///
/// Errors: a zero `width` or `height` ([`Error::InvalidParameter`]), or a grid point that
/// either transform maps to infinity ([`Error::DegenerateTransform`]).
pub fn mean_shift_error(h_est: &Transform, h_true: &Transform, width: usize, height: usize) -> Result<f64> {
    if width == 0 || height == 0 {
        return Err(Error::InvalidParameter {
            name: if width == 0 { "width" } else { "height" },
            value: 0.0,
            reason: "the reference grid must have at least one pixel",
        });
    }
    let row_sums: Vec<f64> = (0..height)
        .into_par_iter()
        .map(|row| {
            let y = row as f64;
            let mut sum = 0.0;
            for col in 0..width {
                let x = col as f64;
                let (Some(p), Some(q)) = (h_est.try_apply(x, y), h_true.try_apply(x, y)) else {
                    return Err(Error::DegenerateTransform(
                        "a reference grid point maps to infinity",
                    ));
                };
                sum += (p.0 - q.0).hypot(p.1 - q.1);
            }
            Ok(sum)
        })
        .collect::<Result<Vec<f64>>>()?;
    let total: f64 = row_sums.iter().sum();
    Ok(total / (width as f64 * height as f64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Image;
    use rand::rngs::Xoshiro256PlusPlus;
    use rand::{RngExt, SeedableRng};

    /// A textured test image: a mixture of oblique sinusoids.
    fn textured(rows: usize, cols: usize) -> Image {
        Array2::from_shape_fn((rows, cols), |(y, x)| {
            let (x, y) = (x as f32, y as f32);
            128.0 + 50.0 * (0.31 * x + 0.17 * y).sin() + 40.0 * (0.11 * x - 0.43 * y).cos()
        })
    }

    /// `img` plus uniform noise of standard deviation `sigma` (uniform on
    /// ±sigma·√3), seeded.
    fn noisy(img: &Image, sigma: f32, seed: u64) -> Image {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        img.mapv(|v| v + sigma * 3f32.sqrt() * (2.0 * rng.random::<f32>() - 1.0))
    }

    #[test]
    fn rmse_and_psnr_of_a_known_difference() {
        // differences alternate +3 and -3: RMSE exactly 3
        let a = textured(20, 20);
        let b = Array2::from_shape_fn((20, 20), |(y, x)| {
            a[[y, x]] + if (x + y) % 2 == 0 { 3.0 } else { -3.0 }
        });
        let e = rmse(a.view(), b.view()).unwrap();
        assert!((e - 3.0).abs() < 1e-4, "{e}");
        let p = psnr(a.view(), b.view(), 255.0).unwrap();
        assert!((p - 20.0 * (255.0f64 / 3.0).log10()).abs() < 1e-3, "{p}");
        assert_eq!(psnr(a.view(), a.view(), 255.0).unwrap(), f64::INFINITY);
        assert!(psnr(a.view(), b.view(), 0.0).is_err());
    }

    #[test]
    fn size_mismatch_empty_and_nan_are_errors() {
        let a = textured(16, 16);
        let b = textured(16, 17);
        let e = Image::zeros((0, 0));
        assert!(matches!(
            rmse(a.view(), b.view()),
            Err(Error::SizeMismatch { .. })
        ));
        assert!(matches!(
            ssim(a.view(), b.view()),
            Err(Error::SizeMismatch { .. })
        ));
        assert!(matches!(rmse(e.view(), e.view()), Err(Error::Empty { .. })));
        assert!(matches!(ssim(e.view(), e.view()), Err(Error::Empty { .. })));
        assert!(psnr(a.view(), b.view(), 255.0).is_err());
        let mut n = a.clone();
        n[[3, 4]] = f32::INFINITY;
        assert!(matches!(rmse(a.view(), n.view()), Err(Error::NonFinite { .. })));
        // smaller than the 11x11 window
        let small = textured(8, 30);
        assert!(matches!(
            ssim(small.view(), small.view()),
            Err(Error::InvalidParameter { .. })
        ));
        let bad = SsimParams {
            sigma: f64::NAN,
            ..SsimParams::default()
        };
        assert!(ssim_with(a.view(), a.view(), &bad).is_err());
    }

    #[test]
    fn ssim_of_an_image_with_itself_is_one() {
        let a = textured(48, 40);
        let s = ssim(a.view(), a.view()).unwrap();
        assert!((s - 1.0).abs() < 1e-12, "{s}");
        // a constant image too (both variances zero)
        let c = Image::from_elem((16, 16), 77.0);
        assert!((ssim(c.view(), c.view()).unwrap() - 1.0).abs() < 1e-12);
        let map = ssim_map(a.view(), a.view(), &SsimParams::default()).unwrap();
        assert_eq!(map.dim(), (48 - 10, 40 - 10));
    }

    #[test]
    fn ssim_falls_as_noise_grows() {
        let a = textured(64, 64);
        let mut scores = Vec::new();
        for (k, sigma) in [2.0f32, 8.0, 24.0].into_iter().enumerate() {
            let b = noisy(&a, sigma, 7 + k as u64);
            scores.push(ssim(a.view(), b.view()).unwrap());
        }
        assert!(scores.windows(2).all(|p| p[1] < p[0]), "{scores:?}");
        // noise variance 4 is small against the local variance of the content (~10²);
        // noise variance 576 exceeds it
        assert!(scores[0] > 0.95, "{scores:?}");
        assert!(scores[2] < 0.8 && scores[2] > 0.0, "{scores:?}");
    }

    #[test]
    fn ssim_of_a_constant_offset_follows_the_luminance_term() {
        // b = a + d: variances and covariance are equal, so SSIM reduces to the luminance
        // term l = (2 μa μb + C1) / (μa² + μb² + C1) per window. For a constant image
        // this is exact.
        let a = Image::from_elem((20, 20), 100.0);
        let b = Image::from_elem((20, 20), 120.0);
        let c1 = (0.01f64 * 255.0).powi(2);
        let want = (2.0 * 100.0 * 120.0 + c1) / (100.0f64.powi(2) + 120.0f64.powi(2) + c1);
        let s = ssim(a.view(), b.view()).unwrap();
        assert!((s - want).abs() < 1e-12, "{s} vs {want}");
    }

    #[test]
    fn mean_shift_error_of_identical_transforms_is_zero() {
        let h = Transform::from_matrix([[1.01, 0.02, 3.0], [-0.01, 0.98, -2.0], [1e-5, 2e-5, 1.0]]).unwrap();
        assert_eq!(mean_shift_error(&h, &h, 64, 48).unwrap(), 0.0);
    }

    #[test]
    fn mean_shift_error_of_a_pure_shift_is_its_length() {
        for &(a, b) in &[(1.5, -0.5), (0.0, 3.0), (-2.25, 4.0)] {
            let e = mean_shift_error(&Transform::translation(a, b), &Transform::identity(), 37, 21).unwrap();
            assert!((e - f64::hypot(a, b)).abs() < 1e-12, "{e}");
        }
    }

    #[test]
    fn mean_shift_error_of_a_rotation_about_the_centre_matches_the_closed_form() {
        // rotating p about c by θ moves it by 2 sin(θ/2) |p − c|
        let (w, h) = (64usize, 40usize);
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let mut radius_sum = 0.0;
        for row in 0..h {
            for col in 0..w {
                radius_sum += (col as f64 - cx).hypot(row as f64 - cy);
            }
        }
        let mean_radius = radius_sum / (w * h) as f64;
        for theta in [0.01f64, 0.1, -0.3] {
            let rot = Transform::similarity(1.0, theta, 0.0, 0.0).about_point(cx, cy);
            let e = mean_shift_error(&rot, &Transform::identity(), w, h).unwrap();
            let want = mean_radius * 2.0 * (theta.abs() / 2.0).sin();
            assert!(((e - want) / want).abs() < 1e-6, "θ={theta}: {e} vs {want}");
        }
    }

    #[test]
    fn mean_shift_error_is_symmetric_and_rejects_bad_input() {
        let a = Transform::similarity(1.02, 0.05, 1.0, -1.0);
        let b = Transform::affine(0.99, 0.01, -0.02, 1.01, 0.5, 0.2);
        let e1 = mean_shift_error(&a, &b, 30, 20).unwrap();
        let e2 = mean_shift_error(&b, &a, 30, 20).unwrap();
        assert!((e1 - e2).abs() < 1e-12);
        assert!(mean_shift_error(&a, &b, 0, 20).is_err());
        assert!(mean_shift_error(&a, &b, 20, 0).is_err());
        // w = 1 - x/10 vanishes on the column x = 10 of the grid
        let inf = Transform::from_matrix([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-0.1, 0.0, 1.0]]).unwrap();
        assert!(matches!(
            mean_shift_error(&inf, &a, 20, 5),
            Err(Error::DegenerateTransform(_))
        ));
    }
}
