//! Per-frame illumination compensation: the diagonal `L_k` of eq 2.32 estimated as a
//! smooth gain field of frame `k` relative to the reference, with a constant offset.
//!
//! With the reference warped into frame `k` (`r(u) = y_ref(H_k⁻¹ u)`) and both images
//! smoothed to suppress noise and residual misregistration, the gain is the
//! polynomial `g(u) = Σ_j c_j φ_j(u)` of total degree `d` in normalised coordinates
//! and the offset a constant `b` that minimise `Σ_u (y_k(u) - g(u) r(u) - b)²` over
//! pixels seen by both frames — a small linear least-squares problem (16 unknowns for
//! the default `d = 4`), sampled every `⌊smoothing⌋` pixels. The fit is refitted
//! twice without the samples whose residual exceeds three robust standard deviations
//! (1.4826 MAD) of the previous fit, so that a moving object or an occlusion does not
//! bend the whole field. Frames lit differently then enter the reconstruction as
//! `y_k - b ≈ g_k ⊙ H_k x`, so they do not leave blotches in the HR image; `x` keeps
//! the reference's lighting.
//!
//! The offset ([`IlluminationConfig::offset`]) is beyond the thesis's `L_k`: a gain
//! alone cannot describe frames whose contrast differs about a level other than
//! black — an exposure or contrast setting above a black level, haze, a different
//! tone curve. On 24 bursts of other scenes whose frames but the reference have a
//! contrast of 0.3–1 about a grey level of 64–192, the recommended reconstruction
//! gave a geometric-mean `eps_re` of 1.054x bicubic's with the gain alone and 0.603x
//! with the offset, close to the evenly lit bursts' 0.576x; on evenly lit, flickering
//! and radially lit bursts the offset changed it by under 0.1 % (`cargo run
//! --release -p srrecon --example illumination`). The offset is kept only where it
//! explains the frame markedly better than the gain alone ([`OFFSET_ACCEPT`]): fitted
//! on every frame, it lowered the contrast of sharp, aliased bursts, whose frames
//! differ by detail they do not share (photographs, `xtask/studies/psf_photos.py
//! --policies auto`: geometric mean 0.670 against 0.668, one x3 burst 27 % worse);
//! with the test, the 120 photograph bursts are unchanged (0.668, none by more than
//! 0.2 %). A reference at another contrast
//! than the other frames is fine as well: the reconstruction is then the scene in the
//! reference's photometry (test `frames_of_another_contrast_enter_with_an_offset`: a
//! reference at a third of the contrast within 1.3x of the equal-contrast error).

use imaging::Image;
use imaging::geometry::Transform;
use imaging::warp::{Border, Interpolation, WarpOptions, warp};
use ndarray::ArrayView2;

use crate::error::{Error, Result};
use crate::frames::check_image;
use crate::psf::{Kernel, Psf, blur};

/// Warped reference values below this (grey levels) carry too little signal for a
/// ratio and are left out of the fit.
const MIN_SIGNAL: f32 = 1.0;

/// Fits of the gain polynomial: the least-squares fit and refits without the
/// samples it leaves unexplained.
const GAIN_FIT_ROUNDS: usize = 3;

/// A sample whose residual exceeds this many robust standard deviations is left
/// out of the next refit.
const GAIN_FIT_REJECT: f64 = 3.0;

/// The offset is used only where it lowers the robust scale of the fit's residuals to
/// at most this fraction of the gain-only fit's. An intercept also absorbs the
/// dilution of the fitted slope by detail the two frames do not share (aliasing,
/// noise: regression towards the mean), which would lower the contrast of frames
/// that need no correction (a sharp photograph burst at x3 came out 27 % worse with
/// the offset always on); a real contrast change about a grey level other than black
/// leaves the gain-only fit far off, with residuals several times larger.
pub const OFFSET_ACCEPT: f64 = 0.8;

/// Standard deviation of a Gaussian per median absolute deviation.
const MAD_TO_SIGMA: f64 = 1.4826;

/// A pivot below this fraction of the largest matrix entry counts as zero (the fit
/// is singular: too little overlap or texture).
const PIVOT_EPS: f64 = 1e-12;

/// Parameters of [`estimate_illumination`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IlluminationConfig {
    /// Total degree of the gain polynomial (0 = one global gain). Default 4 (15
    /// coefficients): enough for the curvature of a point-source fall-off.
    pub degree: usize,
    /// Standard deviation (LR pixels) of the Gaussian smoothing applied to both
    /// images before fitting; the fit then samples every `⌊smoothing⌋`-th pixel of
    /// each row and column. Default 2.
    pub smoothing: f64,
    /// The fitted field is clamped to `[min_gain, 1 / min_gain]`. Default 0.05.
    pub min_gain: f64,
    /// Fit a constant offset with the gain (`frame ≈ g ⊙ r + b`, grey levels) rather
    /// than the gain alone, kept where it explains the frame markedly better
    /// ([`OFFSET_ACCEPT`]). Default true.
    pub offset: bool,
}

impl Default for IlluminationConfig {
    fn default() -> Self {
        Self {
            degree: 4,
            smoothing: 2.0,
            min_gain: 0.05,
            offset: true,
        }
    }
}

impl IlluminationConfig {
    /// Checks the parameters: `min_gain` in (0, 1), `smoothing` a valid Gaussian
    /// sigma.
    pub fn validate(&self) -> Result<()> {
        if !(self.min_gain.is_finite() && self.min_gain > 0.0 && self.min_gain < 1.0) {
            return Err(Error::InvalidParameter {
                name: "min_gain",
                value: self.min_gain,
                reason: "must be in (0, 1)",
            });
        }
        Kernel::new(&Psf::Gaussian {
            sigma: self.smoothing,
        })?;
        Ok(())
    }
}

/// The monomials `ξ^a η^b`, `a + b <= degree`, at normalised coordinates in [-1, 1].
fn basis(xi: f64, eta: f64, degree: usize, out: &mut Vec<f64>) {
    out.clear();
    for total in 0..=degree {
        for b in 0..=total {
            out.push(xi.powi((total - b) as i32) * eta.powi(b as i32));
        }
    }
}

/// Solves the symmetric system `a x = b` (n x n, row-major) by Gaussian elimination
/// with partial pivoting; `None` if singular.
fn solve(mut a: Vec<f64>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for col in 0..n {
        let piv = (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))?;
        if a[piv * n + col].abs() <= PIVOT_EPS * scale {
            return None;
        }
        if piv != col {
            for k in 0..n {
                a.swap(piv * n + k, col * n + k);
            }
            b.swap(piv, col);
        }
        for row in col + 1..n {
            let f = a[row * n + col] / a[col * n + col];
            for k in col..n {
                a[row * n + k] -= f * a[col * n + k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|k| a[row * n + k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row * n + row];
    }
    Some(x)
}

/// The illumination of a frame relative to the reference: `frame ≈ gain ⊙
/// reference(H⁻¹ ·) + offset`.
#[derive(Debug, Clone, PartialEq)]
pub struct Illumination {
    /// Gain field, an image of the frame's size.
    pub gain: Image,
    /// Offset, grey levels (0 without [`IlluminationConfig::offset`], or where the
    /// gain alone explains the frame about as well).
    pub offset: f32,
}

/// Estimates the illumination of `frame` relative to `reference` (`x_frame = H
/// x_ref`): a gain field of the frame's size and, with
/// [`IlluminationConfig::offset`], a constant offset.
pub fn estimate_illumination(
    reference: ArrayView2<'_, f32>,
    frame: ArrayView2<'_, f32>,
    transform: &Transform,
    config: &IlluminationConfig,
) -> Result<Illumination> {
    check_image(reference, "reference frame", 0)?;
    check_image(frame, "frame", 0)?;
    config.validate()?;
    let inv = transform.inverse().map_err(|_| Error::DegenerateTransform {
        frame: 0,
        reason: "singular matrix",
    })?;
    let opts = WarpOptions {
        interpolation: Interpolation::Bicubic,
        border: Border::Replicate,
        mask: true,
    };
    let warped = warp(reference, &inv, frame.dim(), &opts)?;
    let kernel = Kernel::new(&Psf::Gaussian {
        sigma: config.smoothing,
    })?;
    let r = blur(warped.image.view(), &kernel);
    let f = blur(frame, &kernel);
    let (h, w) = frame.dim();
    let norm = |i: usize, n: usize| {
        if n > 1 {
            2.0 * i as f64 / (n - 1) as f64 - 1.0
        } else {
            0.0
        }
    };
    let mut phi = Vec::new();
    basis(0.0, 0.0, config.degree, &mut phi);
    // the gain's coefficients, then the offset's
    let n_gain = phi.len();
    let n = n_gain + usize::from(config.offset);
    // both images are smoothed over `smoothing` pixels, so samples closer than that
    // are nearly redundant: fit on a grid of that spacing
    let stride = (config.smoothing.floor() as usize).max(1);
    // f of every usable sample, and its row of the design matrix (`n` per sample)
    let mut samples: Vec<f64> = Vec::new();
    let mut phis: Vec<f64> = Vec::new();
    for y in (0..h).step_by(stride) {
        for x in (0..w).step_by(stride) {
            let inside = warped.mask.as_ref().is_none_or(|m| m[[y, x]]);
            let rv = r[[y, x]];
            if inside && rv >= MIN_SIGNAL {
                samples.push(f[[y, x]] as f64);
                basis(norm(x, w), norm(y, h), config.degree, &mut phi);
                phis.extend(phi.iter().map(|p| rv as f64 * p));
                if config.offset {
                    phis.push(1.0);
                }
            }
        }
    }
    if samples.len() < n {
        return Err(Error::InvalidParameter {
            name: "illumination overlap (pixels)",
            value: samples.len() as f64,
            reason: "too few overlapping, non-dark pixels to fit the gain polynomial",
        });
    }
    let (gain_only, gain_scale) =
        robust_fit(&samples, &phis, n, n_gain).ok_or_else(|| singular_fit(config))?;
    let mut c = gain_only;
    c.resize(n, 0.0);
    if config.offset
        && let Some((with_offset, scale)) = robust_fit(&samples, &phis, n, n)
        && scale <= OFFSET_ACCEPT * gain_scale
    {
        c = with_offset;
    }
    let (lo, hi) = (config.min_gain as f32, (1.0 / config.min_gain) as f32);
    // evaluated per row as a polynomial in ξ whose coefficients depend on η only:
    // `g = Σ_a ξ^a q_a(η)`, `q_a(η) = Σ_b c_ab η^b`
    let d = config.degree;
    let xi_powers: Vec<Vec<f64>> = (0..w)
        .map(|x| (0..=d).map(|a| norm(x, w).powi(a as i32)).collect())
        .collect();
    let mut g = Image::zeros((h, w));
    let mut q = vec![0.0f64; d + 1];
    for (y, mut row) in g.rows_mut().into_iter().enumerate() {
        let eta = norm(y, h);
        q.iter_mut().for_each(|v| *v = 0.0);
        // coefficient order of `basis`: total degree t, then b = 0..=t with a = t - b
        let mut i = 0;
        for t in 0..=d {
            for b in 0..=t {
                q[t - b] += c[i] * eta.powi(b as i32);
                i += 1;
            }
        }
        for (v, p) in row.iter_mut().zip(&xi_powers) {
            let s: f64 = q.iter().zip(p).map(|(q, p)| q * p).sum();
            *v = (s as f32).clamp(lo, hi);
        }
    }
    let offset = c.get(n_gain).copied().unwrap_or(0.0) as f32;
    if !offset.is_finite() {
        return Err(singular_fit(config));
    }
    Ok(Illumination { gain: g, offset })
}

/// The robust least-squares fit of `samples` by the first `cols` columns of their
/// design-matrix rows (`stride` values per sample in `rows`): a least-squares fit,
/// then refits without the samples the previous fit leaves unexplained (a moving
/// object, an occlusion: they would bend the whole polynomial). Returns the
/// coefficients and the robust scale (1.4826 MAD) of the final fit's residuals over
/// all samples; `None` if the first fit is singular or there are fewer samples than
/// columns.
fn robust_fit(samples: &[f64], rows: &[f64], stride: usize, cols: usize) -> Option<(Vec<f64>, f64)> {
    let n = cols.min(stride);
    let residuals = |c: &[f64]| -> Vec<f64> {
        samples
            .iter()
            .zip(rows.chunks_exact(stride))
            .map(|(&fv, row)| fv - row.iter().zip(c).map(|(a, c)| a * c).sum::<f64>())
            .collect()
    };
    let robust_scale = |res: &[f64]| -> f64 {
        let mut abs: Vec<f64> = res.iter().map(|v| v.abs()).collect();
        let mid = abs.len() / 2;
        abs.select_nth_unstable_by(mid, f64::total_cmp).1.abs() * MAD_TO_SIGMA
    };
    let mut keep = vec![true; samples.len()];
    let mut c: Option<Vec<f64>> = None;
    for round in 0..GAIN_FIT_ROUNDS {
        let (mut ata, mut atb) = (vec![0.0f64; n * n], vec![0.0f64; n]);
        let mut used = 0usize;
        let kept = samples.iter().zip(rows.chunks_exact(stride)).zip(&keep);
        for ((&fv, row), _) in kept.filter(|(_, k)| **k) {
            for i in 0..n {
                let ai = row[i];
                atb[i] += ai * fv;
                // the upper triangle; mirrored below
                for j in i..n {
                    ata[i * n + j] += ai * row[j];
                }
            }
            used += 1;
        }
        if used < n {
            break;
        }
        for i in 0..n {
            for j in 0..i {
                ata[i * n + j] = ata[j * n + i];
            }
        }
        match solve(ata, atb) {
            Some(fit) => c = Some(fit),
            None if round == 0 => return None,
            None => break,
        }
        if round + 1 == GAIN_FIT_ROUNDS {
            break;
        }
        let res = residuals(c.as_deref().unwrap_or_default());
        let scale = robust_scale(&res);
        if scale.is_nan() || scale <= 0.0 {
            break;
        }
        for (k, e) in keep.iter_mut().zip(&res) {
            *k = e.abs() <= GAIN_FIT_REJECT * scale;
        }
    }
    let c = c?;
    let scale = robust_scale(&residuals(&c));
    Some((c, scale))
}

fn singular_fit(config: &IlluminationConfig) -> Error {
    Error::InvalidParameter {
        name: "illumination degree",
        value: config.degree as f64,
        reason: "the gain fit is singular (too little overlap or texture)",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gain(x: f64, y: f64) -> f64 {
        1.0 - 0.3 * ((x - 20.0).powi(2) + (y - 10.0).powi(2)) / 8000.0
    }

    /// A reference, a frame moved by `t`, lit by [`gain`] and raised by `offset` grey
    /// levels, optionally with a bright block (a moving object) pasted into the frame
    /// at `object`.
    fn pair(t: &Transform, object: Option<(usize, usize)>, offset: f64) -> (Image, Image) {
        let (h, w) = (64, 80);
        let scene = |x: f64, y: f64| 120.0 + 50.0 * (0.3 * x).sin() * (0.23 * y).cos() + 0.3 * x;
        let reference = Image::from_shape_fn((h, w), |(y, x)| scene(x as f64, y as f64) as f32);
        let inv = t.inverse().unwrap();
        let frame = Image::from_shape_fn((h, w), |(y, x)| {
            if let Some((y0, x0)) = object
                && (y0..y0 + 14).contains(&y)
                && (x0..x0 + 14).contains(&x)
            {
                return 250.0;
            }
            let (u, v) = inv.apply(x as f64, y as f64).unwrap();
            (gain(x as f64, y as f64) * scene(u, v) + offset) as f32
        });
        (reference, frame)
    }

    /// The largest gain error at least `margin` pixels inside the frame and, with an
    /// object, at least that far from it.
    fn worst_error(g: &Image, object: Option<(usize, usize)>, margin: usize) -> f64 {
        let (h, w) = g.dim();
        let mut worst = 0.0f64;
        for y in margin..h - margin {
            for x in margin..w - margin {
                if let Some((y0, x0)) = object
                    && y + margin >= y0
                    && y < y0 + 14 + margin
                    && x + margin >= x0
                    && x < x0 + 14 + margin
                {
                    continue;
                }
                worst = worst.max((g[[y, x]] as f64 - gain(x as f64, y as f64)).abs());
            }
        }
        worst
    }

    #[test]
    fn recovers_a_smooth_gain_under_motion() {
        let t = Transform::translation(1.5, -0.75);
        let (reference, frame) = pair(&t, None, 0.0);
        let il = estimate_illumination(reference.view(), frame.view(), &t, &IlluminationConfig::default())
            .unwrap();
        let worst = worst_error(&il.gain, None, 4);
        assert!(worst < 0.02, "worst gain error {worst}");
        assert!(
            il.offset.abs() < 1.0,
            "offset {} of a frame without one",
            il.offset
        );
    }

    #[test]
    fn recovers_an_offset_with_the_gain() {
        let t = Transform::translation(1.5, -0.75);
        let (reference, frame) = pair(&t, None, 40.0);
        let il = estimate_illumination(reference.view(), frame.view(), &t, &IlluminationConfig::default())
            .unwrap();
        let worst = worst_error(&il.gain, None, 4);
        assert!(worst < 0.02, "worst gain error {worst}");
        assert!((il.offset - 40.0).abs() < 1.0, "offset {} for 40", il.offset);
        // the gain alone cannot describe it
        let gain_only = IlluminationConfig {
            offset: false,
            ..IlluminationConfig::default()
        };
        let il = estimate_illumination(reference.view(), frame.view(), &t, &gain_only).unwrap();
        assert_eq!(il.offset, 0.0);
        let worst = worst_error(&il.gain, None, 4);
        assert!(worst > 0.1, "gain-only worst error {worst}");
    }

    /// Detail the two frames do not share (here independent fine texture, as aliasing
    /// or noise gives) dilutes the slope of a fit with an intercept; with no contrast
    /// change to correct, the offset is not used and the gain stays one.
    #[test]
    fn unshared_detail_does_not_bring_an_offset() {
        let t = Transform::translation(1.5, -0.75);
        let (reference, frame) = pair(&t, None, 0.0);
        let grain = |x: usize, y: usize, seed: f64| {
            let v = ((x as f64 * 12.9898 + y as f64 * 78.233 + seed) * 0.01).sin() * 43_758.545_3;
            (40.0 * (v - v.floor() - 0.5)) as f32
        };
        let reference = Image::from_shape_fn(reference.dim(), |(y, x)| reference[[y, x]] + grain(x, y, 1.0));
        let frame = Image::from_shape_fn(frame.dim(), |(y, x)| frame[[y, x]] + grain(x, y, 7.0));
        let il = estimate_illumination(reference.view(), frame.view(), &t, &IlluminationConfig::default())
            .unwrap();
        assert_eq!(il.offset, 0.0);
        let worst = worst_error(&il.gain, None, 4);
        assert!(worst < 0.05, "worst gain error {worst}");
    }

    #[test]
    fn a_moving_object_does_not_bend_the_gain() {
        let t = Transform::translation(1.5, -0.75);
        let object = Some((30, 40));
        let (reference, frame) = pair(&t, object, 0.0);
        let il = estimate_illumination(reference.view(), frame.view(), &t, &IlluminationConfig::default())
            .unwrap();
        // measured 0.007; a build with one round (the plain least-squares fit) gave 0.20
        let worst = worst_error(&il.gain, object, 4);
        assert!(worst < 0.02, "worst gain error {worst} away from the object");
    }

    #[test]
    fn small_system_solver() {
        let x = solve(vec![4.0, 1.0, 1.0, 3.0], vec![1.0, 2.0]).unwrap();
        assert!((4.0 * x[0] + x[1] - 1.0).abs() < 1e-12 && (x[0] + 3.0 * x[1] - 2.0).abs() < 1e-12);
        assert!(solve(vec![1.0, 2.0, 2.0, 4.0], vec![1.0, 1.0]).is_none());
    }
}
