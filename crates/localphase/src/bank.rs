//! Filter banks: a set of Gabor filters applied to one image, sharing work.
//!
//! Two convolution paths, both giving the convolution `s(x) = sum_u i(x - u) g(u)` with
//! the sampled kernel of [`GaborParams::kernel`], and both extending the image by
//! **reflection about the edge pixel centres** (`-1 -> 1`, `w -> w - 2`, the
//! `Border::Reflect` of `imaging::warp`; repeated when a kernel is wider than the image):
//!
//! * **separable** ([`ConvolutionPath::Separable`]) for filters whose envelope is aligned
//!   with the image axes and whose frequency lies on an axis (`(wx, 0)`, `(0, wy)`; also
//!   any frequency without DC removal): a row pass and a column pass of 1-D kernels. Row
//!   passes are shared between filters with identical row kernels: the Gaussian row pass
//!   of all `(0, wy)` filters of one width is computed once. Cost per pixel and filter
//!   about `12 R + 4` FLOPs (`R` the radius, e.g. 148 at `sigma = 4`).
//! * **FFT** ([`ConvolutionPath::Fft`]) for everything else: one forward transform of
//!   the reflect-padded image per call, then one product and one inverse per filter.
//!   The image (minus its mean, for single-precision accuracy; the mean's response is
//!   added back) is padded by at least the largest kernel radius on every side, to a
//!   size whose prime factors are 2, 3 and 5, so the circular convolution equals the
//!   linear one over the image: no wrap-around. Cost: `5 N log2 N` FLOPs per 2-D
//!   transform of `N` padded pixels, 6 per pixel for a product. Kernel spectra are
//!   cached for the last four image sizes, so repeated calls on equal-sized images
//!   (iterative registration) pay only the transforms.
//!
//! [`PathChoice::Auto`] (default) takes the separable path when a filter allows it and
//! its radius is at most [`BankOptions::max_separable_radius`], else FFT.
//!
//! ```
//! use localphase::bank::{BankOptions, GaborBank};
//! use localphase::gabor::GaborParams;
//!
//! let img = ndarray::Array2::from_shape_fn((64, 64), |(y, x)| (0.6 * x as f32).cos() * 50.0 + (0.3 * y as f32).sin() * 20.0 + 128.0);
//! let bank = GaborBank::new(&[GaborParams::along_x(0.6, 4.0), GaborParams::along_y(0.6, 4.0)], BankOptions::default())?;
//! let out = bank.filter(img.view())?;
//! assert_eq!(out.len(), 2);
//! // the x filter sees the 0.6 rad/px component with amplitude about 50 / 2
//! assert!((out[0][[32, 32]].norm() - 25.0).abs() < 1.0);
//! # Ok::<(), localphase::Error>(())
//! ```

use std::sync::{Arc, Mutex};

use ndarray::{Array2, ArrayView2};
use num_complex::Complex32;
use rayon::prelude::*;

use crate::error::{Error, Result, positive, same_dim, validate_image};
use crate::fftconv::{FftEngine, FftGeometry};
use crate::gabor::{DcRemoval, FilterKind, GaborParams, radius_of};
use crate::separable::{Planes, SymKernel, col_pass_into, row_pass};

/// The convolution path a filter of the bank runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConvolutionPath {
    /// Spatial, as a row pass and a column pass of 1-D kernels.
    Separable,
    /// Product with the kernel spectrum after one shared forward FFT.
    Fft,
}

/// How a bank picks the path of each filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PathChoice {
    /// Separable when the filter allows it and its radius is at most
    /// [`BankOptions::max_separable_radius`], else FFT (default).
    #[default]
    Auto,
    /// Separable whenever the filter allows it, else FFT.
    Separable,
    /// FFT for every filter.
    Fft,
}

/// Options of a [`GaborBank`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BankOptions {
    /// Kernel half-extent in envelope standard deviations (dimensionless, `> 0`):
    /// a filter of width `sigma` covers offsets up to `ceil(truncate * sigma)` pixels.
    /// Default 3 (the envelope's mass outside is 0.3 %).
    pub truncate: f64,
    /// Path selection. Default [`PathChoice::Auto`].
    pub path: PathChoice,
    /// Largest kernel radius (pixels) that [`PathChoice::Auto`] runs separable. Default 14:
    /// measured for 8 filters on 512 x 512 (CPU time per call on the 2-core development
    /// machine), the separable path costs 15.3 ms at radius 12 (`sigma = 4`) against 16.7 ms
    /// for FFT, and 20.7 ms against 18.0 ms at radius 18 (`sigma = 6`).
    pub max_separable_radius: usize,
}

impl Default for BankOptions {
    fn default() -> Self {
        Self {
            truncate: 3.0,
            path: PathChoice::Auto,
            max_separable_radius: 14,
        }
    }
}

/// FLOPs one call of [`GaborBank::filter`] spends in each path (see the module docs for
/// the counting rules).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FlopCount {
    /// FLOPs of the separable passes.
    pub separable: f64,
    /// FLOPs of the forward transform, products and inverse transforms.
    pub fft: f64,
}

impl FlopCount {
    /// Both paths together.
    pub fn total(&self) -> f64 {
        self.separable + self.fft
    }
}

/// Image sizes whose kernel spectra a bank keeps (least recently used dropped first):
/// enough for a coarse-to-fine pyramid of a few levels without rebuilding.
const FFT_CACHE_SIZES: usize = 4;

/// The FFT engine, the image spectrum and the subtracted image mean of one call.
type PreparedFft = (Arc<FftEngine>, Vec<Complex32>, f32);

#[derive(Debug, Clone)]
enum Plan {
    /// Index into the bank's shared row kernels, and the column kernel.
    Separable { row: usize, col: SymKernel },
    /// Index into the FFT kernels, and the kernel's sum (response to a constant).
    Fft { idx: usize, sum: Complex32 },
}

/// A bank of 2-D Gabor filters applied to one image at a time (see the module docs).
/// `Send + Sync`: one bank can serve several threads.
pub struct GaborBank {
    params: Vec<GaborParams>,
    options: BankOptions,
    plans: Vec<Plan>,
    radii: Vec<(usize, usize)>,
    row_kernels: Vec<SymKernel>,
    fft_kernels: Vec<Array2<Complex32>>,
    fft_radius: (usize, usize),
    fft_cache: Mutex<Vec<Arc<FftEngine>>>,
}

impl std::fmt::Debug for GaborBank {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GaborBank")
            .field("params", &self.params)
            .field("options", &self.options)
            .field("paths", &self.paths())
            .finish()
    }
}

/// The 1-D row and column factors of a filter, when it is separable.
fn separable_factors(p: &GaborParams, truncate: f64) -> Option<(SymKernel, SymKernel)> {
    let (sx, sy) = p.axis_aligned_sigmas()?;
    let (rx, ry) = (radius_of(truncate * sx), radius_of(truncate * sy));
    let zero_mean = p.dc == DcRemoval::Envelope;
    let complex = p.kind == FilterKind::Complex;
    if p.omega_y == 0.0 {
        Some((
            SymKernel::gabor(p.omega_x, sx, rx, zero_mean, complex),
            SymKernel::gabor(0.0, sy, ry, false, false),
        ))
    } else if p.omega_x == 0.0 {
        Some((
            SymKernel::gabor(0.0, sx, rx, false, false),
            SymKernel::gabor(p.omega_y, sy, ry, zero_mean, complex),
        ))
    } else if !zero_mean && complex {
        Some((
            SymKernel::gabor(p.omega_x, sx, rx, false, true),
            SymKernel::gabor(p.omega_y, sy, ry, false, true),
        ))
    } else {
        None
    }
}

/// FLOPs per pixel of one separable 1-D pass with kernel `k` on a real or complex input.
fn pass_flops(k: &SymKernel, complex_input: bool) -> f64 {
    let r = k.radius() as f64;
    match (k.is_real(), complex_input) {
        (true, false) => 3.0 * r + 1.0,
        (false, true) => 12.0 * r + 4.0,
        _ => 6.0 * r + 2.0,
    }
}

impl GaborBank {
    /// Builds a bank. Errors: an empty parameter list, invalid filter parameters
    /// (`sigma <= 0`, frequency above Nyquist, ...) or `truncate <= 0`.
    pub fn new(params: &[GaborParams], options: BankOptions) -> Result<Self> {
        if params.is_empty() {
            return Err(Error::Empty {
                what: "filter parameter list",
            });
        }
        positive("truncate", options.truncate)?;
        let mut plans = Vec::with_capacity(params.len());
        let mut radii = Vec::with_capacity(params.len());
        let mut row_kernels: Vec<SymKernel> = Vec::new();
        let mut fft_kernels = Vec::new();
        let mut fft_radius = (0, 0);
        for p in params {
            let r = p.radii(options.truncate)?;
            radii.push(r);
            let factors = match options.path {
                PathChoice::Fft => None,
                PathChoice::Separable => separable_factors(p, options.truncate),
                PathChoice::Auto => separable_factors(p, options.truncate)
                    .filter(|_| r.0.max(r.1) <= options.max_separable_radius),
            };
            match factors {
                Some((row, col)) => {
                    let idx = match row_kernels.iter().position(|k| *k == row) {
                        Some(i) => i,
                        None => {
                            row_kernels.push(row);
                            row_kernels.len() - 1
                        }
                    };
                    plans.push(Plan::Separable { row: idx, col });
                }
                None => {
                    let k = p.kernel(options.truncate)?;
                    let sum = k.iter().sum();
                    fft_radius = (fft_radius.0.max(r.0), fft_radius.1.max(r.1));
                    plans.push(Plan::Fft {
                        idx: fft_kernels.len(),
                        sum,
                    });
                    fft_kernels.push(k);
                }
            }
        }
        Ok(Self {
            params: params.to_vec(),
            options,
            plans,
            radii,
            row_kernels,
            fft_kernels,
            fft_radius,
            fft_cache: Mutex::new(Vec::new()),
        })
    }

    /// Number of filters.
    pub fn len(&self) -> usize {
        self.params.len()
    }

    /// Whether the bank has no filters (never true for a constructed bank).
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// The filters' parameters, in output order.
    pub fn params(&self) -> &[GaborParams] {
        &self.params
    }

    /// The options the bank was built with.
    pub fn options(&self) -> &BankOptions {
        &self.options
    }

    /// The path of each filter, in output order.
    pub fn paths(&self) -> Vec<ConvolutionPath> {
        self.plans
            .iter()
            .map(|p| match p {
                Plan::Separable { .. } => ConvolutionPath::Separable,
                Plan::Fft { .. } => ConvolutionPath::Fft,
            })
            .collect()
    }

    /// Kernel radii `(rx, ry)` (pixels) of each filter: its response at a pixel depends
    /// on the image within that distance; closer to the border it depends on the
    /// reflected extension. The region at least the radius away from every edge is the
    /// filter's *valid region*.
    pub fn radii(&self) -> &[(usize, usize)] {
        &self.radii
    }

    /// FLOPs one call on an image of `dim = (rows, cols)` needs, per path.
    pub fn flop_count(&self, dim: (usize, usize)) -> FlopCount {
        let px = (dim.0 * dim.1) as f64;
        let mut count = FlopCount::default();
        let mut rows_used = vec![false; self.row_kernels.len()];
        let mut n_fft = 0usize;
        for plan in &self.plans {
            match plan {
                Plan::Separable { row, col } => {
                    if let Some(k) = self.row_kernels.get(*row) {
                        rows_used[*row] = true;
                        count.separable += px * pass_flops(col, !k.is_real());
                    }
                }
                Plan::Fft { .. } => n_fft += 1,
            }
        }
        for (k, used) in self.row_kernels.iter().zip(rows_used) {
            if used {
                count.separable += px * pass_flops(k, false);
            }
        }
        if n_fft > 0 {
            let g = FftGeometry::new(dim.0, dim.1, self.fft_radius.0, self.fft_radius.1);
            let padded = (g.ph * g.pw) as f64;
            let inverse =
                5.0 * padded * (g.ph as f64).log2() + 5.0 * (g.h * g.pw) as f64 * (g.pw as f64).log2();
            count.fft = g.transform_flops() + n_fft as f64 * (6.0 * padded + inverse);
        }
        count
    }

    /// Filters `img` with every filter of the bank; one complex response per filter,
    /// same shape as `img` (even filters: real responses, zero imaginary parts).
    /// Errors: empty or non-finite image.
    pub fn filter(&self, img: ArrayView2<'_, f32>) -> Result<Vec<Array2<Complex32>>> {
        let mut out: Vec<Array2<Complex32>> = (0..self.len()).map(|_| Array2::zeros(img.dim())).collect();
        self.filter_into(img, &mut out)?;
        Ok(out)
    }

    /// As [`GaborBank::filter`], writing into caller-provided buffers (one per filter,
    /// each of the image's shape) so iterative callers need not allocate them again.
    /// Errors: empty or non-finite image, wrong number or shape of buffers.
    pub fn filter_into(&self, img: ArrayView2<'_, f32>, out: &mut [Array2<Complex32>]) -> Result<()> {
        self.filter_rows_into(img, 1, out)
    }

    /// As [`GaborBank::filter_into`], for callers that sample the responses on a grid:
    /// only the image rows that are multiples of `row_step` are produced, row `i` of
    /// each buffer holding image row `i * row_step`, so the buffers have
    /// `ceil(rows / row_step)` rows and the image's width. Separable filters then run
    /// their column pass on those rows only (a step of 2 saves about a quarter of the
    /// work). Errors: as [`GaborBank::filter_into`], and `row_step == 0`.
    pub fn filter_rows_into(
        &self,
        img: ArrayView2<'_, f32>,
        row_step: usize,
        out: &mut [Array2<Complex32>],
    ) -> Result<()> {
        if row_step == 0 {
            return Err(Error::InvalidParameter {
                name: "row_step",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        validate_image(img, "image")?;
        if out.len() != self.len() {
            return Err(Error::SizeMismatch {
                what: "number of output buffers",
                expected: (self.len(), 1),
                got: (out.len(), 1),
            });
        }
        let out_dim = (img.dim().0.div_ceil(row_step), img.dim().1);
        for o in out.iter() {
            same_dim("output buffer", out_dim, o.dim())?;
        }
        // stage 1: shared row passes and the one forward transform, concurrently
        let mut used = vec![false; self.row_kernels.len()];
        for plan in &self.plans {
            if let Plan::Separable { row, .. } = plan {
                used[*row] = true;
            }
        }
        let need_fft = !self.fft_kernels.is_empty();
        let (rows, fft): (Vec<Option<Planes>>, Option<PreparedFft>) = rayon::join(
            || {
                self.row_kernels
                    .par_iter()
                    .zip(used.par_iter())
                    .map(|(k, &u)| u.then(|| row_pass(img, k)))
                    .collect()
            },
            || {
                need_fft.then(|| {
                    let engine = self.engine(img.dim());
                    let mean = img.mean().unwrap_or(0.0);
                    let spectrum = engine.image_spectrum(img, mean);
                    (engine, spectrum, mean)
                })
            },
        );
        // stage 2: one column pass or one product + inverse per filter
        out.par_iter_mut()
            .zip(self.plans.par_iter().zip(self.params.par_iter()))
            .for_each(|(o, (plan, p))| {
                let keep_im = p.kind == FilterKind::Complex;
                match plan {
                    Plan::Separable { row, col } => {
                        if let Some(Some(planes)) = rows.get(*row) {
                            col_pass_into(planes, col, keep_im, o, row_step);
                        }
                    }
                    Plan::Fft { idx, sum } => {
                        if let Some((engine, spectrum, mean)) = &fft {
                            engine.apply_into(spectrum, *idx, sum * *mean, keep_im, o, row_step);
                        }
                    }
                }
            });
        Ok(())
    }

    /// The FFT engine for images of `dim`, from the cache (most recently used last) or
    /// built and cached.
    fn engine(&self, dim: (usize, usize)) -> Arc<FftEngine> {
        let mut cache = match self.fft_cache.lock() {
            Ok(guard) => guard,
            // a panic elsewhere while holding the lock leaves a still-valid cache
            Err(poisoned) => poisoned.into_inner(),
        };
        if let Some(pos) = cache.iter().position(|e| (e.geo.h, e.geo.w) == dim) {
            let e = cache.remove(pos);
            cache.push(e.clone());
            return e;
        }
        let geo = FftGeometry::new(dim.0, dim.1, self.fft_radius.0, self.fft_radius.1);
        let kernels: Vec<&Array2<Complex32>> = self.fft_kernels.iter().collect();
        let engine = Arc::new(FftEngine::new(geo, &kernels));
        if cache.len() >= FFT_CACHE_SIZES {
            cache.remove(0);
        }
        cache.push(engine.clone());
        engine
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gabor::GaborParams;

    /// A textured test image with content at many frequencies and orientations.
    fn texture(h: usize, w: usize) -> Array2<f32> {
        Array2::from_shape_fn((h, w), |(y, x)| {
            let (x, y) = (x as f32, y as f32);
            128.0
                + 40.0 * (0.37 * x + 0.11 * y).sin()
                + 30.0 * (0.9 * y - 0.4 * x).cos()
                + 20.0 * ((x * 0.05).sin() * (y * 0.07).cos() * 9.0).sin()
                + if (x as usize / 7 + y as usize / 5).is_multiple_of(2) {
                    15.0
                } else {
                    -15.0
                }
        })
    }

    /// Direct 2-D convolution with the sampled kernel, reflect border: the ground truth.
    fn direct(img: &Array2<f32>, k: &Array2<Complex32>) -> Array2<Complex32> {
        let (h, w) = img.dim();
        let (kh, kw) = k.dim();
        let (ry, rx) = ((kh / 2) as isize, (kw / 2) as isize);
        Array2::from_shape_fn((h, w), |(y, x)| {
            let mut s = Complex32::new(0.0, 0.0);
            for ((iy, ix), v) in k.indexed_iter() {
                let yy = crate::border::reflect_index(y as isize - (iy as isize - ry), h);
                let xx = crate::border::reflect_index(x as isize - (ix as isize - rx), w);
                s += v * img[[yy, xx]];
            }
            s
        })
    }

    fn max_rel_err(a: &Array2<Complex32>, b: &Array2<Complex32>) -> f32 {
        let scale = b.iter().map(|z| z.norm()).fold(0.0f32, f32::max);
        a.iter()
            .zip(b.iter())
            .map(|(x, y)| (x - y).norm())
            .fold(0.0f32, f32::max)
            / scale
    }

    #[test]
    fn separable_and_fft_paths_agree_with_direct_convolution() {
        let img = texture(70, 90);
        let params = [
            GaborParams::along_x(0.5, 3.0),
            GaborParams::along_y(1.2, 2.5),
            GaborParams::along_x(2.0, 2.0).even(),
            GaborParams {
                sigma_x: 2.0,
                sigma_y: 3.5,
                ..GaborParams::along_y(0.7, 1.0)
            },
            GaborParams {
                omega_x: 0.4,
                omega_y: -0.6,
                dc: DcRemoval::None,
                ..GaborParams::default()
            },
        ];
        let sep = GaborBank::new(
            &params,
            BankOptions {
                path: PathChoice::Separable,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(sep.paths().iter().all(|&p| p == ConvolutionPath::Separable));
        let fft = GaborBank::new(
            &params,
            BankOptions {
                path: PathChoice::Fft,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(fft.paths().iter().all(|&p| p == ConvolutionPath::Fft));
        let (a, b) = (sep.filter(img.view()).unwrap(), fft.filter(img.view()).unwrap());
        for (i, p) in params.iter().enumerate() {
            let truth = direct(&img, &p.kernel(3.0).unwrap());
            let (es, ef) = (max_rel_err(&a[i], &truth), max_rel_err(&b[i], &truth));
            assert!(es < 1e-4 && ef < 1e-4, "filter {i}: separable {es}, fft {ef}");
            assert!(max_rel_err(&a[i], &b[i]) < 1e-3);
        }
    }

    #[test]
    fn strided_rows_equal_the_full_responses_on_those_rows() {
        let img = texture(37, 29);
        let params = [
            GaborParams::along_x(0.9, 3.0),
            GaborParams::along_y(1.1, 3.0),
            GaborParams::oriented(0.8, 0.6, 3.0, 2.0),
        ];
        let bank = GaborBank::new(&params, BankOptions::default()).unwrap();
        let full = bank.filter(img.view()).unwrap();
        for step in [1, 2, 3] {
            let rows = 37usize.div_ceil(step);
            let mut out: Vec<Array2<Complex32>> = (0..3).map(|_| Array2::zeros((rows, 29))).collect();
            bank.filter_rows_into(img.view(), step, &mut out).unwrap();
            for (o, f) in out.iter().zip(&full) {
                for i in 0..rows {
                    for x in 0..29 {
                        assert!(
                            (o[[i, x]] - f[[i * step, x]]).norm() < 1e-4,
                            "step {step} row {i}"
                        );
                    }
                }
            }
        }
        let mut wrong: Vec<Array2<Complex32>> = (0..3).map(|_| Array2::zeros((37, 29))).collect();
        assert!(bank.filter_rows_into(img.view(), 2, &mut wrong).is_err());
        assert!(bank.filter_rows_into(img.view(), 0, &mut wrong).is_err());
    }

    #[test]
    fn oriented_filters_run_on_fft_and_match_direct() {
        let img = texture(40, 33);
        let params = [
            GaborParams::oriented(0.8, 0.6, 3.0, 2.0),
            GaborParams::oriented(1.5, 2.0, 2.0, 2.0).even(),
        ];
        let bank = GaborBank::new(&params, BankOptions::default()).unwrap();
        assert_eq!(bank.paths()[0], ConvolutionPath::Fft);
        let out = bank.filter(img.view()).unwrap();
        for (i, p) in params.iter().enumerate() {
            let truth = direct(&img, &p.kernel(3.0).unwrap());
            assert!(max_rel_err(&out[i], &truth) < 1e-4);
        }
        // repeated call on the same size uses the cached spectra and gives the same
        let again = bank.filter(img.view()).unwrap();
        assert_eq!(out, again);
        // a kernel larger than the image: repeated reflection
        let tiny = texture(5, 4);
        let big = GaborBank::new(
            &[GaborParams::oriented(0.8, 0.3, 3.0, 3.0)],
            BankOptions::default(),
        )
        .unwrap();
        let r = big.filter(tiny.view()).unwrap();
        let truth = direct(&tiny, &big.params()[0].kernel(3.0).unwrap());
        assert!(max_rel_err(&r[0], &truth) < 1e-4);
    }

    #[test]
    fn auto_picks_separable_for_axis_filters_within_the_radius_limit() {
        let params = [
            GaborParams::along_x(0.5, 4.0),
            GaborParams::along_y(0.5, 4.0),
            GaborParams::along_x(0.5, 20.0),
        ];
        let bank = GaborBank::new(&params, BankOptions::default()).unwrap();
        assert_eq!(
            bank.paths(),
            vec![
                ConvolutionPath::Separable,
                ConvolutionPath::Separable,
                ConvolutionPath::Fft
            ]
        );
        assert_eq!(bank.radii()[0], (12, 12));
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        assert!(matches!(
            GaborBank::new(&[], BankOptions::default()),
            Err(Error::Empty { .. })
        ));
        assert!(matches!(
            GaborBank::new(&[GaborParams::along_x(4.0, 2.0)], BankOptions::default()),
            Err(Error::AboveNyquist { .. })
        ));
        assert!(GaborBank::new(&[GaborParams::along_x(1.0, 0.0)], BankOptions::default()).is_err());
        let bank = GaborBank::new(&[GaborParams::along_x(1.0, 2.0)], BankOptions::default()).unwrap();
        assert!(matches!(
            bank.filter(Array2::<f32>::zeros((0, 5)).view()),
            Err(Error::Empty { .. })
        ));
        let mut img = Array2::<f32>::zeros((8, 8));
        img[[3, 4]] = f32::NAN;
        assert!(matches!(
            bank.filter(img.view()),
            Err(Error::NonFinite { index: [3, 4], .. })
        ));
        img[[3, 4]] = f32::INFINITY;
        assert!(bank.filter(img.view()).is_err());
        let mut wrong = vec![Array2::zeros((8, 7))];
        assert!(matches!(
            bank.filter_into(Array2::zeros((8, 8)).view(), &mut wrong),
            Err(Error::SizeMismatch { .. })
        ));
        assert!(bank.filter_into(Array2::zeros((8, 8)).view(), &mut []).is_err());
    }
}
