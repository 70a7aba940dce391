//! Two-dimensional FFTs (row/column passes over `rustfft`) in `f64`.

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
        if let Some(buf) = a.as_slice_mut() {
            rf.process(buf);
        }
        let mut t = a.t().as_standard_layout().into_owned();
        if let Some(buf) = t.as_slice_mut() {
            cf.process(buf);
        }
        a.assign(&t.t());
        if inverse {
            let n = (self.rows * self.cols) as f64;
            a.mapv_inplace(|v| v / n);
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

/// The signed frequency index of FFT bin `k` of an `n`-point transform.
#[inline]
pub fn signed_bin(k: usize, n: usize) -> f64 {
    if k <= n / 2 { k as f64 } else { k as f64 - n as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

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
