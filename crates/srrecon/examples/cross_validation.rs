//! What cross-validating the BTV constant (`MapConfig::cross_validation`) gains over
//! the calibrated constant `c_λ` = [`AUTO_BTV`], on scenes that are not the thesis's
//! (`mixed`, `foliage`, `text`, `texture`; the `buildings` data sets are the test):
//! magnification 1.8 with 8 frames (PSF sigma √2 HR px, as in ch 3.7.3) and 2 with 6
//! frames (PSF sigma 1), noise sigma 1, 3 and 6, true transforms. Prints, per burst,
//! `eps_re / eps_re(bicubic)` with the fixed constant and with the cross-validated one
//! (and the constant chosen), and the best of a sweep of fixed constants ([`SWEEP`]:
//! how much choosing the constant per burst could gain at most), then the geometric
//! means and the mean times.
//!
//! ```text
//! cargo run --release -p srrecon --example cross_validation [folds [max_pixels|all]]
//! ```
//!
//! The bursts' HR grids (about 240 x 240) are below the default window
//! (`CrossValidation::max_pixels`, 65536 HR pixels), so by default the whole burst is
//! cross-validated; `max_pixels` 16384 measures choosing on a 128 x 128 window.

mod support;

use std::time::Instant;

use srrecon::baseline::bicubic;
use srrecon::map::{AUTO_BTV, AUTO_SMOOTHNESS, CrossValidation, MapConfig, Weights};
use srrecon::operator::OperatorConfig;
use srrecon::{FrameInputs, ReconstructionConfig, Solver, reconstruct_with};
use support::{eps, evaluation_setups, simulate};

/// Fixed BTV constants tried per burst for the best-of-sweep figure.
const SWEEP: [f64; 5] = [0.025, 0.05, 0.1, 0.2, 0.4];

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let defaults = CrossValidation::default();
    let folds = args
        .first()
        .and_then(|a| a.parse().ok())
        .unwrap_or(defaults.folds);
    let max_pixels = match args.get(1).map(String::as_str) {
        None => defaults.max_pixels,
        Some("all") => None,
        Some(v) => v.parse().ok(),
    };
    let cv = CrossValidation {
        folds,
        max_pixels,
        ..defaults
    };
    let (mut log_fixed, mut log_cv, mut log_best, mut t_fixed, mut t_cv, mut n) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for setup in evaluation_setups() {
        let b = simulate(setup.scene, setup.seed, &setup.model());
        let scale = setup.scale;
        let baseline = eps(&bicubic(b.frames[0].view(), scale).expect("bicubic"), &b.truth);
        let run = |map: MapConfig| {
            let cfg = ReconstructionConfig {
                operator: OperatorConfig {
                    scale,
                    psf: setup.psf(),
                    ..Default::default()
                },
                solver: Solver::Map(map),
                ..Default::default()
            };
            let t0 = Instant::now();
            let r = reconstruct_with(&b.frames, &b.transforms, 0, &FrameInputs::default(), &cfg)
                .expect("reconstruct");
            let c = r.solve.map.map_or(f64::NAN, |m| m.btv_constant);
            (eps(&r.image, &b.truth) / baseline, c, t0.elapsed().as_secs_f64())
        };
        let (fixed, _, tf) = run(MapConfig::default());
        let (crossed, c, tc) = run(MapConfig {
            cross_validation: Some(cv),
            ..Default::default()
        });
        let (best, best_c) = SWEEP
            .iter()
            .map(|&btv| {
                let weights = Weights::Auto {
                    btv,
                    smoothness: AUTO_SMOOTHNESS,
                };
                (
                    run(MapConfig {
                        weights,
                        ..Default::default()
                    })
                    .0,
                    btv,
                )
            })
            .fold((f64::INFINITY, f64::NAN), |a, b| if b.0 < a.0 { b } else { a });
        println!(
            "{:?} x{scale} {} frames sigma {}: c_btv {AUTO_BTV} {fixed:.4}  cross-validated {crossed:.4} (c_btv {c:.3})  best of sweep {best:.4} (c_btv {best_c})",
            setup.scene, setup.frames, setup.noise_sigma
        );
        log_fixed += fixed.ln();
        log_cv += crossed.ln();
        log_best += best.ln();
        t_fixed += tf;
        t_cv += tc;
        n += 1.0;
    }
    println!(
        "geometric-mean ratio to bicubic over {n} bursts: fixed {:.4}, cross-validated ({folds} folds, window {max_pixels:?} HR px) {:.4}, best of the sweep per burst {:.4}; mean time {:.2} s vs {:.2} s",
        (log_fixed / n).exp(),
        (log_cv / n).exp(),
        (log_best / n).exp(),
        t_fixed / n,
        t_cv / n
    );
}
