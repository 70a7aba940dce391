//! Local-phase registration (Algorithm 1) on synthetic pairs with known transforms.

mod common;

use common::*;
use imaging::geometry::{Model, Transform};
use register::local_phase::{FrequencyMode, Init};
use register::{Config, Error, Method, register};

const DIM: (usize, usize) = (128, 128);

fn cases() -> Vec<(Model, Transform)> {
    vec![
        (Model::Translation, Transform::translation(3.3, -4.6)),
        (
            Model::Similarity,
            affine_about_centre(DIM, 4.0, 1.04, 0.0, 2.5, 1.5).generalised_to(Model::Similarity),
        ),
        (
            Model::Affine,
            affine_about_centre(DIM, -3.0, 0.96, 0.04, -2.0, 3.0),
        ),
        (
            Model::Projective,
            Transform::from_matrix([[1.01, 0.02, 2.0], [-0.015, 0.99, -1.5], [1.2e-4, -8e-5, 1.0]]).unwrap(),
        ),
    ]
}

#[test]
fn recovers_every_model_without_noise() {
    for (k, (model, truth)) in cases().into_iter().enumerate() {
        let (r, m) = pair(DIM, &truth, 40 + k as u64);
        let reg = register(r.view(), m.view(), &Config::new(Method::Phase, model)).unwrap();
        let e = eps_ms(&reg.transform, &truth, DIM);
        assert!(reg.converged && e < 0.01, "{model:?}: eps_ms {e}");
        assert_eq!(reg.transform.model(), model);
        assert!(reg.pixels_used > 1000);
    }
}

#[test]
fn accurate_under_white_noise() {
    let truth = affine_about_centre(DIM, 2.0, 1.02, -0.02, 1.5, -2.5);
    let (r, m) = pair(DIM, &truth, 7);
    let (r, m) = (add_noise(&r, 4.0, 1), add_noise(&m, 4.0, 2));
    let reg = register(r.view(), m.view(), &Config::new(Method::Phase, Model::Affine)).unwrap();
    let e = eps_ms(&reg.transform, &truth, DIM);
    assert!(e < 0.06, "eps_ms {e}");
}

#[test]
fn arbitrary_frequency_pairs_mode() {
    let truth = affine_about_centre(DIM, -2.0, 1.01, 0.02, 2.0, 1.0);
    let (r, m) = pair(DIM, &truth, 8);
    let mut cfg = Config::new(Method::Phase, Model::Affine);
    cfg.phase.mode = FrequencyMode::Arbitrary;
    let reg = register(r.view(), m.view(), &cfg).unwrap();
    let e = eps_ms(&reg.transform, &truth, DIM);
    assert!(e < 0.02, "eps_ms {e}");
}

#[test]
fn smooth_gain_field_leaves_the_estimate_unchanged() {
    let dim = (160, 160);
    let truth = affine_about_centre(dim, 3.0, 0.98, 0.02, -2.0, 2.0);
    let (r, m) = pair(dim, &truth, 9);
    // radial fall-off from a point near a corner down to 25 % at the far corner
    let gain = imaging::illumination::radial_falloff(dim, (30.0, 40.0), 0.25).unwrap();
    let lit = imaging::illumination::apply_gain(m.view(), gain.view()).unwrap();
    let cfg = Config::new(Method::Phase, Model::Affine);
    let plain = register(r.view(), m.view(), &cfg).unwrap();
    let shaded = register(r.view(), lit.view(), &cfg).unwrap();
    let between = eps_ms(&plain.transform, &shaded.transform, dim);
    assert!(between < 0.02, "gain moved the estimate by {between} px");
    assert!(eps_ms(&shaded.transform, &truth, dim) < 0.03);
    // the intensity baseline is not invariant: its estimate moves far more
    let gd = Config::new(Method::Gd, Model::Affine);
    let g0 = register(r.view(), m.view(), &gd).unwrap();
    if let Ok(g1) = register(r.view(), lit.view(), &gd) {
        assert!(eps_ms(&g0.transform, &g1.transform, dim) > between);
    }
}

#[test]
fn large_displacement_converges_through_the_pyramid() {
    let dim = (192, 192);
    // about 10 % of the image size
    let truth = affine_about_centre(dim, 2.0, 1.0, 0.0, 17.0, -12.0);
    let (r, m) = pair(dim, &truth, 11);
    for init in [Init::PhaseCorrelation, Init::FourierMellin] {
        let mut cfg = Config::new(Method::Phase, Model::Affine);
        cfg.phase.init = init;
        let reg = register(r.view(), m.view(), &cfg).unwrap();
        let e = eps_ms(&reg.transform, &truth, dim);
        assert!(e < 0.02, "{init:?}: eps_ms {e}");
    }
}

#[test]
fn periodic_texture_is_refused_as_ambiguous() {
    let img = imaging::image::Image::from_shape_fn(DIM, |(y, x)| {
        128.0 + 60.0 * (0.9 * x as f32 + 0.3 * y as f32).sin() + 40.0 * (0.8 * y as f32).cos()
    });
    let shifted = imaging::warp::warp(
        img.view(),
        &Transform::translation(-2.0, 1.0),
        DIM,
        &imaging::warp::WarpOptions::default(),
    )
    .unwrap()
    .image;
    let r = register(
        img.view(),
        shifted.view(),
        &Config::new(Method::Phase, Model::Translation),
    );
    assert!(matches!(r, Err(Error::AmbiguousTexture { .. })), "{r:?}");
}

/// A view can repeat where the other's window does not: a rotated view of a `mixed`
/// scene that takes in more of its periodic part. The refusal must not depend on
/// which image is called the reference.
#[test]
fn periodic_texture_in_either_image_is_refused() {
    use imaging::scenes::Scene;
    let dim = (256, 256);
    let truth = affine_about_centre(dim, 14.0, 1.03, 0.0, 20.0, -20.0).generalised_to(Model::Similarity);
    let (a, b) = views_of_one_scene(Scene::Mixed, 9, dim, &truth);
    let cfg = Config::new(Method::Phase, Model::Similarity);
    let strength = |img: &imaging::Image| {
        register::periodicity::periodicity(img.view(), &Default::default())
            .unwrap()
            .0
    };
    // the case must have one view below the threshold and one above it
    assert!(strength(&a) < cfg.phase.max_periodicity, "{}", strength(&a));
    assert!(strength(&b) >= cfg.phase.max_periodicity, "{}", strength(&b));
    for (reference, moving, which) in [(&a, &b, "moving"), (&b, &a, "reference")] {
        let r = register(reference.view(), moving.view(), &cfg);
        assert!(
            matches!(r, Err(Error::AmbiguousTexture { which: w, .. }) if w == which),
            "{r:?}"
        );
    }
}

/// Small views (96 x 96) of a sinusoid mixture, turned by 9.6° and 17.2°: the run
/// from the translation correlation fails, and the first retry to converge is a false
/// fit (from the identity, correlating 0.26, 16 px off; from Fourier–Mellin a turn of
/// 180°, correlating 0.95, 75 px off). Every retry is run and the best-correlated
/// (corner features, 0.996 and 0.998) wins.
#[test]
fn a_failed_run_keeps_the_best_correlated_retry() {
    use imaging::scenes::Scene;
    let dim = (96, 96);
    for (seed, deg, tx, ty) in [(7, 9.6, 7.0, -7.0), (8, 17.2, 12.0, -12.0)] {
        let truth = affine_about_centre(dim, deg, 1.0, 0.0, tx, ty).generalised_to(Model::Similarity);
        let (reference, moving) = views_of_one_scene(Scene::Sinusoids, seed, dim, &truth);
        let got = register(
            reference.view(),
            moving.view(),
            &Config::new(Method::Phase, Model::Similarity),
        )
        .unwrap();
        let e = eps_ms(&got.transform, &truth, dim);
        assert!(e < 0.05, "seed {seed}: eps_ms {e:.3} px");
    }
}

/// Pairs on which the iterations, started from the weak translation correlation of a
/// rotated and scaled view, settle on a false fit with a plausible residual (found by
/// a search over procedural scenes). The aligned images do not correlate under such a
/// fit, so the runs from the other initialisations are consulted and win. (The
/// translation correlation finds no peak on these; with the default
/// [`register::local_phase::PhaseConfig::init_fallback`] the first run starts from
/// Fourier–Mellin instead and is right on most of them, so the second opinion is
/// tested without the fallback.)
#[test]
fn false_fits_get_a_second_opinion() {
    use imaging::scenes::Scene;
    let dim = (256, 256);
    let cases = [
        (Scene::Buildings, 5, -12.0, 0.97, -15.0, 18.0),
        (Scene::Text, 9, -12.0, 0.97, -15.0, 18.0),
        (Scene::Buildings, 2, 4.0, 0.85, -30.0, 0.0),
        (Scene::Text, 0, 4.0, 0.85, -30.0, 0.0),
    ];
    let (mut wrong_without, mut right_from_fallback) = (0, 0);
    for (scene, seed, deg, scale, tx, ty) in cases {
        let truth = affine_about_centre(dim, deg, scale, 0.0, tx, ty).generalised_to(Model::Similarity);
        let (reference, moving) = views_of_one_scene(scene, seed, dim, &truth);
        let mut first_only = Config::new(Method::Phase, Model::Similarity);
        first_only.phase.second_opinion_correlation = -1.0;
        if register(reference.view(), moving.view(), &first_only)
            .is_ok_and(|r| eps_ms(&r.transform, &truth, dim) < 0.05)
        {
            right_from_fallback += 1;
        }
        let mut cfg = Config::new(Method::Phase, Model::Similarity);
        cfg.phase.init_fallback = None;
        let got = register(reference.view(), moving.view(), &cfg).unwrap();
        let e = eps_ms(&got.transform, &truth, dim);
        assert!(e < 0.05, "{scene:?} seed {seed}: eps_ms {e:.3} px");
        let mut without = cfg.clone();
        without.phase.second_opinion_correlation = -1.0;
        let e0 = register(reference.view(), moving.view(), &without)
            .map_or(f64::INFINITY, |r| eps_ms(&r.transform, &truth, dim));
        if e0 > 1.0 {
            wrong_without += 1;
        }
    }
    // the cases must still exercise the second opinion for the test to mean anything
    assert!(
        wrong_without >= 3,
        "only {wrong_without} of the cases fail without the second opinion"
    );
    assert!(
        right_from_fallback >= 3,
        "the fallback's first run is right on only {right_from_fallback} of the cases"
    );
}

/// One image of the pair at a quarter of the other's contrast about a grey level
/// other than black (an exposure above a black level, haze): the amplitudes differ
/// fourfold everywhere, which eq 3.5's confidence alone reads as no agreement at any
/// pixel. Either way round, the result is as accurate as at equal contrast.
#[test]
fn a_contrast_change_between_the_images_is_ignored() {
    let truth = affine_about_centre(DIM, 2.0, 1.02, -0.02, 1.5, -2.5);
    let (r, m) = pair(DIM, &truth, 7);
    let (r, m) = (add_noise(&r, 1.0, 1), add_noise(&m, 1.0, 2));
    let low = |img: &imaging::Image| img.mapv(|v| 150.0 + 0.25 * (v - 150.0));
    let cfg = Config::new(Method::Phase, Model::Affine);
    let equal = register(r.view(), m.view(), &cfg).unwrap();
    let e_equal = eps_ms(&equal.transform, &truth, DIM);
    for (name, a, b) in [("moving", r.clone(), low(&m)), ("reference", low(&r), m.clone())] {
        let reg = register(a.view(), b.view(), &cfg).unwrap();
        let e = eps_ms(&reg.transform, &truth, DIM);
        assert!(
            reg.converged && e < 0.03 && e < 3.0 * e_equal.max(0.005),
            "{name} at a quarter of the contrast: eps_ms {e:.4} px (equal contrast {e_equal:.4})"
        );
    }
}

/// Shifts of 35–45 % of the image side (half the area overlapping), which phase
/// correlation finds with a clear peak: they seed the iterations, where a cap of a
/// quarter of the side used to send them back to the identity and fail.
#[test]
fn a_shift_of_four_tenths_of_the_image_is_found() {
    use imaging::scenes::Scene;
    let dim = (256, 256);
    for (scene, truth) in [
        (
            Scene::Buildings,
            affine_about_centre(dim, 1.0, 1.01, 0.0, 90.4, 60.3),
        ),
        (
            Scene::Text,
            affine_about_centre(dim, -1.0, 0.99, 0.0, -0.6, -115.2),
        ),
    ] {
        let (r, m) = views_of_one_scene(scene, 3, dim, &truth);
        let reg = register(r.view(), m.view(), &Config::new(Method::Phase, Model::Affine)).unwrap();
        let e = eps_ms(&reg.transform, &truth, dim);
        assert!(reg.converged && e < 0.02, "{scene:?}: eps_ms {e:.4} px");
    }
}

/// A rotation of 15° with a shift of a third of the image: the translation correlation
/// is too weak to seed the iterations, and the overlap changes the magnitude spectrum
/// enough that Fourier–Mellin misreads the rotation; the feature initialisation, the
/// last retry, starts them within reach.
#[test]
fn a_rotation_with_a_large_shift_is_found_from_features() {
    use imaging::scenes::Scene;
    let dim = (256, 256);
    let truth =
        Transform::translation(80.0, -50.0).compose(&affine_about_centre(dim, 15.0, 1.0, 0.0, 0.0, 0.0));
    let (r, m) = views_of_one_scene(Scene::Text, 1, dim, &truth);
    let reg = register(r.view(), m.view(), &Config::new(Method::Phase, Model::Affine)).unwrap();
    let e = eps_ms(&reg.transform, &truth, dim);
    assert!(reg.converged && e < 0.02, "eps_ms {e:.4} px");
    let mut from_features = Config::new(Method::Phase, Model::Affine);
    from_features.phase.init = Init::Features;
    let reg = register(r.view(), m.view(), &from_features).unwrap();
    assert!(eps_ms(&reg.transform, &truth, dim) < 0.02);
}
