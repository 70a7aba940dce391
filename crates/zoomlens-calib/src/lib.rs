//! # zoomlens-calib — zoom-lens calibration and the right-zoom setting (thesis section 4.4)
//!
//! The relation between a motorised zoom lens's zoom, focus and magnification is found
//! empirically, from captures of a checkerboard at several distances, zoom positions
//! and focus positions. This crate
//!
//! * simulates such captures through a thin-lens zoom with known profiles
//!   ([`lens::ThinLensZoom`], [`target::render_capture`]) — the ground truth;
//! * finds each focus sweep's in-focus position from a gradient-energy focus measure
//!   (the vertex of the parabola `1/E²`, [`focus`]);
//! * measures the magnification between zoom positions by registering the captures
//!   (a correlation search over scales about the image centre, so the periodic board
//!   cannot alias, refined by `register`'s Gauss–Newton; the mean scale along the two
//!   axes, [`scale`]), with the focus breathing of each sweep measured and undone;
//! * fits the magnification profile `M(d, z)` and the focus profile `F(z, d)` with
//!   polynomial surfaces in zoom and `1/d` ([`polynomial`], [`calibration`]);
//! * plans the right zoom (section 4.4, "Setting the right zoom"):
//!   `d = F_{z_i}⁻¹(t_i)`, `z_f = M_d⁻¹(m M(d, z_i))`, `t_f = F(z_f, d)`, across several
//!   lenses with the coupling table of Table 4.1 ([`plan`]).
//!
//! Measured on simulated sweeps of an 18–55 mm and a 28–105 mm lens (`cargo xtask
//! tables`, `docs/results/lens.md`; 320 x 240 captures, 7-capture sweeps 12 focus steps
//! apart): magnifications within 0.04–0.06 % RMS of the truth and in-focus positions
//! within 0.6 steps RMS (a twentieth of the sweep's spacing), against 0.15–0.18 % and
//! 3.3–4.1 steps for the thesis's procedure (every zoom registered to the base image,
//! the sharpest capture's focus, no breathing correction); the coupling of the two
//! lenses within 0.08 %; planned zooms reach the requested magnification within 0.1 %.
//! Calibrating 105 captures takes about 0.5 s on 2 cores (`cargo bench -p zoomlens-calib`).
//!
//! ```
//! use zoomlens_calib::calibration::{Capture, CalibrationConfig, calibrate};
//! use zoomlens_calib::lens::ThinLensZoom;
//! use zoomlens_calib::plan::{LensSetting, ZoomSystem};
//! use zoomlens_calib::target::{CaptureConfig, render_capture};
//!
//! // focus sweeps of a board at 1.5 and 3 m, zoom positions 0, 250, 500
//! let lens = ThinLensZoom::default();
//! let cfg = CaptureConfig { dim: (96, 128), ..CaptureConfig::default() };
//! let mut captures = Vec::new();
//! for d in [1.5, 3.0] {
//!     for zoom in [0.0, 250.0, 500.0] {
//!         let sharp = lens.focus_position(zoom, d)?.round();
//!         for k in -2..=2 {
//!             let focus = sharp + 4.0 * k as f64;
//!             let image = render_capture(&lens, &cfg, d, zoom, focus)?;
//!             captures.push(Capture { distance_m: d, zoom, focus, image });
//!         }
//!     }
//! }
//! let cal = calibrate(&captures, &CalibrationConfig::default())?;
//! let truth = lens.relative_magnification(3.0, 500.0)?;
//! assert!((cal.magnification(3.0, 500.0)? / truth - 1.0).abs() < 0.01);
//! // from zoom 0 focused at 3 m: where to go for 1.5x?
//! let here = LensSetting { zoom: 0.0, focus: lens.focus_position(0.0, 3.0)? };
//! let plan = ZoomSystem::single(cal).plan(0, here, 1.5)?;
//! let reached = lens.relative_magnification(3.0, plan.setting.zoom)?;
//! assert!((reached / 1.5 - 1.0).abs() < 0.02);
//! # Ok::<(), zoomlens_calib::Error>(())
//! ```

#![warn(missing_docs)]

pub mod calibration;
pub mod error;
pub mod focus;
pub mod lens;
pub mod plan;
pub mod polynomial;
pub mod scale;
pub mod target;

#[cfg(test)]
mod tests;

pub use calibration::{CalibrationConfig, Capture, LensCalibration, calibrate};
pub use error::{Error, Result};
pub use lens::ThinLensZoom;
pub use plan::{Coupling, LensSetting, ZoomPlan, ZoomSystem, calibrate_system};
