//! Tests of single-image SR on procedural scenes: training and held-out test images are
//! different renderings (seeds) of every scene kind.

use std::sync::OnceLock;

use imaging::Image;
use imaging::metrics::psnr;
use imaging::resample::{Psf, decimate};
use imaging::scenes::{Scene, render};

use super::*;

/// Training set: every scene kind, two seeds, 96x96.
fn training_images() -> &'static [Image] {
    static CELL: OnceLock<Vec<Image>> = OnceLock::new();
    CELL.get_or_init(|| {
        Scene::ALL
            .iter()
            .flat_map(|&s| (1..3).map(move |seed| render(s, (96, 96), seed).expect("render")))
            .collect()
    })
}

/// Held-out truth: every scene kind with an unseen seed, 72x72.
fn test_images() -> Vec<Image> {
    Scene::ALL
        .iter()
        .map(|&s| render(s, (72, 72), 100).expect("render"))
        .collect()
}

fn config(scale: f64) -> TrainingConfig {
    TrainingConfig {
        scale,
        psf: Psf::Gaussian { sigma: 0.5 * scale },
        ..TrainingConfig::default()
    }
}

fn mean_psnr(truth: &[Image], lrs: &[Image], sr: &dyn SingleImageSr, scale: f64) -> f64 {
    let total: f64 = truth
        .iter()
        .zip(lrs)
        .map(|(t, lr)| {
            let out = sr.super_resolve(lr.view(), scale).expect("sr");
            psnr(t.view(), out.view(), 255.0).expect("psnr")
        })
        .sum();
    total / truth.len() as f64
}

#[test]
fn example_based_beats_bicubic_and_mrf_beats_nearest_neighbour() {
    for scale in [2.0, 3.0] {
        let cfg = config(scale);
        let db = PatchDatabase::train(training_images(), &cfg).expect("train");
        let truth = test_images();
        let lrs: Vec<Image> = truth
            .iter()
            .map(|t| decimate(t.view(), scale, &cfg.psf).expect("decimate"))
            .collect();
        let recall = db.recall(&lrs[..2], 8, 4).expect("recall");
        let mut sr = ExampleBased::new(db, ExampleBasedConfig::default()).expect("sr");
        let bicubic = mean_psnr(&truth, &lrs, &Bicubic, scale);
        let mrf = mean_psnr(&truth, &lrs, &sr, scale);
        sr.set_selection(Selection::NearestNeighbour);
        let nearest = mean_psnr(&truth, &lrs, &sr, scale);
        eprintln!(
            "x{scale}: {} examples, recall@8 {recall:.3}; PSNR bicubic {bicubic:.2} dB, nearest {nearest:.2} dB, MRF {mrf:.2} dB",
            sr.database().len()
        );
        // Margins well above run-to-run noise (the pipeline is deterministic) yet far
        // below the measured gaps (about +2.8 dB and +1 to +2 dB).
        assert!(
            mrf > bicubic + 1.0,
            "x{scale}: MRF {mrf:.2} vs bicubic {bicubic:.2}"
        );
        assert!(
            mrf > nearest + 0.3,
            "x{scale}: MRF {mrf:.2} vs nearest {nearest:.2}"
        );
        assert!(recall > 0.6, "x{scale}: recall {recall}");
    }
}

#[test]
fn wider_tree_search_raises_recall() {
    let db = PatchDatabase::train(&training_images()[..6], &config(2.0)).expect("train");
    let lr = decimate(test_images()[2].view(), 2.0, &config(2.0).psf).expect("decimate");
    let narrow = db.recall(std::slice::from_ref(&lr), 8, 1).expect("recall");
    let wide = db.recall(std::slice::from_ref(&lr), 8, 16).expect("recall");
    assert!(wide >= narrow, "{wide} < {narrow}");
    assert!(
        wide > 0.8,
        "re-ranking 128 PCA candidates should find most exact neighbours: {wide}"
    );
}

#[test]
fn back_projection_is_consistent_with_the_observation() {
    let scale = 2.0;
    let psf = Psf::Gaussian { sigma: 1.0 };
    let truth = render(Scene::Buildings, (64, 64), 7).expect("render");
    let lr = decimate(truth.view(), scale, &psf).expect("decimate");
    let ibp = BackProjection {
        psf,
        ..BackProjection::default()
    };
    let b = Bicubic.super_resolve(lr.view(), scale).expect("bicubic");
    let x = ibp.super_resolve(lr.view(), scale).expect("ibp");
    // IBP drives the simulated observation towards the real one, and the image towards truth.
    let residual = |img: &Image| {
        let sim = decimate(img.view(), scale, &psf).expect("decimate");
        imaging::metrics::rmse(sim.view(), lr.view()).expect("rmse")
    };
    assert!(
        residual(&x) < 0.25 * residual(&b),
        "{} vs {}",
        residual(&x),
        residual(&b)
    );
    let p = |img: &Image| psnr(truth.view(), img.view(), 255.0).expect("psnr");
    assert!(p(&x) > p(&b), "IBP {} vs bicubic {}", p(&x), p(&b));
}

#[test]
fn database_round_trips_through_a_file() {
    let cfg = config(2.0);
    let db = PatchDatabase::train(&training_images()[..3], &cfg).expect("train");
    let path = std::env::temp_dir().join(format!("hqimage-single-db-{}.bin", std::process::id()));
    db.save(&path).expect("save");
    let loaded = PatchDatabase::load(&path).expect("load");
    assert_eq!(loaded.len(), db.len());
    assert_eq!(loaded.config(), db.config());
    let lr = decimate(test_images()[0].view(), 2.0, &cfg.psf).expect("decimate");
    let a = ExampleBased::new(db, ExampleBasedConfig::default()).expect("sr");
    let b = ExampleBased::new(loaded, ExampleBasedConfig::default()).expect("sr");
    assert_eq!(
        a.infer(lr.view()).expect("a").image,
        b.infer(lr.view()).expect("b").image
    );
    // A truncated file is a format error, not a panic.
    let bytes = std::fs::read(&path).expect("read");
    std::fs::write(&path, &bytes[..bytes.len() / 2]).expect("write");
    assert!(matches!(PatchDatabase::load(&path), Err(Error::Format(_))));
    std::fs::write(&path, b"not a database").expect("write");
    assert!(matches!(PatchDatabase::load(&path), Err(Error::Format(_))));
    let _ = std::fs::remove_file(&path);
}

#[test]
fn max_examples_subsamples_evenly() {
    let cfg = TrainingConfig {
        max_examples: 500,
        ..config(2.0)
    };
    let db = PatchDatabase::train(&training_images()[..2], &cfg).expect("train");
    assert_eq!(db.len(), 500);
}

#[test]
fn bad_inputs_give_typed_errors() {
    assert!(matches!(
        PatchDatabase::train(&[], &config(2.0)),
        Err(Error::NoTrainingData(_))
    ));
    let bad = TrainingConfig {
        overlap: 5,
        ..config(2.0)
    };
    assert!(matches!(
        PatchDatabase::train(&training_images()[..1], &bad),
        Err(Error::InvalidParameter { .. })
    ));
    let db = PatchDatabase::train(&training_images()[..1], &config(2.0)).expect("train");
    let zero = ExampleBasedConfig {
        candidates: 0,
        ..ExampleBasedConfig::default()
    };
    assert!(matches!(
        ExampleBased::new(db, zero),
        Err(Error::InvalidParameter { .. })
    ));
    let db = PatchDatabase::train(&training_images()[..1], &config(2.0)).expect("train");
    let sr = ExampleBased::new(db, ExampleBasedConfig::default()).expect("sr");
    let lr = Image::from_elem((20, 20), 100.0);
    assert!(matches!(
        sr.super_resolve(lr.view(), 3.0),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(
        sr.super_resolve(Image::from_elem((1, 1), 1.0).view(), 2.0),
        Err(Error::BadImage(_))
    ));
    let mut nan = lr.clone();
    nan[[3, 4]] = f32::NAN;
    assert!(sr.super_resolve(nan.view(), 2.0).is_err());
    assert!(Bicubic.super_resolve(lr.view(), 0.5).is_err());
    // A flat image has no mid band to match: the added high band stays within two grey
    // levels (measured 0.67), i.e. no visible hallucinated texture.
    let flat = sr.super_resolve(lr.view(), 2.0).expect("flat");
    let dev = flat.iter().fold(0.0f32, |m, &v| m.max((v - 100.0).abs()));
    assert!(dev < 2.0, "{dev}");
}
