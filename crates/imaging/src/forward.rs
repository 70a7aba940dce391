//! The forward imaging model of the thesis (eq 2.32 / 3.1):
//!
//! ```text
//! y_k = L_k D_k B_k F_k x + n_k,   k = 0 .. frames-1
//! ```
//!
//! One high-resolution (HR) image `x` becomes `frames` low-resolution (LR) frames:
//! `F_k` moves the scene, `B_k` blurs it (an optional smoothly varying Gaussian, then
//! the PSF), `D_k` samples the LR grid, `L_k` multiplies by an illumination gain and
//! `n_k` adds white Gaussian noise; optionally the frame is then quantised to 8 bits
//! and passed through JPEG. [`ForwardModel::simulate`] returns the frames and, per
//! frame, every ground-truth parameter ([`FrameTruth`]).
//!
//! # Geometry
//!
//! Frame 0 is the reference (identity motion). The truth transform `H_k` of frame `k`
//! is in **LR pixel coordinates** under the project convention `x_mov = H x_ref`
//! (DESIGN.md): the content at LR position `X` of the reference frame is found at
//! `H_k X` in frame `k`, so `warp(frame_k, H_k)` brings frame `k` onto frame 0.
//!
//! With `A` the map from HR to LR coordinates ([`Transform::resampling`]`(1/scale)`,
//! `X = (x + 0.5) / scale - 0.5`), the same motion in HR coordinates is
//! `G_k = A^-1 H_k A` ([`Transform::rescaled`]`(scale)`). Frame `k`'s HR image is
//! `x_k(p) = x(G_k^-1 p)` (bicubic warp of the scene, edge pixels replicated outside
//! it), and its LR pixel `X` reads the blurred `x_k` at `A^-1 X`, i.e. the scene at
//! `A^-1 H_k^-1 X`. Check: scene point `q` lies at reference LR position `A q` and at
//! `A G_k q = H_k A q` in frame `k`.

use ndarray::ArrayView2;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::blur::{MAX_SIGMA, smooth_field, varying_gaussian_blur};
use crate::error::{Error, Result};
use crate::geometry::{Model, Transform};
use crate::illumination::{apply_gain, polynomial_field, radial_falloff};
use crate::image::{Image, validate};
use crate::noise::{add_gaussian_noise, jpeg_round_trip, mix_seed, quantize_u8};
use crate::resample::{Psf, decimate, scaled_dim};
use crate::warp::{Border, Interpolation, WarpOptions, warp};

/// The ranges from which [`ForwardModel::simulate`] draws the motion of frames `1..`,
/// uniformly and independently. All in **LR pixel coordinates**, about the LR image
/// centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TransformRanges {
    /// Which motion class to draw: translation uses only `max_shift`; similarity adds
    /// rotation and one isotropic scale; affine draws separate x/y scales and a shear;
    /// projective adds perspective. Default: affine.
    pub model: Model,
    /// Rotation in `[-max_rotation_deg, max_rotation_deg]`, **degrees**. Default 2.
    pub max_rotation_deg: f64,
    /// Scale factor range `[lo, hi]` (unitless, `> 0`). Default `(0.98, 1.02)`.
    pub scale: (f64, f64),
    /// Shear `s` of `[[1, s], [0, 1]]` in `[-max_shear, max_shear]` (unitless).
    /// Default 0.02.
    pub max_shear: f64,
    /// Shift per axis in `[-max_shift, max_shift]`, **LR pixels**. Default 2.
    pub max_shift: f64,
    /// Perspective strength (projective only): the homogeneous coordinate varies by up
    /// to `max_perspective` (relative) between the centre and each edge, in `[0, 1)`.
    /// Default 0.
    pub max_perspective: f64,
}

impl Default for TransformRanges {
    fn default() -> Self {
        Self {
            model: Model::Affine,
            max_rotation_deg: 2.0,
            scale: (0.98, 1.02),
            max_shear: 0.02,
            max_shift: 2.0,
            max_perspective: 0.0,
        }
    }
}

/// Illumination `L_k`, applied to each frame on its LR grid.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Illumination {
    /// Uniform (gain 1).
    #[default]
    None,
    /// Per frame, a radial point-source fall-off ([`radial_falloff`]) from a centre
    /// drawn uniformly over the LR frame, with darkest/brightest ratio drawn uniformly
    /// in `darkest = (lo, hi)` (thesis ch 3.7; the data sets use `(0.2, 0.4)`).
    RandomRadial {
        /// Range of the darkest-to-brightest gain ratio, within `(0, 1]`.
        darkest: (f64, f64),
    },
    /// The same radial fall-off for every frame.
    Radial {
        /// Source position `(x, y)`, LR pixel coordinates.
        centre: (f64, f64),
        /// Darkest-to-brightest gain ratio, in `(0, 1]`.
        darkest: f64,
    },
    /// The same polynomial gain for every frame ([`polynomial_field`] on the LR grid);
    /// must be `>= 0` everywhere.
    Polynomial {
        /// Coefficients in graded order `1, u, v, u^2, u v, v^2, ...`.
        coeffs: Vec<f64>,
    },
}

/// Configuration of the forward model. Every field has a documented unit; the
/// [`Default`] is a mild, typical super-resolution set-up. Deserialising fills missing
/// fields from the default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ForwardModel {
    /// Number of LR frames `k` (`>= 1`). Default 4.
    pub frames: usize,
    /// Magnification: HR pixels per LR pixel, the decimation factor (`> 0`,
    /// non-integer allowed). LR size = `scaled_dim(hr, 1 / scale)`. Default 2.
    pub scale: f64,
    /// Uniform PSF (lens and sensor), **HR pixels**. Default Gaussian, sigma 1.
    pub psf: Psf,
    /// Optional smoothly varying Gaussian blur applied before the PSF: per frame an
    /// independent [`smooth_field`] of sigma spanning `(min, max)` **HR pixels**.
    /// Default `None`.
    pub varying_blur: Option<(f64, f64)>,
    /// Standard deviation of the additive white Gaussian noise, 0..255 scale
    /// (`>= 0`). Default 2.
    pub noise_sigma: f64,
    /// Illumination `L_k`. Default uniform.
    pub illumination: Illumination,
    /// Motion ranges for frames `1..` ([`ForwardModel::simulate`]). Default
    /// [`TransformRanges::default`].
    pub transforms: TransformRanges,
    /// Round and clamp each frame to 8 bits ([`quantize_u8`]). Default `true`.
    pub quantize: bool,
    /// JPEG round trip at this quality (1..=100) after quantisation. Default `None`.
    pub jpeg_quality: Option<u8>,
    /// Seed of every random choice (motion, fields, illumination, noise). Default 0.
    pub seed: u64,
}

impl Default for ForwardModel {
    fn default() -> Self {
        Self {
            frames: 4,
            scale: 2.0,
            psf: Psf::Gaussian { sigma: 1.0 },
            varying_blur: None,
            noise_sigma: 2.0,
            illumination: Illumination::None,
            transforms: TransformRanges::default(),
            quantize: true,
            jpeg_quality: None,
            seed: 0,
        }
    }
}

/// The ground truth of one simulated frame.
#[derive(Debug, Clone)]
pub struct FrameTruth {
    /// `H_k`: reference LR pixel coordinates -> frame `k` LR pixel coordinates
    /// (`x_mov = H x_ref`; identity for frame 0 of [`ForwardModel::simulate`]).
    pub transform: Transform,
    /// The same motion in HR pixel coordinates: `transform.rescaled(scale)`.
    pub hr_transform: Transform,
    /// The uniform PSF, HR pixels.
    pub psf: Psf,
    /// The per-pixel sigma (HR pixels, on frame `k`'s HR grid) of the varying blur, if
    /// any.
    pub blur_sigma: Option<Image>,
    /// The illumination gain on the LR grid, if any.
    pub gain: Option<Image>,
    /// Noise standard deviation, 0..255 scale.
    pub noise_sigma: f64,
    /// JPEG quality, if the frame went through JPEG.
    pub jpeg_quality: Option<u8>,
}

/// The output of [`ForwardModel::simulate`]: LR frames and their ground truth, index
/// `k` for frame `k`.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// The LR frames `y_k`, all of size `scaled_dim(hr, 1 / scale)`.
    pub frames: Vec<Image>,
    /// Ground truth per frame.
    pub truth: Vec<FrameTruth>,
}

/// Independent random streams per frame, mixed into the seed with the frame index.
#[derive(Clone, Copy)]
enum Stream {
    Motion = 0,
    BlurField = 1,
    Illumination = 2,
    Noise = 3,
}

/// Number of [`Stream`] kinds (the stride between frames in the stream index).
const STREAMS: u64 = 4;

fn stream_seed(seed: u64, frame: usize, stream: Stream) -> u64 {
    mix_seed(seed, frame as u64 * STREAMS + stream as u64)
}

/// Uniform in `[lo, hi]` (no panic for `lo == hi`).
fn uniform(rng: &mut StdRng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

fn invalid(name: &'static str, value: f64, reason: &'static str) -> Error {
    Error::InvalidParameter { name, value, reason }
}

fn check_finite_nonneg(name: &'static str, v: f64) -> Result<()> {
    if !v.is_finite() || v < 0.0 {
        return Err(invalid(name, v, "must be finite and >= 0"));
    }
    Ok(())
}

fn check_ratio_range(lo: f64, hi: f64) -> Result<()> {
    if !(lo > 0.0 && lo <= 1.0) {
        return Err(invalid("darkest", lo, "must be in (0, 1]"));
    }
    if !(hi > 0.0 && hi <= 1.0) {
        return Err(invalid("darkest", hi, "must be in (0, 1]"));
    }
    if lo > hi {
        return Err(invalid("darkest", lo, "range lower end must be <= upper end"));
    }
    Ok(())
}

impl TransformRanges {
    /// Checks every range.
    pub fn validate(&self) -> Result<()> {
        check_finite_nonneg("max_rotation_deg", self.max_rotation_deg)?;
        check_finite_nonneg("max_shear", self.max_shear)?;
        check_finite_nonneg("max_shift", self.max_shift)?;
        let (lo, hi) = self.scale;
        if !(lo.is_finite() && lo > 0.0) {
            return Err(invalid("scale", lo, "range ends must be finite and > 0"));
        }
        if !(hi.is_finite() && hi > 0.0) {
            return Err(invalid("scale", hi, "range ends must be finite and > 0"));
        }
        if lo > hi {
            return Err(invalid("scale", lo, "range lower end must be <= upper end"));
        }
        if !(self.max_perspective.is_finite() && (0.0..1.0).contains(&self.max_perspective)) {
            return Err(invalid(
                "max_perspective",
                self.max_perspective,
                "must be in [0, 1)",
            ));
        }
        Ok(())
    }

    /// Draws one transform in LR coordinates of an image of `lr_dim = (rows, cols)`:
    /// `T(c + t) M T(-c)` with `c` the image centre, `t` the shift and `M` the linear
    /// (and perspective) part of `self.model`.
    pub fn draw(&self, lr_dim: (usize, usize), rng: &mut StdRng) -> Result<Transform> {
        self.validate()?;
        let (cx, cy) = ((lr_dim.1 as f64 - 1.0) / 2.0, (lr_dim.0 as f64 - 1.0) / 2.0);
        let tx = uniform(rng, -self.max_shift, self.max_shift);
        let ty = uniform(rng, -self.max_shift, self.max_shift);
        let angle = uniform(rng, -self.max_rotation_deg, self.max_rotation_deg).to_radians();
        let (slo, shi) = self.scale;
        let linear = match self.model {
            Model::Translation => Transform::identity(),
            Model::Similarity => Transform::similarity(uniform(rng, slo, shi), angle, 0.0, 0.0),
            Model::Affine | Model::Projective => {
                let (sx, sy) = (uniform(rng, slo, shi), uniform(rng, slo, shi));
                let shear = uniform(rng, -self.max_shear, self.max_shear);
                let (s, c) = angle.sin_cos();
                // R(angle) diag(sx, sy) [[1, shear], [0, 1]]
                let a = Transform::affine(
                    c * sx,
                    c * sx * shear - s * sy,
                    s * sx,
                    s * sx * shear + c * sy,
                    0.0,
                    0.0,
                );
                if self.model == Model::Projective {
                    // perspective row scaled so that w = 1 + g x + h y changes by at most
                    // max_perspective between the centre and an edge
                    let g = uniform(rng, -self.max_perspective, self.max_perspective) / cx.max(1.0);
                    let h = uniform(rng, -self.max_perspective, self.max_perspective) / cy.max(1.0);
                    let m = a.matrix();
                    Transform::with_model([m[0], m[1], [g, h, 1.0]], Model::Projective)?
                } else {
                    a
                }
            }
        };
        Ok(Transform::translation(tx, ty)
            .compose(&linear.about_point(cx, cy))
            .generalised_to(self.model))
    }
}

impl ForwardModel {
    /// Checks every parameter (done by [`ForwardModel::simulate`] before any work).
    pub fn validate(&self) -> Result<()> {
        if self.frames == 0 {
            return Err(invalid("frames", 0.0, "need at least one frame"));
        }
        if !self.scale.is_finite() || self.scale <= 0.0 {
            return Err(invalid("scale", self.scale, "must be finite and > 0"));
        }
        self.psf.validate()?;
        if let Some((lo, hi)) = self.varying_blur {
            for v in [lo, hi] {
                if !v.is_finite() || !(0.0..=MAX_SIGMA).contains(&v) {
                    return Err(invalid(
                        "varying_blur",
                        v,
                        "sigma must be in [0, imaging::blur::MAX_SIGMA]",
                    ));
                }
            }
            if lo > hi {
                return Err(invalid("varying_blur", lo, "min sigma must be <= max sigma"));
            }
        }
        check_finite_nonneg("noise_sigma", self.noise_sigma)?;
        match &self.illumination {
            Illumination::None => {}
            Illumination::RandomRadial { darkest } => check_ratio_range(darkest.0, darkest.1)?,
            Illumination::Radial { centre, darkest } => {
                check_ratio_range(*darkest, *darkest)?;
                for v in [centre.0, centre.1] {
                    if !v.is_finite() {
                        return Err(invalid("centre", v, "must be finite"));
                    }
                }
            }
            Illumination::Polynomial { coeffs } => {
                if coeffs.is_empty() {
                    return Err(invalid("coeffs", 0.0, "need at least one coefficient"));
                }
                if let Some(&c) = coeffs.iter().find(|c| !c.is_finite()) {
                    return Err(invalid("coeffs", c, "coefficients must be finite"));
                }
            }
        }
        self.transforms.validate()?;
        match self.jpeg_quality {
            Some(q) if !(1..=100).contains(&q) => {
                return Err(invalid(
                    "jpeg_quality",
                    f64::from(q),
                    "JPEG quality must be in 1..=100",
                ));
            }
            _ => {}
        }
        Ok(())
    }

    /// The LR frame size for an HR image of `hr_dim = (rows, cols)`.
    pub fn lr_dim(&self, hr_dim: (usize, usize)) -> Result<(usize, usize)> {
        if !self.scale.is_finite() || self.scale <= 0.0 {
            return Err(invalid("scale", self.scale, "must be finite and > 0"));
        }
        scaled_dim(hr_dim, 1.0 / self.scale)
    }

    /// Simulates `self.frames` LR frames of the HR image `hr`: frame 0 is the
    /// reference (identity motion), frames `1..` move by transforms drawn from
    /// `self.transforms` (see the [module docs](self) for the exact geometry).
    ///
    /// Errors: empty or non-finite `hr`; any invalid parameter; an LR size of zero.
    ///
    /// ```
    /// use imaging::forward::ForwardModel;
    /// let hr = ndarray::Array2::from_shape_fn((64, 64), |(y, x)| (2 * x + y) as f32);
    /// let sim = ForwardModel { frames: 3, ..Default::default() }.simulate(hr.view()).unwrap();
    /// assert_eq!(sim.frames.len(), 3);
    /// assert_eq!(sim.frames[0].dim(), (32, 32));
    /// assert_eq!(*sim.truth[0].transform.matrix(), *imaging::Transform::identity().matrix());
    /// ```
    pub fn simulate(&self, hr: ArrayView2<'_, f32>) -> Result<Simulation> {
        self.validate()?;
        validate(hr, "HR image")?;
        let lr_dim = self.lr_dim(hr.dim())?;
        let mut transforms = Vec::with_capacity(self.frames);
        transforms.push(Transform::identity());
        for k in 1..self.frames {
            let mut rng = StdRng::seed_from_u64(stream_seed(self.seed, k, Stream::Motion));
            transforms.push(self.transforms.draw(lr_dim, &mut rng)?);
        }
        self.simulate_with(hr, &transforms)
    }

    /// Like [`ForwardModel::simulate`] but with given motions: one frame per entry of
    /// `transforms` (`H_k`, LR coordinates, `x_mov = H x_ref`; normally
    /// `transforms[0]` is the identity). `self.frames` and `self.transforms` are not
    /// used.
    ///
    /// Errors: as [`ForwardModel::simulate`]; no transforms; a singular transform.
    pub fn simulate_with(&self, hr: ArrayView2<'_, f32>, transforms: &[Transform]) -> Result<Simulation> {
        if transforms.is_empty() {
            return Err(invalid("transforms", 0.0, "need at least one frame"));
        }
        let check = ForwardModel {
            frames: transforms.len(),
            ..self.clone()
        };
        check.validate()?;
        validate(hr, "HR image")?;
        let hr_dim = hr.dim();
        let lr_dim = self.lr_dim(hr_dim)?;
        let mut frames = Vec::with_capacity(transforms.len());
        let mut truth = Vec::with_capacity(transforms.len());
        for (k, h) in transforms.iter().enumerate() {
            let (frame, t) = self.one_frame(hr, k, h, lr_dim)?;
            frames.push(frame);
            truth.push(t);
        }
        Ok(Simulation { frames, truth })
    }

    fn one_frame(
        &self,
        hr: ArrayView2<'_, f32>,
        k: usize,
        h: &Transform,
        lr_dim: (usize, usize),
    ) -> Result<(Image, FrameTruth)> {
        let hr_dim = hr.dim();
        // F_k: frame k's HR image x_k(p) = x(G^-1 p)
        let g = h.rescaled(self.scale)?;
        let mut z = if *h.matrix() == *Transform::identity().matrix() {
            hr.to_owned()
        } else {
            let opts = WarpOptions {
                interpolation: Interpolation::Bicubic,
                border: Border::Replicate,
                mask: false,
            };
            warp(hr, &g.inverse()?, hr_dim, &opts)?.image
        };
        // B_k: varying blur, then the PSF
        let blur_sigma = match self.varying_blur {
            Some((lo, hi)) => {
                let field = smooth_field(hr_dim, lo, hi, stream_seed(self.seed, k, Stream::BlurField))?;
                z = varying_gaussian_blur(z.view(), field.view())?;
                Some(field)
            }
            None => None,
        };
        let z = self.psf.apply(z.view())?;
        // D_k: sample the LR grid
        let mut y = decimate(z.view(), self.scale, &Psf::None)?;
        // L_k
        let gain = match &self.illumination {
            Illumination::None => None,
            Illumination::RandomRadial { darkest } => {
                let mut rng = StdRng::seed_from_u64(stream_seed(self.seed, k, Stream::Illumination));
                let cx = uniform(&mut rng, 0.0, (lr_dim.1 - 1) as f64);
                let cy = uniform(&mut rng, 0.0, (lr_dim.0 - 1) as f64);
                let d = uniform(&mut rng, darkest.0, darkest.1);
                Some(radial_falloff(lr_dim, (cx, cy), d)?)
            }
            Illumination::Radial { centre, darkest } => Some(radial_falloff(lr_dim, *centre, *darkest)?),
            Illumination::Polynomial { coeffs } => Some(polynomial_field(lr_dim, coeffs)?),
        };
        if let Some(gain) = &gain {
            y = apply_gain(y.view(), gain.view())?;
        }
        // n_k, then the sensor's output format
        y = add_gaussian_noise(
            y.view(),
            self.noise_sigma,
            stream_seed(self.seed, k, Stream::Noise),
        )?;
        if self.quantize || self.jpeg_quality.is_some() {
            y = quantize_u8(y.view());
        }
        if let Some(q) = self.jpeg_quality {
            y = jpeg_round_trip(y.view(), q)?;
        }
        Ok((
            y,
            FrameTruth {
                transform: *h,
                hr_transform: g,
                psf: self.psf,
                blur_sigma,
                gain,
                noise_sigma: self.noise_sigma,
                jpeg_quality: self.jpeg_quality,
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth scene: low-frequency sinusoids (periods >= 20 HR px).
    fn smooth_scene(h: usize, w: usize) -> Image {
        Image::from_shape_fn((h, w), |(y, x)| {
            let (x, y) = (x as f32, y as f32);
            128.0
                + 50.0 * (0.19 * x + 0.07 * y).sin()
                + 35.0 * (0.11 * y - 0.13 * x).cos()
                + 20.0 * (0.23 * y).sin()
        })
    }

    fn clean(ranges: TransformRanges, scale: f64) -> ForwardModel {
        ForwardModel {
            frames: 4,
            scale,
            psf: Psf::Gaussian { sigma: 1.0 },
            noise_sigma: 0.0,
            quantize: false,
            transforms: ranges,
            seed: 5,
            ..Default::default()
        }
    }

    /// RMSE between `warp(frame, h)` and `reference` over pixels at least `margin`
    /// from every border.
    fn aligned_rmse(frame: &Image, h: &Transform, reference: &Image, margin: usize) -> f64 {
        let out = warp(frame.view(), h, reference.dim(), &WarpOptions::default())
            .unwrap()
            .image;
        let (rows, cols) = reference.dim();
        let (mut n, mut sse) = (0usize, 0.0f64);
        for y in margin..rows - margin {
            for x in margin..cols - margin {
                sse += f64::from(out[[y, x]] - reference[[y, x]]).powi(2);
                n += 1;
            }
        }
        (sse / n as f64).sqrt()
    }

    #[test]
    fn translated_frames_align_with_the_returned_transform() {
        let hr = smooth_scene(192, 192);
        let ranges = TransformRanges {
            model: Model::Translation,
            max_shift: 2.5,
            ..Default::default()
        };
        for scale in [2.0, 1.8] {
            let sim = clean(ranges, scale).simulate(hr.view()).unwrap();
            let reference = &sim.frames[0];
            assert_eq!(*sim.truth[0].transform.matrix(), *Transform::identity().matrix());
            for k in 1..4 {
                let h = &sim.truth[k].transform;
                assert_eq!(h.model(), Model::Translation);
                let m = h.matrix();
                assert!(m[0][2].abs() <= 2.5 && m[1][2].abs() <= 2.5);
                assert!(m[0][2].abs() + m[1][2].abs() > 0.1, "frame {k} did not move");
                // margin: shift + PSF/interpolation reach, in LR pixels
                let good = aligned_rmse(&sim.frames[k], h, reference, 8);
                // bicubic interpolation of a smooth scene, twice: a few hundredths
                assert!(good < 0.1, "scale {scale} frame {k}: aligned rmse {good}");
                let wrong = aligned_rmse(&sim.frames[k], &h.inverse().unwrap(), reference, 8);
                assert!(
                    wrong > 20.0 * good.max(0.05),
                    "inverse transform should not align: {wrong}"
                );
                // the HR truth is the conjugated transform
                let g = h.rescaled(scale).unwrap();
                assert_eq!(*sim.truth[k].hr_transform.matrix(), *g.matrix());
            }
        }
    }

    #[test]
    fn affine_frames_align_with_the_returned_transform() {
        let hr = smooth_scene(200, 180);
        let ranges = TransformRanges {
            model: Model::Affine,
            max_rotation_deg: 5.0,
            scale: (0.95, 1.05),
            max_shear: 0.04,
            max_shift: 3.0,
            max_perspective: 0.0,
        };
        let sim = clean(ranges, 2.2).simulate(hr.view()).unwrap();
        for k in 1..4 {
            let h = &sim.truth[k].transform;
            assert_eq!(h.model(), Model::Affine);
            let good = aligned_rmse(&sim.frames[k], h, &sim.frames[0], 12);
            // the blur acts on each frame's own grid (B F != F B for a 5 % scale
            // change), which on this smooth scene costs well under a grey level
            assert!(good < 0.2, "frame {k}: aligned rmse {good}");
            let wrong = aligned_rmse(&sim.frames[k], &h.inverse().unwrap(), &sim.frames[0], 12);
            assert!(wrong > 10.0 * good, "frame {k}: {wrong} vs {good}");
        }
    }

    /// Intensity centroid `(x, y)` of an image (background 0).
    fn centroid(img: &Image) -> (f64, f64) {
        let (mut m, mut mx, mut my) = (0.0, 0.0, 0.0);
        for ((y, x), &v) in img.indexed_iter() {
            let v = f64::from(v);
            m += v;
            mx += v * x as f64;
            my += v * y as f64;
        }
        (mx / m, my / m)
    }

    #[test]
    fn a_blob_lands_where_the_convention_says() {
        // a Gaussian blob at HR position p; reference LR position A p with
        // A x = (x + 0.5) / scale - 0.5; in frame k it must be at H_k (A p)
        let (px, py) = (97.3, 80.6);
        let hr = Image::from_shape_fn((192, 208), |(y, x)| {
            let d2 = (x as f64 - px).powi(2) + (y as f64 - py).powi(2);
            (200.0 * (-d2 / (2.0 * 16.0)).exp()) as f32
        });
        for scale in [2.0, 1.8] {
            let model = clean(TransformRanges::default(), scale);
            let lr_dim = model.lr_dim(hr.dim()).unwrap();
            let c = (((lr_dim.1 - 1) as f64) / 2.0, ((lr_dim.0 - 1) as f64) / 2.0);
            let transforms = [
                Transform::identity(),
                Transform::translation(1.3, -0.7),
                Transform::similarity(1.03, 0.06, 0.8, 0.4).about_point(c.0, c.1),
                Transform::affine(0.98, 0.03, -0.02, 1.01, -1.1, 0.6).about_point(c.0, c.1),
            ];
            let sim = model.simulate_with(hr.view(), &transforms).unwrap();
            let a = (((px + 0.5) / scale) - 0.5, ((py + 0.5) / scale) - 0.5);
            for (k, h) in transforms.iter().enumerate() {
                let expect = h.apply(a.0, a.1).unwrap();
                let got = centroid(&sim.frames[k]);
                let err = (got.0 - expect.0).hypot(got.1 - expect.1);
                // measured ~1e-4; a grid or direction mistake moves it by >= 0.25 px
                assert!(
                    err < 0.005,
                    "scale {scale} frame {k}: centroid {got:?}, expected {expect:?}"
                );
            }
        }
    }

    #[test]
    fn degradations_match_their_truth() {
        let hr = smooth_scene(160, 160);
        let base = ForwardModel {
            frames: 3,
            noise_sigma: 0.0,
            quantize: false,
            seed: 9,
            ..Default::default()
        };
        let plain = base.simulate(hr.view()).unwrap();
        // illumination: the lit frame is the plain frame times the returned gain, whose
        // darkest/brightest ratio lies in the requested range
        let lit = ForwardModel {
            illumination: Illumination::RandomRadial { darkest: (0.2, 0.4) },
            ..base.clone()
        }
        .simulate(hr.view())
        .unwrap();
        for k in 0..3 {
            let gain = lit.truth[k].gain.as_ref().unwrap();
            let (lo, hi) = gain
                .iter()
                .fold((f32::MAX, f32::MIN), |(a, b), &g| (a.min(g), b.max(g)));
            let ratio = f64::from(lo / hi);
            assert!((0.2 - 1e-5..=0.4 + 1e-5).contains(&ratio), "ratio {ratio}");
            let expect = &plain.frames[k] * gain;
            assert!(
                lit.frames[k]
                    .iter()
                    .zip(expect.iter())
                    .all(|(a, b)| (a - b).abs() < 1e-3)
            );
        }
        // noise: the difference to the noiseless frame has the requested sigma
        let noisy = ForwardModel {
            noise_sigma: 3.0,
            ..base.clone()
        }
        .simulate(hr.view())
        .unwrap();
        for k in 0..3 {
            let d = &noisy.frames[k] - &plain.frames[k];
            let std = (d.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / d.len() as f64).sqrt();
            // 6400 samples: standard error of the std ~0.9 %
            assert!((std - 3.0).abs() < 0.1, "frame {k}: noise std {std}");
            assert_eq!(noisy.truth[k].noise_sigma, 3.0);
        }
        // varying blur: field within range; the frame is smoother than the plain one
        let vb = ForwardModel {
            varying_blur: Some((1.0, 4.0)),
            ..base.clone()
        }
        .simulate(hr.view())
        .unwrap();
        let field = vb.truth[1].blur_sigma.as_ref().unwrap();
        assert_eq!(field.dim(), (160, 160));
        assert!(field.iter().all(|&s| (1.0 - 1e-5..=4.0 + 1e-5).contains(&s)));
        let energy = |img: &Image| -> f64 {
            let mut e = 0.0;
            for y in 0..img.nrows() {
                for x in 1..img.ncols() {
                    e += f64::from(img[[y, x]] - img[[y, x - 1]]).powi(2);
                }
            }
            e
        };
        assert!(energy(&vb.frames[1]) < energy(&plain.frames[1]));
        // quantisation and JPEG give 8-bit integer frames
        let jpg = ForwardModel {
            jpeg_quality: Some(40),
            noise_sigma: 2.0,
            ..base.clone()
        }
        .simulate(hr.view())
        .unwrap();
        assert!(
            jpg.frames[2]
                .iter()
                .all(|v| v.fract() == 0.0 && (0.0..=255.0).contains(v))
        );
        assert_eq!(jpg.truth[2].jpeg_quality, Some(40));
    }

    #[test]
    fn simulation_is_deterministic_and_seeded() {
        let hr = smooth_scene(96, 96);
        let m = ForwardModel {
            illumination: Illumination::RandomRadial { darkest: (0.3, 0.5) },
            varying_blur: Some((0.5, 2.0)),
            ..Default::default()
        };
        let a = m.simulate(hr.view()).unwrap();
        let b = m.simulate(hr.view()).unwrap();
        assert_eq!(a.frames, b.frames);
        let c = ForwardModel { seed: 1, ..m.clone() }.simulate(hr.view()).unwrap();
        assert_ne!(a.frames[1], c.frames[1]);
        assert_ne!(a.truth[1].transform, c.truth[1].transform);
        // projective draws are projective and stay invertible
        let p = ForwardModel {
            transforms: TransformRanges {
                model: Model::Projective,
                max_perspective: 0.05,
                ..Default::default()
            },
            ..Default::default()
        };
        let s = p.simulate(hr.view()).unwrap();
        assert_eq!(s.truth[2].transform.model(), Model::Projective);
        assert!(s.truth[2].transform.matrix()[2][0] != 0.0);
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let hr = smooth_scene(32, 32);
        let bad = |m: ForwardModel| matches!(m.simulate(hr.view()), Err(Error::InvalidParameter { .. }));
        let d = ForwardModel::default();
        assert!(bad(ForwardModel {
            frames: 0,
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            scale: 0.0,
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            scale: -2.0,
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            scale: f64::NAN,
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            scale: 100.0,
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            noise_sigma: -1.0,
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            psf: Psf::Gaussian { sigma: -0.5 },
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            psf: Psf::Box { width: 0.0 },
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            varying_blur: Some((2.0, 1.0)),
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            jpeg_quality: Some(0),
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            jpeg_quality: Some(101),
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            illumination: Illumination::RandomRadial { darkest: (0.0, 0.5) },
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            illumination: Illumination::Polynomial { coeffs: vec![] },
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            transforms: TransformRanges {
                scale: (1.1, 0.9),
                ..Default::default()
            },
            ..d.clone()
        }));
        assert!(bad(ForwardModel {
            transforms: TransformRanges {
                max_shift: f64::INFINITY,
                ..Default::default()
            },
            ..d.clone()
        }));
        // a negative polynomial gain is refused when applied
        assert!(bad(ForwardModel {
            illumination: Illumination::Polynomial { coeffs: vec![-1.0] },
            ..d.clone()
        }));
        let e = Image::zeros((0, 0));
        assert!(matches!(d.simulate(e.view()), Err(Error::Empty { .. })));
        let mut n = hr.clone();
        n[[3, 3]] = f32::NAN;
        assert!(matches!(d.simulate(n.view()), Err(Error::NonFinite { .. })));
        assert!(matches!(
            d.simulate_with(hr.view(), &[]),
            Err(Error::InvalidParameter { .. })
        ));
    }
}
