//! # zoomnet — predicting the right zoom (thesis chapter 4)
//!
//! How far can each part of an image be enlarged by a single-image super-resolution
//! algorithm before detail is lost, and so how far must the camera zoom in to capture
//! it? This crate predicts the *resolution front* of an image — the minimum
//! magnification each patch needs, section 4.3.2 — from the low-resolution image alone:
//!
//! * the *resolution rear* of training images (Definition 2): the largest
//!   down-sampling each patch tolerates when super-resolved back by an algorithm `A`
//!   within an error `ε` ([`rear`]); the front of their down-sampled versions follows
//!   by eq 4.9 ([`front`]);
//! * patches as weighted vectors, 4 x 4 with a ring of context (eq 4.8, [`patch`]), in
//!   a training database with each patch's 5-value tuple of front values ([`model`]);
//! * the randomness measure of eq 4.10 with Canny edges removed, the robust
//!   initialisation ([`randomness`]);
//! * the MAP-MRF of eq 4.7 over the patches' nearest training examples, solved by
//!   loopy belief propagation (`mrf-bp`, [`predict`]);
//! * the camera's zoom and the region it keeps, with the penalty for not zooming in
//!   (section 4.5.1, [`plan`]).
//!
//! Beyond the thesis: the front is read as the posterior mean of sum-product BP (the
//! estimate of least squared error) rather than the MAP labelling, the training keeps
//! as many examples of every zoom, and two scale-context entries (how busy the wider
//! surroundings are) join the patch vector. Measured on held-out procedural scenes
//! down-sampled by 1.5–4 (`cargo xtask tables`, `docs/results/zoom.md`): mean front MSE
//! 0.75 against 1.50 for the thesis's MAP-MRF and 1.63 for its initialisation (1.11
//! when the test image's scene type is left out of the training). The front is
//! scale-ambiguous from small patches — the truth's own per-image mean scores 0.23 — and
//! all predictors under-estimate the high fronts; zoomnet over-estimates the low ones
//! (k = 1.5). `cargo bench -p zoomnet` (2 cores): 0.6 s per 256 x 256 image, 2.8 s to
//! train the built-in model.
//!
//! ```
//! use imaging::scenes::{Scene, render};
//! use zoomnet::model::{TrainConfig, ZoomModel, true_front};
//! use zoomnet::plan::{ZoomConstraints, plan_zoom};
//! use zoomnet::predict::{PredictConfig, front_mse};
//!
//! let cfg = TrainConfig { zooms: vec![1.0, 1.5, 2.0, 3.0], ..TrainConfig::default() };
//! let training: Vec<_> = (0..2).map(|s| render(Scene::Text, (96, 96), s)).collect::<Result<_, _>>()?;
//! let model = ZoomModel::train(&training, &cfg)?;
//! // a held-out image seen at half the resolution: how much zoom does it need?
//! let original = render(Scene::Text, (96, 96), 7)?;
//! let (lr, truth) = true_front(original.view(), 2.0, &cfg)?;
//! let p = model.predict(lr.view(), &PredictConfig::default())?;
//! assert_eq!(p.front.dim(), truth.dim());
//! assert!(front_mse(p.front.view(), truth.view())? < 1.0);
//! let zoom = plan_zoom(p.front.view(), p.grid, lr.dim(), &ZoomConstraints::default())?;
//! assert!(zoom.zoom >= 1.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

pub mod error;
pub mod front;
pub mod model;
pub mod patch;
pub mod plan;
pub mod predict;
pub mod randomness;
pub mod rear;

#[cfg(test)]
mod tests;

pub use error::{Error, Result};
pub use model::{TrainConfig, ZoomModel};
pub use plan::{ZoomConstraints, ZoomPlan, plan_zoom};
pub use predict::{PredictConfig, Prediction};
