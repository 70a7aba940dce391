//! What estimating the PSF from the frames (`srrecon::blind_psf`, the CLI's default
//! `--psf auto`) gains over assuming one, on bursts whose blur is not known: scenes
//! `mixed`, `foliage`, `text`, `texture` imaged at x2 (6 frames, true transforms) with
//! no blur (point sampling), a Gaussian PSF of sigma 0.5, 1, 1.5 or 2 HR pixels, or
//! area averaging over the LR pixel (box of width 2), noise sigma 1 and 4. Prints, per
//! burst, `eps_re / eps_re(bicubic)` of the recommended reconstruction with the true
//! PSF, with a Gaussian of sigma 1 (the CLI's former default) and with the estimate,
//! then the geometric means, the worst ratios and how many bursts came out worse than
//! bicubic interpolation.
//!
//! ```text
//! cargo run --release -p srrecon --example blind_psf [deblur_fraction]
//! ```
//!
//! (`deblur_fraction`: the share of the fitted blur the reconstruction uses, default
//! `BlindPsfConfig::default()`'s.)

mod support;

use imaging::resample::Psf;
use imaging::scenes::Scene;
use srrecon::baseline::bicubic;
use srrecon::blind_psf::{BlindPsfConfig, estimate_blur};
use srrecon::operator::OperatorConfig;
use srrecon::{FrameInputs, ReconstructionConfig, reconstruct_with};
use support::{Setup, eps, simulate};

/// The former fixed default of the CLI, HR pixels.
const FIXED_SIGMA: f64 = 1.0;

fn main() {
    let defaults = BlindPsfConfig::default();
    let blind = BlindPsfConfig {
        deblur_fraction: std::env::args()
            .nth(1)
            .and_then(|a| a.parse().ok())
            .unwrap_or(defaults.deblur_fraction),
        ..defaults
    };
    let scale = 2.0;
    let truths = [
        Psf::None,
        Psf::Gaussian { sigma: 0.5 },
        Psf::Box { width: scale },
        Psf::Gaussian { sigma: 1.0 },
        Psf::Gaussian { sigma: 1.5 },
        Psf::Gaussian { sigma: 2.0 },
    ];
    let names = ["true PSF", "fixed sigma 1", "estimated"];
    let mut ratios: [Vec<f64>; 3] = Default::default();
    for (i, scene) in [Scene::Mixed, Scene::Foliage, Scene::Text, Scene::Texture]
        .into_iter()
        .enumerate()
    {
        for truth in truths {
            for noise_sigma in [1.0, 4.0] {
                let setup = Setup {
                    scene,
                    seed: 7 + i as u64,
                    scale,
                    psf_sigma: 1.0,
                    frames: 6,
                    noise_sigma,
                };
                let mut model = setup.model();
                model.psf = truth;
                let b = simulate(scene, setup.seed, &model);
                let baseline = eps(&bicubic(b.frames[0].view(), scale).expect("bicubic"), &b.truth);
                let refs: Vec<_> = b.frames.iter().collect();
                let est = estimate_blur(&refs, scale, None, &blind).expect("estimate");
                let run = |psf: Psf| {
                    let cfg = ReconstructionConfig {
                        operator: OperatorConfig {
                            scale,
                            psf,
                            ..Default::default()
                        },
                        ..ReconstructionConfig::recommended()
                    };
                    let r = reconstruct_with(&b.frames, &b.transforms, 0, &FrameInputs::default(), &cfg)
                        .expect("reconstruct");
                    eps(&r.image, &b.truth) / baseline
                };
                let row = [
                    run(truth),
                    run(Psf::Gaussian { sigma: FIXED_SIGMA }),
                    run(est.psf()),
                ];
                println!(
                    "{scene:?} {truth:?} noise {noise_sigma}: true {:.3}  fixed {:.3}  estimated {:.3} (fitted sigma {:.2}, used {:.2})",
                    row[0], row[1], row[2], est.total_sigma, est.psf_sigma
                );
                for (v, r) in ratios.iter_mut().zip(row) {
                    v.push(r);
                }
            }
        }
    }
    println!("deblur fraction {}", blind.deblur_fraction);
    for (name, v) in names.iter().zip(&ratios) {
        let geomean = (v.iter().map(|r| r.ln()).sum::<f64>() / v.len() as f64).exp();
        let worst = v.iter().copied().fold(0.0, f64::max);
        let above = v.iter().filter(|&&r| r > 1.0).count();
        println!(
            "{name}: geometric-mean ratio to bicubic {geomean:.4}, worst {worst:.3}, worse than bicubic on {above} of {} bursts",
            v.len()
        );
    }
}
