//! The registration-driven pipeline: registration by `register`, failures dropped.

mod common;

use common::{add_noise_to_burst, rmse_inner, scene};
use imaging::Image;
use imaging::geometry::{Model, Transform};
use ndarray::ArrayView2;
use srrecon::operator::{Operator, OperatorConfig};
use srrecon::psf::Psf;
use srrecon::{Pipeline, PipelineConfig, ReconstructionConfig, Registrar};

fn translated_burst() -> (Image, Vec<Image>, Vec<Transform>, OperatorConfig) {
    let lr = (64, 64);
    let cfg = OperatorConfig {
        scale: 2.0,
        psf: Psf::Gaussian { sigma: 1.0 },
        ..Default::default()
    };
    let t: Vec<Transform> = [
        (0.0, 0.0),
        (0.5, 0.25),
        (-0.75, 0.5),
        (0.25, -0.5),
        (1.25, 1.0),
        (-0.4, -1.1),
    ]
    .iter()
    .map(|&(x, y)| Transform::translation(x, y))
    .collect();
    let op = Operator::new(lr, &[lr; 6], &t, None, &cfg).unwrap();
    let hr = scene(op.hr_dim());
    let frames = add_noise_to_burst(&op.forward(hr.view()).unwrap(), 1.0, 0);
    (hr, frames, t, cfg)
}

#[test]
fn registered_pipeline_matches_true_transforms() {
    let (hr, frames, t, op) = translated_burst();
    let cfg = PipelineConfig {
        registration: register::Config::new(register::Method::PhaseCorr, Model::Translation),
        reconstruction: ReconstructionConfig {
            operator: op,
            ..Default::default()
        },
        ..Default::default()
    };
    let p = Pipeline::new(cfg);
    let reg = p.run(&frames).unwrap();
    let ideal = p.run_with_transforms(&frames, &t).unwrap();
    for (d, truth) in reg.frames.iter().zip(&t).skip(1) {
        let e = imaging::metrics::mean_shift_error(&d.transform, truth, 64, 64).unwrap();
        assert!(e < 0.1, "registration error {e}");
        assert!(d.registration.is_some() && !d.report.dropped);
    }
    let (e_reg, e_ideal) = (rmse_inner(&reg.image, &hr, 6), rmse_inner(&ideal.image, &hr, 6));
    let bic = rmse_inner(
        &srrecon::baseline::bicubic(frames[0].view(), 2.0).unwrap(),
        &hr,
        6,
    );
    assert!(
        e_reg < 1.1 * e_ideal && e_reg < 0.7 * bic,
        "registered {e_reg}, ideal {e_ideal}, bicubic {bic}"
    );
}

#[test]
fn frames_whose_registration_fails_are_dropped_and_reported() {
    let (hr, mut frames, _, op) = translated_burst();
    // frame 3 is blank (e.g. a dropped video frame): registration must fail on it
    frames[3] = Image::from_elem(frames[3].dim(), 90.0);
    let cfg = PipelineConfig {
        registration: register::Config::new(register::Method::PhaseCorr, Model::Translation),
        reconstruction: ReconstructionConfig {
            operator: op,
            ..Default::default()
        },
        ..Default::default()
    };
    let out = Pipeline::new(cfg).run(&frames).unwrap();
    let d = &out.frames[3];
    assert!(
        d.registration_error.is_some() && d.report.dropped && d.report.weight == 0.0,
        "{d:?}"
    );
    assert!(
        out.frames
            .iter()
            .enumerate()
            .all(|(k, f)| k == 3 || !f.report.dropped)
    );
    let bic = rmse_inner(
        &srrecon::baseline::bicubic(frames[0].view(), 2.0).unwrap(),
        &hr,
        6,
    );
    assert!(rmse_inner(&out.image, &hr, 6) < 0.7 * bic);
}

/// A registrar that always fails, to check the all-dropped error.
struct Broken;

impl Registrar for Broken {
    fn register(
        &self,
        _: ArrayView2<'_, f32>,
        _: ArrayView2<'_, f32>,
    ) -> Result<register::Registration, String> {
        Err("broken".into())
    }
}

#[test]
fn pipeline_input_errors() {
    let (_, frames, _, op) = translated_burst();
    let cfg = PipelineConfig {
        reconstruction: ReconstructionConfig {
            operator: op,
            ..Default::default()
        },
        ..Default::default()
    };
    let p = Pipeline::new(cfg.clone());
    assert!(matches!(p.run(&[]), Err(srrecon::Error::NoFrames)));
    // with every registration failing only the reference is left, which still works
    let out = p.run_with_registrar(&frames, &Broken).unwrap();
    assert_eq!(
        out.frames.iter().filter(|f| f.report.dropped).count(),
        frames.len() - 1
    );
    let bad_ref = Pipeline::new(PipelineConfig { reference: 9, ..cfg });
    assert!(matches!(
        bad_ref.run(&frames),
        Err(srrecon::Error::InvalidParameter { .. })
    ));
}

/// A burst of a periodic scene (a lattice of period 24 x 20 HR px, 12 x 10 LR px):
/// small shifts, and optionally one frame moved by more than a quarter period.
fn periodic_burst(far: bool) -> (Image, Vec<Image>, Vec<Transform>, OperatorConfig) {
    let lr = (96, 96);
    let cfg = OperatorConfig {
        scale: 2.0,
        psf: Psf::Gaussian { sigma: 1.0 },
        ..Default::default()
    };
    let mut shifts = vec![(0.0, 0.0), (0.5, 0.25), (-0.75, 0.5), (0.25, -0.6), (0.9, 0.8)];
    if far {
        shifts.push((4.0, 0.3));
    }
    let t: Vec<Transform> = shifts
        .iter()
        .map(|&(x, y)| Transform::translation(x, y))
        .collect();
    let op = Operator::new(lr, &vec![lr; t.len()], &t, None, &cfg).unwrap();
    let tau = std::f32::consts::TAU;
    let hr = Image::from_shape_fn(op.hr_dim(), |(y, x)| {
        let (u, v) = (x as f32 / 24.0, y as f32 / 20.0);
        let tile = if (u.fract() < 0.5) ^ (v.fract() < 0.4) {
            40.0
        } else {
            -40.0
        };
        128.0 + tile + 30.0 * (tau * u).sin() * (tau * 2.0 * v).cos()
    });
    let frames = add_noise_to_burst(&op.forward(hr.view()).unwrap(), 1.0, 40);
    (hr, frames, t, cfg)
}

#[test]
fn periodic_bursts_are_registered_locally_and_large_motion_still_refused() {
    let (hr, frames, t, op) = periodic_burst(true);
    let registration = register::Config::new(register::Method::Phase, Model::Affine);
    // the registration method alone refuses the periodic reference
    let alone = register::register(frames[0].view(), frames[1].view(), &registration);
    assert!(
        matches!(alone, Err(register::Error::AmbiguousTexture { .. })),
        "{alone:?}"
    );
    let cfg = PipelineConfig {
        registration,
        reconstruction: ReconstructionConfig {
            operator: op,
            ..Default::default()
        },
        ..Default::default()
    };
    let out = Pipeline::new(cfg).run(&frames).unwrap();
    let last = frames.len() - 1;
    for (k, (d, truth)) in out.frames.iter().zip(&t).enumerate().skip(1) {
        if k == last {
            // 4 px against a 10-12 px repeat: any alias could be meant
            assert!(d.report.dropped && d.registration_error.is_some(), "{d:?}");
            continue;
        }
        let e = imaging::metrics::mean_shift_error(&d.transform, truth, 96, 96).unwrap();
        assert!(e < 0.1, "frame {k}: registration error {e}");
        assert!(!d.report.dropped && d.registration_note.is_some(), "{d:?}");
    }
    let bic = rmse_inner(
        &srrecon::baseline::bicubic(frames[0].view(), 2.0).unwrap(),
        &hr,
        6,
    );
    let e = rmse_inner(&out.image, &hr, 6);
    assert!(e < 0.7 * bic, "SR {e} vs bicubic {bic}");
}
