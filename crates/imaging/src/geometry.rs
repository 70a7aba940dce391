//! Planar geometric transforms as 3x3 matrices on homogeneous pixel coordinates.
//!
//! # Convention (DESIGN.md)
//!
//! Pixel coordinates have `x` to the right, `y` down, and the origin at the *centre*
//! of the top-left pixel, so pixel `(col, row)` has centre `(x, y) = (col, row)`.
//!
//! A registration of `(reference, moving)` yields `H` with
//!
//! ```text
//! x_mov = H x_ref        (homogeneous, then divide by the third coordinate)
//! ```
//!
//! The content at `x` in the reference is found at `H x` in the moving image, and
//! warping the moving image into the reference frame is `out(x) = moving(H x)`
//! ([`crate::warp::warp`]).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A 3x3 matrix, row-major: `m[row][col]`.
pub type Matrix3 = [[f64; 3]; 3];

/// The class of a planar transform, from the most to the least constrained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    /// `x' = x + t`: 2 parameters.
    Translation,
    /// `x' = s R(θ) x + t`: 4 parameters (scale, rotation, translation).
    Similarity,
    /// `x' = A x + t`: 6 parameters.
    Affine,
    /// A general homography: 8 parameters (the matrix up to scale, `h22 = 1`).
    Projective,
}

impl Model {
    /// Number of free parameters of the model.
    pub fn dof(self) -> usize {
        match self {
            Model::Translation => 2,
            Model::Similarity => 4,
            Model::Affine => 6,
            Model::Projective => 8,
        }
    }

    /// The lower-case name used by the CLI and JSON (`"translation"`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Model::Translation => "translation",
            Model::Similarity => "similarity",
            Model::Affine => "affine",
            Model::Projective => "projective",
        }
    }
}

impl std::str::FromStr for Model {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "translation" => Ok(Model::Translation),
            "similarity" => Ok(Model::Similarity),
            "affine" => Ok(Model::Affine),
            "projective" | "homography" => Ok(Model::Projective),
            other => Err(format!(
                "unknown model '{other}' (expected translation, similarity, affine, projective or homography)"
            )),
        }
    }
}

impl std::fmt::Display for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A planar transform: a 3x3 matrix acting on homogeneous pixel coordinates, with the
/// model class it was built as.
///
/// Under the project convention `x_mov = H x_ref` (see the [module docs](self)).
/// The matrix is kept normalised so that `h22 = 1` whenever `h22 != 0`.
///
/// ```
/// use imaging::geometry::Transform;
/// let t = Transform::translation(3.0, -2.0);
/// assert_eq!(t.apply(1.0, 1.0).unwrap(), (4.0, -1.0));
/// let back = t.inverse().unwrap();
/// let (x, y) = back.apply(4.0, -1.0).unwrap();
/// assert!((x - 1.0).abs() < 1e-12 && (y - 1.0).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    m: Matrix3,
    model: Model,
}

/// The threshold below which a determinant or homogeneous coordinate counts as zero.
const DEGENERATE_EPS: f64 = 1e-12;

fn matmul(a: &Matrix3, b: &Matrix3) -> Matrix3 {
    let mut c = [[0.0; 3]; 3];
    for (i, row) in c.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

impl Default for Transform {
    fn default() -> Self {
        Self::identity()
    }
}

impl Transform {
    /// The identity (a translation by zero).
    pub fn identity() -> Self {
        Self {
            m: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            model: Model::Translation,
        }
    }

    /// `x' = x + tx`, `y' = y + ty` (pixels).
    pub fn translation(tx: f64, ty: f64) -> Self {
        Self {
            m: [[1.0, 0.0, tx], [0.0, 1.0, ty], [0.0, 0.0, 1.0]],
            model: Model::Translation,
        }
    }

    /// `x' = s R(angle) x + t`: uniform `scale`, rotation `angle` in radians
    /// (counter-clockwise in a y-up frame, i.e. clockwise on screen with y down),
    /// then translation `(tx, ty)` pixels. Rotation is about the origin (the centre of
    /// the top-left pixel); see [`Transform::about_point`] to rotate about a centre.
    pub fn similarity(scale: f64, angle: f64, tx: f64, ty: f64) -> Self {
        let (s, c) = angle.sin_cos();
        Self {
            m: [
                [scale * c, -scale * s, tx],
                [scale * s, scale * c, ty],
                [0.0, 0.0, 1.0],
            ],
            model: Model::Similarity,
        }
    }

    /// `x' = [a b; c d] x + (tx, ty)`.
    pub fn affine(a: f64, b: f64, c: f64, d: f64, tx: f64, ty: f64) -> Self {
        Self {
            m: [[a, b, tx], [c, d, ty], [0.0, 0.0, 1.0]],
            model: Model::Affine,
        }
    }

    /// A transform from a full matrix, classified as the most constrained model that
    /// represents it exactly (within `1e-12`). Errors if the matrix is non-finite or
    /// singular.
    pub fn from_matrix(m: Matrix3) -> Result<Self> {
        Self::from_matrix_as(m, None)
    }

    /// A transform from a full matrix declared to be of `model` (kept even if the
    /// matrix happens to be simpler). Errors if non-finite, singular, or if the matrix
    /// does not belong to `model`.
    pub fn with_model(m: Matrix3, model: Model) -> Result<Self> {
        Self::from_matrix_as(m, Some(model))
    }

    fn from_matrix_as(m: Matrix3, model: Option<Model>) -> Result<Self> {
        if m.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::DegenerateTransform("matrix has non-finite entries"));
        }
        let mut m = m;
        if m[2][2].abs() > DEGENERATE_EPS {
            let s = m[2][2];
            m.iter_mut().flatten().for_each(|v| *v /= s);
        }
        let t = Self {
            m,
            model: Model::Projective,
        };
        if t.det().abs() < DEGENERATE_EPS {
            return Err(Error::DegenerateTransform("matrix is singular"));
        }
        let natural = t.classify();
        let model = match model {
            Some(declared) if declared >= natural => declared,
            Some(_) => {
                return Err(Error::DegenerateTransform("matrix is not of the declared model"));
            }
            None => natural,
        };
        Ok(Self { m, model })
    }

    /// The most constrained model that represents the matrix exactly.
    fn classify(&self) -> Model {
        let m = &self.m;
        let tol = 1e-12;
        if m[2][0].abs() > tol || m[2][1].abs() > tol || (m[2][2] - 1.0).abs() > tol {
            return Model::Projective;
        }
        if (m[0][0] - 1.0).abs() <= tol
            && (m[1][1] - 1.0).abs() <= tol
            && m[0][1].abs() <= tol
            && m[1][0].abs() <= tol
        {
            return Model::Translation;
        }
        if (m[0][0] - m[1][1]).abs() <= tol && (m[0][1] + m[1][0]).abs() <= tol {
            return Model::Similarity;
        }
        Model::Affine
    }

    /// The 3x3 matrix, row-major.
    pub fn matrix(&self) -> &Matrix3 {
        &self.m
    }

    /// The model class.
    pub fn model(&self) -> Model {
        self.model
    }

    /// The same matrix declared as a more general model (never a less general one:
    /// a less general request is ignored).
    pub fn generalised_to(mut self, model: Model) -> Self {
        self.model = self.model.max(model);
        self
    }

    /// Determinant of the matrix.
    pub fn det(&self) -> f64 {
        let m = &self.m;
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    }

    /// The matrix product `self * other`: apply `other` first, then `self`.
    ///
    /// If `A` maps frame 0 to frame 1 and `B` maps frame 1 to frame 2, then
    /// `B.compose(&A)` maps frame 0 to frame 2. The model is the more general of the two.
    pub fn compose(&self, other: &Transform) -> Transform {
        let mut m = matmul(&self.m, &other.m);
        if m[2][2].abs() > DEGENERATE_EPS {
            let s = m[2][2];
            m.iter_mut().flatten().for_each(|v| *v /= s);
        }
        Transform {
            m,
            model: self.model.max(other.model),
        }
    }

    /// The inverse transform. Errors if the matrix is singular.
    pub fn inverse(&self) -> Result<Transform> {
        let m = &self.m;
        let det = self.det();
        if !det.is_finite() || det.abs() < DEGENERATE_EPS {
            return Err(Error::DegenerateTransform("matrix is singular"));
        }
        let inv = [
            [
                (m[1][1] * m[2][2] - m[1][2] * m[2][1]) / det,
                (m[0][2] * m[2][1] - m[0][1] * m[2][2]) / det,
                (m[0][1] * m[1][2] - m[0][2] * m[1][1]) / det,
            ],
            [
                (m[1][2] * m[2][0] - m[1][0] * m[2][2]) / det,
                (m[0][0] * m[2][2] - m[0][2] * m[2][0]) / det,
                (m[0][2] * m[1][0] - m[0][0] * m[1][2]) / det,
            ],
            [
                (m[1][0] * m[2][1] - m[1][1] * m[2][0]) / det,
                (m[0][1] * m[2][0] - m[0][0] * m[2][1]) / det,
                (m[0][0] * m[1][1] - m[0][1] * m[1][0]) / det,
            ],
        ];
        let mut t = Transform {
            m: inv,
            model: self.model,
        };
        if t.m[2][2].abs() > DEGENERATE_EPS {
            let s = t.m[2][2];
            t.m.iter_mut().flatten().for_each(|v| *v /= s);
        }
        Ok(t)
    }

    /// Applies the transform to the point `(x, y)`. Errors if the point maps to
    /// infinity (homogeneous coordinate zero).
    pub fn apply(&self, x: f64, y: f64) -> Result<(f64, f64)> {
        self.try_apply(x, y)
            .ok_or(Error::DegenerateTransform("point maps to infinity"))
    }

    /// Applies the transform to `(x, y)`, `None` if the point maps to infinity. The
    /// allocation-free form used in per-pixel loops.
    #[inline]
    pub fn try_apply(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let m = &self.m;
        let w = m[2][0] * x + m[2][1] * y + m[2][2];
        if w.abs() < DEGENERATE_EPS {
            return None;
        }
        Some((
            (m[0][0] * x + m[0][1] * y + m[0][2]) / w,
            (m[1][0] * x + m[1][1] * y + m[1][2]) / w,
        ))
    }

    /// `T(c) · self · T(-c)`: the same motion expressed about the point `c` instead of
    /// the origin. `Transform::similarity(1.0, a, 0.0, 0.0).about_point(cx, cy)` rotates
    /// about `(cx, cy)`.
    pub fn about_point(&self, cx: f64, cy: f64) -> Transform {
        Transform::translation(cx, cy)
            .compose(self)
            .compose(&Transform::translation(-cx, -cy))
            .generalised_to(self.model)
    }

    /// The map from the coordinates of an image to those of the same image resampled
    /// by `scale` (DESIGN.md): `X = scale (x + 0.5) - 0.5`, so pixel areas align.
    pub fn resampling(scale: f64) -> Result<Transform> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(Error::InvalidParameter {
                name: "scale",
                value: scale,
                reason: "must be finite and > 0",
            });
        }
        let off = 0.5 * (scale - 1.0);
        Ok(Transform {
            m: [[scale, 0.0, off], [0.0, scale, off], [0.0, 0.0, 1.0]],
            model: Model::Similarity,
        })
    }

    /// This transform, given between images at one resolution, expressed between the
    /// same images resampled by `scale`: `A H A⁻¹` with `A` = [`Transform::resampling`].
    /// A transform in low-resolution pixel coordinates becomes one in high-resolution
    /// coordinates with `scale` = the magnification.
    pub fn rescaled(&self, scale: f64) -> Result<Transform> {
        let a = Transform::resampling(scale)?;
        Ok(a.compose(self).compose(&a.inverse()?).generalised_to(self.model))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: (f64, f64), b: (f64, f64)) -> bool {
        (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9
    }

    #[test]
    fn classify_and_compose() {
        let a = Transform::translation(1.0, 2.0);
        let b = Transform::similarity(2.0, 0.3, 0.0, 0.0);
        assert_eq!(a.model(), Model::Translation);
        assert_eq!(a.compose(&b).model(), Model::Similarity);
        let p = (3.0, -1.0);
        let bp = b.apply(p.0, p.1).unwrap();
        let abp = a.apply(bp.0, bp.1).unwrap();
        assert!(close(a.compose(&b).apply(p.0, p.1).unwrap(), abp));
        let m = Transform::from_matrix(*b.matrix()).unwrap();
        assert_eq!(m.model(), Model::Similarity);
        let h = Transform::from_matrix([[1.0, 0.01, 1.0], [0.0, 1.0, 0.0], [1e-4, 0.0, 1.0]]).unwrap();
        assert_eq!(h.model(), Model::Projective);
    }

    #[test]
    fn inverse_round_trip_projective() {
        let h =
            Transform::from_matrix([[1.02, 0.01, 1.25], [-0.015, 0.99, 2.5], [2e-5, -1.5e-5, 1.0]]).unwrap();
        let hi = h.inverse().unwrap();
        for &(x, y) in &[(0.0, 0.0), (100.0, 50.0), (-20.0, 300.0)] {
            let (u, v) = h.apply(x, y).unwrap();
            assert!(close(hi.apply(u, v).unwrap(), (x, y)));
        }
    }

    #[test]
    fn singular_and_nonfinite_rejected() {
        assert!(Transform::from_matrix([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]]).is_err());
        assert!(Transform::from_matrix([[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).is_err());
        assert!(
            Transform::with_model(
                *Transform::affine(1.0, 0.1, 0.0, 1.0, 0.0, 0.0).matrix(),
                Model::Similarity
            )
            .is_err()
        );
        assert!(Transform::resampling(0.0).is_err());
    }

    #[test]
    fn resampling_aligns_pixel_areas() {
        // the left edge of pixel 0 (x = -0.5) stays the left edge at any scale
        let a = Transform::resampling(2.2).unwrap();
        assert!(close(a.apply(-0.5, -0.5).unwrap(), (-0.5, -0.5)));
        // the centre of LR pixel 0 at scale 2 is between HR pixels 0 and 1
        let b = Transform::resampling(2.0).unwrap();
        assert!(close(b.apply(0.0, 0.0).unwrap(), (0.5, 0.5)));
        // a translation by 1 LR pixel is a translation by `scale` HR pixels
        let t = Transform::translation(1.0, 0.0).rescaled(1.8).unwrap();
        assert!(close(t.apply(10.0, 10.0).unwrap(), (11.8, 10.0)));
    }
}
