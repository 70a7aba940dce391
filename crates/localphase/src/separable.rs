//! The spatial separable convolution path.
//!
//! A Gabor filter whose envelope is aligned with the image axes and whose frequency lies
//! on an axis, `(wx, 0)` or `(0, wy)`, is the outer product of two 1-D kernels, e.g.
//! `g(x, y) = gy(y) * [gx(x) (e^{j wx x} - c)]` (the zero-mean correction folds into the
//! factor along the frequency). Each 1-D kernel `h[k]` has an even real part and an odd
//! imaginary part, so the pair of taps `+-k` costs one add, one subtract and two
//! multiply-adds: `s = e_k (u[-k] + u[+k]) + j o_k (u[-k] - u[+k])`.
//!
//! FLOPs per output pixel for a 1-D pass of radius `R`: real kernel on real input
//! `3R + 1`; complex kernel on real input, or real kernel on complex input, `6R + 2`;
//! complex kernel on complex input `12R + 4`.

use ndarray::{Array2, ArrayView2, Axis};
use num_complex::Complex32;
use rayon::prelude::*;

use crate::border::reflect_index;

/// A 1-D kernel `h[k] = even[|k|] + j sign(k) odd[|k|]`, `k in -R..=R`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SymKernel {
    /// Real part at `+-k`, `k = 0..=R`.
    pub even: Vec<f32>,
    /// Imaginary part at `+k` (minus it at `-k`), `k = 0..=R`; `None` for a real kernel.
    pub odd: Option<Vec<f32>>,
}

impl SymKernel {
    /// The normalised sampled Gaussian of width `sigma` and radius `r` times the carrier
    /// `e^{j omega k} - c` (`c` making the kernel sum to zero when `zero_mean`); with
    /// `keep_odd == false` only the real (cosine) part is kept.
    pub fn gabor(omega: f64, sigma: f64, r: usize, zero_mean: bool, keep_odd: bool) -> Self {
        let g: Vec<f64> = (0..=r)
            .map(|k| (-((k * k) as f64) / (2.0 * sigma * sigma)).exp())
            .collect();
        let z = g[0] + 2.0 * g[1..].iter().sum::<f64>();
        let dc = if zero_mean {
            (g[0] + 2.0 * (1..=r).map(|k| g[k] * (omega * k as f64).cos()).sum::<f64>()) / z
        } else {
            0.0
        };
        let even = (0..=r)
            .map(|k| (g[k] * ((omega * k as f64).cos() - dc) / z) as f32)
            .collect();
        let odd = (keep_odd && omega != 0.0).then(|| {
            (0..=r)
                .map(|k| (g[k] * (omega * k as f64).sin() / z) as f32)
                .collect()
        });
        Self { even, odd }
    }

    /// The kernel radius `R`.
    pub fn radius(&self) -> usize {
        self.even.len() - 1
    }

    /// Whether the kernel is real.
    pub fn is_real(&self) -> bool {
        self.odd.is_none()
    }
}

/// A real or complex image held as separate planes (vectorises better than interleaved).
#[derive(Debug, Clone)]
pub(crate) struct Planes {
    pub re: Array2<f32>,
    pub im: Option<Array2<f32>>,
}

/// Output pixels computed together in registers: 16 f32 = two AVX or four SSE vectors
/// per plane, so the taps' loop keeps its accumulators out of memory.
const LANES: usize = 16;

/// One chunk of a row pass: `re[i] = e0 p[c + i] + sum_j e_j (p[c + i - j] + p[c + i + j])`,
/// `im[i] = sum_j o_j (p[c + i - j] - p[c + i + j])`, for `i < n <= LANES`, `c` the centre
/// offset. `#[inline(always)]` so that the call with `n == LANES` vectorises fully.
#[inline(always)]
fn row_chunk(p: &[f32], c: usize, n: usize, k: &SymKernel, re: &mut [f32; LANES], im: &mut [f32; LANES]) {
    let r = k.radius();
    let centre = &p[c..c + n];
    for i in 0..n {
        re[i] = k.even[0] * centre[i];
        im[i] = 0.0;
    }
    match &k.odd {
        Some(odd) => {
            for j in 1..=r {
                let (a, b) = (&p[c - j..c - j + n], &p[c + j..c + j + n]);
                let (e, o) = (k.even[j], odd[j]);
                for i in 0..n {
                    re[i] += e * (a[i] + b[i]);
                    im[i] += o * (a[i] - b[i]);
                }
            }
        }
        None => {
            for j in 1..=r {
                let (a, b) = (&p[c - j..c - j + n], &p[c + j..c + j + n]);
                let e = k.even[j];
                for i in 0..n {
                    re[i] += e * (a[i] + b[i]);
                }
            }
        }
    }
}

/// All chunks of one row pass (see [`row_chunk`]); `p` is the reflect-padded row.
#[inline(always)]
fn row_chunks_body(
    p: &[f32],
    r: usize,
    w: usize,
    k: &SymKernel,
    out_re: &mut [f32],
    mut out_im: Option<&mut [f32]>,
) {
    let (mut cre, mut cim) = ([0.0f32; LANES], [0.0f32; LANES]);
    for x0 in (0..w).step_by(LANES) {
        let n = LANES.min(w - x0);
        if n == LANES {
            row_chunk(p, r + x0, LANES, k, &mut cre, &mut cim);
        } else {
            row_chunk(p, r + x0, n, k, &mut cre, &mut cim);
        }
        out_re[x0..x0 + n].copy_from_slice(&cre[..n]);
        if let Some(oi) = out_im.as_deref_mut() {
            oi[x0..x0 + n].copy_from_slice(&cim[..n]);
        }
    }
}

/// All chunks of one output row of a column pass (see [`col_chunk`]).
#[inline(always)]
fn col_chunks_body(
    rows_re: &[&[f32]],
    rows_im: Option<&[&[f32]]>,
    w: usize,
    k: &SymKernel,
    keep_im: bool,
    out_row: &mut [Complex32],
) {
    let (mut cre, mut cim) = ([0.0f32; LANES], [0.0f32; LANES]);
    for x0 in (0..w).step_by(LANES) {
        let n = LANES.min(w - x0);
        if n == LANES {
            col_chunk(rows_re, rows_im, x0, LANES, k, &mut cre, &mut cim);
        } else {
            col_chunk(rows_re, rows_im, x0, n, k, &mut cre, &mut cim);
        }
        for ((o, &a), &b) in out_row[x0..x0 + n].iter_mut().zip(&cre[..n]).zip(&cim[..n]) {
            *o = Complex32::new(a, if keep_im { b } else { 0.0 });
        }
    }
}

/// [`row_chunks_body`] compiled for AVX2 (twice the vector width of the x86-64 baseline).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn row_chunks_avx2(
    p: &[f32],
    r: usize,
    w: usize,
    k: &SymKernel,
    out_re: &mut [f32],
    out_im: Option<&mut [f32]>,
) {
    row_chunks_body(p, r, w, k, out_re, out_im)
}

/// [`col_chunks_body`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn col_chunks_avx2(
    rows_re: &[&[f32]],
    rows_im: Option<&[&[f32]]>,
    w: usize,
    k: &SymKernel,
    keep_im: bool,
    out_row: &mut [Complex32],
) {
    col_chunks_body(rows_re, rows_im, w, k, keep_im, out_row)
}

/// One row pass over a padded row, on the widest vector unit the CPU has.
fn row_chunks(p: &[f32], r: usize, w: usize, k: &SymKernel, out_re: &mut [f32], out_im: Option<&mut [f32]>) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 support was detected at run time just above.
        return unsafe { row_chunks_avx2(p, r, w, k, out_re, out_im) };
    }
    row_chunks_body(p, r, w, k, out_re, out_im)
}

/// One output row of a column pass, on the widest vector unit the CPU has.
fn col_chunks(
    rows_re: &[&[f32]],
    rows_im: Option<&[&[f32]]>,
    w: usize,
    k: &SymKernel,
    keep_im: bool,
    out_row: &mut [Complex32],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 support was detected at run time just above.
        return unsafe { col_chunks_avx2(rows_re, rows_im, w, k, keep_im, out_row) };
    }
    col_chunks_body(rows_re, rows_im, w, k, keep_im, out_row)
}

/// Convolves every row of a real image with `k` (reflect border), in parallel over rows.
pub(crate) fn row_pass(img: ArrayView2<'_, f32>, k: &SymKernel) -> Planes {
    let (h, w) = img.dim();
    let r = k.radius();
    let mut re = Array2::<f32>::zeros((h, w));
    let mut im = k.odd.as_ref().map(|_| Array2::<f32>::zeros((h, w)));
    let work = |padded: &mut Vec<f32>, y: usize, out_re: &mut [f32], out_im: Option<&mut [f32]>| {
        let row = img.row(y);
        // the interior is a plain copy; only the 2r border samples need reflecting
        match row.as_slice() {
            Some(src) => padded[r..r + w].copy_from_slice(src),
            None => padded[r..r + w]
                .iter_mut()
                .zip(row.iter())
                .for_each(|(p, &v)| *p = v),
        }
        for i in (0..r).chain(r + w..w + 2 * r) {
            padded[i] = row[reflect_index(i as isize - r as isize, w)];
        }
        row_chunks(padded, r, w, k, out_re, out_im);
    };
    let init = || vec![0.0f32; w + 2 * r];
    match im.as_mut() {
        Some(im) => re
            .axis_iter_mut(Axis(0))
            .into_par_iter()
            .zip(im.axis_iter_mut(Axis(0)).into_par_iter())
            .enumerate()
            .for_each_init(init, |padded, (y, (mut or, mut oi))| {
                if let (Some(or), Some(oi)) = (or.as_slice_mut(), oi.as_slice_mut()) {
                    work(padded, y, or, Some(oi));
                }
            }),
        None => re
            .axis_iter_mut(Axis(0))
            .into_par_iter()
            .enumerate()
            .for_each_init(init, |padded, (y, mut or)| {
                if let Some(or) = or.as_slice_mut() {
                    work(padded, y, or, None);
                }
            }),
    }
    Planes { re, im }
}

/// Row `y` of a standard-layout `h x w` array (built that way in this module; an empty
/// slice otherwise, which the callers' zips then skip).
#[inline]
fn row_slice(a: &Array2<f32>, y: usize, w: usize) -> &[f32] {
    a.as_slice()
        .and_then(|s| s.get(y * w..(y + 1) * w))
        .unwrap_or(&[])
}

/// One chunk of a column pass at columns `x0..x0 + n`: the rows of the taps are
/// `rows_re[j]` / `rows_im[j]` for offsets `j - r`, already reflected.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn col_chunk(
    rows_re: &[&[f32]],
    rows_im: Option<&[&[f32]]>,
    x0: usize,
    n: usize,
    k: &SymKernel,
    re: &mut [f32; LANES],
    im: &mut [f32; LANES],
) {
    let r = k.radius();
    let e = &k.even;
    let c = &rows_re[r][x0..x0 + n];
    for i in 0..n {
        re[i] = e[0] * c[i];
        im[i] = 0.0;
    }
    if let Some(ri) = rows_im {
        let c = &ri[r][x0..x0 + n];
        for i in 0..n {
            im[i] = e[0] * c[i];
        }
    }
    for j in 1..=r {
        let (ra, rb) = (&rows_re[r - j][x0..x0 + n], &rows_re[r + j][x0..x0 + n]);
        match (rows_im, &k.odd) {
            (None, None) => {
                for i in 0..n {
                    re[i] += e[j] * (ra[i] + rb[i]);
                }
            }
            (None, Some(o)) => {
                for i in 0..n {
                    re[i] += e[j] * (ra[i] + rb[i]);
                    im[i] += o[j] * (ra[i] - rb[i]);
                }
            }
            (Some(ri), None) => {
                let (ia, ib) = (&ri[r - j][x0..x0 + n], &ri[r + j][x0..x0 + n]);
                for i in 0..n {
                    re[i] += e[j] * (ra[i] + rb[i]);
                    im[i] += e[j] * (ia[i] + ib[i]);
                }
            }
            (Some(ri), Some(o)) => {
                let (ia, ib) = (&ri[r - j][x0..x0 + n], &ri[r + j][x0..x0 + n]);
                for i in 0..n {
                    re[i] += e[j] * (ra[i] + rb[i]) - o[j] * (ia[i] - ib[i]);
                    im[i] += e[j] * (ia[i] + ib[i]) + o[j] * (ra[i] - rb[i]);
                }
            }
        }
    }
}

/// Convolves the columns of `input` with `k` (reflect border) and writes the complex
/// result into `out` (`keep_im == false` zeroes the imaginary part: even filters) for
/// the image rows that are multiples of `row_step` (>= 1): row `i` of `out` is image
/// row `i * row_step`. Parallel over output rows; `out` has the input's width and
/// `ceil(h / row_step)` rows (more are left untouched).
pub(crate) fn col_pass_into(
    input: &Planes,
    k: &SymKernel,
    keep_im: bool,
    out: &mut Array2<Complex32>,
    row_step: usize,
) {
    let (h, w) = input.re.dim();
    let r = k.radius() as isize;
    let step = row_step.max(1);
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .map(|(i, row)| (i * step, row))
        .filter(|(y, _)| *y < h)
        .for_each(|(y, mut out_row)| {
            let Some(out_row) = out_row.as_slice_mut() else {
                return;
            };
            let taps = (-r..=r).map(move |j| reflect_index(y as isize + j, h));
            let rows_re: Vec<&[f32]> = taps.clone().map(|t| row_slice(&input.re, t, w)).collect();
            let rows_im: Option<Vec<&[f32]>> = input
                .im
                .as_ref()
                .map(|im| taps.map(|t| row_slice(im, t, w)).collect());
            if rows_re.iter().any(|s| s.len() != w) {
                return;
            }
            col_chunks(&rows_re, rows_im.as_deref(), w, k, keep_im, out_row);
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn direct_1d(signal: &[f32], k: &SymKernel, x: isize) -> Complex32 {
        let r = k.radius() as isize;
        let mut s = Complex32::new(0.0, 0.0);
        for j in -r..=r {
            let ju = j.unsigned_abs();
            let im = k.odd.as_ref().map_or(0.0, |o| o[ju] * j.signum() as f32);
            s += Complex32::new(k.even[ju], im) * signal[reflect_index(x - j, signal.len())];
        }
        s
    }

    #[test]
    fn passes_match_direct_convolution() {
        let img = Array2::from_shape_fn((9, 11), |(y, x)| ((x * 7 + y * 13) % 17) as f32 - 3.0);
        let kx = SymKernel::gabor(0.8, 1.5, 4, true, true);
        let ky = SymKernel::gabor(0.0, 2.0, 5, false, false);
        let rows = row_pass(img.view(), &kx);
        let mut out = Array2::zeros(img.dim());
        col_pass_into(&rows, &ky, true, &mut out, 1);
        for y in 0..9 {
            for x in 0..11 {
                // direct separable reference: rows first, then columns
                let mut s = Complex32::new(0.0, 0.0);
                for j in -5isize..=5 {
                    let yy = reflect_index(y as isize - j, 9);
                    let row: Vec<f32> = img.row(yy).to_vec();
                    s += direct_1d(&row, &kx, x as isize) * ky.even[j.unsigned_abs()];
                }
                assert!((s - out[[y, x]]).norm() < 1e-4, "{s} vs {}", out[[y, x]]);
            }
        }
    }
}
