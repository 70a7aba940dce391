//! End-to-end tests of the `hqimage` binary: exit codes and safe output writing.

use std::path::{Path, PathBuf};
use std::process::Command;

mod support;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hqimage"))
}

/// A fresh scratch directory per test.
fn scratch(name: &str) -> support::Scratch {
    support::Scratch::new("hqimage-cli", name)
}

/// Writes a textured 8-bit colour PNG of 80 x 60 pixels.
fn photo(dir: &Path) -> PathBuf {
    let img = ndarray::Array3::from_shape_fn((60, 80, 3), |(y, x, c)| {
        (128.0 + 90.0 * ((x as f32) * 0.3 + (c as f32)).sin() * ((y as f32) * 0.2).cos()).clamp(0.0, 255.0)
    });
    let p = dir.join("photo.png");
    imaging::io::save_color(&p, img.view(), imaging::io::BitDepth::Eight).unwrap();
    p
}

#[test]
fn degrade_writes_the_decimated_image() {
    let d = scratch("degrade");
    let input = photo(&d);
    let out = d.join("out.png");
    let st = bin()
        .arg("degrade")
        .args([input.to_str().unwrap(), out.to_str().unwrap()])
        .args([
            "--blur",
            "1.0",
            "--decimate",
            "2",
            "--noise",
            "2",
            "--illum",
            "0.5",
            "--grey",
        ])
        .status()
        .unwrap();
    assert!(st.success());
    let img = imaging::io::load_grey(&out).unwrap();
    assert_eq!(img.dim(), (30, 40));
    // no temporary file is left behind
    let names: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
}

#[test]
fn degrade_refuses_to_overwrite_without_force() {
    let d = scratch("overwrite");
    let input = photo(&d);
    let out = d.join("existing.png");
    std::fs::write(&out, b"keep me").unwrap();
    let o = bin()
        .arg("degrade")
        .args([input.to_str().unwrap(), out.to_str().unwrap(), "--noise", "3"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    assert_eq!(std::fs::read(&out).unwrap(), b"keep me");
    let st = bin()
        .arg("degrade")
        .args([
            input.to_str().unwrap(),
            out.to_str().unwrap(),
            "--noise",
            "3",
            "--force",
        ])
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(imaging::io::load_color(&out).unwrap().dim(), (60, 80, 3));
}

#[test]
fn degrade_never_writes_its_input() {
    let d = scratch("input");
    let input = photo(&d);
    let before = std::fs::read(&input).unwrap();
    let o = bin()
        .arg("degrade")
        .args([input.to_str().unwrap(), input.to_str().unwrap(), "--force"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(&input).unwrap(), before);
}

#[test]
fn bad_usage_and_unreadable_input_exit_2() {
    let d = scratch("bad");
    let input = photo(&d);
    let out = d.join("o.png");
    for args in [
        vec![
            d.join("missing.png").to_str().unwrap().to_string(),
            out.to_str().unwrap().to_string(),
        ],
        vec![
            input.to_str().unwrap().to_string(),
            out.to_str().unwrap().to_string(),
            "--decimate".into(),
            "-1".into(),
        ],
        vec![
            input.to_str().unwrap().to_string(),
            out.to_str().unwrap().to_string(),
            "--jpeg".into(),
            "0".into(),
        ],
        vec![
            input.to_str().unwrap().to_string(),
            out.to_str().unwrap().to_string(),
            "--transform".into(),
            "1,2,3".into(),
        ],
    ] {
        let o = bin().arg("degrade").args(&args).output().unwrap();
        assert_eq!(
            o.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(!out.exists());
    }
    let o = bin().arg("no-such-command").output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}
