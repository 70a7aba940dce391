//! How often local-phase registration returns a silent wrong answer on views rotated
//! and scaled beyond the translation correlation's reach, with and without the second
//! opinion of [`register::local_phase::PhaseConfig::second_opinion_correlation`].
//!
//! Each pair is a crop of a procedural scene and the same window of the scene under a
//! similarity about the crop centre (so real content fills what the reference does not
//! see): scenes `buildings`, `text`, `texture`, `foliage`, `mixed` and `sinusoids`
//! (a mixture of oriented sinusoids: nearly periodic, and nearly unchanged by a turn
//! of 180°), seeds 0..12. Three
//! kinds of view:
//! - 256 x 256 under six motions (rotations 4–25°, scales 0.85–1.2, shifts up to
//!   30 px);
//! - 96 x 96 (the frames of a burst cut small, a single pyramid level) under six
//!   rotations of 8–17° with shifts up to 12 px;
//! - the same small views as a camera of a third of the resolution takes them:
//!   rendered at x3, blurred by a Gaussian of σ 1 px there, sampled every third pixel
//!   ([`imaging::resample::decimate`]) and given noise of σ 1 grey level — the
//!   frames of a x3 super-resolution burst.
//!
//! Each pair is registered with the similarity and the affine model. A result more
//! than 0.1 px (eq 3.19) from the truth is counted as wrong.
//!
//! ```text
//! cargo run --release -p register --example false_fits [large|small|burst ...]
//! ```
//!
//! (the arguments pick the kinds of view; default all three).

use imaging::geometry::{Model, Transform};
use imaging::metrics::mean_shift_error;
use imaging::noise::add_gaussian_noise;
use imaging::resample::{Psf, decimate};
use imaging::scenes::{Scene, render};
use imaging::warp::{WarpOptions, warp};
use register::{Config, Method, register};

/// (rotation deg, scale, shift x, shift y px) about the crop centre.
type Motion = (f64, f64, f64, f64);

/// Views of 256 x 256: large rotations and scales.
const LARGE: [Motion; 6] = [
    (14.0, 1.03, 20.0, -20.0),
    (-12.0, 0.97, -15.0, 18.0),
    (20.0, 1.1, 10.0, 10.0),
    (8.0, 1.2, 0.0, 25.0),
    (-25.0, 0.9, 12.0, -6.0),
    (4.0, 0.85, -30.0, 0.0),
];
/// Views of 96 x 96: a hand-held burst turned by up to 17°.
const SMALL: [Motion; 6] = [
    (9.6, 1.0, 7.0, -7.0),
    (-8.4, 1.0, -5.0, 7.0),
    (13.8, 1.0, 11.0, -10.0),
    (-10.5, 1.0, -6.0, 8.0),
    (-12.7, 1.0, -7.0, 11.0),
    (17.2, 1.0, 12.0, -12.0),
];
/// Error beyond which a result counts as wrong, px.
const WRONG_PX: f64 = 0.1;

/// One kind of view: side (px), motions, and how it is imaged.
struct Views {
    name: &'static str,
    side: usize,
    motions: &'static [Motion; 6],
    /// Rendered at this many times the resolution and decimated (1: as rendered).
    factor: usize,
    /// Gaussian PSF before decimation, px of the rendering.
    psf_sigma: f64,
    /// Noise standard deviation, grey levels (0..255).
    noise: f64,
}

impl Views {
    /// The reference and moving view of `scene`, `seed` under `truth` (a map of view
    /// pixels, `x_mov = truth x_ref`).
    fn pair(&self, scene: Scene, seed: u64, truth: &Transform) -> (imaging::Image, imaging::Image) {
        let f = self.factor as f64;
        let (side, pad) = (self.side * self.factor, self.side * self.factor / 2);
        let big = render(scene, (side + 2 * pad, side + 2 * pad), seed).expect("render");
        let crop = Transform::translation(pad as f64, pad as f64);
        // the motion between the renderings (DESIGN.md resampling convention)
        let inv = truth.rescaled(f).and_then(|t| t.inverse()).expect("invertible");
        let opts = WarpOptions::default();
        let view = |t: &Transform, k: u64| {
            let img = warp(big.view(), t, (side, side), &opts).expect("warp").image;
            if self.factor == 1 {
                return img;
            }
            let lr = decimate(
                img.view(),
                f,
                &Psf::Gaussian {
                    sigma: self.psf_sigma,
                },
            )
            .expect("decimate");
            add_gaussian_noise(lr.view(), self.noise, seed.wrapping_mul(31).wrapping_add(k)).expect("noise")
        };
        (view(&crop, 0), view(&crop.compose(&inv), 1))
    }
}

fn main() {
    let views = [
        Views {
            name: "large",
            side: 256,
            motions: &LARGE,
            factor: 1,
            psf_sigma: 0.0,
            noise: 0.0,
        },
        Views {
            name: "small",
            side: 96,
            motions: &SMALL,
            factor: 1,
            psf_sigma: 0.0,
            noise: 0.0,
        },
        Views {
            name: "burst",
            side: 96,
            motions: &SMALL,
            factor: 3,
            psf_sigma: 1.0,
            noise: 1.0,
        },
    ];
    let picked: Vec<String> = std::env::args().skip(1).collect();
    for v in views
        .iter()
        .filter(|v| picked.is_empty() || picked.iter().any(|p| p == v.name))
    {
        let side = v.side;
        let c = (side as f64 - 1.0) / 2.0;
        for model in [Model::Similarity, Model::Affine] {
            let with = Config::new(Method::Phase, model);
            let mut without = with.clone();
            without.phase.second_opinion_correlation = -1.0;
            let (mut n, mut errors, mut wrong_with, mut wrong_without) = (0, 0, 0, 0);
            // residuals of the results without second opinion: right / wrong
            let (mut right_res, mut wrong_res) = (Vec::new(), Vec::new());
            for scene in [
                Scene::Buildings,
                Scene::Text,
                Scene::Texture,
                Scene::Foliage,
                Scene::Mixed,
                Scene::Sinusoids,
            ] {
                for seed in 0..12u64 {
                    for (k, &(deg, s, tx, ty)) in v.motions.iter().enumerate() {
                        let truth = Transform::similarity(s, deg.to_radians(), tx, ty).about_point(c, c);
                        let (reference, moving) = v.pair(scene, seed, &truth);
                        n += 1;
                        let run = |cfg: &Config| {
                            register(reference.view(), moving.view(), cfg).ok().map(|r| {
                                let e = mean_shift_error(&r.transform, &truth, side, side).expect("eps_ms");
                                (e, r.residual)
                            })
                        };
                        match (run(&with), run(&without)) {
                            (None, _) => errors += 1,
                            (Some((e, _)), e0) => {
                                if e > WRONG_PX {
                                    wrong_with += 1;
                                    println!(
                                        "{side} {model:?} {scene:?} seed {seed} motion {k}: wrong with the second opinion, {e:.3} px"
                                    );
                                }
                                if let Some((e0, r0)) = e0 {
                                    if e0 > WRONG_PX {
                                        wrong_without += 1;
                                        wrong_res.push(r0);
                                    } else {
                                        right_res.push(r0);
                                    }
                                }
                            }
                        }
                    }
                }
            }
            right_res.sort_by(f64::total_cmp);
            wrong_res.sort_by(f64::total_cmp);
            let q = |v: &[f64], f: f64| {
                v.get(((v.len() as f64 - 1.0) * f).round() as usize)
                    .copied()
                    .unwrap_or(f64::NAN)
            };
            println!(
                "{side} x {side} (x{} from the rendering), {model:?}: {n} pairs, {errors} refused (errors); silent wrong answers \
                 {wrong_with} with the second opinion, {wrong_without} without; residual without it: \
                 right median {:.3} / 99 % {:.3} / max {:.3} px, wrong min {:.3} / median {:.3} px",
                v.factor,
                q(&right_res, 0.5),
                q(&right_res, 0.99),
                q(&right_res, 1.0),
                q(&wrong_res, 0.0),
                q(&wrong_res, 0.5),
            );
        }
    }
}
