//! The randomness measure of the robust initialisation (section 4.3.6, eq 4.10).
//!
//! ```text
//! P_i = Σ_{j ∈ [-3, 3]²} σ_gr3(i + j) σ_in3(i + j)
//! ```
//!
//! `σ_in3` is the variation of intensity (standard deviation, intensities scaled to
//! `[0, 1]`) and `σ_gr3` the variation of the gradient angle in a 3 x 3 window. The angle
//! is taken modulo π ("to identify ridge-like structure as regular"), and its variation
//! is the circular one of the doubled angle, `1 - |mean e^{2iθ}|` in `[0, 1]`, which has
//! no seam at ±π/2. A ramp (high intensity, low angle variation) and noise (the
//! reverse) score low, random structure high. Step edges score high just beside the step,
//! where the angle of a noisy flat side is anything; the thesis removes them with the
//! Canny detector, as [`canny`] does here (edges dilated by a pixel). A patch's measure
//! is the mean of `P` over its pixels.

use std::collections::VecDeque;

use imaging::Image;
use ndarray::{Array2, ArrayView2};
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::patch::PatchGrid;

/// Parameters of the randomness measure. `Default`: the thesis's 3 x 3 and 7 x 7
/// windows, Canny with σ 1 and MATLAB's automatic thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RandomnessConfig {
    /// Half-width of the sum window of eq 4.10, pixels (default 3: 7 x 7).
    pub sum_radius: usize,
    /// Remove Canny edges from consideration (default true).
    pub remove_edges: bool,
    /// Canny's Gaussian smoothing, pixels (default 1).
    pub canny_sigma: f64,
    /// Share of pixels below Canny's high threshold (default 0.7, MATLAB's
    /// `PercentOfPixelsNotEdges`).
    pub canny_non_edge: f32,
    /// Canny's low threshold relative to the high one (default 0.4, MATLAB's).
    pub canny_low_ratio: f32,
}

impl Default for RandomnessConfig {
    fn default() -> Self {
        Self {
            sum_radius: 3,
            remove_edges: true,
            canny_sigma: 1.0,
            canny_non_edge: 0.7,
            canny_low_ratio: 0.4,
        }
    }
}

/// Canny edges of `img`: Gaussian smoothing, Sobel gradients, non-maximum suppression
/// and hysteresis between the automatic thresholds of `cfg`.
pub fn canny(img: ArrayView2<'_, f32>, cfg: &RandomnessConfig) -> Result<Array2<bool>> {
    let s = imaging::blur::gaussian_blur(img, cfg.canny_sigma)?;
    let (h, w) = s.dim();
    let at = |y: isize, x: isize| {
        s[[
            y.clamp(0, h as isize - 1) as usize,
            x.clamp(0, w as isize - 1) as usize,
        ]]
    };
    let mut mag = Array2::<f32>::zeros((h, w));
    let mut dir = Array2::<u8>::zeros((h, w));
    for y in 0..h as isize {
        for x in 0..w as isize {
            let gx = at(y - 1, x + 1) + 2.0 * at(y, x + 1) + at(y + 1, x + 1)
                - at(y - 1, x - 1)
                - 2.0 * at(y, x - 1)
                - at(y + 1, x - 1);
            let gy = at(y + 1, x - 1) + 2.0 * at(y + 1, x) + at(y + 1, x + 1)
                - at(y - 1, x - 1)
                - 2.0 * at(y - 1, x)
                - at(y - 1, x + 1);
            mag[[y as usize, x as usize]] = gx.hypot(gy);
            // direction quantised to 0, 45, 90, 135 degrees
            let a = gy.atan2(gx).rem_euclid(std::f32::consts::PI);
            dir[[y as usize, x as usize]] = ((a / std::f32::consts::FRAC_PI_4).round() as u8) % 4;
        }
    }
    let mut sorted: Vec<f32> = mag.iter().copied().collect();
    sorted.sort_by(f32::total_cmp);
    let idx = ((sorted.len() as f32 * cfg.canny_non_edge) as usize).min(sorted.len() - 1);
    let high = sorted[idx].max(f32::MIN_POSITIVE);
    let low = cfg.canny_low_ratio * high;
    let m = |y: isize, x: isize| {
        if y < 0 || x < 0 || y >= h as isize || x >= w as isize {
            0.0
        } else {
            mag[[y as usize, x as usize]]
        }
    };
    let mut strength = Array2::<u8>::zeros((h, w)); // 0 none, 1 weak, 2 strong
    for y in 0..h as isize {
        for x in 0..w as isize {
            let v = mag[[y as usize, x as usize]];
            let (dy, dx) = match dir[[y as usize, x as usize]] {
                0 => (0, 1),
                1 => (1, 1),
                2 => (1, 0),
                _ => (1, -1),
            };
            if v < m(y + dy, x + dx) || v < m(y - dy, x - dx) {
                continue;
            }
            strength[[y as usize, x as usize]] = if v >= high {
                2
            } else if v >= low {
                1
            } else {
                0
            };
        }
    }
    let mut edges = Array2::from_elem((h, w), false);
    let mut queue: VecDeque<(usize, usize)> = strength
        .indexed_iter()
        .filter(|(_, s)| **s == 2)
        .map(|(p, _)| p)
        .collect();
    for &(y, x) in &queue {
        edges[[y, x]] = true;
    }
    while let Some((y, x)) = queue.pop_front() {
        for dy in -1isize..=1 {
            for dx in -1isize..=1 {
                let (ny, nx) = (y as isize + dy, x as isize + dx);
                if ny < 0 || nx < 0 || ny >= h as isize || nx >= w as isize {
                    continue;
                }
                let (ny, nx) = (ny as usize, nx as usize);
                if strength[[ny, nx]] >= 1 && !edges[[ny, nx]] {
                    edges[[ny, nx]] = true;
                    queue.push_back((ny, nx));
                }
            }
        }
    }
    Ok(edges)
}

/// The per-pixel randomness `P` of eq 4.10.
pub fn randomness_map(img: ArrayView2<'_, f32>, cfg: &RandomnessConfig) -> Result<Image> {
    imaging::image::validate(img, "image")?;
    let (h, w) = img.dim();
    let px = |y: isize, x: isize| {
        img[[
            y.clamp(0, h as isize - 1) as usize,
            x.clamp(0, w as isize - 1) as usize,
        ]] / 255.0
    };
    // gradient angle as the doubled-angle unit vector
    let mut c2 = Array2::<f32>::zeros((h, w));
    let mut s2 = Array2::<f32>::zeros((h, w));
    for y in 0..h as isize {
        for x in 0..w as isize {
            let gx = px(y, x + 1) - px(y, x - 1);
            let gy = px(y + 1, x) - px(y - 1, x);
            let a = 2.0 * gy.atan2(gx);
            c2[[y as usize, x as usize]] = a.cos();
            s2[[y as usize, x as usize]] = a.sin();
        }
    }
    let edges = if cfg.remove_edges {
        Some(canny(img, cfg)?)
    } else {
        None
    };
    let near_edge = |y: isize, x: isize| {
        edges.as_ref().is_some_and(|e| {
            (-1..=1).any(|dy| {
                (-1..=1).any(|dx| {
                    let (yy, xx) = (y + dy, x + dx);
                    yy >= 0 && xx >= 0 && yy < h as isize && xx < w as isize && e[[yy as usize, xx as usize]]
                })
            })
        })
    };
    let mut q = Array2::<f32>::zeros((h, w));
    for y in 0..h as isize {
        for x in 0..w as isize {
            if near_edge(y, x) {
                continue;
            }
            let (mut s, mut ss, mut cc, mut sn) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let v = px(y + dy, x + dx);
                    s += v;
                    ss += v * v;
                    let (yy, xx) = (
                        (y + dy).clamp(0, h as isize - 1) as usize,
                        (x + dx).clamp(0, w as isize - 1) as usize,
                    );
                    cc += c2[[yy, xx]];
                    sn += s2[[yy, xx]];
                }
            }
            let sigma_in = (ss / 9.0 - (s / 9.0).powi(2)).max(0.0).sqrt();
            let sigma_gr = 1.0 - (cc * cc + sn * sn).sqrt() / 9.0;
            q[[y as usize, x as usize]] = sigma_in * sigma_gr;
        }
    }
    // the 7 x 7 sum, by a summed-area table
    let r = cfg.sum_radius as isize;
    let mut sat = Array2::<f64>::zeros((h + 1, w + 1));
    for y in 0..h {
        for x in 0..w {
            sat[[y + 1, x + 1]] = f64::from(q[[y, x]]) + sat[[y, x + 1]] + sat[[y + 1, x]] - sat[[y, x]];
        }
    }
    Ok(Array2::from_shape_fn((h, w), |(y, x)| {
        let (y0, y1) = (
            (y as isize - r).max(0) as usize,
            ((y as isize + r + 1) as usize).min(h),
        );
        let (x0, x1) = (
            (x as isize - r).max(0) as usize,
            ((x as isize + r + 1) as usize).min(w),
        );
        (sat[[y1, x1]] - sat[[y0, x1]] - sat[[y1, x0]] + sat[[y0, x0]]) as f32
    }))
}

/// The randomness measure of each patch of `grid`: the mean of `P` over its pixels.
pub fn patch_randomness(
    img: ArrayView2<'_, f32>,
    grid: PatchGrid,
    cfg: &RandomnessConfig,
) -> Result<Array2<f32>> {
    let p = randomness_map(img, cfg)?;
    let mut sum = Array2::<f32>::zeros((grid.rows, grid.cols));
    let mut n = Array2::<f32>::zeros((grid.rows, grid.cols));
    for ((y, x), &v) in p.indexed_iter() {
        let cell = [y / grid.size, x / grid.size];
        sum[cell] += v;
        n[cell] += 1.0;
    }
    Ok(Array2::from_shape_fn((grid.rows, grid.cols), |i| {
        sum[i] / n[i].max(1.0)
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_texture_scores_above_ramps_steps_and_flat() {
        let n = 48;
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as f32 / (1u64 << 31) as f32
        };
        let texture = Array2::from_shape_fn((n, n), |_| 40.0 + 170.0 * rnd());
        let ramp = Array2::from_shape_fn((n, n), |(_, x)| 4.0 * x as f32);
        let step = Array2::from_shape_fn((n, n), |(_, x)| if x < n / 2 { 40.0 } else { 210.0 });
        let mean = |img: &Array2<f32>| {
            let p = randomness_map(img.view(), &RandomnessConfig::default()).unwrap();
            p.mean().unwrap()
        };
        let (t, r, s) = (mean(&texture), mean(&ramp), mean(&step));
        assert!(t > 5.0 * r && t > 5.0 * s, "texture {t}, ramp {r}, step {s}");
        // the step's edge is found by Canny
        let e = canny(step.view(), &RandomnessConfig::default()).unwrap();
        assert!(
            e.column(n / 2 - 1)
                .iter()
                .chain(e.column(n / 2).iter())
                .filter(|&&v| v)
                .count()
                > n / 2
        );
        assert!(e.column(5).iter().all(|&v| !v));
    }
}
