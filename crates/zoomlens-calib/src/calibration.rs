//! Calibration of one zoom lens from checkerboard captures (thesis section 4.4).
//!
//! The captures come in focus sweeps: at each distance `d` of the board and each zoom
//! motor position `z`, several captures at different focus motor positions `t`.
//! [`calibrate`]
//!
//! 1. finds each sweep's in-focus position `F(z, d)` ([`crate::focus::best_focus`]);
//! 2. takes each sweep's sharpest capture and measures its magnification relative to
//!    the smallest zoom at that distance, `M(d, z)`: the thesis registers every capture
//!    to the base image; here consecutive zoom positions are registered
//!    ([`crate::scale::relative_scale`]) and the transforms composed, so each
//!    registration sees a small scale change and the whole field of view (a capture at
//!    4x overlaps a quarter of the base image's width);
//! 3. fits both profiles with polynomial surfaces ([`crate::polynomial::Surface`]):
//!    `ln M(d, z)` and `F(z, d)`, each in zoom and reciprocal distance.
//!
//! The result answers the questions of the right-zoom setting ([`crate::plan`]): the
//! distance from a focus position, the zoom for a magnification, the focus for a zoom.

use std::collections::BTreeMap;

use imaging::Image;
use imaging::geometry::Transform;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::focus::{FocusConfig, best_focus, focus_measure};
use crate::polynomial::{Surface, invert};
use crate::scale::{ScaleConfig, axis_scale, relative_scale};

/// One capture of the calibration board.
#[derive(Debug, Clone)]
pub struct Capture {
    /// Distance of the board from the lens, metres.
    pub distance_m: f64,
    /// Zoom motor position (motor units).
    pub zoom: f64,
    /// Focus motor position (motor units).
    pub focus: f64,
    /// The capture, grey 0..255. All captures of a calibration have one size.
    pub image: Image,
}

/// Parameters of [`calibrate`].
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationConfig {
    /// In-focus position of a sweep.
    pub focus: FocusConfig,
    /// Registration of consecutive zoom positions.
    pub scale: ScaleConfig,
    /// Polynomial degree of both profiles in zoom (default 4; lowered to the number of
    /// zoom positions − 1).
    pub zoom_degree: usize,
    /// Polynomial degree of both profiles in reciprocal distance (default 2; lowered
    /// to the number of distances − 1).
    pub distance_degree: usize,
    /// Correct focus breathing (default `true`): the magnification changes with the
    /// focus position, so the sharpest capture of a sweep is not at the in-focus
    /// magnification, and the focus measure, which counts edges, drifts with it. One
    /// extra registration per sweep measures the drift.
    pub breathing_correction: bool,
    /// Register consecutive zoom positions and compose (default `true`); `false`
    /// registers every zoom position directly to the base capture, as the thesis does
    /// (then `scale.max_log_scale` must cover the whole zoom range).
    pub chained: bool,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            focus: FocusConfig::default(),
            scale: ScaleConfig::default(),
            zoom_degree: 4,
            distance_degree: 2,
            breathing_correction: true,
            chained: true,
        }
    }
}

/// One (distance, zoom) sweep of a calibration, measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Board distance, metres.
    pub distance_m: f64,
    /// Zoom motor position.
    pub zoom: f64,
    /// In-focus focus motor position, interpolated from the sweep.
    pub focus: f64,
    /// Focus motor position of the sweep's sharpest capture (the one registered).
    pub sharpest_focus: f64,
    /// Magnification relative to the smallest zoom at this distance (1 there).
    pub magnification: f64,
    /// `H` with `x = H x_base` from the base capture (smallest zoom, this distance)
    /// to this one's sharpest capture.
    pub transform: Transform,
    /// Residual of the registration to the previous zoom position (0 for the base).
    pub residual: f64,
    /// Focus breathing: relative magnification change per focus motor step, measured
    /// between the sharpest capture's two sweep neighbours (0 when not corrected).
    pub breathing: f64,
    /// Whether the registrations behind this sample met their tolerance.
    pub converged: bool,
}

/// A calibrated zoom lens: the measured samples and the fitted profiles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LensCalibration {
    /// The measured sweeps, ordered by distance then zoom.
    pub samples: Vec<Sample>,
    /// `ln M(d, z)`: log magnification relative to the smallest zoom.
    pub log_magnification: Surface,
    /// `F(z, d)`: in-focus focus motor position.
    pub focus: Surface,
    /// Capture size `(rows, cols)`.
    pub dim: (usize, usize),
}

/// Relative margin of the calibrated ranges within which the profiles are used
/// (extrapolation by polynomials is unreliable much beyond the data).
const RANGE_MARGIN: f64 = 0.05;

impl LensCalibration {
    /// Zoom positions `(min, max)` covered.
    pub fn zoom_range(&self) -> (f64, f64) {
        self.log_magnification.zoom_range
    }

    /// Distances (metres) `(nearest, farthest)` covered.
    pub fn distance_range(&self) -> (f64, f64) {
        let (lo, hi) = self.log_magnification.inv_distance_range;
        (1.0 / hi, 1.0 / lo)
    }

    fn check(&self, zoom: f64, distance_m: f64) -> Result<()> {
        crate::error::finite("zoom", zoom)?;
        crate::error::positive("distance_m", distance_m)?;
        if self.log_magnification.covers(zoom, distance_m, RANGE_MARGIN) {
            Ok(())
        } else {
            let (z0, z1) = self.zoom_range();
            let (d0, d1) = self.distance_range();
            Err(Error::OutOfRange(format!(
                "zoom {zoom}, distance {distance_m} m: the calibration covers zoom {z0}..{z1}, distance {d0:.3}..{d1:.3} m"
            )))
        }
    }

    /// `M(d, z)`: magnification at zoom `zoom` relative to the smallest calibrated zoom,
    /// for a board at `distance_m`.
    pub fn magnification(&self, distance_m: f64, zoom: f64) -> Result<f64> {
        self.check(zoom, distance_m)?;
        Ok(self.log_magnification.eval(zoom, distance_m).exp())
    }

    /// `F(z, d)`: the in-focus focus motor position.
    pub fn focus_position(&self, zoom: f64, distance_m: f64) -> Result<f64> {
        self.check(zoom, distance_m)?;
        Ok(self.focus.eval(zoom, distance_m))
    }

    /// `d = F_z⁻¹(t)`: the distance (metres) in focus at zoom `zoom` and focus `focus`.
    pub fn distance_from_focus(&self, zoom: f64, focus: f64) -> Result<f64> {
        crate::error::finite("focus", focus)?;
        let (d0, d1) = self.distance_range();
        self.check(zoom, d0)?;
        let (w0, w1) = (1.0 / d1, 1.0 / d0);
        let pad = RANGE_MARGIN * (w1 - w0);
        let w = invert(
            |w| self.focus.eval(zoom, 1.0 / w),
            focus,
            (w0 - pad).max(f64::MIN_POSITIVE),
            w1 + pad,
            "focus position",
        )?;
        Ok(1.0 / w)
    }

    /// `z = M_d⁻¹(m)`: the zoom giving magnification `magnification` (relative to the
    /// smallest zoom) at `distance_m`.
    pub fn zoom_for_magnification(&self, distance_m: f64, magnification: f64) -> Result<f64> {
        crate::error::positive("magnification", magnification)?;
        let (z0, z1) = self.zoom_range();
        self.check(z0, distance_m)?;
        invert(
            |z| self.log_magnification.eval(z, distance_m),
            magnification.ln(),
            z0,
            z1,
            "log magnification",
        )
    }
}

/// Key of a sweep: exact distance and zoom values as given.
type SweepKey = (u64, u64);

/// A distance's sweeps: `(zoom, capture indices)`, ordered by zoom.
type DistanceSweeps = Vec<(f64, Vec<usize>)>;

fn key(distance_m: f64, zoom: f64) -> SweepKey {
    (distance_m.to_bits(), zoom.to_bits())
}

/// Calibrates one lens from its captures (see the module doc).
///
/// Errors: no captures, mixed sizes, non-finite parameters, fewer than two zoom
/// positions at some distance, a sweep with fewer than three captures or whose
/// sharpest capture is at an end, a failed registration.
pub fn calibrate(captures: &[Capture], cfg: &CalibrationConfig) -> Result<LensCalibration> {
    let first = captures.first().ok_or(Error::Empty { what: "captures" })?;
    let dim = first.image.dim();
    for c in captures {
        crate::error::positive("capture distance_m", c.distance_m)?;
        crate::error::finite("capture zoom", c.zoom)?;
        crate::error::finite("capture focus", c.focus)?;
        if c.image.dim() != dim {
            return Err(Error::SizeMismatch {
                what: "captures",
                expected: dim,
                got: c.image.dim(),
            });
        }
    }
    let measures: Vec<f64> = captures
        .par_iter()
        .map(|c| focus_measure(c.image.view()))
        .collect::<Result<_>>()?;
    // sweeps grouped by distance, each distance's sweeps by zoom (ordered)
    let mut sweeps: BTreeMap<SweepKey, Vec<usize>> = BTreeMap::new();
    for (k, c) in captures.iter().enumerate() {
        sweeps.entry(key(c.distance_m, c.zoom)).or_default().push(k);
    }
    let mut by_distance: BTreeMap<u64, DistanceSweeps> = BTreeMap::new();
    for ((d, z), idx) in sweeps {
        by_distance.entry(d).or_default().push((f64::from_bits(z), idx));
    }
    let per_distance: Vec<(f64, DistanceSweeps)> = by_distance
        .into_iter()
        .map(|(d, mut v)| {
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            (f64::from_bits(d), v)
        })
        .collect();
    let samples: Vec<Vec<Sample>> = per_distance
        .par_iter()
        .map(|(d, zooms)| calibrate_distance(*d, zooms, captures, &measures, cfg))
        .collect::<Result<_>>()?;
    let mut samples: Vec<Sample> = samples.into_iter().flatten().collect();
    samples.sort_by(|a, b| {
        a.distance_m
            .total_cmp(&b.distance_m)
            .then(a.zoom.total_cmp(&b.zoom))
    });
    let z: Vec<f64> = samples.iter().map(|s| s.zoom).collect();
    let d: Vec<f64> = samples.iter().map(|s| s.distance_m).collect();
    let log_m: Vec<f64> = samples.iter().map(|s| s.magnification.ln()).collect();
    let t: Vec<f64> = samples.iter().map(|s| s.focus).collect();
    Ok(LensCalibration {
        log_magnification: Surface::fit(&z, &d, &log_m, cfg.zoom_degree, cfg.distance_degree)?,
        focus: Surface::fit(&z, &d, &t, cfg.zoom_degree, cfg.distance_degree)?,
        samples,
        dim,
    })
}

/// The sweeps of one distance: in-focus positions and the chained magnifications.
fn calibrate_distance(
    distance_m: f64,
    zooms: &[(f64, Vec<usize>)],
    captures: &[Capture],
    measures: &[f64],
    cfg: &CalibrationConfig,
) -> Result<Vec<Sample>> {
    if zooms.len() < 2 {
        return Err(Error::Insufficient(format!(
            "distance {distance_m} m has captures at one zoom position only (2 at least)"
        )));
    }
    let mut out = Vec::with_capacity(zooms.len());
    let mut previous: Option<(usize, Transform)> = None;
    let mut base: Option<usize> = None;
    let mut base_correction = 1.0;
    for (zoom, idx) in zooms {
        let context = |e: Error| match e {
            Error::Insufficient(m) => {
                Error::Insufficient(format!("distance {distance_m} m, zoom {zoom}: {m}"))
            }
            other => other,
        };
        let mut sweep: Vec<(f64, usize)> = idx.iter().map(|&k| (captures[k].focus, k)).collect();
        sweep.sort_by(|a, b| a.0.total_cmp(&b.0));
        let peak = (0..sweep.len())
            .max_by(|&a, &b| measures[sweep[a].1].total_cmp(&measures[sweep[b].1]))
            .ok_or(Error::Empty { what: "focus sweep" })?;
        let sharpest = sweep[peak].1;
        let mut converged = true;
        let breathing = if cfg.breathing_correction && peak > 0 && peak + 1 < sweep.len() {
            let (lo, hi) = (sweep[peak - 1], sweep[peak + 1]);
            let step = relative_scale(
                captures[lo.1].image.view(),
                captures[hi.1].image.view(),
                &cfg.scale,
            )?;
            converged &= step.converged;
            step.scale.ln() / (hi.0 - lo.0)
        } else {
            0.0
        };
        // the board's edge density falls as 1/m: undo the breathing before the fit
        let t_sharpest = captures[sharpest].focus;
        let focus_sweep: Vec<(f64, f64)> = sweep
            .iter()
            .map(|&(t, k)| (t, measures[k] * (breathing * (t - t_sharpest)).exp()))
            .collect();
        let focus = best_focus(&focus_sweep, &cfg.focus).map_err(context)?;
        let (transform, residual) = match (previous, base) {
            (Some((prev, to_prev)), Some(b)) => {
                // chained: from the previous zoom position, composed; else from the base
                let (from, then) = if cfg.chained {
                    (prev, to_prev)
                } else {
                    (b, Transform::identity())
                };
                let step = relative_scale(
                    captures[from].image.view(),
                    captures[sharpest].image.view(),
                    &cfg.scale,
                )?;
                converged &= step.converged;
                (step.transform.compose(&then), step.residual)
            }
            _ => (Transform::identity(), 0.0),
        };
        // magnification at the in-focus position rather than at the sharpest capture's
        let correction = (breathing * (focus - t_sharpest)).exp();
        if previous.is_none() {
            base_correction = correction;
            base = Some(sharpest);
        }
        out.push(Sample {
            distance_m,
            zoom: *zoom,
            focus,
            sharpest_focus: t_sharpest,
            magnification: axis_scale(&transform) * correction / base_correction,
            breathing,
            converged,
            transform,
            residual,
        });
        previous = Some((sharpest, transform));
    }
    Ok(out)
}
