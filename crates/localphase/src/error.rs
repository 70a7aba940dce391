//! The error type of the `localphase` crate.

/// Everything that can go wrong in `localphase`. Every public function that takes
/// caller data returns `Result<_, Error>`; nothing panics on bad input.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An image, signal or parameter list had no elements.
    #[error("empty input: {what} has no elements")]
    Empty {
        /// Which argument was empty.
        what: &'static str,
    },
    /// An input contained NaN or infinite values.
    #[error("non-finite value in {what} at index {index:?}")]
    NonFinite {
        /// Which argument.
        what: &'static str,
        /// `[row, col]` (or `[i, 0]` for 1-D data) of the first offending element.
        index: [usize; 2],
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
    /// A numeric parameter was out of its valid range (for example `sigma <= 0`).
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is required of it.
        reason: &'static str,
    },
    /// An angular frequency component exceeded the Nyquist limit of pi rad/pixel.
    #[error("frequency {name} = {value} rad/pixel is above the Nyquist limit pi")]
    AboveNyquist {
        /// Which component (`omega_x`, `omega_y`, ...).
        name: &'static str,
        /// The offending value (rad/pixel).
        value: f64,
    },
}

/// Result alias of the `localphase` crate.
pub type Result<T> = std::result::Result<T, Error>;

/// Checks that a 2-D array has elements and that all of them are finite.
pub(crate) fn validate_image(img: ndarray::ArrayView2<'_, f32>, what: &'static str) -> Result<()> {
    if img.is_empty() {
        return Err(Error::Empty { what });
    }
    // fast path: a plain scan vectorises; the index is looked up only on failure
    let finite = match img.as_slice() {
        Some(s) => s.iter().fold(true, |ok, v| ok & v.is_finite()),
        None => img.iter().all(|v| v.is_finite()),
    };
    if finite {
        return Ok(());
    }
    for ((y, x), v) in img.indexed_iter() {
        if !v.is_finite() {
            return Err(Error::NonFinite { what, index: [y, x] });
        }
    }
    Ok(())
}

/// Checks that a 1-D signal has elements and that all of them are finite.
pub(crate) fn validate_signal(s: &[f64], what: &'static str) -> Result<()> {
    if s.is_empty() {
        return Err(Error::Empty { what });
    }
    if let Some(i) = s.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { what, index: [i, 0] });
    }
    Ok(())
}

/// Checks that a parameter is finite and strictly positive.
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

/// Checks that an angular frequency is finite and within `[-pi, pi]`.
pub(crate) fn within_nyquist(name: &'static str, value: f64) -> Result<()> {
    if !value.is_finite() {
        return Err(Error::InvalidParameter {
            name,
            value,
            reason: "must be finite",
        });
    }
    // a hair of tolerance so that exactly pi computed in f64 passes
    if value.abs() > std::f64::consts::PI * (1.0 + 1e-12) {
        return Err(Error::AboveNyquist { name, value });
    }
    Ok(())
}

/// Checks that two arrays have equal `(rows, cols)`.
pub(crate) fn same_dim(what: &'static str, expected: (usize, usize), got: (usize, usize)) -> Result<()> {
    if expected != got {
        return Err(Error::SizeMismatch { what, expected, got });
    }
    Ok(())
}
