//! # localphase — Gabor filter banks, local phase and confidence
//!
//! The engine of local-phase registration (thesis ch 3, used by `register`) and of
//! projected-pixel localisation (ch 5, used by `procam`):
//!
//! * [`gabor`]: the complex 2-D Gabor filter of eq 3.4 / 2.15 (zero-mean by default),
//!   its even-symmetric real variant (ch 5.3.1) and the 1-D filter of eq 2.13. Angular
//!   frequencies are in radians per pixel (`|w| <= pi`), widths in pixels.
//! * [`bank`]: filter banks sharing work, on a separable spatial path (axis-aligned
//!   frequencies) or an FFT path (any orientation), chosen automatically.
//! * [`phase`]: local phase (eq 2.18), amplitude, phase difference (eq 2.19), local
//!   shift `dphi / omega` (Fig 3.2) and the confidence of eq 3.5.
//! * [`orientation`]: block-wise dominant frequency and orientation from even-symmetric
//!   filters (ch 5.3.1), for `procam`.
//! * [`uncertainty`]: spatial width and bandwidth (eq 2.7-2.11), bandwidth in octaves
//!   (eq 2.16).
//! * [`theory`]: the phase of a sinusoid through a Gabor filter (eq 3.9 / 3.15), the shift
//!   error it implies and its simulation on a quantised sampled sinusoid (Fig 3.4).
//!
//! Images follow DESIGN.md: `Array2<f32>` indexed `[y, x]`, 0..255 scale, `x` right,
//! `y` down; borders are reflected about the edge pixel centres.
//!
//! ```
//! use localphase::{bank::{BankOptions, GaborBank}, gabor::GaborParams, phase};
//!
//! // a sinusoid along x and the same shifted by 0.3 px: i2(x) = i1(x + 0.3)
//! let w = 0.8;
//! let i1 = ndarray::Array2::from_shape_fn((48, 64), |(_, x)| 128.0 + 60.0 * (w * x as f32).cos());
//! let i2 = ndarray::Array2::from_shape_fn((48, 64), |(_, x)| 128.0 + 60.0 * (w * (x as f32 + 0.3)).cos());
//! let bank = GaborBank::new(&[GaborParams::along_x(w as f64, 4.0)], BankOptions::default())?;
//! let (s1, s2) = (bank.filter(i1.view())?, bank.filter(i2.view())?);
//! let dphi = phase::phase_difference(s1[0].view(), s2[0].view())?;
//! let d = phase::local_shift(dphi.view(), w as f64)?;
//! assert!((d[[24, 32]] - 0.3).abs() < 0.01);
//! # Ok::<(), localphase::Error>(())
//! ```

#![warn(missing_docs)]

pub mod bank;
mod border;
pub mod error;
mod fftconv;
pub mod gabor;
pub mod orientation;
pub mod phase;
mod separable;
pub mod theory;
pub mod uncertainty;

pub use bank::{BankOptions, ConvolutionPath, GaborBank, PathChoice};
pub use error::{Error, Result};
pub use gabor::{DcRemoval, FilterKind, Gabor1d, GaborParams};
