//! Principal component analysis of patch vectors, for nearest-neighbour search in a
//! few dimensions (the example-based SR database here, `zoomnet`'s patch model).

use rayon::prelude::*;

use super::error::{Error, Result};

/// `(f − mean) · basisᵀ`: the first `N` principal components of `f` (`basis` holds at
/// least `N` rows of `mean.len()`).
pub fn project<const N: usize>(f: &[f32], mean: &[f32], basis: &[f32]) -> [f32; N] {
    let mut out = [0.0f32; N];
    for (o, b) in out.iter_mut().zip(basis.chunks_exact(mean.len())) {
        *o = f.iter().zip(mean).zip(b).map(|((x, m), w)| (x - m) * w).sum();
    }
    out
}

/// Mean and the top `dims` principal directions (rows, unit length, `dims x d`) of the `n`
/// vectors of length `d` stored back to back in `features`, from the SVD of their
/// covariance (faer).
///
/// Errors: `dims > d`, `n == 0` or `features` shorter than `n d`, a failed SVD.
pub fn pca(features: &[f32], d: usize, n: usize, dims: usize) -> Result<(Vec<f32>, Vec<f32>)> {
    if n == 0 || dims > d || features.len() < n * d {
        return Err(Error::NoTrainingData(
            "PCA needs n >= 1 vectors of length d >= dims",
        ));
    }
    let mut mean = vec![0.0f64; d];
    let features = &features[..n * d];
    for f in features.chunks_exact(d) {
        for (m, &v) in mean.iter_mut().zip(f) {
            *m += f64::from(v);
        }
    }
    for m in mean.iter_mut() {
        *m /= n as f64;
    }
    let cov = features
        .par_chunks(4096 * d)
        .map(|block| {
            let mut c = vec![0.0f64; d * d];
            let mut centred = vec![0.0f64; d];
            for f in block.chunks_exact(d) {
                for ((c, &v), &m) in centred.iter_mut().zip(f).zip(&mean) {
                    *c = f64::from(v) - m;
                }
                for i in 0..d {
                    let ci = centred[i];
                    for j in i..d {
                        c[i * d + j] += ci * centred[j];
                    }
                }
            }
            c
        })
        .reduce(
            || vec![0.0f64; d * d],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(&b) {
                    *x += y;
                }
                a
            },
        );
    let cov = faer::Mat::<f64>::from_fn(d, d, |i, j| {
        let (a, b) = if i <= j { (i, j) } else { (j, i) };
        cov[a * d + b] / n as f64
    });
    let svd = cov.thin_svd().map_err(|_| Error::Svd)?;
    let u = svd.U();
    let mut basis = vec![0.0f32; dims * d];
    for k in 0..dims {
        for i in 0..d {
            basis[k * d + i] = u[(i, k)] as f32;
        }
    }
    Ok((mean.iter().map(|&m| m as f32).collect(), basis))
}
