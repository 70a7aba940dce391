//! Sampling a high-resolution image at real positions (the warp `F_k` and decimation
//! `D_k` of eq 2.32 fused into one interpolation) and the exact adjoint of that
//! sampling as a scatter.
//!
//! A sample at `(x, y)` is `Σ_ij wy_j wx_i img[clamp(y0 + j), clamp(x0 + i)]` with the
//! 1-D weights of the chosen kernel and a replicate border; the adjoint adds
//! `r wy_j wx_i` into exactly the same cells, so the pair is transposed to rounding.

use imaging::warp::{Interpolation, keys_weights};

/// The up-to-four taps of one axis: indices (clamped), weights, count, and whether the
/// indices are consecutive (`idx[i] = idx[0] + i`, the common interior case, read as
/// one slice).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Taps {
    idx: [usize; 4],
    w: [f32; 4],
    n: usize,
    consecutive: bool,
}

/// `floor(p)` as an integer without a libm call (the baseline x86-64 target has no
/// rounding instruction); exact for every `|p| < 2^52`, saturating beyond.
#[inline]
fn floor_index(p: f64) -> isize {
    let i = p as isize;
    if (i as f64) > p { i - 1 } else { i }
}

impl Taps {
    /// The taps for position `p` on an axis of `len >= 1` samples.
    #[inline(always)]
    pub(crate) fn new(p: f64, len: usize, interp: Interpolation) -> Taps {
        let last = len as isize - 1;
        let clamp = |i: isize| i.clamp(0, last) as usize;
        match interp {
            Interpolation::Nearest => Taps {
                idx: [clamp(p.round() as isize), 0, 0, 0],
                w: [1.0, 0.0, 0.0, 0.0],
                n: 1,
                consecutive: true,
            },
            Interpolation::Bilinear => {
                let i = floor_index(p);
                let t = (p - i as f64) as f32;
                Taps {
                    idx: [clamp(i), clamp(i + 1), 0, 0],
                    w: [1.0 - t, t, 0.0, 0.0],
                    n: 2,
                    consecutive: i >= 0 && i < last,
                }
            }
            Interpolation::Bicubic => {
                let i = floor_index(p);
                Taps {
                    idx: [clamp(i - 1), clamp(i), clamp(i + 1), clamp(i + 2)],
                    w: keys_weights((p - i as f64) as f32),
                    n: 4,
                    consecutive: i >= 1 && i + 2 <= last,
                }
            }
        }
    }

    #[inline]
    fn iter(&self) -> impl Iterator<Item = (usize, f32)> + '_ {
        self.idx[..self.n]
            .iter()
            .copied()
            .zip(self.w[..self.n].iter().copied())
    }
}

/// `img(x, y)` by the taps of both axes (gather); `img` is row-major with `width`
/// columns (the taps are clamped into range by [`Taps::new`]).
#[inline]
pub(crate) fn gather(img: &[f32], width: usize, tx: &Taps, ty: &Taps) -> f32 {
    let mut acc = 0.0;
    if tx.consecutive {
        let (x0, n) = (tx.idx[0], tx.n);
        for (iy, wy) in ty.iter() {
            let row = &img[iy * width + x0..iy * width + x0 + n];
            let r: f32 = row.iter().zip(&tx.w[..n]).map(|(v, w)| v * w).sum();
            acc += wy * r;
        }
        return acc;
    }
    for (iy, wy) in ty.iter() {
        let row = &img[iy * width..(iy + 1) * width];
        let mut r = 0.0;
        for (ix, wx) in tx.iter() {
            r += wx * row[ix];
        }
        acc += wy * r;
    }
    acc
}

/// Adds `value` spread by the taps into `acc` (the transpose of [`gather`]).
#[inline]
pub(crate) fn scatter(acc: &mut [f32], width: usize, tx: &Taps, ty: &Taps, value: f32) {
    if tx.consecutive {
        let (x0, n) = (tx.idx[0], tx.n);
        for (iy, wy) in ty.iter() {
            let v = wy * value;
            let row = &mut acc[iy * width + x0..iy * width + x0 + n];
            row.iter_mut().zip(&tx.w[..n]).for_each(|(a, w)| *a += w * v);
        }
        return;
    }
    for (iy, wy) in ty.iter() {
        let v = wy * value;
        let row = &mut acc[iy * width..(iy + 1) * width];
        for (ix, wx) in tx.iter() {
            row[ix] += wx * v;
        }
    }
}
