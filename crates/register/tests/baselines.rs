//! The baselines (phase correlation, FMT, GD, RANSAC) on synthetic pairs with known
//! transforms.

mod common;

use common::*;
use imaging::geometry::{Model, Transform};
use register::{Config, Method, register};

const DIM: (usize, usize) = (128, 128);

fn run(method: Method, model: Model, truth: &Transform, seed: u64) -> f64 {
    let (r, m) = pair(DIM, truth, seed);
    let cfg = Config::new(method, model);
    let reg = register(r.view(), m.view(), &cfg).unwrap();
    assert_eq!(reg.transform.model(), model);
    eps_ms(&reg.transform, truth, DIM)
}

#[test]
fn phase_correlation_finds_subpixel_translation() {
    let t = Transform::translation(3.37, -5.81);
    let e = run(Method::PhaseCorr, Model::Translation, &t, 1);
    assert!(e < 0.05, "eps_ms {e}");
}

/// Shifts of 0.4-0.45 of the side on soft, noisy scenes: the Hann window leaves
/// little of the common part, which lies at opposite borders of the two images, and
/// its peak lands elsewhere (the Hann window alone gave 115-144 px silent errors on
/// these pairs); the mostly flat window's estimate wins on the images' overlap
/// correlation.
#[test]
fn phase_correlation_finds_a_shift_of_four_tenths_of_the_image() {
    use imaging::blur::gaussian_blur;
    use imaging::scenes::Scene;
    let dim = (256, 256);
    // (scene, seed, shift, scene blur sigma px, noise sigma)
    let cases = [
        (Scene::Text, 1, (90.3, 60.6), 3.0, 4.0),
        (Scene::Text, 1, (115.4, -30.2), 2.0, 8.0),
        (Scene::Mixed, 3, (115.4, -30.2), 2.0, 8.0),
    ];
    for (scene, seed, (tx, ty), soft, sigma) in cases {
        let truth = Transform::translation(tx, ty);
        let (r, m) = views_of_one_scene(scene, seed, dim, &truth);
        let soften = |img: &imaging::Image| gaussian_blur(img.view(), soft).unwrap();
        let (r, m) = (
            add_noise(&soften(&r), sigma, 2 * seed),
            add_noise(&soften(&m), sigma, 2 * seed + 1),
        );
        let reg = register(
            r.view(),
            m.view(),
            &Config::new(Method::PhaseCorr, Model::Translation),
        )
        .unwrap();
        let e = eps_ms(&reg.transform, &truth, dim);
        assert!(e < 0.5, "{scene:?} shift ({tx}, {ty}): eps_ms {e:.3} px");
    }
}

#[test]
fn fourier_mellin_finds_similarity() {
    let t = Transform::similarity(1.05, 4f64.to_radians(), 0.0, 0.0)
        .about_point(63.5, 63.5)
        .compose(&Transform::translation(2.3, -1.6))
        .generalised_to(Model::Similarity);
    let e = run(Method::Fmt, Model::Similarity, &t, 2);
    assert!(e < 0.5, "eps_ms {e}");
}

#[test]
fn gd_finds_every_model() {
    let cases = [
        (Model::Translation, Transform::translation(4.2, -2.7)),
        (
            Model::Similarity,
            affine_about_centre(DIM, 3.0, 1.03, 0.0, 2.0, 1.5).generalised_to(Model::Similarity),
        ),
        (
            Model::Affine,
            affine_about_centre(DIM, -4.0, 0.97, 0.03, -3.0, 2.5),
        ),
        (
            Model::Projective,
            Transform::from_matrix([[1.01, 0.02, 2.0], [-0.015, 0.99, -1.5], [1e-4, -8e-5, 1.0]]).unwrap(),
        ),
    ];
    for (k, (model, t)) in cases.iter().enumerate() {
        let e = run(Method::Gd, *model, t, 10 + k as u64);
        assert!(e < 0.02, "{model:?}: eps_ms {e}");
    }
}

#[test]
fn ransac_finds_every_model() {
    let cases = [
        (Model::Translation, Transform::translation(4.2, -2.7)),
        (
            Model::Similarity,
            affine_about_centre(DIM, 3.0, 1.03, 0.0, 2.0, 1.5).generalised_to(Model::Similarity),
        ),
        (
            Model::Affine,
            affine_about_centre(DIM, -4.0, 0.97, 0.03, -3.0, 2.5),
        ),
        (
            Model::Projective,
            Transform::from_matrix([[1.01, 0.02, 2.0], [-0.015, 0.99, -1.5], [1e-4, -8e-5, 1.0]]).unwrap(),
        ),
    ];
    for (k, (model, t)) in cases.iter().enumerate() {
        let e = run(Method::Ransac, *model, t, 20 + k as u64);
        assert!(e < 0.02, "{model:?}: eps_ms {e}");
    }
}

/// Oriented descriptors on a pyramid: corners match across any rotation and a change
/// of scale by 0.75-1.33 (views cut from one larger scene, noise σ 1). Upright
/// single-scale descriptors cannot match a quarter turn.
#[test]
fn ransac_matches_across_rotation_and_scale() {
    use imaging::scenes::Scene;
    let dim = (256, 256);
    // (rotation deg, scale, shift px)
    let cases = [
        (45.0, 1.0, 3.0),
        (90.0, 1.0, -5.0),
        (180.0, 1.0, 0.0),
        (0.0, 0.75, 4.0),
        (0.0, 1.33, -2.0),
        (-30.0, 1.2, 10.0),
    ];
    for (k, (scene, seed)) in [(Scene::Buildings, 5), (Scene::Mixed, 7)].into_iter().enumerate() {
        for (i, &(deg, s, shift)) in cases.iter().enumerate() {
            let truth =
                affine_about_centre(dim, deg, s, 0.0, shift, -shift).generalised_to(Model::Similarity);
            let (r, m) = views_of_one_scene(scene, seed, dim, &truth);
            let n = 10 * (k + i) as u64;
            let (r, m) = (add_noise(&r, 1.0, n), add_noise(&m, 1.0, n + 1));
            let reg = register(
                r.view(),
                m.view(),
                &Config::new(Method::Ransac, Model::Similarity),
            )
            .unwrap();
            let e = eps_ms(&reg.transform, &truth, dim);
            assert!(e < 0.06, "{scene:?} rotation {deg} scale {s}: eps_ms {e:.4}");
        }
    }
    let truth = affine_about_centre(dim, 90.0, 1.0, 0.0, 0.0, 0.0).generalised_to(Model::Similarity);
    let (r, m) = views_of_one_scene(Scene::Buildings, 5, dim, &truth);
    let mut cfg = Config::new(Method::Ransac, Model::Similarity);
    (cfg.ransac.oriented, cfg.ransac.levels) = (false, 1);
    let upright = register(r.view(), m.view(), &cfg).map(|reg| eps_ms(&reg.transform, &truth, dim));
    assert!(upright.as_ref().map_or(true, |&e| e > 1.0), "{upright:?}");
}
