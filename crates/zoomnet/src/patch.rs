//! The patch grid and the weighted patch representation (section 4.3.3, eq 4.8).
//!
//! An image is tiled by square patches of `size` pixels (the last row and column of
//! patches may reach past the image; pixels there are mirrored). The vector of a patch
//! holds the patch and a ring of `context` pixels from its neighbours — 4 x 4 and 8 x 8
//! in the thesis — each pixel weighted by the patch model
//!
//! ```text
//! f(x) = c                                      |x| <= t
//!        exp(-x² / (2 σ_p²)) / sqrt(2π σ_p²)    t < |x| <= p
//! ```
//!
//! with `|x|` the (Chebyshev) distance of the pixel centre from the patch centre,
//! `2t` the patch size and `p = t + context`. The weights enter as the diagonal of
//! `Σ₁⁻¹` in eq 4.3; the vector stores `sqrt(w) (I - mean)`, so that a plain Euclidean
//! distance between vectors is the weighted one. The patch's own mean is removed: the
//! structure, not the brightness, decides how far a patch can be enlarged.

use imaging::warp::reflect_index;
use ndarray::ArrayView2;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Parameters of the patch representation. `Default`: the thesis's 4 x 4 patch inside an
/// 8 x 8 window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PatchConfig {
    /// Patch side, pixels (default 4).
    pub size: usize,
    /// Ring of neighbouring pixels around the patch, pixels (default 2).
    pub context: usize,
    /// Weight `c` of the patch's own pixels (default 1).
    pub centre_weight: f32,
    /// Decay `σ_p` of the ring's weights, pixels (default 2).
    pub sigma: f32,
    /// Weight of the two scale-context entries appended to each vector (default 16;
    /// 0: none, the thesis's vector): the mean gradient magnitude over the 3 x 3 and the `(2R+1)²`
    /// surrounding patches, `R` = [`PatchConfig::context_radius`]. How busy the wider
    /// surroundings are tells a small image of fine structure from a large one of
    /// coarse structure, which a 4 x 4 patch cannot.
    pub context_weight: f32,
    /// `R`, in patches (default 4).
    pub context_radius: usize,
}

impl Default for PatchConfig {
    fn default() -> Self {
        Self {
            size: 4,
            context: 2,
            centre_weight: 1.0,
            sigma: 2.0,
            context_weight: 16.0,
            context_radius: 4,
        }
    }
}

impl PatchConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.size == 0 {
            return Err(Error::InvalidParameter {
                name: "patch size",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        crate::error::positive("centre_weight", self.centre_weight as f64)?;
        crate::error::positive("patch sigma", self.sigma as f64)?;
        Ok(())
    }

    /// Side of the window (patch and ring), pixels.
    pub fn window(&self) -> usize {
        self.size + 2 * self.context
    }

    /// Length of a patch vector.
    pub fn len(&self) -> usize {
        self.window() * self.window()
            + if self.context_weight > 0.0 {
                CONTEXT_ENTRIES
            } else {
                0
            }
    }

    /// Always false for a valid configuration.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The square roots of the eq 4.8 weights over the window, row-major.
    pub fn sqrt_weights(&self) -> Vec<f32> {
        let n = self.window();
        let centre = (n as f32 - 1.0) / 2.0;
        let t = self.size as f32 / 2.0;
        let s2 = self.sigma * self.sigma;
        let norm = 1.0 / (2.0 * std::f32::consts::PI * s2).sqrt();
        (0..n * n)
            .map(|k| {
                let (v, u) = (k / n, k % n);
                let x = (u as f32 - centre).abs().max((v as f32 - centre).abs());
                let w = if x <= t {
                    self.centre_weight
                } else {
                    norm * (-x * x / (2.0 * s2)).exp()
                };
                w.sqrt()
            })
            .collect()
    }
}

/// The patch tiling of an image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PatchGrid {
    /// Patch rows.
    pub rows: usize,
    /// Patch columns.
    pub cols: usize,
    /// Patch side, pixels.
    pub size: usize,
}

impl PatchGrid {
    /// The grid covering an image of `dim` (rows, cols) pixels: `ceil(dim / size)`.
    ///
    /// Errors: an empty image or a zero patch size.
    pub fn new(dim: (usize, usize), size: usize) -> Result<Self> {
        if dim.0 == 0 || dim.1 == 0 {
            return Err(Error::Empty { what: "image" });
        }
        if size == 0 {
            return Err(Error::InvalidParameter {
                name: "patch size",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        Ok(Self {
            rows: dim.0.div_ceil(size),
            cols: dim.1.div_ceil(size),
            size,
        })
    }

    /// Number of patches.
    pub fn len(&self) -> usize {
        self.rows * self.cols
    }

    /// Always false for a grid made by [`PatchGrid::new`].
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Scale-context entries per vector when enabled.
pub(crate) const CONTEXT_ENTRIES: usize = 2;

/// The scale-context entries of every patch of `grid` (see
/// [`PatchConfig::context_weight`]), already weighted.
pub(crate) fn context_features(
    img: &ArrayView2<'_, f32>,
    grid: PatchGrid,
    cfg: &PatchConfig,
) -> ndarray::Array2<[f32; CONTEXT_ENTRIES]> {
    let (h, w) = img.dim();
    let mut g = ndarray::Array2::<f32>::zeros((grid.rows, grid.cols));
    for y in 0..h {
        for x in 0..w {
            let gx = img[[y, (x + 1).min(w - 1)]] - img[[y, x.saturating_sub(1)]];
            let gy = img[[(y + 1).min(h - 1), x]] - img[[y.saturating_sub(1), x]];
            g[[y / grid.size, x / grid.size]] += 0.5 * gx.hypot(gy);
        }
    }
    let mean = |r: usize, c: usize, radius: usize| {
        let (r0, r1) = (r.saturating_sub(radius), (r + radius + 1).min(grid.rows));
        let (c0, c1) = (c.saturating_sub(radius), (c + radius + 1).min(grid.cols));
        let mut s = 0.0;
        for rr in r0..r1 {
            for cc in c0..c1 {
                s += g[[rr, cc]];
            }
        }
        s / ((r1 - r0) * (c1 - c0) * grid.size * grid.size) as f32
    };
    ndarray::Array2::from_shape_fn((grid.rows, grid.cols), |(r, c)| {
        [
            cfg.context_weight * mean(r, c, 1),
            cfg.context_weight * mean(r, c, cfg.context_radius),
        ]
    })
}

/// Writes the weighted vector of patch `(row, col)` of `img` into `out`
/// (`cfg.len()` values; `sqrt_w` from [`PatchConfig::sqrt_weights`]).
pub(crate) fn patch_vector(
    img: &ArrayView2<'_, f32>,
    row: usize,
    col: usize,
    cfg: &PatchConfig,
    sqrt_w: &[f32],
    context: Option<[f32; CONTEXT_ENTRIES]>,
    out: &mut [f32],
) {
    let (h, w) = img.dim();
    let n = cfg.window();
    let y0 = (row * cfg.size) as isize - cfg.context as isize;
    let x0 = (col * cfg.size) as isize - cfg.context as isize;
    let mut mean = 0.0f32;
    for v in 0..cfg.size {
        for u in 0..cfg.size {
            let y = reflect_index(y0 + (cfg.context + v) as isize, h);
            let x = reflect_index(x0 + (cfg.context + u) as isize, w);
            mean += img[[y, x]];
        }
    }
    mean /= (cfg.size * cfg.size) as f32;
    for (k, o) in out.iter_mut().enumerate().take(n * n) {
        let (v, u) = (k / n, k % n);
        let y = reflect_index(y0 + v as isize, h);
        let x = reflect_index(x0 + u as isize, w);
        *o = sqrt_w[k] * (img[[y, x]] - mean);
    }
    if let Some(ctx) = context {
        for (o, v) in out.iter_mut().skip(n * n).zip(ctx) {
            *o = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_follow_the_patch_model() {
        let cfg = PatchConfig::default();
        let w = cfg.sqrt_weights();
        assert_eq!(w.len(), 64);
        // the 4 x 4 centre has weight c = 1, the ring decays outwards
        assert_eq!(w[3 * 8 + 3], 1.0);
        assert_eq!(w[2 * 8 + 2], 1.0);
        assert!(w[8 + 1] < 1.0 && w[0] < w[8 + 1]);
        let grid = PatchGrid::new((10, 17), 4).unwrap();
        assert_eq!((grid.rows, grid.cols), (3, 5));
        assert!(PatchGrid::new((0, 4), 4).is_err());
    }

    #[test]
    fn vectors_ignore_brightness() {
        let cfg = PatchConfig::default();
        let w = cfg.sqrt_weights();
        let a = ndarray::Array2::from_shape_fn((16, 16), |(y, x)| ((x * 7 + y * 3) % 11) as f32);
        let b = a.mapv(|v| v + 50.0);
        let (mut va, mut vb) = (vec![0.0; 64], vec![0.0; 64]);
        patch_vector(&a.view(), 1, 2, &cfg, &w, None, &mut va);
        patch_vector(&b.view(), 1, 2, &cfg, &w, None, &mut vb);
        assert!(va.iter().zip(&vb).all(|(x, y)| (x - y).abs() < 1e-4));
        // the last patch reaches past the image: mirrored, still finite
        patch_vector(&a.view(), 3, 3, &cfg, &w, None, &mut va);
        assert!(va.iter().all(|v| v.is_finite()));
    }
}
