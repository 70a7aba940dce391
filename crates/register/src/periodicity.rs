//! Detection of periodic texture, for which registration is ambiguous.
//!
//! A pattern that repeats with lattice vector `L` looks the same shifted by `L`, so
//! any displacement is only determined modulo the lattice: every method (local phase,
//! intensity, features, correlation) can lock onto an alias. [`periodicity`] measures
//! how strongly an image repeats: the largest secondary peak of the normalised
//! autocorrelation of its band-passed (difference-of-Gaussians), Hann-windowed copy,
//! at lags between [`PeriodicityConfig::min_lag`] and [`PeriodicityConfig::max_lag`].
//! Random and natural textures give small values (< 0.4); lattices give values near 1.

use imaging::image::Image;
use ndarray::ArrayView2;
use num_complex::Complex64;

use crate::error::Result;
use crate::fft2::{Fft2, signed_bin};

/// Parameters of the periodicity measure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodicityConfig {
    /// Smallest lag considered, pixels (default 3): inside it is the central lobe.
    pub min_lag: f64,
    /// Largest lag considered, as a fraction of the smaller side (default 0.25).
    pub max_lag: f64,
    /// Band-pass: inner and outer Gaussian sigmas of the difference of Gaussians,
    /// pixels (default 0.7 and 3).
    pub band: (f64, f64),
}

impl Default for PeriodicityConfig {
    fn default() -> Self {
        Self {
            min_lag: 3.0,
            max_lag: 0.25,
            band: (0.7, 3.0),
        }
    }
}

/// The strength of periodicity of `img` in `[0, 1]` and the lag `(dx, dy)` of the
/// strongest repeat.
pub fn periodicity(img: ArrayView2<'_, f32>, cfg: &PeriodicityConfig) -> Result<(f64, (f64, f64))> {
    let a = imaging::blur::gaussian_blur(img, cfg.band.0)?;
    let b = imaging::blur::gaussian_blur(img, cfg.band.1)?;
    let dog: Image = &a - &b;
    let (h, w) = dog.dim();
    let mut f = crate::phasecorr::windowed(dog.view());
    let fft = Fft2::new((h, w));
    fft.forward(&mut f);
    f.mapv_inplace(|v| Complex64::new(v.norm_sqr(), 0.0));
    fft.inverse(&mut f);
    let zero = f[[0, 0]].re.max(f64::MIN_POSITIVE);
    let max_lag = cfg.max_lag * h.min(w) as f64;
    let (min2, max2) = (cfg.min_lag * cfg.min_lag, max_lag * max_lag);
    let at = |y: isize, x: isize| {
        f[[
            y.rem_euclid(h as isize) as usize,
            x.rem_euclid(w as isize) as usize,
        ]]
        .re
    };
    let (mut best, mut lag) = (0.0f64, (0.0, 0.0));
    for y in 0..h {
        let dy = signed_bin(y, h);
        for x in 0..w {
            let dx = signed_bin(x, w);
            let r2 = dx * dx + dy * dy;
            if r2 < min2 || r2 > max2 {
                continue;
            }
            let v = f[[y, x]].re;
            if v <= best * zero {
                continue;
            }
            let (yi, xi) = (y as isize, x as isize);
            let is_max = (-1..=1).all(|j| (-1..=1).all(|i| (i == 0 && j == 0) || at(yi + j, xi + i) <= v));
            if is_max {
                best = v / zero;
                lag = (dx, dy);
            }
        }
    }
    Ok((best.clamp(0.0, 1.0), lag))
}
