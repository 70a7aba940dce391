//! Independent reference solvers and seeded problem generators for the tests.
#![allow(dead_code)]

use mrf_bp::{Mrf, MrfBuilder, PairwiseTerm};

/// SplitMix64: a tiny seeded generator so tests need no extra dependency.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    pub fn vec(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| self.range(lo, hi)).collect()
    }
}

/// Energy of a labelling computed from scratch (independent of `Mrf::energy`).
pub fn energy_by_hand(mrf: &Mrf, labels: &[usize]) -> f64 {
    let mut e = 0.0f64;
    for (i, &l) in labels.iter().enumerate() {
        e += f64::from(mrf.unary(i)[l]);
    }
    for edge in mrf.edges() {
        let t = mrf.term(edge.term).expect("term");
        e += f64::from(t.cost(edge.first, labels[edge.first], edge.second, labels[edge.second]));
    }
    e
}

/// Enumerates every labelling; returns (best labels, best energy).
pub fn brute_force(mrf: &Mrf) -> (Vec<usize>, f64) {
    let n = mrf.num_nodes();
    let mut labels = vec![0usize; n];
    let mut best = (labels.clone(), f64::INFINITY);
    loop {
        let e = energy_by_hand(mrf, &labels);
        if e < best.1 {
            best = (labels.clone(), e);
        }
        // Odometer increment.
        let mut i = 0;
        loop {
            if i == n {
                return best;
            }
            labels[i] += 1;
            if labels[i] < mrf.num_labels(i) {
                break;
            }
            labels[i] = 0;
            i += 1;
        }
    }
}

/// Exact marginals at temperature `t` by enumeration.
pub fn brute_marginals(mrf: &Mrf, t: f64) -> Vec<Vec<f64>> {
    let n = mrf.num_nodes();
    let mut labels = vec![0usize; n];
    let mut out: Vec<Vec<f64>> = (0..n).map(|i| vec![0.0; mrf.num_labels(i)]).collect();
    let (_, emin) = brute_force(mrf);
    let mut z = 0.0;
    loop {
        let w = (-(energy_by_hand(mrf, &labels) - emin) / t).exp();
        z += w;
        for (i, &l) in labels.iter().enumerate() {
            out[i][l] += w;
        }
        let mut i = 0;
        loop {
            if i == n {
                for row in &mut out {
                    for v in row.iter_mut() {
                        *v /= z;
                    }
                }
                return out;
            }
            labels[i] += 1;
            if labels[i] < mrf.num_labels(i) {
                break;
            }
            labels[i] = 0;
            i += 1;
        }
    }
}

/// Viterbi (dynamic programming) on a chain whose edges are (i, i+1) in order.
pub fn viterbi(mrf: &Mrf) -> (Vec<usize>, f64) {
    let n = mrf.num_nodes();
    let mut cost: Vec<f64> = mrf.unary(0).iter().map(|&v| f64::from(v)).collect();
    let mut back: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (i, edge) in mrf.edges().iter().enumerate() {
        assert_eq!((edge.first, edge.second), (i, i + 1), "not a chain");
        let t = mrf.term(edge.term).expect("term");
        let next_unary = mrf.unary(i + 1);
        let mut next = vec![f64::INFINITY; next_unary.len()];
        let mut arg = vec![0usize; next_unary.len()];
        for (lb, &u) in next_unary.iter().enumerate() {
            for (la, &c) in cost.iter().enumerate() {
                let v = c + f64::from(t.cost(i, la, i + 1, lb)) + f64::from(u);
                if v < next[lb] {
                    next[lb] = v;
                    arg[lb] = la;
                }
            }
        }
        cost = next;
        back[i + 1] = arg;
    }
    let mut last = 0;
    for (l, &c) in cost.iter().enumerate() {
        if c < cost[last] {
            last = l;
        }
    }
    let best = cost[last];
    let mut labels = vec![0; n];
    labels[n - 1] = last;
    for i in (1..n).rev() {
        labels[i - 1] = back[i][labels[i]];
    }
    (labels, best)
}

/// A random dense matrix term for `ka x kb` labels.
pub fn random_matrix(rng: &mut Rng, ka: usize, kb: usize, scale: f32) -> PairwiseTerm {
    PairwiseTerm::matrix(ka, kb, rng.vec(ka * kb, 0.0, scale)).expect("matrix")
}

/// A chain of `n` nodes with random label counts in 2..=max_k and random matrix terms.
pub fn random_chain(rng: &mut Rng, n: usize, max_k: usize) -> Mrf {
    let mut b = MrfBuilder::new();
    let ks: Vec<usize> = (0..n).map(|_| 2 + rng.below(max_k - 1)).collect();
    for &k in &ks {
        b.add_node(&rng.vec(k, 0.0, 4.0)).expect("node");
    }
    for i in 0..n - 1 {
        let t = b
            .add_term(random_matrix(rng, ks[i], ks[i + 1], 4.0))
            .expect("term");
        b.add_edge(i, i + 1, t).expect("edge");
    }
    b.build().expect("build")
}
