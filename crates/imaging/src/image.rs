//! The image types and their validation and colour conversion.
//!
//! A grey image is [`Image`] = `Array2<f32>` indexed `[row, col]` = `[y, x]`, with
//! intensities on the 0..255 scale. A colour image is [`ColorImage`] = `Array3<f32>`
//! indexed `[y, x, channel]` (RGB, same scale).

use ndarray::{Array2, Array3, ArrayView2, ArrayView3, Zip};

use crate::error::{Error, Result};

/// A grey image: `[y, x]`, 0..255 scale.
pub type Image = Array2<f32>;

/// A colour image: `[y, x, channel]`, 0..255 scale, channels in RGB order.
pub type ColorImage = Array3<f32>;

/// ITU-R BT.601 luma weights (R, G, B), the weights of most image libraries' grey conversion.
pub const LUMA_WEIGHTS: [f32; 3] = [0.299, 0.587, 0.114];

/// Checks that an image has pixels and that all of them are finite.
pub fn validate(img: ArrayView2<'_, f32>, what: &'static str) -> Result<()> {
    if img.is_empty() {
        return Err(Error::Empty { what });
    }
    // the common case in one vectorisable pass; the position only when it fails
    if img.iter().all(|v| v.is_finite()) {
        return Ok(());
    }
    for ((y, x), v) in img.indexed_iter() {
        if !v.is_finite() {
            return Err(Error::NonFinite { what, x, y });
        }
    }
    Ok(())
}

/// Checks that two images have the same `(rows, cols)`.
pub fn same_size(a: ArrayView2<'_, f32>, b: ArrayView2<'_, f32>, what: &'static str) -> Result<()> {
    if a.dim() != b.dim() {
        return Err(Error::SizeMismatch {
            what,
            expected: a.dim(),
            got: b.dim(),
        });
    }
    Ok(())
}

/// Converts a colour image to grey with [`LUMA_WEIGHTS`]. A single-channel array is
/// returned as it is; two channels are read as grey + alpha (alpha dropped); four as RGBA.
pub fn to_grey(img: ArrayView3<'_, f32>) -> Result<Image> {
    let (h, w, c) = img.dim();
    if h == 0 || w == 0 || c == 0 {
        return Err(Error::Empty { what: "colour image" });
    }
    let mut out = Array2::zeros((h, w));
    match c {
        1 | 2 => out.assign(&img.index_axis(ndarray::Axis(2), 0)),
        _ => Zip::from(&mut out)
            .and(img.lanes(ndarray::Axis(2)))
            .for_each(|o, px| {
                *o = LUMA_WEIGHTS[0] * px[0] + LUMA_WEIGHTS[1] * px[1] + LUMA_WEIGHTS[2] * px[2];
            }),
    }
    Ok(out)
}

/// Turns a grey image into a 3-channel colour image with equal channels.
pub fn grey_to_color(img: ArrayView2<'_, f32>) -> ColorImage {
    let (h, w) = img.dim();
    Array3::from_shape_fn((h, w, 3), |(y, x, _)| img[[y, x]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_of_pure_colours_uses_luma_weights() {
        let mut c = Array3::zeros((1, 3, 3));
        for k in 0..3 {
            c[[0, k, k]] = 255.0;
        }
        let g = to_grey(c.view()).unwrap();
        for k in 0..3 {
            assert!((g[[0, k]] - 255.0 * LUMA_WEIGHTS[k]).abs() < 1e-3);
        }
    }

    #[test]
    fn validate_rejects_empty_and_nan() {
        let e = Image::zeros((0, 4));
        assert!(matches!(validate(e.view(), "x"), Err(Error::Empty { .. })));
        let mut n = Image::zeros((3, 3));
        n[[1, 2]] = f32::NAN;
        assert!(matches!(
            validate(n.view(), "x"),
            Err(Error::NonFinite { x: 2, y: 1, .. })
        ));
    }
}
