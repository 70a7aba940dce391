//! Registration speed: an affine 512x512 pair from the identity, displacement <= 5 px,
//! local phase, GD and features + RANSAC (`cargo bench -p register`), with all cores (rayon's default
//! pool) and on one thread; and local phase with its default coarse initialisation
//! (phase correlation on a level of at most 256 px, what `hqimage register` runs).
//! Group `phase_correlation_256`: on the pair's central 256 x 256 crops, one phase
//! correlation and the coarse initialisation's translation estimate (its sub-pixel
//! resolution and refinement passes).
//!
//! The pair is also written to `target/bench-pairs/` (16-bit PNGs and the true
//! matrix), so that peer tools can be timed on exactly the same input:
//! `python xtask/peers/opencv_ecc.py` (see `docs/results/bench.md`).

use criterion::{Criterion, criterion_group, criterion_main};
use imaging::geometry::{Model, Transform};
use imaging::image::Image;
use imaging::io::{BitDepth, FileFormat, encode_grey};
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

/// Writes the pair for the peer-tool scripts (best effort: a bench does not fail on
/// a read-only target directory).
fn write_pair(r: &Image, m: &Image, h: &Transform) -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/bench-pairs");
    std::fs::create_dir_all(&dir)?;
    for (name, img) in [("affine512_ref.png", r), ("affine512_mov.png", m)] {
        std::fs::write(
            dir.join(name),
            encode_grey(img.view(), FileFormat::Png, BitDepth::Sixteen)?,
        )?;
    }
    let rows: Vec<String> = h
        .matrix()
        .iter()
        .map(|row| format!("[{}, {}, {}]", row[0], row[1], row[2]))
        .collect();
    std::fs::write(
        dir.join("affine512_truth.json"),
        format!(
            "{{\"matrix\": [{}], \"convention\": \"x_mov = H x_ref\"}}\n",
            rows.join(", ")
        ),
    )?;
    Ok(())
}

fn bench(c: &mut Criterion) {
    let (r, m, h) = match pair() {
        Ok(p) => p,
        Err(e) => panic!("benchmark pair: {e}"),
    };
    if let Err(e) = write_pair(&r, &m, &h) {
        eprintln!("could not write the benchmark pair for peer tools: {e}");
    }
    let one_thread = match rayon::ThreadPoolBuilder::new().num_threads(1).build() {
        Ok(p) => p,
        Err(e) => panic!("single-thread pool: {e}"),
    };
    let mut g = c.benchmark_group("register_affine_512");
    g.sample_size(20);
    for method in [Method::Phase, Method::Gd, Method::Ransac] {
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
        g.bench_function(format!("{}_1thread", method.name()), |b| {
            b.iter(|| one_thread.install(|| register(r.view(), m.view(), &cfg).is_ok()))
        });
    }
    let default_phase = Config::new(Method::Phase, Model::Affine);
    g.bench_function("phase_with_initialisation", |b| {
        b.iter(|| register(r.view(), m.view(), &default_phase).is_ok())
    });
    g.finish();

    let crop = |img: &Image| img.slice(ndarray::s![128..384, 128..384]).to_owned();
    let (r256, m256) = (crop(&r), crop(&m));
    let phase = register::local_phase::PhaseConfig::default();
    let init = register::phasecorr::PhaseCorrConfig {
        upsample: phase.init_upsample,
        refinements: phase.init_refinements,
        ..Default::default()
    };
    let mut g = c.benchmark_group("phase_correlation_256");
    g.bench_function("one_correlation", |b| {
        b.iter(|| register::phasecorr::phase_correlate(r256.view(), m256.view(), &init).is_ok())
    });
    g.bench_function("initialisation", |b| {
        b.iter(|| register::phasecorr::register_translation(r256.view(), m256.view(), &init).is_ok())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
