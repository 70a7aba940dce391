//! Weighted linear least squares through the normal equations, solved with `faer`.

use faer::Mat;
use faer::linalg::solvers::Solve;

use crate::error::{Error, Result};
use crate::motion::MAX_DOF;

/// Accumulated normal equations `AᵀWA p = AᵀWb` of at most [`MAX_DOF`] unknowns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalEquations {
    n: usize,
    ata: [[f64; MAX_DOF]; MAX_DOF],
    atb: [f64; MAX_DOF],
    /// Sum of weights of the rows added.
    pub weight: f64,
    /// Weighted sum of squared right-hand sides (`bᵀWb`).
    pub btb: f64,
    /// Number of rows added.
    pub rows: usize,
}

impl NormalEquations {
    /// Empty equations in `n ≤ MAX_DOF` unknowns.
    pub fn new(n: usize) -> Self {
        Self {
            n: n.min(MAX_DOF),
            ata: [[0.0; MAX_DOF]; MAX_DOF],
            atb: [0.0; MAX_DOF],
            weight: 0.0,
            btb: 0.0,
            rows: 0,
        }
    }

    /// Adds the row `a · p = b` with weight `w`.
    #[inline]
    pub fn add(&mut self, a: &[f64; MAX_DOF], b: f64, w: f64) {
        let n = self.n;
        for i in 0..n {
            let wai = w * a[i];
            self.atb[i] += wai * b;
            for (j, aj) in a.iter().enumerate().take(n).skip(i) {
                self.ata[i][j] += wai * aj;
            }
        }
        self.weight += w;
        self.btb += w * b * b;
        self.rows += 1;
    }

    /// Sums two sets of equations (for parallel reductions).
    pub fn merge(mut self, other: &Self) -> Self {
        for i in 0..self.n {
            self.atb[i] += other.atb[i];
            for j in i..self.n {
                self.ata[i][j] += other.ata[i][j];
            }
        }
        self.weight += other.weight;
        self.btb += other.btb;
        self.rows += other.rows;
        self
    }

    /// Solves for `p` (Cholesky; falls back to column-pivoted QR when the matrix is
    /// only semi-definite). Errors if the system is singular.
    pub fn solve(&self) -> Result<Vec<f64>> {
        let n = self.n;
        if self.rows < n || self.weight <= 0.0 {
            return Err(Error::Singular("fewer usable rows than unknowns"));
        }
        let a = Mat::<f64>::from_fn(n, n, |i, j| if i <= j { self.ata[i][j] } else { self.ata[j][i] });
        let max_diag = (0..n).map(|i| self.ata[i][i]).fold(0.0, f64::max);
        if !(max_diag.is_finite() && max_diag > 0.0) {
            return Err(Error::Singular("normal matrix has no positive diagonal"));
        }
        // Relative size below which a pivot counts as zero: the data does not constrain
        // some parameter combination (e.g. an aperture problem over the whole image).
        const PIVOT_RTOL: f64 = 1e-12;
        if (0..n).any(|i| self.ata[i][i] <= PIVOT_RTOL * max_diag) {
            return Err(Error::Singular("a parameter is not constrained by the data"));
        }
        let mut rhs = Mat::<f64>::from_fn(n, 1, |i, _| self.atb[i]);
        match a.llt(faer::Side::Upper) {
            Ok(llt) => llt.solve_in_place(rhs.as_mut()),
            Err(_) => a.col_piv_qr().solve_in_place(rhs.as_mut()),
        }
        let p: Vec<f64> = (0..n).map(|i| rhs[(i, 0)]).collect();
        if p.iter().all(|v| v.is_finite()) {
            Ok(p)
        } else {
            Err(Error::Singular("normal equations have no finite solution"))
        }
    }
}

/// The right singular vector of the smallest singular value of the `rows x cols`
/// row-major matrix `a` (the least-squares null vector used by the DLT).
pub fn null_vector(a: &[f64], rows: usize, cols: usize) -> Result<Vec<f64>> {
    if rows < cols.saturating_sub(1) || a.len() != rows * cols || cols == 0 {
        return Err(Error::Singular("too few equations for a null vector"));
    }
    let m = Mat::<f64>::from_fn(
        rows.max(cols),
        cols,
        |i, j| {
            if i < rows { a[i * cols + j] } else { 0.0 }
        },
    );
    let svd = m.svd().map_err(|_| Error::Singular("SVD did not converge"))?;
    let v = svd.V();
    let out: Vec<f64> = (0..cols).map(|i| v[(i, cols - 1)]).collect();
    if out.iter().all(|x| x.is_finite()) {
        Ok(out)
    } else {
        Err(Error::Singular("SVD produced non-finite values"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_linear_fit() {
        // b = 2 + 3 x - y over a grid
        let mut ne = NormalEquations::new(3);
        for i in 0..10 {
            for j in 0..10 {
                let (x, y) = (i as f64, j as f64);
                let mut a = [0.0; MAX_DOF];
                a[..3].copy_from_slice(&[1.0, x, y]);
                ne.add(&a, 2.0 + 3.0 * x - y, 1.0);
            }
        }
        let p = ne.solve().unwrap();
        assert!((p[0] - 2.0).abs() < 1e-9 && (p[1] - 3.0).abs() < 1e-9 && (p[2] + 1.0).abs() < 1e-9);
    }

    #[test]
    fn singular_system_is_an_error() {
        let mut ne = NormalEquations::new(2);
        for i in 0..5 {
            let mut a = [0.0; MAX_DOF];
            a[0] = i as f64;
            ne.add(&a, 1.0, 1.0);
        }
        assert!(ne.solve().is_err());
    }

    #[test]
    fn null_vector_of_rank_deficient_matrix() {
        // rows orthogonal to (1, -1, 2)
        let a = [1.0, 1.0, 0.0, 0.0, 2.0, 1.0, 2.0, 0.0, -1.0];
        let v = null_vector(&a, 3, 3).unwrap();
        let r = v[0] / v[2];
        assert!((r - 0.5).abs() < 1e-9 && (v[1] / v[2] + 0.5).abs() < 1e-9);
    }
}
