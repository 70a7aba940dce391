//! Message kernels: one directed message through one pairwise term.
//!
//! Min-sum (eq 2.31 in the negative-log domain): `m_{a→b}(l_b) = min_{l_a} h(l_a) + V(l_a, l_b)`
//! where `h = D_a + Σ_{c ≠ b} m_{c→a}`. Sum-product at temperature `T`:
//! `m_{a→b}(l_b) = −T ln Σ_{l_a} exp(−(h(l_a) + V(l_a, l_b)) / T)`.

use crate::distance_transform::{linear_in_place, quadratic_into};
use crate::model::PairwiseTerm;

/// Per-worker scratch buffers, sized for the largest label count.
#[derive(Debug, Clone)]
pub(crate) struct Scratch {
    pub belief: Vec<f32>,
    pub h: Vec<f32>,
    pub msg: Vec<f32>,
    pub values: Vec<f32>,
    pub envelope_roots: Vec<usize>,
    pub envelope_bounds: Vec<f64>,
    /// `h` of up to [`BATCH`] links of one node, label-major, for batched distance transforms.
    pub batch: Vec<[f32; BATCH]>,
}

impl Scratch {
    pub fn new(max_labels: usize) -> Self {
        Self {
            belief: vec![0.0; max_labels],
            h: vec![0.0; max_labels],
            msg: vec![0.0; max_labels],
            values: vec![0.0; max_labels],
            envelope_roots: vec![0; max_labels],
            envelope_bounds: vec![0.0; max_labels + 1],
            batch: vec![[0.0; BATCH]; max_labels],
        }
    }
}

/// Most links of one node whose truncated-linear messages are computed together.
pub(crate) const BATCH: usize = 8;

/// Width of the manual accumulator arrays: LLVM keeps `[f32; LANES]` reductions in vector
/// registers, whereas a scalar compare-select reduction over floats would not vectorise.
const LANES: usize = 8;

/// `min(a, b)` for non-NaN inputs as a select, which compiles to one `minss`/`minps`
/// (`f32::min`'s NaN handling costs extra instructions, and a conditional store a branch).
#[inline(always)]
pub(crate) fn fmin(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

/// `max(a, b)` for non-NaN inputs as a select (see [`fmin`]).
#[inline(always)]
pub(crate) fn fmax(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// Smallest value (`+inf` for an empty slice).
#[inline]
pub(crate) fn min_of(values: &[f32]) -> f32 {
    let mut acc = [f32::INFINITY; LANES];
    let chunks = values.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a = fmin(*a, v);
        }
    }
    rest.iter()
        .chain(acc.iter())
        .fold(f32::INFINITY, |m, &v| fmin(v, m))
}

/// Smallest and largest value (`(+inf, -inf)` for an empty slice).
#[inline]
pub(crate) fn min_max_of(values: &[f32]) -> (f32, f32) {
    let mut lo = [f32::INFINITY; LANES];
    let mut hi = [f32::NEG_INFINITY; LANES];
    let chunks = values.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for ((l, h), &v) in lo.iter_mut().zip(hi.iter_mut()).zip(c) {
            *l = fmin(*l, v);
            *h = fmax(*h, v);
        }
    }
    let l = rest
        .iter()
        .chain(lo.iter())
        .fold(f32::INFINITY, |m, &v| fmin(v, m));
    let h = rest
        .iter()
        .chain(hi.iter())
        .fold(f32::NEG_INFINITY, |m, &v| fmax(v, m));
    (l, h)
}

/// `dst = fresh·(src − lo) + keep·prev`; returns the largest `|dst − prev|`.
#[inline]
pub(crate) fn blend(dst: &mut [f32], src: &[f32], prev: &[f32], lo: f32, fresh: f32, keep: f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    let mut dc = dst.chunks_exact_mut(LANES);
    let mut sc = src.chunks_exact(LANES);
    let mut pc = prev.chunks_exact(LANES);
    for ((d, s), p) in (&mut dc).zip(&mut sc).zip(&mut pc) {
        for (((d, &s), &p), a) in d.iter_mut().zip(s).zip(p).zip(acc.iter_mut()) {
            let v = fresh * (s - lo) + keep * p;
            *a = fmax(*a, (v - p).abs());
            *d = v;
        }
    }
    let mut change = 0.0f32;
    for ((d, &s), &p) in dc
        .into_remainder()
        .iter_mut()
        .zip(sc.remainder())
        .zip(pc.remainder())
    {
        let v = fresh * (s - lo) + keep * p;
        change = fmax(change, (v - p).abs());
        *d = v;
    }
    acc.iter().fold(change, |m, &v| fmax(v, m))
}

/// `dst = fresh·(src − lo) + keep·dst` in place; returns the largest change of `dst`.
#[inline]
pub(crate) fn blend_in_place(dst: &mut [f32], src: &[f32], lo: f32, fresh: f32, keep: f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    let mut dc = dst.chunks_exact_mut(LANES);
    let mut sc = src.chunks_exact(LANES);
    for (d, s) in (&mut dc).zip(&mut sc) {
        for ((d, &s), a) in d.iter_mut().zip(s).zip(acc.iter_mut()) {
            let p = *d;
            let v = fresh * (s - lo) + keep * p;
            *a = fmax(*a, (v - p).abs());
            *d = v;
        }
    }
    let mut change = 0.0f32;
    for (d, &s) in dc.into_remainder().iter_mut().zip(sc.remainder()) {
        let p = *d;
        let v = fresh * (s - lo) + keep * p;
        change = fmax(change, (v - p).abs());
        *d = v;
    }
    acc.iter().fold(change, |m, &v| fmax(v, m))
}

/// Min-sum message from `a` to `b`; `forward` = `a` is the edge's first endpoint.
/// Returns false if a closure produced a non-finite cost.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) fn min_sum(
    term: &PairwiseTerm,
    forward: bool,
    a: usize,
    b: usize,
    h: &[f32],
    out: &mut [f32],
    roots: &mut [usize],
    bounds: &mut [f64],
) -> bool {
    match term {
        PairwiseTerm::Matrix(m) => {
            // Both tables are laid out [l_a * K_b + l_b]: the inner loop runs over l_b.
            let table = if forward { m.data() } else { m.transposed() };
            matrix_min_convolution(table, h, out);
            true
        }
        PairwiseTerm::Closure(f) => {
            let mut finite = true;
            for (lb, o) in out.iter_mut().enumerate() {
                let mut best = f32::INFINITY;
                for (la, &hv) in h.iter().enumerate() {
                    let c = if forward { f(a, la, b, lb) } else { f(b, lb, a, la) };
                    finite &= c.is_finite();
                    let x = hv + c;
                    if x < best {
                        best = x;
                    }
                }
                *o = best;
            }
            finite
        }
        PairwiseTerm::TruncatedLinear { weight, truncation } => {
            out.copy_from_slice(h);
            linear_in_place(out, *weight);
            truncate(out, min_of(h) + truncation);
            true
        }
        PairwiseTerm::TruncatedQuadratic { weight, truncation } => {
            quadratic_into(h, *weight, out, roots, bounds);
            truncate(out, min_of(h) + truncation);
            true
        }
        PairwiseTerm::Potts { weight } => {
            let cap = min_of(h) + weight;
            for (o, &hv) in out.iter_mut().zip(h) {
                *o = fmin(hv, cap);
            }
            true
        }
    }
}

/// `out[b] = min_a h[a] + table[a * K_b + b]`, register-blocked: a block of `W` outputs is
/// kept in an accumulator array across all rows. The last block is shifted left to end at
/// `K_b` (overlapping the previous one), which is harmless for a min and avoids a scalar tail.
#[inline]
fn matrix_min_convolution(table: &[f32], h: &[f32], out: &mut [f32]) {
    let kb = out.len();
    if kb >= 2 * LANES {
        blocked_min_convolution::<{ 2 * LANES }>(table, h, out);
    } else if kb >= LANES {
        blocked_min_convolution::<LANES>(table, h, out);
    } else {
        out.fill(f32::INFINITY);
        for (row, &hv) in table.chunks_exact(kb).zip(h) {
            for (o, &c) in out.iter_mut().zip(row) {
                *o = fmin(hv + c, *o);
            }
        }
    }
}

#[inline]
fn blocked_min_convolution<const W: usize>(table: &[f32], h: &[f32], out: &mut [f32]) {
    let kb = out.len();
    let mut start = 0;
    loop {
        let block = start.min(kb - W);
        let mut acc = [f32::INFINITY; W];
        for (row, &hv) in table.chunks_exact(kb).zip(h) {
            let cols = &row[block..block + W];
            for (a, &c) in acc.iter_mut().zip(cols) {
                *a = fmin(hv + c, *a);
            }
        }
        out[block..block + W].copy_from_slice(&acc);
        if block + W >= kb {
            break;
        }
        start += W;
    }
}

#[inline]
fn truncate(out: &mut [f32], cap: f32) {
    for o in out.iter_mut() {
        *o = fmin(cap, *o);
    }
}

/// Sum-product message (negative-log domain) from `a` to `b` at `temperature`.
/// `values` is scratch of at least `h.len()` entries. Returns false on a non-finite cost.
#[allow(clippy::too_many_arguments)]
pub(crate) fn sum_product(
    term: &PairwiseTerm,
    forward: bool,
    a: usize,
    b: usize,
    h: &[f32],
    out: &mut [f32],
    temperature: f32,
    values: &mut [f32],
) -> bool {
    let ka = h.len();
    let values = &mut values[..ka];
    let mut finite = true;
    for (lb, o) in out.iter_mut().enumerate() {
        match term {
            PairwiseTerm::Matrix(m) => {
                // Column l_b of V over l_a, read contiguously from whichever table has it as a row.
                let table = if forward { m.transposed() } else { m.data() };
                let col = &table[lb * ka..(lb + 1) * ka];
                for ((v, &hv), &c) in values.iter_mut().zip(h).zip(col) {
                    *v = hv + c;
                }
            }
            _ => {
                for (la, (v, &hv)) in values.iter_mut().zip(h).enumerate() {
                    let c = if forward {
                        term.cost(a, la, b, lb)
                    } else {
                        term.cost(b, lb, a, la)
                    };
                    finite &= c.is_finite();
                    *v = hv + c;
                }
            }
        }
        let lo = min_of(values);
        let sum: f64 = values
            .iter()
            .map(|&v| f64::from(-(v - lo) / temperature).exp())
            .sum();
        *o = lo - temperature * (sum.ln() as f32);
    }
    finite
}

/// Truncated-linear min-sum messages of up to [`BATCH`] links at once. `hs[q][j]` holds
/// `h_j(q)` for link `j` (unused lanes: any finite value); on return it holds the message
/// `min(min_p h_j(p) + weight_j·|p − q|, min_p h_j(p) + truncation_j)`.
///
/// The linear distance transform is a chain of dependent add/min steps; running the links
/// side by side in vector lanes turns `links` latency chains into one.
pub(crate) fn truncated_linear_batch(
    hs: &mut [[f32; BATCH]],
    weight: &[f32; BATCH],
    truncation: &[f32; BATCH],
) {
    let Some(&first) = hs.first() else {
        return;
    };
    let mut lo = [f32::INFINITY; BATCH];
    for row in hs.iter() {
        for (l, &v) in lo.iter_mut().zip(row) {
            *l = fmin(v, *l);
        }
    }
    let mut run = first;
    for row in hs.iter_mut().skip(1) {
        for ((r, v), &w) in run.iter_mut().zip(row.iter_mut()).zip(weight) {
            *r = fmin(*r + w, *v);
            *v = *r;
        }
    }
    let mut run = hs.last().copied().unwrap_or(first);
    for row in hs.iter_mut().rev().skip(1) {
        for ((r, v), &w) in run.iter_mut().zip(row.iter_mut()).zip(weight) {
            *r = fmin(*r + w, *v);
            *v = *r;
        }
    }
    let mut cap = [0.0f32; BATCH];
    for ((c, &l), &t) in cap.iter_mut().zip(&lo).zip(truncation) {
        *c = l + t;
    }
    for row in hs.iter_mut() {
        for (v, &c) in row.iter_mut().zip(&cap) {
            *v = fmin(c, *v);
        }
    }
}
