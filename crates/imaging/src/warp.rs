//! Geometric warping with nearest, bilinear and bicubic (Keys, `a = -0.5`)
//! interpolation, border modes, and a validity mask.
//!
//! `warp(moving, H, ...)` computes `out(x) = moving(H x)` for every pixel centre `x`
//! of the output grid (DESIGN.md convention): with `H` from registering
//! `(reference, moving)`, the output is the moving image brought into the reference
//! frame.

use ndarray::{Array2, ArrayView2, Axis};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::geometry::Transform;
use crate::image::{Image, validate};

/// How to interpolate between pixel centres.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Interpolation {
    /// The nearest pixel centre.
    Nearest,
    /// Bilinear over the 2x2 neighbourhood.
    Bilinear,
    /// Keys' cubic convolution over the 4x4 neighbourhood with `a = -0.5`
    /// (third-order accurate; the kernel of most "bicubic" resizers).
    #[default]
    Bicubic,
}

/// What a sample outside the source image reads.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Border {
    /// A constant value (0..255 scale).
    Constant(f32),
    /// The nearest edge pixel.
    #[default]
    Replicate,
    /// Mirror about the edge pixel centres (`-1 -> 1`, `w -> w - 2`).
    Reflect,
}

/// Options of [`warp`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WarpOptions {
    /// Interpolation kernel. Default: bicubic.
    pub interpolation: Interpolation,
    /// Border mode for samples outside the source. Default: replicate.
    pub border: Border,
    /// Whether to return the validity mask (default `false`).
    pub mask: bool,
}

/// The result of [`warp`].
#[derive(Debug, Clone)]
pub struct Warped {
    /// The warped image.
    pub image: Image,
    /// When requested: `true` where the output pixel mapped inside the source
    /// (`0 <= x <= w - 1` and `0 <= y <= h - 1`, pixel-centre coordinates), so its
    /// value owes nothing to the border mode beyond the kernel's reach.
    pub mask: Option<Array2<bool>>,
}

/// The Keys cubic-convolution weights for the four taps at offsets -1, 0, 1, 2 from
/// `floor(x)`, for fractional part `t` in `[0, 1)`, with `a = -0.5`.
#[inline]
pub fn keys_weights(t: f32) -> [f32; 4] {
    const A: f32 = -0.5;
    let t2 = t * t;
    let t3 = t2 * t;
    [
        A * (t3 - 2.0 * t2 + t),
        (A + 2.0) * t3 - (A + 3.0) * t2 + 1.0,
        -(A + 2.0) * t3 + (2.0 * A + 3.0) * t2 - A * t,
        A * (t2 - t3),
    ]
}

/// Mirrors an integer index into `0..n` about the edge pixel centres (`-1 -> 1`,
/// `n -> n - 2`), the whole-sample symmetric extension of [`Border::Reflect`]. Any `i`
/// is accepted; `n <= 1` maps everything to 0.
#[inline]
pub fn reflect_index(i: isize, n: usize) -> usize {
    let last = n as isize - 1;
    // the common case in convolution loops: no division
    if (0..=last).contains(&i) {
        return i as usize;
    }
    if last <= 0 {
        return 0;
    }
    let period = 2 * last;
    let mut k = i.rem_euclid(period);
    if k > last {
        k = period - k;
    }
    k as usize
}

/// Maps an integer index into `0..n` by the border mode; `None` for a constant border
/// outside. `n >= 1`.
#[inline]
fn border_index(i: isize, n: usize, border: Border) -> Option<usize> {
    let last = n as isize - 1;
    if (0..=last).contains(&i) {
        return Some(i as usize);
    }
    match border {
        Border::Constant(_) => None,
        Border::Replicate => Some(i.clamp(0, last) as usize),
        Border::Reflect => Some(reflect_index(i, n)),
    }
}

#[inline]
fn tap(src: &ArrayView2<'_, f32>, yi: isize, xi: isize, border: Border) -> f32 {
    let (h, w) = src.dim();
    match (border_index(yi, h, border), border_index(xi, w, border)) {
        (Some(y), Some(x)) => src[[y, x]],
        _ => match border {
            Border::Constant(c) => c,
            _ => 0.0,
        },
    }
}

/// Samples `src` at the real position `(x, y)` (pixel-centre coordinates). `src` must
/// be non-empty (checked by [`warp`]; an empty source reads the border constant or 0).
#[inline]
pub fn sample(src: &ArrayView2<'_, f32>, x: f64, y: f64, interp: Interpolation, border: Border) -> f32 {
    let (h, w) = src.dim();
    if h == 0 || w == 0 {
        return match border {
            Border::Constant(c) => c,
            _ => 0.0,
        };
    }
    match interp {
        Interpolation::Nearest => tap(src, y.round() as isize, x.round() as isize, border),
        Interpolation::Bilinear => {
            let (xf, yf) = (x.floor(), y.floor());
            let (tx, ty) = ((x - xf) as f32, (y - yf) as f32);
            let (xi, yi) = (xf as isize, yf as isize);
            if xi >= 0 && yi >= 0 && xi + 1 < w as isize && yi + 1 < h as isize {
                let (xu, yu) = (xi as usize, yi as usize);
                let a = src[[yu, xu]];
                let b = src[[yu, xu + 1]];
                let c = src[[yu + 1, xu]];
                let d = src[[yu + 1, xu + 1]];
                return (a * (1.0 - tx) + b * tx) * (1.0 - ty) + (c * (1.0 - tx) + d * tx) * ty;
            }
            let a = tap(src, yi, xi, border);
            let b = tap(src, yi, xi + 1, border);
            let c = tap(src, yi + 1, xi, border);
            let d = tap(src, yi + 1, xi + 1, border);
            (a * (1.0 - tx) + b * tx) * (1.0 - ty) + (c * (1.0 - tx) + d * tx) * ty
        }
        Interpolation::Bicubic => {
            let (xf, yf) = (x.floor(), y.floor());
            let wx = keys_weights((x - xf) as f32);
            let wy = keys_weights((y - yf) as f32);
            let (xi, yi) = (xf as isize, yf as isize);
            let mut acc = 0.0;
            if xi >= 1 && yi >= 1 && xi + 2 < w as isize && yi + 2 < h as isize {
                let (xu, yu) = (xi as usize - 1, yi as usize - 1);
                for (j, wyj) in wy.iter().enumerate() {
                    let row = src.row(yu + j);
                    let mut r = 0.0;
                    for (i, wxi) in wx.iter().enumerate() {
                        r += wxi * row[xu + i];
                    }
                    acc += wyj * r;
                }
                return acc;
            }
            for (j, wyj) in wy.iter().enumerate() {
                let mut r = 0.0;
                for (i, wxi) in wx.iter().enumerate() {
                    r += wxi * tap(src, yi - 1 + j as isize, xi - 1 + i as isize, border);
                }
                acc += wyj * r;
            }
            acc
        }
    }
}

/// Warps `src` by `h` onto an output grid of `out_dim = (rows, cols)`:
/// `out(x) = src(h x)` at every output pixel centre `x`.
///
/// Output pixels whose `h x` is at infinity read the border constant (or 0) and are
/// invalid in the mask. Parallel over output rows.
///
/// ```
/// use imaging::{geometry::Transform, warp::{warp, WarpOptions}};
/// let mut img = ndarray::Array2::<f32>::zeros((8, 8));
/// img[[3, 4]] = 255.0;
/// // out(x) = img(x + (1, 0)): the impulse moves one pixel left, to column 3
/// let out = warp(img.view(), &Transform::translation(1.0, 0.0), (8, 8), &WarpOptions::default()).unwrap();
/// assert!((out.image[[3, 3]] - 255.0).abs() < 1e-3);
/// ```
pub fn warp(
    src: ArrayView2<'_, f32>,
    h: &Transform,
    out_dim: (usize, usize),
    opts: &WarpOptions,
) -> Result<Warped> {
    validate(src, "warp source")?;
    if out_dim.0 == 0 || out_dim.1 == 0 {
        return Err(Error::Empty {
            what: "warp output size",
        });
    }
    let (sh, sw) = src.dim();
    let (xmax, ymax) = ((sw - 1) as f64, (sh - 1) as f64);
    let fill = match opts.border {
        Border::Constant(c) => c,
        _ => 0.0,
    };
    let mut image = Image::zeros(out_dim);
    let mut mask = Array2::from_elem(if opts.mask { out_dim } else { (0, 0) }, false);
    let rows_img = image.axis_iter_mut(Axis(0)).into_par_iter();
    let fill_row = |y: usize,
                    row: &mut ndarray::ArrayViewMut1<'_, f32>,
                    mut mrow: Option<ndarray::ArrayViewMut1<'_, bool>>| {
        for (x, v) in row.iter_mut().enumerate() {
            match h.try_apply(x as f64, y as f64) {
                Some((u, w)) => {
                    *v = sample(&src, u, w, opts.interpolation, opts.border);
                    if let Some(m) = mrow.as_mut() {
                        m[x] = (0.0..=xmax).contains(&u) && (0.0..=ymax).contains(&w);
                    }
                }
                None => *v = fill,
            }
        }
    };
    if opts.mask {
        rows_img
            .zip(mask.axis_iter_mut(Axis(0)).into_par_iter())
            .enumerate()
            .for_each(|(y, (mut row, mrow))| fill_row(y, &mut row, Some(mrow)));
    } else {
        rows_img
            .enumerate()
            .for_each(|(y, mut row)| fill_row(y, &mut row, None));
    }
    Ok(Warped {
        image,
        mask: opts.mask.then_some(mask),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn smooth(h: usize, w: usize) -> Image {
        Image::from_shape_fn((h, w), |(y, x)| {
            let (x, y) = (x as f32, y as f32);
            128.0 + 60.0 * (0.21 * x + 0.05 * y).sin() + 40.0 * (0.13 * y - 0.07 * x).cos()
        })
    }

    #[test]
    fn keys_weights_sum_to_one_and_interpolate() {
        for &t in &[0.0, 0.25, 0.5, 0.9] {
            let w = keys_weights(t);
            assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        }
        assert_eq!(keys_weights(0.0), [0.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn impulse_lands_where_convention_says() {
        // moving has an impulse at (x=10, y=7); reference content at x is at H x in moving,
        // so warping moving by H = translation(3, -2) puts the impulse at (7, 9).
        let mut mov = Image::zeros((20, 20));
        mov[[7, 10]] = 255.0;
        for interp in [
            Interpolation::Nearest,
            Interpolation::Bilinear,
            Interpolation::Bicubic,
        ] {
            let opts = WarpOptions {
                interpolation: interp,
                ..Default::default()
            };
            let out = warp(mov.view(), &Transform::translation(3.0, -2.0), (20, 20), &opts).unwrap();
            let (mut best, mut at) = (f32::MIN, (0, 0));
            for ((y, x), &v) in out.image.indexed_iter() {
                if v > best {
                    best = v;
                    at = (x, y);
                }
            }
            assert_eq!(at, (7, 9), "{interp:?}");
            assert!((best - 255.0).abs() < 1e-3);
        }
    }

    #[test]
    fn warp_round_trip_recovers_image_inside_valid_region() {
        let img = smooth(96, 96);
        let h = Transform::affine(1.03, 0.04, -0.03, 0.98, 2.3, -1.7).about_point(48.0, 48.0);
        let opts = WarpOptions {
            mask: true,
            ..Default::default()
        };
        let fwd = warp(img.view(), &h, (96, 96), &opts).unwrap();
        let back = warp(fwd.image.view(), &h.inverse().unwrap(), (96, 96), &opts).unwrap();
        let mask = back.mask.unwrap();
        let (mut n, mut sse) = (0usize, 0.0f64);
        for y in 8..88 {
            for x in 8..88 {
                // valid in both passes: the point and its image stay well inside
                let (u, v) = h.inverse().unwrap().apply(x as f64, y as f64).unwrap();
                if mask[[y, x]] && (4.0..91.0).contains(&u) && (4.0..91.0).contains(&v) {
                    let d = (back.image[[y, x]] - img[[y, x]]) as f64;
                    sse += d * d;
                    n += 1;
                }
            }
        }
        let rmse = (sse / n as f64).sqrt();
        assert!(n > 4000);
        // bicubic twice on a smooth signal: well under one grey level
        assert!(rmse < 0.5, "round-trip rmse {rmse}");
    }

    #[test]
    fn mask_marks_pixels_that_mapped_inside() {
        let img = smooth(10, 10);
        let opts = WarpOptions {
            mask: true,
            border: Border::Constant(0.0),
            ..Default::default()
        };
        let out = warp(img.view(), &Transform::translation(5.0, 0.0), (10, 10), &opts).unwrap();
        let m = out.mask.unwrap();
        assert!(m[[0, 4]] && !m[[0, 5]]);
    }

    #[test]
    fn reflect_and_replicate_borders() {
        assert_eq!(border_index(-1, 5, Border::Reflect), Some(1));
        assert_eq!(border_index(5, 5, Border::Reflect), Some(3));
        assert_eq!(border_index(-3, 5, Border::Replicate), Some(0));
        assert_eq!(border_index(-3, 5, Border::Constant(0.0)), None);
        assert_eq!(border_index(7, 1, Border::Reflect), Some(0));
    }

    #[test]
    fn bad_input_is_an_error() {
        let e = Image::zeros((0, 0));
        assert!(warp(e.view(), &Transform::identity(), (4, 4), &WarpOptions::default()).is_err());
        let img = smooth(4, 4);
        assert!(
            warp(
                img.view(),
                &Transform::identity(),
                (0, 4),
                &WarpOptions::default()
            )
            .is_err()
        );
    }
}
