//! Time-frequency uncertainty of a filter (section 2.2.2-2.2.3, eq 2.7-2.11) and the
//! bandwidth in octaves (eq 2.16).
//!
//! For a 1-D Gabor filter of envelope width `sigma` (eq 2.13) the closed forms are
//! `Delta t = sigma / sqrt 2`, `Delta f = 1 / (2 sqrt 2 pi sigma)` (cycles per sample)
//! and `Delta t Delta f = 1 / (4 pi)`, the minimum eq 2.11 allows.
//!
//! **Bandwidth convention.** Section 3.6 places the filter's cut-off frequencies at
//! `omega0 +- Delta omega` with `Delta omega` "the half band-width ... calculated using
//! equation 2.8"; we follow it: the half-bandwidth is the RMS width of eq 2.8,
//! `Delta tau = Delta f`, i.e. `Delta omega = 2 pi Delta f = 1 / (sqrt 2 sigma)` rad/pixel,
//! and eq 2.16 gives `b = log2((f0 + Delta f) / (f0 - Delta f))` octaves.
//!
//! ```
//! use localphase::uncertainty::{gabor_bandwidth_octaves, sigma_for_octaves};
//! // a filter at 0.5 rad/px with a one-octave bandwidth
//! let sigma = sigma_for_octaves(0.5, 1.0)?;
//! assert!((gabor_bandwidth_octaves(0.5, sigma)? - 1.0).abs() < 1e-12);
//! # Ok::<(), localphase::Error>(())
//! ```

use std::f64::consts::{PI, SQRT_2};

use num_complex::Complex64;

use crate::error::{Error, Result, positive};

/// `Delta t` of a Gabor filter of width `sigma` (closed form `sigma / sqrt 2`, samples).
pub fn gabor_spatial_width(sigma: f64) -> f64 {
    sigma / SQRT_2
}

/// `Delta f` of a Gabor filter of width `sigma` (closed form `1 / (2 sqrt 2 pi sigma)`,
/// cycles per sample).
pub fn gabor_bandwidth(sigma: f64) -> f64 {
    1.0 / (2.0 * SQRT_2 * PI * sigma)
}

/// The half-bandwidth in angular frequency, `Delta omega = 2 pi Delta f = 1 / (sqrt 2 sigma)`
/// rad/pixel: the filter's cut-off frequencies are `omega0 +- Delta omega` (section 3.6).
pub fn half_bandwidth_angular(sigma: f64) -> f64 {
    2.0 * PI * gabor_bandwidth(sigma)
}

/// The lower bound of eq 2.11, `1 / (4 pi)`.
pub const UNCERTAINTY_BOUND: f64 = 1.0 / (4.0 * PI);

/// Bandwidth in octaves (eq 2.16) of a band-pass filter with centre `f0` and
/// half-bandwidth `half_bandwidth` (same units, `0 <= half_bandwidth < f0`).
pub fn bandwidth_octaves(f0: f64, half_bandwidth: f64) -> Result<f64> {
    positive("f0", f0)?;
    if !(half_bandwidth.is_finite() && half_bandwidth >= 0.0 && half_bandwidth < f0) {
        return Err(Error::InvalidParameter {
            name: "half_bandwidth",
            value: half_bandwidth,
            reason: "must be finite, >= 0 and below the centre frequency",
        });
    }
    Ok(((f0 + half_bandwidth) / (f0 - half_bandwidth)).log2())
}

/// Bandwidth in octaves of a Gabor filter at `omega0` rad/pixel with width `sigma`
/// pixels (half-bandwidth [`half_bandwidth_angular`]). Errors: `sigma <= 0`, or the lower
/// cut-off at or below zero (`omega0 <= 1 / (sqrt 2 sigma)`).
pub fn gabor_bandwidth_octaves(omega0: f64, sigma: f64) -> Result<f64> {
    positive("sigma", sigma)?;
    bandwidth_octaves(omega0, half_bandwidth_angular(sigma))
}

/// The envelope width (pixels) that gives a Gabor filter at `omega0` rad/pixel a
/// bandwidth of `octaves` (inverse of [`gabor_bandwidth_octaves`]).
pub fn sigma_for_octaves(omega0: f64, octaves: f64) -> Result<f64> {
    positive("omega0", omega0)?;
    positive("octaves", octaves)?;
    let q = 2f64.powf(octaves);
    let half = omega0 * (q - 1.0) / (q + 1.0);
    Ok(1.0 / (SQRT_2 * half))
}

/// Centroid and RMS width of a distribution `|psi|^2` (eq 2.7 / 2.9, or 2.8 / 2.10 on a
/// spectrum).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Moments {
    /// The centroid `mu` (eq 2.9 / 2.10), in the units of the sample positions.
    pub mean: f64,
    /// The RMS width `Delta` (eq 2.7 / 2.8), same units.
    pub width: f64,
}

fn moments(points: impl Iterator<Item = (f64, f64)> + Clone) -> Result<Moments> {
    let total: f64 = points.clone().map(|(_, p)| p).sum();
    if !(total.is_finite() && total > 0.0) {
        return Err(Error::InvalidParameter {
            name: "energy",
            value: total,
            reason: "the function has no energy",
        });
    }
    let mean = points.clone().map(|(t, p)| t * p).sum::<f64>() / total;
    let var = points.map(|(t, p)| (t - mean).powi(2) * p).sum::<f64>() / total;
    Ok(Moments {
        mean,
        width: var.sqrt(),
    })
}

fn validate_complex(samples: &[Complex64]) -> Result<()> {
    if samples.is_empty() {
        return Err(Error::Empty { what: "samples" });
    }
    if let Some(i) = samples
        .iter()
        .position(|z| !(z.re.is_finite() && z.im.is_finite()))
    {
        return Err(Error::NonFinite {
            what: "samples",
            index: [i, 0],
        });
    }
    Ok(())
}

/// Spatial centroid and width (eq 2.9, 2.7) of a function sampled at `t_i = i * dt`,
/// by the rectangle rule (exact for band-limited functions sampled finely enough).
pub fn spatial_moments(samples: &[Complex64], dt: f64) -> Result<Moments> {
    validate_complex(samples)?;
    positive("dt", dt)?;
    moments(
        samples
            .iter()
            .enumerate()
            .map(move |(i, z)| (i as f64 * dt, z.norm_sqr())),
    )
}

/// Number of frequency samples per unit of `1 / dt` in [`spectral_moments`]: the
/// spectrum of an `n`-sample function is smooth on the scale `1 / (n dt)`, so a grid
/// this much finer than the sampling rate resolves it for `n` up to about this many.
const SPECTRAL_GRID: usize = 4096;

/// Spectral centroid and RMS bandwidth (eq 2.10, 2.8) of a function sampled at
/// `t_i = i * dt`: its discrete-time Fourier transform is evaluated on a fine grid over
/// one period `[-1 / (2 dt), 1 / (2 dt))` (frequencies in cycles per unit of `t`).
/// Meaningful when the spectrum is negligible near `+-1 / (2 dt)`.
pub fn spectral_moments(samples: &[Complex64], dt: f64) -> Result<Moments> {
    validate_complex(samples)?;
    positive("dt", dt)?;
    let fs = 1.0 / dt;
    let spectrum: Vec<(f64, f64)> = (0..SPECTRAL_GRID)
        .map(|m| {
            let f = (m as f64 / SPECTRAL_GRID as f64 - 0.5) * fs;
            let v: Complex64 = samples
                .iter()
                .enumerate()
                .map(|(i, z)| z * Complex64::from_polar(1.0, -2.0 * PI * f * i as f64 * dt))
                .sum();
            (f, v.norm_sqr())
        })
        .collect();
    moments(spectrum.into_iter())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gabor::{DcRemoval, Gabor1d};

    #[test]
    fn sampled_gabor_meets_the_closed_forms_and_the_bound() {
        for &(sigma, omega) in &[(3.0, 0.8), (6.0, 1.1)] {
            let g = Gabor1d {
                omega,
                sigma,
                phase: 0.3,
                dc: DcRemoval::None,
            };
            let k = g.kernel(6.0).unwrap();
            let st = spatial_moments(&k, 1.0).unwrap();
            let sf = spectral_moments(&k, 1.0).unwrap();
            assert!((st.mean - (k.len() / 2) as f64).abs() < 1e-9);
            assert!(
                (st.width - gabor_spatial_width(sigma)).abs() < 1e-6 * sigma,
                "{st:?}"
            );
            assert!((sf.mean - omega / (2.0 * PI)).abs() < 1e-6);
            assert!(
                (sf.width - gabor_bandwidth(sigma)).abs() < 1e-4 * gabor_bandwidth(sigma),
                "{sf:?}"
            );
            let product = st.width * sf.width;
            assert!((product - UNCERTAINTY_BOUND).abs() < 1e-4 * UNCERTAINTY_BOUND);
        }
    }

    #[test]
    fn a_box_is_worse_than_the_bound() {
        // a box has a sinc spectrum: its product exceeds 1 / (4 pi) clearly (eq 2.11)
        let b: Vec<Complex64> = (0..16).map(|_| Complex64::new(1.0, 0.0)).collect();
        let (st, sf) = (
            spatial_moments(&b, 1.0).unwrap(),
            spectral_moments(&b, 1.0).unwrap(),
        );
        // closed form of the box's spatial width: sqrt((n^2 - 1) / 12)
        assert!((st.width - ((256.0f64 - 1.0) / 12.0).sqrt()).abs() < 1e-9);
        assert!(st.width * sf.width > 1.5 * UNCERTAINTY_BOUND);
    }

    #[test]
    fn octaves_follow_eq_2_16() {
        // f0 = 3, half-bandwidth 1: log2(4 / 2) = 1 octave
        assert!((bandwidth_octaves(3.0, 1.0).unwrap() - 1.0).abs() < 1e-12);
        let s = 5.0;
        let dw = 1.0 / (SQRT_2 * s);
        assert!((half_bandwidth_angular(s) - dw).abs() < 1e-15);
        let b = gabor_bandwidth_octaves(0.25, s).unwrap();
        assert!((b - ((0.25 + dw) / (0.25 - dw)).log2()).abs() < 1e-12);
        assert!(gabor_bandwidth_octaves(0.1, s).is_err());
        assert!(bandwidth_octaves(1.0, 1.0).is_err());
        assert!(sigma_for_octaves(0.5, 0.0).is_err());
        assert!(gabor_bandwidth_octaves(0.5, 0.0).is_err());
    }
}
