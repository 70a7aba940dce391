//! # hqimage — high-quality image reconstruction
//!
//! A thin facade over the hqimage crates, for applications that want all of them
//! under one dependency. Each crate can also be used on its own:
//!
//! | module | crate | thesis |
//! |---|---|---|
//! | [`imaging`] | image type, I/O, geometry, warping, blur, decimation, noise, metrics, forward model, scenes | eq 2.32 / 3.1 |
//! | [`localphase`] | Gabor filter banks, local phase, confidence | 2.2, 3.4–3.6 |
//! | [`register`] | sub-pixel registration from local phase, with baselines | ch 3 |
//! | [`srrecon`] | multi-frame and single-image super-resolution | 2.4, 3.7 |
//! | [`mrf_bp`] | pairwise MRFs and loopy belief propagation | 2.3 |
//! | [`zoomnet`] | optimal-zoom prediction | ch 4 |
//! | [`zoomlens_calib`] | zoom-lens calibration | 4.4 |
//! | [`procam`] | projector-camera artifact removal | ch 5 |
//!
//! ```
//! use hqimage::prelude::*;
//! let h = Transform::translation(2.0, -1.0);
//! assert_eq!(h.model(), Model::Translation);
//! let img: Image = Image::zeros((4, 4));
//! assert_eq!(img.dim(), (4, 4));
//! ```

pub use imaging;
pub use localphase;
pub use mrf_bp;
pub use procam;
pub use register;
pub use srrecon;
pub use zoomlens_calib;
pub use zoomnet;

/// The types most programs need.
pub mod prelude {
    pub use imaging::{ColorImage, Image, Model, Transform};
}
