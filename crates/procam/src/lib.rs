//! # procam — projector-camera artifact removal (thesis chapter 5)
//!
//! A camera close to a projected image sees each projector pixel as a bright patch
//! (*high-pixels*) separated by the dark gaps between the projector's LCD cells
//! (*low-pixels*), and sees them blurred where the scene is out of the projector's
//! focus. From that single capture this crate
//!
//! * simulates it: the image re-formation model of eq 5.1 and its artifact-free
//!   counterpart eq 5.2, with a known projector lattice ([`reformation`]);
//! * normalises local contrast (eq 5.3, [`contrast`]);
//! * locates every projected pixel from the local phase of Gabor filters tuned to the
//!   lattice's two line sets (eq 5.4, section 5.3.1, [`locate`]; block-wise orientation
//!   and frequency from `localphase::orientation`), with a sub-pixel phase-plane centre
//!   by default and the thesis's centroid as an option;
//! * indexes the lattice — each centre's projector column and row up to one offset —,
//!   smooths it locally, completes it through projected pixels too dark to see, and
//!   maps camera pixels to continuous lattice coordinates (section 5.4, [`lattice`]);
//! * removes pixelation and defocus (section 5.4.1): each projected pixel's value from a
//!   least-squares fit of the re-formation model with a fitted footprint (fill factor
//!   and blur, [`cellfit`]) — or the thesis's 3 x 3 mean —, the cells filled and the
//!   scene's albedo put back; and virtualises a projector with `K x K` times the pixels
//!   (section 5.4.2) ([`restore`]);
//! * scores located centres against a known lattice ([`accuracy`]).
//!
//! [`pipeline::restore_capture`] (and its colour form) runs the chain. No
//! projector-camera calibration is needed: everything comes from the one image.
//! Measured on simulated captures (`cargo xtask tables`, `docs/results/procam.md`):
//! centres within 0.07–0.10 px RMS on planar scenes at 5 camera pixels per projector
//! pixel, 0.12 on a curved screen and 0.13 at 8 px per projector pixel (the thesis's
//! centroid: 0.20–0.30), every projected pixel found (the thesis's method misses the
//! dark ones: up to 17 %), restoration error 0.11–0.36 of the capture's and 0.12–0.71
//! of the thesis method's. The lattice frequency is detected from the
//! spectrum ([`spectrum`]), so any scale from about 2.5 to 25 camera pixels per
//! projector pixel is handled; the thesis's search covers 4–6.
//!
//! ```
//! use procam::reformation::{ReformationConfig, simulate};
//! use procam::pipeline::{ProcamConfig, restore_capture};
//! use procam::accuracy::centre_accuracy;
//!
//! // a ramp projected at 5 camera pixels per projector pixel, gaps of 30 %
//! let display = ndarray::Array2::from_shape_fn((50, 66), |(j, i)| 60.0 + 2.0 * (i + j) as f32);
//! let cfg = ReformationConfig::default();
//! let cap = simulate(display.view(), None, &cfg)?;
//! let out = restore_capture(cap.captured.view(), &ProcamConfig::default())?;
//! let acc = centre_accuracy(&out.lattice.centres, &cap.centres, cfg.camera_dim, 8.0, 2.0)?;
//! assert!(acc.detection_rate() > 0.95 && acc.rmse < 0.3 && acc.index_consistency == 1.0);
//! let err = |a: &imaging::Image| imaging::metrics::rmse(a.view(), cap.ideal.view());
//! assert!(err(&out.image)? < 0.5 * err(&cap.captured)?);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

pub mod accuracy;
pub mod cellfit;
pub mod contrast;
pub mod error;
pub mod lattice;
pub mod locate;
pub mod pipeline;
pub mod reformation;
pub mod restore;
pub mod spectrum;

#[cfg(test)]
mod tests;

pub use error::{Error, Result};
pub use lattice::{Centre, Lattice};
pub use pipeline::{ProcamConfig, Restoration, restore_capture, restore_capture_color};
