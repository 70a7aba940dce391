//! A circulant (Fourier-domain) preconditioner for the regularised normal equations,
//! after Nguyen, Milanfar & Golub (2001, "A computationally efficient superresolution
//! image reconstruction algorithm").
//!
//! For a burst whose sub-pixel sample positions cover the HR grid roughly uniformly,
//! the data Hessian `Σ_k H_k^T W_k H_k` is close to the shift-invariant operator with
//! transfer function
//!
//! ```text
//! D(f) = a · |B(f_x)|² |B(f_y)|² · K(f_x) K(f_y),     a = Σ_k Σ_u W_k(u) / N_HR
//! ```
//!
//! (`a`: data samples per HR pixel, `B` the PSF's transfer function, `K` the power
//! transfer of the interpolation kernel averaged over sub-pixel offsets). The BTV term
//! near its quadratic regime has the transfer function
//! `R(f) = Σ_{d ≠ 0, |d|∞ <= P} α^{|d|₁} (1 - cos 2π f·d)` times its mean
//! half-quadratic weight, and Tikhonov `4 - 2 cos 2π f_x - 2 cos 2π f_y`. The
//! preconditioner applies `1 / (D + c_R R + μ L + floor · a)` by FFT: two 2-D FFTs
//! of the HR grid per application, no operator calls.

use std::sync::Arc;

use imaging::Image;
use imaging::warp::{Interpolation, keys_weights};
use ndarray::Array2;
use rayon::prelude::*;
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

use crate::psf::Kernel;

/// Sub-pixel offsets averaged for the interpolation's power transfer `K(f)`.
const INTERPOLATION_PHASES: usize = 16;

/// The shift-invariant model the preconditioner inverts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SpectralModel {
    /// Data samples (weights) per HR pixel, `a`.
    pub samples_per_pixel: f64,
    /// Coefficient of the BTV transfer function `R(f)` (weight times mean curvature).
    pub prior: f64,
    /// BTV window half-size `P`.
    pub window: usize,
    /// BTV decay `α`.
    pub decay: f64,
    /// Tikhonov weight `μ`.
    pub tikhonov: f64,
    /// Floor of the symbol's denominator, as a fraction of `a`, so that frequencies
    /// neither the data nor the prior constrain are not amplified without bound.
    pub floor: f64,
}

/// `1 / (D + c_R R + μ L + floor · a)` applied by FFT.
pub(crate) struct Preconditioner {
    dim: (usize, usize),
    /// Row-major `h x w` symbol.
    symbol: Vec<f32>,
    row_fwd: Arc<dyn Fft<f32>>,
    row_inv: Arc<dyn Fft<f32>>,
    col_fwd: Arc<dyn Fft<f32>>,
    col_inv: Arc<dyn Fft<f32>>,
}

impl std::fmt::Debug for Preconditioner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Preconditioner").field("dim", &self.dim).finish()
    }
}

/// `|B(f)|²` of a symmetric kernel at the `n` DFT frequencies.
fn kernel_power(kernel: &Kernel, n: usize) -> Vec<f64> {
    let taps = kernel.taps();
    let r = kernel.radius();
    (0..n)
        .map(|i| {
            let w = std::f64::consts::TAU * i as f64 / n as f64;
            let mut t = taps.get(r).copied().unwrap_or(1.0) as f64;
            for j in 1..=r {
                t += 2.0 * taps.get(r + j).copied().unwrap_or(0.0) as f64 * (w * j as f64).cos();
            }
            t * t
        })
        .collect()
}

/// The power transfer of sampling with `interp` at a uniformly random sub-pixel
/// offset, at the `n` DFT frequencies.
fn interpolation_power(interp: Interpolation, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| {
            let w = std::f64::consts::TAU * i as f64 / n as f64;
            let mut acc = 0.0;
            for p in 0..INTERPOLATION_PHASES {
                let t = (p as f64 + 0.5) / INTERPOLATION_PHASES as f64;
                let (taps, first): (Vec<f64>, f64) = match interp {
                    Interpolation::Nearest => (vec![1.0], 0.0),
                    Interpolation::Bilinear => (vec![1.0 - t, t], 0.0),
                    Interpolation::Bicubic => {
                        (keys_weights(t as f32).iter().map(|&v| v as f64).collect(), -1.0)
                    }
                };
                let (mut re, mut im) = (0.0, 0.0);
                for (j, v) in taps.iter().enumerate() {
                    let ph = w * (first + j as f64);
                    re += v * ph.cos();
                    im -= v * ph.sin();
                }
                acc += re * re + im * im;
            }
            acc / INTERPOLATION_PHASES as f64
        })
        .collect()
}

impl Preconditioner {
    /// The preconditioner of `model` on an HR grid of `dim` for the PSF `kernel` and
    /// sampling `interp`.
    pub(crate) fn new(
        dim: (usize, usize),
        kernel: &Kernel,
        interp: Interpolation,
        model: &SpectralModel,
    ) -> Self {
        let (h, w) = dim;
        let (bx, by) = (kernel_power(kernel, w), kernel_power(kernel, h));
        let (kx, ky) = (interpolation_power(interp, w), interpolation_power(interp, h));
        let a = model.samples_per_pixel;
        let p = model.window as isize;
        let mut offsets = Vec::new();
        for m in -p..=p {
            for l in -p..=p {
                if l != 0 || m != 0 {
                    offsets.push((l as f64, m as f64, model.decay.powi((l.abs() + m.abs()) as i32)));
                }
            }
        }
        let tau = std::f64::consts::TAU;
        let symbol: Vec<f32> = (0..h * w)
            .into_par_iter()
            .map(|i| {
                let (v, u) = (i / w, i % w);
                let (fx, fy) = (u as f64 / w as f64, v as f64 / h as f64);
                let data = a * bx[u] * kx[u] * by[v] * ky[v];
                let prior = if model.prior > 0.0 {
                    model.prior
                        * offsets
                            .iter()
                            .map(|&(l, m, wt)| wt * (1.0 - (tau * (fx * l + fy * m)).cos()))
                            .sum::<f64>()
                } else {
                    0.0
                };
                let tik = model.tikhonov * (4.0 - 2.0 * (tau * fx).cos() - 2.0 * (tau * fy).cos());
                (1.0 / (data + prior + tik + model.floor * a)) as f32
            })
            .collect();
        let mut planner = FftPlanner::<f32>::new();
        Preconditioner {
            dim,
            symbol,
            row_fwd: planner.plan_fft_forward(w),
            row_inv: planner.plan_fft_inverse(w),
            col_fwd: planner.plan_fft_forward(h),
            col_inv: planner.plan_fft_inverse(h),
        }
    }

    /// `P g`. Returns `g` unchanged if its size differs from the grid.
    pub(crate) fn apply(&self, g: &Image) -> Image {
        let (h, w) = self.dim;
        if g.dim() != self.dim {
            return g.clone();
        }
        // rows: forward FFT of each row
        let mut rows: Vec<Complex32> = g.iter().map(|&v| Complex32::new(v, 0.0)).collect();
        fft_lines(&mut rows, w, &self.row_fwd);
        // columns: transpose, FFT, scale by the symbol, inverse FFT, transpose back
        let mut cols = transpose(&rows, h, w);
        fft_lines(&mut cols, h, &self.col_fwd);
        cols.par_chunks_mut(h).enumerate().for_each(|(u, col)| {
            for (v, c) in col.iter_mut().enumerate() {
                *c *= self.symbol[v * w + u];
            }
        });
        fft_lines(&mut cols, h, &self.col_inv);
        let mut rows = transpose(&cols, w, h);
        fft_lines(&mut rows, w, &self.row_inv);
        let norm = 1.0 / (h * w) as f32;
        Array2::from_shape_vec(self.dim, rows.iter().map(|c| c.re * norm).collect())
            .unwrap_or_else(|_| g.clone())
    }
}

/// In-place FFT of consecutive lines of length `n` (parallel over lines).
fn fft_lines(data: &mut [Complex32], n: usize, fft: &Arc<dyn Fft<f32>>) {
    if n == 0 {
        return;
    }
    let lines = data.len() / n;
    let per = lines.div_ceil(rayon::current_num_threads().max(1)).max(1);
    data.par_chunks_mut(per * n).for_each(|chunk| {
        let mut scratch = vec![Complex32::new(0.0, 0.0); fft.get_inplace_scratch_len()];
        for line in chunk.chunks_exact_mut(n) {
            fft.process_with_scratch(line, &mut scratch);
        }
    });
}

/// Transpose of a row-major `rows x cols` buffer.
fn transpose(src: &[Complex32], rows: usize, cols: usize) -> Vec<Complex32> {
    let mut out = vec![Complex32::new(0.0, 0.0); rows * cols];
    out.par_chunks_mut(rows.max(1)).enumerate().for_each(|(c, line)| {
        for (r, o) in line.iter_mut().enumerate() {
            *o = src[r * cols + c];
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::psf::Psf;

    #[test]
    fn inverts_its_own_model() {
        // a constant image sees only the DC term: P 1 = 1 / (a (1 + floor))
        let k = Kernel::new(&Psf::Gaussian { sigma: 1.0 }).unwrap();
        let model = SpectralModel {
            samples_per_pixel: 2.5,
            prior: 0.1,
            window: 2,
            decay: 0.7,
            tikhonov: 0.01,
            floor: 1e-3,
        };
        let p = Preconditioner::new((12, 20), &k, Interpolation::Bicubic, &model);
        let one = Image::from_elem((12, 20), 1.0);
        let out = p.apply(&one);
        let expect = 1.0 / (2.5 * (1.0 + 1e-3));
        assert!(
            out.iter().all(|v| (v - expect as f32).abs() < 1e-4),
            "{}",
            out[[0, 0]]
        );
        // symmetric positive definite: <x, P x> > 0 and <x, P y> = <P x, y>
        let x = Image::from_shape_fn((12, 20), |(y, x)| ((x * 7 + y * 3) % 11) as f32 - 5.0);
        let y = Image::from_shape_fn((12, 20), |(y, x)| ((x * 5 + y * 2) % 7) as f32 - 3.0);
        let (px, py) = (p.apply(&x), p.apply(&y));
        let dot = |a: &Image, b: &Image| a.iter().zip(b.iter()).map(|(a, b)| (a * b) as f64).sum::<f64>();
        assert!(dot(&x, &px) > 0.0);
        assert!((dot(&x, &py) - dot(&px, &y)).abs() < 1e-3 * dot(&x, &px).abs());
    }

    #[test]
    fn bicubic_power_is_one_at_dc_and_falls() {
        let k = interpolation_power(Interpolation::Bicubic, 16);
        assert!((k[0] - 1.0).abs() < 1e-9);
        assert!(k[8] < k[4] && k[4] < k[0]);
    }
}
