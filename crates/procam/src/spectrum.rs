//! The lattice frequency from the capture's spectrum, so that localisation adapts to
//! any projector-to-camera scale.
//!
//! The thesis searches 0.16–0.24 cycles/pixel (4–6 camera pixels per projector pixel,
//! its set-up). A projected lattice is a strong, narrow peak in the 2-D amplitude
//! spectrum of the contrast-normalised capture, far above the scene's content at the
//! same frequency: the peak's distance from the origin, over
//! [`SpectrumConfig::min_frequency`]–[`SpectrumConfig::max_frequency`], is the lattice
//! frequency `f0` (the strongest line set's; the other is within the refinement range
//! of a roughly square lattice). The search is run on a centred, Hann-windowed crop.

use ndarray::{Array2, ArrayView2, s};
use num_complex::Complex32;
use rustfft::FftPlanner;

use crate::error::{Error, Result};

/// Parameters of [`lattice_frequency`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpectrumConfig {
    /// Side of the centred crop analysed, pixels (a smaller image is used whole).
    /// Default 256.
    pub crop: usize,
    /// Lowest lattice frequency searched, cycles/pixel. Default 0.04 (25 px per
    /// projector pixel): below it scene content dominates.
    pub min_frequency: f64,
    /// Highest, cycles/pixel. Default 0.45 (about 2.2 px per projector pixel: denser
    /// lattices are not resolved as pixels).
    pub max_frequency: f64,
}

impl Default for SpectrumConfig {
    fn default() -> Self {
        Self {
            crop: 256,
            min_frequency: 0.04,
            max_frequency: 0.45,
        }
    }
}

/// The lattice frequency `f0`, cycles/pixel, of a contrast-normalised image. Errors:
/// an image too small for the lowest frequency (fewer than two periods), a range that
/// is empty.
pub fn lattice_frequency(normalized: ArrayView2<'_, f32>, config: &SpectrumConfig) -> Result<f64> {
    if !(config.min_frequency > 0.0
        && config.min_frequency < config.max_frequency
        && config.max_frequency <= 0.5)
    {
        return Err(Error::InvalidParameter {
            name: "min_frequency",
            value: config.min_frequency,
            reason: "must satisfy 0 < min_frequency < max_frequency <= 0.5",
        });
    }
    let (h, w) = normalized.dim();
    let (ch, cw) = (h.min(config.crop), w.min(config.crop));
    if (ch.min(cw) as f64) * config.min_frequency < 2.0 {
        return Err(Error::NoLattice(
            "the image is too small to show two periods of the lattice",
        ));
    }
    let (y0, x0) = ((h - ch) / 2, (w - cw) / 2);
    let crop = normalized.slice(s![y0..y0 + ch, x0..x0 + cw]);
    let mean = crop.mean().unwrap_or(0.0);
    let hann = |k: usize, n: usize| 0.5 - 0.5 * (2.0 * std::f32::consts::PI * k as f32 / n as f32).cos();
    let mut data = Array2::from_shape_fn((ch, cw), |(y, x)| {
        Complex32::new((crop[[y, x]] - mean) * hann(y, ch) * hann(x, cw), 0.0)
    });
    let mut planner = FftPlanner::<f32>::new();
    let (row_fft, col_fft) = (planner.plan_fft_forward(cw), planner.plan_fft_forward(ch));
    for mut row in data.rows_mut() {
        if let Some(r) = row.as_slice_mut() {
            row_fft.process(r);
        }
    }
    let mut col = vec![Complex32::new(0.0, 0.0); ch];
    for x in 0..cw {
        for (c, v) in col.iter_mut().zip(data.column(x)) {
            *c = *v;
        }
        col_fft.process(&mut col);
        for (v, c) in data.column_mut(x).iter_mut().zip(&col) {
            *v = *c;
        }
    }
    let signed = |k: usize, n: usize| {
        if k <= n / 2 {
            k as f64 / n as f64
        } else {
            k as f64 / n as f64 - 1.0
        }
    };
    let mut best = (0.0f32, None);
    for ((ky, kx), v) in data.indexed_iter() {
        let f = signed(kx, cw).hypot(signed(ky, ch));
        if f < config.min_frequency || f > config.max_frequency {
            continue;
        }
        let a = v.norm_sqr();
        if a > best.0 {
            best = (a, Some(f));
        }
    }
    best.1
        .ok_or(Error::NoLattice("no frequency in the searched range"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_frequency_of_a_lattice_over_a_scene() {
        for period in [3.5, 5.0, 9.0, 16.0] {
            let f = 1.0 / period;
            let img = Array2::from_shape_fn((200, 240), |(y, x)| {
                let (x, y) = (x as f64, y as f64);
                let (u, v) = (
                    x * 0.1f64.cos() + y * 0.1f64.sin(),
                    -x * 0.1f64.sin() + y * 0.1f64.cos(),
                );
                let lattice =
                    (2.0 * std::f64::consts::PI * f * u).cos() + (2.0 * std::f64::consts::PI * f * v).cos();
                (lattice + 0.8 * (0.02 * x).sin() + 0.5 * (0.031 * y).cos()) as f32
            });
            let got = lattice_frequency(img.view(), &SpectrumConfig::default()).unwrap();
            assert!(
                (got - f).abs() < 0.06 * f + 0.004,
                "period {period}: {got} vs {f}"
            );
        }
        let tiny = Array2::<f32>::zeros((20, 20));
        assert!(lattice_frequency(tiny.view(), &SpectrumConfig::default()).is_err());
    }
}
