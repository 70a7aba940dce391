//! The error type of the `imaging` crate.

use std::path::PathBuf;

/// Everything that can go wrong in `imaging`. Every public function that takes caller
/// data returns `Result<_, Error>`; nothing panics on bad input.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An image (or array) had no pixels.
    #[error("empty image: {what} has no pixels")]
    Empty {
        /// Which argument was empty.
        what: &'static str,
    },
    /// An image contained NaN or infinite values.
    #[error("non-finite value in {what} at (x={x}, y={y})")]
    NonFinite {
        /// Which argument.
        what: &'static str,
        /// Column of the first offending pixel.
        x: usize,
        /// Row of the first offending pixel.
        y: usize,
    },
    /// Two arrays that must agree in size did not.
    #[error("size mismatch: {what}: expected {expected:?}, got {got:?}")]
    SizeMismatch {
        /// What was compared.
        what: &'static str,
        /// Expected (rows, cols).
        expected: (usize, usize),
        /// Actual (rows, cols).
        got: (usize, usize),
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
    /// A transform could not be inverted or applied (singular matrix, point at infinity).
    #[error("degenerate transform: {0}")]
    DegenerateTransform(&'static str),
    /// Reading or writing a file failed.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Decoding or encoding an image format failed.
    #[error("image codec error on {path}: {message}")]
    Codec {
        /// The file (or `<memory>`).
        path: PathBuf,
        /// The codec's message.
        message: String,
    },
}

/// Result alias of the `imaging` crate.
pub type Result<T> = std::result::Result<T, Error>;
