//! The error type of the `zoomnet` crate.

/// Everything that can go wrong in `zoomnet`. Every public function that takes caller
/// data returns `Result<_, Error>`; nothing panics on bad input.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An image or list had no elements.
    #[error("empty input: {what} has no elements")]
    Empty {
        /// Which argument was empty.
        what: &'static str,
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
    /// The training images yield no examples (all smaller than a patch at every zoom).
    #[error("no training data: {0}")]
    NoTrainingData(&'static str),
    /// A model file could not be read or written.
    #[error("model file: {0}")]
    ModelFile(String),
    /// The nearest-neighbour tree could not be built.
    #[error("k-d tree: {0}")]
    Tree(String),
    /// An error of the `imaging` crate.
    #[error(transparent)]
    Imaging(#[from] imaging::Error),
    /// An error of `srrecon`'s single-image super-resolution (algorithm A, PCA).
    #[error(transparent)]
    SingleImage(#[from] srrecon::single::Error),
    /// An error of `mrf-bp` (the MAP-MRF solve).
    #[error(transparent)]
    Mrf(#[from] mrf_bp::Error),
}

/// Result alias of the `zoomnet` crate.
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
