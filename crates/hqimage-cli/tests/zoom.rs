//! `hqimage zoom` and `zoom-train`: the JSON contract, the front image, a trained
//! model file, safe outputs and exit codes.

use std::process::Command;

use imaging::scenes::{Scene, render};

mod support;

fn hq() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hqimage"))
}

#[test]
fn zoom_follows_the_json_contract_and_writes_the_front() {
    let dir = support::Scratch::new("hqimage-zoom", "json");
    // text seen at half its resolution beside a smooth ramp
    let text = render(Scene::Text, (120, 120), 4).unwrap();
    let small =
        imaging::resample::decimate(text.view(), 2.0, &imaging::resample::Psf::Box { width: 2.0 }).unwrap();
    let img = ndarray::Array2::from_shape_fn((60, 100), |(y, x)| {
        if x < 40 {
            80.0 + x as f32
        } else {
            small[[y, x - 40]]
        }
    });
    let input = dir.join("in.png");
    imaging::io::save_grey(&input, img.view(), imaging::io::BitDepth::Eight).unwrap();
    let front = dir.join("front.png");
    let out = hq()
        .arg("zoom")
        .arg(&input)
        .arg("--json")
        .arg("--front")
        .arg(&front)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["patch"], 4);
    let rows = v["front"].as_array().unwrap();
    assert_eq!(rows.len(), 15);
    assert!(rows.iter().all(|r| r.as_array().unwrap().len() == 25));
    let values: Vec<f64> = rows
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter().map(|f| f.as_f64().unwrap()))
        .collect();
    assert!(values.iter().all(|&f| (1.0..=5.0).contains(&f)));
    // the ramp needs no zoom, the text more
    let mean = |c0: usize, c1: usize| {
        let v: Vec<f64> = rows
            .iter()
            .flat_map(|r| r.as_array().unwrap()[c0..c1].iter().map(|f| f.as_f64().unwrap()))
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(
        mean(11, 25) > mean(0, 9) + 0.3,
        "text {} vs ramp {}",
        mean(11, 25),
        mean(0, 9)
    );
    let zoom = v["zoom"].as_f64().unwrap();
    let rect: Vec<f64> = v["rect"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(zoom >= 1.0 && rect.len() == 4);
    assert!((rect[2] - 100.0 / zoom).abs() < 1e-6 && (rect[3] - 60.0 / zoom).abs() < 1e-6);
    let picture = imaging::io::load_grey(&front).unwrap();
    assert_eq!(picture.dim(), (60, 100));
    assert!(picture.iter().all(|&g| (48.0..=240.0).contains(&g)));
    // an existing front image is kept without --force
    let again = hq()
        .arg("zoom")
        .arg(&input)
        .arg("--front")
        .arg(&front)
        .output()
        .unwrap();
    assert_eq!(again.status.code(), Some(2));
}

#[test]
fn a_trained_model_is_used_and_bad_models_are_refused() {
    let dir = support::Scratch::new("hqimage-zoom", "train");
    let mut inputs = Vec::new();
    for (k, scene) in [Scene::Text, Scene::Buildings].into_iter().enumerate() {
        let p = dir.join(format!("t{k}.png"));
        imaging::io::save_grey(
            &p,
            render(scene, (96, 96), k as u64).unwrap().view(),
            imaging::io::BitDepth::Eight,
        )
        .unwrap();
        inputs.push(p);
    }
    let model = dir.join("model.bin");
    let out = hq()
        .arg("zoom-train")
        .args(&inputs)
        .arg("--out")
        .arg(&model)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let probe = dir.join("probe.png");
    imaging::io::save_grey(
        &probe,
        render(Scene::Text, (64, 64), 9).unwrap().view(),
        imaging::io::BitDepth::Eight,
    )
    .unwrap();
    let out = hq()
        .arg("zoom")
        .arg(&probe)
        .arg("--model")
        .arg(&model)
        .arg("--json")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["front"].as_array().unwrap().len(), 16);
    // a file that is not a model: exit 2; a too small training image: exit 2
    let out = hq()
        .arg("zoom")
        .arg(&probe)
        .arg("--model")
        .arg(&probe)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let tiny = dir.join("tiny.png");
    imaging::io::save_grey(
        &tiny,
        ndarray::Array2::<f32>::zeros((20, 20)).view(),
        imaging::io::BitDepth::Eight,
    )
    .unwrap();
    let out = hq()
        .arg("zoom-train")
        .arg(&tiny)
        .arg("--out")
        .arg(dir.join("m2.bin"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(!dir.join("m2.bin").exists());
}
