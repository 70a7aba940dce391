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

    /// The weighted residual sum of squares `Σ w (b - a · p)²` of the rows added, from
    /// the sums alone: `bᵀWb - 2 pᵀAᵀWb + pᵀAᵀWA p` (clamped at 0 against rounding).
    pub fn residual_sum_of_squares(&self, p: &[f64]) -> f64 {
        let n = self.n.min(p.len());
        let mut quad = 0.0;
        let mut lin = 0.0;
        for i in 0..n {
            lin += p[i] * self.atb[i];
            for j in 0..n {
                let a = if i <= j { self.ata[i][j] } else { self.ata[j][i] };
                quad += p[i] * a * p[j];
            }
        }
        (self.btb - 2.0 * lin + quad).max(0.0)
    }

    /// Adds a block of sums accumulated elsewhere ([`BlockAccumulator`]); only the
    /// leading `n x n` part of `ata` is read.
    fn add_sums(
        &mut self,
        ata: &[[f32; MAX_DOF]; MAX_DOF],
        atb: &[f32; MAX_DOF],
        weight: f64,
        btb: f64,
        rows: usize,
    ) {
        let n = self.n;
        for (i, (row, src)) in self.ata.iter_mut().zip(ata).enumerate().take(n) {
            self.atb[i] += atb[i] as f64;
            for (d, &v) in row.iter_mut().zip(src).take(n).skip(i) {
                *d += v as f64;
            }
        }
        self.weight += weight;
        self.btb += btb;
        self.rows += rows;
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

/// Rows summed in single precision before a block is added to the double-precision
/// [`NormalEquations`]: small enough that the f32 sums stay within about `1e-5`
/// relative of the exact ones, large enough that the flush costs nothing.
const BLOCK_ROWS: usize = 64;

/// `ata += w a aᵀ`, `atb += w b a`: one row's share of the normal equations.
#[inline(always)]
fn outer_product_add(
    ata: &mut [[f32; MAX_DOF]; MAX_DOF],
    atb: &mut [f32; MAX_DOF],
    a: &[f32; MAX_DOF],
    b: f32,
    w: f32,
) {
    for ((row, atb), &ai) in ata.iter_mut().zip(atb.iter_mut()).zip(a) {
        let wai = w * ai;
        *atb += wai * b;
        for (d, &aj) in row.iter_mut().zip(a) {
            *d += wai * aj;
        }
    }
}

/// Accumulates many rows `a · p = b` (f32, zero beyond the unknowns) into
/// [`NormalEquations`], in blocks of `BLOCK_ROWS` summed in single precision: the
/// fixed `MAX_DOF x MAX_DOF` outer product then lives in vector registers, several
/// times faster than a per-row double-precision update, and the block sums enter the
/// f64 equations, so rounding does not grow with the number of rows.
#[derive(Debug, Clone)]
pub struct BlockAccumulator {
    ata: [[f32; MAX_DOF]; MAX_DOF],
    atb: [f32; MAX_DOF],
    weight: f64,
    btb: f64,
    in_block: usize,
    ne: NormalEquations,
}

impl BlockAccumulator {
    /// An empty accumulator for `n ≤ MAX_DOF` unknowns.
    pub fn new(n: usize) -> Self {
        Self {
            ata: [[0.0; MAX_DOF]; MAX_DOF],
            atb: [0.0; MAX_DOF],
            weight: 0.0,
            btb: 0.0,
            in_block: 0,
            ne: NormalEquations::new(n),
        }
    }

    /// Adds every row `(a, b, w)` of `rows` (see [`BlockAccumulator::add`]), on the
    /// widest vector unit the CPU has: with AVX2 a row of the outer product is one
    /// register.
    pub fn add_all<'a, I: Iterator<Item = (&'a [f32; MAX_DOF], f32, f32)>>(&mut self, rows: I) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 support was detected at run time just above.
            return unsafe { self.add_all_avx2(rows) };
        }
        self.add_all_body(rows)
    }

    /// [`BlockAccumulator::add_all`] compiled for AVX2.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn add_all_avx2<'a, I: Iterator<Item = (&'a [f32; MAX_DOF], f32, f32)>>(&mut self, rows: I) {
        self.add_all_body(rows)
    }

    #[inline(always)]
    fn add_all_body<'a, I: Iterator<Item = (&'a [f32; MAX_DOF], f32, f32)>>(&mut self, rows: I) {
        // the block sums in locals, so that they stay in registers across rows
        let (mut ata, mut atb) = (self.ata, self.atb);
        let (mut weight, mut btb) = (0.0f32, 0.0f32);
        for (a, b, w) in rows {
            outer_product_add(&mut ata, &mut atb, a, b, w);
            weight += w;
            btb += w * b * b;
            self.in_block += 1;
            if self.in_block == BLOCK_ROWS {
                (self.ata, self.atb) = (ata, atb);
                self.weight += weight as f64;
                self.btb += btb as f64;
                self.flush();
                (ata, atb) = (self.ata, self.atb);
                (weight, btb) = (0.0, 0.0);
            }
        }
        (self.ata, self.atb) = (ata, atb);
        self.weight += weight as f64;
        self.btb += btb as f64;
    }

    /// Adds the row `a · p = b` with weight `w`; entries of `a` beyond the unknowns
    /// must be zero.
    #[inline(always)]
    pub fn add(&mut self, a: &[f32; MAX_DOF], b: f32, w: f32) {
        outer_product_add(&mut self.ata, &mut self.atb, a, b, w);
        self.weight += w as f64;
        self.btb += (w * b * b) as f64;
        self.in_block += 1;
        if self.in_block == BLOCK_ROWS {
            self.flush();
        }
    }

    fn flush(&mut self) {
        if self.in_block == 0 {
            return;
        }
        self.ne
            .add_sums(&self.ata, &self.atb, self.weight, self.btb, self.in_block);
        self.ata = [[0.0; MAX_DOF]; MAX_DOF];
        self.atb = [0.0; MAX_DOF];
        self.weight = 0.0;
        self.btb = 0.0;
        self.in_block = 0;
    }

    /// The accumulated normal equations.
    pub fn finish(mut self) -> NormalEquations {
        self.flush();
        self.ne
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
    fn block_accumulation_matches_double_precision() {
        // 1000 rows of an affine-like design: the f32 blocks agree with f64 to 1e-5
        let (mut exact, mut block) = (NormalEquations::new(6), BlockAccumulator::new(6));
        for k in 0..1000 {
            let (x, y) = ((k % 37) as f64 / 18.0 - 1.0, (k / 37) as f64 / 14.0 - 1.0);
            let mut a = [0.0; MAX_DOF];
            a[..6].copy_from_slice(&[1.0, x, y, x * y, x * x, y * y]);
            let b = 0.3 - 0.2 * x + 0.7 * y + 0.01 * ((k * 7919) % 13) as f64;
            let w = 1.0 + (k % 5) as f64;
            exact.add(&a, b, w);
            let a32 = a.map(|v| v as f32);
            // both entry points: single rows and the vectorised batch
            if k % 2 == 0 {
                block.add(&a32, b as f32, w as f32);
            } else {
                block.add_all(std::iter::once((&a32, b as f32, w as f32)));
            }
        }
        let block = block.finish();
        let (pe, pb) = (exact.solve().unwrap(), block.solve().unwrap());
        // the residual from the sums equals the explicit one
        let mut rss = 0.0;
        for k in 0..1000 {
            let (x, y) = ((k % 37) as f64 / 18.0 - 1.0, (k / 37) as f64 / 14.0 - 1.0);
            let a = [1.0, x, y, x * y, x * x, y * y];
            let b = 0.3 - 0.2 * x + 0.7 * y + 0.01 * ((k * 7919) % 13) as f64;
            let e = b - a.iter().zip(&pe).map(|(u, v)| u * v).sum::<f64>();
            rss += (1.0 + (k % 5) as f64) * e * e;
        }
        let from_sums = exact.residual_sum_of_squares(&pe);
        assert!(
            (from_sums - rss).abs() < 1e-9 * (1.0 + rss),
            "{from_sums} vs {rss}"
        );
        assert!((block.residual_sum_of_squares(&pb) - rss).abs() < 1e-3 * rss);
        for (e, b) in pe.iter().zip(&pb) {
            assert!((e - b).abs() < 1e-5 * (1.0 + e.abs()), "{e} vs {b}");
        }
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
