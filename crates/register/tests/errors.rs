//! Bad inputs and parameters give typed errors, never panics.

mod common;

use imaging::geometry::Model;
use imaging::image::Image;
use register::{Config, Error, Method, register};

fn cfgs() -> Vec<Config> {
    Method::ALL
        .iter()
        .map(|&m| {
            let model = if m == Method::PhaseCorr {
                Model::Translation
            } else {
                Model::Similarity
            };
            Config::new(m, model)
        })
        .collect()
}

#[test]
fn size_mismatch_where_the_same_size_is_needed() {
    let a = common::texture((64, 64), 1);
    let b = common::texture((64, 80), 1);
    let r = register::validate_pair(a.view(), b.view(), register::MIN_SIDE, "test");
    assert!(matches!(r, Err(Error::SizeMismatch { .. })), "{r:?}");
    assert!(register::validate_images(a.view(), b.view(), register::MIN_SIDE, "test").is_ok());
}

#[test]
fn a_moving_image_too_small_is_refused_even_beside_a_large_reference() {
    let a = common::texture((64, 64), 1);
    let b = common::texture((64, 8), 1);
    for cfg in cfgs() {
        for (r, m) in [(&a, &b), (&b, &a)] {
            let res = register(r.view(), m.view(), &cfg);
            assert!(
                matches!(res, Err(Error::TooSmall { .. })),
                "{:?}: {res:?}",
                cfg.method
            );
        }
    }
}

#[test]
fn constant_images() {
    let a = Image::from_elem((64, 64), 100.0);
    let b = common::texture((64, 64), 2);
    for cfg in cfgs() {
        let r = register(a.view(), b.view(), &cfg);
        assert!(
            matches!(r, Err(Error::TooLittleTexture { .. })),
            "{:?}: {r:?}",
            cfg.method
        );
        let r = register(b.view(), a.view(), &cfg);
        assert!(
            matches!(r, Err(Error::TooLittleTexture { .. })),
            "{:?}: {r:?}",
            cfg.method
        );
    }
}

#[test]
fn non_finite_pixels() {
    let a = common::texture((64, 64), 3);
    let mut b = a.clone();
    b[[10, 20]] = f32::NAN;
    let mut c = a.clone();
    c[[5, 5]] = f32::INFINITY;
    for cfg in cfgs() {
        assert!(matches!(
            register(a.view(), b.view(), &cfg),
            Err(Error::Imaging(_))
        ));
        assert!(matches!(
            register(c.view(), a.view(), &cfg),
            Err(Error::Imaging(_))
        ));
    }
}

#[test]
fn tiny_and_empty_images() {
    let a = common::texture((8, 8), 4);
    for cfg in cfgs() {
        assert!(matches!(
            register(a.view(), a.view(), &cfg),
            Err(Error::TooSmall { .. })
        ));
    }
    let e = Image::zeros((0, 0));
    assert!(matches!(
        register(e.view(), e.view(), &Config::default()),
        Err(Error::Imaging(_))
    ));
    // big enough for the baselines, too small for the Gabor filters of the phase method
    let s = common::texture((20, 20), 5);
    assert!(matches!(
        register(s.view(), s.view(), &Config::default()),
        Err(Error::TooSmall { .. })
    ));
}

#[test]
fn unsupported_models_and_bad_parameters() {
    let a = common::texture((64, 64), 6);
    let r = register(a.view(), a.view(), &Config::new(Method::Fmt, Model::Affine));
    assert!(matches!(r, Err(Error::UnsupportedModel { .. })));
    let r = register(
        a.view(),
        a.view(),
        &Config::new(Method::PhaseCorr, Model::Similarity),
    );
    assert!(matches!(r, Err(Error::UnsupportedModel { .. })));
    let mut cfg = Config::default();
    cfg.phase.stages = vec![vec![4.0]];
    assert!(matches!(
        register(a.view(), a.view(), &cfg),
        Err(Error::InvalidParameter { .. })
    ));
    let mut cfg = Config::default();
    cfg.phase.init_upsample = 0;
    assert!(matches!(
        register(a.view(), a.view(), &cfg),
        Err(Error::InvalidParameter { .. })
    ));
    let mut cfg = Config::new(Method::Gd, Model::Affine);
    cfg.gd.tolerance = -1.0;
    assert!(matches!(
        register(a.view(), a.view(), &cfg),
        Err(Error::InvalidParameter { .. })
    ));
    let bad_ransac: [fn(&mut register::ransac::RansacConfig); 4] = [
        |r| r.ratio = 2.0,
        |r| r.levels = 0,
        |r| r.level_ratio = 1.0,
        |r| {
            r.refine = Some(register::ransac::PointRefinement {
                radius: 1,
                ..Default::default()
            })
        },
    ];
    for spoil in bad_ransac {
        let mut cfg = Config::new(Method::Ransac, Model::Affine);
        spoil(&mut cfg.ransac);
        assert!(matches!(
            register(a.view(), a.view(), &cfg),
            Err(Error::InvalidParameter { .. })
        ));
    }
}

#[test]
fn method_names_round_trip() {
    for m in Method::ALL {
        assert_eq!(m.name().parse::<Method>().unwrap(), m);
    }
    assert!("sift".parse::<Method>().is_err());
}

#[test]
fn unrelated_images_do_not_give_a_converged_answer() {
    // two independent textures: whatever the method returns must not be a silent
    // "converged" transform presented as a registration
    let a = common::texture((128, 128), 7);
    let b = common::texture((128, 128), 8);
    let r = register(a.view(), b.view(), &Config::default());
    if let Ok(reg) = r {
        panic!("unrelated images registered: {:?}", reg.transform.matrix());
    }
}
