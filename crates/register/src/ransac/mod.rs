//! Feature-based registration, the thesis's RANSAC baseline (section 3.7, [33, 102])
//! made invariant to rotation and scale and refined to sub-pixel accuracy.
//!
//! 1. **Features** (module `features`): Harris corners with sub-pixel peaks on every
//!    level of a pyramid ([`RansacConfig::levels`], [`RansacConfig::level_ratio`]),
//!    each with its dominant gradient orientation ([`RansacConfig::oriented`]) and a
//!    zero-mean, unit-norm 9 x 9 patch descriptor turned to it: matching is invariant
//!    to rotation, to changes of scale within the pyramid's range
//!    (`level_ratio^(levels - 1)`: 0.5–2 by default) and to local gain and offset.
//! 2. **Matching**: mutual nearest neighbours by descriptor distance (one matrix
//!    product of the descriptors) that pass Lowe's ratio test.
//! 3. **RANSAC** over minimal samples (normalised DLT for the projective model, linear
//!    least squares for the others), with the adaptive bound on the hypotheses for
//!    [`RansacConfig::confidence`], and a least-squares refit on the inliers. Seeded
//!    ([`RansacConfig::seed`]): identical inputs give identical output.
//! 4. **Refinement** (module `refine`, [`PointRefinement`]): a corner is located to a
//!    few tenths of a pixel, so each inlier's moving point is re-located by aligning a
//!    patch of the reference with the moving image through the model's local affine
//!    part (Lucas–Kanade with a gain and an offset per patch); the model is refitted
//!    to the refined points, those far beyond the median residual left out.
//!
//! On the registration pairs of `cargo xtask peers` (`docs/results/peers.md`, median
//! `eps_ms` of the six noise sets) upright single-scale patches without refinement
//! gave 0.022–0.034 px and failed every rotated pair of the large-motion classes
//! (rotations of 30–180°); the pyramid and orientation match all of them (0.0014–0.0022
//! px) and every scaled one (0.75–1.33), and the refinement takes the noise sets to
//! 0.0034–0.0072 px, against 0.013–0.030 px for OpenCV's SIFT + RANSAC on the same
//! pairs.

mod features;
mod refine;

pub use refine::PointRefinement;

use imaging::geometry::{Model, Transform};
use ndarray::{Array2, ArrayView2, Axis};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::lsq::{NormalEquations, null_vector};
use crate::motion::{Frame, MAX_DOF};
use features::{DESC_LEN, Feature, Smoothed, detect};

/// Parameters of the feature + RANSAC registration (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacConfig {
    /// Most corners kept per image, over all pyramid levels in proportion to their
    /// area (default 800).
    pub max_corners: usize,
    /// Pyramid levels corners are looked for on (>= 1; default 4). Level `l` is the
    /// image shrunk by `level_ratio^l`; levels smaller than 32 pixels a side are left
    /// out.
    pub levels: usize,
    /// Scale ratio of successive pyramid levels (in (1, 2]; default `2^(1/3)`, so that
    /// 4 levels cover a change of scale by up to 2 either way).
    pub level_ratio: f64,
    /// Descriptors turned to each corner's dominant gradient orientation, so that the
    /// matching is invariant to rotation (default true; false: upright descriptors).
    pub oriented: bool,
    /// Smallest distance between two corners, pixels of the level (default 5).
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
    /// Sub-pixel refinement of the inliers' moving points by patch alignment before
    /// the final fit ([`PointRefinement`]); `None` fits the corners as detected.
    /// Default `Some(PointRefinement::default())`.
    pub refine: Option<PointRefinement>,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self {
            max_corners: 800,
            levels: 4,
            level_ratio: 2f64.powf(1.0 / 3.0),
            oriented: true,
            min_distance: 5.0,
            harris_k: 0.05,
            min_response: 1e-3,
            ratio: 0.8,
            threshold: 1.5,
            max_iterations: 4000,
            confidence: 0.999,
            min_inliers: 12,
            seed: 0x5eed,
            refine: Some(PointRefinement::default()),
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
        if self.levels == 0 {
            return bad("ransac.levels", 0.0, "must be >= 1");
        }
        if !(self.level_ratio > 1.0 && self.level_ratio <= 2.0) {
            return bad("ransac.level_ratio", self.level_ratio, "must be in (1, 2]");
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
        if let Some(r) = &self.refine {
            if r.radius < 2 {
                return bad("ransac.refine.radius", r.radius as f64, "must be >= 2");
            }
            if r.iterations == 0 {
                return bad("ransac.refine.iterations", 0.0, "must be >= 1");
            }
            if !(r.max_shift.is_finite() && r.max_shift > 0.0) {
                return bad("ransac.refine.max_shift", r.max_shift, "must be > 0 pixels");
            }
        }
        Ok(())
    }
}

/// Refined points whose residual exceeds this multiple of the median residual are left
/// out of the final fit (about 4.4 standard deviations for Gaussian point errors, whose
/// median distance is 1.18 σ).
const REFINED_OUTLIER: f64 = 5.0;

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

/// A point correspondence `(x_ref, y_ref) -> (x_mov, y_mov)`.
type Corr = ((f64, f64), (f64, f64));

/// Mutual nearest neighbours that pass Lowe's ratio test. The descriptors are
/// zero-mean and unit-norm, so their squared distance is `2 - 2 a·b`: all distances
/// come from one matrix product.
fn match_features(fr: &[Feature], fm: &[Feature], ratio: f64) -> Vec<Corr> {
    if fr.is_empty() || fm.is_empty() {
        return Vec::new();
    }
    let r2 = (ratio * ratio) as f32;
    let a = Array2::from_shape_fn((fr.len(), DESC_LEN), |(i, k)| fr[i].desc[k]);
    let b = Array2::from_shape_fn((fm.len(), DESC_LEN), |(j, k)| fm[j].desc[k]);
    let dots = a.dot(&b.t());
    // per reference feature: the nearest moving one and the two smallest distances
    let fwd: Vec<(usize, f32, f32)> = dots
        .axis_iter(Axis(0))
        .into_par_iter()
        .map(|row| {
            let (mut bi, mut b1, mut b2) = (0, f32::INFINITY, f32::INFINITY);
            for (j, &d) in row.iter().enumerate() {
                let d = 2.0 - 2.0 * d;
                if d < b1 {
                    (b2, b1, bi) = (b1, d, j);
                } else if d < b2 {
                    b2 = d;
                }
            }
            (bi, b1, b2)
        })
        .collect();
    let bwd: Vec<usize> = dots
        .axis_iter(Axis(1))
        .into_par_iter()
        .map(|col| {
            col.iter()
                .enumerate()
                .fold(
                    (0, f32::NEG_INFINITY),
                    |best, (i, &d)| if d > best.1 { (i, d) } else { best },
                )
                .0
        })
        .collect();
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

/// The model refitted to the inliers `corr` with their moving points refined under `t`
/// ([`refine`]) on the smoothed images, and the points it was fitted to; `None` when
/// fewer than `min_inliers` points could be refined (the corners as detected stand
/// then).
fn refit_refined(
    (reference, moving): (&Smoothed, &Smoothed),
    model: Model,
    frame: &Frame,
    t: &Transform,
    corr: &[Corr],
    refinement: &PointRefinement,
    min_inliers: usize,
) -> Option<(Transform, Vec<Corr>)> {
    let refined: Vec<Corr> = refine::refine_points(reference, moving, t, corr, refinement)
        .into_iter()
        .flatten()
        .collect();
    if refined.len() < min_inliers {
        return None;
    }
    let t = fit(model, &refined, frame)?;
    // a refinement that locked onto other structure stands out once the rest agree:
    // leave out residuals beyond a robust multiple of their median
    let mut res: Vec<f64> = refined.iter().map(|c| reprojection(&t, c)).collect();
    res.sort_by(f64::total_cmp);
    let limit = REFINED_OUTLIER * res.get(res.len() / 2)?;
    let kept: Vec<Corr> = refined
        .iter()
        .copied()
        .filter(|c| reprojection(&t, c) <= limit)
        .collect();
    match fit(model, &kept, frame) {
        Some(r) if kept.len() >= min_inliers => Some((r, kept)),
        _ => Some((t, refined)),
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
    let ((fr, smooth_ref), (fm, smooth_mov)) = rayon::join(|| detect(reference, cfg), || detect(moving, cfg));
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
    let mut fitted: Vec<Corr> = inl.iter().map(|&i| corr[i]).collect();
    if let Some(refinement) = &cfg.refine
        && let Some((r, points)) = refit_refined(
            (&smooth_ref, &smooth_mov),
            model,
            &frame,
            &t,
            &fitted,
            refinement,
            cfg.min_inliers,
        )
    {
        t = r;
        fitted = points;
    }
    let rms = (fitted.iter().map(|c| reprojection(&t, c).powi(2)).sum::<f64>() / fitted.len() as f64).sqrt();
    Ok(crate::Registration {
        transform: t,
        iterations: it,
        converged: true,
        residual: rms,
        pixels_used: inl.len(),
    })
}
