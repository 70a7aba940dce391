//! `hqimage degrade IN OUT`: applies the forward imaging model
//! `y = L D B F x + n` (thesis eq 2.32 / 3.1) to a photo, so users can make test data
//! with known degradations from their own images.
//!
//! Order: warp `F` (by `--transform`, convention `x_out = H x_in`), blur `B`
//! (`--blur` Gaussian sigma and/or `--box` sensor width, in input pixels), decimation
//! `D` (`--decimate F`, output `round(W / F) x round(H / F)`), illumination `L`
//! (`--illum DARKEST`, a radial fall-off from `--illum-centre`), noise `n` (`--noise`
//! sigma on the 0..255 scale, seeded by `--seed`), then 8-bit quantisation and an
//! optional JPEG round trip (`--jpeg Q`). Colour images are degraded per channel with
//! the same geometry and independent noise.

use std::path::PathBuf;

use clap::Args;
use imaging::{ColorImage, Image, Transform};
use ndarray::{Array3, ArrayView2, Axis};

use crate::error::{CliError, CliResult};
use crate::output::{check_output, write_atomic};

/// Arguments of `hqimage degrade`.
#[derive(Debug, Args)]
pub struct DegradeArgs {
    /// Input image (PNG, JPEG, TIFF, BMP or PNM).
    pub input: PathBuf,
    /// Output image; the format follows the extension.
    pub output: PathBuf,
    /// Geometric transform as nine comma-separated numbers h00,h01,...,h22 (row-major),
    /// such that content at x in the input is at H x in the output (x_out = H x_in).
    #[arg(long, value_name = "H")]
    pub transform: Option<String>,
    /// Gaussian blur sigma in input pixels.
    #[arg(long, default_value_t = 0.0, value_name = "SIGMA")]
    pub blur: f64,
    /// Box (sensor) averaging width in input pixels (0 = none).
    #[arg(long = "box", default_value_t = 0.0, value_name = "WIDTH")]
    pub box_width: f64,
    /// Decimation factor (> 0; e.g. 1.8 or 2.2; 1 = none).
    #[arg(long, default_value_t = 1.0, value_name = "FACTOR")]
    pub decimate: f64,
    /// Radial illumination fall-off: gain at the darkest point relative to the brightest (0..1; 1 = none).
    #[arg(long, default_value_t = 1.0, value_name = "DARKEST")]
    pub illum: f64,
    /// Centre of the illumination fall-off as "x,y" in output pixels (default: image centre).
    #[arg(long = "illum-centre", value_name = "X,Y")]
    pub illum_centre: Option<String>,
    /// Additive white Gaussian noise sigma on the 0..255 scale.
    #[arg(long, default_value_t = 0.0, value_name = "SIGMA")]
    pub noise: f64,
    /// JPEG round trip at this quality (1..100).
    #[arg(long, value_name = "Q")]
    pub jpeg: Option<u8>,
    /// Seed of the noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write a grey output even from a colour input.
    #[arg(long)]
    pub grey: bool,
    /// Replace OUTPUT if it exists.
    #[arg(long)]
    pub force: bool,
}

fn parse_numbers(s: &str, n: usize, what: &str) -> CliResult<Vec<f64>> {
    let v: Result<Vec<f64>, _> = s.split(',').map(|t| t.trim().parse::<f64>()).collect();
    match v {
        Ok(v) if v.len() == n && v.iter().all(|x| x.is_finite()) => Ok(v),
        _ => Err(CliError::Usage(format!(
            "{what} must be {n} comma-separated finite numbers, got '{s}'"
        ))),
    }
}

/// The parsed, validated degradation settings.
struct Plan {
    transform: Option<Transform>,
    illum_centre: Option<(f64, f64)>,
}

fn plan(args: &DegradeArgs) -> CliResult<Plan> {
    let transform = match &args.transform {
        Some(s) => {
            let v = parse_numbers(s, 9, "--transform")?;
            let m = [[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]];
            Some(Transform::from_matrix(m).map_err(|e| CliError::input("--transform", e))?)
        }
        None => None,
    };
    let illum_centre = match &args.illum_centre {
        Some(s) => {
            let v = parse_numbers(s, 2, "--illum-centre")?;
            Some((v[0], v[1]))
        }
        None => None,
    };
    let checks = [
        ("--blur", args.blur, args.blur >= 0.0),
        ("--box", args.box_width, args.box_width >= 0.0),
        ("--decimate", args.decimate, args.decimate > 0.0),
        ("--illum", args.illum, args.illum > 0.0 && args.illum <= 1.0),
        ("--noise", args.noise, args.noise >= 0.0),
    ];
    for (name, v, ok) in checks {
        if !(v.is_finite() && ok) {
            return Err(CliError::Usage(format!("{name} = {v} is out of range")));
        }
    }
    if let Some(q) = args.jpeg
        && !(1..=100).contains(&q)
    {
        return Err(CliError::Usage(format!("--jpeg {q}: quality must be 1..100")));
    }
    Ok(Plan {
        transform,
        illum_centre,
    })
}

/// Degrades one channel. `seed` differs per channel so noise is independent.
fn degrade_channel(
    img: ArrayView2<'_, f32>,
    args: &DegradeArgs,
    plan: &Plan,
    seed: u64,
) -> imaging::Result<Image> {
    let mut cur: Image = img.to_owned();
    if let Some(h) = &plan.transform {
        // x_out = H x_in, so out(y) = in(H^-1 y)
        let opts = imaging::warp::WarpOptions::default();
        cur = imaging::warp::warp(cur.view(), &h.inverse()?, cur.dim(), &opts)?.image;
    }
    if args.blur > 0.0 {
        cur = imaging::blur::gaussian_blur(cur.view(), args.blur)?;
    }
    if args.box_width > 0.0 {
        cur = imaging::blur::box_blur(cur.view(), args.box_width)?;
    }
    if args.decimate != 1.0 {
        cur = imaging::resample::decimate(cur.view(), args.decimate, &imaging::resample::Psf::None)?;
    }
    if args.illum < 1.0 {
        let (h, w) = cur.dim();
        let centre = plan
            .illum_centre
            .unwrap_or(((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0));
        let gain = imaging::illumination::radial_falloff(cur.dim(), centre, args.illum)?;
        cur = imaging::illumination::apply_gain(cur.view(), gain.view())?;
    }
    if args.noise > 0.0 {
        cur = imaging::noise::add_gaussian_noise(cur.view(), args.noise, seed)?;
    }
    cur = imaging::noise::quantize_u8(cur.view());
    if let Some(q) = args.jpeg {
        cur = imaging::noise::jpeg_round_trip(cur.view(), q)?;
    }
    Ok(cur)
}

/// Runs `hqimage degrade`.
pub fn run(args: &DegradeArgs) -> CliResult<()> {
    let plan = plan(args)?;
    check_output(&args.output, &[&args.input], args.force)?;
    let input: ColorImage =
        imaging::io::load_color(&args.input).map_err(|e| CliError::input("cannot read input", e))?;
    let channels: Vec<Image> = if args.grey || input.dim().2 < 3 {
        let g = imaging::image::to_grey(input.view()).map_err(|e| CliError::input("input", e))?;
        vec![degrade_channel(g.view(), args, &plan, args.seed).map_err(|e| CliError::input("degrade", e))?]
    } else {
        (0..3)
            .map(|c| {
                degrade_channel(
                    input.index_axis(Axis(2), c),
                    args,
                    &plan,
                    args.seed.wrapping_add(c as u64),
                )
                .map_err(|e| CliError::input("degrade", e))
            })
            .collect::<CliResult<_>>()?
    };
    write_atomic(&args.output, |tmp| {
        let depth = imaging::io::BitDepth::Eight;
        let r = if channels.len() == 1 {
            imaging::io::save_grey(tmp, channels[0].view(), depth)
        } else {
            let (h, w) = channels[0].dim();
            let rgb = Array3::from_shape_fn((h, w, 3), |(y, x, c)| channels[c][[y, x]]);
            imaging::io::save_color(tmp, rgb.view(), depth)
        };
        r.map_err(|e| CliError::input("cannot write output", e))
    })?;
    let (h, w) = channels[0].dim();
    eprintln!("wrote {} ({w}x{h})", args.output.display());
    Ok(())
}
