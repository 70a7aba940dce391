//! Local shifts from Gabor phase differences: the filters of a frequency stage, the
//! measurement grid and the constraints one iteration contributes to the fit.

use imaging::geometry::{Model, Transform};
use localphase::bank::{BankOptions, GaborBank};
use localphase::gabor::GaborParams;
use localphase::phase::arg_into;
use ndarray::{Array2, ArrayView2, Axis};
use num_complex::Complex32;
use rayon::prelude::*;

use crate::error::Result;
use crate::motion::{Frame, MAX_DOF, jacobian};

use super::{FrequencyMode, PhaseConfig};

/// One local-shift constraint `a · δ(x; p) = b` with weight `w`, stored as its
/// linearised row `a · ∂δ/∂p` (normalised frame) and `b` in normalised units.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Obs {
    pub(super) row: [f32; MAX_DOF],
    pub(super) b: f32,
    pub(super) w: f32,
}

/// The constraint `(ax, ay) · δ = b` (pixels) at a point whose model Jacobian rows
/// (normalised frame) are `(jx, jy)`; `s` is the frame's pixel scale.
#[inline]
fn make_obs(jac: &([f32; MAX_DOF], [f32; MAX_DOF]), ax: f32, ay: f32, b: f32, w: f32, s: f32) -> Obs {
    let mut row = [0.0f32; MAX_DOF];
    for ((r, &jx), &jy) in row.iter_mut().zip(&jac.0).zip(&jac.1) {
        *r = ax * jx + ay * jy;
    }
    Obs { row, b: b / s, w }
}

/// One filter of a stage: its bank index, unit direction and frequency magnitude.
#[derive(Debug, Clone, Copy)]
pub(super) struct FilterInfo {
    ux: f32,
    uy: f32,
    omega: f32,
}

/// The reference side of a stage: its responses and what is derived from them once.
pub(super) struct StageRef {
    pub(super) bank: GaborBank,
    pub(super) info: Vec<FilterInfo>,
    /// Direction group of each filter (filters of one direction, ascending ω).
    group: Vec<usize>,
    resp: Vec<Array2<Complex32>>,
    /// Local frequency vector `(∂φ/∂x, ∂φ/∂y)` of each reference response, on the
    /// measurement grid (`grid.ny x grid.nx`).
    freq: Vec<Array2<[f32; 2]>>,
    /// Amplitude threshold per filter.
    thresh: Vec<f32>,
    radius: usize,
    pub(super) grid: Grid,
}

/// The pixels local shifts are measured on: `(first + i stride, first + j stride)`
/// for `i < nx`, `j < ny`, every one at least the filter radius from the border.
#[derive(Debug, Clone, Copy)]
pub(super) struct Grid {
    first: usize,
    pub(super) stride: usize,
    ny: usize,
    nx: usize,
}

impl Grid {
    fn new((rows, cols): (usize, usize), radius: usize, stride: usize) -> Self {
        let first = radius.max(1).div_ceil(stride) * stride;
        let count = |n: usize| {
            let end = n.saturating_sub(radius.max(1));
            if end > first {
                (end - first).div_ceil(stride)
            } else {
                0
            }
        };
        Self {
            first,
            stride,
            ny: count(rows),
            nx: count(cols),
        }
    }

    #[inline]
    fn pixel(&self, i: usize) -> usize {
        self.first + i * self.stride
    }

    fn points(&self) -> usize {
        self.ny * self.nx
    }
}

/// Levels with more pixels than this use [`PhaseConfig::sample_stride`].
const STRIDE_MIN_PIXELS: usize = 128 * 128;

/// Filter directions per frequency of each mode.
fn dirs_per_frequency(mode: FrequencyMode) -> usize {
    match mode {
        FrequencyMode::AxisPairs => 2,
        FrequencyMode::Arbitrary => 4,
    }
}

fn stage_filters(freqs: &[f64], cfg: &PhaseConfig) -> (Vec<GaborParams>, Vec<FilterInfo>) {
    let mut params = Vec::new();
    let mut info = Vec::new();
    let dirs: &[f64] = match cfg.mode {
        FrequencyMode::AxisPairs => &[0.0, std::f64::consts::FRAC_PI_2],
        FrequencyMode::Arbitrary => &[
            0.0,
            std::f64::consts::FRAC_PI_4,
            std::f64::consts::FRAC_PI_2,
            3.0 * std::f64::consts::FRAC_PI_4,
        ],
    };
    let mut sorted = freqs.to_vec();
    sorted.sort_by(f64::total_cmp);
    for &w in &sorted {
        for &d in dirs {
            let p = if d == 0.0 {
                GaborParams {
                    sigma_y: cfg.sigma_across,
                    ..GaborParams::along_x(w, cfg.sigma)
                }
            } else if d == std::f64::consts::FRAC_PI_2 {
                GaborParams {
                    sigma_x: cfg.sigma_across,
                    ..GaborParams::along_y(w, cfg.sigma)
                }
            } else {
                GaborParams::oriented(w, d, cfg.sigma, cfg.sigma_across)
            };
            params.push(p);
            info.push(FilterInfo {
                ux: d.cos() as f32,
                uy: d.sin() as f32,
                omega: w as f32,
            });
        }
    }
    (params, info)
}

/// Local frequency vector of a response on the grid: the phase advance between the
/// neighbours on either side along x and along y, halved.
fn local_frequency(s: &Array2<Complex32>, grid: &Grid) -> Array2<[f32; 2]> {
    let mut out = Array2::from_elem((grid.ny, grid.nx), [0.0f32; 2]);
    let nx = grid.nx;
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each_init(
            || (vec![0.0f32; 2 * nx], vec![0.0f32; 2 * nx], vec![0.0f32; 2 * nx]),
            |(re, im, a), (j, mut row)| {
                let y = grid.pixel(j);
                for i in 0..nx {
                    let x = grid.pixel(i);
                    // the grid keeps every neighbour inside (radius >= 1)
                    if let (Some(&l), Some(&r), Some(&u), Some(&d)) = (
                        s.get([y, x - 1]),
                        s.get([y, x + 1]),
                        s.get([y - 1, x]),
                        s.get([y + 1, x]),
                    ) {
                        let (zx, zy) = (r * l.conj(), d * u.conj());
                        (re[2 * i], im[2 * i], re[2 * i + 1], im[2 * i + 1]) = (zx.re, zx.im, zy.re, zy.im);
                    }
                }
                arg_into(re, im, a);
                for (v, p) in row.iter_mut().zip(a.chunks_exact(2)) {
                    *v = [0.5 * p[0], 0.5 * p[1]];
                }
            },
        );
    out
}

/// RMS amplitude of a response over the grid.
fn rms_amplitude(s: &Array2<Complex32>, grid: &Grid) -> f32 {
    let sum: f64 = (0..grid.ny)
        .into_par_iter()
        .map(|j| {
            let y = grid.pixel(j);
            (0..grid.nx)
                .filter_map(|i| s.get([y, grid.pixel(i)]))
                .map(|v| v.norm_sqr() as f64)
                .sum::<f64>()
        })
        .sum();
    let n = grid.points();
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt() as f32
    }
}

pub(super) fn prepare_stage(
    reference: ArrayView2<'_, f32>,
    freqs: &[f64],
    cfg: &PhaseConfig,
) -> Result<StageRef> {
    let (params, info) = stage_filters(freqs, cfg);
    let bank = GaborBank::new(
        &params,
        BankOptions {
            truncate: cfg.truncate,
            ..BankOptions::default()
        },
    )?;
    let radius = bank.radii().iter().map(|&(a, b)| a.max(b)).max().unwrap_or(0);
    let resp = bank.filter(reference)?;
    let (rows, cols) = reference.dim();
    let stride = if rows * cols > STRIDE_MIN_PIXELS {
        cfg.sample_stride
    } else {
        1
    };
    let grid = Grid::new((rows, cols), radius, stride);
    let freq = resp.iter().map(|s| local_frequency(s, &grid)).collect();
    let thresh = resp
        .iter()
        .map(|s| cfg.min_amplitude as f32 * rms_amplitude(s, &grid))
        .collect();
    let group = (0..info.len())
        .map(|k| k % dirs_per_frequency(cfg.mode))
        .collect();
    Ok(StageRef {
        bank,
        info,
        group,
        resp,
        freq,
        thresh,
        radius,
        grid,
    })
}

/// Per-thread buffers of the observation loop: for every filter and grid pixel of a
/// row, the squared amplitudes and the phase difference (computed from `re`, `im`,
/// the components of `s_w s_r*`).
#[derive(Default)]
struct RowScratch {
    ar2: Vec<f32>,
    aw2: Vec<f32>,
    re: Vec<f32>,
    im: Vec<f32>,
    dphi: Vec<f32>,
}

impl RowScratch {
    /// Sizes the buffers for `n` values; every value is written before it is read.
    fn resize(&mut self, n: usize) {
        for v in [
            &mut self.ar2,
            &mut self.aw2,
            &mut self.re,
            &mut self.im,
            &mut self.dphi,
        ] {
            v.resize(n, 0.0);
        }
    }
}

/// One row of one filter's data, for the observation loop.
struct FilterRow<'a> {
    /// Reference and warped responses on the image row.
    sr: &'a [Complex32],
    sw: &'a [Complex32],
    /// Local frequency on the grid row.
    freq: &'a [[f32; 2]],
    /// Squared amplitude threshold of the reference response.
    th2: f32,
    /// Squared contrast of the warped response relative to the reference's
    /// ([`contrast_ratios`]).
    rho2: f32,
    info: FilterInfo,
    group: usize,
}

/// `v.round()` for the small phase-turn counts of unwrapping, without the libm call
/// `f32::round` is on x86-64 CPUs without SSE4.1 (`|v| < 2^31`).
#[inline]
fn round_small(v: f32) -> f32 {
    ((v.abs() + 0.5) as i32 as f32).copysign(v)
}

/// Fewest grid points whose amplitude ratio [`contrast_ratios`] reads; with fewer the
/// ratio is taken as one.
const MIN_RATIO_POINTS: usize = 16;

/// The overlap of one iteration: grid point `(x, y)` of the reference counts if its
/// image `H (x, y)` keeps the filter support inside the moving image.
struct Overlap<'a> {
    h: &'a Transform,
    margin: f64,
    mw: f64,
    mh: f64,
}

impl Overlap<'_> {
    fn new<'a>(h: &'a Transform, radius: usize, mov_dim: (usize, usize)) -> Overlap<'a> {
        // keep the filter support inside the reference and the warped support inside
        // the moving image
        let margin = radius as f64 + 2.0;
        Overlap {
            h,
            margin,
            mw: mov_dim.1 as f64 - 1.0 - margin,
            mh: mov_dim.0 as f64 - 1.0 - margin,
        }
    }

    #[inline]
    fn contains(&self, x: usize, y: usize) -> bool {
        match self.h.try_apply(x as f64, y as f64) {
            Some((u, v)) => u >= self.margin && v >= self.margin && u <= self.mw && v <= self.mh,
            None => false,
        }
    }
}

/// Per filter, the squared contrast of the warped response relative to the
/// reference's, `ρ_k² = median |s_w|² / |s_r|²` over the overlap's grid points where
/// the reference response is above its threshold, written into `scratch.rho2`.
///
/// Images related by an affine intensity change `a I + b` (exposure, contrast,
/// haze) have `|s_w| = |a| |s_r|` for the zero-mean filters, and a difference of
/// blur scales each frequency's amplitude by the ratio of the transfer functions.
/// The confidence test (eq 3.5) and the warped amplitude threshold compare
/// amplitudes after dividing out `ρ_k`, so they reject what differs locally
/// (occlusion, noise, phase singularities), not a difference of contrast the whole
/// overlap shares. The median ignores locally differing parts up to half the
/// overlap; images of equal contrast give `ρ_k ≈ 1`. The ratio is a property of the
/// pair, not of the alignment (unaligned texture of the same statistics gives the
/// same median), so it is measured once per stage, at its first iteration.
fn contrast_ratios(
    st: &StageRef,
    warped: &[Array2<Complex32>],
    overlap: &Overlap<'_>,
    scratch: &mut ObserveScratch,
) {
    let grid = st.grid;
    let n_f = st.resp.len().min(warped.len());
    scratch.ratios.resize_with(n_f, Vec::new);
    for r in &mut scratch.ratios {
        r.clear();
    }
    let th2: Vec<f32> = (0..n_f)
        .map(|k| st.thresh.get(k).map_or(0.0, |t| t * t))
        .collect();
    for j in 0..grid.ny {
        let y = grid.pixel(j);
        for i in 0..grid.nx {
            let x = grid.pixel(i);
            if !overlap.contains(x, y) {
                continue;
            }
            for (k, ((sr, sw), out)) in st.resp.iter().zip(warped).zip(&mut scratch.ratios).enumerate() {
                let (Some(r), Some(w), Some(&t2)) =
                    (sr.get([y, x]), sw.get([y / grid.stride, x]), th2.get(k))
                else {
                    continue;
                };
                let ar2 = r.norm_sqr();
                if ar2 > t2 && ar2 > 0.0 {
                    out.push(w.norm_sqr() / ar2);
                }
            }
        }
    }
    scratch.rho2.clear();
    for r in &mut scratch.ratios {
        let rho = if r.len() < MIN_RATIO_POINTS {
            1.0
        } else {
            let mid = r.len() / 2;
            *r.select_nth_unstable_by(mid, f32::total_cmp).1
        };
        scratch
            .rho2
            .push(if rho.is_finite() && rho > 0.0 { rho } else { 1.0 });
    }
}

/// Reusable buffers of [`observe`], and the contrast ratios of the current stage.
#[derive(Default)]
pub(super) struct ObserveScratch {
    ratios: Vec<Vec<f32>>,
    rho2: Vec<f32>,
}

impl ObserveScratch {
    /// Forgets the contrast ratios: the next [`observe`] measures them again (at the
    /// start of a stage, whose filters differ).
    pub(super) fn new_stage(&mut self) {
        self.rho2.clear();
    }
}

/// Builds the constraints of one iteration into `obs` (cleared first).
#[allow(clippy::too_many_arguments)]
pub(super) fn observe(
    st: &StageRef,
    warped: &[Array2<Complex32>],
    h: &Transform,
    mov_dim: (usize, usize),
    frame: &Frame,
    model: Model,
    cfg: &PhaseConfig,
    scratch: &mut ObserveScratch,
    obs: &mut Vec<Obs>,
) {
    let sc = frame.s as f32;
    let grid = st.grid;
    let overlap = Overlap::new(h, st.radius, mov_dim);
    if scratch.rho2.len() != st.info.len() {
        contrast_ratios(st, warped, &overlap, scratch);
    }
    let rho2 = &scratch.rho2;
    let band = cfg.band as f32;
    let max_phase = cfg.max_phase as f32;
    let min_conf2 = (cfg.min_confidence * cfg.min_confidence) as f32;
    let unwrap_tol = cfg.unwrap_tolerance as f32;
    const TAU: f32 = std::f32::consts::TAU;
    let n_f = st.info.len();
    let per_row: Vec<Vec<Obs>> = (0..grid.ny)
        .into_par_iter()
        .map_init(RowScratch::default, |scr: &mut RowScratch, j| {
            let y = grid.pixel(j);
            let mut out = Vec::with_capacity(2 * grid.nx);
            // this row of every filter's data, looked up once
            let rows: Vec<FilterRow<'_>> = (0..n_f)
                .filter_map(|k| {
                    Some(FilterRow {
                        sr: st.resp.get(k)?.row(y).to_slice()?,
                        sw: warped.get(k)?.row(y / grid.stride).to_slice()?,
                        freq: st.freq.get(k)?.row(j).to_slice()?,
                        th2: st.thresh.get(k)? * st.thresh.get(k)?,
                        rho2: *rho2.get(k)?,
                        info: *st.info.get(k)?,
                        group: *st.group.get(k)?,
                    })
                })
                .collect();
            if rows.len() != n_f {
                return out;
            }
            // First, branch-free over the row: squared amplitudes and phase difference
            // of every filter at every grid pixel (independent evaluations the CPU can
            // overlap); then the accept/unwrap decisions per pixel.
            let nx = grid.nx;
            scr.resize(n_f * nx);
            for (k, fr) in rows.iter().enumerate() {
                for i in 0..nx {
                    let x = grid.pixel(i);
                    // a pixel outside the responses (not on a valid grid) reads zero
                    // amplitude and is rejected
                    let (sr, sw) = match (fr.sr.get(x), fr.sw.get(x)) {
                        (Some(&sr), Some(&sw)) => (sr, sw),
                        _ => (Complex32::new(0.0, 0.0), Complex32::new(0.0, 0.0)),
                    };
                    let z = sw * sr.conj();
                    let at = k * nx + i;
                    scr.ar2[at] = sr.norm_sqr();
                    scr.aw2[at] = sw.norm_sqr();
                    scr.re[at] = z.re;
                    scr.im[at] = z.im;
                }
            }
            arg_into(&scr.re, &scr.im, &mut scr.dphi);
            for i in 0..grid.nx {
                let x = grid.pixel(i);
                if !overlap.contains(x, y) {
                    continue;
                }
                // running shift estimate per direction, for unwrapping the higher
                // frequencies against the lower ones (filters come in ascending ω)
                let mut acc_d = [0.0f32; 4];
                let mut acc_w = [0.0f32; 4];
                let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
                // Every test is evaluated and a rejected filter gets weight zero: the
                // outcomes are data-dependent, and branches on them mispredict.
                for (k, fr) in rows.iter().enumerate() {
                    let at = k * nx + i;
                    let (Some(&[fx, fy]), Some(&ar2), Some(&aw2), Some(&dphi0), Some(g)) = (
                        fr.freq.get(i),
                        scr.ar2.get(at),
                        scr.aw2.get(at),
                        scr.dphi.get(at),
                        (fr.group < acc_w.len()).then_some(fr.group),
                    ) else {
                        continue;
                    };
                    // squared amplitudes: the tests and the weight need no roots;
                    // the tests compare the warped amplitude with the overlap's
                    // contrast divided out
                    let th2 = fr.th2;
                    let awn2 = aw2 / fr.rho2;
                    let (lo2, hi2) = if ar2 <= awn2 { (ar2, awn2) } else { (awn2, ar2) };
                    // local frequency along the filter direction
                    let om = fx * fr.info.ux + fy * fr.info.uy;
                    let w0 = fr.info.omega;
                    // unwrap against the lower frequencies of this direction, if any
                    let has = acc_w[g] > 0.0;
                    let pred = if has { om * acc_d[g] / acc_w[g] } else { 0.0 };
                    let dphi = dphi0 + TAU * round_small((pred - dphi0) / TAU);
                    let phase_ok = if has {
                        (dphi - pred).abs() <= unwrap_tol
                    } else {
                        dphi.abs() <= max_phase
                    };
                    // amplitudes above threshold; confidence r = min(|s_r|/|s_w'|,
                    // |s_w'|/|s_r|) with s_w' = s_w / ρ, compared squared; local
                    // frequency within the band
                    let ok = (ar2 > th2)
                        & (awn2 > th2)
                        & (lo2 >= min_conf2 * hi2)
                        & (om > (1.0 - band) * w0)
                        & (om < (1.0 + band) * w0)
                        & phase_ok;
                    // the inverse variance of Δφ under white noise, as in eq 3.5's
                    // weight r |s_r| |s_w| = min(|s_r|², |s_w|²): the raw amplitudes
                    let wgt = if ok { ar2.min(aw2) } else { 0.0 };
                    // shift along the filter direction (times ω² w), for the next filter
                    acc_d[g] += wgt * om * dphi;
                    acc_w[g] += wgt * om * om;
                    // the constraint ∇φ · d = Δφ with inverse-variance weight |s|²
                    a11 += wgt * fx * fx;
                    a12 += wgt * fx * fy;
                    a22 += wgt * fy * fy;
                    b1 += wgt * fx * dphi;
                    b2 += wgt * fy * dphi;
                }
                let (xn, yn) = frame.to_norm(x as f64, y as f64);
                let (jx, jy) = jacobian(model, xn, yn);
                let jac = (jx.map(|v| v as f32), jy.map(|v| v as f32));
                // The pixel's 2x2 normal equations A d = b, entered into the global
                // fit as the two rows of its Cholesky factor (L^T d = L^-1 b), which
                // carries exactly the same information as the individual filters.
                if a11 <= 0.0 && a22 <= 0.0 {
                    continue;
                }
                let (swap, a11, a12, a22, b1, b2) = if a11 >= a22 {
                    (false, a11, a12, a22, b1, b2)
                } else {
                    (true, a22, a12, a11, b2, b1)
                };
                let l11 = a11.sqrt();
                let l21 = a12 / l11;
                let l22sq = a22 - l21 * l21;
                let z1 = b1 / l11;
                let n1 = (l11 * l11 + l21 * l21).sqrt();
                let (d1x, d1y) = if swap {
                    (l21 / n1, l11 / n1)
                } else {
                    (l11 / n1, l21 / n1)
                };
                out.push(make_obs(&jac, d1x, d1y, z1 / n1, n1 * n1, sc));
                // Relative size below which the second direction is unconstrained at
                // this pixel (aperture problem): only the first row is kept.
                const APERTURE_RTOL: f32 = 1e-3;
                if l22sq > APERTURE_RTOL * a11 {
                    let l22 = l22sq.sqrt();
                    let z2 = (b2 - l21 * z1) / l22;
                    let (d2x, d2y) = if swap { (1.0, 0.0) } else { (0.0, 1.0) };
                    out.push(make_obs(&jac, d2x, d2y, z2 / l22, l22 * l22, sc));
                }
            }
            out
        })
        .collect();
    obs.clear();
    for v in per_row {
        obs.extend_from_slice(&v);
    }
}
