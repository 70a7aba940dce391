//! Loopy BP on a 256x256 4-connected grid with 30 candidates per node, 10 iterations.
//!
//! Throughput is reported in directed message updates (2 per edge per iteration).
//! Run: `cargo bench -p mrf-bp --bench bp`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mrf_bp::{BpOptions, Grid, LoopyBp, PairwiseTerm, Schedule};

const SIDE: usize = 256;
const LABELS: usize = 30;
const ITERATIONS: usize = 10;

/// Deterministic pseudo-random unary costs in [0, 10).
fn unary() -> Vec<f32> {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    (0..SIDE * SIDE * LABELS)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32 * 10.0
        })
        .collect()
}

fn truncated_linear_matrix(weight: f32, truncation: f32) -> PairwiseTerm {
    let data = (0..LABELS * LABELS)
        .map(|i| (weight * (i / LABELS).abs_diff(i % LABELS) as f32).min(truncation))
        .collect();
    PairwiseTerm::matrix(LABELS, LABELS, data).expect("matrix")
}

fn bench(c: &mut Criterion) {
    let grid = Grid::new(SIDE, SIDE).expect("grid");
    let unary = unary();
    let options = |schedule| BpOptions {
        max_iterations: ITERATIONS,
        tolerance: 0.0,
        schedule,
        keep_best: false,
        ..BpOptions::default()
    };
    let cases = [
        (
            "matrix_synchronous",
            truncated_linear_matrix(1.0, 4.0),
            Schedule::Synchronous,
        ),
        (
            "matrix_checkerboard",
            truncated_linear_matrix(1.0, 4.0),
            Schedule::Checkerboard,
        ),
        (
            "truncated_linear_dt_synchronous",
            PairwiseTerm::TruncatedLinear {
                weight: 1.0,
                truncation: 4.0,
            },
            Schedule::Synchronous,
        ),
        (
            "closure_synchronous",
            PairwiseTerm::closure(|_, la, _, lb| (la.abs_diff(lb) as f32).min(4.0)),
            Schedule::Synchronous,
        ),
    ];
    let mut group = c.benchmark_group("grid256_k30_10it");
    group.sample_size(10);
    for (name, term, schedule) in cases {
        let mrf = grid.uniform(&unary, LABELS, term).expect("mrf");
        let mut solver = LoopyBp::new(&mrf).expect("solver");
        let updates = (ITERATIONS * solver.num_messages()) as u64;
        group.throughput(Throughput::Elements(updates));
        let opts = options(schedule);
        group.bench_function(name, |b| b.iter(|| solver.min_sum(&opts).expect("bp")));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
