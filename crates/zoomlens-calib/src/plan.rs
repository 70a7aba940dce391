//! Setting the right zoom (thesis section 4.4) with one or several calibrated lenses.
//!
//! With the first image taken at zoom and focus motor positions `(z_i, t_i)` and a
//! required magnification `m` (relative to that image), the thesis sets
//!
//! ```text
//! d   = F_{z_i}⁻¹(t_i)           the board distance, from the focus profile
//! z_f = M_d⁻¹(m M(d, z_i))       the zoom, from the magnification profile
//! t_f = F(z_f, d)                the focus at the new zoom
//! ```
//!
//! When one lens cannot reach `m`, the *coupling table* (Table 4.1: the magnification
//! of the next lens at its smallest zoom relative to this lens's, per distance) carries
//! the request to the next lens. [`ZoomSystem`] holds the lenses in order of focal
//! length and their couplings; [`ZoomSystem::plan`] picks the current lens when it can
//! reach `m`, else the lowest lens that can.

use imaging::Image;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::calibration::{CalibrationConfig, Capture, LensCalibration, Sample, calibrate};
use crate::error::{Error, Result};
use crate::focus::focus_measure;
use crate::scale::{ScaleConfig, relative_scale};

/// Zoom and focus motor positions of a lens.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LensSetting {
    /// Zoom motor position.
    pub zoom: f64,
    /// Focus motor position.
    pub focus: f64,
}

/// The magnification of one lens's smallest zoom relative to the previous lens's, per
/// distance (Table 4.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Coupling {
    /// Board distances, metres, increasing.
    pub distances_m: Vec<f64>,
    /// Relative magnification at each distance.
    pub magnification: Vec<f64>,
}

impl Coupling {
    /// Builds a table from `(distance, magnification)` pairs (any order).
    ///
    /// Errors: no pairs, non-positive or non-finite values, a repeated distance.
    pub fn new(mut pairs: Vec<(f64, f64)>) -> Result<Self> {
        if pairs.is_empty() {
            return Err(Error::Empty {
                what: "coupling table",
            });
        }
        for &(d, m) in &pairs {
            crate::error::positive("coupling distance", d)?;
            crate::error::positive("coupling magnification", m)?;
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        if pairs.windows(2).any(|w| w[0].0 == w[1].0) {
            return Err(Error::Insufficient(
                "repeated distance in a coupling table".into(),
            ));
        }
        Ok(Self {
            distances_m: pairs.iter().map(|p| p.0).collect(),
            magnification: pairs.iter().map(|p| p.1).collect(),
        })
    }

    /// Measures the table from the two lenses' base captures (smallest zoom, in focus)
    /// of the same board at the same distances: `(distance, wide capture, tele
    /// capture)`.
    pub fn measure(pairs: &[(f64, Image, Image)], cfg: &ScaleConfig) -> Result<Self> {
        let measured: Vec<(f64, f64)> = pairs
            .par_iter()
            .map(|(d, wide, tele)| Ok((*d, relative_scale(wide.view(), tele.view(), cfg)?.scale)))
            .collect::<Result<_>>()?;
        Self::new(measured)
    }

    /// The relative magnification at `distance_m`: linear in `1/d` between the
    /// table's distances, constant beyond its ends.
    pub fn at(&self, distance_m: f64) -> Result<f64> {
        crate::error::positive("distance_m", distance_m)?;
        let (d, m) = (&self.distances_m, &self.magnification);
        let n = d.len().min(m.len());
        if n == 0 {
            return Err(Error::Empty {
                what: "coupling table",
            });
        }
        if distance_m <= d[0] {
            return Ok(m[0]);
        }
        if distance_m >= d[n - 1] {
            return Ok(m[n - 1]);
        }
        let k = d[..n].partition_point(|&v| v <= distance_m).clamp(1, n - 1);
        let (w0, w1, w) = (1.0 / d[k - 1], 1.0 / d[k], 1.0 / distance_m);
        let a = (w - w0) / (w1 - w0);
        Ok(m[k - 1] + a * (m[k] - m[k - 1]))
    }
}

/// Calibrated lenses, from the widest, and the couplings between neighbours
/// (`couplings[k]`: lens `k + 1` relative to lens `k`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZoomSystem {
    /// Lens calibrations.
    pub lenses: Vec<LensCalibration>,
    /// One fewer than the lenses.
    pub couplings: Vec<Coupling>,
}

/// The planned setting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ZoomPlan {
    /// Board distance estimated from the current focus, metres.
    pub distance_m: f64,
    /// Lens to use (index into [`ZoomSystem::lenses`]).
    pub lens: usize,
    /// Its zoom and focus motor positions.
    pub setting: LensSetting,
    /// Magnification relative to the current image the calibration predicts for the
    /// plan (equal to the request up to the profiles' inversion).
    pub magnification: f64,
}

impl ZoomSystem {
    /// One lens, no couplings.
    pub fn single(lens: LensCalibration) -> Self {
        Self {
            lenses: vec![lens],
            couplings: Vec::new(),
        }
    }

    /// Checks that there is one coupling between each pair of neighbouring lenses.
    pub fn validate(&self) -> Result<()> {
        if self.lenses.is_empty() {
            return Err(Error::Empty {
                what: "zoom system lenses",
            });
        }
        if self.couplings.len() + 1 != self.lenses.len() {
            return Err(Error::Insufficient(format!(
                "{} lenses need {} coupling tables, got {}",
                self.lenses.len(),
                self.lenses.len() - 1,
                self.couplings.len()
            )));
        }
        Ok(())
    }

    /// Magnification of lens `lens`'s smallest zoom relative to lens 0's at `d`.
    fn base_gain(&self, lens: usize, distance_m: f64) -> Result<f64> {
        self.couplings[..lens]
            .iter()
            .try_fold(1.0, |g, c| Ok(g * c.at(distance_m)?))
    }

    /// Plans the zoom for a magnification `magnification` relative to the image taken
    /// with lens `lens` at `current` (see the module doc).
    ///
    /// Errors: an unknown lens, a current setting outside its calibration, or a
    /// magnification no lens reaches (the message names the reachable range).
    pub fn plan(&self, lens: usize, current: LensSetting, magnification: f64) -> Result<ZoomPlan> {
        self.validate()?;
        crate::error::positive("magnification", magnification)?;
        let cal = self.lenses.get(lens).ok_or_else(|| {
            Error::OutOfRange(format!(
                "lens {lens}: the system has {} lenses",
                self.lenses.len()
            ))
        })?;
        let distance_m = cal.distance_from_focus(current.zoom, current.focus)?;
        // the request relative to lens 0's smallest zoom
        let wanted = magnification
            * cal.magnification(distance_m, current.zoom)?
            * self.base_gain(lens, distance_m)?;
        let order = std::iter::once(lens).chain((0..self.lenses.len()).filter(|&k| k != lens));
        let (mut lo_all, mut hi_all) = (f64::INFINITY, 0.0f64);
        for k in order {
            let l = &self.lenses[k];
            let gain = self.base_gain(k, distance_m)?;
            let (z0, z1) = l.zoom_range();
            let (lo, hi) = (
                gain * l.magnification(distance_m, z0)?,
                gain * l.magnification(distance_m, z1)?,
            );
            lo_all = lo_all.min(lo);
            hi_all = hi_all.max(hi);
            if wanted >= lo && wanted <= hi {
                let zoom = l.zoom_for_magnification(distance_m, wanted / gain)?;
                let focus = l.focus_position(zoom, distance_m)?;
                let reached = gain * l.magnification(distance_m, zoom)?;
                return Ok(ZoomPlan {
                    distance_m,
                    lens: k,
                    setting: LensSetting { zoom, focus },
                    magnification: magnification * reached / wanted,
                });
            }
        }
        let base = wanted / magnification;
        Err(Error::OutOfRange(format!(
            "magnification {magnification} at {distance_m:.3} m: the lenses reach {:.3}..{:.3} relative to the current image",
            lo_all / base,
            hi_all / base
        )))
    }
}

/// Calibrates several lenses (their captures in order of focal length, widest first)
/// and measures the coupling between neighbours from each lens's sharpest capture at
/// its smallest zoom, at every distance both lenses were calibrated at; the focus
/// breathing measured by the calibration is undone on both.
///
/// Errors: no lenses, a lens's calibration error, or neighbouring lenses without a
/// common distance.
pub fn calibrate_system(lenses: &[Vec<Capture>], cfg: &CalibrationConfig) -> Result<ZoomSystem> {
    if lenses.is_empty() {
        return Err(Error::Empty { what: "lenses" });
    }
    let calibrations: Vec<LensCalibration> =
        lenses.iter().map(|c| calibrate(c, cfg)).collect::<Result<_>>()?;
    let mut couplings = Vec::with_capacity(lenses.len() - 1);
    for k in 1..lenses.len() {
        let (wide, tele) = (&calibrations[k - 1], &calibrations[k]);
        let mut pairs = Vec::new();
        let mut corrections = Vec::new();
        for w in base_samples(wide) {
            let Some(t) = base_samples(tele).find(|t| t.distance_m == w.distance_m) else {
                continue;
            };
            let (Some(a), Some(b)) = (sharpest(&lenses[k - 1], w)?, sharpest(&lenses[k], t)?) else {
                continue;
            };
            pairs.push((w.distance_m, a.image.clone(), b.image.clone()));
            corrections.push(breathing_correction(t) / breathing_correction(w));
        }
        if pairs.is_empty() {
            return Err(Error::Insufficient(format!(
                "lenses {} and {k} share no calibration distance: the coupling needs one",
                k - 1
            )));
        }
        let measured = Coupling::measure(&pairs, &cfg.scale)?;
        let corrected = measured
            .distances_m
            .iter()
            .zip(&measured.magnification)
            .zip(&corrections)
            .map(|((&d, &m), &c)| (d, m * c))
            .collect();
        couplings.push(Coupling::new(corrected)?);
    }
    Ok(ZoomSystem {
        lenses: calibrations,
        couplings,
    })
}

/// The samples at a calibration's smallest zoom, one per distance.
fn base_samples(cal: &LensCalibration) -> impl Iterator<Item = &Sample> {
    let z0 = cal.zoom_range().0;
    cal.samples.iter().filter(move |s| s.zoom == z0)
}

/// Magnification at the in-focus position relative to the sample's sharpest capture.
fn breathing_correction(s: &Sample) -> f64 {
    (s.breathing * (s.focus - s.sharpest_focus)).exp()
}

/// The capture of `sample`'s sweep that the calibration registered.
fn sharpest<'a>(captures: &'a [Capture], sample: &Sample) -> Result<Option<&'a Capture>> {
    let mut best: Option<(&Capture, f64)> = None;
    for c in captures.iter().filter(|c| {
        c.distance_m == sample.distance_m && c.zoom == sample.zoom && c.focus == sample.sharpest_focus
    }) {
        let e = focus_measure(c.image.view())?;
        if best.is_none_or(|(_, b)| e > b) {
            best = Some((c, e));
        }
    }
    Ok(best.map(|(c, _)| c))
}
