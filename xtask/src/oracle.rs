//! The linear oracle of the SR tables: the best a *linear* reconstruction can do on a
//! burst when it is told everything — the true imaging model (transforms, PSF or blur
//! fields, gain fields) and the truth's own power spectrum.
//!
//! With the scene modelled as a stationary Gaussian field of mean `m` and covariance
//! `C` (circulant on the HR grid, spectrum the truth's periodogram
//! `S(f) = |Z(f) - m δ(f)|² / N` or its average over rings of equal `|f|`,
//! [`Spectrum`]) and the frames as `y_k = H_k z + n_k`, white noise of
//! variance `σ² + 1/12` (the frames' noise and their 8-bit quantisation), the
//! linear minimum-mean-square-error estimate is
//!
//! ```text
//! ẑ = m + C^½ w,    (I + C^½ Hᵀ W H C^½ / σ²) w = C^½ Hᵀ W (y - H m) / σ²
//! ```
//!
//! (`W`: the operator's support masks, the LR pixels the HR grid fully explains). The
//! system is solved by conjugate gradients, preconditioned by its shift-invariant
//! approximation (`preconditioner`); `I + …` has every eigenvalue ≥ 1, so the
//! iteration is stable however small the spectrum gets at high frequencies. For a
//! shift-invariant problem `ẑ` is the Wiener filter with the truth's spectrum — the
//! best per-frequency linear estimate of this very image. No method sees the truth's
//! spectrum, so the oracle is optimistic for linear methods; edge-preserving
//! (nonlinear) priors can still beat it on images of edges.

use std::sync::Arc;

use imaging::Image;
use rayon::prelude::*;
use rustfft::num_complex::Complex64;
use rustfft::{Fft, FftPlanner};
use srrecon::operator::Operator;

/// Which spectrum of the truth the oracle's prior has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spectrum {
    /// The truth's periodogram: every frequency's own power (the most optimistic).
    Periodogram,
    /// The periodogram averaged over rings of equal `|f|` (one-DFT-bin wide): the
    /// scene's isotropic power law, the kind of spectrum a method could estimate.
    Radial,
}

/// Parameters of [`lmmse`].
#[derive(Debug, Clone, Copy)]
pub struct OracleConfig {
    /// The prior's spectrum. Default [`Spectrum::Periodogram`].
    pub spectrum: Spectrum,
    /// PCG stops when the preconditioned residual norm has fallen by this factor.
    /// Default 1e-4 (on the SR sets the error ratios then agree with 1e-5 to four
    /// decimals).
    pub tolerance: f64,
    /// PCG iteration cap. Default 1000 (the SR sets need 60–120).
    pub max_iterations: usize,
}

impl Default for OracleConfig {
    fn default() -> Self {
        Self {
            spectrum: Spectrum::Periodogram,
            tolerance: 1e-4,
            max_iterations: 1000,
        }
    }
}

/// The oracle estimate and how its solve went.
#[derive(Debug, Clone)]
pub struct Oracle {
    /// `ẑ` on the operator's HR grid.
    pub image: Image,
    /// PCG iterations run.
    pub iterations: usize,
    /// Whether the residual fell by [`OracleConfig::tolerance`].
    pub converged: bool,
}

/// Multiplication by a real, even spectrum on an `h x w` grid (periodic).
struct SpectralFilter {
    dim: (usize, usize),
    /// The filter's transfer function, row-major `[v * w + u]`.
    symbol: Vec<f64>,
    row: (Arc<dyn Fft<f64>>, Arc<dyn Fft<f64>>),
    col: (Arc<dyn Fft<f64>>, Arc<dyn Fft<f64>>),
}

impl SpectralFilter {
    /// `C^½` of the stationary prior whose spectrum is the periodogram of `truth - m`,
    /// or its ring average ([`Spectrum`]).
    fn prior_root(truth: &Image, mean: f64, kind: Spectrum) -> SpectralFilter {
        let (h, w) = truth.dim();
        let unit = SpectralFilter::plans((h, w));
        let spectrum = unit.transform(truth.iter().map(|&v| f64::from(v) - mean).collect());
        // S = |Z|² / N
        let n = (h * w) as f64;
        let power: Vec<f64> = spectrum.iter().map(|c| c.norm_sqr() / n).collect();
        let power = match kind {
            Spectrum::Periodogram => power,
            Spectrum::Radial => radial_average(&power, h, w),
        };
        unit.with_symbol(power.iter().map(|p| p.sqrt()).collect())
    }

    /// The FFT plans of an `h x w` grid, without a transfer function (for
    /// [`SpectralFilter::transform`] only).
    fn plans((h, w): (usize, usize)) -> SpectralFilter {
        let mut planner = FftPlanner::<f64>::new();
        SpectralFilter {
            dim: (h, w),
            symbol: Vec::new(),
            row: (planner.plan_fft_forward(w), planner.plan_fft_inverse(w)),
            col: (planner.plan_fft_forward(h), planner.plan_fft_inverse(h)),
        }
    }

    /// The filter with the same grid and FFT plans and transfer function `symbol`.
    fn with_symbol(&self, symbol: Vec<f64>) -> SpectralFilter {
        SpectralFilter {
            dim: self.dim,
            symbol,
            row: self.row.clone(),
            col: self.col.clone(),
        }
    }

    /// The 2-D DFT of a row-major buffer.
    fn transform(&self, values: Vec<f64>) -> Vec<Complex64> {
        let mut data: Vec<Complex64> = values.into_iter().map(|v| Complex64::new(v, 0.0)).collect();
        self.lines(&mut data, false);
        data
    }

    /// The 2-D DFT (or its unnormalised inverse) in place: the rows, then the
    /// columns through a transposed copy, each set of lines in parallel.
    fn lines(&self, data: &mut [Complex64], inverse: bool) {
        let (h, w) = self.dim;
        let (rf, cf) = if inverse {
            (&self.row.1, &self.col.1)
        } else {
            (&self.row.0, &self.col.0)
        };
        data.par_chunks_exact_mut(w).for_each(|line| rf.process(line));
        let mut cols: Vec<Complex64> = (0..w * h).map(|i| data[(i % h) * w + i / h]).collect();
        cols.par_chunks_exact_mut(h).for_each(|line| cf.process(line));
        for (i, c) in cols.into_iter().enumerate() {
            data[(i % h) * w + i / h] = c;
        }
    }

    /// `F⁻¹ diag(symbol) F x`.
    fn apply(&self, x: &Image) -> Image {
        let (h, w) = self.dim;
        let mut data = self.transform(x.iter().map(|&v| f64::from(v)).collect());
        for (c, s) in data.iter_mut().zip(&self.symbol) {
            *c *= *s;
        }
        self.lines(&mut data, true);
        let norm = 1.0 / (h * w) as f64;
        Image::from_shape_fn((h, w), |(y, x)| (data[y * w + x].re * norm) as f32)
    }
}

/// `1 / (1 + S(f) D(f) / σ²)`, the inverse of the normal operator when the data
/// term is shift-invariant: `D(f)` is the magnitude of the transfer function of
/// `Hᵀ W H` measured by its response to an impulse at the grid's centre (so gains,
/// blur fields and the sampling pattern there all enter). Exact PCG either way; this
/// only makes it converge in tens of iterations instead of thousands.
fn preconditioner(
    op: &Operator,
    supports: &[Image],
    root: &SpectralFilter,
    inv_var: f64,
) -> Result<SpectralFilter, String> {
    let (h, w) = op.hr_dim();
    let mut impulse = Image::zeros((h, w));
    impulse[[h / 2, w / 2]] = 1.0;
    let mut r = op.forward(impulse.view()).map_err(|e| format!("forward: {e}"))?;
    for (r, s) in r.iter_mut().zip(supports) {
        *r *= s;
    }
    let response = op.adjoint(&r).map_err(|e| format!("adjoint: {e}"))?;
    let data = root.transform(response.iter().map(|&v| f64::from(v)).collect());
    let symbol = data
        .iter()
        .zip(&root.symbol)
        .map(|(d, s)| 1.0 / (1.0 + s * s * d.norm() * inv_var))
        .collect();
    Ok(root.with_symbol(symbol))
}

/// `|f|` (cycles per pixel) of DFT bin `(v, u)` on an `h x w` grid.
fn frequency(v: usize, u: usize, h: usize, w: usize) -> f64 {
    let fy = v.min(h - v) as f64 / h as f64;
    let fx = u.min(w - u) as f64 / w as f64;
    fx.hypot(fy)
}

/// The ring of `(v, u)` on an `h x w` DFT grid: `|f|` in units of the coarser axis's
/// frequency step, rounded.
fn ring(v: usize, u: usize, h: usize, w: usize) -> usize {
    (frequency(v, u, h, w) * h.min(w) as f64).round() as usize
}

/// `power` averaged over rings of equal `|f|` (the DC term stays on its own).
fn radial_average(power: &[f64], h: usize, w: usize) -> Vec<f64> {
    let rings = ring(h / 2, w / 2, h, w) + 1;
    let (mut sum, mut count) = (vec![0.0; rings], vec![0usize; rings]);
    for v in 0..h {
        for u in 0..w {
            let r = ring(v, u, h, w);
            sum[r] += power[v * w + u];
            count[r] += 1;
        }
    }
    (0..h * w)
        .map(|i| {
            let r = ring(i / w, i % w, h, w);
            sum[r] / count[r].max(1) as f64
        })
        .collect()
}

/// The RMS of `err` (e.g. a reconstruction's error image) split by spatial frequency:
/// `(below, above)` with `below² + above² = mean(err²)` (Parseval), `above` from the
/// frequencies `|f| > cutoff` cycles per pixel. The DFT treats the image as periodic;
/// an error image has no systematic step at its borders, so the wrap-around adds
/// little.
pub fn band_rms(err: &Image, cutoff: f64) -> (f64, f64) {
    let (h, w) = err.dim();
    if h == 0 || w == 0 {
        return (0.0, 0.0);
    }
    let spectrum = SpectralFilter::plans((h, w)).transform(err.iter().map(|&v| f64::from(v)).collect());
    let (mut below, mut above) = (0.0, 0.0);
    for (i, c) in spectrum.iter().enumerate() {
        if frequency(i / w, i % w, h, w) > cutoff {
            above += c.norm_sqr();
        } else {
            below += c.norm_sqr();
        }
    }
    let n2 = ((h * w) as f64).powi(2);
    ((below / n2).sqrt(), (above / n2).sqrt())
}

fn dot(a: &Image, b: &Image) -> f64 {
    a.iter()
        .zip(b.iter())
        .map(|(&a, &b)| f64::from(a) * f64::from(b))
        .sum()
}

/// The LMMSE estimate of the HR scene from `frames` under `op`, with the
/// truth's own spectrum as prior (module docs). `truth` must have the operator's HR
/// size; `noise_variance` is per LR pixel (grey levels²).
pub fn lmmse(
    op: &Operator,
    frames: &[Image],
    truth: &Image,
    noise_variance: f64,
    config: &OracleConfig,
) -> Result<Oracle, String> {
    if truth.dim() != op.hr_dim() {
        return Err(format!(
            "truth {:?} is not the HR grid {:?}",
            truth.dim(),
            op.hr_dim()
        ));
    }
    if frames.len() != op.len() {
        return Err("frames do not match the operator".into());
    }
    if !(noise_variance.is_finite() && noise_variance > 0.0) {
        return Err(format!("noise variance {noise_variance} must be positive"));
    }
    let e = |what: &'static str| move |err: srrecon::Error| format!("{what}: {err}");
    let supports: Vec<Image> = (0..op.len())
        .map(|k| op.support(k).ok_or("frame without support".to_string()))
        .collect::<Result<_, _>>()?;
    let mean = truth.iter().map(|&v| f64::from(v)).sum::<f64>() / truth.len() as f64;
    let root = SpectralFilter::prior_root(truth, mean, config.spectrum);
    let inv_var = (1.0 / noise_variance) as f32;
    // the normal operator A w = w + C^½ Hᵀ W H C^½ w / σ²
    let normal = |w: &Image| -> Result<Image, String> {
        let z = root.apply(w);
        let mut r = op.forward(z.view()).map_err(e("forward"))?;
        for (r, s) in r.iter_mut().zip(&supports) {
            *r *= s;
        }
        let back = root.apply(&op.adjoint(&r).map_err(e("adjoint"))?);
        Ok(w + &(back * inv_var))
    };
    let m = Image::from_elem(op.hr_dim(), mean as f32);
    let predicted = op.forward(m.view()).map_err(e("forward"))?;
    let residuals: Vec<Image> = frames
        .iter()
        .zip(&predicted)
        .zip(&supports)
        .map(|((y, p), s)| (y - p) * s)
        .collect();
    let b = root.apply(&op.adjoint(&residuals).map_err(e("adjoint"))?) * inv_var;
    let precond = preconditioner(op, &supports, &root, f64::from(inv_var))?;
    // preconditioned conjugate gradients from w = 0
    let mut w = Image::zeros(op.hr_dim());
    let mut r = b.clone();
    let mut z = precond.apply(&r);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let stop = config.tolerance * config.tolerance * rz;
    let mut iterations = 0;
    while iterations < config.max_iterations && rz > stop {
        let ap = normal(&p)?;
        let alpha = rz / dot(&p, &ap);
        w.scaled_add(alpha as f32, &p);
        r.scaled_add(-alpha as f32, &ap);
        z = precond.apply(&r);
        let next = dot(&r, &z);
        p = &z + &(p * (next / rz) as f32);
        rz = next;
        iterations += 1;
    }
    Ok(Oracle {
        image: root.apply(&w) + &m,
        iterations,
        converged: rz <= stop,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use imaging::geometry::Transform;
    use srrecon::operator::OperatorConfig;
    use srrecon::psf::Psf;

    fn burst(noise: f64) -> (Operator, Vec<Image>, Image) {
        let cfg = OperatorConfig {
            scale: 2.0,
            psf: Psf::Gaussian { sigma: 1.0 },
            ..Default::default()
        };
        let lr = (24, 24);
        let t: Vec<Transform> = (0..4)
            .map(|k| Transform::translation(0.5 * (k % 2) as f64, 0.5 * (k / 2) as f64))
            .collect();
        let op = Operator::new(lr, &[lr; 4], &t, None, &cfg).unwrap();
        let truth = Image::from_shape_fn(op.hr_dim(), |(y, x)| {
            100.0 + 40.0 * ((x as f32) * 0.45).sin() + 30.0 * ((y as f32) * 0.3 + (x as f32) * 0.1).cos()
        });
        let mut frames = op.forward(truth.view()).unwrap();
        // deterministic pseudo-noise
        let mut state = 7u64;
        for f in &mut frames {
            f.mapv_inplace(|v| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                v + (noise * (((state >> 33) as f64 / (1u64 << 31) as f64) - 0.5) * 12f64.sqrt()) as f32
            });
        }
        (op, frames, truth)
    }

    fn inner_rmse(a: &Image, b: &Image) -> f64 {
        let (h, w) = a.dim();
        let s = ndarray::s![6..h - 6, 6..w - 6];
        let d = &a.slice(s) - &b.slice(s);
        (d.iter().map(|&v| f64::from(v) * f64::from(v)).sum::<f64>() / d.len() as f64).sqrt()
    }

    #[test]
    fn the_oracle_recovers_a_noise_free_band_limited_scene() {
        // the scene's frequencies pass the PSF; with tiny noise the oracle inverts the
        // model on the well-supported interior
        let (op, frames, truth) = burst(0.0);
        let cfg = OracleConfig {
            tolerance: 1e-6,
            max_iterations: 5000,
            ..Default::default()
        };
        let o = lmmse(&op, &frames, &truth, 1e-2, &cfg).unwrap();
        assert!(o.converged);
        let err = inner_rmse(&o.image, &truth);
        assert!(
            err < 0.5,
            "rmse {err} after {} iterations ({})",
            o.iterations,
            o.converged
        );
    }

    #[test]
    fn more_noise_costs_the_oracle_accuracy_but_it_stays_below_the_noise() {
        let (op, quiet, truth) = burst(1.0);
        let (_, loud, _) = burst(8.0);
        for spectrum in [Spectrum::Periodogram, Spectrum::Radial] {
            let cfg = OracleConfig {
                spectrum,
                ..Default::default()
            };
            let a = inner_rmse(&lmmse(&op, &quiet, &truth, 1.0, &cfg).unwrap().image, &truth);
            let b = inner_rmse(&lmmse(&op, &loud, &truth, 64.0, &cfg).unwrap().image, &truth);
            assert!(a < b && b < 8.0, "{spectrum:?}: {a} {b}");
        }
    }

    #[test]
    fn the_radial_average_keeps_the_power_of_each_ring() {
        // a spectrum that depends on |f| only is its own ring average; the average of
        // any spectrum keeps the total power
        let (h, w) = (12, 16);
        let iso: Vec<f64> = (0..h * w)
            .map(|i| 1.0 / (1.0 + ring(i / w, i % w, h, w) as f64))
            .collect();
        let avg = radial_average(&iso, h, w);
        assert!(iso.iter().zip(&avg).all(|(a, b)| (a - b).abs() < 1e-12));
        let any: Vec<f64> = (0..h * w).map(|i| ((i * 7919) % 13) as f64).collect();
        let avg = radial_average(&any, h, w);
        let total = |p: &[f64]| p.iter().sum::<f64>();
        assert!((total(&any) - total(&avg)).abs() < 1e-9 * total(&any));
    }

    #[test]
    fn the_band_rms_splits_a_two_tone_image_by_frequency() {
        // cosines at 0.125 and 0.375 cycles/px with amplitudes 1 and 2: RMS 1/√2 and √2
        let img = Image::from_shape_fn((32, 32), |(_, x)| {
            let x = x as f32 * std::f32::consts::TAU;
            (0.125 * x).cos() + 2.0 * (0.375 * x).cos()
        });
        let (lo, hi) = band_rms(&img, 0.25);
        assert!(
            (lo - 0.5f64.sqrt()).abs() < 1e-5 && (hi - 2f64.sqrt()).abs() < 1e-5,
            "{lo} {hi}"
        );
        let (lo, hi) = band_rms(&img, 0.5);
        assert!((lo - 2.5f64.sqrt()).abs() < 1e-5 && hi == 0.0, "{lo} {hi}");
        assert_eq!(band_rms(&Image::zeros((8, 8)), 0.1), (0.0, 0.0));
    }

    #[test]
    fn mismatched_inputs_are_errors() {
        let (op, frames, truth) = burst(0.0);
        let small = Image::zeros((4, 4));
        assert!(lmmse(&op, &frames, &small, 1.0, &OracleConfig::default()).is_err());
        assert!(lmmse(&op, &frames[..2], &truth, 1.0, &OracleConfig::default()).is_err());
        assert!(lmmse(&op, &frames, &truth, 0.0, &OracleConfig::default()).is_err());
    }
}
