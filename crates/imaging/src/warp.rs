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

/// `floor(v)` as an index, for the sample positions of a warp (`|v|` far below
/// `2^53`). A conversion and a compare: `f64::floor` is a libm call on x86-64 CPUs
/// without SSE4.1, and warps take it twice per output pixel. Non-finite `v` saturates.
#[inline]
fn floor_index(v: f64) -> isize {
    let t = v as isize;
    if (t as f64) > v { t - 1 } else { t }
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
            let (xi, yi) = (floor_index(x), floor_index(y));
            let (tx, ty) = ((x - xi as f64) as f32, (y - yi as f64) as f32);
            if xi >= 0 && yi >= 0 && xi + 1 < w as isize && yi + 1 < h as isize {
                let (xu, yu) = (xi as usize, yi as usize);
                // a standard-layout source reads both rows' pairs as slices (no 2-D
                // index arithmetic per tap)
                let i = yu * w + xu;
                let ((a, b), (c, d)) =
                    match src.as_slice().map(|s| (s.get(i..i + 2), s.get(i + w..i + w + 2))) {
                        Some((Some(&[a, b]), Some(&[c, d]))) => ((a, b), (c, d)),
                        _ => (
                            (src[[yu, xu]], src[[yu, xu + 1]]),
                            (src[[yu + 1, xu]], src[[yu + 1, xu + 1]]),
                        ),
                    };
                return (a * (1.0 - tx) + b * tx) * (1.0 - ty) + (c * (1.0 - tx) + d * tx) * ty;
            }
            let a = tap(src, yi, xi, border);
            let b = tap(src, yi, xi + 1, border);
            let c = tap(src, yi + 1, xi, border);
            let d = tap(src, yi + 1, xi + 1, border);
            (a * (1.0 - tx) + b * tx) * (1.0 - ty) + (c * (1.0 - tx) + d * tx) * ty
        }
        Interpolation::Bicubic => {
            let (xi, yi) = (floor_index(x), floor_index(y));
            let wx = keys_weights((x - xi as f64) as f32);
            let wy = keys_weights((y - yi as f64) as f32);
            let mut acc = 0.0;
            if xi >= 1 && yi >= 1 && xi + 2 < w as isize && yi + 2 < h as isize {
                let (xu, yu) = (xi as usize - 1, yi as usize - 1);
                if let Some(data) = src.as_slice() {
                    return bicubic_interior(data, w, yu * w + xu, &wx, &wy);
                }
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

/// The 4x4 Keys sum of a standard-layout source of width `w` whose top-left tap is
/// `data[base]` (all taps inside): the column sums first (one 4-wide vector operation
/// per source row), then their dot product with the x weights.
#[inline(always)]
fn bicubic_interior(data: &[f32], w: usize, base: usize, wx: &[f32; 4], wy: &[f32; 4]) -> f32 {
    let mut col = [0.0f32; 4];
    for (j, &wyj) in wy.iter().enumerate() {
        let start = base + j * w;
        if let Some(t) = data.get(start..start + 4) {
            for (c, &v) in col.iter_mut().zip(t) {
                *c += wyj * v;
            }
        }
    }
    (col[0] * wx[0] + col[1] * wx[1]) + (col[2] * wx[2] + col[3] * wx[3])
}

/// Output pixels whose weights [`bicubic_affine_row`] computes together.
const WARP_LANES: usize = 8;

/// The hot loop of registration: one output row of an affine bicubic warp from a
/// standard-layout source, `out[x] = src(ax x + u0, cx x + v0)`. Positions and Keys
/// weights are computed for [`WARP_LANES`] pixels at a time (structure of arrays, so
/// they vectorise); interior samples then read four contiguous taps per source row,
/// samples near the border go through [`sample`].
fn bicubic_affine_row(
    src: &ArrayView2<'_, f32>,
    data: &[f32],
    affine: (f64, f64, f64, f64),
    out: &mut [f32],
    border: Border,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 support was detected at run time just above.
        return unsafe { bicubic_affine_row_avx2(src, data, affine, out, border) };
    }
    bicubic_affine_row_body(src, data, affine, out, border)
}

/// [`bicubic_affine_row_body`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn bicubic_affine_row_avx2(
    src: &ArrayView2<'_, f32>,
    data: &[f32],
    affine: (f64, f64, f64, f64),
    out: &mut [f32],
    border: Border,
) {
    bicubic_affine_row_body(src, data, affine, out, border)
}

#[inline(always)]
fn bicubic_affine_row_body(
    src: &ArrayView2<'_, f32>,
    data: &[f32],
    (ax, u0, cx, v0): (f64, f64, f64, f64),
    out: &mut [f32],
    border: Border,
) {
    let (h, w) = src.dim();
    let (wi, hi) = (w as isize, h as isize);
    for (c, chunk) in out.chunks_mut(WARP_LANES).enumerate() {
        let x0 = c * WARP_LANES;
        let mut base = [0usize; WARP_LANES];
        let mut inside = [false; WARP_LANES];
        let mut pos = [(0.0f64, 0.0f64); WARP_LANES];
        let (mut tx, mut ty) = ([0.0f32; WARP_LANES], [0.0f32; WARP_LANES]);
        for l in 0..WARP_LANES {
            let x = (x0 + l) as f64;
            let (u, v) = (ax * x + u0, cx * x + v0);
            let (xi, yi) = (floor_index(u), floor_index(v));
            pos[l] = (u, v);
            tx[l] = (u - xi as f64) as f32;
            ty[l] = (v - yi as f64) as f32;
            inside[l] = xi >= 1 && yi >= 1 && xi + 2 < wi && yi + 2 < hi;
            base[l] = if inside[l] {
                (yi as usize - 1) * w + xi as usize - 1
            } else {
                0
            };
        }
        let (mut wx, mut wy) = ([[0.0f32; 4]; WARP_LANES], [[0.0f32; 4]; WARP_LANES]);
        for l in 0..WARP_LANES {
            wx[l] = keys_weights(tx[l]);
            wy[l] = keys_weights(ty[l]);
        }
        for (l, o) in chunk.iter_mut().enumerate() {
            if !inside[l] {
                *o = sample(src, pos[l].0, pos[l].1, Interpolation::Bicubic, border);
                continue;
            }
            *o = bicubic_interior(data, w, base[l], &wx[l], &wy[l]);
        }
    }
}

/// Fills one output row `y`: `row[x] = src(h (x, y))`, and the validity mask if
/// given. Affine transforms step the source position by the first column of `h`
/// (no division per pixel); projective ones divide per pixel.
fn warp_row(
    src: &ArrayView2<'_, f32>,
    h: &Transform,
    y: usize,
    row: &mut ndarray::ArrayViewMut1<'_, f32>,
    mut mrow: Option<ndarray::ArrayViewMut1<'_, bool>>,
    opts: &WarpOptions,
) {
    let (sh, sw) = src.dim();
    let (xmax, ymax) = ((sw - 1) as f64, (sh - 1) as f64);
    let fill = match opts.border {
        Border::Constant(c) => c,
        _ => 0.0,
    };
    let m = h.matrix();
    let affine = m[2][0] == 0.0 && m[2][1] == 0.0 && m[2][2] == 1.0;
    let yf = y as f64;
    let (u0, v0) = (m[0][1] * yf + m[0][2], m[1][1] * yf + m[1][2]);
    if affine
        && mrow.is_none()
        && opts.interpolation == Interpolation::Bicubic
        && let (Some(data), Some(out)) = (src.as_slice(), row.as_slice_mut())
    {
        bicubic_affine_row(src, data, (m[0][0], u0, m[1][0], v0), out, opts.border);
        return;
    }
    for (x, v) in row.iter_mut().enumerate() {
        let pos = if affine {
            let xf = x as f64;
            Some((m[0][0] * xf + u0, m[1][0] * xf + v0))
        } else {
            h.try_apply(x as f64, yf)
        };
        match pos {
            Some((u, w)) => {
                *v = sample(src, u, w, opts.interpolation, opts.border);
                if let Some(mr) = mrow.as_mut() {
                    mr[x] = (0.0..=xmax).contains(&u) && (0.0..=ymax).contains(&w);
                }
            }
            None => {
                *v = fill;
                if let Some(mr) = mrow.as_mut() {
                    mr[x] = false;
                }
            }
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
    let mut image = Image::zeros(out_dim);
    if !opts.mask {
        fill_rows(&src, h, image.view_mut(), opts);
        return Ok(Warped { image, mask: None });
    }
    let mut mask = Array2::from_elem(out_dim, false);
    image
        .axis_iter_mut(Axis(0))
        .into_par_iter()
        .zip(mask.axis_iter_mut(Axis(0)).into_par_iter())
        .enumerate()
        .for_each(|(y, (mut row, mrow))| warp_row(&src, h, y, &mut row, Some(mrow), opts));
    Ok(Warped {
        image,
        mask: Some(mask),
    })
}

fn fill_rows(
    src: &ArrayView2<'_, f32>,
    h: &Transform,
    mut out: ndarray::ArrayViewMut2<'_, f32>,
    opts: &WarpOptions,
) {
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| warp_row(src, h, y, &mut row, None, opts));
}

/// As [`warp`] without the mask, into a caller-provided image of the output size, so
/// iterative callers (registration) need not allocate one per iteration.
///
/// Errors: empty or non-finite source, empty output.
pub fn warp_into(src: ArrayView2<'_, f32>, h: &Transform, out: &mut Image, opts: &WarpOptions) -> Result<()> {
    validate(src, "warp source")?;
    if out.is_empty() {
        return Err(Error::Empty {
            what: "warp output size",
        });
    }
    fill_rows(&src, h, out.view_mut(), opts);
    Ok(())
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
    fn floor_index_is_floor() {
        for v in [-2.5, -2.0, -1e-9, -0.0, 0.0, 0.3, 1.0, 7.999, 1e6 + 0.5] {
            assert_eq!(floor_index(v), v.floor() as isize, "{v}");
        }
    }

    #[test]
    fn warp_into_matches_warp_and_affine_matches_projective_path() {
        let img = smooth(40, 50);
        let h = Transform::affine(1.01, 0.02, -0.015, 0.99, 2.3, -1.7);
        let opts = WarpOptions::default();
        let a = warp(img.view(), &h, (30, 45), &opts).unwrap().image;
        let mut b = Image::zeros((30, 45));
        warp_into(img.view(), &h, &mut b, &opts).unwrap();
        assert_eq!(a, b);
        // a negligible perspective term takes the per-pixel division path, which
        // must agree
        let mut m = *h.matrix();
        m[2][0] = 1e-12;
        let hp = Transform::from_matrix(m).unwrap();
        let c = warp(img.view(), &hp, (30, 45), &opts).unwrap().image;
        let worst = a
            .iter()
            .zip(c.iter())
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-3, "{worst}");
        assert!(warp_into(img.view(), &h, &mut Image::zeros((0, 3)), &opts).is_err());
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
