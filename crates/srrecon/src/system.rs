//! The observation system the solvers minimise over: the stacked operator, the
//! observed frames `y_k` and per-pixel data weights `W_k` (frame weight times the
//! frame's support on the HR grid).

use imaging::Image;
use ndarray::{Array2, ArrayView2, Zip};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::operator::Operator;

/// The operator with its observations and data weights.
#[derive(Debug, Clone, Copy)]
pub struct System<'a> {
    /// `[H_1; ...; H_n]`.
    pub operator: &'a Operator,
    /// The observed LR frames `y_k`, one per operator frame.
    pub frames: &'a [Image],
    /// Per-pixel weights `W_k >= 0`, one array of each frame's size.
    pub weights: &'a [Array2<f32>],
}

impl<'a> System<'a> {
    /// Checks that counts and sizes agree and that weights are finite and >= 0.
    pub fn new(operator: &'a Operator, frames: &'a [Image], weights: &'a [Array2<f32>]) -> Result<Self> {
        let n = operator.len();
        for (what, got) in [
            ("number of frames vs operator", frames.len()),
            ("number of weight arrays vs operator", weights.len()),
        ] {
            if got != n {
                return Err(Error::SizeMismatch {
                    what,
                    expected: (n, 0),
                    got: (got, 0),
                });
            }
        }
        for k in 0..n {
            let dim = operator.frame_dim(k).unwrap_or((0, 0));
            for (what, d) in [
                ("frame vs operator", frames[k].dim()),
                ("weights vs frame", weights[k].dim()),
            ] {
                if d != dim {
                    return Err(Error::SizeMismatch {
                        what,
                        expected: dim,
                        got: d,
                    });
                }
            }
            crate::frames::check_image(frames[k].view(), "frame", k)?;
            if let Some(((y, x), _)) = weights[k]
                .indexed_iter()
                .find(|(_, w)| !(w.is_finite() && **w >= 0.0))
            {
                return Err(Error::NonFinite {
                    what: "data weights (must be finite and >= 0)",
                    index: k,
                    x,
                    y,
                });
            }
        }
        Ok(System {
            operator,
            frames,
            weights,
        })
    }

    /// `e_k = H_k x - y_k` for every frame.
    pub fn residuals(&self, x: ArrayView2<'_, f32>) -> Vec<Image> {
        let mut sim = self.operator.forward_unchecked(x);
        sim.par_iter_mut().zip(self.frames.par_iter()).for_each(|(s, y)| {
            Zip::from(s).and(y).for_each(|s, y| *s -= y);
        });
        sim
    }

    /// `Σ_k H_k^T (W_k ⊙ f(e_k))`, with `f` applied per pixel.
    pub fn back_project<F>(&self, e: &[Image], f: F) -> Image
    where
        F: Fn(f32) -> f32 + Sync,
    {
        let weighted: Vec<Image> = e
            .par_iter()
            .zip(self.weights.par_iter())
            .map(|(e, w)| {
                let mut out = Image::zeros(e.dim());
                Zip::from(&mut out)
                    .and(e)
                    .and(w)
                    .for_each(|o, e, w| *o = w * f(*e));
                out
            })
            .collect();
        self.operator.adjoint_unchecked(&weighted)
    }

    /// `Σ_k Σ_u W_k(u) f(a_k(u), b_k(u))` in f64.
    pub fn weighted_sum<F>(&self, a: &[Image], b: &[Image], f: F) -> f64
    where
        F: Fn(f32, f32) -> f64 + Sync,
    {
        a.par_iter()
            .zip(b.par_iter())
            .zip(self.weights.par_iter())
            .map(|((a, b), w)| {
                let mut s = 0.0;
                Zip::from(a).and(b).and(w).for_each(|a, b, w| {
                    if *w > 0.0 {
                        s += *w as f64 * f(*a, *b);
                    }
                });
                s
            })
            .sum()
    }
}

/// `<a, b>` in f64.
pub(crate) fn dot(a: &Image, b: &Image) -> f64 {
    a.iter().zip(b.iter()).map(|(a, b)| *a as f64 * *b as f64).sum()
}

/// `a += s b`.
pub(crate) fn axpy(a: &mut Image, s: f32, b: &Image) {
    Zip::from(a).and(b).for_each(|a, b| *a += s * b);
}
