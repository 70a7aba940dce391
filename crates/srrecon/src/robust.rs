//! Robust reconstruction after Farsiu et al. (the thesis's ref [34]): an L1 data term,
//! an optional bilateral-total-variation regulariser and an optional Tikhonov term,
//!
//! ```text
//! J(x) = Σ_k Σ_u W_k(u) ρ((H_k x - y_k)(u)) + λ BTV(x) + ½ μ ||Γ x||²
//! ```
//!
//! minimised by steepest descent `x ← x - s ∇J(x)` (or, as an option, nonlinear
//! conjugate gradients) with
//! `∇J = Σ_k H_k^T W_k ρ'(H_k x - y_k) + λ ∇BTV(x) + μ Γ^T Γ x`. `ρ` is the Charbonnier
//! form of `|t|` (see [`crate::regularize`]), which makes `J` smooth and convex, so the
//! step `s` comes from an exact line search: a safeguarded root search of
//! `d/ds J(x - s ∇J)` (the data part needs no further operator applications because
//! `H_k` is linear). With `λ = μ = 0` (the default) this is the unregularised L1
//! reconstruction the thesis uses for Table 3.3; the median-like L1 term is what makes
//! it robust to outlier frames and pixels.

use imaging::Image;
use ndarray::ArrayView2;

use crate::error::{Error, Result};
use crate::least_squares::{SolveReport, check_x0};
use crate::regularize::{
    BtvConfig, btv_directional, btv_energy, btv_gradient, charbonnier, tikhonov_energy, tikhonov_normal,
};
use crate::system::{System, axpy, dot};

/// Bracket growth factor of the line search.
const BRACKET_GROWTH: f32 = 2.0;
/// At most this many bracket expansions (2^40 times the first trial step).
const MAX_BRACKET_STEPS: usize = 40;
/// The line search stops once the directional derivative has fallen to this fraction
/// of its value at the start: more precision does not speed up the descent.
const LINE_SEARCH_REDUCTION: f64 = 1e-2;

/// The descent method of [`robust`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RobustMethod {
    /// Steepest descent, as Farsiu et al. (each step along `-∇J`).
    #[default]
    SteepestDescent,
    /// Nonlinear conjugate gradients (Polak–Ribière+, restarted when not a descent
    /// direction) with the same exact line search: the same optimum in fewer iterations.
    ConjugateGradient,
}

/// Parameters of [`robust`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustConfig {
    /// Descent method. Default: steepest descent.
    pub method: RobustMethod,
    /// Steepest-descent iterations. Each costs one forward and one adjoint pass (plus
    /// cheap line-search evaluations). Default 20.
    pub iterations: usize,
    /// Stop when `||∇J|| <= tolerance ||∇J(x_0)||`. Default 1e-4.
    pub tolerance: f64,
    /// Charbonnier `ε` of the data term, grey levels: residuals well above `ε` are
    /// penalised like `|t|`. Default 1.
    pub epsilon: f64,
    /// Bilateral TV regulariser; `None` (default) = off, as in the thesis's Table 3.3.
    pub btv: Option<BtvConfig>,
    /// Tikhonov weight `μ`; default 0 (off).
    pub tikhonov: f64,
    /// Maximum evaluations of the line-search derivative per iteration. Default 8.
    pub line_search_steps: usize,
}

impl Default for RobustConfig {
    fn default() -> Self {
        Self {
            method: RobustMethod::SteepestDescent,
            iterations: 20,
            tolerance: 1e-4,
            epsilon: 1.0,
            btv: None,
            tikhonov: 0.0,
            line_search_steps: 8,
        }
    }
}

impl RobustConfig {
    fn check(&self) -> Result<()> {
        let bad = |name, value: f64, reason| Err(Error::InvalidParameter { name, value, reason });
        if self.iterations == 0 {
            return bad("iterations", 0.0, "must be >= 1");
        }
        if self.line_search_steps == 0 {
            return bad("line_search_steps", 0.0, "must be >= 1");
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return bad("tolerance", self.tolerance, "must be finite and >= 0");
        }
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return bad("epsilon", self.epsilon, "must be finite and > 0");
        }
        if !(self.tikhonov.is_finite() && self.tikhonov >= 0.0) {
            return bad("tikhonov", self.tikhonov, "must be finite and >= 0");
        }
        if let Some(b) = &self.btv {
            if !(b.weight.is_finite() && b.weight >= 0.0) {
                return bad("btv weight", b.weight, "must be finite and >= 0");
            }
            if !(b.decay.is_finite() && b.decay > 0.0 && b.decay <= 1.0) {
                return bad("btv decay", b.decay, "must be in (0, 1]");
            }
            if !(b.epsilon.is_finite() && b.epsilon > 0.0) {
                return bad("btv epsilon", b.epsilon, "must be finite and > 0");
            }
            if b.window == 0 {
                return bad("btv window", 0.0, "must be >= 1");
            }
        }
        Ok(())
    }
}

/// Minimises the robust objective `J` from `x0`; returns the estimate and a report.
pub fn robust(
    system: &System<'_>,
    x0: ArrayView2<'_, f32>,
    config: &RobustConfig,
) -> Result<(Image, SolveReport)> {
    config.check()?;
    check_x0(system, x0)?;
    let eps = config.epsilon as f32;
    let btv = config.btv.filter(|b| b.weight > 0.0);
    let mu = config.tikhonov;
    let objective = |e: &[Image], x: &Image| {
        let mut j = system.weighted_sum(e, e, |a, _| charbonnier(a, eps).0 as f64);
        if let Some(b) = &btv {
            j += b.weight * btv_energy(x.view(), b);
        }
        if mu > 0.0 {
            j += 0.5 * mu * tikhonov_energy(x.view());
        }
        j
    };
    let gradient = |e: &[Image], x: &Image| {
        let mut g = system.back_project(e, |v| charbonnier(v, eps).1);
        if let Some(b) = &btv {
            axpy(&mut g, b.weight as f32, &btv_gradient(x.view(), b));
        }
        if mu > 0.0 {
            axpy(&mut g, mu as f32, &tikhonov_normal(x.view()));
        }
        g
    };

    let mut x = x0.to_owned();
    let mut e = system.residuals(x.view());
    let mut report = SolveReport {
        objective: vec![objective(&e, &x)],
        ..Default::default()
    };
    let mut g = gradient(&e, &x);
    let gg0 = dot(&g, &g);
    let mut step: Option<f32> = None;
    let mut d = g.mapv(|v| -v);
    let mut g_prev: Option<Image> = None;
    for _ in 0..config.iterations {
        let gg = dot(&g, &g);
        if gg <= config.tolerance * config.tolerance * gg0 || gg == 0.0 {
            report.converged = true;
            break;
        }
        match (&config.method, &g_prev) {
            (RobustMethod::ConjugateGradient, Some(gp)) => {
                // Polak–Ribière+: beta = max(0, <g, g - g_prev> / <g_prev, g_prev>)
                let beta = ((gg - dot(&g, gp)) / dot(gp, gp)).max(0.0) as f32;
                ndarray::Zip::from(&mut d)
                    .and(&g)
                    .for_each(|d, g| *d = beta * *d - g);
                if dot(&d, &g) >= 0.0 {
                    d = g.mapv(|v| -v);
                }
            }
            _ => d = g.mapv(|v| -v),
        }
        let q = system.operator.forward_unchecked(d.view());
        // Tikhonov part of the directional derivative: a + s b
        let (tik_a, tik_b) = if mu > 0.0 {
            let nd = tikhonov_normal(d.view());
            (mu * dot(&x, &nd), mu * dot(&d, &nd))
        } else {
            (0.0, 0.0)
        };
        let slope = |s: f32| {
            let mut v = system.weighted_sum(&e, &q, |e, q| (charbonnier(e + s * q, eps).1 * q) as f64);
            if let Some(b) = &btv {
                v += b.weight * btv_directional(x.view(), d.view(), s, b);
            }
            v + tik_a + s as f64 * tik_b
        };
        let s0 = slope(0.0);
        if s0.is_nan() || s0 >= 0.0 {
            report.converged = true;
            break;
        }
        // first trial: the previous step, or a Newton step on the data term
        let first = step.unwrap_or_else(|| {
            let curv = system.weighted_sum(&e, &q, |e, q| {
                let s = (e * e + eps * eps).sqrt();
                ((eps * eps / (s * s * s)) * q * q) as f64
            }) + tik_b;
            if curv > 0.0 { (-s0 / curv) as f32 } else { 1.0 }
        });
        let s = line_search(&slope, s0, first.max(f32::MIN_POSITIVE), config.line_search_steps);
        if !(s.is_finite() && s > 0.0) {
            report.converged = true;
            break;
        }
        step = Some(s);
        axpy(&mut x, s, &d);
        for (e, q) in e.iter_mut().zip(&q) {
            axpy(e, s, q);
        }
        let g_new = gradient(&e, &x);
        g_prev = Some(std::mem::replace(&mut g, g_new));
        report.iterations += 1;
        report.objective.push(objective(&e, &x));
    }
    Ok((x, report))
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
