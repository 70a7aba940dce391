//! Synthetic patterns: [`super::Scene::Sinusoids`] and [`super::Scene::Checkerboard`].

use super::dice::Dice;
use super::raster::{Grain, render_field};
use super::{SUPERSAMPLING, layout_unit};
use crate::image::Image;

/// Angular frequency range of the sinusoid components, rad/pixel (periods of about 6
/// to 52 pixels).
const SINE_OMEGA: (f64, f64) = (0.12, 1.0);
/// The band of the thesis's Gabor filters (central angular frequencies 0.37–0.75,
/// ch 3.7): at least one component lies in it.
const GABOR_BAND: (f64, f64) = (0.37, 0.75);

/// `128 + 115 Σ a_k cos(ω_k (x cos θ_k + y sin θ_k) + φ_k) / Σ a_k` with 3–6 components.
/// The field is band-limited (ω ≤ 1 rad/pixel < π), so pixel-centre sampling is exact.
pub(super) fn sinusoids(dim: (usize, usize), dice: &mut Dice) -> Image {
    let k = dice.int(3, 6);
    let comps: Vec<(f64, f64, f64, f64)> = (0..k)
        .map(|i| {
            let omega = if i == 0 {
                dice.uniform(GABOR_BAND.0, GABOR_BAND.1)
            } else {
                dice.log_uniform(SINE_OMEGA.0, SINE_OMEGA.1)
            };
            let theta = dice.uniform(0.0, std::f64::consts::PI);
            let (s, c) = theta.sin_cos();
            (
                omega * c,
                omega * s,
                dice.uniform(0.0, std::f64::consts::TAU),
                dice.uniform(0.5, 1.0),
            )
        })
        .collect();
    let total: f64 = comps.iter().map(|c| c.3).sum();
    render_field(dim, 1, |x, y| {
        let v: f64 = comps
            .iter()
            .map(|&(wx, wy, phase, a)| a * (wx * x + wy * y + phase).cos())
            .sum();
        128.0 + 115.0 * v / total
    })
}

/// Relative amplitude of the board's uneven lighting.
const SHADE: f64 = 0.06;
/// Standard deviation of the board's surface grain, grey levels.
const GRAIN_STD: f64 = 2.5;

/// A checkerboard with squares of 5–12 pixels, rotated by up to ±30° and seen through a
/// mild homography, shaded by a linear illumination ramp plus faint grain.
pub(super) fn checkerboard(dim: (usize, usize), dice: &mut Dice) -> Image {
    let (rows, cols) = dim;
    let (h, w) = (rows as f64, cols as f64);
    let unit = layout_unit(dim);
    let square = dice.uniform(5.0, 12.0);
    let theta = dice.uniform(-30.0, 30.0).to_radians();
    let (s, c) = theta.sin_cos();
    let size = h.max(w);
    // perspective terms: the homogeneous denominator stays within 1 ± 0.25
    let (p, q) = (dice.uniform(-0.25, 0.25) / size, dice.uniform(-0.25, 0.25) / size);
    let (ou, ov) = (dice.uniform(0.0, 2.0), dice.uniform(0.0, 2.0));
    let (cx, cy) = (0.5 * w, 0.5 * h);
    let light = dice.uniform(195.0, 230.0);
    let dark = dice.uniform(25.0, 60.0);
    let (gx, gy) = (dice.uniform(-0.15, 0.15) / size, dice.uniform(-0.15, 0.15) / size);
    let mut img = render_field(dim, SUPERSAMPLING, |x, y| {
        let (xc, yc) = (x - cx, y - cy);
        let den = 1.0 + p * xc + q * yc;
        let u = (c * xc + s * yc) / (den * square) + ou;
        let v = (-s * xc + c * yc) / (den * square) + ov;
        let parity = (u.floor() + v.floor()).rem_euclid(2.0);
        let base = if parity < 0.5 { light } else { dark };
        base * (1.0 + gx * xc + gy * yc)
    });
    Grain::new(unit, SHADE, GRAIN_STD, dice).apply(&mut img);
    img
}
