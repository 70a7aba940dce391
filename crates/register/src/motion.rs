//! Incremental motion models: the parameterisation of a small update `D(p) = I + P(p)`
//! of each [`Model`] around the identity, its Jacobian, and the normalised coordinate
//! frame the updates are solved in.
//!
//! All iterative methods of this crate (local phase, GD) estimate an increment `D`
//! such that the current estimate `H` is corrected to `H D⁻¹` (see [`apply_increment`]).
//! The increment is parameterised in *normalised* coordinates `x̃ = (x - c) / s`
//! (`c` the image centre, `s` half the larger side) so that the normal equations of
//! the projective model stay well conditioned on any image size.
//!
//! | model | `P(p)` (normalised frame) |
//! |---|---|
//! | translation | `[[0,0,p0],[0,0,p1],[0,0,0]]` |
//! | similarity | `[[p0,-p1,p2],[p1,p0,p3],[0,0,0]]` |
//! | affine | `[[p0,p1,p2],[p3,p4,p5],[0,0,0]]` |
//! | projective | `[[p0,p1,p2],[p3,p4,p5],[p6,p7,0]]` |

use imaging::geometry::{Matrix3, Model, Transform};

use crate::error::{Error, Result};

/// Largest number of parameters of any model (projective).
pub const MAX_DOF: usize = 8;

/// The normalised coordinate frame of an image: `x̃ = (x - cx) / s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Centre x (pixels).
    pub cx: f64,
    /// Centre y (pixels).
    pub cy: f64,
    /// Scale (pixels per normalised unit).
    pub s: f64,
}

impl Frame {
    /// The frame of an image of `rows x cols` pixels.
    pub fn of_dim((rows, cols): (usize, usize)) -> Self {
        let s = (rows.max(cols) as f64 * 0.5).max(1.0);
        Self {
            cx: (cols as f64 - 1.0) * 0.5,
            cy: (rows as f64 - 1.0) * 0.5,
            s,
        }
    }

    /// Pixel to normalised coordinates.
    #[inline]
    pub fn to_norm(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.cx) / self.s, (y - self.cy) / self.s)
    }

    /// A matrix in the normalised frame expressed in pixel coordinates: `N⁻¹ M N`.
    pub fn to_pixels(&self, m: &Matrix3) -> Result<Transform> {
        let n = Transform::from_matrix([
            [1.0 / self.s, 0.0, -self.cx / self.s],
            [0.0, 1.0 / self.s, -self.cy / self.s],
            [0.0, 0.0, 1.0],
        ])?;
        let mt = Transform::from_matrix(*m)?;
        Ok(n.inverse()?.compose(&mt).compose(&n))
    }
}

/// Jacobian rows at normalised point `(x, y)`: `∂(x' - x)/∂p` and `∂(y' - y)/∂p`,
/// evaluated at `p = 0`. Only the first `model.dof()` entries are meaningful.
#[inline]
pub fn jacobian(model: Model, x: f64, y: f64) -> ([f64; MAX_DOF], [f64; MAX_DOF]) {
    let mut jx = [0.0; MAX_DOF];
    let mut jy = [0.0; MAX_DOF];
    match model {
        Model::Translation => {
            jx[0] = 1.0;
            jy[1] = 1.0;
        }
        Model::Similarity => {
            jx[..4].copy_from_slice(&[x, -y, 1.0, 0.0]);
            jy[..4].copy_from_slice(&[y, x, 0.0, 1.0]);
        }
        Model::Affine => {
            jx[..6].copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0]);
            jy[..6].copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0]);
        }
        Model::Projective => {
            jx.copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -x * x, -x * y]);
            jy.copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -x * y, -y * y]);
        }
    }
    (jx, jy)
}

/// The increment matrix `I + P(p)` in the normalised frame.
pub fn increment_matrix(model: Model, p: &[f64]) -> Result<Matrix3> {
    if p.len() < model.dof() || p.iter().any(|v| !v.is_finite()) {
        return Err(Error::Singular("non-finite or short parameter update"));
    }
    let m = match model {
        Model::Translation => [[1.0, 0.0, p[0]], [0.0, 1.0, p[1]], [0.0, 0.0, 1.0]],
        Model::Similarity => [
            [1.0 + p[0], -p[1], p[2]],
            [p[1], 1.0 + p[0], p[3]],
            [0.0, 0.0, 1.0],
        ],
        Model::Affine => [
            [1.0 + p[0], p[1], p[2]],
            [p[3], 1.0 + p[4], p[5]],
            [0.0, 0.0, 1.0],
        ],
        Model::Projective => [
            [1.0 + p[0], p[1], p[2]],
            [p[3], 1.0 + p[4], p[5]],
            [p[6], p[7], 1.0],
        ],
    };
    Ok(m)
}

/// Corrects the estimate `h` by the increment `p` (solved in `frame`): `H D(p)⁻¹`.
/// Returns the new estimate and the size of the update in pixels (the largest
/// displacement of `D` over the image corners).
pub fn apply_increment(
    h: &Transform,
    model: Model,
    p: &[f64],
    frame: &Frame,
    dim: (usize, usize),
) -> Result<(Transform, f64)> {
    let d = frame.to_pixels(&increment_matrix(model, p)?)?;
    let size = max_corner_displacement(&d, dim);
    let next = h.compose(&d.inverse()?).generalised_to(model);
    let next = Transform::with_model(*next.matrix(), model).unwrap_or(next);
    Ok((next, size))
}

/// The largest `|T x - x|` over the four corners and the centre of an image, in pixels
/// (infinite if a point maps to infinity).
pub fn max_corner_displacement(t: &Transform, (rows, cols): (usize, usize)) -> f64 {
    let (w, h) = ((cols.max(1) - 1) as f64, (rows.max(1) - 1) as f64);
    [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h), (0.5 * w, 0.5 * h)]
        .iter()
        .map(|&(x, y)| match t.try_apply(x, y) {
            Some((u, v)) => (u - x).hypot(v - y),
            None => f64::INFINITY,
        })
        .fold(0.0, f64::max)
}

/// Projects a transform onto `model` (used when a coarse initialisation of a more
/// general class seeds a less general estimate): keeps the translation for
/// `Translation`, the closest similarity (least squares on the 2x2 block) for
/// `Similarity`, drops the perspective row for `Affine`.
pub fn project_to_model(t: &Transform, model: Model) -> Result<Transform> {
    if t.model() <= model {
        return Ok(t.generalised_to(model));
    }
    let m = t.matrix();
    let out = match model {
        Model::Translation => Transform::translation(m[0][2], m[1][2]),
        Model::Similarity => {
            let a = 0.5 * (m[0][0] + m[1][1]);
            let b = 0.5 * (m[1][0] - m[0][1]);
            Transform::with_model([[a, -b, m[0][2]], [b, a, m[1][2]], [0.0, 0.0, 1.0]], model)?
        }
        Model::Affine => Transform::with_model(
            [
                [m[0][0], m[0][1], m[0][2]],
                [m[1][0], m[1][1], m[1][2]],
                [0.0, 0.0, 1.0],
            ],
            model,
        )?,
        Model::Projective => t.generalised_to(model),
    };
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobian_matches_finite_difference_of_increment() {
        let frame = Frame::of_dim((100, 150));
        for model in [
            Model::Translation,
            Model::Similarity,
            Model::Affine,
            Model::Projective,
        ] {
            let (x, y) = frame.to_norm(20.0, 80.0);
            let (jx, jy) = jacobian(model, x, y);
            for k in 0..model.dof() {
                let mut p = [0.0; MAX_DOF];
                let eps = 1e-6;
                p[k] = eps;
                let m = Transform::from_matrix(increment_matrix(model, &p).unwrap()).unwrap();
                let (u, v) = m.apply(x, y).unwrap();
                assert!(((u - x) / eps - jx[k]).abs() < 1e-4, "{model:?} {k}");
                assert!(((v - y) / eps - jy[k]).abs() < 1e-4, "{model:?} {k}");
            }
        }
    }

    #[test]
    fn translation_increment_in_pixels() {
        let dim = (64, 128);
        let frame = Frame::of_dim(dim);
        // normalised translation 0.5 = 32 pixels (s = 64)
        let (h, size) = apply_increment(
            &Transform::identity(),
            Model::Translation,
            &[0.5, 0.0],
            &frame,
            dim,
        )
        .unwrap();
        let (u, v) = h.apply(10.0, 10.0).unwrap();
        assert!((u - (10.0 - 32.0)).abs() < 1e-9 && (v - 10.0).abs() < 1e-9);
        assert!((size - 32.0).abs() < 1e-9);
    }
}
