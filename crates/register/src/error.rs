//! The error type of the `register` crate.

use imaging::geometry::Model;

/// Everything that can go wrong while registering two images.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An input image or transform was rejected by `imaging` (empty, non-finite,
    /// size mismatch, degenerate matrix, ...).
    #[error(transparent)]
    Imaging(#[from] imaging::Error),
    /// The Gabor filter bank rejected its input or parameters.
    #[error("local phase: {0}")]
    LocalPhase(#[from] localphase::Error),
    /// The two images do not have the same size.
    #[error("size mismatch: reference is {reference:?} (rows, cols), moving is {moving:?}")]
    SizeMismatch {
        /// Reference image size (rows, cols).
        reference: (usize, usize),
        /// Moving image size (rows, cols).
        moving: (usize, usize),
    },
    /// The images are too small for the requested method.
    #[error("image too small: {rows}x{cols} pixels, {method} needs at least {min}x{min}")]
    TooSmall {
        /// Rows of the input.
        rows: usize,
        /// Columns of the input.
        cols: usize,
        /// The minimum side length.
        min: usize,
        /// The method that needs it.
        method: &'static str,
    },
    /// An image has (almost) no texture: nothing to register on.
    #[error("too little texture in the {which} image: {detail}")]
    TooLittleTexture {
        /// `"reference"`, `"moving"` or `"overlap"`.
        which: &'static str,
        /// What was measured.
        detail: String,
    },
    /// The texture repeats (a lattice), so the displacement is only determined modulo
    /// the repeat: any answer could be an alias.
    #[error(
        "ambiguous registration: the {which} image is periodic (repeat strength {strength:.2} \
         at lag ({lag_x:.1}, {lag_y:.1}) px), so shifts are only known modulo the period"
    )]
    AmbiguousTexture {
        /// `"reference"` or `"moving"`.
        which: &'static str,
        /// Autocorrelation peak height in `[0, 1]`.
        strength: f64,
        /// Lag of the repeat, x (pixels).
        lag_x: f64,
        /// Lag of the repeat, y (pixels).
        lag_y: f64,
    },
    /// The iteration did not converge (or converged to an implausible answer).
    #[error("registration did not converge ({method}): {detail}")]
    NotConverged {
        /// The method that failed.
        method: &'static str,
        /// Why: iteration count, last update size, residual, ...
        detail: String,
    },
    /// The method cannot estimate this model (e.g. Fourier–Mellin beyond similarity).
    #[error("method {method} does not support the {model} model")]
    UnsupportedModel {
        /// The method.
        method: &'static str,
        /// The requested model.
        model: Model,
    },
    /// A configuration value is out of range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// What is allowed.
        reason: &'static str,
    },
    /// A linear system was singular (degenerate geometry or no usable data).
    #[error("singular system: {0}")]
    Singular(&'static str),
}

/// `Result` with the crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
