//! `hqimage lens calibrate CAPTURES.csv --out CALIBRATION.json` and
//! `hqimage lens plan CALIBRATION.json --zoom Z --focus T --magnification M`: zoom-lens
//! calibration from checkerboard focus sweeps and the right-zoom setting (DESIGN.md;
//! thesis section 4.4, crate `zoomlens-calib`).
//!
//! `CAPTURES.csv` has the header `file,distance,zoom,focus` and optionally a `lens`
//! column (in any order): the image (relative to the CSV's directory), the board's
//! distance from the lens in metres, the zoom and focus motor positions, and the lens
//! index (0 = widest, default 0) when several lenses are calibrated together. Each
//! (lens, distance, zoom) needs a focus sweep of at least three captures that brackets
//! the sharp setting; each lens needs two zoom positions at least. Fields are plain
//! comma-separated values (no quoting).
//!
//! `calibrate --json` prints `{"output", "captures", "lenses": [{"captures", "samples",
//! "zoom_range", "distance_range", "max_magnification", "magnification_rms_residual",
//! "focus_rms_residual"}], "couplings": [[{"distance", "magnification"}]],
//! "time_ms"}`. `plan --json` prints `{"distance", "lens", "zoom", "focus",
//! "magnification"}`: the board distance estimated from the current focus, and the
//! lens, zoom and focus motor positions that give the requested magnification relative
//! to the current image.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Subcommand};
use serde::{Deserialize, Serialize};
use zoomlens_calib::{CalibrationConfig, Capture, LensSetting, ZoomSystem, calibrate_system};

use crate::error::{CliError, CliResult};
use crate::output::{check_output, write_atomic};

/// Arguments of `hqimage lens`.
#[derive(Debug, Args)]
pub struct LensArgs {
    #[command(subcommand)]
    pub command: LensCommand,
}

/// `hqimage lens` subcommands.
#[derive(Debug, Subcommand)]
pub enum LensCommand {
    /// Calibrate zoom lenses from checkerboard focus sweeps listed in a CSV file.
    Calibrate(CalibrateArgs),
    /// Plan the zoom and focus for a magnification relative to the current image.
    Plan(PlanArgs),
}

/// Arguments of `hqimage lens calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// CSV list of captures: `file,distance,zoom,focus[,lens]`.
    pub captures: PathBuf,
    /// The calibration (JSON) to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Polynomial degree of the profiles in zoom.
    #[arg(long, default_value_t = 4)]
    pub zoom_degree: usize,
    /// Polynomial degree of the profiles in reciprocal distance.
    #[arg(long, default_value_t = 2)]
    pub distance_degree: usize,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Replace an existing output.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `hqimage lens plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// A calibration written by `hqimage lens calibrate`.
    pub calibration: PathBuf,
    /// Current zoom motor position.
    #[arg(long)]
    pub zoom: f64,
    /// Current focus motor position (the board or scene in focus).
    #[arg(long)]
    pub focus: f64,
    /// Required magnification relative to the current image.
    #[arg(long)]
    pub magnification: f64,
    /// The lens the current image was taken with.
    #[arg(long, default_value_t = 0)]
    pub lens: usize,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The calibration file: a format tag and version around the library's system.
#[derive(Debug, Serialize, Deserialize)]
struct CalibrationFile {
    format: String,
    version: u32,
    system: ZoomSystem,
}

const FORMAT: &str = "hqimage-lens-calibration";
const VERSION: u32 = 1;

/// Runs `hqimage lens`.
pub fn run(args: &LensArgs) -> CliResult<()> {
    match &args.command {
        LensCommand::Calibrate(a) => calibrate(a),
        LensCommand::Plan(a) => plan(a),
    }
}

/// Exit status 2 for errors about the input, 1 when the calibration fails or the
/// request is beyond what the calibrated lenses reach.
fn classify(context: &str, e: zoomlens_calib::Error) -> CliError {
    use zoomlens_calib::Error as E;
    match e {
        E::Empty { .. } | E::SizeMismatch { .. } | E::InvalidParameter { .. } => CliError::input(context, e),
        other => CliError::processing(context, other),
    }
}

/// One row of the captures CSV.
struct Row {
    file: PathBuf,
    distance: f64,
    zoom: f64,
    focus: f64,
    lens: usize,
}

/// Parses the captures CSV; paths are resolved against its directory.
fn parse_captures(path: &Path) -> CliResult<Vec<Row>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::Usage(format!("cannot read {}: {e}", path.display())))?;
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines
        .next()
        .ok_or_else(|| CliError::Usage(format!("{} is empty", path.display())))?;
    let names: Vec<String> = header.split(',').map(|h| h.trim().to_ascii_lowercase()).collect();
    let col = |name: &str| names.iter().position(|n| n == name);
    let (Some(cf), Some(cd), Some(cz), Some(ct)) = (col("file"), col("distance"), col("zoom"), col("focus"))
    else {
        return Err(CliError::Usage(format!(
            "{}: the header must name the columns file, distance, zoom, focus (and optionally lens), got {header:?}",
            path.display()
        )));
    };
    let cl = col("lens");
    let mut rows = Vec::new();
    for (k, line) in lines {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let field = |c: usize| {
            f.get(c).copied().ok_or_else(|| {
                CliError::Usage(format!(
                    "{} line {}: {} fields, expected {}",
                    path.display(),
                    k + 1,
                    f.len(),
                    names.len()
                ))
            })
        };
        let number = |c: usize, what: &str| -> CliResult<f64> {
            let v = field(c)?;
            v.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| {
                CliError::Usage(format!(
                    "{} line {}: {what} {v:?} is not a number",
                    path.display(),
                    k + 1
                ))
            })
        };
        let lens = match cl {
            Some(c) => {
                let v = field(c)?;
                v.parse::<usize>().map_err(|_| {
                    CliError::Usage(format!(
                        "{} line {}: lens {v:?} is not an index",
                        path.display(),
                        k + 1
                    ))
                })?
            }
            None => 0,
        };
        rows.push(Row {
            file: dir.join(field(cf)?),
            distance: number(cd, "distance")?,
            zoom: number(cz, "zoom")?,
            focus: number(ct, "focus")?,
            lens,
        });
    }
    if rows.is_empty() {
        return Err(CliError::Usage(format!("{} lists no captures", path.display())));
    }
    Ok(rows)
}

fn calibrate(args: &CalibrateArgs) -> CliResult<()> {
    let rows = parse_captures(&args.captures)?;
    let mut inputs: Vec<&Path> = rows.iter().map(|r| r.file.as_path()).collect();
    inputs.push(&args.captures);
    check_output(&args.out, &inputs, args.force)?;
    let n_lenses = rows.iter().map(|r| r.lens).max().unwrap_or(0) + 1;
    let mut lenses: Vec<Vec<Capture>> = vec![Vec::new(); n_lenses];
    let pb = crate::progress::spinner("reading captures");
    for r in &rows {
        let image = imaging::io::load_grey(&r.file)
            .map_err(|e| CliError::input(&format!("cannot read capture {}", r.file.display()), e))?;
        lenses[r.lens].push(Capture {
            distance_m: r.distance,
            zoom: r.zoom,
            focus: r.focus,
            image,
        });
    }
    if let Some(k) = lenses.iter().position(Vec::is_empty) {
        return Err(CliError::Usage(format!(
            "lens {k} has no captures (lens indices must run from 0)"
        )));
    }
    pb.set_message("calibrating");
    let cfg = CalibrationConfig {
        zoom_degree: args.zoom_degree,
        distance_degree: args.distance_degree,
        ..CalibrationConfig::default()
    };
    let t0 = Instant::now();
    let system = calibrate_system(&lenses, &cfg).map_err(|e| classify("calibration failed", e))?;
    pb.finish_and_clear();
    let time_ms = t0.elapsed().as_secs_f64() * 1e3;
    let file = CalibrationFile {
        format: FORMAT.into(),
        version: VERSION,
        system,
    };
    let text = serde_json::to_string_pretty(&file)
        .map_err(|e| CliError::Processing(format!("cannot serialise the calibration: {e}")))?;
    write_atomic(&args.out, |tmp| {
        std::fs::write(tmp, text.as_bytes())
            .map_err(|e| CliError::Processing(format!("cannot write {}: {e}", args.out.display())))
    })?;
    let lens_summary: Vec<serde_json::Value> = file
        .system
        .lenses
        .iter()
        .zip(&lenses)
        .map(|(l, c)| {
            let (z0, z1) = l.zoom_range();
            let (d0, d1) = l.distance_range();
            let max_m = l.samples.iter().map(|s| s.magnification).fold(0.0, f64::max);
            serde_json::json!({
                "captures": c.len(),
                "samples": l.samples.len(),
                "zoom_range": [z0, z1],
                "distance_range": [d0, d1],
                "max_magnification": max_m,
                "magnification_rms_residual": l.log_magnification.rms_residual,
                "focus_rms_residual": l.focus.rms_residual,
            })
        })
        .collect();
    if args.json {
        let couplings: Vec<Vec<serde_json::Value>> = file
            .system
            .couplings
            .iter()
            .map(|c| {
                c.distances_m
                    .iter()
                    .zip(&c.magnification)
                    .map(|(d, m)| serde_json::json!({"distance": d, "magnification": m}))
                    .collect()
            })
            .collect();
        let v = serde_json::json!({
            "output": args.out.display().to_string(),
            "captures": rows.len(),
            "lenses": lens_summary,
            "couplings": couplings,
            "time_ms": time_ms,
        });
        println!("{v}");
    } else {
        eprintln!(
            "calibrated {} lens(es) from {} captures into {} ({:.0} ms)",
            n_lenses,
            rows.len(),
            args.out.display(),
            time_ms
        );
    }
    Ok(())
}

fn plan(args: &PlanArgs) -> CliResult<()> {
    let text = std::fs::read_to_string(&args.calibration)
        .map_err(|e| CliError::Usage(format!("cannot read {}: {e}", args.calibration.display())))?;
    let file: CalibrationFile = serde_json::from_str(&text).map_err(|e| {
        CliError::Usage(format!(
            "{} is not a lens calibration: {e}",
            args.calibration.display()
        ))
    })?;
    if file.format != FORMAT || file.version != VERSION {
        return Err(CliError::Usage(format!(
            "{}: format {:?} version {}, expected {FORMAT:?} version {VERSION}",
            args.calibration.display(),
            file.format,
            file.version
        )));
    }
    let here = LensSetting {
        zoom: args.zoom,
        focus: args.focus,
    };
    let p = file
        .system
        .plan(args.lens, here, args.magnification)
        .map_err(|e| classify("cannot plan the zoom", e))?;
    if args.json {
        let v = serde_json::json!({
            "distance": p.distance_m,
            "lens": p.lens,
            "zoom": p.setting.zoom,
            "focus": p.setting.focus,
            "magnification": p.magnification,
        });
        println!("{v}");
    } else {
        println!(
            "board at {:.3} m: lens {}, zoom {:.2}, focus {:.2} (magnification {:.4})",
            p.distance_m, p.lens, p.setting.zoom, p.setting.focus, p.magnification
        );
    }
    Ok(())
}
