//! `hqimage register`: the JSON contract, the `x_mov = H x_ref` convention and exit codes.

use std::path::{Path, PathBuf};
use std::process::Command;

use imaging::Transform;
use imaging::warp::{WarpOptions, warp};

mod support;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hqimage"))
}

fn scratch(name: &str) -> support::Scratch {
    support::Scratch::new("hqimage-reg", name)
}

/// A reference and a moving image with `x_mov = H x_ref`, written as 8-bit PNGs.
fn pair(dir: &Path, h: &Transform) -> (PathBuf, PathBuf) {
    let scene = imaging::scenes::render(imaging::scenes::Scene::Mixed, (192, 192), 5).unwrap();
    let scene = imaging::blur::gaussian_blur(scene.view(), 1.0).unwrap();
    let crop = |t: &Transform| {
        // view(x) = scene(t x + 32): a 128x128 window well inside the scene
        let m = Transform::translation(32.0, 32.0).compose(t);
        warp(scene.view(), &m, (128, 128), &WarpOptions::default())
            .unwrap()
            .image
    };
    let r = crop(&Transform::identity());
    let m = crop(&h.inverse().unwrap());
    let (pr, pm) = (dir.join("ref.png"), dir.join("mov.png"));
    imaging::io::save_grey(&pr, r.view(), imaging::io::BitDepth::Eight).unwrap();
    imaging::io::save_grey(&pm, m.view(), imaging::io::BitDepth::Eight).unwrap();
    (pr, pm)
}

#[test]
fn json_has_the_contract_keys_and_the_true_matrix() {
    let d = scratch("json");
    let truth = Transform::affine(1.01, -0.02, 0.015, 0.99, 2.5, -1.25).about_point(63.5, 63.5);
    let (r, m) = pair(&d, &truth);
    let warped = d.join("warped.png");
    let o = bin()
        .args([
            "register",
            r.to_str().unwrap(),
            m.to_str().unwrap(),
            "--json",
            "--warped",
        ])
        .arg(&warped)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is one JSON object");
    for key in ["matrix", "model", "method", "iterations", "converged", "time_ms"] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["model"], "affine");
    assert_eq!(v["method"], "phase");
    let mut mat = [[0.0; 3]; 3];
    for (i, row) in mat.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = v["matrix"][i][j].as_f64().unwrap();
        }
    }
    let est = Transform::from_matrix(mat).unwrap();
    let e = imaging::metrics::mean_shift_error(&est, &truth, 128, 128).unwrap();
    assert!(e < 0.1, "eps_ms {e}");
    assert!(imaging::io::load_grey(&warped).unwrap().dim() == (128, 128));
}

#[test]
fn exit_codes() {
    let d = scratch("codes");
    let (r, m) = pair(&d, &Transform::translation(1.0, 0.5));
    let small = d.join("small.png");
    imaging::io::save_grey(
        &small,
        imaging::Image::from_elem((10, 10), 9.0).view(),
        imaging::io::BitDepth::Eight,
    )
    .unwrap();
    let flat = d.join("flat.png");
    imaging::io::save_grey(
        &flat,
        imaging::Image::from_elem((128, 128), 90.0).view(),
        imaging::io::BitDepth::Eight,
    )
    .unwrap();
    let code = |args: &[&Path], extra: &[&str]| {
        bin()
            .arg("register")
            .args(args)
            .args(extra)
            .output()
            .unwrap()
            .status
            .code()
    };
    // unreadable input, an image too small, a method that cannot do the model: usage (2)
    assert_eq!(code(&[&r, &d.join("missing.png")], &[]), Some(2));
    assert_eq!(code(&[&r, &small], &[]), Some(2));
    // images of different sizes are a valid pair: a crop of the moving view
    let crop = d.join("crop.png");
    let mov = imaging::io::load_grey(&m).unwrap();
    imaging::io::save_grey(
        &crop,
        mov.slice(ndarray::s![10..110, 4..100]).view(),
        imaging::io::BitDepth::Eight,
    )
    .unwrap();
    assert_eq!(code(&[&r, &crop], &[]), Some(0));
    assert_eq!(
        code(&[&r, &m], &["--method", "fmt", "--model", "affine"]),
        Some(2)
    );
    assert_eq!(code(&[&r, &m], &["--model", "bogus"]), Some(2));
    // a constant image cannot be registered: processing failure (1)
    assert_eq!(code(&[&r, &flat], &[]), Some(1));
    // the homography alias is accepted
    assert_eq!(code(&[&r, &m], &["--model", "homography", "--json"]), Some(0));
}
