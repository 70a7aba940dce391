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

/// `arg(z)` in `(-pi, pi]`; `arg(0) = 0`.
///
/// Computed without a libm call, since the registration loops take it millions of
/// times per image pair: the octant reduction `t = min(|re|, |im|) / max(|re|, |im|)`
/// in `[0, 1]`, then `atan t = t (1 + a2 t² + … + a16 t¹⁶)` (Abramowitz & Stegun
/// 4.4.49, absolute error ≤ 2·10⁻⁸ rad), then the octant's reflection. The result is
/// within 3·10⁻⁷ rad of the exact angle (f32 rounding dominates; `atan2f` is within
/// about 1·10⁻⁷). Unlike `atan2`, a negative real with a `-0.0` imaginary part gives
/// `pi`, not `-pi`.
#[inline(always)]
pub fn arg(z: Complex32) -> f32 {
    const A: [f32; 8] = [
        -0.333_331_45,
        0.199_935_51,
        -0.142_089,
        0.106_562_64,
        -0.075_289_64,
        0.042_909_61,
        -0.016_165_737,
        0.002_866_225_7,
    ];
    let (ax, ay) = (z.re.abs(), z.im.abs());
    let (lo, hi) = if ax >= ay { (ay, ax) } else { (ax, ay) };
    // selects rather than early returns, so that loops over many values overlap them
    let t = if hi > 0.0 { lo / hi } else { 0.0 };
    let t2 = t * t;
    let mut p = A[7];
    for &c in A[..7].iter().rev() {
        p = p * t2 + c;
    }
    // plain multiply-adds: `mul_add` is a libm call on CPUs without FMA
    let mut a = t * (p * t2 + 1.0);
    if ay > ax {
        a = std::f32::consts::FRAC_PI_2 - a;
    }
    if z.re < 0.0 {
        a = PI - a;
    }
    let a = if z.im < 0.0 { -a } else { a };
    // NaN in, NaN out (the comparisons above are all false for NaN)
    if z.re.is_nan() || z.im.is_nan() {
        f32::NAN
    } else {
        a
    }
}

/// `out[i] = arg(re[i] + i im[i])` ([`arg`]) over the common length of the slices, on
/// the widest vector unit the CPU has (the evaluation is branch-free, so it vectorises).
pub fn arg_into(re: &[f32], im: &[f32], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 support was detected at run time just above.
        return unsafe { arg_into_avx2(re, im, out) };
    }
    arg_into_body(re, im, out)
}

/// [`arg_into_body`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn arg_into_avx2(re: &[f32], im: &[f32], out: &mut [f32]) {
    arg_into_body(re, im, out)
}

#[inline(always)]
fn arg_into_body(re: &[f32], im: &[f32], out: &mut [f32]) {
    for ((o, &r), &i) in out.iter_mut().zip(re).zip(im) {
        *o = arg(Complex32::new(r, i));
    }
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
        col_pass_into(&rows, &g, false, &mut out, 1);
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
    fn arg_into_matches_arg() {
        let re: Vec<f32> = (0..1000).map(|i| ((i * 37) % 101) as f32 - 50.0).collect();
        let im: Vec<f32> = (0..1000).map(|i| ((i * 53) % 97) as f32 - 48.0).collect();
        let mut out = vec![9.0f32; 1000];
        arg_into(&re, &im, &mut out);
        for ((o, &r), &i) in out.iter().zip(&re).zip(&im) {
            assert!((o - arg(Complex32::new(r, i))).abs() < 1e-6);
        }
    }

    #[test]
    fn arg_matches_the_exact_angle_on_every_octant() {
        let mut worst = 0.0f64;
        // a dense sweep of angles and magnitudes spanning many binades
        for i in 0..200_000 {
            let theta = -std::f64::consts::PI + 2.0 * std::f64::consts::PI * (i as f64 + 0.5) / 200_000.0;
            for mag in [1e-20f64, 1e-3, 1.0, 7.5e4] {
                let z = Complex32::new((mag * theta.cos()) as f32, (mag * theta.sin()) as f32);
                let exact = (z.im as f64).atan2(z.re as f64);
                worst = worst.max((arg(z) as f64 - exact).abs());
            }
        }
        assert!(worst < 3e-7, "worst error {worst:e} rad");
        assert_eq!(arg(Complex32::new(0.0, 0.0)), 0.0);
        assert_eq!(arg(Complex32::new(1.0, 0.0)), 0.0);
        assert!((arg(Complex32::new(0.0, 2.0)) - std::f32::consts::FRAC_PI_2).abs() < 1e-7);
        assert!((arg(Complex32::new(0.0, -2.0)) + std::f32::consts::FRAC_PI_2).abs() < 1e-7);
        assert_eq!(arg(Complex32::new(-1.0, 0.0)), PI);
        assert!(arg(Complex32::new(f32::NAN, 1.0)).is_nan());
    }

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
