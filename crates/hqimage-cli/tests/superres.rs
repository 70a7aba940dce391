//! `hqimage superres`: given transforms, output grid, JSON and exit codes.

use std::path::PathBuf;
use std::process::Command;

use imaging::Transform;

mod support;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hqimage"))
}

fn scratch(name: &str) -> support::Scratch {
    support::Scratch::new("hqimage-sr", name)
}

/// Six quarter-pixel shifts (LR px) that cover the x2 grid's phases.
const SIX_SHIFTS: [(f64, f64); 6] = [
    (0.0, 0.0),
    (0.5, 0.0),
    (0.0, 0.5),
    (0.5, 0.5),
    (0.25, 0.75),
    (0.75, 0.25),
];

/// Four 48x40 frames of a scene seen at quarter-pixel shifts, with their true matrices.
fn burst(dir: &std::path::Path) -> (Vec<PathBuf>, PathBuf, imaging::Image) {
    lit_burst(dir, &[1.0; 4])
}

/// [`burst`] with frame `k`'s brightness scaled by `gains[k]` (exposure flicker).
fn lit_burst(dir: &std::path::Path, gains: &[f32; 4]) -> (Vec<PathBuf>, PathBuf, imaging::Image) {
    let hr = imaging::scenes::render(imaging::scenes::Scene::Text, (80, 96), 3).unwrap();
    let shifts = [(0.0, 0.0), (0.5, 0.0), (0.0, 0.5), (0.5, 0.5)];
    let psf = imaging::resample::Psf::Box { width: 2.0 };
    let (paths, t) = write_burst(dir, &hr, &shifts, &psf, gains);
    (paths, t, hr)
}

/// Images `hr` at x2 through `psf` with frame `k` shifted by `shifts[k]` LR px and its
/// brightness scaled by `gains[k]`; writes the frames and their `T.json`.
fn write_burst(
    dir: &std::path::Path,
    hr: &imaging::Image,
    shifts: &[(f64, f64)],
    psf: &imaging::resample::Psf,
    gains: &[f32],
) -> (Vec<PathBuf>, PathBuf) {
    let mut paths = Vec::new();
    let mut mats = Vec::new();
    for (k, (&(dx, dy), &gain)) in shifts.iter().zip(gains).enumerate() {
        // frame k LR(x) = scene seen through H_k: x_k = H_k x_ref with H_k a shift (dx, dy)
        let h = Transform::translation(dx, dy);
        let hr_h = h.rescaled(2.0).unwrap();
        let warped = imaging::warp::warp(hr.view(), &hr_h.inverse().unwrap(), hr.dim(), &Default::default())
            .unwrap()
            .image;
        let lr = imaging::resample::decimate(warped.view(), 2.0, psf)
            .unwrap()
            .mapv(|v| (v * gain).clamp(0.0, 255.0));
        let p = dir.join(format!("f{k}.png"));
        imaging::io::save_grey(&p, lr.view(), imaging::io::BitDepth::Eight).unwrap();
        paths.push(p);
        mats.push(*h.matrix());
    }
    let t = dir.join("t.json");
    std::fs::write(&t, serde_json::json!({ "matrices": mats }).to_string()).unwrap();
    (paths, t)
}

/// Runs `hqimage superres FRAMES --scale 2 --json --force --out OUT --transforms T
/// EXTRA...`, which must succeed; returns its JSON object.
fn superres_json(
    frames: &[PathBuf],
    t: &std::path::Path,
    out: &std::path::Path,
    extra: &[&str],
) -> serde_json::Value {
    let o = bin()
        .arg("superres")
        .args(frames)
        .args(["--scale", "2", "--json", "--force", "--out"])
        .arg(out)
        .arg("--transforms")
        .arg(t)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("one JSON object")
}

/// [`superres_json`] into `dir/hr.png`, and the output's RMSE against `hr` without a
/// `margin`-pixel border.
fn superres_rmse(
    frames: &[PathBuf],
    t: &std::path::Path,
    dir: &std::path::Path,
    extra: &[&str],
    hr: &imaging::Image,
    margin: usize,
) -> (serde_json::Value, f64) {
    let out = dir.join("hr.png");
    let v = superres_json(frames, t, &out, extra);
    let sr = imaging::io::load_grey(&out).unwrap();
    let (h, w) = hr.dim();
    let inner = ndarray::s![margin..h - margin, margin..w - margin];
    (
        v,
        imaging::metrics::rmse(sr.slice(inner), hr.slice(inner)).unwrap(),
    )
}

#[test]
fn superres_with_known_transforms_beats_bicubic() {
    let d = scratch("known");
    let (frames, t, hr) = burst(&d);
    let out = d.join("hr.png");
    let o = bin()
        .arg("superres")
        .args(&frames)
        .args(["--scale", "2", "--json", "--out"])
        .arg(&out)
        .arg("--transforms")
        .arg(&t)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    assert_eq!(v["width"], 96);
    assert_eq!(v["height"], 80);
    assert_eq!(v["frames"].as_array().unwrap().len(), 4);
    // given transforms: nothing registered, so no notes; a clean burst: nothing masked
    assert!(v["frames"].as_array().unwrap().iter().all(|f| {
        f.get("registration_note").is_some_and(|n| n.is_null()) && f["outlier_fraction"] == 0.0
    }));
    assert_eq!(v["solver"], "map");
    assert!(
        v["regularization"]["noise_sigma"]
            .as_f64()
            .is_some_and(|s| s > 0.0)
    );
    let sr = imaging::io::load_grey(&out).unwrap();
    let lr0 = imaging::io::load_grey(&frames[0]).unwrap();
    let bic = imaging::resample::resize(lr0.view(), 2.0, imaging::warp::Interpolation::Bicubic).unwrap();
    let inner = ndarray::s![6..74, 6..90];
    let e_sr = imaging::metrics::rmse(sr.slice(inner), hr.slice(inner)).unwrap();
    let e_bic = imaging::metrics::rmse(bic.slice(inner), hr.slice(inner)).unwrap();
    assert!(e_sr < 0.8 * e_bic, "SR {e_sr} vs bicubic {e_bic}");
}

#[test]
fn superres_thesis_l1_and_known_noise() {
    let d = scratch("solvers");
    let (frames, t, hr) = burst(&d);
    let inner = ndarray::s![6..74, 6..90];
    // the PSF given, so that each run tests its solver option alone (the estimated
    // PSF has its own test)
    for extra in [
        &["--solver", "l1", "--psf", "1"][..],
        &["--noise", "2", "--psf", "1"][..],
        &["--psf", "0.8", "--blur-field"][..],
        &["--cross-validate", "--psf", "1"][..],
    ] {
        let out = d.join("hr.png");
        let v = superres_json(&frames, &t, &out, extra);
        // blur fields only when asked for
        let estimated = extra.contains(&"--blur-field");
        assert_eq!(
            v["blur_field_explained"].as_f64().is_some(),
            estimated,
            "{extra:?}: {}",
            v["blur_field_explained"]
        );
        if extra[0] == "--noise" {
            assert_eq!(v["regularization"]["noise_sigma"], 2.0);
        } else if extra[0] == "--cross-validate" {
            let r = &v["regularization"];
            assert_eq!(r["cross_validation"]["folds"], 4, "{r}");
            assert!(r["cross_validation"]["trials"].as_u64().is_some_and(|t| t >= 3));
            assert!(r["btv_constant"].as_f64().is_some_and(|c| c > 0.0));
        } else if extra[0] == "--psf" {
            for f in v["frames"].as_array().unwrap() {
                let r = f["blur_sigma_range"].as_array().expect("blur range per frame");
                let (lo, hi) = (r[0].as_f64().unwrap(), r[1].as_f64().unwrap());
                assert!(0.4 <= lo && lo <= hi && hi <= 1.3, "blur range {lo}..{hi}");
            }
        } else {
            assert_eq!(v["solver"], "l1");
            assert!(v["regularization"].is_null());
        }
        let sr = imaging::io::load_grey(&out).unwrap();
        let lr0 = imaging::io::load_grey(&frames[0]).unwrap();
        let bic = imaging::resample::resize(lr0.view(), 2.0, imaging::warp::Interpolation::Bicubic).unwrap();
        let e_sr = imaging::metrics::rmse(sr.slice(inner), hr.slice(inner)).unwrap();
        let e_bic = imaging::metrics::rmse(bic.slice(inner), hr.slice(inner)).unwrap();
        assert!(e_sr < 0.8 * e_bic, "{extra:?}: SR {e_sr} vs bicubic {e_bic}");
    }
}

#[test]
fn superres_estimates_the_psf_by_default() {
    // a point-sampled burst (no blur at all, as naive simulators make them) of the
    // foliage scene: the former fixed default PSF (sigma 1 HR px) over-sharpens it
    let d = scratch("blind-psf");
    let hr = imaging::scenes::render(imaging::scenes::Scene::Foliage, (128, 160), 5).unwrap();
    let shifts = SIX_SHIFTS;
    let (frames, t) = write_burst(&d, &hr, &shifts, &imaging::resample::Psf::None, &[1.0; 6]);
    let inner = ndarray::s![8..120, 8..152];
    let run = |extra: &[&str]| superres_rmse(&frames, &t, &d, extra, &hr, 8);
    let (v, e_auto) = run(&[]);
    let psf = &v["psf"];
    assert_eq!(psf["source"], "estimated", "{psf}");
    let used = psf["sigma"].as_f64().unwrap();
    // 0.7 of the fit, itself at most 1.3 times the sharpest textured tile's
    let bounded = |p: &serde_json::Value| {
        let total = p["estimated_total_sigma"].as_f64().unwrap();
        p["sharpest_tile_sigma"]
            .as_f64()
            .map_or(total, |t| total.min(1.3 * t))
    };
    assert!((used - 0.7 * bounded(psf)).abs() < 1e-9 && used <= 0.4, "{psf}");
    let (vf, _) = run(&["--psf", "auto:0.5"]);
    let half = vf["psf"]["sigma"].as_f64().unwrap();
    assert!((half - 0.5 * bounded(&vf["psf"])).abs() < 1e-9);
    let (v1, e_fixed) = run(&["--psf", "1"]);
    assert_eq!(v1["psf"], serde_json::json!({"sigma": 1.0, "source": "given"}));
    let lr0 = imaging::io::load_grey(&frames[0]).unwrap();
    let bic = imaging::resample::resize(lr0.view(), 2.0, imaging::warp::Interpolation::Bicubic).unwrap();
    let e_bic = imaging::metrics::rmse(bic.slice(inner), hr.slice(inner)).unwrap();
    println!("estimated PSF {psf}: {e_auto:.2}, sigma 1: {e_fixed:.2}, bicubic {e_bic:.2}");
    assert!(e_auto < 0.7 * e_bic, "estimated {e_auto} vs bicubic {e_bic}");
    assert!(e_auto < 0.8 * e_fixed, "estimated {e_auto} vs sigma 1 {e_fixed}");
}

#[test]
fn superres_compensates_exposure_flicker_by_default() {
    let d = scratch("flicker");
    // below 1, so that no pixel clips (a clipped frame is no longer a gain times the scene)
    let gains = [1.0, 0.85, 0.93, 0.8];
    let (frames, t, hr) = lit_burst(&d, &gains);
    let run = |extra: &[&str]| superres_rmse(&frames, &t, &d, extra, &hr, 6);
    let (v, e_default) = run(&[]);
    let (v_off, e_off) = run(&["--no-illumination"]);
    for (k, f) in v["frames"].as_array().unwrap().iter().enumerate() {
        if k == 0 {
            assert!(f["gain_range"].is_null());
            continue;
        }
        let r = f["gain_range"].as_array().expect("a fitted gain per frame");
        let (lo, hi) = (r[0].as_f64().unwrap(), r[1].as_f64().unwrap());
        let g = gains[k] as f64;
        assert!(
            lo > g - 0.04 && hi < g + 0.04,
            "frame {k}: gain {g}, fitted {lo}..{hi}"
        );
    }
    assert!(v_off["frames"][1]["gain_range"].is_null());
    // measured 34.5 vs 39.9 grey levels
    assert!(e_default < 0.9 * e_off, "compensated {e_default} vs not {e_off}");
}

#[test]
fn superres_bad_usage_exits_2() {
    let d = scratch("bad");
    let (frames, _t, _) = burst(&d);
    let out = d.join("hr.png");
    let run = |extra: &[&str]| {
        bin()
            .arg("superres")
            .args(&frames)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
            .status
            .code()
    };
    assert_eq!(run(&["--scale", "1"]), Some(2));
    assert_eq!(run(&["--scale", "2", "--reference", "9"]), Some(2));
    assert_eq!(run(&["--scale", "2", "--noise", "-1"]), Some(2));
    assert_eq!(run(&["--scale", "2", "--solver", "l1", "--noise", "1"]), Some(2));
    assert_eq!(
        run(&["--scale", "2", "--solver", "l1", "--cross-validate"]),
        Some(2)
    );
    assert_eq!(run(&["--scale", "2", "--solver", "magic"]), Some(2));
    assert_eq!(run(&["--scale", "2", "--psf", "0"]), Some(2));
    assert_eq!(run(&["--scale", "2", "--psf", "nan"]), Some(2));
    assert_eq!(run(&["--scale", "2", "--psf", "wide"]), Some(2));
    assert_eq!(run(&["--scale", "2", "--psf", "auto:1.5"]), Some(2));
    let bad = d.join("bad.json");
    std::fs::write(&bad, r#"{"matrices": [[[1,0,0],[0,1,0],[0,0,1]]]}"#).unwrap();
    assert_eq!(
        run(&["--scale", "2", "--transforms", bad.to_str().unwrap()]),
        Some(2)
    );
    assert!(!out.exists());
    // frames too small for the blind PSF estimate are bad input, not a failure
    let tiny: Vec<_> = (0..3)
        .map(|k| {
            let p = d.join(format!("tiny{k}.png"));
            let img = imaging::scenes::render(imaging::scenes::Scene::Mixed, (32, 32), k).unwrap();
            let crop = img.slice(ndarray::s![k as usize..k as usize + 12, ..12]);
            imaging::io::save_grey(&p, crop, imaging::io::BitDepth::Eight).unwrap();
            p
        })
        .collect();
    let code = bin()
        .arg("superres")
        .args(&tiny)
        .args(["--scale", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap()
        .status
        .code();
    assert_eq!(code, Some(2));
    assert!(!out.exists());
}

#[test]
fn superres_weighs_the_model_against_translations_on_aliased_bursts() {
    // a point-sampled (aliased) burst moved by shifts only, registered by the CLI
    let d = scratch("motion-model");
    let hr = imaging::scenes::render(imaging::scenes::Scene::Foliage, (128, 160), 6).unwrap();
    let shifts = [(0.0, 0.0), (0.5, 0.25), (0.25, 0.5), (0.75, 0.75), (1.25, 0.5)];
    let (frames, _) = write_burst(&d, &hr, &shifts, &imaging::resample::Psf::None, &[1.0; 5]);
    let run = |extra: &[&str]| -> serde_json::Value {
        let o = bin()
            .arg("superres")
            .args(&frames)
            .args(["--scale", "2", "--json", "--force", "--out"])
            .arg(d.join("hr.png"))
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).expect("one JSON object")
    };
    let v = run(&[]);
    let c = &v["motion_comparisons"][0];
    assert_eq!(c["model"], "translation", "{c}");
    // shifts only: the registrations' residuals do not rule translations out
    assert!(c["residual_ratio"].as_f64().unwrap() < 1.5, "{c}");
    let (given, shift) = (
        c["misfit"].as_f64().unwrap(),
        c["simpler_misfit"].as_f64().unwrap(),
    );
    assert!(given.is_finite() && shift.is_finite(), "{c}");
    assert_eq!(c["kept_simpler"].as_bool().unwrap(), shift < given, "{c}");
    // the translations' solve had the registration's budget at most
    let iterations = |key: &str| c[key].as_u64().unwrap();
    assert!(
        iterations("simpler_iterations") <= iterations("iterations"),
        "{c}"
    );
    // a similarity is weighed only when translations lost
    let made = v["motion_comparisons"].as_array().unwrap().len();
    assert_eq!(made, if shift < given { 1 } else { 2 }, "{v}");
    // the kept frames' transforms are translations exactly when translations won
    let linear_is_identity = v["frames"].as_array().unwrap().iter().all(|f| {
        let m = &f["matrix"];
        let at = |i: usize, j: usize| m[i][j].as_f64().unwrap();
        (at(0, 0) - 1.0).abs() < 1e-12 && at(0, 1).abs() < 1e-12 && at(1, 0).abs() < 1e-12
    });
    if shift < given {
        assert!(linear_is_identity, "{v}");
    }
    for off in [
        &["--keep-model"][..],
        &["--no-refine"],
        &["--model", "translation"],
    ] {
        assert_eq!(run(off)["motion_comparisons"], serde_json::json!([]), "{off:?}");
    }
}

#[test]
fn superres_counts_the_jpeg_compression_error_as_noise() {
    let d = scratch("jpeg");
    let hr = imaging::scenes::render(imaging::scenes::Scene::Buildings, (128, 128), 4).unwrap();
    let shifts = SIX_SHIFTS;
    let psf = imaging::resample::Psf::Gaussian { sigma: 1.0 };
    let (pngs, t) = write_burst(&d, &hr, &shifts, &psf, &[1.0; 6]);
    // each frame as a JPEG file, and the very pixels it decodes to as a PNG file
    let (mut jpegs, mut copies) = (Vec::new(), Vec::new());
    for (k, p) in pngs.iter().enumerate() {
        let lr = imaging::io::load_grey(p).unwrap();
        let noisy = imaging::noise::add_gaussian_noise(lr.view(), 1.5, k as u64).unwrap();
        let bytes = imaging::io::encode_grey_jpeg(noisy.view(), 70).unwrap();
        let (j, c) = (d.join(format!("j{k}.jpg")), d.join(format!("c{k}.png")));
        std::fs::write(&j, &bytes).unwrap();
        let decoded = imaging::io::load_grey(&j).unwrap();
        imaging::io::save_grey(&c, decoded.view(), imaging::io::BitDepth::Eight).unwrap();
        jpegs.push(j);
        copies.push(c);
    }
    let args = ["--psf", "1.0"];
    let (vj, ej) = superres_rmse(&jpegs, &t, &d, &args, &hr, 8);
    // the same pixels without the file's table: the steps are found in the pixels
    let (vc, ec) = superres_rmse(&copies, &t, &d, &args, &hr, 8);
    // the sensor noise alone, as a user who knows it would give it
    let (_, en) = superres_rmse(&jpegs, &t, &d, &["--psf", "1.0", "--noise", "1.5"], &hr, 8);
    assert_eq!(vj["jpeg"]["frames"], 6);
    assert!(vj["jpeg"]["rms_step"].as_f64().is_some_and(|s| s > 1.0));
    assert!(vc["jpeg"].is_null());
    let noise = |v: &serde_json::Value| v["regularization"]["noise_sigma"].as_f64().unwrap();
    let (nj, nc) = (noise(&vj), noise(&vc));
    assert!(
        nj > 2.0 && (nc / nj - 1.0).abs() < 0.25,
        "noise: JPEG files {nj}, PNG copies {nc}"
    );
    assert!(
        ej < 0.95 * en && ec < 0.95 * en,
        "JPEG files {ej}, PNG copies {ec}, --noise 1.5 {en}"
    );
    // the copies cut 3 rows and 5 columns in, as a burst cut out of decoded
    // photographs is: the blocks no longer start at the frames' origin (the shifts
    // stay the same, the truth moves by the scale times the cut)
    let (dy, dx) = (3, 5);
    let cut: Vec<PathBuf> = copies
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let img = imaging::io::load_grey(c).unwrap();
            let p = d.join(format!("x{k}.png"));
            let part = img.slice(ndarray::s![dy.., dx..]).to_owned();
            imaging::io::save_grey(&p, part.view(), imaging::io::BitDepth::Eight).unwrap();
            p
        })
        .collect();
    let hr_cut = hr.slice(ndarray::s![2 * dy.., 2 * dx..]).to_owned();
    let (vx, ex) = superres_rmse(&cut, &t, &d, &args, &hr_cut, 8);
    let (_, enx) = superres_rmse(&cut, &t, &d, &["--psf", "1.0", "--noise", "1.5"], &hr_cut, 8);
    let nx = noise(&vx);
    assert!((nx / nc - 1.0).abs() < 0.1, "noise: cut copies {nx}, copies {nc}");
    assert!(ex < 0.95 * enx, "cut copies {ex}, with --noise 1.5 {enx}");
}
