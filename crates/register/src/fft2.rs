//! Two-dimensional FFTs (row/column passes over `rustfft`) in `f64`.
//!
//! The rows are transformed in place; the columns a few at a time, gathered into a
//! contiguous batch and scattered back, which reads each row's share as whole cache
//! lines (a full transpose of a power-of-two side strides through one cache set).
//! With the hot loops of [`crate::phasecorr`] on slices, one phase correlation of two
//! 256 x 256 images went from 5.9–7.0 to 4.2–4.9 ms and local phase's coarse
//! initialisation from 17–22 to 12–15 ms (`cargo bench -p register --
//! phase_correlation_256`, old and new builds taking turns, 2 cores), with every
//! registration's matrix unchanged to the last bit.

use std::sync::Arc;

use ndarray::Array2;
use num_complex::Complex64;
use rustfft::{Fft, FftPlanner};

/// Planned forward and inverse 2-D transforms of one size.
pub struct Fft2 {
    rows: usize,
    cols: usize,
    row_fwd: Arc<dyn Fft<f64>>,
    row_inv: Arc<dyn Fft<f64>>,
    col_fwd: Arc<dyn Fft<f64>>,
    col_inv: Arc<dyn Fft<f64>>,
}

impl Fft2 {
    /// Plans transforms for `(rows, cols)` arrays.
    pub fn new((rows, cols): (usize, usize)) -> Self {
        let mut p = FftPlanner::<f64>::new();
        Self {
            rows,
            cols,
            row_fwd: p.plan_fft_forward(cols.max(1)),
            row_inv: p.plan_fft_inverse(cols.max(1)),
            col_fwd: p.plan_fft_forward(rows.max(1)),
            col_inv: p.plan_fft_inverse(rows.max(1)),
        }
    }

    /// The planned size (rows, cols).
    pub fn dim(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    fn run(&self, a: &mut Array2<Complex64>, inverse: bool) {
        if a.dim() != (self.rows, self.cols) || a.is_empty() {
            return;
        }
        let (rf, cf) = if inverse {
            (&self.row_inv, &self.col_inv)
        } else {
            (&self.row_fwd, &self.col_fwd)
        };
        let (rows, cols) = (self.rows, self.cols);
        let mut scratch =
            vec![Complex64::new(0.0, 0.0); rf.get_inplace_scratch_len().max(cf.get_inplace_scratch_len())];
        if a.as_slice().is_none() {
            *a = a.as_standard_layout().into_owned();
        }
        let Some(buf) = a.as_slice_mut() else {
            return;
        };
        rf.process_with_scratch(buf, &mut scratch[..rf.get_inplace_scratch_len()]);
        // the column transforms run on a few columns at a time, gathered into a
        // contiguous batch: each row's share of a batch is one or two cache lines, where
        // a whole transpose strides by the row length
        let mut batch = vec![Complex64::new(0.0, 0.0); rows * COLUMN_BATCH];
        for x0 in (0..cols).step_by(COLUMN_BATCH) {
            let n = COLUMN_BATCH.min(cols - x0);
            for (y, row) in buf.chunks_exact(cols).enumerate() {
                for (k, &v) in row[x0..x0 + n].iter().enumerate() {
                    batch[k * rows + y] = v;
                }
            }
            cf.process_with_scratch(
                &mut batch[..n * rows],
                &mut scratch[..cf.get_inplace_scratch_len()],
            );
            for (y, row) in buf.chunks_exact_mut(cols).enumerate() {
                for (k, v) in row[x0..x0 + n].iter_mut().enumerate() {
                    *v = batch[k * rows + y];
                }
            }
        }
        if inverse {
            let n = (rows * cols) as f64;
            buf.iter_mut().for_each(|v| *v /= n);
        }
    }

    /// In-place forward transform (no scaling).
    pub fn forward(&self, a: &mut Array2<Complex64>) {
        self.run(a, false);
    }

    /// In-place inverse transform, scaled by `1 / (rows cols)`.
    pub fn inverse(&self, a: &mut Array2<Complex64>) {
        self.run(a, true);
    }
}

/// Columns transformed together ([`Fft2`]'s column pass): 8 complex numbers are two
/// 64-byte cache lines of each row.
const COLUMN_BATCH: usize = 8;

/// The signed frequency index of FFT bin `k` of an `n`-point transform.
#[inline]
pub fn signed_bin(k: usize, n: usize) -> f64 {
    if k <= n / 2 { k as f64 } else { k as f64 - n as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::ShapeBuilder;

    /// The 2-D DFT by its definition, `F(v, u) = sum a(y, x) e^{-2 pi i (v y / h + u x / w)}`.
    fn naive_dft(a: &Array2<Complex64>) -> Array2<Complex64> {
        let (h, w) = a.dim();
        let tau = 2.0 * std::f64::consts::PI;
        Array2::from_shape_fn((h, w), |(v, u)| {
            a.indexed_iter()
                .map(|((y, x), &z)| {
                    z * Complex64::from_polar(
                        1.0,
                        -tau * ((v * y) as f64 / h as f64 + (u * x) as f64 / w as f64),
                    )
                })
                .sum()
        })
    }

    #[test]
    fn matches_the_definition_on_odd_sizes_and_any_layout() {
        // 13 columns: one full batch of the column pass and a partial one
        for (h, w) in [(5, 13), (16, 9), (1, 7), (7, 1)] {
            let a = Array2::from_shape_fn((h, w), |(y, x)| {
                Complex64::new(((3 * x + 7 * y) % 11) as f64 - 5.0, ((x * y) % 5) as f64)
            });
            let expected = naive_dft(&a);
            let f = Fft2::new((h, w));
            // a column-major copy goes through the same transform
            let mut column_major = Array2::zeros((h, w).f());
            column_major.assign(&a);
            for mut b in [a.clone(), column_major] {
                f.forward(&mut b);
                for (u, v) in b.iter().zip(expected.iter()) {
                    assert!((u - v).norm() < 1e-9, "{h} x {w}: {u} against {v}");
                }
                f.inverse(&mut b);
                for (u, v) in b.iter().zip(a.iter()) {
                    assert!((u - v).norm() < 1e-9, "{h} x {w} round trip: {u} against {v}");
                }
            }
        }
    }

    #[test]
    fn round_trip_and_dc() {
        let a = Array2::from_shape_fn((6, 10), |(y, x)| Complex64::new((x * 3 + y) as f64, 0.0));
        let f = Fft2::new(a.dim());
        let mut b = a.clone();
        f.forward(&mut b);
        let sum: f64 = a.iter().map(|v| v.re).sum();
        assert!((b[[0, 0]].re - sum).abs() < 1e-9);
        f.inverse(&mut b);
        for (u, v) in a.iter().zip(b.iter()) {
            assert!((u - v).norm() < 1e-9);
        }
    }
}
