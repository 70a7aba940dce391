//! Each image divided by its own local mean, so that a smooth gain field cancels.

use imaging::image::Image;
use ndarray::{ArrayView2, Axis};
use rayon::prelude::*;

use crate::error::Result;

/// Divides an image by its local mean (smooth gain cancels), keeping the global mean.
///
/// The local mean is a Gaussian of `sigma` pixels, computed on the image reduced by
/// 4 (two pyramid steps, then `sigma / 4`) and interpolated back bilinearly: it is far
/// smoother than that grid, and this is an order of magnitude cheaper.
pub(super) fn normalise_illumination(img: ArrayView2<'_, f32>, sigma: f64) -> Result<Image> {
    if sigma <= 0.0 {
        return Ok(img.to_owned());
    }
    let mean = img.iter().map(|&v| v as f64).sum::<f64>() / img.len().max(1) as f64;
    // Reduction of the image the local mean is computed on.
    const REDUCE_STEPS: usize = 2;
    let mut small = img.to_owned();
    let mut factor = 1.0;
    for _ in 0..REDUCE_STEPS {
        if small.dim().0.min(small.dim().1) < 16 || sigma / (2.0 * factor) < 1.0 {
            break;
        }
        small = crate::pyramid::downsample(small.view());
        factor *= 2.0;
    }
    let local = imaging::blur::gaussian_blur(small.view(), sigma / factor)?;
    // Floor on the local mean, as a fraction of the global mean: keeps black regions
    // from exploding into noise.
    const MEAN_FLOOR: f64 = 0.05;
    let floor = (MEAN_FLOOR * mean.abs()).max(1e-3) as f32;
    let m = mean as f32;
    // Bilinear interpolation of the local mean back to the image grid (fine x sits at
    // coarse (x + 0.5) / factor - 0.5, DESIGN.md's resampling grid; replicate border),
    // separably: the taps and weights of each column once, each row's coarse row once.
    let (ch, cw) = local.dim();
    let taps = |i: usize, n: usize| -> (usize, usize, f32) {
        let c = ((i as f64 + 0.5) / factor - 0.5).clamp(0.0, (n - 1) as f64);
        let i0 = (c as usize).min(n - 1);
        (i0, (i0 + 1).min(n - 1), (c - i0 as f64) as f32)
    };
    let xtaps: Vec<(usize, usize, f32)> = (0..img.dim().1).map(|x| taps(x, cw)).collect();
    let mut out = img.to_owned();
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each_init(
            || (vec![0.0f32; cw], vec![0.0f32; xtaps.len()]),
            |(lrow, lfull), (y, mut row)| {
                let (y0, y1, wy) = taps(y, ch);
                for ((l, &a), &b) in lrow.iter_mut().zip(local.row(y0)).zip(local.row(y1)) {
                    *l = a + wy * (b - a);
                }
                for (l, &(x0, x1, wx)) in lfull.iter_mut().zip(&xtaps) {
                    let (a, b) = (
                        lrow.get(x0).copied().unwrap_or(m),
                        lrow.get(x1).copied().unwrap_or(m),
                    );
                    *l = (a + wx * (b - a)).max(floor);
                }
                // the division in a plain loop of its own, which vectorises
                for (v, &l) in row.iter_mut().zip(lfull.iter()) {
                    *v = m * *v / l;
                }
            },
        );
    Ok(out)
}
