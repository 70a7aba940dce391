//! Single-image super-resolution (thesis 2.4.3): bicubic interpolation, iterative
//! back-projection, and example-based SR after Freeman et al., behind one trait
//! ([`SingleImageSr`]) so that callers (e.g. `zoomnet`'s "algorithm A") can use any.
//!
//! Example-based SR learns, from high-resolution training images, pairs of mid-frequency
//! LR feature windows and high-frequency HR patches ([`database::PatchDatabase`]: PCA by
//! faer's SVD, a kiddo k-d tree, a binary file format), and infers the high band of a new
//! image by choosing one of `k` candidate examples per patch with min-sum loopy BP over the
//! patch MRF (eq 2.40–2.43, solved by `mrf-bp`).
//!
//! ```
//! use imaging::resample::{decimate, Psf};
//! use imaging::scenes::{render, Scene};
//! use srrecon::single::{Bicubic, ExampleBased, ExampleBasedConfig, SingleImageSr};
//! use srrecon::single::database::{PatchDatabase, TrainingConfig};
//!
//! let config = TrainingConfig::default(); // x2, Gaussian PSF sigma 1 HR px
//! let training = vec![render(Scene::Text, (64, 64), 1)?];
//! let db = PatchDatabase::train(&training, &config)?;
//! let sr = ExampleBased::new(db, ExampleBasedConfig::default())?;
//! let truth = render(Scene::Text, (48, 48), 2)?;
//! let lr = decimate(truth.view(), 2.0, &config.psf)?;
//! let out = sr.super_resolve(lr.view(), 2.0)?;
//! assert_eq!(out.dim(), (48, 48));
//! assert_eq!(Bicubic.super_resolve(lr.view(), 2.0)?.dim(), (48, 48));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod bands;
pub mod database;
pub mod error;
pub mod example_based;
pub mod interpolation;
pub mod pca;

use imaging::Image;
use ndarray::ArrayView2;

pub use database::{PCA_DIM, PatchDatabase, TrainingConfig};
pub use error::{Error, Result};
pub use example_based::{ExampleBased, ExampleBasedConfig, Inference, Selection};
pub use interpolation::{BackProjection, Bicubic};

/// A single-image super-resolution method.
pub trait SingleImageSr: Send + Sync {
    /// Short human-readable name.
    fn name(&self) -> &'static str;

    /// Up-scales `lr` by `scale` onto the DESIGN.md grid (`round(S·W) x round(S·H)`).
    fn super_resolve(&self, lr: ArrayView2<'_, f32>, scale: f64) -> Result<Image>;
}

#[cfg(test)]
mod tests;
