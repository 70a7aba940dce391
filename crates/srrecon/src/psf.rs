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

/// Applies `line` along every column, via a transposed copy so lines are contiguous.
fn columns(src: ArrayView2<'_, f32>, k: &Kernel, line: fn(&[f32], &mut [f32], &Kernel)) -> Image {
    let t = rows(src.t(), k, line);
    t.t().as_standard_layout().into_owned()
}

/// `B x`: the separable blur of a high-resolution image (rows, then columns).
pub fn blur(x: ArrayView2<'_, f32>, k: &Kernel) -> Image {
    if k.is_identity() {
        return x.to_owned();
    }
    let h = rows(x, k, line_forward);
    columns(h.view(), k, line_forward)
}

/// `B^T y`: the exact adjoint of [`blur`] (columns, then rows, each transposed).
pub fn blur_adjoint(y: ArrayView2<'_, f32>, k: &Kernel) -> Image {
    if k.is_identity() {
        return y.to_owned();
    }
    let v = columns(y, k, line_adjoint);
    rows(v.view(), k, line_adjoint)
}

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
    fn blur_preserves_constants() {
        let k = Kernel::new(&Psf::Box { width: 2.2 }).unwrap();
        let x = Array2::from_elem((9, 7), 42.0f32);
        let bx = blur(x.view(), &k);
        assert!(bx.iter().all(|v| (v - 42.0).abs() < 1e-4));
    }
}
