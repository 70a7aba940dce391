//! Localisation of the projected pixels (section 5.3.1): high-pixels from local phase,
//! and the centre-high-pixel of each projected pixel.
//!
//! A projected lattice seen by the camera is the superposition of two sets of
//! equally spaced parallel lines, roughly orthogonal. After local contrast
//! normalisation ([`crate::contrast`], eq 5.3):
//!
//! 1. **Orientation and frequency** per block, from even-symmetric Gabor filters at 8
//!    directions and 3 frequencies, refined on a fine frequency grid
//!    ([`localphase::orientation`], the thesis's settings, scaled by default to the
//!    lattice frequency detected in the spectrum: [`FrequencySearch`]).
//! 2. **Local phase** (eq 5.4) of each block under the two complex Gabor filters tuned
//!    to its two line sets: `phi_a(x) = arg[i * g(f_a, theta_a)](x)`, `a = 1, 2`. A
//!    pixel is a *high-pixel* where both phases lie in `[-pi/2, pi/2]` (intensity peaks
//!    have phase 0): because the phase does not depend on the amplitude, the threshold
//!    is fixed in advance and holds under any brightness, contrast or mild blur. Pixels
//!    whose filter amplitude is a small fraction of the image's typical one (unlit
//!    regions: noise only) are not high-pixels.
//! 3. **Centre-high-pixel**: each 4-connected set of high-pixels is one projected pixel;
//!    the thesis takes the mean of its coordinates ([`CentreMethod::Centroid`]). By
//!    default ([`CentreMethod::PhasePlane`]) the centre is instead the point where both
//!    phases vanish, fitted by least squares to the phases of the set's pixels with the
//!    block's frequency vectors `v_a` as slopes: `phi_a(q) ≈ v_a · (q - c)`, i.e.
//!    `(Σ_q Σ_a v_a v_aᵀ) c = Σ_q Σ_a v_a (v_a · q - phi_a(q))`. It uses the continuous
//!    phase rather than the pixel grid, so it is sub-pixel accurate where the
//!    centroid of a few whole pixels is quantised.
//!
//! The two line sets of a block are put in a fixed order and sign — the first is the
//! one whose frequency vector is closer to the `x` axis, pointing to `+x`; the second
//! points to `+y` — so that neighbouring blocks agree and the lattice index of
//! [`crate::lattice`] runs `i` along `x`, `j` along `y`.

use imaging::Image;
use localphase::bank::{BankOptions, GaborBank};
use localphase::gabor::GaborParams;
use localphase::orientation::{BlockEstimate, OrientationOptions, estimate_orientation};
use ndarray::{Array2, ArrayView2, s};
use num_complex::Complex32;
use rayon::prelude::*;

use crate::contrast::{ContrastConfig, normalize_contrast};
use crate::error::{Error, Result, finite, non_negative, positive, validate_image};
use crate::spectrum::{SpectrumConfig, lattice_frequency};

/// How the centre-high-pixel of a set of high-pixels is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CentreMethod {
    /// Mean of the pixel coordinates of the set (the thesis, section 5.3.1).
    Centroid,
    /// Least-squares zero of both local phases over the set (default; sub-pixel).
    #[default]
    PhasePlane,
}

/// Which lattice frequencies [`locate`] searches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrequencySearch {
    /// Detect the lattice frequency `f0` from the capture's spectrum
    /// ([`crate::spectrum`]) and scale the thesis's search to it (default): coarse
    /// frequencies `f0 x {0.85, 1, 1.15}`, fine ones `f0 x 0.8 ... 1.2` in steps of
    /// `0.05 f0`, filter envelope `1.2 / f0` pixels, blocks of `max(32, 6 / f0)` pixels
    /// and a contrast window of about two periods. At `f0` = 0.2 cycles/pixel these are
    /// exactly the thesis's settings.
    Auto(SpectrumConfig),
    /// Use [`LocateConfig::contrast`] and [`LocateConfig::orientation`] as given (their
    /// defaults: the thesis's 0.16–0.24 cycles/pixel, 4–6 camera pixels per projector
    /// pixel).
    Fixed,
}

impl Default for FrequencySearch {
    fn default() -> Self {
        FrequencySearch::Auto(SpectrumConfig::default())
    }
}

/// Coarse frequencies of the automatic search, relative to the detected `f0`.
const AUTO_COARSE: [f64; 3] = [0.85, 1.0, 1.15];
/// Fine frequencies of the automatic search: `f0 (1 + k AUTO_FINE_STEP)`, `|k| <= AUTO_FINE_STEPS`.
const AUTO_FINE_STEP: f64 = 0.05;
const AUTO_FINE_STEPS: i32 = 4;
/// Filter envelope, periods (6 px at 0.2 cycles/pixel, the thesis's setting).
const AUTO_SIGMA_PERIODS: f64 = 1.2;
/// Blocks span at least this many periods, and at least the thesis's 32 pixels.
const AUTO_BLOCK_PERIODS: f64 = 6.0;
const MIN_BLOCK: usize = 32;
/// The contrast window spans about this many periods (11 px at 0.2 cycles/pixel).
const AUTO_CONTRAST_PERIODS: f64 = 2.0;
/// Highest frequency a filter is tuned to, cycles/pixel (below Nyquist).
const MAX_FILTER_FREQUENCY: f64 = 0.49;

/// Parameters of [`locate`].
#[derive(Debug, Clone, PartialEq)]
pub struct LocateConfig {
    /// Which lattice frequencies are searched. Default: detected from the spectrum.
    pub frequency: FrequencySearch,
    /// Local contrast normalisation (eq 5.3); with [`FrequencySearch::Auto`] its window
    /// follows the detected period.
    pub contrast: ContrastConfig,
    /// Block-wise orientation and frequency estimation; its defaults are the thesis's
    /// (blocks of 32 pixels, 8 directions, 0.17 / 0.2 / 0.23 cycles/pixel refined over
    /// 0.16–0.24): lattices of about 4–6 camera pixels per projector pixel. With
    /// [`FrequencySearch::Auto`] the frequencies, envelope and block size follow the
    /// detected period; the directions and their separation are used as given.
    pub orientation: OrientationOptions,
    /// Envelope standard deviation of the phase filters, in periods of the block's
    /// line set (`> 0`). Default 1: a few periods of support, narrow enough to follow
    /// a curved or tilted surface.
    pub phase_sigma: f64,
    /// Half-width of the phase interval that counts as "on a line", radians in
    /// `(0, pi)`. Default pi/2 (the thesis's `[-pi/2, pi/2]`).
    pub high_phase: f64,
    /// A pixel is a high-pixel only where both filter amplitudes reach this fraction of
    /// their 90th percentile over the image (`>= 0`). Default 0.25: unlit regions, where
    /// only noise is filtered, stay out.
    pub min_amplitude: f64,
    /// Fewest pixels in a set of high-pixels that counts as a projected pixel (`>= 1`).
    /// Default 2.
    pub min_area: usize,
    /// Smallest mean contrast-normalised intensity (eq 5.3, in local standard
    /// deviations) over a set of high-pixels. Default 0: a projected pixel is brighter
    /// than its surroundings, while the filters' ringing past the edge of the projection
    /// puts phase-0 "ghosts" on the dark side, below the local mean.
    pub min_contrast: f64,
    /// Centre computation. Default [`CentreMethod::PhasePlane`].
    pub centre: CentreMethod,
}

impl Default for LocateConfig {
    fn default() -> Self {
        Self {
            frequency: FrequencySearch::default(),
            contrast: ContrastConfig::default(),
            orientation: OrientationOptions::default(),
            phase_sigma: 1.0,
            high_phase: std::f64::consts::FRAC_PI_2,
            min_amplitude: 0.25,
            min_area: 2,
            min_contrast: 0.0,
            centre: CentreMethod::PhasePlane,
        }
    }
}

impl LocateConfig {
    /// The contrast and orientation settings for `captured`: as given, or scaled to
    /// the detected lattice frequency.
    fn search(&self, captured: ArrayView2<'_, f32>) -> Result<(ContrastConfig, OrientationOptions)> {
        let FrequencySearch::Auto(spectrum) = &self.frequency else {
            return Ok((self.contrast, self.orientation.clone()));
        };
        let mean = captured.mean().unwrap_or(0.0);
        let f0 = lattice_frequency(captured.mapv(|v| v - mean).view(), spectrum)?;
        let cycles = |f: f64| 2.0 * std::f64::consts::PI * f.min(MAX_FILTER_FREQUENCY);
        let period = 1.0 / f0;
        let window = 2 * (0.5 * AUTO_CONTRAST_PERIODS * period).round() as usize + 1;
        Ok((
            ContrastConfig {
                window,
                ..self.contrast
            },
            OrientationOptions {
                block_size: ((AUTO_BLOCK_PERIODS * period).ceil() as usize).max(MIN_BLOCK),
                coarse_omegas: AUTO_COARSE.iter().map(|r| cycles(r * f0)).collect(),
                fine_omegas: (-AUTO_FINE_STEPS..=AUTO_FINE_STEPS)
                    .map(|k| cycles(f0 * (1.0 + k as f64 * AUTO_FINE_STEP)))
                    .collect(),
                sigma: AUTO_SIGMA_PERIODS * period,
                ..self.orientation.clone()
            },
        ))
    }

    fn validate(&self) -> Result<()> {
        positive("phase_sigma", self.phase_sigma)?;
        if !(self.high_phase > 0.0 && self.high_phase < std::f64::consts::PI) {
            return Err(Error::InvalidParameter {
                name: "high_phase",
                value: self.high_phase,
                reason: "must be in (0, pi)",
            });
        }
        finite("min_contrast", self.min_contrast)?;
        non_negative("min_amplitude", self.min_amplitude)?;
        if self.min_area == 0 {
            return Err(Error::InvalidParameter {
                name: "min_area",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        Ok(())
    }
}

/// The two line sets of one block as frequency vectors, rad/pixel, in the canonical
/// order and sign (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineSets {
    /// Frequency vector `(v_x, v_y)` of the line set closer to the `x` axis, `v_x >= 0`.
    pub first: [f64; 2],
    /// Frequency vector of the other line set, `v_y >= 0`.
    pub second: [f64; 2],
}

impl LineSets {
    fn from_block(b: &BlockEstimate) -> Self {
        let v = |d: f64, w: f64| [w * d.cos(), w * d.sin()];
        let (a, c) = (
            v(b.primary.direction, b.primary.omega),
            v(b.secondary.direction, b.secondary.omega),
        );
        let along_x = |p: [f64; 2]| p[0].abs() / p[0].hypot(p[1]);
        let (mut first, mut second) = if along_x(a) >= along_x(c) { (a, c) } else { (c, a) };
        if first[0] < 0.0 {
            first = [-first[0], -first[1]];
        }
        if second[1] < 0.0 {
            second = [-second[0], -second[1]];
        }
        Self { first, second }
    }

    /// The lattice basis: the camera displacements `(a1, a2)` that advance the first
    /// (second) phase by one period and keep the other: `[v1ᵀ; v2ᵀ] [a1 a2] = 2 pi I`.
    /// `None` when the two sets are parallel.
    pub fn basis(&self) -> Option<[[f64; 2]; 2]> {
        let [p, q] = self.first;
        let [r, t] = self.second;
        let det = p * t - q * r;
        if det.abs() < f64::EPSILON {
            return None;
        }
        let k = 2.0 * std::f64::consts::PI / det;
        Some([[k * t, -k * r], [-k * q, k * p]])
    }

    /// Lattice coordinates (in periods) of a camera displacement `d`: `(v1 · d, v2 · d) / 2 pi`.
    pub fn lattice_offset(&self, d: [f64; 2]) -> [f64; 2] {
        let inv = 1.0 / (2.0 * std::f64::consts::PI);
        [
            inv * (self.first[0] * d[0] + self.first[1] * d[1]),
            inv * (self.second[0] * d[0] + self.second[1] * d[1]),
        ]
    }
}

/// One located projected pixel, before lattice indexing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectedPixel {
    /// Centre-high-pixel, camera pixel coordinates (`x` right, `y` down).
    pub x: f64,
    /// See `x`.
    pub y: f64,
    /// Number of high-pixels in the set.
    pub area: usize,
    /// The line sets of the block holding the centre.
    pub lines: LineSets,
}

/// What [`locate`] found.
#[derive(Debug, Clone)]
pub struct Localisation {
    /// The located projected pixels, in raster order of their first high-pixel.
    pub pixels: Vec<ProjectedPixel>,
    /// The high-pixel map (true: the pixel sees a projected pixel).
    pub high: Array2<bool>,
    /// The contrast-normalised image (eq 5.3).
    pub normalized: Image,
    /// Block size of [`Localisation::block_lines`], pixels.
    pub block_size: usize,
    /// Number of block columns.
    pub blocks_x: usize,
    /// The line sets of each block, row-major.
    pub block_lines: Vec<LineSets>,
}

impl Localisation {
    /// The line sets of the block holding camera pixel `(x, y)` (clamped to the image).
    pub fn lines_at(&self, x: f64, y: f64) -> Option<LineSets> {
        let (h, w) = self.high.dim();
        let col = (x.round().max(0.0) as usize).min(w.saturating_sub(1));
        let row = (y.round().max(0.0) as usize).min(h.saturating_sub(1));
        self.block_lines
            .get((row / self.block_size) * self.blocks_x + col / self.block_size)
            .copied()
    }

    /// The median lattice period over the blocks, camera pixels (the mean length of the
    /// two basis vectors).
    pub fn median_period(&self) -> Option<f64> {
        let mut p: Vec<f64> = self
            .block_lines
            .iter()
            .filter_map(|l| l.basis())
            .map(|[a, b]| 0.5 * (a[0].hypot(a[1]) + b[0].hypot(b[1])))
            .filter(|v| v.is_finite())
            .collect();
        if p.is_empty() {
            return None;
        }
        p.sort_by(f64::total_cmp);
        Some(p[p.len() / 2])
    }
}

/// The complex responses of one block's two phase filters over the block.
fn block_responses(
    img: ArrayView2<'_, f32>,
    b: &BlockEstimate,
    lines: &LineSets,
    sigma_periods: f64,
) -> Result<[Array2<Complex32>; 2]> {
    let (h, w) = img.dim();
    let params: Vec<GaborParams> = [lines.first, lines.second]
        .iter()
        .map(|v| {
            let omega = v[0].hypot(v[1]);
            let sigma = sigma_periods * 2.0 * std::f64::consts::PI / omega;
            GaborParams::oriented(omega, v[1].atan2(v[0]), sigma, sigma)
        })
        .collect();
    let bank = GaborBank::new(&params, BankOptions::default())?;
    let margin = bank.radii().iter().map(|&(a, c)| a.max(c)).max().unwrap_or(0) + 1;
    let (x0, y0) = (b.x0.saturating_sub(margin), b.y0.saturating_sub(margin));
    let (x1, y1) = (
        (b.x0 + b.width + margin).min(w),
        (b.y0 + b.height + margin).min(h),
    );
    let crop = img.slice(s![y0..y1, x0..x1]);
    let out = bank.filter(crop)?;
    let (ox, oy) = (b.x0 - x0, b.y0 - y0);
    let cut = |r: &Array2<Complex32>| r.slice(s![oy..oy + b.height, ox..ox + b.width]).to_owned();
    match out.as_slice() {
        [r1, r2] => Ok([cut(r1), cut(r2)]),
        _ => Err(Error::NoLattice(
            "the phase filter bank returned an unexpected number of responses",
        )),
    }
}

/// The `q`-quantile of the amplitudes of `r`.
fn amplitude_quantile(r: &Array2<Complex32>, q: f64) -> f32 {
    let mut a: Vec<f32> = r.iter().map(|z| z.norm()).collect();
    if a.is_empty() {
        return 0.0;
    }
    let k = ((a.len() - 1) as f64 * q).round() as usize;
    let (_, v, _) = a.select_nth_unstable_by(k, f32::total_cmp);
    *v
}

/// Filter amplitude (contrast-normalised units) below which an image has no structure
/// at all: a constant image filters to rounding noise.
const NO_RESPONSE: f32 = 1e-4;

/// Quantile of the filter amplitudes that [`LocateConfig::min_amplitude`] refers to.
const AMPLITUDE_REFERENCE_QUANTILE: f64 = 0.9;

/// Locates the projected pixels in a captured grey image (0..255 scale); see the
/// module docs. Errors: empty or non-finite image, invalid parameters, an image too
/// small for one block of the orientation estimate, no high-pixels at all.
pub fn locate(captured: ArrayView2<'_, f32>, config: &LocateConfig) -> Result<Localisation> {
    validate_image(captured, "captured image")?;
    config.validate()?;
    let (contrast, orientation) = config.search(captured)?;
    let normalized = normalize_contrast(captured, &contrast)?;
    let map = estimate_orientation(normalized.view(), &orientation)?;
    let block_lines: Vec<LineSets> = map.blocks.iter().map(LineSets::from_block).collect();
    let responses: Vec<[Array2<Complex32>; 2]> = map
        .blocks
        .par_iter()
        .zip(block_lines.par_iter())
        .map(|(b, l)| block_responses(normalized.view(), b, l, config.phase_sigma))
        .collect::<Result<_>>()?;

    let dim = captured.dim();
    let mut s1 = Array2::<Complex32>::zeros(dim);
    let mut s2 = Array2::<Complex32>::zeros(dim);
    for (b, [r1, r2]) in map.blocks.iter().zip(&responses) {
        let region = s![b.y0..b.y0 + b.height, b.x0..b.x0 + b.width];
        s1.slice_mut(region).assign(r1);
        s2.slice_mut(region).assign(r2);
    }
    let (ref1, ref2) = (
        amplitude_quantile(&s1, AMPLITUDE_REFERENCE_QUANTILE),
        amplitude_quantile(&s2, AMPLITUDE_REFERENCE_QUANTILE),
    );
    if ref1.min(ref2) <= NO_RESPONSE {
        return Err(Error::NoLattice(
            "the image has no structure at the lattice frequencies",
        ));
    }
    let (floor1, floor2) = (
        config.min_amplitude as f32 * ref1,
        config.min_amplitude as f32 * ref2,
    );
    let hp = config.high_phase as f32;
    let high = ndarray::Zip::from(&s1).and(&s2).map_collect(|a, b| {
        a.arg().abs() <= hp && b.arg().abs() <= hp && a.norm() >= floor1 && b.norm() >= floor2
    });

    let bs = orientation.block_size;
    let lines_of = |y: usize, x: usize| block_lines[(y / bs) * map.blocks_x + x / bs];
    let pixels = components(&high)
        .into_iter()
        .filter(|c| c.len() >= config.min_area)
        .filter(|c| {
            // a projected pixel's high-pixels cover about a quarter of its cell; a set
            // larger than a whole cell is not one (merged by noise, or no lattice)
            let &(y, x) = c.first().unwrap_or(&(0, 0));
            let cell = lines_of(y, x)
                .basis()
                .map_or(0.0, |[a, b]| (a[0] * b[1] - a[1] * b[0]).abs());
            (c.len() as f64) <= cell
        })
        .filter(|c| {
            let mean = c.iter().map(|&(y, x)| normalized[[y, x]] as f64).sum::<f64>() / c.len() as f64;
            mean >= config.min_contrast
        })
        .filter_map(|c| centre_of(&c, &s1, &s2, &lines_of, config.centre))
        .collect::<Vec<_>>();
    if pixels.is_empty() {
        return Err(Error::NoLattice(
            "no high-pixels: the image shows no projected lattice at the configured frequencies",
        ));
    }
    Ok(Localisation {
        pixels,
        high,
        normalized,
        block_size: bs,
        blocks_x: map.blocks_x,
        block_lines,
    })
}

/// The 4-connected components of `mask`, each as its `(row, col)` pixels.
fn components(mask: &Array2<bool>) -> Vec<Vec<(usize, usize)>> {
    let (h, w) = mask.dim();
    let mut seen = Array2::<bool>::from_elem((h, w), false);
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for ((y, x), &m) in mask.indexed_iter() {
        if !m || seen[[y, x]] {
            continue;
        }
        seen[[y, x]] = true;
        stack.push((y, x));
        let mut comp = Vec::new();
        while let Some((cy, cx)) = stack.pop() {
            comp.push((cy, cx));
            let nbrs = [
                (cy.wrapping_sub(1), cx),
                (cy + 1, cx),
                (cy, cx.wrapping_sub(1)),
                (cy, cx + 1),
            ];
            for (ny, nx) in nbrs {
                if ny < h && nx < w && mask[[ny, nx]] && !seen[[ny, nx]] {
                    seen[[ny, nx]] = true;
                    stack.push((ny, nx));
                }
            }
        }
        out.push(comp);
    }
    out
}

/// The centre-high-pixel of one component.
fn centre_of(
    comp: &[(usize, usize)],
    s1: &Array2<Complex32>,
    s2: &Array2<Complex32>,
    lines_of: &dyn Fn(usize, usize) -> LineSets,
    method: CentreMethod,
) -> Option<ProjectedPixel> {
    let n = comp.len() as f64;
    let (sy, sx) = comp
        .iter()
        .fold((0.0, 0.0), |(a, b), &(y, x)| (a + y as f64, b + x as f64));
    let (cx, cy) = (sx / n, sy / n);
    let lines = lines_of(cy.round() as usize, cx.round() as usize);
    let (x, y) = match method {
        CentreMethod::Centroid => (cx, cy),
        CentreMethod::PhasePlane => {
            // normal equations of phi_a(q) = v_a · (q - c), over both line sets
            let (mut m, mut r) = ([[0.0f64; 2]; 2], [0.0f64; 2]);
            for &(py, px) in comp {
                let l = lines_of(py, px);
                for (v, s) in [(l.first, s1), (l.second, s2)] {
                    let phi = s[[py, px]].arg() as f64;
                    let proj = v[0] * px as f64 + v[1] * py as f64 - phi;
                    m[0][0] += v[0] * v[0];
                    m[0][1] += v[0] * v[1];
                    m[1][1] += v[1] * v[1];
                    r[0] += v[0] * proj;
                    r[1] += v[1] * proj;
                }
            }
            let det = m[0][0] * m[1][1] - m[0][1] * m[0][1];
            if det.abs() <= f64::EPSILON * (m[0][0] * m[1][1]).abs().max(1.0) {
                (cx, cy)
            } else {
                let x = (m[1][1] * r[0] - m[0][1] * r[1]) / det;
                let y = (m[0][0] * r[1] - m[0][1] * r[0]) / det;
                // a fit outside its own set (a wrapped phase) falls back to the centroid
                if (x - cx).abs() <= 1.0 + n.sqrt() && (y - cy).abs() <= 1.0 + n.sqrt() {
                    (x, y)
                } else {
                    (cx, cy)
                }
            }
        }
    };
    Some(ProjectedPixel {
        x,
        y,
        area: comp.len(),
        lines,
    })
}
