//! The resolution front of a down-sampled image, from the original's rear (eq 4.9).
//!
//! An image down-sampled by `k` needs, at a location whose original tolerated a
//! down-sampling `r`, the magnification
//!
//! ```text
//! f = k / r   if k / r > 1,   else 1.
//! ```
//!
//! A patch of the down-sampled image covers `k x k` patches of the original (for equal
//! patch sizes); its value is the second highest of theirs, "to avoid outliers"
//! (section 4.3.4).

use ndarray::{Array2, ArrayView2};

use crate::error::Result;
use crate::patch::PatchGrid;

/// The resolution front on the patch grid `lr_grid` of the original down-sampled by
/// `k`, from the original's `rear` on its `rear_patch`-pixel grid.
pub fn resolution_front(
    rear: ArrayView2<'_, f32>,
    rear_patch: usize,
    k: f64,
    lr_grid: PatchGrid,
) -> Result<Array2<f32>> {
    crate::error::positive("k", k)?;
    if rear.is_empty() {
        return Err(crate::Error::Empty {
            what: "resolution rear",
        });
    }
    let (rr, rc) = rear.dim();
    let span = lr_grid.size as f64 * k / rear_patch as f64;
    let mut values = Vec::new();
    Ok(Array2::from_shape_fn((lr_grid.rows, lr_grid.cols), |(r, c)| {
        // the original's patches under this one (LR patch edges at HR (X + 0.5) k - 0.5)
        let range = |i: usize, n: usize| {
            let lo = ((i as f64 * span).floor() as usize).min(n - 1);
            let hi = (((i + 1) as f64 * span).ceil() as usize).clamp(lo + 1, n);
            lo..hi
        };
        values.clear();
        for y in range(r, rr) {
            for x in range(c, rc) {
                values.push((k as f32 / rear[[y, x]]).max(1.0));
            }
        }
        values.sort_by(|a, b| b.total_cmp(a));
        values.get(1).or(values.first()).copied().unwrap_or(1.0)
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_eq_4_9_with_the_second_highest() {
        // rear 2 everywhere but one outlier patch of 1
        let mut rear = Array2::from_elem((8, 8), 2.0f32);
        rear[[0, 0]] = 1.0;
        let grid = PatchGrid {
            rows: 4,
            cols: 4,
            size: 4,
        };
        let f = resolution_front(rear.view(), 4, 2.0, grid).unwrap();
        // k / r = 1 everywhere but the outlier (2), which the second highest ignores
        assert!(f.iter().all(|&v| v == 1.0));
        let f = resolution_front(rear.view(), 4, 3.0, grid).unwrap();
        assert_eq!(f[[1, 1]], 1.5);
        assert!(resolution_front(rear.view(), 4, 0.0, grid).is_err());
    }
}
