//! Fourier–Mellin registration for the similarity model (thesis section 3.3, [105, 106]).
//!
//! The magnitude of the Fourier transform is invariant to translation. A similarity
//! `x_mov = s R(θ) x_ref + t` turns the magnitude spectrum by `θ` and shrinks it by
//! `s`: `|M|(k) = |R|(s R(-θ) k)`. In log-polar coordinates `(α, ρ = log |k|)` that is
//! the shift `(θ, -log s)`, which phase correlation finds. Rotation and scale are then
//! undone on the moving image and the remaining translation is found by phase
//! correlation. The magnitude spectrum is `π`-periodic in angle, so both `θ` and
//! `θ + π` are tried and the one whose translation correlates best is kept.
//!
//! Spectra are apodised with a Hann window, emphasised by the high-pass of Reddy and
//! Chatterjee `(1 - X)(2 - X)`, `X = cos(π fx) cos(π fy)`, and compressed by `log(1 + ·)`.

use imaging::geometry::Transform;
use imaging::warp::{WarpOptions, warp};
use ndarray::{Array2, ArrayView2};
use num_complex::Complex64;

use crate::error::{Error, Result};
use crate::fft2::Fft2;
use crate::phasecorr::{
    PhaseCorrConfig, common_canvas, cross_power, locate_peak, register_translation, windowed_on,
};

/// Parameters of Fourier–Mellin registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FmtConfig {
    /// Angle samples over `[0, π)` of the log-polar spectrum; `0` = the larger image
    /// side (default 0).
    pub angle_bins: usize,
    /// Log-radius samples; `0` = half the larger image side (default 0).
    pub radius_bins: usize,
    /// Smallest radius sampled, in cycles per pixel (default 0.02): lower frequencies
    /// are dominated by the window.
    pub min_radius: f64,
    /// Largest radius sampled, in cycles per pixel (default 0.45, below Nyquist 0.5).
    pub max_radius: f64,
    /// Largest scale change accepted, as `|log s|` (default 0.5, i.e. 0.61..1.65).
    pub max_log_scale: f64,
    /// Phase correlation used for the log-polar and translation stages.
    pub phasecorr: PhaseCorrConfig,
}

impl Default for FmtConfig {
    fn default() -> Self {
        Self {
            angle_bins: 0,
            radius_bins: 0,
            min_radius: 0.02,
            max_radius: 0.45,
            max_log_scale: 0.5,
            phasecorr: PhaseCorrConfig::default(),
        }
    }
}

impl FmtConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if !(self.min_radius > 0.0 && self.max_radius > self.min_radius && self.max_radius <= 0.5) {
            return Err(Error::InvalidParameter {
                name: "fmt.min_radius/max_radius",
                value: self.min_radius,
                reason: "need 0 < min_radius < max_radius <= 0.5 cycles per pixel",
            });
        }
        if !(self.max_log_scale.is_finite() && self.max_log_scale > 0.0) {
            return Err(Error::InvalidParameter {
                name: "fmt.max_log_scale",
                value: self.max_log_scale,
                reason: "must be finite and > 0",
            });
        }
        self.phasecorr.validate()
    }
}

/// The high-pass emphasised, log-compressed magnitude spectrum of `img` (windowed
/// over its own extent, zero-padded to the canvas of `fft`).
fn magnitude_spectrum(img: ArrayView2<'_, f32>, fft: &Fft2) -> Array2<f64> {
    let (h, w) = fft.dim();
    let mut f = windowed_on(img, (h, w));
    fft.forward(&mut f);
    Array2::from_shape_fn((h, w), |(y, x)| {
        let fy = crate::fft2::signed_bin(y, h) / h as f64;
        let fx = crate::fft2::signed_bin(x, w) / w as f64;
        let c = (std::f64::consts::PI * fx).cos() * (std::f64::consts::PI * fy).cos();
        let hp = (1.0 - c) * (2.0 - c);
        (1.0 + hp * crate::phasecorr::magnitude(f[[y, x]])).ln()
    })
}

/// Bilinear, periodic sample of a spectrum at fractional bin `(v, u)`.
fn sample_periodic(s: &Array2<f64>, v: f64, u: f64) -> f64 {
    let (h, w) = s.dim();
    let (vf, uf) = (v.floor(), u.floor());
    let (tv, tu) = (v - vf, u - uf);
    let iy = |k: f64| (k as i64).rem_euclid(h as i64) as usize;
    let ix = |k: f64| (k as i64).rem_euclid(w as i64) as usize;
    let (y0, y1, x0, x1) = (iy(vf), iy(vf + 1.0), ix(uf), ix(uf + 1.0));
    (s[[y0, x0]] * (1.0 - tu) + s[[y0, x1]] * tu) * (1.0 - tv)
        + (s[[y1, x0]] * (1.0 - tu) + s[[y1, x1]] * tu) * tv
}

/// Log-polar resampling: rows = angle in `[0, π)`, columns = log radius.
fn log_polar(s: &Array2<f64>, n_ang: usize, n_rad: usize, r0: f64, r1: f64) -> Array2<Complex64> {
    let (h, w) = s.dim();
    let dl = (r1 / r0).ln() / (n_rad.max(2) - 1) as f64;
    let hann_r: Vec<f64> = (0..n_rad)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / (n_rad.max(2) - 1) as f64).cos())
        .collect();
    let mut out = Array2::from_shape_fn((n_ang, n_rad), |(a, i)| {
        let alpha = std::f64::consts::PI * a as f64 / n_ang as f64;
        let r = r0 * (dl * i as f64).exp();
        let v = r * alpha.sin() * h as f64;
        let u = r * alpha.cos() * w as f64;
        Complex64::new(sample_periodic(s, v, u), 0.0)
    });
    // remove each radius's mean over angle (the isotropic part carries no rotation
    // information) and apodise along radius, which is not periodic
    for i in 0..n_rad {
        let mean = (0..n_ang).map(|a| out[[a, i]].re).sum::<f64>() / n_ang as f64;
        for a in 0..n_ang {
            out[[a, i]] = Complex64::new((out[[a, i]].re - mean) * hann_r[i], 0.0);
        }
    }
    out
}

/// The rotation (radians) and scale of `moving` against `reference` from the
/// log-polar magnitude spectra. The angle is ambiguous by `π`.
pub fn rotation_scale(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    cfg: &FmtConfig,
) -> Result<(f64, f64, f64)> {
    // images of different sizes share the frequency grid of a common canvas
    let dim = common_canvas(reference.dim(), moving.dim());
    let side = dim.0.max(dim.1);
    let n_ang = if cfg.angle_bins == 0 { side } else { cfg.angle_bins };
    let n_rad = if cfg.radius_bins == 0 {
        (side / 2).max(8)
    } else {
        cfg.radius_bins
    };
    let fft = Fft2::new(dim);
    let sr = magnitude_spectrum(reference, &fft);
    let sm = magnitude_spectrum(moving, &fft);
    let lr = log_polar(&sr, n_ang, n_rad, cfg.min_radius, cfg.max_radius);
    let lm = log_polar(&sm, n_ang, n_rad, cfg.min_radius, cfg.max_radius);
    let lfft = Fft2::new((n_ang, n_rad));
    let (mut fr, mut fm) = (lr, lm);
    lfft.forward(&mut fr);
    lfft.forward(&mut fm);
    let c = cross_power(&fr, &fm, cfg.phasecorr.lowpass);
    let p = locate_peak(&c, cfg.phasecorr.upsample, &lfft);
    let dl = (cfg.max_radius / cfg.min_radius).ln() / (n_rad.max(2) - 1) as f64;
    let theta = p.shift.1 * std::f64::consts::PI / n_ang as f64;
    let log_s = -p.shift.0 * dl;
    if log_s.abs() > cfg.max_log_scale {
        return Err(Error::NotConverged {
            method: "fmt",
            detail: format!(
                "scale {:.3} outside the accepted range (|log s| <= {})",
                log_s.exp(),
                cfg.max_log_scale
            ),
        });
    }
    Ok((theta, log_s.exp(), p.peak))
}

/// Fourier–Mellin similarity registration. Returns the transform and the final
/// translation-correlation peak height.
pub fn register_similarity(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    cfg: &FmtConfig,
) -> Result<(Transform, f64)> {
    cfg.validate()?;
    let dim = reference.dim();
    let (theta, scale, _) = rotation_scale(reference, moving, cfg)?;
    let (cx, cy) = ((dim.1 as f64 - 1.0) * 0.5, (dim.0 as f64 - 1.0) * 0.5);
    let opts = WarpOptions::default();
    let mut best: Option<(Transform, f64)> = None;
    let mut last_err = None;
    for cand in [theta, theta + std::f64::consts::PI] {
        let hrs = Transform::similarity(scale, cand, 0.0, 0.0).about_point(cx, cy);
        let w = warp(moving, &hrs, dim, &opts)?;
        match register_translation(reference, w.image.view(), &cfg.phasecorr) {
            Ok((t, peak)) => {
                let h = hrs
                    .compose(&t)
                    .generalised_to(imaging::geometry::Model::Similarity);
                if best.as_ref().is_none_or(|b| peak > b.1) {
                    best = Some((h, peak));
                }
            }
            Err(e) => last_err = Some(e),
        }
    }
    match (best, last_err) {
        (Some(b), _) => Ok(b),
        (None, Some(e)) => Err(e),
        (None, None) => Err(Error::NotConverged {
            method: "fmt",
            detail: "no rotation candidate correlated".into(),
        }),
    }
}
