//! Blur: separable Gaussian, box (sensor) averaging, spatially varying Gaussian, and
//! smooth random fields.
//!
//! These are the blur operators `B_k` of the forward model (eq 2.32 / 3.1): the lens
//! PSF (Gaussian), the averaging of irradiance over a sensor pixel (box), and the
//! smoothly varying defocus of a scene with depth (thesis ch 3.7: "smooth spatially
//! varying blur").
//!
//! # Border
//!
//! All filters here extend the image by *half-sample symmetric* reflection: the image
//! is mirrored about its outer edge (`x = -0.5` and `x = w - 0.5`), so index `-1` reads
//! pixel `0`, `-2` reads pixel `1`, and `w` reads `w - 1` (scipy's `reflect`, OpenCV's
//! `BORDER_REFLECT`). This differs on purpose from [`crate::warp::Border::Reflect`]
//! (mirror about the edge pixel *centres*): with half-sample reflection every symmetric
//! filter is a symmetric, doubly stochastic matrix, so it preserves the image sum (mean
//! intensity) exactly and is its own adjoint (`B^T = B`), which reconstruction by
//! back-projection relies on.
//!
//! # Discrete Gaussian
//!
//! [`gaussian_kernel`] samples `exp(-k^2 / (2 s^2))` on `|k| <= ceil(3 sigma)` and
//! chooses `s` (by bisection) so that the normalised kernel's variance
//! `sum_k k^2 w_k` equals `sigma^2` exactly. Plain sampling with `s = sigma` would lose
//! up to 2.7 % of the variance to the truncation at `3 sigma` and would overshoot it for
//! `sigma < 0.6` (where the samples no longer resolve the bell); matching the second
//! moment makes the blur's strength exactly the requested one at every scale.

use ndarray::{Array2, ArrayView1, ArrayView2, Axis, Zip};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::image::{Image, validate};

/// The kernel radius in units of sigma: `radius = ceil(KERNEL_RADIUS_SIGMAS * sigma)`.
/// Three sigmas hold 99.7 % of the mass; the variance matching of [`gaussian_kernel`]
/// restores the rest of the second moment.
pub const KERNEL_RADIUS_SIGMAS: f64 = 3.0;

/// Largest accepted Gaussian sigma (pixels). Beyond it the kernel (6001 taps) costs
/// more than the image it blurs and the request is almost surely a unit mistake.
pub const MAX_SIGMA: f64 = 1000.0;

/// Largest accepted box width (pixels), for the same reason as [`MAX_SIGMA`].
pub const MAX_BOX_WIDTH: f64 = 6000.0;

/// Bisection steps of the variance matching: the bracket shrinks by `2^-60`, far below
/// f32 resolution.
const VARIANCE_MATCH_STEPS: usize = 60;

/// Upper bound on the doublings that bracket the matched width (a handful suffice:
/// the target variance is reached by `s` of a few sigma); keeps the loop finite.
const BRACKET_DOUBLINGS: usize = 64;

/// Largest ratio between the sigmas of consecutive levels of the blur stack of
/// [`varying_gaussian_blur`]. The per-pixel kernel is a mixture of the two neighbouring
/// levels `a < b`; its transfer function departs from the Gaussian's by
/// `t (1 - t) (b^2 - a^2)^2 w^4 / 8` to leading order, at worst about
/// `0.07 (r^2 - 1)^2` of the signal amplitude: 0.3 % for `r = 1.1`.
pub const STACK_RATIO: f64 = 1.1;

/// Smallest variance step (px^2) between stack levels. Near `sigma = 0` a pure ratio
/// would put infinitely many levels; there the frequencies are capped at Nyquist
/// (`w <= pi`), where a step `dv` costs at most `dv^2 pi^4 / 32`, 0.3 % for `dv = 0.03`,
/// matching the error of [`STACK_RATIO`] at large sigma.
pub const STACK_MIN_VARIANCE_STEP: f64 = 0.03;

/// Number of random cosines summed by [`smooth_field`].
pub const SMOOTH_FIELD_COMPONENTS: usize = 6;

/// Highest spatial frequency of [`smooth_field`], in cycles per image side: the field
/// has at most one and a half oscillations across the frame, so it varies smoothly and
/// in different directions, like blur from a depth-varying scene.
pub const SMOOTH_FIELD_MAX_CYCLES: f64 = 1.5;

/// Refuses a field size whose pixel count overflows what an array can address (which
/// would make the allocation itself panic).
pub(crate) fn check_pixel_count(dim: (usize, usize)) -> Result<()> {
    let limit = isize::MAX as usize / std::mem::size_of::<f64>();
    match dim.0.checked_mul(dim.1) {
        Some(n) if n <= limit => Ok(()),
        _ => Err(Error::InvalidParameter {
            name: "size",
            value: dim.0 as f64 * dim.1 as f64,
            reason: "too many pixels to allocate",
        }),
    }
}

fn check_sigma(sigma: f64, name: &'static str) -> Result<()> {
    if !sigma.is_finite() || sigma < 0.0 {
        return Err(Error::InvalidParameter {
            name,
            value: sigma,
            reason: "must be finite and >= 0",
        });
    }
    if sigma > MAX_SIGMA {
        return Err(Error::InvalidParameter {
            name,
            value: sigma,
            reason: "must be <= imaging::blur::MAX_SIGMA (1000 px)",
        });
    }
    Ok(())
}

/// Variance `sum k^2 w_k / sum w_k` of `exp(-k^2/(2 s^2))` on `|k| <= radius`.
fn sampled_variance(s: f64, radius: usize) -> f64 {
    let inv = if s > 0.0 {
        1.0 / (2.0 * s * s)
    } else {
        f64::INFINITY
    };
    let (mut sum, mut second) = (1.0, 0.0);
    for k in 1..=radius {
        let k2 = (k * k) as f64;
        let w = (-k2 * inv).exp();
        sum += 2.0 * w;
        second += 2.0 * k2 * w;
    }
    second / sum
}

/// A normalised 1-D Gaussian kernel of `2 ceil(3 sigma) + 1` taps (centre at index
/// `ceil(3 sigma)`) whose variance is exactly `sigma^2` (see the [module docs](self)).
/// `sigma = 0` gives the identity `[1.0]`.
///
/// Errors: `sigma` negative, non-finite or above [`MAX_SIGMA`].
///
/// ```
/// let k = imaging::blur::gaussian_kernel(1.5).unwrap();
/// assert_eq!(k.len(), 2 * 5 + 1);
/// let var: f32 = k.iter().enumerate().map(|(i, w)| (i as f32 - 5.0).powi(2) * w).sum();
/// assert!((var - 2.25).abs() < 1e-4);
/// ```
pub fn gaussian_kernel(sigma: f64) -> Result<Vec<f32>> {
    check_sigma(sigma, "sigma")?;
    if sigma == 0.0 {
        return Ok(vec![1.0]);
    }
    let radius = (KERNEL_RADIUS_SIGMAS * sigma).ceil() as usize;
    let target = sigma * sigma;
    // v(s) rises monotonically from 0 (s -> 0) to radius (radius + 1) / 3 > sigma^2
    // (s -> inf), so a bracket exists; widen the upper end until it holds the target.
    let (mut lo, mut hi) = (0.0, sigma);
    for _ in 0..BRACKET_DOUBLINGS {
        if sampled_variance(hi, radius) >= target {
            break;
        }
        lo = hi;
        hi *= 2.0;
    }
    for _ in 0..VARIANCE_MATCH_STEPS {
        let mid = 0.5 * (lo + hi);
        if sampled_variance(mid, radius) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let s = 0.5 * (lo + hi);
    let inv = 1.0 / (2.0 * s * s);
    let mut k: Vec<f64> = (0..=2 * radius)
        .map(|i| {
            let d = i as f64 - radius as f64;
            (-d * d * inv).exp()
        })
        .collect();
    let total: f64 = k.iter().sum();
    k.iter_mut().for_each(|w| *w /= total);
    Ok(k.into_iter().map(|w| w as f32).collect())
}

/// The exact area-weighted 1-D box of `width` pixels centred on a pixel centre: tap `k`
/// weighs the overlap of pixel `[k - 0.5, k + 0.5]` with `[-width/2, width/2]`, divided
/// by `width`. Radius `ceil(width/2 - 0.5)`; a width up to 1 is the identity.
///
/// Errors: `width` not finite, `<= 0`, or above [`MAX_BOX_WIDTH`].
///
/// ```
/// // width 1.8: the centre pixel is fully covered, each neighbour 0.4 of a pixel
/// let k = imaging::blur::box_kernel(1.8).unwrap();
/// assert_eq!(k.len(), 3);
/// assert!((k[0] - 0.4 / 1.8).abs() < 1e-6 && (k[1] - 1.0 / 1.8).abs() < 1e-6);
/// ```
pub fn box_kernel(width: f64) -> Result<Vec<f32>> {
    if !width.is_finite() || width <= 0.0 || width > MAX_BOX_WIDTH {
        return Err(Error::InvalidParameter {
            name: "width",
            value: width,
            reason: "must be finite, > 0 and <= imaging::blur::MAX_BOX_WIDTH",
        });
    }
    let half = 0.5 * width;
    let radius = (half - 0.5).ceil().max(0.0) as usize;
    Ok((0..=2 * radius)
        .map(|i| {
            let c = i as f64 - radius as f64;
            let overlap = ((c + 0.5).min(half) - (c - 0.5).max(-half)).max(0.0);
            (overlap / width) as f32
        })
        .collect())
}

/// Half-sample symmetric reflection of index `i` into `0..n` (`n >= 1`): `-1 -> 0`,
/// `n -> n - 1`, periodic with period `2n` for far-out indices.
#[inline]
pub(crate) fn reflect_index(i: isize, n: usize) -> usize {
    let n = n as isize;
    if (0..n).contains(&i) {
        return i as usize;
    }
    let m = i.rem_euclid(2 * n);
    (if m >= n { 2 * n - 1 - m } else { m }) as usize
}

fn check_kernel(k: &[f32], name: &'static str) -> Result<()> {
    if k.len().is_multiple_of(2) {
        return Err(Error::InvalidParameter {
            name,
            value: k.len() as f64,
            reason: "kernel length must be odd (centred)",
        });
    }
    if let Some(v) = k.iter().find(|v| !v.is_finite()) {
        return Err(Error::InvalidParameter {
            name,
            value: f64::from(*v),
            reason: "kernel taps must be finite",
        });
    }
    Ok(())
}

/// Convolves `img` with the separable kernel `ky ⊗ kx` (odd lengths, centred):
/// `out(x, y) = sum_{i,j} ky[j] kx[i] img(x + i - rx, y + j - ry)`, with the
/// half-sample symmetric border of the [module docs](self). Parallel over rows; one
/// padded row buffer per worker, nothing allocated per pixel.
///
/// Errors: empty or non-finite image, even-length or non-finite kernels.
pub fn separable_filter(img: ArrayView2<'_, f32>, kx: &[f32], ky: &[f32]) -> Result<Image> {
    validate(img, "image")?;
    check_kernel(kx, "kx")?;
    check_kernel(ky, "ky")?;
    let (h, w) = img.dim();
    let rx = kx.len() / 2;
    let ry = ky.len() / 2;

    // horizontal pass into `tmp`
    let mut tmp = Image::zeros((h, w));
    tmp.axis_iter_mut(Axis(0))
        .into_par_iter()
        .zip(img.axis_iter(Axis(0)).into_par_iter())
        .for_each_init(
            || vec![0.0f32; w + 2 * rx],
            |pad, (mut out, row)| {
                for (i, p) in pad.iter_mut().enumerate() {
                    *p = row[reflect_index(i as isize - rx as isize, w)];
                }
                // tap-major accumulation: each tap is a contiguous axpy, which
                // vectorises, unlike a per-pixel dot product
                for (j, &kj) in kx.iter().enumerate() {
                    let src = ArrayView1::from(&pad[j..j + w]);
                    Zip::from(&mut out).and(&src).for_each(|o, &s| *o += kj * s);
                }
            },
        );

    // vertical pass: each output row is a weighted sum of whole rows of `tmp`
    let mut out = Image::zeros((h, w));
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut orow)| {
            for (j, &wj) in ky.iter().enumerate() {
                let src = tmp.row(reflect_index(y as isize + j as isize - ry as isize, h));
                Zip::from(&mut orow).and(&src).for_each(|o, &s| *o += wj * s);
            }
        });
    Ok(out)
}

/// Separable Gaussian blur with standard deviation `sigma` pixels ([`gaussian_kernel`]),
/// half-sample symmetric border. `sigma = 0` returns a copy.
///
/// Errors: empty or non-finite image; `sigma` negative, non-finite or above [`MAX_SIGMA`].
///
/// ```
/// let img = ndarray::Array2::from_elem((16, 16), 100.0f32);
/// let b = imaging::blur::gaussian_blur(img.view(), 2.0).unwrap();
/// assert!(b.iter().all(|v| (v - 100.0).abs() < 1e-3));
/// ```
pub fn gaussian_blur(img: ArrayView2<'_, f32>, sigma: f64) -> Result<Image> {
    check_sigma(sigma, "sigma")?;
    validate(img, "image")?;
    if sigma == 0.0 {
        return Ok(img.to_owned());
    }
    let k = gaussian_kernel(sigma)?;
    separable_filter(img, &k, &k)
}

/// Sensor averaging: the mean of the image over a `width x width` square centred on
/// each pixel centre, with exact area weights for a non-integer `width`
/// ([`box_kernel`], separable). Half-sample symmetric border, so the mean intensity is
/// preserved exactly.
///
/// Errors: empty or non-finite image; `width` not finite, `<= 0` or above
/// [`MAX_BOX_WIDTH`].
pub fn box_blur(img: ArrayView2<'_, f32>, width: f64) -> Result<Image> {
    let k = box_kernel(width)?;
    separable_filter(img, &k, &k)
}

/// The levels (sigmas) of the blur stack covering `[smin, smax]`, spaced in variance by
/// `max(STACK_MIN_VARIANCE_STEP, v (STACK_RATIO^2 - 1))` (see [`varying_gaussian_blur`]).
fn stack_levels(smin: f64, smax: f64) -> Vec<f64> {
    let (vmax, mut v) = (smax * smax, smin * smin);
    let mut levels = vec![smin];
    while v < vmax {
        v = (v + STACK_MIN_VARIANCE_STEP.max(v * (STACK_RATIO * STACK_RATIO - 1.0))).min(vmax);
        levels.push(v.sqrt());
    }
    levels
}

/// Spatially varying Gaussian blur: pixel `p` of the output is (to the accuracy below)
/// the image blurred by a Gaussian of standard deviation `sigma[p]` pixels, evaluated
/// at `p`. `sigma` must have the image's size, finite values in `[0, MAX_SIGMA]`, and
/// should vary smoothly (e.g. [`smooth_field`]).
///
/// # Method and error
///
/// A stack of uniformly blurred images `L_i = G(s_i) * img` is built at levels `s_i`
/// spanning `[min sigma, max sigma]`, consecutive sigmas in ratio at most [`STACK_RATIO`]
/// and variances at least [`STACK_MIN_VARIANCE_STEP`] apart (20 levels for 0.5..3 px,
/// 28 for 0..3 px). A pixel with `s_i <= sigma <= s_{i+1}`
/// gets `(1 - t) L_i + t L_{i+1}` with `t = (sigma^2 - s_i^2) / (s_{i+1}^2 - s_i^2)`, so
/// its effective kernel is a two-Gaussian mixture with *exactly* the requested variance
/// `sigma^2`. The mixture's transfer function differs from the Gaussian's only from the
/// fourth order in frequency on, by at most about 0.3 % of the signal amplitude at
/// any frequency (see [`STACK_RATIO`], [`STACK_MIN_VARIANCE_STEP`]). Measured against
/// per-pixel kernels on white texture (std 74 grey levels, the worst case), the RMS
/// error is 0.064 and the largest 0.54 grey levels (test
/// `varying_blur_matches_per_pixel_kernels`). Cost: one separable blur per level, one
/// stack image in memory at a time;
/// parallel over rows.
///
/// Errors: empty or non-finite image, size mismatch, bad sigma values.
pub fn varying_gaussian_blur(img: ArrayView2<'_, f32>, sigma: ArrayView2<'_, f32>) -> Result<Image> {
    validate(img, "image")?;
    if sigma.dim() != img.dim() {
        return Err(Error::SizeMismatch {
            what: "sigma field vs image",
            expected: img.dim(),
            got: sigma.dim(),
        });
    }
    let (mut smin, mut smax) = (f64::INFINITY, f64::NEG_INFINITY);
    for &s in sigma.iter() {
        check_sigma(f64::from(s), "sigma field value")?;
        smin = smin.min(f64::from(s));
        smax = smax.max(f64::from(s));
    }
    if smax == smin {
        return gaussian_blur(img, smin);
    }
    let levels = stack_levels(smin, smax);
    let last_bin = levels.len() - 2;

    // Per pixel: the bin i with levels[i] <= sigma <= levels[i + 1] and the weight t of
    // level i + 1.
    let mut bin = Array2::<usize>::zeros(img.dim());
    let mut weight = Image::zeros(img.dim());
    Zip::from(&mut bin)
        .and(&mut weight)
        .and(sigma)
        .par_for_each(|b, t, &s| {
            let s = f64::from(s);
            let i = levels
                .partition_point(|&l| l <= s)
                .saturating_sub(1)
                .min(last_bin);
            let (a, c) = (levels[i], levels[i + 1]);
            *b = i;
            *t = (((s * s - a * a) / (c * c - a * a)).clamp(0.0, 1.0)) as f32;
        });

    let mut out = Image::zeros(img.dim());
    for (i, &level) in levels.iter().enumerate() {
        let blurred = gaussian_blur(img, level)?;
        Zip::from(&mut out)
            .and(&bin)
            .and(&weight)
            .and(&blurred)
            .par_for_each(|o, &b, &t, &v| {
                if b == i {
                    *o += (1.0 - t) * v;
                } else if b + 1 == i {
                    *o += t * v;
                }
            });
    }
    Ok(out)
}

/// A smooth random field of size `dim = (rows, cols)` with values spanning exactly
/// `[min, max]` (deterministic for a given `seed`).
///
/// The field is a sum of [`SMOOTH_FIELD_COMPONENTS`] cosines
/// `a_i cos(2 pi (u_i x / W + v_i y / H) + phi_i)` with random amplitudes `a_i` in
/// `[0.5, 1]`, phases, and frequencies `(u_i, v_i)` of at most
/// [`SMOOTH_FIELD_MAX_CYCLES`] cycles per image side, then affinely rescaled so its
/// smallest pixel is `min` and its largest `max`. Use it as a per-pixel sigma for
/// [`varying_gaussian_blur`] or as an illumination gain.
///
/// Errors: a zero dimension; `min`/`max` non-finite or `min > max`.
///
/// ```
/// let f = imaging::blur::smooth_field((32, 48), 0.5, 3.0, 7).unwrap();
/// let lo = f.iter().cloned().fold(f32::INFINITY, f32::min);
/// let hi = f.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
/// assert!((lo - 0.5).abs() < 1e-5 && (hi - 3.0).abs() < 1e-5);
/// ```
pub fn smooth_field(dim: (usize, usize), min: f64, max: f64, seed: u64) -> Result<Array2<f32>> {
    if dim.0 == 0 || dim.1 == 0 {
        return Err(Error::Empty {
            what: "smooth field size",
        });
    }
    check_pixel_count(dim)?;
    for (name, v) in [("min", min), ("max", max)] {
        if !v.is_finite() {
            return Err(Error::InvalidParameter {
                name,
                value: v,
                reason: "must be finite",
            });
        }
    }
    if min > max {
        return Err(Error::InvalidParameter {
            name: "min",
            value: min,
            reason: "must be <= max",
        });
    }
    if min == max {
        return Ok(Array2::from_elem(dim, min as f32));
    }
    let mut rng = StdRng::seed_from_u64(seed);
    let (h, w) = (dim.0 as f64, dim.1 as f64);
    let tau = std::f64::consts::TAU;
    let comps: Vec<[f64; 4]> = (0..SMOOTH_FIELD_COMPONENTS)
        .map(|_| {
            let amp = 0.5 + 0.5 * rng.random::<f64>();
            let u = SMOOTH_FIELD_MAX_CYCLES * (2.0 * rng.random::<f64>() - 1.0);
            let v = SMOOTH_FIELD_MAX_CYCLES * (2.0 * rng.random::<f64>() - 1.0);
            let phase = tau * rng.random::<f64>();
            [amp, tau * u / w, tau * v / h, phase]
        })
        .collect();
    let mut raw = Array2::<f64>::zeros(dim);
    Zip::indexed(&mut raw).par_for_each(|(y, x), r| {
        *r = comps
            .iter()
            .map(|c| c[0] * (c[1] * x as f64 + c[2] * y as f64 + c[3]).cos())
            .sum();
    });
    let lo = raw.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = raw.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let span = hi - lo;
    Ok(raw.mapv(|r| {
        // a field that came out flat (a single pixel) sits at the middle of the range
        let unit = if span > 0.0 { (r - lo) / span } else { 0.5 };
        (min + (max - min) * unit) as f32
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic, non-smooth texture (hash noise) on 0..255.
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

    fn moments(row: &[f32]) -> (f64, f64, f64) {
        let m0: f64 = row.iter().map(|&v| f64::from(v)).sum();
        let m1: f64 = row
            .iter()
            .enumerate()
            .map(|(i, &v)| i as f64 * f64::from(v))
            .sum::<f64>()
            / m0;
        let m2: f64 = row
            .iter()
            .enumerate()
            .map(|(i, &v)| (i as f64 - m1).powi(2) * f64::from(v))
            .sum::<f64>()
            / m0;
        (m0, m1, m2)
    }

    #[test]
    fn gaussian_blur_of_impulse_has_requested_variance() {
        for &sigma in &[0.3, 0.5, 1.0, 1.7, 3.0, 4.5] {
            let n = 64;
            let mut img = Image::zeros((n, n));
            img[[32, 30]] = 1000.0;
            let b = gaussian_blur(img.view(), sigma).unwrap();
            // along x through the impulse row, the blur is the kernel times ky[centre];
            // the marginal over all rows is the 1-D kernel itself
            let marginal_x: Vec<f32> = (0..n).map(|x| b.column(x).sum()).collect();
            let marginal_y: Vec<f32> = (0..n).map(|y| b.row(y).sum()).collect();
            for (marg, centre) in [(marginal_x, 30.0), (marginal_y, 32.0)] {
                let (m0, m1, m2) = moments(&marg);
                assert!((m0 - 1000.0).abs() < 0.05, "sigma {sigma}: mass {m0}");
                assert!((m1 - centre).abs() < 1e-4, "sigma {sigma}: centroid {m1}");
                let rel = (m2 - sigma * sigma).abs() / (sigma * sigma);
                assert!(rel < 1e-3, "sigma {sigma}: variance {m2} vs {}", sigma * sigma);
            }
        }
    }

    #[test]
    fn gaussian_kernel_is_close_to_the_sampled_bell() {
        // variance matching only nudges the width: for sigma = 2 every tap stays within
        // 1 % of the peak (0.2) of the plain sampled normalised Gaussian
        let k = gaussian_kernel(2.0).unwrap();
        let r = 6;
        let plain: Vec<f64> = (0..=2 * r)
            .map(|i| (-((i as f64 - 6.0).powi(2)) / 8.0).exp())
            .collect();
        let s: f64 = plain.iter().sum();
        for (a, b) in k.iter().zip(plain.iter().map(|p| p / s)) {
            assert!((f64::from(*a) - b).abs() < 2e-3, "{a} vs {b}");
        }
        assert_eq!(k.len(), 13);
        assert_eq!(gaussian_kernel(0.0).unwrap(), vec![1.0]);
    }

    #[test]
    fn box_blur_preserves_mean_and_matches_hand_value() {
        // impulse of 81 at (4, 4): with width 1.8, 1-D taps are [0.4, 1, 0.4] / 1.8, so
        // the centre becomes 81 / 1.8^2 = 25, an edge neighbour 81 * 0.4 / 1.8^2 = 10
        // and a diagonal neighbour 81 * 0.16 / 1.8^2 = 4.
        let mut img = Image::zeros((9, 9));
        img[[4, 4]] = 81.0;
        let b = box_blur(img.view(), 1.8).unwrap();
        assert!((b[[4, 4]] - 25.0).abs() < 1e-4);
        assert!((b[[4, 5]] - 10.0).abs() < 1e-4 && (b[[3, 4]] - 10.0).abs() < 1e-4);
        assert!((b[[3, 3]] - 4.0).abs() < 1e-4);
        assert!(b[[4, 6]].abs() < 1e-6);
        // width 3 on a ramp row: interior value is the mean of three neighbours
        let ramp = Image::from_shape_fn((5, 7), |(_, x)| (x * x) as f32);
        let r = box_blur(ramp.view(), 3.0).unwrap();
        assert!((r[[2, 3]] - (4.0 + 9.0 + 16.0) / 3.0).abs() < 1e-4);
        // the mean of an arbitrary texture is preserved exactly, borders included
        let t = texture(37, 53);
        for &width in &[1.8, 2.2, 3.0, 7.5] {
            let b = box_blur(t.view(), width).unwrap();
            let (m0, m1) = (t.mean().unwrap(), b.mean().unwrap());
            assert!((m0 - m1).abs() < 1e-3, "width {width}: {m0} vs {m1}");
        }
    }

    #[test]
    fn gaussian_blur_preserves_mean_with_reflect_border() {
        let t = texture(40, 31);
        let b = gaussian_blur(t.view(), 2.5).unwrap();
        assert!((t.mean().unwrap() - b.mean().unwrap()).abs() < 1e-3);
        // blur reduces the variance of white-ish texture a lot
        let var = |a: &Image| a.var(0.0);
        assert!(var(&b) < 0.1 * var(&t));
    }

    #[test]
    fn reflect_index_is_half_sample_symmetric() {
        assert_eq!(reflect_index(-1, 5), 0);
        assert_eq!(reflect_index(-2, 5), 1);
        assert_eq!(reflect_index(5, 5), 4);
        assert_eq!(reflect_index(6, 5), 3);
        assert_eq!(reflect_index(10, 5), 0);
        assert_eq!(reflect_index(-7, 1), 0);
    }

    /// The per-pixel definition: each output pixel blurred by its own kernel.
    fn per_pixel_reference(img: &Image, sigma: &Image) -> Image {
        let (h, w) = img.dim();
        Image::from_shape_fn((h, w), |(y, x)| {
            let k = gaussian_kernel(f64::from(sigma[[y, x]])).unwrap();
            let r = (k.len() / 2) as isize;
            let mut acc = 0.0;
            for (j, kj) in k.iter().enumerate() {
                for (i, ki) in k.iter().enumerate() {
                    let yy = reflect_index(y as isize + j as isize - r, h);
                    let xx = reflect_index(x as isize + i as isize - r, w);
                    acc += kj * ki * img[[yy, xx]];
                }
            }
            acc
        })
    }

    #[test]
    fn varying_blur_matches_per_pixel_kernels() {
        let img = texture(56, 60);
        let sigma = smooth_field((56, 60), 0.3, 3.0, 11).unwrap();
        let fast = varying_gaussian_blur(img.view(), sigma.view()).unwrap();
        let exact = per_pixel_reference(&img, &sigma);
        let diff = &fast - &exact;
        let max = diff.iter().fold(0.0f32, |m, d| m.max(d.abs()));
        let rms = (diff.iter().map(|d| f64::from(d * d)).sum::<f64>() / diff.len() as f64).sqrt();
        // white texture of std ~74 is the worst case (all frequencies present); the
        // mixture error bound is 0.3 % of the amplitude per frequency (measured: rms
        // 0.064, max 0.54)
        assert!(rms < 0.1, "rms {rms} max {max}");
        assert!(max < 0.75, "max {max} rms {rms}");
        // and the blur really varies: strongly blurred pixels differ from the input
        // far more than that
        let sharp_change = (&img - &exact).iter().fold(0.0f32, |m, d| m.max(d.abs()));
        assert!(sharp_change > 50.0);
    }

    #[test]
    fn varying_blur_with_constant_field_is_uniform_blur() {
        let img = texture(30, 30);
        let sigma = Image::from_elem((30, 30), 1.3);
        let a = varying_gaussian_blur(img.view(), sigma.view()).unwrap();
        let b = gaussian_blur(img.view(), 1.3).unwrap();
        assert!(a.iter().zip(b.iter()).all(|(p, q)| (p - q).abs() < 1e-4));
        // a field exactly at two stack levels reproduces each level at its pixels
        let mut two = Image::from_elem((30, 30), 0.0);
        two.slice_mut(ndarray::s![.., 15..]).fill(2.0);
        let v = varying_gaussian_blur(img.view(), two.view()).unwrap();
        let g2 = gaussian_blur(img.view(), 2.0).unwrap();
        assert!((v[[10, 5]] - img[[10, 5]]).abs() < 1e-4);
        assert!((v[[10, 25]] - g2[[10, 25]]).abs() < 1e-3);
    }

    #[test]
    fn smooth_field_spans_range_is_seeded_and_smooth() {
        let a = smooth_field((64, 80), 0.5, 3.0, 1).unwrap();
        let b = smooth_field((64, 80), 0.5, 3.0, 1).unwrap();
        let c = smooth_field((64, 80), 0.5, 3.0, 2).unwrap();
        assert_eq!(a, b);
        assert!(a.iter().zip(c.iter()).any(|(p, q)| (p - q).abs() > 0.1));
        let lo = a.iter().cloned().fold(f32::INFINITY, f32::min);
        let hi = a.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        assert!((lo - 0.5).abs() < 1e-5 && (hi - 3.0).abs() < 1e-5);
        // smooth: neighbouring pixels differ by a small fraction of the range (the
        // steepest possible slope is about sum(a_i) 2 pi 1.5 sqrt(2) / 64 per pixel
        // before the rescale, well under 10 % of the range)
        let mut steepest = 0.0f32;
        for y in 0..64 {
            for x in 1..80 {
                steepest = steepest.max((a[[y, x]] - a[[y, x - 1]]).abs());
            }
        }
        assert!(steepest < 0.1 * 2.5, "steepest step {steepest}");
        assert_eq!(smooth_field((3, 3), 2.0, 2.0, 0).unwrap()[[1, 1]], 2.0);
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let img = texture(8, 8);
        assert!(matches!(
            gaussian_kernel(-1.0),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            gaussian_kernel(f64::NAN),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            gaussian_blur(img.view(), -0.1),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            gaussian_blur(img.view(), 1e6),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            box_blur(img.view(), 0.0),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            box_blur(img.view(), f64::INFINITY),
            Err(Error::InvalidParameter { .. })
        ));
        let empty = Image::zeros((0, 3));
        assert!(matches!(
            gaussian_blur(empty.view(), 1.0),
            Err(Error::Empty { .. })
        ));
        let mut nan = img.clone();
        nan[[2, 3]] = f32::NAN;
        assert!(matches!(
            gaussian_blur(nan.view(), 1.0),
            Err(Error::NonFinite { x: 3, y: 2, .. })
        ));
        let small = Image::zeros((4, 4));
        assert!(matches!(
            varying_gaussian_blur(img.view(), small.view()),
            Err(Error::SizeMismatch { .. })
        ));
        let mut neg = Image::from_elem((8, 8), 1.0);
        neg[[0, 0]] = -1.0;
        assert!(matches!(
            varying_gaussian_blur(img.view(), neg.view()),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            separable_filter(img.view(), &[0.5, 0.5], &[1.0]),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            smooth_field((0, 4), 0.0, 1.0, 0),
            Err(Error::Empty { .. })
        ));
        assert!(matches!(
            smooth_field((usize::MAX, 2), 0.0, 1.0, 0),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            smooth_field((4, 4), 2.0, 1.0, 0),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            smooth_field((4, 4), f64::NAN, 1.0, 0),
            Err(Error::InvalidParameter { .. })
        ));
    }
}
