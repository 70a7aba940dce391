//! `cargo bench -p zoomnet`: training the built-in model (14 scenes of 192 x 192, zooms
//! 1–5) and predicting the resolution front of a 256 x 256 image with it.

use criterion::{Criterion, criterion_group, criterion_main};
use imaging::scenes::{Scene, render};
use zoomnet::model::{TrainConfig, ZoomModel};
use zoomnet::predict::PredictConfig;

fn bench(c: &mut Criterion) {
    let cfg = TrainConfig::default();
    c.bench_function("train_builtin", |b| {
        b.iter(|| ZoomModel::train_builtin(&cfg).expect("training"))
    });
    let model = ZoomModel::train_builtin(&cfg).expect("training");
    let img = render(Scene::Mixed, (256, 256), 300).expect("scene");
    let pc = PredictConfig::default();
    c.bench_function("predict 256x256", |b| {
        b.iter(|| model.predict(img.view(), &pc).expect("prediction"))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
