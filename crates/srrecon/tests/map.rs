//! The recommended reconstruction (regularised MAP with automatic weights) and the
//! noise estimator it relies on.

mod common;

use common::{Rng, rmse_inner, scene};
use imaging::Image;
use imaging::forward::ForwardModel;
use imaging::geometry::Transform;
use imaging::resample::Psf;
use imaging::scenes::{Scene, render};
use ndarray::Array2;
use srrecon::baseline::bicubic;
use srrecon::map::{CrossValidation, DataTerm, MapConfig, NoiseLevel, SmoothScenes, Weights, map, map_from};
use srrecon::noise::{NoiseConfig, estimate_noise};
use srrecon::operator::{Operator, OperatorConfig};
use srrecon::robust::RobustConfig;
use srrecon::system::System;
use srrecon::{Error, FrameInputs, ReconstructionConfig, Solver, reconstruct, reconstruct_with};

/// HR border left out of error measures (seen by fewer frames).
const MARGIN: usize = 8;
/// Magnification and PSF of the thesis's data set 1.
const SCALE: f64 = 1.8;
const PSF_SIGMA: f64 = std::f64::consts::SQRT_2;

struct Burst {
    truth: Image,
    frames: Vec<Image>,
    transforms: Vec<Transform>,
}

/// 8 frames of `scene` (HR 144x144) by the forward model: affine motion, Gaussian PSF,
/// noise `sigma`, 8-bit quantisation.
fn burst(scene_kind: Scene, sigma: f64, seed: u64) -> Burst {
    burst_of(render(scene_kind, (144, 144), seed).unwrap(), sigma, seed)
}

/// 8 frames of `hr` as [`burst`] makes them (motion and noise seeded by `seed + 50`).
fn burst_of(hr: Image, sigma: f64, seed: u64) -> Burst {
    let sim = ForwardModel {
        frames: 8,
        scale: SCALE,
        psf: Psf::Gaussian { sigma: PSF_SIGMA },
        noise_sigma: sigma,
        seed: seed + 50,
        ..Default::default()
    }
    .simulate(hr.view())
    .unwrap();
    Burst {
        truth: hr,
        frames: sim.frames,
        transforms: sim.truth.iter().map(|t| t.transform).collect(),
    }
}

fn config(solver: Solver) -> ReconstructionConfig {
    ReconstructionConfig {
        operator: OperatorConfig {
            scale: SCALE,
            psf: Psf::Gaussian { sigma: PSF_SIGMA },
            ..Default::default()
        },
        solver,
        ..Default::default()
    }
}

#[test]
fn noise_estimate_is_within_15_percent() {
    // a smooth textured scene, blurred as by optics, with exact Gaussian noise
    let clean = imaging::blur::gaussian_blur(scene((120, 130)).view(), 1.0).unwrap();
    for (i, &sigma) in [1.0, 3.0, 6.0].iter().enumerate() {
        let frames: Vec<Image> = (0..4)
            .map(|k| common::add_noise(&clean, sigma, 10 * i as u64 + k))
            .collect();
        let refs: Vec<&Image> = frames.iter().collect();
        let e = estimate_noise(&refs, &NoiseConfig::default()).unwrap();
        eprintln!(
            "sigma {sigma}: estimate {:.3} from {} windows",
            e.sigma, e.windows
        );
        assert!((e.sigma / sigma - 1.0).abs() < 0.15, "sigma {sigma}: {e:?}");
    }
    // forward-model frames of two procedural scenes (8-bit: noise + quantisation)
    for scene_kind in [Scene::Foliage, Scene::Texture] {
        for sigma in [3.0, 6.0] {
            let b = burst(scene_kind, sigma, 3);
            let refs: Vec<&Image> = b.frames.iter().collect();
            let e = estimate_noise(&refs, &NoiseConfig::default()).unwrap();
            let truth = (sigma * sigma + 1.0 / 12.0).sqrt();
            eprintln!("{scene_kind:?} sigma {sigma}: estimate {:.3}", e.sigma);
            assert!(
                (e.sigma / truth - 1.0).abs() < 0.15,
                "{scene_kind:?} {sigma}: {e:?}"
            );
        }
    }
}

#[test]
fn recommended_beats_bicubic_and_the_unregularised_l1() {
    // scenes the automatic weights were not calibrated on
    for (scene_kind, seed) in [(Scene::Text, 5), (Scene::Texture, 6)] {
        for sigma in [1.0, 6.0] {
            let b = burst(scene_kind, sigma, seed);
            let bic = bicubic(b.frames[0].view(), SCALE).unwrap();
            let rec = reconstruct(&b.frames, &b.transforms, 0, &config(Solver::recommended())).unwrap();
            let l1 = reconstruct(&b.frames, &b.transforms, 0, &config(Solver::default())).unwrap();
            let (e_bic, e_map, e_l1) = (
                rmse_inner(&bic, &b.truth, MARGIN),
                rmse_inner(&rec.image, &b.truth, MARGIN),
                rmse_inner(&l1.image, &b.truth, MARGIN),
            );
            let m = rec.solve.map.unwrap();
            eprintln!(
                "{scene_kind:?} sigma {sigma}: bicubic {e_bic:.3}  L1 {e_l1:.3}  MAP {e_map:.3} ({:.3}) in {} iterations, sigma^ {:.2} lambda {:.4} mu {:.5}",
                e_map / e_bic,
                rec.solve.iterations,
                m.noise_sigma,
                m.btv_weight,
                m.tikhonov_weight
            );
            assert!(rec.solve.converged, "{scene_kind:?} {sigma}: did not converge");
            assert!(
                e_map < 0.8 * e_bic,
                "{scene_kind:?} {sigma}: MAP {e_map} vs bicubic {e_bic}"
            );
            // at high noise the unregularised L1 amplifies the noise
            if sigma > 3.0 {
                assert!(
                    e_map < 0.9 * e_l1,
                    "{scene_kind:?} {sigma}: MAP {e_map} vs L1 {e_l1}"
                );
            }
        }
    }
}

#[test]
fn scenes_without_edges_get_the_gaussian_smoothness_prior() {
    // fractal texture: near-Gaussian differences, where BTV alone left the result
    // near bicubic; a scene of strokes: heavy tails, left alone
    for (scene_kind, seed) in [(Scene::Texture, 6), (Scene::Text, 5)] {
        let b = burst(scene_kind, 1.0, seed);
        let bic = rmse_inner(&bicubic(b.frames[0].view(), SCALE).unwrap(), &b.truth, MARGIN);
        let run = |smooth_scenes| {
            let solver = Solver::Map(MapConfig {
                smooth_scenes,
                ..Default::default()
            });
            let r = reconstruct(&b.frames, &b.transforms, 0, &config(solver)).unwrap();
            (rmse_inner(&r.image, &b.truth, MARGIN), r.solve.map.unwrap())
        };
        let (plain, plain_report) = run(None);
        let (adaptive, report) = run(Some(SmoothScenes::default()));
        eprintln!(
            "{scene_kind:?}: bicubic {bic:.3}  without {plain:.3}  with {adaptive:.3} (share {:.3}, mu {:.5} vs {:.5})",
            report.gaussian_share, report.tikhonov_weight, plain_report.tikhonov_weight
        );
        assert_eq!(plain_report.gaussian_share, 0.0);
        if scene_kind == Scene::Texture {
            assert!(report.gaussian_share > 0.3, "{report:?}");
            assert!(report.tikhonov_weight > 10.0 * plain_report.tikhonov_weight);
            assert!(adaptive < 0.9 * plain, "{adaptive} vs {plain}");
        } else {
            assert_eq!(report.gaussian_share, 0.0, "{report:?}");
            assert_eq!(adaptive, plain);
        }
    }
    // rough Gaussian texture (white at the HR scale): near-Gaussian differences, but
    // detail at every scale, so the smoothness term is not raised
    let mut rng = Rng::new(4);
    let rough = Array2::from_shape_fn((144, 144), |_| (128.0 + 30.0 * rng.gauss()) as f32);
    let b = burst_of(rough, 1.0, 10);
    let r = reconstruct(&b.frames, &b.transforms, 0, &config(Solver::recommended())).unwrap();
    let m = r.solve.map.unwrap();
    // the differences' kurtosis alone would raise it: only the correlation stops it
    let kurtosis_only = Solver::Map(MapConfig {
        smooth_scenes: Some(SmoothScenes {
            correlation: (-0.99, -0.98),
            ..Default::default()
        }),
        ..Default::default()
    });
    let k = reconstruct(&b.frames, &b.transforms, 0, &config(kurtosis_only)).unwrap();
    let mk = k.solve.map.unwrap();
    eprintln!(
        "rough texture: share {:.3} (kurtosis alone {:.3})",
        m.gaussian_share, mk.gaussian_share
    );
    assert_eq!(m.gaussian_share, 0.0, "{m:?}");
    assert!(mk.gaussian_share > 0.5, "{mk:?}");
}

/// A burst simulated by the operator itself (no model error) from a smooth scene.
fn exact_burst(sigma: f64) -> (Image, Vec<Image>, Vec<Transform>, Operator) {
    let lr = (40, 44);
    let cfg = OperatorConfig {
        scale: 2.0,
        ..Default::default()
    };
    let t = common::motions(6, lr, 4);
    let op = Operator::new(lr, &[lr; 6], &t, None, &cfg).unwrap();
    let hr = imaging::blur::gaussian_blur(scene(op.hr_dim()).view(), 1.5).unwrap();
    let mut rng = Rng::new(9);
    let frames: Vec<Image> = op
        .forward(hr.view())
        .unwrap()
        .into_iter()
        .map(|f| f.mapv(|v| v + (sigma * rng.gauss()) as f32))
        .collect();
    (hr, frames, t, op)
}

#[test]
fn the_solver_descends_monotonically_and_reports_its_parameters() {
    let (_, frames, _, op) = exact_burst(3.0);
    let w: Vec<Array2<f32>> = (0..6).map(|k| op.support(k).unwrap()).collect();
    let sys = System::new(&op, &frames, &w).unwrap();
    let x0 = bicubic(frames[0].view(), 2.0).unwrap();
    for precondition in [true, false] {
        for data in [DataTerm::Quadratic, DataTerm::default()] {
            let cfg = MapConfig {
                precondition,
                data,
                iterations: 25,
                ..Default::default()
            };
            let (_, rep) = map(&sys, x0.view(), &cfg).unwrap();
            // the majorise-minimise step never increases the objective
            assert!(
                rep.objective.windows(2).all(|p| p[1] <= p[0] * (1.0 + 1e-6)),
                "{precondition} {data:?}: {:?}",
                rep.objective
            );
            let m = rep.map.unwrap();
            assert!((m.noise_sigma / 3.0 - 1.0).abs() < 0.2, "{m:?}");
            assert!(m.btv_weight > 0.0 && m.tikhonov_weight > 0.0 && m.edge_epsilon > 0.0);
            assert_eq!(m.huber_delta.is_some(), matches!(data, DataTerm::Huber { .. }));
        }
    }
    // a known noise level is used as given; fixed weights as given
    let cfg = MapConfig {
        noise: NoiseLevel::Known(2.5),
        weights: Weights::Fixed {
            btv: 0.05,
            tikhonov: 0.0,
        },
        iterations: 3,
        ..Default::default()
    };
    let m = map(&sys, x0.view(), &cfg).unwrap().1.map.unwrap();
    assert_eq!((m.noise_sigma, m.btv_weight, m.tikhonov_weight), (2.5, 0.05, 0.0));
}

#[test]
fn a_warm_start_solves_the_same_problem_and_ends_sooner() {
    let (hr, frames, t, op) = exact_burst(3.0);
    let w: Vec<Array2<f32>> = (0..6).map(|k| op.support(k).unwrap()).collect();
    let sys = System::new(&op, &frames, &w).unwrap();
    let x0 = bicubic(frames[0].view(), 2.0).unwrap();
    let cfg = MapConfig::default();
    let (cold, cold_rep) = map(&sys, x0.view(), &cfg).unwrap();
    assert!(cold_rep.converged && cold_rep.iterations > 3, "{cold_rep:?}");
    // starting at the pilot is the cold start, step for step
    let (same, same_rep) = map_from(&sys, x0.view(), Some(x0.view()), &cfg).unwrap();
    assert_eq!(same_rep.objective, cold_rep.objective);
    assert_eq!(same, cold);
    // from the solution of a slightly different burst (every frame moved by 0.1 LR px,
    // as a refinement would), the same objective with the same weights, reached sooner
    let moved: Vec<Transform> = t
        .iter()
        .map(|h| Transform::translation(0.1, -0.1).compose(h))
        .collect();
    // exact_burst's frames and operator
    let (lr, op_cfg) = (
        frames[0].dim(),
        OperatorConfig {
            scale: 2.0,
            ..Default::default()
        },
    );
    let op2 = Operator::new(lr, &[lr; 6], &moved, None, &op_cfg).unwrap();
    let sys2 = System::new(&op2, &frames, &w).unwrap();
    let (near, _) = map(&sys2, x0.view(), &cfg).unwrap();
    let (warm, warm_rep) = map_from(&sys, x0.view(), Some(near.view()), &cfg).unwrap();
    assert!(
        warm_rep.converged && warm_rep.iterations < cold_rep.iterations,
        "{warm_rep:?}"
    );
    let (m_cold, m_warm) = (cold_rep.map.unwrap(), warm_rep.map.unwrap());
    assert_eq!(
        (m_warm.btv_weight, m_warm.tikhonov_weight),
        (m_cold.btv_weight, m_cold.tikhonov_weight)
    );
    let (final_cold, final_warm) = (
        *cold_rep.objective.last().unwrap(),
        *warm_rep.objective.last().unwrap(),
    );
    assert!(final_warm < final_cold * 1.01, "{final_warm} vs {final_cold}");
    let (e_cold, e_warm) = (rmse_inner(&cold, &hr, MARGIN), rmse_inner(&warm, &hr, MARGIN));
    assert!(e_warm < 1.02 * e_cold, "{e_warm} vs {e_cold}");
    // a start off the HR grid or with non-finite pixels is refused
    let small = Array2::<f32>::zeros((5, 5));
    assert!(matches!(
        map_from(&sys, x0.view(), Some(small.view()), &cfg),
        Err(Error::SizeMismatch { .. })
    ));
    let mut nan = x0.clone();
    nan[[2, 3]] = f32::NAN;
    assert!(matches!(
        map_from(&sys, x0.view(), Some(nan.view()), &cfg),
        Err(Error::NonFinite { .. })
    ));
    // and so by reconstruct_with, whatever the solver
    for solver in [Solver::recommended(), Solver::default()] {
        let rc = ReconstructionConfig {
            operator: op_cfg,
            solver,
            ..Default::default()
        };
        for start in [small.view(), nan.view()] {
            let inputs = FrameInputs {
                start: Some(start),
                ..Default::default()
            };
            assert!(reconstruct_with(&frames, &t, 0, &inputs, &rc).is_err());
        }
    }
}

#[test]
fn automatic_weights_grow_with_the_noise() {
    let weights = |sigma: f64| {
        let (_, frames, t, _) = exact_burst(sigma);
        let cfg = ReconstructionConfig {
            operator: OperatorConfig {
                scale: 2.0,
                ..Default::default()
            },
            solver: Solver::recommended(),
            ..Default::default()
        };
        reconstruct(&frames, &t, 0, &cfg).unwrap().solve.map.unwrap()
    };
    let (lo, hi) = (weights(1.0), weights(6.0));
    // lambda ~ sigma^2 / b with b the pilot's scale, which grows a little with noise
    let r = hi.btv_weight / lo.btv_weight;
    assert!(r > 15.0 && r < 40.0, "{lo:?} {hi:?}");
    // noise-free data still get a positive, tiny weight (the quantisation floor)
    let zero = weights(0.0);
    assert!(zero.noise_sigma >= MapConfig::default().min_sigma && zero.btv_weight < lo.btv_weight);
}

#[test]
fn known_blur_fields_remove_the_model_error_of_a_single_psf() {
    // frames blurred by a smoothly varying Gaussian (sigma 0.8..2 HR px) on the
    // reference grid; a single mid PSF leaves a model error that the field removes
    let lr = (36, 40);
    let scale = 2.0;
    let t = common::motions(6, lr, 12);
    let cfg = OperatorConfig {
        scale,
        psf: Psf::None,
        ..Default::default()
    };
    let mut truth_op = Operator::new(lr, &[lr; 6], &t, None, &cfg).unwrap();
    let hr_dim = truth_op.hr_dim();
    let field = Array2::from_shape_fn(hr_dim, |(y, x)| {
        0.5 + 2.0 * (x + y) as f32 / (hr_dim.0 + hr_dim.1) as f32
    });
    for k in 0..6 {
        truth_op.set_blur_field(k, Some(field.view())).unwrap();
    }
    let hr = scene(hr_dim);
    let frames = truth_op.forward(hr.view()).unwrap();
    let single = ReconstructionConfig {
        operator: OperatorConfig {
            scale,
            psf: Psf::Gaussian { sigma: 1.5 },
            ..Default::default()
        },
        // the BTV prior alone: the smooth-scene share (this scene of sinusoids has
        // near-Gaussian differences) smooths both alike and hides part of the gap
        solver: Solver::Map(MapConfig {
            smooth_scenes: None,
            ..Default::default()
        }),
        ..Default::default()
    };
    let with_field = ReconstructionConfig {
        operator: cfg,
        ..single
    };
    let fields = vec![Some(field.clone()); 6];
    let inputs = FrameInputs {
        blur_sigma: Some(&fields),
        ..Default::default()
    };
    let a = reconstruct(&frames, &t, 0, &single).unwrap();
    let b = reconstruct_with(&frames, &t, 0, &inputs, &with_field).unwrap();
    let (ea, eb) = (rmse_inner(&a.image, &hr, 6), rmse_inner(&b.image, &hr, 6));
    eprintln!("single PSF {ea:.3}, known blur field {eb:.3}");
    assert!(eb < 0.85 * ea, "{eb} vs {ea}");
    // a field per frame is required, of the HR grid's size
    let short = vec![Some(field.clone()); 5];
    let bad = FrameInputs {
        blur_sigma: Some(&short),
        ..Default::default()
    };
    assert!(matches!(
        reconstruct_with(&frames, &t, 0, &bad, &with_field),
        Err(Error::SizeMismatch { .. })
    ));
    let small = vec![Some(Array2::from_elem((5, 5), 1.0f32)); 6];
    let bad = FrameInputs {
        blur_sigma: Some(&small),
        ..Default::default()
    };
    assert!(matches!(
        reconstruct_with(&frames, &t, 0, &bad, &with_field),
        Err(Error::SizeMismatch { .. })
    ));
}

#[test]
fn bad_parameters_and_input_return_typed_errors() {
    let (_, frames, t, op) = exact_burst(2.0);
    let w: Vec<Array2<f32>> = (0..6).map(|k| op.support(k).unwrap()).collect();
    let sys = System::new(&op, &frames, &w).unwrap();
    let x0 = bicubic(frames[0].view(), 2.0).unwrap();
    let bad = [
        MapConfig {
            iterations: 0,
            ..Default::default()
        },
        MapConfig {
            smooth_scenes: Some(SmoothScenes {
                kurtosis: 0.0,
                ..Default::default()
            }),
            ..Default::default()
        },
        MapConfig {
            smooth_scenes: Some(SmoothScenes {
                smoothness: f64::NAN,
                ..Default::default()
            }),
            ..Default::default()
        },
        MapConfig {
            smooth_scenes: Some(SmoothScenes {
                correlation: (0.6, 0.4),
                ..Default::default()
            }),
            ..Default::default()
        },
        MapConfig {
            edge: 0.0,
            ..Default::default()
        },
        MapConfig {
            decay: 1.5,
            ..Default::default()
        },
        MapConfig {
            window: 0,
            ..Default::default()
        },
        MapConfig {
            min_sigma: f64::NAN,
            ..Default::default()
        },
        MapConfig {
            noise: NoiseLevel::Known(-1.0),
            ..Default::default()
        },
        MapConfig {
            data: DataTerm::Huber { k: 0.0 },
            ..Default::default()
        },
        MapConfig {
            weights: Weights::Auto {
                btv: 0.0,
                smoothness: 0.01,
            },
            ..Default::default()
        },
        MapConfig {
            weights: Weights::Fixed {
                btv: 0.1,
                tikhonov: f64::INFINITY,
            },
            ..Default::default()
        },
        // cross-validation needs automatic weights and a sensible search
        MapConfig {
            weights: Weights::Fixed {
                btv: 0.1,
                tikhonov: 0.0,
            },
            cross_validation: Some(CrossValidation::default()),
            ..Default::default()
        },
        MapConfig {
            cross_validation: Some(CrossValidation {
                folds: 1,
                ..Default::default()
            }),
            ..Default::default()
        },
        MapConfig {
            cross_validation: Some(CrossValidation {
                max_trials: 2,
                ..Default::default()
            }),
            ..Default::default()
        },
        MapConfig {
            cross_validation: Some(CrossValidation {
                step: 1.0,
                ..Default::default()
            }),
            ..Default::default()
        },
        MapConfig {
            cross_validation: Some(CrossValidation {
                range: (0.5, 0.1),
                ..Default::default()
            }),
            ..Default::default()
        },
        MapConfig {
            // the start c_btv = 0.2 lies outside the range
            cross_validation: Some(CrossValidation {
                range: (1.0, 10.0),
                ..Default::default()
            }),
            ..Default::default()
        },
    ];
    for cfg in bad {
        assert!(
            matches!(map(&sys, x0.view(), &cfg), Err(Error::InvalidParameter { .. })),
            "{cfg:?}"
        );
    }
    let small = Image::zeros((10, 10));
    assert!(matches!(
        map(&sys, small.view(), &MapConfig::default()),
        Err(Error::SizeMismatch { .. })
    ));
    // all-zero data weights: nothing to reconstruct from
    let zero: Vec<Array2<f32>> = w.iter().map(|w| w.mapv(|_| 0.0)).collect();
    let sys0 = System::new(&op, &frames, &zero).unwrap();
    assert!(map(&sys0, x0.view(), &MapConfig::default()).is_err());
    // through reconstruct: the usual input errors
    let cfg = ReconstructionConfig {
        operator: OperatorConfig {
            scale: 2.0,
            ..Default::default()
        },
        solver: Solver::recommended(),
        ..Default::default()
    };
    assert!(matches!(reconstruct(&[], &[], 0, &cfg), Err(Error::NoFrames)));
    let mut nan = frames.clone();
    nan[1][[2, 3]] = f32::NAN;
    assert!(matches!(
        reconstruct(&nan, &t, 0, &cfg),
        Err(Error::NonFinite { index: 1, .. })
    ));
    // the thesis's solver stays the default
    assert_eq!(Solver::default(), Solver::Robust(RobustConfig::default()));
}

#[test]
fn cross_validation_corrects_a_badly_chosen_constant() {
    // a scene the constants were not calibrated on; start the search a decade too
    // low and a decade too high: the held-out frames pull c_btv back towards the
    // range where the reconstruction is good
    let b = burst(Scene::Text, 3.0, 9);
    let bic = bicubic(b.frames[0].view(), SCALE).unwrap();
    let e_bic = rmse_inner(&bic, &b.truth, MARGIN);
    let with = |btv: f64, cv: Option<CrossValidation>| {
        let solver = Solver::Map(MapConfig {
            weights: Weights::Auto {
                btv,
                smoothness: srrecon::map::AUTO_SMOOTHNESS,
            },
            cross_validation: cv,
            ..Default::default()
        });
        let rec = reconstruct(&b.frames, &b.transforms, 0, &config(solver)).unwrap();
        let m = rec.solve.map.unwrap();
        (rmse_inner(&rec.image, &b.truth, MARGIN) / e_bic, m)
    };
    for start in [0.02, 2.0] {
        let (fixed, _) = with(start, None);
        let (crossed, m) = with(start, Some(CrossValidation::default()));
        let report = m.cross_validation.unwrap();
        eprintln!(
            "start {start}: fixed {fixed:.4}, cross-validated {crossed:.4} at c_btv {:.3} ({} trials)",
            m.btv_constant, report.trials
        );
        assert_eq!(report.folds, 4);
        assert!((3..=6).contains(&report.trials), "{report:?}");
        assert!(report.score.is_finite() && report.score > 0.0);
        // the chosen constant moved at least one octave towards the good range
        if start < srrecon::map::AUTO_BTV {
            assert!(m.btv_constant > 2.0 * start, "{}", m.btv_constant);
        } else {
            assert!(m.btv_constant < 0.5 * start, "{}", m.btv_constant);
        }
        assert!(
            crossed < 0.95 * fixed,
            "start {start}: cross-validated {crossed} vs fixed {fixed}"
        );
    }
}

#[test]
fn cross_validation_needs_two_frames_with_data() {
    // one frame: nothing to hold out, the given constant is used unchanged
    let b = burst(Scene::Mixed, 2.0, 4);
    let one = &b.frames[..1];
    let t = &b.transforms[..1];
    let plain = reconstruct(one, t, 0, &config(Solver::recommended())).unwrap();
    let crossed = reconstruct(
        one,
        t,
        0,
        &config(Solver::Map(MapConfig {
            cross_validation: Some(CrossValidation::default()),
            ..Default::default()
        })),
    )
    .unwrap();
    let m = crossed.solve.map.unwrap();
    assert!(m.cross_validation.is_none());
    assert_eq!(m.btv_constant, srrecon::map::AUTO_BTV);
    assert_eq!(plain.image, crossed.image);
}

#[test]
fn cross_validation_on_a_window_chooses_like_the_whole_burst() {
    // a 72 x 72 HR window of a 144 x 144 burst, started a decade too low
    let b = burst(Scene::Text, 3.0, 9);
    let bic = bicubic(b.frames[0].view(), SCALE).unwrap();
    let e_bic = rmse_inner(&bic, &b.truth, MARGIN);
    let run = |max_pixels: Option<usize>| {
        let solver = Solver::Map(MapConfig {
            weights: Weights::Auto {
                btv: 0.02,
                smoothness: srrecon::map::AUTO_SMOOTHNESS,
            },
            cross_validation: Some(CrossValidation {
                max_pixels,
                ..Default::default()
            }),
            ..Default::default()
        });
        let rec = reconstruct(&b.frames, &b.transforms, 0, &config(solver)).unwrap();
        let m = rec.solve.map.unwrap();
        (rmse_inner(&rec.image, &b.truth, MARGIN) / e_bic, m)
    };
    let (whole, mw) = run(None);
    let (windowed, mv) = run(Some(72 * 72));
    eprintln!(
        "whole burst {whole:.4} at c_btv {:.3}, window {windowed:.4} at c_btv {:.3}",
        mw.btv_constant, mv.btv_constant
    );
    assert!(mv.cross_validation.is_some_and(|r| r.folds == 4 && r.trials >= 3));
    let ratio = mv.btv_constant / mw.btv_constant;
    assert!((0.5..=2.0).contains(&ratio), "{ratio}");
    assert!(windowed < 1.03 * whole, "{windowed} vs {whole}");
}

/// Frames decoded from JPEG: with the files' quantisation table the noise estimate
/// is at least the frames' real error against the scene and at most twice it (the
/// noise before compression is bounded from above, [`surviving_noise_sigma`]; the
/// high-pass estimate sees a fraction of it), and the reconstruction, regularised for
/// that level, is closer to the truth than with the high-pass level; so it is with the
/// steps found in the pixels alone (the default), as for JPEG frames stored as PNG.
/// Measured (estimate / error): Foliage 1.72 and 1.20, Buildings 1.79 and 1.44 at
/// qualities 60 and 85; `eps_re` 13.87 / 12.22 and 15.54 / 12.43 against 17.74 /
/// 13.49 and 23.20 / 15.38 with the high-pass level.
///
/// [`surviving_noise_sigma`]: srrecon::compression::surviving_noise_sigma
#[test]
fn jpeg_frames_are_regularised_for_their_compression_error() {
    for (scene_kind, seed) in [(Scene::Foliage, 21), (Scene::Buildings, 22)] {
        let hr = render(scene_kind, (160, 160), seed).unwrap();
        for quality in [60u8, 85] {
            let model = ForwardModel {
                frames: 8,
                scale: 2.0,
                psf: Psf::Gaussian { sigma: 1.0 },
                noise_sigma: 1.5,
                jpeg_quality: Some(quality),
                seed,
                ..Default::default()
            };
            let sim = model.simulate(hr.view()).unwrap();
            // the same motion without noise or compression: the frames' error
            let clean = ForwardModel {
                noise_sigma: 0.0,
                jpeg_quality: None,
                quantize: false,
                ..model
            }
            .simulate(hr.view())
            .unwrap();
            let (mut sq, mut n) = (0.0, 0usize);
            for (f, c) in sim.frames.iter().zip(&clean.frames) {
                sq += imaging::metrics::rmse(f.view(), c.view()).unwrap().powi(2) * f.len() as f64;
                n += f.len();
            }
            let error = (sq / n as f64).sqrt();
            let bytes = imaging::io::encode_grey_jpeg(sim.frames[0].view(), quality).unwrap();
            let table = imaging::jpeg::luma_quantization(&bytes).unwrap();
            let refs: Vec<&Image> = sim.frames.iter().collect();
            let with = NoiseConfig {
                jpeg: Some(table),
                ..Default::default()
            };
            let est = estimate_noise(&refs, &with).unwrap();
            eprintln!(
                "{scene_kind:?} q{quality}: frame error {error:.2}, estimate {:.2}, high-pass {:.2}",
                est.sigma, est.high_pass_sigma
            );
            assert!((0.9..2.0).contains(&(est.sigma / error)), "{est:?} vs {error}");
            assert!(est.high_pass_sigma < 0.75 * error, "{est:?} vs {error}");

            let transforms: Vec<Transform> = sim.truth.iter().map(|t| t.transform).collect();
            let solve = |noise| {
                let cfg = ReconstructionConfig {
                    operator: OperatorConfig {
                        scale: 2.0,
                        psf: Psf::Gaussian { sigma: 1.0 },
                        ..Default::default()
                    },
                    solver: Solver::Map(MapConfig {
                        noise: NoiseLevel::Estimate(noise),
                        ..Default::default()
                    }),
                    ..Default::default()
                };
                let rec = reconstruct(&sim.frames, &transforms, 0, &cfg).unwrap();
                rmse_inner(&rec.image, &hr, MARGIN)
            };
            // with the table, with the steps found in the pixels (the default), and with
            // the high-pass level alone
            let aware = solve(with);
            let detected = solve(NoiseConfig::default());
            let plain = solve(NoiseConfig {
                detect_jpeg: None,
                ..Default::default()
            });
            let bic = rmse_inner(&bicubic(sim.frames[0].view(), 2.0).unwrap(), &hr, MARGIN);
            eprintln!(
                "  eps_re: table {aware:.3}, detected {detected:.3}, high-pass {plain:.3}, bicubic {bic:.3}"
            );
            for e in [aware, detected] {
                assert!(e < 0.97 * plain && e < bic, "{e} vs {plain}, bicubic {bic}");
            }
        }
    }
}
