//! Illumination fields: the diagonal operator `L_k` of eq 2.32 / 3.1, a per-pixel
//! multiplicative gain that varies slowly across the image.
//!
//! Thesis ch 3.7 degrades frames with "non-uniform illumination ... which degrades
//! radially from a randomly selected point source": [`radial_falloff`]. Smooth
//! polynomial fields ([`polynomial_field`]) model gentler shading; [`apply_gain`]
//! multiplies an image by any gain field.

use ndarray::{ArrayView2, Zip};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::image::{Image, same_size, validate};

/// The radial shape of a fall-off, as a function of the distance `r` from the centre.
/// Both are `(1 + r^2 / h^2)^(-e)` for an apparent source height `h` (pixels).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RadialProfile {
    /// A point light at height `h` above a Lambertian plane: irradiance
    /// `cos(theta) / d^2 ∝ (1 + r^2/h^2)^(-3/2)` (inverse square times obliquity).
    #[default]
    PointSource,
    /// Lens vignetting by the cos⁴ law: `cos^4(theta) = (1 + r^2/h^2)^(-2)`.
    Cos4,
}

impl RadialProfile {
    fn exponent(self) -> f64 {
        match self {
            RadialProfile::PointSource => 1.5,
            RadialProfile::Cos4 => 2.0,
        }
    }
}

fn check_dim(dim: (usize, usize)) -> Result<()> {
    if dim.0 == 0 || dim.1 == 0 {
        return Err(Error::Empty { what: "field size" });
    }
    crate::blur::check_pixel_count(dim)
}

/// A radial illumination gain of size `dim = (rows, cols)` from a point source over
/// `centre = (x, y)` (pixel coordinates; may lie outside the image), with the
/// [`RadialProfile::PointSource`] profile. See [`radial_falloff_with`].
///
/// ```
/// let g = imaging::illumination::radial_falloff((48, 64), (20.0, 10.0), 0.3).unwrap();
/// assert!((g[[10, 20]] - 1.0).abs() < 1e-6); // brightest at the source
/// assert!((g[[47, 63]] - 0.3).abs() < 1e-5); // darkest at the farthest corner
/// ```
pub fn radial_falloff(dim: (usize, usize), centre: (f64, f64), darkest: f64) -> Result<Image> {
    radial_falloff_with(dim, centre, darkest, RadialProfile::PointSource)
}

/// A radial gain field `g(r) ∝ (1 + r^2 u)^(-e)` about `centre = (x, y)`, normalised so
/// that the brightest pixel (the one nearest the centre) has gain exactly 1 and the
/// darkest (the farthest corner) exactly `darkest`, i.e. min/max = `darkest`.
///
/// With `r_min`, `r_max` the distances from the centre to the nearest and farthest
/// pixel centres and `q = darkest^(-1/e)`, the ratio condition
/// `(1 + r_max^2 u) / (1 + r_min^2 u) = q` gives `u = 1/h^2` in closed form:
/// `u = (q - 1) / (r_max^2 - q r_min^2)`. A centre far outside the image cannot make
/// the field arbitrarily dark (the ratio is bounded by `(r_min / r_max)^(2e)`); such a
/// request is an error.
///
/// Errors: a zero dimension; a non-finite centre; `darkest` not in `(0, 1]` or not
/// reachable from this centre.
pub fn radial_falloff_with(
    dim: (usize, usize),
    centre: (f64, f64),
    darkest: f64,
    profile: RadialProfile,
) -> Result<Image> {
    check_dim(dim)?;
    let (cx, cy) = centre;
    for (name, v) in [("centre.x", cx), ("centre.y", cy)] {
        if !v.is_finite() {
            return Err(Error::InvalidParameter {
                name,
                value: v,
                reason: "must be finite",
            });
        }
    }
    if !(darkest > 0.0 && darkest <= 1.0) {
        return Err(Error::InvalidParameter {
            name: "darkest",
            value: darkest,
            reason: "must be in (0, 1]",
        });
    }
    let (h, w) = dim;
    let (xmax, ymax) = ((w - 1) as f64, (h - 1) as f64);
    // nearest pixel centre: the centre rounded into the grid
    let nx = cx.clamp(0.0, xmax).round();
    let ny = cy.clamp(0.0, ymax).round();
    let r2_min = (nx - cx).powi(2) + (ny - cy).powi(2);
    // farthest pixel centre: one of the four corners
    let r2_max = [(0.0, 0.0), (xmax, 0.0), (0.0, ymax), (xmax, ymax)]
        .iter()
        .map(|&(x, y)| (x - cx).powi(2) + (y - cy).powi(2))
        .fold(0.0, f64::max);
    let e = profile.exponent();
    let q = darkest.powf(-1.0 / e);
    let u = if q == 1.0 || r2_max == r2_min {
        if q != 1.0 {
            return Err(Error::InvalidParameter {
                name: "darkest",
                value: darkest,
                reason: "all pixels are equally far from the centre: no fall-off possible",
            });
        }
        0.0
    } else {
        let denom = r2_max - q * r2_min;
        if denom <= 0.0 {
            return Err(Error::InvalidParameter {
                name: "darkest",
                value: darkest,
                reason: "too dark for a centre this far outside the image",
            });
        }
        (q - 1.0) / denom
    };
    let bright = 1.0 + r2_min * u;
    let mut out = Image::zeros(dim);
    Zip::indexed(&mut out).par_for_each(|(y, x), g| {
        let r2 = (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2);
        *g = (bright / (1.0 + r2 * u)).powf(e) as f32;
    });
    Ok(out)
}

/// A smooth polynomial field of size `dim = (rows, cols)` in normalised coordinates
/// `u = 2x/(W-1) - 1`, `v = 2y/(H-1) - 1` (both in `[-1, 1]`; 0 for a side of one
/// pixel):
///
/// ```text
/// f = c0 + c1 u + c2 v + c3 u^2 + c4 u v + c5 v^2 + c6 u^3 + c7 u^2 v + ...
/// ```
///
/// (graded order; within degree `d`, terms `u^(d-j) v^j` for `j = 0..=d`). Any number
/// of coefficients, a partial last degree included. Values are not clamped: for use
/// as a gain keep them positive.
///
/// Errors: a zero dimension; no coefficients; a non-finite coefficient.
///
/// ```
/// // 1 + 0.1 u - 0.2 v: at the top-left corner (u = v = -1) that is 1.1
/// let f = imaging::illumination::polynomial_field((5, 9), &[1.0, 0.1, -0.2]).unwrap();
/// assert!((f[[0, 0]] - 1.1).abs() < 1e-6 && (f[[2, 4]] - 1.0).abs() < 1e-6);
/// ```
pub fn polynomial_field(dim: (usize, usize), coeffs: &[f64]) -> Result<Image> {
    check_dim(dim)?;
    if coeffs.is_empty() {
        return Err(Error::InvalidParameter {
            name: "coeffs",
            value: 0.0,
            reason: "need at least one coefficient",
        });
    }
    if let Some(&c) = coeffs.iter().find(|c| !c.is_finite()) {
        return Err(Error::InvalidParameter {
            name: "coeffs",
            value: c,
            reason: "coefficients must be finite",
        });
    }
    let (h, w) = dim;
    let norm = |i: usize, n: usize| {
        if n > 1 {
            2.0 * i as f64 / (n - 1) as f64 - 1.0
        } else {
            0.0
        }
    };
    let mut out = Image::zeros(dim);
    Zip::indexed(&mut out).par_for_each(|(y, x), f| {
        let (u, v) = (norm(x, w), norm(y, h));
        let (mut acc, mut idx, mut degree) = (0.0, 0usize, 0usize);
        while idx < coeffs.len() {
            for j in 0..=degree {
                let Some(c) = coeffs.get(idx) else { break };
                acc += c * u.powi((degree - j) as i32) * v.powi(j as i32);
                idx += 1;
            }
            degree += 1;
        }
        *f = acc as f32;
    });
    Ok(out)
}

/// `img * gain` pixel by pixel (the operator `L_k`).
///
/// Errors: empty or non-finite image or gain; size mismatch; a negative gain.
pub fn apply_gain(img: ArrayView2<'_, f32>, gain: ArrayView2<'_, f32>) -> Result<Image> {
    validate(img, "image")?;
    validate(gain, "gain")?;
    same_size(img, gain, "gain vs image")?;
    if let Some(&g) = gain.iter().find(|&&g| g < 0.0) {
        return Err(Error::InvalidParameter {
            name: "gain",
            value: f64::from(g),
            reason: "an illumination gain must be >= 0",
        });
    }
    let mut out = img.to_owned();
    Zip::from(&mut out).and(gain).par_for_each(|o, &g| *o *= g);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn min_max(a: &Image) -> (f32, f32) {
        a.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        })
    }

    #[test]
    fn radial_min_max_ratio_is_darkest() {
        let cases = [
            ((48, 64), (20.0, 10.0), 0.3),  // on a pixel centre
            ((48, 64), (33.7, 21.2), 0.2),  // between pixels
            ((48, 64), (-15.0, 60.0), 0.4), // outside the image
            ((31, 17), (8.0, 15.0), 0.25),
        ];
        for profile in [RadialProfile::PointSource, RadialProfile::Cos4] {
            for &(dim, c, d) in &cases {
                let g = radial_falloff_with(dim, c, d, profile).unwrap();
                let (lo, hi) = min_max(&g);
                assert!((hi - 1.0).abs() < 1e-6, "{profile:?} {c:?}: max {hi}");
                assert!(
                    (f64::from(lo / hi) - d).abs() < 1e-5,
                    "{profile:?} {c:?}: ratio {}",
                    lo / hi
                );
            }
        }
    }

    #[test]
    fn radial_profile_follows_the_physics() {
        // point source: g(r) / g(0) = (1 + r^2/h^2)^(-3/2); recover h from the corner and
        // check an intermediate pixel against the formula
        let (cx, cy) = (10.0, 10.0);
        let g = radial_falloff((21, 41), (cx, cy), 0.5).unwrap();
        let r2_max = 30.0f64.powi(2) + 10.0f64.powi(2);
        let h2 = r2_max / (0.5f64.powf(-2.0 / 3.0) - 1.0);
        let r2 = 25.0f64 + 16.0;
        let expect = (1.0 + r2 / h2).powf(-1.5);
        assert!((f64::from(g[[6, 15]]) - expect).abs() < 1e-6);
        // monotone along a ray from the centre
        for x in 11..41 {
            assert!(g[[10, x]] < g[[10, x - 1]]);
        }
        // darkest = 1 is the uniform field
        let flat = radial_falloff((8, 8), (3.0, 3.0), 1.0).unwrap();
        assert!(flat.iter().all(|&v| (v - 1.0).abs() < 1e-7));
    }

    #[test]
    fn polynomial_field_matches_hand_values() {
        // 1 + 0.1 u - 0.2 v + 0.3 u^2 + 0.05 u v - 0.1 v^2
        let c = [1.0, 0.1, -0.2, 0.3, 0.05, -0.1];
        let f = polynomial_field((11, 21), &c).unwrap();
        // (x=20, y=0): u = 1, v = -1 -> 1 + 0.1 + 0.2 + 0.3 - 0.05 - 0.1 = 1.45
        assert!((f[[0, 20]] - 1.45).abs() < 1e-6);
        // (x=15, y=8): u = 0.5, v = 0.6 -> 1 + 0.05 - 0.12 + 0.075 + 0.015 - 0.036 = 0.984
        assert!((f[[8, 15]] - 0.984).abs() < 1e-6);
        // a partial degree: only the u^2 term of degree 2
        let g = polynomial_field((3, 3), &[0.0, 0.0, 0.0, 2.0]).unwrap();
        assert!((g[[1, 0]] - 2.0).abs() < 1e-7 && g[[1, 1]].abs() < 1e-7);
        // a single-pixel side reads u = 0
        let one = polynomial_field((1, 1), &[3.0, 5.0, 7.0]).unwrap();
        assert!((one[[0, 0]] - 3.0).abs() < 1e-7);
    }

    #[test]
    fn apply_gain_multiplies() {
        let img = Image::from_shape_fn((4, 5), |(y, x)| (x + 10 * y) as f32);
        let gain = radial_falloff((4, 5), (0.0, 0.0), 0.5).unwrap();
        let out = apply_gain(img.view(), gain.view()).unwrap();
        assert!((out[[3, 4]] - 34.0 * 0.5).abs() < 1e-4);
        assert!((out[[0, 0]] - 0.0).abs() < 1e-7);
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        assert!(matches!(
            radial_falloff((1 << 40, 1 << 40), (0.0, 0.0), 0.5),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            radial_falloff((0, 4), (0.0, 0.0), 0.5),
            Err(Error::Empty { .. })
        ));
        assert!(matches!(
            radial_falloff((4, 4), (0.0, 0.0), 0.0),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            radial_falloff((4, 4), (0.0, 0.0), 1.5),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            radial_falloff((4, 4), (0.0, 0.0), f64::NAN),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            radial_falloff((4, 4), (f64::NAN, 0.0), 0.5),
            Err(Error::InvalidParameter { .. })
        ));
        // a source 1000 px away cannot darken a 4x4 patch to 10 %
        assert!(matches!(
            radial_falloff((4, 4), (1000.0, 0.0), 0.1),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            radial_falloff((1, 1), (0.0, 0.0), 0.5),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            polynomial_field((4, 4), &[]),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(matches!(
            polynomial_field((4, 4), &[1.0, f64::INFINITY]),
            Err(Error::InvalidParameter { .. })
        ));
        let img = Image::zeros((4, 4));
        let bad = Image::from_elem((4, 4), -0.5);
        assert!(matches!(
            apply_gain(img.view(), bad.view()),
            Err(Error::InvalidParameter { .. })
        ));
        let small = Image::zeros((2, 4));
        assert!(matches!(
            apply_gain(img.view(), small.view()),
            Err(Error::SizeMismatch { .. })
        ));
        let mut nan = Image::from_elem((4, 4), 1.0);
        nan[[0, 1]] = f32::NAN;
        assert!(matches!(
            apply_gain(img.view(), nan.view()),
            Err(Error::NonFinite { .. })
        ));
    }
}
