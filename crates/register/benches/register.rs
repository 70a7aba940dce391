//! Registration speed: an affine 512x512 pair from the identity, displacement <= 5 px,
//! local phase and GD (`cargo bench -p register`).

use criterion::{Criterion, criterion_group, criterion_main};
use imaging::geometry::{Model, Transform};
use imaging::image::Image;
use imaging::warp::{WarpOptions, warp};
use register::{Config, Method, register};

const DIM: (usize, usize) = (512, 512);

/// The pair: moving = a deterministic, non-periodic texture (`imaging::scenes`) seen
/// through H (rotation 0.3°, scale 1.003, shear 0.003, shift (1.5, -1) about the
/// centre); the largest displacement over the image is 3.4 px.
fn pair() -> Result<(Image, Image, Transform), Box<dyn std::error::Error>> {
    let big = imaging::scenes::render(imaging::scenes::Scene::Texture, (DIM.0 + 64, DIM.1 + 64), 7)?;
    let (s, c) = 0.3f64.to_radians().sin_cos();
    let h = Transform::affine(1.003 * c, -1.003 * s + 0.003, 1.003 * s, 1.003 * c, 1.5, -1.0)
        .about_point(255.5, 255.5);
    let pad = Transform::translation(32.0, 32.0);
    let opts = WarpOptions::default();
    let r = warp(big.view(), &pad, DIM, &opts)?.image;
    let m = warp(big.view(), &pad.compose(&h.inverse()?), DIM, &opts)?.image;
    Ok((r, m, h))
}

fn bench(c: &mut Criterion) {
    let (r, m) = match pair() {
        Ok((r, m, _)) => (r, m),
        Err(e) => panic!("benchmark pair: {e}"),
    };
    let mut g = c.benchmark_group("register_affine_512");
    g.sample_size(20);
    for method in [Method::Phase, Method::Gd] {
        let mut cfg = Config::new(method, Model::Affine);
        if method == Method::Phase {
            cfg.phase.init = register::local_phase::Init::Identity;
        }
        if let Err(e) = register(r.view(), m.view(), &cfg) {
            panic!("{method} fails on the benchmark pair: {e}");
        }
        g.bench_function(method.name(), |b| {
            b.iter(|| register(r.view(), m.view(), &cfg).is_ok())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
