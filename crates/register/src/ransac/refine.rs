//! Sub-pixel refinement of the inlier correspondences before the final fit.
//!
//! A Harris corner is located to a few tenths of a pixel, and not at the same scene
//! point in both images when the corner is blurred or seen at another scale. Given the
//! RANSAC model `T`, each inlier's moving point `q` is moved by the `δ` that best
//! aligns a `(2R + 1)²` patch of the reference around `p` with the moving image sampled
//! through the local affine part of `T`:
//!
//! ```text
//! min_{δ, g, o}  Σ_u ( M(q + δ + J u) - g R(p + u) - o )²,    J = ∂T/∂x at p,
//! ```
//!
//! with a gain `g` and an offset `o` per patch (local illumination), by Gauss–Newton on
//! `δ` with `g`, `o` solved in closed form at every step (Lucas–Kanade on one
//! point). Both images are binomial-smoothed first. A point whose patch leaves either
//! image, whose solve is ill-conditioned (an edge: no sub-pixel information along it)
//! or whose `δ` exceeds [`PointRefinement::max_shift`] is left out of the final fit
//! (which falls back to the corners as detected when fewer than
//! [`super::RansacConfig::min_inliers`] points are refined).

use imaging::geometry::Transform;
use imaging::warp::{Border, Interpolation, sample};
use ndarray::ArrayView2;
use rayon::prelude::*;

use super::Corr;
use super::features::Smoothed;

/// Parameters of the correspondence refinement ([`super::RansacConfig::refine`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointRefinement {
    /// Half-width `R` of the aligned patch, reference pixels (>= 2; default 6).
    pub radius: usize,
    /// Most Gauss–Newton steps per point (>= 1; default 10).
    pub iterations: usize,
    /// A point moved further than this from its corner is left out of the final fit,
    /// pixels (> 0; default 1).
    pub max_shift: f64,
}

impl Default for PointRefinement {
    fn default() -> Self {
        Self {
            radius: 6,
            iterations: 10,
            max_shift: 1.0,
        }
    }
}

/// Steps below this (pixels) end the iterations.
const CONVERGED_STEP: f64 = 1e-3;
/// The 2 x 2 normal matrix is taken as singular below this ratio of its eigenvalues.
const MIN_CONDITION: f64 = 1e-3;

/// The correspondences with their moving points refined under `t` (module docs),
/// `None` where the refinement failed, on the smoothed images (the finest level of
/// the features).
pub(super) fn refine_points(
    reference: &Smoothed,
    moving: &Smoothed,
    t: &Transform,
    corr: &[Corr],
    cfg: &PointRefinement,
) -> Vec<Option<Corr>> {
    let gradient = (moving.gx.view(), moving.gy.view());
    corr.par_iter()
        .map(|&c| {
            refine_point(reference.image.view(), moving.image.view(), gradient, t, c, cfg).map(|q| (c.0, q))
        })
        .collect()
}

fn refine_point(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    (gx, gy): (ArrayView2<'_, f32>, ArrayView2<'_, f32>),
    t: &Transform,
    ((px, py), (qx, qy)): Corr,
    cfg: &PointRefinement,
) -> Option<(f64, f64)> {
    let r = cfg.radius as f64;
    let inside = |img: &ArrayView2<'_, f32>, x: f64, y: f64, reach: f64| {
        let (h, w) = img.dim();
        x - reach >= 0.0 && y - reach >= 0.0 && x + reach <= (w - 1) as f64 && y + reach <= (h - 1) as f64
    };
    if !inside(&reference, px, py, r) {
        return None;
    }
    // local affine part of T at p, by central differences
    let (ax, ay) = t.try_apply(px + 1.0, py)?;
    let (bx, by) = t.try_apply(px - 1.0, py)?;
    let (cx, cy) = t.try_apply(px, py + 1.0)?;
    let (dx, dy) = t.try_apply(px, py - 1.0)?;
    let j = [
        [0.5 * (ax - bx), 0.5 * (cx - dx)],
        [0.5 * (ay - by), 0.5 * (cy - dy)],
    ];
    let reach = r * (j[0][0].abs() + j[0][1].abs()).max(j[1][0].abs() + j[1][1].abs()) + 1.0;
    let side = 2 * cfg.radius + 1;
    let mut rv = Vec::with_capacity(side * side);
    let mut offsets = Vec::with_capacity(side * side);
    for v in -(cfg.radius as isize)..=cfg.radius as isize {
        for u in -(cfg.radius as isize)..=cfg.radius as isize {
            let (u, v) = (u as f64, v as f64);
            rv.push(*reference.get([(py + v).round() as usize, (px + u).round() as usize])? as f64);
            offsets.push((j[0][0] * u + j[0][1] * v, j[1][0] * u + j[1][1] * v));
        }
    }
    // the reference is sampled at whole-pixel offsets from the rounded p; the fit is
    // for the point p itself, so the moving points start from the same rounding
    let (ox, oy) = (px.round() - px, py.round() - py);
    let shift = (j[0][0] * ox + j[0][1] * oy, j[1][0] * ox + j[1][1] * oy);
    let n = rv.len() as f64;
    let r_mean = rv.iter().sum::<f64>() / n;
    let rc: Vec<f64> = rv.iter().map(|v| v - r_mean).collect();
    let r_energy: f64 = rc.iter().map(|v| v * v).sum();
    if r_energy <= 0.0 {
        return None;
    }
    let (mut delta_x, mut delta_y) = (0.0, 0.0);
    let mut mv = vec![0.0; rv.len()];
    let mut grads = vec![(0.0, 0.0); rv.len()];
    for _ in 0..cfg.iterations {
        let (cx, cy) = (qx + shift.0 + delta_x, qy + shift.1 + delta_y);
        if !inside(&moving, cx, cy, reach) {
            return None;
        }
        for ((m, g), &(u, v)) in mv.iter_mut().zip(grads.iter_mut()).zip(&offsets) {
            let (x, y) = (cx + u, cy + v);
            *m = sample(&moving, x, y, Interpolation::Bicubic, Border::Replicate) as f64;
            *g = (
                sample(&gx, x, y, Interpolation::Bilinear, Border::Replicate) as f64,
                sample(&gy, x, y, Interpolation::Bilinear, Border::Replicate) as f64,
            );
        }
        // gain and offset in closed form: the residual is M minus the best affine
        // function of R, and its derivative in δ the part of ∇M orthogonal to (1, R)
        let m_mean = mv.iter().sum::<f64>() / n;
        let gain = mv.iter().zip(&rc).map(|(m, r)| (m - m_mean) * r).sum::<f64>() / r_energy;
        let (gx_mean, gy_mean) = grads
            .iter()
            .fold((0.0, 0.0), |a, g| (a.0 + g.0 / n, a.1 + g.1 / n));
        let (gx_r, gy_r) = grads.iter().zip(&rc).fold((0.0, 0.0), |a, (g, r)| {
            (a.0 + g.0 * r / r_energy, a.1 + g.1 * r / r_energy)
        });
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for ((m, g), r) in mv.iter().zip(&grads).zip(&rc) {
            let e = m - m_mean - gain * r;
            let (ux, uy) = (g.0 - gx_mean - gx_r * r, g.1 - gy_mean - gy_r * r);
            a11 += ux * ux;
            a12 += ux * uy;
            a22 += uy * uy;
            b1 += ux * e;
            b2 += uy * e;
        }
        let det = a11 * a22 - a12 * a12;
        let trace = a11 + a22;
        // smallest eigenvalue over the largest: det / λ_max² ≈ det / trace²
        if !(trace > 0.0 && det > MIN_CONDITION * trace * trace) {
            return None;
        }
        let step_x = -(a22 * b1 - a12 * b2) / det;
        let step_y = -(a11 * b2 - a12 * b1) / det;
        delta_x += step_x;
        delta_y += step_y;
        if delta_x.hypot(delta_y) > cfg.max_shift {
            return None;
        }
        if step_x.hypot(step_y) < CONVERGED_STEP {
            break;
        }
    }
    Some((qx + delta_x, qy + delta_y))
}

#[cfg(test)]
mod tests {
    use super::*;
    use imaging::scenes::{Scene, render};
    use imaging::warp::{WarpOptions, warp};

    /// Points put 0.3-0.6 px off their true match are moved back onto it, under a
    /// rotation and a change of gain and offset.
    #[test]
    fn points_off_by_a_fraction_of_a_pixel_are_moved_onto_their_match() {
        let dim = (160, 160);
        let reference = render(Scene::Mixed, dim, 3).unwrap();
        let t = Transform::affine(0.98, -0.17, 0.17, 0.98, 6.3, -2.9).about_point(80.0, 80.0);
        // moving(T x) = 0.7 reference(x) + 20: out(x) = src(T^-1 x)
        let moving = warp(
            reference.view(),
            &t.inverse().unwrap(),
            dim,
            &WarpOptions::default(),
        )
        .unwrap()
        .image
        .mapv(|v| 0.7 * v + 20.0);
        let (sr, sm) = (Smoothed::of(reference.view()), Smoothed::of(moving.view()));
        let offsets = [(0.3, -0.2), (-0.4, 0.3), (0.5, 0.25), (-0.2, -0.55)];
        let mut corr = Vec::new();
        for (k, y) in (40..=120).step_by(20).enumerate() {
            for (l, x) in (40..=120).step_by(20).enumerate() {
                let (px, py) = (x as f64 + 0.25, y as f64 - 0.4);
                let (qx, qy) = t.apply(px, py).unwrap();
                let (ox, oy) = offsets[(k + l) % offsets.len()];
                corr.push(((px, py), (qx + ox, qy + oy)));
            }
        }
        let refined = refine_points(&sr, &sm, &t, &corr, &PointRefinement::default());
        let mut errors: Vec<f64> = refined
            .iter()
            .flatten()
            .map(|((px, py), (qx, qy))| {
                let (ux, uy) = t.apply(*px, *py).unwrap();
                (qx - ux).hypot(qy - uy)
            })
            .collect();
        assert!(
            errors.len() >= corr.len() * 3 / 4,
            "{} of {} refined",
            errors.len(),
            corr.len()
        );
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        assert!(
            median < 0.05,
            "median error {median:.3} px (started at 0.36-0.59)"
        );
    }
}
