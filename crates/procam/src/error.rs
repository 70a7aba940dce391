//! The error type of the `procam` crate.

/// Everything that can go wrong in `procam`. Every public function that takes caller
/// data returns `Result<_, Error>`; nothing panics on bad input.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An image or list had no elements.
    #[error("empty input: {what} has no elements")]
    Empty {
        /// Which argument was empty.
        what: &'static str,
    },
    /// An input contained NaN or infinite values.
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
    /// The captured image shows no projector lattice that could be located.
    #[error("no projector lattice found: {0}")]
    NoLattice(&'static str),
    /// An error of the `imaging` crate (blur, noise, transforms).
    #[error(transparent)]
    Imaging(#[from] imaging::Error),
    /// An error of the `localphase` crate (filters, orientation estimation).
    #[error(transparent)]
    LocalPhase(#[from] localphase::Error),
}

/// Result alias of the `procam` crate.
pub type Result<T> = std::result::Result<T, Error>;

/// Checks that a 2-D array has elements and that all of them are finite.
pub(crate) fn validate_image(img: ndarray::ArrayView2<'_, f32>, what: &'static str) -> Result<()> {
    if img.is_empty() {
        return Err(Error::Empty { what });
    }
    match img.indexed_iter().find(|(_, v)| !v.is_finite()) {
        Some(((y, x), _)) => Err(Error::NonFinite { what, x, y }),
        None => Ok(()),
    }
}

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
