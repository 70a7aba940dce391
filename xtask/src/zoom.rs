//! Optimal-zoom experiments of thesis section 4.5 (Table 4.2): the predicted
//! resolution front of down-sampled images against their true front.
//!
//! `generate` writes `datasets/generated/zoom/`: every procedural scene at 256 x 256
//! (seed [`TEST_SEED`], unseen by training and by the validation that chose the
//! defaults), down-sampled by each of [`ZOOMS`] (area sampling), as PNGs, and
//! `manifest.json` with each one's true front (eq 4.9 from the original's resolution
//! rear: the ground truth). `tables` trains the models and writes
//! `docs/results/zoom.md`.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use imaging::io::{BitDepth, load_grey, save_grey};
use imaging::scenes::{Scene, render};
use ndarray::Array2;
use serde::{Deserialize, Serialize};
use zoomnet::model::{BUILTIN_SEEDS, BUILTIN_SIDE, TrainConfig, ZoomModel, true_front};
use zoomnet::plan::{ZoomConstraints, plan_zoom};
use zoomnet::predict::{Estimate, PredictConfig, front_mse};

use crate::bounds::Figure;

/// Side of the test originals, pixels.
const SIDE: usize = 256;
/// Seed of the test scenes (training uses 0 and 1, the defaults' validation 100).
const TEST_SEED: u64 = 200;
/// Down-sampling factors of the test images.
const ZOOMS: [f64; 4] = [1.5, 2.0, 3.0, 4.0];

fn err<E: std::fmt::Display>(what: &'static str) -> impl Fn(E) -> String {
    move |e| format!("zoom {what}: {e}")
}

#[derive(Debug, Serialize, Deserialize)]
struct Case {
    scene: String,
    k: f64,
    file: String,
    front: Vec<Vec<f32>>,
}

#[derive(Debug, Serialize, Deserialize)]
struct Manifest {
    side: usize,
    seed: u64,
    cases: Vec<Case>,
}

/// Writes the zoom test set under `out_dir/zoom/`.
pub fn generate(out_dir: &Path) -> Result<(), String> {
    let root = out_dir.join("zoom");
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).map_err(err("mkdir"))?;
    let cfg = TrainConfig::default();
    let mut cases = Vec::new();
    for scene in Scene::ALL {
        let original = render(scene, (SIDE, SIDE), TEST_SEED).map_err(err("render"))?;
        for k in ZOOMS {
            let (lr, front) = true_front(original.view(), k, &cfg).map_err(err("true front"))?;
            let file = format!("{}_k{k}.png", scene.name());
            save_grey(root.join(&file), lr.view(), BitDepth::Eight).map_err(err("save"))?;
            cases.push(Case {
                scene: scene.name().into(),
                k,
                file,
                front: front.rows().into_iter().map(|r| r.to_vec()).collect(),
            });
        }
    }
    let json = serde_json::to_string(&Manifest {
        side: SIDE,
        seed: TEST_SEED,
        cases,
    })
    .map_err(err("manifest"))?;
    std::fs::write(root.join("manifest.json"), json).map_err(err("write manifest"))
}

fn to_array(rows: &[Vec<f32>]) -> Result<Array2<f32>, String> {
    let r = rows.len();
    let c = rows.first().map_or(0, Vec::len);
    let flat: Vec<f32> = rows.iter().flatten().copied().collect();
    Array2::from_shape_vec((r, c), flat).map_err(err("front shape"))
}

/// The training images of the built-in model, optionally without one scene.
fn training(without: Option<Scene>) -> Result<Vec<imaging::Image>, String> {
    let mut out = Vec::new();
    for scene in Scene::ALL.into_iter().filter(|&s| Some(s) != without) {
        for seed in BUILTIN_SEEDS {
            out.push(render(scene, (BUILTIN_SIDE, BUILTIN_SIDE), seed).map_err(err("render"))?);
        }
    }
    Ok(out)
}

/// Runs the experiments; returns the markdown and the figures.
pub fn tables(gen_dir: &Path) -> Result<(String, Vec<Figure>), String> {
    let root = gen_dir.join("zoom");
    let text = std::fs::read_to_string(root.join("manifest.json"))
        .map_err(err("read manifest (run `cargo xtask datasets`)"))?;
    let manifest: Manifest = serde_json::from_str(&text).map_err(err("parse manifest"))?;
    let t0 = Instant::now();
    let cfg = TrainConfig::default();
    let model = ZoomModel::train(&training(None)?, &cfg).map_err(err("train"))?;
    // the thesis's set-up: the plain patch vector, examples as they come, MAP with a
    // strong compatibility and the randomness prior
    let mut thesis_cfg = TrainConfig {
        balance_zooms: false,
        ..TrainConfig::default()
    };
    thesis_cfg.patch.context_weight = 0.0;
    let thesis_model = ZoomModel::train(&training(None)?, &thesis_cfg).map_err(err("train"))?;
    let thesis_predict = PredictConfig {
        estimate: Estimate::Map,
        sigma_pair: 0.5,
        sigma_prior: 1.0,
        candidates: 20,
        ..PredictConfig::default()
    };
    let map_predict = PredictConfig {
        estimate: Estimate::Map,
        ..PredictConfig::default()
    };
    let default_predict = PredictConfig::default();
    let mut loso: Vec<(Scene, ZoomModel)> = Vec::new();
    for scene in Scene::ALL {
        loso.push((
            scene,
            ZoomModel::train(&training(Some(scene))?, &cfg).map_err(err("train"))?,
        ));
    }
    let mut figs = Vec::new();
    let mut md = String::from("# Predicting the right zoom (thesis section 4.5, Table 4.2)\n\n");
    let _ = write!(
        md,
        "Generated by `cargo xtask tables` from `cargo xtask datasets`: every procedural scene of `imaging::scenes` at {0}x{0} \
         (seed {1}), down-sampled by k = {2:?} with area sampling. Ground truth: the resolution front of eq 4.9 from the \
         original's resolution rear (Definition 2: the largest down-sampling each 4 x 4 patch survives when super-resolved back \
         by back-projection within an RMSE of 8 grey levels, factors 1.25–8). Models: trained on every scene at seeds {3:?} \
         ({4} px; the CLI's built-in model), zooms 1–5 every 0.25; the defaults were chosen on seed 100, not these images. \
         MSE: mean squared error of the front against the truth, over the patches (the thesis's Table 4.2 measure).\n\n\
         Columns: \"best constant\" — the truth's own mean everywhere (no predictor without the truth does better); \
         \"initialisation\" — the randomness measure of eq 4.10 in whole zoom levels (the thesis's robust initialisation); \
         \"thesis MAP-MRF\" — eq 4.7 by min-sum BP over 20 candidates with the thesis's patch vector, σ₂ 0.5 and the \
         initialisation as a prior; \"MAP\" — min-sum BP with zoomnet's defaults; \"zoomnet\" — the default: the posterior mean \
         of sum-product BP over 30 candidates, examples balanced across zooms, two scale-context entries in the patch vector; \
         \"leave one out\" — the same, trained without the test image's scene type (generality). Zoom: the planned zoom about the \
         centre (penalty share 0.05) from the predicted and from the true front.\n\n",
        manifest.side, manifest.seed, ZOOMS, BUILTIN_SEEDS, BUILTIN_SIDE
    );
    md += "| scene | k | mean true f | best constant | initialisation | thesis MAP-MRF | MAP | zoomnet | leave one out | zoom predicted / true |\n";
    md += "|---|---|---|---|---|---|---|---|---|---|\n";
    let mut sums = [0.0f64; 6];
    let mut zoom_err = Vec::new();
    let constraints = ZoomConstraints::default();
    for case in &manifest.cases {
        let truth = to_array(&case.front)?;
        let lr = load_grey(root.join(&case.file)).map_err(err("load"))?;
        let scene = Scene::ALL
            .into_iter()
            .find(|s| s.name() == case.scene)
            .ok_or_else(|| format!("zoom: unknown scene {}", case.scene))?;
        let mse = |f: &Array2<f32>| front_mse(f.view(), truth.view()).map_err(err("mse"));
        let mean = truth.mean().unwrap_or(1.0);
        let constant = mse(&Array2::from_elem(truth.dim(), mean))?;
        let ours = model
            .predict(lr.view(), &default_predict)
            .map_err(err("predict"))?;
        let thesis = thesis_model
            .predict(lr.view(), &thesis_predict)
            .map_err(err("predict"))?;
        let map = model.predict(lr.view(), &map_predict).map_err(err("predict"))?;
        let held_out = loso
            .iter()
            .find(|(s, _)| *s == scene)
            .map(|(_, m)| m.predict(lr.view(), &default_predict))
            .transpose()
            .map_err(err("predict"))?
            .ok_or("zoom: no leave-one-out model")?;
        let values = [
            constant,
            mse(&ours.initial)?,
            mse(&thesis.front)?,
            mse(&map.front)?,
            mse(&ours.front)?,
            mse(&held_out.front)?,
        ];
        for (s, v) in sums.iter_mut().zip(values) {
            *s += v;
        }
        let z_pred = plan_zoom(ours.front.view(), ours.grid, lr.dim(), &constraints)
            .map_err(err("plan"))?
            .zoom;
        let z_true = plan_zoom(truth.view(), ours.grid, lr.dim(), &constraints)
            .map_err(err("plan"))?
            .zoom;
        zoom_err.push(f64::from((z_pred - z_true).abs()));
        let _ = writeln!(
            md,
            "| {} | {} | {mean:.2} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {z_pred:.2} / {z_true:.2} |",
            case.scene, case.k, values[0], values[1], values[2], values[3], values[4], values[5]
        );
    }
    let n = manifest.cases.len().max(1) as f64;
    let m: Vec<f64> = sums.iter().map(|s| s / n).collect();
    let zoom_mae = zoom_err.iter().sum::<f64>() / zoom_err.len().max(1) as f64;
    let _ = writeln!(
        md,
        "| **mean** | | | {:.3} | {:.3} | {:.3} | {:.3} | **{:.3}** | {:.3} | mean abs. difference {zoom_mae:.2} |",
        m[0], m[1], m[2], m[3], m[4], m[5]
    );
    md += "\nThesis Table 4.2 (its images, MSE initialisation / MAP-MRF): Book-shelf 0.3453 / 0.2671, Butter-fly 0.2921 / 0.2424, \
           Bill-board 0.3672 / 0.2938, Book-text 0.3156 / 0.2398, Painting 0.2801 / 0.2250.\n\n";
    md += "The front is scale-ambiguous from a small patch: a busy 4 x 4 patch can be fine detail seen from far (high f) or coarse \
           detail seen from near (low f): the truth's own per-image mean (\"best constant\") beats every predictor, every predictor \
           under-estimates the high fronts of k = 3–4, and zoomnet, whose posterior mean regresses towards the middle of the \
           zooms, over-estimates the low ones (k = 1.5) where the thesis's MAP is better. The scale-context entries (how busy \
           the surroundings are) and balancing the zooms in the training recover part of the high fronts. The pairwise \
           compatibility of eq 4.5 adds little once the candidates are averaged (`PredictConfig::sigma_pair`: see its doc).\n\n";
    let _ = writeln!(md, "Tables computed in {:.1} s.", t0.elapsed().as_secs_f64());
    for (key, v) in ["constant", "initial", "thesis", "map", "zoomnet", "leave_one_out"]
        .iter()
        .zip(&m)
    {
        figs.push(Figure {
            key: format!("zoom/mean_mse/{key}"),
            value: *v,
        });
    }
    figs.push(Figure {
        key: "zoom/zoomnet_over_initial".into(),
        value: m[4] / m[1],
    });
    figs.push(Figure {
        key: "zoom/zoomnet_over_thesis".into(),
        value: m[4] / m[2],
    });
    figs.push(Figure {
        key: "zoom/zoomnet_over_constant".into(),
        value: m[4] / m[0],
    });
    figs.push(Figure {
        key: "zoom/plan_mean_abs_error".into(),
        value: zoom_mae,
    });
    Ok((md, figs))
}
