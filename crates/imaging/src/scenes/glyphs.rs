//! A procedural stroke font of optotype-like capital letters (no font files).
//!
//! Each glyph lives in a unit box (`x` right, `y` down, both in `[0, 1]`) and is drawn
//! with strokes of width 1/5 of the letter height, the proportion of Snellen and Sloan
//! optotypes; stroke centre lines run at 0.1 and 0.9 so the ink fills the box.

use std::f64::consts::PI;

use super::raster::Shape;

/// One stroke of a glyph in unit-box coordinates.
#[derive(Debug, Clone, Copy)]
enum Part {
    /// A straight stroke between two points.
    Line(f64, f64, f64, f64),
    /// A circular arc: centre, radius, start angle and sweep in degrees (y down, so
    /// 90° points down).
    Arc(f64, f64, f64, f64, f64),
}

use Part::{Arc, Line};

/// Half the stroke width in unit-box coordinates (stroke = 1/5 of the height).
const HALF_STROKE: f64 = 0.1;
/// Stroke centre lines at the box edges.
const LO: f64 = 0.1;
const HI: f64 = 0.9;

/// The letters of the font, in the order of [`glyph_parts`].
pub(crate) const LETTERS: &[char] = &[
    'A', 'B', 'C', 'D', 'E', 'F', 'H', 'K', 'L', 'N', 'O', 'P', 'R', 'S', 'T', 'U', 'V', 'X', 'Z',
];

fn glyph_parts(letter: char) -> &'static [Part] {
    match letter {
        'A' => &[
            Line(0.5, LO, LO, HI),
            Line(0.5, LO, HI, HI),
            Line(0.28, 0.62, 0.72, 0.62),
        ],
        'B' => &[
            Line(LO, LO, LO, HI),
            Line(LO, LO, 0.5, LO),
            Line(LO, 0.5, 0.5, 0.5),
            Line(LO, HI, 0.5, HI),
            Arc(0.5, 0.3, 0.2, -90.0, 180.0),
            Arc(0.5, 0.7, 0.2, -90.0, 180.0),
        ],
        'C' => &[Arc(0.5, 0.5, 0.4, 40.0, 280.0)],
        'D' => &[
            Line(LO, LO, LO, HI),
            Line(LO, LO, 0.5, LO),
            Line(LO, HI, 0.5, HI),
            Arc(0.5, 0.5, 0.4, -90.0, 180.0),
        ],
        'E' => &[
            Line(LO, LO, LO, HI),
            Line(LO, LO, HI, LO),
            Line(LO, 0.5, 0.8, 0.5),
            Line(LO, HI, HI, HI),
        ],
        'F' => &[
            Line(LO, LO, LO, HI),
            Line(LO, LO, HI, LO),
            Line(LO, 0.5, 0.8, 0.5),
        ],
        'H' => &[Line(LO, LO, LO, HI), Line(HI, LO, HI, HI), Line(LO, 0.5, HI, 0.5)],
        'K' => &[
            Line(LO, LO, LO, HI),
            Line(HI, LO, 0.15, 0.6),
            Line(0.42, 0.42, HI, HI),
        ],
        'L' => &[Line(LO, LO, LO, HI), Line(LO, HI, HI, HI)],
        'N' => &[Line(LO, LO, LO, HI), Line(HI, LO, HI, HI), Line(LO, LO, HI, HI)],
        'O' => &[Arc(0.5, 0.5, 0.4, 0.0, 360.0)],
        'P' => &[
            Line(LO, LO, LO, HI),
            Line(LO, LO, 0.55, LO),
            Line(LO, 0.55, 0.55, 0.55),
            Arc(0.55, 0.325, 0.225, -90.0, 180.0),
        ],
        'R' => &[
            Line(LO, LO, LO, HI),
            Line(LO, LO, 0.55, LO),
            Line(LO, 0.55, 0.55, 0.55),
            Arc(0.55, 0.325, 0.225, -90.0, 180.0),
            Line(0.5, 0.58, HI, HI),
        ],
        'S' => &[Arc(0.5, 0.3, 0.2, 90.0, 240.0), Arc(0.5, 0.7, 0.2, 270.0, 240.0)],
        'T' => &[Line(LO, LO, HI, LO), Line(0.5, LO, 0.5, HI)],
        'U' => &[
            Line(LO, LO, LO, 0.5),
            Line(HI, LO, HI, 0.5),
            Arc(0.5, 0.5, 0.4, 0.0, 180.0),
        ],
        'V' => &[Line(LO, LO, 0.5, HI), Line(HI, LO, 0.5, HI)],
        'X' => &[Line(LO, LO, HI, HI), Line(HI, LO, LO, HI)],
        'Z' => &[Line(LO, LO, HI, LO), Line(HI, LO, LO, HI), Line(LO, HI, HI, HI)],
        _ => &[],
    }
}

/// The shapes of `letter` drawn in the box with top-left `(x, y)` and side `size`
/// pixels (letters are as wide as they are tall, like optotypes). Unknown letters give
/// no shapes.
pub(crate) fn glyph_shapes(letter: char, x: f64, y: f64, size: f64) -> Vec<Shape> {
    let hw = HALF_STROKE * size;
    glyph_parts(letter)
        .iter()
        .map(|p| match *p {
            Line(x0, y0, x1, y1) => {
                Shape::stroke(x + x0 * size, y + y0 * size, x + x1 * size, y + y1 * size, hw)
            }
            Arc(cx, cy, r, start, sweep) => Shape::Arc {
                cx: x + cx * size,
                cy: y + cy * size,
                r: r * size,
                hw,
                start: start * PI / 180.0,
                sweep: (sweep * PI / 180.0).min(2.0 * PI),
            },
        })
        .collect()
}

/// Whether a glyph is drawn only with horizontal and vertical strokes (used by tests).
#[cfg(test)]
fn is_rectilinear(letter: char) -> bool {
    glyph_parts(letter).iter().all(|p| match p {
        Line(x0, y0, x1, y1) => x0 == x1 || y0 == y1,
        Arc(..) => false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_letter_has_strokes_inside_its_box() {
        for &l in LETTERS {
            let parts = glyph_parts(l);
            assert!(!parts.is_empty(), "{l}");
            for p in parts {
                let (lo, hi) = match *p {
                    Line(x0, y0, x1, y1) => (x0.min(x1).min(y0.min(y1)), x0.max(x1).max(y0.max(y1))),
                    Arc(cx, cy, r, _, _) => ((cx - r).min(cy - r), (cx + r).max(cy + r)),
                };
                assert!(lo >= LO - 1e-9 && hi <= HI + 1e-9, "{l}: {lo}..{hi}");
            }
        }
        assert!(is_rectilinear('E') && !is_rectilinear('O'));
        assert!(glyph_shapes('?', 0.0, 0.0, 10.0).is_empty());
    }
}
