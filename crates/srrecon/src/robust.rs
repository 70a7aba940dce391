//! Robust reconstruction after Farsiu et al. (the thesis's ref \[34\]): an L1 data term,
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

use crate::descent::{Descent, Penalty, StepRule, Terms, minimise};
use crate::error::{Error, Result};
use crate::least_squares::{SolveReport, check_x0};
use crate::regularize::BtvConfig;
use crate::system::System;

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
    let terms = Terms {
        data: Penalty::Charbonnier(config.epsilon as f32),
        btv: config.btv,
        tikhonov: config.tikhonov,
    };
    let how = Descent {
        conjugate: config.method == RobustMethod::ConjugateGradient,
        iterations: config.iterations,
        tolerance: config.tolerance,
        step: StepRule::Exact(config.line_search_steps),
        reuse_step: true,
        reference: None,
    };
    let (x, _, report, _) = minimise(system, x0.to_owned(), &terms, &how, None);
    Ok((x, report))
}
