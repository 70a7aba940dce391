//! Maximum-likelihood reconstruction (eq 2.36–2.39): minimise
//!
//! ```text
//! L(x) = ½ Σ_k || W_k^{1/2} (H_k x - y_k) ||² + ½ μ || Γ x ||²
//! ∇L(x) = Σ_k H_k^T W_k (H_k x - y_k) + μ Γ^T Γ x                       (eq 2.38)
//! ```
//!
//! by "simulate and correct" steepest descent `x ← x - λ ∇L` (eq 2.39) with the exact
//! line search `λ = <g, g> / <g, N g>` (`N` the normal operator), or by conjugate
//! gradients on the normal equations. Both cost one forward and one adjoint
//! application per iteration; CG converges much faster (see the crate docs and the
//! `cg_beats_steepest_descent` test). `μ = 0` (default) is the pure ML estimate.

use imaging::Image;
use ndarray::{ArrayView2, Zip};

use crate::error::{Error, Result};
use crate::regularize::{tikhonov_energy, tikhonov_normal};
use crate::system::{System, axpy, dot};

/// The iterative method for the least-squares problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LeastSquaresMethod {
    /// Steepest descent with exact line search (the thesis's simulate-and-correct).
    SteepestDescent,
    /// Conjugate gradients on the normal equations (CGLS).
    #[default]
    ConjugateGradient,
}

/// Parameters of [`least_squares`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeastSquaresConfig {
    /// Iterative method. Default: conjugate gradients.
    pub method: LeastSquaresMethod,
    /// Maximum iterations (each one forward + one adjoint pass). On noisy data the
    /// iteration count is itself a regulariser (early stopping). Default 12.
    pub iterations: usize,
    /// Stop when `||∇L|| <= tolerance ||∇L(x_0)||`. Default 1e-4.
    pub tolerance: f64,
    /// Tikhonov weight `μ` (dimensionless, relative to the per-pixel data term).
    /// Default 0: no regularisation.
    pub tikhonov: f64,
}

impl Default for LeastSquaresConfig {
    fn default() -> Self {
        Self {
            method: LeastSquaresMethod::ConjugateGradient,
            iterations: 12,
            tolerance: 1e-4,
            tikhonov: 0.0,
        }
    }
}

/// What an iterative solver did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SolveReport {
    /// Iterations run.
    pub iterations: usize,
    /// Whether the stopping tolerance was met before the iteration limit.
    pub converged: bool,
    /// The objective before the first and after every iteration.
    pub objective: Vec<f64>,
    /// The parameters the MAP solver ([`crate::map`]) chose; `None` for other solvers.
    pub map: Option<crate::map::MapReport>,
}

fn check_common(iterations: usize, tolerance: f64, reg: &[(&'static str, f64)]) -> Result<()> {
    if iterations == 0 {
        return Err(Error::InvalidParameter {
            name: "iterations",
            value: 0.0,
            reason: "must be >= 1",
        });
    }
    if !(tolerance.is_finite() && tolerance >= 0.0) {
        return Err(Error::InvalidParameter {
            name: "tolerance",
            value: tolerance,
            reason: "must be finite and >= 0",
        });
    }
    for &(name, v) in reg {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::InvalidParameter {
                name,
                value: v,
                reason: "must be finite and >= 0",
            });
        }
    }
    Ok(())
}

pub(crate) fn check_x0(system: &System<'_>, x0: ArrayView2<'_, f32>) -> Result<()> {
    if x0.dim() != system.operator.hr_dim() {
        return Err(Error::SizeMismatch {
            what: "initial estimate vs HR grid",
            expected: system.operator.hr_dim(),
            got: x0.dim(),
        });
    }
    crate::frames::check_image(x0, "initial estimate", 0)
}

/// Minimises `L(x)` from the initial estimate `x0`; returns the estimate and a report.
pub fn least_squares(
    system: &System<'_>,
    x0: ArrayView2<'_, f32>,
    config: &LeastSquaresConfig,
) -> Result<(Image, SolveReport)> {
    check_common(
        config.iterations,
        config.tolerance,
        &[("tikhonov", config.tikhonov)],
    )?;
    check_x0(system, x0)?;
    let mu = config.tikhonov;
    let mut x = x0.to_owned();
    let mut e = system.residuals(x.view());
    let objective = |e: &[Image], x: &Image| {
        let data = 0.5 * system.weighted_sum(e, e, |a, _| (a as f64) * (a as f64));
        let reg = if mu > 0.0 {
            0.5 * mu * tikhonov_energy(x.view())
        } else {
            0.0
        };
        data + reg
    };
    let gradient = |e: &[Image], x: &Image| {
        let mut g = system.back_project(e, |v| v);
        if mu > 0.0 {
            axpy(&mut g, mu as f32, &tikhonov_normal(x.view()));
        }
        g
    };
    let mut report = SolveReport {
        objective: vec![objective(&e, &x)],
        ..Default::default()
    };
    let mut g = gradient(&e, &x);
    let mut gg = dot(&g, &g);
    let gg0 = gg;
    let mut p = g.mapv(|v| -v);
    for _ in 0..config.iterations {
        if gg <= config.tolerance * config.tolerance * gg0 || gg == 0.0 {
            report.converged = true;
            break;
        }
        let q = system.operator.forward_unchecked(p.view());
        let mut curvature = system.weighted_sum(&q, &q, |a, _| (a as f64) * (a as f64));
        if mu > 0.0 {
            curvature += mu * dot(&p, &tikhonov_normal(p.view()));
        }
        if !(curvature.is_finite() && curvature > 0.0) {
            report.converged = true;
            break;
        }
        let alpha = (-dot(&g, &p) / curvature) as f32;
        axpy(&mut x, alpha, &p);
        for (e, q) in e.iter_mut().zip(&q) {
            axpy(e, alpha, q);
        }
        g = gradient(&e, &x);
        let gg_new = dot(&g, &g);
        report.iterations += 1;
        report.objective.push(objective(&e, &x));
        match config.method {
            LeastSquaresMethod::SteepestDescent => p = g.mapv(|v| -v),
            LeastSquaresMethod::ConjugateGradient => {
                let beta = (gg_new / gg) as f32;
                Zip::from(&mut p).and(&g).for_each(|p, g| *p = beta * *p - g);
            }
        }
        gg = gg_new;
    }
    if gg <= config.tolerance * config.tolerance * gg0 {
        report.converged = true;
    }
    Ok((x, report))
}
