//! Loopy graphs: BP against ICM and exhaustive search on small grids, damping on a
//! frustrated cycle, schedule agreement, and sum-product sanity.

mod common;

use common::{Rng, brute_force, random_matrix};
use mrf_bp::{
    BpOptions, Grid, IcmOptions, MrfBuilder, PairwiseTerm, Schedule, SumProductOptions, icm, min_sum,
    sum_product,
};

/// "Within a few percent" of the optimum, per instance.
const OPTIMALITY_GAP: f64 = 0.03;

fn random_grid(rng: &mut Rng, w: usize, h: usize, k: usize, kind: usize) -> mrf_bp::Mrf {
    let grid = Grid::new(w, h).expect("grid");
    // Noisy observations of a piecewise-constant label field: the usual denoising setting.
    let unary: Vec<f32> = (0..w * h)
        .flat_map(|i| {
            let (x, _) = grid.coords(i);
            let truth = if x < w / 2 { 0.0 } else { (k - 1) as f32 };
            let obs = truth + rng.range(-1.5, 1.5);
            (0..k).map(move |l| (l as f32 - obs).abs())
        })
        .collect();
    let mut b = MrfBuilder::new();
    b.add_nodes_uniform(&unary, k).expect("nodes");
    let terms: Vec<_> = (0..4)
        .map(|_| {
            let term = match kind {
                0 => PairwiseTerm::TruncatedLinear {
                    weight: rng.range(0.5, 1.5),
                    truncation: rng.range(1.0, 2.5),
                },
                1 => PairwiseTerm::Potts {
                    weight: rng.range(0.5, 1.5),
                },
                _ => random_matrix(rng, k, k, 2.0),
            };
            b.add_term(term).expect("term")
        })
        .collect();
    let mut pick = 0;
    grid.connect(&mut b, |_, _, _| {
        pick += 1;
        terms[pick % terms.len()]
    })
    .expect("connect");
    b.build().expect("build")
}

#[test]
fn bp_beats_icm_and_is_near_optimal_on_small_grids() {
    let mut rng = Rng::new(2024);
    let mut worst_gap = 0.0f64;
    let mut strictly_better_than_icm = 0;
    let trials = 18;
    for trial in 0..trials {
        let (w, h, k) = if trial % 2 == 0 { (3, 3, 4) } else { (4, 3, 3) };
        let mrf = random_grid(&mut rng, w, h, k, trial % 3);
        let (_, optimum) = brute_force(&mrf);
        let greedy = icm(&mrf, None, &IcmOptions::default()).expect("icm");
        assert!(greedy.converged);
        for schedule in [Schedule::Synchronous, Schedule::Checkerboard] {
            let bp = min_sum(
                &mrf,
                &BpOptions {
                    schedule,
                    max_iterations: 100,
                    ..BpOptions::default()
                },
            )
            .expect("bp");
            assert!(bp.energy >= optimum - 1e-4, "below the optimum?");
            assert!(
                bp.energy <= greedy.energy + 1e-4,
                "trial {trial} {schedule:?}: BP {} worse than ICM {}",
                bp.energy,
                greedy.energy
            );
            let gap = (bp.energy - optimum) / optimum;
            worst_gap = worst_gap.max(gap);
            assert!(gap <= OPTIMALITY_GAP, "trial {trial} {schedule:?}: gap {gap}");
            if bp.energy < greedy.energy - 1e-4 {
                strictly_better_than_icm += 1;
            }
        }
    }
    // The comparison must have teeth: ICM gets stuck in local minima on a good share of these.
    assert!(
        strictly_better_than_icm >= 4,
        "BP strictly better than ICM only {strictly_better_than_icm} times"
    );
    eprintln!("worst BP gap to the optimum: {:.3}%", 100.0 * worst_gap);
}

/// A frustrated 4-cycle: three edges want their labels to differ, one wants them equal, so no
/// labelling satisfies all; a small bias on node 0 breaks the symmetry. Undamped min-sum BP
/// oscillates with period two (the message change stays at the bias); damping converges.
fn frustrated_cycle(bias: f32) -> mrf_bp::Mrf {
    let mut b = MrfBuilder::new();
    b.add_node(&[0.0, bias]).expect("node");
    for _ in 0..3 {
        b.add_node(&[0.0, 0.0]).expect("node");
    }
    let differ = b
        .add_term(PairwiseTerm::matrix(2, 2, vec![1.0, 0.0, 0.0, 1.0]).expect("m"))
        .expect("term");
    let agree = b.add_term(PairwiseTerm::Potts { weight: 1.0 }).expect("term");
    b.add_edge(0, 1, differ).expect("edge");
    b.add_edge(1, 2, differ).expect("edge");
    b.add_edge(2, 3, differ).expect("edge");
    b.add_edge(3, 0, agree).expect("edge");
    b.build().expect("build")
}

#[test]
fn damping_makes_an_oscillating_case_converge() {
    let bias = 0.3;
    let mrf = frustrated_cycle(bias);
    let (_, optimum) = brute_force(&mrf);
    for schedule in [Schedule::Synchronous, Schedule::Checkerboard] {
        let base = BpOptions {
            max_iterations: 400,
            tolerance: 1e-5,
            schedule,
            ..BpOptions::default()
        };
        let undamped = min_sum(&mrf, &base).expect("bp");
        assert!(!undamped.converged, "{schedule:?}: expected oscillation");
        assert!(
            undamped.max_change > bias / 2.0,
            "{schedule:?}: oscillation died out"
        );
        let damped = min_sum(&mrf, &BpOptions { damping: 0.5, ..base }).expect("bp");
        assert!(damped.converged, "{schedule:?}: damped BP did not converge");
        assert!(damped.iterations < 400);
        assert!(
            (damped.energy - optimum).abs() < 1e-4,
            "{schedule:?}: {} vs {optimum}",
            damped.energy
        );
    }
}

#[test]
fn schedules_reach_the_same_fixed_point() {
    // A strongly data-driven grid where both schedules converge: same beliefs, same labels.
    let mut rng = Rng::new(7);
    let (w, h, k) = (12, 9, 5);
    let unary = rng.vec(w * h * k, 0.0, 6.0);
    let grid = Grid::new(w, h).expect("grid");
    let mrf = grid
        .uniform(
            &unary,
            k,
            PairwiseTerm::TruncatedLinear {
                weight: 0.3,
                truncation: 1.0,
            },
        )
        .expect("mrf");
    let opts = |schedule| BpOptions {
        schedule,
        max_iterations: 500,
        tolerance: 1e-6,
        keep_best: false,
        ..BpOptions::default()
    };
    let sync = min_sum(&mrf, &opts(Schedule::Synchronous)).expect("bp");
    let cb = min_sum(&mrf, &opts(Schedule::Checkerboard)).expect("bp");
    assert!(sync.converged && cb.converged);
    assert_eq!(sync.labels, cb.labels);
    assert!(
        cb.iterations < sync.iterations,
        "checkerboard {} vs sync {}",
        cb.iterations,
        sync.iterations
    );
}

#[test]
fn sum_product_on_a_loopy_grid_gives_distributions() {
    let mut rng = Rng::new(3);
    let mrf = random_grid(&mut rng, 6, 5, 4, 2);
    let m = sum_product(
        &mrf,
        &SumProductOptions {
            damping: 0.3,
            max_iterations: 300,
            ..SumProductOptions::default()
        },
    )
    .expect("sum-product");
    assert!(m.converged);
    for i in 0..mrf.num_nodes() {
        let p = m.node(i);
        let total: f32 = p.iter().sum();
        assert!((total - 1.0).abs() < 1e-5);
        assert!(p.iter().all(|&v| (0.0..=1.0).contains(&v)));
    }
}

#[test]
fn results_do_not_depend_on_thread_count() {
    // Large enough to be split into many parallel chunks.
    let mut rng = Rng::new(17);
    let (w, h, k) = (64, 40, 6);
    let unary = rng.vec(w * h * k, 0.0, 5.0);
    let mrf = Grid::new(w, h)
        .expect("grid")
        .uniform(
            &unary,
            k,
            PairwiseTerm::TruncatedQuadratic {
                weight: 0.4,
                truncation: 2.0,
            },
        )
        .expect("mrf");
    let opts = BpOptions {
        max_iterations: 15,
        ..BpOptions::default()
    };
    let single = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool")
        .install(|| min_sum(&mrf, &opts))
        .expect("bp");
    let multi = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .expect("pool")
        .install(|| min_sum(&mrf, &opts))
        .expect("bp");
    assert_eq!(single, multi);
}

#[test]
fn grid_helper_builds_the_first_order_neighbourhood() {
    let grid = Grid::new(5, 3).expect("grid");
    let edges: Vec<_> = grid.edges().collect();
    assert_eq!(edges.len(), 4 * 3 + 5 * 2);
    for &(a, b, o) in &edges {
        let ((xa, ya), (xb, yb)) = (grid.coords(a), grid.coords(b));
        // Eq 2.21 with c = 1: squared distance exactly one.
        assert_eq!(xa.abs_diff(xb) + ya.abs_diff(yb), 1);
        assert_eq!(o == mrf_bp::Orientation::Horizontal, ya == yb);
        assert_eq!(grid.node(xa, ya), a);
    }
    let mrf = grid
        .uniform(&[0.0; 15 * 2], 2, PairwiseTerm::Potts { weight: 1.0 })
        .expect("mrf");
    let colour = mrf.colouring().expect("grids are bipartite");
    for i in 0..15 {
        let (x, y) = grid.coords(i);
        assert_eq!(colour[i] == colour[0], (x + y) % 2 == 0);
        assert_eq!(
            mrf.neighbours(i).len(),
            usize::from(x > 0) + usize::from(x < 4) + usize::from(y > 0) + usize::from(y < 2)
        );
    }
}

#[test]
fn icm_never_increases_the_energy() {
    let mut rng = Rng::new(77);
    for trial in 0..10 {
        let mrf = random_grid(&mut rng, 8, 6, 4, trial % 3);
        let start: Vec<usize> = (0..mrf.num_nodes()).map(|_| rng.below(4)).collect();
        let e0 = mrf.energy(&start).expect("energy");
        let r = icm(&mrf, Some(&start), &IcmOptions::default()).expect("icm");
        assert!(r.converged);
        assert!(r.energy <= e0 + 1e-9);
        // At a local minimum no single-node change lowers the energy.
        let mut labels = r.labels.clone();
        for i in 0..mrf.num_nodes() {
            let keep = labels[i];
            for l in 0..4 {
                labels[i] = l;
                assert!(mrf.energy(&labels).expect("energy") >= r.energy - 1e-4);
            }
            labels[i] = keep;
        }
    }
}
