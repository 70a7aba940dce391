//! Image gradients by central differences (one-sided at the border).

use imaging::image::Image;
use ndarray::{ArrayView2, Zip};

/// `(∂I/∂x, ∂I/∂y)` by central differences `(I[x+1] - I[x-1]) / 2`, one-sided at the
/// border.
pub fn central_gradient(img: ArrayView2<'_, f32>) -> (Image, Image) {
    let (h, w) = img.dim();
    let mut gx = Image::zeros((h, w));
    let mut gy = Image::zeros((h, w));
    Zip::indexed(&mut gx).and(&mut gy).par_for_each(|(y, x), gx, gy| {
        let (xl, xr) = (x.saturating_sub(1), (x + 1).min(w - 1));
        let (yu, yd) = (y.saturating_sub(1), (y + 1).min(h - 1));
        let dx = (xr - xl).max(1) as f32;
        let dy = (yd - yu).max(1) as f32;
        *gx = (img[[y, xr]] - img[[y, xl]]) / dx;
        *gy = (img[[yd, x]] - img[[yu, x]]) / dy;
    });
    (gx, gy)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_of_a_plane() {
        let img = Image::from_shape_fn((8, 9), |(y, x)| 2.0 * x as f32 - 3.0 * y as f32);
        let (gx, gy) = central_gradient(img.view());
        assert!(gx.iter().all(|v| (v - 2.0).abs() < 1e-5));
        assert!(gy.iter().all(|v| (v + 3.0).abs() < 1e-5));
    }
}
