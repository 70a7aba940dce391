//! Per-frame illumination compensation: the diagonal `L_k` of eq 2.32 estimated as a
//! smooth gain field of frame `k` relative to the reference.
//!
//! With the reference warped into frame `k` (`r(u) = y_ref(H_k⁻¹ u)`) and both images
//! smoothed to suppress noise and residual misregistration, the gain is the
//! polynomial `g(u) = Σ_j c_j φ_j(u)` of total degree `d` in normalised coordinates
//! that minimises `Σ_u (y_k(u) - g(u) r(u))²` over pixels seen by both frames — a
//! small linear least-squares problem (15 unknowns for the default `d = 4`), sampled
//! every `⌊smoothing⌋` pixels. The fit is refitted twice without the samples whose
//! residual exceeds three robust standard deviations (1.4826 MAD) of the previous
//! fit, so that a moving object or an occlusion does not bend the whole field. Frames
//! lit differently then enter the reconstruction as `y_k ≈ g_k ⊙ H_k x`, so they do
//! not leave blotches in the HR image; `x` keeps the reference's lighting.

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

/// Standard deviation of a Gaussian per median absolute deviation.
const MAD_TO_SIGMA: f64 = 1.4826;

/// A pivot below this fraction of the largest matrix entry counts as zero (the fit
/// is singular: too little overlap or texture).
const PIVOT_EPS: f64 = 1e-12;

/// Parameters of [`estimate_gain`].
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
}

impl Default for IlluminationConfig {
    fn default() -> Self {
        Self {
            degree: 4,
            smoothing: 2.0,
            min_gain: 0.05,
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

/// Estimates the gain field of `frame` relative to `reference` (`x_frame = H x_ref`):
/// an image of the frame's size with `frame ≈ gain ⊙ reference(H⁻¹ ·)`.
pub fn estimate_gain(
    reference: ArrayView2<'_, f32>,
    frame: ArrayView2<'_, f32>,
    transform: &Transform,
    config: &IlluminationConfig,
) -> Result<Image> {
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
    let n = phi.len();
    // both images are smoothed over `smoothing` pixels, so samples closer than that
    // are nearly redundant: fit on a grid of that spacing
    let stride = (config.smoothing.floor() as usize).max(1);
    // (r, f) of every usable sample, and its basis values (`n` per sample)
    let mut samples: Vec<(f64, f64)> = Vec::new();
    let mut phis: Vec<f64> = Vec::new();
    for y in (0..h).step_by(stride) {
        for x in (0..w).step_by(stride) {
            let inside = warped.mask.as_ref().is_none_or(|m| m[[y, x]]);
            let rv = r[[y, x]];
            if inside && rv >= MIN_SIGNAL {
                samples.push((rv as f64, f[[y, x]] as f64));
                basis(norm(x, w), norm(y, h), config.degree, &mut phi);
                phis.extend_from_slice(&phi);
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
    let singular = Error::InvalidParameter {
        name: "illumination degree",
        value: config.degree as f64,
        reason: "the gain fit is singular (too little overlap or texture)",
    };
    // least squares, then refits without the samples the fit does not explain (a
    // moving object, an occlusion): they would bend the whole polynomial
    let mut keep = vec![true; samples.len()];
    let mut c = Vec::new();
    for round in 0..GAIN_FIT_ROUNDS {
        let (mut ata, mut atb) = (vec![0.0f64; n * n], vec![0.0f64; n]);
        let mut used = 0usize;
        let kept = samples.iter().zip(phis.chunks_exact(n)).zip(&keep);
        for ((&(rv, fv), phi), _) in kept.filter(|(_, k)| **k) {
            for i in 0..n {
                let ai = rv * phi[i];
                atb[i] += ai * fv;
                // the upper triangle; mirrored below
                for j in i..n {
                    ata[i * n + j] += ai * rv * phi[j];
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
            Some(fit) => c = fit,
            None if round == 0 => return Err(singular),
            None => break,
        }
        if round + 1 == GAIN_FIT_ROUNDS {
            break;
        }
        let residuals: Vec<f64> = samples
            .iter()
            .zip(phis.chunks_exact(n))
            .map(|(&(rv, fv), phi)| fv - rv * phi.iter().zip(&c).map(|(p, c)| p * c).sum::<f64>())
            .collect();
        let mut abs: Vec<f64> = residuals.iter().map(|v| v.abs()).collect();
        let mid = abs.len() / 2;
        let (_, median, _) = abs.select_nth_unstable_by(mid, f64::total_cmp);
        let scale = MAD_TO_SIGMA * *median;
        if scale.is_nan() || scale <= 0.0 {
            break;
        }
        for (k, e) in keep.iter_mut().zip(&residuals) {
            *k = e.abs() <= GAIN_FIT_REJECT * scale;
        }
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
    Ok(g)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gain(x: f64, y: f64) -> f64 {
        1.0 - 0.3 * ((x - 20.0).powi(2) + (y - 10.0).powi(2)) / 8000.0
    }

    /// A reference, a frame moved by `t` and lit by [`gain`], optionally with a
    /// bright block (a moving object) pasted into the frame at `object`.
    fn pair(t: &Transform, object: Option<(usize, usize)>) -> (Image, Image) {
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
            (gain(x as f64, y as f64) * scene(u, v)) as f32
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
        let (reference, frame) = pair(&t, None);
        let g = estimate_gain(reference.view(), frame.view(), &t, &IlluminationConfig::default()).unwrap();
        let worst = worst_error(&g, None, 4);
        assert!(worst < 0.02, "worst gain error {worst}");
    }

    #[test]
    fn a_moving_object_does_not_bend_the_gain() {
        let t = Transform::translation(1.5, -0.75);
        let object = Some((30, 40));
        let (reference, frame) = pair(&t, object);
        let g = estimate_gain(reference.view(), frame.view(), &t, &IlluminationConfig::default()).unwrap();
        // measured 0.007; a build with one round (the plain least-squares fit) gave 0.20
        let worst = worst_error(&g, object, 4);
        assert!(worst < 0.02, "worst gain error {worst} away from the object");
    }

    #[test]
    fn small_system_solver() {
        let x = solve(vec![4.0, 1.0, 1.0, 3.0], vec![1.0, 2.0]).unwrap();
        assert!((4.0 * x[0] + x[1] - 1.0).abs() < 1e-12 && (x[0] + 3.0 * x[1] - 2.0).abs() < 1e-12);
        assert!(solve(vec![1.0, 2.0, 2.0, 4.0], vec![1.0, 1.0]).is_none());
    }
}
