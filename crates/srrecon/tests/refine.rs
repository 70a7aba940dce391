//! Registration refined against the reconstruction (`srrecon::refine`): motion
//! recovered from a perturbed start, aliased bursts registered closer to the truth
//! inside the pipeline, blurred bursts left alone, bad input refused.

use imaging::Image;
use imaging::forward::{ForwardModel, TransformRanges};
use imaging::geometry::{Model, Transform};
use imaging::metrics::{mean_shift_error, rmse};
use imaging::scenes::{Scene, render};
use srrecon::operator::OperatorConfig;
use srrecon::psf::Psf;
use srrecon::refine::{RefineConfig, refine_transforms};
use srrecon::{Pipeline, PipelineConfig, ReconstructionConfig, Solver};

/// A sharp (point-sampled, strongly aliased) burst at x2 of `scene`, from `imaging`'s
/// forward model (not srrecon's operator): HR truth, frames, true transforms.
fn aliased_burst(scene: Scene, frames: usize, seed: u64) -> (Image, Vec<Image>, Vec<Transform>) {
    let hr = render(scene, (160, 160), seed).unwrap();
    let model = ForwardModel {
        frames,
        scale: 2.0,
        psf: Psf::None,
        noise_sigma: 1.0,
        transforms: TransformRanges {
            model: Model::Affine,
            max_rotation_deg: 1.0,
            ..Default::default()
        },
        seed,
        ..Default::default()
    };
    let sim = model.simulate(hr.view()).unwrap();
    let t = sim.truth.iter().map(|t| t.transform).collect();
    (hr, sim.frames, t)
}

fn mean_error(est: &[Transform], truth: &[Transform], dim: (usize, usize)) -> f64 {
    let errs: Vec<f64> = est
        .iter()
        .zip(truth)
        .skip(1)
        .map(|(e, t)| mean_shift_error(e, t, dim.1, dim.0).unwrap())
        .collect();
    errs.iter().sum::<f64>() / errs.len() as f64
}

#[test]
fn refinement_against_the_truth_recovers_the_motion() {
    let (hr, frames, truth) = aliased_burst(Scene::Mixed, 5, 3);
    let dim = frames[0].dim();
    // 0.2 LR px of shift and a 0.3 % scale error on every frame but the reference
    let nudge = Transform::affine(1.003, 0.0, 0.0, 0.997, 0.2, -0.15).about_point(40.0, 40.0);
    let start: Vec<Transform> = truth
        .iter()
        .enumerate()
        .map(|(k, t)| if k == 0 { *t } else { nudge.compose(t) })
        .collect();
    let on: Vec<bool> = (0..frames.len()).map(|k| k != 0).collect();
    let op = OperatorConfig {
        scale: 2.0,
        psf: Psf::None,
        ..Default::default()
    };
    let refined =
        refine_transforms(&frames, &start, 0, &on, hr.view(), &op, &RefineConfig::default()).unwrap();
    let est: Vec<Transform> = refined.iter().map(|r| r.transform).collect();
    let before = mean_error(&start, &truth, dim);
    let after = mean_error(&est, &truth, dim);
    assert!(before > 0.2, "{before}");
    assert!(after < 0.02, "mean shift error {before:.4} -> {after:.4} LR px");
    assert!(
        refined
            .iter()
            .skip(1)
            .all(|r| r.accepted && r.residual.1 < r.residual.0)
    );
    assert!(!refined[0].accepted && refined[0].transform == start[0]);
}

/// Mean registration error (LR px), eps_re and frames whose refinement was accepted
/// of the pipeline on `frames`: phase registration with `refine`, or the true
/// transforms with `known`.
fn pipeline_errors(
    hr: &Image,
    frames: &[Image],
    truth: &[Transform],
    refine: Option<RefineConfig>,
    known: bool,
) -> (f64, f64, usize) {
    let mut reconstruction = ReconstructionConfig::recommended();
    reconstruction.operator.scale = 2.0;
    reconstruction.operator.psf = Psf::Gaussian { sigma: 0.3 };
    reconstruction.solver = Solver::recommended();
    let cfg = PipelineConfig {
        reconstruction,
        refine_registration: refine,
        ..Default::default()
    };
    let pipeline = Pipeline::new(cfg);
    let out = if known {
        pipeline.run_with_transforms(frames, truth)
    } else {
        pipeline.run(frames)
    }
    .unwrap();
    let est: Vec<Transform> = out.frames.iter().map(|f| f.transform).collect();
    let accepted = out
        .frames
        .iter()
        .filter(|f| f.refinement.is_some_and(|r| r.accepted))
        .count();
    let m = 8;
    let (h, w) = hr.dim();
    let inner = |x: &Image| x.slice(ndarray::s![m..h - m, m..w - m]).to_owned();
    let eps = rmse(inner(&out.image).view(), inner(hr).view()).unwrap();
    (mean_error(&est, truth, frames[0].dim()), eps, accepted)
}

#[test]
fn refinement_registers_an_aliased_burst_closer_to_the_truth() {
    let (hr, frames, truth) = aliased_burst(Scene::Buildings, 6, 12);
    let (reg_plain, eps_plain, _) = pipeline_errors(&hr, &frames, &truth, None, false);
    let (reg_refined, eps_refined, accepted) =
        pipeline_errors(&hr, &frames, &truth, Some(RefineConfig::default()), false);
    let (_, eps_true, _) = pipeline_errors(&hr, &frames, &truth, None, true);
    assert!(accepted >= 4, "{accepted} of 5 frames refined");
    assert!(
        reg_refined < 0.9 * reg_plain,
        "registration error {reg_plain:.4} -> {reg_refined:.4} LR px"
    );
    // at least half of what the registration error costs is recovered
    assert!(
        eps_plain - eps_refined > 0.5 * (eps_plain - eps_true),
        "eps_re {eps_plain:.3} -> {eps_refined:.3}, with the true transforms {eps_true:.3}"
    );
}

#[test]
fn blurred_bursts_are_not_refined() {
    let cfg = RefineConfig::default();
    // 1.5 HR px at x2 is 0.75 LR px: little aliasing to bias the registration
    assert!(!cfg.applies_to(&Psf::Gaussian { sigma: 1.5 }, 2.0).unwrap());
    assert!(cfg.applies_to(&Psf::Gaussian { sigma: 0.4 }, 2.0).unwrap());
    assert!(cfg.applies_to(&Psf::None, 3.0).unwrap());
    let (_, frames, _) = aliased_burst(Scene::Mixed, 4, 5);
    let mut reconstruction = ReconstructionConfig::recommended();
    reconstruction.operator.scale = 2.0;
    reconstruction.operator.psf = Psf::Gaussian { sigma: 1.5 };
    let out = Pipeline::new(PipelineConfig {
        reconstruction,
        refine_registration: Some(cfg),
        ..Default::default()
    })
    .run(&frames)
    .unwrap();
    assert!(out.frames.iter().all(|f| f.refinement.is_none()));
}

#[test]
fn refinement_input_errors() {
    let (hr, frames, truth) = aliased_burst(Scene::Mixed, 3, 7);
    let op = OperatorConfig {
        scale: 2.0,
        psf: Psf::None,
        ..Default::default()
    };
    let on = [false, true, true];
    let cfg = RefineConfig::default();
    assert!(refine_transforms(&[], &[], 0, &[], hr.view(), &op, &cfg).is_err());
    assert!(refine_transforms(&frames, &truth[..2], 0, &on, hr.view(), &op, &cfg).is_err());
    assert!(refine_transforms(&frames, &truth, 0, &on[..2], hr.view(), &op, &cfg).is_err());
    assert!(refine_transforms(&frames, &truth, 3, &on, hr.view(), &op, &cfg).is_err());
    let small = hr.slice(ndarray::s![..100, ..]).to_owned();
    assert!(refine_transforms(&frames, &truth, 0, &on, small.view(), &op, &cfg).is_err());
    let mut bad = hr.clone();
    bad[[3, 4]] = f32::NAN;
    assert!(refine_transforms(&frames, &truth, 0, &on, bad.view(), &op, &cfg).is_err());
    for bad_cfg in [
        RefineConfig { rounds: 0, ..cfg },
        RefineConfig { iterations: 0, ..cfg },
        RefineConfig {
            tolerance: 0.0,
            ..cfg
        },
        RefineConfig {
            huber: f64::NAN,
            ..cfg
        },
        RefineConfig {
            max_motion: -1.0,
            ..cfg
        },
        RefineConfig {
            max_psf_sigma: f64::NAN,
            ..cfg
        },
    ] {
        assert!(refine_transforms(&frames, &truth, 0, &on, hr.view(), &op, &bad_cfg).is_err());
    }
}

#[test]
fn a_moving_object_does_not_spoil_the_refinement() {
    let (hr, mut frames, truth) = aliased_burst(Scene::Buildings, 6, 12);
    // a bright 16 x 16 LR-pixel block at a different place in frames 2 and 4
    for (k, (y0, x0)) in [(2, (10, 50)), (4, (52, 14))] {
        frames[k]
            .slice_mut(ndarray::s![y0..y0 + 16, x0..x0 + 16])
            .fill(250.0);
    }
    let (reg_plain, eps_plain, _) = pipeline_errors(&hr, &frames, &truth, None, false);
    let (reg_refined, eps_refined, accepted) =
        pipeline_errors(&hr, &frames, &truth, Some(RefineConfig::default()), false);
    assert!(accepted >= 4, "{accepted} of 5 frames refined");
    assert!(
        reg_refined < 0.9 * reg_plain && eps_refined < 0.98 * eps_plain,
        "registration error {reg_plain:.4} -> {reg_refined:.4} LR px, eps_re {eps_plain:.3} -> {eps_refined:.3}"
    );
}

#[test]
fn any_frame_can_be_the_reference_and_frames_may_differ_in_size() {
    let (_, mut frames, _) = aliased_burst(Scene::Buildings, 5, 12);
    // frame 0, not the reference, is the smaller one
    frames[0] = frames[0].slice(ndarray::s![2..70, 4..]).to_owned();
    let mut reconstruction = ReconstructionConfig::recommended();
    reconstruction.operator.scale = 2.0;
    reconstruction.operator.psf = Psf::Gaussian { sigma: 0.3 };
    let out = Pipeline::new(PipelineConfig {
        reference: 1,
        reconstruction,
        refine_registration: Some(RefineConfig::default()),
        ..Default::default()
    })
    .run(&frames)
    .unwrap();
    assert_eq!(out.image.dim(), (160, 160));
    assert!(out.frames[1].refinement.is_none());
    assert!(
        out.frames
            .iter()
            .filter(|f| f.refinement.is_some_and(|r| r.accepted))
            .count()
            >= 3
    );
}
