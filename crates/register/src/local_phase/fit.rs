//! The robust (IRLS) least-squares fit of the model increment to the local shifts.

use imaging::geometry::Model;
use rayon::prelude::*;

use crate::error::Result;
use crate::lsq::{BlockAccumulator, NormalEquations};
use crate::motion::{Frame, MAX_DOF};

use super::observe::Obs;
use super::{PhaseConfig, Robust};

/// Robust multipliers from standardised residuals `u` and the robust scale.
#[inline]
fn robust_weight(kind: Robust, u: f64) -> f64 {
    // Tuning constants for 95 % efficiency under Gaussian residuals.
    const HUBER_K: f64 = 1.345;
    const TUKEY_C: f64 = 4.685;
    match kind {
        Robust::None => 1.0,
        Robust::Huber => {
            let a = u.abs();
            if a <= HUBER_K { 1.0 } else { HUBER_K / a }
        }
        Robust::Tukey => {
            let t = u / TUKEY_C;
            if t.abs() >= 1.0 {
                0.0
            } else {
                (1.0 - t * t).powi(2)
            }
        }
    }
}

/// Weighted (and robustly reweighted) fit of the increment to the constraints.
/// Returns the parameters, the weighted RMS residual (pixels) and the count used.
///
/// IRLS, warm-started: the first fit is already weighted by the robust multipliers
/// of the residuals of the current estimate (`p = 0`, i.e. the local shifts `b`
/// themselves), each further fit by those of the previous fit; there are
/// [`PhaseConfig::irls_sweeps`] fits in all ([`Robust::None`]: one plain fit).
/// Residuals are standardised, `u = e sqrt(w)`, and scaled by their MAD (so the
/// scale of the weights cancels). `std_resid` holds `u` between fits; `scratch` is
/// for the median selection.
pub(super) fn fit_increment(
    obs: &[Obs],
    model: Model,
    frame: &Frame,
    cfg: &PhaseConfig,
    std_resid: &mut Vec<f32>,
    scratch: &mut Vec<f32>,
) -> Result<(Vec<f64>, f64, usize)> {
    let n = model.dof();
    let robust = cfg.robust != Robust::None;
    let fits = if robust { cfg.irls_sweeps.max(1) } else { 1 };
    let resid = |o: &Obs, p: &[f32; MAX_DOF]| -> f32 {
        let mut e = o.b;
        for (r, v) in o.row.iter().zip(p) {
            e -= r * v;
        }
        e
    };
    // Observations per parallel work unit.
    const CHUNK: usize = 4096;
    // Consistency factor of the MAD for Gaussian residuals.
    const MAD_TO_SIGMA: f64 = 1.4826;
    // The MAD is taken over at most this many residuals (evenly spaced): plenty for a
    // scale estimate, and the selection stays cheap on large images.
    const MAD_SAMPLES: usize = 16_384;
    let mad_step = obs.len().div_ceil(MAD_SAMPLES).max(1);
    // standardised residuals of `p`, and their robust scale
    let mut standardise = |p: &[f32; MAX_DOF], u: &mut Vec<f32>| -> f64 {
        u.clear();
        u.par_extend(obs.par_iter().map(|o| resid(o, p) * o.w.sqrt()));
        scratch.clear();
        scratch.extend(u.iter().step_by(mad_step).map(|v| v.abs()));
        let mid = scratch.len() / 2;
        let mad = if scratch.is_empty() {
            0.0
        } else {
            *scratch.select_nth_unstable_by(mid, f32::total_cmp).1 as f64
        };
        (MAD_TO_SIGMA * mad).max(1e-12)
    };
    let mut p32 = [0.0f32; MAX_DOF];
    let mut scale = if robust {
        Some(standardise(&p32, std_resid))
    } else {
        std_resid.clear();
        std_resid.resize(obs.len(), 0.0);
        None
    };
    let mult = |u: f32, scale: Option<f64>| -> f32 {
        match scale {
            None => 1.0,
            Some(sc) => robust_weight(cfg.robust, u as f64 / sc) as f32,
        }
    };
    let mut p = vec![0.0; n];
    let mut ne = NormalEquations::new(n);
    for fit in 0..fits {
        if fit > 0 {
            scale = Some(standardise(&p32, std_resid));
        }
        ne = obs
            .par_chunks(CHUNK)
            .zip(std_resid.par_chunks(CHUNK))
            .map(|(oc, uc)| {
                let mut acc = BlockAccumulator::new(n);
                acc.add_all(oc.iter().zip(uc).filter_map(|(o, &u)| {
                    let m = mult(u, scale);
                    (m > 0.0).then_some((&o.row, o.b, o.w * m))
                }));
                acc.finish()
            })
            .reduce(|| NormalEquations::new(n), |a, b| a.merge(&b));
        p = ne.solve()?;
        for (d, v) in p32.iter_mut().zip(&p) {
            *d = *v as f32;
        }
    }
    // weighted RMS residual in pixels with the final weights, from the sums
    let rms = (ne.residual_sum_of_squares(&p) / ne.weight.max(f64::MIN_POSITIVE)).sqrt();
    Ok((p, frame.s * rms, ne.rows))
}
