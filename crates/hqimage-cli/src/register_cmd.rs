//! `hqimage register REF MOV`: estimates `H` with `x_mov = H x_ref` (DESIGN.md).
//!
//! With `--json` prints exactly one object on stdout:
//! `{"matrix": [[..],[..],[..]], "model", "method", "iterations", "converged", "time_ms"}`.
//! Colour inputs are registered on their luma; `--warped OUT` writes the moving image
//! (all its channels) brought into the reference frame, `out(x) = moving(H x)`.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use imaging::warp::{WarpOptions, warp};
use imaging::{ColorImage, Model};
use ndarray::{Array3, Axis};
use register::{Config, Method};

use crate::error::{CliError, CliResult};
use crate::output::{check_output, write_atomic};

/// Arguments of `hqimage register`.
#[derive(Debug, Args)]
pub struct RegisterArgs {
    /// Reference image.
    pub reference: PathBuf,
    /// Moving image (its size may differ from the reference's: a crop, a wider view).
    pub moving: PathBuf,
    /// Transform model: translation, similarity, affine, projective (alias homography).
    #[arg(long, default_value = "affine")]
    pub model: Model,
    /// Method: phase, gd, ransac, fmt, phasecorr.
    #[arg(long, default_value = "phase")]
    pub method: Method,
    /// Write the moving image warped into the reference frame here.
    #[arg(long, value_name = "OUT")]
    pub warped: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Replace the --warped output if it exists.
    #[arg(long)]
    pub force: bool,
}

fn load(path: &std::path::Path) -> CliResult<ColorImage> {
    imaging::io::load_color(path).map_err(|e| CliError::input("cannot read image", e))
}

/// Exit status 2 for errors about the input itself, 1 for failures of the registration.
fn classify(e: register::Error) -> CliError {
    use register::Error as E;
    match e {
        E::SizeMismatch { .. }
        | E::TooSmall { .. }
        | E::UnsupportedModel { .. }
        | E::InvalidParameter { .. } => CliError::input("bad input", e),
        other => CliError::processing("registration failed", other),
    }
}

/// Runs `hqimage register`.
pub fn run(args: &RegisterArgs) -> CliResult<()> {
    if !args.method.supports(args.model) {
        return Err(CliError::Usage(format!(
            "method {} does not support the {} model",
            args.method.name(),
            args.model
        )));
    }
    if let Some(out) = &args.warped {
        check_output(out, &[&args.reference, &args.moving], args.force)?;
    }
    let (rc, mc) = (load(&args.reference)?, load(&args.moving)?);
    let grey = |c: &ColorImage| imaging::image::to_grey(c.view()).map_err(|e| CliError::input("image", e));
    let (r, m) = (grey(&rc)?, grey(&mc)?);
    let cfg = Config::new(args.method, args.model);
    let pb = crate::progress::spinner(&format!("registering ({}, {})", args.method.name(), args.model));
    let t0 = Instant::now();
    let reg = register::register(r.view(), m.view(), &cfg);
    let time_ms = t0.elapsed().as_secs_f64() * 1e3;
    pb.finish_and_clear();
    let reg = reg.map_err(classify)?;
    let h = reg.transform;
    if let Some(out) = &args.warped {
        let (rows, cols) = r.dim();
        let channels = mc.dim().2;
        let mut warped = Array3::zeros((rows, cols, channels));
        for c in 0..channels {
            let w = warp(
                mc.index_axis(Axis(2), c),
                &h,
                (rows, cols),
                &WarpOptions::default(),
            )
            .map_err(|e| CliError::processing("warp", e))?;
            warped.index_axis_mut(Axis(2), c).assign(&w.image);
        }
        write_atomic(out, |tmp| {
            imaging::io::save_color(tmp, warped.view(), imaging::io::BitDepth::Eight)
                .map_err(|e| CliError::input("cannot write --warped", e))
        })?;
    }
    let m = h.matrix();
    if args.json {
        let v = serde_json::json!({
            "matrix": m,
            "model": args.model.name(),
            "method": args.method.name(),
            "iterations": reg.iterations,
            "converged": reg.converged,
            "time_ms": time_ms,
        });
        println!("{v}");
    } else {
        println!(
            "model {} method {} ({} iterations, {:.1} ms)",
            args.model,
            args.method.name(),
            reg.iterations,
            time_ms
        );
        for row in m {
            println!("{:>14.8} {:>14.8} {:>14.8}", row[0], row[1], row[2]);
        }
    }
    Ok(())
}
