//! Blind per-frame blur-field estimation (`srrecon::blur_field`) against bursts with a
//! known, smoothly varying blur per frame.

mod common;

use common::rmse_inner;
use imaging::Image;
use imaging::forward::ForwardModel;
use imaging::geometry::Transform;
use imaging::resample::Psf;
use imaging::scenes::{Scene, render};
use imaging::warp::{Border, Interpolation, WarpOptions, warp};
use ndarray::Array2;
use srrecon::blur_field::{BlurFieldConfig, estimate_blur_fields};
use srrecon::operator::{Operator, OperatorConfig};
use srrecon::{Error, FrameInputs, ReconstructionConfig, reconstruct_with};

/// HR border left out of error measures.
const MARGIN: usize = 8;
const SCALE: f64 = 1.8;
/// Blur range of the varying-blur bursts (HR px) and its mid-point, the PSF the
/// reconstruction is told.
const BLUR: (f64, f64) = (1.25, 2.25);
const MID: f64 = 1.75;

struct Burst {
    truth: Image,
    frames: Vec<Image>,
    transforms: Vec<Transform>,
    /// True blur sigma per frame on the reference's HR grid (varying bursts only).
    fields: Option<Vec<Image>>,
}

fn burst(scene: Scene, varying: bool, sigma: f64, seed: u64) -> Burst {
    let hr = render(scene, (256, 256), seed).unwrap();
    let sim = ForwardModel {
        frames: 8,
        scale: SCALE,
        psf: if varying {
            Psf::None
        } else {
            Psf::Gaussian { sigma: MID }
        },
        varying_blur: varying.then_some(BLUR),
        noise_sigma: sigma,
        seed: seed + 70,
        ..Default::default()
    }
    .simulate(hr.view())
    .unwrap();
    let opts = WarpOptions {
        interpolation: Interpolation::Bilinear,
        border: Border::Replicate,
        mask: false,
    };
    let fields = varying.then(|| {
        sim.truth
            .iter()
            .map(|t| {
                let f = t.blur_sigma.as_ref().unwrap();
                warp(f.view(), &t.hr_transform, f.dim(), &opts).unwrap().image
            })
            .collect()
    });
    Burst {
        truth: hr,
        frames: sim.frames,
        transforms: sim.truth.iter().map(|t| t.transform).collect(),
        fields,
    }
}

fn config(blur_field: Option<BlurFieldConfig>) -> ReconstructionConfig {
    with_psf(Psf::Gaussian { sigma: MID }, blur_field)
}

/// The recommended reconstruction at the test's magnification with `psf`.
fn with_psf(psf: Psf, blur_field: Option<BlurFieldConfig>) -> ReconstructionConfig {
    ReconstructionConfig {
        operator: OperatorConfig {
            scale: SCALE,
            psf,
            ..Default::default()
        },
        blur_field,
        ..ReconstructionConfig::recommended()
    }
}

fn eps(b: &Burst, cfg: &ReconstructionConfig) -> f64 {
    let r = reconstruct_with(&b.frames, &b.transforms, 0, &FrameInputs::default(), cfg).unwrap();
    let (h, w) = r.image.dim();
    rmse_inner(&r.image, &b.truth.slice(ndarray::s![..h, ..w]).to_owned(), MARGIN)
}

/// Per pixel of the inner HR grid: each frame's blur variance minus the mean over
/// frames (the part of the blur the data determine).
fn relative_variances(fields: &[Image]) -> Vec<Array2<f64>> {
    let inner = |f: &Image| {
        let (h, w) = f.dim();
        f.slice(ndarray::s![MARGIN..h - MARGIN, MARGIN..w - MARGIN])
            .mapv(|s| f64::from(s) * f64::from(s))
    };
    let vars: Vec<Array2<f64>> = fields.iter().map(inner).collect();
    let mean = vars
        .iter()
        .fold(Array2::<f64>::zeros(vars[0].dim()), |a, v| a + v)
        / vars.len() as f64;
    vars.into_iter().map(|v| v - &mean).collect()
}

#[test]
fn relative_blur_between_frames_is_recovered() {
    let b = burst(Scene::Mixed, true, 1.0, 3);
    let truth_fields = b.fields.as_ref().unwrap();
    let cfg = config(None);
    let dims: Vec<_> = b.frames.iter().map(|f| f.dim()).collect();
    let op = Operator::new(dims[0], &dims, &b.transforms, None, &cfg.operator).unwrap();
    let support: Vec<Array2<f32>> = (0..dims.len()).map(|k| op.support(k).unwrap()).collect();
    // with the true scene as the estimate, so only the estimator is tested
    let (h, w) = truth_fields[0].dim();
    let x = b.truth.slice(ndarray::s![..h, ..w]).to_owned();
    let est = estimate_blur_fields(
        &b.frames,
        &b.transforms,
        0,
        None,
        &support,
        &x,
        &cfg.operator,
        &BlurFieldConfig::default(),
    )
    .unwrap();
    // far above the gate: the variation explains most of a single blur's misfit
    println!("explained {:.3}", est.explained);
    assert!(est.explained > 0.3, "explained {:.3}", est.explained);
    let est = est.fields;
    assert_eq!(est.len(), 8);
    assert!(est.iter().all(|f| f.dim() == (h, w)));
    let (rel_est, rel_true) = (relative_variances(&est), relative_variances(truth_fields));
    let (mut err, mut spread, mut n) = (0.0, 0.0, 0.0);
    for (e, t) in rel_est.iter().zip(&rel_true) {
        for (a, b) in e.iter().zip(t) {
            err += (a - b).powi(2);
            spread += b.powi(2);
            n += 1.0;
        }
    }
    let (err, spread) = ((err / n).sqrt(), (spread / n).sqrt());
    // the relative blur spans about ±1 px² of variance; recovered to a third of it
    assert!(spread > 0.5, "test burst has too little blur variation: {spread}");
    println!("relative variance error {err:.3} vs spread {spread:.3}");
    assert!(
        err < 0.35 * spread,
        "relative variance error {err:.3} vs spread {spread:.3}"
    );
    // the mean level is the caller's PSF
    let mean_var: f64 = est
        .iter()
        .map(|f| f.iter().map(|&s| f64::from(s) * f64::from(s)).sum::<f64>() / f.len() as f64)
        .sum::<f64>()
        / est.len() as f64;
    assert!((mean_var - MID * MID).abs() < 0.3, "mean variance {mean_var:.3}");
}

/// `eps_re` with the single PSF and with estimated fields, the latter at most `limit`
/// times the former.
fn single_vs_estimated(b: &Burst, limit: f64, what: &str) {
    let single = eps(b, &config(None));
    let estimated = eps(b, &config(Some(BlurFieldConfig::default())));
    println!("{what}: single PSF {single:.3}, estimated fields {estimated:.3}");
    assert!(
        estimated < limit * single,
        "{what}: estimated fields {estimated:.3} vs single PSF {single:.3}"
    );
}

#[test]
fn estimated_fields_beat_a_single_psf_on_varying_blur() {
    let b = burst(Scene::Text, true, 1.0, 5);
    single_vs_estimated(&b, 0.95, "varying blur");
    let r = reconstruct_with(
        &b.frames,
        &b.transforms,
        0,
        &FrameInputs::default(),
        &config(Some(BlurFieldConfig::default())),
    )
    .unwrap();
    assert_eq!(r.passes, 2);
    for f in &r.frames {
        let (lo, hi) = f.blur_sigma_range.unwrap();
        assert!(
            lo > 0.5 && hi < 3.0 && lo <= hi,
            "frame {}: blur range {lo}..{hi}",
            f.index
        );
    }
}

#[test]
fn estimation_costs_little_when_the_blur_is_uniform() {
    let b = burst(Scene::Mixed, false, 3.0, 9);
    single_vs_estimated(&b, 1.02, "uniform blur");
}

#[test]
fn the_fraction_explained_tells_varying_from_uniform_blur() {
    let explained = |b: &Burst| {
        let cfg = config(Some(BlurFieldConfig::default()));
        let r = reconstruct_with(&b.frames, &b.transforms, 0, &FrameInputs::default(), &cfg).unwrap();
        r.blur_field_explained.unwrap()
    };
    let uniform = explained(&burst(Scene::Mixed, false, 3.0, 9));
    let varying = explained(&burst(Scene::Mixed, true, 3.0, 9));
    println!("explained: uniform blur {uniform:.4}, varying blur {varying:.4}");
    // at most a few per cent with one blur; most of the misfit where it varies
    assert!(uniform < 0.02, "uniform blur: explained {uniform:.4}");
    assert!(varying > 0.2, "varying blur: explained {varying:.4}");
}

#[test]
fn a_psf_of_no_blur_is_kept_without_fields() {
    // what the blind PSF estimate gives for a sharp burst
    let b = burst(Scene::Mixed, false, 1.0, 13);
    let sharp = with_psf(Psf::Gaussian { sigma: 0.0 }, Some(BlurFieldConfig::default()));
    let r = reconstruct_with(&b.frames, &b.transforms, 0, &FrameInputs::default(), &sharp).unwrap();
    assert_eq!(r.blur_field_explained, None);
    assert!(r.frames.iter().all(|f| f.blur_sigma_range.is_none()));
    let without = ReconstructionConfig {
        blur_field: None,
        ..sharp
    };
    let w = reconstruct_with(&b.frames, &b.transforms, 0, &FrameInputs::default(), &without).unwrap();
    assert_eq!(r.image, w.image);
}

#[test]
fn bad_settings_are_typed_errors() {
    let b = burst(Scene::Mixed, false, 1.0, 11);
    let box_psf = with_psf(Psf::Box { width: 2.0 }, Some(BlurFieldConfig::default()));
    let r = reconstruct_with(&b.frames, &b.transforms, 0, &FrameInputs::default(), &box_psf);
    assert!(matches!(r, Err(Error::InvalidParameter { .. })), "{r:?}");
    for bad in [
        BlurFieldConfig {
            candidates: 2,
            ..Default::default()
        },
        BlurFieldConfig {
            min_ratio: 1.5,
            max_ratio: 1.2,
            ..Default::default()
        },
        BlurFieldConfig {
            tile: 2,
            ..Default::default()
        },
        BlurFieldConfig {
            rounds: 0,
            ..Default::default()
        },
        BlurFieldConfig {
            min_ratio: f64::NAN,
            ..Default::default()
        },
    ] {
        let r = reconstruct_with(
            &b.frames,
            &b.transforms,
            0,
            &FrameInputs::default(),
            &config(Some(bad)),
        );
        assert!(matches!(r, Err(Error::InvalidParameter { .. })), "{bad:?}: {r:?}");
    }
}
