//! The point-spread function `B_k` of the imaging model (eq 2.32) as a separable
//! kernel on the high-resolution grid, with its exact adjoint `B_k^T`. The PSF type is
//! `imaging`'s ([`Psf`]), so a forward-model truth plugs in directly.
//!
//! The blur uses a replicate border: a tap outside the image reads the nearest edge
//! pixel. The adjoint is written as the scatter that transposes exactly that gather
//! (edge taps pile up on the edge pixel), so `<B x, y> = <x, B^T y>` holds to rounding.

use ndarray::{Array2, ArrayView2, Axis};
use rayon::prelude::*;

use crate::error::{Error, Result};
use imaging::Image;

pub use imaging::resample::Psf;

/// A normalised, symmetric 1-D kernel: `taps[i]` is the weight at offset `i - radius`.
/// The 2-D PSF is its outer product with itself.
#[derive(Debug, Clone, PartialEq)]
pub struct Kernel {
    taps: Vec<f32>,
    radius: usize,
}

impl Kernel {
    /// The kernel of `psf`: the same taps as the forward model's blur
    /// ([`imaging::blur::gaussian_kernel`], [`imaging::blur::box_kernel`]), renormalised.
    /// Errors on an invalid PSF parameter.
    pub fn new(psf: &Psf) -> Result<Kernel> {
        let taps = match *psf {
            Psf::None => vec![1.0],
            Psf::Gaussian { sigma } => imaging::blur::gaussian_kernel(sigma)?,
            Psf::Box { width } => imaging::blur::box_kernel(width)?,
        };
        let sum: f32 = taps.iter().sum();
        if taps.len().is_multiple_of(2) || !(sum.is_finite() && sum > 0.0) {
            return Err(Error::InvalidParameter {
                name: "psf",
                value: taps.len() as f64,
                reason: "kernel must have an odd number of taps and positive mass",
            });
        }
        Ok(Kernel {
            radius: taps.len() / 2,
            taps: taps.into_iter().map(|w| w / sum).collect(),
        })
    }

    /// The weights, offset `-radius ..= radius`.
    pub fn taps(&self) -> &[f32] {
        &self.taps
    }

    /// Half-width in pixels.
    pub fn radius(&self) -> usize {
        self.radius
    }

    /// The kernel's variance `Σ_i w_i (i - radius)²`, pixels².
    pub fn variance(&self) -> f64 {
        self.taps
            .iter()
            .enumerate()
            .map(|(i, &w)| w as f64 * (i as f64 - self.radius as f64).powi(2))
            .sum()
    }

    /// `true` when the kernel is the identity (a single tap of weight 1).
    pub fn is_identity(&self) -> bool {
        self.radius == 0
    }
}

/// Correlates one line with the kernel, replicate border: `dst[i] = Σ_t k[t] src[clamp(i + t - r)]`.
fn line_forward(src: &[f32], dst: &mut [f32], k: &Kernel) {
    let n = src.len();
    let r = k.radius;
    let last = n as isize - 1;
    for (i, d) in dst.iter_mut().enumerate() {
        let mut acc = 0.0;
        if i >= r && i + r < n {
            for (t, w) in k.taps.iter().enumerate() {
                acc += w * src[i + t - r];
            }
        } else {
            for (t, w) in k.taps.iter().enumerate() {
                let j = (i as isize + t as isize - r as isize).clamp(0, last) as usize;
                acc += w * src[j];
            }
        }
        *d = acc;
    }
}

/// The exact transpose of [`line_forward`]: `dst[clamp(i + t - r)] += k[t] src[i]`.
fn line_adjoint(src: &[f32], dst: &mut [f32], k: &Kernel) {
    let n = src.len();
    let r = k.radius;
    let last = n as isize - 1;
    dst.iter_mut().for_each(|d| *d = 0.0);
    for (i, &s) in src.iter().enumerate() {
        if i >= r && i + r < n {
            for (t, w) in k.taps.iter().enumerate() {
                dst[i + t - r] += w * s;
            }
        } else {
            for (t, w) in k.taps.iter().enumerate() {
                let j = (i as isize + t as isize - r as isize).clamp(0, last) as usize;
                dst[j] += w * s;
            }
        }
    }
}

/// Applies `line` along every row of `src` (in parallel over rows).
fn rows(src: ArrayView2<'_, f32>, k: &Kernel, line: fn(&[f32], &mut [f32], &Kernel)) -> Image {
    let src = src.as_standard_layout();
    let mut out = Array2::zeros(src.dim());
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .zip(src.axis_iter(Axis(0)).into_par_iter())
        .for_each(|(mut o, s)| {
            if let (Some(o), Some(s)) = (o.as_slice_mut(), s.as_slice()) {
                line(s, o, k);
            }
        });
    out
}

/// The column pass of [`blur`] on row-major data, without transposing: output row
/// `y` is `Σ_t k[t] src[clamp(y + t - r)]`, whole rows at a time (vectorised along
/// the row), in parallel over output rows.
fn columns_forward(src: &Image, k: &Kernel) -> Image {
    let (h, w) = src.dim();
    let mut out = Array2::zeros((h, w));
    let Some(s) = src.as_slice() else {
        return out;
    };
    let r = k.radius as isize;
    let last = h as isize - 1;
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut o)| {
            let Some(o) = o.as_slice_mut() else {
                return;
            };
            for (t, &wt) in k.taps.iter().enumerate() {
                let j = (y as isize + t as isize - r).clamp(0, last) as usize;
                let row = &s[j * w..(j + 1) * w];
                o.iter_mut().zip(row).for_each(|(o, &v)| *o += wt * v);
            }
        });
    out
}

/// Columns per work item of [`columns_adjoint`] (a band of whole rows' worth of
/// cache lines).
const ADJOINT_BAND: usize = 256;

/// The exact transpose of [`columns_forward`]: `dst[clamp(y + t - r)] += k[t] src[y]`
/// row by row, in parallel over bands of columns (each band's scatter is private).
fn columns_adjoint(src: ArrayView2<'_, f32>, k: &Kernel) -> Image {
    let (h, w) = src.dim();
    let src = src.as_standard_layout();
    let mut out = vec![0.0f32; h * w];
    let Some(s) = src.as_slice() else {
        return Array2::zeros((h, w));
    };
    let r = k.radius as isize;
    let last = h as isize - 1;
    let bands: Vec<(usize, usize)> = (0..w)
        .step_by(ADJOINT_BAND)
        .map(|c| (c, (c + ADJOINT_BAND).min(w)))
        .collect();
    let cols: Vec<Vec<f32>> = bands
        .par_iter()
        .map(|&(c0, c1)| {
            let bw = c1 - c0;
            let mut acc = vec![0.0f32; h * bw];
            for y in 0..h {
                let row = &s[y * w + c0..y * w + c1];
                for (t, &wt) in k.taps.iter().enumerate() {
                    let j = (y as isize + t as isize - r).clamp(0, last) as usize;
                    acc[j * bw..(j + 1) * bw]
                        .iter_mut()
                        .zip(row)
                        .for_each(|(a, &v)| *a += wt * v);
                }
            }
            acc
        })
        .collect();
    for (&(c0, c1), acc) in bands.iter().zip(&cols) {
        let bw = c1 - c0;
        for y in 0..h {
            out[y * w + c0..y * w + c1].copy_from_slice(&acc[y * bw..(y + 1) * bw]);
        }
    }
    Array2::from_shape_vec((h, w), out).unwrap_or_else(|_| Array2::zeros((h, w)))
}

/// `B x`: the separable blur of a high-resolution image (rows, then columns).
pub fn blur(x: ArrayView2<'_, f32>, k: &Kernel) -> Image {
    if k.is_identity() {
        return x.to_owned();
    }
    let h = rows(x, k, line_forward);
    columns_forward(&h, k)
}

/// `B^T y`: the exact adjoint of [`blur`] (the transposed column pass, then the
/// transposed row pass).
pub fn blur_adjoint(y: ArrayView2<'_, f32>, k: &Kernel) -> Image {
    if k.is_identity() {
        return y.to_owned();
    }
    let v = columns_adjoint(y, k);
    rows(v.view(), k, line_adjoint)
}

/// A spatially varying Gaussian blur `V` on the HR grid and its exact adjoint: pixel
/// `p` of `V x` is the image blurred by a Gaussian of standard deviation `sigma(p)`
/// (HR pixels), evaluated at `p`.
///
/// A stack of uniform blurs `G(s_i)` at levels `s_0 = min sigma < ... < s_L = max sigma`
/// with consecutive sigmas in ratio at most `level_ratio` is mixed per pixel:
/// `(V x)(p) = (1 - t) (G(s_i) x)(p) + t (G(s_{i+1}) x)(p)` with
/// `t = (sigma² - s_i²) / (s_{i+1}² - s_i²)`, so each pixel's kernel has exactly the
/// variance `sigma(p)²` (the construction of [`imaging::blur::varying_gaussian_blur`]).
/// The adjoint is `V^T r = Σ_i G(s_i)^T (c_i ⊙ r)` with the mixing weights `c_i`.
/// Cost: one separable blur per level and application; memory one index and one
/// weight per HR pixel.
#[derive(Debug, Clone)]
pub struct VaryingBlur {
    levels: Vec<Kernel>,
    /// Per pixel (row-major): the lower level `i` of its bin.
    bin: Vec<u32>,
    /// Per pixel: the weight `t` of level `i + 1`.
    upper: Vec<f32>,
    dim: (usize, usize),
}

/// The range `(min, max)` of a blur sigma field, checked (non-empty, finite, >= 0).
pub(crate) fn sigma_range(sigma: ArrayView2<'_, f32>) -> Result<(f64, f64)> {
    crate::frames::check_image(sigma, "blur sigma field", 0)?;
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for &v in sigma.iter() {
        if v < 0.0 {
            return Err(Error::InvalidParameter {
                name: "blur sigma",
                value: v as f64,
                reason: "must be >= 0",
            });
        }
        lo = lo.min(v as f64);
        hi = hi.max(v as f64);
    }
    Ok((lo, hi))
}

/// The stack levels for sigmas in `[lo, hi]` (HR pixels, `0 <= lo <= hi`): `lo`, then
/// geometric steps of at most `level_ratio` (> 1) up to `hi` (from a small positive
/// start when `lo` = 0); at least two levels.
pub fn blur_ladder(lo: f64, hi: f64, level_ratio: f64) -> Result<Vec<f64>> {
    if !(level_ratio.is_finite() && level_ratio > 1.0) {
        return Err(Error::InvalidParameter {
            name: "blur level ratio",
            value: level_ratio,
            reason: "must be finite and > 1",
        });
    }
    if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi) {
        return Err(Error::InvalidParameter {
            name: "blur sigma range",
            value: lo,
            reason: "must satisfy 0 <= min <= max, finite",
        });
    }
    let mut sig = vec![lo];
    let mut s = lo.max(MIN_LEVEL_SIGMA);
    if lo < MIN_LEVEL_SIGMA && hi > lo {
        sig.push(s.min(hi));
    }
    while s < hi {
        s = (s * level_ratio).min(hi);
        sig.push(s);
    }
    sig.dedup();
    if sig.len() == 1 {
        sig.push(sig[0]);
    }
    Ok(sig)
}

/// The kernels of the stack levels `sigmas`.
pub(crate) fn ladder_kernels(sigmas: &[f64]) -> Result<Vec<Kernel>> {
    sigmas
        .iter()
        .map(|&s| {
            if s > 0.0 {
                Kernel::new(&Psf::Gaussian { sigma: s })
            } else {
                Kernel::new(&Psf::None)
            }
        })
        .collect()
}

impl VaryingBlur {
    /// The blur with per-pixel standard deviations `sigma` (HR pixels, finite, >= 0);
    /// consecutive stack levels differ by at most the factor `level_ratio` (> 1) in
    /// sigma. Errors on an empty or non-finite field, negative sigmas or a bad ratio.
    pub fn new(sigma: ArrayView2<'_, f32>, level_ratio: f64) -> Result<VaryingBlur> {
        let (lo, hi) = sigma_range(sigma)?;
        Self::on_ladder(sigma, &blur_ladder(lo, hi, level_ratio)?)
    }

    /// The blur with per-pixel standard deviations `sigma` mixed from the given stack
    /// levels `ladder` (ascending sigmas, HR pixels, at least two, covering the
    /// field's range; e.g. one [`blur_ladder`] shared by the frames of a burst).
    pub fn on_ladder(sigma: ArrayView2<'_, f32>, ladder: &[f64]) -> Result<VaryingBlur> {
        let (lo, hi) = sigma_range(sigma)?;
        let covered = ladder.len() >= 2
            && ladder.windows(2).all(|w| w[0] <= w[1])
            && ladder[0] <= lo + 1e-9
            && ladder[ladder.len() - 1] >= hi - 1e-9;
        if !covered {
            return Err(Error::InvalidParameter {
                name: "blur ladder",
                value: ladder.len() as f64,
                reason: "needs >= 2 ascending levels covering the field's range",
            });
        }
        let sig = ladder.to_vec();
        let levels = ladder_kernels(&sig)?;
        let last_bin = sig.len() - 2;
        let (bin, upper): (Vec<u32>, Vec<f32>) = sigma
            .iter()
            .map(|&v| {
                let v = v as f64;
                let i = sig.partition_point(|&l| l <= v).saturating_sub(1).min(last_bin);
                let (a, c) = (sig[i], sig[i + 1]);
                let t = if c > a {
                    ((v * v - a * a) / (c * c - a * a)).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (i as u32, t as f32)
            })
            .unzip();
        Ok(VaryingBlur {
            levels,
            bin,
            upper,
            dim: sigma.dim(),
        })
    }

    /// Size (rows, cols) of the field.
    pub fn dim(&self) -> (usize, usize) {
        self.dim
    }

    /// The mean over pixels of the blur variance `sigma(p)²` (pixels²).
    pub fn mean_variance(&self) -> f64 {
        if self.bin.is_empty() {
            return 0.0;
        }
        let var = |i: usize| self.levels.get(i).map_or(0.0, Kernel::variance);
        self.bin
            .iter()
            .zip(&self.upper)
            .map(|(&b, &t)| {
                let b = b as usize;
                (1.0 - t as f64) * var(b) + t as f64 * var(b + 1)
            })
            .sum::<f64>()
            / self.bin.len() as f64
    }

    /// Half-width (pixels) of the widest level's kernel.
    pub fn radius(&self) -> usize {
        self.levels.iter().map(Kernel::radius).max().unwrap_or(0)
    }

    /// Number of stack levels.
    pub fn levels(&self) -> usize {
        self.levels.len()
    }

    /// `Σ_i c_i ⊙ L_i`: the per-pixel mixture of the blurred images `levels` (one
    /// per stack level, each of the field's size), written to `out`.
    pub(crate) fn mix(&self, levels: &[Image], out: &mut [f32]) {
        let n = out.len().min(self.bin.len());
        let slices: Vec<&[f32]> = levels.iter().filter_map(|l| l.as_slice()).collect();
        if slices.len() != self.levels.len() || slices.iter().any(|s| s.len() < n) {
            return;
        }
        for (p, o) in out.iter_mut().enumerate().take(n) {
            let b = self.bin[p] as usize;
            let t = self.upper[p];
            *o = (1.0 - t) * slices[b][p] + t * slices[b + 1][p];
        }
    }

    /// `acc_i += c_i ⊙ r` for every stack level `i` (the transpose of [`Self::mix`]).
    pub(crate) fn split_add(&self, r: &[f32], accs: &mut [Vec<f32>]) {
        let n = r.len().min(self.bin.len());
        if accs.len() != self.levels.len() || accs.iter().any(|a| a.len() < n) {
            return;
        }
        for (p, &v) in r.iter().enumerate().take(n) {
            let b = self.bin[p] as usize;
            let t = self.upper[p];
            accs[b][p] += (1.0 - t) * v;
            accs[b + 1][p] += t * v;
        }
    }

    /// `V x` (`x` of the field's size; otherwise `x` is returned unchanged).
    pub fn apply(&self, x: ArrayView2<'_, f32>) -> Image {
        if x.dim() != self.dim {
            return x.to_owned();
        }
        let levels: Vec<Image> = self.levels.par_iter().map(|k| blur(x, k)).collect();
        let mut out = vec![0.0f32; self.dim.0 * self.dim.1];
        self.mix(&levels, &mut out);
        Array2::from_shape_vec(self.dim, out).unwrap_or_else(|_| Image::zeros(self.dim))
    }

    /// `V^T r`, the exact adjoint of [`VaryingBlur::apply`].
    pub fn adjoint(&self, r: ArrayView2<'_, f32>) -> Image {
        if r.dim() != self.dim {
            return r.to_owned();
        }
        let r = r.as_standard_layout();
        let Some(rs) = r.as_slice() else {
            return r.to_owned();
        };
        let mut accs = vec![vec![0.0f32; rs.len()]; self.levels.len()];
        self.split_add(rs, &mut accs);
        adjoint_levels(self.dim, &accs, &self.levels)
    }
}

/// `Σ_i G(s_i)^T acc_i` over the stack levels (in parallel over levels).
pub(crate) fn adjoint_levels(dim: (usize, usize), accs: &[Vec<f32>], kernels: &[Kernel]) -> Image {
    accs.par_iter()
        .zip(kernels.par_iter())
        .filter_map(|(a, k)| {
            let img = ArrayView2::from_shape(dim, a.as_slice()).ok()?;
            Some(blur_adjoint(img, k))
        })
        .reduce_with(|a, b| a + b)
        .unwrap_or_else(|| Image::zeros(dim))
}

/// The smallest positive stack level (HR pixels) when the field reaches 0: below it
/// a Gaussian is the identity to within rounding.
const MIN_LEVEL_SIGMA: f64 = 0.25;

#[cfg(test)]
mod tests {
    use super::*;

    fn pseudo_random(dim: (usize, usize), seed: u32) -> Image {
        let mut s = seed.wrapping_mul(2654435761).wrapping_add(1);
        Array2::from_shape_fn(dim, |_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s % 1000) as f32 / 10.0
        })
    }

    #[test]
    fn kernels_are_normalised_and_shaped() {
        let g = Kernel::new(&Psf::Gaussian { sigma: 2f64.sqrt() }).unwrap();
        assert_eq!(g.radius(), 5);
        assert!((g.taps().iter().sum::<f32>() - 1.0).abs() < 1e-6);
        // second moment = sigma^2 = 2 (the thesis's "variance 2")
        let var: f32 = g
            .taps()
            .iter()
            .enumerate()
            .map(|(i, w)| (i as f32 - 5.0).powi(2) * w)
            .sum();
        assert!((var - 2.0).abs() < 1e-3, "{var}");
        // box of width 1.8: centre weight 1, edges 0.4 before normalisation
        let b = Kernel::new(&Psf::Box { width: 1.8 }).unwrap();
        assert_eq!(b.radius(), 1);
        assert!((b.taps()[0] / b.taps()[1] - 0.4).abs() < 1e-6);
        assert!(Kernel::new(&Psf::Box { width: 0.0 }).is_err());
        assert!(Kernel::new(&Psf::Gaussian { sigma: f64::NAN }).is_err());
    }

    #[test]
    fn blur_adjoint_is_exact() {
        let k = Kernel::new(&Psf::Gaussian { sigma: 1.3 }).unwrap();
        let x = pseudo_random((23, 31), 1);
        let y = pseudo_random((23, 31), 2);
        let bx = blur(x.view(), &k);
        let bty = blur_adjoint(y.view(), &k);
        let lhs: f64 = bx
            .iter()
            .zip(y.iter())
            .map(|(a, b)| (*a as f64) * (*b as f64))
            .sum();
        let rhs: f64 = x
            .iter()
            .zip(bty.iter())
            .map(|(a, b)| (*a as f64) * (*b as f64))
            .sum();
        assert!((lhs - rhs).abs() <= 1e-5 * lhs.abs(), "{lhs} vs {rhs}");
    }

    #[test]
    fn varying_blur_adjoint_is_exact_and_matches_uniform_blur() {
        let field = Array2::from_shape_fn((21, 26), |(y, x)| 1.0 + 0.04 * (x + y) as f32);
        let v = VaryingBlur::new(field.view(), 1.1).unwrap();
        assert!(v.levels() > 2);
        let x = pseudo_random((21, 26), 3);
        let y = pseudo_random((21, 26), 4);
        let (vx, vty) = (v.apply(x.view()), v.adjoint(y.view()));
        let dot = |a: &Image, b: &Image| {
            a.iter()
                .zip(b.iter())
                .map(|(a, b)| (*a as f64) * (*b as f64))
                .sum::<f64>()
        };
        let (lhs, rhs) = (dot(&vx, &y), dot(&x, &vty));
        assert!((lhs - rhs).abs() <= 1e-5 * lhs.abs(), "{lhs} vs {rhs}");
        // a constant field is the uniform blur
        let flat = Array2::from_elem((21, 26), 1.3f32);
        let u = VaryingBlur::new(flat.view(), 1.1).unwrap();
        let k = Kernel::new(&Psf::Gaussian { sigma: 1.3 }).unwrap();
        let (a, b) = (u.apply(x.view()), blur(x.view(), &k));
        assert!(a.iter().zip(b.iter()).all(|(a, b)| (a - b).abs() < 1e-3));
        assert!(VaryingBlur::new(flat.view(), 1.0).is_err());
        assert!(VaryingBlur::new(flat.mapv(|v| -v).view(), 1.1).is_err());
    }

    #[test]
    fn blur_preserves_constants() {
        let k = Kernel::new(&Psf::Box { width: 2.2 }).unwrap();
        let x = Array2::from_elem((9, 7), 42.0f32);
        let bx = blur(x.view(), &k);
        assert!(bx.iter().all(|v| (v - 42.0).abs() < 1e-4));
    }
}
