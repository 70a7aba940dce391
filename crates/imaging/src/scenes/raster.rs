//! Anti-aliased rasterisation of the scenes: shapes painted back to front with
//! supersampled coverage, continuous fields averaged over sub-pixel samples, and the
//! fine "grain" texture laid over a finished scene.
//!
//! Each output pixel `(col, row)` covers the square `[col − ½, col + ½] x [row − ½,
//! row + ½]` (DESIGN.md pixel-centre convention). A pixel's value is the mean over an
//! `s x s` grid of sample points at the centres of that square's sub-cells, i.e. the
//! box-filtered (sensor-integrated) scene: edges become ramps about one pixel wide at
//! any sub-pixel position, with no stair-casing beyond `1/s²` of the edge contrast.
//!
//! Every row is computed independently (rayon over rows) from the same immutable
//! description, so the result does not depend on thread count or scheduling.

use ndarray::Axis;
use rayon::prelude::*;

use super::MAX_FIELD_FREQUENCY;
use super::dice::Dice;
use super::noise::Fbm;
use crate::image::Image;

/// The sub-sample offsets of an `s x s` grid inside a pixel, relative to its centre.
fn sample_offsets(s: usize) -> Vec<f64> {
    (0..s).map(|k| (k as f64 + 0.5) / s as f64 - 0.5).collect()
}

/// A closed planar region in pixel coordinates.
#[derive(Debug, Clone)]
pub(crate) enum Shape {
    /// Axis-aligned rectangle `[x0, x1] x [y0, y1]`.
    Rect { x0: f64, y0: f64, x1: f64, y1: f64 },
    /// Ellipse with centre, semi-axes and the direction `(cos, sin)` of its first axis.
    Ellipse {
        cx: f64,
        cy: f64,
        rx: f64,
        ry: f64,
        cos: f64,
        sin: f64,
    },
    /// A pointed leaf: along its axis `u ∈ [−len/2, len/2]` the half-width is
    /// `width/2 (1 − (2u/len)²)`; axis direction `(cos, sin)`.
    Leaf {
        cx: f64,
        cy: f64,
        len: f64,
        width: f64,
        cos: f64,
        sin: f64,
    },
    /// A stroke of half-width `hw` along the segment `p0 → p1`: round caps (a capsule)
    /// or square caps (extended by `hw` past each end).
    Stroke {
        x0: f64,
        y0: f64,
        x1: f64,
        y1: f64,
        hw: f64,
        round: bool,
    },
    /// An annular sector: radius `r ± hw` about `(cx, cy)`, angles (atan2 of `(dy, dx)`
    /// with y down) from `start` through `start + sweep`, radians, `sweep ∈ (0, 2π]`.
    Arc {
        cx: f64,
        cy: f64,
        r: f64,
        hw: f64,
        start: f64,
        sweep: f64,
    },
    /// A simple or self-intersecting polygon (even–odd rule).
    Polygon(Vec<(f64, f64)>),
}

impl Shape {
    /// A stroke with square caps if it is horizontal or vertical (crisp letter corners),
    /// round caps otherwise (clean joins at any angle).
    pub(crate) fn stroke(x0: f64, y0: f64, x1: f64, y1: f64, hw: f64) -> Shape {
        let axis_aligned = (x0 - x1).abs() < 1e-9 || (y0 - y1).abs() < 1e-9;
        Shape::Stroke {
            x0,
            y0,
            x1,
            y1,
            hw,
            round: !axis_aligned,
        }
    }

    /// Bounding box `(x0, y0, x1, y1)`.
    fn bbox(&self) -> (f64, f64, f64, f64) {
        match self {
            Shape::Rect { x0, y0, x1, y1 } => (*x0, *y0, *x1, *y1),
            Shape::Ellipse {
                cx,
                cy,
                rx,
                ry,
                cos,
                sin,
            } => {
                let ex = ((rx * cos).powi(2) + (ry * sin).powi(2)).sqrt();
                let ey = ((rx * sin).powi(2) + (ry * cos).powi(2)).sqrt();
                (cx - ex, cy - ey, cx + ex, cy + ey)
            }
            Shape::Leaf {
                cx,
                cy,
                len,
                width,
                cos,
                sin,
            } => {
                let (a, b) = (0.5 * len, 0.5 * width);
                let ex = (a * cos).abs() + (b * sin).abs();
                let ey = (a * sin).abs() + (b * cos).abs();
                (cx - ex, cy - ey, cx + ex, cy + ey)
            }
            Shape::Stroke {
                x0, y0, x1, y1, hw, ..
            } => {
                // square caps reach at most hw·√2 past an end
                let m = hw * std::f64::consts::SQRT_2;
                (x0.min(*x1) - m, y0.min(*y1) - m, x0.max(*x1) + m, y0.max(*y1) + m)
            }
            Shape::Arc { cx, cy, r, hw, .. } => {
                let e = r + hw;
                (cx - e, cy - e, cx + e, cy + e)
            }
            Shape::Polygon(pts) => pts.iter().fold(
                (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY),
                |(a, b, c, d), &(x, y)| (a.min(x), b.min(y), c.max(x), d.max(y)),
            ),
        }
    }

    /// Whether the point `(x, y)` lies in the shape.
    #[inline]
    fn contains(&self, x: f64, y: f64) -> bool {
        match self {
            Shape::Rect { x0, y0, x1, y1 } => x >= *x0 && x <= *x1 && y >= *y0 && y <= *y1,
            Shape::Ellipse {
                cx,
                cy,
                rx,
                ry,
                cos,
                sin,
            } => {
                let (dx, dy) = (x - cx, y - cy);
                let u = (dx * cos + dy * sin) / rx;
                let v = (-dx * sin + dy * cos) / ry;
                u * u + v * v <= 1.0
            }
            Shape::Leaf {
                cx,
                cy,
                len,
                width,
                cos,
                sin,
            } => {
                let (dx, dy) = (x - cx, y - cy);
                let u = (dx * cos + dy * sin) * 2.0 / len;
                let v = (-dx * sin + dy * cos).abs() * 2.0 / width;
                u.abs() <= 1.0 && v <= 1.0 - u * u
            }
            Shape::Stroke {
                x0,
                y0,
                x1,
                y1,
                hw,
                round,
            } => {
                let (ex, ey) = (x1 - x0, y1 - y0);
                let len2 = ex * ex + ey * ey;
                let (px, py) = (x - x0, y - y0);
                if len2 <= 0.0 {
                    return if *round {
                        px * px + py * py <= hw * hw
                    } else {
                        px.abs() <= *hw && py.abs() <= *hw
                    };
                }
                let len = len2.sqrt();
                let along = (px * ex + py * ey) / len;
                let across = (px * ey - py * ex) / len;
                if *round {
                    let t = along.clamp(0.0, len);
                    let (dx, dy) = (along - t, across);
                    dx * dx + dy * dy <= hw * hw
                } else {
                    along >= -hw && along <= len + hw && across.abs() <= *hw
                }
            }
            Shape::Arc {
                cx,
                cy,
                r,
                hw,
                start,
                sweep,
            } => {
                let (dx, dy) = (x - cx, y - cy);
                let d = (dx * dx + dy * dy).sqrt();
                if (d - r).abs() > *hw {
                    return false;
                }
                if *sweep >= std::f64::consts::TAU {
                    return true;
                }
                let rel = (dy.atan2(dx) - start).rem_euclid(std::f64::consts::TAU);
                rel <= *sweep
            }
            Shape::Polygon(pts) => {
                let mut inside = false;
                let n = pts.len();
                let mut j = n.wrapping_sub(1);
                for i in 0..n {
                    let (xi, yi) = pts[i];
                    let (xj, yj) = pts[j];
                    if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
                        inside = !inside;
                    }
                    j = i;
                }
                inside
            }
        }
    }
}

/// How a shape is filled: `value + gx (x − ox) + gy (y − oy)` on the 0..255 scale (a
/// flat colour or a linear shading ramp).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Paint {
    pub value: f32,
    pub gx: f32,
    pub gy: f32,
    pub ox: f64,
    pub oy: f64,
}

impl Paint {
    /// A flat fill.
    pub(crate) fn flat(value: f64) -> Self {
        Self {
            value: value as f32,
            gx: 0.0,
            gy: 0.0,
            ox: 0.0,
            oy: 0.0,
        }
    }

    /// A linear ramp of `value` at `(ox, oy)` changing by `(gx, gy)` per pixel.
    pub(crate) fn ramp(value: f64, gx: f64, gy: f64, ox: f64, oy: f64) -> Self {
        Self {
            value: value as f32,
            gx: gx as f32,
            gy: gy as f32,
            ox,
            oy,
        }
    }

    #[inline]
    fn at(&self, x: f64, y: f64) -> f32 {
        self.value + self.gx * (x - self.ox) as f32 + self.gy * (y - self.oy) as f32
    }
}

/// Rows per band of the shape index of [`Drawing::paint_over`].
const BAND_ROWS: usize = 16;

/// A shape with its paint and cached bounding box.
#[derive(Debug, Clone)]
struct Item {
    shape: Shape,
    paint: Paint,
    bbox: (f64, f64, f64, f64),
}

/// An ordered list of painted shapes; later shapes cover earlier ones.
#[derive(Debug, Clone, Default)]
pub(crate) struct Drawing {
    items: Vec<Item>,
}

impl Drawing {
    /// An empty drawing.
    pub(crate) fn new() -> Self {
        Self::default()
    }

    /// Adds `shape` on top of everything drawn so far. Degenerate shapes (non-finite
    /// coordinates, empty bounding box) are skipped.
    pub(crate) fn push(&mut self, shape: Shape, paint: Paint) {
        let bbox = shape.bbox();
        let ok = [bbox.0, bbox.1, bbox.2, bbox.3].iter().all(|v| v.is_finite())
            && bbox.2 >= bbox.0
            && bbox.3 >= bbox.1;
        if ok {
            self.items.push(Item { shape, paint, bbox });
        }
    }

    /// Number of shapes.
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.items.len()
    }

    /// Paints the drawing over `img` (whose pixels are the background) with `s x s`
    /// supersampling: inside a pixel touched by any shape, every sample starts at the
    /// pixel's background value, each shape overwrites the samples it covers, and the
    /// pixel becomes the mean of its samples.
    pub(crate) fn paint_over(&self, img: &mut Image, s: usize) {
        let s = s.max(1);
        let cols = img.ncols();
        if cols == 0 {
            return;
        }
        let rows = img.nrows();
        let offs = sample_offsets(s);
        let ss = s * s;
        // Index the shapes by bands of rows (in drawing order, so painter's order holds
        // within a band): a row then visits only the shapes that can reach it.
        let mut bands: Vec<Vec<usize>> = vec![Vec::new(); rows.div_ceil(BAND_ROWS)];
        for (k, it) in self.items.iter().enumerate() {
            let (_, by0, _, by1) = it.bbox;
            if by1 < -0.5 || by0 > rows as f64 - 0.5 {
                continue;
            }
            // rows whose pixel square [r − ½, r + ½] meets [by0, by1]
            let r0 = (by0 - 0.5).ceil().max(0.0) as usize;
            let r1 = ((by1 + 0.5).floor().max(0.0) as usize).min(rows - 1);
            for band in bands.iter_mut().take(r1 / BAND_ROWS + 1).skip(r0 / BAND_ROWS) {
                band.push(k);
            }
        }
        img.axis_iter_mut(Axis(0))
            .into_par_iter()
            .enumerate()
            .for_each(|(r, mut row)| {
                let yc = r as f64;
                // per-row scratch: the samples of every pixel, and which pixels were touched
                let mut samples = vec![0.0f32; cols * ss];
                let mut touched = vec![false; cols];
                let band: &[usize] = bands.get(r / BAND_ROWS).map_or(&[], |b| b.as_slice());
                for it in band.iter().filter_map(|&k| self.items.get(k)) {
                    let (bx0, by0, bx1, by1) = it.bbox;
                    if by1 < yc - 0.5 || by0 > yc + 0.5 || bx1 < -0.5 || bx0 > cols as f64 - 0.5 {
                        continue;
                    }
                    let c0 = (bx0 + 0.5).floor().max(0.0) as usize;
                    let c1 = ((bx1 + 0.5).floor() as usize).min(cols - 1);
                    for c in c0..=c1 {
                        let px = &mut samples[c * ss..(c + 1) * ss];
                        if !touched[c] {
                            px.fill(row[c]);
                            touched[c] = true;
                        }
                        let xc = c as f64;
                        for (j, oy) in offs.iter().enumerate() {
                            let y = yc + oy;
                            for (i, ox) in offs.iter().enumerate() {
                                let x = xc + ox;
                                if it.shape.contains(x, y) {
                                    px[j * s + i] = it.paint.at(x, y);
                                }
                            }
                        }
                    }
                }
                for (c, v) in row.iter_mut().enumerate() {
                    if touched[c] {
                        let px = &samples[c * ss..(c + 1) * ss];
                        *v = px.iter().sum::<f32>() / ss as f32;
                    }
                }
            });
    }
}

/// Renders a continuous field `f(x, y)` (pixel coordinates) averaged over `s x s`
/// samples per pixel. `s = 1` samples the pixel centres (enough for a field that is
/// already band-limited).
pub(crate) fn render_field<F>(dim: (usize, usize), s: usize, f: F) -> Image
where
    F: Fn(f64, f64) -> f64 + Sync,
{
    let s = s.max(1);
    let offs = sample_offsets(s);
    let norm = 1.0 / (s * s) as f64;
    let mut img = Image::zeros(dim);
    img.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(r, mut row)| {
            for (c, v) in row.iter_mut().enumerate() {
                let mut acc = 0.0;
                for oy in &offs {
                    for ox in &offs {
                        acc += f(c as f64 + ox, r as f64 + oy);
                    }
                }
                *v = (acc * norm) as f32;
            }
        });
    img
}

/// Applies `v ← g(x, y, v)` to every pixel in parallel (centre coordinates).
pub(crate) fn map_pixels<G>(img: &mut Image, g: G)
where
    G: Fn(f64, f64, f32) -> f32 + Sync,
{
    img.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(r, mut row)| {
            for (c, v) in row.iter_mut().enumerate() {
                *v = g(c as f64, r as f64, *v);
            }
        });
}

/// Fine texture laid over a finished scene: a slow multiplicative shading field
/// (uneven lighting, weathering) and an additive fine-detail field (surface grain), both
/// band-limited fBm. It keeps flat paint from ever being perfectly flat, which
/// registration and super-resolution benchmarks need.
#[derive(Debug, Clone)]
pub(crate) struct Grain {
    shade: Fbm,
    shade_amp: f64,
    detail: Fbm,
    detail_amp: f64,
}

/// Period of the shading field's first octave in layout units (pixels at 256x256).
const SHADE_PERIOD: f64 = 90.0;
/// Period of the detail field's first octave, pixels: small enough that every 16x16
/// block sees a full cycle.
const DETAIL_PERIOD: f64 = 12.0;
/// Measured standard deviation of a 3-octave band-limited fBm (gain 0.5): converts the
/// requested detail standard deviation into an amplitude.
const DETAIL_FBM_STD: f64 = 0.2;

impl Grain {
    /// Shading of relative amplitude `shade_amp` (0.08 = about ±8 %) at the layout scale
    /// `unit`, and detail of standard deviation about `detail_std` grey levels.
    pub(crate) fn new(unit: f64, shade_amp: f64, detail_std: f64, dice: &mut Dice) -> Self {
        Self {
            shade: Fbm::band_limited(1.0 / (SHADE_PERIOD * unit), 3, MAX_FIELD_FREQUENCY, dice.seed()),
            shade_amp,
            detail: Fbm::band_limited(1.0 / DETAIL_PERIOD, 3, MAX_FIELD_FREQUENCY, dice.seed()),
            detail_amp: detail_std / DETAIL_FBM_STD,
        }
    }

    /// Applies `v ← v (1 + shade_amp·shade) + detail_amp·detail` at every pixel centre.
    pub(crate) fn apply(&self, img: &mut Image) {
        map_pixels(img, |x, y, v| {
            let g = 1.0 + self.shade_amp * self.shade.at(x, y);
            (f64::from(v) * g + self.detail_amp * self.detail.at(x, y)) as f32
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn supersampled_rect_coverage_is_its_area() {
        // a rectangle covering x in [1.25, 3.0], y in [-1, 10] on a 0 background:
        // pixel 1 ([0.5, 1.5]) is 1/4 covered, pixels 2 full, pixel 3 half
        let mut img = Image::zeros((4, 6));
        let mut d = Drawing::new();
        d.push(
            Shape::Rect {
                x0: 1.25,
                y0: -1.0,
                x1: 3.0,
                y1: 10.0,
            },
            Paint::flat(100.0),
        );
        assert_eq!(d.len(), 1);
        d.paint_over(&mut img, 4);
        let row: Vec<f32> = img.row(2).to_vec();
        assert_eq!(row, vec![0.0, 25.0, 100.0, 50.0, 0.0, 0.0]);
    }

    #[test]
    fn disc_coverage_approximates_its_area() {
        let mut img = Image::zeros((40, 40));
        let mut d = Drawing::new();
        d.push(
            Shape::Ellipse {
                cx: 19.3,
                cy: 20.1,
                rx: 9.0,
                ry: 9.0,
                cos: 1.0,
                sin: 0.0,
            },
            Paint::flat(1.0),
        );
        d.paint_over(&mut img, 8);
        let area: f64 = img.iter().map(|&v| f64::from(v)).sum();
        let want = std::f64::consts::PI * 81.0;
        assert!((area - want).abs() / want < 0.01, "{area} vs {want}");
    }

    #[test]
    fn arc_polygon_and_leaf_membership() {
        let arc = Shape::Arc {
            cx: 0.0,
            cy: 0.0,
            r: 10.0,
            hw: 1.0,
            start: 0.0,
            sweep: std::f64::consts::PI,
        };
        assert!(arc.contains(0.0, 10.5)); // angle π/2 (below, y down)
        assert!(!arc.contains(0.0, -10.0)); // angle -π/2: outside the sweep
        assert!(!arc.contains(0.0, 8.0));
        let tri = Shape::Polygon(vec![(0.0, 0.0), (10.0, 0.0), (0.0, 10.0)]);
        assert!(tri.contains(2.0, 2.0) && !tri.contains(6.0, 6.0));
        let leaf = Shape::Leaf {
            cx: 0.0,
            cy: 0.0,
            len: 10.0,
            width: 4.0,
            cos: 1.0,
            sin: 0.0,
        };
        assert!(leaf.contains(0.0, 1.9) && !leaf.contains(4.0, 1.0) && leaf.contains(4.0, 0.3));
    }
}
