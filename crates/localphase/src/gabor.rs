//! Gabor filters: the complex 2-D filter of eq 3.4 / 2.15, its even-symmetric (real,
//! cosine) variant used in ch 5, and the 1-D filter of eq 2.13.
//!
//! # The 2-D filter
//!
//! With the envelope axes rotated by `theta`,
//! `x' = x cos(theta) + y sin(theta)`, `y' = -x sin(theta) + y cos(theta)`,
//!
//! ```text
//! G(x, y)  = exp(-(x'^2 / (2 sx^2) + y'^2 / (2 sy^2))) / Z
//! g(x, y)  = G(x, y) * (exp(j (wx x + wy y)) - c)               (eq 3.4 with DC removal)
//! g_e(x, y) = Re g(x, y) = G(x, y) * (cos(wx x + wy y) - c)      (even-symmetric variant)
//! ```
//!
//! `(wx, wy)` is the angular frequency in **radians per pixel** (`|w| <= pi`, the Nyquist
//! limit), `sx, sy` the envelope widths in **pixels**, `theta` in **radians**. `x` runs
//! right and `y` down (DESIGN.md). The envelope is sampled on the integer grid inside
//! `|offset| <= truncate * extent` and `Z` makes its samples sum to one, which equals
//! the `1 / (2 pi sx sy)` of eq 3.4 up to sampling error; so a sinusoid of amplitude `a`
//! at the filter's frequency gives a response of amplitude about `a / 2`.
//!
//! `c` is the **DC removal** ([`DcRemoval::Envelope`], the default): `c = sum G e^{j w.x}`
//! over the sampled support, which makes the sampled kernel sum to exactly zero, so a
//! constant (or locally constant) illumination gives no response and cannot leak into
//! the phase. In the continuous limit `c = exp(-|w|^2 s^2 / 2)` (isotropic case), and the
//! price is a larger response to the mirror frequency `-w`: `exp(-2|w|^2 s^2) - exp(-|w|^2 s^2)`
//! instead of `exp(-2|w|^2 s^2)` (see [`crate::theory`]). [`DcRemoval::None`] gives the plain
//! filter of eq 3.4, the one eq 3.9 is derived for.
//!
//! # Convolution convention
//!
//! Filtering means convolution `s(x) = sum_u i(x - u) g(u)`; for a complex exponential
//! input `e^{j w.x}` the response is `e^{j w.x} * H(w)` with `H(w) = sum_u g(u) e^{-j w.u}`
//! real and positive at the filter's own frequency, so the local phase of eq 2.18 of
//! `cos(w.x + phi)` is `w.x + phi`.

use std::f64::consts::PI;

use ndarray::Array2;
use num_complex::{Complex32, Complex64};

use crate::error::{Error, Result, positive, within_nyquist};

/// Which filter of the pair to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FilterKind {
    /// The complex (quadrature) Gabor filter of eq 3.4: its argument is the local phase.
    #[default]
    Complex,
    /// The even-symmetric real (cosine) filter `Re g` of ch 5.3.1; responds most to
    /// ridges. Its response is real (the imaginary part of the output is zero).
    Even,
}

/// How the filter's response to a constant image is removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DcRemoval {
    /// Subtract `c` times the envelope, with `c` chosen so that the sampled kernel sums to
    /// zero: smooth illumination cannot leak into the phase (default).
    #[default]
    Envelope,
    /// No correction: the plain filter of eq 3.4 (and of the derivation of eq 3.9).
    None,
}

/// Parameters of one 2-D Gabor filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaborParams {
    /// Angular frequency along `x`, radians per pixel, `|omega_x| <= pi`. Default 0.5.
    pub omega_x: f64,
    /// Angular frequency along `y`, radians per pixel, `|omega_y| <= pi`. Default 0.
    pub omega_y: f64,
    /// Envelope standard deviation along the envelope axis `x'`, pixels, `> 0`. Default 4.
    pub sigma_x: f64,
    /// Envelope standard deviation along the envelope axis `y'`, pixels, `> 0`. Default 4.
    pub sigma_y: f64,
    /// Rotation of the envelope axes, radians (eq 2.15's `theta`). Default 0.
    pub theta: f64,
    /// Complex or even-symmetric real filter. Default complex.
    pub kind: FilterKind,
    /// DC removal. Default [`DcRemoval::Envelope`] (zero-mean kernel).
    pub dc: DcRemoval,
}

impl Default for GaborParams {
    fn default() -> Self {
        Self {
            omega_x: 0.5,
            omega_y: 0.0,
            sigma_x: 4.0,
            sigma_y: 4.0,
            theta: 0.0,
            kind: FilterKind::Complex,
            dc: DcRemoval::Envelope,
        }
    }
}

/// An angle is treated as a multiple of pi/2 when it is within this of one (radians):
/// far below any orientation a caller means, far above the rounding of `k * PI / 2`.
const AXIS_ANGLE_TOLERANCE: f64 = 1e-9;

/// Slack below an integer extent before the radius rounds up: `3 * 4.0` computed through
/// `sin`/`cos`/`sqrt` may come out a few ulps above 12 and must still give radius 12.
const RADIUS_SLACK: f64 = 1e-9;

/// The kernel radius (pixels) that covers a half-extent `extent`.
pub(crate) fn radius_of(extent: f64) -> usize {
    (extent - RADIUS_SLACK).ceil().max(0.0) as usize
}

impl GaborParams {
    /// A complex, isotropic, zero-mean filter with frequency `(omega, 0)` rad/pixel and
    /// envelope width `sigma` pixels: it measures shifts along `x`.
    pub fn along_x(omega: f64, sigma: f64) -> Self {
        Self {
            omega_x: omega,
            omega_y: 0.0,
            sigma_x: sigma,
            sigma_y: sigma,
            ..Self::default()
        }
    }

    /// A complex, isotropic, zero-mean filter with frequency `(0, omega)` rad/pixel.
    pub fn along_y(omega: f64, sigma: f64) -> Self {
        Self {
            omega_x: 0.0,
            omega_y: omega,
            sigma_x: sigma,
            sigma_y: sigma,
            ..Self::default()
        }
    }

    /// A complex, zero-mean filter of frequency magnitude `omega` rad/pixel in direction
    /// `direction` (radians from the `x` axis towards `y`), with the envelope axis `x'`
    /// along the frequency: width `sigma_along` pixels along it, `sigma_across` across.
    pub fn oriented(omega: f64, direction: f64, sigma_along: f64, sigma_across: f64) -> Self {
        Self {
            omega_x: omega * direction.cos(),
            omega_y: omega * direction.sin(),
            sigma_x: sigma_along,
            sigma_y: sigma_across,
            theta: direction,
            ..Self::default()
        }
    }

    /// The same filter, even-symmetric (real).
    pub fn even(self) -> Self {
        Self {
            kind: FilterKind::Even,
            ..self
        }
    }

    /// The same filter with the given DC removal.
    pub fn with_dc(self, dc: DcRemoval) -> Self {
        Self { dc, ..self }
    }

    /// The magnitude of the angular frequency `|(omega_x, omega_y)|`, rad/pixel.
    pub fn omega(&self) -> f64 {
        self.omega_x.hypot(self.omega_y)
    }

    /// Checks the parameters: finite, `sigma > 0`, `|omega_x|, |omega_y| <= pi`, and a
    /// non-zero frequency when the DC is removed (else the kernel would vanish).
    pub fn validate(&self) -> Result<()> {
        positive("sigma_x", self.sigma_x)?;
        positive("sigma_y", self.sigma_y)?;
        within_nyquist("omega_x", self.omega_x)?;
        within_nyquist("omega_y", self.omega_y)?;
        if !self.theta.is_finite() {
            return Err(Error::InvalidParameter {
                name: "theta",
                value: self.theta,
                reason: "must be finite",
            });
        }
        if self.dc == DcRemoval::Envelope && self.omega() == 0.0 {
            return Err(Error::InvalidParameter {
                name: "omega",
                value: 0.0,
                reason: "a zero-mean Gabor filter needs a non-zero frequency",
            });
        }
        Ok(())
    }

    /// Half-extent of the envelope's bounding box at `truncate` standard deviations,
    /// `(along x, along y)` in pixels.
    fn extents(&self, truncate: f64) -> (f64, f64) {
        let (s, c) = self.theta.sin_cos();
        let ex = truncate * ((self.sigma_x * c).powi(2) + (self.sigma_y * s).powi(2)).sqrt();
        let ey = truncate * ((self.sigma_x * s).powi(2) + (self.sigma_y * c).powi(2)).sqrt();
        (ex, ey)
    }

    /// Kernel radii `(rx, ry)` in pixels: the kernel covers offsets `-rx..=rx`, `-ry..=ry`.
    pub fn radii(&self, truncate: f64) -> Result<(usize, usize)> {
        self.validate()?;
        positive("truncate", truncate)?;
        let (ex, ey) = self.extents(truncate);
        Ok((radius_of(ex), radius_of(ey)))
    }

    /// The envelope widths along the image axes `(x, y)` when the envelope's axes are
    /// aligned with the image axes (`theta` a multiple of pi/2, or an isotropic envelope).
    pub(crate) fn axis_aligned_sigmas(&self) -> Option<(f64, f64)> {
        if self.sigma_x == self.sigma_y {
            return Some((self.sigma_x, self.sigma_y));
        }
        let quarter = self.theta / (PI / 2.0);
        let k = quarter.round();
        if (quarter - k).abs() * (PI / 2.0) > AXIS_ANGLE_TOLERANCE {
            return None;
        }
        if (k as i64).rem_euclid(2) == 0 {
            Some((self.sigma_x, self.sigma_y))
        } else {
            Some((self.sigma_y, self.sigma_x))
        }
    }

    /// The sampled 2-D kernel, `[dy + ry, dx + rx]` for offsets `dx in -rx..=rx`,
    /// `dy in -ry..=ry` with `(rx, ry) = radii(truncate)`. For [`FilterKind::Even`] the
    /// imaginary parts are zero.
    pub fn kernel(&self, truncate: f64) -> Result<Array2<Complex32>> {
        let (rx, ry) = self.radii(truncate)?;
        let (s, c) = self.theta.sin_cos();
        // the whole bounding box is kept (no elliptical cut), so that an axis-aligned
        // kernel is exactly the outer product of its 1-D factors
        let env = Array2::from_shape_fn((2 * ry + 1, 2 * rx + 1), |(iy, ix)| {
            let dx = ix as f64 - rx as f64;
            let dy = iy as f64 - ry as f64;
            let xp = dx * c + dy * s;
            let yp = -dx * s + dy * c;
            (-(xp * xp) / (2.0 * self.sigma_x.powi(2)) - (yp * yp) / (2.0 * self.sigma_y.powi(2))).exp()
        });
        let z: f64 = env.sum();
        let carrier = |iy: usize, ix: usize| {
            let dx = ix as f64 - rx as f64;
            let dy = iy as f64 - ry as f64;
            Complex64::from_polar(1.0, self.omega_x * dx + self.omega_y * dy)
        };
        // DC of the carrier under the normalised envelope: real by point symmetry
        let dc = match self.dc {
            DcRemoval::None => 0.0,
            DcRemoval::Envelope => {
                env.indexed_iter()
                    .map(|((iy, ix), &e)| e * carrier(iy, ix).re)
                    .sum::<f64>()
                    / z
            }
        };
        Ok(Array2::from_shape_fn(env.dim(), |(iy, ix)| {
            let v = (carrier(iy, ix) - dc) * (env[[iy, ix]] / z);
            match self.kind {
                FilterKind::Complex => Complex32::new(v.re as f32, v.im as f32),
                FilterKind::Even => Complex32::new(v.re as f32, 0.0),
            }
        }))
    }
}

/// A 1-D Gabor filter (eq 2.13) `psi(t) = exp(-t^2 / (2 sigma^2)) / Z * (e^{j omega t} - c)`
/// with the same normalisation and DC-removal conventions as the 2-D filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gabor1d {
    /// Angular frequency, radians per sample, `|omega| <= pi`. Default 0.5.
    pub omega: f64,
    /// Envelope standard deviation, samples, `> 0`. Default 4.
    pub sigma: f64,
    /// Phase offset of the carrier, radians (eq 2.13's `phi`). Default 0.
    pub phase: f64,
    /// DC removal. Default [`DcRemoval::Envelope`].
    pub dc: DcRemoval,
}

impl Default for Gabor1d {
    fn default() -> Self {
        Self {
            omega: 0.5,
            sigma: 4.0,
            phase: 0.0,
            dc: DcRemoval::Envelope,
        }
    }
}

impl Gabor1d {
    /// Checks the parameters (finite, `sigma > 0`, `|omega| <= pi`, non-zero `omega`
    /// with DC removal).
    pub fn validate(&self) -> Result<()> {
        positive("sigma", self.sigma)?;
        within_nyquist("omega", self.omega)?;
        if !self.phase.is_finite() {
            return Err(Error::InvalidParameter {
                name: "phase",
                value: self.phase,
                reason: "must be finite",
            });
        }
        if self.dc == DcRemoval::Envelope && self.omega == 0.0 {
            return Err(Error::InvalidParameter {
                name: "omega",
                value: 0.0,
                reason: "a zero-mean Gabor filter needs a non-zero frequency",
            });
        }
        Ok(())
    }

    /// Kernel radius `ceil(truncate * sigma)` in samples.
    pub fn radius(&self, truncate: f64) -> Result<usize> {
        self.validate()?;
        positive("truncate", truncate)?;
        Ok(radius_of(truncate * self.sigma))
    }

    /// The sampled kernel: element `k` is the offset `k - radius`.
    pub fn kernel(&self, truncate: f64) -> Result<Vec<Complex64>> {
        let r = self.radius(truncate)? as isize;
        let env: Vec<f64> = (-r..=r)
            .map(|t| (-(t * t) as f64 / (2.0 * self.sigma * self.sigma)).exp())
            .collect();
        let z: f64 = env.iter().sum();
        let carrier = |t: isize| Complex64::from_polar(1.0, self.omega * t as f64);
        let dc = match self.dc {
            DcRemoval::None => Complex64::new(0.0, 0.0),
            DcRemoval::Envelope => (-r..=r).zip(&env).map(|(t, e)| carrier(t) * e).sum::<Complex64>() / z,
        };
        let rot = Complex64::from_polar(1.0, self.phase);
        Ok((-r..=r)
            .zip(&env)
            .map(|(t, e)| (carrier(t) - dc) * rot * (e / z))
            .collect())
    }

    /// The frequency response `H(w) = sum_t psi(t) e^{-j w t}` of the sampled kernel.
    pub fn response_at(&self, w: f64, truncate: f64) -> Result<Complex64> {
        let k = self.kernel(truncate)?;
        let r = (k.len() / 2) as isize;
        Ok((-r..=r)
            .zip(&k)
            .map(|(t, v)| v * Complex64::from_polar(1.0, -w * t as f64))
            .sum())
    }

    /// Convolves a signal with the filter (`s[i] = sum_u x[i - u] psi[u]`, reflect border).
    pub fn filter(&self, signal: &[f64], truncate: f64) -> Result<Vec<Complex64>> {
        crate::error::validate_signal(signal, "signal")?;
        let k = self.kernel(truncate)?;
        let r = (k.len() / 2) as isize;
        let n = signal.len();
        Ok((0..n as isize)
            .map(|i| {
                (-r..=r)
                    .zip(&k)
                    .map(|(u, kv)| kv * signal[crate::border::reflect_index(i - u, n)])
                    .sum()
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_mean_kernel_sums_to_zero_and_plain_to_one_at_dc() {
        let p = GaborParams::oriented(0.4, 0.7, 3.0, 5.0);
        let k = p.kernel(3.0).unwrap();
        let s: Complex32 = k.iter().sum();
        assert!(s.norm() < 1e-6, "{s}");
        let plain = p.with_dc(DcRemoval::None).kernel(3.0).unwrap();
        // response at the filter's own frequency of the plain filter is the envelope sum, 1
        let (ry, rx) = ((plain.nrows() / 2) as f64, (plain.ncols() / 2) as f64);
        let h: Complex64 = plain
            .indexed_iter()
            .map(|((iy, ix), v)| {
                let dx = ix as f64 - rx;
                let dy = iy as f64 - ry;
                Complex64::new(v.re as f64, v.im as f64)
                    * Complex64::from_polar(1.0, -(p.omega_x * dx + p.omega_y * dy))
            })
            .sum();
        assert!((h - Complex64::new(1.0, 0.0)).norm() < 1e-6, "{h}");
    }

    #[test]
    fn even_kernel_is_real_part_of_complex() {
        let p = GaborParams::oriented(0.9, 0.3, 4.0, 4.0);
        let c = p.kernel(3.0).unwrap();
        let e = p.even().kernel(3.0).unwrap();
        for (a, b) in c.iter().zip(e.iter()) {
            assert_eq!(a.re, b.re);
            assert_eq!(b.im, 0.0);
        }
    }

    #[test]
    fn bad_parameters_are_typed_errors() {
        let bad_sigma = GaborParams {
            sigma_x: 0.0,
            ..GaborParams::default()
        };
        assert!(matches!(
            bad_sigma.validate(),
            Err(Error::InvalidParameter { name: "sigma_x", .. })
        ));
        let neg_sigma = GaborParams::along_y(0.5, -1.0);
        assert!(matches!(
            neg_sigma.validate(),
            Err(Error::InvalidParameter { .. })
        ));
        let nyq = GaborParams::along_x(3.2, 4.0);
        assert!(matches!(
            nyq.validate(),
            Err(Error::AboveNyquist { name: "omega_x", .. })
        ));
        let nan = GaborParams::along_x(f64::NAN, 4.0);
        assert!(nan.validate().is_err());
        assert!(GaborParams::along_x(0.0, 4.0).validate().is_err());
        assert!(
            GaborParams::along_x(0.0, 4.0)
                .with_dc(DcRemoval::None)
                .validate()
                .is_ok()
        );
        assert!(
            Gabor1d {
                sigma: 0.0,
                ..Gabor1d::default()
            }
            .validate()
            .is_err()
        );
        assert!(matches!(
            Gabor1d {
                omega: -4.0,
                ..Gabor1d::default()
            }
            .validate(),
            Err(Error::AboveNyquist { .. })
        ));
    }

    #[test]
    fn one_d_kernel_matches_eq_2_13_shape() {
        // plain filter: psi(t) / psi(0) = exp(-t^2/2s^2) e^{j w t}
        let g = Gabor1d {
            omega: 0.7,
            sigma: 3.0,
            phase: 0.0,
            dc: DcRemoval::None,
        };
        let k = g.kernel(4.0).unwrap();
        let r = k.len() / 2;
        for (i, v) in k.iter().enumerate() {
            let t = i as f64 - r as f64;
            let expect = Complex64::from_polar((-(t * t) / 18.0).exp(), 0.7 * t) * k[r].re;
            assert!((v - expect).norm() < 1e-12);
        }
    }
}
