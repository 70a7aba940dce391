//! The error JPEG compression added to frames, estimated from the decoded pixels and
//! the file's quantisation table ([`imaging::jpeg`]).
//!
//! # Why
//!
//! The regularisation of [`crate::map`] scales with the noise level. Frames decoded
//! from JPEG differ from the scene by the compression error as well as the sensor
//! noise, independently per frame (each frame's blocks fall on other scene points), so
//! for the reconstruction the compression error is noise. The high-pass estimator of
//! [`crate::noise`] cannot see it: the quantiser sets most high-frequency coefficients
//! to zero, noise included, so it reads decoded JPEG frames as nearly clean (about a
//! quarter of the frames' error at quality 75, 0.7 of it at quality 90: "Measured"
//! below) and the reconstruction fits the block artefacts.
//!
//! # Model
//!
//! Each 8 x 8 block of the decoded frame (aligned with the frame's origin, as JPEG
//! blocks are) is transformed by the orthonormal DCT-II; coefficient `(v, u)` of step
//! `q` is *kept* when its magnitude is at least `q / 2` (the decoder reconstructs a
//! non-zero multiple of `q`) and *zeroed* otherwise. With `p` the kept fraction over
//! all blocks, the error variance of that coefficient, measured against the scene, is
//!
//! ```text
//! e(v, u) = p (q² / 12 + σ_w²) + (1 - p) z
//! ```
//!
//! kept coefficients carry the uniform rounding error `q² / 12` on top of the noise
//! `σ_w²` that survived; zeroed ones lost their whole content `c`, `|c| < q / 2`,
//! whose mean square `z` follows from a Laplacian fit of the coefficient: its rate
//! `λ = -2 ln p / q` reproduces the kept fraction (`P(|c| >= q/2) = exp(-λ q / 2)`),
//! and `z = E[c² | |c| < q/2]` under it. Where no block kept the coefficient (`p = 0`)
//! the data say nothing of `λ`; what was lost there is taken to be the white noise,
//! `z = σ_w²`. Every `z` is capped at `q² / 12`. The orthonormal DCT keeps energy, so the
//! per-pixel error variance is the mean of `e` over the 64 coefficients.
//!
//! # The noise before compression
//!
//! `σ_w` is the noise that survived. The high-pass estimate of [`crate::noise`] is a
//! lower bound of it: it looks at the finest frequencies, which the quantiser zeroes.
//! The kept fractions say more: a coefficient of step `q` that a fraction `p` of the
//! blocks keep has, if Gaussian of spread `s`, `P(|c| >= q / 2) = p`, so
//! `s = q / (2 Φ⁻¹(1 - p / 2))` — the noise's spread plus the scene's at that
//! frequency. [`surviving_noise_sigma`] takes a low quantile of `s` over the
//! coefficients whose kept fraction is informative, and `σ_w` is the larger of the
//! two estimates ([`crate::noise::NoiseEstimate::white_sigma`]). On the photograph
//! bursts below it brings the noise estimate from 0.67–0.75 of the frames' error to
//! above it at sensor noise σ 4, quality 90 (the high-pass figure saw 2.0–2.6 grey
//! levels of noise 4).
//!
//! # Steps found in the pixels
//!
//! Frames that were JPEG-compressed and then stored without loss (a PNG made from a
//! JPEG, a simulator's compressed frames) carry no table, but their coefficients
//! still lie on the lattices of the steps: [`detect_quantization`] finds the steps of
//! the coefficients enough blocks keep, and [`DetectedSteps::table`] completes the
//! others from the standard table's shape. [`crate::noise`] does this by default when
//! no table is given; on frames that were never compressed it finds nothing, and the
//! estimate is the high-pass one, unchanged.
//!
//! # Measured
//!
//! `xtask/studies/psf_photos.py --jpeg Q [--as-png] --policies auto` (120 bursts of
//! five photograph crops at x2 and x3, blur none to σ 2 HR px or area averaging, noise
//! σ 1 and 4, OpenCV's simulator and encoder; the CLI with the true transforms and its
//! default `--psf auto`). Three builds: none of this module (`--bin` of an earlier
//! build); the error model with `σ_w` the high-pass estimate; and `σ_w` as now, the
//! larger of it and [`surviving_noise_sigma`], which also lifts the blind PSF's
//! spectrum floor ([`crate::blind_psf`]).
//!
//! | frames | noise estimate / frames' error, geometric mean (range) | `eps_re` / bicubic, geometric mean (worst, bursts above bicubic) |
//! |---|---|---|
//! | JPEG files, quality 75 | 0.268 (0.063–2.08) → 1.067 (0.70–2.08) → 1.437 (1.14–2.14) | 1.058 (3.04, 74) → 0.853 (1.56, 17) → 0.827 (1.57, 12) |
//! | JPEG files, quality 90 | 0.717 (0.23–4.86) → 1.136 (0.67–4.86) → 1.370 (0.86–4.86) | 0.826 (1.76, 26) → 0.777 (1.38, 17) → 0.744 (1.26, 4) |
//! | JPEG files, quality 95 | 1.168 (0.34–8.40) → 1.417 (0.77–8.40) → 1.541 (1.01–8.40) | 0.734 (1.46, 6) → 0.704 (1.46, 3) → 0.695 (1.46, 3) |
//! | quality 75, stored as PNG (steps found in the pixels) | — | 1.058 (3.04, 74) → 0.853 (1.56, 17) → 0.827 (1.57, 12) |
//! | quality 90, stored as PNG | 0.718 → — → 1.365 | 0.826 (1.76, 27) → 0.777 (1.38, 17) → 0.744 (1.26, 4) |
//! | PNG, never compressed | unchanged | 0.668 (1.23, 3): the same, every burst, in all three |
//!
//! (The largest ratios of the estimate, 2–8.4, are sharp bursts whose fine texture
//! the high-pass estimate itself reads as noise, in all three. The estimate now errs
//! high: the noise before compression is bounded from above, and where the scene
//! outweighs the noise in every coefficient the quantiser kept the bound is loose;
//! the reconstruction still gains, as block artefacts are not white and take more
//! regularisation than white noise of the same RMS. A draft that took the lower
//! quartile of the per-coefficient spreads instead of their minimum, and the full
//! estimate in the blind PSF's tile test, gave 0.827, 0.735 and 0.697 with estimates
//! 1.57, 1.49 and 1.64 times the error; the minimum is the bound the inequality
//! gives, and reconstructs the forward-model bursts of `srrecon/tests/map.rs` better
//! on three of four.)
//!
//! Colour JPEG files are encoded as YCbCr; the luma of the decoded RGB
//! ([`imaging::io::load_grey`], BT.601 weights) is the file's Y channel up to rounding,
//! so the luminance table applies to it. (Reconstructing every RGB channel, the CLI's
//! `--channels all`, each channel also carries the coarser chroma quantisation, which
//! the luminance table understates.) Frames cropped or shifted after decoding no
//! longer have their blocks at the origin; the estimate is then meaningless.

use imaging::Image;
use imaging::jpeg::{ANNEX_K_LUMA, BLOCK, QuantTable};
use rayon::prelude::*;

/// Coefficients per block.
const COEFFS: usize = BLOCK * BLOCK;
/// JPEG subtracts this from 8-bit samples before the DCT.
const LEVEL_SHIFT: f64 = 128.0;
/// Smallest step [`detect_quantization`] tries: a step of 1 is what any whole-number
/// image fits.
const MIN_STEP: u16 = 2;
/// Clipping levels of 8-bit data, grey levels.
const CLIP_LOW: f32 = 0.0;
const CLIP_HIGH: f32 = 255.0;
/// Share of a found step's multiples that must share a factor for the step to be
/// taken as that factor times larger (see [`lattice_step`]).
const DIVISOR_SHARE: f64 = 0.9;
/// Largest step of an 8-bit table.
const MAX_STEP: u16 = 255;

/// The orthonormal 8-point DCT-II matrix: row `k`, column `n`.
fn dct_matrix() -> [[f64; BLOCK]; BLOCK] {
    let mut c = [[0.0; BLOCK]; BLOCK];
    let n = BLOCK as f64;
    for (k, row) in c.iter_mut().enumerate() {
        let norm = if k == 0 {
            (1.0 / n).sqrt()
        } else {
            (2.0 / n).sqrt()
        };
        for (i, v) in row.iter_mut().enumerate() {
            *v = norm * (std::f64::consts::PI * (2 * i + 1) as f64 * k as f64 / (2.0 * n)).cos();
        }
    }
    c
}

/// The 64 orthonormal DCT-II coefficients (row-major, `v * 8 + u`) of the block at
/// block row `by`, column `bx`, DC without JPEG's level shift of 128, and whether a
/// pixel of the block lies at a clipping level of 8-bit data (0 or 255).
fn block_coefficients(
    frame: &Image,
    by: usize,
    bx: usize,
    c: &[[f64; BLOCK]; BLOCK],
) -> ([f64; COEFFS], bool) {
    let (y0, x0) = (by * BLOCK, bx * BLOCK);
    let block = frame.slice(ndarray::s![y0..y0 + BLOCK, x0..x0 + BLOCK]);
    let clipped = block.iter().any(|&v| v <= CLIP_LOW || v >= CLIP_HIGH);
    // tmp = C B: the block's columns transformed
    let mut tmp = [[0.0f64; BLOCK]; BLOCK];
    for (k, row) in tmp.iter_mut().enumerate() {
        for (x, t) in row.iter_mut().enumerate() {
            *t = (0..BLOCK).map(|y| c[k][y] * f64::from(block[[y, x]])).sum();
        }
    }
    let mut out = [0.0f64; COEFFS];
    for v in 0..BLOCK {
        for u in 0..BLOCK {
            out[v * BLOCK + u] = (0..BLOCK).map(|x| tmp[v][x] * c[u][x]).sum();
        }
    }
    out[0] -= LEVEL_SHIFT * BLOCK as f64;
    (out, clipped)
}

/// Every `stride`-th whole block (row-major within each frame) of every frame,
/// transformed; `f` sees each block's coefficients and whether it is clipped.
fn for_each_block<T: Send>(
    frames: &[&Image],
    stride: usize,
    init: impl Fn() -> T + Sync + Send,
    f: impl Fn(&mut T, &[f64; COEFFS], bool) + Sync + Send,
    merge: impl Fn(T, T) -> T + Sync + Send,
) -> T {
    let c = dct_matrix();
    frames
        .par_iter()
        .map(|frame| {
            let mut acc = init();
            let (h, w) = frame.dim();
            let columns = w / BLOCK;
            for index in (0..(h / BLOCK) * columns).step_by(stride.max(1)) {
                let (coeffs, clipped) = block_coefficients(frame, index / columns, index % columns, &c);
                f(&mut acc, &coeffs, clipped);
            }
            acc
        })
        .reduce(&init, &merge)
}

/// `E[c² | |c| < a]` for a Laplacian of rate `lambda` (`> 0`).
fn truncated_laplacian_mean_square(lambda: f64, a: f64) -> f64 {
    let t = lambda * a;
    // for small λa the density is flat over (-a, a): the uniform's a² / 3
    if t < 1e-6 {
        return a * a / 3.0;
    }
    let tail = (-t).exp();
    let integral = 2.0 / (lambda * lambda) - tail * (a * a + 2.0 * a / lambda + 2.0 / (lambda * lambda));
    integral / (1.0 - tail)
}

/// How many blocks of a burst keep each coefficient under a quantisation table (its
/// magnitude at least half the step): what [`jpeg_error_sigma`] and
/// [`surviving_noise_sigma`] are computed from, counted once for both.
#[derive(Debug, Clone, PartialEq)]
pub struct KeptFractions {
    kept: [u64; COEFFS],
    blocks: u64,
    steps: [u16; COEFFS],
}

impl KeptFractions {
    /// Counts over every whole 8 x 8 block of `frames` (from each frame's origin);
    /// `None` without one.
    pub fn count(frames: &[&Image], table: &QuantTable) -> Option<Self> {
        let steps = *table.steps();
        let (kept, blocks) = for_each_block(
            frames,
            1,
            || ([0u64; COEFFS], 0u64),
            |(kept, n), coeffs, _| {
                for ((k, &c), q) in kept.iter_mut().zip(coeffs).zip(&steps) {
                    if c.abs() >= 0.5 * f64::from(*q) {
                        *k += 1;
                    }
                }
                *n += 1;
            },
            |(mut a, n), (b, m)| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                (a, n + m)
            },
        );
        (blocks > 0).then_some(Self { kept, blocks, steps })
    }

    /// The error model of the module docs, given the noise before compression
    /// (see [`jpeg_error_sigma`]); `None` unless `white_sigma` is finite and `>= 0`.
    pub fn error_sigma(&self, white_sigma: f64) -> Option<f64> {
        if !(white_sigma.is_finite() && white_sigma >= 0.0) {
            return None;
        }
        let white = white_sigma * white_sigma;
        let total: f64 = self
            .kept
            .iter()
            .zip(&self.steps)
            .map(|(&k, &q)| {
                let q = f64::from(q);
                let rounding = q * q / 12.0;
                let p = k as f64 / self.blocks as f64;
                let lost = if k == 0 {
                    white
                } else if k < self.blocks {
                    truncated_laplacian_mean_square(-2.0 * p.ln() / q, 0.5 * q)
                } else {
                    0.0
                };
                p * (rounding + white) + (1.0 - p) * lost.min(rounding)
            })
            .sum();
        Some((total / COEFFS as f64).sqrt())
    }

    /// The bound of [`surviving_noise_sigma`].
    pub fn surviving_noise_sigma(&self) -> Option<f64> {
        let n = self.blocks as f64;
        let bounds: Vec<f64> = self
            .kept
            .iter()
            .zip(&self.steps)
            .skip(1)
            .filter(|&(&k, _)| {
                k >= MIN_SURVIVAL_BLOCKS && self.blocks.saturating_sub(k) >= MIN_SURVIVAL_BLOCKS
            })
            .map(|(&k, &q)| {
                let p = k as f64 / n;
                // the fraction's upper confidence limit, so that each bound holds
                let p = (p + SURVIVAL_CONFIDENCE * (p * (1.0 - p) / n).sqrt()).min(1.0 - 0.5 / n);
                0.5 * f64::from(q) / -normal_quantile(0.5 * p)
            })
            .collect();
        if bounds.len() < MIN_SURVIVAL_COEFFS {
            return None;
        }
        bounds.into_iter().reduce(f64::min)
    }
}

/// Fewest blocks that must keep, and fewest that must zero, a coefficient for its kept
/// fraction to enter [`surviving_noise_sigma`]: fractions near 0 or 1 say little of
/// the spread.
const MIN_SURVIVAL_BLOCKS: u64 = 20;
/// Fewest coefficients [`surviving_noise_sigma`] needs.
const MIN_SURVIVAL_COEFFS: usize = 4;
/// Standard errors added to each kept fraction in [`surviving_noise_sigma`]: the
/// bounds hold at that confidence, and their minimum is not biased low by the
/// fractions' sampling error.
const SURVIVAL_CONFIDENCE: f64 = 2.0;

/// `Φ⁻¹(p)`, the standard normal quantile, for `0 < p < 1` (Acklam's rational
/// approximation; relative error below 1.2e-9).
fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const TAIL: f64 = 0.024_25;
    let poly = |c: &[f64], x: f64| c.iter().fold(0.0, |acc, &k| acc * x + k);
    let tail = |p: f64| {
        let q = (-2.0 * p.ln()).sqrt();
        poly(&C, q) / (poly(&D, q) * q + 1.0)
    };
    if p < TAIL {
        tail(p)
    } else if p > 1.0 - TAIL {
        -tail(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        poly(&A, r) * q / (poly(&B, r) * r + 1.0)
    }
}

/// An upper bound of the noise the frames carried before compression (standard
/// deviation, grey levels), read from how often each coefficient survived the
/// quantiser. A coefficient of step `q` that a fraction `p` of the blocks keep would,
/// were it Gaussian of spread `s`, have `P(|c| >= q / 2) = p`, so
/// `s = q / (2 Φ⁻¹(1 - p / 2))`. The coefficient is scene plus noise, and for
/// Gaussian noise independent of the scene `P(|S + N| >= t) >= P(|N| >= t)` whatever
/// the scene (Anderson's inequality), so each `s` bounds the noise from above; the
/// estimate is the tightest bound over the AC coefficients that at least 20 blocks
/// keep and 20 zero, each `p` taken at its upper confidence limit (two standard
/// errors). Unlike the high-pass estimate of [`crate::noise`] (a lower bound on JPEG
/// frames) it sees the noise of the coefficients the quantiser kept, where the
/// high-pass filter looks at the finest ones, which JPEG zeroes. It meets the noise
/// where the noise dominates some kept coefficients (0.94–0.99 times σ 4 at quality
/// 90 on blurred procedural scenes) and errs high where the scene outweighs it in
/// every one (1.59–2.32 times σ 2 at quality 75; the test
/// `surviving_noise_bounds_the_sensor_noise`). `None` with fewer than 4 such
/// coefficients or no whole block.
///
/// ```
/// use imaging::jpeg::QuantTable;
/// use srrecon::compression::surviving_noise_sigma;
/// // white noise of σ 4 around mid-grey under steps of 10: each coefficient keeps
/// // P(|N(0, 4²)| >= 5) = 21 % of the blocks, and that reads back as σ 4
/// let flat = ndarray::Array2::from_elem((256, 256), 128.0f32);
/// let noisy = imaging::noise::add_gaussian_noise(flat.view(), 4.0, 7).unwrap();
/// let table = QuantTable::new([10; 64]).unwrap();
/// let s = surviving_noise_sigma(&[&noisy], &table).unwrap();
/// assert!((s - 4.0).abs() < 0.25, "{s}");
/// ```
pub fn surviving_noise_sigma(frames: &[&Image], table: &QuantTable) -> Option<f64> {
    KeptFractions::count(frames, table)?.surviving_noise_sigma()
}

/// The standard deviation of the error between `frames`, decoded from JPEG files
/// quantised by `table`, and the scene (module docs), given `white_sigma`, the noise
/// before compression (grey levels; [`crate::noise::NoiseEstimate::white_sigma`]:
/// the larger of the high-pass estimate and [`surviving_noise_sigma`]; the high-pass
/// estimate alone is a lower bound). `None` when no frame holds a
/// whole 8 x 8 block or `white_sigma` is not finite and `>= 0`.
///
/// ```
/// use imaging::jpeg::QuantTable;
/// use srrecon::compression::jpeg_error_sigma;
/// // a flat frame: every AC coefficient zeroed, so the noise is all that was lost
/// let flat = ndarray::Array2::from_elem((16, 16), 100.0f32);
/// let table = QuantTable::new([12; 64]).unwrap();
/// let s = jpeg_error_sigma(&[&flat], &table, 1.0).unwrap();
/// // DC kept (error 12² / 12 + 1), 63 AC coefficients lose σ_w² = 1 each
/// assert!((s - ((12.0 + 1.0 + 63.0) / 64.0f64).sqrt()).abs() < 1e-9);
/// ```
pub fn jpeg_error_sigma(frames: &[&Image], table: &QuantTable, white_sigma: f64) -> Option<f64> {
    KeptFractions::count(frames, table)?.error_sigma(white_sigma)
}

/// Parameters of [`detect_quantization`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// A step is accepted only when at least this many coefficients (over all blocks
    /// of all frames) reach half of it. Default 50.
    pub min_coefficients: usize,
    /// Largest mean distance of those coefficients from the nearest multiple of the
    /// step, grey levels, for the step to count as found; the decoder's rounding
    /// leaves about 0.25, coefficients spread evenly leave a quarter of the step.
    /// Default 0.35.
    pub max_residual: f64,
    /// Fewer found steps than this means the frames were not JPEG-compressed (or too
    /// finely to matter). Default 8.
    pub min_steps: usize,
    /// At most about this many blocks are examined, evenly spread over the frames, so
    /// that the cost stays bounded on large bursts. Default 4096.
    pub max_blocks: usize,
}

impl Default for Detection {
    fn default() -> Self {
        Self {
            min_coefficients: 50,
            max_residual: 0.35,
            min_steps: 8,
            max_blocks: 4096,
        }
    }
}

/// Quantisation steps found in decoded pixels by [`detect_quantization`]: `None`
/// where a coefficient's step could not be determined (too few coefficients reach it,
/// or no step fits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DetectedSteps {
    /// Row-major like [`QuantTable::steps`]; DC is never detected.
    pub steps: [Option<u16>; COEFFS],
}

impl DetectedSteps {
    /// Number of coefficients whose step was found.
    pub fn found(&self) -> usize {
        self.steps.iter().filter(|q| q.is_some()).count()
    }

    /// A whole table: the steps found, and the others from the standard table's shape
    /// ([`ANNEX_K_LUMA`]) at the scale that matches the found ones (the median ratio).
    /// The coefficients a detection misses are those that few blocks keep — high
    /// frequencies with large steps — whose lost content the error model needs the
    /// step for; libjpeg-derived encoders scale exactly this table by their quality
    /// setting, and other tables share its growth with frequency.
    pub fn table(&self) -> QuantTable {
        let mut ratios: Vec<f64> = self
            .steps
            .iter()
            .zip(ANNEX_K_LUMA)
            .filter_map(|(q, k)| q.map(|q| f64::from(q) / f64::from(k)))
            .collect();
        ratios.sort_by(f64::total_cmp);
        let scale = ratios.get(ratios.len() / 2).copied().unwrap_or(1.0);
        let mut steps = [1u16; COEFFS];
        for ((out, q), k) in steps.iter_mut().zip(self.steps).zip(ANNEX_K_LUMA) {
            *out = q.unwrap_or_else(|| (f64::from(k) * scale).round().clamp(1.0, f64::from(MAX_STEP)) as u16);
        }
        QuantTable::clamped(steps)
    }
}

/// Finds the quantisation steps of JPEG compression in the pixels of `frames` alone,
/// for frames that were JPEG-compressed and then stored without loss (a PNG made from
/// a JPEG, a simulator's compressed frames): the decoded coefficients of each block
/// lie on the lattice of multiples of their step, up to the decoder's rounding. For
/// each AC coefficient the largest step `q` (2..=255) is taken whose multiples the
/// coefficients of magnitude `>= q / 2` fit to within [`Detection::max_residual`] on
/// average, if at least [`Detection::min_coefficients`] of them do. DC is left out:
/// flat blocks of whole-number pixels put it on multiples of 8 without compression;
/// so are blocks with a pixel at 0 or 255, whose coefficients the decoder's clipping
/// moved off the lattice.
/// `None` when fewer than [`Detection::min_steps`] steps are found. Blocks are taken
/// from the frames' origin, as JPEG aligns them.
///
/// ```
/// use srrecon::compression::{Detection, detect_quantization};
/// let scene = imaging::scenes::render(imaging::scenes::Scene::Foliage, (96, 96), 1).unwrap();
/// let jpeg = imaging::noise::jpeg_round_trip(scene.view(), 60).unwrap();
/// assert!(detect_quantization(&[&jpeg], &Detection::default()).is_some());
/// let png = imaging::noise::quantize_u8(scene.view());
/// assert!(detect_quantization(&[&png], &Detection::default()).is_none());
/// ```
pub fn detect_quantization(frames: &[&Image], config: &Detection) -> Option<DetectedSteps> {
    // per AC coefficient, the values that can reach half of the smallest step tried
    let blocks: usize = frames
        .iter()
        .map(|f| (f.nrows() / BLOCK) * (f.ncols() / BLOCK))
        .sum();
    let stride = blocks.div_ceil(config.max_blocks.max(1));
    let samples: Vec<Vec<f32>> = for_each_block(
        frames,
        stride,
        || vec![Vec::new(); COEFFS],
        |acc, coeffs, clipped| {
            // the decoder's clipping moves a block's coefficients off the lattice
            if clipped {
                return;
            }
            for (list, &c) in acc.iter_mut().zip(coeffs).skip(1) {
                if c.abs() >= 0.5 * f64::from(MIN_STEP) {
                    list.push(c as f32);
                }
            }
        },
        |mut a, b| {
            a.iter_mut().zip(b).for_each(|(x, y)| x.extend(y));
            a
        },
    );
    let mut steps = [None; COEFFS];
    for (step, values) in steps.iter_mut().zip(&samples).skip(1) {
        *step = lattice_step(values, config);
    }
    let found = DetectedSteps { steps };
    (found.found() >= config.min_steps).then_some(found)
}

/// The largest step whose lattice `values` fit (see [`detect_quantization`]).
fn lattice_step(values: &[f32], config: &Detection) -> Option<u16> {
    let need = config.min_coefficients.max(1);
    if values.len() < need {
        return None;
    }
    // by magnitude, largest first: the values a step q sees are a prefix
    let mut sorted: Vec<f64> = values.iter().map(|&v| f64::from(v)).collect();
    sorted.sort_by(|a, b| b.abs().total_cmp(&a.abs()));
    let mean_residual = |q: f64, vals: &[f64]| {
        vals.iter().map(|v| (v - q * (v / q).round()).abs()).sum::<f64>() / vals.len() as f64
    };
    let largest = sorted.first().map_or(0.0, |v| v.abs());
    let top = (2.0 * largest).floor().min(f64::from(MAX_STEP)) as u16;
    let seen = |q: u16| &sorted[..sorted.partition_point(|v| v.abs() >= 0.5 * f64::from(q))];
    let q = (MIN_STEP..=top).rev().find(|&q| {
        let (qf, s) = (f64::from(q), seen(q));
        // the largest few first: most steps fail on them already
        s.len() >= need
            && mean_residual(qf, &s[..need]) <= config.max_residual
            && mean_residual(qf, s) <= config.max_residual
    })?;
    // a step that too few coefficients reach fails the count, and a divisor of it
    // then fits the same values: their multiples of q all share the factor
    let multiples: Vec<i64> = seen(q)
        .iter()
        .map(|v| (v / f64::from(q)).round() as i64)
        .collect();
    let factor = (2..=top / q)
        .rev()
        .find(|&m| {
            let shared = multiples.iter().filter(|&&k| k % i64::from(m) == 0).count();
            shared as f64 >= DIVISOR_SHARE * multiples.len() as f64
        })
        .unwrap_or(1);
    Some(q * factor)
}

/// [`jpeg_error_sigma`] with the table completed from steps found by
/// [`detect_quantization`] ([`DetectedSteps::table`]).
pub fn detected_error_sigma(frames: &[&Image], detected: &DetectedSteps, white_sigma: f64) -> Option<f64> {
    jpeg_error_sigma(frames, &detected.table(), white_sigma)
}

#[cfg(test)]
mod tests {
    use super::*;
    use imaging::noise::{add_gaussian_noise, quantize_u8};
    use imaging::scenes::{Scene, render};

    /// Buildings, Foliage and Mixed, `side` x `side`, blurred by a Gaussian of `blur`
    /// pixels as by optics.
    fn blurred_scenes(side: usize, seed: u64, blur: f64) -> Vec<(Scene, Image)> {
        [Scene::Buildings, Scene::Foliage, Scene::Mixed]
            .into_iter()
            .map(|scene| {
                let sharp = render(scene, (side, side), seed).unwrap();
                (scene, imaging::blur::gaussian_blur(sharp.view(), blur).unwrap())
            })
            .collect()
    }

    /// `frame` through a JPEG file of `quality`: the file's table and the decoded
    /// pixels.
    fn compress(frame: &Image, quality: u8) -> (QuantTable, Image) {
        let bytes = imaging::io::encode_grey_jpeg(frame.view(), quality).unwrap();
        let table = imaging::jpeg::luma_quantization(&bytes).unwrap();
        (table, imaging::io::decode_grey(&bytes).unwrap())
    }

    #[test]
    fn the_dct_is_orthonormal() {
        let c = dct_matrix();
        for i in 0..BLOCK {
            for j in 0..BLOCK {
                let d: f64 = (0..BLOCK).map(|k| c[i][k] * c[j][k]).sum();
                assert!((d - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn truncated_laplacian_matches_numerical_integration() {
        for (lambda, a) in [(0.1, 5.0), (1.0, 2.0), (3.0, 0.5), (1e-9, 4.0)] {
            let n = 200_000;
            let (mut num, mut den) = (0.0, 0.0);
            for i in 0..n {
                let c = a * (i as f64 + 0.5) / n as f64;
                let d = (-lambda * c).exp();
                num += c * c * d;
                den += d;
            }
            let want = num / den;
            let got = truncated_laplacian_mean_square(lambda, a);
            assert!(
                (got - want).abs() < 1e-6 * want.max(1.0),
                "{lambda} {a}: {got} vs {want}"
            );
        }
    }

    /// Error of JPEG frames against the clean frames, and the estimate, on procedural
    /// scenes (blurred as by optics) at several qualities: the estimate within a factor
    /// 1.5 of the truth where the high-pass estimate alone is far below it.
    #[test]
    fn the_estimate_follows_the_true_compression_error() {
        use crate::noise::{NoiseConfig, estimate_noise};
        for (k, (scene, clean)) in blurred_scenes(128, 3, 1.0).into_iter().enumerate() {
            let noisy = quantize_u8(
                add_gaussian_noise(clean.view(), 1.5, 10 + k as u64)
                    .unwrap()
                    .view(),
            );
            for quality in [50u8, 75, 90] {
                let (table, decoded) = compress(&noisy, quality);
                let truth = imaging::metrics::rmse(decoded.view(), clean.view()).unwrap();
                let white = estimate_noise(&[&decoded], &NoiseConfig::default())
                    .unwrap()
                    .high_pass_sigma;
                let est = jpeg_error_sigma(&[&decoded], &table, white).unwrap();
                let ratio = est / truth;
                eprintln!("{scene:?} q{quality}: est {est:.2} truth {truth:.2} high-pass {white:.2}");
                assert!(
                    (0.67..1.5).contains(&ratio),
                    "{scene:?} q{quality}: est {est} truth {truth}"
                );
                if quality <= 75 {
                    assert!(
                        white < 0.5 * truth,
                        "{scene:?} q{quality}: high-pass {white} truth {truth}"
                    );
                }
            }
        }
    }

    #[test]
    fn normal_quantile_matches_known_values() {
        for (p, z) in [
            (0.5, 0.0),
            (0.975, 1.959_963_984_540_054),
            (0.841_344_746_068_543, 1.0),
            (1e-3, -3.090_232_306_167_813_6),
            (1e-6, -4.753_424_308_822_899),
        ] {
            let got = normal_quantile(p);
            assert!((got - z).abs() < 1e-8 * z.abs().max(1.0), "{p}: {got} vs {z}");
            assert!(
                (normal_quantile(1.0 - p) + z).abs() < 1e-7 * z.abs().max(1.0),
                "{p}"
            );
        }
    }

    /// The noise read from the kept fractions bounds the sensor noise of JPEG frames
    /// from above (blurred procedural scenes, noise σ 2 and 4, qualities 75 and 90),
    /// and meets it where the noise dominates the coefficients the quantiser kept
    /// (σ 4 at quality 90), while the high-pass estimate sees a fraction of it.
    /// Measured: surviving / σ 1.11–2.32 at σ 2, 0.94–1.20 at σ 4 (0.94–0.99 at
    /// quality 90); high-pass / σ 0.13–0.42.
    #[test]
    fn surviving_noise_bounds_the_sensor_noise() {
        use crate::noise::{NoiseConfig, estimate_noise};
        for (k, (scene, clean)) in blurred_scenes(192, 5, 1.5).into_iter().enumerate() {
            for sigma in [2.0, 4.0] {
                let noisy = quantize_u8(
                    add_gaussian_noise(clean.view(), sigma, 20 + k as u64)
                        .unwrap()
                        .view(),
                );
                for quality in [75u8, 90] {
                    let (table, decoded) = compress(&noisy, quality);
                    let high_pass = estimate_noise(&[&decoded], &NoiseConfig::default())
                        .unwrap()
                        .high_pass_sigma;
                    let ratio = surviving_noise_sigma(&[&decoded], &table).unwrap() / sigma;
                    eprintln!(
                        "{scene:?} σ {sigma} q{quality}: surviving / σ {ratio:.2}, high-pass / σ {:.2}",
                        high_pass / sigma
                    );
                    let bounds = if sigma == 4.0 && quality == 90 {
                        0.9..1.15
                    } else {
                        0.9..3.0
                    };
                    assert!(bounds.contains(&ratio), "{scene:?} σ {sigma} q{quality}: {ratio}");
                    assert!(
                        high_pass < 0.5 * sigma,
                        "{scene:?} σ {sigma} q{quality}: {high_pass}"
                    );
                }
            }
        }
    }

    #[test]
    fn too_few_informative_coefficients_give_no_surviving_noise() {
        let t = QuantTable::new([8; 64]).unwrap();
        // every AC coefficient of a flat frame is zeroed: no kept fraction informs
        let flat = Image::from_elem((64, 64), 90.0);
        assert_eq!(surviving_noise_sigma(&[&flat], &t), None);
        assert_eq!(
            surviving_noise_sigma(&[&Image::from_elem((7, 30), 10.0)], &t),
            None
        );
        assert_eq!(surviving_noise_sigma(&[], &t), None);
    }

    #[test]
    fn no_whole_block_or_a_bad_noise_level_gives_none() {
        let t = QuantTable::new([8; 64]).unwrap();
        let small = Image::from_elem((7, 30), 10.0);
        assert_eq!(jpeg_error_sigma(&[&small], &t, 1.0), None);
        assert_eq!(jpeg_error_sigma(&[], &t, 1.0), None);
        let ok = Image::from_elem((8, 8), 10.0);
        assert_eq!(jpeg_error_sigma(&[&ok], &t, f64::NAN), None);
        assert_eq!(jpeg_error_sigma(&[&ok], &t, -1.0), None);
    }

    #[test]
    fn steps_are_found_in_decoded_pixels_and_agree_with_the_file() {
        for (k, scene) in [Scene::Buildings, Scene::Foliage, Scene::Text]
            .into_iter()
            .enumerate()
        {
            let clean = render(scene, (96, 128), 7).unwrap();
            let noisy = quantize_u8(add_gaussian_noise(clean.view(), 1.0, k as u64).unwrap().view());
            for quality in [40u8, 75, 92] {
                let (table, decoded) = compress(&noisy, quality);
                let found = detect_quantization(&[&decoded], &Detection::default())
                    .unwrap_or_else(|| panic!("{scene:?} q{quality}: no steps found"));
                for (i, (q, &t)) in found.steps.iter().zip(table.steps()).enumerate() {
                    if let Some(q) = q {
                        assert_eq!(
                            *q,
                            t,
                            "{scene:?} q{quality} coefficient {i}: {:?} vs {:?}",
                            found.steps,
                            table.steps()
                        );
                    }
                }
                let white = crate::noise::estimate_noise(&[&decoded], &Default::default())
                    .unwrap()
                    .high_pass_sigma;
                let from_file = jpeg_error_sigma(&[&decoded], &table, white).unwrap();
                let detected = detected_error_sigma(&[&decoded], &found, white).unwrap();
                assert!(
                    (detected / from_file - 1.0).abs() < 0.2,
                    "{scene:?} q{quality}: detected {detected} vs table {from_file} ({} steps)",
                    found.found()
                );
            }
        }
    }

    #[test]
    fn frames_without_compression_show_no_steps() {
        let d = Detection::default();
        for (k, scene) in [
            Scene::Buildings,
            Scene::Foliage,
            Scene::Text,
            Scene::Texture,
            Scene::Mixed,
        ]
        .into_iter()
        .enumerate()
        {
            let clean = render(scene, (96, 128), 3).unwrap();
            for sigma in [0.0, 1.0, 5.0] {
                let img = quantize_u8(add_gaussian_noise(clean.view(), sigma, k as u64).unwrap().view());
                assert_eq!(detect_quantization(&[&img], &d), None, "{scene:?} sigma {sigma}");
                let smooth = imaging::blur::gaussian_blur(img.view(), 2.0).unwrap();
                assert_eq!(
                    detect_quantization(&[&quantize_u8(smooth.view())], &d),
                    None,
                    "{scene:?} blurred"
                );
            }
        }
        // flat and ramp images: whole-number pixels, exact zeros in most coefficients
        let flat = Image::from_elem((64, 64), 77.0);
        let ramp = Image::from_shape_fn((64, 64), |(y, x)| (x + 2 * y) as f32);
        assert_eq!(detect_quantization(&[&flat], &d), None);
        assert_eq!(detect_quantization(&[&ramp], &d), None);
    }
}
