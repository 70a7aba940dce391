//! Blind estimation of per-frame, spatially varying Gaussian blur.
//!
//! Frames of a burst are often not blurred alike: focus breathes, the lens softens
//! towards the corners differently as the camera moves, a frame carries a little motion
//! blur. A single PSF then leaves a model error that grows with the image's detail
//! (thesis 3.7.3, set 2). This module estimates, from the frames and a first
//! reconstruction `x̂`, a smooth Gaussian blur field `σ_k(p)` per frame on the
//! reference's HR grid, which [`crate::operator::Operator::set_blur_field`] turns into
//! the imaging model `y_k = D_k F_k B_{σ_k} x`.
//!
//! # Method
//!
//! With the configured Gaussian PSF of sigma `σ₀`, the frames are predicted from `x̂`
//! under uniform Gaussian PSFs of sigma `s_j = σ₀ r_j` for ratios `r_j` spaced
//! geometrically in `[min_ratio, max_ratio]`. On each frame's grid of square tiles of
//! [`BlurFieldConfig::tile`] LR pixels the weighted mean squared prediction error
//! `E_kt(s_j)` is computed; its minimum, refined by a parabola through the three
//! neighbouring candidates in the variance `v = s²`, is the tile's blur variance
//! `v̂_kt`. Noise adds a constant to `E_kt` and so does not move the minimum.
//!
//! # What the data determine
//!
//! `x̂` comes from a reconstruction under `σ₀`. Where the frames are, on average,
//! blurrier than `σ₀`, `x̂` comes out smoother than the scene by just that much
//! (Gaussians compose by adding variances), so every frame's `v̂` there is low by the
//! same amount: the blur *common to all frames* at a location trades off against the
//! sharpness of the scene and is not identifiable from the data (with a PSF that
//! leaves little aliasing, any sharper or softer scene explains the frames equally
//! well). What the data do determine is each frame's blur *relative to the others*.
//! The absolute level is therefore kept from the caller's PSF: `v_kt = σ₀² + v̂_kt -
//! v̄`, with `v̄` the mean of `v̂` over all tiles of all frames (weighted by the tiles'
//! data); further estimate-and-solve rounds cannot recover the common part either.
//! Tile values are smoothed by a 3 x 3 binomial filter weighted by the tiles' data and
//! read at every HR pixel by bilinear interpolation in the frame's coordinates.
//!
//! # How much the fields explain
//!
//! The estimate also reports how much of the frames' misfit the variation explains
//! ([`BlurFields::explained`]):
//!
//! ```text
//! explained = 1 - E(ṽ) / E(v_A),   E(v) = Σ_k Σ_t E_kt(v_kt)
//! ```
//!
//! with `ṽ` the smoothed tile variances (before the level shift), `v_A` the single
//! variance that minimises `Σ_k Σ_t E_kt` (the best uniform blur for `x̂`) and
//! `E_kt(v)` read from the parabola through the three candidates nearest `v`. Noise
//! adds to both misfits, so noisy bursts explain less for the same variation. It
//! measures the fit, not the benefit (below), so it is a diagnostic, not a switch.
//!
//! # Measured
//!
//! `examples/calibrate_blur_field.rs`: bursts of 8 frames of the `mixed`, `foliage`,
//! `text` and `texture` scenes (240 x 240 HR, magnification 1.8, affine motion, noise
//! σ 1 and 6), each frame with its own smooth random blur field spanning σ 1.25–2.25
//! HR px, reconstructed by the recommended MAP with the mid-range PSF: the geometric
//! mean of `eps_re / bicubic` goes from 0.624 with the single PSF to 0.584 with
//! estimated fields (per burst −1.4 % to −13.4 %; least on `texture` and at σ 6). With
//! uniform blur (σ 1.5, `calibrate_blur_field 1.5 1.5 16`) it stays 0.575 (per burst
//! −0.3 % to +0.1 %). The fraction explained is 0.016–0.81 with varying blur (least
//! on `texture` and `foliage` at σ 6) and 0.002–0.066 with uniform blur.
//!
//! On photographs (`xtask/studies/psf_photos.py --policies auto --cli-args
//! --blur-field --compare-args ""`: 120 bursts made by OpenCV with one blur per burst,
//! the PSF estimated blindly; 102 of them with a PSF not estimated as no blur) the
//! fields changed single bursts by −5.1 % to +6.1 % (37 better and 23 worse by more
//! than 0.2 %) and left the geometric mean at 0.668. The fraction explained (−0.08 to 0.14) did not tell the bursts they helped
//! from those they hurt: its largest values came from unblurred, aliased bursts. So the fields
//! stay an option (the CLI's `--blur-field`), not a default. On the thesis's set 2 see
//! `docs/results/superres.md`. The estimation costs one forward
//! pass per candidate and one more solve, whose forward and adjoint passes blur once
//! per level of the burst's shared blur stack.

use imaging::Image;
use imaging::geometry::Transform;
use ndarray::Array2;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::frames::{check_image, validate_frames};
use crate::operator::{Operator, OperatorConfig};
use crate::psf::{Kernel, Psf, blur};

/// Parameters of [`estimate_blur_fields`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlurFieldConfig {
    /// Smallest candidate sigma relative to the configured PSF's (> 0). Default 0.6.
    pub min_ratio: f64,
    /// Largest candidate sigma relative to the configured PSF's (> `min_ratio`).
    /// Default 1.6.
    pub max_ratio: f64,
    /// Number of candidate sigmas, spaced geometrically (>= 3). Default 11.
    pub candidates: usize,
    /// Side of the square tiles (LR pixels, >= 4) on which the blur is measured.
    /// Default 16 (256 samples per tile; with the 3 x 3 smoothing the field resolves
    /// variations over about 50 LR pixels). Chosen on bursts of the `mixed`,
    /// `foliage`, `text` and `texture` scenes (module docs): 24 and 32 were 1 % and
    /// 2 % worse with varying blur.
    pub tile: usize,
    /// Tiles whose prediction error changes by less than this fraction over the
    /// candidates (flat, untextured areas, where the blur is not observable) are left
    /// out (>= 0). Default 1e-3.
    pub min_contrast: f64,
    /// Estimate-and-solve rounds in [`crate::reconstruct_with`] (>= 1). Default 1:
    /// the identifiable part, the frames' blur relative to each other, is found in the
    /// first; later rounds refine it from a better `x̂` at the cost of a solve each.
    pub rounds: usize,
}

impl Default for BlurFieldConfig {
    fn default() -> Self {
        Self {
            min_ratio: 0.6,
            max_ratio: 1.6,
            candidates: 11,
            tile: 16,
            min_contrast: 1e-3,
            rounds: 1,
        }
    }
}

impl BlurFieldConfig {
    /// Checks the parameters (typed errors on bad values).
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value: f64, reason| Err(Error::InvalidParameter { name, value, reason });
        if !(self.min_ratio.is_finite() && self.min_ratio > 0.0) {
            return bad("blur field min_ratio", self.min_ratio, "must be finite and > 0");
        }
        if !(self.max_ratio.is_finite() && self.max_ratio > self.min_ratio) {
            return bad(
                "blur field max_ratio",
                self.max_ratio,
                "must be finite and > min_ratio",
            );
        }
        if self.candidates < 3 {
            return bad("blur field candidates", self.candidates as f64, "must be >= 3");
        }
        if self.tile < 4 {
            return bad("blur field tile", self.tile as f64, "must be >= 4 LR pixels");
        }
        if !(self.min_contrast.is_finite() && self.min_contrast >= 0.0) {
            return bad(
                "blur field min_contrast",
                self.min_contrast,
                "must be finite and >= 0",
            );
        }
        if self.rounds == 0 {
            return bad("blur field rounds", 0.0, "must be >= 1");
        }
        Ok(())
    }

    /// The candidate sigmas for a PSF of sigma `sigma0`.
    fn sigmas(&self, sigma0: f64) -> Vec<f64> {
        let n = self.candidates;
        let step = (self.max_ratio / self.min_ratio).ln() / (n - 1) as f64;
        (0..n)
            .map(|j| sigma0 * self.min_ratio * (step * j as f64).exp())
            .collect()
    }
}

/// The result of [`estimate_blur_fields`].
#[derive(Debug, Clone)]
pub struct BlurFields {
    /// One field per frame: the whole Gaussian PSF's sigma (HR pixels) at every pixel
    /// of the reference's HR grid.
    pub fields: Vec<Image>,
    /// Fraction of the frames' prediction misfit under the best single blur that the
    /// fields' variation explains (module docs; at most 1, near 0 or below when the
    /// frames are blurred alike).
    pub explained: f64,
}

/// Per frame: the tile grid's shape and, per tile, the data weight and the prediction
/// error of every candidate.
struct TileErrors {
    rows: usize,
    cols: usize,
    /// `weight[t]`, `error[t * candidates + j]`.
    weight: Vec<f64>,
    error: Vec<f64>,
}

/// The sigma of the configured PSF, which must be Gaussian.
pub(crate) fn gaussian_sigma(psf: &Psf) -> Result<f64> {
    match *psf {
        Psf::Gaussian { sigma } if sigma.is_finite() && sigma > 0.0 => Ok(sigma),
        _ => Err(Error::InvalidParameter {
            name: "PSF for blur-field estimation",
            value: f64::NAN,
            reason: "must be a Gaussian with sigma > 0",
        }),
    }
}

/// Estimates one blur field per frame (sigma in HR pixels on the reference's HR grid,
/// the whole Gaussian PSF of that frame: use it with `Psf::None` in the operator) from
/// the frames, their transforms (reference LR -> frame LR), optional gain fields,
/// per-pixel data weights (0 = unused) and a reconstruction `x` on the HR grid, and
/// how much of the frames' misfit they explain ([`BlurFields::explained`]).
/// `config.psf` must be Gaussian; its sigma sets the fields' mean level.
#[allow(clippy::too_many_arguments)]
pub fn estimate_blur_fields(
    frames: &[Image],
    transforms: &[Transform],
    reference: usize,
    gains: Option<&[Option<Image>]>,
    weights: &[Array2<f32>],
    x: &Image,
    operator: &OperatorConfig,
    config: &BlurFieldConfig,
) -> Result<BlurFields> {
    config.validate()?;
    let sigma0 = gaussian_sigma(&operator.psf)?;
    validate_frames(frames, reference)?;
    check_image(x.view(), "estimate", 0)?;
    if transforms.len() != frames.len() || weights.len() != frames.len() {
        return Err(Error::SizeMismatch {
            what: "frames, transforms and weights",
            expected: (frames.len(), frames.len()),
            got: (transforms.len(), weights.len()),
        });
    }
    let dims: Vec<_> = frames.iter().map(|f| f.dim()).collect();
    for (w, d) in weights.iter().zip(&dims) {
        if w.dim() != *d {
            return Err(Error::SizeMismatch {
                what: "weight map vs frame",
                expected: *d,
                got: w.dim(),
            });
        }
    }
    // one blur-free operator; each candidate PSF is applied to `x` before it
    let sampler = Operator::new(
        dims[reference],
        &dims,
        transforms,
        gains,
        &OperatorConfig {
            psf: Psf::None,
            ..*operator
        },
    )?;
    let hr = sampler.hr_dim();
    if hr != x.dim() {
        return Err(Error::SizeMismatch {
            what: "estimate vs HR grid",
            expected: hr,
            got: x.dim(),
        });
    }
    let tile = config.tile;
    let sigmas = config.sigmas(sigma0);
    let nc = sigmas.len();
    let mut tiles: Vec<TileErrors> = dims
        .iter()
        .map(|&(h, w)| {
            let (rows, cols) = (h.div_ceil(tile), w.div_ceil(tile));
            TileErrors {
                rows,
                cols,
                weight: vec![0.0; rows * cols],
                error: vec![0.0; rows * cols * nc],
            }
        })
        .collect();
    for (j, &s) in sigmas.iter().enumerate() {
        let blurred = blur(x.view(), &Kernel::new(&Psf::Gaussian { sigma: s })?);
        let pred = sampler.forward_unchecked(blurred.view());
        tiles
            .par_iter_mut()
            .zip(pred.par_iter())
            .zip(frames.par_iter().zip(weights.par_iter()))
            .for_each(|((t, p), (y, w))| {
                for ((r, c), &wv) in w.indexed_iter() {
                    if wv <= 0.0 {
                        continue;
                    }
                    let i = (r / tile) * t.cols + c / tile;
                    let e = f64::from(p[[r, c]] - y[[r, c]]);
                    t.error[i * nc + j] += f64::from(wv) * e * e;
                    if j == 0 {
                        t.weight[i] += f64::from(wv);
                    }
                }
            });
    }

    // per tile: the variance at the minimum of the error curve
    let vars: Vec<f64> = sigmas.iter().map(|s| s * s).collect();
    let mut estimates: Vec<Vec<f64>> = Vec::with_capacity(tiles.len());
    for t in &mut tiles {
        let mut est = Vec::with_capacity(t.weight.len());
        for i in 0..t.weight.len() {
            let curve = &t.error[i * nc..(i + 1) * nc];
            let (lo, hi) = curve
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(a, b), &e| (a.min(e), b.max(e)));
            // a tile without texture says nothing about the blur
            if hi - lo <= config.min_contrast * lo || !hi.is_finite() {
                t.weight[i] = 0.0;
            }
            est.push(minimum_variance(curve, &vars));
        }
        estimates.push(est);
    }
    // the mean level stays the caller's (module docs)
    let (mut sum, mut wsum) = (0.0, 0.0);
    for (t, e) in tiles.iter().zip(&estimates) {
        for (&w, &v) in t.weight.iter().zip(e) {
            sum += w * v;
            wsum += w;
        }
    }
    if wsum <= 0.0 {
        return Err(Error::NoUsableFrames("no data for blur-field estimation"));
    }
    let explained = explained_fraction(&tiles, &estimates, &vars);
    let shift = sigma0 * sigma0 - sum / wsum;
    let (vmin, vmax) = (vars[0], vars[nc - 1]);
    for e in &mut estimates {
        for v in e.iter_mut() {
            *v = (*v + shift).clamp(vmin, vmax);
        }
    }

    // smooth the tile grids and read them at every HR pixel of the reference grid
    let scale = operator.scale;
    let fields = tiles
        .par_iter()
        .zip(estimates.par_iter())
        .zip(transforms.par_iter())
        .map(|((t, e), tr)| {
            let smooth = smooth_tiles(t, e);
            let m = tr.matrix();
            Array2::from_shape_fn(hr, |(yy, xx)| {
                // HR pixel -> reference LR -> frame LR -> tile coordinates
                let xr = (xx as f64 + 0.5) / scale - 0.5;
                let yr = (yy as f64 + 0.5) / scale - 0.5;
                let wz = m[2][0] * xr + m[2][1] * yr + m[2][2];
                let xk = (m[0][0] * xr + m[0][1] * yr + m[0][2]) / wz;
                let yk = (m[1][0] * xr + m[1][1] * yr + m[1][2]) / wz;
                let tx = (xk + 0.5) / tile as f64 - 0.5;
                let ty = (yk + 0.5) / tile as f64 - 0.5;
                bilinear(&smooth, t.rows, t.cols, ty, tx).max(0.0).sqrt() as f32
            })
        })
        .collect();
    Ok(BlurFields { fields, explained })
}

/// `1 - E(ṽ) / E(v_A)` over the tiles with data (module docs): `ṽ` the smoothed tile
/// variances `estimates`, `v_A` the minimum of the summed error curve.
fn explained_fraction(tiles: &[TileErrors], estimates: &[Vec<f64>], vars: &[f64]) -> f64 {
    let nc = vars.len();
    let mut total = vec![0.0; nc];
    for t in tiles {
        for (i, _) in t.weight.iter().enumerate().filter(|(_, w)| **w > 0.0) {
            for (s, e) in total.iter_mut().zip(&t.error[i * nc..(i + 1) * nc]) {
                *s += e;
            }
        }
    }
    let uniform = minimum_variance(&total, vars);
    let (mut single, mut varying) = (0.0, 0.0);
    for (t, e) in tiles.iter().zip(estimates) {
        let smooth = smooth_tiles(t, e);
        for (i, _) in t.weight.iter().enumerate().filter(|(_, w)| **w > 0.0) {
            let curve = &t.error[i * nc..(i + 1) * nc];
            single += error_at(curve, vars, uniform);
            varying += error_at(curve, vars, smooth[i]);
        }
    }
    if single > 0.0 && varying.is_finite() {
        1.0 - varying / single
    } else {
        0.0
    }
}

/// The error curve `err` over candidate variances `vars` at `v`, read from the
/// parabola through the three candidates nearest `v` (`vars` ascending, at least 3).
fn error_at(err: &[f64], vars: &[f64], v: f64) -> f64 {
    let j = vars.partition_point(|&x| x < v).clamp(1, vars.len() - 2);
    Parabola::through(err, vars, j).at(v)
}

/// The variance at the minimum of the error curve `err` over candidate variances
/// `vars`, refined by a parabola through the minimum and its neighbours (the end
/// candidate when the minimum is at an end of the range or the curve is not convex).
fn minimum_variance(err: &[f64], vars: &[f64]) -> f64 {
    let Some((j, _)) = err.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)) else {
        return f64::NAN;
    };
    if j == 0 || j + 1 >= err.len() {
        return vars[j];
    }
    let p = Parabola::through(err, vars, j);
    if p.curv.is_nan() || p.curv <= 0.0 {
        return vars[j];
    }
    // p'(v) = 0
    (0.5 * (p.x0 + p.x1) - p.d01 / (2.0 * p.curv)).clamp(p.x0, vars[j + 1])
}

/// The parabola through the error curve at candidates `j - 1`, `j`, `j + 1`, in
/// Newton form `p(v) = e0 + d01 (v - x0) + curv (v - x0)(v - x1)`.
struct Parabola {
    x0: f64,
    x1: f64,
    e0: f64,
    d01: f64,
    curv: f64,
}

impl Parabola {
    /// Needs `1 <= j < vars.len() - 1`.
    fn through(err: &[f64], vars: &[f64], j: usize) -> Self {
        let (x0, x1, x2) = (vars[j - 1], vars[j], vars[j + 1]);
        let (e0, e1, e2) = (err[j - 1], err[j], err[j + 1]);
        let d01 = (e1 - e0) / (x1 - x0);
        let d12 = (e2 - e1) / (x2 - x1);
        let curv = (d12 - d01) / (x2 - x0);
        Self {
            x0,
            x1,
            e0,
            d01,
            curv,
        }
    }

    fn at(&self, v: f64) -> f64 {
        self.e0 + self.d01 * (v - self.x0) + self.curv * (v - self.x0) * (v - self.x1)
    }
}

/// Tile estimates smoothed by a 3 x 3 binomial kernel weighted by the tiles' data;
/// tiles without data take their neighbours' value (or the grid's mean).
fn smooth_tiles(t: &TileErrors, est: &[f64]) -> Vec<f64> {
    const W: [f64; 3] = [1.0, 2.0, 1.0];
    let (rows, cols) = (t.rows, t.cols);
    let (mut gs, mut gw) = (0.0, 0.0);
    for (&w, &v) in t.weight.iter().zip(est) {
        if w > 0.0 && v.is_finite() {
            gs += w * v;
            gw += w;
        }
    }
    let mean = if gw > 0.0 { gs / gw } else { 0.0 };
    let mut out = vec![mean; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            let (mut s, mut sw) = (0.0, 0.0);
            for (dr, wr) in W.iter().enumerate() {
                for (dc, wc) in W.iter().enumerate() {
                    let (Some(rr), Some(cc)) = ((r + dr).checked_sub(1), (c + dc).checked_sub(1)) else {
                        continue;
                    };
                    if rr >= rows || cc >= cols {
                        continue;
                    }
                    let i = rr * cols + cc;
                    let w = wr * wc * t.weight[i];
                    if w > 0.0 && est[i].is_finite() {
                        s += w * est[i];
                        sw += w;
                    }
                }
            }
            if sw > 0.0 {
                out[r * cols + c] = s / sw;
            }
        }
    }
    out
}

/// Bilinear read of a row-major `rows x cols` grid at (row, col), clamped to the grid.
fn bilinear(g: &[f64], rows: usize, cols: usize, r: f64, c: f64) -> f64 {
    let r = r.clamp(0.0, (rows - 1) as f64);
    let c = c.clamp(0.0, (cols - 1) as f64);
    let (r0, c0) = (r.floor() as usize, c.floor() as usize);
    let (r1, c1) = ((r0 + 1).min(rows - 1), (c0 + 1).min(cols - 1));
    let (fr, fc) = (r - r0 as f64, c - c0 as f64);
    let at = |rr: usize, cc: usize| g[rr * cols + cc];
    (1.0 - fr) * ((1.0 - fc) * at(r0, c0) + fc * at(r0, c1))
        + fr * ((1.0 - fc) * at(r1, c0) + fc * at(r1, c1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parabola_finds_the_vertex_between_unequal_candidates() {
        let cfg = BlurFieldConfig::default();
        let vars: Vec<f64> = cfg.sigmas(1.5).iter().map(|s| s * s).collect();
        for v0 in [1.3, 2.0, 2.41, 3.7] {
            let err: Vec<f64> = vars.iter().map(|v| 5.0 + 2.0 * (v - v0) * (v - v0)).collect();
            let v = minimum_variance(&err, &vars);
            assert!((v - v0).abs() < 1e-9, "{v} vs {v0}");
        }
        // a minimum beyond the range stays at its end
        let err: Vec<f64> = vars.iter().map(|v| (v - 100.0).powi(2)).collect();
        assert_eq!(minimum_variance(&err, &vars), *vars.last().unwrap());
        // a flat curve gives the (first) candidate, not a NaN
        assert!(minimum_variance(&vec![1.0; vars.len()], &vars).is_finite());
    }

    #[test]
    fn the_error_between_candidates_is_read_from_a_parabola() {
        let cfg = BlurFieldConfig::default();
        let vars: Vec<f64> = cfg.sigmas(1.5).iter().map(|s| s * s).collect();
        let curve = |v: f64| 3.0 + 0.5 * (v - 2.2) * (v - 2.2);
        let err: Vec<f64> = vars.iter().map(|&v| curve(v)).collect();
        // inside, at a candidate and at both ends of the range
        for v in [vars[0], 1.1, 2.2, vars[4], 3.9, vars[vars.len() - 1]] {
            assert!((error_at(&err, &vars, v) - curve(v)).abs() < 1e-9, "at {v}");
        }
    }

    #[test]
    fn candidates_span_the_ratio_range_geometrically() {
        let cfg = BlurFieldConfig::default();
        let s = cfg.sigmas(2.0);
        assert_eq!(s.len(), cfg.candidates);
        assert!((s[0] - 2.0 * cfg.min_ratio).abs() < 1e-12);
        assert!((s[s.len() - 1] - 2.0 * cfg.max_ratio).abs() < 1e-9);
        let r: Vec<f64> = s.windows(2).map(|w| w[1] / w[0]).collect();
        assert!(r.iter().all(|q| (q - r[0]).abs() < 1e-9));
    }

    #[test]
    fn tile_smoothing_fills_empty_tiles_and_keeps_constants() {
        let t = TileErrors {
            rows: 3,
            cols: 3,
            weight: vec![1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0],
            error: Vec::new(),
        };
        let est = vec![2.0, 2.0, 2.0, 2.0, f64::NAN, 2.0, 2.0, 2.0, 2.0];
        let s = smooth_tiles(&t, &est);
        assert!(s.iter().all(|v| (v - 2.0).abs() < 1e-12), "{s:?}");
        assert!((bilinear(&s, 3, 3, 0.5, 1.7) - 2.0).abs() < 1e-12);
    }
}
