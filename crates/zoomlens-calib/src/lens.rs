//! A synthetic motorised zoom lens with known profiles: the ground truth the
//! calibration is measured against.
//!
//! Thin-lens optics. The zoom motor at position `z` (motor steps, `0..=zoom_steps`)
//! sets the focal length
//!
//! ```text
//! f(z) = f_min (f_max / f_min)^s,   s = u + c u (1 - u),   u = z / zoom_steps,
//! ```
//!
//! (`c` the zoom cam's non-linearity), and the focus motor at position `t` moves the
//! lens to the extension `e = (t - t_inf) / k` mm past the focal length, so the sensor
//! sits at `v = f + e` behind the lens. An object plane at distance `d` (from the lens)
//! is sharp when `v = f d / (d - f)`, i.e. at the focus position
//!
//! ```text
//! F(z, d) = t_inf + k f² / (d - f),
//! ```
//!
//! and is imaged with the lateral magnification `m = v / d` (so the magnification
//! "breathes" slightly with focus). A point of the plane at `d` is blurred, with the
//! sensor at `v` and the aperture `f / N`, into a disc of diameter
//! `(f / N) |v - v_d| / v_d` on the sensor; the simulator models it as a Gaussian of the
//! disc's standard deviation (a quarter of its diameter) on top of the lens's own blur.
//! The optical axis meets the sensor at the principal point, which drifts linearly
//! over the zoom range, as real zoom lenses do.

use serde::{Deserialize, Serialize};

use crate::error::{Result, non_negative, positive};

/// Parameters of a [`ThinLensZoom`]. `Default` is an 18–55 mm lens (the first of the
/// thesis's two) on a 0.02 mm-pitch sensor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThinLensZoom {
    /// Focal length at zoom position 0, mm (default 18).
    pub focal_min_mm: f64,
    /// Focal length at the last zoom position, mm (default 55).
    pub focal_max_mm: f64,
    /// Zoom motor range: positions `0..=zoom_steps` (default 1000 steps).
    pub zoom_steps: f64,
    /// Non-linearity `c` of the zoom cam, `|c| < 1` (default 0.3: the focal length
    /// grows faster at the wide end).
    pub zoom_curve: f64,
    /// Focus motor steps per mm of lens extension `k` (default 100).
    pub focus_steps_per_mm: f64,
    /// Focus motor position `t_inf` that focuses at infinity (default 20 steps).
    pub focus_at_infinity: f64,
    /// Aperture f-number `N` (default 4).
    pub f_number: f64,
    /// Sensor pixel pitch, mm (default 0.02).
    pub pixel_pitch_mm: f64,
    /// Gaussian blur of the lens and sensor when in focus, pixels (default 0.5).
    pub focused_blur_px: f64,
    /// Principal-point offset from the image centre at zoom 0, pixels `(x, y)`
    /// (default (1, -0.5)).
    pub principal_offset_px: (f64, f64),
    /// Principal-point drift over the whole zoom range, pixels `(x, y)` (default
    /// (2, -1.5)).
    pub principal_drift_px: (f64, f64),
}

impl Default for ThinLensZoom {
    fn default() -> Self {
        Self {
            focal_min_mm: 18.0,
            focal_max_mm: 55.0,
            zoom_steps: 1000.0,
            zoom_curve: 0.3,
            focus_steps_per_mm: 100.0,
            focus_at_infinity: 20.0,
            f_number: 4.0,
            pixel_pitch_mm: 0.02,
            focused_blur_px: 0.5,
            principal_offset_px: (1.0, -0.5),
            principal_drift_px: (2.0, -1.5),
        }
    }
}

/// Millimetres per metre: distances are given in metres, optics work in mm.
const MM_PER_M: f64 = 1000.0;

/// Standard deviation of a uniform disc's projection on one axis, per unit diameter.
const DISC_SIGMA_PER_DIAMETER: f64 = 0.25;

impl ThinLensZoom {
    /// The 28–105 mm lens (the thesis's second lens), otherwise as the default.
    pub fn tele() -> Self {
        Self {
            focal_min_mm: 28.0,
            focal_max_mm: 105.0,
            zoom_curve: 0.2,
            principal_offset_px: (-0.8, 1.2),
            principal_drift_px: (-1.5, 2.5),
            ..Self::default()
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        positive("focal_min_mm", self.focal_min_mm)?;
        positive("focal_max_mm", self.focal_max_mm)?;
        if self.focal_max_mm < self.focal_min_mm {
            return Err(crate::Error::InvalidParameter {
                name: "focal_max_mm",
                value: self.focal_max_mm,
                reason: "must be >= focal_min_mm",
            });
        }
        positive("zoom_steps", self.zoom_steps)?;
        if self.zoom_curve.abs() >= 1.0 || self.zoom_curve.is_nan() {
            return Err(crate::Error::InvalidParameter {
                name: "zoom_curve",
                value: self.zoom_curve,
                reason: "must lie in (-1, 1) for a monotonic zoom",
            });
        }
        positive("focus_steps_per_mm", self.focus_steps_per_mm)?;
        crate::error::finite("focus_at_infinity", self.focus_at_infinity)?;
        positive("f_number", self.f_number)?;
        positive("pixel_pitch_mm", self.pixel_pitch_mm)?;
        non_negative("focused_blur_px", self.focused_blur_px)?;
        for v in [
            self.principal_offset_px.0,
            self.principal_offset_px.1,
            self.principal_drift_px.0,
            self.principal_drift_px.1,
        ] {
            crate::error::finite("principal point", v)?;
        }
        Ok(())
    }

    /// Zoom position as a fraction of the range, clamped to `[0, 1]`.
    fn zoom_fraction(&self, zoom: f64) -> f64 {
        (zoom / self.zoom_steps).clamp(0.0, 1.0)
    }

    /// Focal length (mm) at zoom position `zoom` (clamped to the motor range).
    pub fn focal_length(&self, zoom: f64) -> f64 {
        let u = self.zoom_fraction(zoom);
        let s = u + self.zoom_curve * u * (1.0 - u);
        self.focal_min_mm * (self.focal_max_mm / self.focal_min_mm).powf(s)
    }

    /// Focus motor position that makes the plane at `distance_m` metres sharp at zoom
    /// position `zoom`: `F(z, d)`. Errors when the plane is within the focal length.
    pub fn focus_position(&self, zoom: f64, distance_m: f64) -> Result<f64> {
        let f = self.focal_length(zoom);
        let d = self.object_distance_mm(distance_m, f)?;
        Ok(self.focus_at_infinity + self.focus_steps_per_mm * f * f / (d - f))
    }

    /// The object distance in mm, checked to lie beyond the focal length.
    fn object_distance_mm(&self, distance_m: f64, focal: f64) -> Result<f64> {
        positive("distance_m", distance_m)?;
        let d = distance_m * MM_PER_M;
        if d <= focal {
            return Err(crate::Error::InvalidParameter {
                name: "distance_m",
                value: distance_m,
                reason: "must exceed the focal length",
            });
        }
        Ok(d)
    }

    /// Lens-to-sensor distance (mm) at focus position `focus` and zoom `zoom`.
    fn sensor_distance(&self, zoom: f64, focus: f64) -> f64 {
        self.focal_length(zoom) + (focus - self.focus_at_infinity) / self.focus_steps_per_mm
    }

    /// Lateral magnification `m = v / d` (sensor mm per object mm) of the plane at
    /// `distance_m` with the lens at `(zoom, focus)`.
    pub fn magnification(&self, distance_m: f64, zoom: f64, focus: f64) -> Result<f64> {
        let f = self.focal_length(zoom);
        let d = self.object_distance_mm(distance_m, f)?;
        Ok(self.sensor_distance(zoom, focus) / d)
    }

    /// Magnification at zoom `zoom` relative to zoom 0, both focused on `distance_m`:
    /// the magnification profile `M(d, z)` the calibration measures.
    pub fn relative_magnification(&self, distance_m: f64, zoom: f64) -> Result<f64> {
        let at = |z: f64| -> Result<f64> {
            let t = self.focus_position(z, distance_m)?;
            self.magnification(distance_m, z, t)
        };
        Ok(at(zoom)? / at(0.0)?)
    }

    /// Gaussian blur (pixels) of the plane at `distance_m` with the lens at
    /// `(zoom, focus)`: the lens's own blur and the defocus disc, added in variance.
    pub fn blur_px(&self, distance_m: f64, zoom: f64, focus: f64) -> Result<f64> {
        let f = self.focal_length(zoom);
        let d = self.object_distance_mm(distance_m, f)?;
        let v_sharp = f * d / (d - f);
        let v = self.sensor_distance(zoom, focus);
        let disc = (f / self.f_number) * (v - v_sharp).abs() / v_sharp / self.pixel_pitch_mm;
        let defocus = DISC_SIGMA_PER_DIAMETER * disc;
        Ok((self.focused_blur_px.powi(2) + defocus * defocus).sqrt())
    }

    /// Principal point at zoom `zoom`, relative to the image centre, pixels `(x, y)`.
    pub fn principal_point_offset(&self, zoom: f64) -> (f64, f64) {
        let u = self.zoom_fraction(zoom);
        (
            self.principal_offset_px.0 + u * self.principal_drift_px.0,
            self.principal_offset_px.1 + u * self.principal_drift_px.1,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_are_monotonic_and_consistent() {
        let lens = ThinLensZoom::default();
        assert!((lens.focal_length(0.0) - 18.0).abs() < 1e-12);
        assert!((lens.focal_length(1000.0) - 55.0).abs() < 1e-9);
        let mut last = 0.0;
        for z in (0..=10).map(|k| 100.0 * k as f64) {
            let m = lens.relative_magnification(2.0, z).unwrap();
            assert!(m > last, "magnification rises with zoom");
            last = m;
            // in focus: the blur is the lens's own
            let t = lens.focus_position(z, 2.0).unwrap();
            assert!((lens.blur_px(2.0, z, t).unwrap() - 0.5).abs() < 1e-9);
            assert!(lens.blur_px(2.0, z, t + 20.0).unwrap() > 0.75);
        }
        // nearer planes need more extension
        assert!(lens.focus_position(500.0, 1.0).unwrap() > lens.focus_position(500.0, 4.0).unwrap());
        assert!(lens.magnification(0.01, 0.0, 20.0).is_err());
    }
}
