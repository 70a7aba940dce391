//! The error type of the `srrecon` crate.

/// Everything that can go wrong in `srrecon`. Every public function that takes caller
/// data returns `Result<_, Error>`; nothing panics on bad input.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// No low-resolution frames were given.
    #[error("no frames: super-resolution needs at least one low-resolution frame")]
    NoFrames,
    /// Two things that must agree in size or count did not.
    #[error("size mismatch: {what}: expected {expected:?}, got {got:?}")]
    SizeMismatch {
        /// What was compared.
        what: &'static str,
        /// Expected (rows, cols) or (count, 0).
        expected: (usize, usize),
        /// Actual (rows, cols) or (count, 0).
        got: (usize, usize),
    },
    /// The magnification factor was not a finite number greater than 1.
    #[error("invalid scale {0}: the magnification must be finite and > 1")]
    InvalidScale(f64),
    /// A frame (or other image argument) had no pixels.
    #[error("empty image: {what} has no pixels")]
    Empty {
        /// Which argument.
        what: &'static str,
    },
    /// A frame contained NaN or infinite values.
    #[error("non-finite value in {what} {index} at (x={x}, y={y})")]
    NonFinite {
        /// Which argument ("frame", "gain field", ...).
        what: &'static str,
        /// Index of the frame (or 0 for single images).
        index: usize,
        /// Column of the first offending pixel.
        x: usize,
        /// Row of the first offending pixel.
        y: usize,
    },
    /// A numeric parameter was out of its valid range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is required of it.
        reason: &'static str,
    },
    /// A transform was singular, non-finite or sent the grid to infinity.
    #[error("degenerate transform for frame {frame}: {reason}")]
    DegenerateTransform {
        /// Index of the frame.
        frame: usize,
        /// What was wrong.
        reason: &'static str,
    },
    /// Every frame was dropped (bad registration or no overlap with the reference).
    #[error("no usable frames: {0}")]
    NoUsableFrames(&'static str),
    /// Registration of a frame failed.
    #[error("registration of frame {frame} failed: {message}")]
    Registration {
        /// Index of the frame.
        frame: usize,
        /// The registration error's message.
        message: String,
    },
    /// An error from the `imaging` crate.
    #[error(transparent)]
    Imaging(#[from] imaging::Error),
}

/// Result alias of the `srrecon` crate.
pub type Result<T> = std::result::Result<T, Error>;
