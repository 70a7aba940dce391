//! How often local-phase registration returns a silent wrong answer on views rotated
//! and scaled beyond the translation correlation's reach, with and without the second
//! opinion of [`register::local_phase::PhaseConfig::second_opinion_correlation`].
//!
//! Each pair is a 256 x 256 crop of a procedural scene and the same window of the
//! scene under a similarity about the crop centre (so real content fills what the
//! reference does not see): scenes `buildings`, `text`, `texture`, `foliage`, `mixed`,
//! seeds 0..12, six motions (rotations 4–25°, scales 0.85–1.2, shifts up to 30 px).
//! A result more than 0.1 px (eq 3.19) from the truth is counted as wrong.
//!
//! ```text
//! cargo run --release -p register --example false_fits
//! ```

use imaging::geometry::{Model, Transform};
use imaging::metrics::mean_shift_error;
use imaging::scenes::{Scene, render};
use imaging::warp::{WarpOptions, warp};
use register::{Config, Method, register};

const SIDE: usize = 256;
/// Scene around the crop, px.
const PAD: usize = 128;
/// (rotation deg, scale, shift x, shift y px) about the crop centre.
const MOTIONS: [(f64, f64, f64, f64); 6] = [
    (14.0, 1.03, 20.0, -20.0),
    (-12.0, 0.97, -15.0, 18.0),
    (20.0, 1.1, 10.0, 10.0),
    (8.0, 1.2, 0.0, 25.0),
    (-25.0, 0.9, 12.0, -6.0),
    (4.0, 0.85, -30.0, 0.0),
];
/// Error beyond which a result counts as wrong, px.
const WRONG_PX: f64 = 0.1;

fn main() {
    let c = (SIDE as f64 - 1.0) / 2.0;
    let crop = Transform::translation(PAD as f64, PAD as f64);
    let opts = WarpOptions::default();
    let with = Config::new(Method::Phase, Model::Similarity);
    let mut without = with.clone();
    without.phase.second_opinion_correlation = -1.0;
    let (mut n, mut errors, mut wrong_with, mut wrong_without) = (0, 0, 0, 0);
    for scene in [
        Scene::Buildings,
        Scene::Text,
        Scene::Texture,
        Scene::Foliage,
        Scene::Mixed,
    ] {
        for seed in 0..12u64 {
            let big = render(scene, (SIDE + 2 * PAD, SIDE + 2 * PAD), seed).expect("render");
            let reference = warp(big.view(), &crop, (SIDE, SIDE), &opts).expect("warp").image;
            for (k, &(deg, s, tx, ty)) in MOTIONS.iter().enumerate() {
                let truth = Transform::similarity(s, deg.to_radians(), tx, ty).about_point(c, c);
                let inv = truth.inverse().expect("invertible");
                let moving = warp(big.view(), &crop.compose(&inv), (SIDE, SIDE), &opts)
                    .expect("warp")
                    .image;
                n += 1;
                let eps = |cfg: &Config| {
                    register(reference.view(), moving.view(), cfg)
                        .ok()
                        .map(|r| mean_shift_error(&r.transform, &truth, SIDE, SIDE).expect("eps_ms"))
                };
                match (eps(&with), eps(&without)) {
                    (None, _) => errors += 1,
                    (Some(e), e0) => {
                        if e > WRONG_PX {
                            wrong_with += 1;
                            println!(
                                "{scene:?} seed {seed} motion {k}: wrong with the second opinion, {e:.3} px"
                            );
                        }
                        if let Some(e0) = e0.filter(|&e0| e0 > WRONG_PX) {
                            wrong_without += 1;
                            println!(
                                "{scene:?} seed {seed} motion {k}: wrong without the second opinion, {e0:.3} px (with it {e:.3} px)"
                            );
                        }
                    }
                }
            }
        }
    }
    println!(
        "{n} pairs: {errors} refused (errors); silent wrong answers {wrong_with} with the second opinion, {wrong_without} without"
    );
}
