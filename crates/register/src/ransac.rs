//! The RANSAC baseline (thesis section 3.7, [33, 102]): Harris corners with sub-pixel
//! refinement, normalised patch descriptors, ratio-test matching, RANSAC over
//! minimal samples (normalised DLT for the projective model, linear least squares
//! for the others), and a final least-squares refit on the inliers.
//!
//! - Corners: Harris response `det M - k tr² M` of the structure tensor `M`
//!   (binomial-smoothed gradient products), non-maximum suppression with a minimum
//!   spacing, sub-pixel position by a quadratic fit of the response.
//! - Descriptors: a 9x9 grid with a 2-pixel stride on the smoothed image, sampled
//!   bilinearly at the sub-pixel corner, made zero-mean and unit-norm (robust to
//!   local gain and offset; not rotation invariant — fine for the few degrees of the
//!   data sets).
//! - Matching: nearest neighbour by SSD with Lowe's ratio test and a mutual check.
//! - RANSAC is seeded ([`RansacConfig::seed`]); identical inputs give identical output.

use imaging::geometry::{Model, Transform};
use imaging::image::Image;
use imaging::warp::{Border, Interpolation, sample};
use ndarray::{Array2, ArrayView2, Axis};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::gradient::central_gradient;
use crate::lsq::{NormalEquations, null_vector};
use crate::motion::{Frame, MAX_DOF};

/// Parameters of the RANSAC baseline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacConfig {
    /// Most corners kept per image (default 800).
    pub max_corners: usize,
    /// Smallest distance between two corners, pixels (default 5).
    pub min_distance: f64,
    /// Harris constant `k` (default 0.05).
    pub harris_k: f64,
    /// Corners weaker than this fraction of the strongest response are dropped
    /// (default 1e-3).
    pub min_response: f64,
    /// Lowe ratio: accept a match if best < ratio x second best distance (default 0.8).
    pub ratio: f64,
    /// Inlier threshold on the reprojection error, pixels (default 1.5).
    pub threshold: f64,
    /// Most RANSAC hypotheses (default 4000; fewer when the adaptive bound for
    /// `confidence` is reached).
    pub max_iterations: usize,
    /// Probability of drawing at least one outlier-free sample (default 0.999).
    pub confidence: f64,
    /// Fewest inliers for a result (default 12).
    pub min_inliers: usize,
    /// Seed of the sampler (default 0x5eed).
    pub seed: u64,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self {
            max_corners: 800,
            min_distance: 5.0,
            harris_k: 0.05,
            min_response: 1e-3,
            ratio: 0.8,
            threshold: 1.5,
            max_iterations: 4000,
            confidence: 0.999,
            min_inliers: 12,
            seed: 0x5eed,
        }
    }
}

impl RansacConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value: f64, reason| Err(Error::InvalidParameter { name, value, reason });
        if self.max_corners < 8 {
            return bad("ransac.max_corners", self.max_corners as f64, "must be >= 8");
        }
        if !(self.min_distance.is_finite() && self.min_distance >= 1.0) {
            return bad("ransac.min_distance", self.min_distance, "must be >= 1 pixel");
        }
        if !(self.harris_k > 0.0 && self.harris_k < 0.25) {
            return bad("ransac.harris_k", self.harris_k, "must be in (0, 0.25)");
        }
        if !(self.min_response >= 0.0 && self.min_response < 1.0) {
            return bad("ransac.min_response", self.min_response, "must be in [0, 1)");
        }
        if !(self.ratio > 0.0 && self.ratio <= 1.0) {
            return bad("ransac.ratio", self.ratio, "must be in (0, 1]");
        }
        if !(self.threshold.is_finite() && self.threshold > 0.0) {
            return bad("ransac.threshold", self.threshold, "must be > 0 pixels");
        }
        if self.max_iterations == 0 {
            return bad("ransac.max_iterations", 0.0, "must be >= 1");
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return bad("ransac.confidence", self.confidence, "must be in (0, 1)");
        }
        if self.min_inliers < 4 {
            return bad("ransac.min_inliers", self.min_inliers as f64, "must be >= 4");
        }
        Ok(())
    }
}

/// SplitMix64: a tiny, seeded, reproducible generator for drawing samples.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Separable binomial smoothing `[1, 4, 6, 4, 1] / 16` (σ ≈ 1), reflected borders.
fn binomial5(img: ArrayView2<'_, f32>) -> Image {
    const K: [f32; 5] = [0.0625, 0.25, 0.375, 0.25, 0.0625];
    let (h, w) = img.dim();
    let refl = imaging::warp::reflect_index;
    let mut tmp = Image::zeros((h, w));
    tmp.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            let src = img.row(y);
            for (x, v) in row.iter_mut().enumerate() {
                *v = K
                    .iter()
                    .enumerate()
                    .map(|(k, c)| c * src[refl(x as isize + k as isize - 2, w)])
                    .sum();
            }
        });
    let mut out = Image::zeros((h, w));
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            for (k, c) in K.iter().enumerate() {
                row.scaled_add(*c, &tmp.row(refl(y as isize + k as isize - 2, h)));
            }
        });
    out
}

/// A corner with its descriptor.
#[derive(Debug, Clone)]
struct Feature {
    x: f64,
    y: f64,
    desc: Vec<f32>,
}

/// Descriptor half-width in samples and the sample stride in pixels.
const DESC_HALF: isize = 4;
const DESC_STRIDE: f64 = 2.0;

fn detect(img: ArrayView2<'_, f32>, cfg: &RansacConfig) -> Vec<Feature> {
    let (h, w) = img.dim();
    let smooth = binomial5(img);
    let (gx, gy) = central_gradient(smooth.view());
    let mut xx = Image::zeros((h, w));
    let mut xy = Image::zeros((h, w));
    let mut yy = Image::zeros((h, w));
    ndarray::Zip::from(&mut xx)
        .and(&mut xy)
        .and(&mut yy)
        .and(&gx)
        .and(&gy)
        .for_each(|a, b, c, &u, &v| {
            *a = u * u;
            *b = u * v;
            *c = v * v;
        });
    let (xx, xy, yy) = (
        binomial5(binomial5(xx.view()).view()),
        binomial5(binomial5(xy.view()).view()),
        binomial5(binomial5(yy.view()).view()),
    );
    let k = cfg.harris_k as f32;
    let resp = Array2::from_shape_fn((h, w), |(y, x)| {
        let (a, b, c) = (xx[[y, x]], xy[[y, x]], yy[[y, x]]);
        a * c - b * b - k * (a + c) * (a + c)
    });
    let max_r = resp.iter().cloned().fold(0.0f32, f32::max);
    if max_r <= 0.0 {
        return Vec::new();
    }
    // keep descriptors inside the image
    let margin = (DESC_HALF as f64 * DESC_STRIDE).ceil() as usize + 2;
    let thr = cfg.min_response as f32 * max_r;
    let mut cand: Vec<(f32, usize, usize)> = Vec::new();
    for y in margin..h.saturating_sub(margin) {
        for x in margin..w.saturating_sub(margin) {
            let r = resp[[y, x]];
            if r <= thr {
                continue;
            }
            let mut is_max = true;
            'n: for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    if (dx, dy) != (0, 0)
                        && resp[[(y as isize + dy) as usize, (x as isize + dx) as usize]] >= r
                    {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                cand.push((r, y, x));
            }
        }
    }
    cand.sort_by(|a, b| b.0.total_cmp(&a.0));
    let md2 = cfg.min_distance * cfg.min_distance;
    let mut kept: Vec<(f64, f64)> = Vec::new();
    for &(_, y, x) in &cand {
        if kept.len() >= cfg.max_corners {
            break;
        }
        let (fx, fy) = (x as f64, y as f64);
        if kept
            .iter()
            .any(|&(kx, ky)| (kx - fx).powi(2) + (ky - fy).powi(2) < md2)
        {
            continue;
        }
        // quadratic sub-pixel refinement of the response peak
        let r = |dy: isize, dx: isize| resp[[(y as isize + dy) as usize, (x as isize + dx) as usize]] as f64;
        let (c, l, rr, u, d) = (r(0, 0), r(0, -1), r(0, 1), r(-1, 0), r(1, 0));
        let denx = l - 2.0 * c + rr;
        let deny = u - 2.0 * c + d;
        let ox = if denx < 0.0 {
            (0.5 * (l - rr) / denx).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        let oy = if deny < 0.0 {
            (0.5 * (u - d) / deny).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        kept.push((fx + ox, fy + oy));
    }
    let sv = smooth.view();
    kept.into_par_iter()
        .filter_map(|(x, y)| {
            let mut d = Vec::with_capacity(((2 * DESC_HALF + 1) * (2 * DESC_HALF + 1)) as usize);
            for j in -DESC_HALF..=DESC_HALF {
                for i in -DESC_HALF..=DESC_HALF {
                    d.push(sample(
                        &sv,
                        x + i as f64 * DESC_STRIDE,
                        y + j as f64 * DESC_STRIDE,
                        Interpolation::Bilinear,
                        Border::Replicate,
                    ));
                }
            }
            let mean = d.iter().sum::<f32>() / d.len() as f32;
            d.iter_mut().for_each(|v| *v -= mean);
            let norm = d.iter().map(|v| v * v).sum::<f32>().sqrt();
            // a flat patch has no usable descriptor
            const MIN_NORM: f32 = 1e-3;
            if norm < MIN_NORM {
                return None;
            }
            d.iter_mut().for_each(|v| *v /= norm);
            Some(Feature { x, y, desc: d })
        })
        .collect()
}

fn ssd(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(u, v)| (u - v) * (u - v)).sum()
}

/// Nearest and second nearest of `q` among `set`: (index, d1, d2).
fn nearest2(q: &[f32], set: &[Feature]) -> (usize, f32, f32) {
    let (mut bi, mut b1, mut b2) = (0, f32::INFINITY, f32::INFINITY);
    for (i, f) in set.iter().enumerate() {
        let d = ssd(q, &f.desc);
        if d < b1 {
            b2 = b1;
            b1 = d;
            bi = i;
        } else if d < b2 {
            b2 = d;
        }
    }
    (bi, b1, b2)
}

/// A point correspondence `(x_ref, y_ref) -> (x_mov, y_mov)`.
type Corr = ((f64, f64), (f64, f64));

fn match_features(fr: &[Feature], fm: &[Feature], ratio: f64) -> Vec<Corr> {
    let r2 = (ratio * ratio) as f32;
    let fwd: Vec<(usize, f32, f32)> = fr.par_iter().map(|f| nearest2(&f.desc, fm)).collect();
    let bwd: Vec<usize> = fm.par_iter().map(|f| nearest2(&f.desc, fr).0).collect();
    fwd.iter()
        .enumerate()
        .filter(|(i, (j, d1, d2))| *d1 < r2 * *d2 && bwd[*j] == *i)
        .map(|(i, (j, _, _))| ((fr[i].x, fr[i].y), (fm[*j].x, fm[*j].y)))
        .collect()
}

/// Least-squares fit of `model` to correspondences, in the normalised frame.
fn fit(model: Model, pts: &[Corr], frame: &Frame) -> Option<Transform> {
    let n = pts.len();
    if n < model.dof().div_ceil(2) {
        return None;
    }
    let norm: Vec<((f64, f64), (f64, f64))> = pts
        .iter()
        .map(|&((x, y), (u, v))| (frame.to_norm(x, y), frame.to_norm(u, v)))
        .collect();
    let m = match model {
        Model::Translation => {
            let (mut tx, mut ty) = (0.0, 0.0);
            for &((x, y), (u, v)) in &norm {
                tx += u - x;
                ty += v - y;
            }
            [
                [1.0, 0.0, tx / n as f64],
                [0.0, 1.0, ty / n as f64],
                [0.0, 0.0, 1.0],
            ]
        }
        Model::Similarity => {
            // u = a x - b y + tx, v = b x + a y + ty
            let mut ne = NormalEquations::new(4);
            for &((x, y), (u, v)) in &norm {
                let mut r = [0.0; MAX_DOF];
                r[..4].copy_from_slice(&[x, -y, 1.0, 0.0]);
                ne.add(&r, u, 1.0);
                r[..4].copy_from_slice(&[y, x, 0.0, 1.0]);
                ne.add(&r, v, 1.0);
            }
            let p = ne.solve().ok()?;
            [[p[0], -p[1], p[2]], [p[1], p[0], p[3]], [0.0, 0.0, 1.0]]
        }
        Model::Affine => {
            let (mut nu, mut nv) = (NormalEquations::new(3), NormalEquations::new(3));
            for &((x, y), (u, v)) in &norm {
                let mut r = [0.0; MAX_DOF];
                r[..3].copy_from_slice(&[x, y, 1.0]);
                nu.add(&r, u, 1.0);
                nv.add(&r, v, 1.0);
            }
            let (a, b) = (nu.solve().ok()?, nv.solve().ok()?);
            [[a[0], a[1], a[2]], [b[0], b[1], b[2]], [0.0, 0.0, 1.0]]
        }
        Model::Projective => {
            // normalised DLT: two rows per correspondence, null vector by SVD
            if n < 4 {
                return None;
            }
            let mut a = Vec::with_capacity(2 * n * 9);
            for &((x, y), (u, v)) in &norm {
                a.extend_from_slice(&[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
                a.extend_from_slice(&[0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
            }
            let h = null_vector(&a, 2 * n, 9).ok()?;
            [[h[0], h[1], h[2]], [h[3], h[4], h[5]], [h[6], h[7], h[8]]]
        }
    };
    let t = frame.to_pixels(&m).ok()?;
    Transform::with_model(*t.matrix(), model)
        .ok()
        .or_else(|| Some(t.generalised_to(model)))
}

fn reprojection(t: &Transform, c: &Corr) -> f64 {
    match t.try_apply(c.0.0, c.0.1) {
        Some((u, v)) => (u - c.1.0).hypot(v - c.1.1),
        None => f64::INFINITY,
    }
}

/// RANSAC registration of `moving` to `reference` (validated; the sizes may differ).
pub fn register_ransac(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    model: Model,
    cfg: &RansacConfig,
) -> Result<crate::Registration> {
    cfg.validate()?;
    let frame = Frame::of_dim(reference.dim());
    let (fr, fm) = rayon::join(|| detect(reference, cfg), || detect(moving, cfg));
    if fr.len() < cfg.min_inliers || fm.len() < cfg.min_inliers {
        return Err(Error::TooLittleTexture {
            which: if fr.len() < fm.len() {
                "reference"
            } else {
                "moving"
            },
            detail: format!("only {} / {} corners found", fr.len(), fm.len()),
        });
    }
    let corr = match_features(&fr, &fm, cfg.ratio);
    if corr.len() < cfg.min_inliers {
        return Err(Error::NotConverged {
            method: "ransac",
            detail: format!("only {} feature matches pass the ratio test", corr.len()),
        });
    }
    let k = match model {
        Model::Translation => 1,
        Model::Similarity => 2,
        Model::Affine => 3,
        Model::Projective => 4,
    };
    let mut rng = SplitMix(cfg.seed);
    let (mut best_inl, mut best_t): (Vec<usize>, Option<Transform>) = (Vec::new(), None);
    let mut needed = cfg.max_iterations;
    let mut it = 0;
    let mut sample_idx = Vec::with_capacity(k);
    while it < needed.min(cfg.max_iterations) {
        it += 1;
        sample_idx.clear();
        while sample_idx.len() < k {
            let i = rng.below(corr.len());
            if !sample_idx.contains(&i) {
                sample_idx.push(i);
            }
        }
        let s: Vec<Corr> = sample_idx.iter().map(|&i| corr[i]).collect();
        let Some(t) = fit(model, &s, &frame) else { continue };
        let inl: Vec<usize> = (0..corr.len())
            .filter(|&i| reprojection(&t, &corr[i]) < cfg.threshold)
            .collect();
        if inl.len() > best_inl.len() {
            let w = inl.len() as f64 / corr.len() as f64;
            let p_good = w.powi(k as i32).clamp(1e-12, 1.0 - 1e-12);
            needed = ((1.0 - cfg.confidence).ln() / (1.0 - p_good).ln()).ceil() as usize;
            best_inl = inl;
            best_t = Some(t);
        }
    }
    let Some(mut t) = best_t else {
        return Err(Error::NotConverged {
            method: "ransac",
            detail: "no non-degenerate sample".into(),
        });
    };
    // least-squares refit on the inliers, twice (the inlier set can grow)
    let mut inl = best_inl;
    for _ in 0..2 {
        let pts: Vec<Corr> = inl.iter().map(|&i| corr[i]).collect();
        if let Some(r) = fit(model, &pts, &frame) {
            t = r;
        }
        inl = (0..corr.len())
            .filter(|&i| reprojection(&t, &corr[i]) < cfg.threshold)
            .collect();
    }
    if inl.len() < cfg.min_inliers {
        return Err(Error::NotConverged {
            method: "ransac",
            detail: format!(
                "best model has {} inliers of {} matches (< {})",
                inl.len(),
                corr.len(),
                cfg.min_inliers
            ),
        });
    }
    let rms = (inl
        .iter()
        .map(|&i| reprojection(&t, &corr[i]).powi(2))
        .sum::<f64>()
        / inl.len() as f64)
        .sqrt();
    Ok(crate::Registration {
        transform: t,
        iterations: it,
        converged: true,
        residual: rms,
        pixels_used: inl.len(),
    })
}
