//! The error type of the `zoomlens-calib` crate.

/// Everything that can go wrong in `zoomlens-calib`. Every public function that takes
/// caller data returns `Result<_, Error>`; nothing panics on bad input.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An image or list had no elements.
    #[error("empty input: {what} has no elements")]
    Empty {
        /// Which argument was empty.
        what: &'static str,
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
    /// A numeric parameter or input value was out of its valid range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is required of it.
        reason: &'static str,
    },
    /// The captures do not support a calibration (too few zoom positions or
    /// distances, a focus sweep too short to bracket the sharpest setting, ...).
    #[error("insufficient calibration data: {0}")]
    Insufficient(String),
    /// A requested setting lies outside what the calibration covers.
    #[error("out of the calibrated range: {0}")]
    OutOfRange(String),
    /// A least-squares fit had no unique solution.
    #[error("singular fit: {0}")]
    Singular(&'static str),
    /// An error of the `imaging` crate (blur, noise, transforms).
    #[error(transparent)]
    Imaging(#[from] imaging::Error),
    /// An error of the `register` crate (registration of two captures).
    #[error(transparent)]
    Register(#[from] register::Error),
}

/// Result alias of the `zoomlens-calib` crate.
pub type Result<T> = std::result::Result<T, Error>;

/// Checks that `value` is finite and `> 0`.
pub(crate) fn positive(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            reason: "must be finite and > 0",
        })
    }
}

/// Checks that `value` is finite and `>= 0`.
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            reason: "must be finite and >= 0",
        })
    }
}

/// Checks that `value` is finite.
pub(crate) fn finite(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            reason: "must be finite",
        })
    }
}
