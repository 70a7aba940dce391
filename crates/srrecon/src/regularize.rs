//! Regularisers of the HR estimate: the Tikhonov smoothness term `||Γ x||²` (Γ the
//! forward differences) and Farsiu et al.'s bilateral total variation (BTV, the
//! thesis's ref [34]):
//!
//! ```text
//! BTV(x) = Σ_{0 < |l|,|m| <= P} α^{|l|+|m|} Σ_p ρ(x_p - x_{p+(l,m)})      (each pair once)
//! ```
//!
//! with `ρ(t) = sqrt(t² + ε²) - ε`, the Charbonnier form of `|t|` (smooth at 0 so
//! that exact line searches are well defined; `ε` in grey levels). Only pairs with
//! both pixels inside the image count, so energies and gradients match exactly.

use imaging::Image;
use ndarray::{ArrayView2, Axis};
use rayon::prelude::*;

/// The Charbonnier penalty `sqrt(t² + ε²) - ε` and its derivative.
#[inline]
pub(crate) fn charbonnier(t: f32, eps: f32) -> (f32, f32) {
    let s = (t * t + eps * eps).sqrt();
    (s - eps, t / s)
}

/// Parameters of bilateral total variation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BtvConfig {
    /// Weight `λ` of the BTV term relative to the (per-pixel, grey-level) data term.
    /// Default 0.01 (best of 0.005–0.05 on the ch 3.7.3 data sets).
    pub weight: f64,
    /// Window half-size `P` in HR pixels (offsets `-P..=P` on both axes). Default 2.
    pub window: usize,
    /// Spatial decay `α` in (0, 1]: an offset `(l, m)` is weighted `α^{|l|+|m|}`. Default 0.7.
    pub decay: f64,
    /// Charbonnier `ε` in grey levels. Default 1.
    pub epsilon: f64,
}

impl Default for BtvConfig {
    fn default() -> Self {
        Self {
            weight: 0.01,
            window: 2,
            decay: 0.7,
            epsilon: 1.0,
        }
    }
}

/// The offsets of the full window except `(0, 0)`, with their weights.
fn offsets(cfg: &BtvConfig) -> Vec<(isize, isize, f32)> {
    let p = cfg.window as isize;
    let mut v = Vec::new();
    for m in -p..=p {
        for l in -p..=p {
            if l != 0 || m != 0 {
                v.push((l, m, cfg.decay.powi((l.abs() + m.abs()) as i32) as f32));
            }
        }
    }
    v
}

/// Runs `f(value_p, value_{p+d}, p, d, weight)` over every in-image ordered pair of the
/// full window, summing per row in parallel; half the sum counts each pair once.
fn sum_pairs<F>(x: &ArrayView2<'_, f32>, cfg: &BtvConfig, f: F) -> f64
where
    F: Fn((usize, usize), (usize, usize), f32) -> f64 + Sync,
{
    let (h, w) = x.dim();
    let offs = offsets(cfg);
    (0..h)
        .into_par_iter()
        .map(|y| {
            let mut acc = 0.0;
            for &(l, m, wt) in &offs {
                let yy = y as isize + m;
                if yy < 0 || yy >= h as isize {
                    continue;
                }
                let (x0, x1) = (
                    0isize.max(-l) as usize,
                    (w as isize).min(w as isize - l).max(0) as usize,
                );
                for xi in x0..x1 {
                    acc += f((y, xi), (yy as usize, (xi as isize + l) as usize), wt);
                }
            }
            0.5 * acc
        })
        .sum()
}

/// `BTV(x)`.
pub fn btv_energy(x: ArrayView2<'_, f32>, cfg: &BtvConfig) -> f64 {
    let eps = cfg.epsilon as f32;
    sum_pairs(&x, cfg, |p, q, wt| (wt * charbonnier(x[p] - x[q], eps).0) as f64)
}

/// `d/ds BTV(x + s v)`.
pub fn btv_directional(x: ArrayView2<'_, f32>, v: ArrayView2<'_, f32>, s: f32, cfg: &BtvConfig) -> f64 {
    let eps = cfg.epsilon as f32;
    sum_pairs(&x, cfg, |p, q, wt| {
        let dv = v[p] - v[q];
        (wt * charbonnier(x[p] - x[q] + s * dv, eps).1 * dv) as f64
    })
}

/// `∇ BTV(x)`, a gather over the full window: `g_p = Σ_d w_d ρ'(x_p - x_{p+d})`.
pub fn btv_gradient(x: ArrayView2<'_, f32>, cfg: &BtvConfig) -> Image {
    let (h, w) = x.dim();
    let eps = cfg.epsilon as f32;
    let offs = offsets(cfg);
    let mut g = Image::zeros((h, w));
    g.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            for &(l, m, wt) in &offs {
                let yy = y as isize + m;
                if yy < 0 || yy >= h as isize {
                    continue;
                }
                let (src, nb) = (x.row(y), x.row(yy as usize));
                let (x0, x1) = (
                    0isize.max(-l) as usize,
                    (w as isize).min(w as isize - l).max(0) as usize,
                );
                for xi in x0..x1 {
                    row[xi] += wt * charbonnier(src[xi] - nb[(xi as isize + l) as usize], eps).1;
                }
            }
        });
    g
}

/// `||Γ x||²`: squared forward differences along both axes.
pub fn tikhonov_energy(x: ArrayView2<'_, f32>) -> f64 {
    let (h, w) = x.dim();
    let mut e = 0.0f64;
    for y in 0..h {
        for xi in 0..w {
            let v = x[[y, xi]];
            if xi + 1 < w {
                let d = (x[[y, xi + 1]] - v) as f64;
                e += d * d;
            }
            if y + 1 < h {
                let d = (x[[y + 1, xi]] - v) as f64;
                e += d * d;
            }
        }
    }
    e
}

/// `Γ^T Γ x` (the negative Laplacian with Neumann border), the gradient of
/// `½ ||Γ x||²`.
pub fn tikhonov_normal(x: ArrayView2<'_, f32>) -> Image {
    let (h, w) = x.dim();
    let mut g = Image::zeros((h, w));
    g.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            for xi in 0..w {
                let v = x[[y, xi]];
                let mut acc = 0.0;
                if xi > 0 {
                    acc += v - x[[y, xi - 1]];
                }
                if xi + 1 < w {
                    acc += v - x[[y, xi + 1]];
                }
                if y > 0 {
                    acc += v - x[[y - 1, xi]];
                }
                if y + 1 < h {
                    acc += v - x[[y + 1, xi]];
                }
                row[xi] = acc;
            }
        });
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    fn ramp(h: usize, w: usize) -> Image {
        Array2::from_shape_fn((h, w), |(y, x)| ((x * 13 + y * 7) % 23) as f32 * 3.0)
    }

    #[test]
    fn btv_gradient_matches_finite_difference() {
        let x = ramp(12, 15);
        let v = Array2::from_shape_fn((12, 15), |(y, x)| ((x + 2 * y) % 5) as f32 - 2.0);
        let cfg = BtvConfig::default();
        let g = btv_gradient(x.view(), &cfg);
        let along: f64 = g.iter().zip(v.iter()).map(|(a, b)| (*a * *b) as f64).sum();
        let dir = btv_directional(x.view(), v.view(), 0.0, &cfg);
        assert!(
            (along - dir).abs() < 1e-3 * dir.abs().max(1.0),
            "{along} vs {dir}"
        );
        let h = 1e-2f32;
        let xp = &x + &(&v * h);
        let xm = &x - &(&v * h);
        let fd = (btv_energy(xp.view(), &cfg) - btv_energy(xm.view(), &cfg)) / (2.0 * h as f64);
        assert!((fd - dir).abs() < 1e-2 * dir.abs().max(1.0), "{fd} vs {dir}");
    }

    #[test]
    fn tikhonov_normal_is_gradient_of_half_energy() {
        let x = ramp(9, 11);
        let v = Array2::from_shape_fn((9, 11), |(y, x)| ((3 * x + y) % 7) as f32 - 3.0);
        let g = tikhonov_normal(x.view());
        let along: f64 = g.iter().zip(v.iter()).map(|(a, b)| (*a * *b) as f64).sum();
        // the energy is quadratic: central differences are exact for any step
        let h = 0.5f32;
        let xp = &x + &(&v * h);
        let xm = &x - &(&v * h);
        let fd = 0.5 * (tikhonov_energy(xp.view()) - tikhonov_energy(xm.view())) / (2.0 * h as f64);
        assert!(
            (fd - along).abs() < 1e-3 * along.abs().max(1.0),
            "{fd} vs {along}"
        );
    }

    #[test]
    fn constants_have_zero_energy() {
        let c = Array2::from_elem((8, 8), 7.0f32);
        assert_eq!(btv_energy(c.view(), &BtvConfig::default()), 0.0);
        assert_eq!(tikhonov_energy(c.view()), 0.0);
    }
}
