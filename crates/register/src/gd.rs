//! The GD baseline (thesis section 3.7, \[95\]): intensity minimisation by
//! inverse-compositional Gauss–Newton (Lucas–Kanade, Baker & Matthews 2004) on the
//! sum of squared differences, coarse to fine over an image pyramid.
//!
//! With template `T` = reference and image `I` = moving, each iteration solves
//!
//! ```text
//! Δp = (Σ SDᵀ SD)⁻¹ Σ SDᵀ (I(H x) - T(x)),     SD = ∇T · ∂W/∂p |_{p=0}
//! ```
//!
//! over the pixels whose warped position lies inside the moving image, and updates
//! `H ← H D(Δp)⁻¹` ([`crate::motion`]). Plain SSD assumes brightness constancy, so
//! (as the thesis reports) it is accurate under white noise and biased under
//! non-uniform illumination.

use imaging::geometry::{Model, Transform};
use imaging::warp::{Border, Interpolation, sample};
use ndarray::{ArrayView2, Axis};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::gradient::central_gradient;
use crate::lsq::NormalEquations;
use crate::motion::{Frame, MAX_DOF, apply_increment, jacobian};
use crate::pyramid::{Pyramid, from_level, to_level};

/// Parameters of the GD baseline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GdConfig {
    /// Most pyramid levels (default 5; 1 = single scale).
    pub max_levels: usize,
    /// Smallest side of the coarsest level, pixels (default 32).
    pub min_level_side: usize,
    /// Iteration limit per level (default 60).
    pub max_iterations: usize,
    /// Convergence: the update moves no image corner by more than this, in pixels of
    /// the level being solved (default 1e-3).
    pub tolerance: f64,
    /// Smallest fraction of reference pixels that must map inside the moving image
    /// (default 0.2).
    pub min_overlap: f64,
}

impl Default for GdConfig {
    fn default() -> Self {
        Self {
            max_levels: 5,
            min_level_side: 32,
            max_iterations: 60,
            tolerance: 1e-3,
            min_overlap: 0.2,
        }
    }
}

impl GdConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        check_iterative(
            "gd",
            self.max_levels,
            self.min_level_side,
            self.max_iterations,
            self.tolerance,
            self.min_overlap,
        )
    }
}

/// Shared checks of pyramid/iteration parameters.
pub(crate) fn check_iterative(
    _method: &'static str,
    max_levels: usize,
    min_level_side: usize,
    max_iterations: usize,
    tolerance: f64,
    min_overlap: f64,
) -> Result<()> {
    if max_levels == 0 {
        return Err(Error::InvalidParameter {
            name: "max_levels",
            value: 0.0,
            reason: "must be >= 1",
        });
    }
    if min_level_side < 8 {
        return Err(Error::InvalidParameter {
            name: "min_level_side",
            value: min_level_side as f64,
            reason: "must be >= 8 pixels",
        });
    }
    if max_iterations == 0 {
        return Err(Error::InvalidParameter {
            name: "max_iterations",
            value: 0.0,
            reason: "must be >= 1",
        });
    }
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return Err(Error::InvalidParameter {
            name: "tolerance",
            value: tolerance,
            reason: "must be finite and > 0 (pixels)",
        });
    }
    if !(min_overlap.is_finite() && min_overlap > 0.0 && min_overlap <= 1.0) {
        return Err(Error::InvalidParameter {
            name: "min_overlap",
            value: min_overlap,
            reason: "must be in (0, 1]",
        });
    }
    Ok(())
}

/// Result of one level's iteration.
struct LevelOutcome {
    h: Transform,
    iterations: usize,
    converged: bool,
    rms: f64,
    pixels: usize,
    last_update: f64,
}

fn solve_level(
    t: ArrayView2<'_, f32>,
    img: ArrayView2<'_, f32>,
    h0: Transform,
    model: Model,
    cfg: &GdConfig,
) -> Result<LevelOutcome> {
    let dim = t.dim();
    let (rows, cols) = dim;
    let frame = Frame::of_dim(dim);
    let (gx, gy) = central_gradient(t);
    let n = model.dof();
    let (xmax, ymax) = ((img.dim().1 - 1) as f64, (img.dim().0 - 1) as f64);
    let mut h = h0;
    let mut out = LevelOutcome {
        h,
        iterations: 0,
        converged: false,
        rms: f64::INFINITY,
        pixels: 0,
        last_update: f64::INFINITY,
    };
    for it in 0..cfg.max_iterations {
        let ne = t
            .axis_iter(Axis(0))
            .into_par_iter()
            .enumerate()
            .filter(|(y, _)| *y > 0 && *y + 1 < rows)
            .map(|(y, trow)| {
                let mut ne = NormalEquations::new(n);
                for x in 1..cols.saturating_sub(1) {
                    let Some((u, v)) = h.try_apply(x as f64, y as f64) else {
                        continue;
                    };
                    if !(0.0..=xmax).contains(&u) || !(0.0..=ymax).contains(&v) {
                        continue;
                    }
                    let iw = sample(&img, u, v, Interpolation::Bicubic, Border::Replicate);
                    let e = (iw - trow[x]) as f64;
                    let (xn, yn) = frame.to_norm(x as f64, y as f64);
                    let (jx, jy) = jacobian(model, xn, yn);
                    let (dx, dy) = (gx[[y, x]] as f64 * frame.s, gy[[y, x]] as f64 * frame.s);
                    let mut sd = [0.0; MAX_DOF];
                    for k in 0..n {
                        sd[k] = dx * jx[k] + dy * jy[k];
                    }
                    ne.add(&sd, e, 1.0);
                }
                ne
            })
            .reduce(|| NormalEquations::new(n), |a, b| a.merge(&b));
        let interior = (rows.saturating_sub(2) * cols.saturating_sub(2)).max(1);
        if (ne.rows as f64) < cfg.min_overlap * interior as f64 {
            return Err(Error::NotConverged {
                method: "gd",
                detail: format!(
                    "only {} of {} pixels overlap after {} iterations",
                    ne.rows, interior, it
                ),
            });
        }
        let p = ne.solve()?;
        let (next, size) = apply_increment(&h, model, &p, &frame, dim)?;
        h = next;
        out = LevelOutcome {
            h,
            iterations: it + 1,
            converged: size < cfg.tolerance,
            rms: (ne.btb / ne.weight.max(f64::MIN_POSITIVE)).sqrt(),
            pixels: ne.rows,
            last_update: size,
        };
        if out.converged {
            break;
        }
    }
    Ok(out)
}

/// GD registration of `moving` to `reference` (validated; the sizes may differ).
pub fn register_gd(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    model: Model,
    initial: Option<Transform>,
    cfg: &GdConfig,
    allow_unconverged: bool,
) -> Result<crate::Registration> {
    cfg.validate()?;
    let pr = Pyramid::build(reference, cfg.max_levels, cfg.min_level_side);
    let pm = Pyramid::build(moving, cfg.max_levels, cfg.min_level_side);
    let top = pr.len().min(pm.len()) - 1;
    let mut h = crate::motion::project_to_model(&initial.unwrap_or_default(), model)?;
    let mut iterations = 0;
    let mut last = None;
    for level in (0..=top).rev() {
        let hl = to_level(&h, level)?.generalised_to(model);
        let o = solve_level(pr.levels[level].view(), pm.levels[level].view(), hl, model, cfg)?;
        iterations += o.iterations;
        h = from_level(&o.h, level)?.generalised_to(model);
        last = Some(o);
    }
    let Some(o) = last else {
        return Err(Error::Singular("empty pyramid"));
    };
    if !o.converged && !allow_unconverged {
        return Err(Error::NotConverged {
            method: "gd",
            detail: format!(
                "{} iterations at full resolution, last update {:.2e} px > tolerance {:.1e}",
                o.iterations, o.last_update, cfg.tolerance
            ),
        });
    }
    Ok(crate::Registration {
        transform: h,
        iterations,
        converged: o.converged,
        residual: o.rms,
        pixels_used: o.pixels,
    })
}
