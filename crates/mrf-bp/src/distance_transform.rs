//! Felzenszwalb–Huttenlocher distance transforms: the O(K) min-convolutions behind min-sum
//! messages for ordered labels.
//!
//! For a function `h` on labels `0..K`, the min-sum message through a pairwise cost
//! `V(p, q) = c(|p - q|)` is `m(q) = min_p h(p) + c(|p - q|)`, which costs O(K²) directly.
//! For `c(d) = w·d` (linear) two passes give it in O(K); for `c(d) = w·d²` (quadratic) the lower
//! envelope of the parabolas rooted at `(p, h(p))` gives it in O(K). Truncation
//! `min(c(d), τ)` is one more O(K) pass: `m(q) = min(DT(h)(q), min_p h(p) + τ)`.

use crate::error::{Error, Result};

fn check(h: &[f32], weight: f32, out: &[f32]) -> Result<()> {
    if h.len() != out.len() {
        return Err(Error::SizeMismatch {
            what: "distance transform output",
            expected: h.len(),
            found: out.len(),
        });
    }
    if !weight.is_finite() || weight < 0.0 {
        return Err(Error::InvalidParameter {
            name: "weight",
            reason: "must be finite and >= 0",
        });
    }
    if h.iter().any(|v| !v.is_finite()) {
        return Err(Error::NonFiniteCost {
            what: "distance transform input",
        });
    }
    Ok(())
}

/// `out[q] = min_p h[p] + weight·|p − q|`, in O(K).
pub fn linear(h: &[f32], weight: f32, out: &mut [f32]) -> Result<()> {
    check(h, weight, out)?;
    out.copy_from_slice(h);
    linear_in_place(out, weight);
    Ok(())
}

/// `out[q] = min_p h[p] + weight·(p − q)²`, in O(K) (lower envelope of parabolas).
pub fn quadratic(h: &[f32], weight: f32, out: &mut [f32]) -> Result<()> {
    check(h, weight, out)?;
    let mut v = vec![0usize; h.len()];
    let mut z = vec![0f64; h.len() + 1];
    quadratic_into(h, weight, out, &mut v, &mut z);
    Ok(())
}

/// Two-pass linear distance transform in place (inputs already validated).
#[inline]
pub(crate) fn linear_in_place(f: &mut [f32], weight: f32) {
    // The running value stays in a register and the min is a select: a data-dependent
    // branch here would mispredict about half the time on real messages.
    let Some(&first) = f.first() else {
        return;
    };
    let mut run = first;
    for v in f.iter_mut().skip(1) {
        let c = run + weight;
        run = if c < *v { c } else { *v };
        *v = run;
    }
    let mut run = f.last().copied().unwrap_or(0.0);
    for v in f.iter_mut().rev().skip(1) {
        let c = run + weight;
        run = if c < *v { c } else { *v };
        *v = run;
    }
}

/// Quadratic distance transform of `h` into `out`; `v` needs `h.len()` and `z` `h.len() + 1`
/// entries of scratch. The envelope is computed in f64 so that large label counts keep the
/// parabola intersections exact enough.
pub(crate) fn quadratic_into(h: &[f32], weight: f32, out: &mut [f32], v: &mut [usize], z: &mut [f64]) {
    let n = h.len();
    if n == 0 {
        return;
    }
    if weight == 0.0 {
        let m = h.iter().copied().fold(f32::INFINITY, f32::min);
        out.fill(m);
        return;
    }
    let w = f64::from(weight);
    let key = |p: usize| f64::from(h[p]) + w * (p * p) as f64;
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        let kq = key(q);
        let mut s;
        loop {
            let p = v[k];
            s = (kq - key(p)) / (2.0 * w * (q - p) as f64);
            // z[0] = -inf, so this never steps below the first parabola.
            if s <= z[k] && k > 0 {
                k -= 1;
            } else {
                break;
            }
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let d = q.abs_diff(p) as f64;
        *o = (w * d * d + f64::from(h[p])) as f32;
    }
}
