//! What per-frame illumination compensation (`ReconstructionConfig::illumination`,
//! `srrecon::illumination`) costs on evenly lit bursts and gains on unevenly lit ones,
//! on scenes that are not the thesis's (`mixed`, `foliage`, `text`, `texture`):
//! magnification 1.8 with 8 frames (PSF sigma √2 HR px) and 2 with 6 frames (PSF
//! sigma 1), noise sigma 1, 3 and 6, true transforms, the recommended reconstruction.
//! Four lightings: even; exposure flicker (each frame but the reference scaled by a
//! gain drawn in 0.85–1.15, as auto-exposure does); a different radial point-source
//! fall-off per frame (darkest/brightest 0.2–0.4, as the thesis's set 3); and a
//! contrast change (each frame but the reference at a contrast drawn in 0.3–1 about a
//! grey level drawn in 64–192: an exposure above a black level, haze). Prints, per
//! lighting, the geometric mean of `eps_re / eps_re(bicubic)` without compensation,
//! with a gain field alone and with a gain field and an offset (the default). The
//! truth is the scene as the reference frame sees it.
//!
//! ```text
//! cargo run --release -p srrecon --example illumination
//! ```

mod support;

use imaging::forward::{ForwardModel, Illumination};
use imaging::resample::resize;
use imaging::scenes::render;
use imaging::warp::Interpolation;
use srrecon::baseline::bicubic;
use srrecon::illumination::IlluminationConfig;
use srrecon::operator::OperatorConfig;
use srrecon::{FrameInputs, ReconstructionConfig, Solver, reconstruct_with};
use support::{HR, eps, evaluation_setups, simulate};

/// Exposure gain of frame `k` in the flicker lighting (a fixed pseudo-random draw in
/// 0.85–1.15; the reference keeps 1).
fn flicker(k: usize) -> f32 {
    if k == 0 {
        return 1.0;
    }
    let u = ((k as f64 * 0.618_034 + 0.31) % 1.0) as f32;
    0.85 + 0.3 * u
}

/// Contrast and pivot (grey levels) of frame `k` in the contrast lighting (fixed
/// pseudo-random draws in 0.3–1 and 64–192; the reference keeps its contrast).
fn contrast(k: usize) -> (f32, f32) {
    if k == 0 {
        return (1.0, 128.0);
    }
    let u = ((k as f64 * 0.618_034 + 0.57) % 1.0) as f32;
    let v = ((k as f64 * 0.414_214 + 0.13) % 1.0) as f32;
    (0.3 + 0.7 * u, 64.0 + 128.0 * v)
}

/// Compensations compared: none, a gain field alone, a gain field and an offset.
const COMPENSATIONS: [(&str, Option<bool>); 3] =
    [("none", None), ("gain", Some(false)), ("gain+offset", Some(true))];

fn main() {
    let lightings = ["even", "flicker", "radial", "contrast"];
    let mut logs = [[0.0f64; 3]; 4];
    let mut n = 0.0;
    for setup in evaluation_setups() {
        let scale = setup.scale;
        let mut line = format!("{:?} x{scale} sigma {}:", setup.scene, setup.noise_sigma);
        for (l, lighting) in lightings.iter().enumerate() {
            let model = ForwardModel {
                illumination: match *lighting {
                    "radial" => Illumination::RandomRadial { darkest: (0.2, 0.4) },
                    _ => Illumination::None,
                },
                ..setup.model()
            };
            let mut b = simulate(setup.scene, setup.seed, &model);
            if *lighting == "flicker" {
                for (k, f) in b.frames.iter_mut().enumerate() {
                    let g = flicker(k);
                    f.mapv_inplace(|v| (v * g).clamp(0.0, 255.0));
                }
            }
            if *lighting == "contrast" {
                for (k, f) in b.frames.iter_mut().enumerate() {
                    let (c, p) = contrast(k);
                    f.mapv_inplace(|v| (p + c * (v - p)).clamp(0.0, 255.0).round());
                }
            }
            if *lighting == "radial" {
                let hr = render(setup.scene, HR, setup.seed).expect("render");
                let sim = model.simulate(hr.view()).expect("simulate");
                let gain = sim.truth[0].gain.as_ref().expect("reference gain");
                let up = resize(gain.view(), scale, Interpolation::Bicubic).expect("resize");
                let (h, w) = b.truth.dim();
                b.truth = &b.truth * &up.slice(ndarray::s![..h, ..w]);
            }
            let baseline = eps(&bicubic(b.frames[0].view(), scale).expect("bicubic"), &b.truth);
            line += &format!(" {lighting}");
            for (c, (name, offset)) in COMPENSATIONS.into_iter().enumerate() {
                let cfg = ReconstructionConfig {
                    operator: OperatorConfig {
                        scale,
                        psf: setup.psf(),
                        ..Default::default()
                    },
                    solver: Solver::recommended(),
                    illumination: offset.map(|offset| IlluminationConfig {
                        offset,
                        ..Default::default()
                    }),
                    ..Default::default()
                };
                let r = reconstruct_with(&b.frames, &b.transforms, 0, &FrameInputs::default(), &cfg)
                    .expect("reconstruct");
                let e = eps(&r.image, &b.truth) / baseline;
                logs[l][c] += e.ln();
                line += &format!(" {name} {e:.4}");
            }
            line += " |";
        }
        println!("{line}");
        n += 1.0;
    }
    for (l, lighting) in lightings.iter().enumerate() {
        println!(
            "{lighting}: geometric-mean ratio to bicubic over {n} bursts: without compensation {:.4}, \
             gain field {:.4}, gain field and offset {:.4}",
            (logs[l][0] / n).exp(),
            (logs[l][1] / n).exp(),
            (logs[l][2] / n).exp()
        );
    }
}
