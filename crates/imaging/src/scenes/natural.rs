//! Natural scenes: [`super::Scene::Texture`] (fractal noise) and
//! [`super::Scene::Foliage`] (leaves).

use super::dice::Dice;
use super::noise::Fbm;
use super::raster::{Drawing, Paint, Shape, render_field};
use super::{MAX_FIELD_FREQUENCY, SUPERSAMPLING, layout_unit};
use crate::image::Image;

/// Samples per pixel side for the noise texture: its highest octave sits near
/// [`MAX_FIELD_FREQUENCY`], where a 2x2 box average removes the residual aliasing of
/// the domain warp.
const TEXTURE_SUPERSAMPLING: usize = 2;

/// Octave amplitude ratio of the texture's noise sums.
const TEXTURE_GAIN: f64 = 0.62;
/// Approximate mean of the ridged sum `1 − 2|noise|` (|noise| averages about 0.25),
/// removed so the texture is centred on mid-grey.
const RIDGED_MEAN: f64 = 0.5;

/// Domain-warped fBm mixed with ridged noise, mapped through a soft `tanh` contrast
/// curve to 0..255.
pub(super) fn texture(dim: (usize, usize), dice: &mut Dice) -> Image {
    let unit = layout_unit(dim);
    let warp_x = Fbm::band_limited(1.0 / (70.0 * unit), 4, MAX_FIELD_FREQUENCY, dice.seed());
    let warp_y = Fbm::band_limited(1.0 / (70.0 * unit), 4, MAX_FIELD_FREQUENCY, dice.seed());
    // gain above the usual 0.5: more energy in the fine octaves (rough, detailed texture)
    let main = Fbm {
        gain: TEXTURE_GAIN,
        ..Fbm::band_limited(1.0 / (48.0 * unit), 10, MAX_FIELD_FREQUENCY, dice.seed())
    };
    let ridged = Fbm {
        gain: TEXTURE_GAIN,
        ..Fbm::band_limited(1.0 / (40.0 * unit), 10, MAX_FIELD_FREQUENCY, dice.seed())
    };
    let warp = dice.uniform(10.0, 30.0) * unit;
    let mix = dice.uniform(0.3, 0.7);
    let contrast = dice.uniform(2.2, 3.0);
    let offset = dice.uniform(-0.15, 0.15);
    render_field(dim, TEXTURE_SUPERSAMPLING, |x, y| {
        let (u, v) = (x + warp * warp_x.at(x, y), y + warp * warp_y.at(x, y));
        let m = mix * main.at(u, v) + (1.0 - mix) * (ridged.ridged_at(u, v) - RIDGED_MEAN);
        128.0 + 110.0 * (contrast * (m + offset)).tanh()
    })
}

/// Average leaf area as a fraction of `length²` (a pointed leaf of width 0.4 length has
/// area (2/3)·0.4 ≈ 0.27 length²).
const LEAF_AREA: f64 = 0.27;
/// How many times, on average, leaves cover each point of a cluster's disc.
const LEAF_COVERAGE: f64 = 2.5;
/// Upper bound of leaves per cluster (keeps tiny-leaf clusters cheap).
const MAX_LEAVES: usize = 3000;

/// Overlapping leaves in clusters on a jittered grid, over twigs and a dark textured
/// background.
pub(super) fn foliage(dim: (usize, usize), dice: &mut Dice) -> Image {
    let (rows, cols) = dim;
    let (h, w) = (rows as f64, cols as f64);
    let unit = layout_unit(dim);

    let bg = Fbm::band_limited(1.0 / (30.0 * unit), 5, MAX_FIELD_FREQUENCY, dice.seed());
    let bg_level = dice.uniform(35.0, 60.0);
    let mut img = render_field(dim, 1, |x, y| bg_level + 25.0 * bg.at(x, y));

    let mut d = Drawing::new();
    // twigs
    let n_twigs = ((h * w) / (30.0 * unit).powi(2)).ceil() as usize;
    for _ in 0..n_twigs {
        let (mut x, mut y) = (dice.uniform(0.0, w), dice.uniform(0.0, h));
        let mut a = dice.uniform(0.0, std::f64::consts::TAU);
        let mut hw = dice.uniform(0.6, 1.6) * unit;
        let v = dice.uniform(25.0, 70.0);
        for _ in 0..dice.int(2, 4) {
            let len = dice.uniform(10.0, 30.0) * unit;
            let (nx, ny) = (x + len * a.cos(), y + len * a.sin());
            d.push(
                Shape::Stroke {
                    x0: x,
                    y0: y,
                    x1: nx,
                    y1: ny,
                    hw,
                    round: true,
                },
                Paint::flat(v),
            );
            (x, y) = (nx, ny);
            a += dice.uniform(-0.6, 0.6);
            hw *= 0.8;
        }
    }

    // leaf clusters on a jittered grid covering the image (and its border)
    let spacing = (40.0 * unit).max(8.0);
    let (ny, nx) = ((h / spacing).ceil() as i64, (w / spacing).ceil() as i64);
    let mut centres = Vec::new();
    for gy in -1..=ny {
        for gx in -1..=nx {
            centres.push((
                (gx as f64 + 0.5 + dice.uniform(-0.4, 0.4)) * spacing,
                (gy as f64 + 0.5 + dice.uniform(-0.4, 0.4)) * spacing,
            ));
        }
    }
    dice.shuffle(&mut centres);
    for (cx, cy) in centres {
        let radius = spacing * dice.uniform(0.55, 0.95);
        let leaf = (dice.log_uniform(4.0, 20.0) * unit).max(2.5);
        let bright = dice.uniform(70.0, 190.0);
        let n = ((LEAF_COVERAGE * std::f64::consts::PI * radius * radius) / (LEAF_AREA * leaf * leaf))
            .ceil()
            .min(MAX_LEAVES as f64) as usize;
        let pointed = dice.uniform(0.5, 1.0);
        for _ in 0..n {
            let r = radius * dice.uniform(0.0, 1.0).sqrt();
            let phi = dice.uniform(0.0, std::f64::consts::TAU);
            let (dx, dy) = (r * phi.cos(), r * phi.sin());
            let len = leaf * dice.uniform(0.7, 1.3);
            let width = len * dice.uniform(0.3, 0.5);
            let a = phi + 0.6 * dice.normal();
            let (sin, cos) = a.sin_cos();
            // lit from the top left: brighter where dx + dy < 0
            let light = -(dx + dy) / (radius * std::f64::consts::SQRT_2);
            let v = (bright + 40.0 * light + 14.0 * dice.normal()).clamp(10.0, 245.0);
            // shading across the leaf (one half faces the light)
            let across = dice.uniform(-18.0, 18.0) / width;
            let paint = Paint::ramp(v, -sin * across, cos * across, cx + dx, cy + dy);
            let shape = if dice.chance(pointed) {
                Shape::Leaf {
                    cx: cx + dx,
                    cy: cy + dy,
                    len,
                    width,
                    cos,
                    sin,
                }
            } else {
                Shape::Ellipse {
                    cx: cx + dx,
                    cy: cy + dy,
                    rx: 0.5 * len,
                    ry: 0.5 * width,
                    cos,
                    sin,
                }
            };
            d.push(shape, paint);
            if len > 7.0 {
                let half = 0.4 * len;
                d.push(
                    Shape::Stroke {
                        x0: cx + dx - half * cos,
                        y0: cy + dy - half * sin,
                        x1: cx + dx + half * cos,
                        y1: cy + dy + half * sin,
                        hw: (0.03 * len).max(0.25),
                        round: true,
                    },
                    Paint::flat((v - 30.0).max(5.0)),
                );
            }
        }
    }
    d.paint_over(&mut img, SUPERSAMPLING);
    img
}
