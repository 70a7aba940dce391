//! Sub-pixel phase correlation (translation only; thesis section 3.3, [103, 104]).
//!
//! Both images are mean-removed and apodised by a separable Hann window, the
//! normalised cross-power spectrum `C = M R* / |M R*|` (optionally low-pass weighted
//! by a Gaussian against noise) is inverted, and the integer peak is refined with the
//! upsampled matrix DFT of Guizar-Sicairos et al. (2008) in two passes, to
//! `1 / upsample` pixel. Under `moving(x + t) = reference(x)` the peak sits at `t`.
//!
//! The window biases the estimate slightly towards zero; [`register_translation`]
//! removes that bias by re-estimating on the moving image warped by the current
//! estimate. Its first estimate also correlates the images under a mostly flat
//! (Tukey) window and keeps whichever shift makes the overlapping parts correlate
//! better: a shift of a large part of the side puts the common content at opposite
//! borders of the two images, where the Hann window removes most of it (on soft,
//! noisy scenes shifted by 0.4 of the side the Hann window alone gave silent errors
//! of over 100 px; `tests/baselines.rs`).
//!
//! The two images may differ in size: each is windowed over its own extent and both
//! are zero-padded at the bottom and right to the smallest common canvas, so the shift
//! is between the images' own pixel coordinates.

use imaging::geometry::Transform;
use imaging::warp::{Border, Interpolation, WarpOptions, warp};
use ndarray::{Array2, ArrayView2, s};
use num_complex::Complex64;

use crate::error::{Error, Result};
use crate::fft2::{Fft2, signed_bin};

/// Parameters of sub-pixel phase correlation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseCorrConfig {
    /// Final sub-pixel resolution: the peak is located to `1 / upsample` pixel
    /// (default 100).
    pub upsample: usize,
    /// Standard deviation of the Gaussian weight on the cross-power spectrum, as a
    /// fraction of the Nyquist frequency (default 0.5); `0` disables the weighting.
    /// Lower values resist noise better.
    pub lowpass: f64,
    /// Most re-estimation passes on the moving image warped by the current estimate
    /// (default 10), removing the window's bias towards zero shift; they stop when a
    /// pass changes the shift by less than half the sub-pixel resolution.
    pub refinements: usize,
    /// A correlation peak below this height (pure phase correlation peaks at 1 for
    /// identical content) is reported as a failure (default 0.03).
    pub min_peak: f64,
}

impl Default for PhaseCorrConfig {
    fn default() -> Self {
        Self {
            upsample: 100,
            lowpass: 0.5,
            refinements: 10,
            min_peak: 0.03,
        }
    }
}

impl PhaseCorrConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.upsample == 0 {
            return Err(Error::InvalidParameter {
                name: "phasecorr.upsample",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        if !(self.lowpass.is_finite() && self.lowpass >= 0.0) {
            return Err(Error::InvalidParameter {
                name: "phasecorr.lowpass",
                value: self.lowpass,
                reason: "must be finite and >= 0",
            });
        }
        if !(self.min_peak.is_finite() && (0.0..1.0).contains(&self.min_peak)) {
            return Err(Error::InvalidParameter {
                name: "phasecorr.min_peak",
                value: self.min_peak,
                reason: "must be in [0, 1)",
            });
        }
        Ok(())
    }
}

/// A translation found by phase correlation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakEstimate {
    /// The shift `(tx, ty)` in pixels: `moving(x + t) = reference(x)`.
    pub shift: (f64, f64),
    /// Height of the correlation peak (1 = perfect match).
    pub peak: f64,
}

/// The Hann window of `n` samples, `0.5 - 0.5 cos(2π i / (n - 1))` (zero at both
/// ends; all ones for `n < 2`): the taper of every windowed spectrum in the workspace.
pub fn hann(n: usize) -> Vec<f64> {
    if n < 2 {
        return vec![1.0; n];
    }
    (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / (n - 1) as f64).cos())
        .collect()
}

/// The Tukey (tapered cosine) window of `n` samples: flat but for Hann tapers over
/// `fraction / 2` of the samples at each end.
fn tukey(n: usize, fraction: f64) -> Vec<f64> {
    let taper = ((fraction * 0.5 * n as f64).round() as usize).min(n / 2);
    if taper == 0 {
        return vec![1.0; n];
    }
    let ramp = |i: usize| 0.5 - 0.5 * (std::f64::consts::PI * i as f64 / taper as f64).cos();
    (0..n).map(|i| ramp(i.min(n - 1 - i).min(taper))).collect()
}

/// Mean-removed, Hann-windowed copy of `img` as complex numbers.
pub(crate) fn windowed(img: ArrayView2<'_, f32>) -> Array2<Complex64> {
    windowed_on(img, img.dim())
}

/// [`windowed`], zero-padded at the bottom and right to `canvas` (at least the
/// image's size), so that images of different sizes share one frequency grid with
/// their pixel coordinates unchanged.
pub(crate) fn windowed_on(img: ArrayView2<'_, f32>, canvas: (usize, usize)) -> Array2<Complex64> {
    apodised(img, hann, canvas)
}

/// The smallest canvas that holds both images (rows, cols).
pub(crate) fn common_canvas(a: (usize, usize), b: (usize, usize)) -> (usize, usize) {
    (a.0.max(b.0), a.1.max(b.1))
}

/// Mean-removed copy of `img` times the separable window `window(rows) x
/// window(cols)` over the image's own extent, zero-padded to `canvas`, as complex
/// numbers.
fn apodised(img: ArrayView2<'_, f32>, window: Window, canvas: (usize, usize)) -> Array2<Complex64> {
    let (h, w) = img.dim();
    let (wy, wx) = (window(h), window(w));
    let mean = img.iter().map(|&v| v as f64).sum::<f64>() / (h * w).max(1) as f64;
    let value = |v: f32, wy: f64, wx: f64| Complex64::new((v as f64 - mean) * wy * wx, 0.0);
    let dim = (canvas.0.max(h), canvas.1.max(w));
    if dim == (h, w) {
        // no padding: filled in one pass, without zeroing first
        let values = img
            .rows()
            .into_iter()
            .zip(&wy)
            .flat_map(|(src, &wy)| src.into_iter().zip(&wx).map(move |(&v, &wx)| value(v, wy, wx)))
            .collect();
        if let Ok(out) = Array2::from_shape_vec(dim, values) {
            return out;
        }
    }
    let mut out = Array2::zeros(dim);
    for ((src, mut dst), &wy) in img.rows().into_iter().zip(out.rows_mut()).zip(&wy) {
        for ((d, &v), &wx) in dst.iter_mut().zip(src.iter()).zip(&wx) {
            *d = value(v, wy, wx);
        }
    }
    out
}

/// `|z|` without `hypot`'s overflow guard: spectra of 0..255 images are far from the
/// f64 range, and this runs once per frequency.
#[inline]
pub(crate) fn magnitude(z: Complex64) -> f64 {
    (z.re * z.re + z.im * z.im).sqrt()
}

/// The normalised cross-power spectrum `M R* / |M R*|`, Gaussian-weighted.
pub(crate) fn cross_power(fr: &Array2<Complex64>, fm: &Array2<Complex64>, lowpass: f64) -> Array2<Complex64> {
    let (h, w) = fr.dim();
    // Relative magnitude below which a frequency is treated as absent.
    const MAG_FLOOR: f64 = 1e-12;
    let mut out = Array2::zeros((h, w));
    let mut max_mag = 0.0_f64;
    for ((r, m), mut o) in fr.rows().into_iter().zip(fm.rows()).zip(out.rows_mut()) {
        for ((&r, &m), o) in r.iter().zip(m.iter()).zip(o.iter_mut()) {
            *o = m * r.conj();
            max_mag = max_mag.max(magnitude(*o));
        }
    }
    let floor = MAG_FLOOR * max_mag.max(f64::MIN_POSITIVE);
    // the Gaussian weight is separable: exp(-(fx² + fy²) / 2l²) = gx(fx) gy(fy), with
    // frequencies as fractions of Nyquist
    let weight = |n: usize| -> Vec<f64> {
        (0..n)
            .map(|i| {
                if lowpass > 0.0 {
                    let f = signed_bin(i, n) / (0.5 * n as f64);
                    (-(f * f) / (2.0 * lowpass * lowpass)).exp()
                } else {
                    1.0
                }
            })
            .collect()
    };
    let (gy, gx) = (weight(h), weight(w));
    for (mut o, &gy) in out.rows_mut().into_iter().zip(&gy) {
        for (o, &gx) in o.iter_mut().zip(&gx) {
            let n = magnitude(*o);
            *o = if n > floor {
                *o * (gy * gx / n)
            } else {
                Complex64::new(0.0, 0.0)
            };
        }
    }
    out
}

/// Locates the correlation peak of a cross-power spectrum `c` to sub-pixel precision.
pub(crate) fn locate_peak(c: &Array2<Complex64>, upsample: usize, fft: &Fft2) -> PeakEstimate {
    let mut corr = c.clone();
    fft.inverse(&mut corr);
    refine_peak(c, &corr, |v| v.re, upsample)
}

/// [`locate_peak`] of two cross-power spectra from one inverse transform: each is
/// Hermitian (its surface is real), so the transform of `c1 + i c2` carries the first
/// surface in its real part and the second in its imaginary part.
fn locate_peak_pair(
    c1: &Array2<Complex64>,
    c2: &Array2<Complex64>,
    upsample: usize,
    fft: &Fft2,
) -> (PeakEstimate, PeakEstimate) {
    let mut z = c1.clone();
    for (z, &b) in z.iter_mut().zip(c2.iter()) {
        *z += Complex64::new(-b.im, b.re);
    }
    fft.inverse(&mut z);
    rayon::join(
        || refine_peak(c1, &z, |v| v.re, upsample),
        || refine_peak(c2, &z, |v| v.im, upsample),
    )
}

/// The peak of the correlation surface `part(corr)` (the inverse transform of `c`) at
/// a whole pixel, refined on the matrix DFT of `c`.
fn refine_peak(
    c: &Array2<Complex64>,
    corr: &Array2<Complex64>,
    part: fn(&Complex64) -> f64,
    upsample: usize,
) -> PeakEstimate {
    let (h, w) = c.dim();
    let norm: f64 = c
        .iter()
        .map(|&v| magnitude(v))
        .sum::<f64>()
        .max(f64::MIN_POSITIVE);
    let (mut best, mut at) = (f64::MIN, (0usize, 0usize));
    for (y, row) in corr.rows().into_iter().enumerate() {
        for (x, v) in row.iter().enumerate() {
            let v = part(v);
            if v > best {
                best = v;
                at = (y, x);
            }
        }
    }
    let mut sy = signed_bin(at.0, h);
    let mut sx = signed_bin(at.1, w);
    let mut peak = best * (h * w) as f64 / norm;
    // Two refinement passes: 1/10 px over ±1.5 px, then 1/upsample over ±1.5/10 px.
    const COARSE_UP: f64 = 10.0;
    const HALF_WINDOW: f64 = 1.5;
    let passes: &[(f64, f64)] = if upsample as f64 <= COARSE_UP {
        &[(HALF_WINDOW, upsample as f64)]
    } else {
        &[
            (HALF_WINDOW, COARSE_UP),
            (HALF_WINDOW / COARSE_UP, upsample as f64),
        ]
    };
    for &(half, up) in passes {
        // an odd number of samples centred on the current peak
        let m = (half * up).round() as usize;
        let offs: Vec<f64> = (0..=2 * m).map(|k| (k as f64 - m as f64) / up).collect();
        let xs: Vec<f64> = offs.iter().map(|o| sx + o).collect();
        let ys: Vec<f64> = offs.iter().map(|o| sy + o).collect();
        let surf = dft_at(c, &ys, &xs);
        let (mut b, mut bi) = (f64::MIN, (0, 0));
        for ((j, k), v) in surf.indexed_iter() {
            if *v > b {
                b = *v;
                bi = (j, k);
            }
        }
        sy = ys[bi.0];
        sx = xs[bi.1];
        peak = b / norm;
    }
    PeakEstimate {
        shift: (sx, sy),
        peak,
    }
}

/// Real part of the inverse DFT of the Hermitian `c` (the spectrum of a real surface)
/// evaluated at the points `ys x xs` (matrix DFT), `Re(E_y c E_x)`.
///
/// The product `T = c E_x` is formed for the rows of non-negative frequency only; a
/// row of frequency `-v` is `T(-v) = T(v)* + c(v, w/2)* 2i sin(π x)`, by `c(-v, -u) =
/// c(v, u)*`, where the second term is the Nyquist column's (for even `w`), whose
/// frequency `w/2` is its own mirror. That halves the work.
fn dft_at(c: &Array2<Complex64>, ys: &[f64], xs: &[f64]) -> Array2<f64> {
    let (h, w) = c.dim();
    let tau = 2.0 * std::f64::consts::PI;
    let mut ex = Array2::zeros((w, xs.len()));
    for (u, mut row) in ex.rows_mut().into_iter().enumerate() {
        let f = tau * signed_bin(u, w);
        for (e, &x) in row.iter_mut().zip(xs) {
            *e = Complex64::from_polar(1.0, f * x / w as f64);
        }
    }
    let mut ey = Array2::zeros((ys.len(), h));
    for (mut row, &y) in ey.rows_mut().into_iter().zip(ys) {
        for (v, e) in row.iter_mut().enumerate() {
            *e = Complex64::from_polar(1.0, tau * signed_bin(v, h) * y / h as f64);
        }
    }
    let half = h / 2 + 1;
    let mut t = Array2::zeros((h, xs.len()));
    t.slice_mut(s![..half, ..])
        .assign(&c.slice(s![..half, ..]).dot(&ex));
    // the Nyquist column's share of each mirrored row, per sample x: 2i sin(π x)
    let nyquist: Vec<Complex64> = xs
        .iter()
        .map(|&x| {
            if w % 2 == 0 {
                Complex64::new(0.0, 2.0 * (std::f64::consts::PI * x).sin())
            } else {
                Complex64::new(0.0, 0.0)
            }
        })
        .collect();
    for v in half..h {
        let mirror = h - v;
        let cn = c[[mirror, w / 2]].conj();
        let (src, mut dst) = t.multi_slice_mut((s![mirror, ..], s![v, ..]));
        for ((d, s), n) in dst.iter_mut().zip(src.iter()).zip(&nyquist) {
            *d = s.conj() + cn * n;
        }
    }
    ey.dot(&t).mapv(|v| v.re)
}

/// One phase correlation of `reference` and `moving` (validated; of any sizes: each
/// is windowed over its own extent and both are zero-padded to a common canvas).
pub fn phase_correlate(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    cfg: &PhaseCorrConfig,
) -> Result<PeakEstimate> {
    let fft = Fft2::new(common_canvas(reference.dim(), moving.dim()));
    Ok(correlate_with(reference, moving, hann, &fft, cfg))
}

/// Phase correlation with the separable window `window`, on the canvas of `fft`
/// (which holds both images).
fn correlate_with(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    window: Window,
    fft: &Fft2,
    cfg: &PhaseCorrConfig,
) -> PeakEstimate {
    let (fr, fm) = spectrum_pair(reference, moving, window, fft);
    let c = cross_power(&fr, &fm, cfg.lowpass);
    locate_peak(&c, cfg.upsample, fft)
}

/// A separable window: its weights for `n` samples.
type Window = fn(usize) -> Vec<f64>;

/// The spectrum of `img` apodised by `window` on the canvas of `fft`.
fn spectrum(img: ArrayView2<'_, f32>, window: Window, fft: &Fft2) -> Array2<Complex64> {
    let mut f = apodised(img, window, fft.dim());
    fft.forward(&mut f);
    f
}

/// The spectra of `a` and `b`, each made as by [`spectrum`], from one complex
/// transform: both apodised images are real, so with `Z` the transform of `a + i b`,
/// `A(k) = (Z(k) + Z*(-k)) / 2` and `B(k) = (Z(k) - Z*(-k)) / 2i`. Both come out
/// exactly Hermitian.
fn spectrum_pair(
    a: ArrayView2<'_, f32>,
    b: ArrayView2<'_, f32>,
    window: Window,
    fft: &Fft2,
) -> (Array2<Complex64>, Array2<Complex64>) {
    let (mut z, mut other) = rayon::join(
        || apodised(a, window, fft.dim()),
        || apodised(b, window, fft.dim()),
    );
    for (z, o) in z.iter_mut().zip(other.iter()) {
        z.im = o.re;
    }
    fft.forward(&mut z);
    let (h, w) = z.dim();
    if let (Some(zs), Some(bs)) = (z.as_slice_mut(), other.as_slice_mut()) {
        // each bin and its mirror (-v, -u) are unpacked together, in place in `z`
        for v in 0..h {
            let vn = (h - v) % h;
            for u in 0..w {
                let un = (w - u) % w;
                let (k, kn) = (v * w + u, vn * w + un);
                if kn < k {
                    continue;
                }
                let (p, q) = (zs[k], zs[kn]);
                let spectrum_a =
                    |p: Complex64, q: Complex64| Complex64::new(0.5 * (p.re + q.re), 0.5 * (p.im - q.im));
                let spectrum_b =
                    |p: Complex64, q: Complex64| Complex64::new(0.5 * (p.im + q.im), 0.5 * (q.re - p.re));
                zs[k] = spectrum_a(p, q);
                bs[k] = spectrum_b(p, q);
                zs[kn] = spectrum_a(q, p);
                bs[kn] = spectrum_b(q, p);
            }
        }
        (z, other)
    } else {
        // not reached: both arrays are made in standard layout above
        (spectrum(a, window, fft), spectrum(b, window, fft))
    }
}

/// Phase correlation of the reference spectrum `fr` (made by [`spectrum`] with the
/// same window and `fft`) with `moving`: the refinement passes correlate one
/// reference with several warped moving images.
fn correlate_spectrum(
    fr: &Array2<Complex64>,
    moving: ArrayView2<'_, f32>,
    window: Window,
    fft: &Fft2,
    cfg: &PhaseCorrConfig,
) -> PeakEstimate {
    let fm = spectrum(moving, window, fft);
    let c = cross_power(fr, &fm, cfg.lowpass);
    locate_peak(&c, cfg.upsample, fft)
}

/// Share of each side the window of the second first-pass correlation tapers
/// ([`first_pass`]): the rest is flat.
const FLAT_WINDOW_TAPER: f64 = 0.2;
/// Two first-pass shifts closer than this (pixels) are the same estimate.
const SAME_SHIFT: f64 = 1.0;
/// Fewest reference pixels a shift must leave overlapping the moving image for its
/// overlap correlation to count, as a fraction of the image.
const MIN_OVERLAP_SHARE: f64 = 0.1;

/// The first, whole-shift estimate. The Hann window suits small shifts, but a large
/// one puts the two images' common part at opposite borders, where the window takes
/// it away (a shift of a third of the side leaves a few per cent of the common
/// energy): a second correlation with a mostly flat window (Tukey) sees it. When they
/// disagree, the shift under which the images' overlapping parts correlate better
/// wins.
/// `hann_spectra` are the two images' Hann-windowed spectra on the canvas of `fft`.
fn first_pass(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    (hann_spectra, fft): ((&Array2<Complex64>, &Array2<Complex64>), &Fft2),
    cfg: &PhaseCorrConfig,
) -> Result<PeakEstimate> {
    // independent: the second core takes one when it is idle
    let (hann_power, (flat_reference, flat_moving)) = rayon::join(
        || cross_power(hann_spectra.0, hann_spectra.1, cfg.lowpass),
        || spectrum_pair(reference, moving, |n| tukey(n, FLAT_WINDOW_TAPER), fft),
    );
    let flat_power = cross_power(&flat_reference, &flat_moving, cfg.lowpass);
    let (hann_pass, flat) = locate_peak_pair(&hann_power, &flat_power, cfg.upsample, fft);
    let (a, b) = (hann_pass.shift, flat.shift);
    if (a.0 - b.0).hypot(a.1 - b.1) < SAME_SHIFT {
        return Ok(hann_pass);
    }
    // each shift scored at whole pixels, over at least MIN_OVERLAP_SHARE of the
    // smaller image
    let ((h, w), (hm, wm)) = (reference.dim(), moving.dim());
    // reference pixels 0..n whose shifted position lies in the moving image's 0..m
    let common = |n: usize, m: usize, d: f64| (n as f64).min(m as f64 - d) - d.min(0.0).abs();
    let score = |e: &PeakEstimate| -> f64 {
        let (dx, dy) = (e.shift.0.round(), e.shift.1.round());
        let overlap = common(w, wm, dx).max(0.0) * common(h, hm, dy).max(0.0);
        if overlap < MIN_OVERLAP_SHARE * (h * w).min(hm * wm) as f64 {
            return f64::MIN;
        }
        // the overlap test bounds both shifts by the sides
        shifted_correlation(reference, moving, (dx as isize, dy as isize))
    };
    Ok(if score(&flat) > score(&hann_pass) {
        flat
    } else {
        hann_pass
    })
}

/// [`aligned_correlation`] under the whole-pixel shift `(dx, dy)`, `moving(x + dx, y +
/// dy)`, without a warp: the pixels pair up directly, in the same order, so the value
/// is the same.
fn shifted_correlation(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    (dx, dy): (isize, isize),
) -> f64 {
    let (hm, wm) = (moving.nrows() as isize, moving.ncols() as isize);
    let pairs = reference.rows().into_iter().enumerate().flat_map(|(y, row)| {
        let my = y as isize + dy;
        let mrow = (0..hm).contains(&my).then(|| moving.row(my as usize));
        row.into_iter().enumerate().filter_map(move |(x, &a)| {
            let mx = x as isize + dx;
            let m = mrow.as_ref()?;
            (0..wm).contains(&mx).then(|| (a as f64, m[mx as usize] as f64))
        })
    });
    imaging::metrics::correlation(pairs).unwrap_or(0.0)
}

/// The correlation coefficient of `reference` and `moving` warped into its frame by
/// `h` (`moving(h x)`), over the pixels that map inside `moving`; 0 without overlap
/// or contrast.
pub(crate) fn aligned_correlation(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    h: &Transform,
) -> Result<f64> {
    let opts = WarpOptions {
        interpolation: Interpolation::Bilinear,
        border: Border::Replicate,
        mask: true,
    };
    let w = warp(moving, h, reference.dim(), &opts)?;
    let Some(mask) = w.mask else {
        return Ok(0.0);
    };
    let pairs = reference
        .iter()
        .zip(w.image.iter())
        .zip(mask.iter())
        .filter(|(_, inside)| **inside)
        .map(|((&a, &b), _)| (a as f64, b as f64));
    Ok(imaging::metrics::correlation(pairs).unwrap_or(0.0))
}

/// Translation registration: phase correlation, then up to `cfg.refinements`
/// re-estimations on the warped moving image. Returns the translation, the final
/// peak height and the number of passes.
pub fn register_translation(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    cfg: &PhaseCorrConfig,
) -> Result<(Transform, f64)> {
    register_translation_counted(reference, moving, cfg).map(|(t, p, _)| (t, p))
}

/// As [`register_translation`], also returning the number of correlation passes.
pub fn register_translation_counted(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    cfg: &PhaseCorrConfig,
) -> Result<(Transform, f64, usize)> {
    cfg.validate()?;
    let fft = Fft2::new(common_canvas(reference.dim(), moving.dim()));
    let (hann_reference, hann_moving) = spectrum_pair(reference, moving, hann, &fft);
    let first = first_pass(reference, moving, ((&hann_reference, &hann_moving), &fft), cfg)?;
    if first.peak < cfg.min_peak {
        return Err(Error::NotConverged {
            method: "phasecorr",
            detail: format!(
                "correlation peak {:.4} below {:.4}: the images do not overlap or lack texture",
                first.peak, cfg.min_peak
            ),
        });
    }
    let (mut tx, mut ty) = first.shift;
    let mut peak = first.peak;
    let opts = WarpOptions::default();
    let mut passes = 1;
    // the warped moving image has the reference's size: a canvas of that size, where
    // the first pass's reference spectrum serves when the sizes are equal
    let refined = if fft.dim() == reference.dim() {
        None
    } else {
        let fft = Fft2::new(reference.dim());
        let fr = spectrum(reference, hann, &fft);
        Some((fr, fft))
    };
    let (fr, fft) = refined
        .as_ref()
        .map_or((&hann_reference, &fft), |(fr, fft)| (fr, fft));
    for _ in 0..cfg.refinements {
        let t = Transform::translation(tx, ty);
        let w = warp(moving, &t, reference.dim(), &opts)?;
        let r = correlate_spectrum(fr, w.image.view(), hann, fft, cfg);
        tx += r.shift.0;
        ty += r.shift.1;
        peak = r.peak;
        passes += 1;
        if r.shift.0.hypot(r.shift.1) < 0.5 / cfg.upsample as f64 {
            break;
        }
    }
    Ok((Transform::translation(tx, ty), peak, passes))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic, non-symmetric test image of `dim` pixels.
    fn image(dim: (usize, usize), seed: f32) -> Array2<f32> {
        Array2::from_shape_fn(dim, |(y, x)| {
            (seed * 0.37 * x as f32 + 0.11 * (y * y) as f32).sin() * 40.0 + 0.3 * (x * y) as f32
        })
    }

    fn max_abs(a: &Array2<Complex64>) -> f64 {
        a.iter().map(|&v| magnitude(v)).fold(0.0, f64::max)
    }

    #[test]
    fn a_packed_pair_of_spectra_matches_two_transforms() {
        // even and odd sides, and images of different sizes on a common canvas
        for (da, db) in [((16, 12), (16, 12)), ((15, 9), (15, 9)), ((13, 10), (9, 7))] {
            let (a, b) = (image(da, 1.0), image(db, 2.3));
            let fft = Fft2::new(common_canvas(da, db));
            let (pa, pb) = spectrum_pair(a.view(), b.view(), hann, &fft);
            let (sa, sb) = (spectrum(a.view(), hann, &fft), spectrum(b.view(), hann, &fft));
            for (packed, single) in [(&pa, &sa), (&pb, &sb)] {
                let scale = max_abs(single);
                assert!(scale > 1.0);
                let diff = max_abs(&(packed - single));
                assert!(diff <= 1e-12 * scale, "{da:?} {db:?}: {diff:e} of {scale:e}");
            }
        }
    }

    #[test]
    fn the_folded_matrix_dft_matches_the_full_sum() {
        for dim in [(16, 12), (15, 9), (8, 7), (1, 6)] {
            let (a, b) = (image(dim, 1.7), image(dim, 0.6));
            let fft = Fft2::new(dim);
            let (fa, fb) = spectrum_pair(a.view(), b.view(), hann, &fft);
            let c = cross_power(&fa, &fb, 0.5);
            let (h, w) = dim;
            let ys = [-1.3, 0.0, 0.45, 2.05];
            let xs = [-0.7, 0.25, 1.5];
            let folded = dft_at(&c, &ys, &xs);
            let tau = 2.0 * std::f64::consts::PI;
            for (j, &y) in ys.iter().enumerate() {
                for (k, &x) in xs.iter().enumerate() {
                    let mut sum = Complex64::new(0.0, 0.0);
                    for v in 0..h {
                        for u in 0..w {
                            let phase =
                                tau * (signed_bin(v, h) * y / h as f64 + signed_bin(u, w) * x / w as f64);
                            sum += c[[v, u]] * Complex64::from_polar(1.0, phase);
                        }
                    }
                    let got = folded[[j, k]];
                    assert!(
                        (got - sum.re).abs() <= 1e-9 * (h * w) as f64,
                        "{dim:?} at ({y}, {x}): {got} vs {}",
                        sum.re
                    );
                }
            }
        }
    }

    #[test]
    fn a_packed_pair_of_peaks_matches_two_searches() {
        let dim = (32, 24);
        let fft = Fft2::new(dim);
        let (a, b, c) = (image(dim, 1.0), image(dim, 1.9), image(dim, 0.8));
        let (fa, fb) = spectrum_pair(a.view(), b.view(), hann, &fft);
        let (_, fc) = spectrum_pair(a.view(), c.view(), hann, &fft);
        let (p1, p2) = (cross_power(&fa, &fb, 0.5), cross_power(&fa, &fc, 0.5));
        let (e1, e2) = locate_peak_pair(&p1, &p2, 20, &fft);
        for (pair, single) in [(e1, locate_peak(&p1, 20, &fft)), (e2, locate_peak(&p2, 20, &fft))] {
            assert_eq!(pair.shift, single.shift);
            assert!((pair.peak - single.peak).abs() <= 1e-12);
        }
    }

    #[test]
    fn a_whole_pixel_shift_correlates_as_the_warp_does() {
        let reference = image((20, 17), 1.3);
        for moving in [image((20, 17), 0.9), image((14, 19), 2.1)] {
            for shift in [(0, 0), (3, -2), (-5, 4), (16, 0), (0, -19), (30, 2)] {
                let t = Transform::translation(shift.0 as f64, shift.1 as f64);
                let warped = aligned_correlation(reference.view(), moving.view(), &t).unwrap_or(f64::NAN);
                let direct = shifted_correlation(reference.view(), moving.view(), shift);
                assert_eq!(
                    direct.to_bits(),
                    warped.to_bits(),
                    "{shift:?}: {direct} vs {warped}"
                );
            }
        }
    }
}
