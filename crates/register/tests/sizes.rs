//! Pairs of different sizes (a crop against the whole view, a wider moving view):
//! every method registers them in each image's own pixel coordinates.

mod common;

use common::{affine_about_centre, eps_ms, views_of_sizes};
use imaging::geometry::{Model, Transform};
use imaging::scenes::Scene;
use register::{Config, Method, register};

/// Reference and moving sizes (rows, cols): a smaller moving view, a larger one, and
/// one wider but shorter than the reference.
const SIZES: [((usize, usize), (usize, usize)); 3] = [
    ((128, 160), (96, 112)),
    ((112, 128), (144, 176)),
    ((144, 112), (104, 160)),
];

fn check(method: Method, model: Model, truth: &Transform, tolerance: f64) {
    for (k, &(dim, moving_dim)) in SIZES.iter().enumerate() {
        let (r, m) = views_of_sizes(Scene::Mixed, 5 + k as u64, dim, moving_dim, truth);
        let est = register(r.view(), m.view(), &Config::new(method, model))
            .unwrap_or_else(|e| panic!("{method:?} {dim:?} vs {moving_dim:?}: {e}"));
        let e = eps_ms(&est.transform, truth, dim);
        assert!(
            e < tolerance,
            "{method:?} {dim:?} vs {moving_dim:?}: eps_ms {e:.4} px"
        );
    }
}

#[test]
fn local_phase_registers_views_of_different_sizes() {
    let truth = affine_about_centre((128, 160), 6.0, 1.05, 0.01, -7.3, 4.6);
    check(Method::Phase, Model::Affine, &truth, 0.03);
}

#[test]
fn the_other_methods_register_views_of_different_sizes() {
    // GD has the small capture range of the thesis's baseline: a small motion
    let small = affine_about_centre((128, 160), 1.0, 1.01, 0.0, 1.4, -0.8);
    check(Method::Gd, Model::Affine, &small, 0.02);
    let motion = affine_about_centre((128, 160), 6.0, 1.05, 0.0, -7.3, 4.6);
    check(Method::Ransac, Model::Similarity, &motion, 0.2);
    check(Method::Fmt, Model::Similarity, &motion, 0.3);
    check(
        Method::PhaseCorr,
        Model::Translation,
        &Transform::translation(-9.3, 5.7),
        0.05,
    );
}
