//! `hqimage procam CAPTURED --out RESTORED [--centers CENTERS.csv] [--virtualize K]`:
//! removes the projector's pixelation and defocus from one capture of a projected
//! image (DESIGN.md; thesis ch 5, crate `procam`).
//!
//! The projected pixels are located from local phase on the luma, indexed as a
//! lattice and each restored to the brightness it would have without the gaps between
//! projector pixels and without defocus (`--values model`, the default: a fit of the
//! re-formation model; `--values window`: the thesis's 3 x 3 mean at each centre).
//! `--texture T` keeps that share of the scene's own texture (default 1; 0 for a
//! uniform screen). `--curved` follows a lattice on a curved surface with local
//! quadratic instead of affine fits. `--virtualize K` simulates a projector with `K x K` pixels per
//! pixel. `--centers CENTERS.csv` writes the located centre-high-pixels, header
//! `x,y,i,j`: camera pixel coordinates (origin at the centre of the top-left pixel)
//! and the lattice index, `i` along the line set nearer the x axis, `j` along the
//! other, both from 0 — the projector column and row up to one offset.
//!
//! With `--json` prints one object on stdout: `{"output", "width", "height",
//! "channels", "centers", "unindexed", "period", "footprint": {"fill", "blur"} | null,
//! "ambient": [...], "virtualize", "centers_file", "time_ms"}`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use imaging::{ColorImage, Image};
use ndarray::Axis;
use procam::restore::CellValues;
use procam::{Lattice, ProcamConfig};

use crate::error::{CliError, CliResult};
use crate::output::{check_output, write_atomic};

/// How the cell values are obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Values {
    /// Fit of the re-formation model (depixelation and deblurring).
    Model,
    /// The thesis's 3 x 3 mean at each centre-high-pixel.
    Window,
}

/// Arguments of `hqimage procam`.
#[derive(Debug, Args)]
pub struct ProcamArgs {
    /// The captured image (grey or colour).
    pub captured: PathBuf,
    /// The restored image (same size and channels as the capture).
    #[arg(long)]
    pub out: PathBuf,
    /// Write the located centre-high-pixels here as CSV (`x,y,i,j`).
    #[arg(long, value_name = "CENTERS.csv")]
    pub centers: Option<PathBuf>,
    /// Virtualise a projector with K x K pixels per projector pixel (1: plain restoration).
    #[arg(long, default_value_t = 1, value_name = "K")]
    pub virtualize: usize,
    /// How each projected pixel's value is obtained.
    #[arg(long, value_enum, default_value_t = Values::Model)]
    pub values: Values,
    /// Share of the scene's texture kept, 0..1 (0: a uniform screen).
    #[arg(long, default_value_t = 1.0)]
    pub texture: f32,
    /// The projection falls on a curved surface (or through a wide-angle lens): follow
    /// the lattice with local quadratic instead of affine fits.
    #[arg(long)]
    pub curved: bool,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Replace existing outputs.
    #[arg(long)]
    pub force: bool,
}

/// Exit status 2 for errors about the input, 1 when no lattice could be restored.
fn classify(e: procam::Error) -> CliError {
    use procam::Error as E;
    match e {
        E::Empty { .. } | E::NonFinite { .. } | E::SizeMismatch { .. } | E::InvalidParameter { .. } => {
            CliError::input("bad input", e)
        }
        other => CliError::processing("projector artifact removal failed", other),
    }
}

/// The restored image, in the capture's channels.
enum Restored {
    Grey(Image),
    Colour(ColorImage),
}

/// `x,y,i,j` rows of the lattice.
fn centres_csv(lattice: &Lattice) -> String {
    let mut s = String::from("x,y,i,j\n");
    for c in &lattice.centres {
        let _ = writeln!(s, "{:.4},{:.4},{},{}", c.x, c.y, c.i, c.j);
    }
    s
}

/// Runs `hqimage procam`.
pub fn run(args: &ProcamArgs) -> CliResult<()> {
    if args.virtualize == 0 {
        return Err(CliError::Usage("--virtualize must be >= 1".into()));
    }
    if !(0.0..=1.0).contains(&args.texture) {
        return Err(CliError::Usage(format!(
            "--texture {} must be in [0, 1]",
            args.texture
        )));
    }
    let input: &Path = &args.captured;
    check_output(&args.out, &[input], args.force)?;
    if let Some(c) = &args.centers {
        check_output(c, &[input, &args.out], args.force)?;
    }
    let captured: ColorImage =
        imaging::io::load_color(input).map_err(|e| CliError::input("cannot read captured image", e))?;
    let is_colour = {
        let (a, b) = (captured.index_axis(Axis(2), 0), captured.index_axis(Axis(2), 1));
        a != b || captured.index_axis(Axis(2), 2) != a
    };
    let mut cfg = ProcamConfig::default();
    cfg.restore.virtualize = args.virtualize;
    cfg.restore.texture = args.texture;
    cfg.lattice.quadratic_smoothing = args.curved;
    if args.values == Values::Window {
        cfg.restore.values = CellValues::CentreWindow { radius: 1 };
    }
    let t0 = Instant::now();
    let pb = crate::progress::spinner("locating projected pixels");
    let (restored, lattice, footprint, ambient) = if is_colour {
        let r = procam::restore_capture_color(captured.view(), &cfg).map_err(classify)?;
        (Restored::Colour(r.image), r.lattice, r.footprint, r.ambient)
    } else {
        let grey = captured.index_axis(Axis(2), 0).to_owned();
        let r = procam::restore_capture(grey.view(), &cfg).map_err(classify)?;
        (Restored::Grey(r.image), r.lattice, r.footprint, r.ambient)
    };
    pb.finish_and_clear();
    let time_ms = t0.elapsed().as_secs_f64() * 1e3;
    write_atomic(&args.out, |tmp| {
        let depth = imaging::io::BitDepth::Eight;
        match &restored {
            Restored::Grey(g) => imaging::io::save_grey(tmp, g.view(), depth),
            Restored::Colour(c) => imaging::io::save_color(tmp, c.view(), depth),
        }
        .map_err(|e| CliError::input("cannot write output", e))
    })?;
    if let Some(c) = &args.centers {
        write_atomic(c, |tmp| {
            std::fs::write(tmp, centres_csv(&lattice))
                .map_err(|e| CliError::Processing(format!("cannot write {}: {e}", c.display())))
        })?;
    }
    let (h, w, ch) = captured.dim();
    if args.json {
        let v = serde_json::json!({
            "output": args.out.display().to_string(),
            "width": w,
            "height": h,
            "channels": if is_colour { ch } else { 1 },
            "centers": lattice.centres.len(),
            "unindexed": lattice.unindexed,
            "period": lattice.period,
            "footprint": footprint.map(|f| serde_json::json!({"fill": f.fill, "blur": f.blur})),
            "ambient": ambient,
            "virtualize": args.virtualize,
            "centers_file": args.centers.as_ref().map(|p| p.display().to_string()),
            "time_ms": time_ms,
        });
        println!("{v}");
    } else {
        eprintln!(
            "restored {} ({}x{}): {} projected pixels, period {:.2} px, {:.0} ms",
            args.out.display(),
            w,
            h,
            lattice.centres.len(),
            lattice.period,
            time_ms
        );
    }
    Ok(())
}
