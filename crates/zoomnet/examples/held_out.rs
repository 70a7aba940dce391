//! Trains on procedural scenes and scores the predicted resolution front of held-out
//! images against their true front (a Table 4.2 analogue).
//!
//! `cargo run --release -p zoomnet --example held_out [σ₀ σ₂ BALANCE K POSTERIOR CONTEXT]`
//!
//! The arguments override the defaults of `PredictConfig::sigma_prior`, `sigma_pair`,
//! `TrainConfig::balance_zooms` (0/1), `PredictConfig::candidates`, the estimate
//! (1: posterior mean, 0: MAP) and `PatchConfig::context_weight`. The images are seed
//! 100 of every scene, the validation set the defaults were chosen on (the tables use
//! other seeds).

use imaging::scenes::{Scene, render};
use zoomnet::model::{TrainConfig, ZoomModel, true_front};
use zoomnet::predict::{PredictConfig, front_mse};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let arg = |k: usize, d: f64| std::env::args().nth(k).and_then(|a| a.parse().ok()).unwrap_or(d);
    let mut cfg = TrainConfig {
        balance_zooms: arg(3, 1.0) > 0.0,
        ..TrainConfig::default()
    };
    cfg.patch.context_weight = arg(6, 16.0) as f32;
    let side = 192;
    let mut training = Vec::new();
    for scene in Scene::ALL {
        for seed in 0..2 {
            training.push(render(scene, (side, side), seed)?);
        }
    }
    let t = std::time::Instant::now();
    let model = ZoomModel::train(&training, &cfg)?;
    eprintln!(
        "trained {} examples in {:.1} s, slope {}",
        model.len(),
        t.elapsed().as_secs_f64(),
        model.randomness_slope()
    );
    let pc = PredictConfig {
        sigma_prior: arg(1, f64::INFINITY) as f32,
        sigma_pair: arg(2, 8.0) as f32,
        candidates: arg(4, 30.0) as usize,
        estimate: if arg(5, 1.0) > 0.0 {
            zoomnet::predict::Estimate::PosteriorMean
        } else {
            zoomnet::predict::Estimate::Map
        },
        ..PredictConfig::default()
    };
    println!("scene k | mean true f | MSE const | init | nearest | MRF");
    let mut sums = [0.0f64; 3];
    for scene in Scene::ALL {
        for k in [1.5, 2.0, 3.0, 4.0] {
            let original = render(scene, (256, 256), 100)?;
            let (lr, truth) = true_front(original.view(), k, &cfg)?;
            let t = std::time::Instant::now();
            let p = model.predict(lr.view(), &pc)?;
            let dt = t.elapsed().as_secs_f64();
            let mean = truth.mean().unwrap_or(1.0);
            let cst = truth.mapv(|v| (v - mean).powi(2)).mean().unwrap_or(0.0);
            sums[0] += front_mse(p.initial.view(), truth.view())?;
            sums[1] += front_mse(p.nearest.view(), truth.view())?;
            sums[2] += front_mse(p.front.view(), truth.view())?;
            println!(
                "{:<12} {k} | {mean:.2} | {cst:.3} | {:.3} | {:.3} | {:.3} ({:.2} s, conv {})",
                scene.name(),
                front_mse(p.initial.view(), truth.view())?,
                front_mse(p.nearest.view(), truth.view())?,
                front_mse(p.front.view(), truth.view())?,
                dt,
                p.converged
            );
        }
    }
    println!(
        "mean MSE: init {:.3} nearest {:.3} MRF {:.3}",
        sums[0] / 28.0,
        sums[1] / 28.0,
        sums[2] / 28.0
    );
    Ok(())
}
