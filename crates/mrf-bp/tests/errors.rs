//! Bad input gives typed errors, never a panic.

use mrf_bp::{
    BpOptions, Error, Grid, IcmOptions, MrfBuilder, PairwiseTerm, Schedule, SumProductOptions, TermId,
    distance_transform, icm, min_sum, sum_product,
};

#[test]
fn empty_label_set() {
    let mut b = MrfBuilder::new();
    assert_eq!(b.add_node(&[]), Err(Error::EmptyLabelSet { node: 0 }));
    assert!(matches!(
        b.add_nodes_uniform(&[1.0], 0),
        Err(Error::EmptyLabelSet { .. })
    ));
}

#[test]
fn non_finite_costs() {
    let mut b = MrfBuilder::new();
    assert!(matches!(
        b.add_node(&[1.0, f32::NAN]),
        Err(Error::NonFiniteCost { .. })
    ));
    assert!(matches!(
        b.add_node(&[f32::INFINITY]),
        Err(Error::NonFiniteCost { .. })
    ));
    assert!(matches!(
        PairwiseTerm::matrix(1, 2, vec![0.0, f32::NEG_INFINITY]),
        Err(Error::NonFiniteCost { .. })
    ));
    assert!(matches!(
        b.add_term(PairwiseTerm::Potts { weight: f32::NAN }),
        Err(Error::NonFiniteCost { .. })
    ));
    assert!(matches!(
        b.add_term(PairwiseTerm::TruncatedLinear {
            weight: -1.0,
            truncation: 1.0
        }),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(
        distance_transform::linear(&[0.0, f32::NAN], 1.0, &mut [0.0; 2]),
        Err(Error::NonFiniteCost { .. })
    ));
}

#[test]
fn closure_returning_nan_is_reported_at_solve_time() {
    let mut b = MrfBuilder::new();
    b.add_node(&[0.0, 1.0]).expect("node");
    b.add_node(&[0.0, 1.0]).expect("node");
    let t = b
        .add_term(PairwiseTerm::closure(
            |_, la, _, lb| if la == lb { 0.0 } else { f32::NAN },
        ))
        .expect("term");
    b.add_edge(0, 1, t).expect("edge");
    let mrf = b.build().expect("build");
    assert!(matches!(
        min_sum(&mrf, &BpOptions::default()),
        Err(Error::NonFiniteCost { .. })
    ));
    assert!(matches!(
        sum_product(&mrf, &SumProductOptions::default()),
        Err(Error::NonFiniteCost { .. })
    ));
    assert!(matches!(mrf.energy(&[0, 1]), Err(Error::NonFiniteCost { .. })));
}

#[test]
fn size_mismatches() {
    let mut b = MrfBuilder::new();
    b.add_node(&[0.0, 1.0]).expect("node");
    b.add_node(&[0.0, 1.0, 2.0]).expect("node");
    let wrong = b
        .add_term(PairwiseTerm::matrix(3, 3, vec![0.0; 9]).expect("m"))
        .expect("term");
    assert!(matches!(b.add_edge(0, 1, wrong), Err(Error::SizeMismatch { .. })));
    let ordered = b.add_term(PairwiseTerm::Potts { weight: 1.0 }).expect("term");
    assert!(matches!(
        b.add_edge(0, 1, ordered),
        Err(Error::SizeMismatch { .. })
    ));
    assert!(matches!(
        PairwiseTerm::matrix(2, 2, vec![0.0; 3]),
        Err(Error::SizeMismatch { .. })
    ));
    assert!(matches!(
        b.add_nodes_uniform(&[0.0; 5], 2),
        Err(Error::SizeMismatch { .. })
    ));
    let right = b
        .add_term(PairwiseTerm::matrix(2, 3, vec![0.0; 6]).expect("m"))
        .expect("term");
    b.add_edge(0, 1, right).expect("edge");
    let mrf = b.build().expect("build");
    assert!(matches!(mrf.energy(&[0]), Err(Error::SizeMismatch { .. })));
    assert!(matches!(
        mrf.energy(&[0, 3]),
        Err(Error::LabelOutOfRange { node: 1, .. })
    ));
    assert!(matches!(
        icm(&mrf, Some(&[0, 0, 0]), &IcmOptions::default()),
        Err(Error::SizeMismatch { .. })
    ));
    let grid = Grid::new(2, 2).expect("grid");
    assert!(matches!(
        grid.uniform(&[0.0; 7], 2, PairwiseTerm::Potts { weight: 1.0 }),
        Err(Error::SizeMismatch { .. })
    ));
    assert!(matches!(
        distance_transform::quadratic(&[0.0; 3], 1.0, &mut [0.0; 2]),
        Err(Error::SizeMismatch { .. })
    ));
}

#[test]
fn bad_graph_structure_and_parameters() {
    let mut b = MrfBuilder::new();
    b.add_node(&[0.0, 1.0]).expect("node");
    b.add_node(&[0.0, 1.0]).expect("node");
    b.add_node(&[0.0, 1.0]).expect("node");
    let t = b.add_term(PairwiseTerm::Potts { weight: 1.0 }).expect("term");
    assert_eq!(
        b.add_edge(0, 5, t),
        Err(Error::NodeOutOfRange { node: 5, nodes: 3 })
    );
    assert_eq!(b.add_edge(1, 1, t), Err(Error::SelfLoop { node: 1 }));
    assert!(matches!(b.add_edge(0, 1, TermId::clone(&t)), Ok(0)));
    b.add_edge(1, 2, t).expect("edge");
    b.add_edge(2, 0, t).expect("edge");
    let triangle = b.build().expect("build");
    assert!(triangle.colouring().is_none());
    let checkerboard = BpOptions {
        schedule: Schedule::Checkerboard,
        ..BpOptions::default()
    };
    assert_eq!(min_sum(&triangle, &checkerboard), Err(Error::NotBipartite));
    for damping in [1.0, -0.1, f32::NAN] {
        let o = BpOptions {
            damping,
            ..BpOptions::default()
        };
        assert!(matches!(
            min_sum(&triangle, &o),
            Err(Error::InvalidParameter { .. })
        ));
    }
    let o = SumProductOptions {
        temperature: 0.0,
        ..SumProductOptions::default()
    };
    assert!(matches!(
        sum_product(&triangle, &o),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(Grid::new(0, 3), Err(Error::InvalidParameter { .. })));
    assert!(matches!(
        PairwiseTerm::matrix(0, 3, vec![]),
        Err(Error::InvalidParameter { .. })
    ));
    // A foreign term id.
    let mut other = MrfBuilder::new();
    other.add_node(&[0.0]).expect("node");
    other.add_node(&[0.0]).expect("node");
    assert!(matches!(
        other.add_edge(0, 1, t),
        Err(Error::TermOutOfRange { .. })
    ));
}

#[test]
fn empty_graph_and_isolated_nodes_are_fine() {
    let empty = MrfBuilder::new().build().expect("build");
    let r = min_sum(&empty, &BpOptions::default()).expect("bp");
    assert!(r.labels.is_empty() && r.energy == 0.0);
    let mut b = MrfBuilder::new();
    b.add_node(&[3.0, 1.0, 2.0]).expect("node");
    b.add_node(&[0.5]).expect("node");
    let mrf = b.build().expect("build");
    let r = min_sum(&mrf, &BpOptions::default()).expect("bp");
    assert_eq!(r.labels, vec![1, 0]);
    assert!((r.energy - 1.5).abs() < 1e-9);
}
