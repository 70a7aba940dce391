//! `hqimage zoom IMAGE [--model MODEL] [--json] [--front OUT]` and
//! `hqimage zoom-train IMAGE... --out MODEL`: the right zoom for an image (DESIGN.md;
//! thesis ch 4, crate `zoomnet`).
//!
//! `zoom` predicts the resolution front — the magnification each 4 x 4 patch needs
//! before single-image super-resolution can take it further — and the zoom about the
//! image centre that gives every patch it keeps its need. With `--json` it prints
//! `{"patch": P, "front": [[f...]...], "zoom": Z, "rect": [x, y, w, h]}`: the patch
//! size in pixels, the front by patch rows, the zoom, and the kept region in input
//! pixels. `--front OUT` writes the front as an image of the input's size, grey
//! `48 f` (1x = 48, 5x = 240). Without `--model` a model is trained at start from the
//! built-in procedural scenes (a few seconds); `zoom-train` builds one from your own
//! images ("images a user believes can be super-resolved further", section 4.3.4).

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use zoomnet::model::{TrainConfig, ZoomModel};
use zoomnet::plan::{ZoomConstraints, plan_zoom};
use zoomnet::predict::{PredictConfig, front_image};

use crate::error::{CliError, CliResult};
use crate::output::{check_output, write_atomic};

/// Arguments of `hqimage zoom`.
#[derive(Debug, Args)]
pub struct ZoomArgs {
    /// The image (grey or colour; colour is read as luma).
    pub image: PathBuf,
    /// A model written by `hqimage zoom-train` (default: trained on built-in scenes).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Write the resolution front as an image here.
    #[arg(long, value_name = "OUT")]
    pub front: Option<PathBuf>,
    /// Share of zoom-needing patches allowed to need more than the chosen zoom (the
    /// penalty for not zooming in; 0 turns it off).
    #[arg(long, default_value_t = 0.05)]
    pub penalty: f32,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Replace an existing front image.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `hqimage zoom-train`.
#[derive(Debug, Args)]
pub struct ZoomTrainArgs {
    /// Training images (grey or colour), each at least 64 pixels a side.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// The model file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing model.
    #[arg(long)]
    pub force: bool,
}

fn classify(context: &str, e: zoomnet::Error) -> CliError {
    use zoomnet::Error as E;
    match e {
        E::Empty { .. } | E::InvalidParameter { .. } | E::ModelFile(_) | E::Imaging(_) => {
            CliError::input(context, e)
        }
        other => CliError::processing(context, other),
    }
}

/// Smallest side of a training image: the largest rear factor (8) must leave a few
/// patches.
const MIN_TRAINING_SIDE: usize = 64;

/// Runs `hqimage zoom-train`.
pub fn run_train(args: &ZoomTrainArgs) -> CliResult<()> {
    let inputs: Vec<&std::path::Path> = args.images.iter().map(PathBuf::as_path).collect();
    check_output(&args.out, &inputs, args.force)?;
    let mut images = Vec::with_capacity(args.images.len());
    for p in &args.images {
        let img = imaging::io::load_grey(p)
            .map_err(|e| CliError::input(&format!("cannot read {}", p.display()), e))?;
        if img.nrows() < MIN_TRAINING_SIDE || img.ncols() < MIN_TRAINING_SIDE {
            return Err(CliError::Usage(format!(
                "{} is {}x{}: training images need {MIN_TRAINING_SIDE} pixels a side at least",
                p.display(),
                img.ncols(),
                img.nrows()
            )));
        }
        images.push(img);
    }
    let pb = crate::progress::spinner("training the zoom model");
    let t0 = Instant::now();
    let model =
        ZoomModel::train(&images, &TrainConfig::default()).map_err(|e| classify("training failed", e))?;
    pb.finish_and_clear();
    write_atomic(&args.out, |tmp| {
        model.save(tmp).map_err(|e| CliError::Processing(e.to_string()))
    })?;
    eprintln!(
        "trained {} examples from {} images into {} ({:.1} s)",
        model.len(),
        images.len(),
        args.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Runs `hqimage zoom`.
pub fn run(args: &ZoomArgs) -> CliResult<()> {
    if !(0.0..1.0).contains(&args.penalty) {
        return Err(CliError::Usage(format!(
            "--penalty {} must be in [0, 1)",
            args.penalty
        )));
    }
    if let Some(f) = &args.front {
        let mut inputs = vec![args.image.as_path()];
        if let Some(m) = &args.model {
            inputs.push(m.as_path());
        }
        check_output(f, &inputs, args.force)?;
    }
    let img = imaging::io::load_grey(&args.image).map_err(|e| CliError::input("cannot read image", e))?;
    let pb = crate::progress::spinner("loading the zoom model");
    let model = match &args.model {
        Some(p) => ZoomModel::load(p).map_err(|e| classify("cannot load the model", e))?,
        None => {
            ZoomModel::train_builtin(&TrainConfig::default()).map_err(|e| classify("built-in model", e))?
        }
    };
    pb.set_message("predicting the resolution front");
    let p = model
        .predict(img.view(), &PredictConfig::default())
        .map_err(|e| classify("prediction failed", e))?;
    pb.finish_and_clear();
    let constraints = ZoomConstraints {
        penalty_share: args.penalty,
        ..ZoomConstraints::default()
    };
    let plan = plan_zoom(p.front.view(), p.grid, img.dim(), &constraints)
        .map_err(|e| classify("zoom planning failed", e))?;
    if let Some(f) = &args.front {
        let picture = front_image(p.front.view(), p.grid.size, img.dim());
        write_atomic(f, |tmp| {
            imaging::io::save_grey(tmp, picture.view(), imaging::io::BitDepth::Eight)
                .map_err(|e| CliError::input("cannot write the front image", e))
        })?;
    }
    if args.json {
        let rows: Vec<Vec<f32>> = p.front.rows().into_iter().map(|r| r.to_vec()).collect();
        let v = serde_json::json!({
            "patch": p.grid.size,
            "front": rows,
            "zoom": plan.zoom,
            "rect": plan.rect,
        });
        println!("{v}");
    } else {
        let max = p.front.iter().copied().fold(1.0f32, f32::max);
        println!(
            "zoom {:.2}x on [x {:.1}, y {:.1}, w {:.1}, h {:.1}]; the front reaches {max:.2}x",
            plan.zoom, plan.rect[0], plan.rect[1], plan.rect[2], plan.rect[3]
        );
    }
    Ok(())
}
