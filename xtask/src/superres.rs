//! The super-resolution experiments of thesis ch 3.7.3: data sets 1–3 and the
//! Table 3.3 analogue.
//!
//! * [`generate`] renders one HR scene per set and simulates 8 LR frames per noise level
//!   with `imaging::forward::ForwardModel` (affine motion, magnification 1.8), writing
//!   PNGs and `superres/manifest.json` (true transforms, PSF, gains) under `out_dir`:
//!   - set 1: Gaussian blur "window 4, variance 2" (sigma = sqrt 2 HR px), noise sigma 1–6;
//!   - set 2: smoothly varying Gaussian blur, "window 5–9" (read as the ±2 sigma span:
//!     sigma 1.25–2.25 HR px), noise sigma 1, 3, 6;
//!   - set 3: uniform Gaussian blur (sigma sqrt 2), a different radial point-source
//!     illumination per frame (darkest/brightest 0.2–0.4), noise variance 3 (and
//!     sigma 1 and 6 for the targets).
//! * [`tables`] reconstructs every level with the bicubic baseline, SR with the true
//!   transforms, and SR after RANSAC, GD and local-phase registration (affine), and
//!   reports `eps_ms` (eq 3.19, mean over frames 1..7) and `eps_re` (RMSE on 0..255).
//!   SR is `srrecon`'s default — Farsiu's robust L1 without regularisation, as the
//!   thesis runs it — with the set's PSF (set 2: the mid-range sigma), and on set 3
//!   with per-frame illumination compensation. Further columns give the recommended
//!   reconstruction, `srrecon::Solver::recommended()` (regularised MAP with weights
//!   chosen automatically from the estimated noise level; nothing is tuned per set),
//!   with the true transforms and after phase registration, and on set 2 also with
//!   per-frame blur fields estimated from the frames (`srrecon::blur_field`) and with
//!   the known blur fields, instead of a single PSF.
//!
//! `eps_re` leaves out a border of [`EVAL_MARGIN`] HR pixels (seen by fewer frames).
//! On set 3 every frame, the reference included, is lit differently; only gain *ratios*
//! are observable, so SR (and bicubic) estimate the scene as the reference frame sees
//! it, and `eps_re` is measured against the truth times the reference's gain field
//! (bicubically up-sampled).

use std::path::{Path, PathBuf};
use std::time::Instant;

use imaging::Image;
use imaging::forward::{ForwardModel, Illumination, TransformRanges};
use imaging::geometry::{Model, Transform};
use imaging::io::{BitDepth, load_grey, save_grey};
use imaging::metrics::{mean_shift_error, rmse};
use imaging::resample::{Psf, resize};
use imaging::scenes::{Scene, render};
use imaging::warp::{Border, Interpolation, WarpOptions, warp};
use serde::{Deserialize, Serialize};
use srrecon::blur_field::BlurFieldConfig;
use srrecon::map::{CrossValidation, MapConfig};
use srrecon::operator::{Operator, OperatorConfig};
use srrecon::robust::RobustConfig;
use srrecon::{FrameInputs, Pipeline, PipelineConfig, ReconstructionConfig, Solver, reconstruct_with};

use crate::bounds::Figure;
use crate::oracle::{OracleConfig, Spectrum, band_rms, lmmse};

/// Magnification of every set (thesis: "magnified by a factor of 1.8 in all the cases").
const SCALE: f64 = 1.8;
/// LR frames per level (thesis Fig 3.8 and the Charminar sequence use 8).
const FRAMES: usize = 8;
/// HR ground-truth size (rows, cols): LR frames of 142 x 142, and the SR grid
/// round(1.8 * 142) = 256 matches the truth exactly.
const HR_DIM: (usize, usize) = (256, 256);
/// Steepest-descent iterations of the unregularised robust SR (the library default is
/// 20; 40 gets closer to the L1 optimum before noise takes over).
const SR_ITERATIONS: usize = 40;
/// HR border (pixels) left out of `eps_re`.
pub const EVAL_MARGIN: usize = 8;
/// The "lost band" of the error analysis: spatial frequencies where the set's Gaussian
/// PSF keeps less than this fraction of the contrast (its MTF `exp(-2π²σ²f²)`).
const LOST_BAND_MTF: f64 = 0.1;
/// Set 1/3 PSF: "window 4, variance 2".
const SIGMA_SET1: f64 = std::f64::consts::SQRT_2;
/// Set 2 blur range: a window of 5..9 pixels read as the ±2 sigma span (95 % of the
/// mass), sigma = window / 4.
const SET2_BLUR: (f64, f64) = (5.0 / 4.0, 9.0 / 4.0);
/// Grey levels per HR pixel of blur sigma in the blur-field PNGs (0..255 holds sigma
/// 0..5.1 at 16-bit precision).
pub const BLUR_PNG_SCALE: f32 = 50.0;
/// Set 3 illumination: darkest/brightest gain ratio range of the radial fall-off.
const SET3_DARKEST: (f64, f64) = (0.2, 0.4);

/// One data-set level in the manifest.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Level {
    /// 1, 2 or 3.
    pub set: u32,
    /// Noise sigma, 0..255 scale.
    pub sigma: f64,
    /// Magnification.
    pub scale: f64,
    /// Scene name.
    pub scene: String,
    /// HR truth (16-bit PNG), relative to the manifest.
    pub hr: String,
    /// LR frames, reference first.
    pub frames: Vec<String>,
    /// True `H_k` (reference LR -> frame LR), row-major 3x3.
    pub transforms: Vec<[[f64; 3]; 3]>,
    /// Uniform PSF of the frames, HR pixels.
    pub psf: Psf,
    /// Range of the smoothly varying blur sigma, HR pixels, if any.
    pub varying_blur: Option<(f64, f64)>,
    /// The reference frame's gain field (16-bit PNG, gain x 255), if lit.
    pub reference_gain: Option<String>,
    /// Per-frame blur sigma fields of the varying blur (16-bit PNG, sigma x
    /// [`BLUR_PNG_SCALE`], on frame k's HR grid), if any.
    #[serde(default)]
    pub blur_fields: Option<Vec<String>>,
    /// Every frame's gain field (16-bit PNG, gain x 255, frame k's LR grid), if lit;
    /// the linear oracle's imaging model ([`crate::oracle`]).
    #[serde(default)]
    pub gains: Option<Vec<String>>,
}

/// The manifest of the SR data sets.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    /// Every level of every set.
    pub levels: Vec<Level>,
}

fn err<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |e| format!("{what}: {e}")
}

struct SetSpec {
    set: u32,
    scene: Scene,
    sigmas: Vec<f64>,
    model: ForwardModel,
}

fn specs() -> Vec<SetSpec> {
    let base = ForwardModel {
        frames: FRAMES,
        scale: SCALE,
        psf: Psf::Gaussian { sigma: SIGMA_SET1 },
        varying_blur: None,
        noise_sigma: 0.0,
        illumination: Illumination::None,
        transforms: TransformRanges {
            model: Model::Affine,
            ..Default::default()
        },
        quantize: true,
        jpeg_quality: None,
        seed: 0,
    };
    vec![
        SetSpec {
            set: 1,
            scene: Scene::Buildings,
            sigmas: (1..=6).map(f64::from).collect(),
            model: ForwardModel {
                seed: 31,
                ..base.clone()
            },
        },
        SetSpec {
            set: 2,
            scene: Scene::Buildings,
            sigmas: vec![1.0, 3.0, 6.0],
            model: ForwardModel {
                psf: Psf::None,
                varying_blur: Some(SET2_BLUR),
                seed: 32,
                ..base.clone()
            },
        },
        SetSpec {
            set: 3,
            scene: Scene::Buildings,
            sigmas: vec![1.0, 3f64.sqrt(), 6.0],
            model: ForwardModel {
                illumination: Illumination::RandomRadial {
                    darkest: SET3_DARKEST,
                },
                seed: 33,
                ..base
            },
        },
    ]
}

/// Saves one field per frame as `{lvl_dir}/{prefix}{k}.png` (16-bit, values times
/// `factor`) and returns the names relative to `root`; `None` unless every frame has
/// one.
fn save_frame_fields<'a>(
    root: &Path,
    lvl_dir: &str,
    prefix: &str,
    fields: impl Iterator<Item = Option<&'a Image>>,
    factor: f32,
) -> Result<Option<Vec<String>>, String> {
    let Some(fields) = fields.collect::<Option<Vec<_>>>() else {
        return Ok(None);
    };
    let mut names = Vec::new();
    for (k, f) in fields.iter().enumerate() {
        let rel = format!("{lvl_dir}/{prefix}{k}.png");
        save_grey(root.join(&rel), f.mapv(|v| v * factor).view(), BitDepth::Sixteen)
            .map_err(err("save field"))?;
        names.push(rel);
    }
    Ok(Some(names))
}

/// Writes SR data sets 1–3 under `out_dir/superres/` (PNGs + `manifest.json`).
pub fn generate(out_dir: &Path) -> Result<(), String> {
    let root = out_dir.join("superres");
    let mut levels = Vec::new();
    for spec in specs() {
        let hr = render(spec.scene, HR_DIM, u64::from(spec.set)).map_err(err("render"))?;
        let set_dir = format!("set{}", spec.set);
        std::fs::create_dir_all(root.join(&set_dir)).map_err(err("mkdir"))?;
        let hr_rel = format!("{set_dir}/hr.png");
        save_grey(root.join(&hr_rel), hr.view(), BitDepth::Sixteen).map_err(err("save hr"))?;
        for &sigma in &spec.sigmas {
            let sim = ForwardModel {
                noise_sigma: sigma,
                ..spec.model.clone()
            }
            .simulate(hr.view())
            .map_err(err("simulate"))?;
            let lvl_dir = format!("{set_dir}/sigma{sigma:.2}");
            std::fs::create_dir_all(root.join(&lvl_dir)).map_err(err("mkdir"))?;
            let mut frames = Vec::new();
            for (k, f) in sim.frames.iter().enumerate() {
                let rel = format!("{lvl_dir}/frame{k}.png");
                save_grey(root.join(&rel), f.view(), BitDepth::Eight).map_err(err("save frame"))?;
                frames.push(rel);
            }
            let gains = save_frame_fields(
                &root,
                &lvl_dir,
                "gain",
                sim.truth.iter().map(|t| t.gain.as_ref()),
                255.0,
            )?;
            let reference_gain = gains.as_ref().and_then(|g| g.first().cloned());
            let blur_fields = save_frame_fields(
                &root,
                &lvl_dir,
                "blur",
                sim.truth.iter().map(|t| t.blur_sigma.as_ref()),
                BLUR_PNG_SCALE,
            )?;
            levels.push(Level {
                set: spec.set,
                sigma,
                scale: SCALE,
                scene: spec.scene.name().to_string(),
                hr: hr_rel.clone(),
                frames,
                transforms: sim.truth.iter().map(|t| *t.transform.matrix()).collect(),
                psf: spec.model.psf,
                varying_blur: spec.model.varying_blur,
                reference_gain,
                blur_fields,
                gains,
            });
        }
    }
    let json = serde_json::to_string_pretty(&Manifest { levels }).map_err(err("manifest"))?;
    std::fs::write(root.join("manifest.json"), json).map_err(err("write manifest"))
}

/// Static notes of the SR results page: the error analysis behind the recommended
/// reconstruction (measured once while developing it; the tables above are live).
const NOTES: &str = "## Where the error comes from (development measurements)\n\n\
- **Ill-posedness dominates.** The PSF (σ = √2 HR px) passes almost nothing above 0.3 cycles/HR px, and the \
  `buildings` scene has much fine texture there: even noise-free frames give ε_re ≈ 0.51–0.54x bicubic on set 1 \
  (least squares, L1 + BTV). The linear oracles of the tables (live figures) bound what the data allow a linear \
  method: on set 3 at σ 6 even the periodogram oracle, which knows every frequency's power of the truth, stays \
  above 0.7x bicubic, because each frame's own fall-off leaves the reference's bright parts seen by darker frames \
  (fewer effective frames; `datasets/bounds.toml` holds the oracle above 0.7 there). The recommended \
  (nonlinear) reconstruction beats the isotropic oracle on set 1 at every σ, on set 3 at σ 1 and 1.73 and, \
  given the known blur fields, on set 2. The lighting's non-stationarity is not what costs it on set 3: \
  reconstructing the unlit scene from every frame's true gain (a stationary scene, as the oracle has it) changes \
  its ε_re by about a per cent (live column \"on the unlit scene\"). What separates it from the oracle there is \
  error below the PSF's cutoff; what keeps both above 0.7 is the error above it, the detail the blur removed (\"Where the error lies\", live).\n\
- **Noise amplification.** Unregularised L1 (and least squares, which diverges past ~30 CG iterations) fits \
  the noise and model error; the recommended reconstruction is far below the L1 column at σ = 1 and \
  a few per cent below it at σ = 6 (compare \"Ideal, L1 / bicubic\" with \"recommended / bicubic\" above).\n\
- **Model mismatch.** The residual of the truth through the model is 0.3–0.5 grey levels per frame on set 1 \
  (8-bit quantisation, blur-before-warp); on set 2 the single mid-range PSF leaves 2.0–2.4 grey levels (0.33–0.41 \
  with the known blur fields, which is what the blur-field column gains); on set 3 the estimated gain fields \
  leave up to 1.2 grey levels on some frames (0.4 with the true gains) but the true gains did not change ε_re \
  measurably (σ 6: 0.837x with either). The best single PSF for set 2 is the mid-range one (1.5: 0.69x, 1.75: 0.64x \
  at σ 1).\n\
- **Which blur the data determine (set 2).** The blind estimate (`srrecon::blur_field`) recovers each frame's blur \
  *relative to the other frames* (srrecon's test `relative_blur_between_frames_is_recovered` holds it to a third \
  of the spread). \
  The blur *common to all frames* at a location — the frames' mean blur, which varies over the image because each \
  frame has its own random field — trades off exactly against the sharpness of the scene: with this PSF almost \
  nothing aliases, so a sharper or softer scene explains the frames equally well, and the estimate keeps the \
  given PSF for it. The \"known relative blur\" column is that ceiling (the true relative fields around the \
  mid-range PSF); the gap from it to the \"known blur fields\" oracle is the unobservable common blur, and the \
  σ-1 target lies inside that gap.\n\
- **Weights.** Converged BTV alone (L1 or least-squares data), its weight swept on the set itself, never went \
  below 0.80x on set 3 at σ = 6 (0.78x with an added smoothness term); plain Tikhonov's best weights gave 0.60–0.83x. Stopping CG or NLCG early from the bicubic start is often \
  2–10 % better than the converged optimum (semi-convergence); the recommended solver runs to convergence \
  instead, because an iteration count is no principled regulariser. The automatic weights follow \
  `λ ∝ σ̂² / b̂` (empirical Bayes): on the calibration scenes the best constant was the same at σ 1, 3 and 6, \
  which the sparsity-style `λ ∝ σ̂` law was not (its best constant grew fourfold from σ 1 to 6). The best \
  constant does depend on the scene (about 0.04–0.5 over the calibration scenes and these sets): the \
  cross-validated column chooses it per burst from the frames alone (live figures above; on set 2 the \
  blur-field passes keep the first pass's choice, because the fields are fitted to every frame).\n\
- **Noise estimate.** The single-frame estimator reads aliased fine texture as noise at low σ: σ̂ = 1.15–1.30 \
  for σ = 1.04 here, up to 2x on sharp text; within 5 % at σ ≥ 3.\n";

/// One row of a results table.
#[derive(Debug, Clone)]
struct Row {
    sigma: f64,
    bicubic: f64,
    ideal: f64,
    /// The recommended reconstruction (MAP) with true transforms: eps_re and the
    /// estimated noise sigma.
    ideal_map: (f64, f64),
    /// MAP with true transforms and per-frame blur fields estimated from the frames
    /// (`ReconstructionConfig::blur_field`; set 2).
    ideal_map_estimated: Option<f64>,
    /// MAP with true transforms and `c_λ` cross-validated over the frames
    /// (`MapConfig::cross_validation`): eps_re and the chosen `c_λ`.
    ideal_map_cv: (f64, f64),
    /// The same with per-frame blur fields estimated from the frames (set 2).
    ideal_map_estimated_cv: Option<f64>,
    /// MAP with true transforms and the known per-frame blur fields (set 2).
    ideal_map_field: Option<f64>,
    /// MAP with true transforms and the known fields' part that the data determine:
    /// each frame's blur variance relative to the frames' mean, around the single PSF.
    ideal_map_relative: Option<f64>,
    /// The linear oracles ([`crate::oracle`]): eps_re of the LMMSE estimate given the
    /// true imaging model and the truth's isotropic (ring-averaged) spectrum, and given
    /// its periodogram.
    oracle: (f64, f64),
    /// MAP after phase registration.
    phase_map: f64,
    /// Set 3: MAP with true transforms reconstructing the *unlit* scene from every
    /// frame's true gain field (a stationary scene for the prior), then lit by the
    /// reference's gain: eps_re.
    unlit_map: Option<f64>,
    /// The error split at the lost band's cutoff.
    lost_band: LostBand,
    /// (eps_ms, eps_re, frames dropped) for RANSAC, GD, phase.
    methods: Vec<(f64, f64, usize)>,
}

/// The error RMS below and above the lost band's cutoff ([`band_rms`]).
#[derive(Debug, Clone, Copy)]
struct LostBand {
    /// Cycles / HR px where the set's PSF keeps [`LOST_BAND_MTF`] of the contrast.
    cutoff: f64,
    /// The recommended reconstruction with true transforms: (below, above).
    recommended: (f64, f64),
    /// The periodogram linear oracle.
    oracle: (f64, f64),
    /// Bicubic interpolation.
    bicubic: (f64, f64),
}

const METHODS: [(register::Method, &str); 3] = [
    (register::Method::Ransac, "RANSAC"),
    (register::Method::Gd, "GD"),
    (register::Method::Phase, "Proposed (phase)"),
];

/// Thesis Table 3.3 (set 1): sigma, bicubic, ideal, RANSAC ms/re, GD ms/re, phase ms/re.
const THESIS_TABLE_3_3: [[f64; 9]; 6] = [
    [1.0, 18.279, 6.867, 0.563, 14.712, 0.189, 9.228, 0.195, 9.388],
    [2.0, 18.338, 7.276, 0.767, 15.567, 0.189, 9.829, 0.201, 10.069],
    [3.0, 18.426, 8.079, 0.787, 16.098, 0.187, 10.208, 0.216, 10.437],
    [4.0, 18.551, 8.394, 0.829, 17.112, 0.187, 10.721, 0.221, 11.113],
    [5.0, 18.717, 8.974, 0.648, 17.842, 0.186, 11.173, 0.223, 11.673],
    [6.0, 18.907, 9.476, 0.916, 19.005, 0.191, 11.865, 0.223, 12.272],
];

/// Thesis eps_ms on sets 2 and 3 (GD, RANSAC, proposed), ch 3.7.3 text.
const THESIS_MS: [(u32, [f64; 3]); 2] = [(2, [0.379, 0.674, 0.285]), (3, [5.849, 1.391, 0.210])];

fn inner(img: &Image) -> Image {
    let (h, w) = img.dim();
    let m = EVAL_MARGIN.min(h / 4).min(w / 4);
    img.slice(ndarray::s![m..h - m, m..w - m]).to_owned()
}

fn eps_re(est: &Image, truth: &Image) -> Result<f64, String> {
    if est.dim() != truth.dim() {
        return Err(format!(
            "SR size {:?} differs from the truth {:?}",
            est.dim(),
            truth.dim()
        ));
    }
    rmse(inner(est).view(), inner(truth).view()).map_err(err("rmse"))
}

fn reconstruction_config(level: &Level) -> ReconstructionConfig {
    let psf = match level.varying_blur {
        Some((lo, hi)) => Psf::Gaussian {
            sigma: 0.5 * (lo + hi),
        },
        None => level.psf,
    };
    ReconstructionConfig {
        operator: OperatorConfig {
            scale: level.scale,
            psf,
            ..Default::default()
        },
        solver: Solver::Robust(RobustConfig {
            iterations: SR_ITERATIONS,
            ..Default::default()
        }),
        illumination: level.reference_gain.is_some().then(Default::default),
        ..Default::default()
    }
}

/// The recommended reconstruction with the set's imaging model.
fn recommended(cfg: &ReconstructionConfig) -> ReconstructionConfig {
    ReconstructionConfig {
        solver: Solver::recommended(),
        ..*cfg
    }
}

/// The per-frame blur fields of `level` (frame k's HR grid), warped onto the
/// reference's HR grid (`sigma_ref(p) = sigma_k(G_k p)`, `G_k` the HR motion).
fn blur_fields(
    root: &Path,
    level: &Level,
    truths: &[Transform],
) -> Result<Option<Vec<Option<Image>>>, String> {
    let Some(names) = &level.blur_fields else {
        return Ok(None);
    };
    if names.len() != truths.len() {
        return Err("blur fields do not match the frames".into());
    }
    let opts = WarpOptions {
        interpolation: Interpolation::Bilinear,
        border: Border::Replicate,
        mask: false,
    };
    names
        .iter()
        .zip(truths)
        .map(|(n, t)| {
            let f = load_grey(root.join(n))
                .map_err(err("load blur field"))?
                .mapv(|v| v / BLUR_PNG_SCALE);
            let g = t.rescaled(level.scale).map_err(err("blur field transform"))?;
            Ok(Some(
                warp(f.view(), &g, f.dim(), &opts)
                    .map_err(err("warp blur field"))?
                    .image,
            ))
        })
        .collect::<Result<Vec<_>, String>>()
        .map(Some)
}

/// The part of the known blur fields that the frames determine: per pixel, each
/// frame's variance minus the mean over frames, plus the single PSF's variance
/// `sigma0²` (what `srrecon::blur_field` estimates, module docs there).
fn relative_fields(fields: &[Option<Image>], sigma0: f64) -> Result<Vec<Option<Image>>, String> {
    let vars: Vec<Image> = fields
        .iter()
        .map(|f| f.as_ref().map(|f| f.mapv(|s| s * s)))
        .collect::<Option<_>>()
        .ok_or("a frame without blur field")?;
    let dim = vars.first().map(|v| v.dim()).ok_or("no blur fields")?;
    if vars.iter().any(|v| v.dim() != dim) {
        return Err("blur fields differ in size".into());
    }
    let mean = vars.iter().fold(Image::zeros(dim), |a, v| a + v) / vars.len() as f32;
    let s0 = (sigma0 * sigma0) as f32;
    Ok(vars
        .iter()
        .map(|v| Some((v - &mean).mapv(|d| (d + s0).max(0.0).sqrt())))
        .collect())
}

/// The linear oracle's imaging model ([`crate::oracle::lmmse`]): the level's true
/// transforms, PSF, blur fields (set 2) and every frame's gain field (set 3).
fn oracle_operator(
    root: &Path,
    level: &Level,
    frames: &[Image],
    truths: &[Transform],
    blur_fields: Option<&[Option<Image>]>,
) -> Result<Operator, String> {
    let gains = match &level.gains {
        Some(names) => Some(
            names
                .iter()
                .map(|n| {
                    Ok(Some(
                        load_grey(root.join(n))
                            .map_err(err("load gain"))?
                            .mapv(|v| v / 255.0),
                    ))
                })
                .collect::<Result<Vec<_>, String>>()?,
        ),
        None if level.reference_gain.is_some() => {
            return Err("a lit level without per-frame gains: run `cargo xtask datasets` again".into());
        }
        None => None,
    };
    let dims: Vec<(usize, usize)> = frames.iter().map(Image::dim).collect();
    let cfg = OperatorConfig {
        scale: level.scale,
        psf: level.psf,
        ..Default::default()
    };
    let mut op =
        Operator::new(dims[0], &dims, truths, gains.as_deref(), &cfg).map_err(err("oracle operator"))?;
    if let Some(fields) = blur_fields {
        let views: Vec<_> = fields.iter().map(|f| f.as_ref().map(|f| f.view())).collect();
        op.set_blur_fields(&views).map_err(err("oracle blur fields"))?;
    }
    Ok(op)
}

fn run_level(root: &Path, level: &Level) -> Result<Row, String> {
    let unlit = load_grey(root.join(&level.hr)).map_err(err("load hr"))?;
    let mut truth = unlit.clone();
    let frames: Vec<Image> = level
        .frames
        .iter()
        .map(|f| load_grey(root.join(f)).map_err(err("load frame")))
        .collect::<Result<_, _>>()?;
    let truths: Vec<Transform> = level
        .transforms
        .iter()
        .map(|m| Transform::from_matrix(*m).map_err(err("transform")))
        .collect::<Result<_, _>>()?;
    let mut reference_gain = None;
    if let Some(g) = &level.reference_gain {
        let gain = load_grey(root.join(g))
            .map_err(err("load gain"))?
            .mapv(|v| v / 255.0);
        let up = resize(gain.view(), level.scale, Interpolation::Bicubic).map_err(err("resize gain"))?;
        if up.dim() != truth.dim() {
            return Err("gain field does not match the HR grid".into());
        }
        truth *= &up;
        reference_gain = Some(up);
    }
    let rcfg = reconstruction_config(level);
    let bic = srrecon::baseline::bicubic(frames[0].view(), level.scale).map_err(err("bicubic"))?;
    let pcfg = PipelineConfig {
        reconstruction: rcfg,
        ..Default::default()
    };
    let ideal = Pipeline::new(pcfg.clone())
        .run_with_transforms(&frames, &truths)
        .map_err(err("SR ideal"))?;
    let map_cfg = recommended(&rcfg);
    let ideal_map = Pipeline::new(PipelineConfig {
        reconstruction: map_cfg,
        ..pcfg.clone()
    })
    .run_with_transforms(&frames, &truths)
    .map_err(err("SR ideal MAP"))?;
    let map_sigma = ideal_map
        .reconstruction
        .solve
        .map
        .map_or(f64::NAN, |m| m.noise_sigma);
    let ideal_map_estimated = match level.varying_blur {
        Some(_) => {
            let cfg = ReconstructionConfig {
                blur_field: Some(BlurFieldConfig::default()),
                ..map_cfg
            };
            let rec = reconstruct_with(&frames, &truths, 0, &FrameInputs::default(), &cfg)
                .map_err(err("SR ideal MAP estimated fields"))?;
            Some(eps_re(&rec.image, &truth)?)
        }
        None => None,
    };
    let cv_cfg = match map_cfg.solver {
        Solver::Map(m) => ReconstructionConfig {
            solver: Solver::Map(MapConfig {
                cross_validation: Some(CrossValidation::default()),
                ..m
            }),
            ..map_cfg
        },
        _ => return Err("the recommended solver is not MAP".into()),
    };
    let ideal_map_cv = {
        let rec = reconstruct_with(&frames, &truths, 0, &FrameInputs::default(), &cv_cfg)
            .map_err(err("SR ideal MAP cross-validated"))?;
        let c = rec.solve.map.map_or(f64::NAN, |m| m.btv_constant);
        (eps_re(&rec.image, &truth)?, c)
    };
    let ideal_map_estimated_cv = match level.varying_blur {
        Some(_) => {
            let cfg = ReconstructionConfig {
                blur_field: Some(BlurFieldConfig::default()),
                ..cv_cfg
            };
            let rec = reconstruct_with(&frames, &truths, 0, &FrameInputs::default(), &cfg)
                .map_err(err("SR ideal MAP estimated fields cross-validated"))?;
            Some(eps_re(&rec.image, &truth)?)
        }
        None => None,
    };
    let known_fields = blur_fields(root, level, &truths)?;
    let oracle_op = oracle_operator(root, level, &frames, &truths, known_fields.as_deref())?;
    // the frames' noise and their 8-bit quantisation (uniform, variance 1/12)
    let noise_variance = level.sigma * level.sigma + 1.0 / 12.0;
    let mut oracle = [f64::NAN; 2];
    let mut periodogram_estimate = None;
    for (o, spectrum) in oracle.iter_mut().zip([Spectrum::Radial, Spectrum::Periodogram]) {
        let cfg = OracleConfig {
            spectrum,
            ..Default::default()
        };
        let out = lmmse(&oracle_op, &frames, &unlit, noise_variance, &cfg)?;
        if !out.converged {
            return Err(format!(
                "the linear oracle did not converge in {} iterations",
                out.iterations
            ));
        }
        // the oracle estimates the unlit scene; the truth is as the reference sees it
        let est = match &reference_gain {
            Some(g) => out.image * g,
            None => out.image,
        };
        *o = eps_re(&est, &truth)?;
        if spectrum == Spectrum::Periodogram {
            periodogram_estimate = Some(est);
        }
    }
    let unlit_map = match &reference_gain {
        Some(g) => Some(unlit_reconstruction(
            &oracle_op, &frames, &bic, g, &map_cfg, &truth,
        )?),
        None => None,
    };
    let lost_band = {
        let sigma = match rcfg.operator.psf {
            Psf::Gaussian { sigma } if sigma > 0.0 => sigma,
            _ => return Err("the lost band needs a Gaussian PSF".into()),
        };
        let cutoff = (-LOST_BAND_MTF.ln() / 2.0).sqrt() / (std::f64::consts::PI * sigma);
        let split = |est: &Image| band_rms(&inner(&(est - &truth)), cutoff);
        LostBand {
            cutoff,
            recommended: split(&ideal_map.image),
            oracle: periodogram_estimate.as_ref().map_or((f64::NAN, f64::NAN), split),
            bicubic: split(&bic),
        }
    };
    let (ideal_map_field, ideal_map_relative) = match known_fields {
        Some(fields) => {
            let cfg = ReconstructionConfig {
                operator: OperatorConfig {
                    psf: level.psf,
                    ..map_cfg.operator
                },
                ..map_cfg
            };
            let run = |fields: &[Option<Image>], what: &'static str| -> Result<f64, String> {
                let inputs = FrameInputs {
                    blur_sigma: Some(fields),
                    ..Default::default()
                };
                let rec = reconstruct_with(&frames, &truths, 0, &inputs, &cfg).map_err(err(what))?;
                eps_re(&rec.image, &truth)
            };
            let known = run(&fields, "SR ideal MAP field")?;
            let relative = match map_cfg.operator.psf {
                Psf::Gaussian { sigma } => Some(run(
                    &relative_fields(&fields, sigma)?,
                    "SR ideal MAP relative field",
                )?),
                _ => None,
            };
            (Some(known), relative)
        }
        None => (None, None),
    };
    let phase_reg = register::Config::new(register::Method::Phase, Model::Affine);
    let phase_map = Pipeline::new(PipelineConfig {
        registration: phase_reg.clone(),
        reconstruction: map_cfg,
        ..pcfg.clone()
    })
    .run_with_registrar(&frames, &phase_reg)
    .map_err(err("SR phase MAP"))?;
    let (lr_h, lr_w) = frames[0].dim();
    let mut methods = Vec::new();
    for (method, _) in METHODS {
        let reg = register::Config::new(method, Model::Affine);
        let out = Pipeline::new(PipelineConfig {
            registration: reg.clone(),
            ..pcfg.clone()
        })
        .run_with_registrar(&frames, &reg)
        .map_err(err("SR registered"))?;
        let (mut sum, mut n, mut failed) = (0.0, 0usize, 0usize);
        for (k, d) in out.frames.iter().enumerate().skip(1) {
            match &d.registration {
                Some(r) => {
                    sum += mean_shift_error(&r.transform, &truths[k], lr_w, lr_h).map_err(err("eps_ms"))?;
                    n += 1;
                }
                None => failed += 1,
            }
        }
        let dropped = out.frames.iter().filter(|d| d.report.dropped).count().max(failed);
        let ms = if n > 0 { sum / n as f64 } else { f64::NAN };
        methods.push((ms, eps_re(&out.image, &truth)?, dropped));
    }
    Ok(Row {
        sigma: level.sigma,
        bicubic: eps_re(&bic, &truth)?,
        ideal: eps_re(&ideal.image, &truth)?,
        ideal_map: (eps_re(&ideal_map.image, &truth)?, map_sigma),
        ideal_map_estimated,
        ideal_map_cv,
        ideal_map_estimated_cv,
        ideal_map_field,
        ideal_map_relative,
        oracle: (oracle[0], oracle[1]),
        phase_map: eps_re(&phase_map.image, &truth)?,
        unlit_map,
        lost_band,
        methods,
    })
}

/// The recommended MAP solve of the unlit scene: `op` carries every frame's true gain
/// field (the reference's too), the pilot is the bicubic reference divided by its gain,
/// and the estimate is lit by `reference_gain` again for `eps_re` against `truth`.
fn unlit_reconstruction(
    op: &Operator,
    frames: &[Image],
    bicubic: &Image,
    reference_gain: &Image,
    config: &ReconstructionConfig,
    truth: &Image,
) -> Result<f64, String> {
    let Solver::Map(map_cfg) = config.solver else {
        return Err("the recommended solver is not MAP".into());
    };
    let weights: Vec<Image> = (0..op.len())
        .map(|k| op.support(k).ok_or_else(|| format!("frame {k} has no support")))
        .collect::<Result<_, _>>()?;
    let system = srrecon::system::System::new(op, frames, &weights).map_err(err("unlit system"))?;
    let pilot = bicubic / reference_gain;
    let (x, _) = srrecon::map::map(&system, pilot.view(), &map_cfg).map_err(err("unlit MAP"))?;
    eps_re(&(x * reference_gain), truth)
}

fn table(rows: &[Row]) -> String {
    let mut s = String::from(
        "| σ | Bicubic ε_re | Ideal reg. ε_re | RANSAC ε_ms | RANSAC ε_re | GD ε_ms | GD ε_re | Phase ε_ms | Phase ε_re | ideal / bicubic | phase / ideal |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s += &format!("| {:.2} | {:.3} | {:.3} |", r.sigma, r.bicubic, r.ideal);
        for (ms, re, dropped) in &r.methods {
            let note = if *dropped > 0 {
                format!(" ({dropped} dropped)")
            } else {
                String::new()
            };
            s += &format!(" {ms:.3} | {re:.3}{note} |");
        }
        let phase = r.methods.last().map_or(f64::NAN, |m| m.1);
        s += &format!(
            " {:.2} | {:+.1} % |\n",
            r.ideal / r.bicubic,
            100.0 * (phase / r.ideal - 1.0),
        );
    }
    s
}

/// The target for the recommended reconstruction's ratio to bicubic with true
/// transforms (sets 2 and 3 at sigma 1 and 6).
fn target(set: u32, sigma: f64) -> Option<f64> {
    if set == 1 {
        return None;
    }
    if (sigma - 1.0).abs() < 1e-9 {
        Some(0.6)
    } else if (sigma - 6.0).abs() < 1e-9 {
        Some(0.7)
    } else {
        None
    }
}

fn target_note(ratio: f64, t: Option<f64>) -> String {
    match t {
        Some(t) if ratio <= t => format!(" (≤ {t}: met)"),
        Some(t) => format!(" (≤ {t}: **missed**)"),
        None => String::new(),
    }
}

/// The cells "ε_re | ratio to bicubic (target note)" of an optional column (dashes
/// where the set does not have it).
fn ratio_cells(value: Option<f64>, bicubic: f64, t: Option<f64>) -> String {
    match value {
        Some(f) => {
            let fr = f / bicubic;
            format!(" {f:.3} | {fr:.3}{} |", target_note(fr, t))
        }
        None => " – | – |".into(),
    }
}

fn recommended_table(set: u32, rows: &[Row]) -> String {
    let field = rows.iter().any(|r| r.ideal_map_field.is_some());
    let mut s = String::from(
        "| σ | σ̂ (estimated) | Bicubic ε_re | Ideal, L1 / bicubic | Ideal, recommended ε_re | recommended / bicubic |",
    );
    if field {
        s += " Ideal, recommended + estimated blur fields ε_re | + estimated fields / bicubic | Ideal, recommended + known relative blur ε_re | + known relative / bicubic | Ideal, recommended + known blur fields ε_re | + known fields / bicubic |";
    }
    let unlit = rows.iter().any(|r| r.unlit_map.is_some());
    if unlit {
        s += " Ideal, recommended on the unlit scene (true gains) ε_re | + unlit / bicubic |";
    }
    s += " Ideal, recommended + cross-validated c_λ ε_re (c_λ) | + cross-validated / bicubic |";
    if field {
        s += " Ideal, + estimated fields + cross-validated ε_re | + fields + cross-validated / bicubic |";
    }
    s += " Phase, recommended ε_re | phase recommended / bicubic | Linear oracle, isotropic spectrum ε_re | / bicubic | Linear oracle, periodogram ε_re | / bicubic |\n|---|---|---|---|---|---|";
    if field {
        s += "---|---|---|---|---|---|---|---|";
    }
    if unlit {
        s += "---|---|";
    }
    s += "---|---|---|---|---|---|---|---|\n";
    for r in rows {
        let t = target(set, r.sigma);
        let ratio = r.ideal_map.0 / r.bicubic;
        s += &format!(
            "| {:.2} | {:.2} | {:.3} | {:.2} | {:.3} | {:.3}{} |",
            r.sigma,
            r.ideal_map.1,
            r.bicubic,
            r.ideal / r.bicubic,
            r.ideal_map.0,
            ratio,
            target_note(ratio, t)
        );
        if field {
            for v in [r.ideal_map_estimated, r.ideal_map_relative, r.ideal_map_field] {
                s += &ratio_cells(v, r.bicubic, t);
            }
        }
        if unlit {
            s += &ratio_cells(r.unlit_map, r.bicubic, t);
        }
        let (cv, c) = r.ideal_map_cv;
        let cvr = cv / r.bicubic;
        s += &format!(" {cv:.3} ({c:.3}) | {cvr:.3}{} |", target_note(cvr, t));
        if field {
            s += &ratio_cells(r.ideal_map_estimated_cv, r.bicubic, t);
        }
        s += &format!(
            " {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
            r.phase_map,
            r.phase_map / r.bicubic,
            r.oracle.0,
            r.oracle.0 / r.bicubic,
            r.oracle.1,
            r.oracle.1 / r.bicubic
        );
    }
    s
}

/// The figures of one set for `cargo xtask tables --check`
/// (`superres/set{N}/s{sigma}/{name}`).
fn figures(set: u32, rows: &[Row]) -> Vec<Figure> {
    let mut out = Vec::new();
    for r in rows {
        let phase = r.methods.last().map_or(f64::NAN, |m| m.1);
        let over_bicubic = |v: Option<f64>| v.map(|v| v / r.bicubic);
        // (name, value); a `None` value is a column this set does not have
        let named = [
            ("ideal_l1_over_bicubic", over_bicubic(Some(r.ideal))),
            ("phase_l1_over_ideal_l1", Some(phase / r.ideal)),
            (
                "ideal_recommended_over_bicubic",
                over_bicubic(Some(r.ideal_map.0)),
            ),
            ("phase_recommended_over_bicubic", over_bicubic(Some(r.phase_map))),
            (
                "linear_oracle_isotropic_over_bicubic",
                over_bicubic(Some(r.oracle.0)),
            ),
            (
                "linear_oracle_periodogram_over_bicubic",
                over_bicubic(Some(r.oracle.1)),
            ),
            (
                "ideal_recommended_estimated_blur_over_bicubic",
                over_bicubic(r.ideal_map_estimated),
            ),
            (
                "ideal_recommended_cv_over_bicubic",
                over_bicubic(Some(r.ideal_map_cv.0)),
            ),
            (
                "ideal_recommended_estimated_blur_cv_over_bicubic",
                over_bicubic(r.ideal_map_estimated_cv),
            ),
            ("ideal_recommended_unlit_over_bicubic", over_bicubic(r.unlit_map)),
            (
                "ideal_recommended_lost_band_error_over_bicubic",
                over_bicubic(Some(r.lost_band.recommended.1)),
            ),
            (
                "ideal_recommended_relative_blur_over_bicubic",
                over_bicubic(r.ideal_map_relative),
            ),
            (
                "ideal_recommended_blur_field_over_bicubic",
                over_bicubic(r.ideal_map_field),
            ),
        ];
        for (name, value) in named {
            if let Some(value) = value {
                out.push(Figure {
                    key: format!("superres/set{set}/s{:.2}/{name}", r.sigma),
                    value,
                });
            }
        }
    }
    out
}

/// Runs the SR experiments on the sets [`generate`] wrote under `gen_dir/superres/`,
/// writes the Markdown to `out_md` and returns it with the figures for the bounds.
pub fn tables(gen_dir: &Path, out_md: &Path) -> Result<(String, Vec<Figure>), String> {
    let root: PathBuf = gen_dir.join("superres");
    let text = std::fs::read_to_string(root.join("manifest.json"))
        .map_err(err("read superres manifest (run `cargo xtask datasets`)"))?;
    let manifest: Manifest = serde_json::from_str(&text).map_err(err("parse superres manifest"))?;
    let t0 = Instant::now();
    let mut figs = Vec::new();
    let mut lost = String::new();
    let mut md = String::from("# Multi-frame super-resolution (thesis ch 3.7.3, Table 3.3)\n\n");
    md += &format!(
        "Generated by `cargo xtask tables` from `cargo xtask datasets` (scene `{}`, HR {}x{}, {FRAMES} LR frames, \
         magnification {SCALE}, affine motion). SR: `srrecon` robust L1 without regularisation (the thesis's setting for [34]; \
         steepest descent, {SR_ITERATIONS} iterations), PSF of the set (set 2: the mid-range sigma); registration: `register` affine, \
         frame 0 the reference. ε_ms: mean shift error (eq 3.19, LR pixels, mean over frames 1–7); ε_re: RMSE (0..255) against the \
         truth without a {EVAL_MARGIN}-pixel HR border. \"dropped\": frames the pipeline left out (failed registration or outlying residual).\n\n\
         The second table of each set is the recommended reconstruction, `Solver::recommended()` (the CLI's default): regularised MAP \
         (`srrecon::map`: Huber data term, BTV + smoothness prior, weights chosen by empirical Bayes from the noise level σ̂ that \
         `srrecon::noise` estimates from the frames, preconditioned nonlinear CG to convergence). Its constants were calibrated once on \
         other scenes and set-ups, not on these sets. Targets (issue 5, true transforms, sets 2 and 3): ratio ≤ 0.6 at σ 1 and ≤ 0.7 at σ 6. \
         Set 2 also shows the recommended reconstruction with per-frame blur fields estimated from the frames \
         (`ReconstructionConfig::blur_field`, `srrecon::blur_field`: each frame's blur relative to the others, around the mid-range PSF) \
         and, as oracles, given the known fields' relative part (each frame's blur variance minus the frames' mean, around the mid-range PSF: \
         the best the estimator can find) and the known blur fields themselves (`srrecon::FrameInputs::blur_sigma`). \
         \"Cross-validated c_λ\": the same reconstruction with the BTV constant chosen per burst by 4-fold cross-validation over the frames \
         (`MapConfig::cross_validation`, the CLI's `--cross-validate`; about 12 times the time here; the chosen c_λ in brackets, the default is 0.2). \
         \"Linear oracle\" (xtask's `oracle` module): the linear minimum-mean-square-error estimate given everything — the true transforms, \
         PSF, blur fields (set 2) and every frame's gain field (set 3), the noise variance and, as the prior, the truth's own power spectrum: \
         averaged over rings of equal |f| (\"isotropic\": the scene's power law, which a method could estimate) or per frequency \
         (\"periodogram\": the most a linear method could know). No method is given these; the columns say how far the data themselves \
         carry a linear reconstruction.\n\n",
        manifest.levels.first().map_or("?", |l| l.scene.as_str()),
        HR_DIM.1,
        HR_DIM.0
    );
    for set in 1..=3u32 {
        let rows: Vec<Row> = manifest
            .levels
            .iter()
            .filter(|l| l.set == set)
            .map(|l| run_level(&root, l))
            .collect::<Result<_, _>>()?;
        if rows.is_empty() {
            continue;
        }
        let title = match set {
            1 => "Set 1 — Gaussian blur (window 4, variance 2), noise σ 1–6 (Table 3.3 analogue)",
            2 => "Set 2 — smoothly varying blur (window 5–9)",
            _ => {
                "Set 3 — uniform blur, a different radial illumination per frame (noise variance 3 = σ 1.73), with illumination compensation"
            }
        };
        md += &format!(
            "## {title}\n\n{}\nRecommended reconstruction:\n\n{}\n",
            table(&rows),
            recommended_table(set, &rows)
        );
        figs.extend(figures(set, &rows));
        for r in &rows {
            let LostBand {
                cutoff,
                recommended: rec,
                oracle,
                bicubic: bic,
            } = r.lost_band;
            lost += &format!(
                "| {set} | {:.2} | {cutoff:.3} | {:.3} | {:.2} / {:.2} | {:.3} | {:.2} / {:.2} | {:.3} | {:.2} / {:.2} |\n",
                r.sigma,
                r.ideal_map.0 / r.bicubic,
                rec.0,
                rec.1,
                rec.1 / r.bicubic,
                oracle.0,
                oracle.1,
                oracle.1 / r.bicubic,
                bic.0,
                bic.1,
            );
        }
        if set == 1 {
            md += "Thesis Table 3.3 (its own scene and sizes):\n\n| σ | Bicubic ε_re | Ideal reg. ε_re | RANSAC ε_ms | RANSAC ε_re | GD ε_ms | GD ε_re | Proposed ε_ms | Proposed ε_re |\n|---|---|---|---|---|---|---|---|---|\n";
            for r in THESIS_TABLE_3_3 {
                md += &format!(
                    "| {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                    r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]
                );
            }
            md += "\n";
        }
        if let Some((_, ms)) = THESIS_MS.iter().find(|(s, _)| *s == set) {
            md += &format!(
                "Thesis ε_ms on this set: GD {}, RANSAC {}, proposed {}.\n\n",
                ms[0], ms[1], ms[2]
            );
        }
    }
    md += &format!(
        "## Where the error lies (live)\n\n\
         The error RMS (grey levels, interior) split at the frequency where the set's PSF keeps {:.0} % of the contrast \
         (set 2: the mid-range PSF): below / above it, and the part above it alone as a ratio to bicubic's ε_re, for the \
         recommended reconstruction with true transforms, the periodogram linear oracle and bicubic (ε_re² = below² + above²). \
         Above the cutoff the frames keep a tenth or less of the scene's contrast: a ratio ≤ 0.7 needs the error there \
         alone below 0.7 x bicubic, with little room left below it — on set 3 at σ 6 the oracle's own error above the \
         cutoff is already about 0.65 x bicubic. Below the cutoff the recommended reconstruction leaves more than the oracle \
         on set 2 (its single PSF; the blur-field columns close part of that) and at σ 6.\n\n\
         | set | σ | cutoff (cycles / HR px) | recommended / bicubic | recommended below / above | above / bicubic | periodogram oracle below / above | above / bicubic | bicubic below / above |\n\
         |---|---|---|---|---|---|---|---|---|\n{lost}\n",
        100.0 * LOST_BAND_MTF
    );
    md += NOTES;
    md += &format!("\nRun time: {:.1} s.\n", t0.elapsed().as_secs_f64());
    if let Some(dir) = out_md.parent() {
        std::fs::create_dir_all(dir).map_err(err("mkdir results"))?;
    }
    std::fs::write(out_md, &md).map_err(err("write superres.md"))?;
    Ok((md, figs))
}
