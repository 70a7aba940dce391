//! Coarse-to-fine image pyramids on the DESIGN.md resampling grid.
//!
//! Level `l + 1` halves level `l`: coarse pixel `X` covers fine pixels `2X` and `2X + 1`,
//! so its centre sits at fine coordinate `x = 2X + 0.5` (the grid of
//! `Transform::resampling(0.5)`). Anti-aliasing uses the binomial kernel
//! `[1, 3, 3, 1] / 8` centred on that point, with reflected borders.
//! A transform between level-`l` images is converted with [`Transform::rescaled`].

use imaging::geometry::Transform;
use imaging::image::Image;
use imaging::warp::reflect_index as reflect;
use ndarray::{Array2, ArrayView2, Axis};
use rayon::prelude::*;

use crate::error::Result;

/// Binomial taps of the half-pixel-centred anti-aliasing filter.
const TAPS: [f32; 4] = [0.125, 0.375, 0.375, 0.125];

/// Halves an image (rows and columns, rounding down; at least 1 pixel).
pub fn downsample(img: ArrayView2<'_, f32>) -> Image {
    let (h, w) = img.dim();
    let (h2, w2) = ((h / 2).max(1), (w / 2).max(1));
    // columns first, then rows
    let mut tmp = Array2::<f32>::zeros((h, w2));
    tmp.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(y, mut row)| {
            let src = img.row(y);
            for (xo, v) in row.iter_mut().enumerate() {
                let base = 2 * xo as isize - 1;
                *v = TAPS
                    .iter()
                    .enumerate()
                    .map(|(k, t)| t * src[reflect(base + k as isize, w)])
                    .sum();
            }
        });
    let mut out = Array2::<f32>::zeros((h2, w2));
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(yo, mut row)| {
            let base = 2 * yo as isize - 1;
            for (k, t) in TAPS.iter().enumerate() {
                let src = tmp.row(reflect(base + k as isize, h));
                row.scaled_add(*t, &src);
            }
        });
    out
}

/// A pyramid: `levels[0]` is the input, each next level half the size.
#[derive(Debug, Clone)]
pub struct Pyramid {
    /// The levels, finest first.
    pub levels: Vec<Image>,
}

impl Pyramid {
    /// Builds levels until the smaller side would drop below `min_side` or
    /// `max_levels` levels exist (at least one level).
    pub fn build(img: ArrayView2<'_, f32>, max_levels: usize, min_side: usize) -> Self {
        let mut levels = vec![img.to_owned()];
        while levels.len() < max_levels.max(1) {
            let Some(last) = levels.last() else { break };
            let (h, w) = last.dim();
            if h.min(w) / 2 < min_side {
                break;
            }
            let next = downsample(last.view());
            levels.push(next);
        }
        Self { levels }
    }

    /// Number of levels.
    pub fn len(&self) -> usize {
        self.levels.len()
    }

    /// True if there are no levels (never, for a built pyramid).
    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }
}

/// The number of levels a pyramid of `dim` would have (see [`Pyramid::build`]).
pub fn level_count(dim: (usize, usize), max_levels: usize, min_side: usize) -> usize {
    let mut n = 1;
    let mut side = dim.0.min(dim.1);
    while n < max_levels.max(1) && side / 2 >= min_side {
        side /= 2;
        n += 1;
    }
    n
}

/// A level-0 transform expressed at level `level` (each level halves).
pub fn to_level(h: &Transform, level: usize) -> Result<Transform> {
    if level == 0 {
        return Ok(*h);
    }
    Ok(h.rescaled(0.5f64.powi(level as i32))?)
}

/// A level-`level` transform expressed at level 0.
pub fn from_level(h: &Transform, level: usize) -> Result<Transform> {
    if level == 0 {
        return Ok(*h);
    }
    Ok(h.rescaled(2f64.powi(level as i32))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downsampled_ramp_lands_on_the_half_pixel_grid() {
        // f(x) = x: coarse pixel X must read 2X + 0.5 away from the border
        let img = Image::from_shape_fn((16, 32), |(_, x)| x as f32);
        let d = downsample(img.view());
        assert_eq!(d.dim(), (8, 16));
        for x in 1..15 {
            assert!((d[[4, x]] - (2.0 * x as f32 + 0.5)).abs() < 1e-5);
        }
    }

    #[test]
    fn level_conversion_round_trips() {
        let h = Transform::affine(1.01, 0.02, -0.01, 0.99, 3.0, -2.0);
        let back = from_level(&to_level(&h, 2).unwrap(), 2).unwrap();
        for (a, b) in h.matrix().iter().flatten().zip(back.matrix().iter().flatten()) {
            assert!((a - b).abs() < 1e-12);
        }
        // a 4 px shift at level 0 is a 1 px shift at level 2
        let t = to_level(&Transform::translation(4.0, 0.0), 2).unwrap();
        assert!((t.matrix()[0][2] - 1.0).abs() < 1e-12);
    }
}
