//! BP is exact on graphs without cycles: chains (vs Viterbi and brute force), trees
//! (vs brute force), and sum-product marginals on trees (vs enumeration).

mod common;

use common::{Rng, brute_force, brute_marginals, energy_by_hand, random_chain, random_matrix, viterbi};
use mrf_bp::{BpOptions, Mrf, MrfBuilder, PairwiseTerm, Schedule, SumProductOptions, min_sum, sum_product};

/// Tolerance on energies: f32 message arithmetic over ~10 terms of size ~4.
const ENERGY_TOL: f64 = 1e-4;

fn options(schedule: Schedule) -> BpOptions {
    BpOptions {
        max_iterations: 100,
        tolerance: 1e-6,
        schedule,
        keep_best: false,
        ..BpOptions::default()
    }
}

#[test]
fn chains_match_viterbi_and_brute_force() {
    let mut rng = Rng::new(11);
    for trial in 0..20 {
        let n = 3 + trial % 6;
        let mrf = random_chain(&mut rng, n, 5);
        let (_, v_energy) = viterbi(&mrf);
        let (_, b_energy) = brute_force(&mrf);
        assert!(
            (v_energy - b_energy).abs() < ENERGY_TOL,
            "reference solvers disagree"
        );
        for schedule in [Schedule::Synchronous, Schedule::Checkerboard] {
            let r = min_sum(&mrf, &options(schedule)).expect("bp");
            assert!(r.converged, "trial {trial}: BP on a chain must converge");
            // On a tree BP converges within (diameter + 1) synchronous iterations.
            assert!(
                r.iterations <= n + 1,
                "trial {trial}: {} iterations for {n} nodes",
                r.iterations
            );
            assert!(
                (r.energy - v_energy).abs() < ENERGY_TOL,
                "trial {trial} {schedule:?}: BP {} vs Viterbi {v_energy}",
                r.energy
            );
            assert!((energy_by_hand(&mrf, &r.labels) - r.energy).abs() < ENERGY_TOL);
        }
    }
}

/// A random tree: node i > 0 hangs from a random earlier node; mixed pairwise term kinds.
fn random_tree(rng: &mut Rng, n: usize) -> Mrf {
    let mut b = MrfBuilder::new();
    // Label counts: nodes of even index share K = 4 so that ordered terms can join them.
    let ks: Vec<usize> = (0..n)
        .map(|i| if i % 2 == 0 { 4 } else { 2 + rng.below(3) })
        .collect();
    for &k in &ks {
        b.add_node(&rng.vec(k, 0.0, 5.0)).expect("node");
    }
    let closure_seed = rng.next_u64();
    for i in 1..n {
        let parent = rng.below(i);
        let (first, second) = if rng.below(2) == 0 {
            (parent, i)
        } else {
            (i, parent)
        };
        let equal = ks[first] == ks[second];
        let term = match (rng.below(5), equal) {
            (0, true) => PairwiseTerm::TruncatedLinear {
                weight: rng.range(0.2, 2.0),
                truncation: rng.range(0.5, 4.0),
            },
            (1, true) => PairwiseTerm::TruncatedQuadratic {
                weight: rng.range(0.2, 2.0),
                truncation: rng.range(0.5, 4.0),
            },
            (2, true) => PairwiseTerm::Potts {
                weight: rng.range(0.2, 3.0),
            },
            (3, _) => PairwiseTerm::closure(move |a, la, b, lb| {
                // A deterministic pseudo-random function of all four arguments.
                let h = (a as u64 * 31 + la as u64 * 7 + b as u64 * 131 + lb as u64 * 17) ^ closure_seed;
                (h % 97) as f32 / 24.0
            }),
            _ => random_matrix(rng, ks[first], ks[second], 4.0),
        };
        let t = b.add_term(term).expect("term");
        b.add_edge(first, second, t).expect("edge");
    }
    b.build().expect("build")
}

#[test]
fn trees_match_brute_force() {
    let mut rng = Rng::new(23);
    for trial in 0..25 {
        let mrf = random_tree(&mut rng, 6 + trial % 4);
        let (_, best) = brute_force(&mrf);
        for schedule in [Schedule::Synchronous, Schedule::Checkerboard] {
            let r = min_sum(&mrf, &options(schedule)).expect("bp");
            assert!(r.converged);
            assert!(
                (r.energy - best).abs() < ENERGY_TOL,
                "trial {trial} {schedule:?}: BP {} vs brute force {best}",
                r.energy
            );
        }
    }
}

#[test]
fn sum_product_marginals_exact_on_trees() {
    let mut rng = Rng::new(5);
    for trial in 0..10 {
        let mrf = random_tree(&mut rng, 7);
        let temperature = 0.5 + trial as f32 * 0.3;
        let exact = brute_marginals(&mrf, f64::from(temperature));
        for schedule in [Schedule::Synchronous, Schedule::Checkerboard] {
            let m = sum_product(
                &mrf,
                &SumProductOptions {
                    temperature,
                    schedule,
                    ..SumProductOptions::default()
                },
            )
            .expect("sum-product");
            assert!(m.converged);
            for (i, row) in exact.iter().enumerate() {
                let got = m.node(i);
                assert_eq!(got.len(), row.len());
                for (g, e) in got.iter().zip(row) {
                    assert!(
                        (f64::from(*g) - e).abs() < 1e-4,
                        "trial {trial} node {i}: {g} vs {e}"
                    );
                }
            }
        }
    }
}

#[test]
fn low_temperature_marginals_pick_the_map_labelling() {
    // As T -> 0 the Gibbs distribution concentrates on the minimum-energy labelling.
    let mut rng = Rng::new(8);
    let mrf = random_chain(&mut rng, 7, 4);
    let (map, _) = viterbi(&mrf);
    let m = sum_product(
        &mrf,
        &SumProductOptions {
            temperature: 0.01,
            ..SumProductOptions::default()
        },
    )
    .expect("sum-product");
    assert_eq!(m.argmax(), map);
}

#[test]
fn damping_keeps_tree_fixed_point() {
    // Damped BP on a tree converges to the same (exact) fixed point, just more slowly.
    let mut rng = Rng::new(99);
    let mrf = random_tree(&mut rng, 9);
    let (_, best) = brute_force(&mrf);
    let r = min_sum(
        &mrf,
        &BpOptions {
            damping: 0.5,
            max_iterations: 500,
            ..options(Schedule::Synchronous)
        },
    )
    .expect("bp");
    assert!(r.converged);
    assert!((r.energy - best).abs() < ENERGY_TOL);
}
