//! What the adaptive smoothness weight (`MapConfig::smooth_scenes`, module docs of
//! `srrecon::map`, "Scenes without edges") does: the recommended reconstruction with
//! and without it on 30 bursts — the 24 of the `cross_validation` example (`mixed`,
//! `foliage`, `text`, `texture`; x1.8 with 8 frames and PSF sigma √2, x2 with 6 frames
//! and PSF sigma 1; noise sigma 1, 3, 6) and `mixed` and `foliage` at x1.5 with 8
//! frames and PSF sigma 1.2 — and 12 of `sinusoids` and `checkerboard` as in the first
//! 24, with true transforms and PSFs. Prints, per burst, `eps_re / eps_re(bicubic)`
//! both ways and the Gaussian share `w`, then geometric means over the `texture`, the
//! `sinusoids` and the other bursts.
//!
//! ```text
//! cargo run --release -p srrecon --example smooth_scenes [kappa0 [c_gauss]]
//! ```

mod support;

use imaging::scenes::Scene;
use srrecon::baseline::bicubic;
use srrecon::map::{MapConfig, SmoothScenes};
use srrecon::operator::OperatorConfig;
use srrecon::{FrameInputs, ReconstructionConfig, Solver, reconstruct_with};
use support::{Setup, eps, evaluation_setups, simulate};

fn main() {
    let args: Vec<f64> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let defaults = SmoothScenes::default();
    let adaptive = SmoothScenes {
        kurtosis: args.first().copied().unwrap_or(defaults.kurtosis),
        smoothness: args.get(1).copied().unwrap_or(defaults.smoothness),
        ..defaults
    };
    let mut setups = evaluation_setups();
    for (i, scene) in [Scene::Mixed, Scene::Foliage].into_iter().enumerate() {
        for noise_sigma in [1.0, 3.0, 6.0] {
            setups.push(Setup {
                scene,
                seed: 7 + i as u64,
                scale: 1.5,
                psf_sigma: 1.2,
                frames: 8,
                noise_sigma,
            });
        }
    }
    for scene in [Scene::Sinusoids, Scene::Checkerboard] {
        for (scale, psf_sigma, frames) in [(1.8, std::f64::consts::SQRT_2, 8), (2.0, 1.0, 6)] {
            for noise_sigma in [1.0, 3.0, 6.0] {
                setups.push(Setup {
                    scene,
                    seed: 3,
                    scale,
                    psf_sigma,
                    frames,
                    noise_sigma,
                });
            }
        }
    }
    // (log ratio without, log ratio with, bursts) for the others, texture, sinusoids
    let mut sums = [(0.0f64, 0.0f64, 0.0f64); 3];
    for setup in &setups {
        let b = simulate(setup.scene, setup.seed, &setup.model());
        let scale = setup.scale;
        let baseline = eps(&bicubic(b.frames[0].view(), scale).expect("bicubic"), &b.truth);
        let run = |smooth_scenes: Option<SmoothScenes>| {
            let cfg = ReconstructionConfig {
                operator: OperatorConfig {
                    scale,
                    psf: setup.psf(),
                    ..Default::default()
                },
                solver: Solver::Map(MapConfig {
                    smooth_scenes,
                    ..Default::default()
                }),
                ..Default::default()
            };
            let r = reconstruct_with(&b.frames, &b.transforms, 0, &FrameInputs::default(), &cfg)
                .expect("reconstruct");
            let share = r.solve.map.map_or(f64::NAN, |m| m.gaussian_share);
            (eps(&r.image, &b.truth) / baseline, share)
        };
        let (without, _) = run(None);
        let (with, share) = run(Some(adaptive));
        println!(
            "{:?} x{scale} {} frames sigma {}: without {without:.4}  with {with:.4} (w {share:.3})",
            setup.scene, setup.frames, setup.noise_sigma
        );
        let group = match setup.scene {
            Scene::Texture => 1,
            Scene::Sinusoids => 2,
            _ => 0,
        };
        let s = &mut sums[group];
        s.0 += without.ln();
        s.1 += with.ln();
        s.2 += 1.0;
    }
    for (name, (a, b, n)) in ["other scenes", "texture", "sinusoids"].iter().zip(sums) {
        println!(
            "{name} ({n} bursts): geometric-mean ratio to bicubic without {:.4}, with {:.4}",
            (a / n).exp(),
            (b / n).exp()
        );
    }
}
