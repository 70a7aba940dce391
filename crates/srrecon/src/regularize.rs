//! Regularisers of the HR estimate: the Tikhonov smoothness term `||Γ x||²` (Γ the
//! forward differences) and Farsiu et al.'s bilateral total variation (BTV, the
//! thesis's ref \[34\]):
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

impl BtvConfig {
    /// `S_α = Σ_{pairs per pixel} α^{|l|+|m|}`: the BTV weight of one pixel's pairs
    /// (half the full-window sum), i.e. how many unit-weight difference terms BTV counts
    /// per pixel. `(Σ_{|l| <= P} α^{|l|})² - 1`, halved.
    pub fn pair_weight(&self) -> f64 {
        let p = self.window as i32;
        let line: f64 = (-p..=p).map(|l| self.decay.powi(l.abs())).sum();
        0.5 * (line * line - 1.0)
    }
}

/// The mean half-quadratic weight `1 / sqrt((x_p - x_q)² + ε²)` of BTV's pairs at `x`
/// (pair weights `α^{|l|+|m|}`): the average curvature of the Charbonnier penalties.
pub(crate) fn btv_mean_curvature(x: ArrayView2<'_, f32>, cfg: &BtvConfig) -> f64 {
    let eps2 = (cfg.epsilon * cfg.epsilon) as f32;
    pair_mean(&x, cfg, |d| 1.0 / (d * d + eps2).sqrt())
}

/// `Σ_pairs w_d f(x_p - x_q) / Σ_pairs w_d` (0 for an image without pairs).
fn pair_mean(x: &ArrayView2<'_, f32>, cfg: &BtvConfig, f: impl Fn(f32) -> f32 + Sync) -> f64 {
    let num = sum_pairs(x, cfg, |p, q, wt| (wt * f(x[p] - x[q])) as f64);
    let den = sum_pairs(x, cfg, |_, _, wt| wt as f64);
    if den > 0.0 { num / den } else { 0.0 }
}

/// The BTV-weighted mean absolute difference `Σ_pairs w_d |x_p - x_q| / Σ_pairs w_d`
/// of `x`: the maximum-likelihood scale `b` of a Laplacian prior on the differences.
pub(crate) fn btv_mean_abs_difference(x: ArrayView2<'_, f32>, cfg: &BtvConfig) -> f64 {
    pair_mean(&x, cfg, f32::abs)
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

/// The in-image column range `x0..x1` of pixels `p` whose neighbour `p + (l, ·)` is
/// also inside a row of `w` pixels.
#[inline]
fn overlap(l: isize, w: usize) -> (usize, usize) {
    (
        0isize.max(-l) as usize,
        (w as isize).min(w as isize - l).max(0) as usize,
    )
}

/// The window offsets `(l, m)` whose neighbour row `y + m` lies inside an `h x w`
/// image, as `(weight, x0, x1, start)`: pixels `x0..x1` of row `y` pair with the run
/// of neighbours that begins at `start` of the row-major buffer.
fn row_pairs(
    y: usize,
    (h, w): (usize, usize),
    offs: &[(isize, isize, f32)],
) -> impl Iterator<Item = (f32, usize, usize, usize)> + '_ {
    offs.iter().filter_map(move |&(l, m, wt)| {
        let yy = y as isize + m;
        if yy < 0 || yy >= h as isize {
            return None;
        }
        let (x0, x1) = overlap(l, w);
        Some((wt, x0, x1, yy as usize * w + (x0 as isize + l) as usize))
    })
}

/// `(BTV(x), ∇BTV(x))` in one pass over the window (row slices, parallel over rows):
/// the energy as half the full-window sum, the gradient as the gather
/// `g_p = Σ_d w_d ρ'(x_p - x_{p+d})`.
pub fn btv_energy_gradient(x: ArrayView2<'_, f32>, cfg: &BtvConfig) -> (f64, Image) {
    let (h, w) = x.dim();
    let eps = cfg.epsilon as f32;
    let offs = offsets(cfg);
    let xs = x.as_standard_layout();
    let mut g = Image::zeros((h, w));
    let Some(data) = xs.as_slice() else {
        return (f64::NAN, g);
    };
    let energy: f64 = g
        .axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .map(|(y, mut grow)| {
            let Some(out) = grow.as_slice_mut() else {
                return f64::NAN;
            };
            let src = &data[y * w..(y + 1) * w];
            let mut e = 0.0f64;
            for (wt, x0, x1, start) in row_pairs(y, (h, w), &offs) {
                let nb = &data[start..start + (x1 - x0)];
                let mut row_e = 0.0f32;
                for ((o, a), b) in out[x0..x1].iter_mut().zip(&src[x0..x1]).zip(nb) {
                    let (v, dv) = charbonnier(a - b, eps);
                    row_e += v;
                    *o += wt * dv;
                }
                e += (wt * row_e) as f64;
            }
            0.5 * e
        })
        .sum();
    (energy, g)
}

/// The curvature of the half-quadratic majorant of BTV at `x` along `v`:
/// `Σ_pairs w_d (v_p - v_q)² / sqrt((x_p - x_q)² + ε²)`. Because `ρ'(t)/t` of the
/// Charbonnier penalty decreases in `|t|`,
/// `BTV(x + s v) <= BTV(x) + s <∇BTV(x), v> + ½ s² btv_curvature(x, v)` for every `s`.
/// NaN if the sizes differ.
pub fn btv_curvature(x: ArrayView2<'_, f32>, v: ArrayView2<'_, f32>, cfg: &BtvConfig) -> f64 {
    let (h, w) = x.dim();
    if v.dim() != (h, w) {
        return f64::NAN;
    }
    let eps2 = (cfg.epsilon * cfg.epsilon) as f32;
    let offs = offsets(cfg);
    let (xs, vs) = (x.as_standard_layout(), v.as_standard_layout());
    let (Some(xd), Some(vd)) = (xs.as_slice(), vs.as_slice()) else {
        return f64::NAN;
    };
    (0..h)
        .into_par_iter()
        .map(|y| {
            let (xa, va) = (&xd[y * w..(y + 1) * w], &vd[y * w..(y + 1) * w]);
            let mut c = 0.0f64;
            for (wt, x0, x1, b0) in row_pairs(y, (h, w), &offs) {
                let b1 = b0 + (x1 - x0);
                let mut acc = 0.0f32;
                for (((xa, xb), va), vb) in xa[x0..x1]
                    .iter()
                    .zip(&xd[b0..b1])
                    .zip(&va[x0..x1])
                    .zip(&vd[b0..b1])
                {
                    let (dx, dv) = (xa - xb, va - vb);
                    acc += dv * dv / (dx * dx + eps2).sqrt();
                }
                c += (wt * acc) as f64;
            }
            0.5 * c
        })
        .sum()
}

/// `(mean d², mean d⁴)` over the forward differences `d` of `x` along both axes
/// (zeros for an image without differences).
pub(crate) fn difference_moments(x: ArrayView2<'_, f32>) -> (f64, f64) {
    let (h, w) = x.dim();
    let (q, f, n) = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut acc = (0.0f64, 0.0f64, 0.0f64);
            let mut add = |d: f64| {
                acc.0 += d * d;
                acc.1 += d * d * d * d;
                acc.2 += 1.0;
            };
            for i in 0..w {
                let v = x[[y, i]];
                if i + 1 < w {
                    add((x[[y, i + 1]] - v) as f64);
                }
                if y + 1 < h {
                    add((x[[y + 1, i]] - v) as f64);
                }
            }
            acc
        })
        .reduce(|| (0.0, 0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2));
    if n > 0.0 { (q / n, f / n) } else { (0.0, 0.0) }
}

/// Mean squared second difference `x_{i+2} - 2 x_{i+1} + x_i` along both axes (0 for
/// an image without them).
pub(crate) fn second_difference_variance(x: ArrayView2<'_, f32>) -> f64 {
    let (h, w) = x.dim();
    let (mut q, mut n) = (0.0f64, 0.0f64);
    for y in 0..h {
        for i in 0..w {
            if i + 2 < w {
                let d = (x[[y, i + 2]] - 2.0 * x[[y, i + 1]] + x[[y, i]]) as f64;
                q += d * d;
                n += 1.0;
            }
            if y + 2 < h {
                let d = (x[[y + 2, i]] - 2.0 * x[[y + 1, i]] + x[[y, i]]) as f64;
                q += d * d;
                n += 1.0;
            }
        }
    }
    if n > 0.0 { q / n } else { 0.0 }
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
