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
//! Each 8 x 8 block of the decoded frame (from the frame's origin, where JPEG puts
//! them, or on the grid found in a frame cut after decoding: "Frames cropped after
//! decoding" below) is transformed by the orthonormal DCT-II; coefficient `(v, u)` of step
//! `q` is *kept* when its magnitude is at least `q / 2` (the decoder reconstructs a
//! non-zero multiple of `q`) and *zeroed* otherwise. With `p` the kept fraction over
//! the blocks of one activity class (below), the error variance of that coefficient,
//! measured against the scene, is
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
//! The blocks are counted in three classes of activity, by how many AC coefficients
//! they kept (0–2, 3–9, 10 or more), and `e` is averaged over the classes by their
//! share of the blocks. One Laplacian per coefficient over all blocks of a scene with
//! flat parts (sky, walls) and sharp structure would give the flat blocks' zeroed
//! coefficients the content of the textured ones: on the photograph burst of a tower
//! against the sky at x2, quality 75, noise σ 1 ("Measured" below), the estimate came
//! out 1.59 times the frames' error of 4.39 grey levels and the reconstruction,
//! regularised for it, 1.51 times bicubic's error; per class they are 1.08 and 1.05.
//!
//! # The noise before compression
//!
//! `σ_w` is the noise that survived. The high-pass estimate of [`crate::noise`] is a
//! lower bound of it: it looks at the finest frequencies, which the quantiser zeroes.
//! The kept fractions say more: a coefficient of step `q` that a fraction `p` of the
//! blocks keep has, if Gaussian of spread `s`, `P(|c| >= q / 2) = p`, so
//! `s = q / (2 Φ⁻¹(1 - p / 2))` — the noise's spread plus the scene's at that
//! frequency. [`surviving_noise_sigma`] takes the smallest `s` over the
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
//! The table's last build fitted one Laplacian per coefficient over all blocks; with
//! the activity classes of "Model" (same study, that build → now):
//!
//! | frames | noise estimate / frames' error, geometric mean (range) | `eps_re` / bicubic, geometric mean (worst, bursts above bicubic) |
//! |---|---|---|
//! | JPEG files, quality 75 | 1.437 (1.14–2.14) → 1.402 (1.08–2.18) | 0.827 (1.57, 12) → 0.815 (1.38, 7) |
//! | JPEG files, quality 90 | 1.370 (0.86–4.86) → 1.353 (0.86–4.86) | 0.744 (1.26, 4) → 0.743 (1.26, 4) |
//! | JPEG files, quality 95 | 1.541 (1.01–8.40) → 1.542 (1.01–8.40) | 0.695 (1.46, 3) → 0.695 (1.46, 3) |
//! | quality 75, stored as PNG (steps found in the pixels) | 1.436 (1.14–2.14) → 1.397 (0.90–2.18) | 0.827 (1.57, 12) → 0.812 (1.38, 7) |
//!
//! At quality 75 the tower bursts at noise σ 1 gain most (x2, no blur: 1.51 → 1.05;
//! 11 bursts better by more than 2 %, 5 worse, the worst of them x2 "large", no blur,
//! noise σ 4: 0.877 → 0.957); at quality 95 no burst moves by 2 %.
//!
//! Colour JPEG files are encoded as YCbCr; the luma of the decoded RGB
//! ([`imaging::io::load_grey`], BT.601 weights) is the file's Y channel up to rounding,
//! so the luminance table applies to it. (Reconstructing every RGB channel, the CLI's
//! `--channels all`, each channel also carries the coarser chroma quantisation, which
//! the luminance table understates.)
//!
//! # Frames cropped after decoding
//!
//! A burst cut out of decoded JPEG images (a region of interest of full photographs)
//! has its blocks at the cut's offset modulo 8, not at the frames' origin, and blocks
//! taken from the origin straddle them: no lattice shows, and the estimate would fall
//! back to the high-pass level. [`find_block_grid`] finds the offset first from the
//! pixels (the highest frequencies the quantiser zeroed vanish in every row of a block
//! and in no run of 8 pixels across two), and the detection looks for the steps on that
//! grid ([`DetectedSteps::grid`], [`crate::noise::NoiseEstimate::jpeg_grid`]). One
//! grid serves all frames (a burst cut at one offset). The test is of zeros, and
//! scene structure can favour a phase next to the true one, so the detection tries
//! the runners-up too ([`GridSearch::candidates`]). `cargo run --release -p srrecon
//! --example jpeg_grid` (72 bursts of 8 frames of about 128 x 96 from four
//! photographs, blur σ 0–2 LR px, noise σ 1 and 4, cut by 1–7 rows and columns):
//!
//! - never compressed: the margin ([`Detection::min_grid_margin`], 0.015) never
//!   above 0.010, no steps found;
//! - quality 90: the best phases right in 71 bursts, with margins of at least 0.027;
//!   the steps found on the true grid in all 72 (in the other burst the best row was
//!   the true one's neighbour, margin 0.25, and the runner-up the true one);
//! - quality 75: the steps found on the true grid in 70; the other two were so smooth
//!   (blur σ 2 LR px, noise σ 1) that too few coefficients survived for the lattice;
//! - quality 95: in 34; with noise σ 4 the finest coefficients keep the noise, no
//!   grid shows, and the frames are taken as not cut. No steps were ever found on a
//!   wrong grid.
//!
//! The CLI on such bursts: `xtask/studies/psf_photos.py --jpeg Q --as-png
//! --crop-offset --policies auto` (the bursts of "Measured" above, stored as PNG,
//! every frame of a burst cut by the same 1–7 rows and columns), the build before the
//! grid search → the grid search → with the activity classes of "Model" as well:
//!
//! | frames cut after decoding | noise estimate / frames' error, geometric mean (range) | `eps_re` / bicubic, geometric mean (worst, bursts above bicubic) |
//! |---|---|---|
//! | quality 75 | 0.270 (0.061–1.90) → 1.437 (1.11–2.17) → 1.406 (0.92–2.21) | 1.041 (2.47, 71) → 0.827 (1.69, 11) → 0.816 (1.44, 9) |
//! | quality 90 | 0.727 (0.22–4.56) → 1.365 (0.87–4.56) → 1.341 (0.83–4.56) | 0.826 (1.64, 32) → 0.746 (1.73, 6) → 0.745 (1.72, 6) |
//! | quality 95 | 1.180 (0.35–7.84) → 1.526 (0.71–7.84) → 1.528 (0.71–7.84) | 0.733 (1.48, 6) → 0.695 (1.48, 2) → 0.695 (1.48, 2) |
//!
//! — the figures of the same bursts uncut, the middle column against 0.827, 0.744 and
//! 0.695. Uncut bursts (quality
//! 90 as PNG, and never compressed) come out the same, burst for burst. The worst
//! burst at quality 90 is a sharp one that the blind PSF estimate reads as blurred
//! once the noise level is right (x2 "large", no blur, noise σ 1: 1.73 with a fitted
//! total width of 1.25, against 1.01 and 1.00 with the high-pass level; uncut 1.18
//! and 1.35).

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

/// Where the 8 x 8 blocks of JPEG compression lie in a frame: the pixel row and
/// column at which the first whole block starts, each in `0..8`. A JPEG file's blocks
/// start at its origin ([`BlockGrid::default`]); a frame cropped from the decoded
/// image afterwards has them at the crop's offset, modulo 8, from its own origin
/// ([`find_block_grid`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct BlockGrid {
    /// First row of the first whole block, `0..8`.
    pub row: usize,
    /// First column of the first whole block, `0..8`.
    pub col: usize,
}

/// The 64 orthonormal DCT-II coefficients (row-major, `v * 8 + u`) of the block whose
/// top-left pixel is `(y0, x0)` (the block must lie inside `frame`), DC without
/// JPEG's level shift of 128, and whether a pixel of the block lies at a clipping
/// level of 8-bit data (0 or 255).
fn block_coefficients(
    frame: &Image,
    y0: usize,
    x0: usize,
    c: &[[f64; BLOCK]; BLOCK],
) -> ([f64; COEFFS], bool) {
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

/// Every `stride`-th whole block of `grid` (row-major within each frame) of every
/// frame, transformed; `f` sees each block's coefficients and whether it is clipped.
fn for_each_block<T: Send>(
    frames: &[&Image],
    grid: BlockGrid,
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
            let (rows, columns) = blocks_in(frame, grid);
            for index in (0..rows * columns).step_by(stride.max(1)) {
                let (y0, x0) = (
                    grid.row + (index / columns) * BLOCK,
                    grid.col + (index % columns) * BLOCK,
                );
                let (coeffs, clipped) = block_coefficients(frame, y0, x0, &c);
                f(&mut acc, &coeffs, clipped);
            }
            acc
        })
        .reduce(&init, &merge)
}

/// Whole blocks of `grid` in `frame`: rows and columns of them.
fn blocks_in(frame: &Image, grid: BlockGrid) -> (usize, usize) {
    let (h, w) = frame.dim();
    (
        h.saturating_sub(grid.row) / BLOCK,
        w.saturating_sub(grid.col) / BLOCK,
    )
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
/// magnitude at least half the step), per class of block activity ("Model" in the
/// module docs): what [`jpeg_error_sigma`] and [`surviving_noise_sigma`] (which pools
/// the classes) are computed from, counted once for both.
#[derive(Debug, Clone, PartialEq)]
pub struct KeptFractions {
    /// Per activity class ([`ACTIVITY_CLASSES`]): blocks that kept each coefficient.
    kept: [[u64; COEFFS]; ACTIVITY_CLASSES.len()],
    /// Blocks of each activity class.
    blocks: [u64; ACTIVITY_CLASSES.len()],
    steps: [u16; COEFFS],
}

/// Upper ends (exclusive) of the block activity classes: how many AC coefficients a
/// block kept. The error model's kept fractions are counted per class, so that flat
/// blocks (sky, walls) and textured ones are not fitted with one Laplacian.
const ACTIVITY_CLASSES: [usize; 3] = [3, 10, COEFFS];

impl KeptFractions {
    /// Counts over every whole 8 x 8 block of `frames` from each frame's origin, as
    /// a JPEG file has them; `None` without one.
    pub fn count(frames: &[&Image], table: &QuantTable) -> Option<Self> {
        Self::count_on_grid(frames, table, BlockGrid::default())
    }

    /// [`KeptFractions::count`] over the blocks of `grid` (frames cropped after
    /// decoding: [`find_block_grid`], [`DetectedSteps::grid`]).
    pub fn count_on_grid(frames: &[&Image], table: &QuantTable, grid: BlockGrid) -> Option<Self> {
        let steps = *table.steps();
        const CLASSES: usize = ACTIVITY_CLASSES.len();
        let (kept, blocks) = for_each_block(
            frames,
            grid,
            1,
            || ([[0u64; COEFFS]; CLASSES], [0u64; CLASSES]),
            |(kept, n), coeffs, _| {
                let mut is_kept = [false; COEFFS];
                for ((k, c), &q) in is_kept.iter_mut().zip(coeffs).zip(&steps) {
                    *k = c.abs() >= 0.5 * f64::from(q);
                }
                let active = is_kept.iter().skip(1).filter(|&&k| k).count();
                let class = ACTIVITY_CLASSES
                    .iter()
                    .position(|&end| active < end)
                    .unwrap_or(CLASSES - 1);
                for (k, &x) in kept[class].iter_mut().zip(&is_kept) {
                    *k += u64::from(x);
                }
                n[class] += 1;
            },
            |(mut a, mut n), (b, m)| {
                for (x, y) in a.iter_mut().zip(b) {
                    x.iter_mut().zip(y).for_each(|(x, y)| *x += y);
                }
                n.iter_mut().zip(m).for_each(|(x, y)| *x += y);
                (a, n)
            },
        );
        (blocks.iter().sum::<u64>() > 0).then_some(Self { kept, blocks, steps })
    }

    /// The error model of the module docs, given the noise before compression
    /// (see [`jpeg_error_sigma`]); `None` unless `white_sigma` is finite and `>= 0`.
    pub fn error_sigma(&self, white_sigma: f64) -> Option<f64> {
        if !(white_sigma.is_finite() && white_sigma >= 0.0) {
            return None;
        }
        let white = white_sigma * white_sigma;
        let all: u64 = self.blocks.iter().sum();
        let mut total = 0.0;
        for (kept, &blocks) in self.kept.iter().zip(&self.blocks).filter(|(_, n)| **n > 0) {
            let class: f64 = kept
                .iter()
                .zip(&self.steps)
                .map(|(&k, &q)| {
                    let q = f64::from(q);
                    let rounding = q * q / 12.0;
                    let p = k as f64 / blocks as f64;
                    let lost = if k == 0 {
                        white
                    } else if k < blocks {
                        truncated_laplacian_mean_square(-2.0 * p.ln() / q, 0.5 * q)
                    } else {
                        0.0
                    };
                    p * (rounding + white) + (1.0 - p) * lost.min(rounding)
                })
                .sum();
            total += class * blocks as f64 / all as f64;
        }
        Some((total / COEFFS as f64).sqrt())
    }

    /// The bound of [`surviving_noise_sigma`].
    pub fn surviving_noise_sigma(&self) -> Option<f64> {
        let all: u64 = self.blocks.iter().sum();
        let n = all as f64;
        let mut pooled = [0u64; COEFFS];
        for class in &self.kept {
            pooled.iter_mut().zip(class).for_each(|(p, k)| *p += k);
        }
        let bounds: Vec<f64> = pooled
            .iter()
            .zip(&self.steps)
            .skip(1)
            .filter(|&(&k, _)| k >= MIN_SURVIVAL_BLOCKS && all.saturating_sub(k) >= MIN_SURVIVAL_BLOCKS)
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
    /// Lead of the grid phase [`find_block_grid`] picks over the next, as a share of
    /// the runs the next leaves non-zero, for blocks away from the frames' origin to
    /// be looked for. Default 0.015: photograph bursts never compressed reached 0.010
    /// at most, bursts at quality 90 at least 0.027 ("Frames cropped after decoding"
    /// in the module docs).
    pub min_grid_margin: f64,
}

impl Default for Detection {
    fn default() -> Self {
        Self {
            min_coefficients: 50,
            max_residual: 0.35,
            min_steps: 8,
            max_blocks: 4096,
            min_grid_margin: 0.015,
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
    /// Where the blocks whose coefficients showed the steps lie.
    pub grid: BlockGrid,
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
/// `None` when fewer than [`Detection::min_steps`] steps are found.
///
/// The blocks are looked for where [`search_block_grid`] places them (frames cropped
/// after decoding: [`GridSearch::candidates`], best first) and, failing that, at the
/// frames' origin, where JPEG puts them.
///
/// ```
/// use srrecon::compression::{BlockGrid, Detection, detect_quantization};
/// let scene = imaging::scenes::render(imaging::scenes::Scene::Foliage, (99, 101), 1).unwrap();
/// let jpeg = imaging::noise::jpeg_round_trip(scene.view(), 60).unwrap();
/// let found = detect_quantization(&[&jpeg], &Detection::default()).unwrap();
/// assert_eq!(found.grid, BlockGrid::default());
/// // the same frame cropped 3 rows and 5 columns in: its blocks start at (5, 3)
/// let cropped = jpeg.slice(ndarray::s![3.., 5..]).to_owned();
/// let found = detect_quantization(&[&cropped], &Detection::default()).unwrap();
/// assert_eq!(found.grid, BlockGrid { row: 5, col: 3 });
/// let png = imaging::noise::quantize_u8(scene.view());
/// assert!(detect_quantization(&[&png], &Detection::default()).is_none());
/// ```
pub fn detect_quantization(frames: &[&Image], config: &Detection) -> Option<DetectedSteps> {
    search_block_grid(frames, config)
        .candidates(config.min_grid_margin)
        .into_iter()
        .find_map(|grid| detect_on_grid(frames, grid, config))
}

/// [`detect_quantization`] on the blocks of `grid`.
fn detect_on_grid(frames: &[&Image], grid: BlockGrid, config: &Detection) -> Option<DetectedSteps> {
    let blocks: usize = frames
        .iter()
        .map(|f| {
            let (rows, columns) = blocks_in(f, grid);
            rows * columns
        })
        .sum();
    let stride = blocks.div_ceil(config.max_blocks.max(1));
    // per AC coefficient, the values that can reach half of the smallest step tried
    let samples: Vec<Vec<f32>> = for_each_block(
        frames,
        grid,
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
    let found = DetectedSteps { steps, grid };
    (found.found() >= config.min_steps).then_some(found)
}

/// Frequencies (of the 8-point DCT) whose coefficients [`find_block_grid`] tests for
/// zero: the two highest, which the quantiser zeroes in most blocks.
const GRID_FREQUENCIES: [usize; 2] = [6, 7];
/// A coefficient of the 8-point DCT of whole-number pixels counts as zero below this
/// magnitude, grey levels: the decoder's rounding leaves a spread of about 0.3.
const GRID_ZERO: f64 = 1.0;

/// Where the JPEG blocks of `frames` lie, from the pixels alone (one grid for all
/// frames: a burst cropped from decoded JPEG images at one offset): the phases of
/// [`search_block_grid`] whose margins reach [`Detection::min_grid_margin`], 0 (the
/// origin) on an axis where the margin falls short.
pub fn find_block_grid(frames: &[&Image], config: &Detection) -> BlockGrid {
    search_block_grid(frames, config).grid(config.min_grid_margin)
}

/// The evidence [`search_block_grid`] finds for a block grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSearch {
    /// The phases of the most zeroed runs, whatever their margins.
    pub best: BlockGrid,
    /// The phases of the second most zeroed runs.
    pub next: BlockGrid,
    /// Lead of the best row phase over the next (see [`search_block_grid`]), `0..=1`.
    pub row_margin: f64,
    /// Lead of the best column phase over the next, `0..=1`.
    pub col_margin: f64,
}

impl GridSearch {
    /// The best phases where their margin reaches `min_margin`, 0 elsewhere.
    pub fn grid(&self, min_margin: f64) -> BlockGrid {
        BlockGrid {
            row: if self.row_margin >= min_margin {
                self.best.row
            } else {
                0
            },
            col: if self.col_margin >= min_margin {
                self.best.col
            } else {
                0
            },
        }
    }

    /// The grids worth looking for the steps on, most likely first: on each axis whose
    /// margin reaches `min_margin` the best phase, then the second best (scene
    /// structure can favour a neighbour of the true phase); 0 on the other axes. The
    /// origin, where JPEG puts the blocks, comes last unless it is among them; it is
    /// the only candidate when neither axis has the margin.
    pub fn candidates(&self, min_margin: f64) -> Vec<BlockGrid> {
        let phases = |margin: f64, best: usize, next: usize| {
            if margin >= min_margin {
                vec![best, next]
            } else {
                vec![0]
            }
        };
        let rows = phases(self.row_margin, self.best.row, self.next.row);
        let cols = phases(self.col_margin, self.best.col, self.next.col);
        let mut out: Vec<BlockGrid> = rows
            .iter()
            .flat_map(|&row| cols.iter().map(move |&col| BlockGrid { row, col }))
            .collect();
        if !out.contains(&BlockGrid::default()) {
            out.push(BlockGrid::default());
        }
        out
    }
}

/// Looks for the JPEG block grid of `frames` in their pixels. JPEG's quantiser zeroes
/// the highest frequencies in most blocks, and each row of a decoded block is a sum of
/// horizontal basis functions weighted by the block's coefficients of that horizontal
/// frequency, so wherever a block lost every coefficient of horizontal frequency 6 and
/// 7, the 8-point DCT of each of its rows has none at those frequencies either, which
/// a run of 8 pixels straddling two blocks rarely has. For each phase `k` of the
/// column (`0..8`), the share of runs of 8 pixels of a row starting at a column `≡ k`
/// (mod 8) whose DCT has both frequencies 6 and 7 below 1 grey level is counted over
/// the frames, and the same down the columns for the row. The margin of the best
/// phase is its share's lead over the next best, as a fraction of the runs the next
/// leaves non-zero. At most about [`Detection::max_blocks`] blocks' worth of runs are
/// examined per phase.
///
/// A test of zeros, not of the lattice: it finds the grid of frames compressed at
/// quality 90 or lower, or at 95 with little noise, not where the noise survived in
/// the finest coefficients ("Frames cropped after decoding" in the module docs).
pub fn search_block_grid(frames: &[&Image], config: &Detection) -> GridSearch {
    let c = dct_matrix();
    let basis = GRID_FREQUENCIES.map(|u| c[u]);
    let budget = config.max_blocks.max(1) * BLOCK;
    let (row, next_row, row_margin) = grid_phase(frames, true, &basis, budget);
    let (col, next_col, col_margin) = grid_phase(frames, false, &basis, budget);
    GridSearch {
        best: BlockGrid { row, col },
        next: BlockGrid {
            row: next_row,
            col: next_col,
        },
        row_margin,
        col_margin,
    }
}

/// The best and the second-best phase of [`search_block_grid`] along one axis (down the
/// columns with `down`), and the best one's margin.
fn grid_phase(
    frames: &[&Image],
    down: bool,
    basis: &[[f64; BLOCK]; 2],
    budget: usize,
) -> (usize, usize, f64) {
    // (lines, samples along a line) of each frame for this axis
    let dims = |f: &Image| {
        if down {
            (f.ncols(), f.nrows())
        } else {
            (f.nrows(), f.ncols())
        }
    };
    let runs: usize = frames.iter().map(|f| dims(f).0 * (dims(f).1 / BLOCK)).sum();
    let stride = runs.div_ceil(budget).max(1);
    let (zeros, total) = frames
        .par_iter()
        .map(|f| {
            let (lines, len) = dims(f);
            let mut zeros = [0u64; BLOCK];
            let mut total = [0u64; BLOCK];
            let mut line = vec![0.0f64; len];
            for l in (0..lines).step_by(stride) {
                let view = if down { f.column(l) } else { f.row(l) };
                line.iter_mut().zip(view).for_each(|(d, &v)| *d = f64::from(v));
                for (start, run) in line.windows(BLOCK).enumerate() {
                    let zero = basis
                        .iter()
                        .all(|b| b.iter().zip(run).map(|(w, v)| w * v).sum::<f64>().abs() < GRID_ZERO);
                    zeros[start % BLOCK] += u64::from(zero);
                    total[start % BLOCK] += 1;
                }
            }
            (zeros, total)
        })
        .reduce(
            || ([0u64; BLOCK], [0u64; BLOCK]),
            |(mut za, mut ta), (zb, tb)| {
                za.iter_mut().zip(zb).for_each(|(a, b)| *a += b);
                ta.iter_mut().zip(tb).for_each(|(a, b)| *a += b);
                (za, ta)
            },
        );
    let share: Vec<f64> = zeros
        .iter()
        .zip(&total)
        .map(|(&z, &n)| if n == 0 { 0.0 } else { z as f64 / n as f64 })
        .collect();
    let mut ranked: Vec<usize> = (0..BLOCK).collect();
    ranked.sort_by(|&a, &b| share[b].total_cmp(&share[a]));
    let (best, next) = (ranked[0], ranked[1]);
    let margin = if share[next] < 1.0 {
        (share[best] - share[next]) / (1.0 - share[next])
    } else {
        0.0
    };
    (best, next, margin)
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

    /// `clean` with white noise of `sigma` grey levels, rounded to 8 bits.
    fn with_noise(clean: &Image, sigma: f64, seed: u64) -> Image {
        quantize_u8(add_gaussian_noise(clean.view(), sigma, seed).unwrap().view())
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

    /// Frames half flat (sky) and half textured, sharp or blurred as by optics, noise
    /// σ 1: one Laplacian per coefficient fitted over all blocks would put the
    /// textured blocks' content into the flat blocks' zeroed coefficients (then the
    /// lower figure came out 1.12–1.29 times the truth on the sharp frames, the error
    /// 1.17–1.42 times it). Per activity class the frames' error lies between the two
    /// figures, as their docs say. Measured: lower / truth 0.79–1.00, sigma / truth
    /// 1.07–1.31 sharp, 1.32–1.83 blurred.
    #[test]
    fn flat_and_textured_blocks_are_modelled_apart() {
        use crate::noise::{NoiseConfig, estimate_noise};
        for scene in [Scene::Buildings, Scene::Foliage, Scene::Mixed, Scene::Text] {
            for blur in [0.0, 0.7] {
                let sharp = render(scene, (128, 128), 11).unwrap();
                let textured = if blur > 0.0 {
                    imaging::blur::gaussian_blur(sharp.view(), blur).unwrap()
                } else {
                    sharp
                };
                let clean =
                    Image::from_shape_fn((128, 128), |(y, x)| if y < 64 { 150.0 } else { textured[[y, x]] });
                let noisy = with_noise(&clean, 1.0, 40);
                for quality in [75u8, 90] {
                    let (table, decoded) = compress(&noisy, quality);
                    let truth = imaging::metrics::rmse(decoded.view(), clean.view()).unwrap();
                    let with = NoiseConfig {
                        jpeg: Some(table),
                        ..Default::default()
                    };
                    let est = estimate_noise(&[&decoded], &with).unwrap();
                    let (lower, upper) = (est.lower_sigma / truth, est.sigma / truth);
                    eprintln!(
                        "{scene:?} blur {blur} q{quality}: lower / truth {lower:.2}, sigma / truth {upper:.2}"
                    );
                    let at = format!("{scene:?} blur {blur} q{quality}: {lower} {upper}");
                    assert!(lower <= 1.02 && upper >= 1.0, "{at}");
                    if blur == 0.0 {
                        assert!(upper < 1.35, "{at}");
                    }
                }
            }
        }
    }

    /// Error of JPEG frames against the clean frames, and the estimate, on procedural
    /// scenes (blurred as by optics) at several qualities: the estimate within a factor
    /// 1.5 of the truth where the high-pass estimate alone is far below it.
    #[test]
    fn the_estimate_follows_the_true_compression_error() {
        use crate::noise::{NoiseConfig, estimate_noise};
        for (k, (scene, clean)) in blurred_scenes(128, 3, 1.0).into_iter().enumerate() {
            let noisy = with_noise(&clean, 1.5, 10 + k as u64);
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
                let noisy = with_noise(&clean, sigma, 20 + k as u64);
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
            let noisy = with_noise(&clean, 1.0, k as u64);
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

    /// Frames cut out of decoded JPEG images at an offset: the grid is found, the
    /// steps agree with the file's, and the noise estimate is that of the uncut
    /// frames, where at the origin the steps are not found at all. Measured: σ̂ 0.98–1.04
    /// of the uncut frames' (the high-pass estimate alone, what blocks looked for at
    /// the origin leave: 0.07–0.24 of it).
    #[test]
    fn blocks_of_frames_cropped_after_decoding_are_found() {
        use crate::noise::{NoiseConfig, estimate_noise};
        let d = Detection::default();
        for (k, (scene, clean)) in blurred_scenes(136, 9, 1.0).into_iter().enumerate() {
            let noisy = with_noise(&clean, 2.0, 30 + k as u64);
            for quality in [60u8, 75, 90] {
                let (table, decoded) = compress(&noisy, quality);
                let whole = estimate_noise(&[&decoded], &NoiseConfig::default()).unwrap();
                assert_eq!(
                    whole.jpeg_grid,
                    Some(BlockGrid::default()),
                    "{scene:?} q{quality}"
                );
                for (dy, dx) in [(3usize, 5usize), (7, 1), (0, 4), (6, 0)] {
                    let cut = decoded.slice(ndarray::s![dy.., dx..]).to_owned();
                    let want = BlockGrid {
                        row: (BLOCK - dy) % BLOCK,
                        col: (BLOCK - dx) % BLOCK,
                    };
                    let at = format!("{scene:?} q{quality} cut ({dy}, {dx})");
                    assert_eq!(find_block_grid(&[&cut], &d), want, "{at}");
                    let found = detect_quantization(&[&cut], &d).unwrap_or_else(|| panic!("{at}: no steps"));
                    assert_eq!(found.grid, want, "{at}");
                    for (q, &t) in found.steps.iter().zip(table.steps()) {
                        assert!(
                            q.is_none_or(|q| q == t),
                            "{at}: {:?} vs {:?}",
                            found.steps,
                            table.steps()
                        );
                    }
                    assert_eq!(detect_on_grid(&[&cut], BlockGrid::default(), &d), None, "{at}");
                    let est = estimate_noise(&[&cut], &NoiseConfig::default()).unwrap();
                    eprintln!(
                        "{at}: σ̂ / uncut {:.3}, high-pass / uncut {:.3}",
                        est.sigma / whole.sigma,
                        est.high_pass_sigma / whole.sigma
                    );
                    assert_eq!(est.jpeg_grid, Some(want), "{at}");
                    assert!(
                        (est.sigma / whole.sigma - 1.0).abs() < 0.1,
                        "{at}: {} vs {} uncut",
                        est.sigma,
                        whole.sigma
                    );
                }
            }
        }
    }

    #[test]
    fn grid_candidates_put_the_best_first_and_the_origin_last() {
        let g = |row, col| BlockGrid { row, col };
        let search = |row_margin, col_margin| GridSearch {
            best: g(3, 5),
            next: g(2, 0),
            row_margin,
            col_margin,
        };
        assert_eq!(
            search(0.5, 0.5).candidates(0.1),
            [g(3, 5), g(3, 0), g(2, 5), g(2, 0), g(0, 0)]
        );
        // a best or next phase of 0 makes the origin a candidate in its place
        let with_zero = GridSearch {
            next: g(0, 0),
            ..search(0.5, 0.5)
        };
        assert_eq!(with_zero.candidates(0.1), [g(3, 5), g(3, 0), g(0, 5), g(0, 0)]);
        assert_eq!(search(0.5, 0.01).candidates(0.1), [g(3, 0), g(2, 0), g(0, 0)]);
        assert_eq!(search(0.01, 0.01).candidates(0.1), [g(0, 0)]);
        // frames whose blocks start at the origin try it first
        let aligned = GridSearch {
            best: g(0, 0),
            next: g(7, 1),
            row_margin: 0.5,
            col_margin: 0.5,
        };
        assert_eq!(aligned.candidates(0.1)[0], g(0, 0));
        assert_eq!(search(0.5, 0.5).grid(0.1), g(3, 5));
        assert_eq!(search(0.5, 0.01).grid(0.1), g(3, 0));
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
                let img = with_noise(&clean, sigma, k as u64);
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
