//! Calibrates the simulator's 18–55 mm lens from focus sweeps of a checkerboard and
//! prints the measured profiles against the truth.
//!
//! `cargo run --release -p zoomlens-calib --example synthetic_calibration [STEP]`
//!
//! `STEP`: the focus sweep's spacing in motor steps (default 12; one step is a
//! 0.125 px defocus disc). The 9-capture sweeps sit off-centre around the sharp
//! setting.

use zoomlens_calib::calibration::{CalibrationConfig, Capture, calibrate};
use zoomlens_calib::lens::ThinLensZoom;
use zoomlens_calib::target::{CaptureConfig, render_capture};

fn main() -> Result<(), zoomlens_calib::Error> {
    let lens = ThinLensZoom::default();
    let distances = [1.0, 1.5, 2.0, 3.0, 4.0];
    let zooms: Vec<f64> = (0..7).map(|k| k as f64 * 1000.0 / 6.0).collect();
    let mut captures = Vec::new();
    let step: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(12.0);
    let mut seed = 0;
    for &d in &distances {
        for &zoom in &zooms {
            // a sweep of 9 positions `step` apart around the sharp one, off-centre
            let sharp = lens.focus_position(zoom, d)?;
            let start = (sharp - 4.0 * step + 0.37 * step).round();
            for k in 0..9 {
                let focus = start + step * k as f64;
                seed += 1;
                let cfg = CaptureConfig {
                    seed,
                    ..CaptureConfig::default()
                };
                let image = render_capture(&lens, &cfg, d, zoom, focus)?;
                captures.push(Capture {
                    distance_m: d,
                    zoom,
                    focus,
                    image,
                });
            }
        }
    }
    let t = std::time::Instant::now();
    let cal = calibrate(&captures, &CalibrationConfig::default())?;
    eprintln!(
        "calibrated {} captures in {:.2} s",
        captures.len(),
        t.elapsed().as_secs_f64()
    );
    let (mut em, mut ef) = (0.0f64, 0.0f64);
    for s in &cal.samples {
        em += (s.magnification / lens.relative_magnification(s.distance_m, s.zoom)? - 1.0).powi(2);
        ef += (s.focus - lens.focus_position(s.zoom, s.distance_m)?).powi(2);
    }
    let n = cal.samples.len() as f64;
    let unconverged = cal.samples.iter().filter(|s| !s.converged).count();
    println!("unconverged samples: {unconverged}");
    println!(
        "RMS: magnification {:.3} %, focus {:.2} steps",
        100.0 * (em / n).sqrt(),
        (ef / n).sqrt()
    );
    println!("distance zoom | M measured  M true  rel.err% | F measured F true err");
    for s in &cal.samples {
        let m_true = lens.relative_magnification(s.distance_m, s.zoom)?;
        let f_true = lens.focus_position(s.zoom, s.distance_m)?;
        println!(
            "{:4.1} {:6.1} | {:8.5} {:8.5} {:+7.3} | {:8.2} {:8.2} {:+6.2}",
            s.distance_m,
            s.zoom,
            s.magnification,
            m_true,
            100.0 * (s.magnification / m_true - 1.0),
            s.focus,
            f_true,
            s.focus - f_true
        );
    }
    Ok(())
}
