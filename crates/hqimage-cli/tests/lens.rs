//! `hqimage lens`: calibration from a CSV of simulated focus sweeps, planning against
//! the simulator's known lens, safe outputs and exit codes.

use std::path::Path;
use std::process::Command;

use zoomlens_calib::lens::ThinLensZoom;
use zoomlens_calib::target::{CaptureConfig, render_capture};

mod support;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_hqimage"));
    c.arg("lens");
    c
}

fn scratch(name: &str) -> support::Scratch {
    support::Scratch::new("hqimage-lens", name)
}

/// Writes focus sweeps (7 captures, 12 steps apart) of the lens at `distances` x
/// `zooms` as PNGs and their CSV (with a `lens` column); returns the CSV rows.
fn write_sweeps(
    dir: &Path,
    lens: &ThinLensZoom,
    index: usize,
    distances: &[f64],
    zooms: &[f64],
) -> Vec<String> {
    let mut rows = Vec::new();
    for &d in distances {
        for &z in zooms {
            let sharp = lens.focus_position(z, d).unwrap();
            let start = (sharp - 36.0 + 4.0).round();
            for k in 0..7 {
                let t = start + 12.0 * k as f64;
                let cfg = CaptureConfig {
                    dim: (150, 200),
                    seed: rows.len() as u64 + 1,
                    ..CaptureConfig::default()
                };
                let img = render_capture(lens, &cfg, d, z, t).unwrap();
                let name = format!("l{index}_d{d}_z{z}_t{t}.png");
                imaging::io::save_grey(dir.join(&name), img.view(), imaging::io::BitDepth::Eight).unwrap();
                rows.push(format!("{name},{d},{z},{t},{index}"));
            }
        }
    }
    rows
}

fn write_csv(path: &Path, rows: &[String]) {
    let mut text = String::from("file,distance,zoom,focus,lens\n");
    for r in rows {
        text.push_str(r);
        text.push('\n');
    }
    std::fs::write(path, text).unwrap();
}

fn json(out: &std::process::Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn calibrates_and_plans_against_the_known_lenses() {
    let dir = scratch("plan");
    let (wide, tele) = (ThinLensZoom::default(), ThinLensZoom::tele());
    let zooms = [0.0, 250.0, 500.0, 750.0, 1000.0];
    let mut rows = write_sweeps(&dir, &wide, 0, &[1.5, 2.5, 4.0], &zooms);
    rows.extend(write_sweeps(&dir, &tele, 1, &[1.5, 2.5, 4.0], &zooms));
    let csv = dir.join("captures.csv");
    write_csv(&csv, &rows);
    let cal = dir.join("cal.json");
    let v = json(
        &bin()
            .arg("calibrate")
            .arg(&csv)
            .arg("--out")
            .arg(&cal)
            .arg("--json")
            .output()
            .unwrap(),
    );
    assert_eq!(v["captures"], 210);
    assert_eq!(v["lenses"].as_array().unwrap().len(), 2);
    let max_m = v["lenses"][0]["max_magnification"].as_f64().unwrap();
    let truth = wide.relative_magnification(1.5, 1000.0).unwrap();
    assert!((max_m / truth - 1.0).abs() < 0.005, "{max_m} vs {truth}");
    let coupling = v["couplings"][0][0]["magnification"].as_f64().unwrap();
    let m0 = |l: &ThinLensZoom| {
        l.magnification(1.5, 0.0, l.focus_position(0.0, 1.5).unwrap())
            .unwrap()
    };
    assert!(
        (coupling / (m0(&tele) / m0(&wide)) - 1.0).abs() < 0.005,
        "coupling {coupling}"
    );

    // from the wide lens at zoom 100 focused on 2 m: 1.8x and 5x
    let (d, z) = (2.0, 100.0);
    let t = wide.focus_position(z, d).unwrap();
    let here = wide.magnification(d, z, t).unwrap();
    for (m, lens_index) in [(1.8, 0), (5.0, 1)] {
        let v = json(
            &bin()
                .arg("plan")
                .arg(&cal)
                .args(["--zoom", &z.to_string(), "--focus", &t.to_string()])
                .args(["--magnification", &m.to_string(), "--json"])
                .output()
                .unwrap(),
        );
        assert_eq!(v["lens"], lens_index);
        let dist = v["distance"].as_f64().unwrap();
        assert!((dist / d - 1.0).abs() < 0.05, "distance {dist}");
        let lens = if lens_index == 0 { &wide } else { &tele };
        let (zf, tf) = (v["zoom"].as_f64().unwrap(), v["focus"].as_f64().unwrap());
        let reached = lens.magnification(d, zf, tf).unwrap() / here;
        assert!((reached / m - 1.0).abs() < 0.015, "asked {m}, reached {reached}");
        // in focus: the defocus disc adds at most a few tenths of a pixel of blur
        let blur = lens.blur_px(d, zf, tf).unwrap();
        assert!(
            blur < 0.65,
            "focus {tf} vs {}: blur {blur} px",
            lens.focus_position(zf, d).unwrap()
        );
    }
    // beyond both lenses: exit 1 and a message naming the reachable range
    let out = bin()
        .arg("plan")
        .arg(&cal)
        .args([
            "--zoom",
            "100",
            "--focus",
            &t.to_string(),
            "--magnification",
            "50",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("reach"));
}

#[test]
fn bad_input_keeps_files_and_gives_clear_errors() {
    let dir = scratch("bad");
    let lens = ThinLensZoom::default();
    let rows = write_sweeps(&dir, &lens, 0, &[2.0], &[0.0, 500.0]);
    let csv = dir.join("captures.csv");
    write_csv(&csv, &rows);
    let cal = dir.join("cal.json");
    // `calibrate CSV --out OUT [--force]`: exit code and stderr
    let calibrate = |csv: &Path, out: &Path, force: bool| {
        let mut c = bin();
        c.arg("calibrate").arg(csv).arg("--out").arg(out);
        if force {
            c.arg("--force");
        }
        let o = c.output().unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    // an existing output is not replaced without --force
    std::fs::write(&cal, b"keep").unwrap();
    assert_eq!(calibrate(&csv, &cal, false).0, Some(2));
    assert_eq!(std::fs::read(&cal).unwrap(), b"keep");
    // the CSV itself is never the output
    assert_eq!(calibrate(&csv, &csv, true).0, Some(2));
    // a header without the required columns, a missing file, a non-number
    let bad = dir.join("bad.csv");
    let x = dir.join("x.json");
    std::fs::write(&bad, "file,zoom,focus\na.png,0,20\n").unwrap();
    let (code, msg) = calibrate(&bad, &x, false);
    assert_eq!(code, Some(2));
    assert!(msg.contains("distance"), "{msg}");
    for text in [
        "file,distance,zoom,focus\nmissing.png,2,0,20\n",
        "file,distance,zoom,focus\na.png,two,0,20\n",
    ] {
        std::fs::write(&bad, text).unwrap();
        assert_eq!(calibrate(&bad, &x, false).0, Some(2), "{text}");
    }
    // sweeps that stop short of the sharp setting: processing failure, no output left
    let short: Vec<String> = rows
        .iter()
        .filter(|r| {
            let f: Vec<f64> = r.split(',').skip(1).take(3).map(|v| v.parse().unwrap()).collect();
            f[2] < lens.focus_position(f[1], f[0]).unwrap() - 12.0
        })
        .cloned()
        .collect();
    write_csv(&bad, &short);
    let (code, msg) = calibrate(&bad, &x, false);
    assert_eq!(code, Some(1), "{msg}");
    assert!(msg.contains("sweep"), "{msg}");
    assert!(!x.exists());
    // plan with something that is not a calibration
    let out = bin()
        .arg("plan")
        .arg(&csv)
        .args(["--zoom", "0", "--focus", "30", "--magnification", "2"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        std::fs::read_dir(&dir).unwrap().all(|e| !e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .contains("partial"))
    );
}
