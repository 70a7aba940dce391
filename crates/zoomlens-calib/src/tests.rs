//! Calibration and planning against the known lenses of the simulator.

use crate::calibration::{CalibrationConfig, Capture, LensCalibration, calibrate};
use crate::error::Error;
use crate::lens::ThinLensZoom;
use crate::plan::{Coupling, LensSetting, ZoomSystem, calibrate_system};
use crate::target::{CaptureConfig, render_capture};

/// Focus sweep spacing (motor steps) and length of the test captures.
const SWEEP_STEP: f64 = 12.0;
const SWEEP_LEN: usize = 7;

/// Focus sweeps at every distance and zoom, each off-centre around the sharp setting.
fn sweeps(lens: &ThinLensZoom, distances: &[f64], zooms: &[f64], dim: (usize, usize)) -> Vec<Capture> {
    let mut out = Vec::new();
    let mut seed = 1;
    for &d in distances {
        for &zoom in zooms {
            let sharp = lens.focus_position(zoom, d).unwrap();
            let start = (sharp - SWEEP_STEP * (SWEEP_LEN / 2) as f64 + 0.3 * SWEEP_STEP).round();
            for k in 0..SWEEP_LEN {
                let focus = start + SWEEP_STEP * k as f64;
                seed += 1;
                let cfg = CaptureConfig {
                    dim,
                    seed,
                    ..CaptureConfig::default()
                };
                let image = render_capture(lens, &cfg, d, zoom, focus).unwrap();
                out.push(Capture {
                    distance_m: d,
                    zoom,
                    focus,
                    image,
                });
            }
        }
    }
    out
}

fn zoom_positions(n: usize) -> Vec<f64> {
    (0..n).map(|k| 1000.0 * k as f64 / (n - 1) as f64).collect()
}

/// RMS relative magnification error (%) and RMS focus error (steps) of the samples.
fn sample_errors(cal: &LensCalibration, lens: &ThinLensZoom) -> (f64, f64) {
    let n = cal.samples.len() as f64;
    let (mut em, mut ef) = (0.0, 0.0);
    for s in &cal.samples {
        let m = lens.relative_magnification(s.distance_m, s.zoom).unwrap();
        em += (s.magnification / m - 1.0).powi(2);
        ef += (s.focus - lens.focus_position(s.zoom, s.distance_m).unwrap()).powi(2);
    }
    (100.0 * (em / n).sqrt(), (ef / n).sqrt())
}

#[test]
fn calibrates_the_known_lens_and_corrects_breathing() {
    let lens = ThinLensZoom::default();
    let captures = sweeps(&lens, &[1.0, 2.0, 4.0], &zoom_positions(6), (180, 240));
    let cal = calibrate(&captures, &CalibrationConfig::default()).unwrap();
    assert_eq!(cal.samples.len(), 18);
    let (em, ef) = sample_errors(&cal, &lens);
    // the sweep's spacing is 12 steps: focus to a tenth of it; magnification to 0.1 %
    assert!(
        em < 0.1 && ef < 1.2,
        "magnification {em:.3} %, focus {ef:.2} steps"
    );
    // without the breathing correction the sharpest capture's magnification is off by
    // up to 6 steps x 0.05 % per step
    let plain = CalibrationConfig {
        breathing_correction: false,
        ..CalibrationConfig::default()
    };
    let (em_plain, _) = sample_errors(&calibrate(&captures, &plain).unwrap(), &lens);
    assert!(
        em_plain > 1.5 * em,
        "breathing: {em_plain:.3} % vs corrected {em:.3} %"
    );
    // measured breathing: dm/m per step = 1 / (k v), v ≈ f
    let s = &cal.samples[0];
    let expected = 1.0 / (lens.focus_steps_per_mm * lens.focal_length(s.zoom));
    assert!(
        (s.breathing / expected - 1.0).abs() < 0.25,
        "{} vs {expected}",
        s.breathing
    );
    // the fitted profiles between the calibrated distances and zooms
    for (d, z) in [(1.5, 100.0), (3.0, 500.0), (2.5, 900.0)] {
        let m = cal.magnification(d, z).unwrap();
        let truth = lens.relative_magnification(d, z).unwrap();
        assert!((m / truth - 1.0).abs() < 0.005, "M({d}, {z}) = {m} vs {truth}");
        let t = cal.focus_position(z, d).unwrap();
        let t_true = lens.focus_position(z, d).unwrap();
        assert!((t - t_true).abs() < 3.0, "F({z}, {d}) = {t} vs {t_true}");
    }
    // the profiles are only used over the calibrated range
    assert!(matches!(cal.magnification(8.0, 500.0), Err(Error::OutOfRange(_))));
    assert!(matches!(
        cal.magnification(2.0, 1400.0),
        Err(Error::OutOfRange(_))
    ));
}

#[test]
fn plans_the_right_zoom_and_focus() {
    let lens = ThinLensZoom::default();
    let captures = sweeps(&lens, &[1.0, 1.5, 2.5], &zoom_positions(6), (180, 240));
    let system = ZoomSystem::single(calibrate(&captures, &CalibrationConfig::default()).unwrap());
    // first image at zoom 150 focused on a board at 1.8 m (not a calibrated distance)
    let (d, z_i) = (1.8, 150.0);
    let here = LensSetting {
        zoom: z_i,
        focus: lens.focus_position(z_i, d).unwrap(),
    };
    for m in [1.3, 2.0, 2.5] {
        let plan = system.plan(0, here, m).unwrap();
        assert!(
            (plan.distance_m / d - 1.0).abs() < 0.05,
            "distance {}",
            plan.distance_m
        );
        let reached = lens.relative_magnification(d, plan.setting.zoom).unwrap()
            / lens.relative_magnification(d, z_i).unwrap();
        assert!((reached / m - 1.0).abs() < 0.01, "asked {m}, reached {reached}");
        let t_true = lens.focus_position(plan.setting.zoom, d).unwrap();
        // a focus error of 3 steps is a defocus disc of under 0.4 px
        assert!(
            (plan.setting.focus - t_true).abs() < 3.0,
            "focus {} vs {t_true}",
            plan.setting.focus
        );
    }
    // beyond the lens: a clear error naming the reachable range
    match system.plan(0, here, 5.0) {
        Err(Error::OutOfRange(msg)) => assert!(msg.contains("reach"), "{msg}"),
        other => panic!("expected OutOfRange, got {other:?}"),
    }
}

#[test]
fn two_lenses_through_the_coupling_table() {
    let (wide, tele) = (ThinLensZoom::default(), ThinLensZoom::tele());
    let distances = [1.5, 3.0];
    let zooms = zoom_positions(5);
    let dim = (180, 240);
    let system = calibrate_system(
        &[
            sweeps(&wide, &distances, &zooms, dim),
            sweeps(&tele, &distances, &zooms, dim),
        ],
        &CalibrationConfig::default(),
    )
    .unwrap();
    let true_coupling = |d: f64| {
        let m = |l: &ThinLensZoom| {
            l.magnification(d, 0.0, l.focus_position(0.0, d).unwrap())
                .unwrap()
        };
        m(&tele) / m(&wide)
    };
    let coupling = &system.couplings[0];
    assert_eq!(coupling.distances_m, distances);
    for (&d, &c) in coupling.distances_m.iter().zip(&coupling.magnification) {
        assert!((c / true_coupling(d) - 1.0).abs() < 0.003, "coupling at {d}: {c}");
    }
    // between the table's distances, linear in 1/d
    assert!((coupling.at(2.0).unwrap() / true_coupling(2.0) - 1.0).abs() < 0.003);
    let d = 2.0;
    let here = LensSetting {
        zoom: 0.0,
        focus: wide.focus_position(0.0, d).unwrap(),
    };
    // 4x from the wide end is past the 18-55 mm lens (about 3.1x): the tele lens
    let plan = system.plan(0, here, 4.0).unwrap();
    assert_eq!(plan.lens, 1);
    let m_here = wide.magnification(d, 0.0, here.focus).unwrap();
    let m_there = tele
        .magnification(d, plan.setting.zoom, plan.setting.focus)
        .unwrap();
    assert!(
        (m_there / m_here / 4.0 - 1.0).abs() < 0.015,
        "reached {}",
        m_there / m_here
    );
    // 2x stays on the current lens
    assert_eq!(system.plan(0, here, 2.0).unwrap().lens, 0);
    // a system with a missing coupling is refused
    let broken = ZoomSystem {
        lenses: system.lenses.clone(),
        couplings: vec![],
    };
    assert!(broken.plan(0, here, 2.0).is_err());
}

#[test]
fn bad_input_is_a_typed_error() {
    let lens = ThinLensZoom::default();
    let cfg = CalibrationConfig::default();
    assert!(matches!(calibrate(&[], &cfg), Err(Error::Empty { .. })));
    let mut captures = sweeps(&lens, &[2.0], &[0.0, 500.0], (96, 128));
    // a single zoom position at a distance
    assert!(matches!(
        calibrate(&captures[..SWEEP_LEN], &cfg),
        Err(Error::Insufficient(_))
    ));
    // a sweep that stops before the sharp setting
    let short: Vec<Capture> = captures
        .iter()
        .filter(|c| c.focus < lens.focus_position(c.zoom, 2.0).unwrap() - SWEEP_STEP)
        .cloned()
        .collect();
    assert!(matches!(calibrate(&short, &cfg), Err(Error::Insufficient(_))));
    // mixed sizes, non-finite metadata
    let mut mixed = captures.clone();
    mixed[3].image = ndarray::Array2::zeros((10, 10));
    assert!(matches!(calibrate(&mixed, &cfg), Err(Error::SizeMismatch { .. })));
    captures[0].distance_m = f64::NAN;
    assert!(matches!(
        calibrate(&captures, &cfg),
        Err(Error::InvalidParameter { .. })
    ));
    // the simulator refuses a board inside the focal length
    assert!(render_capture(&lens, &CaptureConfig::default(), 0.01, 0.0, 20.0).is_err());
    assert!(Coupling::new(vec![]).is_err());
    assert!(Coupling::new(vec![(1.0, 1.5), (1.0, 1.6)]).is_err());
}
