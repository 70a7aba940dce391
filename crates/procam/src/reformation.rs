//! The image re-formation model of a projector-camera system (eq 5.1) and its
//! artifact-free counterpart (eq 5.2), as a simulator with a known projector lattice.
//!
//! ```text
//! y      = C_c d_c[ b_c * ( f_c( alpha_s f_p( b_p * p_p(C_p x) ) + k_s ) ) ]   (5.1)
//! y_5.2  = C_c d_c[        f_c( alpha_s f_p(       n_p(C_p x) ) + k_s )   ]    (5.2)
//! ```
//!
//! Here the display image `x` (grey, 0..255) reaches the screen through the mapping
//! [`ReformationConfig::projector_to_camera`] (`f_c ∘ f_p` for a planar scene: a
//! homography from projector pixel coordinates `(i, j)` = (column, row) to camera
//! pixel coordinates). Pixelation `p_p` lights only the central
//! [`ReformationConfig::fill_factor`] of each projector pixel's side (the gaps between
//! LCD cells); `n_p` lights the whole cell. The projector defocus `b_p` and camera blur
//! `b_c` are Gaussians in camera pixels; `alpha_s` is a per-camera-pixel albedo,
//! `k_s` the ambient light, `C_p`, `C_c` a gain. The camera integrates each pixel's area
//! (supersampled), adds Gaussian noise and rounds to 8 bits. The ideal image has no
//! gaps, no blur and no noise: the target of restoration (section 5.2).

use imaging::Image;
use imaging::blur::gaussian_blur;
use imaging::geometry::Transform;
use imaging::noise::{add_gaussian_noise, quantize_u8};
use ndarray::{Array2, ArrayView2, Zip};

use crate::error::{Error, Result, finite, non_negative, validate_image};
use crate::lattice::Centre;

/// Parameters of [`simulate`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReformationConfig {
    /// Camera image size `(rows, cols)`. Default `(240, 320)`.
    pub camera_dim: (usize, usize),
    /// Projector pixel coordinates `(i, j)` -> camera pixel coordinates. Default: 5
    /// camera pixels per projector pixel, rotated by 0.1 rad, offset by (7.3, 4.6).
    pub projector_to_camera: Transform,
    /// Radial distortion `k` of the camera (or of a curved screen) about the image
    /// centre: the screen point that [`ReformationConfig::projector_to_camera`] puts at
    /// `x` is seen at `c + (x - c)(1 + k r²)`, `r = |x - c|` over the half-diagonal.
    /// `|k| < 0.5`. Default 0.
    pub distortion: f64,
    /// Fraction of a projector pixel's side that emits light, in `(0, 1]` (1: no gaps).
    /// Default 0.7.
    pub fill_factor: f64,
    /// Projector defocus `b_p`: Gaussian standard deviation, camera pixels. Default 0.5.
    pub projector_blur: f64,
    /// Camera blur `b_c`: Gaussian standard deviation, camera pixels. Default 0.
    pub camera_blur: f64,
    /// Ambient light `k_s`, grey levels. Default 10.
    pub ambient: f64,
    /// Projector-to-camera gain (`C_c C_p`): grey levels per display grey level.
    /// Default 0.9.
    pub gain: f64,
    /// Camera noise standard deviation, grey levels. Default 1.
    pub noise_sigma: f64,
    /// Camera samples per pixel side for the area integral (`>= 1`). Default 4.
    pub supersampling: usize,
    /// Round and clamp the capture to 8 bits. Default true.
    pub quantize: bool,
    /// Noise seed.
    pub seed: u64,
}

impl Default for ReformationConfig {
    fn default() -> Self {
        let (c, s) = (0.1f64.cos(), 0.1f64.sin());
        let pitch = 5.0;
        Self {
            camera_dim: (240, 320),
            projector_to_camera: Transform::affine(pitch * c, -pitch * s, pitch * s, pitch * c, 7.3, 4.6),
            distortion: 0.0,
            fill_factor: 0.7,
            projector_blur: 0.5,
            camera_blur: 0.0,
            ambient: 10.0,
            gain: 0.9,
            noise_sigma: 1.0,
            supersampling: 4,
            quantize: true,
            seed: 0,
        }
    }
}

/// A simulated capture with its ground truth.
#[derive(Debug, Clone)]
pub struct Capture {
    /// The captured image (eq 5.1).
    pub captured: Image,
    /// The artifact-free capture of the same display image (eq 5.2, no noise).
    pub ideal: Image,
    /// Every projector pixel whose centre falls inside the camera image: its camera
    /// coordinates and its lattice index `(i, j)` = (display column, display row).
    pub centres: Vec<Centre>,
}

/// The radial distortion of [`ReformationConfig::distortion`] on a camera image.
#[derive(Debug, Clone, Copy)]
struct Radial {
    k: f64,
    cx: f64,
    cy: f64,
    inv_r2: f64,
}

/// Fixed-point iterations that undo the distortion (it is a contraction for `|k| < 0.5`).
const UNDISTORT_ITERATIONS: usize = 20;

impl Radial {
    fn new(k: f64, dim: (usize, usize)) -> Self {
        let (cx, cy) = (0.5 * (dim.1 as f64 - 1.0), 0.5 * (dim.0 as f64 - 1.0));
        Self {
            k,
            cx,
            cy,
            inv_r2: 1.0 / (cx * cx + cy * cy).max(1.0),
        }
    }

    fn factor(&self, x: f64, y: f64) -> f64 {
        1.0 + self.k * ((x - self.cx).powi(2) + (y - self.cy).powi(2)) * self.inv_r2
    }

    /// Where the screen point at undistorted `(x, y)` is seen.
    fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let f = self.factor(x, y);
        (self.cx + (x - self.cx) * f, self.cy + (y - self.cy) * f)
    }

    /// The undistorted point seen at `(x, y)`.
    fn undistort(&self, x: f64, y: f64) -> (f64, f64) {
        if self.k == 0.0 {
            return (x, y);
        }
        let (mut u, mut v) = (x, y);
        for _ in 0..UNDISTORT_ITERATIONS {
            let f = self.factor(u, v);
            u = self.cx + (x - self.cx) / f;
            v = self.cy + (y - self.cy) / f;
        }
        (u, v)
    }
}

/// Irradiance on the camera grid: the mean over `s x s` samples per pixel of the
/// display value of the projector cell each sample falls in, if it falls in the cell's
/// lit central `fill` fraction.
fn irradiance(
    display: ArrayView2<'_, f32>,
    to_projector: &Transform,
    radial: Radial,
    dim: (usize, usize),
    fill: f64,
    s: usize,
) -> Image {
    let (rows, cols) = (display.nrows() as i64, display.ncols() as i64);
    let half = 0.5 * fill;
    let mut out = Array2::<f32>::zeros(dim);
    Zip::indexed(&mut out).par_for_each(|(y, x), v| {
        let mut acc = 0.0f64;
        for sy in 0..s {
            let py = y as f64 - 0.5 + (sy as f64 + 0.5) / s as f64;
            for sx in 0..s {
                let px = x as f64 - 0.5 + (sx as f64 + 0.5) / s as f64;
                let (qx, qy) = radial.undistort(px, py);
                let Some((u, w)) = to_projector.try_apply(qx, qy) else {
                    continue;
                };
                let (i, j) = (u.round(), w.round());
                let inside = (u - i).abs() <= half && (w - j).abs() <= half;
                let (i, j) = (i as i64, j as i64);
                if inside && (0..cols).contains(&i) && (0..rows).contains(&j) {
                    acc += display[[j as usize, i as usize]] as f64;
                }
            }
        }
        *v = (acc / (s * s) as f64) as f32;
    });
    out
}

/// Simulates the capture of `display` (grey, 0..255, indexed `[row j, column i]`)
/// projected on a scene of albedo `albedo` (camera-sized, typically in `[0, 1]`;
/// `None`: a white screen). Errors: empty or non-finite inputs, an albedo of another
/// size, a singular mapping, parameters out of range.
pub fn simulate(
    display: ArrayView2<'_, f32>,
    albedo: Option<ArrayView2<'_, f32>>,
    config: &ReformationConfig,
) -> Result<Capture> {
    validate_image(display, "display image")?;
    let dim = config.camera_dim;
    if dim.0 == 0 || dim.1 == 0 {
        return Err(Error::Empty { what: "camera_dim" });
    }
    if let Some(a) = albedo {
        validate_image(a, "albedo")?;
        if a.dim() != dim {
            return Err(Error::SizeMismatch {
                what: "albedo vs camera_dim",
                expected: dim,
                got: a.dim(),
            });
        }
    }
    if !(config.fill_factor > 0.0 && config.fill_factor <= 1.0) {
        return Err(Error::InvalidParameter {
            name: "fill_factor",
            value: config.fill_factor,
            reason: "must be in (0, 1]",
        });
    }
    non_negative("projector_blur", config.projector_blur)?;
    non_negative("camera_blur", config.camera_blur)?;
    non_negative("noise_sigma", config.noise_sigma)?;
    finite("ambient", config.ambient)?;
    finite("gain", config.gain)?;
    if config.supersampling == 0 {
        return Err(Error::InvalidParameter {
            name: "supersampling",
            value: 0.0,
            reason: "must be >= 1",
        });
    }
    if !(config.distortion.is_finite() && config.distortion.abs() < 0.5) {
        return Err(Error::InvalidParameter {
            name: "distortion",
            value: config.distortion,
            reason: "must be in (-0.5, 0.5)",
        });
    }
    let to_projector = config.projector_to_camera.inverse()?;
    let radial = Radial::new(config.distortion, dim);
    let s = config.supersampling;

    let radiance = |mut e: Image| -> Image {
        let (g, k) = (config.gain as f32, config.ambient as f32);
        match albedo {
            Some(a) => Zip::from(&mut e).and(a).for_each(|v, &al| *v = al * (g * *v + k)),
            None => e.mapv_inplace(|v| g * v + k),
        }
        e
    };
    let blur = |img: Image, sigma: f64| -> Result<Image> {
        Ok(if sigma > 0.0 {
            gaussian_blur(img.view(), sigma)?
        } else {
            img
        })
    };

    let lit = blur(
        irradiance(display, &to_projector, radial, dim, config.fill_factor, s),
        config.projector_blur,
    )?;
    let seen = blur(radiance(lit), config.camera_blur)?;
    let noisy = add_gaussian_noise(seen.view(), config.noise_sigma, config.seed)?;
    let captured = if config.quantize {
        quantize_u8(noisy.view())
    } else {
        noisy
    };
    let ideal = radiance(irradiance(display, &to_projector, radial, dim, 1.0, s));

    let (h, w) = (dim.0 as f64, dim.1 as f64);
    let mut centres = Vec::new();
    for ((j, i), _) in display.indexed_iter() {
        if let Some((x, y)) = config
            .projector_to_camera
            .try_apply(i as f64, j as f64)
            .map(|(x, y)| radial.distort(x, y))
            && (-0.5..w - 0.5).contains(&x)
            && (-0.5..h - 0.5).contains(&y)
        {
            centres.push(Centre {
                x,
                y,
                i: i as i64,
                j: j as i64,
            });
        }
    }
    Ok(Capture {
        captured,
        ideal,
        centres,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixelation_leaves_dark_gaps_and_ideal_has_none() {
        let display = Array2::from_elem((40, 70), 200.0f32);
        let cfg = ReformationConfig {
            projector_to_camera: Transform::affine(6.0, 0.0, 0.0, 6.0, 3.0, 3.0),
            projector_blur: 0.0,
            noise_sigma: 0.0,
            ambient: 0.0,
            gain: 1.0,
            ..Default::default()
        };
        let cap = simulate(display.view(), None, &cfg).unwrap();
        // a projector pixel centre is lit, the midpoint between two is a gap
        assert!((cap.captured[[9, 9]] - 200.0).abs() < 1.0);
        assert!(cap.captured[[12, 12]] < 1.0);
        assert!((cap.ideal[[12, 12]] - 200.0).abs() < 1e-3);
        let c = cap.centres.iter().find(|c| c.i == 1 && c.j == 1).unwrap();
        assert!((c.x - 9.0).abs() < 1e-9 && (c.y - 9.0).abs() < 1e-9);
        assert!(
            cap.centres
                .iter()
                .all(|c| c.x >= -0.5 && c.x < 319.5 && c.y >= -0.5 && c.y < 239.5)
        );
    }

    #[test]
    fn bad_input_is_an_error() {
        let display = Array2::from_elem((4, 4), 1.0f32);
        let cfg = ReformationConfig {
            fill_factor: 0.0,
            ..Default::default()
        };
        assert!(simulate(display.view(), None, &cfg).is_err());
        let wrong = Array2::from_elem((3, 3), 1.0f32);
        assert!(matches!(
            simulate(display.view(), Some(wrong.view()), &ReformationConfig::default()),
            Err(Error::SizeMismatch { .. })
        ));
        let singular = ReformationConfig {
            projector_to_camera: Transform::affine(1.0, 1.0, 1.0, 1.0, 0.0, 0.0),
            ..Default::default()
        };
        assert!(simulate(display.view(), None, &singular).is_err());
    }
}
