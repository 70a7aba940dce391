//! Prediction against the true resolution front of held-out images.

use imaging::scenes::{Scene, render};
use ndarray::Array2;

use crate::error::Error;
use crate::model::{TrainConfig, ZoomModel, true_front};
use crate::plan::{ZoomConstraints, plan_zoom};
use crate::predict::{Estimate, PredictConfig, front_mse};

/// A lighter training than the default: four zooms, 128 px scenes.
fn config() -> TrainConfig {
    TrainConfig {
        zooms: vec![1.0, 1.5, 2.0, 3.0, 4.0],
        ..TrainConfig::default()
    }
}

fn model(cfg: &TrainConfig) -> ZoomModel {
    let scenes = [
        Scene::Buildings,
        Scene::Text,
        Scene::Foliage,
        Scene::Checkerboard,
        Scene::Texture,
    ];
    let images: Vec<_> = scenes
        .iter()
        .flat_map(|&s| (0..2).map(move |seed| render(s, (128, 128), seed).unwrap()))
        .collect();
    ZoomModel::train(&images, cfg).unwrap()
}

#[test]
fn predicts_held_out_fronts_better_than_the_baselines() {
    let cfg = config();
    let m = model(&cfg);
    let pc = PredictConfig::default();
    // the test fronts' own mean: the best constant any predictor could give
    let (mut sum, mut n) = (0.0f64, 0usize);
    let (mut e_mrf, mut e_init, mut e_const, mut e_map) = (0.0, 0.0, 0.0, 0.0);
    let mut cases = Vec::new();
    for scene in [Scene::Buildings, Scene::Text, Scene::Foliage] {
        for k in [1.5, 2.0, 3.0] {
            let original = render(scene, (160, 160), 77).unwrap();
            let (lr, truth) = true_front(original.view(), k, &cfg).unwrap();
            sum += truth.iter().map(|&v| f64::from(v)).sum::<f64>();
            n += truth.len();
            cases.push((lr, truth));
        }
    }
    let mean = (sum / n as f64) as f32;
    let map = PredictConfig {
        estimate: Estimate::Map,
        ..PredictConfig::default()
    };
    for (lr, truth) in &cases {
        let p = m.predict(lr.view(), &pc).unwrap();
        assert_eq!(p.front.dim(), truth.dim());
        assert!(p.front.iter().all(|&f| (1.0..=4.0).contains(&f)));
        e_mrf += front_mse(p.front.view(), truth.view()).unwrap();
        e_init += front_mse(p.initial.view(), truth.view()).unwrap();
        e_const += front_mse(Array2::from_elem(truth.dim(), mean).view(), truth.view()).unwrap();
        e_map += front_mse(m.predict(lr.view(), &map).unwrap().front.view(), truth.view()).unwrap();
    }
    let k = cases.len() as f64;
    let (e_mrf, e_init, e_const, e_map) = (e_mrf / k, e_init / k, e_const / k, e_map / k);
    assert!(
        e_mrf < 0.6 * e_init && e_mrf < 0.9 * e_const,
        "MSE: MRF {e_mrf:.3}, initialisation {e_init:.3}, constant {e_const:.3}"
    );
    // the thesis's MAP estimate beats its initialisation; the posterior mean beats both
    assert!(
        e_mrf < e_map && e_map < e_init,
        "MAP {e_map:.3}, initialisation {e_init:.3}"
    );
}

#[test]
fn finer_detail_needs_more_zoom() {
    let cfg = config();
    let m = model(&cfg);
    // left: a smooth ramp; right: text seen at half its resolution
    let text = render(Scene::Text, (128, 128), 5).unwrap();
    let (small, _) = true_front(text.view(), 2.0, &cfg).unwrap();
    let img = Array2::from_shape_fn((64, 128), |(y, x)| {
        if x < 64 {
            60.0 + 1.5 * x as f32
        } else {
            small[[y, x - 64]]
        }
    });
    let p = m.predict(img.view(), &PredictConfig::default()).unwrap();
    let half = p.front.ncols() / 2;
    let mean = |cols: std::ops::Range<usize>| {
        let v: Vec<f32> = p
            .front
            .columns()
            .into_iter()
            .skip(cols.start)
            .take(cols.len())
            .flatten()
            .copied()
            .collect();
        v.iter().sum::<f32>() / v.len() as f32
    };
    let (smooth, detailed) = (mean(0..half - 1), mean(half + 1..p.front.ncols()));
    assert!(
        smooth < 1.2 && detailed > smooth + 0.3,
        "smooth {smooth}, detailed {detailed}"
    );
    // and the planned zoom keeps the detailed half at its need, or caps a few outliers
    let plan = plan_zoom(p.front.view(), p.grid, img.dim(), &ZoomConstraints::default()).unwrap();
    assert!(plan.zoom >= 1.0 && plan.zoom <= 4.0);
    let [x, y, w, h] = plan.rect;
    assert!(x >= 0.0 && y >= 0.0 && x + w <= 128.0 + 1e-9 && y + h <= 64.0 + 1e-9);
}

#[test]
fn a_model_survives_its_file() {
    let cfg = TrainConfig {
        zooms: vec![1.0, 2.0],
        ..TrainConfig::default()
    };
    let images = vec![render(Scene::Mixed, (96, 96), 3).unwrap()];
    let m = ZoomModel::train(&images, &cfg).unwrap();
    let dir = std::env::temp_dir().join(format!("zoomnet-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("model.bin");
    m.save(&path).unwrap();
    let back = ZoomModel::load(&path).unwrap();
    assert_eq!(back.len(), m.len());
    let probe = render(Scene::Mixed, (64, 64), 9).unwrap();
    let pc = PredictConfig::default();
    assert_eq!(
        m.predict(probe.view(), &pc).unwrap().front,
        back.predict(probe.view(), &pc).unwrap().front
    );
    // a truncated or foreign file is a clear error
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    assert!(matches!(ZoomModel::load(&path), Err(Error::ModelFile(_))));
    std::fs::write(&path, b"not a model").unwrap();
    assert!(matches!(ZoomModel::load(&path), Err(Error::ModelFile(_))));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_is_a_typed_error() {
    let cfg = TrainConfig {
        zooms: vec![1.0, 2.0],
        ..TrainConfig::default()
    };
    assert!(matches!(ZoomModel::train(&[], &cfg), Err(Error::Empty { .. })));
    let bad_zoom = TrainConfig {
        zooms: vec![0.5],
        ..TrainConfig::default()
    };
    let img = render(Scene::Text, (96, 96), 1).unwrap();
    assert!(matches!(
        ZoomModel::train(std::slice::from_ref(&img), &bad_zoom),
        Err(Error::InvalidParameter { .. })
    ));
    let m = ZoomModel::train(std::slice::from_ref(&img), &cfg).unwrap();
    let mut nan = img.clone();
    nan[[3, 3]] = f32::NAN;
    assert!(m.predict(nan.view(), &PredictConfig::default()).is_err());
    let no_candidates = PredictConfig {
        candidates: 0,
        ..PredictConfig::default()
    };
    assert!(m.predict(img.view(), &no_candidates).is_err());
    assert!(
        m.predict(Array2::<f32>::zeros((0, 0)).view(), &PredictConfig::default())
            .is_err()
    );
}
