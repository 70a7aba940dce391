//! Least-squares polynomial surfaces over (zoom, distance), and their inversion along
//! one variable.
//!
//! The thesis computes "intermediate values by fitting higher order polynomials"
//! (after Willson's zoom-lens calibration, its ref \[120\]). A [`Surface`] is
//!
//! ```text
//! s(z, d) = Σ_{i ≤ p, j ≤ q} a_ij P_i(ζ) P_j(ω),   ζ = lin(z) ∈ [-1, 1],  ω = lin(1/d) ∈ [-1, 1],
//! ```
//!
//! with `P_k` the Legendre polynomials (well conditioned on `[-1, 1]`) and the
//! distance entering as its reciprocal: thin-lens focus and magnification are smooth,
//! nearly linear functions of `1/d`.

use faer::Mat;
use faer::linalg::solvers::SolveLstsq;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A fitted polynomial surface `s(zoom, distance)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Surface {
    /// Zoom positions mapped to `[-1, 1]`: `(min, max)` of the fitted data.
    pub zoom_range: (f64, f64),
    /// Reciprocal distances (1/m) mapped to `[-1, 1]`: `(min, max)` of the data.
    pub inv_distance_range: (f64, f64),
    /// Polynomial degree in zoom.
    pub zoom_degree: usize,
    /// Polynomial degree in reciprocal distance.
    pub distance_degree: usize,
    /// Coefficients `a_ij`, index `i * (distance_degree + 1) + j`.
    pub coefficients: Vec<f64>,
    /// RMS residual of the fit, in the surface's units.
    pub rms_residual: f64,
}

/// Legendre polynomials `P_0..=P_n` at `x`.
fn legendre(x: f64, n: usize, out: &mut Vec<f64>) {
    out.clear();
    out.push(1.0);
    if n >= 1 {
        out.push(x);
    }
    for k in 1..n {
        let kf = k as f64;
        let next = ((2.0 * kf + 1.0) * x * out[k] - kf * out[k - 1]) / (kf + 1.0);
        out.push(next);
    }
}

/// Maps `v` from `(lo, hi)` to `[-1, 1]` (a degenerate range maps to 0).
fn to_unit(v: f64, (lo, hi): (f64, f64)) -> f64 {
    if hi > lo {
        2.0 * (v - lo) / (hi - lo) - 1.0
    } else {
        0.0
    }
}

impl Surface {
    /// Fits `values[k] ≈ s(zoom[k], distance[k])` by least squares. Degrees are
    /// lowered to what the data determine: at most (distinct zooms − 1) and
    /// (distinct distances − 1).
    ///
    /// Errors: empty or mismatched inputs, non-finite values, non-positive distances.
    pub fn fit(
        zoom: &[f64],
        distance_m: &[f64],
        values: &[f64],
        zoom_degree: usize,
        distance_degree: usize,
    ) -> Result<Self> {
        let n = values.len();
        if n == 0 {
            return Err(Error::Empty {
                what: "surface samples",
            });
        }
        if zoom.len() != n || distance_m.len() != n {
            return Err(Error::SizeMismatch {
                what: "surface samples (zoom, distance, value)",
                expected: (n, n),
                got: (zoom.len(), distance_m.len()),
            });
        }
        for k in 0..n {
            crate::error::finite("zoom", zoom[k])?;
            crate::error::positive("distance_m", distance_m[k])?;
            crate::error::finite("surface value", values[k])?;
        }
        let distinct = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.dedup();
            v.len()
        };
        let inv: Vec<f64> = distance_m.iter().map(|d| 1.0 / d).collect();
        let zoom_degree = zoom_degree.min(distinct(&mut zoom.to_vec()) - 1);
        let distance_degree = distance_degree.min(distinct(&mut inv.clone()) - 1);
        let range = |v: &[f64]| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (lo, hi)
        };
        let mut s = Self {
            zoom_range: range(zoom),
            inv_distance_range: range(&inv),
            zoom_degree,
            distance_degree,
            coefficients: Vec::new(),
            rms_residual: 0.0,
        };
        let cols = (zoom_degree + 1) * (distance_degree + 1);
        let mut basis = vec![0.0; cols];
        let mut a = Mat::<f64>::zeros(n, cols);
        for k in 0..n {
            s.basis(zoom[k], inv[k], &mut basis);
            for (c, &b) in basis.iter().enumerate() {
                a[(k, c)] = b;
            }
        }
        let b = Mat::<f64>::from_fn(n, 1, |k, _| values[k]);
        let x = a.col_piv_qr().solve_lstsq(&b);
        s.coefficients = (0..cols).map(|c| x[(c, 0)]).collect();
        if s.coefficients.iter().any(|c| !c.is_finite()) {
            return Err(Error::Singular("polynomial surface"));
        }
        let ss: f64 = (0..n)
            .map(|k| (s.eval_inv(zoom[k], inv[k]) - values[k]).powi(2))
            .sum();
        s.rms_residual = (ss / n as f64).sqrt();
        Ok(s)
    }

    /// The basis functions at `(zoom, 1/d)`.
    fn basis(&self, zoom: f64, inv_d: f64, out: &mut [f64]) {
        let (mut pz, mut pd) = (Vec::new(), Vec::new());
        legendre(to_unit(zoom, self.zoom_range), self.zoom_degree, &mut pz);
        legendre(
            to_unit(inv_d, self.inv_distance_range),
            self.distance_degree,
            &mut pd,
        );
        for (i, a) in pz.iter().enumerate() {
            for (j, b) in pd.iter().enumerate() {
                out[i * pd.len() + j] = a * b;
            }
        }
    }

    fn eval_inv(&self, zoom: f64, inv_d: f64) -> f64 {
        let mut basis = vec![0.0; self.coefficients.len()];
        self.basis(zoom, inv_d, &mut basis);
        basis.iter().zip(&self.coefficients).map(|(b, c)| b * c).sum()
    }

    /// `s(zoom, distance_m)`. No range check (see [`Surface::covers`]).
    pub fn eval(&self, zoom: f64, distance_m: f64) -> f64 {
        self.eval_inv(zoom, 1.0 / distance_m)
    }

    /// Whether `(zoom, distance_m)` lies in the fitted data's range, widened by the
    /// fraction `margin` of each range.
    pub fn covers(&self, zoom: f64, distance_m: f64, margin: f64) -> bool {
        let inside = |v: f64, (lo, hi): (f64, f64)| {
            let m = margin * (hi - lo);
            v >= lo - m && v <= hi + m
        };
        inside(zoom, self.zoom_range) && inside(1.0 / distance_m, self.inv_distance_range)
    }
}

/// Bisection steps of [`invert`]: 2⁻⁶⁰ of the bracket, below f64 resolution.
const BISECTION_STEPS: usize = 60;

/// Solves `f(x) = target` for `x` in `[lo, hi]` by bisection, for `f` monotonic
/// there. Errors when `target` lies outside `f`'s values at the ends.
pub(crate) fn invert(f: impl Fn(f64) -> f64, target: f64, lo: f64, hi: f64, what: &str) -> Result<f64> {
    let (flo, fhi) = (f(lo), f(hi));
    let (vmin, vmax) = (flo.min(fhi), flo.max(fhi));
    if !(target >= vmin && target <= vmax) {
        return Err(Error::OutOfRange(format!(
            "{what} {target:.4} is outside the calibrated {vmin:.4}..{vmax:.4}"
        )));
    }
    let rising = fhi >= flo;
    let (mut a, mut b) = (lo, hi);
    for _ in 0..BISECTION_STEPS {
        let mid = 0.5 * (a + b);
        if (f(mid) < target) == rising {
            a = mid;
        } else {
            b = mid;
        }
    }
    Ok(0.5 * (a + b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_a_polynomial_exactly_and_inverts_it() {
        let (mut z, mut d, mut v) = (vec![], vec![], vec![]);
        for zi in 0..6 {
            for di in [1.0, 2.0, 3.0, 5.0] {
                let zz = 200.0 * zi as f64;
                z.push(zz);
                d.push(di);
                v.push(1.0 + 1e-3 * zz + 2e-6 * zz * zz + 0.5 / di);
            }
        }
        let s = Surface::fit(&z, &d, &v, 3, 2).unwrap();
        assert!(s.rms_residual < 1e-10);
        let truth = |zz: f64, dd: f64| 1.0 + 1e-3 * zz + 2e-6 * zz * zz + 0.5 / dd;
        assert!((s.eval(450.0, 2.5) - truth(450.0, 2.5)).abs() < 1e-9);
        let zz = invert(|x| s.eval(x, 2.5), truth(450.0, 2.5), 0.0, 1000.0, "value").unwrap();
        assert!((zz - 450.0).abs() < 1e-6);
        assert!(invert(|x| s.eval(x, 2.5), 100.0, 0.0, 1000.0, "value").is_err());
        // a single distance: the distance degree drops to 0
        let one = Surface::fit(&z[..1], &d[..1], &v[..1], 3, 2).unwrap();
        assert_eq!((one.zoom_degree, one.distance_degree), (0, 0));
        assert!(Surface::fit(&z, &d[..3], &v, 3, 2).is_err());
    }
}
