//! Corner features of the RANSAC baseline: Harris corners on a pyramid, each with a
//! dominant orientation and a normalised patch descriptor.
//!
//! - **Pyramid.** Level `l` is the image shrunk by `r^l` ([`RansacConfig::level_ratio`]
//!   `r`, [`RansacConfig::levels`] levels), after a Gaussian prefilter of `σ =
//!   0.5 sqrt(r^{2l} - 1)` input pixels, so that every level looks like the input of a
//!   scene seen `r^l` times farther away (the input's own blur taken as 0.5 px). A
//!   corner seen at level `l` in one image and `l'` in the other matches when the
//!   images' scales differ by about `r^{l'-l}`; with `r = 2^{1/3}` the worst mismatch
//!   between two levels is `2^{1/6}`, 12 %, which the smoothed patches tolerate.
//! - **Corners.** Harris response `det M - k tr² M` of the structure tensor `M`
//!   (binomial-smoothed gradient products), non-maximum suppression with a minimum
//!   spacing, sub-pixel position by a quadratic fit of the response.
//! - **Orientation** ([`RansacConfig::oriented`]). The peak of the histogram of gradient
//!   directions (36 bins, weighted by magnitude and a Gaussian window, smoothed, the
//!   peak interpolated by a parabola) around the corner, as SIFT's.
//! - **Descriptor.** A 9 x 9 grid with a 2-pixel stride on the smoothed level, turned to
//!   the orientation, sampled bilinearly at the sub-pixel corner, made zero-mean and
//!   unit-norm (robust to local gain and offset).

use imaging::image::Image;
use imaging::resample::{Psf, decimate};
use imaging::warp::{Border, Interpolation, sample};
use ndarray::{Array2, ArrayView2, Axis};
use rayon::prelude::*;

use super::RansacConfig;
use crate::gradient::central_gradient;

/// Descriptor half-width in samples.
const DESC_HALF: isize = 4;
/// Values per descriptor.
pub(super) const DESC_LEN: usize = ((2 * DESC_HALF + 1) * (2 * DESC_HALF + 1)) as usize;
/// Descriptor sample stride, pixels of the level.
const DESC_STRIDE: f64 = 2.0;
/// Blur the input is assumed to have, pixels (sets the pyramid's prefilter).
const INPUT_BLUR: f64 = 0.5;
/// Bins of the orientation histogram.
const ORIENTATION_BINS: usize = 36;
/// Gaussian window of the orientation histogram, pixels of the level.
const ORIENTATION_SIGMA: f64 = 4.0;
/// A patch whose zero-mean samples have a smaller Euclidean norm than this (grey
/// levels) has no usable descriptor.
const MIN_NORM: f32 = 1e-3;
/// Smallest level side corners are looked for on, pixels.
const MIN_LEVEL_SIDE: usize = 32;

/// A corner with its descriptor, at input-image coordinates.
#[derive(Debug, Clone)]
pub(super) struct Feature {
    pub x: f64,
    pub y: f64,
    pub desc: [f32; DESC_LEN],
}

/// A level binomial-smoothed, with its central-difference gradient.
pub(super) struct Smoothed {
    pub image: Image,
    pub gx: Image,
    pub gy: Image,
}

impl Smoothed {
    pub(super) fn of(img: ArrayView2<'_, f32>) -> Self {
        let image = binomial5(img);
        let (gx, gy) = central_gradient(image.view());
        Self { image, gx, gy }
    }
}

/// The corners of `img` on every pyramid level, described (module docs), and the
/// input smoothed as the finest level saw it (for the refinement).
pub(super) fn detect(img: ArrayView2<'_, f32>, cfg: &RansacConfig) -> (Vec<Feature>, Smoothed) {
    let (h, w) = img.dim();
    // corners per level in proportion to its area, so the finest level keeps most
    let weights: Vec<f64> = (0..cfg.levels)
        .map(|l| cfg.level_ratio.powi(-2 * l as i32))
        .collect();
    let total: f64 = weights.iter().sum();
    let finest = Smoothed::of(img);
    let features = (0..cfg.levels)
        .into_par_iter()
        .filter_map(|l| {
            let factor = cfg.level_ratio.powi(l as i32);
            let cap = ((cfg.max_corners as f64 * weights[l] / total).ceil() as usize).max(1);
            if l == 0 {
                return Some(detect_level(&finest, cap, cfg));
            }
            if ((h.min(w)) as f64) / factor < MIN_LEVEL_SIDE as f64 {
                return None;
            }
            let psf = Psf::Gaussian {
                sigma: INPUT_BLUR * (factor * factor - 1.0).sqrt(),
            };
            let level = decimate(img, factor, &psf).ok()?;
            let mut found = detect_level(&Smoothed::of(level.view()), cap, cfg);
            // level pixel centre X sits at input (X + 0.5) factor - 0.5
            for f in &mut found {
                f.x = (f.x + 0.5) * factor - 0.5;
                f.y = (f.y + 0.5) * factor - 0.5;
            }
            Some(found)
        })
        .flatten()
        .collect();
    (features, finest)
}

/// Harris corners of one level, at most `cap`, described in the level's pixels.
fn detect_level(level: &Smoothed, cap: usize, cfg: &RansacConfig) -> Vec<Feature> {
    let (h, w) = level.image.dim();
    let (gx, gy) = (&level.gx, &level.gy);
    let mut xx = Image::zeros((h, w));
    let mut xy = Image::zeros((h, w));
    let mut yy = Image::zeros((h, w));
    ndarray::Zip::from(&mut xx)
        .and(&mut xy)
        .and(&mut yy)
        .and(gx)
        .and(gy)
        .for_each(|a, b, c, &u, &v| {
            *a = u * u;
            *b = u * v;
            *c = v * v;
        });
    let (xx, xy, yy) = (
        binomial5(binomial5(xx.view()).view()),
        binomial5(binomial5(xy.view()).view()),
        binomial5(binomial5(yy.view()).view()),
    );
    let k = cfg.harris_k as f32;
    let resp = Array2::from_shape_fn((h, w), |(y, x)| {
        let (a, b, c) = (xx[[y, x]], xy[[y, x]], yy[[y, x]]);
        a * c - b * b - k * (a + c) * (a + c)
    });
    let max_r = resp.iter().cloned().fold(0.0f32, f32::max);
    if max_r <= 0.0 {
        return Vec::new();
    }
    // keep descriptors (turned: the patch's corners reach sqrt 2 of its half-width)
    // and orientation windows inside the image
    let reach = if cfg.oriented {
        std::f64::consts::SQRT_2
    } else {
        1.0
    };
    let margin = (DESC_HALF as f64 * DESC_STRIDE * reach).ceil() as usize + 2;
    let thr = cfg.min_response as f32 * max_r;
    let mut cand: Vec<(f32, usize, usize)> = Vec::new();
    for y in margin..h.saturating_sub(margin) {
        for x in margin..w.saturating_sub(margin) {
            let r = resp[[y, x]];
            if r <= thr {
                continue;
            }
            let mut is_max = true;
            'n: for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    if (dx, dy) != (0, 0)
                        && resp[[(y as isize + dy) as usize, (x as isize + dx) as usize]] >= r
                    {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                cand.push((r, y, x));
            }
        }
    }
    cand.sort_by(|a, b| b.0.total_cmp(&a.0));
    let md2 = cfg.min_distance * cfg.min_distance;
    let mut kept: Vec<(f64, f64)> = Vec::new();
    for &(_, y, x) in &cand {
        if kept.len() >= cap {
            break;
        }
        let (fx, fy) = (x as f64, y as f64);
        if kept
            .iter()
            .any(|&(kx, ky)| (kx - fx).powi(2) + (ky - fy).powi(2) < md2)
        {
            continue;
        }
        // quadratic sub-pixel refinement of the response peak
        let r = |dy: isize, dx: isize| resp[[(y as isize + dy) as usize, (x as isize + dx) as usize]] as f64;
        let (c, l, rr, u, d) = (r(0, 0), r(0, -1), r(0, 1), r(-1, 0), r(1, 0));
        let denx = l - 2.0 * c + rr;
        let deny = u - 2.0 * c + d;
        let ox = if denx < 0.0 {
            (0.5 * (l - rr) / denx).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        let oy = if deny < 0.0 {
            (0.5 * (u - d) / deny).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        kept.push((fx + ox, fy + oy));
    }
    let sv = level.image.view();
    let polar = cfg
        .oriented
        .then(|| (polar_gradient(gx.view(), gy.view()), orientation_window()));
    kept.into_par_iter()
        .filter_map(|(x, y)| {
            let angle = match &polar {
                Some(((m, a), window)) => orientation(m.view(), a.view(), window, x, y),
                None => 0.0,
            };
            describe(&sv, x, y, angle).map(|desc| Feature { x, y, desc })
        })
        .collect()
}

/// Gradient magnitude and direction (radians in `[0, 2π)`) per pixel, for
/// [`orientation`].
fn polar_gradient(gx: ArrayView2<'_, f32>, gy: ArrayView2<'_, f32>) -> (Image, Image) {
    let mut magnitude = Image::zeros(gx.dim());
    let mut direction = Image::zeros(gx.dim());
    ndarray::Zip::from(&mut magnitude)
        .and(&mut direction)
        .and(gx)
        .and(gy)
        .par_for_each(|m, a, &u, &v| {
            *m = u.hypot(v);
            *a = angle_of(v, u);
        });
    (magnitude, direction)
}

/// `atan2(y, x)` in `[0, 2π)` by a minimax polynomial (error below 2.1e-4 rad, far
/// inside an orientation bin of 0.17 rad; libm's `atan2f` was a tenth of the time).
fn angle_of(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI, TAU};
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = (ax.min(ay), ax.max(ay));
    if hi == 0.0 {
        return 0.0;
    }
    let a = lo / hi;
    let s = a * a;
    let mut r = ((-0.046_496_473 * s + 0.159_314_22) * s - 0.327_622_77) * s * a + a;
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 {
        r = TAU - r;
    }
    r
}

/// Gaussian window of [`orientation`] about the nearest pixel, `(2R + 1)²` weights
/// row by row, `R = ceil(3 ORIENTATION_SIGMA)`, zero outside the disc of radius `R`.
fn orientation_window() -> (isize, Vec<f32>) {
    let radius = (3.0 * ORIENTATION_SIGMA).ceil() as isize;
    let weights = (-radius..=radius)
        .flat_map(|j| (-radius..=radius).map(move |i| (i * i + j * j) as f64))
        .map(|r2| {
            if r2 > (radius * radius) as f64 {
                0.0
            } else {
                (-0.5 * r2 / (ORIENTATION_SIGMA * ORIENTATION_SIGMA)).exp() as f32
            }
        })
        .collect();
    (radius, weights)
}

/// Dominant gradient direction around `(x, y)`, radians (module docs), from the
/// level's [`polar_gradient`] and [`orientation_window`].
fn orientation(
    magnitude: ArrayView2<'_, f32>,
    direction: ArrayView2<'_, f32>,
    window: &(isize, Vec<f32>),
    x: f64,
    y: f64,
) -> f64 {
    let (h, w) = magnitude.dim();
    let (radius, weights) = (window.0, &window.1);
    let side = 2 * radius + 1;
    let (cx, cy) = (x.round() as isize, y.round() as isize);
    let mut hist = [0.0f32; ORIENTATION_BINS];
    let bins_per_radian = ORIENTATION_BINS as f32 / std::f32::consts::TAU;
    for j in (cy - radius).max(0)..=(cy + radius).min(h as isize - 1) {
        let row = ((j - cy + radius) * side) as usize;
        for i in (cx - radius).max(0)..=(cx + radius).min(w as isize - 1) {
            let weight = weights[row + (i - cx + radius) as usize] * magnitude[[j as usize, i as usize]];
            if weight == 0.0 {
                continue;
            }
            // linear vote between the two nearest bins
            let pos = direction[[j as usize, i as usize]] * bins_per_radian - 0.5;
            let b0 = pos.floor();
            let frac = pos - b0;
            let b0 = (b0 as isize).rem_euclid(ORIENTATION_BINS as isize) as usize;
            hist[b0] += weight * (1.0 - frac);
            hist[(b0 + 1) % ORIENTATION_BINS] += weight * frac;
        }
    }
    // circular [1 2 1] / 4 smoothing, twice
    for _ in 0..2 {
        let prev = hist;
        for (b, v) in hist.iter_mut().enumerate() {
            let l = prev[(b + ORIENTATION_BINS - 1) % ORIENTATION_BINS];
            let r = prev[(b + 1) % ORIENTATION_BINS];
            *v = 0.25 * l + 0.5 * prev[b] + 0.25 * r;
        }
    }
    let peak = (0..ORIENTATION_BINS).fold(0, |best, b| if hist[b] > hist[best] { b } else { best });
    let (l, c, r) = (
        hist[(peak + ORIENTATION_BINS - 1) % ORIENTATION_BINS] as f64,
        hist[peak] as f64,
        hist[(peak + 1) % ORIENTATION_BINS] as f64,
    );
    let den = l - 2.0 * c + r;
    let offset = if den < 0.0 {
        (0.5 * (l - r) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    (peak as f64 + 0.5 + offset) * std::f64::consts::TAU / ORIENTATION_BINS as f64
}

/// The normalised patch descriptor at `(x, y)` turned by `angle`; `None` for a flat
/// patch.
fn describe(img: &ArrayView2<'_, f32>, x: f64, y: f64, angle: f64) -> Option<[f32; DESC_LEN]> {
    let (s, c) = angle.sin_cos();
    let mut d = [0.0f32; DESC_LEN];
    let offsets = (-DESC_HALF..=DESC_HALF).flat_map(|j| (-DESC_HALF..=DESC_HALF).map(move |i| (i, j)));
    for (value, (i, j)) in d.iter_mut().zip(offsets) {
        {
            let (u, v) = (i as f64 * DESC_STRIDE, j as f64 * DESC_STRIDE);
            *value = sample(
                img,
                x + c * u - s * v,
                y + s * u + c * v,
                Interpolation::Bilinear,
                Border::Replicate,
            );
        }
    }
    let mean = d.iter().sum::<f32>() / d.len() as f32;
    d.iter_mut().for_each(|v| *v -= mean);
    let norm = d.iter().map(|v| v * v).sum::<f32>().sqrt();
    if norm < MIN_NORM {
        return None;
    }
    d.iter_mut().for_each(|v| *v /= norm);
    Some(d)
}

/// Separable binomial smoothing `[1, 4, 6, 4, 1] / 16` (σ ≈ 1), reflected borders.
fn binomial5(img: ArrayView2<'_, f32>) -> Image {
    const K: [f32; 5] = [0.0625, 0.25, 0.375, 0.25, 0.0625];
    let (h, w) = img.dim();
    let refl = imaging::warp::reflect_index;
    let mut tmp = Image::zeros((h, w));
    tmp.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            let src = img.row(y);
            let tap = |x: usize| -> f32 {
                K.iter()
                    .enumerate()
                    .map(|(k, c)| c * src[refl(x as isize + k as isize - 2, w)])
                    .sum()
            };
            // the interior without the reflection's index arithmetic
            let interior = 2..w.saturating_sub(2).max(2);
            for (x, v) in row.iter_mut().enumerate() {
                *v = if interior.contains(&x) {
                    K[0] * (src[x - 2] + src[x + 2]) + K[1] * (src[x - 1] + src[x + 1]) + K[2] * src[x]
                } else {
                    tap(x)
                };
            }
        });
    let mut out = Image::zeros((h, w));
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            for (k, c) in K.iter().enumerate() {
                row.scaled_add(*c, &tmp.row(refl(y as isize + k as isize - 2, h)));
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_follows_atan2_all_round() {
        for k in 0..720 {
            let a = k as f32 * std::f32::consts::TAU / 720.0 + 0.001;
            for r in [0.01f32, 1.0, 300.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let want = y.atan2(x).rem_euclid(std::f32::consts::TAU);
                let d = (angle_of(y, x) - want).abs();
                assert!(
                    d.min(std::f32::consts::TAU - d) < 2.5e-4,
                    "angle {a}: {} vs {want}",
                    angle_of(y, x)
                );
            }
        }
    }

    #[test]
    fn binomial_smoothing_keeps_a_linear_ramp_inside() {
        let img = Image::from_shape_fn((9, 12), |(y, x)| 3.0 * x as f32 - 2.0 * y as f32);
        let s = binomial5(img.view());
        for y in 2..7 {
            for x in 2..10 {
                assert!((s[[y, x]] - img[[y, x]]).abs() < 1e-4);
            }
        }
    }
}
