//! What the per-pixel outlier masks of the frame weighting
//! (`FrameWeighting::pixel_outlier_above`) do on bursts with moving objects, against
//! weighting whole frames only, on the examples' 24 evaluation bursts (`mixed`,
//! `foliage`, `text`, `texture`; magnification 1.8 with 8 frames and 2 with 6; noise
//! sigma 1, 3, 6; true transforms; the recommended reconstruction). A moving object
//! is a bright 24 x 24 LR-pixel block pasted into a frame; scenarios: none (the cost
//! of the masks on clean bursts), objects in two frames (3 and 5, at different
//! places), and an object in every frame but the reference (at a different place in
//! each, so that no frame is an outlier as a whole). Prints, per scenario, the
//! geometric mean of `eps_re / eps_re(bicubic)` with masks and with whole frames only,
//! and the largest fraction of a frame masked.
//!
//! ```text
//! cargo run --release -p srrecon --example moving_objects
//! ```

mod support;

use imaging::Image;
use srrecon::baseline::bicubic;
use srrecon::operator::OperatorConfig;
use srrecon::{FrameInputs, ReconstructionConfig, reconstruct_with};
use support::{eps, evaluation_setups, simulate};

/// Side of the pasted object, LR pixels.
const OBJECT: usize = 24;

/// Pastes the object into frame `k` with its top-left corner at `(y0, x0)`.
fn paste(frame: &mut Image, (y0, x0): (usize, usize)) {
    for y in y0..y0 + OBJECT {
        for x in x0..x0 + OBJECT {
            frame[[y, x]] = 230.0 - 0.5 * ((x + y) % 7) as f32;
        }
    }
}

fn main() {
    let scenarios = [
        "no objects",
        "objects in frames 3 and 5",
        "an object in every frame",
    ];
    let mut logs = [[0.0f64; 2]; 3];
    let mut worst = [0.0f64; 3];
    let mut n = 0.0;
    for setup in evaluation_setups() {
        let b = simulate(setup.scene, setup.seed, &setup.model());
        let baseline = eps(
            &bicubic(b.frames[0].view(), setup.scale).expect("bicubic"),
            &b.truth,
        );
        let masks = ReconstructionConfig {
            operator: OperatorConfig {
                scale: setup.scale,
                psf: setup.psf(),
                ..Default::default()
            },
            ..ReconstructionConfig::recommended()
        };
        let mut whole_frames = masks;
        whole_frames.weighting.pixel_outlier_above = None;
        let mut line = format!("{:?} x{} sigma {}:", setup.scene, setup.scale, setup.noise_sigma);
        for (s, scenario) in scenarios.iter().enumerate() {
            let mut frames = b.frames.clone();
            match s {
                1 => {
                    paste(&mut frames[3], (40, 50));
                    paste(&mut frames[5], (44, 56));
                }
                2 => {
                    for (k, f) in frames.iter_mut().enumerate().skip(1) {
                        paste(f, (30 + 4 * k, 40 + 5 * k));
                    }
                }
                _ => {}
            }
            line += &format!(" {scenario}:");
            for (c, cfg) in [masks, whole_frames].iter().enumerate() {
                let r = reconstruct_with(&frames, &b.transforms, 0, &FrameInputs::default(), cfg)
                    .expect("reconstruct");
                let e = eps(&r.image, &b.truth) / baseline;
                logs[s][c] += e.ln();
                line += &format!(" {e:.4}");
                if c == 0 {
                    let masked = r.frames.iter().map(|f| f.outlier_fraction).fold(0.0, f64::max);
                    worst[s] = worst[s].max(masked);
                    line += &format!(" (masked <= {:.1} %)", 100.0 * masked);
                }
            }
        }
        println!("{line}");
        n += 1.0;
    }
    for (s, scenario) in scenarios.iter().enumerate() {
        println!(
            "{scenario}: geometric-mean ratio to bicubic over {n} bursts: pixel masks {:.4}, whole frames only {:.4}; at most {:.1} % of a frame masked",
            (logs[s][0] / n).exp(),
            (logs[s][1] / n).exp(),
            100.0 * worst[s]
        );
    }
}
