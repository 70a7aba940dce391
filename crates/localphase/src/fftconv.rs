//! The FFT convolution path (any orientation), with `rustfft`.
//!
//! The image, minus its mean (which keeps the single-precision transform accurate; the
//! mean's response `mean * sum(g)` is added back, and is zero for zero-mean filters), is
//! extended by reflection (see [`crate::border`]) to `Ph x Pw` with
//! `Ph >= H + 2 ry_max`, `Pw >= W + 2 rx_max` rounded up to a product of 2, 3 and 5. It is
//! transformed **once**; each filter then costs one pointwise product with its cached
//! kernel spectrum and one inverse transform. Because the padding is at least the kernel
//! radius on every side, the circular convolution equals the linear one over the image
//! region: no wrap-around reaches the output.
//!
//! The spectrum is kept transposed (`[kx][ky]`) so that both 1-D passes run on contiguous
//! rows; the inverse transforms only the `H` rows that are kept in its second pass.
//!
//! FLOPs: a complex 1-D FFT of length `n` is counted as `5 n log2 n`, so a 2-D transform
//! of `Ph x Pw` costs `5 Ph Pw log2(Ph Pw)`; the product 6 FLOPs per padded pixel.

use std::sync::Arc;

use ndarray::{Array2, ArrayView2};
use num_complex::Complex32;
use rayon::prelude::*;
use rustfft::{Fft, FftPlanner};

use crate::border::reflect_index;

/// Rows handed to one rayon task in the batched 1-D transforms: enough to amortise the
/// task overhead, few enough to balance two to eight cores on 256..2048-row images.
const ROWS_PER_TASK: usize = 16;

/// Side of the square tiles of the blocked transpose: 32 x 32 complex f32 = 8 KiB, two
/// tiles fit in L1.
const TILE: usize = 32;

/// The smallest integer `>= n` whose only prime factors are 2, 3 and 5.
pub(crate) fn next_fast_len(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut k = m;
        for p in [2, 3, 5] {
            while k.is_multiple_of(p) {
                k /= p;
            }
        }
        if k == 1 {
            return m;
        }
        m += 1;
    }
}

/// The padded geometry of one image size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct FftGeometry {
    /// Image rows and columns.
    pub h: usize,
    pub w: usize,
    /// Padding before the image (rows, columns).
    pub top: usize,
    pub left: usize,
    /// Padded rows and columns.
    pub ph: usize,
    pub pw: usize,
}

impl FftGeometry {
    /// The geometry for an `h x w` image and kernels of radii up to `(rx, ry)`.
    pub fn new(h: usize, w: usize, rx: usize, ry: usize) -> Self {
        Self {
            h,
            w,
            top: ry,
            left: rx,
            ph: next_fast_len(h + 2 * ry),
            pw: next_fast_len(w + 2 * rx),
        }
    }

    /// FLOPs of one 2-D transform.
    pub fn transform_flops(&self) -> f64 {
        let n = (self.ph * self.pw) as f64;
        5.0 * n * n.log2()
    }
}

/// Plans, geometry and cached kernel spectra for one image size.
pub(crate) struct FftEngine {
    pub geo: FftGeometry,
    fwd_row: Arc<dyn Fft<f32>>,
    fwd_col: Arc<dyn Fft<f32>>,
    inv_row: Arc<dyn Fft<f32>>,
    inv_col: Arc<dyn Fft<f32>>,
    /// One transposed (`pw x ph`) spectrum per FFT filter, scaled by `1 / (ph pw)`.
    spectra: Vec<Vec<Complex32>>,
}

/// Runs a batched 1-D transform over consecutive rows of length `fft.len()`, in parallel.
fn batched(fft: &Arc<dyn Fft<f32>>, data: &mut [Complex32]) {
    let n = fft.len();
    let scratch_len = fft.get_inplace_scratch_len();
    data.par_chunks_mut(n * ROWS_PER_TASK).for_each_init(
        || vec![Complex32::new(0.0, 0.0); scratch_len],
        |s, chunk| fft.process_with_scratch(chunk, s),
    );
}

/// Writes the transpose of the `dst_cols x cols` matrix `src` into `dst`
/// (`cols x dst_cols`): `dst[c][r] = src[r][c]`.
fn transpose(src: &[Complex32], cols: usize, dst_cols: usize, dst: &mut [Complex32]) {
    dst.par_chunks_mut(dst_cols * TILE)
        .enumerate()
        .for_each(|(band, block)| {
            let c0 = band * TILE;
            let nc = block.len() / dst_cols;
            for r0 in (0..dst_cols).step_by(TILE) {
                let r1 = (r0 + TILE).min(dst_cols);
                for dc in 0..nc {
                    let c = c0 + dc;
                    let drow = &mut block[dc * dst_cols..(dc + 1) * dst_cols];
                    for r in r0..r1 {
                        drow[r] = src[r * cols + c];
                    }
                }
            }
        });
}

impl FftEngine {
    /// Builds the plans and the spectra of `kernels` (each `[dy + ry, dx + rx]`, radii
    /// within those `geo` was made for).
    pub fn new(geo: FftGeometry, kernels: &[&Array2<Complex32>]) -> Self {
        let mut planner = FftPlanner::<f32>::new();
        let fwd_row = planner.plan_fft_forward(geo.pw);
        let fwd_col = planner.plan_fft_forward(geo.ph);
        let inv_row = planner.plan_fft_inverse(geo.pw);
        let inv_col = planner.plan_fft_inverse(geo.ph);
        let mut engine = Self {
            geo,
            fwd_row,
            fwd_col,
            inv_row,
            inv_col,
            spectra: Vec::new(),
        };
        let scale = 1.0 / (geo.ph * geo.pw) as f32;
        engine.spectra = kernels
            .par_iter()
            .map(|k| {
                let (kh, kw) = k.dim();
                let (ry, rx) = ((kh / 2) as isize, (kw / 2) as isize);
                let mut buf = vec![Complex32::new(0.0, 0.0); geo.ph * geo.pw];
                for ((iy, ix), v) in k.indexed_iter() {
                    let y = (iy as isize - ry).rem_euclid(geo.ph as isize) as usize;
                    let x = (ix as isize - rx).rem_euclid(geo.pw as isize) as usize;
                    buf[y * geo.pw + x] = v * scale;
                }
                engine.forward_2d(buf)
            })
            .collect();
        engine
    }

    /// 2-D forward transform of a `ph x pw` buffer; returns the transposed spectrum.
    fn forward_2d(&self, mut buf: Vec<Complex32>) -> Vec<Complex32> {
        let g = self.geo;
        batched(&self.fwd_row, &mut buf);
        let mut t = vec![Complex32::new(0.0, 0.0); g.ph * g.pw];
        transpose(&buf, g.pw, g.ph, &mut t);
        batched(&self.fwd_col, &mut t);
        t
    }

    /// The transposed spectrum of the reflect-padded `img - mean`.
    pub fn image_spectrum(&self, img: ArrayView2<'_, f32>, mean: f32) -> Vec<Complex32> {
        let g = self.geo;
        let mut buf = vec![Complex32::new(0.0, 0.0); g.ph * g.pw];
        buf.par_chunks_mut(g.pw).enumerate().for_each(|(i, row)| {
            let src = img.row(reflect_index(i as isize - g.top as isize, g.h));
            for (j, v) in row.iter_mut().enumerate() {
                *v = Complex32::new(src[reflect_index(j as isize - g.left as isize, g.w)] - mean, 0.0);
            }
        });
        self.forward_2d(buf)
    }

    /// Filters with FFT filter `idx`: `out = IFFT(spectrum * K_idx)` over the image region,
    /// plus `offset` (the response to the subtracted mean); `keep_im == false` zeroes the
    /// imaginary part (even filters). Row `k` of `out` receives image row
    /// `k * row_step`.
    pub fn apply_into(
        &self,
        spectrum: &[Complex32],
        idx: usize,
        offset: Complex32,
        keep_im: bool,
        out: &mut Array2<Complex32>,
        row_step: usize,
    ) {
        let g = self.geo;
        let Some(kspec) = self.spectra.get(idx) else {
            return;
        };
        let mut buf: Vec<Complex32> = spectrum
            .par_iter()
            .zip(kspec.par_iter())
            .map(|(a, b)| a * b)
            .collect();
        batched(&self.inv_col, &mut buf);
        let mut rows = vec![Complex32::new(0.0, 0.0); g.h * g.pw];
        // rows `top..top + h` of the (un-transposed) padded result
        transpose_rows(&buf, g, &mut rows);
        batched(&self.inv_row, &mut rows);
        out.outer_iter_mut()
            .into_par_iter()
            .zip(rows.par_chunks(g.pw).step_by(row_step.max(1)))
            .for_each(|(mut o, r)| {
                for (v, s) in o.iter_mut().zip(&r[g.left..g.left + g.w]) {
                    let s = s + offset;
                    *v = if keep_im { s } else { Complex32::new(s.re, 0.0) };
                }
            });
    }
}

/// From the transposed `pw x ph` buffer, writes rows `top..top + h` of its transpose into
/// `rows` (`h x pw`).
fn transpose_rows(buf: &[Complex32], g: FftGeometry, rows: &mut [Complex32]) {
    rows.par_chunks_mut(g.pw * TILE)
        .enumerate()
        .for_each(|(band, block)| {
            let y0 = band * TILE;
            let ny = block.len() / g.pw;
            for x0 in (0..g.pw).step_by(TILE) {
                let x1 = (x0 + TILE).min(g.pw);
                for dy in 0..ny {
                    let y = g.top + y0 + dy;
                    let drow = &mut block[dy * g.pw..(dy + 1) * g.pw];
                    for x in x0..x1 {
                        drow[x] = buf[x * g.ph + y];
                    }
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_lengths_have_small_factors() {
        assert_eq!(next_fast_len(536), 540);
        assert_eq!(next_fast_len(64), 64);
        assert_eq!(next_fast_len(97), 100);
        assert_eq!(next_fast_len(0), 1);
    }
}
