//! `hqimage superres FRAME... --scale S --out HR`: multi-frame super-resolution
//! (DESIGN.md). Frames are registered to the reference with `--register` (default
//! phase, affine) unless `--transforms T.json` gives `{"matrices": [H_0, H_1, ...]}`
//! with `H_k` mapping reference LR pixel coordinates to frame k's. A periodic
//! reference (a facade, a fabric), which `hqimage register` refuses as ambiguous, is
//! registered locally from the identity as burst frames move little, and a frame that
//! moved more than a quarter of the repeat is dropped
//! (`srrecon::Registrar::register_burst_frame`); the JSON's per-frame
//! `registration_note` says so.
//!
//! Reconstruction (`--solver`): by default the recommended regularised MAP
//! reconstruction (`srrecon::Solver::recommended()`: Huber data term, BTV and
//! smoothness prior with weights chosen automatically from the noise level estimated
//! from the frames, or given with `--noise SIGMA`), solved to convergence; `--solver l1`
//! is the thesis's unregularised robust L1 reconstruction after Farsiu et al. (its
//! Table 3.3 setting), which amplifies noise on noisy bursts. The imaging model's PSF
//! is a Gaussian of `--psf SIGMA` HR pixels; by default (`--psf auto`) its width is
//! estimated from the frames' power spectrum and 0.7 of the fitted blur is used, at
//! most 1.3 times the blur fitted on the sharpest textured tile (`srrecon::blind_psf`:
//! an assumed PSF wider than the real one makes the result ring, a narrower one only
//! leaves part of the blur in; JSON `psf`); `--blur-field`
//! estimates how each frame's blur varies around it over the image (`srrecon::blur_field`;
//! JSON `blur_field_explained`, the fraction of the frames' misfit under the single PSF
//! the variation explains, and per frame `blur_sigma_range`);
//! `--cross-validate` chooses the map solver's regularisation weight per burst by
//! cross-validation over the frames (`srrecon::map`, 3–12 times the time). Each
//! frame's brightness relative to the reference is compensated by a smooth fitted
//! gain field and a constant offset (`srrecon::illumination`; JSON `gain_range`,
//! `offset`) unless `--no-illumination` is given. Regions of a frame that the reconstruction does not
//! explain (a moving object) are left out of it pixel by pixel, whole frames that do
//! not fit are down-weighted or dropped (`srrecon::FrameWeighting`; JSON
//! `outlier_fraction`, `weight`, `dropped`, `reason`). On bursts sharp enough to
//! alias (the PSF at most 0.3 LR pixels), a registration with a model richer than
//! translation is weighed against a translation-only one and, if that loses and the
//! model is richer than a similarity, against a similarity one; the transforms whose
//! reconstruction predicts the frames better are kept (aliasing biases the richer
//! model's extra terms; JSON `motion_comparisons`, one object per comparison made:
//! the simpler `model`, the ratio of the two registrations' residuals (null when the
//! simpler one lost half the frames the model registered or more), both misfits in
//! grey levels and each reconstruction's solver iterations (null when the residual
//! ratio alone ruled the simpler model out) and `kept_simpler`; `--keep-model` skips
//! it); then the registered transforms are
//! refined against the reconstruction — each frame re-registered to the frame the model
//! predicts from the HR estimate, up to twice — unless `--no-refine` is given
//! (`srrecon::refine`; JSON `refinement`: accepted, motion in LR pixels, residuals);
//! supplied transforms are used as given.
//!
//! Frames read from JPEG files: their compression error is noise to the
//! reconstruction, but the high-pass noise estimate cannot see it (the quantiser
//! removed the high frequencies it looks at), so the coarsest luminance quantisation
//! table of the files is read and the noise estimate includes the error it implies
//! (`srrecon::compression`; JSON `jpeg`: how many frames are JPEG files and the RMS
//! quantisation step). Frames compressed and then stored without loss (PNG made from
//! JPEG, also when cut out of the decoded images at any offset) are recognised by the
//! steps their pixels show, with the same effect (`srrecon::noise`). `--noise`
//! overrides both.
//!
//! Colour: by default the luma (BT.601 Y) is reconstructed with the multi-frame method
//! and the chroma (Cb, Cr) of the reference frame is up-scaled bicubically, since the
//! eye sees detail mostly in luma; `--channels all` reconstructs R, G and B each with
//! the multi-frame method (same transforms, three times the work).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use imaging::geometry::Transform;
use imaging::jpeg::QuantTable;
use imaging::warp::Interpolation;
use imaging::{ColorImage, Image, Model};
use ndarray::{Array3, Axis};
use register::Method;
use srrecon::blind_psf::BlindPsfConfig;
use srrecon::blur_field::BlurFieldConfig;
use srrecon::illumination::IlluminationConfig;
use srrecon::map::{CrossValidation, MapConfig, NoiseLevel};
use srrecon::psf::Psf;
use srrecon::refine::RefineConfig;
use srrecon::{Pipeline, PipelineConfig, PipelineOutput, Solver};

use crate::error::{CliError, CliResult};
use crate::output::{check_output, write_atomic};

/// Which channels of a colour burst the multi-frame method reconstructs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Channels {
    /// Luma by super-resolution, chroma of the reference by bicubic interpolation.
    Luma,
    /// Every RGB channel by super-resolution.
    All,
}

/// The PSF of `hqimage superres`: given, or estimated from the frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PsfChoice {
    /// Estimated blindly (`srrecon::blind_psf`), this fraction of the fitted blur used
    /// (`None`: the default fraction).
    Auto(Option<f64>),
    /// A Gaussian of this standard deviation, HR pixels.
    Sigma(f64),
}

fn parse_psf(v: &str) -> Result<PsfChoice, String> {
    let lower = v.to_ascii_lowercase();
    if lower == "auto" {
        return Ok(PsfChoice::Auto(None));
    }
    if let Some(f) = lower.strip_prefix("auto:") {
        return match f.parse::<f64>() {
            Ok(f) if (0.0..=1.0).contains(&f) => Ok(PsfChoice::Auto(Some(f))),
            _ => Err(format!("{v}: the fraction after `auto:` must be in [0, 1]")),
        };
    }
    match v.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 => Ok(PsfChoice::Sigma(s)),
        _ => Err(format!(
            "{v} is neither `auto`, `auto:FRACTION` nor a finite number > 0"
        )),
    }
}

/// The reconstruction method of `hqimage superres`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SolverChoice {
    /// Regularised MAP with automatic weights from the noise level (recommended).
    Map,
    /// Unregularised robust L1 (Farsiu et al.), the thesis's Table 3.3 setting.
    L1,
}

/// Arguments of `hqimage superres`.
#[derive(Debug, Args)]
pub struct SuperresArgs {
    /// The low-resolution frames. The HR grid follows the reference; a frame of
    /// another size counts where it overlaps the reference.
    #[arg(required = true, num_args = 1..)]
    pub frames: Vec<PathBuf>,
    /// Magnification (> 1; non-integer allowed, e.g. 1.8 or 2.2).
    #[arg(long)]
    pub scale: f64,
    /// Output image.
    #[arg(long)]
    pub out: PathBuf,
    /// Index of the reference frame, whose grid the output is aligned with.
    #[arg(long, default_value_t = 0)]
    pub reference: usize,
    /// Registration method: phase, gd or ransac.
    #[arg(long = "register", default_value = "phase")]
    pub method: Method,
    /// Model of the frame-to-reference transforms.
    #[arg(long, default_value = "affine")]
    pub model: Model,
    /// Known transforms {"matrices": [H_0, ...]} (reference LR -> frame k LR); replaces registration.
    #[arg(long, value_name = "T.json")]
    pub transforms: Option<PathBuf>,
    /// Reconstruction method: map (regularised, automatic weights; recommended) or l1
    /// (the thesis's unregularised robust L1).
    #[arg(long, value_enum, default_value = "map")]
    pub solver: SolverChoice,
    /// Noise standard deviation of the frames (grey levels, 0..255 scale) for the map
    /// solver; default: estimated from the frames.
    #[arg(long, value_name = "SIGMA")]
    pub noise: Option<f64>,
    /// Gaussian PSF of the imaging model: standard deviation in output (HR) pixels, or
    /// `auto` to estimate it from the frames' spectrum and use 0.7 of the fitted blur,
    /// the fit bounded by the sharpest textured part of the frames (`auto:FRACTION` for
    /// another fraction; a PSF assumed too wide makes the result ring, one too narrow
    /// only leaves part of the blur in)
    #[arg(long = "psf", value_name = "SIGMA|auto[:FRACTION]", default_value = "auto", value_parser = parse_psf)]
    pub psf: PsfChoice,
    /// Estimate a smoothly varying blur per frame around the PSF (frames blurred
    /// differently: focus breathing, lens softness towards the corners). Not with a
    /// PSF estimated as no blur (`--psf auto` on a sharp burst), which is kept.
    #[arg(long)]
    pub blur_field: bool,
    /// Skip the per-frame illumination compensation. By default a smooth gain field of
    /// each frame relative to the reference is fitted (exposure flicker, uneven or
    /// moving light), which costs nothing measurable on evenly lit bursts.
    #[arg(long)]
    pub no_illumination: bool,

    /// Skip refining the registration against the reconstruction. By default, on
    /// bursts sharp enough to alias (PSF at most 0.3 LR pixels), each registered frame
    /// is re-registered (up to twice) to the frame the imaging model predicts from the
    /// HR estimate, which has the frame's aliases, and the reconstruction repeated
    /// (`srrecon::refine`; about three times the pipeline's time on such bursts)
    #[arg(long)]
    pub no_refine: bool,
    /// Keep the registration's model (--model) on aliased bursts. By default, with a
    /// model richer than translation, such bursts are also registered with
    /// translations only and the transforms whose reconstruction predicts the frames
    /// better are kept: aliasing biases the richer model's extra terms far more than a
    /// shift (`srrecon::refine`, "Which motion model"). Off with --no-refine too
    #[arg(long)]
    pub keep_model: bool,
    /// Choose the map solver's regularisation weight by cross-validation over the
    /// frames (3-12 times slower; helps where the calibrated weight is far from the burst's best, on average no better).
    #[arg(long)]
    pub cross_validate: bool,
    /// Channels of a colour burst to reconstruct with the multi-frame method.
    #[arg(long, value_enum, default_value = "luma")]
    pub channels: Channels,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Replace OUT if it exists.
    #[arg(long)]
    pub force: bool,
}

fn read_transforms(path: &Path, n: usize) -> CliResult<Vec<Transform>> {
    let text = std::fs::read_to_string(path).map_err(|e| CliError::input(&path.display().to_string(), e))?;
    #[derive(serde::Deserialize)]
    struct File {
        matrices: Vec<[[f64; 3]; 3]>,
    }
    let f: File = serde_json::from_str(&text).map_err(|e| CliError::input(&path.display().to_string(), e))?;
    if f.matrices.len() != n {
        return Err(CliError::Usage(format!(
            "{}: {} matrices for {n} frames",
            path.display(),
            f.matrices.len()
        )));
    }
    f.matrices
        .into_iter()
        .map(|m| Transform::from_matrix(m).map_err(|e| CliError::input("--transforms", e)))
        .collect()
}

/// BT.601 full-range RGB -> (Y, Cb, Cr) planes.
fn to_ycbcr(c: &ColorImage) -> [Image; 3] {
    let (h, w, _) = c.dim();
    let mut out = [Image::zeros((h, w)), Image::zeros((h, w)), Image::zeros((h, w))];
    for y in 0..h {
        for x in 0..w {
            let (r, g, b) = (c[[y, x, 0]], c[[y, x, 1]], c[[y, x, 2]]);
            out[0][[y, x]] = 0.299 * r + 0.587 * g + 0.114 * b;
            out[1][[y, x]] = 128.0 - 0.168_736 * r - 0.331_264 * g + 0.5 * b;
            out[2][[y, x]] = 128.0 + 0.5 * r - 0.418_688 * g - 0.081_312 * b;
        }
    }
    out
}

fn from_ycbcr(y: &Image, cb: &Image, cr: &Image) -> ColorImage {
    let (h, w) = y.dim();
    Array3::from_shape_fn((h, w, 3), |(r, c, k)| {
        let (l, u, v) = (y[[r, c]], cb[[r, c]] - 128.0, cr[[r, c]] - 128.0);
        match k {
            0 => l + 1.402 * v,
            1 => l - 0.344_136 * u - 0.714_136 * v,
            _ => l + 1.772 * u,
        }
    })
}

fn classify(e: srrecon::Error) -> CliError {
    use srrecon::Error as E;
    match e {
        E::NoFrames | E::SizeMismatch { .. } | E::InvalidScale(_) | E::Empty { .. } | E::NonFinite { .. } => {
            CliError::input("bad input", e)
        }
        // frames too small for the blind PSF estimate of `--psf auto`: the input's fault
        E::InvalidParameter {
            name: "frame side", ..
        } => CliError::input("bad input", e),
        other => CliError::processing("super-resolution failed", other),
    }
}

/// The coarsest luminance quantisation table among the frames that are JPEG files
/// (largest mean square step) and how many frames are: the noise estimate then
/// includes the compression error (`srrecon::compression`).
fn coarsest_jpeg_table(frames: &[PathBuf]) -> CliResult<Option<(QuantTable, usize)>> {
    let mut found: Option<(QuantTable, usize)> = None;
    for p in frames {
        let table =
            imaging::io::load_jpeg_quantization(p).map_err(|e| CliError::input("cannot read frame", e))?;
        if let Some(t) = table {
            found = Some(match found {
                Some((best, n)) if best.mean_square_step() >= t.mean_square_step() => (best, n + 1),
                Some((_, n)) => (t, n + 1),
                None => (t, 1),
            });
        }
    }
    Ok(found)
}

/// Runs `hqimage superres`.
pub fn run(args: &SuperresArgs) -> CliResult<()> {
    if !(args.scale.is_finite() && args.scale > 1.0) {
        return Err(CliError::Usage(format!("--scale {} must be > 1", args.scale)));
    }
    if args.reference >= args.frames.len() {
        return Err(CliError::Usage(format!(
            "--reference {} but only {} frames",
            args.reference,
            args.frames.len()
        )));
    }
    if !matches!(args.method, Method::Phase | Method::Gd | Method::Ransac) {
        return Err(CliError::Usage("--register must be phase, gd or ransac".into()));
    }
    if let Some(n) = args.noise {
        if !(n.is_finite() && n >= 0.0) {
            return Err(CliError::Usage(format!("--noise {n} must be finite and >= 0")));
        }
        if args.solver != SolverChoice::Map {
            return Err(CliError::Usage("--noise applies to --solver map only".into()));
        }
    }
    if args.cross_validate && args.solver != SolverChoice::Map {
        return Err(CliError::Usage(
            "--cross-validate applies to --solver map only".into(),
        ));
    }
    let inputs: Vec<&Path> = args.frames.iter().map(PathBuf::as_path).collect();
    check_output(&args.out, &inputs, args.force)?;
    let colour: Vec<ColorImage> = args
        .frames
        .iter()
        .map(|p| imaging::io::load_color(p).map_err(|e| CliError::input("cannot read frame", e)))
        .collect::<CliResult<_>>()?;
    let is_colour = colour.iter().any(|c| {
        let (a, b) = (c.index_axis(Axis(2), 0), c.index_axis(Axis(2), 1));
        a != b || c.index_axis(Axis(2), 2) != a
    });
    let grey: Vec<Image> = colour
        .iter()
        .map(|c| imaging::image::to_grey(c.view()).map_err(|e| CliError::input("frame", e)))
        .collect::<CliResult<_>>()?;

    let mut cfg = PipelineConfig {
        reference: args.reference,
        ..Default::default()
    };
    cfg.registration = register::Config::new(args.method, args.model);
    cfg.reconstruction.operator.scale = args.scale;
    match args.psf {
        PsfChoice::Sigma(sigma) => cfg.reconstruction.operator.psf = Psf::Gaussian { sigma },
        PsfChoice::Auto(fraction) => {
            let d = BlindPsfConfig::default();
            cfg.blind_psf = Some(BlindPsfConfig {
                deblur_fraction: fraction.unwrap_or(d.deblur_fraction),
                ..d
            });
        }
    }
    cfg.reconstruction.blur_field = args.blur_field.then(BlurFieldConfig::default);
    cfg.reconstruction.illumination = (!args.no_illumination).then(IlluminationConfig::default);
    cfg.refine_registration = (!args.no_refine).then(|| RefineConfig {
        compare_simpler_models: !args.keep_model,
        ..RefineConfig::default()
    });
    cfg.reconstruction.solver = match args.solver {
        SolverChoice::L1 => Solver::default(),
        SolverChoice::Map => {
            let mut m = MapConfig::default();
            if let Some(n) = args.noise {
                m.noise = NoiseLevel::Known(n);
            }
            m.cross_validation = args.cross_validate.then(CrossValidation::default);
            Solver::Map(m)
        }
    };
    let jpeg = coarsest_jpeg_table(&args.frames)?;
    if let Some((table, _)) = jpeg {
        cfg = cfg.with_jpeg_quantization(table);
    }
    let pipeline = Pipeline::new(cfg.clone());
    let t0 = Instant::now();
    let pb = crate::progress::bar(grey.len() as u64, "super-resolving");
    let luma: PipelineOutput = match &args.transforms {
        Some(p) => {
            let t = read_transforms(p, grey.len())?;
            pipeline.run_with_transforms(&grey, &t)
        }
        None => pipeline.run(&grey),
    }
    .map_err(classify)?;
    pb.set_position(grey.len() as u64);
    let transforms: Vec<Transform> = luma.frames.iter().map(|f| f.transform).collect();
    let result = if !is_colour {
        None
    } else {
        match args.channels {
            Channels::Luma => {
                let reference = &colour[args.reference];
                let ycc = to_ycbcr(reference);
                let up = |p: &Image| {
                    imaging::resample::resize(p.view(), args.scale, Interpolation::Bicubic)
                        .map_err(|e| CliError::processing("resize", e))
                };
                let (cb, cr) = (up(&ycc[1])?, up(&ycc[2])?);
                if cb.dim() != luma.image.dim() {
                    return Err(CliError::Processing("chroma and luma grids differ".into()));
                }
                Some(from_ycbcr(&luma.image, &cb, &cr))
            }
            Channels::All => {
                // every channel with the PSF found on the luma
                let mut fixed = cfg.clone();
                if let Some(e) = &luma.psf_estimate {
                    fixed.blind_psf = None;
                    fixed.reconstruction.operator.psf = e.psf();
                }
                let pipeline = Pipeline::new(fixed);
                let (h, w) = luma.image.dim();
                let mut out = Array3::zeros((h, w, 3));
                for c in 0..3 {
                    let ch: Vec<Image> = colour
                        .iter()
                        .map(|f| f.index_axis(Axis(2), c).to_owned())
                        .collect();
                    let o = pipeline.run_with_transforms(&ch, &transforms).map_err(classify)?;
                    out.index_axis_mut(Axis(2), c).assign(&o.image);
                }
                Some(out)
            }
        }
    };
    pb.finish_and_clear();
    let time_ms = t0.elapsed().as_secs_f64() * 1e3;
    write_atomic(&args.out, |tmp| {
        let depth = imaging::io::BitDepth::Eight;
        match &result {
            Some(c) => imaging::io::save_color(tmp, c.view(), depth),
            None => imaging::io::save_grey(tmp, luma.image.view(), depth),
        }
        .map_err(|e| CliError::input("cannot write output", e))
    })?;
    let (h, w) = luma.image.dim();
    if args.json {
        let frames: Vec<serde_json::Value> = luma
            .frames
            .iter()
            .map(|f| {
                serde_json::json!({
                    "matrix": f.transform.matrix(),
                    "converged": f.registration.as_ref().map(|r| r.converged),
                    "registration_error": f.registration_error,
                    "registration_note": f.registration_note,
                    "weight": f.report.weight,
                    "dropped": f.report.dropped,
                    "reason": f.report.reason,
                    "blur_sigma_range": f.report.blur_sigma_range.map(|(lo, hi)| [lo, hi]),
                    "gain_range": f.report.gain_range.map(|(lo, hi)| [lo, hi]),
                    "offset": f.report.offset,
                    "outlier_fraction": f.report.outlier_fraction,
                    "refinement": f.refinement.map(|r| serde_json::json!({
                        "accepted": r.accepted,
                        "motion": r.motion,
                        "residual": [r.residual.0, r.residual.1],
                        "iterations": r.iterations,
                    })),
                })
            })
            .collect();
        let map = luma.reconstruction.solve.map.map(|m| {
            serde_json::json!({
                "noise_sigma": m.noise_sigma,
                "btv_constant": m.btv_constant,
                "cross_validation": m.cross_validation.map(|c| serde_json::json!({
                    "folds": c.folds,
                    "trials": c.trials,
                    "score": c.score,
                })),
                "btv_weight": m.btv_weight,
                "tikhonov_weight": m.tikhonov_weight,
                "gaussian_share": m.gaussian_share,
                "edge_epsilon": m.edge_epsilon,
            })
        });
        let psf = match (&luma.psf_estimate, args.psf) {
            (Some(e), _) => serde_json::json!({
                "sigma": e.psf_sigma,
                "source": "estimated",
                "estimated_total_sigma": e.total_sigma,
                "sharpest_tile_sigma": e.sharpest_tile_sigma,
                "spectral_exponent": e.spectral_exponent,
                "fit_rms": e.fit_rms,
            }),
            (None, PsfChoice::Sigma(s)) => serde_json::json!({"sigma": s, "source": "given"}),
            (None, PsfChoice::Auto(_)) => serde_json::Value::Null,
        };
        let v = serde_json::json!({
            "output": args.out.display().to_string(),
            "width": w,
            "height": h,
            "scale": args.scale,
            "reference": args.reference,
            "solver": match args.solver {
                SolverChoice::Map => "map",
                SolverChoice::L1 => "l1",
            },
            "psf": psf,
            "motion_comparisons": luma.motion_comparisons.iter().map(|c| serde_json::json!({
                "model": c.model.name(),
                "residual_ratio": c.residual_ratio,
                "misfit": c.misfits.map(|m| m.misfit),
                "simpler_misfit": c.misfits.map(|m| m.simpler_misfit),
                "iterations": c.misfits.map(|m| m.iterations),
                "simpler_iterations": c.misfits.map(|m| m.simpler_iterations),
                "kept_simpler": c.kept_simpler,
            })).collect::<Vec<_>>(),
            "regularization": map,
            "jpeg": jpeg.map(|(table, frames)| serde_json::json!({
                "frames": frames,
                "rms_step": table.mean_square_step().sqrt(),
            })),
            "blur_field_explained": luma.reconstruction.blur_field_explained,
            "iterations": luma.reconstruction.solve.iterations,
            "frames": frames,
            "time_ms": time_ms,
        });
        println!("{v}");
    } else {
        let used = luma.frames.iter().filter(|f| !f.report.dropped).count();
        eprintln!(
            "wrote {} ({w}x{h}) from {used} of {} frames in {:.0} ms",
            args.out.display(),
            luma.frames.len(),
            time_ms
        );
    }
    Ok(())
}
