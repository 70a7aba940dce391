//! [`super::Scene::Text`]: a Snellen-chart-like page of stroke-drawn letters.

use super::dice::Dice;
use super::glyphs::{LETTERS, glyph_shapes};
use super::noise::Fbm;
use super::raster::{Drawing, Grain, Paint, Shape, render_field};
use super::{MAX_FIELD_FREQUENCY, SUPERSAMPLING, layout_unit};
use crate::image::Image;

/// Smallest letter height, pixels: a stroke of 0.6 pixel, at the limit of legibility
/// (the last line of the chart tests sub-pixel reconstruction).
const MIN_LETTER: f64 = 3.0;

/// Relative amplitude of the uneven lighting of the page.
const SHADE: f64 = 0.06;
/// Standard deviation of the paper grain, grey levels.
const GRAIN_STD: f64 = 4.0;

/// Renders the scene.
pub(super) fn render(dim: (usize, usize), dice: &mut Dice) -> Image {
    let (rows, cols) = dim;
    let (h, w) = (rows as f64, cols as f64);
    let unit = layout_unit(dim);

    // paper: light, with a faint mottled texture
    let paper = dice.uniform(205.0, 232.0);
    let mottle = Fbm::band_limited(1.0 / (40.0 * unit), 5, MAX_FIELD_FREQUENCY, dice.seed());
    let mut img = render_field(dim, 1, |x, y| paper + 10.0 * mottle.at(x, y));

    let mut d = Drawing::new();
    let ratio = dice.uniform(0.76, 0.84);
    let margin_x = 0.03 * w;
    let margin_y = 0.03 * h;
    let mut size = h * dice.uniform(0.12, 0.16);
    let mut y = margin_y;
    while y + size <= h - 0.5 * margin_y {
        let gap = size * dice.uniform(0.25, 0.6);
        let n = ((w - 2.0 * margin_x + gap) / (size + gap)).floor();
        if n < 1.0 {
            size *= ratio;
            continue;
        }
        let total = n * size + (n - 1.0) * gap;
        let x0 = 0.5 * (w - total);
        let ink = dice.uniform(22.0, 60.0);
        for i in 0..n as usize {
            let letter = dice.pick(LETTERS, 'E');
            let x = x0 + i as f64 * (size + gap);
            for s in glyph_shapes(letter, x, y, size) {
                d.push(s, Paint::flat(ink));
            }
        }
        let advance = size * dice.uniform(1.3, 1.5);
        // a rule under some lines, as on printed charts
        if dice.chance(0.25) {
            let ry = y + size + 0.5 * (advance - size);
            let hw = (0.04 * size).max(0.35);
            d.push(Shape::stroke(x0, ry, x0 + total, ry, hw), Paint::flat(ink));
        }
        y += advance;
        // shrink geometrically, then stay at fine-print sizes
        size = (size * ratio).max(MIN_LETTER * dice.uniform(1.0, 1.4));
    }
    d.paint_over(&mut img, SUPERSAMPLING);

    Grain::new(unit, SHADE, GRAIN_STD, dice).apply(&mut img);
    img
}
