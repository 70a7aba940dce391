//! Block-wise dominant frequency and orientation (ch 5.3.1, "orientation and frequency
//! estimation"), for locating projected pixels (`procam`).
//!
//! The image is filtered with a bank of **even-symmetric** Gabor filters at
//! [`OrientationOptions::directions`] equally spaced directions in `[0, pi)` and at the
//! coarse frequencies. The image is cut into blocks; in each block the strength of a
//! filter is the mean absolute response over the block. Per block:
//!
//! 1. along each direction, the coarse frequency with the largest strength;
//! 2. the strongest direction, and the strongest one at least
//!    [`OrientationOptions::min_separation`] away from it (angles modulo pi);
//! 3. for these two directions, the frequency is refined on the fine grid (plus a
//!    Gaussian peak fit through the best fine frequency and its neighbours); the
//!    direction is refined by a Gaussian peak fit through the strengths of the
//!    neighbouring directions.
//!
//! A direction is that of the frequency vector, i.e. the **normal** of the lines, in
//! radians from the `x` axis towards `y` (down); frequencies in rad/pixel.
//!
//! ```
//! use localphase::orientation::{estimate_orientation, OrientationOptions};
//! use std::f64::consts::PI;
//! // two line gratings, normals at 0 and pi/2, 0.2 cycles/pixel
//! let w = 2.0 * PI * 0.2;
//! let img = ndarray::Array2::from_shape_fn((64, 64), |(y, x)| {
//!     (128.0 + 50.0 * (w * x as f64).cos() + 50.0 * (w * y as f64).cos()) as f32
//! });
//! let map = estimate_orientation(img.view(), &OrientationOptions::default())?;
//! let b = map.block(1, 1).ok_or(localphase::Error::Empty { what: "block (1, 1)" })?;
//! assert!((b.primary.omega - w).abs() < 0.03 && (b.secondary.omega - w).abs() < 0.03);
//! # Ok::<(), localphase::Error>(())
//! ```

use std::f64::consts::PI;

use ndarray::{Array2, ArrayView2, s};
use num_complex::Complex32;

use crate::bank::{BankOptions, GaborBank};
use crate::error::{Error, Result, positive, validate_image, within_nyquist};
use crate::gabor::GaborParams;

/// Parameters of [`estimate_orientation`].
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationOptions {
    /// Side of the square blocks, pixels (`>= 1`; the last row/column of blocks may be
    /// smaller). Default 32.
    pub block_size: usize,
    /// Number of equally spaced filter directions in `[0, pi)` (`>= 2`). Default 8 (ch 5.5).
    pub directions: usize,
    /// Coarse frequencies, rad/pixel. Default `2 pi x {0.17, 0.20, 0.23}` (ch 5.5's
    /// 0.17, 0.2, 0.23 cycles/pixel).
    pub coarse_omegas: Vec<f64>,
    /// Fine frequencies for the refinement, rad/pixel; empty skips refinement. Default
    /// `2 pi x {0.16, 0.17, ..., 0.24}` (ch 5.5).
    pub fine_omegas: Vec<f64>,
    /// Envelope width of the filters, pixels. Default 6 (about one cycle at 0.2 cycles/px
    /// per sigma: frequency resolution 1 / (sqrt 2 sigma) = 0.12 rad/px).
    pub sigma: f64,
    /// Smallest angle between the two reported directions, radians in `[0, pi/2]`.
    /// Default pi/4 (the two line sets are roughly orthogonal).
    pub min_separation: f64,
}

impl Default for OrientationOptions {
    fn default() -> Self {
        let cycles = |f: f64| 2.0 * PI * f;
        Self {
            block_size: 32,
            directions: 8,
            coarse_omegas: [0.17, 0.20, 0.23].into_iter().map(cycles).collect(),
            fine_omegas: (16..=24).map(|k| cycles(k as f64 / 100.0)).collect(),
            sigma: 6.0,
            min_separation: PI / 4.0,
        }
    }
}

impl OrientationOptions {
    fn validate(&self) -> Result<()> {
        if self.block_size == 0 {
            return Err(Error::InvalidParameter {
                name: "block_size",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        if self.directions < 2 {
            return Err(Error::InvalidParameter {
                name: "directions",
                value: self.directions as f64,
                reason: "must be >= 2",
            });
        }
        if self.coarse_omegas.is_empty() {
            return Err(Error::Empty {
                what: "coarse_omegas",
            });
        }
        for &w in self.coarse_omegas.iter().chain(&self.fine_omegas) {
            positive("omega", w)?;
            within_nyquist("omega", w)?;
        }
        positive("sigma", self.sigma)?;
        if !(0.0..=PI / 2.0).contains(&self.min_separation) {
            return Err(Error::InvalidParameter {
                name: "min_separation",
                value: self.min_separation,
                reason: "must be in [0, pi/2]",
            });
        }
        Ok(())
    }

    fn direction(&self, d: usize) -> f64 {
        d as f64 * PI / self.directions as f64
    }
}

/// One dominant direction of a block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DirectionEstimate {
    /// Direction of the frequency vector (normal to the lines), radians in `[0, pi)`.
    pub direction: f64,
    /// Angular frequency, rad/pixel (period `2 pi / omega` pixels).
    pub omega: f64,
    /// Mean absolute even-filter response over the block (0..255 scale): how strongly
    /// the block holds this grating.
    pub strength: f64,
}

/// The two dominant directions of one block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockEstimate {
    /// Column of the block's top-left pixel.
    pub x0: usize,
    /// Row of the block's top-left pixel.
    pub y0: usize,
    /// Block width, pixels.
    pub width: usize,
    /// Block height, pixels.
    pub height: usize,
    /// The strongest direction.
    pub primary: DirectionEstimate,
    /// The strongest direction at least `min_separation` away from the primary.
    pub secondary: DirectionEstimate,
}

/// Block estimates in row-major block order.
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationMap {
    /// Number of block columns.
    pub blocks_x: usize,
    /// Number of block rows.
    pub blocks_y: usize,
    /// `blocks_x * blocks_y` estimates, row-major.
    pub blocks: Vec<BlockEstimate>,
}

impl OrientationMap {
    /// The estimate of block column `bx`, row `by`.
    pub fn block(&self, bx: usize, by: usize) -> Option<&BlockEstimate> {
        if bx >= self.blocks_x {
            return None;
        }
        self.blocks.get(by * self.blocks_x + bx)
    }
}

/// Mean |re| of each response over each block: `[filter][block]`.
fn block_strengths(responses: &[Array2<Complex32>], rects: &[(usize, usize, usize, usize)]) -> Vec<Vec<f64>> {
    responses
        .iter()
        .map(|r| {
            rects
                .iter()
                .map(|&(x0, y0, w, h)| {
                    let blk = r.slice(s![y0..y0 + h, x0..x0 + w]);
                    blk.iter().map(|z| z.re.abs() as f64).sum::<f64>() / (w * h) as f64
                })
                .collect()
        })
        .collect()
}

/// Strengths below this fraction of the peak are floored before taking logarithms: the
/// leakage of other structure keeps real strengths above it anyway.
const LOG_FLOOR: f64 = 1e-6;

/// Peak offset in `[-0.5, 0.5]` (grid steps) of the Gaussian through `(-1, a), (0, b),
/// (1, c)` (a parabola through the logarithms: a Gabor filter's tuning curves in
/// frequency and in direction are Gaussian), when `b` is a strict local maximum; else 0.
fn parabola_peak(a: f64, b: f64, c: f64) -> f64 {
    if !(b > a && b > c) {
        return 0.0;
    }
    let floor = b * LOG_FLOOR;
    let (a, b, c) = (a.max(floor).ln(), b.ln(), c.max(floor).ln());
    let den = a - 2.0 * b + c;
    if b > a && b > c && den < 0.0 {
        (0.5 * (a - c) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// Angular distance of two directions modulo pi.
fn angle_distance(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(PI);
    d.min(PI - d)
}

/// Estimates the two dominant directions and frequencies of every block (see the
/// module docs). Errors: empty or non-finite image, invalid options.
pub fn estimate_orientation(
    img: ArrayView2<'_, f32>,
    options: &OrientationOptions,
) -> Result<OrientationMap> {
    validate_image(img, "image")?;
    options.validate()?;
    let (h, w) = img.dim();
    let bs = options.block_size;
    let (blocks_x, blocks_y) = (w.div_ceil(bs), h.div_ceil(bs));
    let rects: Vec<(usize, usize, usize, usize)> = (0..blocks_y)
        .flat_map(|by| (0..blocks_x).map(move |bx| (bx * bs, by * bs)))
        .map(|(x0, y0)| (x0, y0, bs.min(w - x0), bs.min(h - y0)))
        .collect();
    let nd = options.directions;
    let nc = options.coarse_omegas.len();
    let filter = |d: usize, omega: f64| {
        GaborParams::oriented(omega, options.direction(d), options.sigma, options.sigma).even()
    };

    // coarse bank: filter index d * nc + f
    let coarse: Vec<GaborParams> = (0..nd)
        .flat_map(|d| options.coarse_omegas.iter().map(move |&om| filter(d, om)))
        .collect();
    let bank = GaborBank::new(&coarse, BankOptions::default())?;
    let strength = block_strengths(&bank.filter(img)?, &rects);

    // per block: best coarse frequency per direction, then the two directions
    struct Pick {
        d1: usize,
        d2: usize,
        best_f: Vec<usize>,
        score: Vec<f64>,
    }
    let picks: Vec<Pick> = (0..rects.len())
        .map(|b| {
            let mut best_f = vec![0usize; nd];
            let mut score = vec![0.0f64; nd];
            for d in 0..nd {
                for f in 0..nc {
                    let v = strength[d * nc + f][b];
                    if v > score[d] {
                        score[d] = v;
                        best_f[d] = f;
                    }
                }
            }
            let d1 = (0..nd).fold(0, |acc, d| if score[d] > score[acc] { d } else { acc });
            let far = |d: usize| {
                angle_distance(options.direction(d), options.direction(d1)) >= options.min_separation - 1e-12
            };
            let d2 = (0..nd)
                .filter(|&d| d != d1 && far(d))
                .fold(None, |acc: Option<usize>, d| match acc {
                    Some(a) if score[a] >= score[d] => Some(a),
                    _ => Some(d),
                });
            Pick {
                d1,
                d2: d2.unwrap_or((d1 + nd / 2) % nd),
                best_f,
                score,
            }
        })
        .collect();

    // refinement bank over the directions any block picked
    let mut used = vec![false; nd];
    for p in &picks {
        used[p.d1] = true;
        used[p.d2] = true;
    }
    let fine = &options.fine_omegas;
    let nf = fine.len();
    let fine_dirs: Vec<usize> = (0..nd).filter(|&d| used[d]).collect();
    let fine_strength = if nf > 0 {
        let params: Vec<GaborParams> = fine_dirs
            .iter()
            .flat_map(|&d| fine.iter().map(move |&om| filter(d, om)))
            .collect();
        let bank = GaborBank::new(&params, BankOptions::default())?;
        Some(block_strengths(&bank.filter(img)?, &rects))
    } else {
        None
    };

    let estimate = |b: usize, p: &Pick, d: usize| -> DirectionEstimate {
        let (prev, next) = ((d + nd - 1) % nd, (d + 1) % nd);
        let step = PI / nd as f64;
        let direction = (options.direction(d)
            + step * parabola_peak(p.score[prev], p.score[d], p.score[next]))
        .rem_euclid(PI);
        let coarse = DirectionEstimate {
            direction,
            omega: options.coarse_omegas[p.best_f[d]],
            strength: p.score[d],
        };
        let (Some(fs), Some(row)) = (&fine_strength, fine_dirs.iter().position(|&x| x == d)) else {
            return coarse;
        };
        let vals: Vec<f64> = (0..nf).map(|f| fs[row * nf + f][b]).collect();
        let k = (0..nf).fold(0, |acc, f| if vals[f] > vals[acc] { f } else { acc });
        let mut omega = fine[k];
        if k > 0 && k + 1 < nf {
            // fine grids are meant to be uniform; the fit uses the local spacing
            let off = parabola_peak(vals[k - 1], vals[k], vals[k + 1]);
            omega += off
                * if off < 0.0 {
                    fine[k] - fine[k - 1]
                } else {
                    fine[k + 1] - fine[k]
                };
        }
        DirectionEstimate {
            direction,
            omega,
            strength: vals[k],
        }
    };
    let blocks = rects
        .iter()
        .zip(&picks)
        .enumerate()
        .map(|(b, (&(x0, y0, bw, bh), p))| BlockEstimate {
            x0,
            y0,
            width: bw,
            height: bh,
            primary: estimate(b, p, p.d1),
            secondary: estimate(b, p, p.d2),
        })
        .collect();
    Ok(OrientationMap {
        blocks_x,
        blocks_y,
        blocks,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gratings(h: usize, w: usize, t1: f64, w1: f64, t2: f64, w2: f64) -> Array2<f32> {
        Array2::from_shape_fn((h, w), |(y, x)| {
            let (x, y) = (x as f64, y as f64);
            (128.0
                + 50.0 * (w1 * (x * t1.cos() + y * t1.sin())).cos()
                + 40.0 * (w2 * (x * t2.cos() + y * t2.sin())).cos()) as f32
        })
    }

    #[test]
    fn finds_both_gratings_in_every_interior_block() {
        let (t1, w1) = (0.15, 2.0 * PI * 0.195);
        let (t2, w2) = (0.15 + PI / 2.0, 2.0 * PI * 0.215);
        let img = gratings(128, 128, t1, w1, t2, w2);
        let map = estimate_orientation(img.view(), &OrientationOptions::default()).unwrap();
        assert_eq!((map.blocks_x, map.blocks_y), (4, 4));
        for by in 1..3 {
            for bx in 1..3 {
                let b = map.block(bx, by).unwrap();
                // the stronger grating (amplitude 50) is primary
                for (est, t, w) in [(b.primary, t1, w1), (b.secondary, t2, w2)] {
                    assert!(
                        angle_distance(est.direction, t) < 0.08,
                        "{bx},{by}: {est:?} vs {t}"
                    );
                    assert!((est.omega - w).abs() < 0.03, "{bx},{by}: {est:?} vs {w}");
                }
                assert!(b.primary.strength > b.secondary.strength);
            }
        }
    }

    #[test]
    fn flat_image_has_no_strength_and_bad_options_fail() {
        let flat = Array2::from_elem((40, 40), 100.0f32);
        let map = estimate_orientation(flat.view(), &OrientationOptions::default()).unwrap();
        assert!(map.blocks.iter().all(|b| b.primary.strength < 1e-3));
        assert!(map.block(2, 0).is_none());
        let bad = OrientationOptions {
            directions: 1,
            ..OrientationOptions::default()
        };
        assert!(estimate_orientation(flat.view(), &bad).is_err());
        let bad = OrientationOptions {
            coarse_omegas: vec![4.0],
            ..OrientationOptions::default()
        };
        assert!(matches!(
            estimate_orientation(flat.view(), &bad),
            Err(Error::AboveNyquist { .. })
        ));
        let bad = OrientationOptions {
            sigma: 0.0,
            ..OrientationOptions::default()
        };
        assert!(estimate_orientation(flat.view(), &bad).is_err());
        assert!(
            estimate_orientation(
                Array2::<f32>::zeros((0, 3)).view(),
                &OrientationOptions::default()
            )
            .is_err()
        );
    }
}
