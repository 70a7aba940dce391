//! Local phase, amplitude, phase difference, local shift and confidence over whole
//! arrays of filter responses (eq 2.18, 2.19, Fig 3.2, eq 3.5).
//!
//! * Local phase `phi = arg(s)` in `(-pi, pi]` (eq 2.18), amplitude `|s|`.
//! * Phase difference `dphi = [phi2 - phi1]_{2pi}` in `(-pi, pi]` (eq 2.19), computed as
//!   `arg(s2 * conj(s1))`, which is the same number without cancellation.
//! * Local shift `d = dphi / omega` (Fig 3.2), `omega` the filter's angular frequency
//!   along the measured direction (rad/pixel). **Sign:** for `i2(x) = i1(x + d)`
//!   (eq 3.6) the shift is `+d`. In DESIGN.md's registration convention with image 1 the
//!   reference and image 2 the moving image, the content at `x` in the reference is at
//!   `x - d` in the moving image, i.e. the local displacement is `-d`.
//! * Confidence (eq 3.5) `r = min(|s1| / |s2|, |s2| / |s1|)`, set to **zero** where either
//!   amplitude is at most `relative_threshold * E + absolute_floor`, with `E` the local
//!   image energy of that image ([`local_energy`]: the Gaussian-weighted local standard
//!   deviation). A matched sinusoid of amplitude `a` gives `|s| / E` about
//!   `(a / 2) / (a / sqrt 2) = 0.71`; white noise through a `sigma = 4` complex filter
//!   about 0.07; so the default threshold 0.1 keeps band-limited structure and drops
//!   textureless (flat or noise-only) regions.
//!
//! ```
//! use localphase::phase::{phase_difference, local_shift};
//! use num_complex::Complex32;
//! let s1 = ndarray::arr2(&[[Complex32::from_polar(2.0, 3.0)]]);
//! let s2 = ndarray::arr2(&[[Complex32::from_polar(2.0, -3.0)]]);
//! let d = phase_difference(s1.view(), s2.view())?;
//! // -3 - 3 = -6 wraps to 2 pi - 6
//! assert!((d[[0, 0]] - (2.0 * std::f32::consts::PI - 6.0)).abs() < 1e-5);
//! let shift = local_shift(d.view(), 0.5)?;
//! assert!((shift[[0, 0]] - d[[0, 0]] / 0.5).abs() < 1e-6);
//! # Ok::<(), localphase::Error>(())
//! ```

use std::f32::consts::PI;

use ndarray::{Array2, ArrayView2, Zip};
use num_complex::Complex32;

use crate::error::{Error, Result, positive, same_dim, validate_image};
use crate::separable::{Planes, SymKernel, col_pass_into, row_pass};

/// Wraps an angle (radians) into `(-pi, pi]`.
#[inline]
pub fn wrap_phase(a: f32) -> f32 {
    let w = a - 2.0 * PI * ((a + PI) / (2.0 * PI)).floor();
    // floor maps the exact upper limit pi to -pi; the interval is open there
    if w <= -PI { w + 2.0 * PI } else { w }
}

/// `arg(z)` in `(-pi, pi]` (`atan2` would give `-pi` for a negative real with `-0.0`
/// imaginary part).
#[inline]
pub fn arg(z: Complex32) -> f32 {
    let a = z.im.atan2(z.re);
    if a <= -PI { a + 2.0 * PI } else { a }
}

/// Local phase `arg(s)` in `(-pi, pi]` of every response (eq 2.18).
pub fn local_phase(s: ArrayView2<'_, Complex32>) -> Array2<f32> {
    s.map(|&z| arg(z))
}

/// Amplitude `|s|` of every response.
pub fn amplitude(s: ArrayView2<'_, Complex32>) -> Array2<f32> {
    s.map(|z| z.norm())
}

/// Phase difference `[arg s2 - arg s1]_{2pi}` in `(-pi, pi]` (eq 2.19). Errors: size
/// mismatch.
pub fn phase_difference(s1: ArrayView2<'_, Complex32>, s2: ArrayView2<'_, Complex32>) -> Result<Array2<f32>> {
    same_dim("phase_difference: s2 vs s1", s1.dim(), s2.dim())?;
    Ok(Zip::from(&s1).and(&s2).map_collect(|&a, &b| arg(b * a.conj())))
}

fn check_omega(omega: f64) -> Result<()> {
    crate::error::within_nyquist("omega", omega)?;
    if omega == 0.0 {
        return Err(Error::InvalidParameter {
            name: "omega",
            value: omega,
            reason: "must be non-zero",
        });
    }
    Ok(())
}

/// Local shift `d = dphi / omega` (pixels) from a phase difference map and the filter's
/// angular frequency `omega` (rad/pixel, non-zero, `|omega| <= pi`) along the measured
/// direction; see the module docs for the sign. Errors: bad `omega`.
pub fn local_shift(dphi: ArrayView2<'_, f32>, omega: f64) -> Result<Array2<f32>> {
    check_omega(omega)?;
    let inv = (1.0 / omega) as f32;
    Ok(dphi.map(|&p| p * inv))
}

/// Parameters of the confidence of eq 3.5.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfidenceOptions {
    /// A response whose amplitude is at most this fraction of the local image energy
    /// (dimensionless; see the module docs) gets confidence zero. Default 0.1.
    pub relative_threshold: f32,
    /// Absolute amplitude floor on the 0..255 scale below which confidence is zero even
    /// where the local energy is zero (flat regions). Default 1e-3.
    pub absolute_floor: f32,
}

impl Default for ConfidenceOptions {
    fn default() -> Self {
        Self {
            relative_threshold: 0.1,
            absolute_floor: 1e-3,
        }
    }
}

impl ConfidenceOptions {
    fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("relative_threshold", self.relative_threshold),
            ("absolute_floor", self.absolute_floor),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::InvalidParameter {
                    name,
                    value: v as f64,
                    reason: "must be finite and >= 0",
                });
            }
        }
        Ok(())
    }
}

/// The confidence of one pair of responses (eq 3.5 with the amplitude threshold).
#[inline]
fn confidence_at(a1: f32, a2: f32, e1: f32, e2: f32, o: &ConfidenceOptions) -> f32 {
    if a1 <= o.relative_threshold * e1 + o.absolute_floor
        || a2 <= o.relative_threshold * e2 + o.absolute_floor
    {
        0.0
    } else {
        (a1 / a2).min(a2 / a1)
    }
}

/// The confidence map of eq 3.5: `min(|s1|/|s2|, |s2|/|s1|)`, zero where an amplitude
/// falls below the threshold relative to that image's local energy `energy1` /
/// `energy2` (from [`local_energy`]). Values in `[0, 1]`. Errors: size mismatch, bad
/// options.
pub fn confidence(
    s1: ArrayView2<'_, Complex32>,
    s2: ArrayView2<'_, Complex32>,
    energy1: ArrayView2<'_, f32>,
    energy2: ArrayView2<'_, f32>,
    options: &ConfidenceOptions,
) -> Result<Array2<f32>> {
    options.validate()?;
    same_dim("confidence: s2 vs s1", s1.dim(), s2.dim())?;
    same_dim("confidence: energy1 vs s1", s1.dim(), energy1.dim())?;
    same_dim("confidence: energy2 vs s1", s1.dim(), energy2.dim())?;
    Ok(Zip::from(&s1)
        .and(&s2)
        .and(&energy1)
        .and(&energy2)
        .map_collect(|a, b, &e1, &e2| confidence_at(a.norm(), b.norm(), e1, e2, options)))
}

/// Local shift and confidence in one pass, into caller buffers (for iterative use):
/// `shift = [arg s2 - arg s1]_{2pi} / omega` and `conf` as [`confidence`]. Where the
/// confidence is zero the shift is still written (callers weight by `conf`).
/// Errors: size mismatch, bad `omega` or options.
#[allow(clippy::too_many_arguments)]
pub fn local_shift_with_confidence_into(
    s1: ArrayView2<'_, Complex32>,
    s2: ArrayView2<'_, Complex32>,
    energy1: ArrayView2<'_, f32>,
    energy2: ArrayView2<'_, f32>,
    omega: f64,
    options: &ConfidenceOptions,
    shift: &mut Array2<f32>,
    conf: &mut Array2<f32>,
) -> Result<()> {
    check_omega(omega)?;
    options.validate()?;
    let dim = s1.dim();
    same_dim("local_shift_with_confidence: s2 vs s1", dim, s2.dim())?;
    same_dim("local_shift_with_confidence: energy1 vs s1", dim, energy1.dim())?;
    same_dim("local_shift_with_confidence: energy2 vs s1", dim, energy2.dim())?;
    same_dim("local_shift_with_confidence: shift buffer", dim, shift.dim())?;
    same_dim("local_shift_with_confidence: conf buffer", dim, conf.dim())?;
    let inv = (1.0 / omega) as f32;
    Zip::from(shift)
        .and(conf)
        .and(&s1)
        .and(&s2)
        .and(&energy1)
        .and(&energy2)
        .par_for_each(|d, r, a, b, &e1, &e2| {
            *d = arg(b * a.conj()) * inv;
            *r = confidence_at(a.norm(), b.norm(), e1, e2, options);
        });
    Ok(())
}

/// As [`local_shift_with_confidence_into`], allocating the two outputs
/// `(shift, confidence)`.
pub fn local_shift_with_confidence(
    s1: ArrayView2<'_, Complex32>,
    s2: ArrayView2<'_, Complex32>,
    energy1: ArrayView2<'_, f32>,
    energy2: ArrayView2<'_, f32>,
    omega: f64,
    options: &ConfidenceOptions,
) -> Result<(Array2<f32>, Array2<f32>)> {
    let mut shift = Array2::zeros(s1.dim());
    let mut conf = Array2::zeros(s1.dim());
    local_shift_with_confidence_into(s1, s2, energy1, energy2, omega, options, &mut shift, &mut conf)?;
    Ok((shift, conf))
}

/// Envelope half-extent of the energy window, in standard deviations (as the banks' default).
const ENERGY_TRUNCATE: f64 = 3.0;

/// Local image energy: the Gaussian-weighted local standard deviation
/// `sqrt(G_sigma * i^2 - (G_sigma * i)^2)` (0..255 scale, reflect border), with `sigma`
/// in pixels (use the filters' envelope width). Errors: empty or non-finite image,
/// `sigma <= 0`.
pub fn local_energy(img: ArrayView2<'_, f32>, sigma: f64) -> Result<Array2<f32>> {
    validate_image(img, "image")?;
    positive("sigma", sigma)?;
    let r = crate::gabor::radius_of(ENERGY_TRUNCATE * sigma);
    let g = SymKernel::gabor(0.0, sigma, r, false, false);
    // centre first: the variance of values near 255 would lose digits in f32
    let mean = img.mean().unwrap_or(0.0);
    let centred = img.map(|v| v - mean);
    let sq = centred.map(|v| v * v);
    let smooth = |a: ArrayView2<'_, f32>| -> Array2<f32> {
        let rows: Planes = row_pass(a, &g);
        let mut out = Array2::zeros(a.dim());
        col_pass_into(&rows, &g, false, &mut out);
        out.map(|z| z.re)
    };
    let (m, m2) = rayon::join(|| smooth(centred.view()), || smooth(sq.view()));
    Ok(Zip::from(&m)
        .and(&m2)
        .map_collect(|&a, &b| (b - a * a).max(0.0).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_lands_in_half_open_interval() {
        for (a, w) in [
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (0.5, 0.5),
            (-7.0, -7.0 + 2.0 * PI),
            (7.0, 7.0 - 2.0 * PI),
        ] {
            assert!((wrap_phase(a) - w).abs() < 1e-5, "{a} -> {}", wrap_phase(a));
        }
        assert_eq!(arg(Complex32::new(-1.0, -0.0)), PI);
    }

    #[test]
    fn local_energy_of_a_sinusoid_is_its_rms() {
        let img = Array2::from_shape_fn((64, 64), |(_, x)| 100.0 + 40.0 * (0.9 * x as f32).cos());
        let e = local_energy(img.view(), 6.0).unwrap();
        // 40 / sqrt 2 = 28.28, up to the window's own ripple
        assert!((e[[32, 32]] - 28.28).abs() < 0.5, "{}", e[[32, 32]]);
        let flat = Array2::from_elem((16, 16), 77.0f32);
        assert!(local_energy(flat.view(), 2.0).unwrap().iter().all(|&v| v < 1e-3));
    }
}
