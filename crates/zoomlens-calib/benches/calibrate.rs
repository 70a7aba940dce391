//! `cargo bench -p zoomlens-calib`: the magnification of one capture pair, and the
//! calibration of a lens from 105 captures (3 distances x 5 zoom positions x 7-capture
//! focus sweeps, 320 x 240).

use criterion::{Criterion, criterion_group, criterion_main};
use zoomlens_calib::calibration::{CalibrationConfig, Capture, calibrate};
use zoomlens_calib::lens::ThinLensZoom;
use zoomlens_calib::scale::{ScaleConfig, relative_scale};
use zoomlens_calib::target::{CaptureConfig, render_capture};

fn bench(c: &mut Criterion) {
    let lens = ThinLensZoom::default();
    let cfg = CaptureConfig::default();
    let capture =
        |d: f64, zoom: f64, focus: f64| render_capture(&lens, &cfg, d, zoom, focus).expect("capture");
    let focus = |zoom: f64, d: f64| lens.focus_position(zoom, d).expect("focus").round();
    let (a, b) = (
        capture(2.0, 0.0, focus(0.0, 2.0)),
        capture(2.0, 250.0, focus(250.0, 2.0)),
    );
    let scale = ScaleConfig::default();
    c.bench_function("relative_scale 320x240", |bench| {
        bench.iter(|| relative_scale(a.view(), b.view(), &scale).expect("scale"))
    });
    let mut captures = Vec::new();
    for d in [1.0, 2.0, 4.0] {
        for zoom in [0.0, 250.0, 500.0, 750.0, 1000.0] {
            let start = focus(zoom, d) - 32.0;
            for k in 0..7 {
                let t = start + 12.0 * k as f64;
                captures.push(Capture {
                    distance_m: d,
                    zoom,
                    focus: t,
                    image: capture(d, zoom, t),
                });
            }
        }
    }
    let config = CalibrationConfig::default();
    c.bench_function("calibrate 105 captures 320x240", |bench| {
        bench.iter(|| calibrate(&captures, &config).expect("calibration"))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
