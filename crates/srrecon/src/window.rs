//! A window of a burst: a centred crop of the reference frame, the part of every other
//! frame that sees it, and the transforms re-based to the crops. Cross-validating the
//! regularisation on a window instead of the whole burst
//! ([`crate::map::CrossValidation::max_pixels`]) keeps its cost bounded on large
//! frames.
//!
//! With the reference crop starting at LR pixel `o` and frame `k`'s at `a_k`, pixel
//! coordinates become `u' = u - o` and `v' = v - a_k`, so the transform of frame `k`
//! (reference LR -> frame LR, `v = H_k u`) becomes `H'_k = T(-a_k) H_k T(o)`. The HR
//! grid of the window is the reference crop's (DESIGN.md's resampling convention):
//! its pixel `X'` is the full grid's `X' + S o`, for the HR inputs (blur fields) rounded
//! to the nearest pixel.

use imaging::Image;
use imaging::geometry::Transform;
use ndarray::s;

use crate::error::{Error, Result};

/// Frames other than the reference whose crop is smaller than this (LR pixels, either
/// side) are left out.
const MIN_CROP: usize = 4;

/// A window of a burst ([`window`]).
#[derive(Debug, Clone)]
pub(crate) struct Window {
    /// The cropped frames.
    pub frames: Vec<Image>,
    /// Their re-based transforms (window reference LR -> window frame LR).
    pub transforms: Vec<Transform>,
    /// For each cropped frame, its index in the full burst.
    pub kept: Vec<usize>,
    /// The reference's index among `frames` (always present).
    pub reference: usize,
    /// Offset of the window's HR grid in the full HR grid (rows, cols), rounded.
    pub hr_offset: (usize, usize),
}

/// The window of `lr_size` (rows, cols; at most the reference's size) centred on the
/// reference frame; frames are cropped to the bounding box of the window's image in
/// them plus `margin` LR pixels (the interpolation and PSF support).
pub(crate) fn window(
    frames: &[Image],
    transforms: &[Transform],
    reference: usize,
    lr_size: (usize, usize),
    scale: f64,
    margin: usize,
) -> Result<Window> {
    let Some(reference_frame) = frames.get(reference) else {
        return Err(Error::InvalidParameter {
            name: "reference",
            value: reference as f64,
            reason: "out of range",
        });
    };
    let (rh, rw) = reference_frame.dim();
    let (h, w) = (lr_size.0.clamp(1, rh), lr_size.1.clamp(1, rw));
    let origin = ((rh - h) / 2, (rw - w) / 2);
    let shift_in = Transform::translation(origin.1 as f64, origin.0 as f64);
    // the window's corners in reference LR coordinates (pixel edges)
    let corners = [
        (origin.1 as f64 - 0.5, origin.0 as f64 - 0.5),
        ((origin.1 + w) as f64 - 0.5, origin.0 as f64 - 0.5),
        (origin.1 as f64 - 0.5, (origin.0 + h) as f64 - 0.5),
        ((origin.1 + w) as f64 - 0.5, (origin.0 + h) as f64 - 0.5),
    ];
    let mut out = Window {
        frames: Vec::new(),
        transforms: Vec::new(),
        kept: Vec::new(),
        reference: 0,
        hr_offset: (
            (scale * origin.0 as f64).round() as usize,
            (scale * origin.1 as f64).round() as usize,
        ),
    };
    for (k, (frame, t)) in frames.iter().zip(transforms).enumerate() {
        let (fh, fw) = frame.dim();
        let (y0, y1, x0, x1) = if k == reference {
            (origin.0, origin.0 + h, origin.1, origin.1 + w)
        } else {
            // bounding box (x_min, x_max, y_min, y_max) of the window's image
            let Some((xl, xh, yl, yh)) = corners.iter().try_fold(
                (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY),
                |(xl, xh, yl, yh), &(x, y)| {
                    let (u, v) = t.try_apply(x, y)?;
                    Some((xl.min(u), xh.max(u), yl.min(v), yh.max(v)))
                },
            ) else {
                continue;
            };
            let clamp = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
            let m = margin as f64;
            (
                clamp((yl - m).floor(), fh),
                clamp((yh + m).ceil() + 1.0, fh),
                clamp((xl - m).floor(), fw),
                clamp((xh + m).ceil() + 1.0, fw),
            )
        };
        // the reference is always kept: the window's HR grid is its crop's
        if k != reference && (y1 < y0 + MIN_CROP || x1 < x0 + MIN_CROP) {
            continue;
        }
        let shift_out = Transform::translation(-(x0 as f64), -(y0 as f64));
        if k == reference {
            out.reference = out.frames.len();
        }
        out.frames.push(frame.slice(s![y0..y1, x0..x1]).to_owned());
        out.transforms.push(shift_out.compose(&t.compose(&shift_in)));
        out.kept.push(k);
    }
    Ok(out)
}

/// The part of an HR-grid field (e.g. a blur field) under the window's HR grid of
/// `dim`, clamped to the field.
pub(crate) fn crop_hr(field: &Image, offset: (usize, usize), dim: (usize, usize)) -> Image {
    let (fh, fw) = field.dim();
    let (y0, x0) = (
        offset.0.min(fh.saturating_sub(1)),
        offset.1.min(fw.saturating_sub(1)),
    );
    let (y1, x1) = ((y0 + dim.0).min(fh), (x0 + dim.1).min(fw));
    let part = field.slice(s![y0..y1, x0..x1]);
    if part.is_empty() {
        return Image::zeros(dim);
    }
    // pad by replication if the rounded offset runs past the field's edge
    Image::from_shape_fn(dim, |(y, x)| {
        part[[
            y.min(part.nrows().saturating_sub(1)),
            x.min(part.ncols().saturating_sub(1)),
        ]]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(h: usize, w: usize) -> Image {
        Image::from_shape_fn((h, w), |(y, x)| (3 * x + 7 * y) as f32)
    }

    #[test]
    fn windows_rebase_the_transforms_and_crop_what_each_frame_sees() {
        let frames = vec![ramp(60, 80), ramp(60, 80), ramp(50, 70)];
        let transforms = vec![
            Transform::identity(),
            Transform::translation(2.5, -1.25),
            Transform::affine(1.02, 0.01, -0.01, 0.98, -3.0, 2.0),
        ];
        let w = window(&frames, &transforms, 0, (20, 30), 2.0, 2).unwrap();
        assert_eq!(w.kept, vec![0, 1, 2]);
        assert_eq!(w.reference, 0);
        assert_eq!(w.frames[0].dim(), (20, 30));
        // centred: origin (20, 25), HR offset 2x
        assert_eq!(w.frames[0][[0, 0]], frames[0][[20, 25]]);
        assert_eq!(w.hr_offset, (40, 50));
        for k in 1..3 {
            // a window pixel maps to the same frame pixel as its full-burst position
            let (dim, crop) = (frames[k].dim(), &w.frames[k]);
            let (u, v) = (7.0, 11.0);
            let (fx, fy) = transforms[k].apply(u + 25.0, v + 20.0).unwrap();
            let (cx, cy) = w.transforms[k].apply(u, v).unwrap();
            // the crop's origin is an integer: the offset between the two is too
            let (ox, oy) = (fx - cx, fy - cy);
            assert!((ox - ox.round()).abs() < 1e-9 && (oy - oy.round()).abs() < 1e-9);
            let (ox, oy) = (ox.round() as usize, oy.round() as usize);
            assert_eq!(crop[[3, 4]], frames[k][[oy + 3, ox + 4]]);
            // the crop covers the window's image with the margin, inside the frame
            assert!(crop.nrows() >= 20 && crop.ncols() >= 30 && oy + crop.nrows() <= dim.0);
        }
    }

    #[test]
    fn frames_that_miss_the_window_are_left_out() {
        let frames = vec![ramp(40, 40), ramp(40, 40)];
        let transforms = vec![Transform::identity(), Transform::translation(200.0, 0.0)];
        let w = window(&frames, &transforms, 0, (10, 10), 1.5, 2).unwrap();
        assert_eq!(w.kept, vec![0]);
        assert!(window(&frames, &transforms, 5, (10, 10), 1.5, 2).is_err());
        // a window thinner than the crop minimum still keeps the reference
        let w = window(&frames, &transforms, 0, (2, 10), 1.5, 2).unwrap();
        assert_eq!((w.kept.clone(), w.frames[0].dim()), (vec![0], (2, 10)));
        // a window larger than the reference is the whole reference
        let w = window(&frames, &transforms, 0, (100, 100), 1.5, 2).unwrap();
        assert_eq!(w.frames[0], frames[0]);
    }

    #[test]
    fn hr_crops_replicate_past_the_edge() {
        let f = ramp(10, 12);
        let c = crop_hr(&f, (8, 10), (4, 4));
        assert_eq!(c.dim(), (4, 4));
        assert_eq!(c[[0, 0]], f[[8, 10]]);
        assert_eq!(c[[3, 3]], f[[9, 11]]);
    }
}
