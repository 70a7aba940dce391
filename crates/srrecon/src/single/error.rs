//! Errors of single-image super-resolution.

/// Everything that can go wrong in [`crate::single`](super).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter is outside its valid range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is required of it.
        reason: &'static str,
    },
    /// Training found no usable example patches (no images, or all too small).
    #[error("no training patches: {0}")]
    NoTrainingData(&'static str),
    /// The input image is unusable (empty, too small for one patch, non-finite).
    #[error("bad input image: {0}")]
    BadImage(&'static str),
    /// A database file is not in the expected format.
    #[error("bad database file: {0}")]
    Format(&'static str),
    /// Reading or writing a database file failed.
    #[error("database I/O: {0}")]
    Io(#[from] std::io::Error),
    /// An error of the `imaging` crate (resampling, blur, metrics).
    #[error(transparent)]
    Imaging(#[from] imaging::Error),
    /// An error of the MRF solver.
    #[error(transparent)]
    Mrf(#[from] mrf_bp::Error),
    /// The PCA's SVD did not converge.
    #[error("PCA: singular value decomposition failed")]
    Svd,
    /// Building the k-d tree failed.
    #[error("k-d tree construction failed: {0}")]
    Tree(String),
}

/// Result alias of [`crate::single`](super).
pub type Result<T> = std::result::Result<T, Error>;
