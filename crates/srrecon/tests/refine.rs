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
use srrecon::refine::{RefineConfig, prediction_misfit, refine_transforms};
use srrecon::{Pipeline, PipelineConfig, ReconstructionConfig};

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
    let reconstruction = at_x2(0.3);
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
    let reconstruction = at_x2(1.5);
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
        RefineConfig {
            comparison_budget: 0.0,
            ..cfg
        },
        RefineConfig {
            comparison_budget: f64::NAN,
            ..cfg
        },
        RefineConfig {
            max_residual_ratio: 0.9,
            ..cfg
        },
        RefineConfig {
            max_residual_ratio: f64::NAN,
            ..cfg
        },
    ] {
        assert!(refine_transforms(&frames, &truth, 0, &on, hr.view(), &op, &bad_cfg).is_err());
    }
    // the misfit shares the checks, and is lower for the true motion than for a wrong one
    let misfit =
        |t: &[Transform], x: ndarray::ArrayView2<'_, f32>| prediction_misfit(&frames, t, 0, &on, x, &op, 2);
    assert!(prediction_misfit(&[], &[], 0, &[], hr.view(), &op, 2).is_err());
    assert!(misfit(&truth[..2], hr.view()).is_err());
    assert!(misfit(&truth, small.view()).is_err());
    assert!(misfit(&truth, bad.view()).is_err());
    let off: Vec<Transform> = truth
        .iter()
        .map(|t| Transform::translation(0.3, 0.0).compose(t))
        .collect();
    let (right, wrong) = (
        misfit(&truth, hr.view()).unwrap(),
        misfit(&off, hr.view()).unwrap(),
    );
    assert!(
        right[0].is_nan() && wrong[0].is_nan(),
        "the reference is not measured"
    );
    assert!(
        right[1] < 0.7 * wrong[1] && right[2] < 0.7 * wrong[2],
        "{right:?} vs {wrong:?}"
    );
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
    let reconstruction = at_x2(0.3);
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

/// Answers each frame of a known burst with a fixed transform (found by the frame's
/// pixel buffer), and offers fixed translations as its translation-only variant and
/// fixed similarities as its similarity variant.
struct Scripted {
    frames: Vec<(usize, Transform)>,
    translations: Option<Vec<(usize, Transform)>>,
    similarities: Option<Vec<(usize, Transform)>>,
    /// The residual every registration reports.
    residual: f64,
    /// The residual the translation-only registrations report.
    translation_residual: f64,
}

impl Scripted {
    fn new(frames: &[Image], given: &[Transform], translations: Option<&[Transform]>) -> Self {
        let keyed = |t: &[Transform]| {
            frames
                .iter()
                .map(|f| f.as_ptr() as usize)
                .zip(t.iter().copied())
                .collect()
        };
        Scripted {
            frames: keyed(given),
            translations: translations.map(keyed),
            similarities: None,
            residual: 1.0,
            translation_residual: 1.0,
        }
    }

    /// Offers `similarities` (one per frame, as `given`) as the similarity variant.
    fn with_similarities(mut self, similarities: &[Transform]) -> Self {
        self.similarities = Some(
            self.frames
                .iter()
                .map(|f| f.0)
                .zip(similarities.iter().copied())
                .collect(),
        );
        self
    }
}

impl srrecon::Registrar for Scripted {
    fn register(
        &self,
        _: ndarray::ArrayView2<'_, f32>,
        moving: ndarray::ArrayView2<'_, f32>,
    ) -> Result<register::Registration, String> {
        let key = moving.as_ptr() as usize;
        let (_, transform) = self
            .frames
            .iter()
            .find(|(k, _)| *k == key)
            .ok_or("unknown frame")?;
        Ok(register::Registration {
            transform: *transform,
            iterations: 1,
            converged: true,
            residual: self.residual,
            pixels_used: moving.len(),
        })
    }

    fn restricted(&self, model: Model) -> Option<Box<dyn srrecon::Registrar>> {
        let (set, residual) = match model {
            Model::Translation => (self.translations.as_ref(), self.translation_residual),
            Model::Similarity => (self.similarities.as_ref(), self.residual),
            _ => (None, self.residual),
        };
        set.map(|t| {
            Box::new(Scripted {
                frames: t.clone(),
                translations: None,
                similarities: None,
                residual,
                translation_residual: residual,
            }) as Box<dyn srrecon::Registrar>
        })
    }
}

/// The recommended reconstruction at x2 with a Gaussian PSF of `sigma` HR px.
fn at_x2(sigma: f64) -> ReconstructionConfig {
    let mut reconstruction = ReconstructionConfig::recommended();
    reconstruction.operator.scale = 2.0;
    reconstruction.operator.psf = Psf::Gaussian { sigma };
    reconstruction
}

/// A sharp burst at x2 moved by translations only, or by rotations of up to
/// `rotation_deg` as well.
fn moved_burst(rotation_deg: f64, seed: u64) -> (Vec<Image>, Vec<Transform>) {
    let ranges = TransformRanges {
        model: if rotation_deg > 0.0 {
            Model::Similarity
        } else {
            Model::Translation
        },
        max_rotation_deg: rotation_deg,
        scale: (1.0, 1.0),
        ..Default::default()
    };
    burst_under(ranges, seed)
}

/// A sharp burst at x2 (6 frames of 80 x 80, noise σ 1) under motion drawn from
/// `ranges`.
fn burst_under(ranges: TransformRanges, seed: u64) -> (Vec<Image>, Vec<Transform>) {
    let hr = render(Scene::Buildings, (160, 160), seed).unwrap();
    let model = ForwardModel {
        frames: 6,
        scale: 2.0,
        psf: Psf::None,
        noise_sigma: 1.0,
        transforms: ranges,
        seed,
        ..Default::default()
    };
    let sim = model.simulate(hr.view()).unwrap();
    (sim.frames, sim.truth.iter().map(|t| t.transform).collect())
}

/// The comparison the pipeline made between `given` and `translations` on `frames`.
fn compare(frames: &[Image], given: &[Transform], translations: &[Transform]) -> srrecon::MotionComparison {
    compare_with(
        frames,
        &Scripted::new(frames, given, Some(translations)),
        RefineConfig::default(),
    )
}

/// The first comparison the pipeline made (with translations) on `frames`
/// registered by `registrar`, with the refinement's parameters given.
fn compare_with(
    frames: &[Image],
    registrar: &dyn srrecon::Registrar,
    refine: RefineConfig,
) -> srrecon::MotionComparison {
    comparisons(frames, registrar, refine)
        .first()
        .copied()
        .expect("an aliased burst with a richer model is compared")
}

/// The output of the pipeline on `frames` registered by `registrar`, at x2 with a
/// PSF sharp enough to alias (so the models are compared).
fn run_aliased(
    frames: &[Image],
    registrar: &dyn srrecon::Registrar,
    refine: RefineConfig,
) -> srrecon::PipelineOutput {
    let pipeline = Pipeline::new(PipelineConfig {
        reconstruction: at_x2(0.3),
        refine_registration: Some(refine),
        ..Default::default()
    });
    pipeline.run_with_registrar(frames, registrar).unwrap()
}

/// Every comparison the pipeline made, in order.
fn comparisons(
    frames: &[Image],
    registrar: &dyn srrecon::Registrar,
    refine: RefineConfig,
) -> Vec<srrecon::MotionComparison> {
    run_aliased(frames, registrar, refine).motion_comparisons
}

/// Translation-only versions of `truth` (each frame's shift at the frame centre).
fn shifts_at_centre(truth: &[Transform], dim: (usize, usize)) -> Vec<Transform> {
    let (cx, cy) = ((dim.1 as f64 - 1.0) / 2.0, (dim.0 as f64 - 1.0) / 2.0);
    truth
        .iter()
        .map(|t| {
            let (x, y) = t.apply(cx, cy).unwrap();
            Transform::translation(x - cx, y - cy)
        })
        .collect()
}

/// What aliasing does to an affine registration of a sharp burst: `truth` as affine
/// transforms with a fitted stretch (1.5 %, about 0.6 LR px at the edges of 80 x 80
/// frames) that is not there, on every frame but the reference.
fn falsely_stretched(truth: &[Transform]) -> Vec<Transform> {
    let stretch = Transform::affine(1.015, 0.0, 0.0, 1.0, 0.0, 0.0).about_point(40.0, 40.0);
    truth
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let t = if k == 0 { *t } else { stretch.compose(t) };
            t.generalised_to(Model::Affine)
        })
        .collect()
}

#[test]
fn a_biased_richer_model_gives_way_to_translations() {
    let (frames, truth) = moved_burst(0.0, 21);
    let dim = frames[0].dim();
    let biased = falsely_stretched(&truth);
    let c = compare(&frames, &biased, &shifts_at_centre(&truth, dim));
    assert!(c.kept_simpler, "{c:?}");
    let m = c.misfits.expect("equal residuals rule nothing out");
    assert!(m.simpler_misfit < 0.95 * m.misfit, "{c:?}");
}

#[test]
fn real_rotation_keeps_the_richer_model() {
    // rotations of up to 1.5 degrees (about 1 LR px at the corners of 80 x 80 frames),
    // registered exactly, against their shifts alone
    let (frames, truth) = moved_burst(1.5, 22);
    let dim = frames[0].dim();
    let exact: Vec<Transform> = truth.iter().map(|t| t.generalised_to(Model::Affine)).collect();
    let c = compare(&frames, &exact, &shifts_at_centre(&truth, dim));
    assert!(!c.kept_simpler, "{c:?}");
    let m = c.misfits.expect("equal residuals rule nothing out");
    assert!(m.misfit < 0.9 * m.simpler_misfit, "{c:?}");
    // the wrong set got no more work than the right one needed
    assert!(m.simpler_iterations <= m.iterations, "{c:?}");
}

#[test]
fn the_translation_candidate_is_solved_within_its_budget() {
    let (frames, truth) = moved_burst(1.5, 22);
    let dim = frames[0].dim();
    let exact: Vec<Transform> = truth.iter().map(|t| t.generalised_to(Model::Affine)).collect();
    let registrar = Scripted::new(&frames, &exact, Some(&shifts_at_centre(&truth, dim)));
    let with_budget = |comparison_budget| {
        let refine = RefineConfig {
            comparison_budget,
            ..RefineConfig::default()
        };
        let c = compare_with(&frames, &registrar, refine);
        assert!(!c.kept_simpler, "the wrong set loses either way: {c:?}");
        c.misfits.expect("equal residuals rule nothing out")
    };
    let (free, half) = (with_budget(f64::INFINITY), with_budget(0.5));
    // the registration's own solve is the same; the translations' is cut to half of it
    assert_eq!(free.iterations, half.iterations);
    assert!(half.simpler_iterations <= half.iterations.div_ceil(2), "{half:?}");
    assert!(
        half.simpler_iterations < free.simpler_iterations,
        "{free:?} {half:?}"
    );
}

#[test]
fn translations_the_local_shifts_rule_out_are_not_reconstructed() {
    let (frames, truth) = moved_burst(1.5, 22);
    let dim = frames[0].dim();
    let exact: Vec<Transform> = truth.iter().map(|t| t.generalised_to(Model::Affine)).collect();
    let mut registrar = Scripted::new(&frames, &exact, Some(&shifts_at_centre(&truth, dim)));
    registrar.translation_residual = 3.0;
    let c = compare_with(&frames, &registrar, RefineConfig::default());
    assert_eq!(c.residual_ratio, 3.0);
    assert!(c.misfits.is_none() && !c.kept_simpler, "{c:?}");
    // with the screen off the reconstructions decide, the same way
    let always = RefineConfig {
        max_residual_ratio: f64::INFINITY,
        ..RefineConfig::default()
    };
    let c = compare_with(&frames, &registrar, always);
    assert!(c.misfits.is_some() && !c.kept_simpler, "{c:?}");
    // the phase registration's own residuals tell a rotated burst from a shifted one
    let registration = register::Config::new(register::Method::Phase, Model::Affine);
    for (rotation, rules_out) in [(1.5, true), (0.0, false)] {
        let (frames, _) = moved_burst(rotation, 22);
        let c = compare_with(&frames, &registration, RefineConfig::default());
        assert_eq!(c.misfits.is_none(), rules_out, "rotation {rotation}: {c:?}");
    }
}

#[test]
fn translations_that_lose_frames_are_judged_on_the_frames_they_kept() {
    // a rotated burst whose translation-only registration fails on all frames but one
    // (an 85 px photograph frame turned by 10 degrees leaves a residual above the
    // registration's limit): over that one frame alone a reconstruction from it
    // and the reference fits it closely, so the failures themselves count against
    // the translations
    let (frames, truth) = moved_burst(1.5, 22);
    let dim = frames[0].dim();
    let exact: Vec<Transform> = truth.iter().map(|t| t.generalised_to(Model::Affine)).collect();
    let shifts = shifts_at_centre(&truth, dim);
    let mut registrar = Scripted::new(&frames, &exact, Some(&shifts));
    // only the reference and frame 1 are known to the translation-only registration
    registrar.translations.as_mut().unwrap().truncate(2);
    let c = compare_with(&frames, &registrar, RefineConfig::default());
    assert_eq!(c.residual_ratio, f64::INFINITY, "{c:?}");
    assert!(c.misfits.is_none() && !c.kept_simpler, "{c:?}");
    // one frame lost of five: the median stays finite, and both sets are solved on
    // the four frames both kept; the real rotation still keeps the richer model
    let mut registrar = Scripted::new(&frames, &exact, Some(&shifts));
    registrar.translations.as_mut().unwrap().truncate(5);
    let c = compare_with(&frames, &registrar, RefineConfig::default());
    assert_eq!(c.residual_ratio, 1.0, "{c:?}");
    let m = c.misfits.expect("equal residuals rule nothing out");
    assert!(!c.kept_simpler && m.misfit < 0.9 * m.simpler_misfit, "{c:?}");
}

#[test]
fn an_iteration_cap_lowers_only_the_map_solvers_limit() {
    use srrecon::Solver;
    use srrecon::map::MapConfig;
    let map = |s: Solver| match s {
        Solver::Map(m) => m.iterations,
        _ => usize::MAX,
    };
    let base = Solver::Map(MapConfig::default());
    assert_eq!(map(base.with_iteration_cap(10.2)), 11);
    assert_eq!(map(base.with_iteration_cap(1e9)), MapConfig::default().iterations);
    assert_eq!(
        map(base.with_iteration_cap(f64::INFINITY)),
        MapConfig::default().iterations
    );
    assert_eq!(map(base.with_iteration_cap(f64::NAN)), 1);
    assert_eq!(map(base.with_iteration_cap(-3.0)), 1);
    let robust = Solver::default();
    assert_eq!(robust.with_iteration_cap(1.0), robust);
}

#[test]
fn no_comparison_without_a_richer_model_or_when_switched_off() {
    let (frames, truth) = moved_burst(0.0, 23);
    let reconstruction = at_x2(0.3);
    let run = |refine: RefineConfig, translations: Option<&[Transform]>| {
        Pipeline::new(PipelineConfig {
            reconstruction,
            refine_registration: Some(refine),
            ..Default::default()
        })
        .run_with_registrar(&frames, &Scripted::new(&frames, &truth, translations))
        .unwrap()
        .motion_comparisons
    };
    assert!(run(RefineConfig::default(), None).is_empty());
    let off = RefineConfig {
        compare_simpler_models: false,
        ..RefineConfig::default()
    };
    assert!(run(off, Some(&truth)).is_empty());
    // register::Config offers the simpler variants of richer models only
    use srrecon::Registrar;
    let offers = |model| {
        let cfg = register::Config::new(register::Method::Phase, model);
        srrecon::MODEL_CANDIDATES.map(|m| cfg.restricted(m).is_some())
    };
    assert_eq!(offers(Model::Projective), [true, true]);
    assert_eq!(offers(Model::Affine), [true, true]);
    assert_eq!(offers(Model::Similarity), [true, false]);
    assert_eq!(offers(Model::Translation), [false, false]);
}

/// A sharp burst at x2 under affine motion: rotations of up to 1.5°, scales of
/// 0.98–1.02 per axis and shears of up to 0.02 (up to about 1 LR px at the corners of
/// 80 x 80 frames beyond the nearest similarity).
fn affine_burst(seed: u64) -> (Vec<Image>, Vec<Transform>) {
    let ranges = TransformRanges {
        model: Model::Affine,
        max_rotation_deg: 1.5,
        ..Default::default()
    };
    burst_under(ranges, seed)
}

#[test]
fn a_biased_affine_fit_gives_way_to_similarities() {
    // a rotated burst whose affine registration aliasing has biased, against its
    // shifts and its exact similarities
    let (frames, truth) = moved_burst(1.5, 24);
    let dim = frames[0].dim();
    let biased = falsely_stretched(&truth);
    let registrar =
        Scripted::new(&frames, &biased, Some(&shifts_at_centre(&truth, dim))).with_similarities(&truth);
    let out = run_aliased(&frames, &registrar, RefineConfig::default());
    let c = &out.motion_comparisons;
    assert_eq!(c.len(), 2, "{c:?}");
    assert_eq!((c[0].model, c[1].model), (Model::Translation, Model::Similarity));
    // the rotation is real: translations lose, and the similarities win
    assert!(!c[0].kept_simpler && c[1].kept_simpler, "{c:?}");
    assert!(c[1].misfits.is_some(), "equal residuals rule nothing out: {c:?}");
    // the burst is reconstructed (and refined) as similarities
    assert!(
        out.frames
            .iter()
            .all(|f| f.transform.model() <= Model::Similarity)
    );
}

#[test]
fn a_real_stretch_keeps_the_affine_model() {
    // an affine burst registered exactly, against its shifts and its nearest
    // similarities
    let (frames, truth) = affine_burst(25);
    let dim = frames[0].dim();
    let nearest: Vec<Transform> = truth
        .iter()
        .map(|t| register::motion::project_to_model(t, Model::Similarity).unwrap())
        .collect();
    let registrar =
        Scripted::new(&frames, &truth, Some(&shifts_at_centre(&truth, dim))).with_similarities(&nearest);
    let c = comparisons(&frames, &registrar, RefineConfig::default());
    assert_eq!(c.len(), 2, "{c:?}");
    assert!(!c[0].kept_simpler && !c[1].kept_simpler, "{c:?}");
    let m = c[1].misfits.expect("equal residuals rule nothing out");
    assert!(m.misfit < 0.9 * m.simpler_misfit, "{c:?}");
}
