//! From the resolution front to the camera's zoom (sections 4.5, 4.5.1).
//!
//! "The desired zoom of the camera is calculated from the predicted resolution-front
//! value. It is done by finding a largest rectangle (usually located at the center)
//! for which the maximum resolution-front value is less than or equal to the size of
//! the image divided by the size of the rectangle." A zoom `Z` about the image centre
//! keeps the centred rectangle of `1/Z` of each side; [`plan_zoom`] takes the smallest
//! `Z` (on the front's step) for which every patch inside needs at most `Z`: what lies
//! outside is the data lost at the boundary.
//!
//! The constraint "penalty for not zooming-in" (4.5.1) keeps a few blocks that need a
//! very high zoom from deciding it: from the curve of the share of blocks needing more
//! than each zoom (of those needing any), the first zoom where the share falls below a
//! threshold caps the front before the rectangle is chosen.

use ndarray::ArrayView2;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::patch::PatchGrid;

/// Parameters of [`plan_zoom`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ZoomConstraints {
    /// Penalty for not zooming in: the share of zoom-needing blocks allowed to need more
    /// than the chosen zoom (default 0.05; 0 disables the cap).
    pub penalty_share: f32,
    /// Zoom step, and the smallest change considered (default 0.25).
    pub step: f32,
}

impl Default for ZoomConstraints {
    fn default() -> Self {
        Self {
            penalty_share: 0.05,
            step: crate::rear::ZOOM_STEP as f32,
        }
    }
}

/// The planned zoom.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ZoomPlan {
    /// Zoom factor about the image centre (`>= 1`).
    pub zoom: f32,
    /// The region kept, `[x, y, w, h]` in input pixels (x, y: top-left corner of the
    /// top-left pixel).
    pub rect: [f64; 4],
    /// The cap the penalty constraint put on the front (the largest zoom if none).
    pub cap: f32,
}

/// The zoom for `front` on `grid` over an image of `dim` (rows, cols); see the module doc.
///
/// Errors: a front not matching the grid, non-finite values, a bad step.
pub fn plan_zoom(
    front: ArrayView2<'_, f32>,
    grid: PatchGrid,
    dim: (usize, usize),
    cfg: &ZoomConstraints,
) -> Result<ZoomPlan> {
    if front.dim() != (grid.rows, grid.cols) || front.is_empty() {
        return Err(Error::InvalidParameter {
            name: "front",
            value: front.len() as f64,
            reason: "must have one value per patch of the grid",
        });
    }
    crate::error::positive("step", cfg.step as f64)?;
    if !(0.0..1.0).contains(&cfg.penalty_share) {
        return Err(Error::InvalidParameter {
            name: "penalty_share",
            value: cfg.penalty_share as f64,
            reason: "must lie in [0, 1)",
        });
    }
    if front.iter().any(|v| !v.is_finite()) {
        return Err(Error::InvalidParameter {
            name: "front",
            value: f64::NAN,
            reason: "must be finite",
        });
    }
    let max = front.iter().copied().fold(1.0f32, f32::max);
    let needing: Vec<f32> = front.iter().copied().filter(|&f| f > 1.0).collect();
    let mut cap = max;
    if cfg.penalty_share > 0.0 && !needing.is_empty() {
        let mut z = 1.0;
        while z < max {
            let share = needing.iter().filter(|&&f| f > z).count() as f32 / needing.len() as f32;
            if share < cfg.penalty_share {
                cap = z;
                break;
            }
            z += cfg.step;
        }
    }
    let (h, w) = (dim.0 as f64, dim.1 as f64);
    let rect_for = |z: f64| {
        let (rw, rh) = (w / z, h / z);
        [(w - rw) / 2.0, (h - rh) / 2.0, rw, rh]
    };
    let mut zoom = 1.0f32;
    loop {
        let [x0, y0, rw, rh] = rect_for(zoom as f64);
        // patches whose centre lies in the rectangle
        let worst = front
            .indexed_iter()
            .filter(|((r, c), _)| {
                let cy = (*r as f64 + 0.5) * grid.size as f64;
                let cx = (*c as f64 + 0.5) * grid.size as f64;
                cx >= x0 && cx <= x0 + rw && cy >= y0 && cy <= y0 + rh
            })
            .map(|(_, &f)| f.min(cap))
            .fold(1.0f32, f32::max);
        if worst <= zoom || zoom >= cap {
            break;
        }
        zoom += cfg.step;
    }
    Ok(ZoomPlan {
        zoom,
        rect: rect_for(zoom as f64),
        cap,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    #[test]
    fn zooms_until_the_centre_is_resolved() {
        let grid = PatchGrid {
            rows: 10,
            cols: 10,
            size: 4,
        };
        // the centre needs 2x, the border 3x
        let front = Array2::from_shape_fn((10, 10), |(r, c)| {
            if (3..7).contains(&r) && (3..7).contains(&c) {
                2.0
            } else if r == 0 {
                3.0
            } else {
                1.0
            }
        });
        let none = ZoomConstraints {
            penalty_share: 0.0,
            ..ZoomConstraints::default()
        };
        let p = plan_zoom(front.view(), grid, (40, 40), &none).unwrap();
        // at 1.25x the top row (3x) is cut off, but the centre still needs 2x
        assert_eq!(p.zoom, 2.0);
        assert_eq!(p.rect, [10.0, 10.0, 20.0, 20.0]);
        // a uniform front of 1 needs no zoom
        let ones = Array2::from_elem((10, 10), 1.0f32);
        assert_eq!(plan_zoom(ones.view(), grid, (40, 40), &none).unwrap().zoom, 1.0);
        // a single block of 5x in the centre: the penalty caps it
        let mut spike = Array2::from_elem((10, 10), 1.5f32);
        spike[[5, 5]] = 5.0;
        let capped = plan_zoom(spike.view(), grid, (40, 40), &ZoomConstraints::default()).unwrap();
        assert_eq!(capped.cap, 1.5);
        assert_eq!(capped.zoom, 1.5);
        assert_eq!(plan_zoom(spike.view(), grid, (40, 40), &none).unwrap().zoom, 5.0);
        assert!(
            plan_zoom(
                spike.view(),
                PatchGrid {
                    rows: 3,
                    cols: 3,
                    size: 4
                },
                (40, 40),
                &none
            )
            .is_err()
        );
    }
}
