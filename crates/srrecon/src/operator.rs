//! The matrix-free imaging operators `H_k = L_k D_k B_k F_k` of eq 2.32 and their
//! exact adjoints.
//!
//! # Geometry
//!
//! The high-resolution (HR) grid follows DESIGN.md: for a reference frame of `W x H`
//! low-resolution (LR) pixels and magnification `S`, it has `round(S W) x round(S H)`
//! pixels and HR pixel centre `X` sits at `(X + 0.5) / S - 0.5` of the reference. Frame
//! `k` comes with `H_k` mapping reference LR coordinates to its own LR coordinates
//! (`x_k = H_k x_ref`). LR pixel `u` of frame `k` therefore sees the scene at reference
//! HR position
//!
//! ```text
//! M_k u = A H_k⁻¹ u,      A = resampling(S): p -> S (p + 1/2) - 1/2
//! ```
//!
//! # Operator
//!
//! ```text
//! (H_k x)(u) = g_k(u) · Σ_X w(M_k u - X) (B x)(X)
//! ```
//!
//! `B` is the separable PSF ([`crate::psf`]) on the HR grid, the sum is the
//! interpolation kernel (Keys bicubic by default) evaluated at the non-integer sample
//! position — warp `F_k` and decimation `D_k` by any factor in one step — and `g_k` the
//! optional per-frame gain `L_k`. Blurring before the warp instead of after is exact for
//! translations and isotropic PSFs and a second-order approximation for the small
//! rotations and scalings of a burst.
//!
//! The adjoint is `H_k^T r = B^T Σ_u g_k(u) r(u) w(M_k u - ·)`, the scatter that
//! transposes the gather. Memory: the operator stores one transform per frame plus the
//! optional gain fields; [`Operator::adjoint`] uses at most one HR accumulator per
//! rayon thread.

use imaging::Image;
use imaging::geometry::Transform;
use imaging::warp::Interpolation;
use ndarray::{Array2, ArrayView2, Axis};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::frames::{check_image, hr_dim};
use crate::interpolation::{Taps, gather, scatter};
use crate::psf::{
    Kernel, Psf, VaryingBlur, adjoint_levels, blur, blur_adjoint, blur_ladder, ladder_kernels, sigma_range,
};

/// The support margin never exceeds this fraction of the HR grid side, so tiny grids
/// keep some support.
const MAX_SUPPORT_MARGIN: f64 = 0.25;

/// The pixels of `img` in row-major order (borrowed when already contiguous).
fn row_major(img: &Image) -> std::borrow::Cow<'_, [f32]> {
    match img.as_slice() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => std::borrow::Cow::Owned(img.iter().copied().collect()),
    }
}

/// A row-major buffer of `dim.0 * dim.1` values as an image.
fn as_image(dim: (usize, usize), data: Vec<f32>) -> Image {
    Array2::from_shape_vec(dim, data).unwrap_or_else(|_| Image::zeros(dim))
}

/// Parameters of the imaging operator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatorConfig {
    /// Magnification `S` (> 1; non-integer allowed). Default 2.
    pub scale: f64,
    /// PSF on the HR grid, in HR pixels. Default: Gaussian with sigma 1 HR pixel.
    pub psf: Psf,
    /// Interpolation kernel of the warp/decimation step. Default: bicubic (Keys).
    pub interpolation: Interpolation,
    /// Spatially varying blur ([`Operator::set_blur_field`]): consecutive levels of the
    /// blur stack differ by at most this factor in sigma (> 1). Default 1.1 (the
    /// mixture of two neighbouring Gaussians then matches a Gaussian of the pixel's
    /// sigma to about 0.3 % of the signal at any frequency).
    pub blur_level_ratio: f64,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            scale: 2.0,
            psf: Psf::Gaussian { sigma: 1.0 },
            interpolation: Interpolation::Bicubic,
            blur_level_ratio: 1.1,
        }
    }
}

/// One frame's part of the model: its transform and optional gain field.
#[derive(Debug, Clone)]
struct FrameGeometry {
    /// LR pixel of this frame -> reference HR position (`M_k` above).
    lr_to_hr: Transform,
    dim: (usize, usize),
    gain: Option<Image>,
    /// Optional spatially varying blur applied before the PSF (reference HR grid), on
    /// the operator's shared stack of levels.
    blur: Option<VaryingBlur>,
    /// The sigma field behind `blur` and its range (kept to rebuild `blur` when the
    /// stack changes).
    blur_sigma: Option<(Image, (f64, f64))>,
}

/// The stacked operator `[H_1; ...; H_n]` for a burst of frames.
#[derive(Debug, Clone)]
pub struct Operator {
    hr_dim: (usize, usize),
    scale: f64,
    kernel: Kernel,
    interpolation: Interpolation,
    blur_level_ratio: f64,
    frames: Vec<FrameGeometry>,
    /// The blur stack shared by all frames' varying blurs (empty without any), so a
    /// forward pass blurs `x` once per level, not once per level and frame.
    ladder: Vec<Kernel>,
    /// The sigmas of `ladder` (HR pixels).
    ladder_sigmas: Vec<f64>,
}

impl Operator {
    /// Builds the operator for frames of sizes `frame_dims` (rows, cols) related to a
    /// reference of size `reference_dim` by `transforms` (reference LR -> frame LR,
    /// `x_k = H_k x_ref`), with optional gain fields (`None`, or one optional field of
    /// the frame's size per frame).
    pub fn new(
        reference_dim: (usize, usize),
        frame_dims: &[(usize, usize)],
        transforms: &[Transform],
        gains: Option<&[Option<Image>]>,
        config: &OperatorConfig,
    ) -> Result<Operator> {
        if frame_dims.is_empty() {
            return Err(Error::NoFrames);
        }
        if transforms.len() != frame_dims.len() {
            return Err(Error::SizeMismatch {
                what: "number of transforms vs frames",
                expected: (frame_dims.len(), 0),
                got: (transforms.len(), 0),
            });
        }
        if let Some(g) = gains
            && g.len() != frame_dims.len()
        {
            return Err(Error::SizeMismatch {
                what: "number of gain fields vs frames",
                expected: (frame_dims.len(), 0),
                got: (g.len(), 0),
            });
        }
        let hr = hr_dim(reference_dim, config.scale)?;
        let kernel = Kernel::new(&config.psf)?;
        let a = Transform::resampling(config.scale)?;
        let mut frames = Vec::with_capacity(frame_dims.len());
        for (k, (&dim, h)) in frame_dims.iter().zip(transforms).enumerate() {
            if dim.0 == 0 || dim.1 == 0 {
                return Err(Error::Empty { what: "frame" });
            }
            if h.matrix().iter().flatten().any(|v| !v.is_finite()) {
                return Err(Error::DegenerateTransform {
                    frame: k,
                    reason: "non-finite matrix",
                });
            }
            let inv = h.inverse().map_err(|_| Error::DegenerateTransform {
                frame: k,
                reason: "singular matrix",
            })?;
            let gain = match gains.and_then(|g| g[k].as_ref()) {
                Some(g) => {
                    if g.dim() != dim {
                        return Err(Error::SizeMismatch {
                            what: "gain field vs frame",
                            expected: dim,
                            got: g.dim(),
                        });
                    }
                    check_image(g.view(), "gain field", k)?;
                    Some(g.clone())
                }
                None => None,
            };
            frames.push(FrameGeometry {
                lr_to_hr: a.compose(&inv),
                dim,
                gain,
                blur: None,
                blur_sigma: None,
            });
        }
        if !(config.blur_level_ratio.is_finite() && config.blur_level_ratio > 1.0) {
            return Err(Error::InvalidParameter {
                name: "blur_level_ratio",
                value: config.blur_level_ratio,
                reason: "must be finite and > 1",
            });
        }
        Ok(Operator {
            hr_dim: hr,
            scale: config.scale,
            kernel,
            interpolation: config.interpolation,
            blur_level_ratio: config.blur_level_ratio,
            frames,
            ladder: Vec::new(),
            ladder_sigmas: Vec::new(),
        })
    }

    /// Size (rows, cols) of the HR grid.
    pub fn hr_dim(&self) -> (usize, usize) {
        self.hr_dim
    }

    /// The magnification.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The PSF kernel `B` on the HR grid.
    pub fn kernel(&self) -> &Kernel {
        &self.kernel
    }

    /// A uniform kernel with the mean blur of all frames: the PSF convolved with a
    /// Gaussian of the frames' mean varying-blur variance (the PSF itself when no
    /// frame has a blur field). For shift-invariant approximations.
    pub(crate) fn mean_kernel(&self) -> Kernel {
        let fields: Vec<&VaryingBlur> = self.frames.iter().filter_map(|f| f.blur.as_ref()).collect();
        if fields.is_empty() {
            return self.kernel.clone();
        }
        let mean_var = fields.iter().map(|v| v.mean_variance()).sum::<f64>() / self.frames.len() as f64;
        let sigma = (self.kernel.variance() + mean_var).sqrt();
        Kernel::new(&Psf::Gaussian { sigma }).unwrap_or_else(|_| self.kernel.clone())
    }

    /// The interpolation kernel of the warp/decimation step.
    pub fn interpolation(&self) -> Interpolation {
        self.interpolation
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// `true` if the operator has no frames (never, for a successfully built one).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The operator of the frames `keep` alone (in that order), with everything else
    /// (grid, PSF, gains, blur fields, blur stack) unchanged: `subset(keep).forward(x)`
    /// is `forward(x)` restricted to `keep`. Errors for an empty list or an index out
    /// of range.
    pub fn subset(&self, keep: &[usize]) -> Result<Operator> {
        if keep.is_empty() {
            return Err(Error::NoFrames);
        }
        let frames = keep
            .iter()
            .map(|&k| {
                self.frames.get(k).cloned().ok_or(Error::InvalidParameter {
                    name: "frame index",
                    value: k as f64,
                    reason: "out of range",
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Operator {
            frames,
            kernel: self.kernel.clone(),
            ladder: self.ladder.clone(),
            ladder_sigmas: self.ladder_sigmas.clone(),
            ..*self
        })
    }

    /// Size (rows, cols) of frame `k`, `None` if out of range.
    pub fn frame_dim(&self, k: usize) -> Option<(usize, usize)> {
        self.frames.get(k).map(|f| f.dim)
    }

    /// The gain field of frame `k` (`None`: unit gain, or `k` out of range).
    pub fn gain(&self, k: usize) -> Option<&Image> {
        self.frames.get(k).and_then(|f| f.gain.as_ref())
    }

    /// Replaces the gain field of frame `k` (`None` = unit gain).
    pub fn set_gain(&mut self, k: usize, gain: Option<Image>) -> Result<()> {
        let dim = self.frame_dim(k).ok_or(Error::InvalidParameter {
            name: "frame index",
            value: k as f64,
            reason: "out of range",
        })?;
        if let Some(g) = &gain {
            if g.dim() != dim {
                return Err(Error::SizeMismatch {
                    what: "gain field vs frame",
                    expected: dim,
                    got: g.dim(),
                });
            }
            check_image(g.view(), "gain field", k)?;
        }
        self.frames[k].gain = gain;
        Ok(())
    }

    /// Gives frame `k` a spatially varying Gaussian blur applied before the PSF:
    /// `H_k = L_k D_k F_k B V_k` with `V_k` the blur of per-pixel standard deviation
    /// `sigma` (HR pixels, on the reference's HR grid, >= 0; [`VaryingBlur`]). `None`
    /// removes it. The forward model of a burst usually knows the blur on frame `k`'s
    /// own grid; warp it to the reference grid first (`sigma_ref(p) = sigma_k(G_k p)`).
    /// All frames' blurs share one stack of levels spanning their sigmas: a forward or
    /// adjoint pass blurs once per level, plus a per-pixel mix per blurred frame. On
    /// error the operator is unchanged.
    pub fn set_blur_field(&mut self, k: usize, sigma: Option<ArrayView2<'_, f32>>) -> Result<()> {
        if k >= self.frames.len() {
            return Err(Error::InvalidParameter {
                name: "frame index",
                value: k as f64,
                reason: "out of range",
            });
        }
        let field = self.checked_field(sigma)?;
        let previous = std::mem::replace(&mut self.frames[k].blur_sigma, field);
        if let Err(e) = self.rebuild_blur_stack(Some(k)) {
            self.frames[k].blur_sigma = previous;
            self.rebuild_blur_stack(Some(k))?;
            return Err(e);
        }
        Ok(())
    }

    /// [`Operator::set_blur_field`] for every frame at once (one entry per frame),
    /// building the shared stack once. On error the operator is unchanged.
    pub fn set_blur_fields(&mut self, sigmas: &[Option<ArrayView2<'_, f32>>]) -> Result<()> {
        if sigmas.len() != self.frames.len() {
            return Err(Error::SizeMismatch {
                what: "number of blur fields vs frames",
                expected: (self.frames.len(), 0),
                got: (sigmas.len(), 0),
            });
        }
        let fields = sigmas
            .iter()
            .map(|s| self.checked_field(*s))
            .collect::<Result<Vec<_>>>()?;
        let previous: Vec<_> = self
            .frames
            .iter_mut()
            .zip(fields)
            .map(|(f, field)| std::mem::replace(&mut f.blur_sigma, field))
            .collect();
        if let Err(e) = self.rebuild_blur_stack(None) {
            for (f, p) in self.frames.iter_mut().zip(previous) {
                f.blur_sigma = p;
            }
            self.rebuild_blur_stack(None)?;
            return Err(e);
        }
        Ok(())
    }

    /// A blur sigma field checked against the HR grid, with its range.
    fn checked_field(&self, sigma: Option<ArrayView2<'_, f32>>) -> Result<Option<(Image, (f64, f64))>> {
        sigma
            .map(|s| {
                if s.dim() != self.hr_dim {
                    return Err(Error::SizeMismatch {
                        what: "blur sigma field vs HR grid",
                        expected: self.hr_dim,
                        got: s.dim(),
                    });
                }
                Ok((s.to_owned(), sigma_range(s)?))
            })
            .transpose()
    }

    /// Rebuilds the shared blur stack over the range of all frames' fields, and the
    /// mixture of frame `changed` on it (every frame's when the stack changed or
    /// `changed` is `None`).
    fn rebuild_blur_stack(&mut self, changed: Option<usize>) -> Result<()> {
        let (mut lo, mut hi, mut any) = (f64::INFINITY, 0.0f64, false);
        for f in &self.frames {
            if let Some((_, (a, b))) = f.blur_sigma {
                lo = lo.min(a);
                hi = hi.max(b);
                any = true;
            }
        }
        if !any {
            self.ladder.clear();
            self.ladder_sigmas.clear();
            self.frames.iter_mut().for_each(|f| f.blur = None);
            return Ok(());
        }
        let sigmas = blur_ladder(lo, hi, self.blur_level_ratio)?;
        let same = sigmas == self.ladder_sigmas;
        let rebuilt = self
            .frames
            .iter()
            .enumerate()
            .filter(|&(k, _)| !same || changed.is_none_or(|c| c == k))
            .map(|(k, f)| {
                let b = f
                    .blur_sigma
                    .as_ref()
                    .map(|(s, _)| VaryingBlur::on_ladder(s.view(), &sigmas))
                    .transpose()?;
                Ok((k, b))
            })
            .collect::<Result<Vec<_>>>()?;
        if !same {
            self.ladder = ladder_kernels(&sigmas)?;
            self.ladder_sigmas = sigmas;
        }
        for (k, b) in rebuilt {
            self.frames[k].blur = b;
        }
        Ok(())
    }

    /// Where LR pixel values of frame `k` are fully explained by the HR grid: 1 where
    /// the pixel's whole footprint on the HR grid (sample position ± PSF radius ±
    /// interpolation reach) lies inside the grid, 0 elsewhere. Pixels near the edge of
    /// the reference's field of view also see scene content outside the HR grid, which
    /// the model cannot represent; the solvers give them no weight.
    pub fn support(&self, k: usize) -> Option<Array2<f32>> {
        let f = self.frames.get(k)?;
        let reach = (self.kernel.radius() + f.blur.as_ref().map_or(0, VaryingBlur::radius)) as f64
            + match self.interpolation {
                Interpolation::Nearest => 0.5,
                Interpolation::Bilinear => 1.0,
                Interpolation::Bicubic => 2.0,
            };
        let (hh, hw) = (self.hr_dim.0 as f64, self.hr_dim.1 as f64);
        // the footprint must fit between pixel centres 0 and n - 1
        let (mx, my) = (
            reach.min(MAX_SUPPORT_MARGIN * hw),
            reach.min(MAX_SUPPORT_MARGIN * hh),
        );
        Some(Array2::from_shape_fn(f.dim, |(y, x)| {
            match f.lr_to_hr.try_apply(x as f64, y as f64) {
                Some((px, py))
                    if (mx..=hw - 1.0 - mx).contains(&px) && (my..=hh - 1.0 - my).contains(&py) =>
                {
                    1.0
                }
                _ => 0.0,
            }
        }))
    }

    fn check_hr(&self, x: ArrayView2<'_, f32>) -> Result<()> {
        if x.dim() != self.hr_dim {
            return Err(Error::SizeMismatch {
                what: "HR image vs operator grid",
                expected: self.hr_dim,
                got: x.dim(),
            });
        }
        Ok(())
    }

    /// `D_k F_k` applied to an already blurred HR image (row-major, HR size), times
    /// the gain.
    fn sample_frame(&self, f: &FrameGeometry, z: &[f32]) -> Image {
        let (hh, hw) = self.hr_dim;
        let mut out = Image::zeros(f.dim);
        out.axis_iter_mut(Axis(0))
            .into_par_iter()
            .enumerate()
            .for_each(|(y, mut row)| {
                for (x, v) in row.iter_mut().enumerate() {
                    *v = match f.lr_to_hr.try_apply(x as f64, y as f64) {
                        Some((px, py)) => {
                            let tx = Taps::new(px, hw, self.interpolation);
                            let ty = Taps::new(py, hh, self.interpolation);
                            gather(z, hw, &tx, &ty)
                        }
                        None => 0.0,
                    };
                }
                if let Some(g) = &f.gain {
                    row.iter_mut().zip(g.row(y)).for_each(|(v, g)| *v *= g);
                }
            });
        out
    }

    /// Adds `(D_k F_k)^T (g_k ⊙ r)` for rows `rows` of frame `f` into `acc`.
    fn scatter_rows(
        &self,
        f: &FrameGeometry,
        r: &ArrayView2<'_, f32>,
        rows: std::ops::Range<usize>,
        acc: &mut [f32],
    ) {
        let (hh, hw) = self.hr_dim;
        for y in rows {
            for (x, &v) in r.row(y).iter().enumerate() {
                let v = match &f.gain {
                    Some(g) => v * g[[y, x]],
                    None => v,
                };
                if v == 0.0 {
                    continue;
                }
                if let Some((px, py)) = f.lr_to_hr.try_apply(x as f64, y as f64) {
                    let tx = Taps::new(px, hw, self.interpolation);
                    let ty = Taps::new(py, hh, self.interpolation);
                    scatter(acc, hw, &tx, &ty, v);
                }
            }
        }
    }

    /// `H_k x` for every frame: the simulated LR frames of the HR image `x`.
    pub fn forward(&self, x: ArrayView2<'_, f32>) -> Result<Vec<Image>> {
        self.check_hr(x)?;
        Ok(self.forward_unchecked(x))
    }

    pub(crate) fn forward_unchecked(&self, x: ArrayView2<'_, f32>) -> Vec<Image> {
        let plain = self.frames.iter().any(|f| f.blur.is_none());
        let z = if plain {
            blur(x, &self.kernel)
        } else {
            Image::zeros((0, 0))
        };
        let zs = row_major(&z);
        let levels: Vec<Image> = if self.ladder.is_empty() {
            Vec::new()
        } else {
            self.ladder.par_iter().map(|k| blur(x, k)).collect()
        };
        let n = self.hr_dim.0 * self.hr_dim.1;
        self.frames
            .par_iter()
            .map(|f| match &f.blur {
                None => self.sample_frame(f, &zs),
                Some(v) => {
                    let mut mixed = vec![0.0f32; n];
                    v.mix(&levels, &mut mixed);
                    if self.kernel.is_identity() {
                        self.sample_frame(f, &mixed)
                    } else {
                        let zk = blur(as_image(self.hr_dim, mixed).view(), &self.kernel);
                        self.sample_frame(f, &row_major(&zk))
                    }
                }
            })
            .collect()
    }

    /// `H_k x` for frame `k` alone.
    pub fn forward_frame(&self, k: usize, x: ArrayView2<'_, f32>) -> Result<Image> {
        self.check_hr(x)?;
        let f = self.frames.get(k).ok_or(Error::InvalidParameter {
            name: "frame index",
            value: k as f64,
            reason: "out of range",
        })?;
        let z = match &f.blur {
            None => blur(x, &self.kernel),
            Some(v) => blur(v.apply(x).view(), &self.kernel),
        };
        Ok(self.sample_frame(f, &row_major(&z)))
    }

    /// `Σ_k H_k^T r_k`: the residuals of all frames projected back onto the HR grid.
    pub fn adjoint(&self, residuals: &[Image]) -> Result<Image> {
        if residuals.len() != self.frames.len() {
            return Err(Error::SizeMismatch {
                what: "number of residual images vs frames",
                expected: (self.frames.len(), 0),
                got: (residuals.len(), 0),
            });
        }
        for (f, r) in self.frames.iter().zip(residuals) {
            if r.dim() != f.dim {
                return Err(Error::SizeMismatch {
                    what: "residual vs frame",
                    expected: f.dim,
                    got: r.dim(),
                });
            }
        }
        Ok(self.adjoint_unchecked(residuals))
    }

    pub(crate) fn adjoint_unchecked(&self, residuals: &[Image]) -> Image {
        let plain: Vec<usize> = (0..self.frames.len())
            .filter(|&k| self.frames[k].blur.is_none())
            .collect();
        let mut out = if plain.is_empty() {
            Image::zeros(self.hr_dim)
        } else {
            blur_adjoint(
                as_image(self.hr_dim, self.scatter_frames(residuals, &plain)).view(),
                &self.kernel,
            )
        };
        if !self.ladder.is_empty() {
            let n = self.hr_dim.0 * self.hr_dim.1;
            let mut accs = vec![vec![0.0f32; n]; self.ladder.len()];
            for (k, f) in self.frames.iter().enumerate() {
                if let Some(v) = &f.blur {
                    let acc = self.scatter_frames(residuals, &[k]);
                    if self.kernel.is_identity() {
                        v.split_add(&acc, &mut accs);
                    } else {
                        let back = blur_adjoint(as_image(self.hr_dim, acc).view(), &self.kernel);
                        v.split_add(&row_major(&back), &mut accs);
                    }
                }
            }
            let back = adjoint_levels(self.hr_dim, &accs, &self.ladder);
            ndarray::Zip::from(&mut out)
                .and(&back)
                .par_for_each(|o, b| *o += b);
        }
        out
    }

    /// `Σ_{k in frames} (D_k F_k)^T (g_k ⊙ r_k)` as a row-major HR buffer. Work items
    /// are (frame, row); contiguous runs of them scatter into one accumulator each, so
    /// at most ~one HR buffer per thread is alive.
    fn scatter_frames(&self, residuals: &[Image], frames: &[usize]) -> Vec<f32> {
        let items: Vec<(usize, usize)> = frames
            .iter()
            .filter_map(|&k| self.frames.get(k).map(|f| (k, f)))
            .flat_map(|(k, f)| (0..f.dim.0).map(move |y| (k, y)))
            .collect();
        let per_thread = items.len().div_ceil(rayon::current_num_threads().max(1)).max(1);
        let n = self.hr_dim.0 * self.hr_dim.1;
        items
            .par_chunks(per_thread)
            .map(|chunk| {
                let mut acc = vec![0.0f32; n];
                for &(k, y) in chunk {
                    if let Some(r) = residuals.get(k) {
                        self.scatter_rows(&self.frames[k], &r.view(), y..y + 1, &mut acc);
                    }
                }
                acc
            })
            .reduce_with(|mut a, b| {
                a.iter_mut().zip(&b).for_each(|(a, b)| *a += b);
                a
            })
            .unwrap_or_else(|| vec![0.0f32; n])
    }

    /// `H_k^T r` for frame `k` alone.
    pub fn adjoint_frame(&self, k: usize, r: ArrayView2<'_, f32>) -> Result<Image> {
        let f = self.frames.get(k).ok_or(Error::InvalidParameter {
            name: "frame index",
            value: k as f64,
            reason: "out of range",
        })?;
        if r.dim() != f.dim {
            return Err(Error::SizeMismatch {
                what: "residual vs frame",
                expected: f.dim,
                got: r.dim(),
            });
        }
        let mut acc = vec![0.0f32; self.hr_dim.0 * self.hr_dim.1];
        self.scatter_rows(f, &r, 0..f.dim.0, &mut acc);
        let back = blur_adjoint(as_image(self.hr_dim, acc).view(), &self.kernel);
        Ok(match &f.blur {
            None => back,
            Some(v) => v.adjoint(back.view()),
        })
    }
}
