//! # imaging — the shared foundation of hqimage
//!
//! Everything the reconstruction crates share: the image type and its file formats,
//! planar geometry under one coordinate convention, warping and interpolation, blur,
//! sensor decimation, illumination fields, noise, quality metrics, the forward imaging
//! model of the thesis (eq 2.32 / 3.1)
//!
//! ```text
//! y_k = L_k D_k B_k F_k x + n_k
//! ```
//!
//! (warp `F_k`, blur `B_k`, decimation `D_k`, illumination `L_k`, noise `n_k`), and
//! deterministic procedural scenes that serve as ground truth for every benchmark.
//!
//! ## Conventions
//!
//! * [`Image`] = `Array2<f32>` indexed `[y, x]`, intensities on the 0..255 scale;
//!   [`ColorImage`] = `Array3<f32>` indexed `[y, x, channel]`.
//! * Pixel `(col, row)` has centre `(x, y) = (col, row)`; `x` right, `y` down.
//! * A registration of `(reference, moving)` yields `H` with `x_mov = H x_ref`
//!   ([`geometry::Transform`]); warping the moving image into the reference frame is
//!   `out(x) = moving(H x)` ([`warp::warp`]).
//! * An image of `W x H` resampled by `S` has `round(S W) x round(S H)` pixels and its
//!   pixel centre `X` sits at `(X + 0.5) / S - 0.5` of the original
//!   ([`geometry::Transform::resampling`]).
//!
//! ## Example
//!
//! ```
//! use imaging::{geometry::Transform, warp::{warp, WarpOptions}, metrics::mean_shift_error};
//!
//! let img = ndarray::Array2::from_shape_fn((32, 32), |(y, x)| ((x * 7 + y * 3) % 50) as f32);
//! let h = Transform::translation(1.5, -0.5);
//! let moved = warp(img.view(), &h, (32, 32), &WarpOptions::default()).unwrap();
//! assert_eq!(moved.image.dim(), (32, 32));
//! // the mean shift error (eq 3.19) of a pure shift (a, b) against identity is |(a, b)|
//! let e = mean_shift_error(&h, &Transform::identity(), 32, 32).unwrap();
//! assert!((e - (1.5f64.hypot(0.5))).abs() < 1e-9);
//! ```

#![warn(missing_docs)]

pub mod blur;
pub mod error;
pub mod forward;
pub mod geometry;
pub mod illumination;
pub mod image;
pub mod io;
pub mod jpeg;
pub mod metrics;
pub mod noise;
pub mod resample;
pub mod scenes;
pub mod warp;

pub use error::{Error, Result};
pub use geometry::{Model, Transform};
pub use image::{ColorImage, Image};
