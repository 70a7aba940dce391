//! The descent engine shared by [`crate::robust`] and [`crate::map`]: minimises the
//! smooth convex objective
//!
//! ```text
//! J(x) = Σ_k Σ_u W_k(u) ρ((H_k x - y_k)(u)) + λ BTV(x) + ½ μ ||Γ x||²
//! ∇J   = Σ_k H_k^T W_k ρ'(H_k x - y_k) + λ ∇BTV(x) + μ Γ^T Γ x
//! ```
//!
//! for a data penalty `ρ` ([`Penalty`]: quadratic, Huber or Charbonnier) by steepest
//! descent or nonlinear conjugate gradients (Polak–Ribière+, optionally preconditioned),
//! with one of two step rules ([`StepRule`]):
//!
//! * an exact line search, a safeguarded root search of `d/ds J(x + s d)`. Because
//!   `H_k` is linear, `H_k (x + s d) = e + s H_k d`, so the search costs one forward
//!   application per iteration plus per-pixel sums (and a BTV pass per evaluation).
//!   The first trial step is the previous step or the Newton step of the data and
//!   Tikhonov terms along `d`;
//! * the closed-form minimiser of the half-quadratic majorant along `d` (Labat & Idier
//!   2008), one BTV pass per iteration and never an increase of `J`.

use imaging::Image;
use ndarray::Zip;

use crate::least_squares::SolveReport;
use crate::regularize::{
    BtvConfig, btv_curvature, btv_directional, btv_energy_gradient, charbonnier, tikhonov_energy,
    tikhonov_normal,
};
use crate::spectral::Preconditioner;
use crate::system::{System, axpy, dot};

/// Bracket growth factor of the line search.
const BRACKET_GROWTH: f32 = 2.0;
/// At most this many bracket expansions (2^40 times the first trial step).
const MAX_BRACKET_STEPS: usize = 40;
/// The line search stops once the directional derivative has fallen to this fraction
/// of its value at the start: more precision does not speed up the descent.
const LINE_SEARCH_REDUCTION: f64 = 1e-2;

/// A per-residual data penalty `ρ(t)` (grey levels), with `ρ'` and `ρ''`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Penalty {
    /// `ρ(t) = ½ t²`: Gaussian noise (maximum likelihood).
    Quadratic,
    /// Huber: `½ t²` for `|t| <= δ`, `δ |t| - ½ δ²` beyond (quadratic inside, linear
    /// tails: Gaussian noise with outliers).
    Huber(f32),
    /// Charbonnier `sqrt(t² + ε²) - ε`: a smooth `|t|` (Laplacian noise, Farsiu's L1).
    Charbonnier(f32),
}

impl Penalty {
    #[inline]
    pub(crate) fn value(self, t: f32) -> f32 {
        match self {
            Penalty::Quadratic => 0.5 * t * t,
            Penalty::Huber(d) => {
                if t.abs() <= d {
                    0.5 * t * t
                } else {
                    d * t.abs() - 0.5 * d * d
                }
            }
            Penalty::Charbonnier(eps) => charbonnier(t, eps).0,
        }
    }

    #[inline]
    fn derivative(self, t: f32) -> f32 {
        match self {
            Penalty::Quadratic => t,
            Penalty::Huber(d) => t.clamp(-d, d),
            Penalty::Charbonnier(eps) => charbonnier(t, eps).1,
        }
    }

    /// The half-quadratic weight `ρ'(t) / t` (its limit 1 or `1/ε` at 0).
    #[inline]
    fn majorant_weight(self, t: f32) -> f32 {
        match self {
            Penalty::Quadratic => 1.0,
            Penalty::Huber(d) => (d / t.abs()).min(1.0),
            Penalty::Charbonnier(eps) => 1.0 / (t * t + eps * eps).sqrt(),
        }
    }

    #[inline]
    fn curvature(self, t: f32) -> f32 {
        match self {
            Penalty::Quadratic => 1.0,
            Penalty::Huber(d) => f32::from(u8::from(t.abs() <= d)),
            Penalty::Charbonnier(eps) => {
                let s = (t * t + eps * eps).sqrt();
                eps * eps / (s * s * s)
            }
        }
    }
}

/// The terms of `J`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Terms {
    /// The data penalty `ρ`.
    pub data: Penalty,
    /// `λ` and the shape of the BTV term (`weight` is `λ`); `None` = off.
    pub btv: Option<BtvConfig>,
    /// The Tikhonov weight `μ` (0 = off).
    pub tikhonov: f64,
}

/// How the step length along a search direction is found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum StepRule {
    /// Root search of `d/ds J(x + s d)` with at most this many evaluations.
    Exact(usize),
    /// The minimiser of the half-quadratic majorant of `J` along `d` (closed form,
    /// Labat & Idier 2008): `ρ(t) <= ρ(t0) + ρ'(t0)(t - t0) + ½ ω(t0)(t - t0)²` with
    /// `ω = ρ'(t)/t` (non-increasing in `|t|` for every penalty here), so the step
    /// never increases `J` and NLCG with it converges. One operator application and
    /// one pass over the BTV window per step.
    Majorize,
}

/// How to descend.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Descent {
    /// Nonlinear CG (`true`) or steepest descent.
    pub conjugate: bool,
    /// Maximum iterations.
    pub iterations: usize,
    /// Stop when `||∇J|| <= tolerance ||∇J(x_0)||`.
    pub tolerance: f64,
    /// How each step length is found.
    pub step: StepRule,
    /// First trial step of each line search after the first: the previous step
    /// (`true`, Farsiu-style steepest descent) or the Newton step of the quadratic
    /// model (`false`, best when the data penalty is quadratic).
    pub reuse_step: bool,
    /// The `<∇J, P ∇J>` that `tolerance` is relative to; `None`: its value at the
    /// start. A warm start passes the cold start's value, so that starting closer to
    /// the solution ends sooner instead of demanding a smaller gradient.
    pub reference: Option<f64>,
}

impl Terms {
    fn btv(&self) -> Option<&BtvConfig> {
        self.btv.as_ref().filter(|b| b.weight > 0.0)
    }

    /// `(J, ∇J)` from the residuals `e = H x - y` and `x`.
    fn value_gradient(&self, system: &System<'_>, e: &[Image], x: &Image) -> (f64, Image) {
        let data = self.data;
        let mut j = system.weighted_sum(e, e, |a, _| data.value(a) as f64);
        let mut g = system.back_project(e, |v| data.derivative(v));
        if let Some(b) = self.btv() {
            let (energy, grad) = btv_energy_gradient(x.view(), b);
            j += b.weight * energy;
            axpy(&mut g, b.weight as f32, &grad);
        }
        if self.tikhonov > 0.0 {
            j += 0.5 * self.tikhonov * tikhonov_energy(x.view());
            axpy(&mut g, self.tikhonov as f32, &tikhonov_normal(x.view()));
        }
        (j, g)
    }
}

/// `<∇J, P ∇J>` at `x`: what [`minimise`] measures convergence by, and from a cold
/// start at `x` the reference its tolerance is relative to.
pub(crate) fn gradient_measure(
    system: &System<'_>,
    x: &Image,
    terms: &Terms,
    precondition: Option<&Preconditioner>,
) -> f64 {
    let e = system.residuals(x.view());
    let (_, g) = terms.value_gradient(system, &e, x);
    match precondition {
        Some(p) => dot(&g, &p.apply(&g)),
        None => dot(&g, &g),
    }
}

/// Minimises `J` from `x` (consumed), optionally preconditioned by `precondition`
/// (directions `-P ∇J`, Polak–Ribière+ with the `P`-inner product, convergence
/// measured by `<∇J, P ∇J>`). Returns the estimate, its residuals `H x - y`, the
/// report and the reference `<∇J, P ∇J>` the tolerance was relative to.
pub(crate) fn minimise(
    system: &System<'_>,
    mut x: Image,
    terms: &Terms,
    how: &Descent,
    precondition: Option<&Preconditioner>,
) -> (Image, Vec<Image>, SolveReport, f64) {
    let data = terms.data;
    let mu = terms.tikhonov;
    let apply = |g: &Image| match precondition {
        Some(p) => p.apply(g),
        None => g.clone(),
    };
    let mut e = system.residuals(x.view());
    let (j0, mut g) = terms.value_gradient(system, &e, &x);
    let mut report = SolveReport {
        objective: vec![j0],
        ..Default::default()
    };
    let mut z = apply(&g);
    let gz0 = how.reference.unwrap_or_else(|| dot(&g, &z));
    let mut d = z.mapv(|v| -v);
    // (g, z, <g, z>) of the previous iterate
    let mut prev: Option<(Image, f64)> = None;
    let mut step: Option<f32> = None;
    for _ in 0..how.iterations {
        let gz = dot(&g, &z);
        if gz <= how.tolerance * how.tolerance * gz0 || gz <= 0.0 {
            report.converged = true;
            break;
        }
        match (how.conjugate, &prev) {
            (true, Some((gp, gzp))) => {
                // Polak–Ribière+: beta = max(0, <z, g - g_prev> / <z_prev, g_prev>)
                let beta = ((gz - dot(&z, gp)) / gzp).max(0.0) as f32;
                Zip::from(&mut d).and(&z).for_each(|d, z| *d = beta * *d - z);
                if dot(&d, &g) >= 0.0 {
                    d = z.mapv(|v| -v);
                }
            }
            _ => d = z.mapv(|v| -v),
        }
        let q = system.operator.forward_unchecked(d.view());
        // Tikhonov part of the directional derivative: a + s b
        let (tik_a, tik_b) = if mu > 0.0 {
            let nd = tikhonov_normal(d.view());
            (mu * dot(&x, &nd), mu * dot(&d, &nd))
        } else {
            (0.0, 0.0)
        };
        let btv = terms.btv();
        let s = match how.step {
            StepRule::Exact(max_evals) => {
                let slope = |s: f32| {
                    let mut v = system.weighted_sum(&e, &q, |e, q| (data.derivative(e + s * q) * q) as f64);
                    if let Some(b) = btv {
                        v += b.weight * btv_directional(x.view(), d.view(), s, b);
                    }
                    v + tik_a + s as f64 * tik_b
                };
                let s0 = slope(0.0);
                if s0.is_nan() || s0 >= 0.0 {
                    report.converged = true;
                    break;
                }
                let first = step.filter(|_| how.reuse_step).unwrap_or_else(|| {
                    let curvature =
                        system.weighted_sum(&e, &q, |e, q| (data.curvature(e) * q * q) as f64) + tik_b;
                    if curvature > 0.0 {
                        (-s0 / curvature) as f32
                    } else {
                        1.0
                    }
                });
                line_search(&slope, s0, first.max(f32::MIN_POSITIVE), max_evals)
            }
            StepRule::Majorize => {
                let s0 = dot(&g, &d);
                if s0.is_nan() || s0 >= 0.0 {
                    report.converged = true;
                    break;
                }
                let mut curvature =
                    system.weighted_sum(&e, &q, |e, q| (data.majorant_weight(e) * q * q) as f64) + tik_b;
                if let Some(b) = btv {
                    curvature += b.weight * btv_curvature(x.view(), d.view(), b);
                }
                (-s0 / curvature) as f32
            }
        };
        if !(s.is_finite() && s > 0.0) {
            report.converged = true;
            break;
        }
        step = Some(s);
        axpy(&mut x, s, &d);
        for (e, q) in e.iter_mut().zip(&q) {
            axpy(e, s, q);
        }
        let (j, g_new) = terms.value_gradient(system, &e, &x);
        prev = Some((std::mem::replace(&mut g, g_new), gz));
        z = apply(&g);
        report.iterations += 1;
        report.objective.push(j);
    }
    (x, e, report, gz0)
}

/// Finds `s > 0` with `slope(s) ≈ 0` for a non-decreasing `slope` with `slope(0) = s0 < 0`:
/// bracket by doubling from `first`, then Illinois regula falsi, `max_evals` evaluations.
fn line_search(slope: &dyn Fn(f32) -> f64, s0: f64, first: f32, max_evals: usize) -> f32 {
    let (mut lo, mut flo) = (0.0f32, s0);
    let mut hi = first;
    let mut fhi = slope(hi);
    let mut evals = 1;
    let mut grow = 0;
    while fhi < 0.0 && grow < MAX_BRACKET_STEPS {
        lo = hi;
        flo = fhi;
        hi *= BRACKET_GROWTH;
        fhi = slope(hi);
        evals += 1;
        grow += 1;
    }
    if fhi < 0.0 {
        return hi;
    }
    let target = LINE_SEARCH_REDUCTION * s0.abs();
    let mut side = 0i32;
    while evals < max_evals && fhi.abs() > target {
        let mid = (lo as f64 - flo * (hi - lo) as f64 / (fhi - flo)) as f32;
        if !(mid > lo && mid < hi) {
            break;
        }
        let fm = slope(mid);
        evals += 1;
        if fm.abs() <= target {
            return mid;
        }
        if fm < 0.0 {
            lo = mid;
            flo = fm;
            if side == -1 {
                fhi *= 0.5;
            }
            side = -1;
        } else {
            hi = mid;
            fhi = fm;
            if side == 1 {
                flo *= 0.5;
            }
            side = 1;
        }
    }
    // the end with the smaller |slope|
    if flo.abs() < fhi.abs() && lo > 0.0 { lo } else { hi }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn penalties_are_consistent() {
        for p in [Penalty::Quadratic, Penalty::Huber(1.5), Penalty::Charbonnier(0.7)] {
            for &t in &[-4.0f32, -1.0, -0.2, 0.0, 0.3, 1.2, 3.0] {
                let h = 1e-3f32;
                let fd = (p.value(t + h) - p.value(t - h)) / (2.0 * h);
                assert!((fd - p.derivative(t)).abs() < 1e-2, "{p:?} at {t}");
                assert!(p.curvature(t) >= 0.0);
            }
            assert_eq!(p.value(0.0), 0.0);
        }
        assert_eq!(Penalty::Huber(1.0).derivative(5.0), 1.0);
    }
}
