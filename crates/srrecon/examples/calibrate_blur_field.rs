//! The measurements behind [`srrecon::blur_field::BlurFieldConfig`]'s defaults: the
//! recommended reconstruction with one PSF (the mid-range sigma) against the same with
//! blind per-frame blur fields, on bursts of the `mixed`, `foliage`, `text` and
//! `texture` scenes (not the thesis's `buildings`, which is the test): 8 frames, 240 x
//! 240 HR, magnification 1.8, affine motion, noise sigma 1 and 6, each frame blurred by
//! its own smooth random field spanning sigma `lo..hi` HR px (or uniformly when `lo` =
//! `hi`).
//!
//! ```text
//! cargo run --release -p srrecon --example calibrate_blur_field [lo hi [tile,...]]
//! ```
//!
//! Defaults: `1.25 2.25` (the span of thesis set 2) and tiles 16, 24, 32; run it with
//! `1.5 1.5` for the uniform-blur check. Prints `eps_re / eps_re(bicubic)` per burst and
//! the geometric mean, and per burst the fraction of the misfit the fields explain
//! (`Reconstruction::blur_field_explained`, one per tile size).

mod support;

use imaging::forward::ForwardModel;
use imaging::resample::Psf;
use imaging::scenes::Scene;
use srrecon::blur_field::BlurFieldConfig;
use srrecon::operator::OperatorConfig;
use srrecon::{FrameInputs, ReconstructionConfig, reconstruct_with};
use support::{eps, simulate};

const SCALE: f64 = 1.8;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let lo: f64 = args.first().and_then(|v| v.parse().ok()).unwrap_or(1.25);
    let hi: f64 = args.get(1).and_then(|v| v.parse().ok()).unwrap_or(2.25);
    let tiles: Vec<usize> = args
        .get(2)
        .map(|a| a.split(',').filter_map(|v| v.parse().ok()).collect())
        .unwrap_or_else(|| vec![16, 24, 32]);
    let mid = 0.5 * (lo + hi);
    let mut logs = vec![0.0f64; 1 + tiles.len()];
    let mut n = 0.0;
    for (i, scene) in [Scene::Mixed, Scene::Foliage, Scene::Text, Scene::Texture]
        .into_iter()
        .enumerate()
    {
        for sigma in [1.0, 6.0] {
            let seed = 7 + i as u64;
            let b = simulate(
                scene,
                seed,
                &ForwardModel {
                    frames: 8,
                    scale: SCALE,
                    psf: if lo < hi {
                        Psf::None
                    } else {
                        Psf::Gaussian { sigma: lo }
                    },
                    varying_blur: (lo < hi).then_some((lo, hi)),
                    noise_sigma: sigma,
                    seed: seed + 100,
                    ..Default::default()
                },
            );
            let bic = srrecon::baseline::bicubic(b.frames[0].view(), SCALE).expect("bicubic");
            let base = ReconstructionConfig {
                operator: OperatorConfig {
                    scale: SCALE,
                    psf: Psf::Gaussian { sigma: mid },
                    ..Default::default()
                },
                ..ReconstructionConfig::recommended()
            };
            let mut ratios = Vec::new();
            let mut explained = Vec::new();
            for blur_field in std::iter::once(None).chain(tiles.iter().map(|&tile| {
                Some(BlurFieldConfig {
                    tile,
                    ..Default::default()
                })
            })) {
                let cfg = ReconstructionConfig { blur_field, ..base };
                let r = reconstruct_with(&b.frames, &b.transforms, 0, &FrameInputs::default(), &cfg)
                    .expect("reconstruct");
                ratios.push(eps(&r.image, &b.truth) / eps(&bic, &b.truth));
                explained.extend(r.blur_field_explained);
            }
            println!(
                "{:>8} sigma {sigma}: single PSF {:.4}  estimated fields (tile {}) {}  explaining {}",
                scene.name(),
                ratios[0],
                tiles.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(", "),
                ratios[1..]
                    .iter()
                    .map(|r| format!("{r:.4}"))
                    .collect::<Vec<_>>()
                    .join(" "),
                explained
                    .iter()
                    .map(|x| format!("{x:.3}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            for (l, r) in logs.iter_mut().zip(&ratios) {
                *l += r.ln();
            }
            n += 1.0;
        }
    }
    println!(
        "geometric mean over {n} bursts: single PSF {:.4}; estimated fields {}",
        (logs[0] / n).exp(),
        tiles
            .iter()
            .zip(&logs[1..])
            .map(|(t, l)| format!("tile {t}: {:.4}", (l / n).exp()))
            .collect::<Vec<_>>()
            .join(", ")
    );
}
