//! One pyramid level: stages of frequencies iterated to convergence.

use imaging::geometry::{Model, Transform};
use imaging::image::Image;
use imaging::warp::{Border, Interpolation, WarpOptions, warp_into};
use ndarray::{Array2, ArrayView2};
use num_complex::Complex32;

use crate::error::{Error, Result};
use crate::motion::{Frame, apply_increment};

use super::PhaseConfig;
use super::fit::fit_increment;
use super::observe::{ObserveScratch, observe, prepare_stage};

/// An update larger than this fraction of the previous one halves the step.
const NON_CONTRACTION: f64 = 0.8;
/// Smallest step damping.
const MIN_DAMPING: f64 = 0.125;
/// Consecutive updates below [`PhaseConfig::stall_tolerance`] that count as
/// converged at the noise floor.
const STALL_WINDOW: usize = 4;

/// Outcome of one pyramid level.
pub(super) struct LevelOutcome {
    pub(super) h: Transform,
    pub(super) iterations: usize,
    pub(super) converged: bool,
    pub(super) residual: f64,
    pub(super) used: usize,
    pub(super) last_update: f64,
}

#[allow(clippy::too_many_arguments)]
pub(super) fn solve_level(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    h0: Transform,
    model: Model,
    first_stage: usize,
    tolerance: f64,
    max_iterations: usize,
    cfg: &PhaseConfig,
) -> Result<LevelOutcome> {
    let dim = reference.dim();
    let frame = Frame::of_dim(dim);
    let opts = WarpOptions {
        interpolation: Interpolation::Bicubic,
        border: Border::Replicate,
        mask: false,
    };
    let mut h = h0;
    let mut warped = Image::zeros(dim);
    let mut obs = Vec::new();
    let mut mult = Vec::new();
    let mut scratch = Vec::new();
    let mut observe_scratch = ObserveScratch::default();
    let mut out = LevelOutcome {
        h,
        iterations: 0,
        converged: false,
        residual: f64::INFINITY,
        used: 0,
        last_update: f64::INFINITY,
    };
    let n_stages = cfg.stages.len();
    let mut it = 0;
    for (si, freqs) in cfg.stages.iter().enumerate().skip(first_stage.min(n_stages - 1)) {
        let last_stage = si + 1 == n_stages;
        let st = prepare_stage(reference, freqs, cfg)?;
        observe_scratch.new_stage();
        // the warped responses on the grid rows only (row i = image row i * stride)
        let buf_dim = (dim.0.div_ceil(st.grid.stride), dim.1);
        let mut buf: Vec<Array2<Complex32>> = (0..st.info.len()).map(|_| Array2::zeros(buf_dim)).collect();
        let stage_tol = if last_stage {
            tolerance
        } else {
            cfg.stage_tolerance.max(tolerance)
        };
        let mut damping = 1.0;
        let mut prev_size = f64::INFINITY;
        let mut recent = [f64::INFINITY; STALL_WINDOW];
        while it < max_iterations {
            it += 1;
            warp_into(moving, &h, &mut warped, &opts)?;
            // only the grid rows are read (grid rows are multiples of the stride)
            st.bank
                .filter_rows_into(warped.view(), st.grid.stride, &mut buf)?;
            observe(
                &st,
                &buf,
                &h,
                moving.dim(),
                &frame,
                model,
                cfg,
                &mut observe_scratch,
                &mut obs,
            );
            let points = (dim.0 * dim.1) as f64 / (st.grid.stride * st.grid.stride) as f64;
            let min_used = (cfg.min_used_fraction * points).max(model.dof() as f64 * 4.0);
            if (obs.len() as f64) < min_used {
                return Err(Error::TooLittleTexture {
                    which: "overlap",
                    detail: format!(
                        "only {} usable local-phase measurements at {}x{} (need {:.0}); \
                         the images lack texture at frequencies {:?} or do not overlap",
                        obs.len(),
                        dim.1,
                        dim.0,
                        min_used,
                        freqs
                    ),
                });
            }
            let (p, resid, used) = fit_increment(&obs, model, &frame, cfg, &mut mult, &mut scratch)?;
            let p: Vec<f64> = p.iter().map(|v| v * damping).collect();
            let (next, size) = apply_increment(&h, model, &p, &frame, dim)?;
            h = next;
            // a step that does not contract the previous one signals overshoot
            // (oscillation between alternatives): damp the following steps
            if size > NON_CONTRACTION * prev_size {
                damping = (damping * 0.5).max(MIN_DAMPING);
            }
            prev_size = size;
            recent.rotate_right(1);
            recent[0] = size;
            let stalled = last_stage && it >= STALL_WINDOW && recent.iter().all(|&u| u < cfg.stall_tolerance);
            out = LevelOutcome {
                h,
                iterations: it,
                converged: last_stage && (size < tolerance || stalled),
                residual: resid,
                used,
                last_update: size,
            };
            if size < stage_tol || stalled {
                break;
            }
        }
        if it >= max_iterations && !out.converged {
            break;
        }
    }
    Ok(out)
}
