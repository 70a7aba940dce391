//! Bank of 8 complex Gabor filters (4 along x, 4 along y, sigma = 4) on a 512 x 512
//! image, on the separable and the FFT path (issue 3's speed target: <= 30 ms on 2 cores).
//!
//! FLOP counts (printed at start, from `GaborBank::flop_count`; radius R = 12):
//! * separable: per pixel 4 x (74 + 74) for the x filters (complex row pass, real
//!   Gaussian column pass) + 37 for the one shared Gaussian row pass of the y filters
//!   + 4 x 74 for their complex column passes = 925 FLOPs/px, 242 MFLOP per call;
//! * FFT: padded to 540 x 540; one forward transform 5 N log2 N = 26.5 MFLOP, and per
//!   filter a product (1.7 MFLOP) and an inverse (25.8 MFLOP): 249 MFLOP per call.
//!
//! Measured 2026-12-13 on the shared 2-core development machine (AVX2), load average
//! 3.6-5.6 from other jobs during the run: median 25.1 ms separable, 26.5 ms FFT per
//! call; CPU time per call (both threads, from /proc, load-independent) 15-18 ms
//! separable and 17 ms FFT, i.e. about 8-9 ms wall on an idle machine, 14-16 GFLOP/s.
//!
//! Run: `cargo bench -p localphase`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use localphase::{BankOptions, GaborBank, GaborParams, PathChoice};
use ndarray::Array2;

const FREQS: [f64; 4] = [0.4, 0.6, 0.8, 1.0];
const SIGMA: f64 = 4.0;
const SIZE: usize = 512;

fn bank(path: PathChoice) -> GaborBank {
    let params: Vec<GaborParams> = FREQS
        .iter()
        .map(|&w| GaborParams::along_x(w, SIGMA))
        .chain(FREQS.iter().map(|&w| GaborParams::along_y(w, SIGMA)))
        .collect();
    match GaborBank::new(
        &params,
        BankOptions {
            path,
            ..BankOptions::default()
        },
    ) {
        Ok(b) => b,
        Err(e) => panic!("bench bank: {e}"),
    }
}

fn benches(c: &mut Criterion) {
    let img = Array2::from_shape_fn((SIZE, SIZE), |(y, x)| {
        let (x, y) = (x as f32, y as f32);
        128.0 + 50.0 * (0.3 * x + 0.2 * y).sin() + 30.0 * (0.05 * x * y / 40.0).cos()
    });
    let mut group = c.benchmark_group("bank8_512");
    for (name, path) in [("separable", PathChoice::Separable), ("fft", PathChoice::Fft)] {
        let b = bank(path);
        let f = b.flop_count((SIZE, SIZE));
        eprintln!(
            "{name}: {:.1} MFLOP per call (separable {:.1}, fft {:.1})",
            f.total() / 1e6,
            f.separable / 1e6,
            f.fft / 1e6
        );
        let mut out: Vec<Array2<num_complex::Complex32>> =
            (0..b.len()).map(|_| Array2::zeros((SIZE, SIZE))).collect();
        // warm the FFT cache: kernel spectra are built once per image size
        let _ = b.filter_into(img.view(), &mut out);
        group.bench_function(name, |bch| {
            bch.iter(|| {
                let _ = b.filter_into(black_box(img.view()), &mut out);
                black_box(&out);
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = bank_benches;
    config = Criterion::default().sample_size(20);
    targets = benches
}
criterion_main!(bank_benches);
