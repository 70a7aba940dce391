//! Reconstruction from frames with known transforms: exact recovery, solver
//! convergence, robustness to an outlier frame, illumination, bad input.

mod common;

use common::{add_noise_to_burst, motions, rmse_inner, scene};
use imaging::Image;
use imaging::geometry::Transform;
use ndarray::Array2;
use srrecon::baseline::bicubic;
use srrecon::least_squares::{LeastSquaresConfig, LeastSquaresMethod, least_squares};
use srrecon::operator::{Operator, OperatorConfig};
use srrecon::psf::Psf;
use srrecon::robust::RobustConfig;
use srrecon::system::System;
use srrecon::{Error, ReconstructionConfig, Solver, reconstruct};

/// Border (HR pixels) left out of error measures: the border of the HR grid is seen
/// by fewer frames.
const MARGIN: usize = 6;
/// CG iterations for the noise-free recovery (the PSF makes the system ill-conditioned,
/// so attenuated frequencies converge slowly).
const ITERS: usize = 150;

struct Burst {
    hr: Image,
    frames: Vec<Image>,
    transforms: Vec<Transform>,
    cfg: OperatorConfig,
}

fn burst(lr: (usize, usize), scale: f64, n: usize, psf: Psf, seed: u64) -> Burst {
    let cfg = OperatorConfig {
        scale,
        psf,
        ..Default::default()
    };
    let transforms = motions(n, lr, seed);
    let op = Operator::new(lr, &vec![lr; n], &transforms, None, &cfg).unwrap();
    let hr = scene(op.hr_dim());
    let frames = op.forward(hr.view()).unwrap();
    Burst {
        hr,
        frames,
        transforms,
        cfg,
    }
}

fn ls(iterations: usize) -> Solver {
    Solver::LeastSquares(LeastSquaresConfig {
        iterations,
        tolerance: 1e-6,
        ..Default::default()
    })
}

#[test]
fn exact_recovery_from_noise_free_frames_at_integer_and_non_integer_factors() {
    for &scale in &[2.0, 1.8, 2.2] {
        let b = burst((48, 56), scale, 8, Psf::Gaussian { sigma: 1.0 }, 5);
        let cfg = ReconstructionConfig {
            operator: b.cfg,
            solver: ls(ITERS),
            ..Default::default()
        };
        let rec = reconstruct(&b.frames, &b.transforms, 0, &cfg).unwrap();
        let bic = bicubic(b.frames[0].view(), scale).unwrap();
        let (e_sr, e_bic) = (
            rmse_inner(&rec.image, &b.hr, MARGIN),
            rmse_inner(&bic, &b.hr, MARGIN),
        );
        eprintln!(
            "scale {scale}: SR {e_sr:.3}  bicubic {e_bic:.3}  iters {}",
            rec.solve.iterations
        );
        assert!(e_sr < 0.2 * e_bic, "scale {scale}: SR {e_sr} vs bicubic {e_bic}");
        assert!(rec.frames.iter().all(|f| !f.dropped && f.residual_rms < 1.0));
    }
}

#[test]
fn conjugate_gradients_beat_steepest_descent() {
    let b = burst((40, 40), 2.0, 6, Psf::Gaussian { sigma: 1.0 }, 9);
    let op = Operator::new((40, 40), &[(40, 40); 6], &b.transforms, None, &b.cfg).unwrap();
    let w: Vec<Array2<f32>> = (0..6).map(|k| op.support(k).unwrap()).collect();
    let sys = System::new(&op, &b.frames, &w).unwrap();
    let x0 = bicubic(b.frames[0].view(), 2.0).unwrap();
    let run = |method, iterations| {
        let c = LeastSquaresConfig {
            method,
            iterations,
            tolerance: 0.0,
            tikhonov: 0.0,
        };
        least_squares(&sys, x0.view(), &c).unwrap().1
    };
    let sd = run(LeastSquaresMethod::SteepestDescent, 30);
    let cg = run(LeastSquaresMethod::ConjugateGradient, 30);
    // both descend monotonically (exact line search on a quadratic)
    for r in [&sd, &cg] {
        assert!(r.objective.windows(2).all(|p| p[1] <= p[0] * (1.0 + 1e-6)));
    }
    let sd_final = sd.objective[30];
    let cg_reach = cg.objective.iter().position(|&v| v <= sd_final).unwrap();
    eprintln!(
        "SD 30 iterations: {sd_final:.3e}; CG reaches it after {cg_reach}; CG 30: {:.3e}",
        cg.objective[30]
    );
    assert!(
        cg_reach * 2 <= 30,
        "CG needed {cg_reach} iterations to match SD's 30"
    );
    assert!(cg.objective[30] < 0.5 * sd_final);
}

#[test]
fn one_outlier_frame_is_dropped_and_does_not_spoil_the_result() {
    let lr = (48, 48);
    let b = burst(lr, 1.8, 8, Psf::Gaussian { sigma: 2f64.sqrt() }, 21);
    let noisy: Vec<Image> = add_noise_to_burst(&b.frames, 2.0, 100);
    let mut bad = noisy.clone();
    // frame 5 shows a different scene (a mis-registered or foreign frame)
    bad[5] = bad[5].slice(ndarray::s![..;-1, ..]).to_owned();
    for solver in [Solver::Robust(RobustConfig::default()), ls(12)] {
        let cfg = ReconstructionConfig {
            operator: b.cfg,
            solver,
            ..Default::default()
        };
        let clean = reconstruct(&noisy, &b.transforms, 0, &cfg).unwrap();
        let with_outlier = reconstruct(&bad, &b.transforms, 0, &cfg).unwrap();
        let (e_clean, e_bad) = (
            rmse_inner(&clean.image, &b.hr, MARGIN),
            rmse_inner(&with_outlier.image, &b.hr, MARGIN),
        );
        eprintln!(
            "{solver:?}\n clean {e_clean:.3}  with outlier {e_bad:.3}  {:?}",
            with_outlier.frames[5]
        );
        assert!(with_outlier.frames[5].dropped, "{:?}", with_outlier.frames[5]);
        assert!(with_outlier.frames.iter().filter(|f| f.dropped).count() == 1);
        assert!(e_bad < 1.15 * e_clean, "clean {e_clean} vs outlier {e_bad}");
    }
}

#[test]
fn illumination_compensation_removes_per_frame_gains() {
    let lr = (48, 48);
    let b = burst(lr, 1.8, 6, Psf::Gaussian { sigma: 1.0 }, 33);
    let lit: Vec<Image> = b
        .frames
        .iter()
        .enumerate()
        .map(|(k, f)| {
            if k == 0 {
                return f.clone();
            }
            let (cx, cy) = (8.0 * k as f32, 48.0 - 7.0 * k as f32);
            Array2::from_shape_fn(lr, |(y, x)| {
                let d2 = (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2);
                f[[y, x]] * (1.0 - 0.35 * d2 / (2.0 * 48.0 * 48.0))
            })
        })
        .collect();
    let base = ReconstructionConfig {
        operator: b.cfg,
        solver: ls(30),
        ..Default::default()
    };
    let plain = reconstruct(&lit, &b.transforms, 0, &base).unwrap();
    let comp_cfg = ReconstructionConfig {
        illumination: Some(Default::default()),
        ..base
    };
    let comp = reconstruct(&lit, &b.transforms, 0, &comp_cfg).unwrap();
    let reference = reconstruct(&b.frames, &b.transforms, 0, &base).unwrap();
    let (e_plain, e_comp, e_ref) = (
        rmse_inner(&plain.image, &b.hr, MARGIN),
        rmse_inner(&comp.image, &b.hr, MARGIN),
        rmse_inner(&reference.image, &b.hr, MARGIN),
    );
    eprintln!("uncompensated {e_plain:.3}  compensated {e_comp:.3}  unlit {e_ref:.3}");
    assert!(e_comp < 0.5 * e_plain);
    assert!(e_comp < e_ref + 1.0);
    assert!(
        comp.frames[1]
            .gain_range
            .is_some_and(|(lo, hi)| lo < 0.95 && hi <= 1.05)
    );
}

/// Frames at a third of the others' contrast about a grey level other than black (an
/// exposure above a black level, haze): `a y + (1 - a) p` is a gain with an offset,
/// which a gain field alone cannot describe. With the offset fitted, such a frame
/// is used, not dropped, and a reference at that contrast gives the burst's
/// reconstruction in its own photometry.
#[test]
fn frames_of_another_contrast_enter_with_an_offset() {
    let lr = (48, 48);
    let b = burst(lr, 1.8, 6, Psf::Gaussian { sigma: 1.0 }, 35);
    let frames = add_noise_to_burst(&b.frames, 1.0, 36);
    let (a, p) = (1.0f32 / 3.0, 180.0f32);
    let low = |f: &Image| f.mapv(|v| p + a * (v - p));
    let cfg = ReconstructionConfig {
        operator: b.cfg,
        ..ReconstructionConfig::recommended()
    };
    let equal = reconstruct(&frames, &b.transforms, 0, &cfg).unwrap();
    let e_equal = rmse_inner(&equal.image, &b.hr, MARGIN);
    // frame 3 at a third of the contrast
    let mut one_low = frames.clone();
    one_low[3] = low(&one_low[3]);
    let out = reconstruct(&one_low, &b.transforms, 0, &cfg).unwrap();
    let e_one = rmse_inner(&out.image, &b.hr, MARGIN);
    let f3 = &out.frames[3];
    assert!(!f3.dropped && f3.weight > 0.99, "{f3:?}");
    let want = p * (1.0 - a);
    assert!(
        f3.offset.is_some_and(|o| (o - want).abs() < 3.0),
        "offset {:?}, want {want}",
        f3.offset
    );
    assert!(
        e_one < e_equal * 1.1,
        "one frame at a third: {e_one:.3} against {e_equal:.3}"
    );
    // the gain field alone cannot describe it: the frame is dropped or down-weighted
    let gain_only = ReconstructionConfig {
        illumination: Some(srrecon::illumination::IlluminationConfig {
            offset: false,
            ..Default::default()
        }),
        ..cfg
    };
    let out = reconstruct(&one_low, &b.transforms, 0, &gain_only).unwrap();
    assert!(out.frames[3].weight < 0.5, "{:?}", out.frames[3]);
    // the reference at a third: the result is the truth in the reference's photometry
    let mut ref_low = frames.clone();
    ref_low[0] = low(&ref_low[0]);
    let out = reconstruct(&ref_low, &b.transforms, 0, &cfg).unwrap();
    let back = out.image.mapv(|v| p + (v - p) / a);
    let e_ref = rmse_inner(&back, &b.hr, MARGIN);
    eprintln!("equal contrast {e_equal:.3}, one frame at a third {e_one:.3}, the reference {e_ref:.3}");
    assert!(out.frames.iter().all(|f| !f.dropped), "{:?}", out.frames);
    // the reference's own noise is three times larger relative to its contrast
    assert!(
        e_ref < e_equal * 1.3,
        "reference at a third: {e_ref:.3} against {e_equal:.3}"
    );
}

#[test]
fn a_frame_whose_gain_cannot_be_fitted_keeps_unit_gain() {
    let lr = (48, 48);
    let b = burst(lr, 1.8, 5, Psf::Gaussian { sigma: 1.0 }, 34);
    let frames = b.frames.clone();
    // frame 2 overlaps the reference by a corner of a few pixels: fewer than the
    // gain polynomial's 15 coefficients
    let mut transforms = b.transforms.clone();
    transforms[2] = imaging::geometry::Transform::translation(45.5, 45.5);
    let cfg = ReconstructionConfig {
        operator: b.cfg,
        illumination: Some(Default::default()),
        ..ReconstructionConfig::recommended()
    };
    let out = reconstruct(&frames, &transforms, 0, &cfg).unwrap();
    assert!(out.frames[2].gain_range.is_none(), "{:?}", out.frames[2]);
    assert!(
        out.frames
            .iter()
            .enumerate()
            .all(|(k, f)| k == 0 || k == 2 || f.gain_range.is_some())
    );
    // a bad setting is still an error, not a silent unit gain
    let bad = ReconstructionConfig {
        illumination: Some(srrecon::illumination::IlluminationConfig {
            min_gain: 2.0,
            ..Default::default()
        }),
        ..cfg
    };
    assert!(matches!(
        reconstruct(&frames, &transforms, 0, &bad),
        Err(Error::InvalidParameter { name: "min_gain", .. })
    ));
}

#[test]
fn bad_input_returns_typed_errors() {
    let b = burst((24, 24), 2.0, 3, Psf::None, 1);
    let cfg = ReconstructionConfig {
        operator: b.cfg,
        solver: ls(2),
        ..Default::default()
    };
    assert!(matches!(reconstruct(&[], &[], 0, &cfg), Err(Error::NoFrames)));
    assert!(matches!(
        reconstruct(&b.frames, &b.transforms[..2], 0, &cfg),
        Err(Error::SizeMismatch { .. })
    ));
    for scale in [1.0, 0.7, 0.0, -1.0, f64::INFINITY] {
        let c = ReconstructionConfig {
            operator: OperatorConfig { scale, ..b.cfg },
            ..cfg
        };
        assert!(
            matches!(
                reconstruct(&b.frames, &b.transforms, 0, &c),
                Err(Error::InvalidScale(_))
            ),
            "{scale}"
        );
    }
    let mut nan = b.frames.clone();
    nan[2][[3, 4]] = f32::NAN;
    assert!(matches!(
        reconstruct(&nan, &b.transforms, 0, &cfg),
        Err(Error::NonFinite {
            index: 2,
            x: 4,
            y: 3,
            ..
        })
    ));
    let mut inf = b.frames.clone();
    inf[1][[0, 0]] = f32::INFINITY;
    assert!(matches!(
        reconstruct(&inf, &b.transforms, 0, &cfg),
        Err(Error::NonFinite { index: 1, .. })
    ));
    let mut empty = b.frames.clone();
    empty[1] = Image::zeros((0, 5));
    assert!(matches!(
        reconstruct(&empty, &b.transforms, 0, &cfg),
        Err(Error::Empty { .. })
    ));
    assert!(matches!(
        reconstruct(&b.frames, &b.transforms, 3, &cfg),
        Err(Error::InvalidParameter { .. })
    ));
    let singular = vec![
        Transform::identity(),
        Transform::identity(),
        Transform::affine(0.0, 0.0, 0.0, 0.0, 1.0, 1.0),
    ];
    assert!(reconstruct(&b.frames, &singular, 0, &cfg).is_err());
    let bad_solver = ReconstructionConfig {
        solver: Solver::Robust(RobustConfig {
            iterations: 0,
            ..Default::default()
        }),
        ..cfg
    };
    assert!(matches!(
        reconstruct(&b.frames, &b.transforms, 0, &bad_solver),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(
        bicubic(Image::zeros((0, 0)).view(), 2.0),
        Err(Error::Empty { .. })
    ));
}

#[test]
fn robust_btv_descends_and_conjugate_gradients_go_further() {
    use srrecon::regularize::BtvConfig;
    use srrecon::robust::{RobustMethod, robust};
    let b = burst((40, 40), 1.8, 6, Psf::Gaussian { sigma: 1.0 }, 13);
    let noisy: Vec<Image> = add_noise_to_burst(&b.frames, 4.0, 50);
    let op = Operator::new((40, 40), &[(40, 40); 6], &b.transforms, None, &b.cfg).unwrap();
    let w: Vec<Array2<f32>> = (0..6).map(|k| op.support(k).unwrap()).collect();
    let sys = System::new(&op, &noisy, &w).unwrap();
    let x0 = bicubic(noisy[0].view(), 1.8).unwrap();
    let run = |method| {
        let c = RobustConfig {
            method,
            iterations: 15,
            tolerance: 0.0,
            btv: Some(BtvConfig {
                weight: 0.05,
                ..Default::default()
            }),
            ..Default::default()
        };
        robust(&sys, x0.view(), &c).unwrap()
    };
    let (x_sd, sd) = run(RobustMethod::SteepestDescent);
    let (x_cg, cg) = run(RobustMethod::ConjugateGradient);
    for r in [&sd, &cg] {
        assert!(
            r.objective.windows(2).all(|p| p[1] <= p[0] * (1.0 + 1e-5)),
            "{:?}",
            r.objective
        );
    }
    assert!(cg.objective.last() < sd.objective.last());
    // both improve on the bicubic start against the truth
    let e0 = rmse_inner(&x0, &b.hr, MARGIN);
    let (e_sd, e_cg) = (rmse_inner(&x_sd, &b.hr, MARGIN), rmse_inner(&x_cg, &b.hr, MARGIN));
    eprintln!(
        "bicubic {e0:.3}  SD {e_sd:.3}  NCG {e_cg:.3}  objectives {:?} {:?}",
        sd.objective.last(),
        cg.objective.last()
    );
    assert!(e_sd < e0 && e_cg < e0);
}

/// Pastes a bright block (a moving object) of `side` LR pixels at `(y0, x0)`.
fn paste_object(frame: &mut Image, (y0, x0): (usize, usize), side: usize) {
    for y in y0..y0 + side {
        for x in x0..x0 + side {
            frame[[y, x]] = 235.0;
        }
    }
}

#[test]
fn moving_objects_are_masked_pixel_by_pixel() {
    let lr = (64, 64);
    let b = burst(lr, 2.0, 6, Psf::Gaussian { sigma: 1.0 }, 41);
    let frames: Vec<Image> = add_noise_to_burst(&b.frames, 2.0, 70);
    // an object moving slowly through every frame but the reference, so that
    // several frames are wrong at the same place, and no frame is an outlier as a whole
    let mut moving = frames.clone();
    for (k, f) in moving.iter_mut().enumerate().skip(1) {
        paste_object(f, (16 + 3 * k, 18 + 2 * k), 16);
    }
    let masks = ReconstructionConfig {
        operator: b.cfg,
        ..ReconstructionConfig::recommended()
    };
    let mut whole = masks;
    whole.weighting.pixel_outlier_above = None;
    let clean = reconstruct(&frames, &b.transforms, 0, &masks).unwrap();
    let with_masks = reconstruct(&moving, &b.transforms, 0, &masks).unwrap();
    let whole_frames = reconstruct(&moving, &b.transforms, 0, &whole).unwrap();
    let e = |r: &srrecon::Reconstruction| rmse_inner(&r.image, &b.hr, MARGIN);
    let (e_clean, e_masks, e_whole) = (e(&clean), e(&with_masks), e(&whole_frames));
    eprintln!(
        "clean {e_clean:.3}  masks {e_masks:.3}  whole frames only {e_whole:.3}; masked {:?}",
        with_masks
            .frames
            .iter()
            .map(|f| f.outlier_fraction)
            .collect::<Vec<_>>()
    );
    // where the objects pass, fewer frames carry data: some loss is expected
    // (measured 3.90 clean, 4.34 with masks, 22.6 whole frames only)
    assert!(e_masks < 1.3 * e_clean, "masks {e_masks} vs clean {e_clean}");
    assert!(
        e_masks < 0.5 * e_whole,
        "masks {e_masks} vs whole frames {e_whole}"
    );
    // each object covers 256 / 4096 = 6.3 % of its frame; the mask extends a few
    // pixels around it, and nothing is masked on the clean burst
    for f in &with_masks.frames[1..] {
        assert!(
            !f.dropped && f.outlier_fraction > 0.05 && f.outlier_fraction < 0.22,
            "{f:?}"
        );
    }
    assert!(clean.frames.iter().all(|f| f.outlier_fraction < 0.005));
}
