//! The calibration behind the constants of `srrecon::map` ([`AUTO_BTV`],
//! [`AUTO_SMOOTHNESS`], [`EDGE_SCALE`]): the geometric mean of `eps_re / eps_re(bicubic)`
//! of the recommended reconstruction over bursts of the `mixed` and `foliage` scenes
//! (not the thesis's `buildings` data sets, which are the test), magnifications 2 (6
//! frames, PSF sigma 1 HR px) and 1.5 (8 frames, PSF sigma 1.2), noise sigma 1, 3 and 6,
//! with the reconstruction's PSF correct, 20 % too narrow and 25 % too wide.
//!
//! ```text
//! cargo run --release -p srrecon --example calibrate_map [c_btv,...] [c_smooth,...] [kappa,...] [psf_error,...]
//! ```
//!
//! Without arguments it evaluates the defaults and their neighbours over all three PSF
//! errors; the constants were chosen with the PSF correct (`psf_error` 1), the other
//! two show the robustness to a wrong PSF. Each line gives the geometric mean over all
//! bursts and per noise σ.

mod support;

use imaging::resample::Psf;
use imaging::scenes::Scene;
use ndarray::Array2;
use srrecon::baseline::bicubic;
use srrecon::map::{AUTO_BTV, AUTO_SMOOTHNESS, EDGE_SCALE, MapConfig, Weights, map};
use srrecon::operator::{Operator, OperatorConfig};
use srrecon::system::System;
use support::{Burst, Setup, eps, simulate};

struct Case {
    burst: Burst,
    scale: f64,
    psf: Psf,
    sigma: f64,
}

#[allow(clippy::too_many_arguments)]
fn case(
    scene: Scene,
    scale: f64,
    psf_sigma: f64,
    frames: usize,
    sigma: f64,
    seed: u64,
    psf_error: f64,
) -> Case {
    let setup = Setup {
        scene,
        seed,
        scale,
        psf_sigma,
        frames,
        noise_sigma: sigma,
    };
    Case {
        burst: simulate(scene, seed, &setup.model()),
        scale,
        psf: Psf::Gaussian {
            sigma: psf_sigma * psf_error,
        },
        sigma,
    }
}

fn list(arg: Option<String>, default: &[f64]) -> Vec<f64> {
    match arg {
        Some(a) => a.split(',').filter_map(|v| v.parse().ok()).collect(),
        None => default.to_vec(),
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let c_btv = list(args.next(), &[0.5 * AUTO_BTV, AUTO_BTV, 1.5 * AUTO_BTV]);
    let c_smooth = list(args.next(), &[0.0, AUTO_SMOOTHNESS, 2.0 * AUTO_SMOOTHNESS]);
    let kappas = list(args.next(), &[EDGE_SCALE]);
    let psf_errors = list(args.next(), &[1.0, 0.8, 1.25]);
    let mut cases = Vec::new();
    for (i, scene) in [Scene::Mixed, Scene::Foliage].into_iter().enumerate() {
        for (scale, psf, k) in [(2.0, 1.0, 6), (1.5, 1.2, 8)] {
            for sigma in [1.0, 3.0, 6.0] {
                for &psf_error in &psf_errors {
                    cases.push(case(scene, scale, psf, k, sigma, 7 + i as u64, psf_error));
                }
            }
        }
    }
    for &kappa in &kappas {
        for &cm in &c_smooth {
            for &cl in &c_btv {
                let mut log_sum = 0.0;
                // per noise sigma: (sum of logs, count)
                let mut by_sigma = [(1.0, 0.0, 0.0), (3.0, 0.0, 0.0), (6.0, 0.0, 0.0)];
                for c in &cases {
                    let cfg = OperatorConfig {
                        scale: c.scale,
                        psf: c.psf,
                        ..Default::default()
                    };
                    let dims: Vec<_> = c.burst.frames.iter().map(|f| f.dim()).collect();
                    let op = Operator::new(c.burst.frames[0].dim(), &dims, &c.burst.transforms, None, &cfg)
                        .expect("operator");
                    let w: Vec<Array2<f32>> = (0..dims.len())
                        .map(|k| op.support(k).unwrap_or_else(|| Array2::zeros(dims[k])))
                        .collect();
                    let sys = System::new(&op, &c.burst.frames, &w).expect("system");
                    let bic = bicubic(c.burst.frames[0].view(), c.scale).expect("bicubic");
                    let mcfg = MapConfig {
                        weights: Weights::Auto {
                            btv: cl,
                            smoothness: cm,
                        },
                        edge: kappa,
                        ..Default::default()
                    };
                    let (x, _) = map(&sys, bic.view(), &mcfg).expect("map");
                    let l = (eps(&x, &c.burst.truth) / eps(&bic, &c.burst.truth)).ln();
                    log_sum += l;
                    if let Some(b) = by_sigma.iter_mut().find(|b| b.0 == c.sigma) {
                        b.1 += l;
                        b.2 += 1.0;
                    }
                }
                let per_sigma: Vec<String> = by_sigma
                    .iter()
                    .map(|&(s, l, n)| format!("σ {s}: {:.4}", (l / n).exp()))
                    .collect();
                println!(
                    "c_btv {cl:.3}  c_smooth {cm:.4}  kappa {kappa:.2}: geometric-mean ratio to bicubic {:.4} over {} bursts ({})",
                    (log_sum / cases.len() as f64).exp(),
                    cases.len(),
                    per_sigma.join(", ")
                );
            }
        }
    }
}
