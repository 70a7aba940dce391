//! The pairwise MRF: nodes with their own candidate label sets, unary costs, and pairwise
//! terms on edges (the clique potentials of eq 2.24 for cliques of size one and two).

use std::collections::VecDeque;
use std::fmt;
use std::ops::Range;
use std::sync::Arc;

use crate::error::{Error, Result};

/// A pairwise cost computed on demand: `f(first_node, first_label, second_node, second_label)`.
///
/// `first_node`/`second_node` are the edge's endpoints in the order they were given to
/// [`MrfBuilder::add_edge`]. The function must be deterministic; a non-finite result makes
/// inference return [`Error::NonFiniteCost`].
pub type PairwiseFn = dyn Fn(usize, usize, usize, usize) -> f32 + Send + Sync;

/// A dense `rows x cols` cost matrix, `cost(first_label, second_label) = data[first * cols + second]`.
///
/// The transpose is kept as well so that messages in both directions of an edge read memory
/// contiguously.
#[derive(Debug, Clone, PartialEq)]
pub struct CostMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f32>,
    transposed: Vec<f32>,
}

impl CostMatrix {
    /// Builds a matrix from row-major `data` (`rows * cols` finite values).
    pub fn new(rows: usize, cols: usize, data: Vec<f32>) -> Result<Self> {
        if rows == 0 || cols == 0 {
            return Err(Error::InvalidParameter {
                name: "CostMatrix",
                reason: "rows and cols must be positive",
            });
        }
        let len = rows.checked_mul(cols).ok_or(Error::TooLarge {
            what: "cost matrix size",
        })?;
        if data.len() != len {
            return Err(Error::SizeMismatch {
                what: "cost matrix data",
                expected: len,
                found: data.len(),
            });
        }
        if data.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFiniteCost {
                what: "cost matrix entry",
            });
        }
        let mut transposed = vec![0.0; len];
        for (r, row) in data.chunks_exact(cols).enumerate() {
            for (c, &v) in row.iter().enumerate() {
                transposed[c * rows + r] = v;
            }
        }
        Ok(Self {
            rows,
            cols,
            data,
            transposed,
        })
    }

    /// Number of rows (labels of the edge's first node).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns (labels of the edge's second node).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Row-major entries.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// Row-major entries of the transpose (`cols x rows`).
    pub(crate) fn transposed(&self) -> &[f32] {
        &self.transposed
    }
}

/// A pairwise potential `V(l_i, l_j)` shared by any number of edges.
///
/// The ordered-label terms (`TruncatedLinear`, `TruncatedQuadratic`, `Potts`) treat label
/// indices as positions on a line and need both endpoints to have the same number of labels;
/// their messages are computed in O(K) (Felzenszwalb–Huttenlocher distance transforms)
/// instead of O(K²).
#[derive(Clone)]
pub enum PairwiseTerm {
    /// Explicit cost matrix, rows = labels of the first endpoint.
    Matrix(CostMatrix),
    /// Cost computed on demand by a closure.
    Closure(Arc<PairwiseFn>),
    /// `min(weight * |i - j|, truncation)`; `truncation` may be `+inf` (no truncation).
    TruncatedLinear {
        /// Cost per label step (>= 0).
        weight: f32,
        /// Cost ceiling (> 0, `+inf` allowed).
        truncation: f32,
    },
    /// `min(weight * (i - j)^2, truncation)`; `truncation` may be `+inf` (no truncation).
    TruncatedQuadratic {
        /// Cost per squared label step (>= 0).
        weight: f32,
        /// Cost ceiling (> 0, `+inf` allowed).
        truncation: f32,
    },
    /// `0` if `i == j`, else `weight`.
    Potts {
        /// Cost of disagreeing labels (>= 0).
        weight: f32,
    },
}

impl fmt::Debug for PairwiseTerm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Matrix(m) => write!(f, "Matrix({}x{})", m.rows, m.cols),
            Self::Closure(_) => write!(f, "Closure"),
            Self::TruncatedLinear { weight, truncation } => {
                write!(
                    f,
                    "TruncatedLinear {{ weight: {weight}, truncation: {truncation} }}"
                )
            }
            Self::TruncatedQuadratic { weight, truncation } => {
                write!(
                    f,
                    "TruncatedQuadratic {{ weight: {weight}, truncation: {truncation} }}"
                )
            }
            Self::Potts { weight } => write!(f, "Potts {{ weight: {weight} }}"),
        }
    }
}

impl PairwiseTerm {
    /// A dense matrix term (see [`CostMatrix::new`]).
    pub fn matrix(rows: usize, cols: usize, data: Vec<f32>) -> Result<Self> {
        CostMatrix::new(rows, cols, data).map(Self::Matrix)
    }

    /// An on-demand term from a closure over `(first_node, first_label, second_node, second_label)`.
    pub fn closure<F>(f: F) -> Self
    where
        F: Fn(usize, usize, usize, usize) -> f32 + Send + Sync + 'static,
    {
        Self::Closure(Arc::new(f))
    }

    /// Checks the parameters of the analytic terms.
    fn validate(&self) -> Result<()> {
        let check = |weight: f32, truncation: f32| {
            if !weight.is_finite() {
                return Err(Error::NonFiniteCost {
                    what: "pairwise term weight",
                });
            }
            if weight < 0.0 {
                return Err(Error::InvalidParameter {
                    name: "weight",
                    reason: "must be >= 0",
                });
            }
            if truncation.is_nan() || truncation <= 0.0 {
                return Err(Error::InvalidParameter {
                    name: "truncation",
                    reason: "must be > 0 (+inf for none)",
                });
            }
            Ok(())
        };
        match *self {
            Self::Matrix(_) | Self::Closure(_) => Ok(()),
            Self::TruncatedLinear { weight, truncation }
            | Self::TruncatedQuadratic { weight, truncation } => check(weight, truncation),
            Self::Potts { weight } => check(weight, f32::INFINITY),
        }
    }

    /// True for the terms defined on ordered labels (both endpoints need equal label counts).
    pub fn is_ordered(&self) -> bool {
        matches!(
            self,
            Self::TruncatedLinear { .. } | Self::TruncatedQuadratic { .. } | Self::Potts { .. }
        )
    }

    /// The cost `V(first_label, second_label)` on the edge `(first, second)`.
    ///
    /// Labels are not range-checked here beyond what indexing the matrix needs; a label outside
    /// the matrix gives `+inf`.
    #[inline]
    pub fn cost(&self, first: usize, first_label: usize, second: usize, second_label: usize) -> f32 {
        match self {
            Self::Matrix(m) => {
                if first_label < m.rows && second_label < m.cols {
                    m.data[first_label * m.cols + second_label]
                } else {
                    f32::INFINITY
                }
            }
            Self::Closure(f) => f(first, first_label, second, second_label),
            Self::TruncatedLinear { weight, truncation } => {
                let d = first_label.abs_diff(second_label) as f32;
                (weight * d).min(*truncation)
            }
            Self::TruncatedQuadratic { weight, truncation } => {
                let d = first_label.abs_diff(second_label) as f32;
                (weight * d * d).min(*truncation)
            }
            Self::Potts { weight } => {
                if first_label == second_label {
                    0.0
                } else {
                    *weight
                }
            }
        }
    }
}

/// Handle of a pairwise term registered with [`MrfBuilder::add_term`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TermId(pub(crate) usize);

impl TermId {
    /// The term's index in registration order.
    pub fn index(self) -> usize {
        self.0
    }
}

/// An edge of the graph: a clique of size two.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Edge {
    /// First endpoint (rows of a matrix term).
    pub first: usize,
    /// Second endpoint (columns of a matrix term).
    pub second: usize,
    /// The pairwise term on this edge.
    pub term: TermId,
}

/// Incrementally builds an [`Mrf`].
#[derive(Debug, Clone, Default)]
pub struct MrfBuilder {
    unary: Vec<f32>,
    offsets: Vec<usize>,
    terms: Vec<PairwiseTerm>,
    edges: Vec<Edge>,
}

impl MrfBuilder {
    /// An empty builder.
    pub fn new() -> Self {
        Self {
            unary: Vec::new(),
            offsets: vec![0],
            terms: Vec::new(),
            edges: Vec::new(),
        }
    }

    /// Number of nodes added so far.
    pub fn num_nodes(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Adds a node whose candidate labels are `0..unary.len()`, with unary costs `unary`
    /// (the data term, `-log Φ` of eq 2.27). Returns the node's index.
    pub fn add_node(&mut self, unary: &[f32]) -> Result<usize> {
        let node = self.num_nodes();
        if unary.is_empty() {
            return Err(Error::EmptyLabelSet { node });
        }
        if unary.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFiniteCost { what: "unary cost" });
        }
        self.unary.extend_from_slice(unary);
        self.offsets.push(self.unary.len());
        Ok(node)
    }

    /// Adds `unary.len() / labels` nodes with `labels` candidates each, costs row by row.
    /// Returns the range of the new node indices.
    pub fn add_nodes_uniform(&mut self, unary: &[f32], labels: usize) -> Result<Range<usize>> {
        let start = self.num_nodes();
        if labels == 0 {
            return Err(Error::EmptyLabelSet { node: start });
        }
        if !unary.len().is_multiple_of(labels) {
            return Err(Error::SizeMismatch {
                what: "uniform unary costs (length not a multiple of the label count)",
                expected: unary.len() / labels * labels,
                found: unary.len(),
            });
        }
        if unary.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFiniteCost { what: "unary cost" });
        }
        let count = unary.len() / labels;
        self.unary.extend_from_slice(unary);
        let base = self.offsets[start];
        self.offsets.extend((1..=count).map(|i| base + i * labels));
        Ok(start..start + count)
    }

    /// Registers a pairwise term that edges can share.
    pub fn add_term(&mut self, term: PairwiseTerm) -> Result<TermId> {
        term.validate()?;
        self.terms.push(term);
        Ok(TermId(self.terms.len() - 1))
    }

    fn labels(&self, node: usize) -> usize {
        self.offsets[node + 1] - self.offsets[node]
    }

    /// Adds the edge `(first, second)` with pairwise term `term`. Returns the edge index.
    ///
    /// A matrix term must be `labels(first) x labels(second)`; ordered terms need equal label
    /// counts. Parallel edges are allowed (their costs add).
    pub fn add_edge(&mut self, first: usize, second: usize, term: TermId) -> Result<usize> {
        let nodes = self.num_nodes();
        for node in [first, second] {
            if node >= nodes {
                return Err(Error::NodeOutOfRange { node, nodes });
            }
        }
        if first == second {
            return Err(Error::SelfLoop { node: first });
        }
        let t = self.terms.get(term.0).ok_or(Error::TermOutOfRange {
            term: term.0,
            terms: self.terms.len(),
        })?;
        let (ka, kb) = (self.labels(first), self.labels(second));
        match t {
            PairwiseTerm::Matrix(m) => {
                if m.rows != ka {
                    return Err(Error::SizeMismatch {
                        what: "matrix rows vs labels of the first node",
                        expected: ka,
                        found: m.rows,
                    });
                }
                if m.cols != kb {
                    return Err(Error::SizeMismatch {
                        what: "matrix cols vs labels of the second node",
                        expected: kb,
                        found: m.cols,
                    });
                }
            }
            PairwiseTerm::Closure(_) => {}
            _ => {
                if ka != kb {
                    return Err(Error::SizeMismatch {
                        what: "label counts of an ordered-label edge",
                        expected: ka,
                        found: kb,
                    });
                }
            }
        }
        self.edges.push(Edge { first, second, term });
        Ok(self.edges.len() - 1)
    }

    /// Finishes the graph: builds adjacency lists and a two-colouring if one exists.
    pub fn build(self) -> Result<Mrf> {
        let n = self.num_nodes();
        if self.edges.len() > u32::MAX as usize || n > u32::MAX as usize {
            return Err(Error::TooLarge {
                what: "more than 2^32 nodes or edges",
            });
        }
        let mut degree = vec![0usize; n + 1];
        for e in &self.edges {
            degree[e.first + 1] += 1;
            degree[e.second + 1] += 1;
        }
        for i in 0..n {
            degree[i + 1] += degree[i];
        }
        let adj_start = degree;
        let mut fill = adj_start.clone();
        let mut adjacency = vec![Neighbour { node: 0, edge: 0 }; 2 * self.edges.len()];
        for (k, e) in self.edges.iter().enumerate() {
            adjacency[fill[e.first]] = Neighbour {
                node: e.second,
                edge: k,
            };
            fill[e.first] += 1;
            adjacency[fill[e.second]] = Neighbour {
                node: e.first,
                edge: k,
            };
            fill[e.second] += 1;
        }
        let colour = two_colouring(n, &adj_start, &adjacency);
        let max_labels = (0..n).map(|i| self.labels(i)).max().unwrap_or(0);
        Ok(Mrf {
            unary: self.unary,
            offsets: self.offsets,
            terms: self.terms,
            edges: self.edges,
            adj_start,
            adjacency,
            colour,
            max_labels,
        })
    }
}

/// An adjacency entry: the neighbouring node and the edge leading to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Neighbour {
    /// The neighbouring node.
    pub node: usize,
    /// Index of the connecting edge.
    pub edge: usize,
}

/// Breadth-first two-colouring; `None` if the graph has an odd cycle.
fn two_colouring(n: usize, adj_start: &[usize], adjacency: &[Neighbour]) -> Option<Vec<u8>> {
    const UNSET: u8 = u8::MAX;
    let mut colour = vec![UNSET; n];
    let mut queue = VecDeque::new();
    for root in 0..n {
        if colour[root] != UNSET {
            continue;
        }
        colour[root] = 0;
        queue.push_back(root);
        while let Some(a) = queue.pop_front() {
            for nb in &adjacency[adj_start[a]..adj_start[a + 1]] {
                if colour[nb.node] == UNSET {
                    colour[nb.node] = 1 - colour[a];
                    queue.push_back(nb.node);
                } else if colour[nb.node] == colour[a] {
                    return None;
                }
            }
        }
    }
    Some(colour)
}

/// A pairwise Markov random field with per-node candidate label sets.
///
/// Energy of a labelling `l` (eq 2.24 with cliques of size one and two):
/// `U(l) = Σ_i D_i(l_i) + Σ_(i,j) V_ij(l_i, l_j)`.
#[derive(Debug, Clone)]
pub struct Mrf {
    unary: Vec<f32>,
    offsets: Vec<usize>,
    terms: Vec<PairwiseTerm>,
    edges: Vec<Edge>,
    adj_start: Vec<usize>,
    adjacency: Vec<Neighbour>,
    colour: Option<Vec<u8>>,
    max_labels: usize,
}

impl Mrf {
    /// Number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Number of edges.
    pub fn num_edges(&self) -> usize {
        self.edges.len()
    }

    /// Number of candidate labels of `node` (0 if out of range).
    pub fn num_labels(&self, node: usize) -> usize {
        match (self.offsets.get(node), self.offsets.get(node + 1)) {
            (Some(a), Some(b)) => b - a,
            _ => 0,
        }
    }

    /// Largest label count over all nodes.
    pub fn max_labels(&self) -> usize {
        self.max_labels
    }

    /// Unary costs of `node` (empty if out of range).
    pub fn unary(&self, node: usize) -> &[f32] {
        match (self.offsets.get(node), self.offsets.get(node + 1)) {
            (Some(&a), Some(&b)) => &self.unary[a..b],
            _ => &[],
        }
    }

    /// Offsets of each node's labels in a flat per-label array (`num_nodes + 1` entries).
    pub fn label_offsets(&self) -> &[usize] {
        &self.offsets
    }

    /// All edges.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// The pairwise term with id `id`.
    pub fn term(&self, id: TermId) -> Option<&PairwiseTerm> {
        self.terms.get(id.0)
    }

    /// Neighbours of `node` (empty if out of range).
    pub fn neighbours(&self, node: usize) -> &[Neighbour] {
        match (self.adj_start.get(node), self.adj_start.get(node + 1)) {
            (Some(&a), Some(&b)) => &self.adjacency[a..b],
            _ => &[],
        }
    }

    /// A two-colouring (0/1 per node) if the graph is bipartite (chains, trees, grids).
    pub fn colouring(&self) -> Option<&[u8]> {
        self.colour.as_deref()
    }

    /// Cost of edge `edge` with `label_a` at node `a` and the matching label at the other end,
    /// whichever endpoint `a` is.
    #[inline]
    pub(crate) fn edge_cost_from(&self, edge: usize, a: usize, label_a: usize, label_b: usize) -> f32 {
        let e = &self.edges[edge];
        let term = &self.terms[e.term.0];
        if e.first == a {
            term.cost(e.first, label_a, e.second, label_b)
        } else {
            term.cost(e.first, label_b, e.second, label_a)
        }
    }

    /// Checks that `labels` is a labelling of this graph.
    pub(crate) fn check_labelling(&self, labels: &[usize]) -> Result<()> {
        if labels.len() != self.num_nodes() {
            return Err(Error::SizeMismatch {
                what: "labelling length vs number of nodes",
                expected: self.num_nodes(),
                found: labels.len(),
            });
        }
        for (node, &label) in labels.iter().enumerate() {
            let k = self.num_labels(node);
            if label >= k {
                return Err(Error::LabelOutOfRange {
                    node,
                    label,
                    labels: k,
                });
            }
        }
        Ok(())
    }

    /// Energy `U(l)` of eq 2.24 (sum of unary and pairwise clique potentials), in f64.
    pub fn energy(&self, labels: &[usize]) -> Result<f64> {
        self.check_labelling(labels)?;
        let mut total = 0.0f64;
        for (node, &label) in labels.iter().enumerate() {
            total += f64::from(self.unary[self.offsets[node] + label]);
        }
        for e in &self.edges {
            let c = self.terms[e.term.0].cost(e.first, labels[e.first], e.second, labels[e.second]);
            if !c.is_finite() {
                return Err(Error::NonFiniteCost {
                    what: "pairwise cost",
                });
            }
            total += f64::from(c);
        }
        Ok(total)
    }

    /// The labelling that minimises each unary cost on its own (ties: lowest label).
    pub fn unary_argmin(&self) -> Vec<usize> {
        (0..self.num_nodes()).map(|i| argmin(self.unary(i))).collect()
    }
}

/// Index of the smallest value (first one on ties; 0 for an empty slice).
#[inline]
pub(crate) fn argmin(values: &[f32]) -> usize {
    let mut best = 0;
    let mut best_v = f32::INFINITY;
    for (i, &v) in values.iter().enumerate() {
        if v < best_v {
            best_v = v;
            best = i;
        }
    }
    best
}
