//! The O(K) Felzenszwalb–Huttenlocher message updates equal the O(K²) ones.

mod common;

use common::Rng;
use mrf_bp::{BpOptions, Grid, PairwiseTerm, Schedule, distance_transform, min_sum};

fn brute_min_convolution(h: &[f32], cost: impl Fn(usize, usize) -> f32) -> Vec<f32> {
    (0..h.len())
        .map(|q| {
            (0..h.len())
                .map(|p| h[p] + cost(p, q))
                .fold(f32::INFINITY, f32::min)
        })
        .collect()
}

#[test]
fn linear_and_quadratic_transforms_match_brute_force() {
    let mut rng = Rng::new(1);
    for trial in 0..300 {
        let k = 1 + trial % 40;
        let h = rng.vec(k, -5.0, 20.0);
        let w = if trial % 7 == 0 { 0.0 } else { rng.range(0.01, 4.0) };
        let mut out = vec![0.0; k];
        distance_transform::linear(&h, w, &mut out).expect("linear");
        let want = brute_min_convolution(&h, |p, q| w * p.abs_diff(q) as f32);
        for (g, e) in out.iter().zip(&want) {
            assert!(
                (g - e).abs() <= 1e-4 * (1.0 + e.abs()),
                "linear k={k}: {g} vs {e}"
            );
        }
        distance_transform::quadratic(&h, w, &mut out).expect("quadratic");
        let want = brute_min_convolution(&h, |p, q| w * (p.abs_diff(q) as f32).powi(2));
        for (g, e) in out.iter().zip(&want) {
            assert!(
                (g - e).abs() <= 1e-4 * (1.0 + e.abs()),
                "quadratic k={k} w={w}: {g} vs {e}"
            );
        }
    }
}

fn as_matrix(term: &PairwiseTerm, k: usize) -> PairwiseTerm {
    let data = (0..k * k).map(|i| term.cost(0, i / k, 1, i % k)).collect();
    PairwiseTerm::matrix(k, k, data).expect("matrix")
}

#[test]
fn ordered_terms_give_the_same_bp_as_their_dense_matrices() {
    // Whole BP runs: every message of the O(K) path must match the O(K²) path, otherwise the
    // beliefs, labels and energies drift apart over the iterations.
    let mut rng = Rng::new(42);
    let (w, h) = (9, 7);
    let grid = Grid::new(w, h).expect("grid");
    for trial in 0..12 {
        let k = [2, 5, 16, 33][trial % 4];
        let unary = rng.vec(w * h * k, 0.0, 8.0);
        let term = match trial % 3 {
            0 => PairwiseTerm::TruncatedLinear {
                weight: rng.range(0.2, 2.0),
                truncation: if trial % 2 == 0 {
                    f32::INFINITY
                } else {
                    rng.range(1.0, 6.0)
                },
            },
            1 => PairwiseTerm::TruncatedQuadratic {
                weight: rng.range(0.05, 1.0),
                truncation: if trial % 2 == 0 {
                    f32::INFINITY
                } else {
                    rng.range(1.0, 6.0)
                },
            },
            _ => PairwiseTerm::Potts {
                weight: rng.range(0.2, 3.0),
            },
        };
        let dense = as_matrix(&term, k);
        let fast = grid.uniform(&unary, k, term.clone()).expect("mrf");
        let slow = grid.uniform(&unary, k, dense).expect("mrf");
        for schedule in [Schedule::Synchronous, Schedule::Checkerboard] {
            let opts = BpOptions {
                schedule,
                max_iterations: 20,
                tolerance: 0.0,
                keep_best: false,
                ..BpOptions::default()
            };
            let a = min_sum(&fast, &opts).expect("bp");
            let b = min_sum(&slow, &opts).expect("bp");
            assert_eq!(a.labels, b.labels, "trial {trial} {term:?}");
            assert!((a.energy - b.energy).abs() < 1e-3, "trial {trial}");
            assert!((a.max_change - b.max_change).abs() < 1e-3, "trial {trial}");
        }
    }
}
