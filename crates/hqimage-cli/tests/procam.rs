//! `hqimage procam`: centres CSV against a known lattice, restoration, JSON, safe
//! outputs and exit codes.

use std::path::Path;
use std::process::Command;

use procam::Centre;
use procam::accuracy::centre_accuracy;
use procam::reformation::{Capture, ReformationConfig, simulate};

mod support;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_hqimage"));
    c.arg("procam");
    c
}

fn scratch(name: &str) -> support::Scratch {
    support::Scratch::new("hqimage-procam", name)
}

/// A capture of a display with blocks and a ramp, 5 camera pixels per projector pixel.
fn capture(cfg: &ReformationConfig, gain: f32) -> Capture {
    let display = ndarray::Array2::from_shape_fn((60, 80), |(j, i)| {
        gain * (70.0 + if (i / 9 + j / 7) % 2 == 0 { 60.0 } else { 0.0 } + 1.5 * i as f32)
    });
    simulate(display.view(), None, cfg).unwrap()
}

fn read_csv(p: &Path) -> Vec<Centre> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("x,y,i,j"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Centre {
                x: f[0].parse().unwrap(),
                y: f[1].parse().unwrap(),
                i: f[2].parse().unwrap(),
                j: f[3].parse().unwrap(),
            }
        })
        .collect()
}

#[test]
fn grey_capture_gives_centres_and_a_restored_image() {
    let dir = scratch("grey");
    let cfg = ReformationConfig::default();
    let cap = capture(&cfg, 1.0);
    let input = dir.join("captured.png");
    imaging::io::save_grey(&input, cap.captured.view(), imaging::io::BitDepth::Eight).unwrap();
    let (out, csv) = (dir.join("restored.png"), dir.join("centers.csv"));
    let o = bin()
        .args([
            input.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--centers".as_ref(),
            csv.as_os_str(),
            "--json".as_ref(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let found = read_csv(&csv);
    assert_eq!(v["centers"].as_u64(), Some(found.len() as u64));
    assert_eq!(v["channels"].as_u64(), Some(1));
    assert!((v["period"].as_f64().unwrap() - 5.0).abs() < 0.1, "{v}");
    let acc = centre_accuracy(&found, &cap.centres, cfg.camera_dim, 8.0, 2.0).unwrap();
    assert!(
        acc.detection_rate() > 0.98 && acc.rmse < 0.15 && acc.index_consistency == 1.0,
        "{acc:?}"
    );
    assert!(found.iter().all(|c| c.i >= 0 && c.j >= 0));
    let restored = imaging::io::load_grey(&out).unwrap();
    assert_eq!(restored.dim(), cap.captured.dim());
    let e = |a: &imaging::Image| imaging::metrics::rmse(a.view(), cap.ideal.view()).unwrap();
    assert!(e(&restored) < 0.3 * e(&cap.captured));
    // no temporary files left beside the outputs
    let names: Vec<String> = std::fs::read_dir(&*dir)
        .unwrap()
        .map(|d| d.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 3, "{names:?}");
}

#[test]
fn colour_capture_keeps_its_channels() {
    let dir = scratch("colour");
    let cfg = ReformationConfig::default();
    let planes: Vec<Capture> = [1.0, 0.8, 0.5].iter().map(|&g| capture(&cfg, g)).collect();
    let (h, w) = cfg.camera_dim;
    let rgb = ndarray::Array3::from_shape_fn((h, w, 3), |(y, x, c)| planes[c].captured[[y, x]]);
    let input = dir.join("captured.png");
    imaging::io::save_color(&input, rgb.view(), imaging::io::BitDepth::Eight).unwrap();
    let out = dir.join("restored.png");
    let o = bin()
        .args([
            input.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--virtualize".as_ref(),
            "2".as_ref(),
            "--json".as_ref(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["channels"].as_u64(), Some(3));
    assert_eq!(v["ambient"].as_array().map(Vec::len), Some(3));
    let restored = imaging::io::load_color(&out).unwrap();
    assert_eq!(restored.dim(), (h, w, 3));
    let blue = restored.index_axis(ndarray::Axis(2), 2).to_owned();
    let e = |a: &imaging::Image| imaging::metrics::rmse(a.view(), planes[2].ideal.view()).unwrap();
    assert!(e(&blue) < 0.3 * e(&planes[2].captured));
}

#[test]
fn outputs_are_safe_and_failures_have_exit_codes() {
    let dir = scratch("safety");
    let cap = capture(&ReformationConfig::default(), 1.0);
    let input = dir.join("captured.png");
    imaging::io::save_grey(&input, cap.captured.view(), imaging::io::BitDepth::Eight).unwrap();
    let before = std::fs::read(&input).unwrap();
    // the input as output: refused, input untouched
    let o = bin()
        .args([
            input.as_os_str(),
            "--out".as_ref(),
            input.as_os_str(),
            "--force".as_ref(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(&input).unwrap(), before);
    // an existing output without --force: refused, left as it was
    let out = dir.join("restored.png");
    std::fs::write(&out, b"keep").unwrap();
    let o = bin()
        .args([input.as_os_str(), "--out".as_ref(), out.as_os_str()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(&out).unwrap(), b"keep");
    // bad options
    for bad in [["--virtualize", "0"], ["--texture", "1.5"]] {
        let o = bin()
            .args([
                input.as_os_str(),
                "--out".as_ref(),
                dir.join("x.png").as_os_str(),
                bad[0].as_ref(),
                bad[1].as_ref(),
            ])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{bad:?}");
    }
    // no projected lattice: processing failure, nothing written
    let flat = dir.join("flat.png");
    imaging::io::save_grey(
        &flat,
        ndarray::Array2::from_elem((64, 64), 90.0f32).view(),
        imaging::io::BitDepth::Eight,
    )
    .unwrap();
    let none = dir.join("none.png");
    let o = bin()
        .args([flat.as_os_str(), "--out".as_ref(), none.as_os_str()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!none.exists());
    // unreadable input
    let o = bin()
        .args([
            dir.join("missing.png").as_os_str(),
            "--out".as_ref(),
            none.as_os_str(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}
