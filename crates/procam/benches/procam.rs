//! `cargo bench -p procam`: localisation and restoration of a 640 x 480 capture.

use criterion::{Criterion, criterion_group, criterion_main};
use procam::pipeline::{ProcamConfig, restore_capture};
use procam::reformation::{ReformationConfig, simulate};

fn bench(c: &mut Criterion) {
    let cfg = ReformationConfig {
        camera_dim: (480, 640),
        ..Default::default()
    };
    let display = ndarray::Array2::from_shape_fn((100, 132), |(j, i)| 40.0 + ((i * 7 + j * 3) % 180) as f32);
    let cap = simulate(display.view(), None, &cfg).expect("simulated capture");
    let config = ProcamConfig::default();
    c.bench_function("restore_capture 640x480", |b| {
        b.iter(|| restore_capture(cap.captured.view(), &config).expect("restoration"))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
