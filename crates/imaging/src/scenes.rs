//! Deterministic procedural scenes: the high-resolution ground truth of every synthetic
//! benchmark (registration, super-resolution, zoom).
//!
//! [`render`]`(scene, (rows, cols), seed)` is a pure function of its arguments: the same
//! call gives the same bytes on every run, machine and thread count (layout comes from a
//! seeded `Xoshiro256PlusPlus` stream, texture from hash-based gradient noise, and every
//! pixel row is computed independently of the others).
//!
//! The scenes ([`Scene`]):
//!
//! * [`Scene::Buildings`]: a street of building facades in three depth layers with window
//!   grids (frames, mullions, sills, ledges) at several scales, gable and flat roofs,
//!   perspective side walls with slanted windows, antennas, lamp posts, a fence of bars
//!   and a street with lane markings, under a cloudy sky.
//! * [`Scene::Text`]: a Snellen-chart-like page: rows of stroke-drawn capital letters
//!   (stroke = 1/5 of the letter height, like optotypes) shrinking geometrically from
//!   about 1/7 of the image height down to a few pixels, then fine print.
//! * [`Scene::Texture`]: natural texture: domain-warped fractal gradient noise mixed with
//!   ridged noise (rock, bark, terrain).
//! * [`Scene::Foliage`]: clusters of overlapping pointed and oval leaves with midribs at
//!   several scales, lit from the top left, over twigs and a dark background.
//! * [`Scene::Sinusoids`]: a mixture of 3–6 oriented 2-D sinusoids (as in thesis
//!   Fig 3.5), angular frequencies 0.12–1.0 rad/pixel with at least one in the 0.37–0.75
//!   band of the thesis's Gabor filters.
//! * [`Scene::Checkerboard`]: a rotated checkerboard (squares of 5–12 pixels) seen under
//!   a mild perspective, with uneven illumination.
//! * [`Scene::Mixed`]: a collage: the image split into rectangular panels, each holding
//!   one of the other scenes, with polygons and bars drawn across the panel borders.
//!
//! # Rendering
//!
//! Shapes are rasterised with `4 x 4` supersampling per pixel (the box filter of an
//! ideal sensor pixel), so edges are anti-aliased ramps whose position is encoded to
//! sub-pixel accuracy. Continuous fields are band-limited by construction (no noise
//! octave above 0.35 cycles/pixel, sinusoids below 0.16 cycles/pixel) and sampled at
//! pixel centres, or supersampled where they contain edges (checkerboard). A faint
//! fine-grain texture (standard deviation 2.5–4 grey levels) and a slow shading field are laid over the
//! man-made scenes so that no region is perfectly flat. Values are clamped to `0..=255`;
//! every scene spans most of that range.
//!
//! Layout sizes are proportional to `min(rows, cols) / 256` (a 512x512 scene shows the
//! same kind of picture as a 256x256 one, with twice the detail in pixels), except the
//! pixel-scale patterns (sinusoid frequencies, checker squares, the smallest letters,
//! grain), which keep their pixel size so every image has detail near the pixel scale.
//!
//! ```
//! use imaging::scenes::{render, Scene};
//! # fn main() -> imaging::Result<()> {
//! let a = render(Scene::Buildings, (64, 80), 7)?;
//! let b = render(Scene::Buildings, (64, 80), 7)?;
//! assert_eq!(a, b);
//! assert_eq!(a.dim(), (64, 80));
//! assert!(a.iter().all(|v| (0.0..=255.0).contains(v)));
//! # Ok(())
//! # }
//! ```

mod buildings;
mod dice;
mod glyphs;
mod natural;
mod noise;
mod patterns;
mod raster;
mod text;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::image::Image;
use dice::Dice;
use raster::{Drawing, Paint, Shape};

/// A kind of procedural scene; see the [module docs](self) for what each looks like.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scene {
    /// Man-made structure: building facades, windows, roofs, bars, a street.
    Buildings,
    /// Stroke-drawn letters in a Snellen-chart-like layout, many sizes.
    Text,
    /// Fractal (fBm) and ridged gradient-noise texture.
    Texture,
    /// Foliage: overlapping leaves at several scales.
    Foliage,
    /// A mixture of oriented 2-D sinusoids (thesis Fig 3.5).
    Sinusoids,
    /// A rotated, mildly projective checkerboard.
    Checkerboard,
    /// A collage of the other scenes with shapes across panel borders.
    Mixed,
}

impl Scene {
    /// Every scene, in declaration order.
    pub const ALL: [Scene; 7] = [
        Scene::Buildings,
        Scene::Text,
        Scene::Texture,
        Scene::Foliage,
        Scene::Sinusoids,
        Scene::Checkerboard,
        Scene::Mixed,
    ];

    /// The lower-case name used in data-set specs and file names (`"buildings"`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Scene::Buildings => "buildings",
            Scene::Text => "text",
            Scene::Texture => "texture",
            Scene::Foliage => "foliage",
            Scene::Sinusoids => "sinusoids",
            Scene::Checkerboard => "checkerboard",
            Scene::Mixed => "mixed",
        }
    }

    /// A per-scene salt for the random stream, so scenes with the same seed differ.
    fn salt(self) -> u64 {
        match self {
            Scene::Buildings => 0xB011_D125,
            Scene::Text => 0x7E47,
            Scene::Texture => 0x7E47_0BE5,
            Scene::Foliage => 0xF011_A6E5,
            Scene::Sinusoids => 0x5151_0105,
            Scene::Checkerboard => 0xC4EC_4E55,
            Scene::Mixed => 0x0A11_0F17,
        }
    }
}

impl std::str::FromStr for Scene {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let lower = s.to_ascii_lowercase();
        Scene::ALL
            .into_iter()
            .find(|sc| sc.name() == lower)
            .ok_or_else(|| {
                let names: Vec<&str> = Scene::ALL.iter().map(|sc| sc.name()).collect();
                format!("unknown scene '{s}' (expected one of {})", names.join(", "))
            })
    }
}

impl std::fmt::Display for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Smallest accepted side length, pixels: below this the layouts (window grids, letter
/// rows, panels) have no room.
pub const MIN_SIZE: usize = 16;

/// Largest accepted pixel count (`rows * cols`), 2²⁶ (e.g. 8192 x 8192): a guard against
/// accidental huge allocations.
pub const MAX_PIXELS: usize = 1 << 26;

/// Samples per pixel side when rasterising shapes: 16 samples per pixel quantise edge
/// coverage to 1/16, i.e. sub-pixel edge positions to 1/16 pixel on average, well below
/// the accuracy the registration benchmarks measure.
const SUPERSAMPLING: usize = 4;

/// Highest frequency (cycles/pixel) of any noise octave: safely below the 0.5 Nyquist
/// limit so continuous texture does not alias when sampled at pixel centres.
const MAX_FIELD_FREQUENCY: f64 = 0.35;

/// Renders `scene` at `dim = (rows, cols)` from `seed`: a pure function of its arguments
/// (identical bytes on every run), values in `0..=255`.
///
/// Errors: a side below [`MIN_SIZE`] or more than [`MAX_PIXELS`] pixels
/// ([`Error::InvalidParameter`]).
pub fn render(scene: Scene, dim: (usize, usize), seed: u64) -> Result<Image> {
    let (rows, cols) = dim;
    for (name, v) in [("rows", rows), ("cols", cols)] {
        if v < MIN_SIZE {
            return Err(Error::InvalidParameter {
                name,
                value: v as f64,
                reason: "scene sides must be at least 16 pixels",
            });
        }
    }
    match rows.checked_mul(cols) {
        Some(n) if n <= MAX_PIXELS => {}
        _ => {
            return Err(Error::InvalidParameter {
                name: "rows * cols",
                value: rows as f64 * cols as f64,
                reason: "scene must have at most 2^26 pixels",
            });
        }
    }
    let mut img = render_unchecked(scene, dim, seed);
    raster::map_pixels(&mut img, |_, _, v| v.clamp(0.0, 255.0));
    Ok(img)
}

/// Renders a scene of a validated size (sides ≥ [`MIN_SIZE`]), before the final clamp.
fn render_unchecked(scene: Scene, dim: (usize, usize), seed: u64) -> Image {
    let mut dice = Dice::new(seed, scene.salt());
    match scene {
        Scene::Buildings => buildings::render(dim, &mut dice),
        Scene::Text => text::render(dim, &mut dice),
        Scene::Texture => natural::texture(dim, &mut dice),
        Scene::Foliage => natural::foliage(dim, &mut dice),
        Scene::Sinusoids => patterns::sinusoids(dim, &mut dice),
        Scene::Checkerboard => patterns::checkerboard(dim, &mut dice),
        Scene::Mixed => mixed(dim, &mut dice),
    }
}

/// `min(rows, cols) / 256`: the layout scale of a scene.
fn layout_unit(dim: (usize, usize)) -> f64 {
    dim.0.min(dim.1) as f64 / 256.0
}

/// A panel of the [`Scene::Mixed`] collage: `(row0, col0, rows, cols)`.
type Panel = (usize, usize, usize, usize);

/// How many times the collage is split at most (up to 2³ = 8 panels).
const MIXED_SPLIT_DEPTH: usize = 3;

/// Recursive guillotine split of a panel along its longer side, keeping every part at
/// least [`MIN_SIZE`] wide.
fn split_panel(p: Panel, depth: usize, dice: &mut Dice, out: &mut Vec<Panel>) {
    let (r0, c0, h, w) = p;
    let long = h.max(w);
    // the root is always split (when it can be); deeper panels sometimes stay whole
    let keep_whole = depth < MIXED_SPLIT_DEPTH && dice.chance(0.15);
    if depth == 0 || long < 2 * MIN_SIZE || keep_whole {
        out.push(p);
        return;
    }
    let at = ((long as f64 * dice.uniform(0.35, 0.65)).round() as usize).clamp(MIN_SIZE, long - MIN_SIZE);
    if w >= h {
        split_panel((r0, c0, h, at), depth - 1, dice, out);
        split_panel((r0, c0 + at, h, w - at), depth - 1, dice, out);
    } else {
        split_panel((r0, c0, at, w), depth - 1, dice, out);
        split_panel((r0 + at, c0, h - at, w), depth - 1, dice, out);
    }
}

/// The [`Scene::Mixed`] collage.
fn mixed(dim: (usize, usize), dice: &mut Dice) -> Image {
    let (rows, cols) = dim;
    let mut panels = Vec::new();
    split_panel((0, 0, rows, cols), MIXED_SPLIT_DEPTH, dice, &mut panels);
    let mut kinds = [
        Scene::Buildings,
        Scene::Text,
        Scene::Texture,
        Scene::Foliage,
        Scene::Sinusoids,
        Scene::Checkerboard,
    ];
    dice.shuffle(&mut kinds);
    let mut img = Image::zeros(dim);
    for (k, &(r0, c0, h, w)) in panels.iter().enumerate() {
        let kind = kinds[k % kinds.len()];
        let sub = render_unchecked(kind, (h, w), dice.seed());
        img.slice_mut(ndarray::s![r0..r0 + h, c0..c0 + w]).assign(&sub);
    }

    // shapes across the panel borders: convex polygons and long bars
    let unit = layout_unit(dim);
    let (hf, wf) = (rows as f64, cols as f64);
    let mut d = Drawing::new();
    let n_polys = dice.int(4, 8);
    for _ in 0..n_polys {
        let (cx, cy) = (dice.uniform(0.0, wf), dice.uniform(0.0, hf));
        let rad = dice.uniform(8.0, 28.0) * unit;
        let n = dice.int(3, 7);
        let phase = dice.uniform(0.0, std::f64::consts::TAU);
        let pts: Vec<(f64, f64)> = (0..n)
            .map(|i| {
                let a = phase + std::f64::consts::TAU * (i as f64 + dice.uniform(-0.3, 0.3)) / n as f64;
                let r = rad * dice.uniform(0.75, 1.0);
                (cx + r * a.cos(), cy + r * a.sin())
            })
            .collect();
        let v = if dice.chance(0.5) {
            dice.uniform(10.0, 60.0)
        } else {
            dice.uniform(190.0, 245.0)
        };
        d.push(Shape::Polygon(pts), Paint::flat(v));
    }
    let n_bars = dice.int(2, 5);
    for _ in 0..n_bars {
        let (cx, cy) = (dice.uniform(0.0, wf), dice.uniform(0.0, hf));
        let len = dice.uniform(0.3, 0.7) * wf.max(hf);
        let a = dice.uniform(0.0, std::f64::consts::PI);
        let (dx, dy) = (0.5 * len * a.cos(), 0.5 * len * a.sin());
        let hw = dice.uniform(1.0, 3.5) * unit;
        let v = if dice.chance(0.5) {
            dice.uniform(15.0, 50.0)
        } else {
            dice.uniform(200.0, 240.0)
        };
        d.push(
            Shape::Stroke {
                x0: cx - dx,
                y0: cy - dy,
                x1: cx + dx,
                y1: cy + dy,
                hw,
                round: false,
            },
            Paint::flat(v),
        );
    }
    d.paint_over(&mut img, SUPERSAMPLING);
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Mean gradient magnitude (central differences) and standard deviation.
    fn texture_stats(img: &Image) -> (f64, f64) {
        let (h, w) = img.dim();
        let mut g = 0.0;
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let gx = f64::from(img[[y, x + 1]] - img[[y, x - 1]]) / 2.0;
                let gy = f64::from(img[[y + 1, x]] - img[[y - 1, x]]) / 2.0;
                g += gx.hypot(gy);
            }
        }
        let n = img.len() as f64;
        let mean = img.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var = img.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n;
        (g / ((h - 2) * (w - 2)) as f64, var.sqrt())
    }

    /// Fraction of the 16x16 blocks whose standard deviation is below 2 grey levels.
    fn flat_block_fraction(img: &Image) -> f64 {
        let (h, w) = img.dim();
        let (mut flat, mut total) = (0usize, 0usize);
        for by in (0..h - 15).step_by(16) {
            for bx in (0..w - 15).step_by(16) {
                let block = img.slice(ndarray::s![by..by + 16, bx..bx + 16]);
                let n = block.len() as f64;
                let m = block.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
                let var = block.iter().map(|&v| (f64::from(v) - m).powi(2)).sum::<f64>() / n;
                total += 1;
                if var.sqrt() < 2.0 {
                    flat += 1;
                }
            }
        }
        flat as f64 / total as f64
    }

    #[test]
    fn render_is_deterministic_and_seeded() {
        for scene in Scene::ALL {
            let a = render(scene, (96, 112), 42).unwrap();
            let b = render(scene, (96, 112), 42).unwrap();
            assert_eq!(a, b, "{scene}");
            let c = render(scene, (96, 112), 43).unwrap();
            let diff = a
                .iter()
                .zip(c.iter())
                .filter(|(p, q)| (*p - *q).abs() > 1.0)
                .count();
            assert!(
                diff > a.len() / 4,
                "{scene}: seeds 42 and 43 differ in only {diff} pixels"
            );
        }
    }

    #[test]
    fn render_does_not_depend_on_the_thread_count() {
        let in_pool = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| render(Scene::Mixed, (80, 72), 11).unwrap())
        };
        assert_eq!(in_pool(1), in_pool(3));
    }

    #[test]
    fn same_seed_gives_different_scenes() {
        let a = render(Scene::Texture, (64, 64), 5).unwrap();
        let b = render(Scene::Foliage, (64, 64), 5).unwrap();
        assert_ne!(a, b);
    }

    #[test]
    fn every_scene_is_rich_in_texture_and_in_range() {
        for scene in Scene::ALL {
            for (dim, seed) in [((128, 128), 1u64), ((160, 200), 2), ((256, 256), 3)] {
                let img = render(scene, dim, seed).unwrap();
                assert_eq!(img.dim(), dim);
                assert!(img.iter().all(|v| (0.0..=255.0).contains(v)), "{scene}");
                let (grad, std) = texture_stats(&img);
                let flat = flat_block_fraction(&img);
                assert!(grad > 5.0, "{scene} {dim:?}: mean gradient {grad}");
                assert!(std > 25.0, "{scene} {dim:?}: std {std}");
                assert!(flat < 0.05, "{scene} {dim:?}: {flat} of the blocks are flat");
                let (lo, hi) = img
                    .iter()
                    .fold((255.0f32, 0.0f32), |(a, b), &v| (a.min(v), b.max(v)));
                assert!(hi - lo > 120.0, "{scene}: range {lo}..{hi}");
            }
        }
    }

    #[test]
    fn smallest_size_and_odd_shapes_render() {
        for scene in Scene::ALL {
            for dim in [(16, 16), (16, 61), (45, 17)] {
                let img = render(scene, dim, 9).unwrap();
                assert_eq!(img.dim(), dim);
                assert!(img.iter().all(|v| v.is_finite() && (0.0..=255.0).contains(v)));
            }
        }
    }

    #[test]
    fn bad_sizes_are_errors() {
        assert!(matches!(
            render(Scene::Text, (15, 64), 0),
            Err(Error::InvalidParameter { name: "rows", .. })
        ));
        assert!(matches!(
            render(Scene::Text, (64, 0), 0),
            Err(Error::InvalidParameter { name: "cols", .. })
        ));
        assert!(render(Scene::Text, (1 << 14, 1 << 13), 0).is_err());
        assert!(render(Scene::Text, (usize::MAX, usize::MAX), 0).is_err());
    }

    #[test]
    fn names_round_trip() {
        for scene in Scene::ALL {
            assert_eq!(scene.name().parse::<Scene>().unwrap(), scene);
            assert_eq!(scene.to_string(), scene.name());
        }
        assert!("fog".parse::<Scene>().is_err());
        assert_eq!("TEXT".parse::<Scene>().unwrap(), Scene::Text);
    }
}
