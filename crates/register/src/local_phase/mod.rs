//! Local-phase registration: Algorithm 1 of the thesis (sections 3.5.1–3.5.3).
//!
//! 1. **Coarse initialisation** ([`Init`]): sub-pixel phase correlation (translation),
//!    Fourier–Mellin (similarity) or corner features with RANSAC on a coarse pyramid
//!    level ([`PhaseConfig::init_max_side`]), or the identity. It runs on the images
//!    divided by their local mean (as the filters see them) and, when it finds nothing
//!    there, on the images as given: on the `large` registration set of `cargo xtask
//!    tables` (any rotation, shifts up to a quarter of the side) the normalised images
//!    alone left Fourier–Mellin without a peak on 3 of the 20 affine pairs, the images
//!    as given on 1. When the configured initialisation finds nothing either way,
//!    [`PhaseConfig::init_fallback`] (Fourier–Mellin) is tried before the identity.
//! 2. **Repeat**, coarse to fine over an image pyramid:
//!    - warp the moving image into the reference frame with the current estimate,
//!      `w(x) = moving(H x)` (bicubic);
//!    - filter `w` and the reference with a bank of complex, zero-mean Gabor filters
//!      (`localphase`, eq 3.4);
//!    - the phase difference `Δφ_k = arg(s_w s_r*)` of a filter with frequency
//!      `(ω, 0)` gives the local shift `Δx_k = Δφ_k / ω_k(x)` (Fig 3.2, eq 3.7), and
//!      `(0, ω)` filters give `Δy_k` ([`FrequencyMode::AxisPairs`], section 3.5.1,
//!      second scenario, the default). `ω_k(x)` is the *local* frequency of the
//!      reference response, `∇φ_k ≈ (arg(s[x+1] s[x-1]*), arg(s[y+1] s[y-1]*)) / 2`,
//!      which equals the nominal frequency for a pure sinusoid on the axis. Each
//!      filter contributes the constraint `∇φ_k · (Δx, Δy) = Δφ_k`; when `∇φ_k` lies on
//!      the filter's axis this is exactly `Δx_k = Δφ_k / ω_k`, and off-axis content
//!      (diagonal structure seen by an `(ω, 0)` filter) no longer stalls the
//!      iteration;
//!    - frequencies are combined with the confidence weights `w_k = r_k |s_r| |s_w|`,
//!      where `r_k` is the confidence of eq 3.5, `min(|s_r|/|s_w|, |s_w|/|s_r|)`, and
//!      the amplitudes make it the inverse variance of `Δφ_k` under white noise: for
//!      filters of one axis this is the confidence-weighted average
//!      `Δx = Σ w_k ω_k² Δx_k / Σ w_k ω_k²`. The per-pixel 2x2 normal equations enter
//!      the global fit through their Cholesky factor, which carries exactly the same
//!      information; a pixel that constrains only one direction (an edge) keeps
//!      that one row;
//!    - within a stage the filters are taken in ascending frequency and each higher
//!      frequency's phase difference is unwrapped against the shift the lower ones
//!      measured at that pixel;
//!    - a filter is rejected at a pixel if either amplitude is below
//!      [`PhaseConfig::min_amplitude`] times that filter's RMS response, if `r_k` is
//!      below [`PhaseConfig::min_confidence`] (both tests with the warped amplitude
//!      divided by the filter's contrast ratio over the overlap, see *Illumination*
//!      below), if `|Δφ_k|` exceeds
//!      [`PhaseConfig::max_phase`] (a possible phase wrap) or if the local frequency
//!      leaves the filter's band (a phase singularity); pixels without any accepted
//!      filter, and pixels whose filter support reaches the image border or the part
//!      of `w` that came from outside the moving image, are dropped;
//!    - the local shifts, as point correspondences, are fitted by weighted least
//!      squares (`faer`) to the model increment `D(p)` ([`crate::motion`]; linear for
//!      translation/similarity/affine, the Gauss–Newton linearisation for projective),
//!      reweighted by Huber or Tukey weights of the standardised residuals (IRLS), and
//!      the estimate is updated `H ← H D(p)⁻¹`;
//!    - frequencies run low → high ([`PhaseConfig::stages`], section 3.5.2): a stage
//!      ends when its update falls below [`PhaseConfig::stage_tolerance`];
//!    - **until** the update at the last stage of the finest level moves no image
//!      corner by more than [`PhaseConfig::tolerance`] pixels.
//!
//! [`FrequencyMode::Arbitrary`] is the first scenario of 3.5.1 / section 3.7.2:
//! filters at four orientations (0°, 45°, 90°, 135°), and at each pixel `(Δx, Δy)`
//! solves `ω_k · (Δx, Δy) = Δφ_k` in the least-squares sense over all accepted filters.
//!
//! Safeguards (never a silent wrong answer): a coarse level without usable texture is
//! skipped; a level whose iterations wander beyond any capture range is discarded; a
//! result with less than [`PhaseConfig::min_overlap`] overlap or an absurd scale is an
//! error; a failed run is retried from every other initialisation (the last of them
//! corner features matched by RANSAC, [`Init::Features`]), and a converged one
//! under which the images do not match (correlation below
//! [`PhaseConfig::second_opinion_correlation`]) is compared with runs from them; of
//! the runs that converge, the best-correlated fit wins; periodic texture in either
//! image, whose registration is only defined modulo its period, is refused
//! ([`PhaseConfig::max_periodicity`]).
//!
//! Illumination: the zero-mean filters ignore a locally constant offset, and phase
//! ignores a locally constant gain (section 3.6.3). Beyond the thesis, each image is
//! first divided by its own local mean ([`PhaseConfig::illumination_sigma`]), which
//! cancels any smooth gain field to first order, so that confidence (an amplitude
//! ratio) and the noise weights are not distorted by the gain either. A change of
//! contrast the local mean does not carry — an offset with it (`a I + b`: exposure
//! above a black level, haze), or a different blur — still scales every amplitude of
//! a filter by the same factor `ρ_k`; it is measured per filter and stage as the
//! median ratio of the warped to the reference amplitude over the overlap, and the
//! confidence and amplitude tests compare `|s_w| / ρ_k` with `|s_r|`. Eq 3.5 as the
//! thesis states it rejects a pixel whenever the two amplitudes differ by more than
//! `1 / min_confidence`, so a global contrast difference of that size rejects
//! nearly all of them: on the `contrast` set of `cargo xtask tables` (one image of
//! each pair at 0.2–0.5 of the other's contrast) the plain test failed 12 of the 40
//! pairs and gave a median error of 0.09 px on the rest (a build without `ρ_k`);
//! with it none fails and the median is 0.0087 px, the `noise` set's at σ 3–4
//! (`docs/results/registration.md`; noise σ 1 at a fifth to half the contrast).

mod config;
mod fit;
mod illumination;
mod level;
mod observe;

pub use config::{FrequencyMode, Init, PhaseConfig, Robust};

use imaging::geometry::{Model, Transform};
use ndarray::ArrayView2;

use crate::error::{Error, Result};
use crate::motion::project_to_model;
use crate::phasecorr::aligned_correlation;
use crate::pyramid::{Pyramid, from_level, level_count, to_level};

use illumination::normalise_illumination;
use level::solve_level;

/// Step 1: the coarse initial estimate on the initialisation level `level` of the
/// pyramids, of the images as the filters see them (`normalised`: divided by their
/// local mean) or, failing that, of the images as given (`raw`, reduced to that level:
/// the normalisation that suits the filters can flatten what the spectral methods
/// read, such as Fourier–Mellin's log-polar magnitudes). Without an estimate, the
/// identity.
///
/// When the configured initialisation finds nothing either way,
/// [`PhaseConfig::init_fallback`] is tried the same way before the identity.
fn initialise(
    normalised: (ArrayView2<'_, f32>, ArrayView2<'_, f32>),
    raw: (ArrayView2<'_, f32>, ArrayView2<'_, f32>),
    level: usize,
    model: Model,
    cfg: &crate::Config,
) -> Result<Transform> {
    let reduce = |img: ArrayView2<'_, f32>| {
        (0..level).fold(img.to_owned(), |i, _| crate::pyramid::downsample(i.view()))
    };
    let reduced = std::cell::OnceCell::new();
    let estimate = |init: Init| {
        coarse_estimate(normalised.0, normalised.1, model, init, cfg).or_else(|| {
            let (r, m) = reduced.get_or_init(|| (reduce(raw.0), reduce(raw.1)));
            coarse_estimate(r.view(), m.view(), model, init, cfg)
        })
    };
    let fallback = cfg.phase.init_fallback.filter(|&f| f != cfg.phase.init);
    let t = estimate(cfg.phase.init)
        .or_else(|| fallback.and_then(estimate))
        .unwrap_or_else(Transform::identity);
    project_to_model(&t, model)
}

/// The initialisation `init` on `reference`/`moving` (one pyramid level), if it
/// finds one. A weak correlation peak or an implausibly large shift (more than half
/// the smaller side, which a correlation cannot tell from the opposite shift) gives
/// none rather than seeding the iteration with noise.
fn coarse_estimate(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    model: Model,
    init: Init,
    cfg: &crate::Config,
) -> Option<Transform> {
    let (rows, cols) = reference.dim();
    let max_shift = MAX_INIT_SHIFT * rows.min(cols) as f64;
    let min_peak = cfg.phase.init_min_peak;
    let coarse = |pc: &crate::phasecorr::PhaseCorrConfig| crate::phasecorr::PhaseCorrConfig {
        upsample: cfg.phase.init_upsample,
        refinements: cfg.phase.init_refinements,
        ..*pc
    };
    let found = match init {
        Init::Identity => None,
        Init::PhaseCorrelation => {
            crate::phasecorr::register_translation(reference, moving, &coarse(&cfg.phasecorr)).ok()
        }
        Init::FourierMellin => {
            let fmt = crate::fmt::FmtConfig {
                phasecorr: coarse(&cfg.fmt.phasecorr),
                ..cfg.fmt
            };
            crate::fmt::register_similarity(reference, moving, &fmt).ok()
        }
        // a consensus of point matches has no correlation peak; RANSAC's own inlier
        // test stands for the peak test
        Init::Features => crate::ransac::register_ransac(reference, moving, model, &cfg.ransac)
            .ok()
            .map(|r| (r.transform, 1.0)),
    };
    let (t, peak) = found?;
    let (cx, cy) = ((cols as f64 - 1.0) * 0.5, (rows as f64 - 1.0) * 0.5);
    let (u, v) = t.try_apply(cx, cy)?;
    (peak >= min_peak && (u - cx).hypot(v - cy) <= max_shift).then_some(t)
}

/// Largest initial shift accepted from the coarse initialisation, as a fraction of
/// the smaller image side: half, where a circular correlation's shift wraps. (A
/// quarter, as before, sent shifts of 0.25–0.45 of the side with a clear peak back to
/// the identity and failed; the peak test guards against noise.)
const MAX_INIT_SHIFT: f64 = 0.5;

/// Largest side of the image the periodicity check runs on, pixels. A repeat that
/// can mislead the registration is one the coarse pyramid levels see, where the
/// capture happens, so a reduced image suffices.
const PERIODICITY_MAX_SIDE: usize = 256;

/// Refuses periodic texture in either image (see [`PhaseConfig::max_periodicity`]):
/// the repeat a window shows depends on what it holds, so the moving view can repeat
/// where the reference's window does not.
fn check_periodicity(reference: ArrayView2<'_, f32>, moving: ArrayView2<'_, f32>, max: f64) -> Result<()> {
    let strength = |img: ArrayView2<'_, f32>| {
        let mut img = img.to_owned();
        while img.dim().0.max(img.dim().1) > PERIODICITY_MAX_SIDE {
            img = crate::pyramid::downsample(img.view());
        }
        crate::periodicity::periodicity(img.view(), &Default::default())
    };
    let (r, m) = rayon::join(|| strength(reference), || strength(moving));
    for (which, (strength, lag)) in [("reference", r?), ("moving", m?)] {
        if strength >= max {
            return Err(Error::AmbiguousTexture {
                which,
                strength,
                lag_x: lag.0,
                lag_y: lag.1,
            });
        }
    }
    Ok(())
}

/// Largest change a level's iterations may make, as a fraction of the level's
/// smaller side plus a constant in pixels: beyond the capture range of the filters.
const MAX_LEVEL_MOVE: f64 = 0.1;
const MAX_LEVEL_MOVE_PX: f64 = 3.0;

/// Largest image-corner displacement between two estimates, pixels.
fn level_motion(a: &Transform, b: &Transform, dim: (usize, usize)) -> f64 {
    match a.inverse() {
        Ok(ai) => crate::motion::max_corner_displacement(&ai.compose(b), dim),
        Err(_) => f64::INFINITY,
    }
}

/// Rejects estimates no registration of overlapping views can produce: area scale
/// of the linear part outside `[1/4, 4]`, or less than `min_overlap` of the reference
/// pixels mapping inside the moving image (of as many as a moving image of its size
/// can cover).
fn plausible(
    h: &Transform,
    (rows, cols): (usize, usize),
    (moving_rows, moving_cols): (usize, usize),
    min_overlap: f64,
) -> Result<()> {
    let m = h.matrix();
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    // Accepted range of the area scale |det A| of the linear part.
    const AREA_SCALE: (f64, f64) = (0.25, 4.0);
    // Grid of points the overlap is estimated on.
    const GRID: usize = 32;
    let (w, hh) = ((cols - 1) as f64, (rows - 1) as f64);
    let (mw, mh) = ((moving_cols - 1) as f64, (moving_rows - 1) as f64);
    let mut inside = 0usize;
    for j in 0..GRID {
        for i in 0..GRID {
            let (x, y) = (
                w * (i as f64 + 0.5) / GRID as f64,
                hh * (j as f64 + 0.5) / GRID as f64,
            );
            if let Some((u, v)) = h.try_apply(x, y)
                && (0.0..=mw).contains(&u)
                && (0.0..=mh).contains(&v)
            {
                inside += 1;
            }
        }
    }
    // the share of the reference seen in the moving image, against the most a moving
    // image of its size could cover (a crop covers only part of the reference)
    let coverable = ((moving_rows * moving_cols) as f64
        / (det.abs().max(f64::MIN_POSITIVE) * (rows * cols) as f64))
        .min(1.0);
    let overlap = inside as f64 / (GRID * GRID) as f64 / coverable;
    if !(det.abs() > AREA_SCALE.0 && det.abs() < AREA_SCALE.1) || overlap < min_overlap {
        return Err(Error::NotConverged {
            method: "phase",
            detail: format!(
                "implausible estimate (area scale {:.3}, overlap {:.0} %): the images do not \
                 overlap enough or their texture is ambiguous (periodic)",
                det.abs(),
                100.0 * overlap
            ),
        });
    }
    Ok(())
}

/// Local-phase registration of `moving` to `reference` (validated; the sizes may differ).
///
/// If the configured initialisation leads to a failure (non-convergence, an
/// implausible estimate or too little texture on the way), the registration is
/// retried from every other initialisation (Fourier–Mellin, phase correlation, the
/// identity, corner features matched by RANSAC) and the fit under which the images
/// correlate best is returned, or the first error if none converges. The first
/// retry to converge is not necessarily right: on small views of a sinusoid
/// mixture it was a 180° turn correlating 0.95 where the true fit correlates 0.998.
/// Fine periodic texture, for example, can defeat phase
/// correlation on a coarse level while the log-polar spectrum still fixes rotation
/// and scale. The retries share the first run's pyramids, and a start one run
/// already took (an initialisation that found what another found, or fell back to
/// the same estimate or to the identity) is not run again: it would repeat that run.
pub fn register_phase(
    reference: ArrayView2<'_, f32>,
    moving: ArrayView2<'_, f32>,
    cfg: &crate::Config,
) -> Result<crate::Registration> {
    let prepared = Prepared::new(reference, moving, cfg)?;
    let mut starts = Vec::new();
    // one run from `c`'s initialisation, or None when its start was run before
    let mut run = |c: &crate::Config| -> Option<Result<(crate::Registration, f64)>> {
        let h = match prepared.start(reference, moving, c) {
            Ok(h) => h,
            Err(e) => return Some(Err(e)),
        };
        if starts.iter().any(|s: &Transform| s.matrix() == h.matrix()) {
            return None;
        }
        starts.push(h);
        Some(prepared.iterate(h, c))
    };
    let first = run(cfg).unwrap_or(Err(Error::Singular("no start")));
    let retryable = |e: &Error| {
        matches!(
            e,
            Error::NotConverged { .. } | Error::TooLittleTexture { .. } | Error::Singular(_)
        )
    };
    // the runs from the other initialisations that converge, with their correlations
    let mut runs = || {
        [
            Init::FourierMellin,
            Init::PhaseCorrelation,
            Init::Identity,
            Init::Features,
        ]
        .into_iter()
        .filter(|&init| init != cfg.phase.init)
        .filter_map(|init| {
            let mut c = cfg.clone();
            c.phase.init = init;
            run(&c)?.ok()
        })
        .collect::<Vec<_>>()
    };
    match first {
        // A fit under which the images do not match can be a false one that the
        // iterations settled on from a poor start (a rotation or scale beyond the
        // translation correlation's reach, say), with a plausible residual: runs from
        // the other initialisations give a second opinion, and the fit under which the
        // images correlate best is kept.
        Ok((r, corr)) if cfg.initial.is_none() && corr < cfg.phase.second_opinion_correlation => Ok(runs()
            .into_iter()
            .fold((r, corr), |best, cand| if cand.1 > best.1 { cand } else { best })
            .0),
        Ok((r, _)) => Ok(r),
        // A failed run is retried from every other initialisation and, as for a second
        // opinion, the best-correlated fit is kept: the first retry to converge can be
        // a false fit.
        Err(e) if cfg.initial.is_none() && retryable(&e) => runs()
            .into_iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(r, _)| r)
            .ok_or(e),
        Err(e) => Err(e),
    }
}

/// The two images made ready for Algorithm 1, whatever the initialisation: checked
/// for size and periodic texture, divided by their local means and reduced to
/// pyramids of the levels the smaller image allows.
struct Prepared<'a> {
    cfg: &'a PhaseConfig,
    model: Model,
    dims: ((usize, usize), (usize, usize)),
    pr: Pyramid,
    pm: Pyramid,
    /// The coarsest level both pyramids have.
    top: usize,
    /// The level the coarse initialisation runs on ([`PhaseConfig::init_max_side`]).
    init_level: usize,
}

impl<'a> Prepared<'a> {
    fn new(
        reference: ArrayView2<'_, f32>,
        moving: ArrayView2<'_, f32>,
        cfg: &'a crate::Config,
    ) -> Result<Self> {
        let pc = &cfg.phase;
        pc.validate()?;
        let (dim, moving_dim) = (reference.dim(), moving.dim());
        let min_side = (2 * (pc.truncate * pc.sigma).ceil() as usize + 8).max(crate::MIN_SIDE);
        for (rows, cols) in [dim, moving_dim] {
            if rows.min(cols) < min_side {
                return Err(Error::TooSmall {
                    rows,
                    cols,
                    min: min_side,
                    method: "phase",
                });
            }
        }
        // both pyramids get the levels the smaller image allows
        let smaller = (dim.0.min(moving_dim.0), dim.1.min(moving_dim.1));
        let levels = level_count(smaller, pc.max_levels, pc.min_level_side.max(min_side));
        // the periodicity check and the two images' preparation are independent
        let prepare = |img: ArrayView2<'_, f32>| -> Result<Pyramid> {
            let normalised = normalise_illumination(img, pc.illumination_sigma)?;
            Ok(Pyramid::build(normalised.view(), levels, 1))
        };
        let (periodic, (pr, pm)) = rayon::join(
            || {
                if pc.max_periodicity < 1.0 {
                    check_periodicity(reference, moving, pc.max_periodicity)
                } else {
                    Ok(())
                }
            },
            || rayon::join(|| prepare(reference), || prepare(moving)),
        );
        periodic?;
        let (pr, pm) = (pr?, pm?);
        let top = pr.len().min(pm.len()) - 1;
        let init_level = (0..=top)
            .find(|&l| {
                let (r, m) = (pr.levels[l].dim(), pm.levels[l].dim());
                r.0.max(r.1).max(m.0).max(m.1) <= pc.init_max_side
            })
            .unwrap_or(top);
        Ok(Self {
            cfg: pc,
            model: cfg.model,
            dims: (dim, moving_dim),
            pr,
            pm,
            top,
            init_level,
        })
    }

    /// The start of a run from `cfg`'s initialisation ([`crate::Config::initial`] if
    /// given), at full resolution. `reference` and `moving` are the images the
    /// preparation was made from.
    fn start(
        &self,
        reference: ArrayView2<'_, f32>,
        moving: ArrayView2<'_, f32>,
        cfg: &crate::Config,
    ) -> Result<Transform> {
        let (level, model) = (self.init_level, self.model);
        match cfg.initial {
            Some(t) => project_to_model(&t, model),
            None => from_level(
                &initialise(
                    (self.pr.levels[level].view(), self.pm.levels[level].view()),
                    (reference, moving),
                    level,
                    model,
                    cfg,
                )?,
                level,
            ),
        }
    }

    /// One run of Algorithm 1 from `h`, with the correlation of the reference and the
    /// moving image aligned by its result ([`aligned_correlation`]).
    fn iterate(&self, mut h: Transform, cfg: &crate::Config) -> Result<(crate::Registration, f64)> {
        let (pc, model, top) = (self.cfg, self.model, self.top);
        let (pr, pm) = (&self.pr, &self.pm);
        let (dim, moving_dim) = self.dims;
        let mut iterations = 0;
        let mut last = None;
        for level in (0..=top).rev() {
            let hl = to_level(&h, level)?.generalised_to(model);
            let first_stage = if level == top { 0 } else { pc.fine_start_stage };
            let tol = if level == 0 {
                pc.tolerance
            } else {
                pc.coarse_tolerance
            };
            let ldim = pr.levels[level].dim();
            let max_iterations = if level == 0 || level == top {
                pc.max_iterations
            } else {
                pc.intermediate_iterations.min(pc.max_iterations)
            };
            let solved = solve_level(
                pr.levels[level].view(),
                pm.levels[level].view(),
                hl,
                model,
                first_stage,
                tol,
                max_iterations,
                pc,
            );
            let o = match solved {
                Ok(o) => o,
                // a coarse level may lack texture (fine periodic patterns vanish there):
                // keep the estimate and let the finer levels work
                Err(Error::TooLittleTexture { .. } | Error::Singular(_)) if level > 0 => continue,
                Err(e) => return Err(e),
            };
            iterations += o.iterations;
            // a coarse level whose iterations wandered far (beyond any capture range)
            // is not trusted; its start is handed down instead
            let moved = level_motion(&hl, &o.h, ldim);
            let max_move = MAX_LEVEL_MOVE * ldim.0.min(ldim.1) as f64 + MAX_LEVEL_MOVE_PX;
            if level > 0 && (!moved.is_finite() || moved > max_move) {
                continue;
            }
            h = from_level(&o.h, level)?.generalised_to(model);
            h = Transform::with_model(*h.matrix(), model).unwrap_or(h);
            if level == 0 {
                last = Some(o);
            }
        }
        plausible(&h, dim, moving_dim, pc.min_overlap)?;
        let Some(o) = last else {
            return Err(Error::Singular("empty pyramid"));
        };
        if !o.converged && !cfg.allow_unconverged {
            return Err(Error::NotConverged {
                method: "phase",
                detail: format!(
                    "{} iterations at full resolution, last update {:.2e} px > tolerance {:.1e}",
                    o.iterations, o.last_update, pc.tolerance
                ),
            });
        }
        if o.residual > pc.max_residual && !cfg.allow_unconverged {
            return Err(Error::NotConverged {
                method: "phase",
                detail: format!(
                    "weighted RMS local-shift residual {:.3} px exceeds {:.3} px: the model does not \
                     explain the local shifts",
                    o.residual, pc.max_residual
                ),
            });
        }
        // on the illumination-normalised images, at most one level down: a false fit is
        // off by far more than a pixel there
        let check_level = top.min(1);
        let correlation = aligned_correlation(
            pr.levels[check_level].view(),
            pm.levels[check_level].view(),
            &to_level(&h, check_level)?,
        )?;
        Ok((
            crate::Registration {
                transform: h,
                iterations,
                converged: o.converged,
                residual: o.residual,
                pixels_used: o.used,
            },
            correlation,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imaging::scenes::{Scene, render};
    use imaging::warp::{WarpOptions, warp};

    /// A reference cut from a rendered scene and a view of the scene turned and
    /// scaled about its centre and shifted, `x_mov = truth x_ref`.
    fn turned_views(deg: f64, scale: f64) -> (imaging::Image, imaging::Image, Transform) {
        let (dim, pad) = ((128, 128), 64);
        let big = render(Scene::Buildings, (128 + 2 * pad, 128 + 2 * pad), 5).unwrap();
        let (s, c) = deg.to_radians().sin_cos();
        let centre = 63.5;
        let truth = Transform::affine(scale * c, -scale * s, scale * s, scale * c, 6.0, -4.0)
            .about_point(centre, centre);
        let shift = Transform::translation(pad as f64, pad as f64);
        let opts = WarpOptions::default();
        let reference = warp(big.view(), &shift, dim, &opts).unwrap().image;
        // moving(y) = reference(truth⁻¹ y)
        let inverse = truth.inverse().unwrap();
        let moving = warp(big.view(), &shift.compose(&inverse), dim, &opts)
            .unwrap()
            .image;
        (reference, moving, truth)
    }

    #[test]
    fn a_turn_the_translation_correlation_misses_starts_from_fourier_mellin() {
        let (r, m, truth) = turned_views(25.0, 1.15);
        let model = Model::Similarity;
        let mut cfg = crate::Config::new(crate::Method::Phase, model);
        // the case this is about: the translation correlation finds no peak
        assert!(coarse_estimate(r.view(), m.view(), model, Init::PhaseCorrelation, &cfg).is_none());
        let start = initialise((r.view(), m.view()), (r.view(), m.view()), 0, model, &cfg).unwrap();
        let off = truth
            .inverse()
            .map(|t| crate::motion::max_corner_displacement(&t.compose(&start), r.dim()))
            .unwrap();
        assert!(off < 2.0, "the fallback's start is {off} px off");
        cfg.phase.init_fallback = None;
        let start = initialise((r.view(), m.view()), (r.view(), m.view()), 0, model, &cfg).unwrap();
        assert_eq!(start.matrix(), Transform::identity().matrix());
    }
}
